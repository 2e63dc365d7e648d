"""Bad command-line values, second round (issue 35): every one a `forceu VERB: error: ...` with exit 2, refused
before any work starts and without leaving anything that blocks the corrected rerun."""

import json
import os
import time
import types

import pytest

from scenarios.cli import main as forceu
from scenarios.commands import checks
from scenarios.dataset.collect import CollectConfig, collect

SYNTHETIC_SOURCE = "synthetic:frames=12-16"
SYNTHETIC_EPISODES = "scenarios.sweep.synthetic:synthetic_episode"


def _error(capsys, verb: str) -> str:
    err = capsys.readouterr().err
    assert f"forceu {verb}: error: " in err and "Traceback" not in err, err
    return err


@pytest.fixture
def read_only(monkeypatch, tmp_path):
    """A folder where creating a file fails with EROFS, as on a read-only mount (tests may run as root, for
    whom chmod 555 changes nothing)."""
    folder = tmp_path / "read-only"
    folder.mkdir()

    def refuse(path, *args, **kwargs):
        if str(path).startswith(str(folder)):
            raise OSError(30, "Read-only file system", str(path))
        return os.open(path, *args, **kwargs)

    fake = types.SimpleNamespace(**{k: getattr(os, k) for k in ("O_CREAT", "O_EXCL", "O_WRONLY", "close", "unlink",
                                                               "getpid", "PathLike")}, open=refuse)
    monkeypatch.setattr(checks, "os", fake)
    return folder


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_collect_max_duration_is_checked_before_the_plan_is_written(value, tmp_path, capsys):
    out = tmp_path / "data"
    assert forceu(["collect", "--out", str(out), "--episodes", "1", "--workers", "1", "--no-progress",
                   "--source", SYNTHETIC_SOURCE, "--max-duration", value]) == 2
    assert "--max-duration" in _error(capsys, "collect")
    assert not (out / ".staging").exists()
    assert forceu(["collect", "--out", str(out), "--episodes", "1", "--workers", "1", "--no-progress",
                   "--source", SYNTHETIC_SOURCE]) == 0  # the corrected rerun


def test_a_staging_plan_with_nothing_staged_does_not_block_other_settings(tmp_path):
    out = tmp_path / "data"
    (out / ".staging").mkdir(parents=True)
    (out / ".staging" / "plan.json").write_text(json.dumps({"base_seed": 0, "max_duration_s": -1.0}))
    summary = collect(CollectConfig(out=out, episodes=1, source=SYNTHETIC_SOURCE, progress=False))
    assert summary.kept == 1


def test_the_collection_library_refuses_a_bad_time_limit_before_any_file(tmp_path):
    from scenarios.dataset.errors import PlanError

    for bad in (float("nan"), -1.0, 0.0):
        with pytest.raises(PlanError, match="time limit of an attempt"):
            collect(CollectConfig(out=tmp_path / "d", episodes=1, source=SYNTHETIC_SOURCE, max_duration_s=bad))
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize("argv, message", [
    (["collect", "--max-attempts", "0"], "--max-attempts 0: must be an integer >= 1"),
    (["collect", "--episodes", "0"], "--episodes 0: must be an integer >= 1"),
    (["collect", "--workers", "0"], "--workers 0: must be an integer >= 1"),
    (["dagger", "--max-duration", "nan"], "--max-duration nan: must be a number in"),
    (["dagger", "--rounds", "-1"], "--rounds -1: must be an integer >= 1"),
    (["compare", "--videos", "-1", "--policies", "hybrid"], "--videos -1: must be an integer >= 0"),
    (["compare", "--force-task", "9", "--policies", "hybrid"], "--force-task 9 is not a task of protocol 'quick'"),
    (["preview", "--task", "2", "--force", "nan"], "--force nan: must be a number in [0, 25] N"),
    (["preview", "--task", "2", "--force", "-100"], "--force -100: must be a number in [0, 25] N"),
    (["preview", "--task", "2", "--subject", "-7"], "--subject -7: must be an integer >= 0"),
    (["preview", "--task", "2", "--size", "100000", "100000"], "--size 100000 100000: each side must be 8-1024 px"),
    (["demo", "--subject", "-7"], "--subject -7: must be an integer >= 0"),
    (["demo", "--force", "nan"], "--force nan: must be a number in [0, 25] N"),
    (["demo", "--force", "1e308"], "--force 1e+308: must be a number in [0, 25] N"),
    (["run", "--policy", "hybrid", "--task", "2", "--subject", "5-2"], "subject range '5-2' is empty"),
])
def test_values_out_of_range_are_refused_up_front(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    extra = {"collect": ["--out", str(out), "--source", SYNTHETIC_SOURCE, "--no-progress"],
             "dagger": ["--run", "r", "--data", "d", "--encoders", "e", "--out", str(out)],
             "compare": ["--out", str(out), "--episode-fn", SYNTHETIC_EPISODES, "--no-progress"],
             "preview": ["--out", str(out), "--no-cameras"], "demo": ["--out", str(out)], "run": []}[argv[0]]
    start = time.perf_counter()
    with pytest.raises(SystemExit) if argv[0] == "run" else _nothing():
        code = forceu([*argv, *extra])
        assert code == 2
    assert message in _error(capsys, argv[0])
    assert time.perf_counter() - start < 10  # refused, not tried (preview --size once ran 26 s into a MemoryError)
    assert not out.exists() or not any(out.rglob("*.json")), sorted(out.rglob("*"))  # no record, plan or report


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_run_video_into_a_folder_under_a_file_or_read_only_is_refused_before_the_episode(tmp_path, read_only,
                                                                                          capsys):
    (tmp_path / "a-file").write_text("x")
    cases = {str(tmp_path): "is a folder; --video names a file",
             str(tmp_path / "a-file" / "x.mp4"): "a-file' is a file, not a folder",
             str(read_only / "x.mp4"): "is not writable: Read-only file system"}
    for video, message in cases.items():
        start = time.perf_counter()
        assert forceu(["run", "--policy", "hybrid", "--task", "2", "--subject", "0", "--video", video]) == 2
        assert message in _error(capsys, "run")
        assert time.perf_counter() - start < 10


def test_preview_reproduce_and_demo_refuse_an_unwritable_out(tmp_path, read_only, capsys):
    (tmp_path / "a-file").write_text("x")
    for verb, argv in (("preview", ["--task", "2", "--no-cameras"]), ("demo", []), ("reproduce", ["--quick"])):
        assert forceu([verb, *argv, "--out", str(read_only / "out")]) == 2
        assert "is not writable: Read-only file system" in _error(capsys, verb)
    assert forceu(["reproduce", "--quick", "--dry-run", "--out", str(tmp_path / "a-file")]) == 2
    assert "is an existing file" in _error(capsys, "reproduce")


@pytest.mark.parametrize("argv", [["--force-task", "9"], ["--videos", "-1"], ["--set", "held_force=\"on\""]])
def test_compare_refuses_a_bad_value_before_it_makes_the_out_folder(argv, tmp_path, capsys):
    out = tmp_path / "out"
    assert forceu(["compare", *argv, "--policies", "hybrid", "--out", str(out), "--episode-fn", SYNTHETIC_EPISODES,
                   "--no-progress"]) == 2
    assert _error(capsys, "compare")
    assert not out.exists()  # not even an empty folder (it once stayed behind after --force-task 9)
