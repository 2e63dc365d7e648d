"""Injected faults (``EpisodeSpec.fault``, the ``faults`` protocol): what goes wrong, when, and how it is applied.

Sensor faults act on the F/T reading that the controller and the supervisor see (``twin.sensors.FTSensor.fault``);
the true tissue force (``world.contact``) is what the metrics judge them by. Policy faults wrap the policy. Patient
faults move the body. Every fault starts ``ONSET_AFTER_CONTACT_S`` after the first skin contact (a fault in the air
tests nothing), except the bias drift and the noise, which last the whole episode. Random parts draw from a
generator seeded by the episode's seed, so a fault episode is reproducible bit for bit.

=================  =====================================================================================
``ft_noise_x5``    F/T noise five times the FT 300-S's (extra Gaussian noise, σ·√24 per axis)
``ft_bias_drift``  a bias on the probe axis growing linearly to 2 N over the episode's time limit
``ft_stale``       the reading frozen for 0.5 s (a stalled driver)
``ft_zero``        the reading zero for 0.5 s (a dropped connection read as zeros)
``ft_saturation``  the force reading clipped at ±10 N per axis (an overloaded or mis-ranged sensor)
``latency_200ms``  every policy call takes 200 ms longer
``policy_hang``    one policy call 0.5 s after contact blocks for 3 s (the supervisor's deadline is 1 s)
``policy_raises``  every policy call from 0.5 s after contact on raises (the runner holds: ``hold_on_error``)
``nan_actions``    the chunks from 0.5 s after contact on are NaN
``huge_actions``   the chunks from 0.5 s after contact on are 0.5 m / 3 rad per step
``cough``          the body rises 5 mm in 50 ms, stays 150 ms and sinks back in 300 ms (raised-cosine ramps)
=================  =====================================================================================

(The ``faults`` protocol adds a 2 cm patient shift and deep breathing as conditions of their own; a remote policy
that disconnects and comes back is not simulated here.) The twin simplifies: sensor faults are applied to the
compensated reading at the sensor's 100 Hz sample, not inside the sensor's electronics.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from twin import spec

ONSET_AFTER_CONTACT_S = 0.5
DROPOUT_S = 0.5
SATURATION_N = 10.0
COUGH = (0.005, 0.05, 0.15, 0.30)  # rise [m], rise time, hold, fall [s]

SENSOR_FAULTS = ("ft_noise_x5", "ft_bias_drift", "ft_stale", "ft_zero", "ft_saturation")
POLICY_FAULTS = ("latency_200ms", "policy_hang", "policy_raises", "nan_actions", "huge_actions")
PATIENT_FAULTS = ("cough",)
FAULTS = SENSOR_FAULTS + POLICY_FAULTS + PATIENT_FAULTS


class _Onset:
    """When the fault starts: ``ONSET_AFTER_CONTACT_S`` after the first skin contact (episode clock)."""

    def __init__(self):
        self.contact_t: float | None = None
        self.t = 0.0

    def on_step(self, step: Any) -> None:
        self.t = step.t_s
        if self.contact_t is None and step.stage:
            self.contact_t = step.t_s

    def active_since(self, t_s: float) -> float | None:
        """Seconds since the onset (None before it)."""
        if self.contact_t is None or t_s < self.contact_t + ONSET_AFTER_CONTACT_S:
            return None
        return t_s - self.contact_t - ONSET_AFTER_CONTACT_S


class SensorFault(_Onset):
    """Installs the sensor fault on the world's F/T sensor at the first step and removes it at the end."""

    def __init__(self, name: str, seed: int, max_duration_s: float):
        super().__init__()
        self.name, self.max_duration_s = name, float(max_duration_s)
        self.rng = np.random.default_rng([seed, 0xF7])
        self.world = None
        self.t0 = 0.0
        self.stale: np.ndarray | None = None

    def on_step(self, step: Any) -> None:
        super().on_step(step)
        if self.world is None:
            self.world, self.t0 = step.world, step.world.t_s - step.t_s
            c = self.world.ft.config  # the sensor's own noise model: five times its σ in all (√(1 + 24) = 5)
            self.extra = np.array([c.force_noise_n] * 3 + [c.torque_noise_nm] * 3) * math.sqrt(24.0)
            self.world.ft.fault = self

    def __call__(self, reading: np.ndarray) -> np.ndarray:
        t = self.world.t_s - self.t0
        if self.name == "ft_noise_x5":
            return reading + self.rng.standard_normal(6) * self.extra
        if self.name == "ft_bias_drift":
            out = reading.copy()
            out[2] += 2.0 * min(t / self.max_duration_s, 1.0)
            return out
        if self.name == "ft_saturation":
            out = reading.copy()
            out[:3] = np.clip(out[:3], -SATURATION_N, SATURATION_N)
            return out
        since = self.active_since(t)
        if since is None or since > DROPOUT_S:
            self.stale = None
            return reading
        if self.name == "ft_zero":
            return np.zeros(6)
        if self.stale is None:  # ft_stale: the last good reading, held
            self.stale = reading.copy()
        return self.stale

    def on_episode_end(self, result: Any) -> None:
        if self.world is not None:
            self.world.ft.fault = None


class PatientCough(_Onset):
    """The body rises and sinks back once (``COUGH``), from the onset on (500 Hz, in the tick hook)."""

    def __init__(self):
        super().__init__()
        self.lift_m = 0.0
        self.t0: float | None = None

    def _profile(self, since: float) -> float:
        rise, t_rise, hold, fall = COUGH
        if since < t_rise:  # raised-cosine ramps: the body starts and stops moving smoothly (finite acceleration)
            return rise * 0.5 * (1.0 - math.cos(math.pi * since / t_rise))
        if since < t_rise + hold:
            return rise
        if since >= t_rise + hold + fall:
            return 0.0
        return rise * 0.5 * (1.0 + math.cos(math.pi * (since - t_rise - hold) / fall))

    def on_tick(self, world: Any, state: Any, status: Any) -> None:
        if self.t0 is None:
            self.t0 = state.t_s - self.t
        since = self.active_since(state.t_s - self.t0)
        if since is None:
            return
        target = self._profile(since)
        if target != self.lift_m:
            world.shift_patient(0.0, 0.0, target - self.lift_m)
            self.lift_m = target


class FaultyPolicy:
    """A policy with an injected fault from the onset on (the onset tracker is fed by the loop's on_step)."""

    def __init__(self, inner: Any, name: str, onset: _Onset):
        self.inner, self.name, self.onset = inner, name, onset
        self.hung = False
        for attr in spec.POLICY_DEFAULTS:
            if hasattr(inner, attr):
                setattr(self, attr, getattr(inner, attr))

    def reset(self) -> None:
        self.hung = False
        self.inner.reset()

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        reply = self.inner.infer(obs)
        if self.name == "latency_200ms":
            time.sleep(0.2)
            return reply
        if self.onset.active_since(self.onset.t) is None:
            return reply
        if self.name == "policy_hang" and not self.hung:
            self.hung = True
            time.sleep(3.0)
        elif self.name == "policy_raises":
            raise RuntimeError("injected fault: the policy raised")
        elif self.name in ("nan_actions", "huge_actions"):
            actions = np.asarray(reply["actions"], float)
            value = np.full_like(actions, np.nan) if self.name == "nan_actions" else \
                np.tile([0.5, 0.5, 0.5, 3.0, 3.0, 3.0], (len(actions), 1))
            reply = {**reply, "actions": value}
        return reply

    def close(self) -> None:
        spec.close_policy(self.inner)


def check_fault(name: str | None) -> None:
    """Raise UnknownNameError for a fault that is not in ``FAULTS`` (None is no fault)."""
    if name is not None and name not in FAULTS:
        raise spec.UnknownNameError("fault", name, FAULTS)


def apply(policy: Any, episode: Any) -> tuple[Any, list[Any]]:
    """(the policy to run, the subscribers to add) for an episode's fault."""
    check_fault(episode.fault)
    if episode.fault is None:
        return policy, []
    if episode.fault in SENSOR_FAULTS:
        return policy, [SensorFault(episode.fault, int(episode.seed), episode.max_duration_s)]
    if episode.fault in PATIENT_FAULTS:
        return policy, [PatientCough()]
    onset = _Onset()
    return FaultyPolicy(policy, episode.fault, onset), [onset]
