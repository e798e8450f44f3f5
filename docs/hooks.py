"""mkdocs hooks: the pages that describe the code are generated from it at build time, so they
cannot disagree with it: the command-line reference from the Typer apps, the module map from
the modules' own docstrings, and every results block from its results file."""

from __future__ import annotations

import ast
import importlib.util
import os
import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"ftgn": "ftgn", "ftgn.pipeline": "pipeline", "ftgn.modeling": "modeling",
            "ftgn.cli": "cli", "ftgn.schemas": "schemas"}  # fmt: skip
HELP_COLUMNS = 96


def _results_tables() -> Any:
    spec = importlib.util.spec_from_file_location(
        "results_tables", ROOT / "bench" / "results_tables.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def cli_reference() -> str:
    """Every command of both tools: its ``--help`` as Click prints it at a fixed width."""
    from typer.testing import CliRunner

    from ftgn.cli.ftgn import COMMANDS as FTGN_COMMANDS
    from ftgn.cli.ftgn import app as ftgn_app
    from ftgn.cli.prep import COMMANDS as PREP_COMMANDS
    from ftgn.cli.prep import app as prep_app

    runner = CliRunner()
    env = {"COLUMNS": str(HELP_COLUMNS), "NO_COLOR": "1", "TERM": "dumb"}
    out: list[str] = []
    for tool, app, commands in (("ftgn-prep", prep_app, PREP_COMMANDS),
                                ("ftgn", ftgn_app, FTGN_COMMANDS)):  # fmt: skip
        out.append(f"## `{tool}`\n")
        for name in commands:
            result = runner.invoke(app, [name, "--help"], env=env, prog_name=tool)
            if result.exit_code != 0:
                raise RuntimeError(f"{tool} {name} --help failed: {result.output}")
            text = result.output.replace(f"Usage: root {name}", f"Usage: {tool} {name}")
            out.append(f"### `{tool} {name}`\n\n```text\n{text.rstrip()}\n```\n")
    return "\n".join(out)


def _summary(path: Path) -> str:
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    first = doc.strip().split("\n\n")[0].replace("\n", " ")
    return first.replace("|", "\\|")


def module_map() -> str:
    """One table per package: each module, its size in lines and its docstring's first
    paragraph, read from the source at build time."""
    out: list[str] = []
    for package, folder in PACKAGES.items():
        base = ROOT / folder
        rows = []
        for path in sorted(base.rglob("*.py")):
            rel = path.relative_to(base)
            if folder == "ftgn" and len(rel.parts) > 1:
                continue
            parts = [*package.split("."), *rel.with_suffix("").parts]
            if parts[-1] == "__init__":
                parts = parts[:-1]
            lines = len(path.read_text().splitlines())
            rows.append(f"| `{'.'.join(parts)}` | {lines} | {_summary(path)} |")
        out += [f"### `{package}` (`{folder}/`)\n", "| module | lines | what it holds |",
                "|---|---|---|", *rows, ""]  # fmt: skip
    return "\n".join(out)


def api_reference() -> str:
    """A mkdocstrings entry for every public name of ``ftgn`` (its lazy map: the one list), by
    the module that defines it, then the error hierarchy."""
    import ftgn

    out = []
    for name, module in ftgn._LAZY.items():
        out.append(f"::: {module}.{name}\n    options:\n      heading_level: 3\n")
    out.append("## Errors\n\n::: ftgn.errors\n    options:\n      heading_level: 3\n")
    return "\n".join(out)


GENERATED = {"cli-reference": cli_reference, "module-map": module_map,
             "api-reference": api_reference}  # fmt: skip
MARKER = re.compile(r"<!-- generated: ([\w-]+) -->")


def on_config(config: Any) -> Any:
    os.environ.setdefault("COLUMNS", str(HELP_COLUMNS))
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    return config


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    markdown = MARKER.sub(lambda m: GENERATED[m.group(1)](), markdown)
    if "<!-- results: " in markdown:
        tables = _results_tables()
        for name, content in tables.blocks(markdown):
            if content != tables.render(name):
                raise RuntimeError(
                    f"{page.file.src_path}: results block {name!r} differs from its results "
                    "file; run python -m bench.results_tables"
                )
    return markdown
