"""scripts/survey_finetune_paired.py: a candidate on a chosen subset of a selection layout, paired with a recorded
model's outcomes: index ranges, resume by (policy, code, layout), the paired table and its exact McNemar test."""

import json

import pytest


@pytest.fixture(scope="module")
def paired(load_script):
    return load_script("survey_finetune_paired")


def _record(outcomes, tasks):
    n = len(outcomes)
    return {"outcomes": outcomes, "episode_tasks": tasks, "episode_subjects": list(range(10, 10 + n)),
            "episode_lying": ["higher"] * n, "episode_bodies": ["obese"] * n, "duration_s": [90.0] * n,
            "layout": "stratified", "episodes": n}


def _line(i, success, policy="vla:c", code="abc1234"):
    return {"policy": policy, "code": code, "layout": "stratified", "episodes": 8, "index": i, "success": success,
            "duration_s": 5.0, "force_peak_n": 7.0}


def test_index_ranges_keep_their_order_and_step(paired):
    assert paired.parse_indices("0-9:3,1,3") == [0, 3, 6, 9, 1]
    for bad in ("5-2", "0-9:0", "-1"):
        with pytest.raises(ValueError):
            paired.parse_indices(bad)


def test_resume_skips_only_what_this_policy_finished_at_this_code(paired, tmp_path):
    out = tmp_path / "paired.jsonl"
    lines = [_line(0, True), _line(3, False, code="other"), _line(6, True, policy="vla:s")]
    out.write_text("".join(json.dumps(r) + "\n" for r in lines) + '{"cut by a ki')
    assert paired.pending([0, 3, 6], paired.read_lines(out), "vla:c", "abc1234", "stratified", 8) == [3, 6]


def test_the_table_pairs_each_episode_with_the_record(paired):
    record = _record([False, True, False, False, True, False, False, True], [5, 1, 5, 5, 2, 5, 5, 3])
    lines = [_line(i, s) for i, s in [(0, True), (2, True), (3, True), (5, True), (6, True), (1, False), (4, True)]]
    lines.append(_line(7, False, code="other"))  # another code's episode is never paired
    rows = paired.paired_rows(record, lines, "vla:c", "abc1234")
    assert [r["index"] for r in rows] == [0, 1, 2, 3, 4, 5, 6]
    summ = paired.summary(rows)
    assert (summ["task 5"]["gains"], summ["task 5"]["losses"]) == (5, 0)
    assert summ["task 5"]["mcnemar_p"] == pytest.approx(2 * 0.5 ** 5)  # exact: all five discordant one way
    assert (summ["tasks 1-4"]["gains"], summ["tasks 1-4"]["losses"]) == (0, 1)
    assert summ["all"]["candidate_successes"] == 6 and summ["all"]["previous_successes"] == 2
    text = paired.table(rows, summ)
    assert "| 1 | 1 | 11 | higher | obese | yes | no |" in text and "| task 5 | 5 | 5 | 0 | 5 | 0 |" in text
    other = _record([True, True, True, False, False, False, True, True], [5, 1, 5, 5, 2, 5, 5, 3])
    assert "| task 5 | 5 | 3 |" in paired.context(rows, {"round 1": other})


def test_a_table_without_discordant_episodes_says_so(paired):
    rows = paired.paired_rows(_record([True], [5]), [_line(0, True)], "vla:c", "abc1234")
    assert "| task 5 | 1 | 1 | 1 | 0 | 0 | 1 (no discordant episode) |" in paired.table(rows, paired.summary(rows))


def test_lines_record_the_kernels_and_resume_only_under_the_same_ones(paired, monkeypatch):
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "avx2")
    now = paired.kernels()
    assert now["ATEN_CPU_CAPABILITY"] == "avx2" and set(now) == set(paired.KERNEL_VARIABLES)
    lines = [{**_line(0, True), "kernels": now}, {**_line(3, True), "kernels": {**now, "ATEN_CPU_CAPABILITY": None}},
             _line(6, True)]  # the last written before kernels were recorded: finished
    assert paired.pending([0, 3, 6], lines, "vla:c", "abc1234", "stratified", 8) == [3]


def test_the_kernel_variables_are_those_the_selection_pins(paired):
    from scenarios.dataset.selection import AVX2_KERNELS

    assert set(paired.KERNEL_VARIABLES) == set(AVX2_KERNELS)
