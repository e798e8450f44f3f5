"""The documentation holds to the code: the tutorial's commands run as written, every
``FTGN_SPEC §`` a docstring cites is a section of ``docs/FTGN_SPEC.md``, and every relative
link of the README and the pages leads to a file of the repository."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SOURCES = ("ftgn", "pipeline", "modeling", "cli", "schemas")


def bash_block(page: Path, heading: str) -> str:
    """The first ```bash block under ``heading`` of ``page``."""
    text = page.read_text()
    assert heading in text, f"{page.name} has no section {heading!r}"
    body = text.split(heading, 1)[1].split("\n## ", 1)[0]
    blocks: list[str] = re.findall(r"```bash\n(.*?)```", body, flags=re.S)
    assert blocks, f"{page.name}: no bash block under {heading!r}"
    return blocks[0]


@pytest.mark.slow
def test_the_tutorial_runs_as_written(synth_raw: Path, tmp_path: Path) -> None:
    """The tutorial's block on generated data in the release layout, with STEPS=2: every command
    exits 0 and leaves what it says (a verified cache, a checkpoint, a submission, a picture)."""
    script = bash_block(DOCS / "tutorial.md", "## 2. Build, check and train")
    env = {**os.environ, "RAW": str(synth_raw), "CACHE": str(tmp_path / "cache"),
           "RUN": str(tmp_path / "run"), "STEPS": "2",
           "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}  # fmt: skip
    res = subprocess.run(["bash", "-euo", "pipefail", "-c", script], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert res.returncode == 0, (res.stdout[-3000:], res.stderr[-3000:])
    run = tmp_path / "run"
    assert (run / "last.pt").is_file() and (run / "forecasts.h5").stat().st_size > 0
    assert (run / "scene.png").read_bytes()[:4] == b"\x89PNG"
    assert "minFDE" in res.stdout and "ok" in res.stdout


def _spec_sections() -> set[str]:
    heads = re.findall(r"^#+ (\d+(?:\.\d+)*)\.? ", (DOCS / "FTGN_SPEC.md").read_text(), re.M)
    return set(heads)


def test_every_spec_reference_resolves() -> None:
    """Docstrings cite the method summary as ``FTGN_SPEC §2.4``; it is ``docs/FTGN_SPEC.md``,
    in the repository, and each cited section is one of its headings."""
    sections = _spec_sections()
    assert {"1", "2", "2.4", "3.4", "6.2"} <= sections
    cited: dict[str, list[str]] = {}
    for folder in SOURCES:
        for path in (ROOT / folder).rglob("*.py"):
            for ref in re.findall(r"FTGN_SPEC §(\d+(?:\.\d+)*)", path.read_text()):
                cited.setdefault(ref, []).append(str(path.relative_to(ROOT)))
    assert len(cited) > 10
    missing = {ref: where for ref, where in cited.items() if ref not in sections}
    assert not missing, missing


def test_relative_links_lead_to_files() -> None:
    pages = [ROOT / "README.md", *DOCS.glob("*.md")]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if re.match(r"[a-z]+:", target):  # https:, mailto:
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not broken, broken


def test_the_tests_the_docs_name_exist() -> None:
    """A page that says which test shows a claim names a test that is there: the file, and the
    test function when it names one (``tests/test_x.py::test_y`` or ``test_y`` beside it)."""
    pages = [ROOT / "README.md", *DOCS.glob("*.md")]
    missing = []
    for page in pages:
        text = page.read_text()
        for file, name in re.findall(r"(?:tests/)?(test_\w+\.py)(?:::(test_\w+))?", text):
            path = ROOT / "tests" / file
            if not path.is_file():
                missing.append(f"{page.name}: {file}")
            elif name and f"def {name}" not in path.read_text():
                missing.append(f"{page.name}: {file}::{name}")
        for name in re.findall(r"`(test_\w+)(?:\[[^\]]*\])?`", text):
            if not any(f"def {name}(" in p.read_text() for p in (ROOT / "tests").glob("*.py")):
                missing.append(f"{page.name}: {name}")
    assert not missing, missing
