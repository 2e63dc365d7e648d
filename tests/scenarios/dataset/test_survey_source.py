"""Task 5's surveying labeller (``expert-survey``) as a collection source and as the DAgger labeller: its names and
options, the refusals, and the survey replayed along the learner's episode."""

import argparse

import numpy as np
import pytest
from dataset_testlib import Spy

from controllers.survey_labeller import SurveyLabeller
from scenarios.dataset import sources
from scenarios.dataset.errors import SourceError
from scenarios.protocol.collection import PlanEntry
from twin import spec
from twin.errors import UsageError

ENTRY = PlanEntry(subject=1, task=5, repetition=0, start_direction=3, lying_position="nominal")


def test_survey_labeller_names_and_options():
    assert sources.labeller_name(labeller="expert-survey") == "expert-survey"
    assert sources.labeller_name("view", "window", "expert-survey", task5="truth") == \
        "expert-survey?target=window&task5=truth"
    assert sources.labeller_name(labeller="expert-survey", dwell_steps=15) == "expert-survey"  # the default
    assert sources.labeller_options(labeller="expert-survey", dwell_steps="10") == \
        "labeller=expert-survey&dwell_steps=10"
    assert sources.labeller_options("breath") == "hold=breath"  # the Markov labeller's query is unchanged
    assert sources.parse_labeller("expert-survey?task5=truth") == {"labeller": "expert-survey", "task5": "truth"}
    assert sources.resolve_source("expert-survey?task5=truth").keywords == {"labeller": "expert-survey",
                                                                          "task5": "truth"}
    assert sources.resolve_source("expert?target=nearest").keywords == {"target": "nearest"}
    assert sources.has_memory("expert-survey") and not sources.has_memory("expert-survey", task5="truth")
    assert not sources.has_memory("expert")


@pytest.mark.parametrize("bad, message", [
    ("expert-survey?task5=maybe", "survey, truth"), ("expert-survey?dwell_steps=0", "integer >= 1"),
    ("expert-survey?dwell_steps=1.5", "integer >= 1"), ("expert-survey?speed=2", "task5=TASK5&dwell_steps"),
    ("expert?task5=truth", "expert or expert"), ("dagger:ck?labeller=surveyor", "expert, expert-survey"),
    ("dagger:ck?task5=truth", "expert-survey's"), ("dagger:ck?labeller=expert-survey&beta=0.5", "memory"),
    ("dart?labeller=expert-survey", "memory"), ("dagger:ck?labeller=expert-survey&task5=no", "survey, truth"),
])
def test_unknown_survey_options_are_refused_with_the_valid_ones(bad, message):
    with pytest.raises(SourceError, match=message):
        sources.resolve_source(bad)


def test_a_survey_labeller_without_memory_may_act_in_the_mixture():
    assert sources.resolve_source("dagger:ck?labeller=expert-survey&task5=truth&beta=0.5").__name__ == \
        "dagger_round_1"
    assert sources.resolve_source("dart?labeller=expert-survey&task5=truth").__name__ == "dart_round_1"


def _verb_args(verb, *argv):
    parser = argparse.ArgumentParser()
    verb.configure(parser)
    extra = ["--run", "r", "--data", "d", "--encoders", "e"] if verb.__name__.endswith("dagger") else []
    return parser.parse_args(["--out", "o", *extra, *argv])


def test_forceu_collect_and_dagger_take_the_survey_labeller():
    from scenarios.commands import collect as collect_verb
    from scenarios.commands import dagger as dagger_verb

    assert collect_verb._source(_verb_args(collect_verb, "--labeller", "expert-survey")) == "expert-survey"
    args = _verb_args(collect_verb, "--labeller", "expert-survey?task5=truth", "--target", "window")
    assert collect_verb._source(args) == "expert-survey?target=window&task5=truth"
    assert collect_verb._source(_verb_args(collect_verb)) == "expert"
    for bad in ("expert-survey?task5=maybe", "surveyor", "expert-survey?target=window"):
        with pytest.raises(UsageError, match="--labeller"):
            collect_verb._source(_verb_args(collect_verb, "--labeller", bad))
    args = _verb_args(dagger_verb, "--labeller", "expert-survey?dwell_steps=10")
    assert dagger_verb._round_source(args, "ck", 2) == "dagger:ck?round=2&labeller=expert-survey&dwell_steps=10"
    dagger_verb._check_labeller(args)
    for extra in (["--beta", "0.5"], ["--dart-episodes", "2"]):
        with pytest.raises(UsageError, match="memory"):
            dagger_verb._check_labeller(_verb_args(dagger_verb, "--labeller", "expert-survey", *extra))
    dagger_verb._check_labeller(_verb_args(dagger_verb, "--labeller", "expert-survey?task5=truth", "--beta", "0.5"))


def test_the_expert_survey_source_records_a_demonstration_of_the_survey_labeller():
    episode = sources.resolve_source("expert-survey?task5=truth")(ENTRY, seed=5, max_duration_s=1.0)
    assert episode.source == "expert" and len(episode.frames) >= 15
    policy = sources._POLICY_CACHE["expert-survey?task5=truth"]
    assert isinstance(policy, SurveyLabeller) and policy.task5 == "truth"


class SpySurvey(Spy, SurveyLabeller):
    """The survey labeller, remembering the observations it labelled and its labels."""


def test_dagger_replays_the_survey_along_the_learner_episode_from_a_fresh_start(tiny_checkpoint):
    spy = SpySurvey()
    spy.seed, spy.index, spy.scores = 5, 1, [0.1]  # a survey left over from an episode of the same seed
    sources._POLICY_CACHE["expert-survey"] = spy
    try:
        episode = sources.resolve_source(f"dagger:{tiny_checkpoint}?round=3&labeller=expert-survey")(
            ENTRY, seed=5, max_duration_s=1.0)
    finally:
        del sources._POLICY_CACHE["expert-survey"]
    assert episode.source == "dagger-3" and len(episode.frames) == len(spy.seen) >= 15
    fresh = SurveyLabeller()  # the same observations in the same order give the same labels
    for frame, (obs, chunk) in zip(episode.frames, spy.seen):
        np.testing.assert_array_equal(frame[spec.STATE], obs[spec.STATE])
        replayed = fresh.label(obs)
        np.testing.assert_array_equal(chunk, replayed)
        np.testing.assert_array_equal(frame[spec.ACTION], replayed[0].astype(np.float32))
    assert spy.index == fresh.index and spy.scores == fresh.scores


def test_hold_at_is_a_survey_option_of_every_source_and_refused_when_unknown():
    assert sources.labeller_name(labeller="expert-survey", hold_at="acceptable") == "expert-survey?hold_at=acceptable"
    assert sources.labeller_name(labeller="expert-survey", hold_at="chosen") == "expert-survey"  # the default
    assert sources.resolve_source("expert-survey?hold_at=acceptable").keywords == {"labeller": "expert-survey",
                                                                                 "hold_at": "acceptable"}
    assert sources.parse_labeller("expert-survey?hold_at=acceptable") == {"labeller": "expert-survey",
                                                                         "hold_at": "acceptable"}
    assert sources.resolve_source("dagger:ck?labeller=expert-survey&hold_at=acceptable").__name__ == "dagger_round_1"
    for bad in ("expert-survey?hold_at=always", "dagger:ck?labeller=expert-survey&hold_at=view"):
        with pytest.raises(SourceError, match="hold_at .*; valid: chosen, acceptable"):
            sources.resolve_source(bad)
    with pytest.raises(SourceError, match="write expert or expert"):
        sources.resolve_source("expert?hold_at=acceptable")
    with pytest.raises(SourceError, match="expert-survey's"):
        sources.resolve_source("dagger:ck?hold_at=acceptable")
    from scenarios.commands import collect as collect_verb

    args = _verb_args(collect_verb, "--labeller", "expert-survey?hold_at=acceptable")
    assert collect_verb._source(args) == "expert-survey?hold_at=acceptable"
    assert SurveyLabeller(hold_at="acceptable").hold_at == "acceptable"
