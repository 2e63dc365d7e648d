"""What an episode records: the 500 Hz force trace, the 15 Hz series, and the metrics computed from them.

Metric definitions (``EpisodeLog.metrics``):

* ``success``, ``timesteps`` (15 Hz policy steps to success, the paper's Table 1; None without success),
  ``duration_s`` (simulated), ``wall_s``, ``stop_reason`` (``success``, ``time_limit``, ``protective_stop``).
* Force, from the FT reading's probe-axis component at 500 Hz over the ticks in skin contact (ground-truth
  stage 1): ``force_mean_n``, ``force_std_n``, ``force_rmse_n`` (to the episode's set-point), ``force_in_band_frac``
  (3–8 N); ``force_hold_rmse_n``: to the set-point over every tick from the first that reaches 90 % of it (in
  contact) to the end or the first protective stop (None if never reached; the holding figure of the literature,
  < 0.57 N for constant-force holding, Bao et al. 2023); ``force_hold_rmse_effective_n`` and
  ``force_setpoint_effective_mean_n``: the same hold against, and the mean of, the set-point the controller's force
  loop regulated each tick (the series' ``force_setpoint``: the target capped by the held-force governor's ceiling,
  ``controllers.held_force.ForceCeiling``; the episode's set-point where no loop regulates one), from the first
  in-contact tick at 90 % of it; over the whole episode: ``force_peak_n``,
  ``time_above_15n_s``; the true tissue force's ``contact_force_peak_n``; ``contact_s`` (time in contact).
* Safety: ``protective_stops``, ``interventions`` (events per kind, supervisor and controller statuses),
  ``controller_failures`` (ticks per failing status code), ``joint_speed_max_rad_s``.
* Breaches (the fault protocol): ``true_force_breach_s`` and ``measured_force_breach_s`` (first time the true tissue
  force / the magnitude of the F/T force, which the supervisor compares, reached the 25 N hard limit),
  ``protective_stop_s`` (the tick whose command was the stop's first), ``breach_to_stop_ms`` (from the true breach to the stop; 0 when the stop came first),
  ``true_force_peak_after_stop_n``. One time base: a tick's tissue force is set at its start, by the pose its
  command meets, and is logged at its end, so the true breach is the start of the first tick at 25 N. (Compared
  across the two, a stop decided on the very state whose tissue force breached read as −2 ms.)
* Policy: ``policy_calls``, ``policy_latency_ms`` (mean, median, p95, max of each ``infer``'s wall time less the
  time the host's other processes held the CPU, which is ``queued_total``: ``scenarios.runner.latency``).

:func:`episode_force_stats` turns one episode's metrics (or, for older records, its 15 Hz series) into the force
figures and sums that a sweep's record keeps and the report pools.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controllers.base import abs_max_ratio
from twin.spec import FORCE_BAND_N, HARD_FORCE_LIMIT_N, POLICY_HZ, SIM_DT, SOFT_FORCE_LIMIT_N

SERIES_FLOAT_KEYS = ("t", "normal_force", "contact_force", "force_target", "force_setpoint", "visible_frac",
                     "angle_err_rad", "offset_err_m", "probe_x_m", "probe_y_m", "probe_z_m")
SERIES_INT_KEYS = ("stage", "plane_ok", "in_band", "step")


def force_statistics(force: np.ndarray, contact: np.ndarray, dt_s: float) -> dict[str, Any]:
    """The force figures of one episode from a sampled probe-axis force and its in-contact mask.

    Returns ``contact_s`` (time in contact), ``mean_n``, ``std_n``, ``in_band_frac`` (3–8 N) over the samples in
    contact (None without contact), ``peak_n`` (over all samples; None without samples) and ``time_above_15n_s``.
    Used for the runner's 500 Hz ticks and, where a record lacks those, the report's 15 Hz series.
    """
    force = np.asarray(force, dtype=float)
    touching = force[np.asarray(contact, dtype=bool)]
    n = int(touching.size)
    lo, hi = FORCE_BAND_N
    return {"contact_s": n * dt_s, "mean_n": float(touching.mean()) if n else None,
            "std_n": float(touching.std()) if n else None,
            "in_band_frac": float(np.mean((touching >= lo) & (touching <= hi))) if n else None,
            "peak_n": float(force.max()) if force.size else None,
            "time_above_15n_s": float(np.count_nonzero(force > SOFT_FORCE_LIMIT_N) * dt_s)}


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def episode_force_stats(series: dict[str, Any] | None, runner_metrics: dict[str, Any] | None = None,
                        dt_s: float = 1.0 / POLICY_HZ) -> dict[str, Any]:
    """Force statistics of one episode in contact, with the time-weighted sums that pool them exactly.

    The runner's own metrics (``contact_s``, ``force_mean_n``, ``force_std_n``, ``force_in_band_frac``,
    computed over its 500 Hz ticks in contact) are used when present (``source`` = ``runner``); otherwise the
    15 Hz ``series`` (``normal_force`` [N], ``stage``) is summarised (``source`` = ``series``).

    Args:
        series: the episode's 15 Hz series.
        runner_metrics: the runner's per-episode metrics.
        dt_s: sample period of the series [s].

    Returns:
        ``contact_s``, ``mean_n``, ``std_n``, ``in_band_frac``, ``peak_n``, ``time_above_15n_s``, ``source`` and
        the sums ``sum_ns`` = ∫F dt [N·s], ``sum_sq_n2s`` = ∫F² dt [N²·s], ``in_band_s`` over contact.
    """
    m = runner_metrics or {}
    force = np.asarray((series or {}).get("normal_force", []), dtype=float)
    if all(_finite(m.get(k)) for k in ("contact_s", "force_mean_n", "force_std_n", "force_in_band_frac")):
        source, w = "runner", float(m["contact_s"])
        mean, std, frac = float(m["force_mean_n"]), float(m["force_std_n"]), float(m["force_in_band_frac"])
    else:
        stage = np.asarray((series or {}).get("stage", np.ones_like(force)), dtype=float)[: force.size]
        summary = force_statistics(force[: stage.size], stage >= 0.5, dt_s)
        source, w = "series", summary["contact_s"]
        mean, std, frac = (summary[k] or 0.0 for k in ("mean_n", "std_n", "in_band_frac"))
    peak = float(m["force_peak_n"]) if _finite(m.get("force_peak_n")) else (float(force.max()) if force.size
                                                                             else None)
    above = float(m["time_above_15n_s"]) if _finite(m.get("time_above_15n_s")) else \
        float(np.count_nonzero(force > SOFT_FORCE_LIMIT_N) * dt_s)
    return {
        "source": source, "contact_s": w, "mean_n": mean if w > 0 else None, "std_n": std if w > 0 else None,
        "in_band_frac": frac if w > 0 else None, "peak_n": peak, "time_above_15n_s": above,
        "sum_ns": w * mean, "sum_sq_n2s": w * (std * std + mean * mean), "in_band_s": w * frac,
    }


class EpisodeLog:
    """Accumulates an episode's trace; ``series()`` and ``metrics()`` summarise it."""

    def __init__(self, setpoint_n: float):
        self.setpoint = float(setpoint_n)
        self.tick_t: list[float] = []
        self.tick_force: list[float] = []
        self.tick_contact_force: list[float] = []
        self.tick_stage: list[int] = []
        self.tick_setpoint: list[float] = []  # the set-point the force loop regulated (NaN: none) [N]
        self.qd_max = 0.0
        self.steps: dict[str, list] = {k: [] for k in SERIES_FLOAT_KEYS + SERIES_INT_KEYS}
        self.latencies_s: list[float] = []
        self.failures: dict[str, int] = {}  # ticks per failing status code
        self.failure_events: dict[str, int] = {}  # runs of consecutive ticks per failing status code
        self._last_code = "ok"
        self.stop_t: float | None = None  # episode time of the first protective stop [s]
        self.measured_breach_t: float | None = None  # first tick whose F/T force magnitude reached the hard limit [s]

    def tick(self, t_s: float, force_n: float, contact_force_n: float, stage: int, qd: np.ndarray,
             setpoint_n: float = math.nan, force_magnitude_n: float | None = None) -> None:
        """One 500 Hz tick (``force_n``: the F/T reading along the probe axis; ``setpoint_n``: the set-point the
        controller's force loop regulated, NaN: none; ``force_magnitude_n``: the F/T force's magnitude, which the
        supervisor compares with the hard limit, default ``force_n``)."""
        if self.measured_breach_t is None and (force_n if force_magnitude_n is None else force_magnitude_n) \
                >= HARD_FORCE_LIMIT_N:
            self.measured_breach_t = t_s
        self.tick_setpoint.append(setpoint_n)
        self.tick_t.append(t_s)
        self.tick_force.append(force_n)
        self.tick_contact_force.append(contact_force_n)
        self.tick_stage.append(stage)
        speed = abs_max_ratio(np.asarray(qd, dtype=float).tolist())
        if speed > self.qd_max:
            self.qd_max = speed

    def status(self, ok: bool, code: str) -> None:
        """The status of a controller tick; failures are counted by code (ticks and events)."""
        if not ok:
            self.failures[code] = self.failures.get(code, 0) + 1
            if code != self._last_code:
                self.failure_events[code] = self.failure_events.get(code, 0) + 1
        self._last_code = code if not ok else "ok"

    def step(self, **values: Any) -> None:
        """One 15 Hz sample (every series key)."""
        for key in self.steps:
            self.steps[key].append(values[key])

    def breach_metrics(self) -> dict[str, Any]:
        """When the hard force limit was first breached (true tissue force, F/T reading), when the protective stop
        came, the latency between them, and the largest true force after the stop."""
        t = np.asarray(self.tick_t)
        true = np.asarray(self.tick_contact_force)
        first = lambda mask: float(t[np.argmax(mask)]) if mask.size and mask.any() else None  # noqa: E731
        breach = first(true >= HARD_FORCE_LIMIT_N)
        if breach is not None:
            breach -= SIM_DT  # the start of that tick: its force met the pose the stop's command also started from
        after = true[t >= self.stop_t] if self.stop_t is not None else np.zeros(0)
        return {"true_force_breach_s": breach, "measured_force_breach_s": self.measured_breach_t,
                "protective_stop_s": self.stop_t,
                # the stop may precede the breach: a tissue force set by the motion before the stop still rises
                "breach_to_stop_ms": max(0.0, 1e3 * (self.stop_t - breach))
                if breach is not None and self.stop_t is not None else None,
                "true_force_peak_after_stop_n": float(after.max()) if after.size else None}

    def hold_rmse(self, force: np.ndarray, stage: np.ndarray, setpoint: np.ndarray | float | None = None
                  ) -> float | None:
        """RMSE to the set-point from the first in-contact tick at >= 90 % of it to the end or a protective stop
        (``force``, ``stage``: the 500 Hz trace as arrays, stage as booleans; ``setpoint``: per tick, default the
        episode's)."""
        held, target = self._hold(force, stage, self.setpoint if setpoint is None else setpoint)
        return None if held is None else float(math.sqrt(np.mean((held - target) ** 2)))

    def _hold(self, force: np.ndarray, stage: np.ndarray, setpoint: np.ndarray | float):
        """(force, set-point) over the hold window of :meth:`hold_rmse`, or (None, None) if it is never reached."""
        setpoint = np.broadcast_to(np.asarray(setpoint, dtype=float), force.shape)
        reached = np.nonzero(stage & (force >= 0.9 * setpoint))[0]
        if not reached.size:
            return None, None
        end = len(force) if self.stop_t is None else int(np.searchsorted(np.asarray(self.tick_t), self.stop_t))
        window = slice(reached[0], max(end, reached[0] + 1))
        return force[window], setpoint[window]

    def effective_setpoint(self) -> np.ndarray:
        """The set-point per 500 Hz tick: the one the force loop regulated, the episode's where it gave none."""
        regulated = np.asarray(self.tick_setpoint, dtype=float)
        return np.where(np.isnan(regulated), self.setpoint, regulated)

    def _effective_hold(self, force: np.ndarray, stage: np.ndarray) -> dict[str, float | None]:
        """``force_hold_rmse_effective_n`` and ``force_setpoint_effective_mean_n`` (the module docstring)."""
        held, target = self._hold(force, stage, self.effective_setpoint())
        if held is None:
            return {"force_hold_rmse_effective_n": None, "force_setpoint_effective_mean_n": None}
        return {"force_hold_rmse_effective_n": float(math.sqrt(np.mean((held - target) ** 2))),
                "force_setpoint_effective_mean_n": float(target.mean())}

    def series(self) -> dict[str, np.ndarray]:
        """15 Hz series (and the 500 Hz ``tick_t``, ``tick_normal_force``, ``tick_stage``) as arrays."""
        out = {k: np.asarray(v, dtype=float) for k, v in self.steps.items() if k in SERIES_FLOAT_KEYS}
        out.update({k: np.asarray(v, dtype=np.int64) for k, v in self.steps.items() if k in SERIES_INT_KEYS})
        out["tick_t"] = np.asarray(self.tick_t)
        out["tick_normal_force"] = np.asarray(self.tick_force)
        out["tick_stage"] = np.asarray(self.tick_stage, dtype=np.int64)
        out["tick_force_setpoint"] = np.asarray(self.tick_setpoint, dtype=float)
        return out

    def metrics(self, success: bool, timesteps: int | None, stop_reason: str, supervisor, wall_s: float,
                extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """The episode's metrics (see the module docstring)."""
        force, stage = np.asarray(self.tick_force), np.asarray(self.tick_stage, dtype=bool)
        stats = force_statistics(force, stage, SIM_DT)
        contact = force[stage]
        n = int(contact.size)
        lat = np.asarray(self.latencies_s) * 1e3
        interventions = dict(supervisor.interventions)
        for code, events in self.failure_events.items():
            if code != "protective_stop":  # the supervisor counts its own
                interventions["controller_" + code] = events
        metrics = {
            "success": bool(success),
            "timesteps": timesteps,
            "stop_reason": stop_reason,
            "duration_s": float(self.tick_t[-1]) if self.tick_t else 0.0,
            "wall_s": float(wall_s),
            "force_setpoint_n": self.setpoint,
            "contact_s": stats["contact_s"],
            "force_mean_n": stats["mean_n"],
            "force_std_n": stats["std_n"],
            "force_rmse_n": float(math.sqrt(np.mean((contact - self.setpoint) ** 2))) if n else None,
            "force_hold_rmse_n": self.hold_rmse(force, stage),
            **self._effective_hold(force, stage),
            "force_in_band_frac": stats["in_band_frac"],
            "force_peak_n": stats["peak_n"] if stats["peak_n"] is not None else 0.0,
            "contact_force_peak_n": float(max(self.tick_contact_force)) if self.tick_contact_force else 0.0,
            "time_above_15n_s": stats["time_above_15n_s"],
            "protective_stops": int(supervisor.protective_stops),
            "interventions": interventions,
            "controller_failures": dict(self.failures),
            "joint_speed_max_rad_s": self.qd_max,
            **self.breach_metrics(),
            "policy_calls": len(self.latencies_s),
            "policy_latency_ms": {"mean": float(lat.mean()) if lat.size else None,
                                  "median": float(np.median(lat)) if lat.size else None,
                                  "p95": float(np.percentile(lat, 95)) if lat.size else None,
                                  "max": float(lat.max()) if lat.size else None},
        }
        metrics.update(extra or {})
        return metrics
