"""``ftgn-prep``: raw Argoverse data → verified, versioned Zarr shard caches.

Each command's module is imported when the command runs: ``ftgn-prep --help`` loads none of
them (nor polars, zarr or pyarrow).
"""

from __future__ import annotations

from ftgn.cli.app import LazyCommand, make_app


def _command(module: str, function: str, summary: str) -> LazyCommand:
    return LazyCommand(f"ftgn.cli.prep.{module}", function, summary)


COMMANDS = {
    "synth": _command("synth", "synth", "Write synthetic Argoverse 1 forecasting CSVs and vector maps (or Argoverse 2 scenarios)."),
    "build-cache": _command("build_cache", "build_cache", "Build (or resume) the cache version defined by the inputs and config."),
    "inspect": _command("inspect", "inspect", "Build one file's scene as build-cache would, and summarize it."),
    "stats": _command("stats", "stats", "Scenes per split and city, per-scene sizes, AGENT speed and displacement, quarantine."),
    "verify": _command("verify", "verify", "Check the manifest, every shard's checksums, decoding and offsets."),
    "render": _command("render", "render", "Draw lanes, agents, the AGENT's future and the edges at frame t of one cached scene."),
    "versions": _command("versions", "versions", "List every complete version under the cache root (the LATEST one marked *)."),
    "index": _command("index", "index", "Write the version's scene index (index.parquet) and record it in the manifest."),
    "view": _command("view", "view", "Make a view."),
    "explore": _command("explore", "explore", "Write one cached scene as a self-contained HTML page to play in a browser."),
    "diff": _command("diff", "diff", "Config fields, schema and code versions, inputs added / removed / changed (by hash) and scenes added / removed."),
}  # fmt: skip
"""Each command, where it lives and the line ``ftgn-prep --help`` lists (the start of its
docstring; a test holds them equal)."""

app = make_app(
    "ftgn-prep",
    "Build, inspect and verify ftgn's Zarr shard caches of Argoverse forecasting data.",
    lazy=COMMANDS,
)


def main() -> None:
    app()
