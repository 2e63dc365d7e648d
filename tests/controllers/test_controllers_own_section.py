"""The learned task-5 share of the subject's own section (controllers.perception.own_section), the ``share=`` option
(controllers.scanners.survey.check_share) and the survey scoring its windows or its stop with it
(controllers.scanners.sweeps)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.perception import own_section
from controllers.perception.own_section import OWN_SECTION_SCALE, own_share, pixel_areas, section_area_m2
from controllers.scanners.survey import GOOD_WINDOW, LEARNED_GOOD_WINDOW, check_share, default_share
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry
from twin.views import atlas_plane

H = W = 128
GEO = ImageGeometry(DEFAULT_PROBE, (H, W))
T_ATLAS = atlas_plane(5, "normal").T_torso_probe
ATLAS_AREA = 9.0e-4  # m², about the atlases' (scripts/task5_own_section_design.py)


def _section(depth_m: float, a_m: float = 0.022, b_m: float = 0.012, cut_angle: float | None = None) -> np.ndarray:
    """A class image with an elliptical kidney section (class 3) of semi-axes a (lateral) and b (depth) centred on
    the beam axis at ``depth_m`` below the face, the probe at the identity pose; scan lines beyond ``cut_angle`` [rad]
    dark (a shadow: nothing segmented there)."""
    R = DEFAULT_PROBE.radius_m
    r = R + GEO.depths[:, None]
    th = GEO.angles[None, :]
    x, z = r * np.sin(th), r * np.cos(th) - R
    inside = (x / a_m) ** 2 + ((z - depth_m) / b_m) ** 2 <= 1.0
    if cut_angle is not None:
        inside &= th <= cut_angle
    return np.where(inside, 3, 0).astype(np.uint8)


def _share(classes: np.ndarray, depth_m: float) -> float:
    return own_share(classes, 5, T_ATLAS, np.eye(4), np.array([0.0, 0.0, depth_m]))


@pytest.fixture
def atlas_area(monkeypatch):
    monkeypatch.setattr(own_section, "atlas_section_area_m2", lambda *a, **k: ATLAS_AREA)


def test_the_pixels_cover_the_sector_s_area():
    R, D = DEFAULT_PROBE.radius_m, DEFAULT_PROBE.depth_m
    assert pixel_areas(GEO).sum() == pytest.approx(0.5 * DEFAULT_PROBE.sector_rad * ((R + D) ** 2 - R ** 2), rel=1e-9)
    assert pixel_areas(GEO)[-1, 0] > pixel_areas(GEO)[0, 0]  # a deeper pixel covers more of the plane


def test_a_section_s_area_is_its_physical_area_at_any_depth():
    for depth in (0.05, 0.09):
        assert section_area_m2(_section(depth) == 3, GEO) == pytest.approx(math.pi * 0.022 * 0.012, rel=0.05)
    shallow, deep = np.count_nonzero(_section(0.05)), np.count_nonzero(_section(0.09))
    assert shallow > 1.2 * deep  # in pixels (the atlas share's count) the deeper section is smaller


def test_the_share_of_a_known_section_and_of_its_part_a_shadow_leaves(atlas_area):
    full = _share(_section(0.07), 0.07)
    expected = math.pi * 0.022 * 0.012 / (OWN_SECTION_SCALE * ATLAS_AREA)
    assert full == pytest.approx(expected, rel=0.05)
    assert _share(_section(0.09), 0.09) == pytest.approx(full, rel=0.04)  # deeper: the same share
    half = _share(_section(0.07, cut_angle=0.0), 0.07)  # the lateral half under a rib's shadow
    assert half == pytest.approx(0.5 * full, abs=0.03)
    big = _share(_section(0.07, a_m=0.03, b_m=0.02), 0.07)
    assert big == 1.0  # capped


def test_the_atlas_section_area_is_positive_and_cached():
    pytest.importorskip("pybullet")
    area = own_section.atlas_section_area_m2(5, T_ATLAS)
    assert 5e-4 < area < 1.5e-3
    assert own_section.atlas_section_area_m2(5, T_ATLAS) == area


def test_the_option_is_parsed_and_refused_with_the_valid_values_named():
    from controllers.scanners.hybrid import HybridScanner
    from scenarios.policies.registry import make_policy

    assert default_share("oracle") == "atlas" and HybridScanner().share == "atlas"
    with pytest.raises(ValueError, match="share must be one of atlas, own, own_stop"):
        check_share("own", "oracle")
    with pytest.raises(ValueError, match="share must be one of atlas, own, own_stop"):
        check_share("subject", "learned")
    pytest.importorskip("torch")
    own = make_policy("hybrid?perception=learned&share=own")
    assert own.share == "own" and own.good_window == GOOD_WINDOW
    assert make_policy("admittance?perception=learned&share=own_stop").good_window == GOOD_WINDOW
    assert make_policy("admittance?perception=learned&share=atlas").good_window == LEARNED_GOOD_WINDOW
    assert make_policy("hybrid?perception=learned&share=own&good_window=0.9").good_window == 0.9
    with pytest.raises(Exception, match="share must be one of atlas, own, own_stop"):
        make_policy("hybrid?share=own")


def _surveyed(share: str, classes: np.ndarray):
    """A learned scanner surveying, after its atlas window's sweep: two frames of ``classes`` at the atlas plane in
    one bin, recorded at the atlas share 0.95, the hilum located at the section's centre."""
    from controllers.perception.hilum import MIN_POINTS, HilumEstimate
    from scenarios.policies.registry import make_policy

    scanner = make_policy(f"hybrid?perception=learned&share={share}")
    scanner.reset()
    centre = np.array([0.0, 0.0, 0.07])
    scanner.hilum = HilumEstimate(centre)
    scanner.hilum._points, scanner.hilum.n_points = [np.tile(centre, (MIN_POINTS, 1))], MIN_POINTS
    scanner._task_atlas = (5, T_ATLAS)
    scanner.surveying = True
    scanner.swept = [(None, [(0.0, 0.95), (0.001, 0.95)], [(classes, np.eye(4)), (classes, np.eye(4))])]
    scanner.surveyed = scanner._best_window()
    return scanner


def test_the_survey_scores_a_part_shadowed_window_by_the_own_share(atlas_area, monkeypatch):
    pytest.importorskip("torch")
    from controllers.perception.segmenter import ImageQuality

    monkeypatch.setattr(ImageQuality, "share", lambda self, *a, **k: 0.95)  # the atlas share: over-counted
    shadowed = _section(0.07, cut_angle=0.0)
    own = _surveyed("own", shadowed)
    assert own.surveyed[0] == pytest.approx(_share(shadowed, 0.07), abs=1e-9) and own.surveyed[0] < GOOD_WINDOW
    assert own._survey_ends() is False  # the next window is swept
    atlas = _surveyed("atlas", shadowed)
    assert atlas.surveyed[0] == pytest.approx(0.95) and atlas._survey_ends() is True
    stop = _surveyed("own_stop", shadowed)  # ranked by the atlas share, stopped by the own share
    assert stop.surveyed[0] == pytest.approx(0.95) and stop._survey_ends() is False
    clear = _surveyed("own_stop", _section(0.07, a_m=0.03, b_m=0.02))  # the whole of a large section: it ends
    assert clear._survey_ends() is True
