"""How the cough's true peak depends on the force held and on the onset's phase against the F/T's 100 Hz samples.

The probe is held still on position control under the safety supervisor against each body type's bare tissue (no
anatomy, no breathing), then the body rises as ``scenarios.runner.faults.COUGH`` (5 mm in 50 ms). For each held
force and each of the five onset phases (2 ms apart) it prints the true force's peak and the stop's delay after
the onset, with the held-force governor (``controllers.held_force``) off, since the table is what its 7.5 N limit
is derived from. docs/control.md quotes the table.

Usage: python scripts/safety_cough_phases.py [--forces 3,5,7] [--flange-noise-n 1.17] [--flange-lag-ticks 1]
(the flange F/T model's noise and lag, twin/flange_ft.py; ``--no-flange`` runs the supervisor on the 100 Hz FT 300-S
alone)
"""

from __future__ import annotations

import argparse
import math

import numpy as np


def held_cough(world, body_type: str, preload_n: float, onset_tick: int, ticks: int = 300, limits=None,
               inertia: bool = True):
    """The probe held still at ``preload_n`` on position control (what a motion-commanding policy does) against
    ``body_type``'s bare tissue, then the body rises 5 mm in 50 ms from ``onset_tick`` on
    (``scenarios.runner.faults.COUGH``); the F/T samples at ticks 0, 5, 10, ... of the world's clock; ``limits``: the
    supervisor's (default ``SafetyLimits()``); ``inertia=False``: its force checks on the raw readings (no
    ``controllers.tool_inertia`` compensation). Returns (the supervisor, the true force's peak [N], the stop's tick
    or None). The control tests' held cough too (``tests/controllers/controllers_testlib.py``)."""
    from controllers.base import Reference
    from controllers.position import PositionController
    from controllers.safety import SafetyLimits, SafetySupervisor
    from scenarios.runner.faults import PatientCough
    from twin.body import skin_pose
    from twin.contact import bare_subject
    from twin.spec import SIM_DT

    subject = bare_subject(body_type)
    world.reset(seed=0, subject=subject, breathing="none")
    world.place_probe(skin_pose(subject.shape, 0.0, 0.1), preload_n)
    sup = SafetySupervisor(PositionController(world.kin), world.kin, limits or SafetyLimits())
    if not inertia:
        sup.tool_inertia = None
    state = world.robot_state()
    sup.reset(state)
    T = state.T_base_probe.copy()
    cough, lift, peak, stop_tick = PatientCough(), 0.0, 0.0, None
    for i in range(ticks):
        target = cough._profile((i - onset_tick) * SIM_DT) if i >= onset_tick else 0.0
        if target != lift:
            world.shift_patient(0.0, 0.0, target - lift)
            lift = target
        cmd, _ = sup.compute(world.robot_state(), Reference(T, np.zeros(6), math.nan))
        if sup.stopped and stop_tick is None:
            stop_tick = i
        world.command(q=cmd.q, qd=cmd.qd)
        world.step(1)
        peak = max(peak, world.contact.normal_force_n)
    return sup, peak, stop_tick


def cough_peak(world, body_type: str, preload_n: float, onset_tick: int, ticks: int = 300,
               flange: bool = True) -> tuple[float, float]:
    """(true force peak [N], stop delay after the onset [ms], NaN without a stop) of one held cough."""
    from controllers.safety import SafetyLimits
    from twin.spec import SIM_DT

    # the held-force governor off: the table is the governor's derivation, a cough on the force as held
    limits = SafetyLimits(held=None) if flange else SafetyLimits(flange=None, held=None)
    _, peak, stop_tick = held_cough(world, body_type, preload_n, onset_tick, ticks, limits)
    return peak, math.nan if stop_tick is None else (stop_tick - onset_tick) * SIM_DT * 1e3


def main() -> None:
    from twin.flange_ft import FlangeFTConfig
    from twin.world import ScannerWorld

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--forces", default="3,5,7", help="held forces [N]")
    parser.add_argument("--flange-noise-n", type=float, default=FlangeFTConfig.force_noise_n,
                        help="the flange sensor's noise per force axis [N]")
    parser.add_argument("--flange-lag-ticks", type=int, default=FlangeFTConfig.lag_ticks)
    parser.add_argument("--no-flange", action="store_true", help="the supervisor without the flange check")
    args = parser.parse_args()
    world = ScannerWorld()
    world.flange_config = FlangeFTConfig(force_noise_n=args.flange_noise_n, lag_ticks=args.flange_lag_ticks)
    print("| body | held [N] | true peak per onset phase [N] | stop after the onset [ms] |")
    print("|---|---|---|---|")
    for body in ("slim", "normal", "obese"):
        for preload in (float(f) for f in args.forces.split(",")):
            runs = [cough_peak(world, body, preload, 100 + phase, flange=not args.no_flange) for phase in range(5)]
            print(f"| {body} | {preload:g} | {' / '.join(f'{p:.1f}' for p, _ in runs)} | "
                  f"{' / '.join(f'{d:.0f}' for _, d in runs)} |", flush=True)
    world.close()


if __name__ == "__main__":
    main()
