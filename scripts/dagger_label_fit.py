"""Why did labelling the drifted states not teach the policy to recover? Offline label fit and label learnability
of the recipe's demonstrations and DAgger rounds (issue 32; ``vla/label_fit.py``). A diagnostic, not the
closed-loop target.

    python scripts/dagger_label_fit.py --data data/demos-pool runs/recipe/round-1 runs/recipe/round-2 \
        --encoders runs/enc-pool --models shipped=checkpoints/forceu-vla+pool-dagger \
        train-1=runs/recipe/train-1/checkpoints/00001500 train-2=runs/recipe/train-2/checkpoints/00001500 \
        --per-cell 150 --out out/label-fit

Every frame is put in a state bin by the labeller's error to its goal (the teacher target of ``--atlas``, the
subject's own acceptable pose) and scored per model (``frame_errors``: flow loss, sampled-chunk error, how much of
the label's lateral slide the sample makes). Which models trained on which root is read from the checkpoint's run
folder (``run.json``'s ``data``). The learnability half predicts the last ``--data`` root's sampled frames from
the other roots' frames by nearest neighbours in two feature spaces: the probe's pose in the goal frame
(privileged) and in the task's atlas frame (what a policy can know without reading the subject's anatomy from
the B-mode image). Writes ``OUT/frames.jsonl`` (one line per scored frame) and ``OUT/summary.md``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _path in (ROOT, ROOT / "scripts"):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

from dagger_label_fit_tables import summary, trained_roots  # noqa: E402,F401  (trained_roots: the tables' and tests')

ATLAS_JSON = ROOT / "docs" / "results" / "atlas" / "atlas.json"


def episode_table(root: Path) -> list[dict]:
    """The episodes of a dataset root in episode order (subject, task, body type, lying position, success, source,
    ...): ``scenarios.dataset.describe.episode_rows``, either layout, a damaged file named."""
    from scenarios.dataset.describe import episode_rows

    return episode_rows(root, json.loads((root / "meta" / "info.json").read_text()))


def teacher_targets(path: Path) -> dict[tuple[int, str, int], np.ndarray]:
    """T_torso_probe of the labeller's target per (subject, body type, task) from an atlas table's ``T_target``."""
    rows = json.loads(path.read_text())["rows"]
    return {(int(r["subject"]), str(r["body_type"]), int(r["task"])): np.asarray(r["T_target"], float) for r in rows}


def _target(targets, subject: int, body_type: str, task: int) -> np.ndarray:
    """The teacher target from the table, else computed (twin.views.success_set; seconds per pair)."""
    key = (subject, body_type, task)
    if key not in targets:
        from twin.anatomy import make_subject
        from twin.views.success_set import teacher_target

        targets[key] = teacher_target(make_subject(subject, body_type), task)
    return targets[key]


def annotate(store, episodes: list[dict], targets) -> dict[str, np.ndarray]:
    """Per frame: task, success and source of its episode, probe-axis push, the probe pose in the goal and in the
    atlas frame, the labeller's goal error and the state bin."""
    from twin.views.planes import atlas_plane
    from vla.label_fit import goal_error_mm, poses_in, probe_poses, state_bins, torso_in_base

    ep = np.asarray(store.episode)
    goal, atlas = np.zeros((len(ep), 6)), np.zeros((len(ep), 6))
    T_probe = probe_poses(np.asarray(store.state))
    for e in np.unique(ep):
        row, rows = episodes[int(e)], np.flatnonzero(ep == e)
        T_torso = torso_in_base(row["lying_position"])
        T_goal = T_torso @ _target(targets, int(row["subject"]), row["body_type"], int(row["task_id"]))
        goal[rows] = poses_in(T_probe[rows], T_goal)
        T_atlas = atlas_plane(int(row["task_id"]), row["body_type"]).T_torso_probe
        atlas[rows] = poses_in(T_probe[rows], T_torso @ T_atlas)
    push = -np.asarray(store.force)[:, 2].astype(float)
    error = goal_error_mm(goal)
    pick = lambda key: np.array([episodes[int(e)][key] for e in ep])  # noqa: E731
    return {"task": pick("task_id").astype(int), "success": pick("success").astype(bool), "source": pick("source"),
            "subject": pick("subject").astype(int), "episode": ep, "push": push, "goal": goal, "atlas": atlas,
            "error_mm": error, "bin": state_bins(push, error)}


def sample_cells(info: dict[str, np.ndarray], per_cell: int, seed: int) -> np.ndarray:
    """Up to ``per_cell`` frames of each (state bin, task group) with a whole label chunk (no padding), seeded."""
    rng = np.random.default_rng(seed)
    group = (info["task"] == 5).astype(int)
    picked = []
    for b in range(4):
        for g in range(2):
            rows = np.flatnonzero((info["bin"] == b) & (group == g) & info["whole"])
            picked.append(rng.choice(rows, min(per_cell, len(rows)), replace=False) if len(rows) else rows)
    return np.sort(np.concatenate(picked)).astype(int)


def same_encoders(folders: list[str]) -> None:
    """Refuse encoder folders whose frozen encoders differ (their caches would not be one model's tokens)."""
    import hashlib

    digests = {f: hashlib.sha256((Path(f) / "encoders.safetensors").read_bytes()).hexdigest() for f in folders}
    if len(set(digests.values())) > 1:
        raise SystemExit(f"dagger_label_fit: --encoders folders hold different encoders: {digests}")


def load_root(root: str, encoders: list[str], horizon: int, targets) -> tuple:
    """(store, tokens, annotations) of one root whose tokens are cached under one of ``encoders``."""
    from vla.label_fit import SLIDE_MM, lateral_follow
    from vla.token_cache import cache_folder, load_frame_cache

    cached = next((c for c in (load_frame_cache(cache_folder(e, root, horizon)) for e in encoders) if c), None)
    if cached is None:
        raise SystemExit(f"dagger_label_fit: {root} has no token cache under {', '.join(encoders)}; cache it first "
                         f"with `forceu train --config forceu-vla --data {root} --encoders {encoders[0]} "
                         "--prepare-only`")
    store, tokens = cached
    info = annotate(store, episode_table(Path(root)), targets)
    info["whole"] = ~np.asarray(store.action_is_pad).any(1)
    actions, valid = np.asarray(store.actions), ~np.asarray(store.action_is_pad)
    info["holds"] = lateral_follow(actions, actions, valid)["label_mm"] < SLIDE_MM  # the label's chunk holds
    return store, tokens, info


def score_models(models: dict[str, str], roots: dict, picks: dict, seed: int) -> dict[str, dict]:
    """Per model and root, :func:`vla.label_fit.frame_errors` on the picked frames."""
    from vla.checkpoint import load_model
    from vla.heldout import fixed_batches
    from vla.label_fit import frame_errors
    from vla.token_cache import CachedFrames

    out = {}
    for name, path in models.items():
        model = load_model(path)
        config = model.config
        for root, (store, tokens, _info) in roots.items():
            dataset = CachedFrames(store, tokens, history_offset=config.history_steps)
            batches = fixed_batches(dataset, picks[root], seed=seed + 1, horizon=config.horizon,
                                    action_dim=config.action_dim)
            c0 = time.process_time()
            out[(name, root)] = frame_errors(model, batches)
            print(f"scored {name} on {root}: {len(picks[root])} frames, {time.process_time() - c0:.0f} CPU-s",
                  flush=True)
    return out


def knn_table(roots: dict, picks: dict, normalizer, k: int, sources: list[str]) -> dict[str, np.ndarray]:
    """Nearest-neighbour label errors of the last root's picked frames from the whole frames of the roots
    ``sources``, in the goal frame (privileged) and the atlas frame, neighbours of the same task and contact
    state."""
    import torch

    from vla.label_fit import COMPONENTS, knn_errors, pose_features

    def labels(store, info, rows):
        actions = torch.from_numpy(np.asarray(store.actions)[rows]).float()
        force = torch.from_numpy(np.asarray(store.force)[rows]).float()
        return normalizer.normalize_actions(actions, force).numpy()

    names = list(roots)
    test_root, train_names = names[-1], [n for n in sources if n != names[-1]]
    train_parts = []
    for root in train_names:
        store, _, info = roots[root]
        rows = np.flatnonzero(info["whole"])
        train_parts.append((info, rows, labels(store, info, rows)))
    store, _, tinfo = roots[test_root]
    trows = picks[test_root]
    ty = labels(store, tinfo, trows)
    group = lambda info, rows: info["task"][rows] * 2 + (info["bin"][rows] > 0)  # noqa: E731
    out = {}
    for space in ("goal", "atlas"):
        tx = np.concatenate([pose_features(i[space][r], i["push"][r]) for i, r, _ in train_parts])
        squared = knn_errors(tx, np.concatenate([y for *_, y in train_parts]),
                             np.concatenate([group(i, r) for i, r, _ in train_parts]),
                             pose_features(tinfo[space][trows], tinfo["push"][trows]), ty, group(tinfo, trows), k)
        out[space] = squared.mean((1, 2))
        for part, dims in COMPONENTS.items():
            out[f"{space}_{part}"] = squared[..., dims].mean((1, 2))
    return out


def _num(value: float, digits: int = 5) -> float | None:
    """A JSON number (None for NaN)."""
    return None if not np.isfinite(value) else round(float(value), digits)


def us_probe(roots: dict, picks: dict, sources: list[str], per_task: int, seed: int) -> dict[str, np.ndarray]:
    """Where the goal is, from what a policy sees: per task, ridge regressions of the probe's lateral position in
    the goal frame [mm] (its negative is the direction the label slides) from the atlas-frame pose alone and with
    the mean-pooled B-mode tokens, fitted on the on-skin frames of ``sources`` (at most ``per_task`` a task,
    cross-validated in episode folds) and scored on the test root's picked on-skin frames."""
    from vla.label_fit import ridge_fit, ridge_predict

    rng = np.random.default_rng(seed)
    test = list(roots)[-1]
    tstore, ttokens, tinfo = roots[test]
    trows = picks[test]
    out = {k: np.full((len(trows), 2), np.nan) for k in ("atlas", "atlas+us")}
    out.update({f"hold_{k}": np.full(len(trows), np.nan) for k in ("atlas", "atlas+us")})
    features = lambda info, tokens, rows, us: np.hstack(  # noqa: E731
        [info["atlas"][rows] * [1e3, 1e3, 1e3, 1, 1, 1], np.asarray(tokens["us_tokens"][np.sort(rows)].mean(1))]
        if us else [info["atlas"][rows] * [1e3, 1e3, 1e3, 1, 1, 1]])
    for task in np.unique(tinfo["task"][trows]):
        parts = []
        for root in sources:
            _, tokens, info = roots[root]
            rows = np.flatnonzero((info["task"] == task) & (info["bin"] > 0))
            parts.append((root, rows))
        total = sum(len(r) for _, r in parts)
        if not total:
            continue
        keep = min(1.0, per_task / total)
        parts = [(root, np.sort(rng.choice(r, min(len(r), max(1, int(round(len(r) * keep)))), replace=False)))
                 for root, r in parts if len(r)]
        mine = np.flatnonzero((tinfo["task"][trows] == task) & (tinfo["bin"][trows] > 0))
        rows = trows[mine]  # sorted: picks are sorted
        y = np.concatenate([roots[root][2]["goal"][r][:, :2] * 1e3 for root, r in parts])
        folds = np.concatenate([roots[root][2]["episode"][r] % 5 for root, r in parts])  # no episode in two folds
        holds = np.concatenate([roots[root][2]["holds"][r] for root, r in parts]).astype(float)
        for name, us in (("atlas", False), ("atlas+us", True)):
            x = np.concatenate([features(roots[root][2], roots[root][1], r, us) for root, r in parts])
            test_x = features(tinfo, ttokens, rows, us)
            out[name][mine] = ridge_predict(ridge_fit(x, y, folds), test_x)
            out[f"hold_{name}"][mine] = ridge_predict(ridge_fit(x, holds[:, None], folds), test_x)[:, 0]
    out["true"] = tinfo["goal"][trows][:, :2] * 1e3
    return out


def parse(argv=None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="+", required=True, help="dataset roots; the last is the learnability test set")
    p.add_argument("--encoders", nargs="+", required=True,
                   help="frozen encoders folders (the same encoders) holding the roots' token caches")
    p.add_argument("--knn-test", help="the learnability test root (default: the last --data root); the other "
                   "roots' frames are its neighbours")
    p.add_argument("--knn-from", nargs="+", help="the roots whose frames are the neighbours (default: every "
                   "--data root but the test root)")
    p.add_argument("--models", nargs="+", required=True, help="NAME=CHECKPOINT, one per model")
    p.add_argument("--per-cell", type=int, default=150, help="frames per (state bin, task group) and root")
    p.add_argument("--k", type=int, default=8, help="neighbours of the learnability half")
    p.add_argument("--probe-frames", type=int, default=3000,
                   help="on-skin training frames per task of the goal-position probe (0: no probe)")
    p.add_argument("--atlas", default=str(ATLAS_JSON), help="atlas table with each triple's teacher target")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", required=True, help="output folder (frames.jsonl, summary.md)")
    args = p.parse_args(argv)
    if any("=" not in m for m in args.models):
        p.error(f"--models takes NAME=CHECKPOINT entries, got {args.models}")
    if args.per_cell < 1:
        p.error(f"--per-cell must be >= 1, got {args.per_cell}")
    return args


def main(argv=None) -> int:
    """Annotate, sample, score, write the frames and the tables."""
    import torch

    from vla.checkpoint import load_model

    args = parse(argv)
    torch.set_num_threads(args.threads)
    c0 = time.process_time()
    models = dict(m.split("=", 1) for m in args.models)
    targets = teacher_targets(Path(args.atlas))
    horizon = load_model(next(iter(models.values()))).config.horizon
    same_encoders(args.encoders)
    test = args.knn_test or args.data[-1]
    if test not in args.data:
        raise SystemExit(f"dagger_label_fit: --knn-test {test} is not one of --data {args.data}")
    roots = {r: load_root(r, args.encoders, horizon, targets) for r in [*[d for d in args.data if d != test], test]}
    picks = {r: sample_cells(info, args.per_cell, args.seed) for r, (_, _, info) in roots.items()}
    scores = score_models(models, roots, picks, args.seed)
    sources = args.knn_from or [r for r in roots if r != test]
    if set(sources) - set(roots) or test in sources:
        raise SystemExit(f"dagger_label_fit: --knn-from {sources} must be --data roots other than {test}")
    knn = knn_table(roots, picks, load_model(next(iter(models.values()))).normalizer, args.k, sources)
    knn["from"] = sources
    probe = us_probe(roots, picks, sources, args.probe_frames, args.seed) if args.probe_frames else None
    knn["k"] = args.k
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "frames.jsonl").open("w") as f:
        for root, rows in picks.items():
            info = roots[root][2]
            for j, i in enumerate(rows):
                line = {"root": root, "row": int(i), "task": int(info["task"][i]), "source": str(info["source"][i]),
                        "success": bool(info["success"][i]), "bin": int(info["bin"][i]),
                        "error_mm": round(float(info["error_mm"][i]), 2), "push_n": round(float(info["push"][i]), 3),
                        **{f"{n}.{k}": _num(s[k][j]) for (n, r), s in scores.items() if r == root
                           for k in ("flow", "chunk", "label_sq", "chunk_lateral", "label_sq_lateral", "follow",
                                     "label_mm", "pred_mm")}}
                if root == test:
                    line.update({f"knn_{s}": _num(knn[s][j]) for s in ("goal", "atlas", "goal_lateral",
                                                                         "atlas_lateral")})
                f.write(json.dumps(line) + "\n")
    text = summary(models, roots, picks, scores, knn, probe)
    (out / "summary.md").write_text(text)
    print(text)
    print(f"cpu {time.process_time() - c0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
