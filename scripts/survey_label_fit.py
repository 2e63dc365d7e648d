"""Is the surveying labeller's task-5 label a function of what a policy observes? The label fit of
``scripts/dagger_view_fit.py`` on datasets of ``expert-survey`` (``controllers/survey_labeller.py``) beside the
Markov labeller's on the same plan entries (issue 32; a diagnostic, not the closed-loop target).

    python scripts/survey_label_fit.py --arm survey data/survey-train data/survey-val \
        --arm markov data/markov-train data/markov-val --out out/survey-fit

Each ``--arm NAME FROM TEST`` (comma-separated roots) fits on the FROM roots' strided frames and tests on the TEST
roots' (other subjects): kNN and ridge, in the spaces of ``vla.view_fit`` (the pose in the goal frame, privileged;
in the atlas frame; atlas + view features; atlas + task 5's score history and the best view's position; atlas +
the goal's window angle, privileged). The roots are read without token caches; their view features are cached in
``OUT/features-*.npz``. Writes ``OUT/NAME.md`` (every table of ``vla.view_fit`` per arm), ``OUT/summary.md`` (task
5's lateral ratios of every arm side by side, and each root's episodes: success and time, paired by plan entry
across the arms) and ``OUT/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for path in (ROOT, ROOT / "scripts"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

import dagger_label_fit as base  # noqa: E402
import dagger_view_fit as view  # noqa: E402

COMPACT_KNN = ("goal", "atlas", "atlas+view", "atlas+history", "atlas+window")
COMPACT_RIDGE = ("atlas", "atlas+view", "atlas+history")
LANDING_MM, LANDING_DEG = 5.0, 5.0  # on the skin this close to the atlas plane: at the landing, where the labels part
FAR_DEG = 20.0  # a goal window this far round from the atlas plane's lies elsewhere


def landing_rows(info: dict) -> dict[str, np.ndarray]:
    """Task 5's featured on-skin frames at the atlas landing (within ``LANDING_MM`` and ``LANDING_DEG`` of the
    atlas plane), all and split by where the goal window lies (within / beyond ``FAR_DEG``)."""
    from vla.view_fit import featured

    near = (np.linalg.norm(info["atlas"][:, :2], axis=1) * 1e3 < LANDING_MM) & \
        (np.degrees(np.linalg.norm(info["atlas"][:, 3:], axis=1)) < LANDING_DEG)
    rows = featured(info) & near & (info["task"] == 5) & (info["bin"] > 0)
    far = np.abs(info["window"]) > FAR_DEG
    return {"landing": np.flatnonzero(rows), "landing, window here": np.flatnonzero(rows & ~far),
            "landing, window elsewhere": np.flatnonzero(rows & far)}


def ratios(pool: list[dict], info: dict, rows: np.ndarray, k: int, per_task: int, seed: int,
           cells: dict[str, np.ndarray]) -> dict[str, dict]:
    """Per named cell (a boolean mask over ``rows``): frames, the lateral label's mean square and hold share, and
    the kNN and ridge lateral errors ÷ that mean square in the compact spaces."""
    from vla.label_fit import COMPONENTS
    from vla.view_fit import knn_scores, ridge_probes

    if not len(rows):
        return {}
    knn = knn_scores(pool, info, rows, k)
    probe = ridge_probes(pool, info, rows, per_task, seed)
    lateral = info["labels"][rows][..., COMPONENTS["lateral"]].reshape(len(rows), -1)
    sq = (lateral ** 2).mean(1)
    out = {}
    for name, m in cells.items():
        if not m.any():
            continue
        cell = {"n": int(m.sum()), "episodes": int(len(np.unique(info["episode"][rows][m]))),
                "label_sq": float(np.mean(sq[m])), "holds": float(np.mean(info["holds"][rows][m]))}
        cell.update({f"knn:{s}": float(np.mean(knn[f"{s}_lateral"][m]) / np.mean(sq[m])) for s in COMPACT_KNN})
        if name != "approach":
            cell.update({f"ridge:{s}": float(np.nanmean(((probe[f"label_{s}"][m] - lateral[m]) ** 2).mean(1))
                                             / np.mean(sq[m])) for s in COMPACT_RIDGE})
        out[name] = cell
    return out


def load(roots: list[str], out: Path, stride: int, normalizer, horizon: int, targets) -> dict[str, dict]:
    """Every root's annotations, view features (cached), normalised labels and goal window angle."""
    infos = {}
    for root in roots:
        store, info = view.load_root(root, [], horizon, targets)
        info.update(view.cached_features(out, root, store, info, stride, None))
        info["labels"] = view._labels(normalizer, store)
        info["window"] = view.window_angles(root, info, targets)
        infos[root] = info
    return infos


def fit_arm(infos: dict, train: list[str], tests: list[str], per_cell: int, k: int, per_task: int,
            seed: int) -> tuple[str, dict]:
    """One arm's full tables (markdown) and, per test root, task 5's lateral ratios per bin and space."""
    from vla.label_fit import BINS, COMPONENTS
    from vla.view_fit import featured, knn_lines, knn_scores, probe_lines, ridge_label_lines, ridge_probes

    pool = [infos[r] for r in train]
    lines, compact = [f"Neighbours and ridge fits from the featured frames of {', '.join(train)}; k = {k}.", ""], {}
    for name in tests:
        info = infos[name]
        rows = base.sample_cells({**info, "whole": featured(info)}, per_cell, seed)
        labels = info["labels"][rows]
        sq = {"all": (labels ** 2).mean((1, 2)), "lateral": (labels[..., COMPONENTS["lateral"]] ** 2).mean((1, 2))}
        knn = knn_scores(pool, info, rows, k)
        probe = ridge_probes(pool, info, rows, per_task, seed)
        lines += knn_lines(name, info, rows, knn, sq) + probe_lines(name, info, rows, probe, knn)
        lines += ridge_label_lines(name, info, rows, probe) + [""]
        bins = {bname: (info["bin"][rows] == b) & (info["task"][rows] == 5) for b, bname in enumerate(BINS)}
        cells = ratios(pool, info, rows, k, per_task, seed, bins)
        landing = landing_rows(info)
        every = landing["landing"]
        cells.update(ratios(pool, info, every, k, per_task, seed, {n: np.isin(every, r) for n, r in landing.items()}))
        compact.update({(name, cell): value for cell, value in cells.items()})
    return "\n".join(lines) + "\n", compact


def episodes(root: str) -> dict[str, dict]:
    """Per plan entry key the staging record of its attempt (``--keep-staging``): success, time, subject."""
    out = {}
    for path in sorted((Path(root) / ".staging").glob("s*-t*-r*.json")):
        record = json.loads(path.read_text())
        metrics = record.get("metrics", {})
        out[record["key"]] = {"subject": int(record["subject"]), "success": bool(record["success"]),
                              "duration_s": float(metrics.get("duration_s", np.nan)),
                              "wall_s": float(record.get("wall_s", np.nan))}
    return out


def turned(info: dict, far_deg: float = 15.0) -> dict[int, bool]:
    """Per episode, whether its probe turned more than ``far_deg`` about the atlas plane's y axis on the skin
    (the survey went past the atlas window)."""
    on_skin = info["bin"] > 0
    return {int(e): bool((np.abs(np.degrees(info["atlas"][(info["episode"] == e) & on_skin, 4])) > far_deg).any())
            for e in np.unique(info["episode"])}


def episode_lines(arms: dict[str, tuple[list[str], list[str]]], infos: dict[str, dict]) -> list[str]:
    """Per root: episodes, successes, time to success (median: all, where the goal window lies within / more than
    20° from the atlas's), the episodes that turned past the atlas window, wall time of the attempts."""
    lines = ["| root | episodes | success | time to success, median [s]: all / goal window near / far | turned past "
             "the atlas window | wall [s] |", "|---|---|---|---|---|---|"]
    for name, (train, tests) in arms.items():
        for root in [*train, *tests]:
            eps, info = episodes(root), infos[root]
            if not eps:
                continue
            far = {int(s): abs(float(a)) > 20.0 for s, a in zip(info["subject"], info["window"])}
            ok = [e for e in eps.values() if e["success"]]
            times = [[e["duration_s"] for e in ok if keep(far.get(e["subject"], False))]
                     for keep in (lambda x: True, lambda x: not x, lambda x: x)]
            med = " / ".join(f"{np.median(t):.1f}" if t else "—" for t in times)
            wall = sum(e["wall_s"] for e in eps.values())
            lines.append(f"| {name}: {root} | {len(eps)} ({sum(far.values())} far) | {len(ok)} | {med} | "
                         f"{sum(turned(info).values())} | {wall:.0f} |")
    return lines


def compact_lines(compact: dict[str, dict]) -> list[str]:
    """Task 5's lateral ratios, every arm and test root side by side."""
    head = ["kNN " + s for s in COMPACT_KNN] + ["ridge " + s for s in COMPACT_RIDGE]
    lines = ["| arm: test root | frames | n (episodes) | label sq | label holds | " + " | ".join(head) + " |",
             "|" + "---|" * (5 + len(head))]
    for arm, cells in compact.items():
        for (root, bname), c in cells.items():
            values = [c.get(f"knn:{s}") for s in COMPACT_KNN] + [c.get(f"ridge:{s}") for s in COMPACT_RIDGE]
            lines.append(f"| {arm}: {root} | {bname} | {c['n']} ({c['episodes']}) | {c['label_sq']:.3f} | "
                         f"{c['holds']:.0%} | "
                         + " | ".join("—" if v is None else f"{v:.2f}" for v in values) + " |")
    return lines


def parse(argv=None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arm", nargs=3, action="append", required=True, metavar=("NAME", "FROM", "TEST"),
                   help="a labeller's roots: fit on FROM, test on TEST (comma-separated)")
    p.add_argument("--normalizer", default=str(ROOT / "checkpoints" / "forceu-vla+pool-dagger"),
                   help="checkpoint whose action normaliser scales the labels")
    p.add_argument("--stride", type=int, default=3)
    p.add_argument("--per-cell", type=int, default=150)
    p.add_argument("--k", type=int, default=8)
    p.add_argument("--probe-frames", type=int, default=3000)
    p.add_argument("--atlas", default=str(base.ATLAS_JSON))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    args.arms = {name: (a.split(","), b.split(",")) for name, a, b in args.arm}
    for name, (train, tests) in args.arms.items():
        if set(train) & set(tests):
            p.error(f"--arm {name}: FROM and TEST must be disjoint")
    return args


def main(argv=None) -> int:
    """Load, feature, fit, write."""
    import torch

    from vla.checkpoint import load_model

    args = parse(argv)
    torch.set_num_threads(1)
    c0 = time.process_time()
    model = load_model(args.normalizer)
    targets = base.teacher_targets(Path(args.atlas))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    roots = list(dict.fromkeys(r for train, tests in args.arms.values() for r in [*train, *tests]))
    infos = load(roots, out, args.stride, model.normalizer, model.config.horizon, targets)
    compact = {}
    for name, (train, tests) in args.arms.items():
        text, compact[name] = fit_arm(infos, train, tests, args.per_cell, args.k, args.probe_frames, args.seed)
        (out / f"{name}.md").write_text(text)
    command = f"`python scripts/survey_label_fit.py {' '.join(sys.argv[1:] if argv is None else argv)}`"
    text = "\n".join([command, "", "Task 5, lateral error ÷ the label's mean square (test roots: other subjects)", "",
                      *compact_lines(compact), "", "Episodes", "", *episode_lines(args.arms, infos), ""])
    (out / "summary.md").write_text(text)
    (out / "summary.json").write_text(json.dumps({a: {f"{r}|{b}": c for (r, b), c in cells.items()}
                                                  for a, cells in compact.items()}, indent=1))
    print(text)
    print(f"cpu {time.process_time() - c0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
