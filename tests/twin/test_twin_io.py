"""The project's one module:attr loader, JSON sanitiser and atomic writer."""

import json
import math

import numpy as np
import pytest

from twin.errors import ForceuError
from twin.io import atomic_write_json, atomic_write_text, json_safe, load_attr, read_json_lines


class Custom(ForceuError, ValueError):
    pass


def test_load_attr_resolves_dotted_attributes_and_names_what_is_wrong():
    assert load_attr("twin.io:json_safe") is json_safe
    assert load_attr("twin.spec:Policy.infer") is not None
    with pytest.raises(ForceuError, match="not of the form module:attr"):
        load_attr("twin.io")
    with pytest.raises(Custom, match="cannot be imported"):
        load_attr("no_such_module_xyz:thing", "episode function 'x'", Custom)
    with pytest.raises(ForceuError, match="has no attribute 'nope'; it defines .*json_safe"):
        load_attr("twin.io:nope")


def test_json_safe_gives_valid_json_for_numpy_and_non_finite_values():
    value = {1: np.float32(1.5), "a": np.arange(3), "t": (np.int64(2), np.bool_(True)), "nan": float("nan"),
             "inf": np.float64(np.inf), "obj": Custom("x")}
    out = json_safe(value)
    text = json.dumps(out, allow_nan=False)  # raises if a NaN or inf slipped through
    back = json.loads(text)
    assert back["1"] == 1.5 and back["a"] == [0, 1, 2] and back["t"] == [2, True]
    assert back["nan"] is None and back["inf"] is None and isinstance(back["obj"], str)
    assert json_safe(math.pi) == math.pi and json_safe(None) is None


def test_atomic_write_replaces_whole_files_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "sub" / "x.json"
    atomic_write_json(path, {"a": float("nan")}, indent=2)
    assert json.loads(path.read_text()) == {"a": None} and path.read_text().endswith("\n")
    atomic_write_json(path, {"b": 1}, compact=True)
    assert path.read_text() == '{"b":1}'
    atomic_write_text(path, "done")
    assert path.read_text() == "done"
    assert [p.name for p in path.parent.iterdir()] == ["x.json"]


def test_json_lines_skip_a_line_cut_by_a_kill(tmp_path):
    path = tmp_path / "run.jsonl"
    assert read_json_lines(path) == []  # not written yet
    path.write_text('{"index": 0}\n{"index": 1}\n{"ind')
    assert read_json_lines(path) == [{"index": 0}, {"index": 1}]
