"""The safety supervisor's filter on synthetic states: joint, speed and workspace limits, force stops and retracts
along the contact force, the soft barrier and the stoppable entry speed, the in-contact ramp, non-finite commands,
chunk and latency vetting with every intervention counted, and the fast path deciding like the full filter (the
live-world tests: test_controllers_safety.py)."""

import math

import numpy as np
import pytest
from controllers_testlib import robot_state

from controllers.base import OK, InvalidGain, JointCommand, Reference, damped_joint_velocity
from controllers.held_force import HeldForceLimits
from controllers.safety import SafetyLimits, SafetySupervisor, Workspace
from controllers.tissue_bound import TissueBound
from twin.kinematics import HOME_Q
from twin.spec import SIM_DT


class _Stub:
    """A controller returning a fixed command (to drive the supervisor into each limit)."""

    name = "stub"

    def __init__(self, qd, servoj=False):
        self.qd, self.servoj = np.asarray(qd, float), servoj
        self.synced = 0

    def reset(self, state):
        pass

    def sync(self, q):
        self.synced += 1

    def compute(self, state, ref):
        return JointCommand(state.q + self.qd * SIM_DT if self.servoj else None, self.qd.copy()), OK


def test_joint_speed_probe_speed_and_joint_limits(kin):
    state = robot_state(kin, HOME_Q)
    ref = Reference(state.T_base_probe, np.zeros(6), math.nan)
    stub = _Stub(np.full(6, 3.0))
    sup = SafetySupervisor(stub, kin, SafetyLimits(joint_speed_rad_s=1.0, probe_speed_m_s=10.0))
    sup.reset(state)
    cmd, _ = sup.compute(state, ref)
    assert np.max(np.abs(cmd.qd)) == pytest.approx(1.0) and sup.interventions["joint_speed"] == 1
    assert stub.synced == 1
    slow = SafetySupervisor(_Stub(np.full(6, 0.5)), kin, SafetyLimits(probe_speed_m_s=0.05))
    slow.reset(state)
    cmd, _ = slow.compute(state, ref)
    assert np.linalg.norm(kin.jacobian(state.q)[:3] @ cmd.qd) == pytest.approx(0.05, rel=1e-3)
    q = HOME_Q.copy()
    q[2] = kin.q_upper[2] - 0.0101  # the elbow just inside the margin, commanded further out
    edge = robot_state(kin, q)
    sup = SafetySupervisor(_Stub(np.array([0, 0, 1.0, 0, 0, 0]), servoj=True), kin,
                           SafetyLimits(soft_barrier_m_s_per_n=1.0))  # only the joint limit in play
    sup.reset(edge)
    cmd, _ = sup.compute(edge, Reference(edge.T_base_probe, np.zeros(6), math.nan))
    assert cmd.qd[2] == 0.0 and cmd.q[2] <= kin.q_upper[2] - 0.01 and "joint_limit" in sup.interventions


def test_workspace_removes_outward_motion(kin):
    state = robot_state(kin, HOME_Q)
    p = state.T_base_probe[:3, 3]
    box = Workspace(p - 0.1, np.array([p[0] + 0.1, p[1] + 0.1, p[2] + 5e-5]))  # the probe at the box's top
    J = kin.jacobian(HOME_Q)
    up = np.linalg.solve(J, np.array([0.01, 0.0, 0.05, 0, 0, 0]))  # up and sideways
    sup = SafetySupervisor(_Stub(up), kin, SafetyLimits(), workspace=box)
    sup.reset(state)
    cmd, _ = sup.compute(state, Reference(state.T_base_probe, np.zeros(6), math.nan))
    v = J[:3] @ cmd.qd
    assert v[2] == pytest.approx(0.0, abs=1e-6) and v[0] == pytest.approx(0.01, rel=1e-3)
    assert sup.interventions == {"workspace": 1}


def test_a_tilted_contact_stops_on_the_force_magnitude(kin):
    # 20 N on the probe axis and 15 N across it: 25 N pressing the tissue, which the probe axis alone does not see
    state = robot_state(kin, HOME_Q, force_n=20.0, lateral_n=(15.0, 0.0))
    sup = SafetySupervisor(_Stub(np.zeros(6)), kin, SafetyLimits(ft_monitor=False))
    sup.reset(state)
    _, status = sup.compute(state, Reference(state.T_base_probe, np.zeros(6), math.nan))
    assert sup.stopped and status.code == "protective_stop" and "25.0 N" in status.detail
    below = robot_state(kin, HOME_Q, force_n=20.0, lateral_n=(14.0, 0.0))
    sup.reset(below)
    sup.compute(below, Reference(below.T_base_probe, np.zeros(6), math.nan))
    assert not sup.stopped


@pytest.mark.parametrize("axial_n,lateral_n", [(20.0, 15.0), (-10.0, 24.0)])
def test_a_force_stop_retracts_out_of_the_tissue_along_the_contact_force(kin, axial_n, lateral_n):
    """The retract leaves along the contact force, not back along the probe axis: on a contact 37° off the axis
    both go out of the tissue; on a probe pressed from behind its face (axis 113° from the push, as an admittance
    episode turned one) back along the axis goes in — it drove a probe 14 mm into the tissue, 159 N."""
    state = robot_state(kin, HOME_Q, force_n=axial_n, lateral_n=(lateral_n, 0.0))
    sup = SafetySupervisor(_Stub(np.zeros(6)), kin, SafetyLimits(ft_monitor=False))
    sup.reset(state)
    cmd, status = sup.compute(state, Reference(state.T_base_probe, np.zeros(6), math.nan))
    assert status.code == "protective_stop"
    T, J = kin.forward_and_jacobian(HOME_Q)
    v = J[:3] @ cmd.qd
    outward = T[:3, :3] @ state.wrench[:3] / np.linalg.norm(state.wrench[:3])  # the tissue's push on the tool
    assert float(v @ outward) / np.linalg.norm(v) > 0.999
    assert np.linalg.norm(v) == pytest.approx(sup.limits.probe_speed_m_s, rel=5e-3)  # damped least squares
    assert (float(-T[:3, 2] @ outward) > 0) == (axial_n > 0)  # back along the axis: out only when pressed in front


@pytest.mark.parametrize("mode", ["compiled", "python"])
def test_a_probe_pressed_from_behind_its_face_stops_and_retracts_out(kin, monkeypatch, mode):
    """In contact, the probe axis turned past 90° from the direction it presses the tissue (a policy turned one
    118-124° from the skin normal, docs/control.md, "The tilt bound") is a protective stop, ``probe_tilt``, that
    retracts out along the contact force at the F/T-fault retract's speed; 80° and a bound switched off are not."""
    monkeypatch.setenv("FORCEU_TICK", mode)

    def first_tick(axial_n, lateral_n, limits=None):
        state = robot_state(kin, HOME_Q, force_n=axial_n, lateral_n=(lateral_n, 0.0))
        sup = SafetySupervisor(_Stub(np.zeros(6)), kin, limits or SafetyLimits())
        sup.reset(state)
        assert (sup._fast is not None) == (mode == "compiled")
        cmd, status = sup.compute(state, Reference(state.T_base_probe, np.zeros(6), math.nan))
        return state, sup, cmd, status

    state, sup, cmd, status = first_tick(-1.0, 5.0)  # 101° from the axis, 5.1 N
    assert status.code == "protective_stop" and sup.stop_cause == "tilt"
    assert sup.interventions == {"probe_tilt": 1, "protective_stop": 1}
    T, J = kin.forward_and_jacobian(HOME_Q)
    v = J[:3] @ cmd.qd
    outward = T[:3, :3] @ state.wrench[:3] / np.linalg.norm(state.wrench[:3])
    assert float(v @ outward) / np.linalg.norm(v) > 0.999
    assert np.linalg.norm(v) == pytest.approx(sup.limits.retract_speed_m_s, rel=5e-3)
    for axial_n, lateral_n, limits in ((0.9, 5.0, None), (-1.0, 5.0, SafetyLimits(max_tilt_rad=None)),
                                       (-0.5, 0.4, None)):  # 80°; the bound off; 101° below the touch force
        _, sup, _, status = first_tick(axial_n, lateral_n, limits)
        assert not sup.stopped and status.code != "protective_stop"
    with pytest.raises(InvalidGain, match="max_tilt_rad"):
        SafetyLimits(max_tilt_rad=4.0)


def test_the_soft_barrier_bounds_the_speed_into_a_tilted_contact(kin):
    """Above half the soft limit, neither the probe axis nor the direction the probe presses the tissue in (from
    the F/T force) may be entered faster than the barrier allows, whatever direction the command takes."""
    state = robot_state(kin, HOME_Q, force_n=10.0, lateral_n=(-6.0, 2.0))  # |F| = 11.8 N
    T, J = state.T_base_probe, kin.jacobian(HOME_Q)
    push = -(T[:3, :3] @ state.wrench[:3])
    push /= np.linalg.norm(push)
    allowed = 0.002 * (15.0 - np.linalg.norm(state.wrench[:3]))
    rng = np.random.default_rng(3)
    hit = 0
    for _ in range(50):
        v = rng.normal(0.0, 0.03, 3) + 0.02 * push
        qd = np.linalg.solve(J, np.concatenate([v, rng.normal(0.0, 0.05, 3)]))
        sup = SafetySupervisor(_Stub(qd), kin, SafetyLimits(ft_monitor=False, held=None))
        sup.reset(state)
        cmd, _ = sup.compute(state, Reference(T, np.zeros(6), math.nan))
        out = J @ cmd.qd
        assert push @ out[:3] <= allowed + 1e-9 and T[:3, 2] @ out[:3] <= allowed + 1e-9
        if push @ v > allowed or T[:3, 2] @ v > allowed:
            hit += 1
            assert sup.interventions == {"soft_force": 1}
            # the smallest change: nothing but the bounded components of the translation moves
            lateral = np.cross(T[:3, 2], push)
            assert lateral @ out[:3] == pytest.approx(lateral @ v, abs=1e-9)
        else:
            assert np.array_equal(cmd.qd, qd)
    assert 20 < hit < 50


def test_the_entry_into_the_tissue_is_held_to_the_stoppable_speed(kin):
    """Below the barrier's range the probe may enter the tissue no faster than a stop absorbs (along its axis, and
    in contact along the measured force too); lateral motion and retreats are left alone."""
    bound = TissueBound()
    J = kin.jacobian(HOME_Q)
    for force_n, lateral in ((0.0, (0.0, 0.0)), (5.0, (0.0, 0.0)), (5.0, (-3.0, 1.0))):
        state = robot_state(kin, HOME_Q, force_n=force_n, lateral_n=lateral)
        T = state.T_base_probe
        magnitude = float(np.linalg.norm(state.wrench[:3]))
        allowed = bound.stoppable_speed_m_s(magnitude)
        side = np.cross(T[:3, 2], [0.0, 0.0, 1.0])
        side /= np.linalg.norm(side)
        v = 0.2 * T[:3, 2] + 0.1 * side  # 200 mm/s in, 100 mm/s across
        sup = SafetySupervisor(_Stub(np.linalg.solve(J, np.r_[v, 0.0, 0.0, 0.0])), kin, SafetyLimits(ft_monitor=False))
        sup.reset(state)
        cmd, status = sup.compute(state, Reference(T, np.zeros(6), math.nan))
        out = J[:3] @ cmd.qd
        entries = [T[:3, 2] @ out]
        if magnitude > 0.0:  # the direction the probe presses the tissue in: minus the F/T force, in base_link
            entries.append(-(T[:3, :3] @ state.wrench[:3]) @ out / magnitude)
        assert max(entries) == pytest.approx(allowed, rel=1e-6)  # the bound met, and none exceeded
        assert sup.interventions == {"stoppable_speed": 1} and status.code == "safety_stoppable_speed"
        if lateral == (0.0, 0.0):
            assert T[:3, 2] @ out == pytest.approx(allowed, rel=1e-9)  # exactly the bound, the lateral part kept
            assert side @ out == pytest.approx(0.1, rel=1e-6)
    retreat = robot_state(kin, HOME_Q, force_n=5.0)
    v = -0.2 * retreat.T_base_probe[:3, 2]
    qd = np.linalg.solve(J, np.r_[v, 0.0, 0.0, 0.0])
    sup = SafetySupervisor(_Stub(qd), kin, SafetyLimits(ft_monitor=False))
    sup.reset(retreat)
    cmd, _ = sup.compute(retreat, Reference(retreat.T_base_probe, np.zeros(6), math.nan))
    assert np.array_equal(cmd.qd, qd) and sup.interventions == {}


def test_the_stoppable_speed_falls_at_once_and_recovers_slowly(kin):
    # a 14 N reading, then 7 N (the probe braked: the damping's share is gone from the reading, not the elastic
    # force): the entry speed allowed grows from the 14 N figure by entry_recovery_m_s2 per second (the command's
    # own slew limit set far above it, to see the recovery alone)
    limits, bound = SafetyLimits(ft_monitor=False, contact_accel_m_s2=1e6, held=None), TissueBound()
    J = kin.jacobian(HOME_Q)
    T = robot_state(kin, HOME_Q).T_base_probe
    sup = SafetySupervisor(_Stub(np.linalg.solve(J, np.r_[0.1 * T[:3, 2], 0.0, 0.0, 0.0])), kin, limits)
    sup.reset(robot_state(kin, HOME_Q))
    speeds = []
    for k, force_n in enumerate([14.0] + [7.0] * 20):
        state = robot_state(kin, HOME_Q, force_n=force_n)
        cmd, _ = sup.compute(state, Reference(T, np.zeros(6), math.nan))
        speeds.append(float(T[:3, 2] @ (J[:3] @ cmd.qd)))
    cap_14 = bound.stoppable_speed_m_s(14.0)
    assert speeds[0] == pytest.approx(0.002 * 1.0, rel=1e-6)  # the barrier's bound at 14 N, lower still
    for k in range(1, 21):  # below half the soft limit no barrier: the recovering cap binds, up to 7 N's own
        expected = min(cap_14 + k * limits.entry_recovery_m_s2 * SIM_DT, bound.stoppable_speed_m_s(7.0))
        assert speeds[k] == pytest.approx(expected, rel=1e-6), k
    assert speeds[-1] == pytest.approx(bound.stoppable_speed_m_s(7.0), rel=1e-9)  # recovered in 32 ms


def test_in_contact_the_commanded_velocity_ramps_instead_of_stepping(kin):
    """A command that steps from rest to 50 mm/s across the probe (in contact) ramps at contact_accel_m_s2; in
    free space the same step passes at once."""
    limits = SafetyLimits(ft_monitor=False)
    J = kin.jacobian(HOME_Q)
    T = robot_state(kin, HOME_Q).T_base_probe
    side = np.cross(T[:3, 2], [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    for force_n, ramps in ((5.0, True), (0.0, False)):
        stub = _Stub(np.zeros(6))
        sup = SafetySupervisor(stub, kin, limits)
        sup.reset(robot_state(kin, HOME_Q, force_n=force_n))
        speeds = []
        for k in range(20):
            stub.qd = np.zeros(6) if k == 0 else np.linalg.solve(J, np.r_[0.05 * side, 0.0, 0.0, 0.0])
            cmd, _ = sup.compute(robot_state(kin, HOME_Q, force_n=force_n), Reference(T, np.zeros(6), math.nan))
            speeds.append(float(side @ (J[:3] @ cmd.qd)))
        if ramps:
            step = limits.contact_accel_m_s2 * SIM_DT
            assert speeds[1:13] == pytest.approx([min(k * step, 0.05) for k in range(1, 13)], rel=1e-6)
            assert sup.interventions["contact_slew"] == 1 and sup.intervention_ticks["contact_slew"] == 12
        else:
            assert speeds[1] == pytest.approx(0.05, rel=1e-9) and "contact_slew" not in sup.interventions


def test_a_barrier_correction_near_a_wrist_singularity_stays_small(kin):
    """Only the correction is solved for: near a wrist singularity (q5 → 0) a re-solve of the whole twist
    changed the command's joint velocity by far more than the correction needs (a lurch into the skin)."""
    q = HOME_Q.copy()
    q[4] = 0.01  # the wrist almost singular
    state = robot_state(kin, q, force_n=12.0)
    T, J = state.T_base_probe, kin.jacobian(q)
    qd = damped_joint_velocity(J, np.array([0.0, 0.0, 0.0, 0.05, 0.02, 0.0]), damping=1e-4)  # a controller's
    qd = qd + np.linalg.lstsq(J[:3], 0.012 * T[:3, 2], rcond=None)[0]  # and 12 mm/s into the tissue
    sup = SafetySupervisor(_Stub(qd, servoj=True), kin, SafetyLimits(ft_monitor=False, held=None))
    sup.reset(state)
    cmd, _ = sup.compute(state, Reference(T, np.zeros(6), math.nan))
    v = J[:3] @ cmd.qd
    assert T[:3, 2] @ v == pytest.approx(0.002 * 3.0, abs=1e-9)  # the barrier's bound, exactly
    assert np.max(np.abs(cmd.qd - qd)) < 0.1  # a correction of 6 mm/s: a small joint change
    assert np.max(np.abs(cmd.q - state.q - cmd.qd * SIM_DT)) < 1e-12  # the target follows it, no jump


def test_non_finite_command_holds(kin):
    state = robot_state(kin, HOME_Q)
    sup = SafetySupervisor(_Stub(np.array([np.nan, 0, 0, 0, 0, 0])), kin)
    sup.reset(state)
    cmd, status = sup.compute(state, Reference(state.T_base_probe, np.zeros(6), math.nan))
    assert not status.ok and np.all(cmd.qd == 0) and np.all(cmd.q == state.q)
    assert sup.interventions == {"non_finite_command": 1}


def test_chunks_and_latencies_are_vetted_and_counted(kin):
    sup = SafetySupervisor(_Stub(np.zeros(6)), kin, SafetyLimits(deadline_s=0.2))
    good = np.zeros((4, 6))
    assert sup.check_chunk(good, np.full(4, 5.0)) is None
    bad_nan = good.copy()
    bad_nan[2, 1] = np.nan
    assert "non-finite" in sup.check_chunk(bad_nan)
    big = good.copy()
    big[0, 0] = 0.05
    assert "translation" in sup.check_chunk(big)
    spin = good.copy()
    spin[0, 4] = 1.0
    assert "rotation" in sup.check_chunk(spin)
    assert "force targets" in sup.check_chunk(good, np.array([5.0, 5.0, 40.0, 5.0]))
    assert sup.check_latency(0.1) and not sup.check_latency(0.5)
    assert sup.interventions == {"action_rejected": 4, "deadline": 1}


class _Fixed:
    """A controller that returns a given command (to drive the supervisor's filter directly)."""

    name = "fixed"

    def __init__(self):
        self.cmd = None

    def reset(self, state):
        pass

    def compute(self, state, ref):
        return self.cmd, OK


@pytest.mark.parametrize("held", [HeldForceLimits(), None], ids=["governor", "no-governor"])
def test_fast_no_intervention_path_decides_exactly_like_the_full_filter(kin, monkeypatch, held):
    """The supervisor's float fast path must give the same commands, statuses and counts as the numpy filter
    alone, on commands spread across every limit's boundary (held force, soft force, workspace, reach, probe and
    joint speed, joint position)."""
    # the filter alone (these synthetic states are no live sensor); random commands jump every tick, so the
    # contact slew limit, checked on its own below, is set out of the way here
    limits = SafetyLimits(ft_monitor=False, contact_accel_m_s2=1e6, held=held)
    box = Workspace(np.array([-0.5, -0.2, -0.3]), np.array([0.2, 0.6, 0.5]))

    def run(fast: bool):
        ctrl = _Fixed()
        sup = SafetySupervisor(ctrl, kin, limits, box)
        if not fast:
            monkeypatch.setattr(sup, "_no_intervention", lambda *a: False)
        out, rng_local = [], np.random.default_rng(5)
        sup.reset(robot_state(kin, HOME_Q))
        for _ in range(600):
            q = HOME_Q + rng_local.uniform(-1.2, 1.2, 6)
            if rng_local.random() < 0.2:  # a joint just inside its limit's margin
                j = rng_local.integers(6)
                q[j] = kin.q_upper[j] - 0.0101
            lateral = rng_local.normal(0.0, 4.0, 2) if rng_local.random() < 0.5 else (0.0, 0.0)  # tilted contacts
            state = robot_state(kin, q, force_n=float(rng_local.uniform(0.0, 16.0)), lateral_n=lateral)
            qd = rng_local.normal(0.0, 10 ** rng_local.uniform(-3, 0.6), 6)
            ctrl.cmd = JointCommand(q + qd * SIM_DT if rng_local.random() < 0.8 else None, qd)
            cmd, status = sup.compute(state, Reference(state.T_base_probe, np.zeros(6), math.nan))
            out.append((None if cmd.q is None else cmd.q.tolist(), np.asarray(cmd.qd).tolist(), status))
        return out, dict(sup.interventions), dict(sup.intervention_ticks)

    fast, slow = run(True), run(False)
    limits = SafetyLimits(ft_monitor=False, held=held)
    slewed_fast, slewed_slow = run(True), run(False)
    assert slewed_fast == slewed_slow and "contact_slew" in slewed_fast[2]
    limits = SafetyLimits(ft_monitor=False, contact_accel_m_s2=1e6, held=held)
    assert fast == slow
    counted = fast[2]
    force_kind = "soft_force" if held is None else "held_force"  # the governor's bound is the lower from 7.5 N
    assert {force_kind, "workspace", "probe_speed", "joint_speed", "joint_limit"} <= set(counted)
    # both paths taken often: at least a tenth of the 600 ticks each way (how many pass untouched depends on the
    # bounds' gains: 99 with the governor's ramp at 3 mm/s/N, over 100 at 6)
    assert 60 < sum(1 for _, _, s in fast[0] if s.code == "ok") < 540
