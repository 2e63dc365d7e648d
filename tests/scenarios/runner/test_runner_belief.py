"""The policy's own view belief per step (scenarios.runner.belief): aligned with the series, absent where the policy
states none, and reading it changes nothing the policy does."""

import math

import numpy as np
import pytest

from scenarios.runner.belief import BeliefLog
from scenarios.runner.episode import EpisodeSpec, run_episode
from scenarios.sweep.engine import BELIEF_KEYS


class _Believer:
    def __init__(self):
        self.calls = 0

    def view_belief(self):
        self.calls += 1
        return {"scanner_score": 0.5 * self.calls} if self.calls != 2 else None


def test_belief_rows_follow_the_steps_and_leave_unasked_steps_nan():
    log = BeliefLog(_Believer())
    for called in (True, True, False, True):  # the third step: no call (between re-plans, or the last step)
        log.on_step(None)
        if called:
            log.on_chunk(0.001, True)
    score = log.series()["scanner_score"]
    assert score.shape == (4,)
    assert score[0] == 0.5 and math.isnan(score[1]) and math.isnan(score[2]) and score[3] == 1.5


def test_a_policy_without_a_belief_adds_no_series_key():
    log = BeliefLog(object())
    log.on_step(None)
    log.on_chunk(0.001, True)
    assert log.series() == {}


def test_the_oracle_scanner_states_no_belief():
    from scenarios.policies.registry import make_policy

    assert make_policy("hybrid").view_belief() is None


@pytest.fixture(scope="module")
def learned_task5():
    pytest.importorskip("torch")  # the learned segmentation needs the vla extra
    from scenarios.policies.registry import default_controller, make_policy

    def run(with_belief: bool):
        policy = make_policy("hybrid?perception=learned")
        if not with_belief:
            policy.view_belief = None  # the runner finds nothing to ask
        spec = EpisodeSpec(task=5, subject=10, seed=5, start_direction=0, max_duration_s=9.0)
        return policy, run_episode(policy, spec, controller=default_controller(policy))
    return run


def test_learned_scanner_records_its_score_per_step_without_changing_the_episode(learned_task5):
    policy, with_belief = learned_task5(True)
    _, without = learned_task5(False)
    assert not any(k.startswith("scanner_") for k in without.series)
    for key, values in without.series.items():  # recording the belief changed nothing
        np.testing.assert_array_equal(with_belief.series[key], values, err_msg=key)
    # a sweep record keeps exactly the keys the scanner states (scenarios.sweep.engine.BELIEF_KEYS)
    assert {k for k in with_belief.series if k.startswith("scanner_")} == set(BELIEF_KEYS)
    n = with_belief.series["visible_frac"].size
    score, phase = with_belief.series["scanner_score"], with_belief.series["scanner_phase"]
    assert score.shape == phase.shape == (n,)
    assert math.isnan(score[-1])  # the last step: no call
    swept = phase == 3  # BELIEF_PHASES.index("sweep")
    assert "sweep" in policy.history and swept.any()
    assert np.isfinite(score[swept]).mean() > 0.9  # the sweep scores every frame but a window's transit
    assert np.all(np.isnan(score[phase == 0]))  # the approach scores nothing
    share = with_belief.series["scanner_share"]
    assert np.all((share[np.isfinite(share)] >= 0.0) & (share[np.isfinite(share)] <= 1.0))
