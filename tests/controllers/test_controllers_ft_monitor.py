"""The F/T health monitor: zeroed, stale and saturated readings of a live sensor, the force's rate of rise."""

import numpy as np

from controllers.ft_monitor import FTMonitor
from twin.sensors import FTSensor, FTSensorConfig


def _live_readings(n_ticks, force_n=5.0, seed=0):
    """The FT 300-S model's held readings tick by tick (100 Hz samples held for 5 ticks)."""
    sensor = FTSensor(FTSensorConfig(), 0.0, np.zeros(3), np.random.default_rng(seed))
    out = []
    for k in range(n_ticks):
        if k % 5 == 0:
            sensor.sample(np.array([0.0, 0.0, -force_n, 0.0, 0.0, 0.0]), np.eye(3))
        out.append(sensor.reading.copy())
    return out


def test_a_healthy_noisy_sensor_never_trips_it():
    from controllers.safety import SafetyLimits

    monitor, fastest = FTMonitor(), 0.0
    for w in _live_readings(20_000):  # 40 s at 500 Hz
        assert monitor.check(w) is None
        fastest = max(fastest, abs(monitor.force_rate_n_per_s()))
    # the sensor's noise alone never comes near the supervisor's force-rate stop (measured: 53 N/s at most)
    assert fastest < 0.5 * SafetyLimits().force_rate_stop_n_per_s


def test_zeroed_stale_and_saturated_readings_are_faults():
    for fault, bad in (("ft_zero", lambda w, last: np.zeros(6)), ("ft_stale", lambda w, last: last),
                       ("ft_saturated", lambda w, last: np.r_[w[:2], -10.0, w[3:]])):
        monitor, readings, last, seen = FTMonitor(), _live_readings(400, force_n=12.0), None, None
        for k, w in enumerate(readings):
            if k >= 200:
                w = bad(w, last)
            else:
                last = w
            seen = seen or monitor.check(w)
        assert seen == fault, fault


def test_constant_synthetic_readings_never_arm_it():
    monitor = FTMonitor()
    assert all(monitor.check(np.zeros(6)) is None for _ in range(1000))
    assert all(monitor.check(np.array([0, 0, -5.0, 0, 0, 0])) is None for _ in range(1000))


def test_force_rate_follows_a_fast_rise():
    monitor = FTMonitor()
    for k in range(50):
        force = 5.0 + 300.0 * max(0, k - 25) * 0.002  # 300 N/s from tick 25 on
        monitor.check(np.array([0.01 * k, 0.0, -force, 0.0, 0.0, 0.0]))
    assert 250 < monitor.force_rate_n_per_s() < 350


def test_the_force_rate_stop_scales_with_the_measured_noise():
    # under five times the sensor's noise the 10 ms rate alone passes 150 N/s (it stopped VLA episodes for nothing):
    # the supervisor's threshold follows the monitor's noise estimate, which must track the real noise
    from controllers.safety import FORCE_RATE_NOISE_SIGMAS, SafetyLimits

    for scale in (1.0, 5.0):
        sensor = FTSensor(FTSensorConfig(force_noise_n=0.1 * scale), 0.0, np.zeros(3), np.random.default_rng(1))
        monitor, worst = FTMonitor(), 0.0
        for k in range(20_000):
            if k % 5 == 0:
                sensor.sample(np.array([0.0, 0.0, -8.0, 0.0, 0.0, 0.0]), np.eye(3))
            monitor.check(sensor.reading.copy())
            if k > 500:  # once the estimate has settled (0.5 s of samples)
                threshold = max(SafetyLimits().force_rate_stop_n_per_s,
                                FORCE_RATE_NOISE_SIGMAS * monitor.force_rate_noise_n_per_s())
                worst = max(worst, monitor.force_rate_n_per_s() / threshold)
        assert 0.7 * 14.0 * scale < monitor.force_rate_noise_n_per_s() < 1.3 * 14.0 * scale
        assert worst < 0.8, (scale, worst)


def test_the_noise_estimate_ignores_a_steady_rise():
    # a probe pressing in raises the force 0.7 N per sample: no noise, and no reason to raise the force_rate
    # threshold (a mean of |ΔF| read it as 50 N/s of noise, 8 sigma past a cough's first telling sample)
    sensor = FTSensor(FTSensorConfig(), 0.0, np.zeros(3), np.random.default_rng(2))
    monitor = FTMonitor()
    for k in range(1000):
        if k % 5 == 0:
            sensor.sample(np.array([0.0, 0.0, -(5.0 + 70.0 * k * 0.002), 0.0, 0.0, 0.0]), np.eye(3))
        monitor.check(sensor.reading.copy())
    assert 0.7 * 14.0 < monitor.force_rate_noise_n_per_s() < 1.3 * 14.0
    assert 50.0 < monitor.force_rate_n_per_s() < 90.0  # the rise itself is still measured
