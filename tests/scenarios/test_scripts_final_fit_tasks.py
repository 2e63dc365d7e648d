"""scripts/final_fit_tasks.py: the final fits against the shipped record per task, body type and lying position,
tasks 1-4 included, and the declared rule (a candidate loses tasks 1-4 with more losses than gains and p < alpha)."""

import json

import pytest


@pytest.fixture(scope="module")
def tasks(load_script):
    return load_script("final_fit_tasks")


def _lines(path, outcomes, stops=()):
    rows = [{"index": i, "success": s, "stop_reason": "success" if s else ("force_limit" if i in stops else "time_limit"),
             "duration_s": 4.0 if s else 90.0, "force_peak_n": 6.0 + i, "force_in_band_frac": 0.5 + i / 100}
            for i, s in outcomes.items()]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def _record(tmp_path, n=12):
    record = {"outcomes": [True] * n, "episode_tasks": [5 if i % 3 == 0 else 1 + i % 2 for i in range(n)],
              "episode_bodies": ["obese" if i % 2 else "slim" for i in range(n)],
              "episode_lying": ["higher"] * n, "force_peak_n": [5.0] * n, "force_in_band_frac": [0.9] * n}
    (tmp_path / "rec.json").write_text(json.dumps(record))
    return str(tmp_path / "rec.json")


def test_groups_figures_and_the_rule(tasks, tmp_path, capsys):
    rec = _record(tmp_path)
    t5 = _lines(tmp_path / "t5.jsonl", {i: i != 0 for i in range(0, 12, 3)})
    lose = _lines(tmp_path / "lose.jsonl", {i: False for i in range(12) if i % 3}, stops={1})  # 8 losses, 0 gains
    keep = _lines(tmp_path / "keep.jsonl", {i: i != 1 for i in range(12) if i % 3})
    assert tasks.main(["--record", rec, "--candidate", f"a={lose},{t5}", "--candidate", f"b={keep},{t5}",
                       "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["episodes"] == 12 and out["loses_tasks_1_4"] == {"a": True, "b": False}
    a = out["groups"]["a"]
    assert list(a) == ["all", "tasks 1-4", "task 1", "task 2", "task 5", "tasks 1-4, obese", "tasks 1-4, slim",
                       "tasks 1-4, higher"]
    assert a["tasks 1-4"] == {"episodes": 8, "shipped": 8, "candidate": 0, "gains": 0, "losses": 8,
                              "mcnemar_p": pytest.approx(2 / 2 ** 8), "candidate_peak_n": 17.0,
                              "shipped_peak_n": 5.0, "candidate_in_band": pytest.approx(0.5 + 48 / 800),
                              "shipped_in_band": pytest.approx(0.9), "stops": 1, "stop_reasons": ["force_limit"]}
    assert a["all"]["candidate"] == 3 and a["task 5"]["losses"] == 1 and a["task 1"]["episodes"] == 4
    assert out["groups"]["b"]["tasks 1-4"]["losses"] == 1 and out["groups"]["b"]["tasks 1-4"]["mcnemar_p"] == 1.0
    assert tasks.main(["--record", rec, "--candidate", f"a={lose},{t5}"]) == 0
    text = capsys.readouterr().out
    assert "| tasks 1-4 | 8 | 8 | 0 | 0 / 8 (0.0078) |" in text and "a: loses tasks 1-4" in text
    assert tasks.main(["--record", rec, "--candidate", f"b={keep}", "--alpha", "1.01", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["loses_tasks_1_4"] == {"b": True}  # 1 loss, 0 gains, p 1 < 1.01


def test_an_index_in_two_files_is_refused(tasks, tmp_path):
    rec = _record(tmp_path)
    one = _lines(tmp_path / "one.jsonl", {1: True, 2: True})
    two = _lines(tmp_path / "two.jsonl", {2: False})
    with pytest.raises(SystemExit, match="layout index 2 is in two"):
        tasks.main(["--record", rec, "--candidate", f"a={one},{two}"])


def test_a_significant_gain_is_not_a_loss(tasks, tmp_path, capsys):
    rec = json.loads(open(_record(tmp_path)).read())
    rec["outcomes"] = [False] * 12
    (tmp_path / "rec.json").write_text(json.dumps(rec))
    win = _lines(tmp_path / "win.jsonl", {i: True for i in range(12) if i % 3})  # 8 gains, 0 losses, p 0.0078
    assert tasks.main(["--record", str(tmp_path / "rec.json"), "--candidate", f"w={win}", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["groups"]["w"]["tasks 1-4"]["gains"] == 8 and out["loses_tasks_1_4"] == {"w": False}
