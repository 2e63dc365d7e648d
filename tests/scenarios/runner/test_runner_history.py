"""An episode does not depend on what its process ran before it: no first-time computation inside a timed policy call.

The supervisor holds a chunk whose policy call took longer than its deadline (1 s). A scanner that computed
something expensive for the first time inside a call (the atlas planes of every body type, about a second each)
met that deadline only in a fresh process, so the same seed gave another episode after another episode had run.
"""

import dataclasses

import numpy as np
import pytest

import controllers.perception.segmenter as segmenter
from controllers.safety import SafetyLimits
import twin.views.planes as planes
from scenarios.policies.registry import default_controller, make_policy
from scenarios.runner.episode import EpisodeSpec, run_episode
from twin.anatomy.subjects import make_subject, mean_subject
from twin.world import process_world

# an obese validation-pool subject on task 5: the scanners' survey looks its atlas up at contact (about 2.9 s in)
EPISODE = EpisodeSpec(task=5, subject=194, seed=5042, body_type="obese", start_direction=1, max_duration_s=4.0)
OTHER = EpisodeSpec(task=5, subject=173, seed=5039, body_type="obese", lying_position="lower", start_direction=5,
                    max_duration_s=3.0)


def _cold_caches() -> None:
    """Forget every subject, atlas and plane this process computed (as a fresh worker process would)."""
    make_subject.cache_clear()
    mean_subject.cache_clear()
    segmenter._ATLASES.clear()


def _run(name: str, episode: EpisodeSpec, deadline_s: float | None = None):
    policy = make_policy(name)
    safety = None if deadline_s is None else SafetyLimits(deadline_s=deadline_s)
    return run_episode(policy, episode, controller=default_controller(policy), world=process_world(), safety=safety)


@pytest.mark.parametrize("name, task", [("hybrid", 5), ("hybrid?perception=learned", 2)])
def test_no_plane_is_computed_inside_a_policy_call(monkeypatch, name, task):
    _cold_caches()
    inside, computed_inside = [False], []
    real_shares = planes.window_shares

    def counting_shares(subject, task_id):
        if inside[0]:
            computed_inside.append((subject.name, task_id))
        return real_shares(subject, task_id)

    monkeypatch.setattr(planes, "window_shares", counting_shares)
    policy = make_policy(name)
    real_infer = policy.infer

    def timed_infer(obs):
        inside[0] = True
        try:
            return real_infer(obs)
        finally:
            inside[0] = False

    policy.infer = timed_infer
    episode = dataclasses.replace(EPISODE, task=task)
    result = run_episode(policy, episode, controller=default_controller(policy), world=process_world())
    assert segmenter._ATLASES, "the scanner never looked its atlas up: the check saw nothing"
    assert computed_inside == []
    assert "deadline" not in result.metrics["interventions"]


def _series_in_a_fresh_process(name: str, episode: EpisodeSpec, deadline_s: float) -> tuple[dict, dict]:
    """(series, metrics) of the episode in a new interpreter, as a sweep's spawned worker runs its first episode."""
    result = _run(name, episode, deadline_s)
    return {k: np.asarray(v) for k, v in result.series.items()}, result.metrics


def test_an_episode_in_a_fresh_process_equals_the_same_episode_after_another():
    import multiprocessing

    # a deadline tighter than the supervisor's 1 s, so a first-time computation in a call shows on a fast host
    # too (the scanners answer in milliseconds: forceu bench)
    deadline_s = 0.25
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        alone, alone_metrics = pool.apply(_series_in_a_fresh_process, ("hybrid", EPISODE, deadline_s))
    _run("hybrid", OTHER, deadline_s)
    after = _run("hybrid", EPISODE, deadline_s)
    assert "deadline" not in after.metrics["interventions"]
    assert np.max(alone["normal_force"]) > 1.0  # it reached the skin, where the survey runs
    assert alone.keys() == after.series.keys()
    for key in alone:
        assert np.array_equal(alone[key], after.series[key], equal_nan=True), key
    drop = ("wall_s", "policy_latency_ms")
    assert {k: v for k, v in alone_metrics.items() if k not in drop} == \
        {k: v for k, v in after.metrics.items() if k not in drop}


def test_a_reused_vla_policy_gives_the_same_episode_after_another():
    """The checkpoint selection builds a policy once per process and resets it for each episode."""
    from scenarios.dataset.validation import validation_episodes

    first, target = (dataclasses.replace(e, max_duration_s=3.0) for e in validation_episodes(8, "stratified")[5:8:2])
    name = "vla:checkpoints/forceu-vla+pool-dagger"
    alone = _run(name, target)
    policy = make_policy(name)
    for episode in (first, target):
        after = run_episode(policy, episode, controller=default_controller(policy), world=process_world())
    assert np.max(alone.series["normal_force"]) > 1.0
    for key in alone.series:
        assert np.array_equal(alone.series[key], after.series[key], equal_nan=True), key
