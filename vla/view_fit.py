"""The label fit with observable view features (issue 32; ``scripts/dagger_view_fit.py``): can the label be told
from what the learned perception computes, on other episodes and other subjects? A diagnostic.

Input per root: the annotations of ``scripts/dagger_label_fit.py``'s ``load_root`` (task, bin, push, the pose in
the goal and atlas frames, the label's hold, episode) with ``features``, ``located`` and ``history`` of
``vla.view_features`` (NaN on frames not featured) and ``labels`` (the normalised chunks). ``atlas+history`` is
the atlas pose with task 5's score history (``vla.view_features.ScoreHistory``) and the best view's position in the
probe frame: what a policy would need to follow the surveying labeller (``controllers.survey_labeller``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from vla.label_fit import BINS, COMPONENTS, auc, direction_error_deg, knn_errors, pose_features, ridge_fit, \
    ridge_predict

GROUPS = ("tasks 1-4", "task 5")
KNN_SPACES = ("goal", "atlas", "located", "located+score", "atlas+view", "atlas+history", "atlas+window")
WINDOW_DEG = 3.0  # the unit of the goal's approach angle in a neighbour search (pose_features' rotation unit)
PROBE_SETS = ("atlas", "atlas+view", "located", "atlas+history", "atlas+window")
BEST_POSITION = ("best_x_mm", "best_y_mm", "best_z_mm")  # the best view's position, beside the history


def space(info: dict, rows: np.ndarray, name: str) -> np.ndarray:
    """Nearest-neighbour features of ``rows`` in one of :data:`KNN_SPACES`: a pose (``vla.label_fit.pose_features``)
    in the goal, atlas or located frame, the located one with the view score and its drop below the best so far,
    the atlas one with every view feature (``vla.view_features.view_scales``' units), the atlas one with task 5's
    score history and the best view's position (``history``), or the atlas one with the goal's rotation about the
    atlas plane's normal (``window``, privileged: task 5's acoustic window)."""
    from vla.view_features import VIEW_FEATURES, history_scales, view_scales

    if name not in KNN_SPACES:
        raise ValueError(f"unknown feature space {name!r}; valid: {', '.join(KNN_SPACES)}")
    frame = name.split("+")[0]
    x = pose_features(info[frame][rows], info["push"][rows])
    if name == "located+score":
        cols = [VIEW_FEATURES.index("score"), VIEW_FEATURES.index("score_below_best")]
        x = np.hstack([x, info["features"][rows][:, cols] / view_scales()[cols]])
    elif name == "atlas+view":
        x = np.hstack([x, info["features"][rows] / view_scales()])
    elif name == "atlas+history":
        cols = [VIEW_FEATURES.index(c) for c in BEST_POSITION]
        best = info["features"][rows][:, cols] / view_scales()[cols]
        x = np.hstack([x, info["history"][rows] / history_scales(), best])
    elif name == "atlas+window":
        x = np.hstack([x, info["window"][rows, None] / WINDOW_DEG])
    return x


def probe_x(info: dict, rows: np.ndarray, name: str) -> np.ndarray:
    """Ridge features of ``rows`` in one of :data:`PROBE_SETS` (poses in mm and rad, view features raw, the
    privileged window angle in degrees)."""
    scale = np.array([1e3, 1e3, 1e3, 1.0, 1.0, 1.0])
    if name == "atlas":
        return info["atlas"][rows] * scale
    if name == "atlas+view":
        return np.hstack([info["atlas"][rows] * scale, info["features"][rows]])
    if name == "located":
        return info["located"][rows] * scale
    if name == "atlas+history":
        from vla.view_features import VIEW_FEATURES

        cols = [VIEW_FEATURES.index(c) for c in BEST_POSITION]
        return np.hstack([info["atlas"][rows] * scale, info["history"][rows], info["features"][rows][:, cols]])
    if name == "atlas+window":
        return np.hstack([info["atlas"][rows] * scale, info["window"][rows, None]])
    raise ValueError(f"unknown probe set {name!r}; valid: {', '.join(PROBE_SETS)}")


def featured(info: dict) -> np.ndarray:
    """Frames with a whole label chunk and view features (and the history, where the root has it)."""
    ok = info["whole"] & np.isfinite(info["features"]).all(1)
    return ok & np.isfinite(info["history"]).all(1) if "history" in info else ok


def knn_group(info: dict, rows: np.ndarray) -> np.ndarray:
    """The neighbour group: task and contact (as the label fit's)."""
    return info["task"][rows] * 2 + (info["bin"][rows] > 0)


def knn_scores(train: Sequence[dict], test: dict, rows: np.ndarray, k: int) -> dict[str, np.ndarray]:
    """Per :data:`KNN_SPACES` and test frame the squared label error of the k-neighbour mean, all components and
    lateral (``NAME`` and ``NAME_lateral``), and the neighbours' hold share (``NAME_hold``)."""
    picks = [np.flatnonzero(featured(i)) for i in train]
    y = np.concatenate([i["labels"][r] for i, r in zip(train, picks)])
    holds = np.concatenate([i["holds"][r] for i, r in zip(train, picks)]).astype(float)
    groups = np.concatenate([knn_group(i, r) for i, r in zip(train, picks)])
    out = {}
    for name in KNN_SPACES:
        x = np.concatenate([space(i, r, name) for i, r in zip(train, picks)])
        tx = space(test, rows, name)
        squared = knn_errors(x, y, groups, tx, test["labels"][rows], knn_group(test, rows), k)
        out[name] = squared.mean((1, 2))
        out[f"{name}_lateral"] = squared[..., COMPONENTS["lateral"]].mean((1, 2))
        # neighbours' hold share: the squared error of a 0/1 label is (1 - share)² or share²
        miss = knn_errors(x, holds[:, None], groups, tx, test["holds"][rows].astype(float)[:, None],
                          knn_group(test, rows), k)[:, 0]
        out[f"{name}_hold"] = np.where(test["holds"][rows], 1.0 - np.sqrt(miss), np.sqrt(miss))
    return out


def ridge_probes(train: Sequence[dict], test: dict, rows: np.ndarray, per_task: int, seed: int) -> dict:
    """Per task and :data:`PROBE_SETS`, ridge predictions of the goal-frame lateral position [mm] (``NAME``), of
    the label's hold (``hold_NAME``) and of its lateral chunk (``label_NAME``) on the test ``rows`` on the skin, fitted on at most ``per_task`` on-skin
    frames of ``train`` a task (episode folds)."""
    rng = np.random.default_rng(seed)
    lateral = COMPONENTS["lateral"]
    width = int(np.prod(test["labels"][rows[:1]][..., lateral].shape[1:]))
    out = {k: np.full((len(rows), 2), np.nan) for k in PROBE_SETS}
    out.update({f"hold_{k}": np.full(len(rows), np.nan) for k in PROBE_SETS})
    out.update({f"label_{k}": np.full((len(rows), width), np.nan) for k in PROBE_SETS})
    for task in np.unique(test["task"][rows]):
        parts = [(i, np.flatnonzero(featured(i) & (i["task"] == task) & (i["bin"] > 0))) for i in train]
        total = sum(len(r) for _, r in parts)
        mine = np.flatnonzero((test["task"][rows] == task) & (test["bin"][rows] > 0))
        if not total or not len(mine):
            continue
        keep = min(1.0, per_task / total)
        parts = [(i, np.sort(rng.choice(r, max(1, int(round(len(r) * keep))), replace=False)))
                 for i, r in parts if len(r)]
        y = np.concatenate([i["goal"][r][:, :2] * 1e3 for i, r in parts])
        folds = np.concatenate([i["episode"][r] % 5 for i, r in parts])
        holds = np.concatenate([i["holds"][r] for i, r in parts]).astype(float)[:, None]
        labels = np.concatenate([i["labels"][r][..., lateral].reshape(len(r), -1) for i, r in parts])
        for name in PROBE_SETS:
            x = np.concatenate([probe_x(i, r, name) for i, r in parts])
            tx = probe_x(test, rows[mine], name)
            out[name][mine] = ridge_predict(ridge_fit(x, y, folds), tx)
            out[f"hold_{name}"][mine] = ridge_predict(ridge_fit(x, holds, folds), tx)[:, 0]
            out[f"label_{name}"][mine] = ridge_predict(ridge_fit(x, labels, folds), tx)
    out["true"] = test["goal"][rows][:, :2] * 1e3
    return out


def _cells(info: dict, rows: np.ndarray):
    for g, gname in enumerate(GROUPS):
        for b, bname in enumerate(BINS):
            m = (info["bin"][rows] == b) & ((info["task"][rows] == 5) == bool(g))
            if m.any():
                yield gname, bname, m


def _ratio(err: np.ndarray, label: np.ndarray) -> str:
    ok = np.isfinite(err)
    return f"{np.mean(err[ok]) / np.mean(label[ok]):.2f}" if ok.any() and np.mean(label[ok]) > 1e-12 else "—"


def knn_lines(name: str, info: dict, rows: np.ndarray, knn: dict, sq: dict) -> list[str]:
    """The learnability table of one test root: kNN error ÷ the label's mean square per space."""
    lines = [f"#### {name}: kNN error ÷ the label's mean square (lateral, then all components)", "",
             "| task | bin | n | label sq: lateral / all | " + " | ".join(KNN_SPACES) + " |",
             "|" + "---|" * (4 + len(KNN_SPACES))]
    for gname, bname, m in _cells(info, rows):
        cells = [f"{_ratio(knn[f'{s}_lateral'][m], sq['lateral'][m])} / {_ratio(knn[s][m], sq['all'][m])}"
                 for s in KNN_SPACES]
        lines.append(f"| {gname} | {bname} | {int(m.sum())} | {np.mean(sq['lateral'][m]):.3f} / "
                     f"{np.mean(sq['all'][m]):.3f} | " + " | ".join(cells) + " |")
    return lines


def probe_lines(name: str, info: dict, rows: np.ndarray, probe: dict, knn: dict) -> list[str]:
    """The goal-position table (ridge RMSE, direction error, how far the located frame is from the goal frame)
    and the hold table (AUC of ridge and kNN hold scores) of one test root."""
    lines = ["", f"#### {name}: where the goal is (ridge, on-skin frames) [mm]", "",
             "| task | bin | n | distance (median) | located | located − goal (median) | RMSE: "
             + " / ".join(PROBE_SETS) + " | direction error [deg, median]: " + " / ".join(PROBE_SETS) + " |", "|" + "---|" * 8]
    for gname, bname, m in _cells(info, rows):
        if bname == "approach":
            continue
        true = probe["true"][m]
        rmse = [f"{np.sqrt(np.mean(np.sum((probe[s][m] - true) ** 2, 1))):.1f}" for s in PROBE_SETS]
        angle = [f"{np.nanmedian(direction_error_deg(probe[s][m], true)):.0f}" for s in PROBE_SETS]
        gap = np.linalg.norm((info["goal"][rows][m] - info["located"][rows][m])[:, :2], axis=1) * 1e3
        located = info["features"][rows][m][:, 5]
        lines.append(f"| {gname} | {bname} | {int(m.sum())} | {np.median(np.linalg.norm(true, axis=1)):.1f} | "
                     f"{np.mean(located):.0%} | {np.median(gap):.1f} | {' / '.join(rmse)} | {' / '.join(angle)} |")
    lines += ["", f"#### {name}: the hold, near and closing (AUC of the label's hold)", "",
              "| task | n | label holds | ridge: " + " / ".join(PROBE_SETS) + " | kNN: " + " / ".join(KNN_SPACES)
              + " |", "|" + "---|" * 5]
    for g, gname in enumerate(GROUPS):
        m = np.isin(info["bin"][rows], (1, 2)) & ((info["task"][rows] == 5) == bool(g))
        if not m.any():
            continue
        holds = info["holds"][rows][m]
        ridge = " / ".join(f"{auc(probe[f'hold_{s}'][m], holds):.2f}" for s in PROBE_SETS)
        near = " / ".join(f"{auc(knn[f'{s}_hold'][m], holds):.2f}" for s in KNN_SPACES)
        lines.append(f"| {gname} | {int(m.sum())} | {holds.mean():.0%} | {ridge} | {near} |")
    return lines


def ridge_label_lines(name: str, info: dict, rows: np.ndarray, probe: dict) -> list[str]:
    """The ridge label table of one test root: the on-skin lateral label's squared error ÷ its mean square."""
    labels = info["labels"][rows][..., COMPONENTS["lateral"]].reshape(len(rows), -1)
    sq = (labels ** 2).mean(1)
    lines = ["", f"#### {name}: ridge error of the lateral label ÷ its mean square (on-skin frames)", "",
             "| task | bin | n | " + " | ".join(PROBE_SETS) + " |", "|" + "---|" * (3 + len(PROBE_SETS))]
    for gname, bname, m in _cells(info, rows):
        if bname == "approach":
            continue
        cells = [_ratio(((probe[f"label_{s}"][m] - labels[m]) ** 2).mean(1), sq[m]) for s in PROBE_SETS]
        lines.append(f"| {gname} | {bname} | {int(m.sum())} | " + " | ".join(cells) + " |")
    return lines


def landing_lines(roots: dict[str, dict], first_frames: int = 10, far_deg: float = 20.0) -> list[str]:
    """Can the policy tell at landing that task 5's window is elsewhere? Per root, task 5's episodes: the mean
    learned score over their first ``first_frames`` featured on-skin frames, and its AUC for a goal window more
    than ``far_deg`` from the atlas plane's (a low score should mean "elsewhere": the AUC of the negated score)."""
    from vla.view_features import VIEW_FEATURES

    col = VIEW_FEATURES.index("score")
    lines = ["", f"#### Task 5 at landing: the mean learned score of each episode's first {first_frames} featured "
             f"on-skin frames against a goal window more than {far_deg:.0f} deg from the atlas's", "",
             "| root | episodes | window elsewhere | score, window here / elsewhere (median) | AUC (low score: "
             "elsewhere) |", "|---|---|---|---|---|"]
    for name, info in roots.items():
        scores, far = [], []
        for e in np.unique(info["episode"][info["task"] == 5]):
            rows = np.flatnonzero((info["episode"] == e) & (info["bin"] > 0) & np.isfinite(info["features"][:, col]))
            if len(rows):
                scores.append(info["features"][rows[:first_frames], col].mean())
                far.append(abs(info["window"][rows[0]]) > far_deg)
        if not scores:
            continue
        scores, far = np.array(scores), np.array(far)
        medians = [f"{np.median(scores[m]):.2f}" if m.any() else "—" for m in (~far, far)]
        lines.append(f"| {name} | {len(scores)} | {int(far.sum())} | {' / '.join(medians)} | "
                     f"{auc(-scores, far):.2f} |")
    return lines


def fit_tables(roots: dict[str, dict], knn_from: Sequence[str], picks: dict[str, np.ndarray], k: int,
               per_task: int, seed: int) -> str:
    """Markdown: per test root of ``picks`` (its sampled featured frames), the kNN learnability, goal-position and
    hold tables, the neighbours and fits from the featured frames of the ``knn_from`` roots."""
    train = [roots[r] for r in knn_from]
    lines = [f"Neighbours and ridge fits from the featured frames of {', '.join(knn_from)}; k = {k}.", ""]
    for name, rows in picks.items():
        info = roots[name]
        labels = info["labels"][rows]
        sq = {"all": (labels ** 2).mean((1, 2)), "lateral": (labels[..., COMPONENTS["lateral"]] ** 2).mean((1, 2))}
        knn = knn_scores(train, info, rows, k)
        probe = ridge_probes(train, info, rows, per_task, seed)
        lines += knn_lines(name, info, rows, knn, sq) + probe_lines(name, info, rows, probe, knn)
        lines += ridge_label_lines(name, info, rows, probe) + [""]
    lines += landing_lines(roots)
    return "\n".join(lines) + "\n"
