"""Pinocchio kinematics of twin/assets/ur7e/ur7e.urdf against the DH table, PyBullet and finite differences."""

import numpy as np
import pinocchio as pin
import pytest

from twin.assets.ur7e import build_urdf
from twin.kinematics import HOME_Q, RobotKinematics, dh_forward

RNG = np.random.default_rng(7)
CONFIGS = [RNG.uniform(-np.pi, np.pi, 6) for _ in range(20)]


@pytest.fixture(scope="module")
def kin():
    return RobotKinematics()


def test_committed_urdf_matches_generator():
    assert build_urdf.URDF_PATH.read_text() == build_urdf.build()


def test_tool0_equals_dh_product(kin):
    for q in CONFIGS:
        T = kin.forward(q, "tool0")
        T_dh = dh_forward(q)
        assert np.max(np.abs(T[:3, 3] - T_dh[:3, 3])) < 1e-6
        R_err = pin.log3(T[:3, :3].T @ T_dh[:3, :3])
        assert np.linalg.norm(R_err) < 1e-6


def test_masses_and_limits_from_datasheet(kin):
    masses = [kin.model.inertias[i].mass for i in range(1, 7)]
    assert masses[:5] == pytest.approx([3.761, 8.058, 2.846, 1.37, 1.3])
    assert kin.effort_limit.tolist() == [150, 150, 150, 28, 28, 28]
    assert np.allclose(kin.v_limit, np.pi)
    assert kin.q_upper[2] == pytest.approx(np.pi)
    # upper-arm inertia in its DH frame (docs/design.md, "The UR7e arm"): ixx/iyy/izz = 0.01506/0.33388/0.33247
    I = kin.model.inertias[2].inertia
    R = pin.rpy.rpyToMatrix(np.pi * 0, 0, 0)  # DH α2 = 0: link axes equal DH axes
    assert np.diag(R.T @ I @ R) == pytest.approx([0.01505885, 0.33388086, 0.33247207], rel=1e-6)


def test_probe_tip_frame_geometry(kin):
    T_tool_tip = np.linalg.inv(kin.forward(HOME_Q, "tool0")) @ kin.forward(HOME_Q, "probe_tip")
    assert np.allclose(T_tool_tip[:3, :3], np.eye(3))
    assert T_tool_tip[2, 3] == pytest.approx(build_urdf.TIP_Z)


def test_jacobian_equals_finite_differences(kin):
    eps = 1e-6
    for q in CONFIGS[:5]:
        J = kin.jacobian(q, "probe_tip")
        T0 = kin.forward(q, "probe_tip")
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = eps
            T1 = kin.forward(q + dq, "probe_tip")
            v = (T1[:3, 3] - T0[:3, 3]) / eps
            w = pin.log3(T1[:3, :3] @ T0[:3, :3].T) / eps
            assert np.allclose(J[:3, i], v, atol=1e-5)
            assert np.allclose(J[3:, i], w, atol=1e-5)


def test_ik_reaches_pose_within_limits(kin):
    for q in CONFIGS[:6]:
        q = np.clip(q, -np.pi / 2, np.pi / 2)
        target = kin.forward(q, "probe_tip")
        res = kin.ik(target, q0=HOME_Q)
        assert res.success
        assert kin.within_limits(res.q)
        assert np.allclose(kin.forward(res.q, "probe_tip")[:3, 3], target[:3, 3], atol=2e-4)


def test_ik_honours_tighter_limits(kin):
    target = kin.forward(np.array([0.3, -1.5, 1.7, -1.8, -1.57, 0.2]), "probe_tip")
    res = kin.ik(target, lower_limits=np.array([-7, -7, 0.0, -7, -7, -7]), upper_limits=np.array([7, 7, 3.2, 7, 7, 7]))
    assert res.success and res.q[2] >= 0.0


def test_gravity_torques_match_static_balance(kin):
    # shoulder_lift torque at the horizontal arm equals the moment of every mass beyond it
    q = np.array([0.0, 0.0, 0.0, -np.pi / 2, 0.0, 0.0])
    tau = kin.gravity(q)
    assert abs(tau[0]) < 1e-9  # the pan axis is vertical
    assert 25.0 < abs(tau[1]) < 80.0  # ~10 kg at ~0.4 m


def test_forward_and_jacobian_memo_returns_the_same_result_read_only():
    from twin.kinematics import HOME_Q, RobotKinematics

    kin = RobotKinematics()
    q = HOME_Q + 0.1
    T, J = kin.forward_and_jacobian(q)
    T_fresh, J_fresh = kin.forward_and_jacobian(q, memo=False)
    assert np.array_equal(T, T_fresh) and np.array_equal(J, J_fresh)
    again = kin.forward_and_jacobian(q.copy())  # equal joints, another array: the memo
    assert again[0] is T and again[1] is J
    with pytest.raises(ValueError):
        T[0, 3] = 1.0  # callers cannot corrupt the memo
    other = kin.forward_and_jacobian(HOME_Q)
    assert not np.array_equal(other[0], T)
    assert kin.forward_and_jacobian(q, local=True)[1] is not J  # the axes are part of the key


def test_forward_equals_the_pose_of_forward_and_jacobian_bit_for_bit():
    """ScannerWorld.robot_state takes the pose from forward_and_jacobian (whose memo the controllers reuse);
    it must be kin.forward's pose exactly."""
    from twin.kinematics import HOME_Q, RobotKinematics

    kin, rng = RobotKinematics(), np.random.default_rng(4)
    for _ in range(2000):
        q = HOME_Q + rng.uniform(-2.0, 2.0, 6)
        assert np.array_equal(kin.forward(q), kin.forward_and_jacobian(q, memo=False)[0])
