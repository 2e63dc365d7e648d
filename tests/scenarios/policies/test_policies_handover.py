"""Hand-over: the learner's replies pass through until T, the labeller's after (cut to its own re-planning interval);
the same seed gives the same episode, and a hand-over after the episode's end is the plain episode bit for bit."""

import numpy as np
import pytest
from forceu_policy_peers import Presser

from scenarios.policies.handover import HandOver, after_handover, before_handover
from twin.spec import ACTION_DIM, FORCE, STATE


class Learner:
    """A scripted learner whose every chunk differs (a changed reply would show); records its resets."""

    replan_steps = 2
    controller = "position"

    def __init__(self, seed=7):
        self.seed, self.resets, self.calls = seed, 0, 0

    def reset(self):
        self.resets += 1
        self.calls = 0

    def infer(self, obs):
        self.calls += 1
        return {"actions": np.full((10, ACTION_DIM), 1e-4 * self.calls, np.float32)}


class Labeller:
    """A scripted labeller: ten-step chunks of -1e-3, re-planning every step as ``expert`` does."""

    replan_steps = 1
    privileged = True

    def __init__(self):
        self.calls, self.resets = 0, 0

    def reset(self):
        self.resets += 1

    def infer(self, obs):
        self.calls += 1
        return {"actions": np.full((10, ACTION_DIM), -1e-3, np.float32), "force_targets": np.full(10, 5.0)}


def _obs(force_n):
    force = np.zeros(6, np.float32)
    force[2] = -force_n  # the probe-axis push is -Fz
    return {STATE: np.zeros(12, np.float32), FORCE: force}


def test_it_hands_over_exactly_at_t_and_passes_every_earlier_reply_through():
    learner, twin, labeller = Learner(), Learner(), Labeller()
    policy = HandOver(learner, labeller, at_s=2.0)
    assert policy.privileged and policy.required_keys is None and policy.controller == "position"
    assert policy.replan_steps == 2  # the episode's interval is the learner's
    for k in range(15):  # 15 calls x 2 executed steps = 30 steps = 2 s at 15 Hz
        reply, plain = policy.infer(_obs(5.0 if k % 2 else 0.0)), twin.infer(_obs(0.0))
        assert np.array_equal(reply["actions"], plain["actions"]) and not policy.handed_over
    reply = policy.infer(_obs(5.0))  # the call at t = 2 s
    assert policy.handed_over and policy.handover["t_s"] == 2.0 and policy.handover["force_n"] == 5.0
    assert learner.calls == 15 and labeller.calls == 1
    assert reply["actions"].shape == (1, ACTION_DIM) and (reply["actions"] == -1e-3).all()  # its own interval
    assert reply["force_targets"].shape == (1,)
    for _ in range(3):  # one executed step per labeller call from now on
        policy.infer(_obs(5.0))
    assert learner.calls == 15 and [line["step"] for line in policy.trace[-4:]] == [30, 31, 32, 33]
    assert [line["actor"] for line in policy.trace] == ["learner"] * 15 + ["labeller"] * 4


def test_the_contact_clock_counts_only_steps_that_end_in_contact():
    policy = HandOver(Learner(), Labeller(), at_s=2.0, clock="contact")
    for k in range(40):  # every other call on the skin: the 15 contact calls' 30 steps take 30 calls in all
        policy.infer(_obs(5.0 if k % 2 else 0.0))
        if policy.handed_over:
            break
    assert k == 29 and policy.handover["step"] == 58


def test_at_zero_is_the_labeller_from_the_start_and_reset_starts_a_new_episode():
    learner, labeller = Learner(), Labeller()
    policy = HandOver(learner, labeller, at_s=0)
    policy.infer(_obs(0.0))
    assert policy.handed_over and learner.calls == 0 and labeller.calls == 1 and policy.handover["t_s"] == 0.0
    policy.reset()
    assert not policy.handed_over and policy.trace == [] and learner.resets == 2 and labeller.resets == 2


def test_after_handover_summarises_what_the_labeller_did():
    trace = [{"actor": "learner", "t_s": 0.0, "force_n": 5.0},
             *({"actor": "labeller", "t_s": 1 + k / 15, "force_n": f, "ok": k == 3, "goal_lateral_mm": 50 - 10 * k}
               for k, f in enumerate((5.0, 0.2, 4.0, 5.0)))]
    summary = after_handover(trace)
    assert summary == {"labeller_calls": 4, "contact_share": 0.75, "lift_offs": 1, "first_ok_s": 1.2,
                       "nearest_lateral_mm": 20, "last_lateral_mm": 20}
    assert after_handover(trace[:1])["labeller_calls"] == 0


def test_before_handover_measures_the_learner_s_acceptable_views():
    oks = [False, True, True, True, False, True, True, False]  # runs of 3 and 2 calls, two steps a call
    trace = [{"actor": "learner", "step": 2 * k, "t_s": 2 * k / 15, "ok": ok} for k, ok in enumerate(oks)]
    trace.append({"actor": "labeller", "step": 16, "t_s": 16 / 15, "ok": True})
    summary = before_handover(trace)
    assert summary == {"ok_share": 5 / 8, "longest_ok_s": 6 / 15, "first_ok_s": 2 / 15}
    assert before_handover(trace[-1:]) == {"ok_share": None, "longest_ok_s": 0.0, "first_ok_s": None}


@pytest.mark.parametrize("kwargs", [{"at_s": -1}, {"at_s": float("nan")}, {"at_s": True}, {"at_s": 5, "clock": "x"}])
def test_bad_handover_settings_are_refused(kwargs):
    with pytest.raises(ValueError, match="hand-over"):
        HandOver(Learner(), Labeller(), **kwargs)
    with pytest.raises(TypeError, match="not a Policy"):
        HandOver(Learner(), object(), at_s=1)


def _episode(policy, seconds):
    from scenarios.runner.episode import EpisodeSpec, run_episode

    return run_episode(policy, EpisodeSpec(task=2, subject=1, seed=5, start_direction=3, max_duration_s=seconds),
                       controller="position")


def test_on_the_twin_the_same_seed_gives_the_same_episode_and_a_late_handover_is_the_plain_one():
    from scenarios.policies.registry import make_policy

    plain = _episode(Presser(), 3.0)
    late = HandOver(Presser(), make_policy("expert"), at_s=60.0)
    unhanded = _episode(late, 3.0)
    assert not late.handed_over and len(late.trace) == 23  # calls every 2 steps over 45 steps
    for key in plain.series:  # privileged keys computed for the wrapper change nothing the learner meets
        np.testing.assert_array_equal(np.asarray(unhanded.series[key]), np.asarray(plain.series[key]), err_msg=key)
    assert unhanded.metrics["force_peak_n"] == plain.metrics["force_peak_n"]
    handed = HandOver(Presser(), make_policy("expert"), at_s=2.0)
    first = _episode(handed, 3.0)
    trace = list(handed.trace)
    assert handed.handover["t_s"] == 2.0 and handed.handover["goal_mm"] > 0 and "visible_frac" in handed.handover
    assert sum(line["actor"] == "labeller" for line in trace) == 15  # 1 s at one step a call
    again = _episode(handed, 3.0)  # the same wrapper, reset by the runner: the same episode
    assert handed.trace == trace and again.metrics["force_peak_n"] == first.metrics["force_peak_n"]
    for key in first.series:
        np.testing.assert_array_equal(np.asarray(again.series[key]), np.asarray(first.series[key]), err_msg=key)
