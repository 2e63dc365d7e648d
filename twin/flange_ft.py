"""The UR7e's built-in flange force/torque sensor as the controller sees it: a fast, coarse second force channel.

The UR e-Series arms carry a 6-axis F/T sensor in the tool flange, read by the controller at its 500 Hz cycle
(RTDE ``actual_TCP_force``; docs/design.md, "The flange F/T sensor"). The UR5e datasheet (the UR7e is its
successor with the same wrist) gives force: range 50 N, precision 3.5 N, accuracy 4.0 N; torque: range 10 N·m,
precision 0.2 N·m, accuracy 0.3 N·m. UR does not say what "precision" means statistically; this model reads it,
like ISO 9283's repeatability (mean + 3 standard deviations), as a 3σ band: white noise σ = 3.5 / 3 ≈ 1.2 N per
force axis, and "accuracy" as a 3σ per-episode offset, σ = 4.0 / 3 ≈ 1.3 N per axis. The reading reaches the
controller one 2 ms cycle late (``lag_ticks``) and saturates at the range.

The physical wrench is the same one the FT 300-S samples (twin/sensors.py: PyBullet's reaction at the sensor's
joint, everything beyond it), taken every tick; the tool's weight is compensated with the same calibrated mass, as
the UR controller does with its payload setting. Simplified: the flange sensor physically sits behind the FT 300-S
(it would also carry the FT 300-S's own 0.3 kg and see its inertia) and its frame is taken as the FT 300-S's; the
noise is white and Gaussian, with no drift or temperature effect. It has its own generator, so adding it changes
neither the FT 300-S's noise nor anything else of a seeded episode.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from twin.fast import compiled
from twin.sensors import GRAVITY
from twin.spec import SIM_HZ


@dataclass(frozen=True)
class FlangeFTConfig:
    """Noise model of the flange sensor (forces [N], torques [N·m]); see the module docstring for the figures."""

    force_noise_n: float = 3.5 / 3.0
    torque_noise_nm: float = 0.2 / 3.0
    force_bias_n: float = 4.0 / 3.0
    torque_bias_nm: float = 0.3 / 3.0
    force_range_n: float = 50.0
    torque_range_nm: float = 10.0
    lag_ticks: int = 1
    rate_hz: int = SIM_HZ

    def __post_init__(self):
        for name in ("force_noise_n", "torque_noise_nm", "force_bias_n", "torque_bias_nm"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"FlangeFTConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if not (self.force_range_n > 0.0 and self.torque_range_nm > 0.0):
            raise ValueError("FlangeFTConfig ranges must be > 0")
        if self.lag_ticks < 0 or self.rate_hz != SIM_HZ:
            raise ValueError(f"FlangeFTConfig: lag_ticks must be >= 0 and rate_hz {SIM_HZ} (read every tick)")


class FlangeFTSensor:
    """Reads the true wrench every 500 Hz tick with the flange sensor's noise, offset, saturation and lag.

    Args:
        config: the noise model.
        tool_mass_kg: calibrated mass beyond the sensor (the UR's payload setting).
        tool_com_m: its centre of mass in the sensor frame [m].
        rng: a generator of its own (never the world's: the FT 300-S's stream stays as it was).
    """

    def __init__(self, config: FlangeFTConfig, tool_mass_kg: float, tool_com_m: np.ndarray,
                 rng: np.random.Generator):
        self.config, self.tool_mass, self.tool_com = config, tool_mass_kg, np.asarray(tool_com_m, float)
        self._com = tuple(self.tool_com.tolist())
        self.rng = rng
        scale = np.array([config.force_noise_n] * 3 + [config.torque_noise_nm] * 3)
        bias = np.array([config.force_bias_n] * 3 + [config.torque_bias_nm] * 3)
        self.bias = rng.standard_normal(6) * bias  # the episode's offset (the sensor's accuracy)
        self._scale = scale
        self._range = np.array([config.force_range_n] * 3 + [config.torque_range_nm] * 3)
        self._neg_range = -self._range
        self._line: deque = deque(maxlen=config.lag_ticks + 1)
        self._gravity_of: np.ndarray | None = None  # the orientation whose tool weight ``_gravity`` holds
        self._gravity = np.zeros(6)
        self._kernel = None  # on the compiled tick the arithmetic after the draw in one kernel call, bit for bit
        if compiled():
            from twin.fast.kernels import flange_sample

            self._kernel = flange_sample

    def tool_gravity_wrench(self, R_world_sensor: np.ndarray) -> np.ndarray:
        """Wrench the tool's weight exerts on the sensor, in the sensor frame."""
        f = self.tool_mass * (np.asarray(R_world_sensor).T @ GRAVITY)
        # com × f written out: np.cross's operations (a1·b2 − a2·b1, ...) on floats, at a tenth of its ~35 µs
        (c0, c1, c2), (f0, f1, f2) = self._com, f.tolist()
        return np.array([f0, f1, f2, c1 * f2 - c2 * f1, c2 * f0 - c0 * f2, c0 * f1 - c1 * f0])

    def prime(self, true_wrench_sensor: np.ndarray, R_world_sensor: np.ndarray) -> None:
        """Fill the lag line with readings of ``true_wrench_sensor`` (an arm at rest before the first tick)."""
        self._line.clear()
        for _ in range(self._line.maxlen):
            self.sample(true_wrench_sensor, R_world_sensor)

    def sample(self, true_wrench_sensor: np.ndarray, R_world_sensor: np.ndarray) -> np.ndarray:
        """Read the true wrench (sensor frame) of this tick; return the reading the controller has now."""
        if R_world_sensor is not self._gravity_of:  # the world hands the same array until its next FT sample
            self._gravity_of, self._gravity = R_world_sensor, self.tool_gravity_wrench(R_world_sensor)
        raw = self.rng.standard_normal(6)  # in place, in the order (true + bias) + noise: ~10 µs, every tick
        if self._kernel is not None:
            self._kernel(raw, self._scale, np.asarray(true_wrench_sensor, float), self.bias, self._range,
                         self._gravity)
            self._line.append(raw)
            return self._line[0]
        raw *= self._scale
        raw += np.add(true_wrench_sensor, self.bias)
        np.maximum(raw, self._neg_range, out=raw)
        np.minimum(raw, self._range, out=raw)
        raw -= self._gravity
        self._line.append(raw)
        return self._line[0]

    @property
    def reading(self) -> np.ndarray:
        """The compensated wrench as the controller has it this tick (``lag_ticks`` old) [N, N·m]."""
        return self._line[0]
