"""The success set (twin.views.success_set): the criterion's acceptable poses, the teacher's target, its margin."""

import math

import numpy as np
import pytest

from twin.anatomy import make_subject
from twin.tasks import TASKS
from twin.views.success_set import (MARGIN_STEPS_M, TARGET_SLACK, ViewJudge, pose_distance, probe_move, slack,
                                    success_set, teacher_target, teacher_view)


def test_slack_is_nonnegative_exactly_when_the_view_passes():
    tol = TASKS[5].tolerance
    for visible, angle, offset in [(0.6, 0.0, 0.0), (0.59, 0.0, 0.0), (1.0, tol.angle_rad, 0.0),
                                   (1.0, tol.angle_rad * 1.01, 0.0), (0.8, 0.05, tol.offset_m * 0.99),
                                   (0.8, 0.05, tol.offset_m * 1.01)]:
        assert (slack(visible, angle, offset, tol) >= 0) == TASKS[5].view_ok(visible, angle, offset)
    assert slack(1.0, 0.0, 0.0, tol) == pytest.approx(1.0)
    assert slack(math.nan, 0.5 * tol.angle_rad, 0.0, tol) == pytest.approx(0.5)  # geometric terms only


def test_probe_moves_undo_and_compose_as_rigid_transforms():
    for move in ("sx", "sy", "yaw", "fan", "rock"):
        T = probe_move(move, 0.03)
        assert np.allclose(T @ probe_move(move, -0.03), np.eye(4))
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))
    assert np.allclose(probe_move("sy", 0.004)[:3, 3], (0.0, 0.004, 0.0))
    assert pose_distance(np.eye(4), probe_move("rock", 0.2)) == pytest.approx((0.0, 0.2))


def test_subject_102_task_5_fails_at_the_standard_plane_and_has_an_acceptable_pose_near_it():
    result = success_set(make_subject(102, "normal"), 5)
    assert not result.standard_ok and result.standard.visible_frac < 0.6  # docs/control.md: 0.32-0.57
    assert result.acceptable and result.target.ok and result.target.slack >= TARGET_SLACK
    dist_m, rot_rad = result.target_distance
    assert dist_m < 0.02 and rot_rad < math.radians(5.0)
    assert result.target_margin.m >= MARGIN_STEPS_M[0] and result.target_margin.rad > 0.0
    # the margin is real: each move by the margin still passes, judged afresh
    judge = ViewJudge(make_subject(102, "normal"), 5)
    for move, amount in result.target_margin.per_move.items():
        sign = 1.0 if move.endswith("+") else -1.0
        assert judge.moved(result.target.T_torso_probe, move[:-1], sign * amount).ok
    assert np.allclose(teacher_target(make_subject(102, "normal"), 5), result.target.T_torso_probe)


def test_where_the_standard_plane_passes_it_is_the_target_exactly():
    subject = make_subject(101, "slim")
    result = success_set(subject, 5)
    plane = result.standard.T_torso_probe
    assert result.standard_ok and result.acceptable
    assert np.array_equal(result.target.T_torso_probe, plane) and result.target_distance == (0.0, 0.0)
    assert np.array_equal(teacher_target(subject, 5), plane)
    assert result.target_margin.m > 0.0 and result.best.slack >= result.standard.slack


@pytest.mark.parametrize("subject_id,task", [(0, 1), (3, 2), (5, 3), (7, 4), (2, 5), (8, 5)])
def test_the_labellers_target_passes_on_training_subjects(subject_id, task):
    assert teacher_view(make_subject(subject_id), task).ok


def test_a_pair_is_called_a_defect_only_after_every_window_was_searched(monkeypatch):
    # Subject 605 scanned normal, task 5: the standard plane fails and the three best-ranked windows' searches find
    # no acceptable view (the atlas of 549-648 listed it as a twin defect); another window of the task has one.
    import twin.views.success_set as ss

    seeded = ss.window_seeds
    calls = []
    monkeypatch.setattr(ss, "window_seeds", lambda judge, n=ss.SEEDS: calls.append(n) or seeded(judge, n))
    result = ss.success_set(make_subject(605, "normal"), 5)
    assert not result.standard.ok and calls == [ss.SEEDS, None]
    assert result.acceptable and result.target.ok
    judge = ss.ViewJudge(make_subject(605, "normal"), 5)
    three = [ss.compass(judge, v) for v in (judge.view(judge.plane.T_torso_probe, seated=True), *seeded(judge))]
    assert not any(v.ok for v in three)  # all the search looked at before every window was a seed
