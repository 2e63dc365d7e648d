"""``forceu bench --only stacks``: the Python and the compiled 500 Hz stacks (``FORCEU_TICK``) side by side in one
process, each figure beside its bare reference.

* the twin's tick in contact (``world.step(1)``) against a bare ``stepSimulation`` of the same scene;
* the QP admittance tick (``controllers.bench.qp_tick_setup``'s 64 states) and the episode's 500 Hz loop body
  (smoother, supervisor + controller, command, tick) for position (the VLA arms' controller), hybrid and
  admittance, each also over the bare step of the same run;
* whole classical episodes (and a VLA one where torch and the checkpoint are there): the real-time factor with the
  set-up included (subject, planes, world reset, IK, settle), on a world of each stack reused as a pool worker
  reuses its own;
* the kernels' one-off cost per process: compiling them into an empty cache, and loading them from the cache
  (what every later process pays), each in a fresh interpreter.

Rounds alternate the stacks so both see the same machine load; the figures are medians over rounds, CPU time of
this thread. On a shared machine read the ratios, not the absolute values.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from typing import Any

STACKS = ("python", "compiled")
VLA_CHECKPOINT = "checkpoints/forceu-vla+pool-dagger"
_WARM = ("import os; os.environ['FORCEU_TICK'] = 'compiled'\n"
         "from controllers.callgrind import _phase_work\n"
         "for name in ('tick', 'loop-hybrid', 'loop-admittance', 'loop-position'): _phase_work(name)()\n")


@contextmanager
def stack(mode: str):
    """Build what is built inside this block on the ``mode`` stack (``FORCEU_TICK``), then restore the variable."""
    old = os.environ.get("FORCEU_TICK")
    os.environ["FORCEU_TICK"] = mode
    try:
        yield
    finally:
        if old is None:
            del os.environ["FORCEU_TICK"]
        else:
            os.environ["FORCEU_TICK"] = old


def _cpu_us(fn, n: int) -> float:
    """Thread CPU time per call of ``fn`` over ``n`` calls [µs]."""
    t = time.thread_time()
    for _ in range(n):
        fn()
    return (time.thread_time() - t) / n * 1e6


def _ticks(rounds: int, n: int) -> dict[str, Any]:
    import pybullet as pb

    from controllers.bench import qp_tick_setup
    from controllers.callgrind import _phase_work
    from twin.bench import world_in_contact

    work: dict[str, Any] = {}
    for mode in STACKS:
        with stack(mode):
            world = world_in_contact()
            work[f"tick_{mode}"] = lambda w=world: w.step(1)
            work.setdefault("bare", lambda c=world.client: pb.stepSimulation(physicsClientId=c))
            work[f"qp_admittance_tick_{mode}"] = qp_tick_setup(0)[0]
            for ctrl in ("position", "hybrid", "admittance"):
                work[f"loop_{ctrl}_{mode}"] = _phase_work(f"loop-{ctrl}")
    for fn in work.values():  # warm: first calls (compilation, caches) out of the figures
        for _ in range(20):
            fn()
    samples: dict[str, list[float]] = {k: [] for k in work}
    for _ in range(rounds):
        for name, fn in work.items():
            samples[name].append(_cpu_us(fn, n))
    us = {f"{k}_us": round(statistics.median(v), 2) for k, v in samples.items()}
    out: dict[str, Any] = dict(us)
    for mode in STACKS:
        out[f"tick_over_bare_{mode}"] = round(us[f"tick_{mode}_us"] / us["bare_us"], 2)
    for key in ("tick", "qp_admittance_tick", "loop_position", "loop_hybrid", "loop_admittance"):
        out[f"{key}_python_over_compiled"] = round(us[f"{key}_python_us"] / us[f"{key}_compiled_us"], 2)
    for key in ("loop_position", "loop_hybrid", "loop_admittance"):
        out[f"{key}_compiled_over_bare"] = round(us[f"{key}_compiled_us"] / us["bare_us"], 2)
    out["goal_tick_over_bare"], out["goal_qp_admittance_tick_us"] = 1.3, 25.0
    return out


def _episode(policy_name: str, world, mode: str) -> dict[str, float]:
    """One episode on ``world`` with the controller and smoother of ``mode``: (sim s, set-up CPU s, CPU s)."""
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.bench import EPISODE, timed_episode
    from scenarios.runner.episode import EpisodeSpec
    from twin import spec

    with stack(mode):
        policy = make_policy(policy_name)
        result, setup, cpu = timed_episode(policy, EpisodeSpec(**EPISODE), default_controller(policy), world)
        spec.close_policy(policy)
    return {"sim_s": result.metrics["duration_s"], "setup_s": setup, "cpu_s": cpu, "success": bool(result.success),
            "timesteps": result.metrics["timesteps"]}


def _episodes(rounds: int, vla: str | None) -> dict[str, Any]:
    import importlib.util
    from pathlib import Path

    from twin.world import ScannerWorld

    policies = ["hybrid", "admittance"]
    if vla and importlib.util.find_spec("torch") and Path(vla).is_dir():
        policies.append(f"vla:{vla}")
    worlds = {}
    for mode in STACKS:
        with stack(mode):
            worlds[mode] = ScannerWorld()
    out: dict[str, Any] = {}
    for name in policies:
        key = "vla" if name.startswith("vla:") else name
        runs: dict[str, list] = {m: [] for m in STACKS}
        for m in STACKS:  # warm: caches of the subject, planes and kernels
            _episode(name, worlds[m], m)
        for _ in range(rounds):
            for m in STACKS:
                runs[m].append(_episode(name, worlds[m], m))
        for m in STACKS:
            r = runs[m]
            out[f"{key}_real_time_factor_{m}"] = round(statistics.median(x["sim_s"] / x["cpu_s"] for x in r), 2)
            out[f"{key}_setup_cpu_ms_{m}"] = round(1e3 * statistics.median(x["setup_s"] for x in r), 1)
            out[f"{key}_timesteps_{m}"] = r[0]["timesteps"]
        out[f"{key}_compiled_over_python"] = round(out[f"{key}_real_time_factor_compiled"]
                                                   / out[f"{key}_real_time_factor_python"], 2)
    for w in worlds.values():
        w.close()
    out["goal_classical_real_time_factor"], out["goal_vla_real_time_factor"] = 10.0, 5.0
    return out


def kernel_cost_s() -> dict[str, float]:
    """The compiled stack's one-off cost per process, each in a fresh interpreter: compiling every kernel into an
    empty cache (the first process after an install) and loading them from the cache (every later one), against the
    same script on the Python stack."""
    def run(code: str, cache: str) -> float:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True)
        return time.perf_counter() - t

    with tempfile.TemporaryDirectory() as cache:
        compile_s = run(_WARM, cache)
        load_s = run(_WARM, cache)
        python_s = run(_WARM.replace("'compiled'", "'python'"), cache)
    return {"first_process_compile_s": round(compile_s, 2), "cached_process_s": round(load_s, 2),
            "python_process_s": round(python_s, 2), "compile_cost_s": round(compile_s - python_s, 2),
            "cached_load_cost_s": round(load_s - python_s, 2)}


def bench_stacks(rounds: int = 3, ticks: int = 400, episode_rounds: int = 2,
                 vla: str | None = VLA_CHECKPOINT) -> dict[str, Any]:
    """The ``stacks`` section (see the module docstring): one flat dict of figures."""
    return {**_ticks(rounds, ticks), **_episodes(episode_rounds, vla), **kernel_cost_s()}
