"""One error hierarchy for the whole toolkit (pipeline, modeling and both command lines).

Every error raised on user input is an :class:`FtgnError`; the CLI alone turns it into one clear
line and an exit code. :class:`InputError` marks errors that belong to one raw input file: a batch
build quarantines that file with the message and goes on.

Exit codes, one rule for both tools: **2** when the command line or a config is wrong
(:class:`ConfigError`, and Typer's own usage errors), **1** when the data or the environment is
(every other :class:`FtgnError`: a bad input, cache, checkpoint or batch, a lock, a full disk).
"""

from __future__ import annotations

from pathlib import Path


class FtgnError(Exception):
    """Base class: a message that names what went wrong and what was expected."""

    exit_code = 1

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        row: int | None = None,
        field: str | None = None,
    ) -> None:
        self.path = None if path is None else str(path)
        self.row = row
        self.field = field
        self.reason = message
        where = []
        if self.path is not None:
            where.append(self.path)
        if row is not None:
            where.append(f"row {row}")
        if field is not None:
            where.append(f"field {field!r}")
        super().__init__(f"{': '.join([', '.join(where), message]) if where else message}")

    @property
    def kind(self) -> str:
        """Short machine-readable name of the error class (used in quarantine records)."""
        return type(self).__name__


class ConfigError(FtgnError):
    """A configuration value or command-line option is invalid (a usage error: exit 2)."""

    exit_code = 2


class DataError(FtgnError):
    """Data handed to a stage does not fit it: a batch whose scenes do not match the model, a
    scene without the ground truth a loss needs (a data fault, not a usage error: exit 1)."""


class CheckpointError(DataError):
    """A checkpoint file is missing, unreadable, foreign or inconsistent."""


class InputError(FtgnError):
    """A raw input file cannot be turned into a scene; quarantinable."""


class CsvFormatError(InputError):
    """An Argoverse CSV does not match the declared table schema (columns, types, encoding)."""


class ScenarioFormatError(InputError):
    """An Argoverse 2 scenario parquet does not match the released table schema (not parquet,
    missing columns, wrong types, nulls)."""


class SequenceError(InputError):
    """A well-formed CSV violates the semantics of a forecasting sequence (AGENT, AV, steps)."""


class MapError(InputError):
    """A vector map is malformed or cannot answer a query for a scene."""


class CacheError(FtgnError):
    """A cache root, manifest or shard is missing, stale, foreign or corrupt."""


class CorruptShardError(CacheError):
    """A shard's content does not match its recorded checksum or schema."""


class VersionMismatchError(CacheError):
    """A cache's dataset version differs from the one that was asked for."""


class LockedError(CacheError):
    """Another build holds the cache root's lock."""
