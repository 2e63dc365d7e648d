"""scripts/safety_held_validation.py refuses protocol subjects with the shared rule (scenarios.protocol.pools), before
any episode runs or any result file is written."""

import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.fixture
def script(monkeypatch, load_script):
    monkeypatch.syspath_prepend(str(SCRIPTS))  # its sibling result_lines
    yield load_script("safety_held_validation")
    sys.modules.pop("result_lines", None)


class _Ran(Exception):
    pass


def _no_episode(*args):
    raise _Ran(args)


def test_protocol_subjects_are_refused_before_anything_runs(script, monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(script, "one", _no_episode)
    out = tmp_path / "held.jsonl"
    with pytest.raises(SystemExit) as exit_:
        script.main(["--out", str(out), "--subjects", "12,101-102,230"])
    assert exit_.value.code == 2 and not out.exists()
    err = capsys.readouterr().err
    assert "subjects 101-102, 230 belong to an evaluation protocol" in err
    assert "validate on 10-19, 160-199" in err  # the valid pools, from the shared pools module


def test_validation_subjects_pass_the_check(script, monkeypatch, tmp_path):
    monkeypatch.setattr(script, "one", _no_episode)
    with pytest.raises(_Ran) as ran:
        script.main(["--out", str(tmp_path / "held.jsonl"), "--subjects", "12,170", "--tasks", "3",
                     "--policies", "hybrid"])
    assert ran.value.args[0] == ("hybrid", 3, 12, False)  # the first pair's governor-off episode
