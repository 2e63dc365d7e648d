"""`forceu train --data-shares`: each --data folder's share of every batch, recorded in run.json and summary.json,
kept on resume, bad values refused up front; `forceu dagger --dagger-share` passes it through."""

import json

import pytest

from scenarios.cli import main


@pytest.fixture
def two_roots(tmp_path, tiny_train_roots):
    """Two tiny synthetic datasets (demonstrations, a round) and encoders pretrained one step on them."""
    return tiny_train_roots(tmp_path, 1)


def test_the_shares_are_recorded_and_kept_on_resume(two_roots, tmp_path, capsys):
    from vla.checkpoint import list_checkpoints, load_trainer_state

    demos, round_1, enc = two_roots
    run = tmp_path / "run"
    base = ["train", "--data", str(demos), str(round_1), "--encoders", str(enc), "--batch-size", "4",
            "--warmup-steps", "1", "--out", str(run), "--no-progress"]
    assert main([*base, "--config", "forceu-vla-tiny", "--steps", "2", "--data-shares", "1,3"]) == 0
    assert json.loads((run / "run.json").read_text())["data_shares"] == [1.0, 3.0]
    record = json.loads((run / "summary.json").read_text())["data_shares"]
    assert record["weights"] == [1.0, 3.0] and record["shares"] == [0.25, 0.75]
    assert 40 <= record["frames"][0] <= 60 and 12 <= record["frames"][1] <= 14  # the roots' frames, in order
    state, _ = load_trainer_state(list_checkpoints(run)[-1])
    assert state["train_config"]["data_shares"] == [1.0, 3.0]
    capsys.readouterr()
    assert main([*base, "--resume", "--steps", "3", "--data-shares", "0.5,0.5"]) == 2
    assert "was trained with shares [1.0, 3.0]" in capsys.readouterr().err
    assert main([*base, "--resume", "--steps", "3"]) == 0  # the stored shares
    assert json.loads((run / "summary.json").read_text())["data_shares"]["weights"] == [1.0, 3.0]


@pytest.mark.parametrize("shares, message", [
    ("0.5", "--data-shares gives 1 shares for 2 --data folders"),
    ("1,2,3", "--data-shares gives 3 shares for 2 --data folders"),
    ("-1,2", "-1.0 is not a share"), ("nan,1", "nan is not a share"), ("0,0", "the shares are all zero"),
    ("a,b", "give numbers >= 0 separated by commas"),
])
def test_bad_shares_are_refused_before_any_data_is_read(shares, message, tmp_path, capsys):
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
    argv = ["train", "--config", "forceu-vla-tiny", "--data", str(tmp_path / "a"), str(tmp_path / "b"),
            "--out", str(tmp_path / "run")]
    assert main([*argv, "--encoders", str(tmp_path / "enc"), f"--data-shares={shares}"]) == 2  # "-1,2" as a value
    err = capsys.readouterr().err
    assert err.startswith("forceu train: error: ") and message in err, err
    assert not (tmp_path / "run").exists()
    assert main([*argv, "--data-shares", "1,1"]) == 2
    assert "--data-shares needs --encoders DIR" in capsys.readouterr().err


def test_dagger_share_splits_each_side_by_its_frames_and_reaches_train(two_roots, tmp_path):
    import argparse

    import torch

    from scenarios.commands import dagger
    from twin.errors import UsageError
    from vla.checkpoint import save_checkpoint
    from vla.config import get_config
    from vla.model import VLAModel

    demos, round_1, enc = two_roots
    roots = [str(demos), str(round_1)]
    assert dagger.dagger_shares(roots, 1, None) is None
    assert dagger.dagger_shares(roots, 1, 0.5) == [0.5, 0.5]  # one root a side: the share itself
    three = dagger.dagger_shares([str(demos), str(round_1), str(round_1)], 1, 0.6)
    assert three[0] == pytest.approx(0.4) and three[1] == three[2] == pytest.approx(0.3)
    torch.manual_seed(0)
    learner = tmp_path / "learner"
    save_checkpoint(learner, VLAModel(get_config("forceu-vla-tiny")))
    parser = argparse.ArgumentParser()
    dagger.configure(parser)
    args = parser.parse_args(["--run", "r", "--data", str(demos), "--encoders", str(enc), "--out", "o",
                              "--dagger-share", "0.5"])
    argv = dagger._train_argv(args, tmp_path / "train-1", roots, 2, learner, learner)
    assert argv[argv.index("--data-shares") + 1] == "0.5,0.5"
    args.dagger_share = None
    assert "--data-shares" not in dagger._train_argv(args, tmp_path / "train-1", roots, 2, learner, learner)
    for bad in (1.5, -0.1, float("nan")):
        args.dagger_share = bad
        with pytest.raises(UsageError, match="--dagger-share .*must lie in \\[0, 1\\]"):
            dagger._check_args(args)
