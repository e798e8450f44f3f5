"""``ftgn-prep render``: draw one cached scene (optionally an augmentation variant) to a PNG."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ftgn.cli.common import cli_errors, console
from ftgn.errors import CacheError, ConfigError
from ftgn.pipeline.cache.reader import CacheSplit, open_cache, open_manifest
from ftgn.pipeline.cache.store import StoreLike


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
    raise CacheError(
        f"no scene with id {scene!r} (nor index, if a number) in {where}", path=version.where()
    )


@cli_errors
def render(
    root: Annotated[
        str, typer.Argument(help="Cache root or version folder: a path or a URL (s3://, ...).")
    ],
    scene: Annotated[str, typer.Option(help="Scene id, or an index into --split.")],
    out: Annotated[
        Path | None, typer.Option(help="PNG to write (default: scene-<id>.png).")
    ] = None,
    t: Annotated[
        int | None,
        typer.Option(
            "--t", help="Observed frame whose temporal edges are drawn (default: the last)."
        ),
    ] = None,
    variant: Annotated[int | None, typer.Option(help="Draw cached augmentation variant K.")] = None,
    split: Annotated[
        str | None, typer.Option(help="Split to look in (default: val first, then all).")
    ] = None,
) -> None:
    """Draw lanes, agents, the AGENT's future and the edges at frame t of one cached scene."""
    from ftgn.pipeline.render import render_scene

    cache, i = find_scene(root, scene, split)
    record = cache.scene(i)
    params = None
    if variant is not None:
        if not 0 <= variant < cache.num_variants:
            raise ConfigError(
                f"variant {variant}; this cache has {cache.num_variants} cached variants "
                "(build-cache --augment-variants)",
                field="variant",
            )
        params = cache.augmentation(i, variant)
    suffix = "" if variant is None else f"-v{variant}"
    path = render_scene(
        record, out or Path(f"scene-{record.scene_id}{suffix}.png"), t=t, augment=params,
        augment_min_vectors=cache.config.augment.min_vectors_for_offset,
    )  # fmt: skip
    console.print(
        f"[green]wrote[/] {path} ({cache.split} scene {i}, id {record.scene_id})", highlight=False
    )
