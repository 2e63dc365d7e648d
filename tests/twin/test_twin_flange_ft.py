"""The UR's flange F/T sensor model: read every tick, its noise and offset, its lag, its range; the world's FT 300-S
readings are what they were without it."""

import numpy as np
import pytest

from twin.fast import compiled
from twin.flange_ft import FlangeFTConfig, FlangeFTSensor
from twin.sensors import FTSensor, FTSensorConfig

R_DOWN = np.diag([1.0, -1.0, -1.0])  # the probe pointing down


def _sensor(seed: int = 0, **config) -> FlangeFTSensor:
    return FlangeFTSensor(FlangeFTConfig(**config), 0.0, np.zeros(3), np.random.default_rng(seed))


def test_noise_and_offset_are_the_datasheet_figures_read_as_three_sigma():
    readings = []
    biases = []
    for seed in range(200):
        sensor = _sensor(seed)
        true = np.array([0.0, 0.0, -7.0, 0.0, 0.0, 0.0])
        readings.append(np.array([sensor.sample(true, R_DOWN)[:3] for _ in range(50)]) - sensor.bias[:3])
        biases.append(sensor.bias[:3])
    noise = np.concatenate(readings) - np.array([0.0, 0.0, -7.0])
    assert np.std(noise, axis=0) == pytest.approx([3.5 / 3] * 3, rel=0.05)
    assert np.abs(np.mean(noise, axis=0)).max() < 0.05
    assert np.std(biases, axis=0) == pytest.approx([4.0 / 3] * 3, rel=0.15)


def test_a_step_reaches_the_reading_one_tick_late_and_the_range_clips():
    sensor = _sensor(force_noise_n=0.0, force_bias_n=0.0, torque_noise_nm=0.0, torque_bias_nm=0.0)
    sensor.prime(np.zeros(6), R_DOWN)
    seen = [sensor.sample(np.array([0.0, 0.0, -f, 0, 0, 0]), R_DOWN)[2] for f in (0.0, 10.0, 10.0, 80.0, 80.0)]
    assert seen == [0.0, 0.0, -10.0, -10.0, -50.0]
    no_lag = _sensor(lag_ticks=0, force_noise_n=0.0, force_bias_n=0.0)
    assert no_lag.sample(np.array([0.0, 0.0, -3.0, 0, 0, 0]), R_DOWN)[2] == -3.0


def test_the_tool_weight_is_compensated_like_the_ft_300s():
    ft = FTSensor(FTSensorConfig(force_noise_n=0.0, torque_noise_nm=0.0), 0.4, np.array([0.0, 0.0, 0.05]),
                  np.random.default_rng(0))
    flange = FlangeFTSensor(FlangeFTConfig(force_noise_n=0.0, torque_noise_nm=0.0, force_bias_n=0.0,
                                           torque_bias_nm=0.0, lag_ticks=0), 0.4, np.array([0.0, 0.0, 0.05]),
                            np.random.default_rng(0))
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # tilted: the weight loads x and a torque
    weight = ft.tool_gravity_wrench(R)
    assert np.allclose(flange.tool_gravity_wrench(R), weight)
    assert np.allclose(flange.sample(weight, R), 0.0, atol=1e-12)


def test_the_tool_weight_is_np_cross_bit_for_bit():
    """``tool_gravity_wrench`` writes com × f out on floats (np.cross costs ~35 µs a call); the same bits."""
    flange = FlangeFTSensor(FlangeFTConfig(), 0.73, np.array([0.0013, -0.0021, 0.0712]), np.random.default_rng(0))
    rng = np.random.default_rng(3)
    for _ in range(500):
        q = rng.standard_normal(4)
        R = _rotation(q / np.linalg.norm(q))
        f = flange.tool_mass * (R.T @ np.array([0.0, 0.0, -9.81]))
        expected = np.concatenate([f, np.cross(flange.tool_com, f)])
        assert flange.tool_gravity_wrench(R).tobytes() == expected.tobytes()


def test_the_compiled_sample_is_the_numpy_one_bit_for_bit():
    """On the compiled tick the arithmetic after the draw is one kernel call: the same readings, clipped ones and a
    NaN included, from the same generator."""
    sensors = [FlangeFTSensor(FlangeFTConfig(), 0.73, np.array([0.0013, -0.0021, 0.0712]), np.random.default_rng(5))
               for _ in range(2)]
    sensors[0]._kernel = None
    assert sensors[1]._kernel is not None or not compiled()
    rng = np.random.default_rng(1)
    R = _rotation(np.array([0.9, 0.1, -0.3, 0.2]) / np.linalg.norm([0.9, 0.1, -0.3, 0.2]))
    for k in range(400):
        true = rng.normal(0.0, 30.0, 6)  # beyond the 50 N and 10 N·m ranges now and then
        if k == 7:
            true[2] = np.nan
        if k % 5 == 0:
            R = R.copy()  # a new FT sample's orientation: the tool weight again
        a, b = (s.sample(true, R) for s in sensors)
        assert a.tobytes() == b.tobytes()


def _rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize("bad", [{"force_noise_n": -1.0}, {"lag_ticks": -1}, {"rate_hz": 100},
                                 {"force_range_n": 0.0}])
def test_bad_configs_are_refused(bad):
    with pytest.raises(ValueError, match="FlangeFTConfig"):
        FlangeFTConfig(**bad)


def test_in_the_world_it_reads_every_tick_beside_the_held_ft_300s_and_is_seeded(world):
    from twin.body import skin_pose
    from twin.contact import bare_subject

    def run(seed):
        subject = bare_subject("normal")
        world.reset(seed=seed, subject=subject, breathing="none")
        world.place_probe(skin_pose(subject.shape, 0.0, 0.1), 5.0)
        ft, flange = [], []
        for _ in range(100):
            state = world.robot_state()
            ft.append(state.wrench[2])
            flange.append(state.flange_wrench[2])
            world.command(q=state.q, qd=np.zeros(6))
            world.step(1)
        return np.array(ft), np.array(flange)

    ft, flange = run(4)
    assert len(set(ft.tolist())) <= 21  # the FT 300-S holds each 100 Hz sample for 5 ticks
    assert len(set(flange.tolist())) == 100  # the flange channel is new every tick
    assert abs(np.mean(flange - ft)) < 4.0 * 4.0 / 3  # the same force, within the offset
    ft2, flange2 = run(4)
    assert np.array_equal(ft, ft2) and np.array_equal(flange, flange2)  # seeded
