"""scripts/paired_redraws.py counts each paired run's gains and losses against the record on the episodes every run
finished, the runs' discordance with each other, and how the record and its redraws split the episodes; bad input
is refused by name."""

import json

import pytest


@pytest.fixture(scope="module")
def redraws(load_script):
    return load_script("paired_redraws")


def _run(path, outcomes, cut=False):
    lines = [json.dumps({"index": i, "success": s}) for i, s in outcomes.items()]
    path.write_text("\n".join(lines) + ("\n{\"index\": 9" if cut else "") + "\n")
    return path


def test_gains_losses_and_splits_on_the_common_episodes(redraws, tmp_path):
    record = [True, False, True, False, True]
    seed1 = redraws.read_run(_run(tmp_path / "a.jsonl", {0: True, 1: True, 2: False, 3: False, 4: True}, cut=True))
    seed2 = redraws.read_run(_run(tmp_path / "b.jsonl", {0: True, 1: False, 2: True, 3: False}))
    out = redraws.compare(record, {"seed1": seed1, "seed2": seed2}, ["seed1", "seed2"])
    assert out["episodes"] == 4  # index 4 is not in seed2; the cut line is skipped
    assert out["rows"]["record"] == {"solved": 2}
    assert out["rows"]["seed1"] == {"solved": 2, "gains": 1, "losses": 1, "mcnemar_p": 1.0}
    assert out["rows"]["seed2"]["gains"] == out["rows"]["seed2"]["losses"] == 0
    assert out["discordant_pairs"] == {"seed1 / seed2": 2}
    assert out["record_and_redraws"] == {"all": 1, "none": 1, "split": 2}
    assert out["solved_by_k_draws"] == {0: 1, 1: 1, 2: 1, 3: 1}
    assert "| seed1 | 2 | 1 | 1 | 1.00 |" in redraws.render(out)


def test_exact_mcnemar(redraws):
    assert redraws.exact_mcnemar(0, 0) == 1.0
    assert redraws.exact_mcnemar(5, 0) == pytest.approx(2 / 32)
    assert redraws.exact_mcnemar(9, 4) == pytest.approx(0.2668, abs=1e-4)


def test_bad_input_is_refused_by_name(redraws, tmp_path):
    record = tmp_path / "rec.json"
    record.write_text(json.dumps({"outcomes": [True, False]}))
    run = _run(tmp_path / "a.jsonl", {0: True})
    with pytest.raises(SystemExit, match="not NAME=PATH"):
        redraws.main(["--record", str(record), str(run)])
    with pytest.raises(SystemExit, match="--redraws names"):
        redraws.main(["--record", str(record), f"a={run}", "--redraws", "b"])
    (tmp_path / "r.jsonl").write_text('{"index": 0, "success": true}\n{"index": 0, "success": false}\n')
    with pytest.raises(SystemExit, match="repeats layout index 0"):
        redraws.read_run(tmp_path / "r.jsonl")


def test_mean_vs_mean_pairs_each_episode_over_unequal_draws(redraws, tmp_path):
    record = [True, False, True, False]
    runs = {"seed1": {0: True, 1: False, 2: False, 3: False}, "a0": {0: True, 1: True, 2: True, 3: False},
            "a1": {0: True, 1: True, 2: False, 3: False}}
    out = redraws.mean_vs_mean(record, runs, ["seed1"], {"a": ["a0", "a1"]})["a"]
    # per episode: candidate 1, 1, 0.5, 0; the record and seed1: 1, 0, 0.5, 0 -> one episode better, none worse
    assert out["mean_solved"] == 2.5 and out["previous_mean_solved"] == 1.5 and out["difference"] == 1.0
    assert (out["episodes_better"], out["episodes_worse"], out["draws"], out["previous_draws"]) == (1, 0, 2, 2)
    assert out["sign_flip_p"] == 1.0  # one episode differs: both signs as extreme
    assert 0 < out["permutation_p"] <= 1
    with pytest.raises(SystemExit, match="give runs that are not --redraws"):
        redraws.mean_vs_mean(record, runs, ["seed1"], {"a": ["a0", "seed1"]})
    with pytest.raises(SystemExit, match="names \\['nope'\\]"):
        redraws.mean_vs_mean(record, runs, ["seed1"], {"a": ["nope"]})
    with pytest.raises(SystemExit, match="is not NAME=RUN,RUN"):
        redraws.group("a")


def test_the_permutation_p_by_hand(redraws):
    from scenarios.report.clustered import sign_flip_p

    # one draw each: dealing each episode's two outcomes at random is flipping the sign of its difference
    wins, old = [1, 1, 0, 1, 0, 1], [0, 0, 1, 0, 0, 0]
    assert redraws.permutation_p(wins, 1, old, 1) == pytest.approx(
        sign_flip_p([a - b for a, b in zip(wins, old)]))
    assert redraws.permutation_p([1, 1], 1, [0, 0], 1) == pytest.approx(0.5)
    # five episodes, the candidate 2 of 2 and the other 0 of 5 on each: only the observed deal is as extreme,
    # P = (C(2,2) C(5,0) / C(7,2))^5 = (1/21)^5
    assert redraws.permutation_p([2] * 5, 2, [0] * 5, 5) == pytest.approx(21.0 ** -5)
    assert redraws.permutation_p([1, 1], 2, [2, 3], 5) == pytest.approx(1.0)  # rates 0.5 / 0.4 and 0.6: T = 0


def test_the_mean_vs_mean_table(redraws, tmp_path, capsys):
    record = tmp_path / "rec.json"
    record.write_text(json.dumps({"outcomes": [True, False, True]}))
    paths = [_run(tmp_path / f"{n}.jsonl", o) for n, o in
             (("s1", {0: True, 1: False, 2: True}), ("c0", {0: True, 1: True, 2: True}), ("c1", {0: True, 1: True,
                                                                                                 2: False}))]
    assert redraws.main(["--record", str(record), f"s1={paths[0]}", f"c0={paths[1]}", f"c1={paths[2]}",
                         "--redraws", "s1", "--mean-vs-mean", "cand=c0,c1"]) == 0
    assert "| cand (2) | 2.5 | 2.0 (2) | +0.5 | 1 / 1 |" in capsys.readouterr().out
