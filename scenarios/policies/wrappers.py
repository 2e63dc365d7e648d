"""Wrappers that are themselves Policies: chunk broker, recorder, latency watchdog, spec check.

Every wrapper forwards ``privileged`` and ``required_keys`` of the policy it wraps (so the runner decides what to
render and what to pass as it would for the bare policy), and forwards any other public attribute it does not
define itself (``latencies_s`` of a remote policy, ``misses`` of a watchdog further in). ``SpecCheckedPolicy`` is
the exception for ``privileged``: a plug-in never sees privileged keys. Their base, ``PolicyWrapper``, and
``hold_chunk`` live in :mod:`scenarios.policies.base`, the spec check in :mod:`scenarios.policies.plugin`; all are
importable from here.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.policies.base import PolicyWrapper, hold_chunk
from scenarios.policies.plugin import PluginFailedError, PluginSpecError, SpecCheckedPolicy  # noqa: F401 (as before)
from twin.errors import ForceuError
from twin.io import json_safe
from twin.spec import Policy, check_action


class ChunkBroker(PolicyWrapper):
    """Serve an inner policy's action chunk one 15 Hz step at a time.

    The inner policy is called when its chunk runs out, or, with ``every=k``, every ``k`` steps (receding horizon:
    the rest of the chunk is dropped). Each reply is a one-step chunk ``{"actions": (1, 6)}`` plus
    ``"force_targets": (1,)`` when the inner chunk has them. The runner applies each one-step chunk from the pose
    measured at its own observation, so brokered increments are re-anchored every step.

    Attributes:
        calls: number of inner ``infer`` calls since construction.
    """

    def __init__(self, policy: Policy, every: int | None = None):
        super().__init__(policy)
        if every is not None and (not isinstance(every, int) or every < 1):
            raise ValueError(f"ChunkBroker every must be None or an int >= 1, got {every!r}")
        self.every = every
        self.calls = 0
        self._actions: np.ndarray | None = None
        self._force: np.ndarray | None = None
        self._step = 0

    def reset(self) -> None:
        """Drop the current chunk and reset the inner policy."""
        self._actions, self._force, self._step = None, None, 0
        self.inner.reset()

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Return the next step of the current chunk, asking the inner policy for a new one when due."""
        due = self._actions is None or self._step >= len(self._actions)
        if self.every is not None and self._step >= self.every:
            due = True
        if due:
            reply = self.inner.infer(obs)
            self.calls += 1
            self._actions = check_action(reply)
            force = reply.get("force_targets")
            self._force = None if force is None else np.asarray(force, dtype=float).reshape(-1)
            self._step = 0
        step = self._step
        self._step += 1
        out: dict[str, Any] = {"actions": self._actions[step:step + 1].copy()}
        if self._force is not None:
            out["force_targets"] = self._force[step:step + 1].copy()
        return out


class _Job:
    """One inner ``infer`` call running on its own daemon thread."""

    def __init__(self, policy: Policy, obs: dict[str, Any]):
        self.done = threading.Event()
        self.result: dict[str, Any] | None = None
        self.error: BaseException | None = None
        self.started_s = time.perf_counter()
        self.elapsed_s = float("nan")
        threading.Thread(target=self._run, args=(policy, obs), daemon=True, name="policy-watchdog").start()

    def _run(self, policy: Policy, obs: dict[str, Any]) -> None:
        try:
            self.result = policy.infer(obs)
        except BaseException as exc:  # handed to the caller's thread
            self.error = exc
        finally:
            self.elapsed_s = time.perf_counter() - self.started_s
            self.done.set()


class PolicyHungError(ForceuError, RuntimeError):
    """A wrapped policy did not return even long after its deadline (raised by ``LatencyWatchdog.reset``)."""


class LatencyWatchdog(PolicyWrapper):
    """Make the robot hold whenever the inner policy misses its deadline.

    Each ``infer`` runs the inner policy on a worker thread and waits at most ``deadline_s``. A late call returns
    :func:`hold_chunk` (zero increments, the last force target kept) and is counted in ``misses``; its result,
    when it comes, is stale (its chunk is anchored at an old pose) and is dropped (counted in ``late_results``).
    While a late call is still running the inner policy is not called again (policies need not be thread-safe):
    those steps hold and count as misses too. An exception of the inner policy is raised in the caller's thread.

    Attributes:
        calls: ``infer`` calls; misses: calls answered with a hold; late_results: late replies dropped;
        infer_times_s: inner call durations of the calls that met their deadline [s].
    """

    def __init__(self, policy: Policy, deadline_s: float, reset_timeout_s: float = 30.0):
        super().__init__(policy)
        if not deadline_s > 0:
            raise ValueError(f"LatencyWatchdog deadline_s must be > 0 [s], got {deadline_s!r}")
        self.deadline_s = float(deadline_s)
        self.reset_timeout_s = float(reset_timeout_s)
        self.calls = self.misses = self.late_results = 0
        self.infer_times_s: list[float] = []
        self._pending: _Job | None = None
        self._last_force_n: float | None = None

    def _hold(self) -> dict[str, Any]:
        self.misses += 1
        return hold_chunk(self._last_force_n)

    def _collect_late(self) -> bool:
        """Drop a finished late job (raising its error); return False while it still runs."""
        job = self._pending
        if job is None:
            return True
        if not job.done.is_set():
            return False
        self._pending = None
        if job.error is not None:
            raise job.error
        self.late_results += 1
        return True

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Return the inner reply if it comes within ``deadline_s``, else a hold chunk."""
        self.calls += 1
        if not self._collect_late():
            return self._hold()
        job = _Job(self.inner, obs)
        if not job.done.wait(self.deadline_s):
            self._pending = job
            return self._hold()
        if job.error is not None:
            raise job.error
        self.infer_times_s.append(job.elapsed_s)
        reply = job.result
        force = reply.get("force_targets") if isinstance(reply, dict) else None
        if force is not None and np.size(force):
            self._last_force_n = float(np.asarray(force, dtype=float).reshape(-1)[-1])
        return reply

    def reset(self) -> None:
        """Wait for a late call to finish (at most ``reset_timeout_s``), then reset counters and the inner policy.

        Raises:
            PolicyHungError: if the late call is still running after ``reset_timeout_s``.
        """
        job = self._pending
        if job is not None and not job.done.wait(self.reset_timeout_s):
            raise PolicyHungError(f"{type(self.inner).__name__}.infer has not returned {self.reset_timeout_s} s "
                                  f"after its {self.deadline_s} s deadline")
        self._pending, self._last_force_n = None, None
        self.calls = self.misses = self.late_results = 0
        self.infer_times_s = []
        self.inner.reset()


def _split(prefix: str, values: dict[str, Any], arrays: dict[str, np.ndarray], scalars: dict[str, Any]) -> None:
    for key, value in values.items():
        if isinstance(value, np.ndarray) and value.dtype.kind in "biufUS":
            arrays[f"{prefix}{key}"] = value
        else:
            scalars[key] = json_safe(value)


class Recorder(PolicyWrapper):
    """Write every observation and reply exchanged with the inner policy to disk (npz + json lines, no pickle).

    Layout: ``out_dir/episode_0000/step_000000.npz`` with arrays under ``obs/<key>`` and ``reply/<key>``, and
    ``out_dir/episode_0000/steps.jsonl`` with one line per call: ``step``, ``latency_s`` (inner call [s]),
    ``npz`` (the file name) and the non-array values (``obs``: the prompt, ...; ``reply``: server timing, ...).
    Each ``reset`` starts the next episode folder. Read back with :func:`load_recording`.
    """

    def __init__(self, policy: Policy, out_dir: str | Path):
        super().__init__(policy)
        self.out_dir = Path(out_dir)
        self.episode = -1
        self.step = 0

    @property
    def episode_dir(self) -> Path:
        """Folder of the current episode."""
        return self.out_dir / f"episode_{max(self.episode, 0):04d}"

    def reset(self) -> None:
        """Start the next episode folder and reset the inner policy."""
        self.episode += 1
        self.step = 0
        self.inner.reset()

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Call the inner policy and record its input and output."""
        if self.episode < 0:
            self.episode = 0
        start = time.perf_counter()
        reply = self.inner.infer(obs)
        latency_s = time.perf_counter() - start
        arrays: dict[str, np.ndarray] = {}
        obs_scalars: dict[str, Any] = {}
        reply_scalars: dict[str, Any] = {}
        _split("obs/", obs, arrays, obs_scalars)
        _split("reply/", reply if isinstance(reply, dict) else {"value": reply}, arrays, reply_scalars)
        self.episode_dir.mkdir(parents=True, exist_ok=True)
        name = f"step_{self.step:06d}.npz"
        np.savez(self.episode_dir / name, **{k: np.asarray(v) for k, v in arrays.items()})
        line = {"step": self.step, "latency_s": latency_s, "npz": name, "obs": obs_scalars, "reply": reply_scalars}
        with open(self.episode_dir / "steps.jsonl", "a", encoding="utf-8") as fh:
            fh.write(json.dumps(line) + "\n")
        self.step += 1
        return reply


def load_recording(episode_dir: str | Path) -> list[dict[str, Any]]:
    """Read an episode written by :class:`Recorder`.

    Returns:
        One dict per step: ``step``, ``latency_s``, ``obs`` and ``reply`` (arrays and other values merged).
    """
    episode_dir = Path(episode_dir)
    steps = []
    with open(episode_dir / "steps.jsonl", encoding="utf-8") as fh:
        for text in fh:
            line = json.loads(text)
            with np.load(episode_dir / line["npz"], allow_pickle=False) as npz:
                for key in npz.files:
                    part, _, name = key.partition("/")
                    line[part][name] = npz[key]
            steps.append(line)
    return steps
