"""The time a policy took to answer, without the time other processes held the CPU.

The supervisor's deadline (1 s, ``controllers.safety``) models a real-time robot whose policy has its compute to
itself. In the twin the policy shares the host with sweep workers, tests and whatever else runs, and on a loaded
host a 20 ms chunk can take over a second of wall-clock time only because the calling thread waited for a core.
Timed on the wall clock, the same seed then gives a different episode on a busy machine (a chunk held at the
deadline). :class:`CallTimer` therefore measures a call as its wall-clock time minus the time the calling thread
sat runnable on the scheduler's run queue (Linux ``/proc/thread-self/schedstat``, second field, ``run_delay``):

* time spent computing counts, and so does every wait that belongs to the call itself — a ``sleep``, a network
  round trip to a remote policy, disk, a lock (the injected ``latency_200ms`` and ``policy_hang`` faults stay as
  late as they are);
* time spent ready to run but descheduled because the host was oversubscribed does not.

Only the calling thread's queueing is removed: a policy that computes on other threads (torch's intra-op pool when
more than one thread is allowed) still has their queueing in its figure, so the figure errs on the late side, as
the wall clock does. Where schedstat is not available (not Linux, or a kernel without ``CONFIG_SCHED_INFO``) the
timer is the plain wall clock; ``CallTimer.source`` says which. The simplification: a loaded host also slows a
call through shared caches and memory bandwidth, which no counter removes.
"""

from __future__ import annotations

import time

_SCHEDSTAT = "/proc/thread-self/schedstat"


def _run_delay_ns() -> int | None:
    """Nanoseconds the calling thread has waited on a run queue since it started, or None if unavailable."""
    try:
        with open(_SCHEDSTAT, "rb") as f:
            fields = f.read().split()
        return int(fields[1])
    except (OSError, IndexError, ValueError):
        return None


def schedstat_available() -> bool:
    """Whether this host reports per-thread run-queue delay (then :class:`CallTimer` discounts it)."""
    return _run_delay_ns() is not None


class CallTimer:
    """Time one call at a time: ``start()``, then ``stop()`` returns (latency_s, queued_s).

    ``latency_s`` is the wall-clock time minus the calling thread's run-queue wait (never below zero);
    ``queued_s`` is the wait that was removed (0 where schedstat is unavailable). ``start`` and ``stop`` must be
    called from the same thread.
    """

    def __init__(self):
        self.source = "wall-minus-runqueue" if schedstat_available() else "wall"
        self._t0 = 0.0
        self._q0: int | None = None

    def start(self) -> None:
        self._q0 = _run_delay_ns()
        self._t0 = time.perf_counter()

    def stop(self) -> tuple[float, float]:
        wall = time.perf_counter() - self._t0
        q1 = _run_delay_ns()
        queued = (q1 - self._q0) * 1e-9 if (q1 is not None and self._q0 is not None) else 0.0
        queued = min(max(queued, 0.0), wall)
        return wall - queued, queued


class MeasuredReply(dict):
    """A policy reply whose latency its driver measured: the lockstep runner times one batched call for all its
    episodes, and the loop's own timer would add the other episodes' simulation to each one's figure.

    Attributes:
        latency_s, queued_s: as :meth:`CallTimer.stop` returns them for the call that produced the reply.
    """

    def __init__(self, reply: dict, latency_s: float, queued_s: float):
        super().__init__(reply)
        self.latency_s, self.queued_s = float(latency_s), float(queued_s)
