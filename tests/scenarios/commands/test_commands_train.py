"""`forceu train`: bad values are refused before any data is read or any step is trained."""

import pytest

from scenarios.cli import main


@pytest.mark.parametrize("argv, message", [
    (["--horizon", "0"], "--horizon 0: must be an integer >= 1"),
    (["--steps", "0"], "--steps 0: must be an integer >= 1"),
    (["--batch-size", "-2"], "--batch-size -2: must be an integer >= 1"),
    (["--lr", "0"], "--lr 0: must be a positive learning rate"),
    (["--data", "no-such-dataset"], "--data 'no-such-dataset' is not a folder"),
])
def test_bad_values_are_refused_up_front(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--config", "forceu-vla-tiny", "--out", str(tmp_path / "run"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("forceu train: error: ") and message in err, err
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_an_unwritable_out_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["train", "--config", "forceu-vla-tiny", "--steps", "1", "--out", str(blocker / "run")]) == 2
    assert "forceu train: error: --out" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    ([], "--out DIR is required"),
    (["--prepare-only"], "--prepare-only needs --encoders DIR"),
    (["--prepare-only", "--encoders", "enc", "--resume"], "--out DIR is required"),
])
def test_out_is_required_except_to_prepare_the_encoders(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["train", "--config", "forceu-vla-tiny", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("forceu train: error: ") and message in err, err


def test_the_validator_scores_on_the_chosen_layout_and_keeps_the_best(tmp_path, monkeypatch, capsys):
    """``--validate-layout`` reaches ``validation_success``; the first checkpoint of the best rate stays in best/
    unless a later one is as good (ties go to the later); an unknown layout is refused with the choices."""
    import json

    from scenarios.commands.train_recipe import Validator
    from scenarios.dataset import validation

    rates, asked = iter([0.5, 0.8, 0.8, 0.6]), []

    def fake(name, n, layout="crossed"):
        asked.append((name, n, layout))
        return next(rates), {"layout": layout}

    monkeypatch.setattr(validation, "validation_success", fake)
    validator = Validator(tmp_path, 7, "bodies")
    for step in (1, 2, 3, 4):
        (tmp_path / f"c{step}").mkdir()
        (tmp_path / f"c{step}" / "step.txt").write_text(str(step))
        validator(step, tmp_path / f"c{step}")
    assert [a[2] for a in asked] == ["bodies"] * 4 and all(a[1] == 7 for a in asked)
    assert (tmp_path / "best" / "step.txt").read_text() == "3"
    assert [json.loads(line)["layout"] for line in (tmp_path / "validation.jsonl").read_text().splitlines()] == \
        ["bodies"] * 4
    assert "(bodies)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--config", "forceu-vla-tiny", "--out", str(tmp_path / "r"), "--validate-layout", "diagonal"])
    assert "invalid choice: 'diagonal'" in capsys.readouterr().err
