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
    """A command module imports the shared helpers (configs, launch, shared), never a command."""
    folder = Path(commands.__file__).parent
    helpers = {"configs", "launch", "shared"}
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
