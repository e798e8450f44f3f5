"""``index.html`` from the report dict: one self-contained page (inline CSS and a few lines of
vanilla JS to sort tables; the gallery's PNGs sit beside it), nothing fetched from anywhere."""

from __future__ import annotations

from collections.abc import Mapping
from html import escape
from typing import Any

from ftgn.modeling.report.failures import FAILURE_KINDS, HIT_LABEL

LABELS = {"minADE": "minADE₆", "minFDE": "minFDE₆", "MR": "MR₆", "brier-minFDE": "brier-minFDE₆"}

STYLE = """
body{font:14px/1.4 system-ui,sans-serif;margin:1.5em;color:#222;max-width:1800px}
h1{font-size:1.5em}h2{margin-top:1.6em;border-bottom:1px solid #ccc}h3{margin:1.2em 0 .2em}
table{border-collapse:collapse;margin:.4em 0}td,th{padding:2px 8px;border-bottom:1px solid #e4e4e4}
th{background:#f3f3f3;cursor:pointer;user-select:none;white-space:nowrap}
th.sorted-asc::after{content:" ▲"}th.sorted-desc::after{content:" ▼"}
td.n{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
th.group{cursor:default;text-align:center;border-left:2px solid #ccc}
td.better{color:#1a7f37}td.worse{color:#b42318}
.def{color:#555;font-size:.92em;margin:0}
.gallery{display:grid;grid-template-columns:repeat(auto-fill,minmax(360px,1fr));gap:12px}
figure{margin:0;border:1px solid #ddd;padding:6px;background:#fafafa}
figure img{width:100%;height:auto;display:block}figcaption{font-size:.9em}
code{background:#f3f3f3;padding:0 3px}
"""

SCRIPT = """
document.querySelectorAll('table.sortable').forEach(function (table) {
  table.querySelectorAll('th[data-col]').forEach(function (th) {
    var col = parseInt(th.getAttribute('data-col'), 10);
    th.addEventListener('click', function () {
      var body = table.tBodies[0], rows = Array.from(body.rows);
      var asc = !th.classList.contains('sorted-asc');
      table.querySelectorAll('th').forEach(function (h) {
        h.classList.remove('sorted-asc', 'sorted-desc'); });
      th.classList.add(asc ? 'sorted-asc' : 'sorted-desc');
      function key(r) { var c = r.cells[col], v = c.getAttribute('data-v');
        return v === null ? c.textContent : parseFloat(v); }
      rows.sort(function (a, b) { var x = key(a), y = key(b);
        var d = (typeof x === 'number' && typeof y === 'number') ? x - y
          : String(x).localeCompare(String(y));
        return asc ? d : -d; });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def num(x: float | None, cls: str = "n", interval: Mapping[str, float] | None = None,
        signed: bool = False) -> str:  # fmt: skip
    """A numeric cell, signed for a difference, with its "[low, high]" interval when given; its
    ``data-v`` sorts (a missing value sorts as +inf)."""
    if x is None:
        return f'<td class="{cls}" data-v="Infinity">—</td>'
    text = f"{x:+.3f}" if signed else f"{x:.3f}"
    if interval is not None:
        text += f" <small>[{interval['low']:+.3f}, {interval['high']:+.3f}]</small>"
    return f'<td class="{cls}" data-v="{x!r}">{text}</td>'


def columns(data: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """(short header, model, metric) per metric column, grouped by metric: each model's, the
    difference, the baseline."""
    models, base, cols = data["models"], data["baseline"], []
    short = {m: chr(ord("A") + i) for i, m in enumerate(models)}
    for k in data["shown_metrics"]:
        for m in models:
            cols.append((short[m], m, k))
        if data["compare"]:
            cols.append(("B−A", "difference", k))
        cols.append(("CV", base, k))
    return cols


def sort_head(col: int, text: str, name: str, extra: str = "") -> str:
    """A header cell that sorts its column on a click; ``data-name`` is its full name."""
    return f'<th data-col="{col}" data-name="{escape(name)}"{extra}>{escape(text)}</th>'


def metric_table(data: Mapping[str, Any], rows: list[dict[str, Any]], first: str) -> str:
    cols = columns(data)
    per = len(cols) // len(data["shown_metrics"])
    top = sort_head(0, first, first, ' rowspan="2"') + sort_head(1, "scenes", "scenes",
                                                                 ' rowspan="2"')  # fmt: skip
    top += "".join(f'<th class="group" colspan="{per}">{escape(LABELS[k])}</th>'
                   for k in data["shown_metrics"])  # fmt: skip
    sub = "".join(sort_head(2 + i, h, f"{LABELS[k]} {h}") for i, (h, _, k) in enumerate(cols))
    body = []
    for r in rows:
        cells = [f"<td>{escape(str(r['slice']))}</td>",
                 f'<td class="n" data-v="{r["scenes"]}">{r["scenes"]}</td>']  # fmt: skip
        for _, model, k in cols:
            if model == "difference":
                d, ci = r["difference"].get(k), r["difference_interval"].get(k)
                cls = "n" if d is None or d == 0 else ("n better" if d < 0 else "n worse")
                cells.append(num(d, cls, ci, signed=True))
            else:
                cells.append(num(r["models"][model].get(k)))
        body.append("<tr>" + "".join(cells) + "</tr>")
    return (f'<table class="sortable"><thead><tr>{top}</tr><tr>{sub}</tr></thead><tbody>'
            + "".join(body) + "</tbody></table>")  # fmt: skip


def failure_table(data: Mapping[str, Any]) -> str:
    counts, n = data["failures"]["counts"], data["scenes"]
    names = ["kind"] + [f"{m} {w}" for m in counts for w in ("scenes", "share")]
    head = "".join(sort_head(i, t, t) for i, t in enumerate(names))
    defs = data["definitions"]["failure_kinds"]
    body = []
    for kind in [*FAILURE_KINDS, HIT_LABEL]:
        cells = [f"<td>{escape(kind)}</td>"]
        for m in counts:
            c = counts[m][kind]
            cells.append(f'<td class="n" data-v="{c}">{c}</td>')
            cells.append(f'<td class="n" data-v="{c / n!r}">{100 * c / n:.1f} %</td>')
        body.append("<tr>" + "".join(cells) + "</tr>")
    items = "".join(f"<li><b>{escape(k)}</b>: {escape(defs[k])}</li>" for k in FAILURE_KINDS)
    with_ = data["failures"]["scenes_with"]
    note = ", ".join(f"{k}: {v} of {n} scenes" for k, v in with_.items())
    return (f'<table class="sortable"><thead><tr>{head}</tr></thead><tbody>{"".join(body)}'
            f"</tbody></table><p class='def'>Ground truths with the property, failed or not: "
            f"{escape(note)}.</p><ol class='def'>{items}</ol>")  # fmt: skip


def gallery(data: Mapping[str, Any]) -> str:
    cards = []
    for g in data["failures"]["worst"]:
        preds = ", ".join(
            f"{m} {p:.2f}" for m, p in zip(g["pred_maneuvers"], g["probabilities"], strict=False)
        )
        m = g["metrics"]
        cap = (f"#{g['rank']} <code>{escape(g['scene_id'])}</code> ({escape(g['city'])}): "
               f"minFDE₆ {m['minFDE']:.2f} m, minADE₆ {m['minADE']:.2f} m<br><b>"
               f"{escape(g['failure'])}</b>; ground truth: {escape(g['gt_maneuver'])}"
               f"{', lane change' if g['lane_change'] else ''}"
               f"{', data defect' if g['data_defect'] else ''}<br>"
               f"predictions (maneuver p): {escape(preds)}")  # fmt: skip
        img = (f'<img src="{escape(g["image"])}" alt="scene {escape(g["scene_id"])}" '
               'onload="this.dataset.loaded=1" onerror="this.dataset.failed=1">')  # fmt: skip
        page = g.get("explore")
        if page:  # the scene's explorer page (--explore K): the picture and a line link to it
            img = f'<a class="explore" href="{escape(page)}">{img}</a>'
            cap += f'<br><a class="explore" href="{escape(page)}">play the scene ▸</a>'
        cards.append(f"<figure>{img}<figcaption>{cap}</figcaption></figure>")
    return '<div class="gallery">' + "".join(cards) + "</div>"


def explorer_links(data: Mapping[str, Any]) -> str:
    """The explorer pages of the worst scenes, grouped by failure kind (none without pages)."""
    pages = data["failures"].get("explored", [])
    if not pages:
        return ""
    items = []
    for kind in [*FAILURE_KINDS, HIT_LABEL]:
        links = [f'<a class="explore" href="{escape(e["page"])}">#{e["rank"]} '
                 f'<code>{escape(e["scene_id"])}</code></a>'
                 for e in pages if e["failure"] == kind]  # fmt: skip
        if links:
            items.append(f"<li><b>{escape(kind)}</b>: {', '.join(links)}</li>")
    return (
        f"<p class='def'>The {len(pages)} worst scenes by minFDE₆ in the explorer, by "
        f"failure kind:</p><ul class='def' id='explore-by-kind'>{''.join(items)}</ul>"
    )


def definitions_list(data: Mapping[str, Any]) -> str:
    d = data["definitions"]
    items = [f"<li><code>{escape(k)}</code> = {escape(str(v))}</li>"
             for k, v in d.items() if k != "failure_kinds"]  # fmt: skip
    return "<ul class='def'>" + "".join(items) + "</ul>"


MANEUVER_TEXT = (
    "Maneuver of a future (the ground truth's or a prediction's): <b>stop</b> if its speed over "
    "the last W = {heading_window_steps} steps is below {stop_speed_mps} m/s; otherwise the "
    "heading change from the last observed heading to the future's last heading (each the "
    "direction of a W-step displacement of at least {min_heading_displacement_m} m, as in the "
    "scene index) gives <b>U-turn</b> at |change| ≥ {uturn_threshold_deg}°, <b>left</b> / "
    "<b>right</b> at ≥ +{turn_threshold_deg}° / ≤ −{turn_threshold_deg}°, else <b>straight</b>; "
    "<b>undefined</b>: moving at the end with no observed heading. Speed change: the future's "
    "final W-step speed minus the last observed W-step speed, beyond ±{speed_change_mps} m/s "
    "is accelerating / braking, else steady."
)


def render_page(data: Mapping[str, Any]) -> str:
    """The whole page for ``data`` (:func:`~ftgn.modeling.report.contents.report_data`)."""
    models = data["models"]
    who = "".join(
        f"<li><b>{chr(ord('A') + i)}</b>: {escape(m)} (<code>{escape(data['sources'][m])}</code>)"
        "</li>" for i, m in enumerate(models)
    ) + f"<li><b>CV</b>: {escape(data['baseline'])}</li>"  # fmt: skip
    diff = (
        "<p class='def'>B−A: B's mean minus A's (negative, green: B is better) and its "
        "paired bootstrap 95% interval over the scenes (2,000 resamples of the scenes, the "
        "same ones for A and B); an interval that holds 0 is noise.</p>"
    )
    parts = [
        f"<h1>FTGN evaluation report: {escape(data['split'])}, {data['scenes']} scenes</h1>",
        f"<ul>{who}</ul>", diff if data["compare"] else "",
        "<h2>Overall</h2><p class='def'>The same scenes and numbers as <code>ftgn eval</code> "
        f"(K = {data['k']}, a miss beyond {data['definitions']['miss_threshold_m']} m).</p>",
        metric_table(data, [data["overall"]], "set"), "<h2>By slice</h2>",
        f"<p class='def'>{MANEUVER_TEXT.format(**data['definitions'])}</p>",
    ]  # fmt: skip
    for t in data["slices"]:
        parts.append(f"<h3 id='slice-{escape(t['name'])}'>{escape(t['title'])}</h3>"
                     f"<p class='def'>{escape(t['definition'])}</p>")  # fmt: skip
        parts.append(metric_table(data, t["rows"], t["name"]))
    parts += [
        "<h2>Failures over the whole split</h2>", failure_table(data), explorer_links(data),
        f"<h2>The {len(data['failures']['worst'])} worst scenes of A by minFDE₆</h2>",
        gallery(data), "<h2>Definitions</h2>", definitions_list(data),
    ]  # fmt: skip
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>FTGN report: {escape(data['split'])}</title><style>{STYLE}</style></head>"
        f"<body>{''.join(parts)}<script>{SCRIPT}</script></body></html>\n"
    )
