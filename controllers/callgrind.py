r"""Instruction counts of the 500 Hz hot paths under callgrind: a speed figure the load of a shared machine does
not move (timings here vary ±30 % with the other jobs).

    valgrind --tool=callgrind --dump-before=pybullet_getAPIVersion --callgrind-out-file=cg.out \
        python -m controllers.callgrind run 300 bare tick loop-admittance loop-hybrid qp
    python -m controllers.callgrind read cg.out 300 bare tick loop-admittance loop-hybrid qp

Phases: ``bare`` (a bare ``stepSimulation`` of the scene in contact), ``tick`` (the twin's ``world.step(1)``),
``loop-<controller>`` (the episode's 500 Hz loop body: smoother, supervisor + controller, world), ``qp`` (the QP
admittance tick as ``controllers.bench.qp_tick_us`` times it). Here and not in ``twin.bench``: the twin imports
nothing of the controllers.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pybullet as pb

from controllers import make_controller
from controllers.bench import qp_tick_setup
from controllers.safety import SafetySupervisor
from controllers.smoothing import ChunkSmoother
from twin.bench import world_in_contact
from twin.spec import chunk_waypoints


def _phase_work(name: str):
    """The callable one iteration of a phase runs (see :func:`run_phases`)."""
    if name in ("bare", "tick"):
        world = world_in_contact()
        c = world.client
        return (lambda: pb.stepSimulation(physicsClientId=c)) if name == "bare" else (lambda: world.step(1))
    if name.startswith("loop-"):  # the episode's 500 Hz loop body: smoother, supervisor + controller, world
        world = world_in_contact()
        sup, smoother = SafetySupervisor(make_controller(name[5:], world.kin), world.kin), ChunkSmoother()
        state = world.robot_state()
        sup.reset(state)
        smoother.reset(state.T_base_probe, state.t_s)
        actions = np.zeros((40, 6))
        actions[:, 0] = 0.0005  # a slow slide along the probe's x with a 5 N target
        smoother.set_chunk(chunk_waypoints(state.T_base_probe, actions), state.t_s, np.full(40, 5.0))

        def loop():
            ref = smoother.step()
            cmd, _ = sup.compute(world.robot_state(), ref)
            world.command(q=cmd.q, qd=cmd.qd)
            world.step(1)
        return loop
    if name == "qp":  # the QP admittance tick as controllers.bench.qp_tick_us times it
        return qp_tick_setup(0)[0]
    raise ValueError(f"unknown phase {name!r}; valid: bare, tick, loop-<controller>, qp")


def run_phases(n: int, names: list[str]) -> None:
    """Run ``n`` iterations of each phase, each preceded by a ``pybullet.getAPIVersion()`` marker: under
    ``valgrind --tool=callgrind --dump-before=pybullet_getAPIVersion`` every phase lands in its own dump, and
    :func:`read_phases` turns them into instructions per iteration — a speed figure the load of a shared
    machine does not move (timings here vary ±30 % with the other jobs)."""
    work = [_phase_work(name) for name in names]
    for _ in range(20):  # warm: first-call costs out of the counts
        for fn in work:
            fn()
    for fn in work:
        pb.getAPIVersion()
        for _ in range(n):
            fn()
    pb.getAPIVersion()


def read_phases(out_file: str, n: int, names: list[str]) -> dict[str, float]:
    """Thousands of instructions per iteration of each phase, from callgrind's dumps ``<out_file>.<k>``."""
    totals = {}
    for k in range(1, len(names) + 3):
        path = Path(f"{out_file}.{k}")
        if path.exists():
            for line in path.read_text().splitlines():
                if line.startswith(("summary:", "totals:")):
                    totals[k] = int(line.split()[1])
                    break
    # dump 1 holds the set-up and warm-up, dump k + 1 the phase k
    return {name: totals[i + 2] / n / 1e3 for i, name in enumerate(names)}


if __name__ == "__main__":
    usage = ("usage: python -m controllers.callgrind run N PHASE... | python -m controllers.callgrind read OUT_FILE N PHASE...\n"
             "  valgrind --tool=callgrind --dump-before=pybullet_getAPIVersion --callgrind-out-file=cg.out \\\n"
             "      python -m controllers.callgrind run 300 bare tick loop-admittance qp\n"
             "  python -m controllers.callgrind read cg.out 300 bare tick loop-admittance qp")
    if len(sys.argv) < 4 or sys.argv[1] not in ("run", "read"):
        sys.exit(usage)
    if sys.argv[1] == "run":
        run_phases(int(sys.argv[2]), sys.argv[3:])
    else:
        print(json.dumps(read_phases(sys.argv[2], int(sys.argv[3]), sys.argv[4:]), indent=1))
