"""DAgger frames: the learner acts, every recorded frame's action is the labeller's label of that frame's state."""

import numpy as np
import pytest
from dataset_testlib import Spy

from controllers.scanners import keys as K
from controllers.scanners.labeller import MarkovLabeller
from twin import spec


class SpyLabeller(Spy, MarkovLabeller):
    """The labeller, remembering the (privileged) observations it labelled and its labels."""


def test_dagger_episode_labels_every_visited_state_with_the_labeller(tiny_checkpoint):
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    learner, labeller = make_policy(f"vla:{tiny_checkpoint}"), SpyLabeller()
    seen_by_learner = []
    infer = learner.infer
    learner.infer = lambda obs: (seen_by_learner.append(set(obs)), infer(obs))[1]
    r = run_episode(learner, EpisodeSpec(task=2, subject=1, seed=5, start_direction=3, lying_position="higher",
                                         max_duration_s=1.0), controller=default_controller(learner), record=True,
                    labeller=labeller)
    assert len(r.frames) == len(labeller.seen) >= 15
    for frame, (obs, chunk) in zip(r.frames, labeller.seen):
        np.testing.assert_array_equal(frame[spec.STATE], obs[spec.STATE])  # labelled the state it recorded
        np.testing.assert_array_equal(frame[spec.ACTION], chunk[0].astype(np.float32))
        assert K.STANDARD_PLANE in obs and not any(k.startswith(spec.PRIVILEGED_PREFIX) for k in frame)
        # the labeller is Markov: a fresh one gives the same label for the same observation
        np.testing.assert_array_equal(MarkovLabeller().label(obs), chunk)
    assert seen_by_learner and not any(k.startswith(spec.PRIVILEGED_PREFIX) for keys in seen_by_learner
                                       for k in keys)


def test_dagger_source_keeps_failed_learner_episodes(tiny_checkpoint):
    from scenarios.dataset.sources import resolve_source
    from scenarios.protocol.collection import PlanEntry

    source = resolve_source(f"dagger:{tiny_checkpoint}?round=2")
    entry = PlanEntry(subject=1, task=2, repetition=0, start_direction=3, lying_position="higher")
    episode = source(entry, seed=5, max_duration_s=1.0)
    assert episode.kept and not episode.success and episode.source == "dagger-2"
    assert episode.metrics["controller"] == "position"  # the checkpoint's recorded controller
    assert len(episode.frames) >= 15 and all(np.isfinite(f[spec.ACTION]).all() for f in episode.frames)


def test_dagger_collection_writes_a_dataset_with_the_round_as_source(tiny_checkpoint, tmp_path):
    import pyarrow.parquet as pq

    from scenarios.dataset.collect import CollectConfig, collect

    summary = collect(CollectConfig(out=tmp_path / "round-1", source=f"dagger:{tiny_checkpoint}?round=1",
                                    subjects=(0,), tasks=(1,), repetitions=2, workers=1, max_attempts=1,
                                    max_duration_s=1.0, progress=False))
    assert summary.kept == 2 and summary.frames > 20
    rows = pq.read_table(next((tmp_path / "round-1/meta/episodes").glob("*/*.parquet"))).to_pylist()
    assert [r["source"] for r in rows] == ["dagger-1", "dagger-1"]


def test_bad_dagger_source_names_are_refused():
    from scenarios.dataset.errors import SourceError
    from scenarios.dataset.sources import resolve_source

    for bad in ("dagger:", "dagger:x?round=two", "dagger:x?gamma=1", "dagger:x?beta=half"):
        with pytest.raises(SourceError, match="DAgger"):
            resolve_source(bad)
    with pytest.raises(SourceError, match=r"beta=1.5: .*\[0, 1\]"):
        resolve_source("dagger:x?beta=1.5")
    for bad in ("dart?sigma=1", "dart?round=x", "dart?sigma_mm=-1"):
        with pytest.raises(SourceError, match="DART"):
            resolve_source(bad)


def test_the_labeller_hold_rule_reaches_both_sources_and_a_bad_one_is_refused(tiny_checkpoint):
    from scenarios.dataset import sources
    from scenarios.dataset.errors import SourceError
    from scenarios.protocol.collection import PlanEntry

    expert = sources.resolve_source("expert?hold=breath")
    entry = PlanEntry(subject=1, task=5, repetition=0, start_direction=3, lying_position="nominal")
    episode = expert(entry, seed=5, max_duration_s=1.0)
    assert episode.source == "expert" and sources._POLICY_CACHE["expert?hold=breath"].hold == "breath"
    dagger = sources.resolve_source(f"dagger:{tiny_checkpoint}?round=1&hold=breath")
    assert dagger(entry, seed=5, max_duration_s=0.5).source == "dagger-1"
    assert sources._POLICY_CACHE["expert?hold=breath"].hold == "breath"
    for bad in ("expert?hold=forever", f"dagger:{tiny_checkpoint}?round=1&hold=forever"):
        with pytest.raises(SourceError, match="view, breath"):
            sources.resolve_source(bad)
    with pytest.raises(SourceError, match="expert or expert"):
        sources.resolve_source("expert?speed=2")


def test_the_labeller_target_reaches_both_sources_and_a_bad_one_is_refused(tiny_checkpoint):
    from scenarios.dataset import sources
    from scenarios.dataset.errors import SourceError

    assert sources.labeller_name("view", "nearest") == "expert?target=nearest"
    assert sources.labeller_name("breath", "nearest") == "expert?hold=breath&target=nearest"
    assert sources.labeller_name() == "expert"
    assert sources.resolve_source("expert?target=nearest").keywords == {"target": "nearest"}
    dagger = sources.resolve_source(f"dagger:{tiny_checkpoint}?round=2&target=nearest")
    assert dagger.__name__ == "dagger_round_2"
    for bad in ("expert?target=best", f"dagger:{tiny_checkpoint}?round=1&target=best"):
        with pytest.raises(SourceError, match="standard, nearest"):
            sources.resolve_source(bad)


def test_forceu_collect_and_dagger_pass_the_labeller_options_on():
    import argparse

    from scenarios.commands import collect as collect_verb
    from scenarios.commands import dagger as dagger_verb

    for verb in (collect_verb, dagger_verb):
        parser = argparse.ArgumentParser()
        verb.configure(parser)
        extra = [] if verb is collect_verb else ["--run", "r", "--data", "d", "--encoders", "e"]
        args = parser.parse_args(["--out", "o", "--target", "nearest", *extra])
        if verb is collect_verb:
            assert collect_verb._source(args) == "expert?target=nearest"
            args.hold = "breath"
            assert collect_verb._source(args) == "expert?hold=breath&target=nearest"
        else:
            assert dagger_verb._round_source(args, "ck", 3) == "dagger:ck?round=3&target=nearest"


def test_forceu_dagger_round_on_a_tiny_setup(tiny_dagger_inputs, tmp_path):
    """One round end to end: learner episodes labelled, aggregated, trained from the learner, recorded."""
    import json

    from scenarios.cli import main

    demos, run, enc = tiny_dagger_inputs
    args = ["dagger", "--run", str(run), "--data", str(demos), "--encoders", str(enc),
            "--out", str(tmp_path / "dagger"), "--rounds", "1", "--episodes", "1", "--steps", "2",
            "--batch-size", "4", "--validate", "0", "--workers", "1", "--max-duration", "1", "--no-progress",
            "--subjects", "7", "--tasks", "4"]
    assert main(args) == 0
    state = json.loads((tmp_path / "dagger" / "dagger.json").read_text())
    assert [r["round"] for r in state["rounds"]] == [1] and state["rounds"][0]["episodes"] == 1
    assert (tmp_path / "dagger" / "train-1" / "summary.json").is_file()
    import pyarrow.parquet as pq

    rows = pq.read_table(next((tmp_path / "dagger/round-1/meta/episodes").glob("*/*.parquet"))).to_pylist()
    assert [r["task_id"] for r in rows] == [4]  # --tasks: the learner scanned only the task asked for
    assert [r["subject"] for r in rows] == [7]  # --subjects: and only the subjects asked for
    with pytest.raises(SystemExit) as bad:
        main(args[:-1] + ["6"])
    assert bad.value.code == 2
    reserved = args[:-4] + ["--subjects", "0-12", "--tasks", "4"]  # validation subjects 10-19 never train
    assert main(reserved) == 2
    assert main(args) == 0  # resumed: the finished round is not run again
    assert len(json.loads((tmp_path / "dagger" / "dagger.json").read_text())["rounds"]) == 1
    # --us-history: the round's retrained model gains the previous frame (the learner had none)
    hist = [a if a != str(tmp_path / "dagger") else str(tmp_path / "dagger-hist") for a in args] + ["--us-history"]
    assert main(hist) == 0
    from vla.checkpoint import load_config

    assert load_config(tmp_path / "dagger-hist" / "train-1").us_history
    assert not load_config(run).us_history
