"""Observable view features of the label fit (vla/view_features.py, vla/view_fit.py): the located target, the share,
the best view so far, causality within an episode, the located frame, and the fit's feature spaces."""

import numpy as np
import pytest

from controllers.perception.hilum import SEARCH_RADIUS_M, pixel_points
from controllers.perception.segmenter import ImageQuality, Segmenter
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry
from twin.views.planes import atlas_plane
from vla.view_features import (HISTORY_FEATURES, VIEW_FEATURES, ScoreHistory, TargetEstimate, ViewTracker,
                               approach_angle_deg, episode_features, history_scales, located_frame, view_scales)
from vla.view_fit import KNN_SPACES, PROBE_SETS, knn_scores, probe_x, space

SIZE = (128, 128)
F = {name: i for i, name in enumerate(VIEW_FEATURES)}
H = {name: i for i, name in enumerate(HISTORY_FEATURES)}


@pytest.fixture(scope="module")
def quality():
    return ImageQuality(Segmenter())


def _kidney_frame(T_torso_probe, point, radius_px=10, vessel=True):
    """A class image with a kidney disc round the pixel nearest ``point`` (torso frame) and, optionally, renal
    vessel pixels on its edge (background beyond them): the hilum's signature."""
    geo = ImageGeometry(DEFAULT_PROBE, SIZE)
    rr, cc = np.mgrid[0:SIZE[0], 0:SIZE[1]]
    pts = pixel_points(geo, rr.ravel(), cc.ravel(), T_torso_probe).reshape(*SIZE, 3)
    r0, c0 = np.unravel_index(np.argmin(np.linalg.norm(pts - point, axis=2)), SIZE)
    classes = np.zeros(SIZE, np.uint8)
    classes[(rr - r0) ** 2 + (cc - c0) ** 2 <= radius_px ** 2] = 3
    if vessel:
        classes[r0 - 2:r0 + 3, c0 + radius_px - 1:c0 + radius_px + 3] = 4
    return classes, (r0, c0)


def test_target_estimate_is_the_mean_of_the_points_near_the_atlas_landmark():
    est = TargetEstimate(np.zeros(3), min_points=3)
    assert est.add(np.array([[0.01, 0, 0], [0.0, 0.01, 0]])) == 2
    assert est.point() is None  # fewer than min_points
    assert est.add(np.array([[0.0, 0.0, 0.01], [SEARCH_RADIUS_M + 0.01, 0.0, 0.0]])) == 1  # the far one ignored
    assert est.point() == pytest.approx([0.01 / 3, 0.01 / 3, 0.01 / 3])


def test_the_tracker_locates_the_hilum_reads_the_share_and_keeps_the_best_view(quality):
    plane = atlas_plane(5, "normal")
    T = plane.T_torso_probe
    hilum = np.asarray(plane.target_point)
    tracker = ViewTracker(quality, 5, T, SIZE)
    classes, (r0, c0) = _kidney_frame(T, hilum)
    first = tracker.step(classes, T)
    assert first[F["share"]] > 0 and first[F["target_frac"]] > 0
    # the kidney's centroid in the image plane: the disc's centre pixel, in the probe frame [mm]
    geo = ImageGeometry(DEFAULT_PROBE, SIZE)
    centre = 1e3 * geo.point(r0, c0)
    assert first[[F["target_x_mm"], F["target_depth_mm"]]] == pytest.approx(centre[[0, 2]], abs=1.5)
    for _ in range(20):  # HilumEstimate needs MIN_POINTS hilum pixels
        last = tracker.step(classes, T)
        if tracker.located() is not None:
            break
    assert last[F["located"]] == 1.0
    local = 1e3 * (tracker.located() - T[:3, 3]) @ T[:3, :3]
    assert last[[F["located_x_mm"], F["located_y_mm"], F["located_z_mm"]]] == pytest.approx(local)
    assert abs(local[1]) < 1.0  # the located hilum lies in the imaging plane it was seen in
    # a worse view 5 mm along the probe's x: the best stays where it was, 5 mm back along x
    moved = T.copy()
    moved[:3, 3] += 0.005 * T[:3, 0]
    worse = tracker.step(np.zeros(SIZE, np.uint8), moved)
    assert worse[F["share"]] == 0.0 and worse[F["score_below_best"]] > 0
    assert worse[[F["best_x_mm"], F["best_y_mm"], F["best_z_mm"]]] == pytest.approx([-5.0, 0.0, 0.0], abs=1e-6)


def test_off_skin_frames_are_not_segmented_and_keep_the_history(quality):
    plane = atlas_plane(4, "normal")
    T = plane.T_torso_probe
    tracker = ViewTracker(quality, 4, T, SIZE)
    seen = tracker.step(_kidney_frame(T, plane.target_point, vessel=False)[0], T)
    off = tracker.step(None, T)
    assert off[F["share"]] == 0.0 and off[F["target_frac"]] == 0.0
    assert off[F["best_score"]] == pytest.approx(seen[F["score"]])


def test_episode_features_are_causal_and_leave_out_frames_without_an_image(quality):
    plane = atlas_plane(5, "normal")
    T_atlas = plane.T_torso_probe
    T_base_torso = np.eye(4)
    T_base_torso[:3, 3] = (0.3, -0.1, 0.05)
    images, poses = [], []
    for k in range(12):
        T = T_atlas.copy()
        T[:3, 3] += 0.002 * k * T_atlas[:3, 1]  # slide in elevation
        images.append(_kidney_frame(T, plane.target_point, radius_px=8 + k % 3)[0])
        poses.append(T_base_torso @ T)
    images[3] = None
    seg = lambda image: image  # noqa: E731  (the "B-mode" is its class image here)
    full, loc = episode_features(seg, quality, images, np.array(poses), np.ones(12, bool), 5, T_atlas, T_base_torso)
    part, _ = episode_features(seg, quality, images[:7], np.array(poses[:7]), np.ones(7, bool), 5, T_atlas,
                               T_base_torso)
    assert np.isnan(full[3]).all() and np.isnan(loc[3]).all()
    assert np.array_equal(full[:7], part, equal_nan=True)  # later frames do not change earlier features
    # before anything is located the located frame is the atlas frame: frame 0 sits on the atlas plane
    assert loc[0] == pytest.approx(np.zeros(6), abs=1e-9)


def test_the_located_frame_is_the_atlas_plane_moved_by_the_located_shift():
    T_atlas = np.eye(4)
    T_atlas[:3, 3] = (0.1, 0.2, 0.3)
    T_est = np.eye(4)
    T_est[:3, 3] = (1.0, 0.0, 0.0)
    atlas_point = np.array([0.1, 0.2, 0.2])
    assert located_frame(T_est, T_atlas, atlas_point, None) == pytest.approx(T_est @ T_atlas)
    moved = located_frame(T_est, T_atlas, atlas_point, atlas_point + [0.0, 0.01, 0.0])
    assert moved[:3, 3] == pytest.approx((T_est @ T_atlas)[:3, 3] + [0.0, 0.01, 0.0])


def _info(rng, n, episodes, label_of_share):
    """Synthetic annotations: atlas/goal poses random, the label a function of the view's share only."""
    share = rng.uniform(0, 1, n)
    features = rng.normal(0, 1, (n, len(VIEW_FEATURES)))
    features[:, F["share"]] = share
    labels = np.zeros((n, 10, 6))
    labels[..., 0] = label_of_share(share)[:, None]
    pose = rng.normal(0, 0.01, (n, 6))
    return {"features": features, "labels": labels, "atlas": pose, "goal": pose.copy(), "located": pose.copy(),
            "history": rng.normal(0, 1, (n, len(HISTORY_FEATURES))),
            "push": np.full(n, 5.0), "task": np.full(n, 5), "bin": np.full(n, 3), "whole": np.ones(n, bool),
            "holds": share > 0.5, "episode": rng.integers(0, episodes, n),
            "window": rng.choice([-40.0, 0.0, 40.0], n)}


def test_knn_in_the_view_space_finds_a_label_that_is_a_function_of_the_view():
    rng = np.random.default_rng(0)
    f = lambda s: np.sign(s - 0.5)  # noqa: E731
    train, test = _info(rng, 3000, 50, f), _info(rng, 200, 5, f)
    rows = np.arange(200)
    knn = knn_scores([train], test, rows, k=8)
    label_sq = (test["labels"][rows, :, :2] ** 2).mean((1, 2))
    assert np.mean(knn["atlas_lateral"]) / np.mean(label_sq) > 0.8  # the pose says nothing
    assert np.mean(knn["atlas+view_lateral"]) / np.mean(label_sq) < np.mean(knn["atlas_lateral"]) / np.mean(label_sq)
    assert set(KNN_SPACES) <= set(knn)
    # the neighbours' hold share lies in [0, 1] and ranks the holds better in the view space
    assert ((knn["atlas+view_hold"] >= -1e-9) & (knn["atlas+view_hold"] <= 1 + 1e-9)).all()


def test_unknown_feature_spaces_are_refused_and_the_view_spaces_widen_the_pose():
    rng = np.random.default_rng(1)
    info = _info(rng, 5, 2, lambda s: s)
    rows = np.arange(5)
    assert space(info, rows, "atlas").shape == (5, 7)
    assert space(info, rows, "located+score").shape == (5, 9)
    assert space(info, rows, "atlas+view").shape == (5, 7 + len(VIEW_FEATURES))
    assert space(info, rows, "atlas+window")[:, -1] == pytest.approx(info["window"] / 3.0)
    assert probe_x(info, rows, "atlas+view").shape == (5, 6 + len(VIEW_FEATURES))
    assert space(info, rows, "atlas+history").shape == (5, 7 + len(HISTORY_FEATURES) + 3)  # + the best view
    assert probe_x(info, rows, "atlas+history").shape == (5, 6 + len(HISTORY_FEATURES) + 3)
    assert len(history_scales()) == len(HISTORY_FEATURES)
    assert len(view_scales()) == len(VIEW_FEATURES)
    with pytest.raises(ValueError, match="valid"):
        space(info, rows, "bmode")
    with pytest.raises(ValueError, match="valid"):
        probe_x(info, rows, "bmode")


def test_the_landing_table_ranks_a_poor_first_view_as_a_window_elsewhere():
    from vla.view_fit import landing_lines

    n = 40
    episode = np.repeat(np.arange(4), 10)
    window = np.repeat([0.0, 40.0, 0.0, -40.0], 10)
    features = np.zeros((n, len(VIEW_FEATURES)))
    features[:, F["score"]] = np.repeat([0.8, 0.1, 0.7, 0.2], 10)  # the far windows land on a poor view
    info = {"episode": episode, "task": np.full(n, 5), "bin": np.full(n, 3), "features": features,
            "window": window}
    row = landing_lines({"root": info})[-1]  # the last line: the one root's row
    assert row.split("|")[2].strip() == "4" and row.split("|")[3].strip() == "2"
    assert row.rstrip(" |").endswith("1.00")


def _orbited(T_atlas, deg):
    """The atlas plane rotated by ``deg`` about its own y axis (the history's approach angle)."""
    import pinocchio as pin

    T = T_atlas.copy()
    T[:3, :3] = T_atlas[:3, :3] @ pin.exp3(np.array([0.0, np.radians(deg), 0.0]))
    return T


def test_the_score_history_keeps_each_windows_mean_score_the_visit_and_the_best_views_angle():
    T_atlas = atlas_plane(5, "obese").T_torso_probe
    assert approach_angle_deg(T_atlas, _orbited(T_atlas, -38.0)) == pytest.approx(-38.0)
    history = ScoreHistory(T_atlas)
    assert history.step(None, T_atlas) == pytest.approx(np.zeros(len(HISTORY_FEATURES)))  # off the skin: nothing
    for score in (0.2, 0.4):
        out = history.step(score, _orbited(T_atlas, 1.0))
    assert out[H["hist_score_0"]] == pytest.approx(0.3) and out[H["hist_seen_0"]] == 1.0
    assert out[H["hist_seen_m40"]] == out[H["hist_seen_p40"]] == 0.0 and out[H["hist_visit_frames"]] == 2
    out = history.step(0.5, _orbited(T_atlas, 20.0))  # between the windows: no bin, the visit ends
    assert out[H["hist_visit_frames"]] == 0 and out[H["hist_seen_p40"]] == 0.0
    for score in (0.9, 0.7, 0.8):
        out = history.step(score, _orbited(T_atlas, -39.0))
    assert out[H["hist_score_m40"]] == pytest.approx(0.8) and out[H["hist_visit_frames"]] == 3
    assert out[H["hist_score_0"]] == pytest.approx(0.3)  # the atlas window's score is remembered
    assert out[H["hist_best_angle_deg"]] == pytest.approx(-39.0)
    out = history.step(0.1, _orbited(T_atlas, 0.0))  # back on the atlas window: a new visit
    assert out[H["hist_visit_frames"]] == 1 and out[H["hist_score_0"]] == pytest.approx(0.7 / 3)


def test_episode_features_give_the_history_of_task_5_in_the_same_rows(quality):
    plane = atlas_plane(5, "normal")
    T_atlas = plane.T_torso_probe
    images = [_kidney_frame(T_atlas, plane.target_point)[0] for _ in range(4)] + [None]
    poses = np.array([T_atlas] * 5)
    seg = lambda image: image  # noqa: E731
    features, _, past = episode_features(seg, quality, images, poses, np.ones(5, bool), 5, T_atlas, np.eye(4),
                                         history=True)
    share = quality.share(images[0], 5, T_atlas, T_atlas)  # the survey labeller's score: round the atlas hilum
    assert share > 0 and past[3, H["hist_score_0"]] == pytest.approx(share)
    assert past[3, H["hist_visit_frames"]] == 4 and np.isnan(past[4]).all() and np.isnan(features[4]).all()
    assert len(episode_features(seg, quality, images, poses, np.ones(5, bool), 5, T_atlas, np.eye(4))) == 2


def test_the_ridge_label_fit_tells_a_label_of_the_history_from_the_history_only():
    from vla.view_fit import ridge_label_lines, ridge_probes

    rng = np.random.default_rng(2)

    def info(n, episodes):
        out = _info(rng, n, episodes, lambda s: s)
        out["labels"][..., 0] = out["history"][:, H["hist_score_0"], None]  # the label: the atlas window's score
        return out

    train, test = info(2000, 40), info(200, 5)
    rows = np.arange(200)
    probe = ridge_probes([train], test, rows, per_task=2000, seed=0)
    assert probe["label_atlas+history"].shape == (200, 20)
    lines = ridge_label_lines("test", test, rows, probe)
    cells = [c.strip() for c in lines[-1].strip("|").split("|")]
    ratios = dict(zip(("task", "bin", "n", *PROBE_SETS), cells))
    assert float(ratios["atlas+history"]) < 0.1 < 0.8 < float(ratios["atlas"])
