"""The subject pools: the population protocol's subjects are used by nothing else, and selection refuses them."""

from collections import Counter

import pytest

from scenarios.protocol import SCENARIOS, get_scenario
from scenarios.protocol.collection import PAPER_SUBJECTS
from scenarios.protocol.model import TRAINING_SUBJECTS
from scenarios.protocol.pools import (VALIDATION_SUBJECTS, SubjectPoolError, protocol_subject_ids,
                                      refuse_protocol_subjects)
from twin.spec import BODY_TYPES, LYING_POSITIONS


def _subjects(name: str) -> set[int]:
    return {p.subject for p in get_scenario(name).expand()}


def test_population_is_45_subjects_15_per_body_type_one_trial_per_task_each():
    plans = get_scenario("population").expand()
    assert len(plans) == 225
    assert _subjects("population") == set(range(200, 245))
    assert Counter((p.subject, p.task) for p in plans) == {(s, t): 1 for s in range(200, 245) for t in range(1, 6)}
    for body in BODY_TYPES:
        assert len({p.subject for p in plans if p.body_type == body}) == 15
    for task in range(1, 6):  # the lying positions cycled: 5 subjects of each per class and task
        for body in BODY_TYPES:
            mine = [p for p in plans if p.task == task and p.body_type == body]
            assert Counter(p.lying_position for p in mine) == {k: 5 for k in LYING_POSITIONS}
    assert not {p.seed for p in plans} & {p.seed for p in get_scenario("paper").expand()}


def test_population_subjects_are_disjoint_from_every_other_list():
    population = _subjects("population")
    others = {name: _subjects(name) for name in SCENARIOS if name != "population"}
    assert all(not population & ids for ids in others.values()), others
    assert not population & set(TRAINING_SUBJECTS)
    assert not population & set(VALIDATION_SUBJECTS)
    assert not population & set(PAPER_SUBJECTS)
    assert not set(VALIDATION_SUBJECTS) & set(TRAINING_SUBJECTS)
    assert not set(VALIDATION_SUBJECTS) & protocol_subject_ids()
    assert protocol_subject_ids() == population | {101, 102, 103}


def test_selection_on_protocol_subjects_is_refused_with_the_pools_named():
    refuse_protocol_subjects([0, 10, 160, 199], "validation")  # training and validation ids pass
    with pytest.raises(SubjectPoolError, match=r"validation: subjects 102, 230 belong to an evaluation protocol"
                                               r".*validate on 10-19, 160-199"):
        refuse_protocol_subjects([11, 102, 230], "validation")


def test_the_collection_plan_refuses_protocol_subjects():
    from scenarios.protocol.collection import make_plan

    assert len(make_plan([0, 20, 104], [1])) == 3 * 9
    with pytest.raises(SubjectPoolError, match="collection plan.*subject 215 belongs to an evaluation protocol"):
        make_plan([0, 215], [1])
