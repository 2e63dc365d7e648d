"""The validation episodes: the crossed layout reaches every (task, subject) pair; the paired one is unchanged."""

import pytest

from scenarios.dataset.validation import VALIDATION_SUBJECTS, validation_episodes


def test_the_crossed_layout_covers_every_task_on_every_validation_subject():
    episodes = validation_episodes(50)
    assert episodes == validation_episodes(50, "crossed")  # the default
    assert {(e.task, e.subject) for e in episodes} == {(t, s) for t in range(1, 6) for s in VALIDATION_SUBJECTS}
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
    own = collections.Counter(make_subject(s).body_type for s in VALIDATION_SUBJECTS)
    assert own["obese"] == 1  # why the layout exists: the subjects' own bodies are mostly slim and normal


def test_an_unknown_layout_is_refused_with_the_choices():
    with pytest.raises(ValueError, match="unknown validation layout 'diagonal'.*crossed, paired"):
        validation_episodes(5, "diagonal")
