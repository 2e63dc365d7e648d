"""Task 5's surveying labeller (controllers/survey_labeller.py): its survey order, its choice, its options, and the
Markov labeller it leaves unchanged elsewhere."""

import math

import numpy as np
import pinocchio as pin
import pytest

from controllers.scanners import keys as K
from controllers.scanners.labeller import MarkovLabeller
from controllers.scanners.survey import GOOD_WINDOW, WINDOW_TURNS_RAD, survey_windows
from controllers.survey_labeller import DWELL_STEPS, SurveyLabeller
from scenarios.policies.registry import make_policy, takes_setpoint
from twin.errors import ForceuError
from twin.spec import FORCE, STATE
from twin.views import atlas_plane


def _obs(T_base_probe, force_n, task=5, seed=7, ok=False):
    state = np.zeros(12, np.float32)
    state[6:9], state[9:12] = T_base_probe[:3, 3], pin.log3(T_base_probe[:3, :3])
    force = np.zeros(6, np.float32)
    force[2] = -force_n
    atlas = atlas_plane(task, "obese").T_torso_probe
    goal = atlas.copy()
    goal[:3, 3] += (0.004, 0.01, 0.0)
    return {STATE: state, FORCE: force, K.T_BASE_TORSO: np.eye(4), K.ATLAS_PLANE: atlas, K.STANDARD_PLANE: goal,
            K.TEACHER_TARGET: goal, K.PLANE_QUALITY: {"ok": ok}, K.TASK_ID: task, K.SEED: seed}


class Scripted(SurveyLabeller):
    """Every window counts as reached at once; each frame's score is the window's scripted score."""

    def __init__(self, scores, **kwargs):
        super().__init__(**kwargs)
        self.script, self.visited = scores, []

    def _at(self, T_now, T_goal):
        return self.chosen is None or super()._at(T_now, T_goal)

    def view_score(self, obs):
        if not self.visited or self.visited[-1] != self.index:
            self.visited.append(self.index)
        return self.script[self.index]


def _run_survey(labeller, steps):
    T = atlas_plane(5, "obese").T_torso_probe
    for _ in range(steps):
        labeller.label(_obs(T, 5.0))
    return labeller


def test_the_survey_visits_the_atlas_window_then_the_orbited_ones_in_order():
    T_atlas = atlas_plane(5, "obese").T_torso_probe
    windows = SurveyLabeller().survey_windows(_obs(T_atlas, 0.0))
    expected = survey_windows(5, T_atlas)
    assert len(windows) == 1 + len(expected) == 1 + len(WINDOW_TURNS_RAD)  # obese: both orbits clear the bed
    np.testing.assert_array_equal(windows[0], T_atlas)
    for got, want in zip(windows[1:], expected):
        np.testing.assert_array_equal(got, want)
    lab = _run_survey(Scripted([0.3, 0.2, 0.1]), DWELL_STEPS * 3 + 1)
    assert lab.visited == list(range(len(windows)))  # fixed order, each window once


@pytest.mark.parametrize("scores, chosen", [([0.3, 0.6, 0.4], 1), ([0.3, 0.2, 0.6], 2),
                                            ([0.4, 0.43, 0.42], 0)])  # within MIN_GAIN: the earlier window stays
def test_it_goes_to_the_best_scoring_window(scores, chosen):
    lab = _run_survey(Scripted(scores), DWELL_STEPS * 3 + 1)
    assert lab.scores == pytest.approx(scores) and lab.chosen == chosen
    turn = np.linalg.norm(lab.label(_obs(atlas_plane(5, "obese").T_torso_probe, 5.0))[:, 3:].sum(axis=0))
    if chosen:  # on the atlas window, bound for an orbited one: it turns (the slide's 0.2 rad/s)
        assert turn > math.radians(1.0)
    else:  # it stays on the atlas window and converges on the plane there (no turn)
        assert turn < math.radians(0.01)


def test_a_good_atlas_window_ends_the_survey_there():
    lab = _run_survey(Scripted([GOOD_WINDOW + 0.05, 0.99, 0.99]), DWELL_STEPS + 1)
    assert lab.visited == [0] and lab.chosen == 0 and len(lab.scores) == 1


def test_no_hold_during_the_survey_and_a_new_seed_starts_over():
    lab = Scripted([0.3, 0.2, 0.1])
    T = atlas_plane(5, "obese").T_torso_probe
    for _ in range(DWELL_STEPS + 2):
        lab.label(_obs(T, 5.0, ok=True))  # the privileged view says ok: the survey goes on regardless
    assert lab.index == 1 and lab.chosen is None
    lab.label(_obs(T, 5.0, seed=8))
    assert lab.index == 0 and lab.scores == [] and lab.seed == 8


def test_other_tasks_and_task5_truth_are_the_markov_labels_bit_for_bit():
    rng = np.random.default_rng(1)
    for task, kwargs, extra in ((3, {}, {}), (1, {"hold": "breath"}, {}), (5, {}, {"task5": "truth"})):
        T0 = atlas_plane(task, "obese").T_torso_probe
        for _ in range(4):
            T = T0 @ pin.exp6(rng.normal(0, 0.01, 6)).homogeneous
            for force in (0.0, 5.0):
                obs = _obs(T, force, task=task)
                np.testing.assert_array_equal(SurveyLabeller(**kwargs, **extra).label(obs),
                                              MarkovLabeller(**kwargs).label(obs))


def test_unknown_options_are_refused_with_the_valid_ones():
    with pytest.raises(ValueError, match="task5 must be one of survey, truth"):
        SurveyLabeller(task5="orbit")
    with pytest.raises(ValueError, match="dwell_steps"):
        SurveyLabeller(dwell_steps=0)
    with pytest.raises(ForceuError, match="task5 must be one of survey, truth"):
        make_policy("expert-survey?task5=orbit")
    with pytest.raises(ForceuError, match="unknown option.* windows; valid: .*task5.*hold"):
        make_policy("expert-survey?windows=3")


def test_the_default_expert_is_still_the_markov_labeller():
    assert type(make_policy("expert")) is MarkovLabeller
    assert isinstance(make_policy("expert-survey"), SurveyLabeller)
    assert takes_setpoint("expert-survey") and takes_setpoint("expert")


def _off_window():
    """A probe on the skin 15 mm off the atlas window: the survey's label slides towards it."""
    T = atlas_plane(5, "obese").T_torso_probe.copy()
    T[:3, 3] += T[:3, :3] @ np.array([0.015, 0.0, 0.0])
    return T


@pytest.mark.parametrize("ok", [True, False])
def test_hold_at_acceptable_holds_on_an_acceptable_view_and_else_labels_the_survey(ok):
    T = _off_window()
    default, holding = SurveyLabeller(), SurveyLabeller(hold_at="acceptable")
    for step in range(3):
        want, got = default.label(_obs(T, 5.0, ok=ok)), holding.label(_obs(T, 5.0, ok=ok))
        assert np.abs(want[:, :2]).sum() > 1e-4  # the survey slides to the atlas window, acceptable or not
        if ok:  # the hold: no lateral or angular motion, the probe axis still the force loop's
            np.testing.assert_array_equal(got[:, [0, 1, 3, 4, 5]], 0.0)
            np.testing.assert_array_equal(got[:, 2], want[:, 2])
        else:
            np.testing.assert_array_equal(got, want)
    # the survey runs on underneath the hold: the same place in its order as the default's
    assert (holding.index, holding.move_steps, holding.arrived) == (default.index, default.move_steps, default.arrived)


def test_hold_at_acceptable_uses_the_hold_rule_and_leaves_other_tasks_alone():
    T = _off_window()
    breath = SurveyLabeller(hold_at="acceptable", hold="breath")
    obs = _obs(T, 5.0, ok=True)
    obs[K.PLANE_QUALITY] = {"ok": True, "ok_breath": False}  # acceptable now, not through the breath
    np.testing.assert_array_equal(breath.label(obs), SurveyLabeller(hold="breath").label(obs))
    obs3 = _obs(atlas_plane(3, "obese").T_torso_probe, 5.0, task=3, ok=True)
    np.testing.assert_array_equal(SurveyLabeller(hold_at="acceptable").label(obs3), MarkovLabeller().label(obs3))


def test_hold_at_refuses_unknown_values_naming_the_valid_ones():
    with pytest.raises(ValueError, match="hold_at must be one of chosen, acceptable, got 'always'"):
        SurveyLabeller(hold_at="always")
    with pytest.raises(ForceuError, match="hold_at must be one of chosen, acceptable"):
        make_policy("expert-survey?hold_at=view")
    assert make_policy("expert-survey?hold_at=acceptable").hold_at == "acceptable"
    assert make_policy("expert-survey").hold_at == "chosen"
