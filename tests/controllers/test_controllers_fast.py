"""The compiled 500 Hz laws (controllers/fast.py) against the Python reference, on a recorded tick sequence.

The sequence: a Python-path world pressing 5 N, a chunk sliding along the face with a 5 N target, one unloading to
0 N, then one lifting away with none (force mode ends), recorded as the (RobotState, Reference) of every tick. Each controller,
Python and compiled, replays it from the same start. Tolerances (docs/twin.md, "The compiled tick"): commanded
joints 1e-9 rad, joint speeds 1e-7 rad/s, the QP's matrices 1e-9, the smoother's pose and twist 1e-12; the
status and the force mode equal at every tick.
"""

import math

import numpy as np
import pytest

from controllers import make_controller
from controllers.limits import JointVelocityLimit
from controllers.safety import SafetySupervisor
from controllers.smoothing import ChunkSmoother
from twin.bench import world_in_contact
from twin.kinematics import RobotKinematics
from twin.spec import chunk_waypoints


def _chunks():
    slide = np.zeros((20, 6))
    slide[:, 0], slide[:, 5] = 0.0008, 0.004
    unload = np.zeros((10, 6))
    lift = np.zeros((12, 6))
    lift[:, 2] = -0.003  # out of the tissue, no force target: force mode ends
    return [(slide, np.full(20, 5.0)), (unload, np.linspace(4.0, 0.0, 10)), (lift, None)]


@pytest.fixture(scope="module")
def recorded():
    """(start state, [(state, ref)] of every tick) of a Python hybrid run through the chunks (set-point 0 N
    without a target, so the probe stays unloaded while the reference lifts away)."""
    with pytest.MonkeyPatch.context() as mp:  # the Python reference records the sequence
        mp.setenv("FORCEU_TICK", "python")
        world = world_in_contact()
        sup = SafetySupervisor(make_controller("hybrid", world.kin, setpoint_n=0.0), world.kin)
        smoother = ChunkSmoother()
    state = world.robot_state()
    sup.reset(state)
    smoother.reset(state.T_base_probe, state.t_s)
    rows = [state]
    refs = []
    for actions, forces in _chunks():
        smoother.set_chunk(chunk_waypoints(state.T_base_probe, actions), state.t_s, forces)
        for _ in range(int(len(actions) * 500 / 15)):
            ref = smoother.step()
            state = world.robot_state()
            cmd, _ = sup.compute(state, ref)
            world.command(q=cmd.q, qd=cmd.qd)
            world.step(1)
            rows.append(state)
            refs.append(ref)
    world.close()
    return rows[0], list(zip(rows[1:], refs))


def _replay(name, start, ticks, monkeypatch, mode, **kwargs):
    monkeypatch.setenv("FORCEU_TICK", mode)
    ctrl = make_controller(name, RobotKinematics(), **kwargs)
    monkeypatch.delenv("FORCEU_TICK")
    ctrl.reset(start)
    out = []
    for state, ref in ticks:
        cmd, status = ctrl.compute(state, ref)
        problem = getattr(ctrl, "last_problem", None)
        out.append((cmd.q.copy(), cmd.qd.copy(), status.code, getattr(ctrl, "force_mode", None),
                    None if problem is None else [np.copy(a) for a in problem]))
    return ctrl, out


@pytest.mark.parametrize("name", ["hybrid", "admittance", "position"])
def test_compiled_law_equals_the_reference(recorded, monkeypatch, name):
    start, ticks = recorded
    kwargs = {} if name == "position" else {"setpoint_n": 0.0}
    _, ref = _replay(name, start, ticks, monkeypatch, "python", **kwargs)
    ctrl, fast = _replay(name, start, ticks, monkeypatch, "compiled", **kwargs)
    assert ctrl._fast is not None
    modes = set()
    for (q_a, qd_a, code_a, mode_a, qp_a), (q_b, qd_b, code_b, mode_b, qp_b) in zip(ref, fast):
        np.testing.assert_allclose(q_b, q_a, rtol=0, atol=1e-9)
        np.testing.assert_allclose(qd_b, qd_a, rtol=0, atol=1e-7)
        assert (code_a, mode_a) == (code_b, mode_b)
        modes.add(mode_a)
        if qp_a is not None:
            for a, b in zip(qp_a, qp_b):
                np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9)
    if name == "hybrid":
        assert modes == {True, False}  # the sequence enters and leaves force mode


def test_admittance_with_other_limits_runs_in_python(recorded, monkeypatch):
    start, ticks = recorded
    ctrl, fast = _replay("admittance", start, ticks[:50], monkeypatch, "compiled", limits=[JointVelocityLimit(1.0)])
    assert ctrl._fast is None  # a QP the kernel does not build: the Python law
    _, ref = _replay("admittance", start, ticks[:50], monkeypatch, "python", limits=[JointVelocityLimit(1.0)])
    for a, b in zip(ref, fast):
        np.testing.assert_array_equal(a[1], b[1])


def test_compiled_smoother_equals_the_reference(recorded, monkeypatch):
    start, _ = recorded
    smoothers = []
    for mode in ("python", "compiled"):
        monkeypatch.setenv("FORCEU_TICK", mode)
        s = ChunkSmoother()
        s.reset(start.T_base_probe, start.t_s)
        smoothers.append(s)
    monkeypatch.delenv("FORCEU_TICK")
    assert smoothers[0]._fast is None and smoothers[1]._fast is not None
    big_turn = np.zeros((30, 6))
    big_turn[:, 4] = 0.06  # 1.8 rad in all: the rotation coordinates re-anchor on the way
    t = start.t_s
    for actions, forces in [*_chunks(), (big_turn, None)]:
        for s in smoothers:
            s.set_chunk(chunk_waypoints(s.reference().T_base_probe, actions), t, forces)
        for _ in range(int(len(actions) * 500 / 15)):
            a, b = (s.step() for s in smoothers)
            np.testing.assert_allclose(b.T_base_probe, a.T_base_probe, rtol=0, atol=1e-12)
            np.testing.assert_allclose(b.twist, a.twist, rtol=0, atol=1e-12)
            assert b.force_n == a.force_n or (math.isnan(a.force_n) and math.isnan(b.force_n))
        t = smoothers[0]._t
