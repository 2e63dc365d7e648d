"""Inference timing of a preset on the CPU: what ``forceu bench`` reports for the learned policies."""

from __future__ import annotations

import statistics
import time
from typing import Any

import torch


def _observation(config, seed: int) -> dict[str, Any]:
    """A spec observation built from one synthetic training item of the config's sizes."""
    from vla.data import OBS_TO_BATCH
    from vla.synthetic import SyntheticScans

    item = SyntheticScans(1, horizon=config.horizon, camera_size=config.camera_size, us_size=config.us_size,
                          seed=seed)[0]
    return {obs_key: item[batch_key] for obs_key, batch_key in OBS_TO_BATCH.items()}


def time_inference(config_name: str = "forceu-vla", n: int = 50, threads: int | None = 1, warmup: int = 10,
                   size: str | None = None, seed: int = 0) -> dict[str, Any]:
    """Time ``VLAPolicy.infer`` (one full chunk: preprocessing, prefix once, all Euler steps) on the CPU.

    The model is randomly initialised (timing does not depend on the weights). The policy's default path (the
    prefix and the denoising steps traced, ``vla.traced``) and the eager one are timed call by call in turn, so
    that their ratio holds on a loaded machine; both give the same chunk bit for bit.

    Args:
        config_name: a preset name (``vla.config.config_names()``).
        n: timed calls after ``warmup`` untimed ones.
        threads: torch intra-op threads during the timing (restored afterwards); None leaves it unchanged.
        size: preset size (``"default"`` / ``"tiny"``), or a ``-tiny`` suffix on the name.
        seed: seed of the weights and of the observation.

    Returns:
        ``{"config", "size", "params", "horizon", "num_steps", "threads", "n", "median_ms", "p10_ms",
        "p90_ms", "min_ms", "eager_median_ms", "eager_over_traced"}`` (milliseconds per chunk; the first four
        timings are the traced default's; the last is the median of the call-by-call ratios).
    """
    from vla.config import get_config
    from vla.model import VLAModel
    from vla.policy import VLAPolicy

    config = get_config(config_name, size=size)
    previous = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(int(threads))
    try:
        torch.manual_seed(seed)
        model = VLAModel(config).to("cpu")
        policy, eager = VLAPolicy(model, seed=seed), VLAPolicy(model, seed=seed, trace=False)
        obs = _observation(config, seed)
        for _ in range(warmup):
            policy.infer(obs)
            eager.infer(obs)
        times_ms, eager_ms = [], []
        for _ in range(n):
            for pol, out in ((policy, times_ms), (eager, eager_ms)):
                t0 = time.perf_counter()
                pol.infer(obs)
                out.append(1000.0 * (time.perf_counter() - t0))
    finally:
        torch.set_num_threads(previous)
    ordered = sorted(times_ms)
    return {"config": config.name, "size": config.size,
            "params": sum(p.numel() for p in policy.model.parameters()), "horizon": config.horizon,
            "num_steps": config.num_steps, "threads": torch.get_num_threads() if threads is None else int(threads),
            "n": n, "median_ms": statistics.median(ordered), "p10_ms": ordered[int(0.1 * (n - 1))],
            "p90_ms": ordered[int(0.9 * (n - 1))], "min_ms": ordered[0],
            "eager_median_ms": statistics.median(eager_ms),
            "eager_over_traced": statistics.median(e / t for e, t in zip(eager_ms, times_ms))}
