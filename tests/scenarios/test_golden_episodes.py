"""Golden regression: the same seeds give bit-identical episodes, whatever the code layout or speed work does.

The digests in ``golden/episodes.json`` were recorded from the code before ``scenarios/`` was regrouped; each covers
an episode's metrics (one digest per metric, wall-clock fields left out; metrics added later may sit beside them),
every 15 Hz and 500 Hz series, byte for byte, and for recorded episodes every frame's arrays. One episode per kind
of policy and controller: a classical scanner on each controller it names, the privileged labeller, a plug-in on
position control, a VLA checkpoint, DAgger labelling, and a short expert collection's parquet tables. To re-record after an intended change of behaviour (never to make a
failing run pass): ``python tests/scenarios/test_golden_episodes.py --write`` and say why in the commit.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

if __name__ == "__main__":  # re-recording: the CPU kernels the tests ask for, set before numpy loads
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import conftest  # noqa: F401  (tests/conftest.py sets the AVX2 kernel variables on x86-64)

    sys.path[0] = str(Path(__file__).resolve().parents[2])  # tests/ out, the repository first: tests/scenarios
    # and tests/twin (no packages) would otherwise shadow the scenarios and twin packages

import numpy as np
import pytest

GOLDEN = Path(__file__).with_name("golden") / "episodes.json"
ROOT = Path(__file__).resolve().parents[2]
TIMING_KEYS = ("wall_s", "policy_latency_ms")

# name -> (policy, controller or None for the policy's own, EpisodeSpec fields, record, labeller)
CASES = {
    "hybrid": ("hybrid", None, dict(task=2, subject=101, seed=11, max_duration_s=4.0), False, None),
    "admittance": ("admittance", None, dict(task=3, subject=103, seed=12, start_direction=3,
                                            lying_position="higher", breathing="deep", max_duration_s=4.0),
                   False, None),
    "hybrid-shift": ("hybrid", None, dict(task=1, subject=102, seed=13, patient_shift_m=0.02,
                                          max_duration_s=4.0), False, None),
    "expert-recorded": ("expert", None, dict(task=4, subject=3, seed=14, start_direction=5, max_duration_s=3.0),
                        True, None),
    "plugin": ("scenarios.policies.examples:PressAlongProbeZ", "position",
               dict(task=5, subject=101, seed=15, max_duration_s=2.0), False, None),
    "vla": ("vla:checkpoints/presets/pi0", None, dict(task=2, subject=102, seed=16, max_duration_s=1.5), False,
            None),
    "dagger-labelled": ("hybrid", None, dict(task=1, subject=4, seed=17, max_duration_s=2.0), True, "expert"),
}


def _digest(value) -> str:
    h = hashlib.sha256()

    def feed(v, path=""):
        if isinstance(v, dict):
            for k in sorted(v):
                feed(v[k], f"{path}/{k}")
        elif isinstance(v, (list, tuple)) and not (v and isinstance(v[0], (int, float, bool))):
            for i, x in enumerate(v):
                feed(x, f"{path}[{i}]")
        else:
            a = np.asarray(v)
            h.update(path.encode())
            h.update(str(a.dtype).encode() + str(a.shape).encode())
            h.update(a.tobytes() if a.dtype != object else repr(v).encode())
    feed(value)
    return h.hexdigest()[:24]


def _episode(name: str) -> dict:
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import EpisodeSpec, run_episode

    policy_name, controller, fields, record, labeller_name = CASES[name]
    policy = make_policy(policy_name)
    labeller = make_policy(labeller_name) if labeller_name else None
    result = run_episode(policy, EpisodeSpec(**fields), controller=controller or default_controller(policy),
                         record=record, labeller=labeller)
    metrics = {k: _digest(v) for k, v in result.metrics.items() if k not in TIMING_KEYS}
    out = {"metrics": metrics, "series": _digest(result.series), "success": bool(result.success),
           "steps": int(result.metrics.get("timesteps_run", -1))}
    if record:
        out["frames"] = _digest([{k: v for k, v in f.items()} for f in result.frames])
        out["n_frames"] = len(result.frames)
    return out


def _collection(tmp: Path) -> dict:
    import pyarrow.parquet as pq

    from scenarios.dataset.collect import CollectConfig, collect

    collect(CollectConfig(out=tmp / "demo", episodes=2, workers=1, progress=False))
    tables = {}
    for path in sorted((tmp / "demo").rglob("*.parquet")):
        table = pq.read_table(path)
        tables[str(path.relative_to(tmp / "demo"))] = {c: table.column(c).to_pylist() for c in table.column_names}
    return {"tables": _digest(json.loads(json.dumps(tables, default=str))), "files": sorted(tables)}


def _record_all(tmp: Path) -> dict:
    return {**{name: _episode(name) for name in CASES}, "collection": _collection(tmp)}


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("name", sorted(CASES))
def test_episode_matches_golden(name, golden, monkeypatch):
    monkeypatch.chdir(ROOT)  # checkpoint paths are relative to the repository
    now, then = _episode(name), golden[name]
    # every metric recorded then is bit-identical now (metrics added since may exist beside them)
    assert {k: now["metrics"].get(k) for k in then["metrics"]} == then["metrics"]
    assert {k: v for k, v in now.items() if k != "metrics"} == {k: v for k, v in then.items() if k != "metrics"}


def test_collection_matches_golden(golden, tmp_path):
    assert _collection(tmp_path) == golden["collection"]


if __name__ == "__main__":
    import os
    import tempfile

    if "--write" not in sys.argv:
        sys.exit("usage: python tests/scenarios/test_golden_episodes.py --write")
    os.chdir(ROOT)
    with tempfile.TemporaryDirectory() as tmp:
        GOLDEN.write_text(json.dumps(_record_all(Path(tmp)), indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
