"""The modeling and ``ftgn`` CLI modules form an import DAG: each one imports cleanly first.

A circle between two modules shows up as an ImportError ("partially initialized module") only
when one particular module of the circle is imported first, so every module gets its turn, in one
interpreter that forgets the modeling and CLI modules (not torch, nor the pipeline) between turns.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import ftgn.cli.ftgn as commands

PROBE = """
import importlib, pkgutil, sys
import ftgn.cli.ftgn, ftgn.modeling

names = sorted(
    m.name
    for pkg in (ftgn.modeling, ftgn.cli.ftgn)
    for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")
    if not m.name.endswith("__main__")
)
failed = []
for name in names:
    for loaded in [k for k in sys.modules if k.startswith(("ftgn.modeling", "ftgn.cli"))]:
        del sys.modules[loaded]  # the pipeline imports neither, so it may stay
    try:
        importlib.import_module(name)
    except ImportError as exc:
        failed.append(f"{name}: {exc}")
print(len(names))
print("\\n".join(failed))
"""


def test_every_module_imports_first() -> None:
    res = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-3000:]
    count, *failed = res.stdout.strip().split("\n")
    assert int(count) > 20 and not [f for f in failed if f], failed


def test_ftgn_commands_do_not_import_each_other() -> None:
    """A command module imports the shared helpers (config_files, launch, recipe_options, trained), never a command."""
    folder = Path(commands.__file__).parent
    helpers = {"config_files", "launch", "recipe_options", "trained"}
    names = {p.stem for p in folder.glob("*.py")} - helpers - {"__init__", "__main__"}
    assert names >= {"ablate", "evaluate", "info", "predict", "render", "train"}
    for name in sorted(names):
        tree = ast.parse((folder / f"{name}.py").read_text())
        imported = {
            f"{node.module}.{alias.name}" if node.module == "ftgn.cli.ftgn" else str(node.module)
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom)
            for alias in node.names
        }
        used = {m.split(".")[3] for m in imported if m.startswith("ftgn.cli.ftgn.")}
        assert used <= helpers, (name, used - helpers)


SOURCE_ROOTS = {"ftgn": "ftgn", "ftgn.pipeline": "pipeline", "ftgn.modeling": "modeling",
                "ftgn.cli": "cli", "ftgn.schemas": "schemas"}  # fmt: skip
"""Each installed package and the folder that holds it (pyproject's ``package-dir``)."""


def _modules() -> dict[str, Path]:
    root = Path(__file__).resolve().parents[1]
    found: dict[str, Path] = {}
    for package, folder in SOURCE_ROOTS.items():
        for path in sorted((root / folder).rglob("*.py")):
            rel = path.relative_to(root / folder).with_suffix("").parts
            if folder == "ftgn" and len(rel) > 1:
                continue
            parts = [*package.split("."), *rel]
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def test_no_private_name_is_imported_from_another_package() -> None:
    """``from a.b import _x`` only inside ``a`` (the package that holds ``a.b``): a private name
    is free to change, so a neighbour package must not depend on it."""
    modules = _modules()
    assert len(modules) > 100
    crossing = []
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom) or not node.module or node.level:
                continue
            owner = node.module.rpartition(".")[0] or node.module
            private = [a.name for a in node.names if a.name.startswith("_")]
            if private and not name.startswith(owner + "."):
                crossing.append(f"{name} imports {private} from {node.module}")
    assert not crossing, crossing


MAX_LINES = 340
"""About 300 lines a module; the model's parts and the synthetic-data generators may be longer."""
LONG_ALLOWED = ("ftgn.modeling.model.", "ftgn.pipeline.av1.synth", "ftgn.pipeline.av2.synth")
PER_FORMAT = {"ftgn.pipeline.av1", "ftgn.pipeline.av2"}
"""Packages that implement one interface each (``format.py``, ``synth.py``): names repeat."""
COMMANDS = {"ftgn.cli.prep", "ftgn.cli.ftgn"}
"""One module per command, named after it: a verb of both tools repeats on purpose."""
GENERIC = {"common", "shared", "helpers", "helper", "util", "utils", "misc", "base"}


def test_module_sizes() -> None:
    long = {
        name: n
        for name, path in _modules().items()
        if (n := len(path.read_text().splitlines())) > MAX_LINES
        and not name.startswith(LONG_ALLOWED)
    }
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def _stem(name: str) -> str:
    leaf = name.rpartition(".")[2]
    for suffix in ("ing", "er", "s"):
        if leaf.endswith(suffix) and len(leaf) > len(suffix) + 3:
            return leaf[: -len(suffix)]
    return leaf


def test_no_two_modules_of_near_synonym_names() -> None:
    """``index``/``indexer``, ``view``/``views``, ``run``/``runs``, ``explore``/``explorer``: one
    name per job across the whole package (plural, agent and gerund forms count as one), and at
    most one module of a generic name such as ``common`` or ``shared``."""
    groups: dict[str, list[str]] = {}
    for name in _modules():
        package = name.rpartition(".")[0]
        if name.count(".") < 2 or name in COMMANDS or package in COMMANDS:
            continue  # the requested top-level folders, the two tools and their commands
        groups.setdefault(_stem(name), []).append(name)
    clashes = {
        stem: names
        for stem, names in groups.items()
        if len(names) > 1 and not {n.rpartition(".")[0] for n in names} <= PER_FORMAT
    }
    assert not clashes, clashes
    generic = [n for n in _modules() if n.rpartition(".")[2] in GENERIC]
    assert len(generic) <= 1, generic
