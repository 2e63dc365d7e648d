"""scripts/survey_hold_labels.py counts the frames where the Markov label holds on the skin and the survey's slides
or turns, per episode, and refuses roots of different frames."""

import numpy as np
import pytest


@pytest.fixture(scope="module")
def hold(load_script):
    return load_script("survey_hold_labels")


def test_slides_are_counted_only_where_the_markov_label_holds_on_the_skin(hold):
    step = np.zeros(6)
    slide = np.array([0.8e-3, 0, 0, 0, 0, 0])
    turn = np.array([0, 0, 0, 0, 0, np.radians(0.5)])
    markov = np.stack([step, step, step, slide, step])
    survey = np.stack([slide, turn, step, slide, slide])
    stage = np.array([1, 1, 1, 1, 0])          # the last frame is off the skin
    episode = np.array([0, 0, 1, 1, 1])
    out = hold.hold_disagreement(markov, survey, stage, episode)
    assert (out["markov_holds"], out["survey_slides_there"]) == (3, 2)
    assert out["episodes"][0] == {"frames": 2, "markov_holds": 2, "survey_slides_there": 2}
    assert out["episodes"][1] == {"frames": 3, "markov_holds": 1, "survey_slides_there": 0}


def test_roots_of_different_frames_are_refused(hold):
    with pytest.raises(ValueError, match="same frames"):
        hold.hold_disagreement(np.zeros((3, 6)), np.zeros((2, 6)), np.ones(3), np.zeros(3))
