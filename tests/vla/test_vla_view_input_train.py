"""scripts/view_input_train.py: from a checkpoint (--init-from, as before) or from scratch (--config NAME, issue 32's
final fit): fresh weights of the preset with the view input, the aggregate's statistics as forceu train computes
them and the view statistics beside them; bad combinations refused with a clear error."""

import json

import numpy as np
import pytest

from scenarios.cli import main as cli



@pytest.fixture(scope="module")
def script(load_script):
    return load_script("view_input_train")


@pytest.fixture(scope="module")
def roots(tmp_path_factory, tiny_train_roots):
    """Two tiny synthetic datasets, encoders pretrained one step on them, their tokens cached, made-up view numbers."""
    from vla.token_cache import cache_folder
    from vla.view_input_data import save_view_inputs, view_cache_path

    tmp = tmp_path_factory.mktemp("view-train")
    demos, round_1, enc = tiny_train_roots(tmp, 5)
    views = tmp / "views"
    data = [str(demos), str(round_1)]
    assert cli(["train", "--config", "forceu-vla-tiny", "--data", *data, "--encoders", str(enc), "--prepare-only",
                "--no-progress"]) == 0
    rng = np.random.default_rng(0)
    views.mkdir()
    for root in data:
        n = int(np.load(cache_folder(enc, root, 10) / "episode.npy", mmap_mode="r").shape[0])
        save_view_inputs(view_cache_path(views, root, 10, 2), rng.normal(0, 1, (n, 6)).astype(np.float32))
    plain = tmp / "plain"  # forceu train from scratch, the same steps, shares, EMA and seed
    assert cli(["train", "--config", "forceu-vla-tiny", "--data", *data, "--encoders", str(enc), "--out", str(plain),
                "--steps", "2", "--batch-size", "4", "--warmup-steps", "1", "--save-every", "2", "--data-shares",
                "1,3", "--ema-decay", "0.9", "--no-progress"]) == 0
    return data, enc, views, tmp


def _argv(data, enc, views, out, *extra):
    return ["--data", *data, "--encoders", str(enc), "--views", str(views), "--out", str(out), "--steps", "2",
            "--batch-size", "4", "--warmup-steps", "1", "--save-every", "2", "--data-shares", "1,3",
            "--ema-decay", "0.9", *extra]


def _log(run):
    return [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]


def test_from_scratch_is_the_plain_preset_with_the_view_input(roots, script):
    from vla.checkpoint import list_checkpoints, load_config, load_model

    data, enc, views, tmp = roots
    run, plain = tmp / "scratch", tmp / "plain"
    assert script.main(_argv(data, enc, views, run, "--config", "forceu-vla-tiny")) == 0
    ck, ck_plain = list_checkpoints(run)[-1], list_checkpoints(plain)[-1]
    assert load_config(ck).view_input and not load_config(ck_plain).view_input
    stats, stats_plain = (json.loads((c / "stats.json").read_text()) for c in (ck, ck_plain))
    summary = json.loads((run / "summary.json").read_text())
    assert stats.pop("view") == summary["view_stats"] == summary["view_stats_of_the_aggregate"]
    assert stats == stats_plain  # the aggregate's statistics, computed as forceu train --encoders computes them
    # the same fresh weights, batch and noise, the projection at zero: the first step's loss is the plain run's
    assert _log(run)[0]["loss"] == _log(plain)[0]["loss"]
    assert _log(run)[1]["loss"] != _log(plain)[1]["loss"]  # the projection learned in step 1 (a test that can fail)
    assert json.loads((run / "run.json").read_text())["config"] == "forceu-vla-tiny"
    assert summary["projections"]["start"] is None and len(summary["projections"]["end"]["view_proj"]) == 6
    weights, plain_weights = load_model(ck).state_dict(), load_model(ck_plain).state_dict()
    assert set(weights) - set(plain_weights) == {"view_proj.weight", "view_proj.bias"}
    assert float(weights["view_proj.weight"].abs().sum()) > 0


def test_from_a_checkpoint_keeps_its_record(roots, script):
    """The --init-from path: the checkpoint's weights and statistics, the run record's keys as before."""
    import torch

    from vla.checkpoint import list_checkpoints, load_model

    data, enc, views, tmp = roots
    start = list_checkpoints(tmp / "plain")[-1]
    run = tmp / "continued"
    assert script.main(_argv(data, enc, views, run, "--init-from", str(start))) == 0
    assert list(json.loads((run / "run.json").read_text())) == ["data", "encoders", "views", "init_from",
                                                                 "data_shares", "lr_scales", "seed", "stride"]
    stats = json.loads((list_checkpoints(run)[-1] / "stats.json").read_text())
    assert {k: v for k, v in stats.items() if k != "view"} == json.loads((start / "stats.json").read_text())
    first = load_model(start).state_dict()
    assert not torch.equal(load_model(list_checkpoints(run)[-1]).state_dict()["action_in_proj.weight"],
                           first["action_in_proj.weight"])  # trained on from the start's weights


@pytest.mark.parametrize("start, message", [
    ([], "one of the arguments --init-from --config is required"),
    (["--config", "forceu-vla-tiny", "--init-from", "x"], "not allowed with argument"),
])
def test_a_start_must_be_one_of_the_two(start, message, tmp_path, capsys, script):
    with pytest.raises(SystemExit) as info:
        script.parse(["--data", "a", "--encoders", "e", "--views", "v", "--out", str(tmp_path), *start])
    assert info.value.code == 2 and message in capsys.readouterr().err


def test_an_unknown_preset_is_refused_by_name(roots, tmp_path, script):
    data, enc, views, _ = roots
    with pytest.raises(SystemExit, match="--config forceu-vlx: unknown VLA preset 'forceu-vlx'. Did you mean"):
        script.main(_argv(data, enc, views, tmp_path / "run", "--config", "forceu-vlx"))
    assert not (tmp_path / "run").exists()


def test_a_resume_with_another_start_is_refused(roots, tmp_path, script):
    data, enc, views, tmp = roots
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"init_from": None, "config": "forceu-vla-tiny"}))
    with pytest.raises(SystemExit, match="begun with --config forceu-vla-tiny: resume with that"):
        script.main(_argv(data, enc, views, run, "--init-from", "somewhere", "--resume"))
    (run / "run.json").write_text(json.dumps({"init_from": "somewhere"}))
    with pytest.raises(SystemExit, match="begun with --init-from somewhere"):
        script.main(_argv(data, enc, views, run, "--config", "forceu-vla-tiny", "--resume"))
