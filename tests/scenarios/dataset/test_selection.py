"""The shipping rule's selection: ≥ 200 validation-pool episodes, a paired exact test, protocol subjects refused."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from dataset_testlib import fake_selection_runs

from scenarios.dataset.selection import SelectionError, paired_decision, select, status
from scenarios.dataset.selection import kernels as selection_kernels


TABLE = {"new": [True] * 180 + [False] * 20, "old": [True] * 165 + [False] * 35,
         "same": [True] * 165 + [False] * 35}


@pytest.fixture
def fake_validation(monkeypatch):
    """Each validation episode replaced by a fixed outcome per policy name and episode (dataset_testlib)."""
    return fake_selection_runs(monkeypatch, lambda policy, index: TABLE[policy][index])


def policies(calls):
    """The policies in the order their first episodes ran."""
    return list(dict.fromkeys(policy for policy, _ in calls))


@pytest.mark.parametrize("which", ["quick", "mixed", "last"])
def test_protocol_subjects_are_refused_before_anything_runs(which, fake_validation):
    from scenarios.protocol import held_out_subject_ids

    subjects = {"quick": [101], "mixed": [12, 102], "last": [max(held_out_subject_ids())]}[which]
    with pytest.raises(SelectionError, match="evaluation protocol"):
        select("new", "old", 200, "crossed", subjects)
    assert fake_validation == []


def test_training_subjects_and_too_few_episodes_are_refused(fake_validation):
    with pytest.raises(SelectionError, match=r"\[3\] are not validation subjects"):
        select("new", "old", 200, "crossed", [3, 12])
    with pytest.raises(SelectionError, match="at least 200"):
        select("new", "old", 100, "crossed")
    assert fake_validation == []


def test_the_paired_rule():
    base = [True] * 160 + [False] * 40
    better = [True] * 160 + [True] * 15 + [False] * 25  # 15 gains, no loss
    decision = paired_decision(better, base)
    assert (decision["gains"], decision["losses"], decision["ship"]) == (15, 0, True)
    assert decision["mcnemar_p"] < 1e-3
    slightly = [True] * 157 + [False] * 3 + [True] * 6 + [False] * 34  # 6 gains, 3 losses: p = 0.51
    assert not paired_decision(slightly, base)["ship"]
    assert not paired_decision(base, better)["ship"]  # worse never ships
    with pytest.raises(SelectionError, match="same episodes"):
        paired_decision(base, base[:-1])


def test_select_runs_both_on_the_same_episodes_and_resumes(fake_validation, tmp_path):
    decision = select("new", "old", 200, "crossed", out=tmp_path)
    assert decision["ship"] and (decision["gains"], decision["losses"]) == (15, 0)
    assert policies(fake_validation) == ["new", "old"] and len(fake_validation) == 400
    assert json.loads((tmp_path / "selection.json").read_text()) == decision
    assert select("new", "old", 200, "crossed", out=tmp_path) == decision  # resumed: read from the files
    assert len(fake_validation) == 400
    assert not list(tmp_path.glob("*.partial.jsonl"))  # finished models keep only their outcome file
    assert not select("same", "old", 200, "crossed")["ship"]


def test_a_killed_selection_resumes_at_the_episodes_it_had_not_finished(fake_validation, tmp_path):
    fake_validation.fail_after = 250  # the candidate's 200, then 50 of the shipped model's
    with pytest.raises(KeyboardInterrupt):
        select("new", "old", 200, "crossed", out=tmp_path)
    (partial,) = tmp_path.glob("*.partial.jsonl")
    assert len(partial.read_text().splitlines()) == 1 + 50  # the key, then the 50 finished episodes
    with partial.open("a") as stream:
        stream.write('{"index": 50, "succ')  # a line the kill cut short is run again
    fake_validation.fail_after = None
    decision = select("new", "old", 200, "crossed", out=tmp_path)
    assert fake_validation[250:] == [("old", i) for i in range(50, 200)]
    assert (decision["candidate_successes"], decision["previous_successes"]) == (180, 165)
    stored = json.loads(next(tmp_path.glob("old-*.json")).read_text())
    assert stored["outcomes"] == TABLE["old"] and stored["episode_tasks"][:5] == [1, 2, 3, 4, 5]
    assert stored["duration_s"] == [12.0] * 200


def test_only_runs_one_model_whose_outcomes_the_full_selection_reuses(fake_validation, tmp_path):
    alone = select("new", "old", 200, "stratified", out=tmp_path, only="previous")
    assert alone == {"policy": "old", "layout": "stratified", "episodes": 200, "successes": 165,
                     "code": "abc1234", "kernels": selection_kernels()}
    assert policies(fake_validation) == ["old"] and not (tmp_path / "selection.json").exists()
    decision = select("new", "old", 200, "stratified", out=tmp_path)
    assert policies(fake_validation) == ["old", "new"] and len(fake_validation) == 400
    assert decision["ship"]
    other = select("new", "old", 200, "crossed", out=tmp_path, only="previous")  # other episodes: run again
    assert other["successes"] == 165 and len(fake_validation) == 600
    with pytest.raises(SelectionError, match="choose one of candidate, previous"):
        select("new", "old", 200, "stratified", out=tmp_path, only="both")


def test_the_script_refuses_protocol_subjects_with_a_clear_error():
    root = Path(__file__).resolve().parents[3]
    done = subprocess.run([sys.executable, str(root / "scripts" / "select_checkpoint.py"), "vla:a", "vla:b",
                           "--layout", "crossed", "--subjects", "10-19,101"], capture_output=True, text=True,
                          cwd=root, timeout=120)
    assert done.returncode == 2
    assert "select_checkpoint: error: subjects [101] belong to an evaluation protocol" in done.stderr


def test_status_pairs_what_both_finished_and_decides_nothing_before_the_end(fake_validation, tmp_path):
    select("new", "old", 200, "stratified", out=tmp_path, only="previous")
    fake_validation.fail_after = 200 + 120  # the candidate killed after 120 episodes
    with pytest.raises(KeyboardInterrupt):
        select("new", "old", 200, "stratified", out=tmp_path)
    interim = status("new", "old", 200, "stratified", None, tmp_path)
    assert interim["finished"] == {"new": 120, "old": 200} and not interim["complete"]
    assert interim["episodes"] == 120 and not interim["ship"]  # all 15 gains lie past episode 165
    assert sum(row["episodes"] for row in interim["breakdown"]["task"].values()) == 120
    assert len(fake_validation) == 320  # status ran nothing
    fake_validation.fail_after = None
    decision = select("new", "old", 200, "stratified", out=tmp_path)
    final = status("new", "old", 200, "stratified", None, tmp_path)
    assert final["complete"] and final["ship"] and final["breakdown"] == decision["breakdown"]
    tasks = decision["breakdown"]["task"]
    assert sum(row["gains"] for row in tasks.values()) == 15 and tasks["task5"]["episodes"] == 67  # a third
    assert set(decision["breakdown"]["lying"]) == {"higher", "lower", "nominal"}
    with pytest.raises(SelectionError, match="evaluation protocol"):
        status("new", "old", 200, "stratified", [12, 101], tmp_path)


def test_a_dirty_work_tree_is_refused_and_another_code_version_runs_again(tmp_path, fake_validation):
    fake_runs = fake_validation
    fake_runs.code = "abc1234-dirty"
    with pytest.raises(SelectionError, match="uncommitted changes.*--allow-dirty"):
        select("new", "old", 200, "stratified", out=tmp_path)
    assert fake_runs == [] and not any(tmp_path.iterdir())  # refused before any episode or file
    fake_runs.code = "abc1234"
    first = select("new", "old", 200, "stratified", out=tmp_path)
    assert first["code"] == "abc1234" and len(fake_runs) == 400
    fake_runs.clear()
    fake_runs.code = "def5678"  # other code: its episodes are not these, nothing is read back
    select("new", "old", 200, "stratified", out=tmp_path, only="previous")
    assert len(fake_runs) == 200
    interim = status("new", "old", 200, "stratified", None, tmp_path)
    assert interim["codes"] == {"new": "abc1234", "old": "def5678"} and not interim["complete"]
    assert not interim["ship"]


def test_pin_kernels_asks_for_the_avx2_kernels_and_a_set_variable_wins(monkeypatch):
    from scenarios.dataset import selection
    from twin import cpu_kernels

    monkeypatch.setattr(cpu_kernels.platform, "machine", lambda: "x86_64")
    env = {"ATEN_CPU_CAPABILITY": "default"}
    got = selection.pin_kernels(env)
    assert got == {**selection.AVX2_KERNELS, "ATEN_CPU_CAPABILITY": "default"} == selection.kernels(env)
    assert selection.AVX2_KERNELS["OPENBLAS_CORETYPE"] == "Haswell"
    monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)  # numpy is imported here: too late to pin
    with pytest.raises(SelectionError, match="imported before the kernels were pinned .*DNNL_MAX_CPU_ISA"):
        selection.pin_kernels()


def test_the_command_line_pins_the_kernels_before_numpy_is_imported():
    import os

    from scenarios.dataset.selection import AVX2_KERNELS

    root = Path(__file__).resolve().parents[3]
    env = {k: v for k, v in os.environ.items() if k not in AVX2_KERNELS}
    code = ("import json, sys; from scenarios.dataset.selection import main, kernels; "
            "rc = main(['vla:a', 'vla:b', '--layout', 'crossed', '--subjects', '10-19,101']); "
            "import numpy; print(json.dumps([rc, kernels()]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, env=env,
                          timeout=120)
    rc, got = json.loads(done.stdout.strip().splitlines()[-1])
    assert rc == 2 and (got == AVX2_KERNELS or __import__("platform").machine() not in ("x86_64", "AMD64"))


def test_outcome_files_record_the_kernels_and_older_records_are_reused(fake_validation, tmp_path, monkeypatch):
    from scenarios.dataset import selection

    now = selection.kernels()
    select("new", "old", 200, "stratified", out=tmp_path, only="previous")
    (file,) = tmp_path.glob("old-*.json")
    record = json.loads(file.read_text())
    assert record["kernels"] == now and len(fake_validation) == 200
    del record["kernels"]  # a record written before the kernels were recorded (the shipped model's, e.g.)
    file.write_text(json.dumps(record))
    assert select("new", "old", 200, "stratified", out=tmp_path, only="previous")["successes"] == 165
    assert len(fake_validation) == 200  # reused
    assert status("new", "old", 200, "stratified", None, tmp_path)["kernels"]["old"] is None
    file.write_text(json.dumps({**record, "kernels": {**now, "ATEN_CPU_CAPABILITY": "avx512"}}))
    select("new", "old", 200, "stratified", out=tmp_path, only="previous")
    assert len(fake_validation) == 400  # other kernels: run again
    assert json.loads(file.read_text())["kernels"] == now


def test_a_partial_run_resumes_only_under_the_same_kernels(fake_validation, tmp_path, monkeypatch):
    from scenarios.dataset import selection

    fake_validation.fail_after = 50
    with pytest.raises(KeyboardInterrupt):
        select("new", "old", 200, "stratified", out=tmp_path, only="previous")
    (partial,) = tmp_path.glob("*.partial.jsonl")
    head, *rest = partial.read_text().splitlines()
    assert json.loads(head)["kernels"] == selection.kernels() and len(rest) == 50
    old_head = {k: v for k, v in json.loads(head).items() if k != "kernels"}  # written before kernels were kept
    partial.write_text("\n".join([json.dumps(old_head), *rest]) + "\n")
    fake_validation.fail_after = None
    select("new", "old", 200, "stratified", out=tmp_path, only="previous")
    assert len(fake_validation) == 200  # the 50 reused, the 150 run
    (file,) = tmp_path.glob("old-*.json")
    assert json.loads(file.read_text())["kernels"] is None  # mixed with episodes of unrecorded kernels: unknown
    fake_validation.clear()
    fake_validation.fail_after = 30
    with pytest.raises(KeyboardInterrupt):
        select("new", "old", 200, "stratified", out=tmp_path, only="candidate")
    (partial,) = tmp_path.glob("*.partial.jsonl")
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "avx512")
    fake_validation.fail_after = None
    select("new", "old", 200, "stratified", out=tmp_path, only="candidate")
    assert len(fake_validation) == 30 + 200  # other kernels: the 30 run again
