"""The recipe's DAgger (issue 32): whole episodes labelled past the old 20 s cut, the oversampled plan, the
β-mixture and DART sources, and aggregation across rounds with each episode's source and a final fit."""

import argparse
import json

import numpy as np
import pytest
from dataset_testlib import Spy

from controllers.scanners.labeller import MarkovLabeller
from scenarios.dataset.dagger_plan import entry_weight, oversampled_plan, parse_oversample, plan_shares
from scenarios.dataset.errors import PlanError
from twin import spec


class SpyLabeller(Spy, MarkovLabeller):
    """The labeller, remembering each observation it labelled and its label."""


def test_the_time_limits_follow_the_evaluation():
    from scenarios.commands import dagger
    from scenarios.dataset.sources import EVALUATION_MAX_DURATION_S
    from scenarios.protocol import get_scenario

    assert EVALUATION_MAX_DURATION_S == get_scenario("paper").max_duration_s == 90.0
    parser = argparse.ArgumentParser()
    dagger.configure(parser)
    args = parser.parse_args(["--run", "r", "--data", "d", "--encoders", "e", "--out", "o"])
    assert args.max_duration == EVALUATION_MAX_DURATION_S  # not the old 20 s
    from scenarios.dataset.validation import validation_episodes

    for layout in ("crossed", "stratified"):  # validation runs as long too (not the old 25 s)
        assert {e.max_duration_s for e in validation_episodes(12, layout)} == {EVALUATION_MAX_DURATION_S}


def test_a_dagger_episode_is_labelled_past_the_old_20_s_cut(tiny_checkpoint):
    from scenarios.dataset import sources
    from scenarios.protocol.collection import PlanEntry

    spy = sources._POLICY_CACHE["expert"] = SpyLabeller()  # the source labels with the cached labeller
    try:
        source = sources.resolve_source(f"dagger:{tiny_checkpoint}?round=1")
        entry = PlanEntry(subject=7, task=4, repetition=0, start_direction=3, lying_position="higher")
        episode = source(entry, seed=5, max_duration_s=20.6)
    finally:
        del sources._POLICY_CACHE["expert"]
    assert episode.kept and not episode.success and episode.metrics["stop_reason"] == "time_limit"
    late = [i for i, f in enumerate(episode.frames) if f["timestamp"] > 20.0]
    assert len(late) >= 8 and len(episode.frames) == len(spy.seen) >= 300  # every visited state, the late too
    for i in late:
        np.testing.assert_array_equal(episode.frames[i][spec.ACTION], spy.seen[i][1][0].astype(np.float32))


def test_the_oversampled_plan_weights_what_fails_on_validation():
    subjects = (*range(10), *range(20, 40))
    weights = parse_oversample("task5=3,higher=2,lower=2,obese=2")
    plan = oversampled_plan(subjects, (1, 2, 3, 4, 5), 150, weights, seed=1)
    assert plan == oversampled_plan(subjects, (1, 2, 3, 4, 5), 150, weights, seed=1)  # a resumed round: the same
    assert plan != oversampled_plan(subjects, (1, 2, 3, 4, 5), 150, weights, seed=2)  # each round its own draw
    assert len({e.key for e in plan}) == 150 and {e.subject for e in plan} <= set(subjects)
    shares, uniform = plan_shares(plan), plan_shares(oversampled_plan(subjects, (1, 2, 3, 4, 5), 150, {}, 1))
    assert shares["task5"] > 0.3 > uniform["task5"]  # 3/7 expected against 1/5
    assert shares["nominal"] < uniform["nominal"] and shares["obese"] > uniform["obese"]
    from twin.anatomy.subjects import make_subject, subject_body_type

    assert all(subject_body_type(i) == make_subject(i).body_type for i in (3, 25, 120))  # without building them
    e = next(e for e in plan if e.task == 5 and e.lying_position != "nominal" and subject_body_type(e.subject) ==
             "obese")
    assert entry_weight(e, "obese", weights) == 12.0
    for bad in ("task6=2", "obese=0", "higher", "lower=x"):
        with pytest.raises(PlanError, match="task1"):
            parse_oversample(bad)
    assert parse_oversample("none") == {}


def test_the_mixture_and_dart_sources_record_who_acted(tiny_checkpoint):
    from scenarios.dataset.sources import episode_source, resolve_source
    from scenarios.protocol.collection import PlanEntry

    entry = PlanEntry(subject=1, task=2, repetition=0, start_direction=3, lying_position="higher")
    mix = resolve_source(f"dagger:{tiny_checkpoint}?round=2&beta=0.5")(entry, seed=5, max_duration_s=1.0)
    dart = resolve_source("dart?round=3&sigma_mm=2")(entry, seed=5, max_duration_s=1.0)
    clean = resolve_source("expert")(entry, seed=5, max_duration_s=1.0)
    assert (mix.source, dart.source) == ("mix-2", "dart-3") and mix.kept and dart.kept
    assert [episode_source(s) for s in ("expert", "dagger-1", "mix-2", "dart-3")] == [
        (0, "labeller"), (1, "learner"), (2, "learner+labeller"), (3, "labeller+noise")]
    # DART: the noisy labeller goes elsewhere, the labels stay the labeller's clean ones (the first frame's state
    # is the clean episode's, so is its label, though the executed step was noisy)
    moved = np.abs(dart.frames[10][spec.STATE][6:9] - clean.frames[10][spec.STATE][6:9]).max()
    assert moved > 1e-4
    np.testing.assert_array_equal(dart.frames[0][spec.STATE], clean.frames[0][spec.STATE])
    np.testing.assert_array_equal(dart.frames[0][spec.ACTION], clean.frames[0][spec.ACTION])


class Constant:
    """A policy answering a constant chunk."""

    controller, replan_steps = "position", 2

    def __init__(self, value):
        self.value, self.resets = value, 0

    def reset(self):
        self.resets += 1

    def infer(self, obs):
        return {"actions": np.full((10, 6), self.value, np.float32)}


def test_the_mixture_plays_the_labeller_with_probability_beta_and_replays():
    from scenarios.dataset.errors import SourceError
    from scenarios.dataset.mixing import LabellerMixture, NoisyActions

    mix = LabellerMixture(Constant(1.0), Constant(2.0), beta=0.3, seed=4)
    played = [float(mix.infer({})["actions"][0, 0]) for _ in range(400)]
    assert 0.22 < played.count(2.0) / 400 < 0.38 and mix.labeller_chunks + mix.learner_chunks == 400
    mix.reset()
    assert [float(mix.infer({})["actions"][0, 0]) for _ in range(400)] == played  # the episode replays
    assert all(float(LabellerMixture(Constant(1.0), Constant(2.0), 0.0, 1).infer({})["actions"][0, 0]) == 1.0
               for _ in range(5))
    noisy = NoisyActions(Constant(0.0), sigma_mm=1.0, sigma_deg=0.5, seed=3)
    chunk = noisy.infer({})["actions"]
    assert not chunk[:, 2].any() and chunk[:, [0, 1]].std() == pytest.approx(1e-3, rel=0.5)
    noisy.reset()
    np.testing.assert_array_equal(noisy.infer({})["actions"], chunk)
    with pytest.raises(SourceError, match=r"\[0, 1\]"):
        LabellerMixture(Constant(1.0), Constant(2.0), beta=1.2, seed=0)



def _tiny_dagger_args(tmp_path, inputs):
    demos, run, enc = inputs
    return ["dagger", "--run", str(run), "--data", str(demos), "--encoders", str(enc),
            "--out", str(tmp_path / "dagger"), "--episodes", "1", "--steps", "2", "--batch-size", "4",
            "--validate", "0", "--workers", "1", "--max-duration", "1", "--no-progress", "--subjects", "7,22",
            "--tasks", "4,5"]


def test_rounds_aggregate_every_earlier_round_with_its_sources_and_a_final_fit(tiny_dagger_inputs, tmp_path):
    from scenarios.cli import main
    from vla.checkpoint import load_online_weights

    base = _tiny_dagger_args(tmp_path, tiny_dagger_inputs)
    assert main(base + ["--rounds", "1", "--beta", "0.5", "--dart-episodes", "1", "--ema-decay", "0.9"]) == 0
    out = tmp_path / "dagger"
    round_1 = sorted(p.read_bytes() for p in (out / "round-1").rglob("*.parquet"))
    assert main(base + ["--rounds", "2", "--beta", "0.5", "--dart-episodes", "1", "--ema-decay", "0.9",
                        "--final-fit", "2"]) == 0
    state = json.loads((out / "dagger.json").read_text())
    assert [r["round"] for r in state["rounds"]] == [1, 2] and [r["beta"] for r in state["rounds"]] == [0.5, 0.25]
    assert sorted(p.read_bytes() for p in (out / "round-1").rglob("*.parquet")) == round_1  # kept as it was
    second = state["rounds"][1]
    roots = [str(tmp_path / "demos"), *(str(out / name) for name in ("round-1", "round-1-dart", "round-2",
                                                                     "round-2-dart"))]
    assert second["trained_on"] == roots
    assert json.loads((out / "train-2" / "run.json").read_text())["data"] == roots  # the round trained on them all
    sources = second["sources"]
    assert set(sources[roots[1]]) == {"mix-1"} and set(sources[roots[2]]) == {"dart-1"}
    assert set(sources[roots[3]]) == {"mix-2"} and set(sources[roots[4]]) == {"dart-2"}
    frames = json.loads((out / "train-2" / "summary.json").read_text())["frames"]
    assert frames == sum(n for counts in sources.values() for n in counts.values())
    assert state["final"]["trained_on"] == roots and (out / "final" / "summary.json").is_file()
    assert load_online_weights(out / "final") is not None  # the final fit averages its weights too
    from scenarios.commands import dagger

    parser = argparse.ArgumentParser()
    dagger.configure(parser)
    argv = dagger._train_argv(parser.parse_args(base[1:]), tmp_path / "x", roots, 5, None, out / "train-2")
    assert "--init-from" not in argv and "--config" in argv  # the final fit starts from scratch
    assert main(base + ["--rounds", "2", "--final-fit", "2"]) == 0  # resumed: nothing is run again
    assert json.loads((out / "dagger.json").read_text()) == state


def test_dagger_refuses_validation_and_protocol_subjects_and_bad_numbers(tmp_path, capsys):
    from scenarios.cli import main

    common = ["dagger", "--run", "r", "--data", str(tmp_path), "--encoders", "e", "--out", str(tmp_path / "o")]
    from scenarios.dataset.validation import VALIDATION_SUBJECTS
    from scenarios.protocol import held_out_subject_ids

    last_validation, last_protocol = max(VALIDATION_SUBJECTS), max(held_out_subject_ids())
    for subjects, named in (("0-12", "10-12"), (str(last_validation), str(last_validation)), ("101", "101"),
                            (str(last_protocol), str(last_protocol))):
        assert main(common + ["--subjects", f"0-9,{subjects}"]) == 2
        assert f"holds {named}:" in capsys.readouterr().err
    for bad, flag in ((["--beta", "1.5"], "--beta"), (["--dart-episodes", "-1"], "--dart-episodes"),
                      (["--oversample", "task7=2"], "--oversample"), (["--final-fit", "-2"], "--final-fit")):
        assert main(common + bad) == 2
        assert flag in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # refused before anything was written
