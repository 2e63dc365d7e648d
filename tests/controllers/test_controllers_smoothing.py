"""ruckig chunk smoothing: within limits, continuous across chunk boundaries, through the waypoints."""

import math

import numpy as np
import pytest

from controllers.base import InvalidGain
from controllers.smoothing import ChunkSmoother, SmoothingLimits
from twin.kinematics import HOME_Q, RobotKinematics
from twin.spec import POLICY_HZ, SIM_DT, chunk_waypoints, pose_exp, pose_log

LIMITS = SmoothingLimits()
VMAX = np.array([LIMITS.linear_velocity_m_s] * 3 + [LIMITS.angular_velocity_rad_s] * 3)
AMAX = np.array([LIMITS.linear_acceleration_m_s2] * 3 + [LIMITS.angular_acceleration_rad_s2] * 3)
JMAX = np.array([LIMITS.linear_jerk_m_s3] * 3 + [LIMITS.angular_jerk_rad_s3] * 3)


def _run(chunks_every_ticks: int, n_chunks: int, seed: int, scale=(0.004, 0.03)):
    """Random chunks, each replacing the last after a number of ticks (mid-execution replanning)."""
    rng = np.random.default_rng(seed)
    T0 = RobotKinematics().forward(HOME_Q)
    s = ChunkSmoother()
    s.reset(T0, 0.0)
    pos, vel, acc, boundaries, refs = [], [], [], [], []
    t = 0.0
    T_anchor = T0
    for _ in range(n_chunks):
        actions = rng.normal(0.0, 1.0, (10, 6)) * np.array([scale[0]] * 3 + [scale[1]] * 3)
        s.set_chunk(chunk_waypoints(T_anchor, actions), t, np.full(10, rng.uniform(3, 8)))
        boundaries.append(len(vel))
        for _ in range(chunks_every_ticks):
            ref = s.step()
            pos.append(s.position)
            vel.append(s.velocity)
            acc.append(s.acceleration)
            refs.append(ref)
        t += chunks_every_ticks * SIM_DT
        T_anchor = refs[-1].T_base_probe  # the next chunk starts where the probe is
    return s, np.array(pos), np.array(vel), np.array(acc), boundaries, refs


@pytest.mark.parametrize("every", [11, 33, 200])  # mid-waypoint, every 15 Hz step, whole chunks
def test_trajectory_stays_within_limits_and_continuous_across_chunk_boundaries(every):
    s, pos, vel, acc, boundaries, _ = _run(every, 25, seed=every)
    assert s.errors == 0
    tol = 1e-6
    assert np.all(np.abs(vel) <= VMAX * (1 + tol))
    assert np.all(np.abs(acc) <= AMAX * (1 + tol))
    jerk = np.abs(np.diff(acc, axis=0)) / SIM_DT
    assert np.all(jerk <= JMAX * (1 + 1e-3))
    # no velocity or acceleration jump anywhere, in particular at the chunk boundaries
    dv = np.abs(np.diff(vel, axis=0))
    assert np.all(dv <= AMAX * SIM_DT * (1 + 1e-3))
    for b in boundaries[1:]:
        assert np.all(np.abs(acc[b] - acc[b - 1]) <= JMAX * SIM_DT * (1 + 1e-3))
        assert np.all(np.abs(vel[b] - vel[b - 1]) <= AMAX * SIM_DT * (1 + 1e-3))
    # positions integrate the velocities (the reference is one continuous trajectory)
    np.testing.assert_allclose(np.diff(pos, axis=0), 0.5 * (vel[1:] + vel[:-1]) * SIM_DT, atol=2e-6)


def test_a_chunk_is_followed_through_its_waypoints_to_rest_at_the_last():
    T0 = RobotKinematics().forward(HOME_Q)
    s = ChunkSmoother()
    s.reset(T0, 0.0)
    actions = np.tile([0.001, 0.0005, -0.0005, 0.0, 0.002, 0.003], (30, 1))  # 1.5 cm/s, 0.05 rad/s
    wp = chunk_waypoints(T0, actions)
    s.set_chunk(wp, 0.0)
    errors = []
    n = int(round(30 / POLICY_HZ / SIM_DT))
    for i in range(1, n + 400):
        ref = s.step()
        k = int(round(i * SIM_DT * POLICY_HZ)) - 1
        if 5 <= k < 30 and abs(i * SIM_DT * POLICY_HZ - (k + 1)) < 1e-6:  # at a waypoint's due time
            errors.append(np.linalg.norm(pose_log(np.linalg.inv(wp[k]) @ ref.T_base_probe)[:3]))
    assert max(errors) < 1.5e-3  # a few ms behind at 1.5 cm/s at most
    final = pose_log(np.linalg.inv(wp[-1]) @ ref.T_base_probe)
    assert np.linalg.norm(final) < 1e-6 and np.linalg.norm(s.velocity) < 1e-9


def test_twist_is_the_derivative_of_the_reference_pose():
    s, _, _, _, _, refs = _run(33, 6, seed=5)
    for a, b in zip(refs[40:140], refs[41:141]):
        numeric = pose_log(b.T_base_probe @ np.linalg.inv(a.T_base_probe))  # spatial increment, base axes
        twist = 0.5 * (a.twist + b.twist) * SIM_DT
        np.testing.assert_allclose(numeric[3:], twist[3:], atol=2e-7)
        np.testing.assert_allclose(b.T_base_probe[:3, 3] - a.T_base_probe[:3, 3], twist[:3], atol=2e-7)


def test_hold_stops_smoothly_and_keeps_the_force_target():
    s, _, vel, _, _, refs = _run(33, 3, seed=6, scale=(0.005, 0.0))
    target = refs[-1].force_n
    s.hold()
    v = [s.velocity]
    for _ in range(300):
        ref = s.step()
        v.append(s.velocity)
    v = np.array(v)
    assert np.all(np.abs(np.diff(v, axis=0)) <= AMAX * SIM_DT * (1 + 1e-3))
    assert np.linalg.norm(v[-1]) < 1e-9 and math.isfinite(ref.force_n) and abs(ref.force_n - target) < 1e-9


def test_force_targets_are_ramped_and_rate_limited():
    T0 = RobotKinematics().forward(HOME_Q)
    s = ChunkSmoother()
    s.reset(T0, 0.0)
    s.set_chunk(chunk_waypoints(T0, np.zeros((2, 6))), 0.0, np.array([2.0, 2.0]))
    for _ in range(100):
        s.step()
    s.set_chunk(chunk_waypoints(T0, np.zeros((3, 6))), 0.2, np.array([8.0, 8.0, 8.0]))
    f = [s.step().force_n for _ in range(400)]
    assert f[0] < 2.5 and abs(f[-1] - 8.0) < 1e-9
    assert np.max(np.diff(f)) <= LIMITS.force_rate_n_s * SIM_DT + 1e-9


def test_a_chunk_without_force_targets_has_none():
    T0 = RobotKinematics().forward(HOME_Q)
    s = ChunkSmoother()
    s.reset(T0, 0.0)
    s.set_chunk(chunk_waypoints(T0, np.zeros((2, 6))), 0.0)
    assert math.isnan(s.step().force_n)


def test_limits_are_checked_and_default_motion_stays_inside_ur7e_joint_speeds():
    from scenarios.runner.setup import start_configuration
    from twin.views import atlas_plane
    from twin.world import BED_TOP_M, T_WORLD_BASE

    with pytest.raises(InvalidGain, match="linear_velocity_m_s"):
        SmoothingLimits(linear_velocity_m_s=5.0)
    kin = RobotKinematics()
    rng = np.random.default_rng(7)
    T_base_torso = np.linalg.inv(T_WORLD_BASE)
    T_base_torso[2, 3] += BED_TOP_M
    worst = 0.0
    for task in range(1, 6):  # at each task's plane, the trajectory at its speed limits in any direction
        ik = start_configuration(kin, T_base_torso @ atlas_plane(task, "normal").T_torso_probe, HOME_Q)
        assert ik.success
        J = kin.jacobian(ik.q)
        for _ in range(200):
            d, e = rng.normal(size=3), rng.normal(size=3)
            twist = np.concatenate([VMAX[0] * d / np.linalg.norm(d), VMAX[3] * e / np.linalg.norm(e)])
            worst = max(worst, float(np.max(np.abs(np.linalg.solve(J, twist)))))
    assert worst < 0.75 * math.pi  # the UR7e allows 180°/s


def test_waypoint_convention_round_trips():
    rng = np.random.default_rng(8)
    T0 = RobotKinematics().forward(HOME_Q)
    actions = rng.normal(0, 1, (20, 6)) * np.array([0.003] * 3 + [0.02] * 3)
    wp = chunk_waypoints(T0, actions)
    prev = T0
    for a, T in zip(actions, wp):
        np.testing.assert_allclose(pose_log(np.linalg.inv(prev) @ T), a, atol=1e-12)
        np.testing.assert_allclose(prev @ pose_exp(a), T, atol=1e-12)
        prev = T


def test_passing_ruckigs_output_on_in_cpp_gives_the_same_trajectory_bit_for_bit():
    """``step`` hands ruckig's last output to its next input in C++ while it is the state (``_synced``); the same
    trajectory as copying the state through Python lists every tick, through re-anchoring turns and a hold."""
    def run(through_lists: bool) -> list[bytes]:
        s = ChunkSmoother()
        T0 = np.eye(4)
        T0[:3, 3] = [0.4, 0.1, 0.3]
        s.reset(T0, 0.0)
        rng, out = np.random.default_rng(0), []
        for k in range(50):
            acts = rng.normal(0.0, 1.0, (12, 6)) * np.array([0.002] * 3 + [0.01] * 3)
            acts[:, 3] += 0.15  # a steady turn at the 0.5 rad/s limit: re-anchored after ~2 s
            if k == 45:
                s.hold()
            else:
                s.set_chunk(chunk_waypoints(s.reference().T_base_probe, acts), s._t)
            for _ in range(33):
                if through_lists:
                    s._synced = False
                ref = s.step()
                out.append(ref.T_base_probe.tobytes() + ref.twist.tobytes() + s.acceleration.tobytes())
        return out

    assert run(True) == run(False)
