"""Policy latency without the host's CPU contention: sleeping counts, waiting for a core does not."""

import multiprocessing as mp
import os
import time

import pytest

from scenarios.runner.latency import CallTimer, schedstat_available

needs_schedstat = pytest.mark.skipif(not schedstat_available(), reason="no /proc/thread-self/schedstat here")


def _spin(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def _burn_cpu(cpu_s: float) -> None:
    """Compute in this thread until it has used ``cpu_s`` of CPU time."""
    t0 = time.thread_time()
    x = 0
    while time.thread_time() - t0 < cpu_s:
        for i in range(2000):
            x += i * i


def test_a_sleep_counts_in_full():
    timer = CallTimer()
    timer.start()
    time.sleep(0.12)
    latency, queued = timer.stop()
    assert latency >= 0.12 and queued >= 0.0


@needs_schedstat
def test_waiting_for_a_core_is_left_out():
    """With more busy processes than cores, a CPU-bound call's latency is its CPU time, not its wall time."""
    ctx = mp.get_context("spawn")
    hogs = [ctx.Process(target=_spin, args=(20.0,), daemon=True) for _ in range((os.cpu_count() or 1) + 1)]
    for p in hogs:
        p.start()
    try:
        time.sleep(1.0)  # let the hogs start spinning
        timer = CallTimer()
        cpu0, wall0 = time.thread_time(), time.perf_counter()
        timer.start()
        _burn_cpu(0.3)
        latency, queued = timer.stop()
        cpu, wall = time.thread_time() - cpu0, time.perf_counter() - wall0
    finally:
        for p in hogs:
            p.terminate()
        for p in hogs:
            p.join()
    assert timer.source == "wall-minus-runqueue"
    assert queued > 0.05 * wall, (wall, queued)  # the hogs did take the cores from it
    assert latency == pytest.approx(cpu, rel=0.15, abs=0.02), (latency, cpu, wall, queued)
    assert latency + queued == pytest.approx(wall, abs=0.01)


def test_without_schedstat_it_is_the_wall_clock(monkeypatch):
    from scenarios.runner import latency as L

    monkeypatch.setattr(L, "_SCHEDSTAT", "/nonexistent/schedstat")
    timer = L.CallTimer()
    assert timer.source == "wall"
    timer.start()
    time.sleep(0.02)
    latency, queued = timer.stop()
    assert latency >= 0.02 and queued == 0.0
