"""The ``versions --tree`` picture: versions with the views made from them (not a command)."""

from __future__ import annotations

from rich.tree import Tree

from ftgn.pipeline.cache.summary.lineage import VersionInfo


def _label(info: VersionInfo) -> str:
    scenes = ", ".join(f"{s} {n:,}" for s, n in info.scenes.items())
    when = info.modified.strftime("%Y-%m-%d %H:%M") if info.modified else "?"
    size = f"{info.bytes / 1e6:,.1f} MB"
    if info.kind == "view":
        size = f"{info.bytes / 1e3:,.1f} kB, reads {info.reads_bytes / 1e6:,.1f} MB of shards"
    star = " [bold]*LATEST[/]" if info.latest else ""
    notes = [f"also of {', '.join(info.also_of)}"] if info.also_of else []
    notes += [f"[red]parent {p.name} {p.status}[/]" for p in info.parents if p.status != "ok"]
    extra = f"  ({'; '.join(notes)})" if notes else ""
    return (f"[bold]{info.name}[/]{star} {info.kind} {info.version_id[:16]}  {scenes}  {size}  "
            f"{when}{extra}")  # fmt: skip


def version_tree_view(title: str, tops: list[VersionInfo]) -> Tree:
    tree = Tree(title)

    def add(node: Tree, info: VersionInfo) -> None:
        branch = node.add(_label(info))
        for child in info.children:
            add(branch, child)

    for info in tops:
        add(tree, info)
    return tree
