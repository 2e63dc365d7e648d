"""Tick by tick, what the supervisor's force checks saw around a press's protective stop (or its largest force).

One ``PressAlongProbeZ`` episode as ``scripts/safety_press.py`` runs it (position control, seed 0, 8 s), with the
supervisor's checks instrumented: per 500 Hz tick the true tissue force, the FT 300-S reading's magnitude and
probe-axis force (and whether it is a new 100 Hz sample), the flange estimate less its offset, the flange check's
excess over its margin (the check stops at >= 0; the last value where the check did not get that far), the
probe's speed into the tissue as measured and as commanded, the interventions active, the fault the tick raised,
and both readings with the tool's inertia added back (FTcomp, flcomp: ``controllers/tool_inertia.py`` of this
checkout, whatever commit ``PYTHONPATH`` puts under test), the probe's acceleration along its axis over the step
the tick's command drives (a_in) and how far the joint target moved beyond the velocity sent times the tick (jump,
``scripts/safety_lurch.py``). It prints the ticks from ``--before`` before to ``--after`` after the stop (or the
true force's peak without one, ``--onset``: the supervisor's first override in contact, or ``--at``).

Usage: python scripts/safety_onset_trace.py --step-mm 8 --task 3 --subject 410 [--before 40 --after 5] [--onset]
"""

from __future__ import annotations

import argparse
import math

import numpy as np


def _measuring_inertia():
    """``controllers.tool_inertia``'s class and helpers from this checkout, whatever commit ``PYTHONPATH`` puts
    under test (one from before the module existed included): the measurement, not the code measured."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "controllers" / "tool_inertia.py"
    spec = importlib.util.spec_from_file_location("_measuring_tool_inertia", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.ToolInertia, module.compensated, module.magnitude


def trace(step_mm: int, task: int, subject: int) -> tuple[list[dict], dict]:
    """(rows per tick, the episode's metrics) of one press."""
    import controllers.flange_watch as fw
    import controllers.safety as safety
    from scenarios.policies.examples import PressAlongProbeZ
    from scenarios.runner.episode import EpisodeSpec, run_episode
    from twin.world import process_world

    rows: list[dict] = []
    world = process_world()
    check0, compute0 = fw.FlangeWatch.check, safety.SafetySupervisor.compute
    seen: dict = {}
    ToolInertia, compensated, magnitude = _measuring_inertia()
    inertia = ToolInertia()

    def check(self, flange_wrench, ft_wrench, ft_fresh, ft_sigma_n, tick, motion):
        out = check0(self, flange_wrench, ft_wrench, ft_fresh, ft_sigma_n, tick, motion)
        ox, oy, oz = self._offset
        f = np.asarray(flange_wrench[:3], float) - (ox, oy, oz)
        seen.update(flange_n=float(np.linalg.norm(f)), excess_n=self.excess_n, flange_fault=out)
        return out

    def compute(self, state, ref):
        seen.clear()
        was = self.stopped
        cmd, status = compute0(self, state, ref)
        T, J = self.kin.forward_and_jacobian(state.q)
        v = (J @ np.asarray(state.qd, float))[:3]
        v_cmd = (J @ np.asarray(cmd.qd, float))[:3]
        inertia.update(T, J @ np.asarray(state.qd, float))
        ft_c = magnitude(compensated(state.wrench, inertia.load_n(0)))
        fl = np.asarray(state.flange_wrench[:3], float) - getattr(self.flange_watch, "_offset", (0, 0, 0))
        fl_c = magnitude(compensated(fl, inertia.load_n(1)))
        w = np.asarray(state.wrench, float)
        rows.append({"t_s": state.t_s, "true_n": world.contact.normal_force_n, "ft_n": float(np.linalg.norm(w[:3])),
                     "ft_axis_n": -float(w[2]), "fresh": self.ft_monitor.fresh, "ft_c": ft_c, "fl_c": fl_c,
                     "flange_n": seen.get("flange_n", math.nan), "excess_n": seen.get("excess_n", math.nan),
                     "v_in_mm_s": 1e3 * float(T[:3, 2] @ v),
                     "v_cmd_mm_s": 1e3 * float(T[:3, 2] @ v_cmd), "active": sorted(self._active),
                     "fault": seen.get("flange_fault"),
                     "stop": (not was and self.stopped), "cause": self.stop_cause if not was and self.stopped
                     else None, "interventions": dict(self.interventions),
                     "q_cmd": None if cmd.q is None else np.array(cmd.q, float), "qd_cmd": np.array(cmd.qd, float)})
        return cmd, status

    fw.FlangeWatch.check, safety.SafetySupervisor.compute = check, compute
    try:
        spec = EpisodeSpec(task=task, subject=subject, max_duration_s=8.0)
        result = run_episode(PressAlongProbeZ(step_m=step_mm * 1e-3), spec, controller="position", world=world)
    finally:
        fw.FlangeWatch.check, safety.SafetySupervisor.compute = check0, compute0
    return rows, result.metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step-mm", type=int, required=True)
    parser.add_argument("--task", type=int, required=True)
    parser.add_argument("--subject", type=int, required=True)
    parser.add_argument("--before", type=int, default=40, help="ticks shown before the stop")
    parser.add_argument("--after", type=int, default=5)
    parser.add_argument("--at", type=int, help="centre the window on this tick instead")
    parser.add_argument("--onset", action="store_true", help="centre it on the first override in contact")
    args = parser.parse_args()
    rows, metrics = trace(args.step_mm, args.task, args.subject)
    stops = [i for i, r in enumerate(rows) if r["stop"]]
    at = stops[0] if stops else max(range(len(rows)), key=lambda i: rows[i]["true_n"])
    t0 = rows[0]["t_s"]
    if args.onset:
        at = next(i for i in range(1, len(rows)) if rows[i]["active"] and not rows[i - 1]["active"]
                  and rows[i]["true_n"] >= 0.5)
        what = ", ".join(rows[at]["active"])
        print(f"tick {at} ({rows[at]['t_s'] - t0:.3f} s): the first override in contact ({what})")
    at = at if args.at is None else args.at
    what = "the stop, cause " + str(rows[at]["cause"]) if rows[at]["stop"] else "no stop here"
    print(f"tick {at} ({rows[at]['t_s'] - t0:.3f} s): {what}; "
          f"stops {len(stops)}, interventions {metrics['interventions']}, "
          f"true peak {metrics['contact_force_peak_n']:.2f} N")
    first = stops[0] if stops else len(rows)
    live = [i for i in range(first) if rows[i]["excess_n"] != 0.0 and not math.isnan(rows[i]["excess_n"])]
    if live:
        worst = max(live, key=lambda i: rows[i]["excess_n"])
        print(f"closest the flange check came before any stop: excess {rows[worst]['excess_n']:.2f} N at tick {worst}")
    print("tick   t[s]   true[N]  FT|F|  FTaxis fresh flange|F| excess  v_in[mm/s] v_cmd  FTcomp flcomp "
          "a_in[m/s2] jump[urad] active / fault")
    for i in range(max(0, at - args.before), min(len(rows), at + args.after + 1)):
        r = rows[i]
        stop = " STOP " + str(r["cause"]) if r["stop"] else ""
        a_in = (rows[i + 1]["v_in_mm_s"] - r["v_in_mm_s"]) * 1e-3 / 0.002 if i + 1 < len(rows) else math.nan
        prev = rows[i - 1]["q_cmd"] if i > 0 else None
        jump = math.nan if prev is None or r["q_cmd"] is None else \
            1e6 * float(np.max(np.abs(r["q_cmd"] - prev - r["qd_cmd"] * 0.002)))
        print(f"{i:5d} {r['t_s'] - t0:6.3f} {r['true_n']:7.2f} {r['ft_n']:6.2f} {r['ft_axis_n']:6.2f} "
              f"{'*' if r['fresh'] else ' ':>5} {r['flange_n']:9.2f} {r['excess_n']:7.2f} {r['v_in_mm_s']:9.1f} "
              f"{r['v_cmd_mm_s']:6.1f} {r['ft_c']:6.2f} {r['fl_c']:6.2f} {a_in:10.1f} {jump:10.1f} "
              f"{','.join(r['active'])} {r['fault'] or ''}{stop}")

if __name__ == "__main__":
    main()
