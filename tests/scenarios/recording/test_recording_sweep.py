"""`forceu compare --rerun N`: a recording per arm of the chosen episodes, each the sweep's episode again (same
steps as its record), under DIR/rerun/<arm>/; a negative N is refused before anything runs."""

import json

import pytest

pytest.importorskip("rerun")

from scenarios.cli import main as forceu  # noqa: E402
from scenarios.recording import stream  # noqa: E402
from scenarios.recording.readback import summarize  # noqa: E402
from scenarios.sweep.store import SweepStore  # noqa: E402

TINY = ["--protocol", "quick", "--set", "tasks=[2]", "--set", 'subjects={"normal": [102]}',
        "--set", "trials_per_body_type=1", "--set", "max_duration_s=1.0", "--policies", "hybrid", "admittance",
        "--workers", "1", "--no-progress"]


def test_compare_records_the_chosen_episode_for_every_arm(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert forceu(["compare", *TINY, "--out", str(out), "--rerun", "1", "--json"]) in (0, 1)
    json.loads(capsys.readouterr().out)  # the summary stays machine-readable
    records = SweepStore(out).load_records()
    assert len(records) == 2
    for record in records:
        arm, episode = record["key"].split("/", 1)[0], record["episode_id"]
        path = out / "rerun" / arm / f"{episode}.rrd"
        assert summarize(path)[stream.PROBE].rows == record["metrics"]["timesteps_run"] + 1, path


def test_a_negative_count_is_refused(tmp_path, capsys):
    assert forceu(["compare", *TINY, "--out", str(tmp_path / "x"), "--rerun", "-1"]) == 2
    assert "--rerun must be a number of episodes >= 0, got -1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
