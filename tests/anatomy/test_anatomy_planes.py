"""Standard planes: geometry of the target pose, the plane error, the atlas prior."""

import math

import numpy as np
import pytest

from twin.anatomy import make_subject
from twin.views import atlas_plane, plane_error, standard_plane
from twin.probe import DEFAULT_PROBE
from twin.errors import UnknownNameError
from twin.tasks import TASKS


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


@pytest.mark.parametrize("task_id", [1, 2, 3, 4, 5])
def test_standard_plane_pose_touches_the_skin_and_has_zero_error(task_id):
    s = make_subject(1)
    plane = standard_plane(s, task_id)
    T = plane.T_torso_probe
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
    # contact onset: the deepest point of the face lies on the skin (within 0.05 mm)
    th = np.linspace(-DEFAULT_PROBE.half_sector, DEFAULT_PROBE.half_sector, 65)
    face = np.concatenate([DEFAULT_PROBE.face_points(th, y) for y in (-0.01, 0.0, 0.01)])
    d, _ = s.shape.signed_distance(face @ R.T + T[:3, 3])
    assert abs(d.min()) < 5e-5
    angle, offset = plane_error(s, task_id, T)
    assert angle < 1e-6 and offset < 1e-9  # acos of a unit dot product: ~1e-8 rad of rounding
    assert np.allclose(plane.normal, R[:, 1])


def test_plane_error_measures_tilt_and_offset():
    s = make_subject(2)
    T = standard_plane(s, 1).T_torso_probe.copy()
    tilted = T.copy()
    tilted[:3, :3] = _rot(T[:3, 2], math.radians(20.0)) @ T[:3, :3]  # rotate about the probe axis
    angle, _ = plane_error(s, 1, tilted)
    assert angle == pytest.approx(math.radians(20.0), abs=1e-9)
    moved = T.copy()
    moved[:3, 3] += 0.007 * T[:3, 1]
    assert plane_error(s, 1, moved)[1] == pytest.approx(0.007, abs=1e-9)


def test_long_axis_view_error_ignores_rotation_about_the_kidney_axis():
    s = make_subject(0)
    T = standard_plane(s, 4).T_torso_probe.copy()
    e = s.anatomy.landmarks["left_kidney_axis"]
    centre = s.anatomy.landmarks["left_kidney_centre"]
    R = _rot(e, math.radians(25.0))
    turned = T.copy()
    turned[:3, :3] = R @ T[:3, :3]
    turned[:3, 3] = centre + R @ (T[:3, 3] - centre)
    angle, offset = plane_error(s, 4, turned)
    assert angle < 1e-6 and offset < 1e-6  # still a plane through the long axis
    tilted = T.copy()
    tilted[:3, :3] = _rot(T[:3, 2], math.radians(12.0)) @ T[:3, :3]
    assert plane_error(s, 4, tilted)[0] > TASKS[4].tolerance.angle_rad


def test_atlas_plane_is_a_prior_not_the_subjects_plane():
    s = make_subject(6)  # obese
    atlas = atlas_plane(4, s.body_type)
    truth = standard_plane(s, 4)
    gap = np.linalg.norm(atlas.T_torso_probe[:3, 3] - truth.T_torso_probe[:3, 3])
    assert 1e-4 < gap < 0.06
    assert atlas.subject_name == "atlas-obese"
    assert atlas_plane(4, "obese") is atlas  # memoised on the population-mean subject


def test_unknown_task_lists_valid_ids():
    with pytest.raises(UnknownNameError, match="Valid: 1, 2, 3, 4, 5"):
        standard_plane(make_subject(0), 9)


def _turn(Ra, Rb) -> float:
    return math.acos(min(1.0, max(-1.0, (float(np.trace(Ra.T @ Rb)) - 1.0) / 2.0)))


def test_the_nearest_clear_window_is_a_clear_candidate_nearer_the_atlas_that_the_criterion_accepts():
    """Subject 24 (obese): the standard plane's window is 0.70 rad from the atlas's, and a window 0.08 rad from it
    is clear too; ``nearest_clear_plane`` takes that one. Both image the kidney's transverse plane through the
    hilum, so the task-5 criterion accepts it (plane error and the visible section at 5 N)."""
    from twin.views.planes import WINDOW_FORCE_N, pose_at_force, window_shares
    from twin.views.windows import CLEAR_SECTION, CLEAR_SHARE, nearest_clear_plane
    from twin.breathing import Breathing
    from twin.views import plane_quality
    from twin.ultrasound.simulator import UltrasoundSimulator

    s = make_subject(24)
    atlas, truth = atlas_plane(5, s.body_type).T_torso_probe, standard_plane(s, 5)
    near = nearest_clear_plane(s, 5, atlas)
    assert nearest_clear_plane(s, 5, atlas) is near  # memoised
    cands, seen, section = window_shares(s, 5)
    share = seen / np.maximum(section, 1.0)
    i = next(k for k, (T, _, _) in enumerate(cands) if np.array_equal(T, near.T_torso_probe))
    assert share[i] >= CLEAR_SHARE
    turn_near = _turn(atlas[:3, :3], near.T_torso_probe[:3, :3])
    turn_std = _turn(atlas[:3, :3], truth.T_torso_probe[:3, :3])
    assert turn_near < 0.15 < 0.6 < turn_std
    best = max(section[k] for k, (T, _, _) in enumerate(cands) if np.array_equal(T, truth.T_torso_probe))
    clear = [k for k in range(len(cands)) if share[k] >= CLEAR_SHARE and section[k] >= CLEAR_SECTION * best]
    assert all(_turn(atlas[:3, :3], cands[k][0][:3, :3]) >= turn_near - 1e-12 for k in clear)
    angle, offset = plane_error(s, 5, near.T_torso_probe)
    assert angle < TASKS[5].tolerance.angle_rad and offset < TASKS[5].tolerance.offset_m
    sim = UltrasoundSimulator(s, size=(128, 128), breathing=Breathing("none"))
    T = pose_at_force(s, near.T_torso_probe, WINDOW_FORCE_N)
    q = plane_quality(sim.render(T, WINDOW_FORCE_N).labels, s, 5, T, 0.0, None)
    assert q.ok and q.visible_frac >= 0.6


def test_the_nearest_clear_window_is_the_standard_plane_where_tasks_have_no_windows_or_it_gains_little():
    """Tasks 1-4, and task 5 where no clear window is ``MIN_TURN_GAIN_RAD`` nearer the atlas than the standard
    one (subject 28: its standard window is 0.68 rad from the atlas, the nearest clear one 0.62, and the
    labeller could not hold an acceptable view there)."""
    from twin.views.windows import nearest_clear_plane

    s = make_subject(3)
    for task in (1, 2, 3, 4, 5):
        assert nearest_clear_plane(s, task, atlas_plane(task, s.body_type).T_torso_probe) is standard_plane(s, task)
    s = make_subject(28)
    assert nearest_clear_plane(s, 5, atlas_plane(5, s.body_type).T_torso_probe) is standard_plane(s, 5)
    with pytest.raises(UnknownNameError):
        nearest_clear_plane(s, 9, np.eye(4))
