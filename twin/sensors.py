"""The Robotiq FT 300-S force/torque sensor as the controller sees it.

Datasheet (docs/design.md, "The F/T sensor"): ±300 N / ±30 N·m, 100 Hz stream, resolution 0.01 N / 0.001 N·m, noise
about 0.1 N and 0.005 N·m (datasheet figure, unconfirmed). The physical wrench comes from PyBullet's reaction at the
sensor's joint (everything beyond the sensor's tool face: holder, probe, the tissue force); the reading is sampled at
100 Hz and held, with Gaussian noise, quantisation, an optional slow bias drift, saturation and the tool-mass gravity
compensation that real systems apply (a calibrated tool mass and centre of mass, subtracted in the sensor frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.spec import FT_HZ, SIM_HZ

GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class FTSensorConfig:
    """Noise model of the sensor (forces [N], torques [N·m])."""

    force_noise_n: float = 0.1
    torque_noise_nm: float = 0.005
    force_resolution_n: float = 0.01
    torque_resolution_nm: float = 0.001
    force_range_n: float = 300.0
    torque_range_nm: float = 30.0
    drift_n_per_s: float = 0.0  # random-walk bias drift (0 = off)
    rate_hz: int = FT_HZ


class FTSensor:
    """Samples the true wrench at 100 Hz, holds it between samples, adds noise and compensates the tool weight.

    Args:
        config: the noise model.
        tool_mass_kg: calibrated mass of everything beyond the sensor face.
        tool_com_m: its centre of mass in the sensor frame [m].
        rng: the episode's generator (noise is part of the seeded episode).
    """

    def __init__(self, config: FTSensorConfig, tool_mass_kg: float, tool_com_m: np.ndarray,
                 rng: np.random.Generator):
        self.config, self.tool_mass, self.tool_com = config, tool_mass_kg, np.asarray(tool_com_m, float)
        self._com = tuple(self.tool_com.tolist())
        self.rng = rng
        self.period_ticks = max(1, SIM_HZ // config.rate_hz)
        self._bias = np.zeros(6)
        self.fault = None  # optional callable(reading (6,)) -> reading: a sensor fault model
        self._held = np.zeros(6)
        self.raw = np.zeros(6)
        self._noise_scale = np.array([config.force_noise_n] * 3 + [config.torque_noise_nm] * 3)
        self._resolution = np.array([config.force_resolution_n] * 3 + [config.torque_resolution_nm] * 3)
        self._range = np.array([config.force_range_n] * 3 + [config.torque_range_nm] * 3)
        self._neg_range = -self._range

    def tool_gravity_wrench(self, R_world_sensor: np.ndarray) -> np.ndarray:
        """Wrench the tool's weight exerts on the sensor, in the sensor frame."""
        f = self.tool_mass * (np.asarray(R_world_sensor).T @ GRAVITY)
        (cx, cy, cz), (fx, fy, fz) = self._com, f.tolist()  # c × f on Python floats (np.cross costs ~20 µs)
        out = np.empty(6)
        out[:3] = f
        out[3:] = (cy * fz - cz * fy, cz * fx - cx * fz, cx * fy - cy * fx)
        return out

    @property
    def reading(self) -> np.ndarray:
        """The compensated wrench held since the last sample."""
        return self._held

    def sample(self, true_wrench_sensor: np.ndarray, R_world_sensor: np.ndarray) -> np.ndarray:
        """Take one 100 Hz sample of the true wrench (sensor frame); return the compensated reading."""
        c = self.config
        if c.drift_n_per_s:
            self._bias[:3] += self.rng.normal(0.0, c.drift_n_per_s * np.sqrt(self.period_ticks / SIM_HZ), 3)
        raw = self.rng.standard_normal(6)
        raw *= self._noise_scale
        raw = np.add(true_wrench_sensor, raw, out=raw) if isinstance(true_wrench_sensor, np.ndarray) \
            else np.asarray(true_wrench_sensor, float) + raw
        raw += self._bias
        np.maximum(raw, self._neg_range, out=raw)  # np.clip, in place
        np.minimum(raw, self._range, out=raw)
        raw /= self._resolution
        np.rint(raw, out=raw)  # np.round with 0 decimals
        raw *= self._resolution
        self.raw = raw
        self._held = raw - self.tool_gravity_wrench(R_world_sensor)
        if self.fault is not None:  # an injected sensor fault (scenarios.runner.faults): it sees the good reading
            self._held = np.asarray(self.fault(self._held), float)
        return self._held
