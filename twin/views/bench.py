"""Timing of the B-mode synthesis (for ``forceu bench``): median milliseconds per frame on one core."""

from __future__ import annotations

import time

import numpy as np

from twin.anatomy import make_subject
from twin.breathing import Breathing
from twin.threads import single_blas_thread
from twin.ultrasound.simulator import UltrasoundSimulator
from twin.views.planes import pose_at_force, standard_plane


def time_render(n: int = 200, subject_id: int = 0, size: tuple[int, int] = (128, 128), force_n: float = 5.0,
                warmup: int = 5) -> dict:
    """Render ``n`` frames cycling over the five standard planes with breathing and small probe motions.

    Returns:
        dict with ``median_ms``, ``p90_ms``, ``mean_ms`` (wall clock of a whole frame, its image formed),
        ``cpu_median_ms`` (this thread's CPU time: the cost on one core, less sensitive to other processes on a
        shared machine), ``labels_cpu_median_ms`` (the same frames without reading the image: the label pass and
        shadows that the plane quality needs, what a frame costs an episode whose policy does not look at it),
        beside it ``labels_reference_cpu_median_ms``, the same label pass on its numpy reference (the one
        ``FORCEU_TICK=python`` runs; ``twin.ultrasound.kernels``), interleaved frame by frame with it, and their
        ratio ``labels_reference_over_compiled``; ``black_median_ms`` (probe lifted, no coupling), ``n``, ``size``,
        ``subject``.
    """
    single_blas_thread()  # as an episode has it (twin.world): else the label pass's products time BLAS threads
    subject = make_subject(subject_id)
    sim = UltrasoundSimulator(subject, size=size, breathing=Breathing("normal"))
    reference = UltrasoundSimulator(subject, size=size, breathing=Breathing("normal"))
    sim._compiled, reference._compiled = True, False
    poses = [pose_at_force(subject, standard_plane(subject, t).T_torso_probe, force_n) for t in range(1, 6)]
    rng = np.random.default_rng(0)
    jitter = rng.normal(0.0, 0.002, (n + warmup, 3))
    times, cpu, labels_cpu, reference_cpu = [], [], [], []
    for k in range(n + warmup):
        T = poses[k % 5].copy()
        T[:3, 3] += jitter[k] - (jitter[k] @ T[:3, 2]) * T[:3, 2]  # slide on the skin, keep the press
        c0 = time.thread_time()
        sim.render(T, force_n, t_s=k / 15.0)  # the image is formed when read: not here
        c1 = time.thread_time()
        reference.render(T, force_n, t_s=k / 15.0)  # the numpy reference on the same frame, right after
        r1 = time.thread_time()
        t0, c2 = time.perf_counter(), time.thread_time()
        sim.render(T, force_n, t_s=k / 15.0).bmode
        if k >= warmup:
            labels_cpu.append(c1 - c0)
            reference_cpu.append(r1 - c1)
            times.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c2)
    lifted = poses[0].copy()
    lifted[:3, 3] -= 0.02 * lifted[:3, 2]
    black = []
    for _ in range(max(10, n // 10)):
        t0 = time.perf_counter()
        sim.render(lifted, 0.0)
        black.append(time.perf_counter() - t0)
    ms = np.array(times) * 1e3
    return {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)), "mean_ms": float(ms.mean()),
            "cpu_median_ms": float(np.median(cpu) * 1e3),
            "labels_cpu_median_ms": float(np.median(labels_cpu) * 1e3),
            "labels_reference_cpu_median_ms": float(np.median(reference_cpu) * 1e3),
            "labels_reference_over_compiled": float(np.median(reference_cpu) / max(np.median(labels_cpu), 1e-12)),
            "black_median_ms": float(np.median(black) * 1e3), "n": int(n), "size": list(size),
            "subject": subject.name}


if __name__ == "__main__":
    import json

    print(json.dumps(time_render(), indent=1))
