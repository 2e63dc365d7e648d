"""Linear probe: do a checkpoint's frozen camera tokens carry the torso's shift along the bed? (issue 32, item 3)

For each subject and lying position (``twin.spec.LYING_POSITIONS``: nominal 0, higher +60 mm, lower -60 mm) the
first observation of an episode is rendered, its wrist and side images go through the checkpoint's frozen camera
encoder, and the tokens are mean-pooled per camera. A ridge regression fitted on training-pool subjects predicts the
shift [mm] on validation subjects it never saw (never a protocol subject). Printed: the held-out RMSE [mm], R² and
the accuracy of the nearest of the three shifts, per camera and both, against predicting 0 (RMSE 49 mm).

    python scripts/probe_torso_shift.py checkpoints/forceu-vla+pool-dagger --train 0-9,20-49 --test 10-19,160-179
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def first_observations(subjects, task: int = 1, direction: int = 0):
    """(subject, shift [mm], wrist image, side image) of each subject's first frame, lying in each position."""
    from scenarios.runner.episode import EpisodeSpec, run_episode
    from scenarios.policies.registry import make_policy
    from twin import spec
    from twin.world import process_world

    expert, rows = make_policy("expert"), []
    for subject in subjects:
        for lying, shift_m in spec.LYING_POSITIONS.items():
            episode = EpisodeSpec(task=task, subject=subject, seed=subject, start_direction=direction,
                                  lying_position=lying, max_duration_s=0.07)
            frame = run_episode(expert, episode, controller="position", record=True, world=process_world()).frames[0]
            rows.append((subject, 1000.0 * shift_m, frame[spec.WRIST_IMAGE], frame[spec.SIDE_IMAGE]))
    return rows


def pooled_tokens(checkpoint: str, rows) -> dict[str, np.ndarray]:
    """Mean-pooled frozen camera tokens (n, d) of the wrist and side images."""
    import torch

    from vla.checkpoint import load_model

    model = load_model(checkpoint)
    batch = {"wrist_image": torch.from_numpy(np.stack([r[2] for r in rows])),
             "side_image": torch.from_numpy(np.stack([r[3] for r in rows]))}
    with torch.no_grad():
        tokens = model.camera_tokens(batch)  # (2n, T, d): the wrist images, then the side images
    n = len(rows)
    return {"wrist": tokens[:n].mean(1).numpy(), "side": tokens[n:].mean(1).numpy()}


def ridge_probe(x_train, y_train, x_test, y_test, alphas=(0.1, 1.0, 10.0, 100.0, 1000.0)):
    """Held-out RMSE [mm], R² and nearest-shift accuracy of a ridge regression on standardised features, its
    alpha chosen by 5-fold cross-validation over the training rows in subject blocks."""
    mu, sd = x_train.mean(0), x_train.std(0) + 1e-6
    a, b = (x_train - mu) / sd, (x_test - mu) / sd

    def fit(x, y, alpha):
        xb = np.hstack([x, np.ones((len(x), 1))])
        reg = alpha * np.eye(xb.shape[1])
        reg[-1, -1] = 0.0
        return np.linalg.solve(xb.T @ xb + reg, xb.T @ y)

    def predict(w, x):
        return np.hstack([x, np.ones((len(x), 1))]) @ w

    folds = np.arange(len(a)) // 3 % 5  # three rows (lying positions) per subject: folds by subject
    cv = {alpha: np.mean([np.mean((predict(fit(a[folds != f], y_train[folds != f], alpha), a[folds == f])
                                   - y_train[folds == f]) ** 2) for f in range(5)]) for alpha in alphas}
    alpha = min(cv, key=cv.get)
    pred = predict(fit(a, y_train, alpha), b)
    shifts = np.array([-60.0, 0.0, 60.0])
    nearest = shifts[np.argmin(np.abs(pred[:, None] - shifts[None]), axis=1)]
    rmse = float(np.sqrt(np.mean((pred - y_test) ** 2)))
    return {"alpha": alpha, "rmse_mm": round(rmse, 1),
            "r2": round(1.0 - rmse ** 2 / float(np.mean((y_test - y_test.mean()) ** 2)), 3),
            "nearest_accuracy": round(float(np.mean(nearest == y_test)), 3)}


def main(argv=None) -> int:
    from scenarios.dataset.validation import VALIDATION_SUBJECTS
    from scenarios.protocol import held_out_subject_ids
    from scenarios.protocol.collection import parse_index_list

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--train", default="0-9,20-39", help="training-pool subjects to fit on")
    parser.add_argument("--test", default="10-19", help="validation subjects to score on")
    args = parser.parse_args(argv)
    train, test = parse_index_list(args.train, what="subject"), parse_index_list(args.test, what="subject")
    reserved = sorted((set(train) | set(test)) & held_out_subject_ids())
    if reserved or set(train) & set(VALIDATION_SUBJECTS) or not set(test) <= set(VALIDATION_SUBJECTS):
        print(f"probe_torso_shift: error: fit on training subjects and score on validation subjects only "
              f"(protocol subjects {reserved} are never used)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows_train, rows_test = first_observations(train), first_observations(test)
    t1 = time.perf_counter()
    tok_train, tok_test = pooled_tokens(args.checkpoint, rows_train), pooled_tokens(args.checkpoint, rows_test)
    y_train, y_test = np.array([r[1] for r in rows_train]), np.array([r[1] for r in rows_test])
    result = {"checkpoint": args.checkpoint, "train_subjects": args.train, "test_subjects": args.test,
              "rows": [len(rows_train), len(rows_test)], "render_s": round(t1 - t0, 1),
              "baseline_rmse_mm": round(float(np.sqrt(np.mean(y_test ** 2))), 1)}
    for name, (xa, xb) in {"wrist": (tok_train["wrist"], tok_test["wrist"]),
                           "side": (tok_train["side"], tok_test["side"]),
                           "both": (np.hstack([tok_train["wrist"], tok_train["side"]]),
                                    np.hstack([tok_test["wrist"], tok_test["side"]]))}.items():
        result[name] = ridge_probe(xa, y_train, xb, y_test)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
