"""Why each failed episode failed: the report's failure table, from the 15 Hz terms of the success rule in a record.

A record's series (``scenarios.sweep.engine.SERIES_KEYS``) keep, per step, what ``twin.tasks.Task.evaluate`` judged:
``plane_ok`` (the view within the task's tolerance: visible fraction, angle, plane distance), ``in_band`` (the
probe-axis force in 3-8 N) and ``stage`` (skin contact), with the view's terms themselves. A failed episode gets the
first of these classes that applies:

1. ``policy_error`` — the episode raised (an error record), or the policy reported an error (``policy_error``
   interventions: a remote policy's failure, a wrapper's fallback);
2. ``protective_stop`` — the supervisor stopped the episode;
3. ``lost_contact`` — the probe never touched the skin, or was off it for at least the hold at the end (it left
   and did not come back), or, where the view was acceptable for the hold, it was the contact (not the force) that
   broke the acceptable steps;
4. ``never_acceptable`` — no step's view was acceptable;
5. ``acceptable_short`` — the view was acceptable, but never for as long as the hold (1 s), however the force was;
6. ``force_out_of_band`` — the view was acceptable for the hold at least once, but the force left 3-8 N during it.

``unrecorded``: a record from before the series kept ``plane_ok`` (it cannot say which of 3-6 applies).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scenarios.report.render import Section, Table
from twin.tasks import TASKS

FAILURE_CLASSES = ("policy_error", "protective_stop", "lost_contact", "never_acceptable", "acceptable_short",
                   "force_out_of_band", "unrecorded")
FAILURE_TITLES = {"policy_error": "policy error", "protective_stop": "protective stop", "lost_contact": "lost contact",
                  "never_acceptable": "never acceptable", "acceptable_short": "acceptable < hold",
                  "force_out_of_band": "force out of band", "unrecorded": "no view record"}


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of every run of true values (stop exclusive)."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(f.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def view_summary(series: dict[str, Any]) -> dict[str, Any] | None:
    """What a record's view did: steps acceptable, the longest acceptable run [steps], the first acceptable step,
    and over the steps in contact the best visible fraction and the smallest angle [rad] and plane distance [m]
    (None for a record without ``plane_ok``)."""
    if "plane_ok" not in series:
        return None
    ok = np.asarray(series["plane_ok"], dtype=bool)
    stage = np.asarray(series.get("stage", np.ones(ok.size)), dtype=bool)

    def in_contact(key: str) -> np.ndarray:
        values = np.asarray(series.get(key, []), dtype=float)
        n = min(values.size, stage.size)
        return values[:n][stage[:n]]

    best = {name: (float(fn(v)) if (v := in_contact(key)).size else None)
            for name, key, fn in (("visible_frac_max", "visible_frac", np.max),
                                  ("angle_err_min_rad", "angle_err_rad", np.min),
                                  ("offset_err_min_m", "offset_err_m", np.min))}
    return {"acceptable_steps": int(ok.sum()), "longest_acceptable_steps": max((b - a for a, b in runs(ok)), default=0),
            "first_acceptable_step": int(np.argmax(ok)) if ok.any() else None, **best}


def _breaker(ok: np.ndarray, stage: np.ndarray, in_band: np.ndarray, hold_steps: int) -> str:
    """Within the view's acceptable runs of at least the hold, whether the steps that broke the success
    conjunction were off the skin (``lost_contact``) or out of the force band (``force_out_of_band``)."""
    off = out = 0
    for a, b in runs(ok):
        if b - a >= hold_steps:
            off += int(np.count_nonzero(~stage[a:b]))
            out += int(np.count_nonzero(stage[a:b] & ~in_band[a:b]))
    return "lost_contact" if off > out else "force_out_of_band"


def classify_failure(record: dict[str, Any]) -> str | None:
    """The failure class of a record (see the module docstring); None for a success."""
    if "error" in record:
        return "policy_error"
    if record.get("success"):
        return None
    metrics = record.get("metrics") or {}
    if int((metrics.get("interventions") or {}).get("policy_error") or 0) > 0:
        return "policy_error"
    if metrics.get("stop_reason") == "protective_stop":
        return "protective_stop"
    series = record.get("series") or {}
    stage = np.asarray(series.get("stage", []), dtype=bool)
    hold = TASKS[int(record["plan"]["task"])].hold_steps
    if not stage.any() or (stage.size >= hold and not stage[-hold:].any()):
        return "lost_contact"
    if "plane_ok" not in series or "in_band" not in series:
        return "unrecorded"
    n = min(stage.size, len(series["plane_ok"]), len(series["in_band"]))
    ok, in_band, stage = (np.asarray(series["plane_ok"], bool)[:n], np.asarray(series["in_band"], bool)[:n],
                          stage[:n])
    if not ok.any():
        return "never_acceptable"
    if max(b - a for a, b in runs(ok)) < hold:
        return "acceptable_short"
    return _breaker(ok, stage, in_band, hold)


def failure_rows(records: list[dict], errors: list[dict], labels: list[str]) -> list[dict[str, Any]]:
    """Per arm: episodes, failures, the count of each class, and each class's episode ids per task."""
    rows = []
    for arm in labels:
        mine = [r for r in (*records, *errors) if r["arm"] == arm]
        counts = {c: 0 for c in FAILURE_CLASSES}
        by_task: dict[str, dict[str, list[str]]] = {}
        for r in mine:
            kind = classify_failure(r)
            if kind is None:
                continue
            counts[kind] += 1
            task = str(r["plan"]["task"]) if "plan" in r else "?"
            by_task.setdefault(task, {}).setdefault(kind, []).append(r["episode_id"])
        rows.append({"arm": arm, "episodes": len(mine), "failures": sum(counts.values()), "counts": counts,
                     "episodes_by_task": by_task})
    return rows


def failures_section(records: list[dict], errors: list[dict], labels: list[str]) -> tuple[Section, list[dict]]:
    """The failure table (one row per arm; columns the classes that occur) and what metrics.json keeps of it."""
    rows = failure_rows(records, errors, labels)
    shown = [c for c in FAILURE_CLASSES if any(r["counts"][c] for r in rows)] or list(FAILURE_CLASSES[:-1])
    tasks = sorted({t for r in rows for t in r["episodes_by_task"]})
    per_task = [" / ".join(str(sum(len(v) for v in r["episodes_by_task"].get(t, {}).values())) for t in tasks)
                for r in rows]
    table = Table(["Policy", "failed / episodes", *(FAILURE_TITLES[c] for c in shown),
                   f"failures on tasks {' / '.join(tasks)}" if tasks else "failures per task"],
                  [[r["arm"], f"{r['failures']}/{r['episodes']}", *(str(r["counts"][c]) for c in shown), cell]
                   for r, cell in zip(rows, per_task)])
    return Section("Why episodes failed", [
        "Each failed episode in the first class that applies, from its 15 Hz record of the success rule's terms "
        "(`scenarios.report.failures`): policy error (raised or reported), protective stop, lost contact (never "
        "touched, off the skin over the last second, or contact broke a view held for 1 s), never acceptable (no "
        "step's view within the task's tolerance), acceptable < hold (the view acceptable, never for 1 s), force "
        "out of band (the view held 1 s, the force left 3–8 N). metrics.json lists the episodes of each class per "
        "task.", table]), rows
