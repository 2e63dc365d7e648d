"""The selection's noise-seed axis: each model on every episode once per seed, records keyed by (episode, seed),
resumable, the decision paired per episode over the seeds (scenarios/dataset/noise_seeds.py)."""

import contextlib
import hashlib
import io
import json

import pytest
from dataset_testlib import fake_selection_runs

from scenarios.dataset import noise_seeds, selection
from scenarios.dataset.noise_seeds import clustered_decision, parse_noise_seeds, select_seeds, status_seeds
from scenarios.dataset.selection import SelectionError, select
from scenarios.report.paired import mcnemar_exact

# outcomes by (policy, noise seed): the candidate gains 15 episodes with seed 0, 10 of them again with seed 1
TABLE = {("new", 0): [True] * 180 + [False] * 20, ("new", 1): [True] * 160 + [False] * 5 + [True] * 10 + [False] * 25,
         ("new", 2): [True] * 170 + [False] * 30,
         ("old", 0): [True] * 165 + [False] * 35, ("old", 1): [True] * 160 + [False] * 40,
         ("old", 2): [True] * 165 + [False] * 35}
# selection.main(["new", "old", "--layout", "stratified", "--out", DIR]) before the axis existed (f0c76ab..d54079d,
# same fake runner, code "abc1234", kernels {"FAKE_KERNELS": "1"}): sha256 of stdout, then each file's name and bytes
OLD_MAIN_SHA256 = "7f619510b68ea49423314afea2194b18a2c58189a53d962bd31ae5b6bc125dc5"


@pytest.fixture
def fake_runs(monkeypatch):
    """Each episode replaced by TABLE's outcome for the policy name's (name, seed) (dataset_testlib)."""
    from scenarios.policies.registry import split_name

    def outcome(policy, index):
        target, kwargs = split_name(policy)
        return TABLE[target, kwargs.get("seed", 0)][index]

    return fake_selection_runs(monkeypatch, outcome)


def _main_digest(argv, folder):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert selection.main(argv) == 0
    digest = hashlib.sha256(out.getvalue().encode())
    for path in sorted(folder.iterdir()):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


@pytest.mark.parametrize("extra", [[], ["--noise-seeds", "0"]])
def test_the_default_is_the_single_seed_selection_byte_for_byte(extra, fake_runs, tmp_path, monkeypatch):
    monkeypatch.setattr(selection, "kernels", lambda env=None: {"FAKE_KERNELS": "1"})
    argv = ["new", "old", "--layout", "stratified", "--out", str(tmp_path), *extra]
    assert _main_digest(argv, tmp_path) == OLD_MAIN_SHA256
    assert len(fake_runs) == 400 and all("seed" not in policy for policy, _ in fake_runs)


def test_seeds_multiply_the_jobs_and_key_the_records(fake_runs, tmp_path):
    decision = select_seeds("new", "old", (0, 1, 2), 200, "stratified", out=tmp_path)
    assert len(fake_runs) == 3 * 2 * 200
    assert list(dict.fromkeys(p for p, _ in fake_runs)) == ["new", "new?seed=1", "new?seed=2", "old", "old?seed=1",
                                                            "old?seed=2"]
    assert not (tmp_path / "selection.json").exists()
    assert json.loads((tmp_path / "selection-seeds-0_1_2.json").read_text()) == decision
    files = {json.loads(f.read_text())["policy"]: f for f in tmp_path.glob("*.json") if "selection" not in f.name}
    assert set(files) == {"new", "new?seed=1", "new?seed=2", "old", "old?seed=1", "old?seed=2"}
    assert json.loads(files["old?seed=1"].read_text())["outcomes"] == TABLE["old", 1]
    assert files["new"].name == f"{selection._slug('new')}.json"  # seed 0 is the single-seed record
    assert {s: t["candidate_successes"] for s, t in decision["per_seed"].items()} == {"0": 180, "1": 170, "2": 170}
    assert (decision["pooled_gains"], decision["pooled_losses"]) == (15 + 10 + 5, 0)
    assert decision["episodes_better"] == 15 and decision["episodes_worse"] == 0 and decision["ship"]
    assert decision["mean_difference"] == pytest.approx(30 / 600)
    assert decision["episode_rates"]["candidate"][165:170] == [1.0] * 5
    assert sum(r["episodes"] for r in decision["breakdown"]["task"].values()) == 600  # draws, not episodes


def test_seed_zero_reuses_the_single_seed_record_and_a_killed_run_resumes_by_episode_and_seed(fake_runs, tmp_path):
    select("new", "old", 200, "stratified", out=tmp_path)
    assert len(fake_runs) == 400
    fake_runs.fail_after = 400 + 200 + 50  # the candidate's seed 1, then 50 of the shipped model's seed 1
    with pytest.raises(KeyboardInterrupt):
        select_seeds("new", "old", (0, 1), 200, "stratified", out=tmp_path)
    assert fake_runs[400:600] == [("new?seed=1", i) for i in range(200)]  # seed 0 of both read back
    interim = status_seeds("new", "old", (0, 1), 200, "stratified", None, tmp_path)
    assert interim["finished"] == {"new": {"0": 200, "1": 200}, "old": {"0": 200, "1": 50}}
    assert interim["episodes"] == 50 and not interim["complete"] and not interim["ship"]
    assert len(fake_runs) == 650  # status ran nothing
    fake_runs.fail_after = None
    decision = select_seeds("new", "old", (0, 1), 200, "stratified", out=tmp_path)
    assert fake_runs[650:] == [("old?seed=1", i) for i in range(50, 200)]
    final = status_seeds("new", "old", (0, 1), 200, "stratified", None, tmp_path)
    assert final["complete"] and final["ship"] and final["sign_flip_p"] == decision["sign_flip_p"]
    assert select("new", "old", 200, "stratified", out=tmp_path)["gains"] == 15  # the single-seed one unchanged
    assert len(fake_runs) == 800


def test_the_per_episode_test_on_hand_made_outcomes():
    same = [True, False] * 20
    equal = clustered_decision({0: same, 1: same}, {0: same, 1: same})
    assert equal["sign_flip_p"] == 1.0 and not equal["ship"] and equal["mean_difference"] == 0
    base = [True] * 20 + [False] * 20
    gain = clustered_decision({0: [True] * 35 + [False] * 5, 1: [True] * 34 + [False] * 6}, {0: base, 1: base})
    assert gain["episodes_better"] == 15 and gain["sign_flip_p"] < 1e-3 and gain["ship"]
    assert not clustered_decision({0: base, 1: base}, {0: [True] * 35 + [False] * 5, 1: base})["ship"]


def test_seeds_of_one_episode_are_not_counted_as_independent():
    old = [True] * 10 + [False] * 10
    new = [True] * 9 + [False] + [True] * 6 + [False] * 4  # 6 gains, 1 loss: McNemar p = 0.125
    one = clustered_decision({0: new}, {0: old})
    assert one["sign_flip_p"] == pytest.approx(mcnemar_exact(6, 1)) == pytest.approx(0.125)  # one seed: McNemar
    four = clustered_decision({s: new for s in range(4)}, {s: old for s in range(4)})  # the same draws repeated
    assert four["sign_flip_p"] == one["sign_flip_p"] and not four["ship"]
    assert (four["pooled_gains"], four["pooled_losses"]) == (24, 4)
    assert four["pooled_mcnemar_p"] < 1e-3  # what pooling the draws would have claimed


@pytest.mark.parametrize("text, problem", [("", "an empty entry"), ("0,,1", "an empty entry"),
                                           ("0,one", "'one' is not an integer"), ("1.5", "'1.5' is not an integer"),
                                           ("-1", "seed -1 is outside"), ("0,1,0", "seed 0 is given twice")])
def test_bad_noise_seeds_are_refused_naming_the_problem(text, problem, fake_runs, capsys):
    with pytest.raises(SelectionError, match=problem):
        parse_noise_seeds(text)
    assert selection.main(["vla:a", "vla:b", "--noise-seeds", text]) == 2
    assert problem in capsys.readouterr().err and fake_runs == []


@pytest.mark.parametrize("name, problem", [("vla:a?seed=3", "already sets seed=3"),
                                           ("vla:a?ensemble=0.5&seed=1", "already sets seed=1"),
                                           ("hybrid", "not a vla: checkpoint"),
                                           ("mypkg.module:Policy", "not a vla: checkpoint")])
def test_a_policy_with_its_own_seed_or_no_noise_is_refused(name, problem, fake_runs, capsys):
    for seeds in ("0,1", "0"):
        assert selection.main([name, "vla:b", "--noise-seeds", seeds]) == 2
        assert problem in capsys.readouterr().err
    assert fake_runs == []
    assert noise_seeds.seeded("vla:a?ensemble=0.5", 2) == "vla:a?ensemble=0.5&seed=2"
    assert noise_seeds.seeded("runs/x/best", 0) == "runs/x/best"


def test_the_command_line_runs_the_seeds_and_its_status_shows_each_seed(fake_runs, tmp_path, capsys):
    argv = ["new", "old", "--layout", "stratified", "--out", str(tmp_path), "--noise-seeds", "1,0", "--only",
            "previous"]
    assert selection.main(argv) == 0
    assert json.loads(capsys.readouterr().out)["successes"] == {"0": 165, "1": 160}
    assert selection.main([*argv[:6], "--noise-seeds", "0,1", "--status"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["finished"] == {"new": {"0": 0, "1": 0}, "old": {"0": 200, "1": 200}} and not shown["ship"]
    assert len(fake_runs) == 400
