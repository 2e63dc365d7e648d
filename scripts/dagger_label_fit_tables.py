"""The tables of ``scripts/dagger_label_fit.py`` (the label fit per model, root, task group and state bin; the
learnability of the test root; the goal-position and hold probes), and which roots a checkpoint trained on."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

TASK_GROUPS = ("tasks 1-4", "task 5")


def trained_roots(checkpoint: str) -> list[str]:
    """The data roots a checkpoint's run trained on (its run folder's ``run.json``), [] where it has none."""
    path = Path(checkpoint)
    for folder in (path, *path.parents[:2]):
        if (folder / "run.json").is_file():
            return [str(Path(d)) for d in json.loads((folder / "run.json").read_text()).get("data", [])]
    return []


def _cell(values: np.ndarray) -> str:
    values = values[np.isfinite(values)]
    return f"{np.mean(values):.3f}" if len(values) else "—"


def _ratio(s: dict, key: str, m: np.ndarray) -> str:
    """Mean chunk error ÷ mean label square of a component over the frames ``m``."""
    label = np.mean(s[key.replace("chunk", "label_sq")][m])
    return f"{np.mean(s[key][m]) / label:.2f}" if label > 1e-12 else "—"


def _cells(info: dict, rows: np.ndarray):
    """(task group, bin name, mask) of every non-empty cell of the picked frames."""
    from vla.label_fit import BINS

    for g, gname in enumerate(TASK_GROUPS):
        for b, bname in enumerate(BINS):
            m = (info["bin"][rows] == b) & ((info["task"][rows] == 5) == bool(g))
            if m.any():
                yield gname, bname, m


def summary(models, roots, picks, scores, knn, probe=None) -> str:
    """Markdown tables: the fit per model, root, task group and bin; the learnability of the last root; where
    the goal is from the atlas pose and the B-mode tokens (``probe``, from :func:`us_probe`)."""
    lines = fit_lines(models, roots, picks, scores) + knn_lines(models, roots, picks, scores, knn)
    if probe is not None:
        lines += probe_lines(models, roots, picks, scores, knn, probe)
    return "\n".join(lines) + "\n"


def fit_lines(models, roots, picks, scores) -> list[str]:
    """The fit table: per model, root, task group and state bin."""
    from vla.label_fit import SLIDE_MM

    lines = ["| model | frames of | trained on it | task | bin | n | label sq: all / lateral | chunk ÷ label: all / "
             "lateral / depth / rotation | follow (median) | cos (mean) | slide where the label holds [mm, median] |",
             "|" + "---|" * 11]
    for (name, root), s in scores.items():
        info, rows = roots[root][2], picks[root]
        trained = "yes" if str(Path(root)) in trained_roots(models[name]) else "no"
        for gname, bname, m in _cells(info, rows):
            follow = s["follow"][m][np.isfinite(s["follow"][m])]
            holds = m & (s["label_mm"] < SLIDE_MM)
            held = f"{np.median(s['pred_mm'][holds]):.2f} ({int(holds.sum())})" if holds.any() else "—"
            ratios = " / ".join(_ratio(s, k, m) for k in ("chunk", "chunk_lateral", "chunk_depth", "chunk_rotation"))
            lines.append(f"| {name} | {root} | {trained} | {gname} | {bname} | {int(m.sum())} | "
                         f"{_cell(s['label_sq'][m])} / {_cell(s['label_sq_lateral'][m])} | {ratios} | "
                         f"{np.median(follow) if len(follow) else float('nan'):.2f} | {_cell(s['cos'][m])} | {held} |")
    return lines


def knn_lines(models, roots, picks, scores, knn) -> list[str]:
    """The learnability table of the test root: nearest-neighbour errors beside each model's."""
    from vla.label_fit import SLIDE_MM

    test_root = list(roots)[-1]
    info, rows = roots[test_root][2], picks[test_root]
    first = scores[(next(iter(models)), test_root)]
    lines = ["", f"Learnability of {test_root}'s frames from those of {', '.join(knn['from'])} (nearest {knn['k']} "
              "of the same task and contact state); lateral part, then all components (normalised units):", "",
              "| task | bin | n | label holds | label slide [mm/chunk] | label sq: lateral / all | kNN, goal frame "
              "(privileged) | kNN, atlas frame | " + " | ".join(f"{n}" for n in models) + " |",
              "|" + "---|" * (8 + len(models))]
    for gname, bname, m in _cells(info, rows):
        pair = lambda a, b: f"{_cell(a[m])} / {_cell(b[m])}"  # noqa: E731
        slide = first["label_mm"][m]
        lines.append(f"| {gname} | {bname} | {int(m.sum())} | {np.mean(slide < SLIDE_MM):.0%} | "
                     f"{np.median(slide):.2f} | {pair(first['label_sq_lateral'], first['label_sq'])} | "
                     f"{pair(knn['goal_lateral'], knn['goal'])} | {pair(knn['atlas_lateral'], knn['atlas'])} | "
                     + " | ".join(pair(scores[(n, test_root)]['chunk_lateral'], scores[(n, test_root)]['chunk'])
                                  for n in models) + " |")
    return lines


def probe_lines(models, roots, picks, scores, knn, probe) -> list[str]:
    """The goal-position and hold probes of the test root's on-skin frames."""
    from vla.label_fit import SLIDE_MM, auc, direction_error_deg

    test_root = list(roots)[-1]
    info, rows = roots[test_root][2], picks[test_root]
    lines = ["", f"Where the goal is, from what the policy sees ({test_root}'s on-skin frames; ridge per task on "
             f"those of {', '.join(knn['from'])}): the probe's lateral position in the goal frame [mm]", "",
             "| task | bin | n | true distance [mm, median] | RMSE: atlas pose / + B-mode tokens [mm] | "
             "direction error: atlas pose / + B-mode tokens [deg, median] |", "|" + "---|" * 6]
    for gname, bname, m in _cells(info, rows):
        if bname == "approach":
            continue
        rmse = lambda k: np.sqrt(np.mean(np.sum((probe[k][m] - probe["true"][m]) ** 2, 1)))  # noqa: E731
        angle = lambda k: np.nanmedian(direction_error_deg(probe[k][m], probe["true"][m]))  # noqa: E731
        lines.append(f"| {gname} | {bname} | {int(m.sum())} | "
                     f"{np.median(np.linalg.norm(probe['true'][m], axis=1)):.1f} | {rmse('atlas'):.1f} / "
                     f"{rmse('atlas+us'):.1f} | {angle('atlas'):.0f} / {angle('atlas+us'):.0f} |")
    lines += ["", "Hold or slide, on the skin within 20 mm of the goal (near and closing): how well the label's "
             "hold is told from the atlas pose / + the B-mode tokens (ridge scores, AUC), and how often each "
             "model's sampled chunk holds (slides under 0.5 mm) where the label holds / slides", "",
             "| task | n | label holds | AUC: atlas pose / + B-mode tokens | "
             + " | ".join(f"{n}: holds where label holds / slides" for n in models) + " |",
             "|" + "---|" * (4 + len(models))]
    for g, gname in enumerate(TASK_GROUPS):
        m = np.isin(info["bin"][rows], (1, 2)) & ((info["task"][rows] == 5) == bool(g))
        if not m.any():
            continue
        label_holds = info["holds"][rows][m]
        held = [scores[(n, test_root)]["pred_mm"][m] < SLIDE_MM for n in models]
        lines.append(f"| {gname} | {int(m.sum())} | {label_holds.mean():.0%} | "
                     f"{auc(probe['hold_atlas'][m], label_holds):.2f} / "
                     f"{auc(probe['hold_atlas+us'][m], label_holds):.2f} | "
                     + " | ".join(f"{_share(h[label_holds])} / {_share(h[~label_holds])}" for h in held) + " |")
    return lines


def _share(values: np.ndarray) -> str:
    return f"{np.mean(values):.0%}" if len(values) else "—"
