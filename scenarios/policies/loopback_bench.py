"""Round-trip time of the openpi websocket protocol on loopback: ``python -m scenarios.policies.loopback_bench``.

Serves :class:`~scenarios.policies.examples.HoldStill` on a free loopback port and times ``infer`` with a full
spec observation (two 96×96 RGB images, a 128×128 B-mode image, state, force, prompt ≈ 72 kB per frame) from
the twin's :class:`RemotePolicy` and, when installed, openpi-client's ``WebsocketClientPolicy``. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings

import numpy as np

from scenarios.policies.examples import HoldStill
from scenarios.policies.remote import RemotePolicy
from scenarios.policies.server import PolicyServer
from twin.spec import (
    DEFAULT_CAMERA_SIZE,
    DEFAULT_US_SIZE,
    FORCE,
    PROMPT,
    SIDE_IMAGE,
    STATE,
    ULTRASOUND,
    WRIST_IMAGE,
)
from twin.tasks import TASKS


def spec_observation(seed: int = 0) -> dict:
    """A random observation with the spec's keys, shapes and dtypes."""
    rng = np.random.default_rng(seed)
    return {WRIST_IMAGE: rng.integers(0, 256, (*DEFAULT_CAMERA_SIZE, 3), dtype=np.uint8),
            SIDE_IMAGE: rng.integers(0, 256, (*DEFAULT_CAMERA_SIZE, 3), dtype=np.uint8),
            ULTRASOUND: rng.integers(0, 256, DEFAULT_US_SIZE, dtype=np.uint8),
            STATE: rng.normal(size=12).astype(np.float32), FORCE: rng.normal(size=6).astype(np.float32),
            PROMPT: TASKS[1].instruction}


def _summary(times_s: list[float]) -> dict[str, float]:
    ms = sorted(t * 1e3 for t in times_s)
    return {"calls": len(ms), "median_ms": round(statistics.median(ms), 3),
            "p90_ms": round(ms[int(0.9 * (len(ms) - 1))], 3), "max_ms": round(ms[-1], 3)}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=200)
    args = parser.parse_args(argv)
    obs = spec_observation()
    result: dict[str, object] = {}
    with PolicyServer(HoldStill(horizon=10), port=0) as server:
        remote = RemotePolicy(server.url)
        for _ in range(10):
            remote.infer(obs)  # warm-up
        remote.reset()
        for _ in range(args.calls):
            remote.infer(obs)
        result["forceu_remote_policy"] = _summary(remote.latencies_s)
        result["server_infer_ms_median"] = round(statistics.median(t["infer_ms"] for t in remote.server_timings), 4)
        remote.close()
        try:
            from openpi_client import websocket_client_policy
        except ImportError:
            result["openpi_client"] = "not installed"
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                client = websocket_client_policy.WebsocketClientPolicy(host="127.0.0.1", port=server.port)
            times_s = []
            for i in range(args.calls + 10):
                start = time.perf_counter()
                client.infer(obs)
                if i >= 10:
                    times_s.append(time.perf_counter() - start)
            result["openpi_client"] = _summary(times_s)
    from scenarios.policies import codec

    result["frame_bytes"] = len(codec.packb(obs))
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
