"""``ftgn-prep``: raw Argoverse data → verified, versioned Zarr shard caches."""

from __future__ import annotations

from ftgn.cli.common import add_commands, make_app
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

app = make_app(
    "ftgn-prep",
    "Build, inspect and verify ftgn's Zarr shard caches of Argoverse forecasting data.",
)
add_commands(
    app,
    {
        "synth": synth.synth,
        "build-cache": build_cache.build_cache,
        "inspect": inspect.inspect,
        "stats": stats.stats,
        "verify": verify.verify,
        "render": render.render,
        "versions": versions.versions,
        "index": index.index,
        "view": view.view,
        "diff": diff.diff,
    },
)


def main() -> None:
    app()
