"""Dataset version ids: what a version is a fingerprint of, and the code version inside it.

The version id hashes the sorted content hashes of every input file and map, the canonical config,
the shard schema version and the code version; nothing else (no time, host or worker count), so
the same inputs and config always give the same id.

The code version is the package version plus a hash of the code of every module that decides
shard content and of the schemas. That set of modules is not a hand-kept list: it is what the
shard writer (:data:`SHARD_WRITER`) imports, transitively, read with :mod:`ast`. A module that the
writer does not reach (the renderer, the synthetic-data generator, stats, verify, the reader) can
change without making every cache stale; one that it reaches cannot change unnoticed.

What is hashed is the code that runs, not its text (:func:`code_text`): each module's syntax tree
without docstrings or other bare string statements, written back by :func:`ast.unparse` (so no
comments, no formatting), and each schema's JSON without its ``description``/``title``/``$comment``
prose. Editing a docstring, a comment or the layout keeps every dataset id; editing a statement,
a message string or a schema field changes it.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import json
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from functools import cache
from pathlib import Path
from typing import Any

import ftgn
import ftgn.schemas
from ftgn.errors import CacheError
from ftgn.pipeline.config import canonical_json

SHARD_WRITER = "ftgn.pipeline.cache.builder.shard_worker"
"""The module that turns shard tasks into shards (planning comes in through its imports)."""


def _source_of(module: str) -> Path:
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        spec = None
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        raise CacheError(
            f"cannot find the source of module {module!r}, which the shard writer imports; "
            "the code version would not cover it"
        )
    return Path(spec.origin)


def _is_module(name: str) -> bool:
    """Whether ``name`` is a module (not an attribute of one), looked up as a file."""
    parent, _, leaf = name.rpartition(".")
    try:
        spec = importlib.util.find_spec(parent) if parent else None
    except (ImportError, ValueError):
        return False
    if spec is None or spec.submodule_search_locations is None:
        return False
    return any(
        (Path(d) / f"{leaf}.py").is_file() or (Path(d) / leaf / "__init__.py").is_file()
        for d in spec.submodule_search_locations
    )


def _ours(module: str, package: str) -> bool:
    return module == package or module.startswith(f"{package}.")


def _statements(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """Every statement of ``body``, at any depth (function, class, if, try, with, match bodies):
    an import is a statement, so the ~10x more expression nodes need no visit (``ast.walk``
    over them was most of the code version's cost in every build process)."""
    todo = list(reversed(body))
    while todo:
        node = todo.pop()
        yield node
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            children = getattr(node, field, None)
            if isinstance(children, list):
                todo.extend(reversed(children))


def _imports(module: str, path: Path, package: str) -> set[str]:
    """Modules of ``package`` that ``module`` (source at ``path``) names in any import statement,
    at any depth (function-level imports run too), with their parent packages."""
    tree = ast.parse(path.read_bytes(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    here = module if is_pkg else module.rpartition(".")[0]
    found: set[str] = set()
    for node in _statements(tree.body):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package ``here``, up ``level - 1`` steps
                anchor = here.rsplit(".", node.level - 1)[0]
                base = f"{anchor}.{base}" if base else anchor
            found.add(base)
            if _ours(base, package):
                found.update(f"{base}.{a.name}" for a in node.names
                             if _is_module(f"{base}.{a.name}"))  # fmt: skip
    ours = {n for n in found if _ours(n, package)}
    parents = {".".join(n.split(".")[:k]) for n in ours for k in range(1, n.count(".") + 1)}
    return ours | parents


def shard_code_modules(root: str = SHARD_WRITER, package: str = "ftgn") -> list[str]:
    """Sorted names of the ``package`` modules that ``root`` imports, transitively (``root`` and
    every parent package included); a module whose source cannot be found is an error."""
    seen: set[str] = set()
    parts = root.split(".")
    todo = [".".join(parts[:k]) for k in range(1, len(parts) + 1)]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        todo.extend(_imports(name, _source_of(name), package) - seen)
    return sorted(seen)


_PROSE_KEYS = frozenset({"description", "title", "$comment"})
"""Schema keys that only explain: no reader or writer acts on them."""


def code_text(source: bytes, filename: str = "<source>") -> bytes:
    """The part of a module's source that can change what it does: the syntax tree without
    statement-level string constants (docstrings, attribute docstrings), unparsed."""
    tree = ast.parse(source, filename=filename)
    for node in ast.walk(tree):
        for field in ("body", "orelse", "finalbody"):
            body = getattr(node, field, None)
            if not isinstance(body, list) or not body:
                continue
            kept = [s for s in body if not _is_bare_string(s)]
            setattr(node, field, kept or [ast.Pass()])
    return ast.unparse(tree).encode()


def _is_bare_string(stmt: ast.stmt) -> bool:
    return (isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant)
            and isinstance(stmt.value.value, str))  # fmt: skip


def schema_text(raw: bytes) -> bytes:
    """A JSON schema without its prose keys, in canonical form."""

    def strip(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items() if k not in _PROSE_KEYS}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value

    return json.dumps(strip(json.loads(raw)), sort_keys=True, separators=(",", ":")).encode()


def source_digest(modules: Sequence[str], extra_files: Sequence[Path] = ()) -> str:
    """sha256 of each module's name and :func:`code_text`, then of each extra (JSON schema)
    file's name and :func:`schema_text`."""
    h = hashlib.sha256()
    for name in modules:
        path = _source_of(name)
        h.update(name.encode() + b"\0" + code_text(path.read_bytes(), str(path)) + b"\0")
    for f in extra_files:
        h.update(f.name.encode() + b"\0" + schema_text(f.read_bytes()) + b"\0")
    return h.hexdigest()


@cache
def code_version() -> str:
    """Package version plus a hash of the code that decides shard content and of the schemas:
    a change there yields a new dataset version; a change to, say, the renderer does not."""
    schemas = sorted(Path(ftgn.schemas.__file__).resolve().parent.glob("*.json"))
    return f"{ftgn.__version__}+{source_digest(shard_code_modules(), schemas)[:12]}"


def file_digest(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def hash_inputs(paths: Sequence[Path], workers: int) -> list[str]:
    """Content hashes of the inputs: in threads for several workers (hashlib releases the GIL),
    else in this thread (a pool's future per file cost more than hashing a small file: 0.14 s
    against 0.08 s for 1,000 dense CSVs)."""
    if workers <= 1:
        return [file_digest(p) for p in paths]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(file_digest, paths))


def inputs_digest(file_hashes: dict[str, str]) -> str:
    """Digest of (relative path, content hash) pairs in sorted order."""
    h = hashlib.sha256()
    for name in sorted(file_hashes):
        h.update(f"{name}\0{file_hashes[name]}\n".encode())
    return h.hexdigest()


def version_id(input_hashes: dict[str, str], config: Any, schema_version: int, code: str) -> str:
    h = hashlib.sha256()
    h.update(inputs_digest(input_hashes).encode())
    h.update(canonical_json(config).encode())
    h.update(f"schema={schema_version};code={code}".encode())
    return h.hexdigest()


def version_dir_name(vid: str) -> str:
    return f"v-{vid[:16]}"
