"""Timings of the twin's hot paths, measured side by side in one run (medians over many calls)."""

from __future__ import annotations

import time

import numpy as np
import pybullet as pb

from twin.anatomy import make_subject
from twin.body import skin_pose
from twin.contact import bare_subject
from twin.kinematics import HOME_Q, RobotKinematics
from twin.world import ScannerWorld


def _median_us(fn, n: int, repeats: int = 7) -> float:
    """Median over ``repeats`` blocks of ``n`` calls, per call [µs]."""
    blocks = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        blocks.append((time.perf_counter() - t) / n * 1e6)
    return float(np.median(blocks))


def world_in_contact():
    """A world whose probe presses 5 N on a bare normal subject (the benches' common start)."""
    world = ScannerWorld()
    world.reset(seed=0, subject=bare_subject("normal"), breathing="normal")
    world.place_probe(skin_pose(world.subject.shape, 0.05, 0.1), 5.0, settle_ticks=200)
    return world


def bench_tick(n: int = 500) -> dict:
    """The 500 Hz tick (tissue contact + physics + sensor) against a bare stepSimulation of the same scene."""
    world = world_in_contact()
    c = world.client
    interleaved = {"tick": [], "bare": []}
    for _ in range(9):  # interleave so both see the same machine load
        interleaved["tick"].append(_median_us(world.step, n, repeats=1))
        interleaved["bare"].append(_median_us(lambda: pb.stepSimulation(physicsClientId=c), n, repeats=1))
    tick, bare = float(np.median(interleaved["tick"])), float(np.median(interleaved["bare"]))
    in_contact = world.contact.in_contact
    world.place_probe(np.linalg.inv(world.T_world_torso) @ world.link_pose("probe_tip") @ _lift(0.05), 0.0)
    free = _median_us(world.step, n)
    bare_free = _median_us(lambda: pb.stepSimulation(physicsClientId=c), n)
    world.close()
    return {"tick_in_contact_us": tick, "bare_step_us": bare, "tick_ratio_in_contact": tick / bare,
            "tick_free_us": free, "tick_ratio_free": free / bare_free, "was_in_contact": bool(in_contact),
            "goal_ratio": 1.3}


def _lift(d: float) -> np.ndarray:
    T = np.eye(4)
    T[2, 3] = -d
    return T


def bench_cameras(n: int = 30) -> dict:
    """Wrist and side camera frames at 96² and 128² [ms] (TinyRenderer)."""
    world = world_in_contact()
    out = {}
    for size in (96, 128):
        for cam in ("wrist", "side"):
            out[f"{cam}_{size}_ms"] = _median_us(lambda: world.render_camera(cam, (size, size)), n, repeats=3) / 1e3
    world.close()
    out["goal_ms"] = 10.0
    return out


def bench_kinematics(n: int = 20000) -> dict:
    """Pinocchio forward kinematics + frame Jacobian of probe_tip [µs]."""
    kin = RobotKinematics()
    q = HOME_Q.copy()
    return {"fk_jacobian_us": _median_us(lambda: kin.forward_and_jacobian(q, memo=False), n)}


def bench_setup(n: int = 8) -> dict:
    """World setup for an episode [ms]: a fresh world (connect, load, reset, close) against a reset of a reused
    world (``ScannerWorld.reset``: the robot stays loaded, the skin is swapped) and a forced rebuild of it,
    interleaved over alternating subjects; and the subject anatomy, built against the cached one."""
    subjects = [make_subject(i) for i in (3, 12)]
    reused = ScannerWorld()
    reused.reset(seed=0, subject=subjects[0])

    def fresh():
        w = ScannerWorld()
        w.reset(seed=0, subject=subjects[0])
        w.close()

    parts = {"fresh": fresh, "reset": lambda: reused.reset(seed=1, subject=subjects[len(parts_ms["reset"]) % 2]),
             "rebuild": lambda: reused.reset(seed=1, subject=subjects[0], rebuild=True)}
    parts_ms: dict[str, list] = {k: [] for k in parts}
    for _ in range(n):
        for name, fn in parts.items():
            t = time.perf_counter()
            fn()
            parts_ms[name].append((time.perf_counter() - t) * 1e3)
    reused.close()
    out = {f"world_{k}_ms": float(np.median(v)) for k, v in parts_ms.items()}
    out["world_fresh_over_reset"] = out["world_fresh_ms"] / out["world_reset_ms"]
    t = time.perf_counter()
    make_subject.__wrapped__(21)  # the builder behind the LRU cache
    out["subject_build_ms"] = (time.perf_counter() - t) * 1e3
    make_subject(21)
    t = time.perf_counter()
    make_subject(21)
    out["subject_cached_ms"] = (time.perf_counter() - t) * 1e3
    return out


def bare_physics_s(ticks: int) -> dict:
    """Thread CPU and wall time [s] of ``ticks`` bare ``stepSimulation`` calls of the scene in contact — the
    baseline to set beside a whole episode of as many ticks in the same process (the ``episode`` section)."""
    world = world_in_contact()
    c = world.client
    cpu, wall = time.thread_time(), time.perf_counter()
    for _ in range(ticks):
        pb.stepSimulation(physicsClientId=c)
    out = {"ticks": int(ticks), "cpu_s": time.thread_time() - cpu, "wall_s": time.perf_counter() - wall}
    world.close()
    return out
