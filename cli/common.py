"""What both command lines share: the Typer app factory, one console, every failure as one line
``error: ...`` with the exit code of the one rule, the old spellings of renamed options, the
checks of the paths a command is given, and progress output that works off a terminal.

Exit codes (both tools): **2** when the command line or a config is wrong (a bad option value, a
path that does not exist or is not the kind of thing asked for); **1** when the data or the
environment is wrong (a bad input, a corrupt cache or checkpoint, a lock held, a full disk);
**130** when interrupted (Ctrl-C).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, ClassVar, ParamSpec, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from typer.core import TyperCommand, TyperGroup

from ftgn.errors import ConfigError, FtgnError
from ftgn.pipeline.cache.store import is_remote, local_path

console = Console()
err_console = Console(stderr=True)

P = ParamSpec("P")
R = TypeVar("R")

INTERRUPTED_EXIT_CODE = 130
"""128 + SIGINT, what a shell reports for a program stopped by Ctrl-C."""


def print_error(message: str) -> None:
    """The one line of a failure, on stderr, never wrapped."""
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)


def print_warning(message: str) -> None:
    err_console.print(f"[yellow]warning:[/] {escape(message)}", highlight=False, soft_wrap=True)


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


try:  # Typer >= 0.22 runs on its own copy of Click; older ones on the click package
    from typer._click import exceptions as click_exceptions
except ImportError:  # pragma: no cover - depends on the installed Typer
    from click import exceptions as click_exceptions  # type: ignore[no-redef]


def usage_message(exc: click_exceptions.ClickException) -> str:
    """Click's usage error as one line: the message, then where the help is."""
    message = exc.format_message().strip().rstrip(".")
    if message[:1].isupper() and message[1:2].islower():
        message = message[0].lower() + message[1:]
    ctx = getattr(exc, "ctx", None)  # a UsageError's; a plain ClickException has none
    path = getattr(ctx, "command_path", None)
    return f"{message} (see '{path} --help')" if path else message


class FtgnGroup(TyperGroup):
    """A Typer group whose usage errors (a missing option, a value out of range, an unknown
    command) are one line ``error: ...`` and exit 2, as every other failure is one line."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        windows_expand_args: bool = True,
        **extra: Any,
    ) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, windows_expand_args, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, False, windows_expand_args, **extra)
        except KeyboardInterrupt:
            print_error("interrupted")
            sys.exit(INTERRUPTED_EXIT_CODE)
        except click_exceptions.NoArgsIsHelpError as exc:  # the help was printed: `ftgn` alone
            sys.exit(exc.exit_code)
        except click_exceptions.ClickException as exc:
            print_error(usage_message(exc))
            sys.exit(exc.exit_code)
        except typer.Abort:
            print_error("interrupted")
            sys.exit(INTERRUPTED_EXIT_CODE)
        sys.exit(rv if isinstance(rv, int) else 0)


NARROW_HELP = 100
"""Below this many terminal columns a command's help is Click's plain two-column list (full flag
names, the text beside or under them) instead of Rich's boxed table, whose flag, metavar and
default columns left the text 17 characters at 80 columns."""


class FtgnCommand(TyperCommand):
    """A command whose help is plain on a narrow terminal."""

    def format_help(self, ctx: Any, formatter: Any) -> None:
        if console.width < NARROW_HELP:
            formatter.width = console.width
            super(TyperCommand, self).format_help(ctx, formatter)  # Click's own
            return
        super().format_help(ctx, formatter)


@dataclass(frozen=True)
class LazyCommand:
    """A command whose module is imported only when the command runs (or its own help shows):
    ``ftgn --help`` then imports no torch. ``summary`` is the line the tool's help lists
    (tests/test_cli_conventions.py holds it to the function's docstring)."""

    module: str
    function: str
    summary: str
    prepare: Callable[[], object] | None = None
    """Run before the module is imported (``ftgn``: the OpenMP defaults, before torch loads)."""

    def load(self) -> Callable[..., Any]:
        if self.prepare is not None:
            self.prepare()
        fn: Callable[..., Any] = getattr(importlib.import_module(self.module), self.function)
        return fn


class LazyGroup(FtgnGroup):
    """A group of :class:`LazyCommand` s: listed from their summaries, built on first use."""

    lazy: ClassVar[dict[str, LazyCommand]] = {}
    _listing = False

    @property  # type: ignore[override]
    def commands(self) -> dict[str, Any]:
        """Every command, each built (for code that walks them all: the tests)."""
        for name in self.lazy:
            self._build(name)
        return self._commands

    @commands.setter
    def commands(self, value: dict[str, Any]) -> None:
        self._commands = dict(value)

    def list_commands(self, ctx: Any) -> list[str]:
        return [*self._commands, *(n for n in self.lazy if n not in self._commands)]

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        if cmd_name in self._commands or cmd_name not in self.lazy:
            return self._commands.get(cmd_name)
        if self._listing:  # the tool's own help: the summary, no import
            return TyperCommand(cmd_name, help=self.lazy[cmd_name].summary)
        return self._build(cmd_name)

    def _build(self, name: str) -> Any:
        if name not in self._commands:
            sub = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
            sub.command(name, cls=FtgnCommand)(self.lazy[name].load())
            self._commands[name] = typer.main.get_command(sub)
        return self._commands[name]

    def format_help(self, ctx: Any, formatter: Any) -> None:
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False


def command_functions(app: typer.Typer) -> dict[str, Callable[..., Any]]:
    """``name → function`` of every command of ``app``, lazy ones imported."""
    out = {str(info.name): info.callback for info in app.registered_commands
           if info.callback is not None}  # fmt: skip
    lazy: dict[str, LazyCommand] = getattr(app.info.cls, "lazy", {})
    return {**out, **{name: spec.load() for name, spec in lazy.items()}}


def add_commands(app: typer.Typer, commands: dict[str, Callable[..., Any]]) -> None:
    """Register ``name → function`` as :class:`FtgnCommand` commands of ``app``."""
    for name, fn in commands.items():
        app.command(name, cls=FtgnCommand)(fn)


def make_app(name: str, help: str, lazy: dict[str, LazyCommand] | None = None) -> typer.Typer:
    """The one app factory of ``ftgn`` and ``ftgn-prep`` (commands: ``lazy``, or
    :func:`add_commands`), with ``--version``."""
    group = FtgnGroup if lazy is None else type("Lazy" + FtgnGroup.__name__, (LazyGroup,),
                                                {"lazy": dict(lazy)})  # fmt: skip
    app = typer.Typer(
        name=name,
        help=help,
        cls=group,
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
    )

    @app.callback(help=help)
    def root(
        version: Annotated[
            bool,
            typer.Option("--version", help="Print the version and exit.", is_eager=True,
                         callback=_print_version),
        ] = False,
    ) -> None:  # fmt: skip
        del version

    return app


def _print_version(ctx: typer.Context, value: bool) -> None:
    """``--version``: ``<tool> <version>``, then exit 0."""
    if value:
        from ftgn import __version__

        typer.echo(f"{ctx.find_root().info_name} {__version__}")
        raise typer.Exit(0)


CacheToRead = Annotated[
    str | None,
    typer.Option(
        "--cache",
        metavar="ROOT",
        help="Cache root or version folder: a path or a URL (s3://, gs://, ...). Required.",
        show_default=False,
    ),
]
"""``--cache ROOT`` of the commands that read a cache."""


def cache_option(cache: str | None, command: str) -> str:
    """``--cache ROOT``, which these commands require (a usage error naming the command)."""
    if cache is None:
        raise ConfigError(f"missing option '--cache' (see '{command} --help')")
    return cache


# ----------------------------------------------------------------------------- path checks

CACHE_ENTRIES = ("manifest.json", "LATEST", ".lock")


def holds_cache(folder: Path) -> bool:
    """Whether a local folder is a cache version (a manifest) or a cache root (LATEST, a lock, or
    a ``v-<id>`` version folder), complete or not."""
    if any((folder / name).exists() for name in CACHE_ENTRIES):
        return True
    return any(p.name.startswith("v-") and p.is_dir() for p in folder.iterdir())


def cache_to_read(location: str) -> str:
    """A local cache to read must exist and be a cache (a URL is checked when it is read): a
    missing path, a file, or a folder that holds no cache (a raw release, an empty folder) is a
    usage error, exit 2."""
    if is_remote(location):
        return location
    path = local_path(location)
    if not path.exists():
        raise ConfigError("cache not found", path=path)
    if not path.is_dir():
        raise ConfigError("is a file; expected a cache root or version folder", path=path)
    if not holds_cache(path):
        raise ConfigError(
            "not an ftgn cache (no manifest.json, no LATEST, no v-<id> version folder); "
            "build one with `ftgn-prep build-cache RAW --cache ROOT`",
            path=path,
        )
    return location


def cache_to_build(location: str) -> Path:
    """A cache root to build into: new, empty, or a cache root already (then the build resumes
    or adds a version); a file, a version folder or a folder of other files is refused."""
    path = local_path(location)
    if not path.exists():
        return path
    if not path.is_dir():
        raise ConfigError("is a file; expected a folder for the cache root", path=path)
    if (path / "manifest.json").exists():
        raise ConfigError("is a cache version folder; build into its cache root", path=path)
    if any(path.iterdir()) and not holds_cache(path):
        raise ConfigError(
            "holds other files and no cache; build into a new or empty folder", path=path
        )
    return path


def existing_folder(path: Path, what: str) -> Path:
    """A folder that must be there: missing or a file is a usage error (exit 2)."""
    if not path.exists():
        raise ConfigError(f"{what} not found", path=path)
    if not path.is_dir():
        raise ConfigError(f"is a file; expected the {what}", path=path)
    return path


def existing_file(path: Path, what: str) -> Path:
    """A file that must be there: missing or a folder is a usage error (exit 2)."""
    if not path.exists():
        raise ConfigError(f"{what} not found", path=path)
    if path.is_dir():
        raise ConfigError(f"is a folder; expected the {what}", path=path)
    return path


# ----------------------------------------------------------------------------- progress

PLAIN_LOG_INTERVAL_S = 30.0
"""Off a terminal (nohup, a batch scheduler, CI), a plain progress line at most this often."""


def interactive(out: Console) -> bool:
    """Rich bars on a terminal; plain log lines anywhere else (a redraw is no use in a log)."""
    return out.is_terminal


def clock(seconds: float) -> str:
    """``H:MM:SS`` of a duration."""
    s = max(round(seconds), 0)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class PlainLog:
    """Plain progress lines for a log file: at most one per :data:`PLAIN_LOG_INTERVAL_S`
    (read when the log starts), the last one always; each names the work done, the rate and
    the ETA, measured from the start of this log."""

    def __init__(self, out: Console, total: int, done: int = 0, unit: str = "steps") -> None:
        self.out = out
        self.total = total
        self.unit = unit
        self.start_done = done
        self.interval_s = PLAIN_LOG_INTERVAL_S
        self.t0 = time.perf_counter()
        self.last_print: float | None = None

    def due(self, done: int) -> bool:
        now = time.perf_counter()
        if done >= self.total or self.last_print is None:
            return True
        return now - self.last_print >= self.interval_s

    def eta(self, done: int) -> str:
        """The remaining time at the rate of this log so far; ``?`` before any progress."""
        if done >= self.total:
            return clock(0.0)
        gained = done - self.start_done
        if gained <= 0:
            return "?"
        elapsed = time.perf_counter() - self.t0
        return clock(elapsed / gained * max(self.total - done, 0))

    def skip(self, count: int) -> None:
        """``count`` units done without work (a resumed build's reused shards): they count as
        done but not toward the rate, so the ETA is not the reused part's near-zero time."""
        self.start_done += count

    def line(self, done: int, *parts: str) -> None:
        """Print ``<unit> done/total (p%) | parts | ETA`` when due."""
        if not self.due(done):
            return
        self.last_print = time.perf_counter()
        pct = 100.0 * done / max(self.total, 1)
        text = " | ".join([f"{self.unit} {done}/{self.total} ({pct:.0f}%)", *parts,
                           f"ETA {self.eta(done)}"])  # fmt: skip
        self.out.print(text, highlight=False, soft_wrap=True, markup=False)


Radius = Annotated[
    float | None,
    typer.Option(min=1.0, help="Draw a square of this many metres around the AGENT's last "
                 "observed point.", show_default="framed on the AGENT's track and predictions"),
]  # fmt: skip
"""``render``'s framing (both tools)."""
WholeScene = Annotated[
    bool, typer.Option("--whole-scene", help="Frame every agent of the scene instead.")
]
