"""`forceu compare`: bad input is refused before any episode runs; arms of different policies never merge."""

import json
import socket

import pytest

from scenarios.cli import main
from scenarios.sweep.engine import Arm, arm_labels

SYNTHETIC = ["--episode-fn", "scenarios.sweep.synthetic:synthetic_episode", "--no-progress",
             "--set", "trials_per_body_type=1", "--set", "tasks=[2]", "--workers", "1"]


def _fake_checkpoint(folder):
    folder.mkdir(parents=True)
    (folder / "model.safetensors").write_bytes(b"")
    (folder / "config.json").write_text(json.dumps({"format": "forceu-vla", "version": 1}))


def _no_sweep(monkeypatch):
    from scenarios.sweep import engine

    def refuse(*args, **kwargs):
        raise AssertionError("the sweep started although the input was invalid")
    monkeypatch.setattr(engine, "run_sweep", refuse)


def test_two_checkpoints_with_the_same_folder_name_stay_two_rows(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _fake_checkpoint(tmp_path / "checkpoints" / "forceu-vla")
    _fake_checkpoint(tmp_path / "other" / "forceu-vla")
    out = tmp_path / "out"
    assert main(["compare", "--policies", "vla:checkpoints/forceu-vla", "vla:other/forceu-vla", "hybrid",
                 "--out", str(out), *SYNTHETIC]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert sorted(metrics["metrics"]["overall"]) == ["hybrid", "vla:checkpoints/forceu-vla", "vla:other/forceu-vla"]
    assert [a["records"] for a in metrics["arms"]] == [3, 3, 3]  # each arm its own three episodes, none pooled
    md = (out / "report.md").read_text()
    assert "| vla:checkpoints/forceu-vla |" in md and "| vla:other/forceu-vla |" in md
    capsys.readouterr()
    assert main(["compare", "--report-only", "--out", str(out)]) == 0  # rebuilt from the records: still two rows
    assert sorted(json.loads((out / "metrics.json").read_text())["metrics"]["overall"])[1:] == [
        "vla:checkpoints/forceu-vla", "vla:other/forceu-vla"]


def test_arm_labels_keep_the_short_label_when_it_is_unique():
    arms = [Arm("hybrid", "hybrid"), Arm("hybrid", "position"), Arm("admittance", "admittance")]
    assert arm_labels(arms) == ["hybrid", "hybrid [position]", "admittance"]


@pytest.mark.parametrize("argv, message", [
    (["--policies", "hybrd", "--controller", "position"], "unknown policy 'hybrd'"),
    (["--policies", "hybrid?force_setpont_n=8"], "unexpected keyword argument 'force_setpont_n'"),
    (["--policies", "hybrid?force_setpoint_n=30"], "holds force set-points of 2-10 N"),
    (["--policies", "hybrid?force_setpoint_n=8", "--set", "force_setpoint_n=6"], "give it in one place only"),
    (["--policies", "vla:no/such/folder"], "no checkpoint there"),
    (["--policies", "ws://host:notaport"], "the port must be a number in 1-65535"),
    (["--checkpoints", "no-such-folder"], "--checkpoints 'no-such-folder' is not a folder"),
    (["--backend", "ray", "--address", "nonsense"], "--address 'nonsense' must read auto, HOST:PORT"),
    (["--lockstep", "0"], "lockstep 0: give a whole number of episodes run together, 1..64"),
    (["--lockstep=-1"], "lockstep -1: give a whole number"),
    (["--lockstep", "2.5"], "lockstep '2.5': give a whole number"),
])
def test_bad_input_is_refused_before_any_episode(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    _no_sweep(monkeypatch)
    assert main(["compare", "--out", str(tmp_path / "out"), *SYNTHETIC, *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("forceu compare: error: ") and message in err, err
    assert not (tmp_path / "out" / "sweep.json").exists()


def test_an_unreachable_ray_address_fails_fast(tmp_path, monkeypatch, capsys):
    _no_sweep(monkeypatch)
    with socket.socket() as sock:  # a port that was free a moment ago: nothing listens there
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    assert main(["compare", "--out", str(tmp_path / "out"), *SYNTHETIC, "--backend", "ray",
                 "--address", f"127.0.0.1:{port}"]) == 2
    assert f"cannot reach Ray at --address '127.0.0.1:{port}'" in capsys.readouterr().err


def test_an_unwritable_out_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["compare", "--out", str(blocker / "sub"), *SYNTHETIC]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert main(["compare", "--out", str(blocker), *SYNTHETIC]) == 2
    assert "is an existing file" in capsys.readouterr().err
    assert main(["compare", "--report-only", "--out", str(tmp_path / "nothing")]) == 2
    assert "is not a folder" in capsys.readouterr().err


@pytest.mark.parametrize("extra, expected", [([], 1), (["--lockstep", "4"], 4), (["--lockstep", "2"], 2)])
def test_the_sweep_runs_batchable_arms_one_at_a_time_unless_told(tmp_path, monkeypatch, extra, expected):
    from scenarios.commands.compare import DEFAULT_LOCKSTEP
    from scenarios.sweep import engine

    seen = {}

    class Stop(Exception):
        pass

    def capture(*args, **kwargs):
        seen.update(kwargs)
        raise Stop
    monkeypatch.setattr(engine, "run_sweep", capture)
    with pytest.raises(Stop):
        main(["compare", "--out", str(tmp_path / "out"), "--policies", "hybrid", *SYNTHETIC, *extra])
    assert DEFAULT_LOCKSTEP == 1 and seen["lockstep"] == expected
