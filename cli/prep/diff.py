"""``ftgn-prep diff``: what differs between two versions or views of a cache root."""

from __future__ import annotations

import json
from typing import Annotated, Any

import typer
from rich.table import Table

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import cache_to_read
from ftgn.cli.terminal import console
from ftgn.pipeline.cache.summary.lineage import diff_versions

SHOWN = 5
"""Files or scene ids listed per change in the tables (--json lists all)."""


def _some(items: list[str]) -> str:
    more = f" … (+{len(items) - SHOWN})" if len(items) > SHOWN else ""
    return ", ".join(items[:SHOWN]) + more


def render(d: dict[str, Any]) -> None:
    a, b = d["a"], d["b"]
    for side, who in (("A", a), ("B", b)):
        parents = f", of {', '.join(who['parents'])}" if who["parents"] else ""
        console.print(f"{side}: {who['name']} ({who['kind']}{parents}; id {who['version_id'][:16]})",
                      highlight=False)  # fmt: skip
    if d["same_version"]:
        console.print("[green]the same dataset version[/]")
    fields = Table(title="fields", title_justify="left")
    for col in ("field", "A", "B"):
        fields.add_column(col)
    for f in d["fields"]:
        fields.add_row(f["field"], json.dumps(f["a"]), json.dumps(f["b"]))
    console.print(fields if d["fields"] else "fields: no difference")
    changes = Table(title="inputs (by content hash)", title_justify="left")
    for col in ("what", "added", "removed", "changed"):
        changes.add_column(col)
    for what in ("maps", "inputs"):
        c = d[what]
        changes.add_row(
            what, *(f"{len(c[k])} {_some(c[k])}".strip() for k in ("added", "removed", "changed"))
        )
    console.print(changes)
    if d["inputs"]["without_hash"]:
        console.print(f"[yellow]{d['inputs']['without_hash']} inputs have no recorded hash[/] "
                      "(a version indexed without --raw): changes to them cannot be seen")  # fmt: skip
    scenes = Table(title="scenes per split", title_justify="left")
    for col in ("split", "A", "B", "added", "removed"):
        scenes.add_column(col, justify="left" if col in ("split", "added", "removed") else "right")
    for split, s in d["scenes"].items():
        scenes.add_row(split, str(s["a"]), str(s["b"]), f"{len(s['added'])} {_some(s['added'])}".strip(),
                       f"{len(s['removed'])} {_some(s['removed'])}".strip())  # fmt: skip
    console.print(scenes)


@cli_errors
def diff(
    a: Annotated[
        str, typer.Argument(help="A version or view name in the cache root (the old one).")
    ],
    b: Annotated[str, typer.Argument(help="Another version or view name (the new one).")],
    cache: Annotated[str, typer.Option(help="Cache root: a path or a URL (s3://, ...).")],
    json_out: Annotated[
        bool, typer.Option("--json", help="Print every difference as JSON.")
    ] = False,
) -> None:
    """Config fields, schema and code versions, inputs added / removed / changed (by hash) and
    scenes added / removed per split, from A to B."""
    result = diff_versions(cache_to_read(cache), a, b)
    if json_out:
        typer.echo(json.dumps(result, indent=1, sort_keys=True))
    else:
        render(result)
