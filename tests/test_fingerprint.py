"""The code version: derived from what the shard writer imports, deterministic, and loud when a
module it names cannot be found."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

import ftgn
from ftgn.errors import CacheError
from ftgn.pipeline.cache.store.version_id import (
    SHARD_WRITER,
    code_version,
    shard_code_modules,
    source_digest,
)

ROOT = Path(__file__).resolve().parents[1]

DECIDE_CONTENT = [
    "ftgn.errors",  # quarantine reasons are its messages
    "ftgn.pipeline.augment", "ftgn.pipeline.av1.csv", "ftgn.pipeline.av1.vector_map",
    "ftgn.pipeline.av2.map", "ftgn.pipeline.av2.scenario", "ftgn.pipeline.cache.store.checksum",
    "ftgn.pipeline.cache.store.version_id", "ftgn.pipeline.cache.builder.planning", "ftgn.pipeline.cache.store.shard_layout",
    "ftgn.pipeline.cache.builder.shard_worker", "ftgn.pipeline.config", "ftgn.pipeline.format_registry",
    "ftgn.pipeline.graph", "ftgn.pipeline.maps", "ftgn.pipeline.records", "ftgn.pipeline.scene",
    "ftgn.pipeline.tracks", "ftgn.pipeline.vectors", "ftgn.schemas",
]  # fmt: skip
DO_NOT = [
    "ftgn.pipeline.render", "ftgn.pipeline.av1.synth", "ftgn.pipeline.av1.synth_roads",
    "ftgn.pipeline.av1.synth_traffic", "ftgn.pipeline.cache.summary.stats", "ftgn.pipeline.cache.verify.check",
    "ftgn.pipeline.cache.verify.consistency", "ftgn.pipeline.cache.read.split_reader", "ftgn.pipeline.cache.builder.driver",
    "ftgn.pipeline.cache.builder.engines", "ftgn.pipeline.cache.store.manifest", "ftgn.cli", "ftgn.modeling",
]  # fmt: skip


def test_the_shard_writers_imports_are_covered_and_nothing_else() -> None:
    modules = shard_code_modules()
    assert modules == sorted(set(modules)) == shard_code_modules()  # sorted, stable
    assert SHARD_WRITER in modules
    missing = [m for m in DECIDE_CONTENT if m not in modules]
    assert not missing, f"modules that decide shard content are not hashed: {missing}"
    extra = [m for m in modules for no in DO_NOT if m == no or m.startswith(f"{no}.")]
    assert not extra, f"modules that do not decide shard content are hashed: {extra}"


def test_code_version_is_the_package_version_and_a_short_hash() -> None:
    version, digest = code_version().split("+")
    assert version == ftgn.__version__ and len(digest) == 12
    assert code_version() == code_version()


# --------------------------------------------------------------------------- a package of its own


@pytest.fixture
def fakepkg(tmp_path: Path) -> Iterator[Path]:
    """A package on sys.path: ``a`` imports ``b`` (absolute) and ``sub.c`` (relative, inside a
    function); ``sub.c`` imports a name from ``b``; ``unused`` is imported by nobody."""
    pkg = tmp_path / "fakepkg"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "import json\nfrom fakepkg import b\n\ndef f():\n    from .sub import c\n",
        "b.py": "VALUE = 1\n",
        "sub/__init__.py": "",
        "sub/c.py": "from ..b import VALUE\n",
        "unused.py": "import fakepkg.a\n",
    }
    for rel, text in files.items():
        (pkg / rel).write_text(text)
    sys.path.insert(0, str(tmp_path))
    try:
        yield pkg
    finally:
        sys.path.remove(str(tmp_path))
        for name in [m for m in sys.modules if m == "fakepkg" or m.startswith("fakepkg.")]:
            del sys.modules[name]


def test_imports_are_followed_transitively(fakepkg: Path) -> None:
    assert shard_code_modules("fakepkg.a", package="fakepkg") == [
        "fakepkg", "fakepkg.a", "fakepkg.b", "fakepkg.sub", "fakepkg.sub.c",
    ]  # fmt: skip


def test_an_edit_changes_the_digest_only_inside_the_closure(fakepkg: Path) -> None:
    modules = shard_code_modules("fakepkg.a", package="fakepkg")
    before = source_digest(modules)
    (fakepkg / "unused.py").write_text("# edited\n")
    assert source_digest(shard_code_modules("fakepkg.a", package="fakepkg")) == before
    (fakepkg / "sub" / "c.py").write_text("from ..b import VALUE  # edited\n")
    assert source_digest(modules) == before  # a comment is not code
    (fakepkg / "sub" / "c.py").write_text("from ..b import VALUE\nOTHER = VALUE\n")
    assert source_digest(modules) != before


def test_a_module_that_cannot_be_found_is_an_error(fakepkg: Path) -> None:
    (fakepkg / "b.py").write_text("import fakepkg.gone\n")
    with pytest.raises(CacheError, match=r"cannot find the source of module 'fakepkg\.gone'"):
        shard_code_modules("fakepkg.a", package="fakepkg")
    with pytest.raises(CacheError, match=r"'fakepkg\.nothing'"):
        shard_code_modules("fakepkg.nothing", package="fakepkg")


# ------------------------------------------------ the real package, copied and edited


def _installed_copy(dest: Path) -> Path:
    """The ``ftgn`` namespace laid out as installed (``pipeline/`` as ``ftgn/pipeline``, ...)."""
    ignore = shutil.ignore_patterns("__pycache__")
    shutil.copytree(ROOT / "ftgn", dest / "ftgn", ignore=ignore)
    for part in ("pipeline", "modeling", "cli", "schemas"):
        shutil.copytree(ROOT / part, dest / "ftgn" / part, ignore=ignore)
    return dest / "ftgn"


def _code_version_of(tree: Path) -> str:
    """The code version that a process importing ``ftgn`` from ``tree`` computes."""
    out = subprocess.run(
        [sys.executable, "-c",
         "import ftgn; from ftgn.pipeline.cache.store.version_id import code_version as v; "
         "print(ftgn.__file__); print(v())"],
        cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, check=True, capture_output=True,
        text=True,
    ).stdout.split()  # fmt: skip
    assert out[0].startswith(str(tree)), out  # the copy is what was imported
    return out[1]


def _rewrite_prose(source: str) -> str:
    """``source`` with every docstring (and bare string statement) replaced, a comment after
    each of them and an extra blank line: only what a docstring or layout edit can change."""
    lines = source.splitlines(keepends=True)
    spans = sorted(
        (n.lineno, n.end_lineno or n.lineno, n.col_offset)
        for n in ast.walk(ast.parse(source))
        if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)
        and isinstance(n.value.value, str)
    )  # fmt: skip
    for first, last, col in reversed(spans):
        pad = " " * col
        lines[first - 1 : last] = [f'{pad}"""Edited, as a writer would."""  # note\n', "\n"]
    return "".join(lines)


def test_docstring_comment_and_layout_edits_keep_the_version(tmp_path: Path) -> None:
    """Every module the shard writer imports, each docstring rewritten in a copy of the
    package, and every schema's descriptions: the code version (and so every dataset id)
    stays; a change to a statement, or to a schema field, moves it."""
    pkg = _installed_copy(tmp_path / "copy")
    before = _code_version_of(pkg.parent)
    assert before == code_version()
    edited = 0
    for name in shard_code_modules():
        rel = Path(*name.split(".")[1:])
        path = pkg / rel / "__init__.py" if (pkg / rel).is_dir() else pkg / f"{rel}.py"
        text = path.read_text()
        new = _rewrite_prose(text)
        edited += new != text
        path.write_text(new)
    for schema in (pkg / "schemas").glob("*.json"):
        data = json.loads(schema.read_text())
        data["description"] = "edited prose"
        schema.write_text(json.dumps(data, indent=4))
    assert edited >= len(DECIDE_CONTENT) - 1  # nearly every module has a docstring
    assert _code_version_of(pkg.parent) == before

    vectors = pkg / "pipeline" / "vectors.py"
    vectors.write_text(vectors.read_text() + "\n_UNUSED_BUT_RUN = 1\n")
    assert _code_version_of(pkg.parent) != before


def test_a_schema_field_edit_moves_the_version(tmp_path: Path) -> None:
    pkg = _installed_copy(tmp_path / "copy")
    before = _code_version_of(pkg.parent)
    schema = pkg / "schemas" / "shard_v2.json"
    data = json.loads(schema.read_text())
    data["version"] = data["version"] + 100
    schema.write_text(json.dumps(data))
    assert _code_version_of(pkg.parent) != before
