"""The Typer app of each tool: commands loaded lazily (``ftgn --help`` imports no torch), usage
errors as one line, plain help on a narrow terminal, ``--version``."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar

import typer
from typer.core import TyperCommand, TyperGroup

from ftgn.cli.exit_codes import INTERRUPTED_EXIT_CODE
from ftgn.cli.terminal import console, print_error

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
