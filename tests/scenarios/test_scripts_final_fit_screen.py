"""scripts/final_fit_screen.py: the final fits' task-5 screen against the shipped model's draws: per run gains and
losses against each draw, strata means, the declared bar's test, the candidates' peak force and stops."""

import json

import pytest


@pytest.fixture(scope="module")
def screen(load_script):
    return load_script("final_fit_screen")


def _lines(path, outcomes, stop="time_limit", peak=6.0):
    rows = [{"index": i, "success": s, "stop_reason": "success" if s else stop, "duration_s": 4.0 if s else 90.0,
             "force_peak_n": peak + i} for i, s in outcomes.items()]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def test_the_screen_on_a_tiny_layout(screen, tmp_path, capsys):
    record = {"outcomes": [True, False, False, True], "episode_bodies": ["obese", "slim", "obese", "slim"],
              "episode_lying": ["higher", "higher", "lower", "lower"]}
    (tmp_path / "rec.json").write_text(json.dumps(record))
    s1 = _lines(tmp_path / "s1.jsonl", {0: True, 1: False, 2: False, 3: False})
    c0 = _lines(tmp_path / "c0.jsonl", {0: True, 1: True, 2: True, 3: True})
    c1 = _lines(tmp_path / "c1.jsonl", {0: True, 1: True, 2: False, 3: True}, stop="force_limit")
    assert screen.main(["--record", str(tmp_path / "rec.json"), "--shipped", f"seed1={s1}",
                        "--candidate", f"c={c0},{c1}", "--bar", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["solved"] == {"seed0": 2, "seed1": 1, "c0": 4, "c1": 3}
    assert out["versus_shipped"]["c1"]["seed0"] == {"gains": 1, "losses": 0, "mcnemar_p": 1.0}
    assert out["versus_shipped"]["c0"]["seed1"]["gains"] == 3
    assert out["strata"][0] == ["obese", 2, {"shipped": 1.0, "c": 1.5}]  # (1 + 1) / 2 and (2 + 1) / 2
    test = out["test"]["c"]
    assert test["mean_solved"] == 3.5 and test["previous_mean_solved"] == 1.5 and not test["passes"]  # p >= 0.1
    assert out["safety"]["c"] == {"episodes": 8, "peak_force_n": 9.0, "stops": ["force_limit"],
                                  "median_time_to_success_s": 4.0}
    assert screen.main(["--record", str(tmp_path / "rec.json"), "--shipped", f"seed1={s1}",
                        "--candidate", f"c={c0},{c1}", "--bar", "3", "--alpha", "1.01", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["test"]["c"]["passes"]
    with pytest.raises(SystemExit, match="is not seedN=PATH"):
        screen.main(["--record", str(tmp_path / "rec.json"), "--shipped", f"seed0={s1}", "--candidate", f"c={c0}"])
