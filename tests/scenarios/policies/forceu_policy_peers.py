"""Test peers for tests/scenarios/policies: observations, small policies, a free port, a `forceu serve` subprocess."""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from twin.spec import ACTION_DIM, FORCE, PROMPT, SIDE_IMAGE, STATE, ULTRASOUND, WRIST_IMAGE

REPO = Path(__file__).resolve().parents[3]
HERE = Path(__file__).resolve().parent


def spec_obs(step: int = 0, force_n: float = 0.0) -> dict:
    """A spec-conforming observation whose state[0] carries ``step`` (so replies can be traced to inputs)."""
    rng = np.random.default_rng(abs(step))
    state = np.zeros(12, np.float32)
    state[0] = step
    return {
        WRIST_IMAGE: rng.integers(0, 255, (96, 96, 3), dtype=np.uint8),
        SIDE_IMAGE: rng.integers(0, 255, (96, 96, 3), dtype=np.uint8),
        ULTRASOUND: rng.integers(0, 255, (128, 128), dtype=np.uint8),
        STATE: state,
        FORCE: np.array([0, 0, force_n, 0, 0, 0], np.float32),
        PROMPT: "acquire the abdominal aorta sagittal (long-axis) view",
    }


class EchoChunk:
    """Chunk of H rows; row k of call c is (c, k, state[0], 0, 0, 0), with force targets 4 + k [N]."""

    def __init__(self, horizon: int = 4, fail_on_step: float | None = None):
        self.horizon, self.fail_on_step = horizon, fail_on_step
        self.calls = self.resets = 0
        self.seen_keys: list[set] = []

    def reset(self) -> None:
        self.resets += 1

    def infer(self, obs):
        self.seen_keys.append(set(obs))
        step = float(np.asarray(obs[STATE])[0])
        if self.fail_on_step is not None and step == self.fail_on_step:
            raise ValueError(f"boom at step {step:g}")
        actions = np.zeros((self.horizon, ACTION_DIM))
        actions[:, 0] = self.calls
        actions[:, 1] = np.arange(self.horizon)
        actions[:, 2] = step
        self.calls += 1
        return {"actions": actions, "force_targets": 4.0 + np.arange(self.horizon)}


class Sleepy:
    """Sleeps ``delays_s[i]`` on call i (the last delay repeats), then returns one zero-free action row."""

    def __init__(self, delays_s=(0.0,)):
        self.delays_s = list(delays_s)
        self.calls = 0

    def reset(self) -> None:
        pass

    def infer(self, obs):
        time.sleep(self.delays_s[min(self.calls, len(self.delays_s) - 1)])
        self.calls += 1
        return {"actions": np.full((1, ACTION_DIM), 1e-3), "force_targets": np.array([6.0])}


class Presser:
    """A scripted learner on the twin: descends along the probe axis, then holds about 4 N, never searching; it
    re-plans every 2 steps and records the seed of each reset (``seed``: what a wrapper may re-seed it with)."""

    replan_steps = 2
    controller = "position"

    def __init__(self, seed: int = 7):
        self.seed, self.resets, self.calls = seed, [], 0

    def reset(self) -> None:
        self.resets.append(self.seed)

    def infer(self, obs):
        self.calls += 1
        push = -float(obs[FORCE][2])
        actions = np.zeros((10, ACTION_DIM), np.float32)
        actions[:, 2] = 0.002 if push < 3.0 else (0.0003 if push < 5.0 else 0.0)
        return {"actions": actions}


class ExitsOnCall:
    """Holds still, then ends its whole process on call ``n`` (os._exit: a server killed mid-episode, no close
    frame sent)."""

    required_keys = (STATE,)

    def __init__(self, n: int = 3):
        self.n, self.calls = int(n), 0

    def reset(self) -> None:
        pass

    def infer(self, obs):
        self.calls += 1
        if self.calls >= self.n:
            os._exit(1)
        return {"actions": np.zeros((1, ACTION_DIM))}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_serve(policy: str, port: int, *extra: str, timeout_s: float = 20.0) -> tuple[subprocess.Popen, dict]:
    """Start ``forceu serve --json`` in a subprocess; return it and its JSON announcement once it listens."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), str(HERE), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.Popen([sys.executable, "-m", "scenarios.cli", "serve", "--policy", policy, "--port", str(port),
                             "--json", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=str(REPO))
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)  # it prints one line once it listens
    line = proc.stdout.readline() if ready else ""
    if not line:
        proc.kill()
        raise RuntimeError(f"forceu serve did not start within {timeout_s} s: {proc.stderr.read()}")
    return proc, json.loads(line)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=10)
    proc.stdout.close()
    proc.stderr.close()
