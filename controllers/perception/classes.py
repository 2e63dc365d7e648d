"""The structures the segmentation outputs, the mapping from the simulator's label image, and Dice.

The classes are the tasks' target structures (``twin.views.planes.target_labels``): the aorta (task 1), the
liver (tasks 2, 3), the left kidney with its sinus (tasks 4, 5) and the renal vessels (task 5); everything else,
shadow and uncoupled columns included, is background. The training target is the simulator's *visible* label
image (``UltrasoundFrame.labels``), the same image the oracle plane quality counts pixels in.
"""

from __future__ import annotations

import numpy as np

from twin.anatomy.labels import LABELS

CLASSES = ("background", "aorta", "liver", "kidney", "renal_vessel")
CLASS_LABELS: dict[str, tuple[int, ...]] = {
    "aorta": (LABELS["aorta"],),
    "liver": (LABELS["liver"],),
    "kidney": (LABELS["left_kidney"], LABELS["left_renal_sinus"]),
    "renal_vessel": (LABELS["renal_vessel"],),
}
N_CLASSES = len(CLASSES)


def _lookup() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint8)
    for c, name in enumerate(CLASSES[1:], start=1):
        table[list(CLASS_LABELS[name])] = c
    return table


_TABLE = _lookup()


def to_classes(label_image: np.ndarray) -> np.ndarray:
    """Class image (uint8, values in 0..N_CLASSES-1) of a simulator label image (uint8 tissue label ids)."""
    return _TABLE[np.asarray(label_image, dtype=np.uint8)]


def task_classes(target_labels) -> tuple[int, ...]:
    """The class ids whose pixels stand for a task's target structure (from its target label ids)."""
    wanted = {int(v) for v in np.ravel(target_labels)}
    out = tuple(c for c, name in enumerate(CLASSES[1:], start=1) if wanted & set(CLASS_LABELS[name]))
    if not out:
        raise ValueError(f"no segmented class covers target labels {sorted(wanted)}; the classes are "
                         f"{', '.join(f'{n} {CLASS_LABELS[n]}' for n in CLASSES[1:])}")
    return out


def dice_counts(pred: np.ndarray, truth: np.ndarray, n_classes: int = N_CLASSES) -> np.ndarray:
    """(n_classes, 3) counts per class of (intersection, predicted pixels, true pixels) over all images given."""
    pred, truth = np.asarray(pred).ravel(), np.asarray(truth).ravel()
    if pred.shape != truth.shape:
        raise ValueError(f"prediction and truth differ in size: {pred.shape} vs {truth.shape}")
    inter = np.bincount(truth[pred == truth], minlength=n_classes)[:n_classes]
    return np.stack([inter, np.bincount(pred, minlength=n_classes)[:n_classes],
                     np.bincount(truth, minlength=n_classes)[:n_classes]], axis=1).astype(np.int64)


def dice_from_counts(counts: np.ndarray) -> np.ndarray:
    """Dice 2|A∩B| / (|A| + |B|) per class from ``dice_counts`` (NaN where a class is in neither)."""
    counts = np.asarray(counts, dtype=float)
    denom = counts[:, 1] + counts[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(denom > 0, 2.0 * counts[:, 0] / denom, np.nan)


def dice(pred: np.ndarray, truth: np.ndarray, n_classes: int = N_CLASSES) -> np.ndarray:
    """Dice per class of a predicted class image (or stack) against the true one (pooled over the stack)."""
    return dice_from_counts(dice_counts(pred, truth, n_classes))
