"""tilt=depth (controllers.perception.kidney_axis, controllers.scanners.tilt): the plane's tilt about the array from the
segmented section's depth drift over a sweep, the window turned by it, and the option's checks (issue 31)."""

import math

import numpy as np
import pytest

from controllers.base import local_pose
from controllers.perception.kidney_axis import FULL_SECTION, depth_slope, fan_tilt, section_centre
from controllers.scanners.hybrid import HybridScanner
from controllers.scanners.tilt import MIN_TILT_RAD, check_tilt, corrected_window, turned_window
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry

SIZE = (128, 128)
GEOMETRY = ImageGeometry(DEFAULT_PROBE, SIZE)
ROW_M = DEFAULT_PROBE.depth_m / SIZE[0]
Z0 = 0.08  # the kidney's axis: the line x = 0, z = Z0 along the torso's y


def blob(depth_m: float, half_rows: float = 8.0, half_cols: float = 10.0) -> np.ndarray:
    """A class image with an elliptical kidney section (class 3) centred at ``depth_m`` on the middle scan line."""
    rows, cols = np.mgrid[0:SIZE[0], 0:SIZE[1]]
    centre_row = depth_m / ROW_M - 0.5
    inside = ((rows - centre_row) / half_rows) ** 2 + ((cols - (SIZE[1] - 1) / 2) / half_cols) ** 2 <= 1.0
    return np.where(inside, 3, 0).astype(np.uint8)


def tilted_sweep(fan_rad: float, elevations=np.arange(-0.02, 0.0201, 0.003)) -> tuple[np.ndarray, list]:
    """(the window, its sweep's frames) for a plane whose normal is the axis (torso y) turned by ``fan_rad`` about the
    array (torso x): each frame's section drawn where the axis crosses that frame's plane."""
    T_window = local_pose(fan=fan_rad)
    frames = []
    for y in elevations:
        T = T_window @ local_pose(dy=float(y))
        n, z, o = T[:3, 1], T[:3, 2], T[:3, 3]
        t = (n @ o - Z0 * n[2]) / n[1]  # where the axis (0, t, Z0) meets the plane
        frames.append((blob(float(z @ (np.array([0.0, t, Z0]) - o))), T))
    return T_window, frames


@pytest.mark.parametrize("fan_deg", [-9.0, 0.0, 6.0, 12.0])
def test_the_depth_drift_gives_the_tilt_about_the_array(fan_deg):
    T_window, frames = tilted_sweep(math.radians(fan_deg))
    slope = depth_slope(frames, T_window)
    assert slope == pytest.approx(-math.tan(math.radians(fan_deg)), abs=0.01)
    assert math.degrees(fan_tilt(slope, 0.0)) == pytest.approx(fan_deg, abs=0.6)
    assert math.degrees(fan_tilt(slope, slope)) == 0.0  # the atlas's own slope is taken off


def test_the_turned_window_is_perpendicular_to_the_axis_and_keeps_the_section():
    fan = math.radians(10.0)
    T_window, frames = tilted_sweep(fan)
    turned = turned_window(T_window, 0.0, frames, fan_tilt(depth_slope(frames, T_window), 0.0))
    axis = np.array([0.0, 1.0, 0.0])
    assert math.degrees(math.acos(abs(turned[:3, 1] @ axis))) < 0.6  # 10° before
    # the section's centre (on the window's beam at the section's depth) lies in the turned plane
    centre = np.mean([section_centre(cls, T) for cls, T in frames], axis=0)
    assert abs(turned[:3, 1] @ (centre - turned[:3, 3])) < 0.002


def test_part_hidden_sections_are_left_out():
    T_window, frames = tilted_sweep(0.0)
    shadowed = [(np.where(np.arange(SIZE[1])[None, :] < 64, cls, 0).astype(np.uint8), T) if i % 3 == 0 else (cls, T)
                for i, (cls, T) in enumerate(frames)]  # every third frame loses half its section to a shadow
    assert np.count_nonzero(shadowed[0][0]) < FULL_SECTION * np.count_nonzero(frames[0][0])
    assert depth_slope(shadowed, T_window) == pytest.approx(0.0, abs=0.01)


def test_no_estimate_from_too_few_or_empty_frames():
    T_window, frames = tilted_sweep(0.05)
    assert depth_slope(frames[:3], T_window) is None
    assert depth_slope([(np.zeros(SIZE, np.uint8), T) for _, T in frames], T_window) is None


def test_small_estimates_leave_the_window_and_large_ones_turn_it(monkeypatch):
    monkeypatch.setattr("controllers.perception.kidney_axis.atlas_depth_slope", lambda *a: 0.0)
    for fan_deg, turned in ((0.5 * math.degrees(MIN_TILT_RAD), False), (8.0, True)):
        T_window, frames = tilted_sweep(math.radians(fan_deg))
        window, estimate = corrected_window(5, T_window, T_window, 0.0, frames, 0.02, segmenter=None)
        assert math.degrees(estimate) == pytest.approx(fan_deg, abs=0.6)
        assert (window is not None) == turned


@pytest.mark.parametrize("kwargs", [{"tilt": "fan", "perception": "learned"}, {"tilt": "depth"}])
def test_a_bad_tilt_is_refused(kwargs):
    with pytest.raises(ValueError, match="tilt must be one of off, depth"):
        HybridScanner(**kwargs)


def test_off_is_the_default_for_both_perceptions():
    assert check_tilt(None, "oracle") == check_tilt(None, "learned") == "off"
    assert HybridScanner().tilt == "off"


def _survey_ended(tilt: str, monkeypatch, turned: np.ndarray | None, surveying: bool = True) -> HybridScanner:
    """A learned scanner whose last survey sweep just ended (three samples, best at +3 mm), ``corrected_window``
    replaced by one returning ``turned`` (or raising where ``turned`` is None)."""
    def fake(*args, **kwargs):
        if turned is None:
            raise AssertionError("corrected_window called")
        return turned, 0.1

    monkeypatch.setattr("controllers.scanners.tilt.corrected_window", fake)
    scanner = HybridScanner(perception="learned", tilt=tilt)
    scanner.reset()
    scanner._task_atlas = (5, np.eye(4))
    scanner.surveying, scanner.windows, scanner.hilum = surveying, [], None
    scanner.sweep_samples = [(-0.003, 0.2), (0.003, 0.5), (0.009, 0.3)]
    scanner.sweep_frames = [None] * 3
    scanner._sweep_done()
    return scanner


def test_the_search_starts_as_before_with_tilt_off(monkeypatch):
    scanner = _survey_ended("off", monkeypatch, turned=None)
    assert scanner.base is None and scanner.p[0] == pytest.approx(0.003) and scanner.phase == "search"


def test_tilt_depth_starts_the_search_in_the_turned_window(monkeypatch):
    turned = local_pose(fan=0.1)
    scanner = _survey_ended("depth", monkeypatch, turned=turned)
    assert scanner.base is turned and scanner.p[0] == 0.0 and scanner.phase == "search"


def test_tilt_depth_leaves_a_sweep_without_a_survey(monkeypatch):
    scanner = _survey_ended("depth", monkeypatch, turned=None, surveying=False)  # tasks 1-4: no survey
    assert scanner.base is None and scanner.p[0] == pytest.approx(0.003)
