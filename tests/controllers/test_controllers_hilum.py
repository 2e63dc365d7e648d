"""The learned task-5 scanner's hilum: located from the segmented frames of its sweeps, its quality's ROI centre."""

import numpy as np
import pytest

from controllers.perception import hilum as H
from controllers.perception.hilum import HilumEstimate, hilum_pixels, pixel_points, plane_distance
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry

K, V = H.KIDNEY_CLASS, H.VESSEL_CLASS


def test_hilum_pixels_are_the_vessels_at_the_kidneys_contour():
    img = np.zeros((40, 40), np.uint8)
    img[10:30, 5:20] = K  # the kidney
    img[18:21, 12:15] = V  # a vessel in the sinus: kidney all round, not the hilum
    img[18:21, 20:24] = V  # leaving the kidney's medial border: the hilum
    img[18:21, 32:36] = V  # the vein's course far from the kidney
    rows, cols = hilum_pixels(img)
    assert set(zip(rows.tolist(), cols.tolist())) == {(r, c) for r in range(18, 21) for c in range(20, 22)}
    assert hilum_pixels(np.full((8, 8), K, np.uint8))[0].size == 0  # no vessel, no hilum


def test_pixel_points_follow_the_image_geometry():
    geo = ImageGeometry(DEFAULT_PROBE, (64, 64))
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.2, 0.3)
    pts = pixel_points(geo, np.array([5, 40]), np.array([3, 60]), T)
    np.testing.assert_allclose(pts, [geo.point(5, 3) + T[:3, 3], geo.point(40, 60) + T[:3, 3]], atol=1e-12)


def test_the_estimate_needs_enough_points_near_the_atlas_hilum():
    geo = ImageGeometry(DEFAULT_PROBE, (64, 64))
    img = np.zeros((64, 64), np.uint8)
    img[20:40, 10:30] = K
    img[28:33, 30:33] = V  # a vessel leaving the kidney
    rows, cols = hilum_pixels(img)
    assert 0 < len(rows) < H.MIN_POINTS
    T = np.eye(4)
    near = pixel_points(geo, rows, cols, T).mean(axis=0)
    est = HilumEstimate(near)
    assert est.add(img, T) == len(rows) and est.point() is None  # too few points yet
    while est.n_points < H.MIN_POINTS:
        est.add(img, T)
    np.testing.assert_allclose(est.point(), np.median(pixel_points(geo, rows, cols, T), axis=0))
    far = HilumEstimate(near + np.array([0.0, 0.0, 2 * H.SEARCH_RADIUS_M]))
    assert far.add(img, T) == 0 and far.n_points == 0  # nowhere near the atlas hilum: a false positive


def test_plane_distance_is_along_the_imaging_planes_normal():
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]  # probe y (the plane's normal) along torso -x
    T[:3, 3] = (0.1, 0.0, 0.0)
    assert plane_distance(T, np.array([0.07, 0.5, -0.2])) == pytest.approx(0.03)  # 3 cm off, whatever in-plane
    assert plane_distance(T, np.array([0.1, -0.4, 0.9])) == pytest.approx(0.0)


def test_the_plane_score_is_the_share_less_the_located_hilums_distance():
    """``hilum=plane``: round the located hilum, the share less its distance from the imaging plane / 3 cm; with
    no hilum located yet, the share alone (as ``located``)."""
    pytest.importorskip("torch")
    from controllers.scanners import search as S

    class Fixed:  # an ImageQuality whose share is 0.9 wherever the ROI is
        def share(self, classes, task_id, T_atlas, T, centre=None):
            return 0.9

    scanner = S.PlaneSearchScanner(perception="learned", hilum="plane", roi="hilum")
    scanner._image_quality, scanner._task_atlas = Fixed(), (5, np.eye(4))
    T = np.eye(4)  # imaging plane y = 0
    assert scanner._learned_share(None, T) == pytest.approx(0.9)  # no estimate yet
    scanner.hilum = HilumEstimate(np.zeros(3))
    scanner.hilum._points, scanner.hilum.n_points = [np.tile([0.0, 0.006, 0.05], (H.MIN_POINTS, 1))], H.MIN_POINTS
    assert scanner._learned_share(None, T) == pytest.approx(0.9 - 0.006 / S.PLANE_SCALE_M)
    scanner.hilum_mode = "located"
    assert scanner._learned_share(None, T) == pytest.approx(0.9)


def test_the_band_score_counts_the_distance_beyond_the_locators_band_only():
    """``hilum=band``: the share alone within ``HILUM_BAND_M`` of the located hilum, beyond it the share less the
    excess / 3 cm; the recorded belief keeps the raw distance."""
    pytest.importorskip("torch")
    from controllers.scanners import search as S

    class Fixed:
        def share(self, classes, task_id, T_atlas, T, centre=None):
            return 0.8

    scanner = S.PlaneSearchScanner(perception="learned", hilum="band", roi="hilum")
    scanner._image_quality, scanner._task_atlas = Fixed(), (5, np.eye(4))
    scanner.hilum = HilumEstimate(np.zeros(3))
    for y, expected in ((0.004, 0.8), (-S.HILUM_BAND_M, 0.8), (0.015, 0.8 - (0.015 - S.HILUM_BAND_M) / 0.03)):
        scanner.hilum._points, scanner.hilum.n_points = [np.tile([0.0, y, 0.05], (H.MIN_POINTS, 1))], H.MIN_POINTS
        assert scanner._learned_share(None, np.eye(4)) == pytest.approx(expected), y
    assert scanner._learned_terms(None, np.eye(4)) == (0.8, pytest.approx(0.015))


def test_the_side_score_takes_the_better_of_two_points_either_side_of_the_located_hilum():
    """``hilum=side``: the plane term to the point ``SIDE_SLIDE_M`` either side of the located hilum (along the atlas
    plane's normal) whose score is the higher, the share taken round that point; a plane through the hilum itself
    is ``SIDE_SLIDE_M`` off both (``plane`` would count it 0)."""
    pytest.importorskip("torch")
    from controllers.scanners import search as S

    class BySide:  # the share round a point on the +y side is larger
        def share(self, classes, task_id, T_atlas, T, centre=None):
            return 0.9 if centre[1] > 0 else 0.6

    scanner = S.PlaneSearchScanner(perception="learned", hilum="side", roi="hilum")
    scanner._image_quality, scanner._task_atlas = BySide(), (5, np.eye(4))  # the atlas normal: +y
    scanner.hilum = HilumEstimate(np.zeros(3))
    scanner.hilum._points, scanner.hilum.n_points = [np.tile([0.0, 0.0, 0.05], (H.MIN_POINTS, 1))], H.MIN_POINTS
    slide = H.SIDE_SLIDE_M
    assert scanner._learned_terms(None, np.eye(4)) == (0.9, pytest.approx(slide))
    assert scanner._learned_share(None, np.eye(4)) == pytest.approx(0.9 - slide / S.PLANE_SCALE_M)
    T = np.eye(4)
    T[1, 3] = -slide  # through the minus point: 0.6 there beats 0.9 less 2 slides' term
    assert scanner._learned_terms(None, T) == (0.6, pytest.approx(0.0))
    T[1, 3] = slide
    assert scanner._learned_terms(None, T) == (0.9, pytest.approx(0.0))
    scanner.hilum_mode = "plane"
    assert scanner._learned_terms(None, np.eye(4))[1] == pytest.approx(0.0)


def test_side_points_lie_either_side_along_the_unit_normal():
    minus, plus = H.side_points(np.array([0.01, 0.02, 0.03]), np.array([0.0, 0.0, 2.0]), 0.006)
    assert np.allclose(minus, [0.01, 0.02, 0.024]) and np.allclose(plus, [0.01, 0.02, 0.036])


def test_the_hilum_option_applies_to_learned_perception_only():
    from controllers.scanners.search import PlaneSearchScanner

    with pytest.raises(ValueError, match="hilum must be one of atlas, located, plane"):
        PlaneSearchScanner(hilum="located")
    with pytest.raises(ValueError, match="hilum must be one of"):
        PlaneSearchScanner(hilum="plane")
    with pytest.raises(ValueError, match="side, slides and pin with perception=learned only"):
        PlaneSearchScanner(hilum="side")
    with pytest.raises(ValueError, match="hilum must be one of"):
        PlaneSearchScanner(perception="learned", hilum="nearest")


def test_learned_perception_defaults_to_the_plane_score_and_atlas_opts_out():
    """``?perception=learned`` scores task 5 with the plane term unless ``hilum=atlas`` is named; the oracle scanners
    keep the atlas landmark (they read the subject's own)."""
    pytest.importorskip("torch")
    from controllers.scanners.search import PlaneSearchScanner
    from scenarios.policies.registry import make_policy

    assert PlaneSearchScanner(perception="learned").hilum_mode == "plane"
    assert PlaneSearchScanner().hilum_mode == "atlas"
    assert make_policy("hybrid?perception=learned").hilum_mode == "plane"
    assert make_policy("admittance?perception=learned&hilum=atlas").hilum_mode == "atlas"
    assert make_policy("admittance").hilum_mode == "atlas"


def test_located_hilum_recovers_the_view_the_atlas_roi_cut_off():
    """Paper-protocol subject 102, task 5: its hilum lies 18 mm from the atlas's. Along the window 40 degrees
    round the flank (the survey's), the view the criterion accepts showed 0.27 of the section through the
    ROI round the atlas hilum, whose share peaks where the plane passes the atlas hilum; round the hilum located
    from the sweep's frames the share peaks at the accepted view."""
    pytest.importorskip("torch")
    from controllers.base import local_pose
    from controllers.perception.segmenter import ImageQuality, atlas_for
    from controllers.scanners.survey import survey_windows
    from twin.anatomy.subjects import make_subject
    from twin.breathing import Breathing
    from twin.spec import DEFAULT_US_SIZE
    from twin.ultrasound.simulator import UltrasoundSimulator
    from twin.views import atlas_plane
    from twin.views.planes import contact_onset, pose_at_force, standard_plane
    from twin.views.quality import plane_quality

    subject = make_subject(102, "normal")
    T_atlas = atlas_plane(5, "normal").T_torso_probe
    window, = survey_windows(5, T_atlas)  # the +40 degree turn (-40 meets the bed)
    sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, Breathing("none"))
    iq = ImageQuality()
    est = HilumEstimate(atlas_for(5, T_atlas)[0].target_point)
    frames = []
    for dy in np.arange(-0.03, 0.0301, 0.003):  # the survey's sweep of that window
        T = window @ local_pose(dy=dy)
        T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
        T = pose_at_force(subject, T, 5.0)
        frame = sim.render(T, 5.0)
        classes = iq.segmenter.segment(frame.bmode)
        est.add(classes, T)
        frames.append((classes, T, plane_quality(frame.labels, subject, 5, T).ok))
    truth = standard_plane(subject, 5).target_point
    located = est.point()
    assert np.linalg.norm(located - truth) < 0.5 * np.linalg.norm(atlas_for(5, T_atlas)[0].target_point - truth)
    ok = np.array([accepted for *_, accepted in frames])
    atlas_roi = np.array([iq.share(c, 5, T_atlas, T) for c, T, _ in frames])
    located_roi = np.array([iq.share(c, 5, T_atlas, T, located) for c, T, _ in frames])
    assert ok.any()
    accepted = np.flatnonzero(ok)
    # the located ROI scores the accepted view as acceptable and peaks within a sweep bin (3 mm) of it; the atlas
    # ROI scores it below half the criterion and peaks >= 9 mm away (where the plane passes the atlas hilum)
    assert located_roi[ok].min() >= 0.6 and atlas_roi[ok].max() < 0.3
    assert np.abs(accepted - np.argmax(located_roi)).min() <= 1
    assert np.abs(accepted - np.argmax(atlas_roi)).min() >= 3
    # the scanner's sweep: the atlas-ROI scores recorded, rescored round the located hilum once it has one
    from controllers.scanners.search import PlaneSearchScanner

    scanner = PlaneSearchScanner(perception="learned", hilum="located", roi="hilum")
    scanner._task_atlas = (5, T_atlas)
    offsets = np.arange(-0.03, 0.0301, 0.003)
    samples = list(zip(offsets, atlas_roi))
    sweep_frames = [(c, T) for c, T, _ in frames]
    assert scanner._best_sweep_bin(samples, sweep_frames)[0] == pytest.approx(offsets[np.argmax(atlas_roi)])
    scanner.hilum = est
    best = scanner._best_sweep_bin(samples, sweep_frames)[0]
    assert np.abs(offsets[accepted] - best).min() <= 0.0031


class _FixedShare:
    """An ImageQuality whose share is the same wherever the ROI is."""

    def __init__(self, share: float):
        self.value = share

    def share(self, classes, task_id, T_atlas, T, centre=None):
        return self.value


def _surveying_scanner(share: float, mode: str = "plane"):
    """A learned scanner at the end of the atlas window's sweep (two samples), one survey window left."""
    from controllers.scanners import search as S

    scanner = S.PlaneSearchScanner(perception="learned", hilum=mode, roi="hilum")
    scanner._image_quality, scanner._task_atlas = _FixedShare(share), (5, np.eye(4))
    scanner.hilum = HilumEstimate(np.zeros(3)) if mode != "atlas" else None
    scanner.surveying = True
    window = np.eye(4)
    window[0, 3] = 0.05
    scanner.windows = [window]
    scanner.sweep_samples = [(0.0, share), (0.003, share)]
    scanner.sweep_frames = [(None, np.eye(4)), (None, np.eye(4))]
    return scanner, window


def _locate(est: HilumEstimate, n: int) -> None:
    est._points, est.n_points = [np.tile([0.0, 0.0, 0.05], (n, 1))], n


def test_a_thin_hilum_estimate_falls_back_to_the_atlas_share():
    """Under ``MIN_POINTS`` hilum pixels the plane score is the plain share (round the atlas hilum, no plane term);
    at ``MIN_POINTS`` the plane term applies."""
    pytest.importorskip("torch")
    from controllers.scanners import search as S

    scanner, _ = _surveying_scanner(0.9)
    T = np.eye(4)
    T[1, 3] = 0.006  # the imaging plane 6 mm from the located hilum
    _locate(scanner.hilum, H.MIN_POINTS - 1)
    assert scanner._learned_share(None, T) == pytest.approx(0.9)
    _locate(scanner.hilum, H.MIN_POINTS)
    assert scanner._learned_share(None, T) == pytest.approx(0.9 - 0.006 / S.PLANE_SCALE_M)


def test_a_good_window_ends_the_survey_only_once_the_hilum_is_located():
    """The atlas window scores above GOOD_WINDOW: the atlas-share scanner (hilum=atlas, the opt-out) goes on to
    search there; the plane scanner with no hilum located sweeps the next window, and with one located searches."""
    pytest.importorskip("torch")
    from controllers.scanners.survey import GOOD_WINDOW

    scanner, _ = _surveying_scanner(GOOD_WINDOW + 0.1, mode="atlas")
    scanner._sweep_done()
    assert scanner.phase == "search" and scanner.base is None and not scanner.surveying
    scanner, window = _surveying_scanner(GOOD_WINDOW + 0.1)
    scanner._sweep_done()
    assert scanner.base is window and scanner.transit and scanner.surveying and scanner.windows == []
    scanner, _ = _surveying_scanner(GOOD_WINDOW + 0.1)
    _locate(scanner.hilum, H.MIN_POINTS)
    scanner._sweep_done()
    assert scanner.phase == "search" and scanner.base is None and not scanner.widening


def test_a_survey_that_never_saw_the_hilum_sweeps_the_chosen_window_wider():
    """Every window swept, no hilum located: the chosen window is swept once more over ±WIDE_SWEEP_M (its centre
    first), and the search starts from that sweep's best bin."""
    pytest.importorskip("torch")
    from controllers.scanners.survey import WIDE_SWEEP_M

    scanner, _ = _surveying_scanner(0.9)
    scanner.windows = []  # the last window swept
    scanner._sweep_done()
    assert scanner.widening and scanner.transit and not scanner.surveying
    assert scanner.sweep_targets == [-WIDE_SWEEP_M, WIDE_SWEEP_M] and scanner.base is None
    scanner.sweep_samples = [(-0.04, 0.2), (-0.021, 0.8), (0.02, 0.5)]
    scanner.sweep_frames = [(None, np.eye(4))] * 3
    scanner._sweep_done()
    assert scanner.phase == "search" and not scanner.widening and scanner.p[0] == pytest.approx(-0.021)
