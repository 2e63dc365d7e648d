"""Sweeps: serial equals parallel and Ray, atomic records, resume after an interruption, errors."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scenarios.protocol import get_scenario
from scenarios.sweep.engine import Arm, run_sweep
from scenarios.sweep.store import SweepError, SweepStore
from twin.io import atomic_write_json as write_json_atomic

SYNTHETIC = "scenarios.sweep.synthetic:synthetic_episode"
ARMS = [Arm("hybrid", "hybrid"), Arm("admittance", "admittance"), Arm("hybrid", "position")]


def tiny(**overrides):
    return get_scenario("quick", tasks=[1, 2], trials_per_body_type=2, **overrides)  # 12 episodes per arm


def records(out):
    """Records without the wall time (the only field that may differ between runs)."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in SweepStore(out).load_records()]


def test_serial_equals_a_parallel_pool(tmp_path):
    serial = run_sweep(tmp_path / "serial", tiny(), ARMS, episode_fn=SYNTHETIC, workers=1, progress=False)
    pool = run_sweep(tmp_path / "pool", tiny(), ARMS, episode_fn=SYNTHETIC, workers=2, progress=False)
    assert serial.total == pool.total == 36 and len(serial.ran) == len(pool.ran) == 36
    a, b = records(tmp_path / "serial"), records(tmp_path / "pool")
    assert len(a) == 36 and a == b
    assert 0 < serial.successes == pool.successes < 36  # the synthetic episodes do fail sometimes
    assert len({r["plan"]["seed"] for r in a}) == 12  # every arm sees the same 12 seeds
    assert not list((tmp_path / "pool").rglob("*.tmp"))


def test_ray_backend_on_a_local_ray_equals_serial(tmp_path):
    ray = pytest.importorskip("ray")
    scenario = get_scenario("quick", tasks=[3], trials_per_body_type=1)
    run_sweep(tmp_path / "serial", scenario, ARMS[:2], episode_fn=SYNTHETIC, workers=1, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, configure_logging=False)
    try:
        summary = run_sweep(tmp_path / "ray", scenario, ARMS[:2], episode_fn=SYNTHETIC, backend="ray",
                            progress=False)
    finally:
        ray.shutdown()
    assert len(summary.ran) == 6
    assert records(tmp_path / "ray") == records(tmp_path / "serial")
    manifest = json.loads((tmp_path / "ray" / "sweep.json").read_text())
    assert manifest["runs"][0]["backend"] == "ray"


class StopAfter:
    """An episode function that delegates to the synthetic one and sends Ctrl-C at its n-th call."""

    def __init__(self, n):
        self.n, self.calls = n, 0

    def __call__(self, job):
        from scenarios.sweep.synthetic import synthetic_episode

        self.calls += 1
        if self.calls == self.n:
            raise KeyboardInterrupt
        return synthetic_episode(job)


def test_an_interrupted_sweep_resumes_without_losing_or_redoing_an_episode(tmp_path):
    out = tmp_path / "sweep"
    stop = StopAfter(8)
    stop.__module__, stop.__qualname__ = "scenarios.sweep.synthetic", "synthetic_episode"  # same manifest name
    first = run_sweep(out, tiny(), ARMS, episode_fn=stop, progress=False)
    assert first.interrupted and len(first.ran) == 7 and not first.complete
    with pytest.raises(SweepError, match="--resume"):
        run_sweep(out, tiny(), ARMS, episode_fn=SYNTHETIC, progress=False)
    second = run_sweep(out, tiny(), ARMS, episode_fn=SYNTHETIC, resume=True, progress=False)
    assert second.already_done == 7 and not set(second.ran) & set(first.ran) and second.complete
    run_sweep(tmp_path / "clean", tiny(), ARMS, episode_fn=SYNTHETIC, progress=False)
    assert records(out) == records(tmp_path / "clean")
    manifest = json.loads((out / "sweep.json").read_text())
    assert [r["interrupted"] for r in manifest["runs"]] == [True, False]


def test_a_killed_sweep_resumes_from_its_records(tmp_path):
    """SIGKILL the whole process group of a running `forceu compare` (workers included), then resume."""
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "scenarios.cli", "compare", "--out", str(out), "--set", "tasks=[1,2]",
           "--set", "trials_per_body_type=2", "--policies", "hybrid", "admittance", "--workers", "2",
           "--episode-fn", SYNTHETIC, "--episode-option", "delay_s=0.25", "--no-progress"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    store = SweepStore(out)
    deadline = time.monotonic() + 60
    while len(store.done_keys()) < 5 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(10)
    before = {k: store.record_path(k).stat() for k in store.done_keys()}
    assert 5 <= len(before) < 24, proc.stderr.read().decode()
    resumed = run_sweep(out, tiny(), ARMS[:2], episode_fn=SYNTHETIC, episode_options={"delay_s": 0.25},
                        workers=2, resume=True, progress=False)
    assert resumed.complete and len(resumed.ran) == 24 - len(before) and not set(resumed.ran) & set(before)
    for key, stat in before.items():  # the records written before the kill were not rewritten
        now = store.record_path(key).stat()
        assert (now.st_ino, now.st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)
    assert len(store.done_keys()) == 24 and not list(out.rglob("*.tmp"))


def flaky_episode(job):
    """Raises while the marker file named in the options exists."""
    from scenarios.sweep.synthetic import synthetic_episode

    if Path(job.options["marker"]).exists() and job.plan.episode_id == "t1-slim-000":
        raise RuntimeError("simulated crash")
    return synthetic_episode(job)


def test_an_episode_that_raises_is_reported_and_retried_on_resume(tmp_path):
    marker = tmp_path / "marker"
    marker.touch()
    opts = {"marker": str(marker)}
    out = tmp_path / "s"
    first = run_sweep(out, tiny(), ARMS[:1], episode_fn=flaky_episode, episode_options=opts, progress=False)
    assert first.errors == ["hybrid--hybrid/t1-slim-000"] and len(first.ran) == 11
    error = SweepStore(out).load_errors()[0]
    assert error["error"] == "RuntimeError: simulated crash" and "flaky_episode" in error["traceback"]
    marker.unlink()
    second = run_sweep(out, tiny(), ARMS[:1], episode_fn=flaky_episode, episode_options=opts, resume=True,
                       progress=False)
    assert second.ran == ["hybrid--hybrid/t1-slim-000"] and not SweepStore(out).load_errors()


def test_store_refuses_another_protocol_and_a_second_writer_and_drops_stale_temp_files(tmp_path):
    out = tmp_path / "s"
    run_sweep(out, tiny(), ARMS[:1], episode_fn=SYNTHETIC, progress=False)
    with pytest.raises(SweepError, match="trials_per_body_type"):
        run_sweep(out, tiny().replace(trials_per_body_type=3), ARMS[:1], episode_fn=SYNTHETIC, resume=True,
                  progress=False)
    store, other = SweepStore(out), SweepStore(out)
    store.lock()
    with pytest.raises(SweepError, match="another sweep"):
        other.lock()
    store.unlock()
    stale = out / "episodes" / "hybrid--hybrid" / ".t9-slim-000.json.123.tmp"
    stale.write_text("{")  # what a kill between mkstemp and os.replace leaves
    assert len(store.done_keys()) == 12 and stale.exists()  # a reader never deletes: a writer may be busy
    with pytest.raises(SweepError, match="lock"):
        store.remove_stale_temp_files()
    run_sweep(out, tiny(), ARMS[:1], episode_fn=SYNTHETIC, resume=True, progress=False)
    assert not stale.exists() and len(store.done_keys()) == 12
    write_json_atomic(out / "x.json", {"a": 1})
    assert json.loads((out / "x.json").read_text()) == {"a": 1}


def test_arm_folders_are_unique_and_filesystem_safe():
    arms = [Arm("ws://localhost:8000", "position"), Arm("ws://localhost:8001", "position"),
            Arm("vla:checkpoints/forceu-vla", "position"), Arm("vla:checkpoints/forceu-vla", "hybrid")]
    slugs = [a.slug for a in arms]
    assert len(set(slugs)) == 4 and all("/" not in s and ":" not in s for s in slugs)
    assert arms[2].label == "vla:forceu-vla" and arms[3].label == "vla:forceu-vla [hybrid]"


def test_resume_refuses_an_arm_whose_checkpoint_changed(tmp_path):
    """A ``vla:`` arm's records are named after the checkpoint's path; replacing the model there must not mix two
    models under one label when the sweep is resumed."""
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    (ckpt / "config.json").write_text("{}")
    (ckpt / "model.safetensors").write_bytes(b"weights of model A")
    arm = Arm(f"vla:{ckpt}", "position")
    scenario = get_scenario("quick", tasks=[1], trials_per_body_type=1)
    out = tmp_path / "sweep"
    run_sweep(out, scenario, [arm], episode_fn=SYNTHETIC, progress=False)
    recorded = json.loads((out / "sweep.json").read_text())["arms"][0]["fingerprint"]
    assert len(recorded) == 16
    assert run_sweep(out, scenario, [arm], episode_fn=SYNTHETIC, resume=True, progress=False).ran == []
    (ckpt / "model.safetensors").write_bytes(b"weights of model B")
    with pytest.raises(SweepError, match="another model") as err:
        run_sweep(out, scenario, [arm], episode_fn=SYNTHETIC, resume=True, progress=False)
    assert arm.slug in str(err.value) and recorded in str(err.value)
    # a manifest from before fingerprints: the current checkpoint's is noted at the next resume
    manifest = json.loads((out / "sweep.json").read_text())
    del manifest["arms"][0]["fingerprint"]
    (out / "sweep.json").write_text(json.dumps(manifest))
    run_sweep(out, scenario, [arm], episode_fn=SYNTHETIC, resume=True, progress=False)
    assert json.loads((out / "sweep.json").read_text())["arms"][0]["fingerprint"] not in (None, recorded)
