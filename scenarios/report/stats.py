"""Comparison metrics from episode records: success (Wilson 95%), timesteps, force in contact, safety.

Definitions (the same for every policy):

* **success rate** — successes / episodes, with the Wilson score 95% interval (z = 1.96), which stays inside
  [0, 1] and keeps its coverage at the small counts and the 0% / 100% rates a 45-trial protocol produces —
  where no subject has two episodes in the group. Where some subject has several (the paper protocol's three
  subjects, the population protocol's five tasks per subject), the interval resamples subjects (cluster bootstrap,
  ``scenarios.report.clustered``), never narrower than Wilson; ``success_ci95_method`` says which.
* **timesteps** — 15 Hz policy steps to success (the paper's Table 1), over the successful episodes only.
* **force profile in contact** — the normal force (FT reading along the probe axis) while the probe touches
  the skin (stage 1): mean and standard deviation pooled exactly over all the group's contact time, fraction
  of that time in the stable band 3-8 N (``twin.spec.FORCE_BAND_N``), peak, time above the 15 N soft limit.
  Per episode these come from the runner's metrics (computed over its 500 Hz ticks, so no spike is missed
  between 15 Hz samples), or from the 15 Hz series when a record lacks them. Group peaks are the largest and
  the median episode peak; time above 15 N is the mean per episode.
* **safety** — protective stops and every supervisor intervention kind the runner counted, summed.

Groups: per policy (an "arm": policy + controller), and per task, BMI class, task x BMI class and condition.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any, Iterable

import numpy as np

from scenarios.report.clustered import subject_of, success_interval
from scenarios.runner.log import episode_force_stats  # noqa: F401 (the report's per-episode figures)

Z_95 = 1.959963984540054  # two-sided 95% normal quantile


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; (0, 1) for n = 0.

    Args:
        successes: number of successes k (0 <= k <= n).
        n: number of trials.
        z: normal quantile (1.96 for 95%).
    """
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in 0..{n}, got {successes}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def group_stats(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Success, timesteps, force and safety of a group of episode records (see the module docstring)."""
    n = len(records)
    successes = sum(1 for r in records if r["success"])
    (lo, hi), ci_method = success_interval([bool(r["success"]) for r in records], [subject_of(r) for r in records],
                                           wilson_interval(successes, n))
    steps = [float(r["metrics"]["timesteps"]) for r in records
             if r["success"] and isinstance(r["metrics"].get("timesteps"), (int, float))]
    forces = [r["force"] for r in records]
    contact_s = sum(f["contact_s"] for f in forces)
    mean = sum(f["sum_ns"] for f in forces) / contact_s if contact_s > 0 else None
    std = math.sqrt(max(0.0, sum(f["sum_sq_n2s"] for f in forces) / contact_s - mean * mean)) \
        if contact_s > 0 else None
    peaks = [f["peak_n"] for f in forces if f["peak_n"] is not None]
    holds = [float(r["metrics"]["force_hold_rmse_n"]) for r in records
             if _number(r["metrics"].get("force_hold_rmse_n"))]  # records older than the metric have none
    interventions: dict[str, int] = defaultdict(int)
    stops = 0
    stopped = 0
    for r in records:
        m = r["metrics"]
        k = int(m.get("protective_stops") or 0)
        stops += k
        stopped += k > 0
        for kind, count in (m.get("interventions") or {}).items():
            interventions[str(kind)] += int(count)
    return {
        "n": n, "successes": successes, "success_rate": successes / n if n else None,
        "success_ci95": [lo, hi], "success_ci95_method": ci_method,
        "timesteps": {"n": len(steps), "mean": _mean(steps), "std": float(np.std(steps)) if steps else None,
                      "median": float(np.median(steps)) if steps else None},
        "force": {"contact_s": contact_s, "mean_n": mean, "std_n": std,
                  "in_band_frac": sum(f["in_band_s"] for f in forces) / contact_s if contact_s > 0 else None,
                  "peak_n": max(peaks) if peaks else None,
                  "peak_n_median": float(np.median(peaks)) if peaks else None,
                  "time_above_15n_s": _mean([f["time_above_15n_s"] for f in forces]),
                  "hold_rmse_n_median": float(np.median(holds)) if holds else None,
                  "hold_rmse_n_max": max(holds) if holds else None},
        "safety": {"protective_stops": stops, "episodes_with_protective_stop": stopped,
                   "interventions": dict(sorted(interventions.items()))},
    }


def _grouped(records: Iterable[dict[str, Any]], key) -> dict[Any, list[dict[str, Any]]]:
    groups: dict[Any, list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        groups[key(r)].append(r)
    return groups


def body_type_of(record: dict[str, Any]) -> str:
    """The BMI class a record counts for: the runner's body type when it reports one, else the plan's."""
    return str(record["metrics"].get("body_type") or record["plan"]["body_type"])


def compute_metrics(records: list[dict[str, Any]], arms: list[str], tasks: list[int], body_types: list[str],
                    conditions: list[str]) -> dict[str, Any]:
    """All groupings of the comparison, keyed by arm label, then task ("1".."5"), BMI class, condition.

    Args:
        records: episode records (``scenarios.sweep`` format) of every arm.
        arms: arm labels in report order.
        tasks, body_types, conditions: the protocol's values, in report order (missing groups get n = 0).

    Returns:
        ``overall``, ``per_task``, ``per_body_type``, ``per_task_body_type``, ``per_condition`` and the two
        task averages of the paper (``task_average``: mean over tasks of the per-task success rate and mean
        timesteps, Table 1 and Table 2's "Average" columns).
    """
    by_arm = _grouped(records, lambda r: r["arm"])
    out: dict[str, Any] = {k: {} for k in ("overall", "per_task", "per_body_type", "per_task_body_type",
                                           "per_condition", "task_average")}
    for arm in arms:
        recs = by_arm.get(arm, [])
        by_task = _grouped(recs, lambda r: int(r["plan"]["task"]))
        by_body = _grouped(recs, body_type_of)
        by_cond = _grouped(recs, lambda r: r["plan"]["condition"])
        out["overall"][arm] = group_stats(recs)
        out["per_task"][arm] = {str(t): group_stats(by_task.get(t, [])) for t in tasks}
        out["per_body_type"][arm] = {b: group_stats(by_body.get(b, [])) for b in body_types}
        out["per_condition"][arm] = {c: group_stats(by_cond.get(c, [])) for c in conditions}
        out["per_task_body_type"][arm] = {
            str(t): {b: group_stats([r for r in by_task.get(t, []) if body_type_of(r) == b]) for b in body_types}
            for t in tasks}
        rates = [s["success_rate"] for s in out["per_task"][arm].values() if s["success_rate"] is not None]
        means = [s["timesteps"]["mean"] for s in out["per_task"][arm].values() if s["timesteps"]["mean"] is not None]
        out["task_average"][arm] = {
            "success_rate": _mean(rates),
            # the paper averages the five task means; with a task that never succeeded there is no such average
            "timesteps": _mean(means) if len(means) == len(tasks) else None,
        }
    return out
