"""``ftgn-prep render``: draw one cached scene (optionally an augmentation variant) to a PNG."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import CacheToRead, Radius, WholeScene, cache_option, cache_to_read
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.pipeline.cache.read.split_reader import CacheSplit, open_cache, open_manifest
from ftgn.pipeline.cache.store.backends import StoreLike


def find_scene(root: StoreLike, scene: str, split: str | None) -> tuple[CacheSplit, int]:
    """A scene id (searched in ``split``, else val first, then the other splits); failing that,
    an integer is an index into ``split`` (default val, else the first split)."""
    version, manifest = open_manifest(root)
    names = sorted(manifest["splits"], key=lambda s: (s != "val", s))
    if split is not None and split not in names:
        raise ConfigError(f"no split {split!r}; this version has {names}", field="split")
    for name in [split] if split else names:
        cache = open_cache(version, name)
        try:
            return cache, cache.index_of(scene)
        except KeyError:
            continue
    if scene.isdigit():
        cache = open_cache(version, split or names[0])
        if int(scene) < len(cache):
            return cache, int(scene)
    where = f"split {split!r}" if split else f"splits {names}"
    raise ConfigError(
        f"no scene with id {scene!r} (nor index, if a number) in {where}", field="scene"
    )


@cli_errors
def render(
    scene: Annotated[str, typer.Option(help="Scene id, or an index into --split.")],
    cache: CacheToRead = None,
    out: Annotated[
        Path | None, typer.Option(help="PNG to write.", show_default="scene-<id>.png")
    ] = None,
    t: Annotated[
        int | None,
        typer.Option(
            "--t",
            min=0,
            help="Observed frame whose temporal edges are drawn.",
            show_default="the last",
        ),
    ] = None,
    variant: Annotated[
        int | None,
        typer.Option(min=0, help="Draw cached augmentation variant K.", show_default="none"),
    ] = None,
    split: Annotated[
        str | None, typer.Option(help="Split to look in.", show_default="val first, then all")
    ] = None,
    radius: Radius = None,
    whole_scene: WholeScene = False,
) -> None:
    """Draw lanes, agents, the AGENT's future and the edges at frame t of one cached scene,
    framed on the AGENT."""
    from ftgn.pipeline.render import render_scene

    command = "ftgn-prep render"
    location = cache_to_read(cache_option(cache, command))
    data, i = find_scene(location, scene, split)
    record = data.scene(i)
    params = None
    if variant is not None:
        if not 0 <= variant < data.num_variants:
            raise ConfigError(
                f"variant {variant}; this cache has {data.num_variants} cached variants "
                "(build-cache --augment-variants)",
                field="variant",
            )
        params = data.augmentation(i, variant)
    suffix = "" if variant is None else f"-v{variant}"
    path = render_scene(
        record, out or Path(f"scene-{record.scene_id}{suffix}.png"), t=t, augment=params,
        augment_min_vectors=data.config.augment.min_vectors_for_offset, radius=radius,
        whole_scene=whole_scene,
    )  # fmt: skip
    console.print(
        f"[green]wrote[/] {path} ({data.split} scene {i}, id {record.scene_id})", highlight=False
    )
