"""Every measured table in the README is rendered from the results file that the measuring
command wrote (``bench/results_tables.py``): a block that disagrees with its file fails here."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location(
    "results_tables", ROOT / "bench" / "results_tables.py"
)
assert _spec is not None and _spec.loader is not None
results_tables = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(results_tables)  # bench/ is not a package on the tests' path
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_results_blocks_equal_their_files(doc: Path) -> None:
    found = results_tables.blocks(doc.read_text())
    for name, content in found:
        want = results_tables.render(name)
        assert content == want, (
            f"{doc.name}: block {name!r} differs from its results file; "
            "run python -m bench.results_tables"
        )


def test_every_results_block_is_shown_somewhere() -> None:
    shown = {name for doc in DOCS for name, _ in results_tables.blocks(doc.read_text())}
    assert set(results_tables.BLOCKS) <= shown, set(results_tables.BLOCKS) - shown


def test_results_files_say_where_they_were_measured() -> None:
    """Each results file names its command, its machine (CPU model and kernel set) and its
    data; the demo's says whether the tables and shards matched across kernel settings."""
    for path in sorted((ROOT / "results").glob("*.json")):
        data = json.loads(path.read_text())
        assert data["command"] and data["dataset_version"], path.name
        machine = data["machine"]
        assert machine["cpu_model"] and machine["torch_cpu_capability"], path.name
    kernels = json.loads((ROOT / "results" / "demo_kernels.json").read_text())
    assert kernels["identical_tables"] is True
    assert len(kernels["settings"]) >= 5


def test_an_edited_figure_is_caught() -> None:
    """The check compares the numbers themselves: change one digit of a rendered block and the
    block no longer equals its file."""
    text = "<!-- results: demo-table -->\n" + results_tables.render("demo-table")
    text += "<!-- /results -->\n"
    ((name, content),) = results_tables.blocks(text)
    digit = next(i for i, c in enumerate(content) if c in "0123456789")  # not "₆"
    edited = content[:digit] + str((int(content[digit]) + 1) % 10) + content[digit + 1 :]
    assert content == results_tables.render(name) != edited
    assert results_tables.rewrite(text.replace(content, edited)) == text
