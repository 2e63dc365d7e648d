"""tilt=bound (controllers.scanners.tilt, controllers.perception.kidney_axis): the search's fan and yaw steps kept from
the side that tilts the plane further from the kidney's axis, by the survey's windows' tilt estimates (issue 31)."""

import math

import numpy as np
import pytest

from controllers.base import local_pose
from controllers.perception.kidney_axis import DEPTH_LIMIT_ROWS, depth_slope, reaches_depth_limit
from controllers.scanners.hybrid import HybridScanner
from controllers.scanners.survey import SURVEY_LIMITS, orbit
from controllers.scanners.tilt import MIN_TILT_RAD, bounded_limits, check_tilt, plane_tilt, window_tilts

from tests.controllers.test_controllers_tilt import SIZE, tilted_sweep

LIMITS = SURVEY_LIMITS


def test_a_tilt_beyond_the_dead_zone_bounds_the_side_that_tilts_further():
    low, high = bounded_limits(LIMITS, math.radians(4.0), math.radians(-5.0))
    assert high[1] == 0.0 and low[1] == -LIMITS[1]  # fan: no positive step (the plane is perpendicular at -4°)
    assert low[2] == 0.0 and high[2] == LIMITS[2]  # yaw: no negative step
    assert np.array_equal(low[[0, 3, 4]], -LIMITS[[0, 3, 4]]) and np.array_equal(high[[0, 3, 4]], LIMITS[[0, 3, 4]])


@pytest.mark.parametrize("fan, yaw", [(0.5 * MIN_TILT_RAD, -0.5 * MIN_TILT_RAD), (math.nan, math.nan)])
def test_small_or_missing_estimates_leave_the_bounds(fan, yaw):
    low, high = bounded_limits(LIMITS, fan, yaw)
    assert np.array_equal(low, -LIMITS) and np.array_equal(high, LIMITS)


def _windows() -> list[np.ndarray]:
    """The atlas window and the two 40° round it (the same plane, the beam turned about its normal)."""
    T0 = local_pose(dz=0.0)
    return [T0] + [orbit(T0, np.array([0.0, 0.0, 0.1]), turn) for turn in (math.radians(40.0), math.radians(-40.0))]


def test_two_windows_give_both_parts_and_one_the_fan_alone():
    windows = _windows()
    t = 0.08 * windows[0][:3, 0] + 0.05 * windows[0][:3, 2]  # the tilt vector: yaw part -0.08, fan part 0.05
    tilts = [(T, float(t @ T[:3, 2])) for T in windows]
    fan, yaw = plane_tilt(windows[0], tilts[1:])
    assert (fan, yaw) == (pytest.approx(0.05), pytest.approx(-0.08))
    fan1, yaw1 = plane_tilt(windows[1], tilts)  # in another window's axes
    assert fan1 == pytest.approx(t @ windows[1][:3, 2]) and yaw1 == pytest.approx(-(t @ windows[1][:3, 0]))
    assert plane_tilt(windows[0], tilts[:1])[0] == pytest.approx(0.05) and math.isnan(plane_tilt(windows[0],
                                                                                                  tilts[:1])[1])
    assert all(math.isnan(v) for v in plane_tilt(windows[0], tilts[1:2]))  # another window alone: nothing


def test_frames_at_the_image_depth_limit_are_left_out():
    T_window, frames = tilted_sweep(0.0)
    deep = np.zeros(SIZE, np.uint8)
    deep[SIZE[0] - 12:, 50:80] = 3  # a section cut by the image's depth
    assert reaches_depth_limit(deep) and not any(reaches_depth_limit(cls) for cls, _ in frames)
    spoilt = frames[:-1] + [(deep, frames[-1][1])] * 3
    assert depth_slope(spoilt, T_window, far_wall_inside=True) == pytest.approx(0.0, abs=0.01)
    assert abs(depth_slope(spoilt, T_window)) > 0.05
    assert not reaches_depth_limit(np.roll(deep, -DEPTH_LIMIT_ROWS, axis=0))


def test_a_window_without_its_atlas_calibration_gives_no_estimate(monkeypatch):
    T_window, frames = tilted_sweep(math.radians(6.0))
    monkeypatch.setattr("controllers.perception.kidney_axis.atlas_depth_slope", lambda *a, **k: None)
    assert window_tilts(5, T_window, [(None, [], frames)], 0.02, 0.03, segmenter=None) == []
    monkeypatch.setattr("controllers.perception.kidney_axis.atlas_depth_slope", lambda *a, **k: 0.0)
    (T, fan), = window_tilts(5, T_window, [(None, [], frames)], 0.02, 0.03, segmenter=None)
    assert T is not None and math.degrees(fan) == pytest.approx(6.0, abs=0.6)


def test_bound_is_learned_only_and_a_bad_value_names_the_valid_ones():
    assert check_tilt("bound", "learned") == "bound"
    with pytest.raises(ValueError, match="tilt must be one of off, depth, bound, turn, try"):
        HybridScanner(tilt="bound")
    with pytest.raises(ValueError, match="tilt must be one of off, depth, bound, turn, try"):
        HybridScanner(perception="learned", tilt="yaw")


def _searching(tilt: str, monkeypatch, fan_deg: float) -> HybridScanner:
    """A learned scanner whose survey just ended at the atlas window (its fan estimated at ``fan_deg``), its search's
    starting pose scored and its next step one along fan, upwards."""
    monkeypatch.setattr("controllers.scanners.tilt.window_tilts",
                        lambda *a, **k: [(np.eye(4), math.radians(fan_deg))])
    scanner = HybridScanner(perception="learned", tilt=tilt)
    scanner.reset()
    scanner._task_atlas = (5, np.eye(4))
    scanner.surveying, scanner.windows, scanner.hilum, scanner.limits = True, [], None, LIMITS.copy()
    scanner.sweep_samples, scanner.sweep_frames = [(-0.003, 0.2), (0.003, 0.5)], [None] * 2
    scanner._sweep_done()
    scanner.axis, scanner.sign, scanner.scores = 1, 1.0, [0.5]
    scanner._next_candidate()
    return scanner


@pytest.mark.parametrize("tilt, fan_deg, step_deg", [("bound", 5.0, 0.0), ("bound", -5.0, 3.0), ("bound", 1.0, 3.0),
                                                     ("off", 5.0, 3.0)])
def test_the_search_never_steps_to_the_side_that_tilts_further(tilt, fan_deg, step_deg, monkeypatch):
    scanner = _searching(tilt, monkeypatch, fan_deg)  # the fan step, 5°, clipped by the survey's 3° or the bound
    assert scanner.phase == "search" and scanner.base is None and scanner.p[1] == 0.0
    assert math.degrees(scanner.candidate[1]) == pytest.approx(step_deg)
    assert (scanner.tilt_bound is not None) == (tilt == "bound")


def test_turn_of_gates_small_estimates_and_caps_large_ones():
    from controllers.scanners.tilt import MAX_TILT_RAD, TURN_MIN_RAD, turn_of

    assert turn_of(0.9 * TURN_MIN_RAD, math.nan) is None
    assert turn_of(0.8 * TURN_MIN_RAD, 0.8 * TURN_MIN_RAD) == pytest.approx((0.8 * TURN_MIN_RAD, 0.8 * TURN_MIN_RAD))
    fan, yaw = turn_of(2.0 * MAX_TILT_RAD, 0.0)
    assert (fan, yaw) == (pytest.approx(MAX_TILT_RAD), 0.0)


def test_a_turned_window_takes_both_parts_off():
    from controllers.scanners.tilt import turned_window

    T_window = local_pose(yaw=-0.1, fan=0.08)  # its plane tilted about both axes
    turned = turned_window(T_window, 0.0, [], 0.08, -0.1)
    assert math.degrees(math.acos(abs(turned[:3, 1] @ np.array([0.0, 1.0, 0.0])))) < 0.5


@pytest.mark.parametrize("fan_deg, turned", [(6.0, True), (3.0, False)])
def test_tilt_turn_turns_large_estimates_and_bounds_either_way(fan_deg, turned, monkeypatch):
    scanner = _searching("turn", monkeypatch, fan_deg)
    assert (scanner.base is not None) == turned and scanner.phase == "search"
    assert scanner.p[0] == (0.0 if turned else pytest.approx(0.003))
    assert math.degrees(scanner.candidate[1]) == pytest.approx(0.0)  # the bound, in the turned window too


@pytest.mark.parametrize("start_score, kept", [(0.2, False), (0.3, True)])
def test_tilt_try_gives_a_turn_up_whose_first_view_scores_under_half_the_survey(start_score, kept, monkeypatch):
    scanner = _searching("try", monkeypatch, 6.0)  # turned; the survey's best bin: 0.5 (the second sample)
    # _searching scored the start (0.5 >= 0.5 * 0.5): kept; start over from the start pose with a worse score
    original, offset = None, 0.003
    scanner.turn_fallback, scanner.best, scanner.scores = (original, offset), -1.0, [start_score]
    turned = scanner.base
    scanner._next_candidate()
    if kept:
        assert scanner.base is turned and scanner.tilt_bound is not None and scanner.best == start_score
    else:
        assert scanner.base is None and scanner.tilt_bound is None and scanner.best == -1.0
        assert scanner.p[0] == pytest.approx(offset) and scanner.scores == [] and scanner.phase == "search"
    assert scanner.turn_fallback is None
