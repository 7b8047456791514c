"""Parameter tuning in a batch: rank the runs by objectives on their eval metrics, write the best config.

A batch file's ``objective`` is one objective or a list of them, in tie-break order::

    objective:
      - {metric: traversable_fraction, maximize: true}   # first: the largest traversable fraction
      - {metric: blocked_waypoints, minimize: true}      # among equal ones: the fewest blocked waypoints

``metric`` is ``<eval stage name>.<metric>`` (``score.depth_vs_truth.f1``), or the bare metric name when
one eval stage of a run reports it. Runs are ranked within their group (one ``runs`` entry, one sequence):
the best run of each group is reported and its config is written as a YAML ready for ``cloudgrid run``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from stages.io.files import atomic_write_text

from .registry import all_stages, did_you_mean, path_role

OBJECTIVE_KEYS = ("metric", "minimize", "maximize")


@dataclass(frozen=True)
class Objective:
    metric: str
    minimize: bool

    @property
    def verb(self) -> str:
        return "minimize" if self.minimize else "maximize"


@dataclass
class GroupResult:
    """The ranking of one group's runs."""

    group: str
    ranked: list[tuple[str, tuple]] = field(default_factory=list)  # (run id, objective values), best first
    unranked: list[tuple[str, str]] = field(default_factory=list)  # (run id, why)
    config_path: str | None = None

    @property
    def best(self) -> str | None:
        return self.ranked[0][0] if self.ranked else None


@dataclass
class Tuning:
    objectives: tuple[Objective, ...]
    groups: list[GroupResult]
    problems: list[str]  # objectives no run could evaluate (a typo in a metric name)


def parse_objectives(raw: Any, check) -> list[Objective]:
    """The objectives of a batch file (``check`` collects one-line problems naming the line)."""
    if raw is None:
        return []
    items = raw if isinstance(raw, list) else [raw]
    objectives = []
    for i, item in enumerate(items):
        at = ("objective", i) if isinstance(raw, list) else ("objective",)
        label = f"objective {i + 1}"
        if not isinstance(item, dict):
            check.add(at, f"{label}: must be a mapping {{metric: NAME, minimize: true}}")
            continue
        for key in item:
            if key not in OBJECTIVE_KEYS:
                check.add((*at, key), f"{label}: unknown key {key!r}{did_you_mean(key, OBJECTIVE_KEYS)}")
        metric = item.get("metric")
        if not isinstance(metric, str) or not metric:
            check.add(at, f"{label}: missing 'metric' (an eval metric, e.g. score.f1 or traversable_fraction)")
            continue
        given = [k for k in ("minimize", "maximize") if k in item]
        if len(given) != 1 or not isinstance(item[given[0]], bool):
            check.add(at, f"{label}: give exactly one of 'minimize: true' or 'maximize: true'")
            continue
        objectives.append(Objective(metric, item[given[0]] == (given[0] == "minimize")))
    return objectives


def check_objective_stages(objectives: list[Objective], spec, index: int, check) -> None:
    """Before anything runs: a qualified metric names an eval stage of the run; a bare one needs one."""
    if not objectives:
        return
    registry = all_stages()
    evals = [e.get("name", e.get("stage")) for e in spec.data["stages"]
             if isinstance(e, dict) and e.get("enabled", True) is not False
             and registry.get(e.get("stage")) is not None and registry[e["stage"]].family == "eval"]
    for objective in objectives:
        stage_name = objective.metric.rsplit(".", 1)[0] if "." in objective.metric else None
        if not evals:
            check.add(("runs", index), f"run '{spec.id}': objective {objective.metric!r}: the run has no eval "
                      "stage to report it")
        elif stage_name is not None and stage_name not in evals:
            check.add(("objective",), f"run '{spec.id}': objective {objective.metric!r}: no eval stage "
                      f"{stage_name!r} in the run{did_you_mean(stage_name, evals)}")


def metric_value(metrics: dict[str, Any], metric: str) -> Any:
    """``metric`` among a run's metrics (``{"score.f1": 0.5}``): qualified, or bare if only one stage has it.

    >>> metric_value({"a.f1": 0.5, "b.iou": 0.2}, "f1")
    0.5
    >>> metric_value({"a.f1": 0.5, "b.f1": 0.2}, "b.f1")
    0.2
    """
    if metric in metrics:
        return metrics[metric]
    found = [v for k, v in metrics.items() if k.rsplit(".", 1)[-1] == metric]
    if len(found) > 1:
        raise ValueError(f"objective {metric!r} is reported by several eval stages "
                         f"({', '.join(k for k in metrics if k.endswith('.' + metric))}); name one")
    return found[0] if found else None


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


def rank(rows: list[dict], objectives: tuple[Objective, ...]) -> Tuning:
    """Rank the successful runs of each group of several runs, best first (ties: the later objectives,
    then batch order)."""
    problems: list[str] = []
    seen_metrics = {k for row in rows for k in row.get("metrics", {})}
    for objective in objectives:
        bare = {k.rsplit(".", 1)[-1] for k in seen_metrics}
        if seen_metrics and objective.metric not in seen_metrics and objective.metric not in bare:
            problems.append(f"objective {objective.metric!r}: no run reports this metric"
                            f"{did_you_mean(objective.metric, sorted(seen_metrics | bare))}")
    groups: dict[str, GroupResult] = {}
    keyed: dict[str, list[tuple[tuple, int, str, tuple]]] = {}
    sizes = {g: sum(1 for r in rows if r["group"] == g) for g in {r["group"] for r in rows}}
    for order, row in enumerate(rows):
        if sizes[row["group"]] < 2:  # a group of one run (no matrix) has nothing to choose from
            continue
        result = groups.setdefault(row["group"], GroupResult(row["group"]))
        if row["status"] != "ok":
            result.unranked.append((row["id"], row["status"]))
            continue
        try:
            values = tuple(_number(metric_value(row["metrics"], o.metric)) for o in objectives)
        except ValueError as exc:
            problems.append(str(exc))
            return Tuning(objectives, [], sorted(set(problems)))
        if any(v is None for v in values):
            missing = [o.metric for o, v in zip(objectives, values, strict=True) if v is None]
            result.unranked.append((row["id"], f"no value for {', '.join(missing)}"))
            continue
        key = tuple(v if o.minimize else -v for o, v in zip(objectives, values, strict=True))
        keyed.setdefault(row["group"], []).append((key, order, row["id"], values))
    for group, items in keyed.items():
        groups[group].ranked = [(run_id, values) for _, _, run_id, values in sorted(items)]
    return Tuning(objectives, list(groups.values()), problems)


def _relocate(value: Any, base: Path, target: Path) -> Any:
    if not isinstance(value, str):
        return value
    path = Path(os.path.expanduser(value))
    return os.path.relpath(os.path.normpath(path if path.is_absolute() else base / path), target)


def best_config(spec, target_dir: Path) -> dict:
    """The run's config as a stand-alone mapping: input paths relative to ``target_dir``."""
    registry = all_stages()
    data = {k: v for k, v in spec.data.items() if k != "output_dir"}
    base = Path(spec.base_dir)
    if isinstance(data.get("cache_dir"), str):
        data["cache_dir"] = _relocate(data["cache_dir"], base, target_dir)
    stages = []
    for entry in data.get("stages", []):
        entry = dict(entry)
        spec_of = registry.get(entry.get("stage"))
        if spec_of is not None and isinstance(entry.get("params"), dict):
            entry["params"] = {k: _relocate(v, base, target_dir)
                               if k in spec_of.params.model_fields
                               and path_role(spec_of.params, k) in ("input", "input_location") else v
                               for k, v in entry["params"].items()}
        stages.append(entry)
    return {"description": data.pop("description", f"best run {spec.id}"), "output_dir": f"best_{spec.group}",
            **{k: v for k, v in data.items() if k not in ("description", "stages")}, "stages": stages}


def write_best_configs(batch, tuning: Tuning) -> list[str]:
    """Write ``<output_dir>/best_<group>.yaml`` for each group with a best run; returns their paths."""
    specs = {spec.id: spec for spec in batch.runs}
    written = []
    for group in tuning.groups:
        if group.best is None:
            continue
        spec = specs[group.best]
        path = batch.output_dir / f"best_{group.group}.yaml"
        values = dict(zip(tuning.objectives, group.ranked[0][1], strict=True))
        header = [f"# The best of {len(group.ranked)} ranked runs of group {group.group!r} in {batch.source}: "
                  f"run {spec.id!r}.",
                  "# objective: " + ", then ".join(f"{o.verb} {o.metric} (= {v:.6g})" for o, v in values.items()),
                  "# params: " + (" ".join(f"{k}={v}" for k, v in spec.params.items()) or "(none)"),
                  "# run it with: cloudgrid run " + str(path)]
        text = "\n".join(header) + "\n" + yaml.safe_dump(best_config(spec, path.parent), sort_keys=False,
                                                          default_flow_style=None, width=110, allow_unicode=True)
        atomic_write_text(path, text)
        group.config_path = str(path)
        written.append(str(path))
    return written


def summary_lines(tuning: Tuning) -> list[str]:
    """The tuning result in a few lines (for the terminal and the docs)."""
    lines = []
    for group in tuning.groups:
        if group.best is None:
            lines.append(f"tuning {group.group}: no run could be ranked")
            continue
        values = ", ".join(f"{o.metric}={v:.4g}" for o, v in zip(tuning.objectives, group.ranked[0][1], strict=True))
        lines.append(f"tuning {group.group}: best {group.best} ({values}) of {len(group.ranked)} ranked"
                     + (f" → {group.config_path}" if group.config_path else ""))
    return lines
