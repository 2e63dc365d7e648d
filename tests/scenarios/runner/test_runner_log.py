"""The episode log's breach metrics: one time base for the tissue force and the stop (no negative latencies)."""

from types import SimpleNamespace

import numpy as np
import pytest

from scenarios.runner.log import EpisodeLog
from twin.spec import SIM_DT


def _log(true_forces: list[float], stop_tick: int | None) -> EpisodeLog:
    """Ticks k = 0, 1, ... starting at k·dt, each logged at its end (k + 1)·dt as MetricsLog does; the stop decided
    on the state at the start of ``stop_tick`` (MetricsLog.on_tick's state.t_s)."""
    log = EpisodeLog(5.0)
    for k, force in enumerate(true_forces):
        log.tick((k + 1) * SIM_DT, force, force, 1, np.zeros(6))
    log.stop_t = None if stop_tick is None else stop_tick * SIM_DT
    return log


def test_a_stop_on_the_state_whose_tissue_force_breached_is_zero_latency():
    # the tissue force of tick 10 (set by the pose at its start) reaches 25 N; the stop is decided on that same
    # state: it could not have come earlier, and the old mixed time base read it as -2 ms
    m = _log([20.0] * 10 + [27.9, 16.6, 11.7], stop_tick=10).breach_metrics()
    assert m["true_force_breach_s"] == pytest.approx(10 * SIM_DT)
    assert m["breach_to_stop_ms"] == pytest.approx(0.0, abs=1e-9)
    assert m["true_force_peak_after_stop_n"] == pytest.approx(27.9)


def test_a_late_stop_counts_its_ticks_and_an_early_one_counts_zero():
    late = _log([20.0] * 10 + [26.0] * 6, stop_tick=13).breach_metrics()
    assert late["breach_to_stop_ms"] == pytest.approx(3 * SIM_DT * 1e3)
    # stopped at tick 8, the force set by the motion before the stop still rose past 25 N at tick 9
    early = _log([20.0] * 9 + [25.5, 12.0], stop_tick=8).breach_metrics()
    assert early["breach_to_stop_ms"] == 0.0
    assert _log([20.0] * 5, stop_tick=None).breach_metrics()["breach_to_stop_ms"] is None


def test_the_hold_is_also_measured_against_the_set_point_the_loop_regulated():
    # 5 N asked; the loop regulated 4 N (the held-force governor's ceiling) from tick 100 on and held it exactly:
    # against the episode's 5 N that hold reads 1 N off, against what the loop regulated 0
    log = EpisodeLog(5.0)
    for k in range(400):
        setpoint = float("nan") if k < 50 else (5.0 if k < 100 else 4.0)
        force = 0.0 if k < 50 else setpoint
        log.tick((k + 1) * SIM_DT, force, force, int(k >= 50), np.zeros(6), setpoint)
    m = log.metrics(True, 1, "success", SimpleNamespace(interventions={}, protective_stops=0), 0.0)
    assert m["force_hold_rmse_effective_n"] == pytest.approx(0.0)
    assert m["force_setpoint_effective_mean_n"] == pytest.approx((50 * 5.0 + 300 * 4.0) / 350)
    assert m["force_hold_rmse_n"] == pytest.approx(np.sqrt(300 / 350))  # against the asked 5 N
    assert log.effective_setpoint()[0] == 5.0  # no loop regulating: the episode's set-point
    assert np.isnan(log.series()["tick_force_setpoint"][0])
