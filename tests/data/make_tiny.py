"""Regenerate ``av1_tiny/``: a hand-laid two-road map and three short sequences (see README.md).

Run from this folder: ``python make_tiny.py``. Output is deterministic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

OUT = Path(__file__).parent / "av1_tiny"


def lane_way(lane_id: int, refs: list[int], pred: int | None, succ: int | None, turn: str = "NONE",
             inter: bool = False, tc: bool = False) -> str:  # fmt: skip
    lines = [f'  <way lane_id="{lane_id}">']
    lines += [
        f'    <tag k="has_traffic_control" v="{tc}" />',
        f'    <tag k="turn_direction" v="{turn}" />',
        f'    <tag k="is_intersection" v="{inter}" />',
        '    <tag k="l_neighbor_id" v="None" />',
        '    <tag k="r_neighbor_id" v="None" />',
    ]
    lines += [f'    <nd ref="{r}" />' for r in refs]
    if pred is not None:
        lines.append(f'    <tag k="predecessor" v="{pred}" />')
    if succ is not None:
        lines.append(f'    <tag k="successor" v="{succ}" />')
    lines.append("  </way>")
    return "\n".join(lines)


def main() -> None:
    nodes, ways, nid = [], [], 0
    # Two parallel eastbound lanes along y = 1200 and y = 1203.8, 6 segments of 10 points each.
    for row, y in enumerate((1200.0, 1203.8)):
        for seg in range(6):
            refs = []
            for i in range(10):
                x = 3000.0 + seg * 27.0 + i * 3.0
                nodes.append(f'  <node id="{nid}" x="{x:.4f}" y="{y + 0.02 * i:.4f}" />')
                refs.append(nid)
                nid += 1
            lid = 9600000 + 100 * row + seg
            pred = lid - 1 if seg > 0 else None
            succ = lid + 1 if seg < 5 else None
            ways.append(lane_way(lid, refs, pred, succ, inter=seg == 3, tc=seg == 3))
    # A right turn lane leaving the lower road at segment 3 (4 points).
    refs = []
    for x, y in [(3081.0, 1200.0), (3086.0, 1197.0), (3088.0, 1192.0), (3088.5, 1186.0)]:
        nodes.append(f'  <node id="{nid}" x="{x:.4f}" y="{y:.4f}" />')
        refs.append(nid)
        nid += 1
    ways.append(lane_way(9600900, refs, 9600002, None, turn="RIGHT", inter=True, tc=True))
    maps = OUT / "map_files"
    maps.mkdir(parents=True, exist_ok=True)
    (maps / "pruned_argoverse_MIA_10316_vector_map.xml").write_text(
        '<?xml version="1.0" encoding="UTF-8"?>\n<ArgoverseVectorMap>\n'
        + "\n".join(nodes) + "\n" + "\n".join(ways) + "\n</ArgoverseVectorMap>\n"
    )  # fmt: skip

    rng = np.random.default_rng(7)
    specs = [("train", 101, 50), ("train", 102, 50), ("test_obs", 201, 20)]
    for split, seq, steps in specs:
        rows = ["TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME"]
        t0 = 315968386.52 + seq
        v_agent = 6.0 + rng.uniform(-1, 1)
        for t in range(steps):
            ts = t0 + 0.1 * t + rng.normal(0, 0.002)
            tracks = [
                ("00000000-0000-0000-0000-000000000101", "AGENT", 3020 + v_agent * 0.1 * t, 1203.8),
                ("00000000-0000-0000-0000-000000000000", "AV", 3010 + 7.0 * 0.1 * t, 1200.0),
            ]
            if 4 <= t < 31:
                tracks.append(
                    ("00000000-0000-0000-0000-000000000733", "OTHERS", 3110 - 2.0 * 0.1 * t, 1200.3)
                )
            if t in (10, 11):
                tracks.append(("00000000-0000-0000-0000-000000000977", "OTHERS", 3050.0, 1230.0))
            if t == 3:
                tracks.append(("00000000-0000-0000-0000-000000000555", "OTHERS", 3040.0, 1210.0))
            for tid, kind, x, y in tracks:
                x += rng.normal(0, 0.05)
                y += rng.normal(0, 0.05)
                rows.append(f"{ts:.7f},{tid},{kind},{x:.4f},{y:.4f},MIA")
        folder = OUT / split / "data"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"{seq}.csv").write_text("\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
