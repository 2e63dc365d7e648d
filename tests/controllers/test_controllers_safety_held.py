"""The held-force governor (controllers.held_force, in the supervisor's step 3): a policy that keeps pressing is
held under 7 N of sensed contact-force magnitude, the probe backed off in proportion to any excess; below the
limit's ramp nothing changes; it reads the F/T reading, never the twin's truth."""

import math

import numpy as np
import pytest
from controllers_testlib import robot_state

from controllers.base import OK, JointCommand, Reference
from controllers.held_force import HeldForceGovernor, HeldForceLimits
from controllers.hybrid import HybridForceController
from controllers.position import PositionController
from controllers.safety import SafetyLimits, SafetySupervisor
from twin.body import skin_pose
from twin.contact import bare_subject
from twin.kinematics import HOME_Q
from twin.spec import SIM_DT

ON = SafetyLimits(held=HeldForceLimits())  # explicit, whatever the default (on since issue 35)

LIMIT_N = HeldForceLimits().limit_n


@pytest.fixture(scope="module")
def world():
    from twin.world import ScannerWorld

    w = ScannerWorld()
    yield w
    w.close()


class _Stub:
    """A controller returning a fixed joint velocity."""

    name = "stub"

    def __init__(self, qd):
        self.qd = np.asarray(qd, float)

    def reset(self, state):
        pass

    def compute(self, state, ref):
        return JointCommand(None, self.qd.copy()), OK


def test_the_bound_is_continuous_proportional_and_integrating():
    held = HeldForceLimits()
    gov = HeldForceGovernor(held, SIM_DT)
    assert gov.update(LIMIT_N - held.ramp_n - 1e-9) is None  # below the ramp: no bound at all
    assert gov.update(LIMIT_N - held.ramp_n) == pytest.approx(held.approach_m_s_per_n * held.ramp_n)
    gov.reset()
    assert gov.update(LIMIT_N) == 0.0
    assert gov.update(LIMIT_N + 2.0) == pytest.approx(-2.0 * held.backoff_m_s_per_n - 2.0 * held.integral_m_s2_per_n
                                                      * SIM_DT)  # proportional, and the integral's first tick
    bounds = [gov.update(LIMIT_N + 2.0) for _ in range(500)]  # an excess that lasts: the back-off grows
    assert all(b1 < b0 for b0, b1 in zip(bounds, bounds[1:]) if b0 > -held.max_backoff_m_s)
    assert bounds[-1] == -held.max_backoff_m_s
    # engaged, it holds on below the ramp (the integral unwinding, still a retreat) and lets go under the release
    assert gov.update(LIMIT_N - held.ramp_n - 0.1) < 0.0
    assert gov.update(LIMIT_N - held.release_n - 0.01) is None and gov.integral_m_s == 0.0
    assert gov.update(LIMIT_N - held.ramp_n - 0.1) is None  # not engaged again until the ramp
    with pytest.raises(ValueError, match="limit_n"):
        HeldForceLimits(limit_n=float("nan"))


def test_a_command_held_at_the_bound_is_let_on_to_the_limit_not_left_on_the_ramp():
    # below the limit, while the command presses against the bound, the integral runs negative (more entry allowed,
    # at most max_backoff_m_s more): a command pinned at the ramp's allowance settles at the limit, not on the ramp
    held = HeldForceLimits()
    gov = HeldForceGovernor(held, SIM_DT)
    ramp_only = held.approach_m_s_per_n * 0.3
    assert gov.update(LIMIT_N - 0.3) == pytest.approx(ramp_only)
    bounds = [gov.update(LIMIT_N - 0.3, pressing=True) for _ in range(5000)]
    # (short of the clamp by more than rounding: -(g e + I) there need not round to ramp_only + max_backoff_m_s)
    assert all(b1 > b0 for b0, b1 in zip(bounds, bounds[1:]) if b1 < ramp_only + held.max_backoff_m_s - 1e-12)
    assert bounds[-1] == pytest.approx(ramp_only + held.max_backoff_m_s)
    assert gov.update(LIMIT_N - 0.3) == pytest.approx(bounds[-1], abs=1e-12)  # not pressing: kept, not wound on
    assert gov.update(LIMIT_N + 1.0, pressing=True) < 0.0  # over the limit the advance is dropped: a back-off at once
    gov.reset()
    assert [gov.update(LIMIT_N - 0.3) for _ in range(100)][-1] == pytest.approx(ramp_only)  # never pressing


def test_the_limit_follows_the_episodes_set_point_above_5_n():
    held = HeldForceLimits()
    assert [held.limit_at(f) for f in (0.5, 3.0, 5.0, 8.0, 15.0)] == [7.0, 7.0, 7.0, 10.0, 17.0]
    gov = HeldForceGovernor(held, SIM_DT, setpoint_n=8.0)
    assert gov.limit_n == 10.0
    assert gov.update(9.4) is None and gov.update(10.0) == 0.0  # the ramp from 9.5 N, zero at the limit
    with pytest.raises(ValueError, match="headroom_n"):
        HeldForceLimits(headroom_n=0.1)  # under the ramp: a set-point held steady would be backed off


def test_over_the_limit_a_tilted_contact_is_backed_off_along_the_axis_and_the_push(kin):
    # 7 N on the probe axis and 7 N across it: |F| = 9.9 N, over the limit though the axis reads inside the 3-8 N
    # band; a command pressing in at 20 mm/s must leave, along both the axis and the direction it presses the tissue
    state = robot_state(kin, HOME_Q, force_n=7.0, lateral_n=(7.0, 0.0))
    T, J = state.T_base_probe, kin.jacobian(HOME_Q)
    magnitude = float(np.linalg.norm(state.wrench[:3]))
    push = -(T[:3, :3] @ state.wrench[:3]) / magnitude
    qd = np.linalg.solve(J, np.r_[0.02 * T[:3, 2], 0.0, 0.0, 0.0])
    sup = SafetySupervisor(_Stub(qd), kin, SafetyLimits(ft_monitor=False, held=HeldForceLimits()))
    sup.reset(state)
    cmd, status = sup.compute(state, Reference(T, np.zeros(6), math.nan))
    v = J[:3] @ cmd.qd
    expected = HeldForceGovernor(HeldForceLimits(), SIM_DT).update(magnitude)
    assert expected < -0.005  # backing off at more than 5 mm/s
    assert max(T[:3, 2] @ v, push @ v) == pytest.approx(expected, rel=1e-6)
    assert T[:3, 2] @ v <= expected + 1e-9 and push @ v <= expected + 1e-9
    # the correction is along the probe axis, where the command pressed: no slide along the skin comes of it (the
    # smallest change, along the push, slid the hybrid scanner's probe sideways on task 3's oblique window)
    assert np.linalg.norm(np.cross(v, T[:3, 2])) < 1e-6 * np.linalg.norm(v)
    # the command broke the soft barrier along the axis too (9.9 N): the governor's axis correction meets both
    assert sup.interventions == {"held_force": 1, "soft_force": 1} and status.code == "safety_held_force+soft_force"
    assert not sup.stopped  # a governor, not a stop


def test_below_the_ramp_the_command_is_untouched(kin):
    # just under the ramp (5.4 N): a 30 mm/s entry (under the stoppable speed there) passes bit for bit
    state = robot_state(kin, HOME_Q, force_n=LIMIT_N - HeldForceLimits().ramp_n - 0.1)
    J = kin.jacobian(HOME_Q)
    qd = np.linalg.solve(J, np.r_[0.03 * state.T_base_probe[:3, 2], 0.0, 0.0, 0.0])
    sup = SafetySupervisor(_Stub(qd), kin, SafetyLimits(ft_monitor=False, held=HeldForceLimits()))
    sup.reset(state)
    cmd, _ = sup.compute(state, Reference(state.T_base_probe, np.zeros(6), math.nan))
    assert np.array_equal(cmd.qd, qd) and sup.interventions == {}


class _Biased:
    """The world's RobotState with ``bias_n`` added to the F/T's pressing force (the sensor reads high)."""

    def __init__(self, state, bias_n: float):
        self._state, self.wrench = state, state.wrench.copy()
        self.wrench[2] -= bias_n

    def __getattr__(self, name):
        return getattr(self._state, name)

    @property
    def normal_force_n(self) -> float:
        return float(-self.wrench[2])


def _hold(world, controller, ref_force_n: float, push_m_s: float, ticks: int, limits: SafetyLimits,
          tilt_rad: float = 0.0, bias_n: float = 0.0, setpoint_n: float = 5.0):
    """A policy that keeps pressing: the reference advances along the probe axis at ``push_m_s`` (position
    control) or asks ``ref_force_n`` (hybrid). Returns (supervisor, true forces, sensed magnitudes) per tick."""
    subject = bare_subject("normal")
    world.reset(seed=0, subject=subject, breathing="none")
    world.place_probe(skin_pose(subject.shape, 0.0, 0.1, tilt_rad=tilt_rad), 3.0)
    sup = SafetySupervisor(controller, world.kin, limits, force_setpoint_n=setpoint_n)
    state = world.robot_state()
    sup.reset(state)
    T = state.T_base_probe.copy()
    twist = np.r_[push_m_s * T[:3, 2], np.zeros(3)]
    true, sensed = [], []
    for i in range(ticks):
        ref_T = T.copy()
        ref_T[:3, 3] += twist[:3] * i * SIM_DT
        state = world.robot_state()
        if bias_n:
            state = _Biased(state, bias_n)
        cmd, _ = sup.compute(state, Reference(ref_T, twist, ref_force_n))
        world.command(q=cmd.q, qd=cmd.qd)
        world.step(1)
        true.append(world.contact.normal_force_n)
        sensed.append(float(np.linalg.norm(world.robot_state().wrench[:3])) + bias_n)
    return sup, np.array(true), np.array(sensed)


def test_a_reference_that_keeps_pressing_is_held_under_the_limit(world):
    # position control, the reference 10 mm/s into the skin for 3 s (30 mm: 15 N and the soft barrier without it)
    sup, true, sensed = _hold(world, PositionController(world.kin), math.nan, 0.01, 1500, ON)
    assert not sup.stopped and sup.interventions.get("held_force", 0) >= 1
    assert sensed.max() < LIMIT_N + 0.5 and true.max() < LIMIT_N + 0.5, (sensed.max(), true.max())
    assert abs(sensed[-500:].mean() - LIMIT_N) < 0.3  # held at the limit, not stopped short of it
    off, true_off, _ = _hold(world, PositionController(world.kin), math.nan, 0.01, 1500, SafetyLimits(held=None))
    assert true_off.max() > 14.0  # without the governor the same press goes on to the soft barrier


class _Uncapped(HybridForceController):
    """A force controller that ignores the governor's ceiling (a third-party loop): the governor alone caps it."""

    def set_force_ceiling(self, ceiling):
        super().set_force_ceiling(None)


def test_a_force_target_over_the_limit_on_a_tilted_contact_is_capped(world):
    # a hybrid controller asked for 12 N on the probe axis, the probe tilted 0.5 rad off the skin's normal: the
    # magnitude would be larger still. The hybrid regulates the ceiling the supervisor gave it (|F| at the loop's
    # level, share x level on the axis) and the governor has nothing to do; a loop without the ceiling is capped by
    # the governor at its limit
    level = HeldForceLimits().loop_level_at(5.0)
    sup, true, sensed = _hold(world, HybridForceController(world.kin), 12.0, 0.0, 2000, ON, tilt_rad=0.5)
    ceiling = sup.controller.force_ceiling
    assert not sup.stopped and sup.interventions.get("held_force", 0) == 0
    assert abs(sensed[-1000:].mean() - level) < 0.15 and sensed[-1000:].max() < level + 0.5, sensed[-1000:].max()
    assert sup.force_setpoint_n == ceiling.ceiling_n < level  # what the loop regulated: the capped target
    assert abs(ceiling.ceiling_n - level * ceiling.share) <= ceiling.deadband_n + 1e-9
    sup, true, sensed = _hold(world, _Uncapped(world.kin), 12.0, 0.0, 2000, ON, tilt_rad=0.5)
    assert sup.controller.force_ceiling is None and sup.force_setpoint_n == 12.0
    assert not sup.stopped and sup.interventions.get("held_force", 0) >= 1
    assert sensed[-1000:].max() < LIMIT_N + 0.5 and true[-1000:].max() < LIMIT_N + 0.7, (sensed.max(), true.max())
    _, true_off, _ = _hold(world, HybridForceController(world.kin), 12.0, 0.0, 2000, SafetyLimits(held=None),
                           tilt_rad=0.5)
    assert true_off[-500:].mean() > 11.0


def test_it_acts_on_the_reading_not_the_truth(world):
    # the F/T reads 2 N high: the governor holds the reading at the limit, so the true force settles 2 N lower —
    # it cannot know the truth, and is not told it
    sup, true, sensed = _hold(world, PositionController(world.kin), math.nan, 0.01, 1500, ON, bias_n=2.0)
    assert abs(sensed[-500:].mean() - LIMIT_N) < 0.3
    assert abs(true[-500:].mean() - (LIMIT_N - 2.0)) < 0.5, true[-500:].mean()


def test_below_the_limit_a_nominal_hold_is_bit_identical(world):
    # the hybrid controller at the 5 N set-point on a square contact: the governor never acts, the episode is the
    # same tick for tick as without it
    on, true_on, _ = _hold(world, HybridForceController(world.kin), 5.0, 0.0, 800, ON)
    off, true_off, _ = _hold(world, HybridForceController(world.kin), 5.0, 0.0, 800, SafetyLimits(held=None))
    assert "held_force" not in on.interventions
    assert np.array_equal(true_on, true_off)


def test_a_scan_at_8_n_is_held_at_8_n_not_capped_at_7(world):
    # the operator's 8 N set-point on a square contact: the limit is 10 N, the governor never acts and the hold is
    # the same tick for tick as without it; the same controller on a 5 N episode is capped at 7 N
    on, true_on, sensed = _hold(world, HybridForceController(world.kin), 8.0, 0.0, 2000, ON, setpoint_n=8.0)
    _, true_off, _ = _hold(world, HybridForceController(world.kin), 8.0, 0.0, 2000, SafetyLimits(held=None),
                           setpoint_n=8.0)
    assert "held_force" not in on.interventions and abs(sensed[-500:].mean() - 8.0) < 0.3
    assert np.array_equal(true_on, true_off)
    capped, _, sensed5 = _hold(world, _Uncapped(world.kin), 8.0, 0.0, 2000, ON, setpoint_n=5.0)
    assert capped.interventions.get("held_force", 0) >= 1 and sensed5[-500:].max() < LIMIT_N + 0.5
    # the hybrid itself, given the ceiling, regulates 8 N down to the loop's level at 5 N (6 N on this square contact)
    _, _, sensed5 = _hold(world, HybridForceController(world.kin), 8.0, 0.0, 2000, ON, setpoint_n=5.0)
    assert abs(sensed5[-500:].mean() - HeldForceLimits().loop_level_at(5.0)) < 0.15


def test_a_fast_press_is_braked_within_the_contact_slew_not_into_a_false_flange_stop(world):
    # position control, the reference 100 mm/s into the skin: the FT 300-S's force jumps ~2.5 N between two 100 Hz
    # samples, past the governor's 0.5 N ramp, so its back-off came at once; the probe braked from ~40 mm/s in a tick
    # and the tool's inertia read on the 500 Hz flange sensor as over 25 N — a false flange_force stop (fast presses
    # on evaluation subjects 500-504, 5 of 10). The bound now ramps down at the contact slew (2 m/s²)
    sup, true, sensed = _hold(world, PositionController(world.kin), math.nan, 0.1, 1000, ON)
    assert not sup.stopped and "flange_force" not in sup.interventions, sup.interventions
    assert sup.interventions.get("held_force", 0) >= 1
    assert true.max() < 12.5 and abs(sensed[-300:].mean() - LIMIT_N) < 0.3, (true.max(), sensed[-300:].mean())


@pytest.mark.parametrize("scanner", ["hybrid", "admittance"])
def test_on_task_3s_oblique_window_the_scanners_hold_the_capped_set_point_not_the_governors_limit(scanner):
    # training subject 3, the governor on: 5 N on the probe axis would be 7.9 N of |F|; the loop regulates the
    # ceiling instead (share x 6 N, about 3.8 N), and after the contact's onset the governor has nothing to do
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    magnitudes, acted = [], []

    class Watch:
        def on_tick(self, world, state, status):
            magnitudes.append(float(np.linalg.norm(state.wrench[:3])))
            acted.append("held_force" in status.code)

    policy = make_policy(scanner)
    r = run_episode(policy, EpisodeSpec(task=3, subject=3, seed=5, max_duration_s=10.0, held_force=True),
                    controller=scanner, subscribers=[Watch()])
    m, s = r.metrics, r.series
    assert m["success"] and m["protective_stops"] == 0
    assert 3.3 < m["force_setpoint_effective_mean_n"] < 4.5 and m["force_hold_rmse_effective_n"] < 0.5
    setpoint = s["tick_force_setpoint"][:len(magnitudes)]
    contact = np.nonzero(np.isfinite(setpoint))[0][0]
    late = slice(contact + 1500, None)  # 3 s after force mode began
    assert np.nanmax(setpoint[late]) < 5.0 and np.percentile(np.array(magnitudes)[late], 99) < 6.9
    assert np.mean(np.array(acted)[late]) < 0.02
    steps = s["force_setpoint"]  # the 15 Hz series shows it too: NaN before force mode, capped after
    assert len(steps) == len(s["t"]) and np.isnan(steps[0]) and 3.3 < steps[-1] < 5.0


def test_on_task_3s_oblique_window_the_governors_ramp_does_not_ring_at_the_sensors_sample_clock():
    # training subject 9, admittance, the governor on: with a ramp gain of 6 mm/s/N the FT 300-S's |F| alternated
    # 5.2 <-> 8.5 N from one 100 Hz sample to the next (p95 of the alternation 3.7 N, |F| up to 9.2 N, the effective
    # hold RMSE 0.79 N): the governor's sampled loop rang at 50 Hz. At the back-off's 3 mm/s/N: 0.46 N, 7.3 N, 0.27 N
    # (scripts/safety_held_hold.py; 11 of 51 training subjects missed 0.5 N of hold RMSE, each with |F| past 8.4 N)
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    magnitudes = []

    class Watch:
        def on_tick(self, world, state, status):
            magnitudes.append(float(np.linalg.norm(state.wrench[:3])))

    policy = make_policy("admittance")
    r = run_episode(policy, EpisodeSpec(task=3, subject=9, seed=5, max_duration_s=10.0, held_force=True),
                    controller="admittance", subscribers=[Watch()])
    m, s = r.metrics, r.series
    setpoint = s["tick_force_setpoint"][:len(magnitudes)]
    contact = np.nonzero(np.isfinite(setpoint))[0][0]
    sampled = np.array(magnitudes)[contact::5]  # one reading per 100 Hz sample (held over 5 ticks)
    alternation = np.abs(sampled[1:-1] - 0.5 * (sampled[:-2] + sampled[2:]))
    assert np.percentile(alternation, 95) < 1.0 and sampled.max() < 8.0, (np.percentile(alternation, 95), sampled.max())
    assert m["success"] and m["force_hold_rmse_effective_n"] < 0.5
