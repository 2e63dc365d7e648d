"""The validation episodes: the crossed layout reaches every (task, subject) pair; the paired one is unchanged; the
stratified one oversamples what fails over the whole pool; none scans a protocol's subjects."""

import pytest

from scenarios.dataset.validation import FIRST_TEN, validation_episodes
from scenarios.protocol.pools import VALIDATION_SUBJECTS, SubjectPoolError


def test_the_crossed_layout_covers_every_task_on_every_validation_subject():
    episodes = validation_episodes(50)
    assert episodes == validation_episodes(50, "crossed")  # the default
    assert {(e.task, e.subject) for e in episodes} == {(t, s) for t in range(1, 6) for s in FIRST_TEN}
    twice = validation_episodes(100, "crossed")
    assert twice[:50] == episodes  # a longer validation starts with the shorter one
    assert len({(e.task, e.subject, e.start_direction, e.lying_position) for e in twice}) == 100


def test_the_paired_layout_is_the_one_of_earlier_sessions():
    episodes = validation_episodes(30, "paired")
    assert [(e.task, e.subject, e.seed, e.start_direction, e.lying_position) for e in episodes[:6]] == [
        (1, 10, 1000, 0, "nominal"), (2, 13, 1001, 3, "nominal"), (3, 16, 1002, 6, "nominal"),
        (4, 19, 1003, 1, "nominal"), (5, 12, 1004, 4, "nominal"), (1, 15, 1005, 7, "higher")]
    assert {e.subject for e in validation_episodes(300, "paired") if e.task == 5} == {12, 17}  # why "crossed" exists


def test_the_bodies_layout_weights_the_body_types_as_the_protocols_do():
    """The crossed episodes, each with a body type: a third each (slim first), every task in every body type."""
    import collections

    from twin.anatomy import make_subject

    crossed, bodies = validation_episodes(90), validation_episodes(90, "bodies")
    assert [(e.task, e.subject, e.seed, e.start_direction, e.lying_position) for e in bodies] == \
        [(e.task, e.subject, e.seed, e.start_direction, e.lying_position) for e in crossed]
    assert all(e.body_type is None for e in crossed)
    assert collections.Counter(e.body_type for e in bodies) == {"slim": 30, "normal": 30, "obese": 30}
    assert {(e.task, e.body_type) for e in bodies[:15]} == {(t, "slim") for t in range(1, 6)}
    assert collections.Counter((e.task, e.body_type) for e in bodies) == {(t, b): 6 for t in range(1, 6)
                                                                        for b in ("slim", "normal", "obese")}
    own = collections.Counter(make_subject(s).body_type for s in FIRST_TEN)
    assert own["obese"] == 1  # why the layout exists: the subjects' own bodies are mostly slim and normal


def test_an_unknown_layout_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="unknown validation layout 'diagonal'.*crossed, paired"):
        validation_episodes(5, "diagonal")


def test_the_stratified_layout_oversamples_task_5_lying_off_nominal_and_obese_over_the_whole_pool():
    import collections

    episodes = validation_episodes(210, "stratified")
    assert {e.subject for e in episodes[:50]} == set(VALIDATION_SUBJECTS)  # every pool subject in 50 episodes
    assert collections.Counter(e.task for e in episodes) == {5: 70, 1: 35, 2: 35, 3: 35, 4: 35}
    assert collections.Counter(e.lying_position for e in episodes) == {"higher": 84, "lower": 84, "nominal": 42}
    assert collections.Counter(e.body_type for e in episodes) == {"obese": 90, "slim": 60, "normal": 60}
    # the three strata cross: every (task, lying, body) combination occurs
    assert len({(e.task, e.lying_position, e.body_type) for e in episodes}) == 5 * 3 * 3
    assert {e.start_direction for e in episodes if e.task == 2} == set(range(8))
    assert validation_episodes(20, "stratified") == episodes[:20]


@pytest.mark.parametrize("layout", ["crossed", "stratified"])
def test_validation_refuses_protocol_subjects_before_running_anything(layout):
    with pytest.raises(SubjectPoolError, match="validation: subjects 101, 200 belong to an evaluation protocol"):
        validation_episodes(10, layout, subjects=[11, 101, 160, 200])


def test_validation_success_refuses_protocol_subjects_before_building_the_policy(monkeypatch):
    from scenarios.dataset import validation
    from scenarios.policies import registry

    monkeypatch.setattr(registry, "make_policy", lambda *a, **k: pytest.fail("a policy was built"))
    with pytest.raises(SubjectPoolError, match="subject 244 belongs"):
        validation.validation_success("hybrid", 4, "stratified", subjects=[160, 244])
