"""``ftgn-prep inspect``: one raw input (an AV1 CSV or an AV2 scenario parquet) → the scene
build-cache would store, summarized (and drawn)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich import box
from rich.table import Table

from ftgn.cli.exit_codes import cli_errors
from ftgn.cli.options import existing_file, existing_folder
from ftgn.cli.terminal import console
from ftgn.errors import ConfigError
from ftgn.pipeline.cache.store.shard_layout import scene_columns
from ftgn.pipeline.cache.summary.stats import shard_scene_values
from ftgn.pipeline.format_registry import format_of_input
from ftgn.pipeline.inputs import SPLITS
from ftgn.pipeline.records import AgentKind, RawSequence, SceneRecord

SPLIT_OF_DIR = {"train": "train", "val": "val", "test_obs": "test", "test": "test"}


def detect_split(file: Path) -> str:
    """The split named by the nearest parent folder (train / val / test_obs), else ``val``."""
    for parent in file.resolve().parents:
        if parent.name in SPLIT_OF_DIR:
            return SPLIT_OF_DIR[parent.name]
    return "val"


def scene_summary(scene: SceneRecord) -> dict[str, float]:
    """Per-scene numbers exactly as ``stats`` computes them (one-scene shard columns, no
    augmentation variants)."""
    no_scale = np.zeros((1, 0), np.float32)
    no_offset = np.zeros((scene.num_nodes, 0, 2), np.float32)
    cols = scene_columns(
        [scene], no_scale, no_offset, obs_steps=scene.obs_time_s.shape[0],
        future_steps=scene.future_xy.shape[0],
    )  # fmt: skip
    return {
        name: float(v[0]) if v.size else float("nan")
        for name, v in shard_scene_values(cols).items()
    }


def edge_table(scene: SceneRecord) -> Table:
    table = Table(title="temporal edges per observed frame", box=box.SIMPLE_HEAD, padding=(0, 1))
    for col in ("t", "time (s)", "agents", "edges", "agent–agent", "agent–lane"):
        table.add_column(col, justify="right")
    a = scene.num_agents
    for t in range(scene.obs_time_s.shape[0]):
        src, dst = scene.edges_at(t)
        lane = int((dst >= a).sum())
        table.add_row(
            str(t), f"{scene.obs_time_s[t]:.1f}", str(int((scene.agent_frame == t).sum())),
            str(src.size), str(src.size - lane), str(lane),
        )  # fmt: skip
    return table


def read_input(file: Path, split: str, maps: Path | None) -> tuple[RawSequence, SceneRecord]:
    """One input through its format's two stages, as build-cache reads it: the file is read and
    validated before its maps are looked for (``maps``, else a ``map_files`` folder above an AV1
    CSV; an AV2 scenario's own map lies next to it), and every input error names the file."""
    fmt = format_of_input(file)
    config = fmt.default_scene_config()
    raw = fmt.read_raw(file, split, config)
    scene = fmt.build_scene(raw, file, split, config, fmt.maps_for_input(file, maps))
    return raw, scene


@cli_errors
def inspect(
    file: Annotated[
        Path,
        typer.Argument(help="One Argoverse 1 CSV or Argoverse 2 scenario_<id>.parquet."),
    ],
    maps: Annotated[
        Path | None,
        typer.Option(
            help="AV1: folder of vector maps.", show_default="a map_files folder above FILE"
        ),
    ] = None,
    split: Annotated[
        str | None,
        typer.Option(
            help="train, val or test.", show_default="from FILE's parent folders, else val"
        ),
    ] = None,
    png: Annotated[
        Path | None, typer.Option(help="Also draw the scene to this PNG.", show_default="none")
    ] = None,
    t: Annotated[
        int | None,
        typer.Option(
            "--t", min=0, help="Observed frame whose edges --png draws.", show_default="the last"
        ),
    ] = None,
) -> None:
    """Build one file's scene as build-cache would, and summarize it; a bad file exits non-zero
    with the reason the cache would quarantine it for."""
    existing_file(file, "input file")
    if maps is not None:
        existing_folder(maps, "map folder")
    if split is not None and split not in SPLITS:
        raise ConfigError(f"split {split!r}; expected one of {', '.join(SPLITS)}", field="split")
    split = split or detect_split(file)
    raw, scene = read_input(file, split, maps)
    kinds = np.bincount(scene.agent_kind.astype(np.int64), minlength=3)
    values = scene_summary(scene)
    info = Table.grid(padding=(0, 2))
    info.add_column(style="bold")
    info.add_column()
    rows = [
        ("sequence", f"{scene.scene_id}  ({file})"),
        ("city / split", f"{scene.city} / {split}"),
        ("tracks", f"{len(raw.track_ids)} in the file"),
        ("kept agents", f"{scene.num_agents} (AGENT {kinds[AgentKind.AGENT]}, AV {kinds[AgentKind.AV]}, "
                        f"OTHERS {kinds[AgentKind.OTHERS]}; ≥ 2 observed points)"),
        ("lanes", f"{scene.num_lanes} ({int((scene.lane_intersection > 0).sum())} in intersections)"),
        ("vectors", f"{int(values['vectors'])} ({int(np.diff(scene.agent_offsets).sum()) - scene.num_agents} agent, "
                    f"{int(np.diff(scene.lane_offsets).sum()) - scene.num_lanes} lane)"),
        ("edges", f"{scene.num_edges} over {scene.obs_time_s.shape[0]} observed frames"),
        ("AGENT speed", f"{values['agent_speed_mps']:.2f} m/s at the last observed step"),
    ]  # fmt: skip
    if scene.future_xy.shape[0]:
        rows.append(
            (
                "AGENT future",
                f"{values['future_displacement_m']:.1f} m in {scene.future_xy.shape[0]} steps",
            )
        )
    for k, v in rows:
        info.add_row(k, v)
    console.print(info, highlight=False)
    console.print(edge_table(scene))
    if png is not None:
        from ftgn.pipeline.render import render_scene

        out = render_scene(scene, png, t=t)
        console.print(f"[green]wrote[/] {out}", highlight=False)
