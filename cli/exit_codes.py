"""Every failure as one line ``error: ...`` with the exit code of the one rule, for both tools.

Exit codes: **2** when the command line or a config is wrong (a bad option value, a path that
does not exist or is not the kind of thing asked for); **1** when the data or the environment is
wrong (a bad input, a corrupt cache or checkpoint, a lock held, a full disk); **130** when
interrupted (Ctrl-C).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import typer

from ftgn.cli.terminal import print_error
from ftgn.errors import ConfigError, FtgnError

P = ParamSpec("P")


R = TypeVar("R")


INTERRUPTED_EXIT_CODE = 130
"""128 + SIGINT, what a shell reports for a program stopped by Ctrl-C."""


def os_error_message(exc: OSError) -> str:
    """``<file>: <reason>`` of an operating-system error (a full disk, a permission denied)."""
    reason = exc.strerror or str(exc)
    name = exc.filename if exc.filename is not None else None
    return f"{name}: {reason}" if name is not None else reason


def cli_errors(fn: Callable[P, R]) -> Callable[P, R]:
    """Run a command body: a toolkit error becomes ``error: <message>`` and its exit code, an
    operating-system error (disk full, permission denied) one line and exit 1, Ctrl-C one line
    and exit 130; none of them shows a traceback."""

    options = set(inspect.signature(fn).parameters)

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return fn(*args, **kwargs)
        except FtgnError as exc:
            print_error(option_message(exc, options))
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            print_error("interrupted")
            raise typer.Exit(INTERRUPTED_EXIT_CODE) from None
        except BrokenPipeError:
            raise  # stdout closed by a pager or `head`: Typer exits quietly
        except OSError as exc:
            print_error(os_error_message(exc))
            raise typer.Exit(1) from None

    return wrapper


def option_message(exc: FtgnError, options: set[str]) -> str:
    """The error's line, a usage error about one of the command's own options naming it as
    typed (``--scene: ...``, not ``field 'scene': ...``)."""
    name = (exc.field or "").replace("-", "_")
    if isinstance(exc, ConfigError) and name in options and exc.row is None:
        where = f"{exc.path}: " if exc.path is not None else ""
        return f"{where}--{name.replace('_', '-')}: {exc.reason}"
    return str(exc)
