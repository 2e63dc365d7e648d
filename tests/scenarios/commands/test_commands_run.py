"""``forceu run``: one episode with --json and --out; several episodes; errors at the boundary."""

import json

import numpy as np
import pytest
from PIL import Image

from scenarios.cli import main


def test_run_json_and_out(tmp_path, capsys):
    out = tmp_path / "ep"
    code = main(["run", "--policy", "hybrid", "--task", "1", "--subject", "0", "--seed", "0", "--json",
                 "--out", str(out)])
    assert code == 0
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("success", "timesteps", "force_mean_n", "force_std_n", "force_rmse_n", "force_peak_n",
                "force_in_band_frac", "protective_stops"):
        assert key in record
    assert record["success"] is True and record["controller"] == "hybrid" and record["timesteps"] > 0
    series = np.load(out / "series.npz")
    assert len(series["t"]) == record["timesteps"] + 1 and len(series["tick_t"]) > 30 * record["timesteps"]
    header = (out / "series.csv").read_text().splitlines()[0].split(",")
    assert {"t", "normal_force", "stage", "plane_ok"} <= set(header)
    png = Image.open(out / "force.png")
    assert png.size[0] > 600 and np.asarray(png).std() > 10  # a drawn figure, not a blank canvas
    assert json.loads((out / "metrics.json").read_text())["timesteps"] == record["timesteps"]
    _assert_a_sweep_record(json.loads((out / "episode.json").read_text()), record)


def _assert_a_sweep_record(episode, record):
    """episode.json is what a sweep stores per episode: its keys, and this run's policy, seed, start, condition."""
    from scenarios.protocol import EpisodePlan
    from scenarios.sweep.engine import RECORD_FORMAT, Arm, EpisodeJob, execute

    plan = EpisodePlan.from_dict(episode["plan"])
    fake = execute(EpisodeJob(Arm("hybrid", "hybrid"), plan),
                   lambda job: {"success": True, "metrics": {}, "series": {"t": [0.0]}})
    assert episode.keys() == fake.keys() and episode["plan"].keys() == fake["plan"].keys()
    assert episode["format"] == RECORD_FORMAT and episode["policy"] == "hybrid" and episode["controller"] == "hybrid"
    assert (plan.task, plan.subject, plan.seed, plan.start_direction, plan.condition) == (1, 0, 0, 0, "nominal")
    assert episode["code_version"] and episode["success"] is record["success"]
    assert episode["metrics"]["timesteps"] == record["timesteps"] and len(episode["series"]["t"]) == len(
        episode["series"]["normal_force"]) == record["timesteps"] + 1


def test_a_run_names_its_condition_as_the_protocols_do():
    from scenarios.commands.run import condition_name
    from scenarios.runner.episode import EpisodeSpec

    assert condition_name(EpisodeSpec(task=1, subject=0)) == "nominal"
    assert condition_name(EpisodeSpec(task=1, subject=0, lying_position="higher")) == "lying_higher"
    assert condition_name(EpisodeSpec(task=1, subject=0, breathing="deep", patient_shift_m=0.03)) == \
        "deep_breathing+patient_shift_+0.03m"


def test_run_several_episodes_and_controller_override(capsys):
    code = main(["run", "--policy", "expert", "--controller", "admittance", "--task", "1", "4", "--subject", "0",
                 "--start-direction", "cycle", "--max-duration", "12", "--json"])
    assert code == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    assert [r["task"] for r in lines[:2]] == [1, 4] and [r["start_direction"] for r in lines[:2]] == [1, 4]
    assert all(r["controller"] == "admittance" for r in lines[:2])
    assert lines[-1]["episodes"] == 2 and lines[-1]["successes"] == sum(r["success"] for r in lines[:2])


def test_run_errors_name_the_valid_options(capsys):
    assert main(["run", "--policy", "hybrd", "--task", "1", "--subject", "0"]) == 2
    err = capsys.readouterr().err
    assert "hybrid" in err and "Did you mean" in err
    assert main(["run", "--policy", "hybrid", "--task", "9", "--subject", "0"]) == 2
    assert "Valid" in capsys.readouterr().err


def _no_episode(monkeypatch):
    """Fail the test if an episode starts: a bad value must be refused before any work is spent."""
    from scenarios.runner import episode

    def refuse(*args, **kwargs):
        raise AssertionError("an episode ran although the input was invalid")
    monkeypatch.setattr(episode, "run_episode", refuse)


@pytest.mark.parametrize("extra, message", [
    (["--max-duration", "-5"], "--max-duration -5: must be a number in [0.06667, 3600] s"),
    (["--max-duration", "nan"], "--max-duration nan: must be a number"),
    (["--seed", "-1"], "--seed -1: must be a non-negative integer"),
    (["--patient-shift", "100"], "--patient-shift 100: must be a number in [-0.1, 0.1] m"),
    (["--force-setpoint", "40"], "--force-setpoint 40: must be a number in [0.5, 15] N"),
    (["--workers", "0"], "--workers 0: must be at least 1"),
])
def test_bad_values_are_refused_before_the_episode(extra, message, monkeypatch, capsys):
    _no_episode(monkeypatch)
    assert main(["run", "--policy", "hybrid", "--task", "1", "--subject", "0", *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("forceu run: error: ") and message in err, err


def test_an_existing_file_as_out_is_refused_before_the_episode(tmp_path, monkeypatch, capsys):
    _no_episode(monkeypatch)
    target = tmp_path / "taken.txt"
    target.write_text("mine")
    assert main(["run", "--policy", "hybrid", "--task", "1", "--subject", "0", "--out", str(target)]) == 2
    assert "is an existing file" in capsys.readouterr().err and target.read_text() == "mine"
    assert main(["run", "--policy", "hybrid", "--task", "1", "--subject", "0", "--out", str(target / "sub")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_out_with_several_episodes_writes_one_folder_each(tmp_path, capsys):
    out = tmp_path / "many"
    assert main(["run", "--policy", "hybrid", "--task", "1", "--subject", "0-1", "--max-duration", "0.5",
                 "--out", str(out), "--json"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    for record in lines[:2]:
        folder = out / f"task1-subject{record['subject']}"
        assert json.loads((folder / "metrics.json").read_text())["subject"] == record["subject"]
        assert (folder / "force.png").is_file() and (folder / "series.npz").is_file()


def test_the_force_setpoint_reaches_the_scanner_and_the_metrics(monkeypatch, capsys):
    from scenarios.runner import episode

    seen = {}

    def spy(policy, spec_, **kwargs):
        seen["scanner"], seen["episode"] = policy.keeper.setpoint, spec_.force_setpoint_n
        raise KeyboardInterrupt  # stop before the physics: the set-points are what this test is about
    monkeypatch.setattr(episode, "run_episode", spy)
    for argv, want in ((["--force-setpoint", "8"], 8.0), ([], 5.0)):
        with pytest.raises(KeyboardInterrupt):
            main(["run", "--policy", "hybrid", "--task", "2", "--subject", "0", *argv])
        assert seen == {"scanner": want, "episode": want}
    with pytest.raises(KeyboardInterrupt):
        main(["run", "--policy", "hybrid?force_setpoint_n=8", "--task", "2", "--subject", "0"])
    assert seen == {"scanner": 8.0, "episode": 8.0}
    assert main(["run", "--policy", "hybrid?force_setpoint_n=8", "--force-setpoint", "6", "--task", "2",
                 "--subject", "0"]) == 2
    assert "give it in one place only" in capsys.readouterr().err


def test_a_scan_at_8_n_holds_8_n_and_is_scored_against_8_n(capsys):
    assert main(["run", "--policy", "hybrid", "--task", "2", "--subject", "0", "--force-setpoint", "8",
                 "--json"]) == 0
    record = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert record["force_setpoint_n"] == 8.0
    assert abs(record["force_mean_n"] - 8.0) < 1.0, record["force_mean_n"]  # held at 8 N, not at the default 5


def test_help_states_the_episode_range_and_the_scanners_narrower_one(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "0.5-15 N; hybrid, admittance and expert hold 2-10 N" in text


def test_held_force_on_or_off_reaches_the_episode(monkeypatch, capsys):
    from scenarios.runner import episode

    seen = []

    def spy(policy, spec_, **kwargs):
        seen.append(spec_.held_force)
        raise KeyboardInterrupt  # stop before the physics: the switch is what this test is about
    monkeypatch.setattr(episode, "run_episode", spy)
    for argv in (["--held-force", "on"], ["--held-force", "off"], []):
        with pytest.raises(KeyboardInterrupt):
            main(["run", "--policy", "hybrid", "--task", "2", "--subject", "0", *argv])
    assert seen == [True, False, None]
    with pytest.raises(SystemExit):
        main(["run", "--policy", "hybrid", "--task", "2", "--subject", "0", "--held-force", "yes"])
    assert "invalid choice: 'yes' (choose from 'on', 'off')" in capsys.readouterr().err
