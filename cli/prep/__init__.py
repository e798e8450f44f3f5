"""``ftgn-prep``: raw Argoverse data → verified, versioned Zarr shard caches."""

from __future__ import annotations

import typer

from ftgn.cli.prep import (
    build_cache,
    diff,
    index,
    inspect,
    render,
    stats,
    synth,
    verify,
    versions,
    view,
)

app = typer.Typer(
    name="ftgn-prep",
    help="Build, inspect and verify ftgn's Zarr shard caches of Argoverse forecasting data.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.command("synth")(synth.synth)
app.command("build-cache")(build_cache.build_cache)
app.command("inspect")(inspect.inspect)
app.command("stats")(stats.stats)
app.command("verify")(verify.verify)
app.command("render")(render.render)
app.command("versions")(versions.versions)
app.command("index")(index.index)
app.command("view")(view.view)
app.command("diff")(diff.diff)


def main() -> None:
    app()
