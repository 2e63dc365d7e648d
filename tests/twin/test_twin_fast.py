"""The compiled tick (twin/fast) against the Python reference, on recorded tick sequences.

Tolerances (docs/twin.md, "The compiled tick"): the rotation maps 1e-12 (log3 1e-9 within 1e-3 of π); the
contact force 1e-9 N and the indentation 1e-12 m on the same inputs; the FT reading's quantised raw value equal,
the compensated one 1e-12; a whole world driven by the same commands for 1 s in contact: joints 1e-6 rad, contact
force 0.01 N (the tip pose from Pinocchio differs from PyBullet's by 3e-8 m, which the trajectory carries on).
"""

import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest

from twin.body import skin_pose
from twin.contact import ContactModel, bare_subject
from twin.fast import TickModeError, tick_mode
from twin.fast.kernels import contact_tick, exp3, ft_sample, jexp3, log3, spd_solve6
from twin.fast.world import contact_arrays
from twin.probe import DEFAULT_PROBE
from twin.sensors import FTSensor, FTSensorConfig
from twin.spec import SIM_DT
from twin.world import ScannerWorld

from contact_poses import random_touching_poses


def test_tick_mode_reads_the_environment(monkeypatch):
    monkeypatch.delenv("FORCEU_TICK", raising=False)
    assert tick_mode() == "compiled"  # the default since issue 33's equivalence rule held
    monkeypatch.setenv("FORCEU_TICK", "Python")
    assert tick_mode() == "python"
    monkeypatch.setenv("FORCEU_TICK", "")
    assert tick_mode() == "compiled"
    monkeypatch.setenv("FORCEU_TICK", "fast")
    with pytest.raises(TickModeError, match="valid: python, compiled"):
        tick_mode()


@pytest.mark.parametrize("scale", [1e-7, 1e-4, 2e-3, 0.3, 1.5, 3.0])
def test_rotation_kernels_match_pinocchio(scale):
    rng = np.random.default_rng(int(scale * 1e7))
    for _ in range(200):
        r = rng.normal(size=3)
        r *= scale * rng.uniform(0.5, 1.0) / np.linalg.norm(r)
        R = pin.exp3(r)
        np.testing.assert_allclose(exp3(r), R, rtol=0, atol=1e-12)
        np.testing.assert_allclose(jexp3(r), pin.Jexp3(r), rtol=0, atol=1e-12)
        np.testing.assert_allclose(log3(R), pin.log3(R), rtol=0, atol=1e-12)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = pin.exp3((np.pi - 1e-5) * axis)
    np.testing.assert_allclose(log3(R), pin.log3(R), rtol=0, atol=1e-9)


def test_spd_solve_matches_numpy():
    rng = np.random.default_rng(3)
    for _ in range(50):
        A = rng.normal(size=(6, 6))
        A = A @ A.T + 1e-4 * np.eye(6)
        b = rng.normal(size=6)
        np.testing.assert_allclose(spd_solve6(A, b), np.linalg.solve(A, b), rtol=1e-9, atol=1e-12)


def _recorded_contact_inputs(ticks: int = 400):
    """Per tick of a Python-path world pressing and sliding on the skin: (R9, p_torso, v, ω, lift) — what the
    contact model is evaluated on."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FORCEU_TICK", "python")
        world = ScannerWorld()
    world.reset(seed=2, subject=bare_subject("normal"), breathing="deep")
    world.place_probe(skin_pose(world.subject.shape, 0.0, 0.2, tilt_rad=0.2), 6.0, settle_ticks=50)
    q0, rows = world.q.copy(), []
    for k in range(ticks):
        q = q0 + 0.15 * np.sin(2 * np.pi * k / ticks) * np.array([1.0, 0.3, -0.3, 0.5, 0.2, 0.4]) * 0.1
        world.command(q=q)
        ls = pb.getLinkState(world._robot, world._tip, computeLinkVelocity=1, computeForwardKinematics=1,
                             physicsClientId=world.client)
        off = world._offset_xyz
        rows.append((pb.getMatrixFromQuaternion(ls[5]), tuple(p - o for p, o in zip(ls[4], off)), ls[6], ls[7],
                     world.wall_lift_m()))
        world.step(1)
    world.close()
    return rows


def _contact_pair(body_type: str):
    """The Python contact model of a bare subject and the kernel's constant arrays (skin, probe, tissue) for it."""
    subject = bare_subject(body_type)
    python = ContactModel(subject.shape, subject.tissue, DEFAULT_PROBE, SIM_DT)
    return (python, *contact_arrays(python))


def test_contact_kernel_equals_the_reference_on_a_recorded_sequence():
    python, sh, probe, tissue = _contact_pair("normal")
    st, out, touched = np.zeros(5), np.zeros(12), 0
    for R9, p, v, w, lift in _recorded_contact_inputs():
        ref = python.evaluate(R9, p, None, lift)
        if ref.in_contact:
            r = [ref.point[i] - p[i] for i in range(3)]
            v_point = (v[0] + w[1] * r[2] - w[2] * r[1], v[1] + w[2] * r[0] - w[0] * r[2],
                       v[2] + w[0] * r[1] - w[1] * r[0])
            ref = python.friction(ref, v_point)
        contact_tick(np.array(R9).reshape(3, 3), np.array(p), np.array(v), np.array(w), lift, sh, probe, tissue,
                     SIM_DT, st, out)
        assert bool(out[0] > 0.5) == ref.in_contact
        assert out[1] == pytest.approx(ref.indentation_m, abs=1e-12)
        np.testing.assert_allclose(out[3:6], ref.force, rtol=0, atol=1e-9)
        np.testing.assert_allclose(out[6:9], ref.point, rtol=0, atol=1e-12)
        touched += ref.in_contact
    assert touched > 300  # the sequence is mostly in contact (friction and damping exercised)


def test_contact_kernel_equals_the_reference_beyond_the_arc():
    """Poses of every orientation (the deepest-point search's arc scan, ``ContactModel._arc_scan``), each
    evaluated three ticks running: the kernel's state and answer are the reference's."""
    python, sh, probe, tissue = _contact_pair("slim")
    zero = np.zeros(3)
    for T in random_touching_poses(python.shape, 100, seed=3):
        python.reset()
        st, out = np.zeros(5), np.zeros(12)
        for _ in range(3):
            ref = python.evaluate(T[:3, :3], tuple(T[:3, 3]), None, 0.001)
            contact_tick(T[:3, :3].copy(), T[:3, 3].copy(), zero, zero, 0.001, sh, probe, tissue, SIM_DT, st, out)
            assert out[1] == ref.indentation_m and tuple(out[9:12]) == ref.normal
            assert out[2] == ref.normal_force_n


def test_ft_kernel_equals_the_reference():
    sensor = FTSensor(FTSensorConfig(), 0.32, np.array([0.0, 0.0, 0.05]), np.random.default_rng(5))
    draws = np.random.default_rng(5)  # the same stream, drawn for the kernel
    rng = np.random.default_rng(9)
    for _ in range(200):
        R = pin.exp3(rng.normal(size=3))
        true = rng.normal(0.0, 5.0, 6) * np.array([20.0, 20.0, 20.0, 1.0, 1.0, 1.0])  # some beyond the range
        held_ref = sensor.sample(true, R).copy()
        raw, held = np.empty(6), np.empty(6)
        ft_sample(true, draws.standard_normal(6), sensor._noise_scale, sensor._bias, sensor._resolution,
                  sensor._range, R, 0.32, sensor.tool_com, raw, held)
        np.testing.assert_array_equal(raw, sensor.raw)
        np.testing.assert_allclose(held, held_ref, rtol=0, atol=1e-12)


def _driven_world(monkeypatch, mode: str, ticks: int = 500):
    monkeypatch.setenv("FORCEU_TICK", mode)
    world = ScannerWorld()
    monkeypatch.delenv("FORCEU_TICK")
    world.reset(seed=4, subject=bare_subject("slim"), breathing="normal")
    world.place_probe(skin_pose(world.subject.shape, 0.05, -0.1), 5.0, settle_ticks=100)
    q0, qs, forces = world.q.copy(), [], []
    for k in range(ticks):
        world.command(q=q0 + 0.02 * np.sin(2 * np.pi * k / ticks) * np.array([1.0, 0.5, -0.5, 0.3, 0.3, 0.3]))
        world.step(1)
        qs.append(world.q.copy())
        forces.append(world.contact.normal_force_n)
    readings = world.ft.reading.copy()
    world.close()
    return np.array(qs), np.array(forces), readings


def test_compiled_world_tracks_the_python_world(monkeypatch):
    q_py, f_py, _ = _driven_world(monkeypatch, "python")
    q_c, f_c, _ = _driven_world(monkeypatch, "compiled")
    assert f_py.min() > 1.0  # in contact throughout
    np.testing.assert_allclose(q_c, q_py, rtol=0, atol=1e-6)
    np.testing.assert_allclose(f_c, f_py, rtol=0, atol=0.01)


def test_compiled_world_is_deterministic(monkeypatch):
    a = _driven_world(monkeypatch, "compiled", 200)
    b = _driven_world(monkeypatch, "compiled", 200)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def _driven_with_link_queries(monkeypatch, mode: str, query: bool, ticks: int = 400) -> np.ndarray:
    """Joints and wrench of a world pressing and swinging on the skin, with or without a camera-style
    ``link_pose`` (PyBullet's forward kinematics) before every tick."""
    monkeypatch.setenv("FORCEU_TICK", mode)
    world = ScannerWorld()
    monkeypatch.delenv("FORCEU_TICK")
    world.reset(seed=4, subject=bare_subject("slim"), breathing="normal")
    world.place_probe(skin_pose(world.subject.shape, 0.05, -0.1), 5.0, settle_ticks=50)
    q0, rows = world.q.copy(), []
    for k in range(ticks):
        world.command(q=q0 + 0.04 * np.sin(2 * np.pi * k / ticks) * np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
        if query:
            world.link_pose("wrist_camera")
        world.step(1)
        rows.append(np.concatenate([world.q, world.robot_state().wrench]))
    world.close()
    return np.array(rows)


@pytest.mark.parametrize("mode", ["python", "compiled"])
def test_querying_link_poses_changes_nothing(monkeypatch, mode):
    # PyBullet's cached link transform is applyExternalForce's torque arm; a camera's link_pose refreshes it, so
    # each tick refreshes it before the force (twin.fast.world.refresh_link_transform): without, compiled failed
    a = _driven_with_link_queries(monkeypatch, mode, False)
    b = _driven_with_link_queries(monkeypatch, mode, True)
    np.testing.assert_array_equal(a, b)
