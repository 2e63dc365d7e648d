"""Does a policy fit its DAgger labels, and could it? Per-frame offline diagnostics (issue 32).

A diagnostic, **not** the closed-loop target. Two questions about the labelled frames of demonstrations and
DAgger rounds:

1. *Is the label fit?* :func:`frame_errors` scores a model frame by frame on fixed noise: the flow-matching loss,
   the error of a sampled chunk (10 Euler steps) against the labelled chunk (both in normalised action units),
   and in millimetres how much of the label's lateral slide the sampled chunk makes in the label's direction
   (``follow``: 1 follows it, 0 stays put, < 0 moves away).
2. *Is the label a function of what the policy observes?* :func:`knn_errors` predicts each test frame's label
   from the labels of its nearest training frames (other episodes) in a feature space: with the probe's pose in
   the labeller's goal frame (privileged truth) the Markov labeller's label is nearly determined; with the pose
   in the task's atlas frame (what the state, the side camera and the prompt let a policy know) it is
   determined only where the subject's own plane does not matter.

Frames are put into :data:`BINS` by the labeller's own error measure (:func:`goal_error_mm`): ``approach`` off
the skin (probe-axis push below ``twin.spec.CONTACT_FORCE_N``, the labeller's branch), and on the skin ``near``
(< :data:`NEAR_MM`), ``closing`` and ``drifted`` (≥ :data:`DRIFT_MM`).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch

from twin.spec import CONTACT_FORCE_N, LYING_POSITIONS, pose_log

NEAR_MM = 5.0  # on the skin within this of the labeller's goal: "near"
DRIFT_MM = 20.0  # on the skin this far or farther: "drifted"
ROT_MM_PER_RAD = 30.0  # the labeller's weighting of orientation error (MarkovLabeller.ROT_WEIGHT_M_PER_RAD)
BINS = ("approach", "near", "closing", "drifted")
SLIDE_MM = 0.5  # a label chunk sliding less than this laterally is a hold: no direction to follow
COMPONENTS = {"lateral": slice(0, 2), "depth": slice(2, 3), "rotation": slice(3, 6)}  # of an increment


def probe_poses(state: np.ndarray) -> np.ndarray:
    """(n, 4, 4) T_base_probe of ``observation.state`` rows (position [m] and rotation vector at 6:12)."""
    import pinocchio as pin

    state = np.asarray(state, float)
    out = np.tile(np.eye(4), (len(state), 1, 1))
    for i, s in enumerate(state):
        out[i, :3, :3], out[i, :3, 3] = pin.exp3(s[9:12]), s[6:9]
    return out


def torso_in_base(lying_position: str) -> np.ndarray:
    """T_base_torso of a lying position (the torso frame is a translation of the world's; twin.world)."""
    from twin.world import BED_TOP_M, T_WORLD_BASE

    T = np.eye(4)
    T[:3, 3] = (LYING_POSITIONS[lying_position], 0.0, BED_TOP_M)
    return np.linalg.inv(T_WORLD_BASE) @ T


def poses_in(T_base_probe: np.ndarray, T_base_frame: np.ndarray) -> np.ndarray:
    """(n, 6) ``log(T_base_frame⁻¹ T_base_probe)``: the probe in a frame (translation [m], rotation [rad])."""
    inv = np.linalg.inv(T_base_frame)
    return np.stack([pose_log(inv @ T) for T in T_base_probe]) if len(T_base_probe) else np.zeros((0, 6))


def goal_error_mm(pose: np.ndarray) -> np.ndarray:
    """The labeller's error of probe poses in its goal frame: lateral (x, y) [mm] + 30 mm/rad × angle."""
    pose = np.asarray(pose, float)
    return 1e3 * (np.linalg.norm(pose[:, :2], axis=1) + ROT_MM_PER_RAD * 1e-3 * np.linalg.norm(pose[:, 3:], axis=1))


def state_bins(push_n: np.ndarray, error_mm: np.ndarray) -> np.ndarray:
    """Index into :data:`BINS` per frame from the probe-axis push [N] and :func:`goal_error_mm`."""
    push_n, error_mm = np.asarray(push_n, float), np.asarray(error_mm, float)
    on_skin = np.where(error_mm < NEAR_MM, 1, np.where(error_mm < DRIFT_MM, 2, 3))
    return np.where(push_n < CONTACT_FORCE_N, 0, on_skin)


def lateral_follow(predicted: np.ndarray, label: np.ndarray, valid: np.ndarray) -> dict[str, np.ndarray]:
    """How far raw chunks slide laterally and how much of the label's slide they make.

    Args:
        predicted, label: (n, H, 6) raw increments (probe frame; translation [m] first).
        valid: (n, H) the label's valid steps.

    Returns:
        ``label_mm`` and ``pred_mm`` (lateral length of the summed x, y increments [mm]), ``follow`` (the
        predicted slide projected on the label's direction ÷ the label's length; NaN where the label holds,
        under :data:`SLIDE_MM`) and ``cos`` (the cosine between the two slides; NaN likewise).
    """
    w = np.asarray(valid, float)[..., None]
    lab = (np.asarray(label, float)[..., :2] * w).sum(1) * 1e3
    pred = (np.asarray(predicted, float)[..., :2] * w).sum(1) * 1e3
    label_mm, pred_mm = np.linalg.norm(lab, axis=1), np.linalg.norm(pred, axis=1)
    slides = label_mm >= SLIDE_MM
    safe = np.where(slides, label_mm, 1.0)
    along = (pred * lab).sum(1) / safe
    follow = np.where(slides, along / safe, np.nan)
    cos = np.where(slides, along / np.maximum(pred_mm, 1e-9), np.nan)
    return {"label_mm": label_mm, "pred_mm": pred_mm, "follow": follow, "cos": cos}


@torch.no_grad()
def frame_errors(model, batches: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per-frame errors of ``model`` on ``batches`` from :func:`vla.heldout.fixed_batches` (fixed noise and flow
    times, so every model is scored on the same draw).

    Returns:
        Arrays over the frames in batch order: ``flow`` (flow-matching loss), ``chunk`` (sampled chunk against
        the label) and ``label_sq`` (the label's mean square: what predicting the per-stage mean scores), all in
        normalised units and over valid steps, the last two also per :data:`COMPONENTS` (``chunk_lateral``,
        ``label_sq_depth``, ...); and :func:`lateral_follow`'s ``label_mm``, ``pred_mm``,
        ``follow``, ``cos`` of the raw sampled chunk.
    """
    was_training = model.training
    model.eval()
    parts: dict[str, list[np.ndarray]] = {}
    try:
        for batch in batches:
            batch = dict(batch)
            noise, time, sample_noise = (batch.pop(k) for k in ("noise", "time", "sample_noise"))
            valid = (~batch["action_is_pad"]).float()
            labels = model.normalizer.normalize_actions(batch["actions"], batch["force"])
            cache = model.encode_prefix(batch)
            t = time[:, None, None]
            v = model.velocity(cache, t * noise + (1.0 - t) * labels, time).float()
            steps = valid.sum(1).clamp_min(1.0)
            chunk = model.sample_actions(batch, noise=sample_noise, prefix=lambda _b: cache)
            predicted = model.normalizer.normalize_actions(chunk, batch["force"])
            rows = {"flow": ((v - (noise - labels)).pow(2).mean(-1) * valid).sum(1) / steps}
            for part, dims in (("", slice(None)), *COMPONENTS.items()):
                suffix = f"_{part}" if part else ""
                rows["chunk" + suffix] = ((predicted - labels)[..., dims].pow(2).mean(-1) * valid).sum(1) / steps
                rows["label_sq" + suffix] = (labels[..., dims].pow(2).mean(-1) * valid).sum(1) / steps
            rows = {k: r.numpy() for k, r in rows.items()}
            rows.update(lateral_follow(chunk.numpy(), batch["actions"].numpy(), valid.numpy()))
            for key, value in rows.items():
                parts.setdefault(key, []).append(np.asarray(value, float))
    finally:
        model.train(was_training)
    return {k: np.concatenate(v) for k, v in parts.items()}


def knn_errors(train_x: np.ndarray, train_y: np.ndarray, train_group: np.ndarray, test_x: np.ndarray,
               test_y: np.ndarray, test_group: np.ndarray, k: int = 8) -> np.ndarray:
    """Per test frame and label component, the square of (label − mean label of its ``k`` nearest training
    frames); neighbours only from the same group (e.g. task and contact), NaN where the group has fewer than
    ``k`` training frames.

    Args:
        train_x, test_x: (n, d) features, already scaled (Euclidean distance).
        train_y, test_y: (n, ...) labels (e.g. chunks (n, H, 6)).
        train_group, test_group: (n,) integer groups.

    Returns:
        (n_test, ...) squared errors, the labels' shape.
    """
    from scipy.spatial import cKDTree

    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    out = np.full(np.shape(test_y), np.nan)
    for g in np.unique(test_group):
        pool = np.flatnonzero(train_group == g)
        mine = np.flatnonzero(test_group == g)
        if len(pool) < k:
            continue
        _, idx = cKDTree(train_x[pool]).query(test_x[mine], k=k)
        idx = np.asarray(idx).reshape(len(mine), k)
        guess = train_y[pool][idx].mean(1)
        out[mine] = (test_y[mine] - guess) ** 2
    return out


def pose_features(pose: np.ndarray, push_n: np.ndarray, mm_scale: float = 5.0, deg_scale: float = 3.0,
                  n_scale: float = 1.0) -> np.ndarray:
    """(n, 7) kNN features: a frame pose's translation in units of ``mm_scale`` mm, its rotation vector in units
    of ``deg_scale`` degrees, and the probe-axis push in units of ``n_scale`` N."""
    pose = np.asarray(pose, float)
    return np.column_stack([pose[:, :3] * 1e3 / mm_scale, np.degrees(pose[:, 3:]) / deg_scale,
                            np.asarray(push_n, float) / n_scale])


def ridge_fit(x: np.ndarray, y: np.ndarray, folds: np.ndarray,
              alphas: Sequence[float] = (0.1, 1.0, 10.0, 100.0, 1000.0)) -> dict[str, Any]:
    """A ridge regression on standardised features, its alpha chosen by cross-validation over ``folds`` (e.g.
    episodes modulo 5, so no episode is in its own validation fold). Returns what :func:`ridge_predict` needs."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    mu, sd = x.mean(0), x.std(0) + 1e-6

    def fit(a, b, alpha):
        a = np.hstack([(a - mu) / sd, np.ones((len(a), 1))])
        reg = alpha * np.eye(a.shape[1])
        reg[-1, -1] = 0.0  # the intercept is not shrunk
        return np.linalg.solve(a.T @ a + reg, a.T @ b)

    def predict(w, a):
        return np.hstack([(a - mu) / sd, np.ones((len(a), 1))]) @ w

    cv = {}
    for alpha in alphas:
        errors = [np.mean((predict(fit(x[folds != f], y[folds != f], alpha), x[folds == f]) - y[folds == f]) ** 2)
                  for f in np.unique(folds) if (folds != f).any()]
        cv[alpha] = float(np.mean(errors)) if errors else 0.0
    alpha = min(cv, key=cv.get)
    return {"mu": mu, "sd": sd, "w": fit(x, y, alpha), "alpha": alpha}


def ridge_predict(fitted: dict[str, Any], x: np.ndarray) -> np.ndarray:
    """Predictions of a :func:`ridge_fit` model."""
    x = (np.asarray(x, float) - fitted["mu"]) / fitted["sd"]
    return np.hstack([x, np.ones((len(x), 1))]) @ fitted["w"]


def direction_error_deg(predicted_xy: np.ndarray, true_xy: np.ndarray) -> np.ndarray:
    """Angle between predicted and true lateral vectors [deg] (NaN where either is shorter than 1e-9)."""
    p, t = np.asarray(predicted_xy, float), np.asarray(true_xy, float)
    norm = np.linalg.norm(p, axis=1) * np.linalg.norm(t, axis=1)
    cos = np.where(norm > 1e-9, (p * t).sum(1) / np.maximum(norm, 1e-300), np.nan)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def auc(scores: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` for the boolean ``positive`` (ties count half; NaN without both
    classes): the chance that a positive frame scores above a negative one."""
    from scipy.stats import rankdata

    scores, positive = np.asarray(scores, float), np.asarray(positive, bool)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if not n_pos or not n_neg:
        return float("nan")
    ranks = rankdata(scores)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))
