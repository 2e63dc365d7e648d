"""How far a policy tilts the probe against the skin while in contact: the data for a supervisor bound on the tilt.

Per episode (``metrics["tilt"]``, from every 500 Hz tick in skin contact): the largest angle between the probe axis
and the skin's inward normal at the contact (the twin's truth, ``world.contact.normal``), its 99th percentile, the
share of contact ticks past 30°, 45° and 60°, and the largest angle between the probe axis and the direction the
probe presses the tissue as the F/T sensor reads it (``controllers.barrier.push_direction``, from 1 N: what a
supervisor could bound). Nothing of the episode changes. docs/control.md, "The retract's direction" (Left).

    PYTHONPATH=.:scripts forceu compare --protocol quick --workers 2 --episode-fn tilt_survey:tilt_episode --out DIR
    python scripts/tilt_survey.py DIR        # the table per arm
"""

from __future__ import annotations

import glob
import json
import math
import sys

import numpy as np


class TiltWatch:
    """Context manager: (angle to the inward normal [deg], angle to the measured push [deg] or None) of every
    contact tick of the episodes run inside it, read where the safety supervisor computes, in ``rows``."""

    def __init__(self, world):
        self.world, self.rows = world, []

    def __enter__(self):
        import controllers.safety as safety
        from controllers.barrier import contact_force_magnitude, push_direction

        self._cls, self._compute = safety.SafetySupervisor, safety.SafetySupervisor.compute
        watch, compute = self, self._compute

        def recorded(sup, state, ref):
            out = compute(sup, state, ref)
            contact = watch.world.contact
            if contact.in_contact:
                T = sup.kin.forward(state.q)
                z, n = T[:3, 2], np.asarray(contact.normal, float)
                push = None
                if contact_force_magnitude(state) >= sup.limits.touch_force_n:
                    push = _deg(float(z @ push_direction(state, T)))
                watch.rows.append((_deg(float(-(z @ n))), push))
            return out

        self._cls.compute = recorded
        return self

    def __exit__(self, *exc):
        self._cls.compute = self._compute
        return False


def _deg(cosine: float) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, cosine))))


def figures(rows: list) -> dict:
    """The episode's tilt figures (None where it never touched)."""
    if not rows:
        return {"contact_ticks": 0}
    a = np.array([r[0] for r in rows])
    p = [r[1] for r in rows if r[1] is not None]
    return {"contact_ticks": len(rows), "max_deg": float(a.max()), "p99_deg": float(np.percentile(a, 99)),
            "share_over": {str(k): float(np.mean(a > k)) for k in (30, 45, 60)},
            "push_max_deg": float(max(p)) if p else None}


def tilt_episode(job) -> dict:
    """``scenarios.sweep.engine.run_twin_episode`` with the tilt figures in ``metrics["tilt"]``."""
    from scenarios.sweep.engine import run_twin_episode
    from twin.world import process_world

    with TiltWatch(process_world()) as watch:
        out = run_twin_episode(job)
    out["metrics"]["tilt"] = figures(watch.rows)
    return out


def table(folder: str) -> str:
    """Per arm of a sweep folder: episodes, the largest tilt, the median episode's largest, episodes past 45° and
    60°, the largest tilt to the measured push."""
    arms: dict[str, list] = {}
    for path in sorted(glob.glob(f"{folder}/episodes/*/*.json")):
        record = json.load(open(path))
        tilt = record["metrics"].get("tilt") or {}
        if tilt.get("contact_ticks"):
            arms.setdefault(record["arm"], []).append(tilt)
    lines = ["| arm | episodes in contact | largest tilt [deg] | median episode's largest | episodes past 45° / 60° "
             "| largest tilt to the measured push [deg] |", "|---|---|---|---|---|---|"]
    for arm, rows in arms.items():
        mx = np.array([r["max_deg"] for r in rows])
        push = [r["push_max_deg"] for r in rows if r.get("push_max_deg") is not None]
        lines.append(f"| {arm} | {len(rows)} | {mx.max():.1f} | {np.median(mx):.1f} | {int((mx > 45).sum())} / "
                     f"{int((mx > 60).sum())} | {max(push):.1f} |" if push else f"| {arm} | {len(rows)} | "
                     f"{mx.max():.1f} | {np.median(mx):.1f} | {int((mx > 45).sum())} / {int((mx > 60).sum())} | – |")
    return "\n".join(lines)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python scripts/tilt_survey.py SWEEP_FOLDER")
    print(table(sys.argv[1]))
