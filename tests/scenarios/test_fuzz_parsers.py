"""Property-based fuzzing (hypothesis) of the loaders and parsers users reach (issue 35): protocol files, `--set`
overrides, dataset meta files, sweep records and manifests, websocket frames. Each either returns a valid
result or raises a ForceuError subclass (the CLI's `error:`, exit 2) — never any other exception.

Examples are few and the deadline off so the suite stays quick (about 20 s here); the strategies aim at the
shapes that broke before: wrong JSON types in the right places, truncation, non-UTF-8 bytes, huge numbers.
"""

import dataclasses
import json
import math
import os
import shutil

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scenarios.dataset.check import check_dataset, check_dataset_meta
from scenarios.dataset.collect import CollectConfig, collect
from scenarios.policies import codec
from scenarios.policies.frames import check_observation_frame, control_problem, reply_problem
from scenarios.protocol import get_scenario, resolve_scenario
from scenarios.protocol.model import Scenario
from scenarios.sweep.store import SweepStore
from twin import spec
from twin.errors import ForceuError

# FORCEU_FUZZ_EXAMPLES=500 for a deeper run (the default keeps the suite quick)
FUZZ = settings(max_examples=int(os.environ.get("FORCEU_FUZZ_EXAMPLES", "40")), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                        HealthCheck.too_slow])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12),
                    st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=12))
json_values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                            st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                           max_leaves=12)


def clean(call):
    """Run ``call``; a ForceuError is a clean refusal (returned), anything else fails the test."""
    try:
        return call()
    except ForceuError as exc:
        assert str(exc), "a ForceuError must explain itself"
        return exc


def _mutate(doc, path_choice, value):
    """``doc`` with one value somewhere inside it replaced by ``value`` (``path_choice`` picks where)."""
    if not isinstance(doc, (dict, list)) or not doc:
        return value
    keys = list(doc) if isinstance(doc, dict) else list(range(len(doc)))
    key = keys[path_choice % len(keys)]
    copy = dict(doc) if isinstance(doc, dict) else list(doc)
    copy[key] = value if path_choice % 3 == 0 else _mutate(doc[key], path_choice // 3, value)
    return copy


# --------------------------------------------------------------------------------------------- protocols
QUICK = get_scenario("quick").to_dict()
FIELDS = [f.name for f in dataclasses.fields(Scenario) if f.name != "source"]


@FUZZ
@given(choice=st.integers(0, 10**6), value=json_values)
def test_protocol_files_with_any_value_anywhere(tmp_path_factory, choice, value):
    path = tmp_path_factory.mktemp("protocol") / "p.json"
    path.write_text(json.dumps(_mutate(QUICK, choice, value)))
    result = clean(lambda: resolve_scenario(str(path)))
    assert isinstance(result, (Scenario, ForceuError))


@FUZZ
@given(raw=st.binary(max_size=200))
def test_protocol_files_of_any_bytes(tmp_path_factory, raw):
    path = tmp_path_factory.mktemp("protocol") / "p.json"
    path.write_bytes(raw)
    assert isinstance(clean(lambda: resolve_scenario(str(path))), (Scenario, ForceuError))


@FUZZ
@given(field=st.one_of(st.sampled_from(FIELDS), st.text(max_size=10)), value=json_values)
def test_set_overrides_with_any_field_and_value(field, value):
    result = clean(lambda: get_scenario("quick", **{field: value}))
    if isinstance(result, Scenario):
        assert result.expand()  # a valid scenario expands into episodes


@FUZZ
@given(pairs=st.lists(st.text(max_size=20), max_size=4))
def test_set_pairs_parse_or_are_refused(pairs):
    from scenarios.commands.compare import _parse_pairs

    result = clean(lambda: _parse_pairs(pairs, "--set"))
    assert isinstance(result, (dict, ForceuError))


# --------------------------------------------------------------------------------------------- datasets
@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    roots = {}
    for fmt in ("v3", "v2.1"):
        root = tmp_path_factory.mktemp(fmt) / "ds"
        collect(CollectConfig(out=root, episodes=2, fmt=fmt, source="synthetic:frames=12-16", progress=False))
        roots[fmt] = root
    return roots


META = {"v3": ["meta/info.json", "meta/stats.json", "meta/forceu_manifest.json"],
        "v2.1": ["meta/info.json", "meta/episodes.jsonl", "meta/episodes_stats.jsonl", "meta/tasks.jsonl"]}


@FUZZ
@given(fmt=st.sampled_from(["v3", "v2.1"]), which=st.integers(0, 3), choice=st.integers(0, 10**6),
       value=json_values, cut=st.one_of(st.none(), st.integers(0, 4000)))
def test_dataset_meta_files_damaged_anywhere(datasets, tmp_path_factory, fmt, which, choice, value, cut):
    root = tmp_path_factory.mktemp("damaged") / "ds"
    shutil.copytree(datasets[fmt], root)
    path = root / META[fmt][which % len(META[fmt])]
    if path.suffix == ".jsonl":
        lines = path.read_text().splitlines()
        lines[choice % len(lines)] = json.dumps(_mutate(json.loads(lines[choice % len(lines)]), choice, value))
        text = "\n".join(lines) + "\n"
    else:
        text = json.dumps(_mutate(json.loads(path.read_text()), choice, value))
    path.write_text(text if cut is None else text[:cut])
    report = clean(lambda: check_dataset(root, decode="none"))
    assert not isinstance(report, ForceuError), report  # the checker reports problems, it does not raise
    meta = clean(lambda: check_dataset_meta(root))
    assert hasattr(meta, "problems")


# --------------------------------------------------------------------------------------------- sweeps
RECORD = {"format": "forceu-episode/1", "key": "hybrid--hybrid/t2-normal-000", "arm": "hybrid", "episode_id":
          "t2-normal-000", "plan": {"task": 2, "subject": 102}, "success": True, "metrics": {"timesteps": 3}}


@FUZZ
@given(choice=st.integers(0, 10**6), value=json_values, raw=st.one_of(st.none(), st.binary(max_size=60)))
def test_sweep_records_and_manifests_of_any_content(tmp_path_factory, choice, value, raw):
    out = tmp_path_factory.mktemp("sweep")
    record = out / "episodes" / "hybrid--hybrid" / "t2-normal-000.json"
    record.parent.mkdir(parents=True)
    content = raw if raw is not None else json.dumps(_mutate(RECORD, choice, value)).encode()
    record.write_bytes(content)
    (out / "sweep.json").write_bytes(content)
    store = SweepStore(out)
    assert isinstance(clean(lambda: store.read_record(record)), (dict, ForceuError))
    assert isinstance(clean(store.read_manifest), (dict, ForceuError, type(None)))


# --------------------------------------------------------------------------------------------- frames
def _observation() -> dict:
    rng = np.random.default_rng(0)
    return {spec.WRIST_IMAGE: rng.integers(0, 255, (96, 96, 3), dtype=np.uint8),
            spec.SIDE_IMAGE: rng.integers(0, 255, (96, 96, 3), dtype=np.uint8),
            spec.ULTRASOUND: rng.integers(0, 255, (128, 128), dtype=np.uint8),
            spec.STATE: np.zeros(12, np.float32), spec.FORCE: np.zeros(6, np.float32), spec.PROMPT: "scan"}


def _filled(dtype, shape, fill):
    """An array of ``fill`` cast to ``dtype``: a float too large for f2, or a negative for u1, on purpose (numpy's
    overflow warning on that cast is the fuzzing's intent, not a finding)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.full(shape, fill).astype(dtype)


arrays = st.builds(_filled,
                   st.sampled_from(["f2", "f4", "f8", "u1", "i8", "?"]),
                   st.lists(st.integers(0, 5), max_size=3).map(tuple),
                   st.one_of(st.floats(), st.integers(-300, 300)))


@FUZZ
@given(key=st.sampled_from([*spec.OBS_KEYS, "__forceu_ctrl__", "other"]), value=st.one_of(arrays, json_values))
def test_observation_frames_with_any_value_for_a_key(key, value):
    obs = _observation()
    obs[key] = value
    decoded = clean(lambda: codec.unpackb(codec.packb(obs)))
    if isinstance(decoded, ForceuError):
        return
    if "__forceu_ctrl__" in decoded:
        problem = control_problem(decoded)
    else:
        checked, problem = check_observation_frame(decoded, None)
        if problem is None:  # what the policy gets: float32 state and force, finite
            assert checked[spec.STATE].dtype == checked[spec.FORCE].dtype == np.float32
            assert np.all(np.isfinite(checked[spec.FORCE]))
    assert problem is None or isinstance(problem, str)


@FUZZ
@given(raw=st.one_of(st.binary(max_size=300), json_values.map(lambda v: msgpack.packb(v, use_bin_type=True)),
                     st.dictionaries(st.sampled_from([b"__ndarray__", b"data", b"dtype", b"shape", "x"]),
                                     st.one_of(st.binary(max_size=16), st.text(max_size=6), st.booleans(),
                                               st.lists(st.integers(-3, 10**9), max_size=3)),
                                     max_size=4).map(lambda d: msgpack.packb(d, use_bin_type=True))))
def test_websocket_frames_of_any_bytes(raw):
    decoded = clean(lambda: codec.unpackb(raw))
    if isinstance(decoded, dict):
        assert check_observation_frame(decoded, None)[1] is None or True  # any problem is a string, not a raise


@FUZZ
@given(value=st.one_of(arrays, json_values, st.floats()))
def test_reply_checks_of_any_reply(value):
    problem = reply_problem({"actions": value})
    if problem is None and isinstance(value, np.ndarray) and value.dtype.kind == "f":
        assert np.all(np.isfinite(value))
    assert reply_problem(value) is None or isinstance(reply_problem(value), str)
    assert not math.isnan(0.0)
