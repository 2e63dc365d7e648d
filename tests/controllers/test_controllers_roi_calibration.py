"""roi=calibrated, the learned default (controllers.perception.roi_calibration): the task-5 share's ROI centred where
the hilum locator's offset on the atlas puts the atlas's target point; the option's checks."""

import numpy as np
import pytest

from controllers.perception.roi_calibration import atlas_offset
from controllers.perception.segmenter import Segmenter, atlas_for
from controllers.scanners.hybrid import HybridScanner
from twin.views import atlas_plane


@pytest.fixture(scope="module")
def segmenter():
    return Segmenter()


def test_the_locator_lands_off_the_atlas_target_and_the_offset_is_cached(segmenter):
    T = atlas_plane(5, "slim").T_torso_probe
    offset = atlas_offset(5, T, segmenter)
    assert 0.005 < np.linalg.norm(offset) < 0.015  # 9.9 mm measured (scripts/task5_overcount_cause.py)
    assert atlas_offset(5, T, segmenter) is offset
    plane, _ = atlas_for(5, T)
    assert not np.allclose(offset, 0.0) and np.isfinite(plane.target_point).all()


def test_the_roi_centre_moves_only_when_calibrated(segmenter, monkeypatch):
    shift = np.array([0.001, -0.002, 0.003])
    monkeypatch.setattr("controllers.perception.roi_calibration.atlas_offset", lambda *a: shift)
    point = np.array([0.1, 0.2, 0.3])
    for roi, expected in (("hilum", point), ("calibrated", point + shift)):
        scanner = HybridScanner(perception="learned", roi=roi)
        scanner._task_atlas = (5, atlas_plane(5, "slim").T_torso_probe)
        np.testing.assert_allclose(scanner._roi_centre(point), expected)
        assert scanner._roi_centre(None) is None


def test_calibrated_is_the_learned_default_and_hilum_the_oracles():
    assert HybridScanner(perception="learned").roi == "calibrated"
    assert HybridScanner().roi == "hilum"


@pytest.mark.parametrize("kwargs", [{"roi": "centre", "perception": "learned"}, {"roi": "calibrated"}])
def test_a_bad_roi_is_refused(kwargs):
    with pytest.raises(ValueError, match="roi must be one of hilum, calibrated"):
        HybridScanner(**kwargs)
