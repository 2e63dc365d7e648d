"""The DAgger label-fit diagnostic (vla/label_fit.py, scripts/dagger_label_fit.py): state bins, the slide-following
measure, per-frame errors consistent with the held-out scores, and the learnability test on the real labeller."""

import numpy as np
import pinocchio as pin
import pytest
import torch

from controllers.scanners import keys as K
from controllers.scanners.labeller import MarkovLabeller
from twin.spec import FORCE, STATE, pose_exp
from vla.config import get_config
from vla.heldout import fixed_batches, heldout_metrics
from vla.label_fit import (BINS, direction_error_deg, frame_errors, goal_error_mm, knn_errors, lateral_follow,
                           pose_features, poses_in, probe_poses, ridge_fit, ridge_predict, state_bins)
from vla.model import VLAModel
from vla.normalize import compute_stats


def test_state_bins_follow_the_labellers_contact_branch_and_its_goal_error():
    pose = np.zeros((4, 6))
    pose[1, 0] = 0.003  # 3 mm lateral
    pose[2, 3] = 0.2  # 0.2 rad: 6 mm by the labeller's weighting
    pose[3, :2] = (0.02, 0.01)  # 22.4 mm
    error = goal_error_mm(pose)
    assert error == pytest.approx([0.0, 3.0, 6.0, 1e3 * np.hypot(0.02, 0.01)])
    bins = state_bins([5.0, 5.0, 5.0, 5.0], error)
    assert [BINS[b] for b in bins] == ["near", "near", "closing", "drifted"]
    assert BINS[state_bins([0.5], [100.0])[0]] == "approach"  # off the skin whatever the error


def test_lateral_follow_is_the_share_of_the_labels_slide_made_in_its_direction():
    label = np.zeros((4, 10, 6))
    label[:3, :, 0] = 0.0008  # 8 mm over the chunk along x
    predicted = np.zeros_like(label)
    predicted[0] = label[0]  # follows it
    predicted[1, :, 0] = -0.0004  # half as far, backwards
    predicted[2, :, 1] = 0.0008  # sideways
    predicted[3, :, 1] = 0.0005  # the label holds
    valid = np.ones((4, 10), bool)
    out = lateral_follow(predicted, label, valid)
    assert out["follow"][:3] == pytest.approx([1.0, -0.5, 0.0], abs=1e-9)
    assert out["cos"][:3] == pytest.approx([1.0, -1.0, 0.0], abs=1e-9)
    assert np.isnan(out["follow"][3]) and out["pred_mm"][3] == pytest.approx(5.0)
    valid[0, 5:] = False  # padded steps count for neither
    assert lateral_follow(predicted, label, valid)["label_mm"][0] == pytest.approx(4.0)


def test_frame_errors_average_to_the_held_out_scores(synthetic):
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla-tiny"), compute_stats(synthetic))
    batches = fixed_batches(synthetic, range(12), batch_size=4, seed=5)
    per_frame = frame_errors(model, batches)
    steps = np.concatenate([(~b["action_is_pad"]).sum(1).numpy() for b in batches]).astype(float)
    pooled = heldout_metrics(model, batches)
    assert np.sum(per_frame["flow"] * steps) / steps.sum() == pytest.approx(pooled["action"], rel=1e-5)
    assert np.sum(per_frame["chunk"] * steps) / steps.sum() == pytest.approx(pooled["chunk_mse"], rel=1e-5)
    assert np.sum(per_frame["label_sq"] * steps) / steps.sum() == pytest.approx(pooled["label_var"], rel=1e-5)
    parts = sum(per_frame[f"chunk_{p}"] * n for p, n in (("lateral", 2), ("depth", 1), ("rotation", 3))) / 6
    assert parts == pytest.approx(per_frame["chunk"], rel=1e-5)
    assert frame_errors(model, batches)["chunk"] == pytest.approx(per_frame["chunk"])  # fixed noise: repeatable


def test_knn_errors_take_neighbours_of_the_same_group_only():
    x = np.array([[0.0], [1.0], [10.0], [11.0]])
    y = np.array([[1.0], [1.0], [5.0], [5.0]])
    group = np.array([0, 0, 1, 1])
    out = knn_errors(x, y, group, np.array([[10.5], [0.5]]), np.array([[1.0], [1.0]]), np.array([0, 0]), k=2)
    assert out[:, 0] == pytest.approx([0.0, 0.0])  # the nearer frames of group 1 are not its neighbours
    assert np.isnan(knn_errors(x, y, group, x[:1], y[:1], np.array([2]), k=2)).all()  # no frames of group 2


def _on_skin_frames(rng, T_base_torso, T_atlas, offset_m, n):
    """States around the atlas plane on the skin and the labeller's first-step label for a subject whose plane
    is the atlas moved ``offset_m`` in the plane (x, y)."""
    T_goal = T_atlas.copy()
    T_goal[:3, 3] += T_atlas[:3, :3] @ np.array([*offset_m, 0.0])
    labeller = MarkovLabeller(horizon=1)  # the first step alone: what a frame records as its action
    states, labels = np.zeros((n, 12), np.float32), np.zeros((n, 2))
    for i in range(n):
        xi = np.r_[rng.uniform(-0.04, 0.04, 2), 0.0, rng.normal(0, 0.05, 3)]
        T = T_base_torso @ T_atlas @ pose_exp(xi)
        states[i, 6:9], states[i, 9:12] = T[:3, 3], pin.log3(T[:3, :3])
        obs = {STATE: states[i], FORCE: np.array([0, 0, -5.0, 0, 0, 0], np.float32), K.T_BASE_TORSO: T_base_torso,
               K.ATLAS_PLANE: T_atlas, K.TEACHER_TARGET: T_goal, K.PLANE_QUALITY: {"ok": False}}
        labels[i] = labeller.label(obs)[0, :2] * 1e3
    return states, labels, T_base_torso @ T_goal


def test_the_labellers_slide_is_predicted_from_the_goal_frame_pose_not_the_atlas_frame_pose():
    rng = np.random.default_rng(0)
    T_base_torso, T_atlas = np.eye(4), np.eye(4)
    T_base_torso[:3, 3] = (0.1, -0.5, -0.2)
    T_atlas[:3, :3] = pin.exp3(np.array([2.6, 0.3, -0.2]))
    T_atlas[:3, 3] = (0.05, 0.02, 0.1)
    features = {"goal": [], "atlas": []}
    labels = []
    # each subject's plane lies up to 25 mm off the atlas, as the pool's do; the held-out one 20 mm off
    offsets = [*rng.uniform(-0.025, 0.025, (5, 2)), np.array([0.012, -0.016])]
    for offset in offsets:
        states, y, T_base_goal = _on_skin_frames(rng, T_base_torso, T_atlas, offset, 160)
        T_probe = probe_poses(states)
        push = np.full(len(states), 5.0)
        features["goal"].append(pose_features(poses_in(T_probe, T_base_goal), push))
        features["atlas"].append(pose_features(poses_in(T_probe, T_base_torso @ T_atlas), push))
        labels.append(y)
    train_y, test_y = np.concatenate(labels[:-1]), labels[-1]
    group = lambda a: np.zeros(len(a), int)  # noqa: E731
    variance = np.mean((test_y - train_y.mean(0)) ** 2)
    errors = {}
    for space, parts in features.items():
        train_x, test_x = np.concatenate(parts[:-1]), parts[-1]
        errors[space] = np.mean(knn_errors(train_x, train_y, group(train_x), test_x, test_y, group(test_x), k=8))
    assert errors["goal"] < 0.05 * variance  # the label is (nearly) a function of the pose in the goal frame
    # and not of the pose in the atlas frame: it needs the subject's plane (measured: 0.7 % and 40 % of the variance)
    assert errors["atlas"] > 0.25 * variance and errors["atlas"] > 20 * errors["goal"]


def test_ridge_recovers_a_linear_map_and_directions_are_measured_in_degrees():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(300, 3))
    y = x @ np.array([[1.0, 0.0], [0.0, 2.0], [0.5, -1.0]]) + 3.0
    fitted = ridge_fit(x, y, np.arange(300) % 5, alphas=(1e-6, 1.0))
    assert ridge_predict(fitted, x[:5]) == pytest.approx(y[:5], abs=1e-3)
    assert direction_error_deg(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([[1.0, 0.0], [1.0, 0.0]])) == \
        pytest.approx([0.0, 90.0])


def test_the_script_samples_whole_chunks_per_cell_and_reads_what_a_run_trained_on(tmp_path, load_script):
    script = load_script("dagger_label_fit")
    info = {"bin": np.array([0, 0, 1, 1, 3, 3, 3]), "task": np.array([1, 5, 1, 1, 5, 5, 5]),
            "whole": np.array([True, True, True, False, True, True, True])}
    picked = script.sample_cells(info, per_cell=2, seed=0)
    assert 3 not in picked and len(picked) == 5  # the padded chunk is never picked; two of the three drifted
    run = tmp_path / "train-2"
    (run / "checkpoints" / "00001500").mkdir(parents=True)
    (run / "run.json").write_text('{"data": ["data/demos-pool", "runs/recipe/round-2"]}')
    assert script.trained_roots(str(run / "checkpoints" / "00001500")) == ["data/demos-pool", "runs/recipe/round-2"]
    assert script.trained_roots(str(tmp_path / "elsewhere")) == []
    with pytest.raises(SystemExit):
        script.parse(["--data", "d", "--encoders", "e", "--models", "no-equals-sign", "--out", "o"])
