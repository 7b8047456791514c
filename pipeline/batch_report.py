"""The results of a batch: ``batch.csv``, ``batch.json`` and a self-contained ``report.html``.

One row per run: its id, group, params, status, time, every metric its eval stages reported (as
``<stage name>.<metric>``) and the files it wrote. The page inlines its CSS, its script (click a column
to sort) and the map thumbnails (base64 PNG): it needs no network and can be mailed as one file. The
best run of each metric column is starred (the objective's direction, else the metric's own).
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
import os
import time
from pathlib import Path
from typing import Any

from stages.io.files import atomic_write_text

#: which way is better, by bare metric name (a column of another metric gets no star)
METRIC_DIRECTIONS = {
    "completeness": "max", "accuracy": "max", "ratio_correct": "max", "precision": "max", "recall": "max",
    "f1": "max", "iou": "max", "adnn": "min", "traversable_fraction": "max", "traversable_length": "max",
    "blocked_segments": "min", "blocked_waypoints": "min", "false_free": "min", "false_occupied": "min",
    "f1_within": "max", "precision_within": "max", "recall_within": "max",
}


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


def metrics_of(outcome: dict) -> dict[str, Any]:
    """The numbers the run's eval stages reported, as ``{"<stage name>.<metric>": value}``."""
    metrics = {}
    for record in outcome.get("stages", []):
        if record["stage"].split(".", 1)[0] != "eval":
            continue
        for key, value in record["report"].items():
            if isinstance(value, int | float) and not isinstance(value, bool):
                metrics[f"{record['name']}.{key}"] = value
    return metrics


def _relative(path: str, root: Path) -> str:
    try:
        return Path(path).resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return str(path)


def collect_rows(batch, outcomes: list[dict]) -> list[dict]:
    """One plain row per run (the records of batch.json)."""
    specs = {spec.id: spec for spec in batch.runs}
    rows = []
    for outcome in outcomes:
        spec = specs[outcome["id"]]
        counts = {s: sum(1 for r in outcome.get("stages", []) if r["status"] == s) for s in ("computed", "cached")}
        rows.append({"id": outcome["id"], "group": outcome["group"], "status": outcome["status"],
                     "seconds": outcome.get("seconds", 0.0), "error": outcome.get("error"),
                     "params": dict(spec.params), "metrics": metrics_of(outcome), **counts,
                     "outputs": [_relative(p, batch.output_dir) for p in outcome.get("files", [])],
                     "config": spec.config, "output_dir": _relative(spec.output_dir, batch.output_dir),
                     "host": outcome.get("host"), "warnings": outcome.get("warnings", []),
                     "stages": outcome.get("stages", []),
                     **({"traceback": outcome["traceback"]} if outcome.get("traceback") else {})})
    return rows


def columns(rows: list[dict], field: str) -> list[str]:
    """The keys of ``row[field]`` over all rows, in first-seen order."""
    seen: dict[str, None] = {}
    for row in rows:
        seen.update(dict.fromkeys(row[field]))
    return list(seen)


def _cell_text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return value if isinstance(value, str) else json.dumps(value)


def write_csv(path: Path, rows: list[dict]) -> Path:
    params, metrics = columns(rows, "params"), columns(rows, "metrics")
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["id", "group", "status", "seconds", "computed", "cached", "error",
                     *(f"param:{p}" for p in params), *(f"metric:{m}" for m in metrics), "outputs"])
    for row in rows:
        writer.writerow([row["id"], row["group"], row["status"], f"{row['seconds']:.3f}", row["computed"],
                         row["cached"], row["error"] or "", *(_cell_text(row["params"].get(p)) for p in params),
                         *(_cell_text(row["metrics"].get(m)) for m in metrics), ";".join(row["outputs"])])
    return atomic_write_text(path, out.getvalue())


def _json_safe(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def tuning_record(tuning) -> dict | None:
    if tuning is None:
        return None
    return {"objective": [{"metric": o.metric, o.verb: True} for o in tuning.objectives],
            "problems": tuning.problems,
            "groups": [{"group": g.group, "best": g.best, "config": g.config_path,
                        "ranked": [{"id": i, "values": list(v)} for i, v in g.ranked],
                        "unranked": [{"id": i, "why": w} for i, w in g.unranked]} for g in tuning.groups]}


def write_json(path: Path, batch, rows: list[dict], summary: dict, tuning=None) -> Path:
    record = {"batch": batch.source, "description": batch.description, "output_dir": str(batch.output_dir),
              "cache_dir": str(batch.cache_dir), "created": time.strftime("%Y-%m-%dT%H:%M:%S"), **summary,
              "tuning": tuning_record(tuning), "runs": rows}
    return atomic_write_text(path, json.dumps(_json_safe(record), indent=1, allow_nan=False) + "\n")


def best_runs(rows: list[dict], objectives=()) -> dict[str, set[str]]:
    """For each metric column with a direction: the ids of the runs with its best value (ties all)."""
    directions = {o.metric: ("min" if o.minimize else "max") for o in objectives}
    best: dict[str, set[str]] = {}
    for metric in columns(rows, "metrics"):
        bare = metric.rsplit(".", 1)[-1]
        direction = directions.get(metric) or directions.get(bare) or METRIC_DIRECTIONS.get(bare)
        values = {r["id"]: _number(r["metrics"].get(metric)) for r in rows if r["status"] == "ok"}
        values = {k: v for k, v in values.items() if v is not None}
        if direction is None or len(values) < 2:
            continue
        target = (min if direction == "min" else max)(values.values())
        best[metric] = {k for k, v in values.items() if v == target}
    return best


STYLE = """
body{font:14px/1.4 system-ui,sans-serif;margin:1.5em;color:#222}
h1{font-size:1.4em;margin:0 0 .2em} .meta{color:#555;margin:0 0 1em}
table{border-collapse:collapse;font-size:13px} th,td{border:1px solid #ccc;padding:3px 6px;text-align:right}
th{background:#eef;cursor:pointer;user-select:none;position:sticky;top:0} th.asc::after{content:" \\25B2"}
th.desc::after{content:" \\25BC"} td.t,th.t{text-align:left} td.best{background:#d9f2d9;font-weight:600}
tr.failed td{background:#fde8e8} tr.cancelled td{color:#888} td.err{color:#a00;text-align:left;max-width:40em}
img.map{image-rendering:pixelated;max-width:120px;max-height:120px;display:block;background:#888}
td.ok{color:#070} td.failed,p.failed{color:#a00} table.tune td,table.tune th{text-align:left}
th small{font-weight:400;color:#555} tr.chosen td{border-top:2px solid #2a7;border-bottom:2px solid #2a7}
.tag{font-size:11px;background:#2a7;color:#fff;border-radius:3px;padding:0 4px}
"""

SCRIPT = """
document.querySelectorAll('table.runs th[data-col]').forEach(function (th) {
  var col = parseInt(th.getAttribute('data-col'), 10);
  th.addEventListener('click', function () {
    var body = th.closest('table').tBodies[0], asc = !th.classList.contains('asc');
    th.closest('thead').querySelectorAll('th').forEach(function (h) { h.classList.remove('asc', 'desc'); });
    th.classList.add(asc ? 'asc' : 'desc');
    var rows = Array.prototype.slice.call(body.rows);
    function key(row) { var c = row.cells[col]; return c.hasAttribute('data-v') ? c.getAttribute('data-v')
                                                                                  : c.textContent.trim(); }
    rows.sort(function (a, b) {
      var x = key(a), y = key(b);
      if (x === '' || y === '') return (x === '') - (y === '');
      var nx = parseFloat(x), ny = parseFloat(y), r = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : x.localeCompare(y);
      return asc ? r : -r;
    });
    rows.forEach(function (row) { body.appendChild(row); });
  });
});
document.body.setAttribute('data-ready', '1');
"""


def _td(value: Any, *, cls: str = "", title: str = "") -> str:
    number = _number(value)
    attrs = f' data-v="{number!r}"' if number is not None else ""
    attrs += f' class="{cls}"' if cls else ""
    attrs += f' title="{html.escape(title)}"' if title else ""
    text = html.escape(_cell_text(value))
    return f"<td{attrs}>{text}{' ★' if 'best' in cls else ''}</td>"


def _row_html(row: dict, params: list[str], metrics: list[str], best: dict, thumbnail: str | None,
              with_errors: bool, chosen: bool = False) -> str:
    image = (f'<img class="map" alt="map of {html.escape(row["id"])}" src="data:image/png;base64,{thumbnail}">'
             if thumbnail else "")
    out_dir = html.escape(row["output_dir"])
    tag = '<br><span class="tag">tuned best</span>' if chosen else ""
    cells = [f'<td class="t">{image}</td>',
             f'<td class="t"><a href="{out_dir}/">{html.escape(row["id"])}</a>{tag}</td>',
             f'<td class="t {row["status"]}">{row["status"]}</td>', _td(round(row["seconds"], 2)),
             *(_td(row["params"].get(p), cls="t" if not isinstance(row["params"].get(p), int | float) else "")
               for p in params),
             *(_td(row["metrics"].get(m), cls="best" if row["id"] in best.get(m, ()) else "",
                   title=f"best {m}" if row["id"] in best.get(m, ()) else "") for m in metrics)]
    if with_errors:
        cells.append(f'<td class="err">{html.escape(row["error"] or "")}</td>')
    return f'<tr class="{row["status"]}{" chosen" if chosen else ""}" data-run="{html.escape(row["id"])}">' \
        f'{"".join(cells)}</tr>'


def _tuning_html(tuning, root: Path, rows: list[dict], params: list[str]) -> str:
    if tuning is None:
        return ""
    by_id = {r["id"]: r for r in rows}
    heads = "".join(f"<th>{html.escape(o.verb)} {html.escape(o.metric)}</th>" for o in tuning.objectives)
    lines = [f"<h2>Tuning</h2><table class=\"tune\"><tr><th>group</th><th>best run</th><th>its params</th>{heads}"
             "<th>ranked</th><th>config</th></tr>"]
    for g in tuning.groups:
        values = g.ranked[0][1] if g.ranked else ()
        link = (f'<a href="{html.escape(_relative(g.config_path, root))}">{html.escape(Path(g.config_path).name)}</a>'
                if g.config_path else "")
        best = by_id.get(g.best, {}).get("params", {})
        chosen = " ".join(f"{p}={_cell_text(best[p])}" for p in params if p in best)
        lines.append(f"<tr><td>{html.escape(g.group)}</td><td>{html.escape(g.best or 'none')}</td>"
                     f"<td>{html.escape(chosen)}</td>" + "".join(f"<td>{v:.6g}</td>" for v in values)
                     + f"<td>{len(g.ranked)} of {len(g.ranked) + len(g.unranked)}</td><td>{link}</td></tr>")
    lines.append("</table>" + "".join(f'<p class="failed">{html.escape(p)}</p>' for p in tuning.problems))
    return "\n".join(lines)


def split_params(rows: list[dict]) -> tuple[list[str], dict[str, Any]]:
    """The params that differ between runs (the table's columns) and those every run sets alike."""
    varying, common = [], {}
    for p in columns(rows, "params"):
        values = [json.dumps(r["params"].get(p), sort_keys=True) for r in rows]
        if len(rows) > 1 and len(set(values)) == 1 and all(p in r["params"] for r in rows):
            common[p] = rows[0]["params"][p]
        else:
            varying.append(p)
    return varying, common


def _header(plain: list[str], metrics: list[str], tail: list[str]) -> str:
    """Two header rows: the plain columns span both; the metrics sit under their eval stage's name."""
    top, bottom = [], []
    for col, name in enumerate(plain):
        label = html.escape(name) if "." not in name else \
            f"<small>{html.escape(name.rsplit('.', 1)[0])}.</small><br>{html.escape(name.rsplit('.', 1)[1])}"
        top.append(f'<th class="t" rowspan="2" data-col="{col}">{label}</th>')
    stages: dict[str, list[int]] = {}
    for i, metric in enumerate(metrics):
        stages.setdefault(metric.rsplit(".", 1)[0], []).append(i)
    for stage_name, indices in stages.items():
        top.append(f'<th class="t" colspan="{len(indices)}">{html.escape(stage_name)}</th>')
        bottom.extend(f'<th class="t" data-col="{len(plain) + i}">{html.escape(metrics[i].rsplit(".", 1)[1])}</th>'
                      for i in indices)
    top.extend(f'<th class="t" rowspan="2" data-col="{len(plain) + len(metrics) + i}">{html.escape(name)}</th>'
               for i, name in enumerate(tail))
    return f"<tr>{''.join(top)}</tr><tr>{''.join(bottom)}</tr>"


def write_html(path: Path, batch, rows: list[dict], summary: dict, thumbnails: dict[str, str | None],
               tuning=None) -> Path:
    (params, common), metrics = split_params(rows), columns(rows, "metrics")
    best = best_runs(rows, tuning.objectives if tuning else ())
    with_errors = any(row["error"] for row in rows)
    head = _header(["map", "run", "status", "time s", *params], metrics, ["error"] if with_errors else [])
    counts = ", ".join(f"{n} {s}" for s, n in summary["counts"].items() if n)
    where = (f"{summary['executor']} at {summary['scheduler']}" if summary.get("scheduler")
             else f"{summary['executor']} executor, {summary['workers']} workers")
    meta = (f"{html.escape(batch.source)} · {len(rows)} runs: {counts} · {html.escape(where)} · "
            f"{summary['wall_seconds']:.1f} s wall · {html.escape(summary['created'])}")
    if common:
        meta += "<br>same in every run: " + ", ".join(html.escape(f"{k}={_cell_text(v)}") for k, v in common.items())
    chosen = {g.best for g in tuning.groups} if tuning else set()
    body = "\n".join(_row_html(r, params, metrics, best, thumbnails.get(r["id"]), with_errors, r["id"] in chosen)
                     for r in rows)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>cloudgrid batch: {html.escape(Path(batch.source).name)}</title>
<style>{STYLE}</style></head><body>
<h1>cloudgrid batch: {html.escape(batch.description or Path(batch.source).name)}</h1>
<p class="meta">{meta}</p>
{_tuning_html(tuning, path.parent, rows, params)}
<h2>Runs</h2><p class="meta">Click a column to sort. ★ best value of a metric.</p>
<table class="runs"><thead><tr>{head}</tr></thead>
<tbody>
{body}
</tbody></table>
<script>{SCRIPT}</script>
</body></html>
"""
    return atomic_write_text(path, page)


def write_reports(batch, outcomes: list[dict], summary: dict, tuning=None) -> dict[str, Path]:
    """batch.csv, batch.json and report.html in the batch's output folder."""
    rows = collect_rows(batch, outcomes)
    out = batch.output_dir
    os.makedirs(out, exist_ok=True)
    thumbnails = {o["id"]: o.get("thumbnail") for o in outcomes}
    return {"csv": write_csv(out / "batch.csv", rows),
            "json": write_json(out / "batch.json", batch, rows, summary, tuning),
            "html": write_html(out / "report.html", batch, rows, summary, thumbnails, tuning)}


def previous_times(output_dir: Path) -> dict[str, float]:
    """Run id → seconds of the previous batch in ``output_dir`` (for the longest-first order)."""
    try:
        record = json.loads((Path(output_dir) / "batch.json").read_text())
        return {r["id"]: float(r["seconds"]) for r in record.get("runs", []) if r.get("status") == "ok"}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return {}
