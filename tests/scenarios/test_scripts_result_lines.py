"""The scripts' resumable JSON-lines results (scripts/result_lines.py): a run killed and resumed writes the bytes an
uninterrupted run writes, and a fresh run starts the file empty."""

import json

import pytest


@pytest.fixture(scope="module")
def ResultLines(load_script):
    return load_script("result_lines").ResultLines


def _run(ResultLines, path, units, resume, stop_after=None):
    """A script's loop: skip the units done, append one row per unit, stop (a kill) after ``stop_after`` rows."""
    lines = ResultLines(path, key=lambda r: (r["arm"], r["i"]), resume=resume)
    for written, (arm, i) in enumerate(u for u in units if u not in lines.done):
        if written == stop_after:
            break
        lines.append({"arm": arm, "i": i, "force_n": 0.5 * i})
    return lines


def test_a_resumed_run_writes_the_bytes_of_an_uninterrupted_one(ResultLines, tmp_path):
    units = [(arm, i) for i in range(4) for arm in ("hybrid", "admittance")]
    whole, parts = tmp_path / "whole.jsonl", tmp_path / "parts.jsonl"
    _run(ResultLines, whole, units, resume=False)
    _run(ResultLines, parts, units, resume=False, stop_after=3)
    resumed = _run(ResultLines, parts, units, resume=True)
    assert parts.read_bytes() == whole.read_bytes()
    assert whole.read_text().splitlines()[1] == json.dumps({"arm": "admittance", "i": 0, "force_n": 0.0})
    assert resumed.done == {("hybrid", 0), ("admittance", 0), ("hybrid", 1)}
    assert [(r["arm"], r["i"]) for r in resumed.rows] == units


def test_a_fresh_run_starts_empty_and_a_resumed_one_skips_blank_lines(ResultLines, tmp_path):
    path = tmp_path / "out.jsonl"
    path.write_text('{"arm": "old", "i": 9}\n\n')
    assert ResultLines(path, key=lambda r: (r["arm"], r["i"])).done == {("old", 9)}
    fresh = ResultLines(path, key=lambda r: (r["arm"], r["i"]), resume=False)
    assert path.read_text() == "" and fresh.rows == [] and fresh.done == set()


def test_the_file_is_created_only_when_a_row_is_written(ResultLines, tmp_path):
    path = tmp_path / "absent.jsonl"
    lines = ResultLines(path, key=lambda r: r["i"])
    assert not path.exists() and lines.rows == []
    lines.append({"i": 1})
    assert path.read_text() == '{"i": 1}\n'
