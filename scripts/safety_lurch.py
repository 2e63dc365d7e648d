"""What the servo does when the safety supervisor starts and stops overriding a servoj command (the override lurch).

``LurchWatch`` records, per 500 Hz tick of any episode run inside it, the true tissue force, the probe tip's linear
velocity from the joint states, whether the supervisor changed the command, and the joint target and velocity it
sent; ``figures`` reads that into the lurch's figures at the first override (in contact and overall), at the
first hand-back after it, and the worst over every override onset before a protective stop:

* ``target_jump_rad``: how far the joint target moved beyond the velocity sent times the tick,
  max_j |q_t(k) − q_t(k−1) − q̇(k) Δt| (0 for a continuous trajectory; the servo, twin/world.py, turns a jump into
  speed);
* ``servo_push_mm_s``: the probe speed the servo's position term adds over the step, 0.6 |J_v (q_t − q)| / Δt (the
  target's lead over the measured joints through twin/world.py's position gain; 0 when the target is where the
  joints are);
* ``overrun_mm_s``: the probe's speed into the tissue (along its axis) over the step the tick's command drives, less
  the speed that command asked for (what the servo adds to, or takes from, the supervisor's bound);
* ``accel_m_s2``: the largest |Δv|/Δt of the probe tip over the four steps from the tick on, and ``accel_pre_m_s2``
  the same over the ten before (the press's own);
* ``brake_m_s2``: the most negative change of the speed along the probe axis over the ten steps from the tick on;
* ``force_step_n``: the largest one-tick rise of the true force over the four ticks after, and ``force_step_pre_n``
  over the ten before.

The supervisor is instrumented by wrapping ``SafetySupervisor.compute`` of whatever checkout ``PYTHONPATH`` puts
under test (this file is the measurement, not the code measured). ``lurch_episode`` is ``forceu compare
--episode-fn`` 's default episode with the figures added to the record's metrics (``metrics["lurch"]``).

Usage: python scripts/safety_lurch.py --step-mm 8 --task 3 --subject 410     # one press's figures as JSON
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

DT = 0.002  # twin.spec.SIM_DT
IN_CONTACT_N = 0.5  # true force from which an override counts as in contact [N]


class LurchWatch:
    """Context manager: per tick (true force, tip velocity (3), its probe-axis part, overridden, q target, q̇,
    stopped, the servo's push [m/s], the commanded speed along the probe axis [m/s]) of the episodes run inside
    it, in ``rows``."""

    def __init__(self, world):
        self.world, self.rows = world, []

    def __enter__(self):
        import controllers.safety as safety
        from twin.world import _KP

        self._cls, self._compute = safety.SafetySupervisor, safety.SafetySupervisor.compute
        watch, compute, gain = self, self._compute, float(_KP[0])

        def recorded(sup, state, ref):
            cmd, status = compute(sup, state, ref)
            T, J = sup.kin.forward_and_jacobian(state.q)
            v = J[:3] @ np.asarray(state.qd, float)
            overridden = bool(sup._active) and not sup.stopped and "non_finite_command" not in sup._active
            q = None if cmd.q is None else np.array(cmd.q, float)
            push = 0.0 if q is None else gain * float(np.linalg.norm(J[:3] @ (q - state.q))) / DT
            v_cmd = float(T[:3, 2] @ (J[:3] @ np.asarray(cmd.qd, float)))
            watch.rows.append((watch.world.contact.normal_force_n, v, float(T[:3, 2] @ v), overridden, q,
                               np.array(cmd.qd, float), sup.stopped, push, v_cmd))
            return cmd, status

        self._cls.compute = recorded
        return self

    def __exit__(self, *exc):
        self._cls.compute = self._compute
        return False


def _jump(rows, k: int) -> float:
    """max_j |q_t(k) − q_t(k−1) − q̇(k) Δt| [rad], NaN without both targets."""
    if k < 1 or rows[k][4] is None or rows[k - 1][4] is None:
        return math.nan
    return float(np.max(np.abs(rows[k][4] - rows[k - 1][4] - rows[k][5] * DT)))


def _at(rows, k: int) -> dict:
    """The lurch's figures at tick ``k`` (see the module docstring)."""
    n = len(rows)

    def accel(lo, hi):
        return max((float(np.linalg.norm(rows[j + 1][1] - rows[j][1])) / DT
                    for j in range(max(lo, 0), min(hi, n - 1))), default=math.nan)

    def step(lo, hi):
        return max((rows[j + 1][0] - rows[j][0] for j in range(max(lo, 0), min(hi, n - 1))), default=math.nan)

    brake = min(((rows[j + 1][2] - rows[j][2]) / DT for j in range(k, min(k + 10, n - 1))), default=math.nan)
    return {"tick": k, "true_n": rows[k][0], "v_in_mm_s": 1e3 * rows[k][2], "target_jump_rad": _jump(rows, k),
            "servo_push_mm_s": 1e3 * rows[k][7],
            "overrun_mm_s": 1e3 * (rows[k + 1][2] - rows[k][8]) if k + 1 < n else math.nan,
            "accel_m_s2": accel(k, k + 4), "accel_pre_m_s2": accel(k - 10, k), "brake_m_s2": brake,
            "force_step_n": step(k, k + 4), "force_step_pre_n": step(k - 10, k)}


def figures(rows) -> dict:
    """The figures of one episode's ``LurchWatch.rows``: at the first override in contact, the first override, the
    first hand-back after the first in contact, the worst over every onset before a stop, and the count."""
    live = next((k for k, r in enumerate(rows) if r[6]), len(rows))  # ticks before the protective stop
    onsets = [k for k in range(1, live) if rows[k][3] and not rows[k - 1][3] and rows[k][4] is not None]
    contact = [k for k in onsets if rows[k][0] >= IN_CONTACT_N]
    out = {"onsets": len(onsets), "onsets_in_contact": len(contact), "first": None, "first_contact": None,
           "handback": None, "worst": None}
    if onsets:
        out["first"] = _at(rows, onsets[0])
        each = [_at(rows, k) for k in onsets]
        out["worst"] = {key: max(e[key] for e in each if not math.isnan(e[key]))
                        if any(not math.isnan(e[key]) for e in each) else math.nan
                        for key in ("target_jump_rad", "servo_push_mm_s", "overrun_mm_s", "accel_m_s2",
                                    "force_step_n")}
        out["worst"]["brake_m_s2"] = min((e["brake_m_s2"] for e in each if not math.isnan(e["brake_m_s2"])),
                                         default=math.nan)
    if contact:
        k0 = contact[0]
        out["first_contact"] = _at(rows, k0)
        back = next((k for k in range(k0 + 1, live) if not rows[k][3]), None)
        if back is not None:
            out["handback"] = _at(rows, back)
    return out


def lurch_episode(job) -> dict:
    """``scenarios.sweep.engine.run_twin_episode`` with the lurch's figures in ``metrics["lurch"]``."""
    from scenarios.sweep.engine import run_twin_episode
    from twin.world import process_world

    with LurchWatch(process_world()) as watch:
        out = run_twin_episode(job)
    out["metrics"]["lurch"] = figures(watch.rows)
    return out


def press(step_mm: int, task: int, subject: int) -> tuple[dict, dict]:
    """(the lurch's figures, the episode's metrics) of the ``scripts/safety_press.py`` press."""
    from scenarios.policies.examples import PressAlongProbeZ
    from scenarios.runner.episode import EpisodeSpec, run_episode
    from twin.world import process_world

    world = process_world()
    with LurchWatch(world) as watch:
        result = run_episode(PressAlongProbeZ(step_m=step_mm * 1e-3), EpisodeSpec(task=task, subject=subject,
                             max_duration_s=8.0), controller="position", world=world)
    return figures(watch.rows), result.metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step-mm", type=int, required=True)
    parser.add_argument("--task", type=int, required=True)
    parser.add_argument("--subject", type=int, required=True)
    args = parser.parse_args()
    lurch, metrics = press(args.step_mm, args.task, args.subject)
    print(json.dumps({"lurch": lurch, "contact_force_peak_n": metrics["contact_force_peak_n"],
                      "protective_stop_s": metrics["protective_stop_s"], "interventions": metrics["interventions"]},
                     indent=1))


if __name__ == "__main__":
    main()
