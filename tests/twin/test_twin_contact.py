"""The compliant tissue contact: smooth, monotonic, damped, per body type, no jumps under tilt or slide."""

import numpy as np
import pytest

from twin.body import skin_pose
from twin.contact import TISSUE_BY_BODY, ContactModel, bare_subject
from twin.probe import DEFAULT_PROBE

from contact_poses import random_touching_poses, true_indentation as _true_indentation


def _model(body_type="normal"):
    s = bare_subject(body_type)
    return s, ContactModel(s.shape, s.tissue, DEFAULT_PROBE, 0.002)


def _static(m, T, **kw):
    """Evaluate at rest after a teleport: twice, so the damping sees zero indentation rate."""
    m.reset()
    m.evaluate(T[:3, :3], tuple(T[:3, 3]), **kw)
    return m.evaluate(T[:3, :3], tuple(T[:3, 3]), **kw)


def _press(T, depth_m):
    T = T.copy()
    T[:3, 3] += depth_m * T[:3, 2]
    return T


@pytest.mark.parametrize("body_type,lo,hi", [("slim", 1.0, 2.6), ("normal", 1.0, 2.6), ("obese", 0.6, 1.6)])
def test_stiffness_near_5n_in_design_range(body_type, lo, hi):
    tissue = TISSUE_BY_BODY[body_type]
    delta = tissue.indentation_for(5.0)
    assert lo <= tissue.stiffness(delta) / 1000.0 <= hi  # N/mm
    assert 0.002 <= delta <= (0.010 if body_type == "obese" else 0.005)


def test_obese_softer_and_deeper_than_normal():
    assert TISSUE_BY_BODY["obese"].indentation_for(5) > 1.5 * TISSUE_BY_BODY["normal"].indentation_for(5)


def test_force_smooth_monotonic_in_indentation():
    s, m = _model()
    T = skin_pose(s.shape, 0.05, 0.2)
    depths = np.linspace(-0.002, 0.010, 121)
    forces = []
    for d in depths:
        forces.append(_static(m, _press(T, d)).normal_force_n)
    forces = np.array(forces)
    assert np.all(np.diff(forces) >= 0)
    assert forces[0] == 0 and forces[-1] > 15
    stiffness = np.diff(forces) / np.diff(depths)
    assert np.all(np.diff(stiffness[depths[:-1] > 1e-5]) > 0)  # stiffens with depth


def _at_true_depth(shape, T, depth):
    """Translate T along the probe axis until the face's true deepest point is ``depth`` below the skin."""
    for _ in range(4):
        T = _press(T, depth - _true_indentation(shape, T))
    return T


def test_tilt_and_slide_at_constant_indentation_do_not_jump():
    s, m = _model()
    depth = s.tissue.indentation_for(5.0)
    forces, truth = [], []
    m.reset()
    for yaw in (0.0, 1.2):  # tilt in the imaging plane, then in a plane 69° from it, swept as a robot would
        for tilt in np.concatenate([np.linspace(0, 0.5, 26), np.linspace(0.5, -0.5, 51)]):
            T = _at_true_depth(s.shape, skin_pose(s.shape, 0.05, 0.15, tilt_rad=tilt, yaw_rad=yaw), depth)
            m._last_indentation = depth  # quasi-static: no damping force
            forces.append(m.evaluate(T[:3, :3], tuple(T[:3, 3])).normal_force_n)
    for x in np.linspace(-0.1, 0.2, 61):  # slide along the body while moving round towards the flank
        T = _at_true_depth(s.shape, skin_pose(s.shape, x, 0.15 + 2 * x), depth)
        m._last_indentation = depth
        forces.append(m.evaluate(T[:3, :3], tuple(T[:3, 3])).normal_force_n)
    forces = np.array(forces)
    assert np.max(np.abs(forces - 5.0)) <= 0.3
    assert np.max(np.abs(np.diff(forces))) < 0.05  # no jump between neighbouring poses


def test_damping_resists_pressing_and_friction_opposes_sliding():
    s, m = _model()
    T = _press(skin_pose(s.shape, 0.05, 0.0), s.tissue.indentation_for(5.0))
    m.reset()
    m._last_indentation = s.tissue.indentation_for(5.0) - 0.00002  # pressing at 1 cm/s
    pressing = m.evaluate(T[:3, :3], tuple(T[:3, 3]))
    assert pressing.normal_force_n > 5.0 * 1.1
    m._last_indentation = s.tissue.indentation_for(5.0)
    sliding = m.evaluate(T[:3, :3], tuple(T[:3, 3]), v_torso_point=np.array([0.01, 0.0, 0.0]))
    friction = np.asarray(sliding.force) - sliding.normal_force_n * np.asarray(sliding.normal)
    assert friction[0] < 0  # against the motion along +x
    assert np.linalg.norm(friction) == pytest.approx(s.tissue.friction * sliding.normal_force_n, rel=0.01)
    assert sliding.normal_force_n == pytest.approx(5.0, abs=0.05)


def _true_depth_lifted(shape, R, p, lift):
    """The brute-force reference of ``_true_indentation`` at a pose (R, p) and a breathing lift."""
    th = np.linspace(-DEFAULT_PROBE.half_sector, DEFAULT_PROBE.half_sector, 241)
    pts = np.concatenate([DEFAULT_PROBE.face_points(th, y) for y in np.linspace(-0.01, 0.01, 21)])
    d, _ = shape.signed_distance(pts @ np.asarray(R).T + np.asarray(p), lift)
    return -float(d.min())


# One tick of t4-slim-011 (subject 211, task 4, lying lower; π0.5 on the Python tick at f7fa885, 85.962 s): the
# probe axis 119° from the inward skin normal, so only the arc's ends can touch; seeded with the last tick's normal
# the search's passes alternated between the two ends and returned the one 8.5 mm above the skin, tick after tick
# (docs/twin.md, "The contact chatter").
_BISTABLE_R = (-0.3780947717241028, -0.45768845967757654, -0.804714618652393, 0.8499114093421685,
               0.1729898075293963, -0.49771992401445175, 0.3670080923697839, -0.8721214367098827, 0.3235881020157916)
_BISTABLE_P = (-0.04609225183725357, -0.10127782821655273, 0.15665014982223513)
_BISTABLE_LIFT, _BISTABLE_HINT = 0.0013887788793620142, (-0.0, -0.35685290433528516, 0.9341605882649255)


def test_search_beyond_the_sector_finds_the_deeper_arc_end():
    from twin.anatomy.subjects import make_subject

    s = make_subject(211, "slim")
    m = ContactModel(s.shape, s.tissue, DEFAULT_PROBE, 0.002)
    R = np.array(_BISTABLE_R).reshape(3, 3)
    truth = _true_depth_lifted(s.shape, R, _BISTABLE_P, _BISTABLE_LIFT)
    _, d, n = m.deepest_point(_BISTABLE_R, _BISTABLE_P, _BISTABLE_LIFT, _BISTABLE_HINT)
    assert -d == pytest.approx(truth, abs=1e-4)  # the search had returned −8.47 mm against the true −0.76 mm
    for _ in range(4):  # and it stays there, re-seeded with its own answer, tick after tick
        _, d, n = m.deepest_point(_BISTABLE_R, _BISTABLE_P, _BISTABLE_LIFT, n)
        assert -d == pytest.approx(truth, abs=1e-4)


@pytest.mark.parametrize("body_type", ["slim", "obese"])
def test_deepest_point_is_the_brute_forces_in_any_orientation_tick_after_tick(body_type):
    """A still probe in 300 random orientations, evaluated four ticks running as the world does (each seeded by
    the last): every tick's depth is the dense grid's within 0.2 mm. Before the arc scan, 5-7 % of such poses
    alternated between two answers tick to tick, some in and out of contact."""
    s, m = _model(body_type)
    for T in random_touching_poses(s.shape, 300):
        truth = _true_indentation(s.shape, T)
        m.reset()
        for _ in range(4):
            assert m.evaluate(T[:3, :3], tuple(T[:3, 3])).indentation_m == pytest.approx(truth, abs=2e-4)
