"""The learned task-5 survey's shadow gate: the kidney's continuation under dark columns
(controllers.perception.shadow), the option (controllers.scanners.shadow_gate) and the survey's stop with it."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.perception.shadow import dark_mask, hidden_pixels, visible_ratio
from controllers.scanners.hybrid import HybridScanner
from controllers.scanners.shadow_gate import DEFAULT_LEARNED_SHADOW, SHADOW_GATE, check_shadow, default_shadow
from controllers.scanners.survey import GOOD_WINDOW
from scenarios.policies.registry import make_policy

H = W = 128


def _ellipse(rc: float = 70.0, cc: float = 64.0, a: float = 14.0, b: float = 20.0) -> np.ndarray:
    rows, cols = np.mgrid[0:H, 0:W]
    return ((rows - rc) / a) ** 2 + ((cols - cc) / b) ** 2 <= 1.0


def _frame(stripes: list[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the whole section, what a B-mode frame shows of it, the frame) with dark columns from row 20 down."""
    rng = np.random.default_rng(0)
    bmode = rng.integers(40, 140, (H, W)).astype(np.uint8)
    for c0, c1 in stripes:
        bmode[20:, c0:c1] = 0
    section = _ellipse()
    return section, section & (bmode > 0), bmode


def test_dark_columns_are_dark_and_tissue_is_not():
    _, _, bmode = _frame([(30, 36)])
    dark = dark_mask(bmode)
    assert dark[30:, 31:35].all()
    assert not dark[:, 50:].any() and not dark[:15, :].any()


def test_a_stripe_through_the_section_is_filled_between_its_two_sides():
    section, seen, bmode = _frame([(60, 68)])
    hidden = hidden_pixels(seen, dark_mask(bmode))
    truth = section & ~seen
    assert np.count_nonzero(hidden & truth) >= 0.9 * np.count_nonzero(truth)
    assert np.count_nonzero(hidden & ~section) <= 0.1 * np.count_nonzero(truth)
    assert visible_ratio(seen, hidden) == pytest.approx(np.count_nonzero(seen) / np.count_nonzero(section), abs=0.03)


def test_a_shadow_over_the_sections_end_is_extrapolated_and_lowers_the_ratio():
    section, seen, bmode = _frame([(64, 100)])  # the right half of the section under one dark run
    hidden = hidden_pixels(seen, dark_mask(bmode))
    ratio = visible_ratio(seen, hidden)
    true_ratio = np.count_nonzero(seen) / np.count_nonzero(section)
    assert true_ratio == pytest.approx(0.5, abs=0.05)
    assert ratio < SHADOW_GATE and abs(ratio - true_ratio) < 0.15


def test_no_shadow_hides_nothing():
    section, seen, bmode = _frame([])
    assert not hidden_pixels(seen, dark_mask(bmode)).any()
    assert visible_ratio(seen, np.zeros_like(seen)) == 1.0
    assert visible_ratio(np.zeros_like(seen), np.zeros_like(seen)) == 1.0
    lit_gap = _ellipse() & ~((np.arange(W) >= 60) & (np.arange(W) < 68))[None, :]  # not dark: nothing hidden there
    assert not hidden_pixels(lit_gap, dark_mask(bmode)).any()


def test_the_option_is_learned_only_and_off_for_the_oracle():
    assert default_shadow("oracle") == "off" and HybridScanner().shadow == "off"
    assert make_policy("admittance").shadow == "off"
    with pytest.raises(ValueError, match="shadow must be one of gate, off"):
        check_shadow("gate", "oracle")
    with pytest.raises(ValueError, match="shadow must be one of gate, off"):
        check_shadow("maybe", "learned")
    pytest.importorskip("torch")
    assert make_policy("hybrid?perception=learned").shadow == DEFAULT_LEARNED_SHADOW
    assert make_policy("hybrid?perception=learned&shadow=off").shadow == "off"


def _surveyed_scanner(shadow: str, stripes: list[tuple[int, int]]):
    """A learned scanner after its atlas window's sweep: one 3-mm bin of frames at the atlas plane (a kidney blob at
    the atlas hilum's pixel), scoring GOOD_WINDOW, the frames' dark masks from ``stripes``."""
    from controllers.perception.segmenter import atlas_for
    from twin.probe import DEFAULT_PROBE
    from twin.ultrasound.geometry import ImageGeometry
    from twin.views import atlas_plane

    plane = atlas_plane(5, "normal")
    T = plane.T_torso_probe
    _, atlas_subject = atlas_for(5, T)
    geo = ImageGeometry(DEFAULT_PROBE, (H, W))
    local = T[:3, :3].T @ (plane.target_point - T[:3, 3])
    r = np.hypot(local[0], local[2] + DEFAULT_PROBE.radius_m)
    row = int(np.argmin(np.abs(geo.depths - (r - DEFAULT_PROBE.radius_m))))
    col = int(np.argmin(np.abs(geo.angles - np.arctan2(local[0], local[2] + DEFAULT_PROBE.radius_m))))
    _, seen, bmode = _frame([(col + c0, col + c1) for c0, c1 in stripes])
    seen = np.roll(np.roll(seen, row - 70, axis=0), col - 64, axis=1)
    bmode = np.roll(np.roll(bmode, row - 70, axis=0), col - 64, axis=1)
    classes = np.where(seen, 3, 0).astype(np.uint8)
    scanner = make_policy(f"hybrid?perception=learned&shadow={shadow}")
    scanner.reset()
    from controllers.perception.hilum import MIN_POINTS, HilumEstimate

    scanner.hilum = HilumEstimate(plane.target_point)  # located at the atlas hilum: the survey may end
    scanner.hilum._points, scanner.hilum.n_points = [np.tile(plane.target_point, (MIN_POINTS, 1))], MIN_POINTS
    scanner._task_atlas = (5, T)
    scanner.swept = [(None, [(0.0, GOOD_WINDOW), (0.001, GOOD_WINDOW)], [(classes, T), (classes, T)])]
    scanner.swept_dark = [[dark_mask(bmode), dark_mask(bmode)]]
    scanner.surveyed = (GOOD_WINDOW + 0.1, 0.0, None)
    return scanner


def test_the_gate_keeps_the_survey_going_past_a_part_shadowed_window():
    pytest.importorskip("torch")
    shadowed = _surveyed_scanner("gate", [(0, 30)])  # the section's right half in a dark run
    assert shadowed._best_bin_ratio() < SHADOW_GATE
    assert shadowed._survey_ends() is False and shadowed.shadow_holds == 1
    clear = _surveyed_scanner("gate", [])
    assert clear._best_bin_ratio() == 1.0 and clear._survey_ends() is True and clear.shadow_holds == 0
    off = _surveyed_scanner("off", [(0, 30)])
    assert off._survey_ends() is True and off.shadow_holds == 0
