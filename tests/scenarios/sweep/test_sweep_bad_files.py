"""A sweep folder's damaged files and a killed run (issue 35, item 7 and the kill note): named errors, and a
manifest that tells the truth about a run that never finished."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from scenarios.cli import main as forceu
from scenarios.protocol import get_scenario, resolve_scenario
from scenarios.protocol.model import ScenarioError
from scenarios.sweep.engine import Arm, run_sweep
from scenarios.sweep.store import SweepError, SweepStore

SYNTHETIC = "scenarios.sweep.synthetic:synthetic_episode"
TINY = ["--policies", "hybrid", "--set", "tasks=[2]", "--set", "trials_per_body_type=1", "--workers", "1",
        "--episode-fn", SYNTHETIC, "--no-progress"]
REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "s"
    run_sweep(out, get_scenario("quick", tasks=[2], trials_per_body_type=1), [Arm("hybrid", "hybrid")],
              episode_fn=SYNTHETIC, progress=False)
    return out


def _copy(sweep, tmp_path):
    import shutil

    target = tmp_path / "copy"
    shutil.copytree(sweep, target)
    return target


def test_a_protocol_file_that_is_not_utf8_or_a_folder_is_named(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_bytes(b'\xff\xfe{"name": "x"}')
    with pytest.raises(ScenarioError, match="not UTF-8 text"):
        resolve_scenario(str(bad))
    with pytest.raises(ScenarioError, match="is a folder; give a scenario JSON file or a protocol name"):
        resolve_scenario(str(tmp_path))


@pytest.mark.parametrize("content, message", [
    (b"\xff\xfe not json", "is not valid JSON"),
    (b"[1, 2]", "holds a JSON list, not a sweep manifest"),
    (b'{"runs": 3}', "holds an object whose 'runs' is not a list, not a sweep manifest"),
])
@pytest.mark.parametrize("mode", ["--report-only", "--resume"])
def test_a_damaged_sweep_json_is_an_error_with_report_only_and_resume(sweep, tmp_path, capsys, content, message,
                                                                       mode):
    out = _copy(sweep, tmp_path)
    (out / "sweep.json").write_bytes(content)
    assert forceu(["compare", mode, "--out", str(out), *([] if mode == "--report-only" else TINY)]) == 2
    err = capsys.readouterr().err
    assert "forceu compare: error: " in err and message in err and "Traceback" not in err, err


def test_a_record_with_only_a_key_is_named_with_its_fix(sweep, tmp_path, capsys):
    out = _copy(sweep, tmp_path)
    path = next((out / "episodes").glob("*/*.json"))
    path.write_text(json.dumps({"key": json.loads(path.read_text())["key"]}))
    with pytest.raises(SweepError, match=r"is not a record .* it lacks \['arm', 'episode_id', 'plan', 'success'"):
        SweepStore(out).load_records()
    for mode in (["--report-only"], ["--resume", *TINY]):
        assert forceu(["compare", *mode, "--out", str(out)]) == 2
        assert "delete it and run forceu compare --resume" in capsys.readouterr().err


KILL_AFTER = """
import os, sys
from scenarios.protocol import get_scenario
from scenarios.sweep.engine import Arm, run_sweep
from scenarios.sweep.synthetic import synthetic_episode

class DieAfter:  # the whole process dies (kill -9 alike) while the 4th episode runs
    calls = 0
    def __call__(self, job):
        DieAfter.calls += 1
        if DieAfter.calls == 4:
            os._exit(9)
        return synthetic_episode(job)

fn = DieAfter()
fn.__module__, fn.__qualname__ = "scenarios.sweep.synthetic", "synthetic_episode"
run_sweep(sys.argv[1], get_scenario("quick", tasks=[2], trials_per_body_type=2), [Arm("hybrid", "hybrid")],
          episode_fn=fn, progress=False)
"""


def test_a_killed_run_is_recorded_as_interrupted_with_its_true_count(tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.run([sys.executable, "-c", KILL_AFTER, str(out)], cwd=REPO, capture_output=True, timeout=120)
    assert proc.returncode == 9, proc.stderr.decode()
    run = json.loads((out / "sweep.json").read_text())["runs"][-1]
    assert run["interrupted"] is True and run["finished"] is None and run["ran"] == 3
    assert len(SweepStore(out).done_keys()) == 3
