"""``twin.views.planes.target_section_mask`` with its pixel points computed once per geometry: the same mask, bit for
bit, as the per-frame computation on the selected pixels it replaced."""

import numpy as np
import pytest

from twin.anatomy import make_subject
from twin.breathing import Breathing
from twin.ultrasound import UltrasoundSimulator
from twin.views import standard_plane
from twin.views.planes import pose_at_force, target_section_mask


def _reference_mask(label_img, labels, geo, T, target, roi_m):
    mask = np.isin(label_img, labels)
    if np.isinf(roi_m) or not mask.any():
        return mask
    rows, cols = np.nonzero(mask)
    r = geo.probe.radius_m + geo.depths[rows]
    th = geo.angles[cols]
    pts = np.stack([r * np.sin(th), np.zeros_like(th), r * np.cos(th) - geo.probe.radius_m], axis=1)
    local_target = (np.asarray(target) - T[:3, 3]) @ T[:3, :3]
    near = np.linalg.norm(pts - local_target, axis=1) <= roi_m
    out = np.zeros_like(mask)
    out[rows[near], cols[near]] = True
    return out


@pytest.mark.parametrize("size", [(128, 128), (96, 64)])
def test_the_target_section_mask_equals_the_per_pixel_computation(size):
    subject = make_subject(2)
    sim = UltrasoundSimulator(subject, size=size, breathing=Breathing("none"))
    rng, compared = np.random.default_rng(4), 0
    for task in range(1, 6):
        plane = standard_plane(subject, task)
        T = pose_at_force(subject, plane.T_torso_probe, 5.0)
        frame = sim.render(T, 5.0)
        for img in (frame.labels, frame.anatomy):
            for roi in (plane.tolerance.roi_m, 0.01, 0.03, 0.06):
                target = plane.target_point + rng.normal(0.0, 0.01, 3)
                args = (img, np.array(plane.target_labels), sim.geometry, T, target, roi)
                got, expected = target_section_mask(*args), _reference_mask(*args)
                assert got.shape == expected.shape and got.dtype == expected.dtype
                assert np.array_equal(got, expected)
                compared += int(0 < np.count_nonzero(expected) < np.count_nonzero(np.isin(img, plane.target_labels)))
    assert compared >= 10  # masks that the ROI cuts, not only all-or-nothing ones
