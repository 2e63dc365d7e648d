"""A sweep in lockstep (``run_sweep(lockstep=N)``, ``forceu compare --lockstep N``): which jobs go together, and
that their records are the records of one-at-a-time episodes."""

import json

import pytest

from scenarios.policies.batch import batchable
from scenarios.protocol import get_scenario
from scenarios.runner.lockstep import LockstepError
from scenarios.sweep.engine import Arm, make_jobs, run_sweep
from scenarios.sweep.lockstep import UNIT_ROUNDS, lockstep_units
from scenarios.sweep.store import SweepStore

BATCH = "scenarios.policies.examples:PressAlongProbeZBatch?step_m=0.003"
PLAIN = "scenarios.policies.examples:PressAlongProbeZ?step_m=0.003"
TWIN = "scenarios.sweep:run_twin_episode"
TIMING_KEYS = ("wall_s", "policy_latency_ms")


def test_only_batchable_arms_without_faults_are_grouped_by_arm_in_sweep_order():
    assert batchable(BATCH) and batchable("vla:checkpoints/forceu-vla") and not batchable(PLAIN)
    assert not batchable("hybrid") and not batchable("vla:checkpoints/forceu-vla?retry=20")
    assert not batchable("no.such.module:Policy")
    arms = [Arm("hybrid", "hybrid"), Arm(BATCH, "hybrid"), Arm(PLAIN, "hybrid")]
    jobs = make_jobs(get_scenario("quick", tasks=[1, 2], trials_per_body_type=2), arms)  # 12 per arm
    units = lockstep_units(jobs, 2, TWIN)
    assert sorted(j.key for u in units for j in u) == sorted(j.key for j in jobs)  # each job once
    grouped = [u for u in units if len(u) > 1]
    assert [len(u) for u in grouped] == [2 * UNIT_ROUNDS] * 3
    assert all({j.arm.policy for j in u} == {BATCH} for u in grouped)
    assert all(len(u) == 1 for u in units if u[0].arm.policy != BATCH)
    order = [j.key for j in jobs if j.arm.policy == BATCH]
    assert [j.key for u in grouped for j in u] == order
    assert all(len(u) == 1 for u in lockstep_units(jobs, 2, "scenarios.sweep.synthetic:synthetic_episode"))
    assert all(len(u) == 1 for u in lockstep_units(jobs, 1, TWIN))
    faulty = make_jobs(get_scenario("faults", tasks=[2], subjects={"normal": [102]}), [Arm(BATCH, "hybrid")])
    faulty_units = lockstep_units(faulty, 4, TWIN)
    assert any(j.plan.fault for j in faulty)
    assert all(len(u) == 1 for u in faulty_units if u[0].plan.fault is not None)
    assert all(j.plan.fault is None for u in faulty_units if len(u) > 1 for j in u)


def _physics(out):
    return {r["key"]: (r["success"], {k: v for k, v in r["metrics"].items() if k not in TIMING_KEYS}, r["series"])
            for r in SweepStore(out).load_records()}


def test_a_lockstep_sweep_records_what_one_at_a_time_records(tmp_path):
    scenario = get_scenario("quick", tasks=[1], subjects={"slim": [101], "normal": [102], "obese": [103]},
                            trials_per_body_type=1, max_duration_s=1.5)
    arms = [Arm(BATCH, "hybrid"), Arm(PLAIN, "hybrid")]
    alone = run_sweep(tmp_path / "one", scenario, arms, workers=1, progress=False)
    together = run_sweep(tmp_path / "two", scenario, arms, workers=1, progress=False, lockstep=2)
    assert not alone.errors and not together.errors, SweepStore(tmp_path / "two").load_errors()
    assert len(together.ran) == 6
    assert _physics(tmp_path / "one") == _physics(tmp_path / "two")
    records = SweepStore(tmp_path / "two").load_records()
    assert {r["lockstep"] for r in records if r["policy"] == BATCH} == {2}
    assert all("lockstep" not in r for r in records if r["policy"] == PLAIN)
    manifest = json.loads((tmp_path / "two" / "sweep.json").read_text())
    assert manifest["runs"][-1]["lockstep"] == 2


@pytest.mark.parametrize("bad", [0, -1, 1.5, "x"])
def test_a_bad_lockstep_is_refused_before_anything_is_written(tmp_path, bad):
    with pytest.raises(LockstepError, match=r"1\.\.64"):
        run_sweep(tmp_path / "s", get_scenario("quick", tasks=[1]), [Arm("hybrid", "hybrid")], lockstep=bad,
                  progress=False)
    assert not (tmp_path / "s").exists()


def test_units_of_several_episodes_go_to_the_pool_before_the_single_episodes(monkeypatch):
    import scenarios.sweep.lockstep as L

    arms = [Arm("hybrid", "hybrid"), Arm(BATCH, "hybrid")]
    jobs = make_jobs(get_scenario("quick", tasks=[1, 2], trials_per_body_type=2), arms)  # episode-major: mixed
    seen = []
    monkeypatch.setattr(L, "map_jobs", lambda fn, units, *args: (seen.extend(units), iter(()))[1])
    assert list(L.iter_unit_results(jobs, TWIN, 2)) == []
    sizes = [len(u) for u in seen]
    assert sizes == sorted(sizes, reverse=True) and sizes[0] == 2 * UNIT_ROUNDS and sizes[-1] == 1
    assert sorted(j.key for u in seen for j in u) == sorted(j.key for j in jobs)
    assert [j.key for u in seen if len(u) == 1 for j in u] == [j.key for j in jobs if j.arm.policy == "hybrid"]
