"""The task contract: one Task per standard plane, and Task.evaluate as the success rule."""

import math

import pytest

from twin.errors import UnknownNameError
from twin.tasks import TASKS, Evaluation, task_by_name

GOOD = {"visible_frac": 0.9, "angle_err_rad": 0.01, "offset_err_m": 0.001}


def test_five_tasks_with_their_instruction_tolerance_and_band():
    assert sorted(TASKS) == [1, 2, 3, 4, 5]
    for task_id, task in TASKS.items():
        assert task.id == task_id and task.instruction.startswith("acquire the ")
        assert task.force_band_n == (3.0, 8.0) and task.hold_steps == 15  # 1 s at 15 Hz
        assert task.organ in task.target_labels or task.organ == "left_kidney"
    assert TASKS[1].tolerance.offset_m == 0.005 and TASKS[5].tolerance.roi_m == 0.03
    assert "renal_vessel" in TASKS[5].target_labels and "renal_vessel" not in TASKS[4].target_labels


def test_task_by_name_takes_ids_and_names_and_lists_the_valid_ones():
    assert task_by_name(4) is task_by_name("4") is task_by_name("left_kidney_long_axis") is TASKS[4]
    with pytest.raises(UnknownNameError, match="Did you mean 'aorta_sagittal'"):
        task_by_name("aorta_sagital")


@pytest.mark.parametrize("quality, force, contact, failed", [
    ({**GOOD, "visible_frac": 0.59}, 5.0, 1, "plane_ok"),
    ({**GOOD, "angle_err_rad": math.radians(10.5)}, 5.0, 1, "plane_ok"),
    ({**GOOD, "offset_err_m": 0.0051}, 5.0, 1, "plane_ok"),
    (GOOD, 2.99, 1, "force_in_band"),
    (GOOD, 8.01, 1, "force_in_band"),
    (GOOD, 5.0, 0, "contact"),
])
def test_each_condition_fails_on_its_own_and_resets_the_hold(quality, force, contact, failed):
    verdict = TASKS[1].evaluate(quality, force, contact, held_steps=14)
    assert not getattr(verdict, failed) and not verdict.acceptable
    assert verdict.held_steps == 0 and not verdict.success
    others = {"plane_ok", "force_in_band", "contact"} - {failed}
    assert all(getattr(verdict, name) for name in others)


def test_success_at_the_step_that_completes_the_hold():
    task, held, verdicts = TASKS[2], 0, []
    for _ in range(task.hold_steps):
        verdict = task.evaluate(GOOD, 3.0, 1, held)  # the band's edges count as in band
        held = verdict.held_steps
        verdicts.append(verdict)
    assert [v.success for v in verdicts] == [False] * (task.hold_steps - 1) + [True]
    assert verdicts[-1] == Evaluation(True, True, True, task.hold_steps, True)


def test_tolerances_differ_per_task():
    wide = {**GOOD, "angle_err_rad": math.radians(12.0), "offset_err_m": 0.009}
    assert TASKS[2].evaluate(wide, 5.0, 1).plane_ok  # 15°, 10 mm
    assert not TASKS[4].evaluate(wide, 5.0, 1).plane_ok  # 10°, 8 mm


def test_view_score_clips_each_error_term():
    assert TASKS[1].view_score(GOOD) == pytest.approx(0.9 - 0.01 / math.radians(30) - 0.001 / 0.03)
    assert TASKS[1].view_score({"visible_frac": 0.0, "angle_err_rad": 3.0, "offset_err_m": 1.0}) == -2.0


def test_describe_states_each_tasks_numbers():
    assert TASKS[5].describe() == ("task 5: at least 60 % of the target's section visible within 3 cm of the landmark, "
                                   "the imaging plane within 10° of the standard plane and 8 mm of its landmark, "
                                   "3–8 N in skin contact, all held 1 s")
    assert "within" not in TASKS[1].describe().split("visible")[0]  # no ROI for the whole aorta
