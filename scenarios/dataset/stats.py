"""Feature statistics in LeRobot's layout: ``min max mean std count q01 q10 q50 q90 q99`` per feature.

Numeric features get exact statistics per component over all frames (population std, ``np.quantile``).
Images get per-channel statistics of pixel values scaled to [0, 1], shaped (C, 1, 1) as LeRobot writes them,
computed exactly from 256-bin histograms, so episodes' histograms add up to the dataset's.
"""

from __future__ import annotations

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{int(round(q * 100)):02d}" for q in QUANTILES)
STAT_KEYS = ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)


def numeric_stats(values: np.ndarray) -> dict[str, list]:
    """Statistics of a numeric feature.

    Args:
        values: (N,) or (N, D) array over N frames.

    Returns:
        ``{stat: list}``; each list has D entries (1 for a scalar feature), ``count`` is ``[N]``.
    """
    x = np.asarray(values, dtype=np.float64)
    x = x.reshape(len(x), -1)
    if len(x) == 0:
        raise ValueError("cannot compute statistics of zero frames")
    out = {
        "min": x.min(axis=0).tolist(),
        "max": x.max(axis=0).tolist(),
        "mean": x.mean(axis=0).tolist(),
        "std": x.std(axis=0).tolist(),
        "count": [int(len(x))],
    }
    for key, q in zip(QUANTILE_KEYS, np.quantile(x, QUANTILES, axis=0), strict=True):
        out[key] = q.tolist()
    return out


def image_histogram(images: np.ndarray) -> np.ndarray:
    """Per-channel 256-bin histogram of uint8 images.

    Args:
        images: (N, H, W, C) or (N, H, W) uint8.

    Returns:
        (C, 256) int64 pixel counts.
    """
    x = np.asarray(images)
    if x.dtype != np.uint8:
        raise ValueError(f"image histogram needs uint8 images, got {x.dtype}")
    if x.ndim == 3:
        x = x[..., None]
    channels = x.shape[-1]
    flat = x.reshape(-1, channels)
    return np.stack([np.bincount(flat[:, c], minlength=256) for c in range(channels)]).astype(np.int64)


def image_stats(histogram: np.ndarray, num_frames: int) -> dict[str, list]:
    """LeRobot image statistics from a per-channel histogram; values in [0, 1], each shaped (C, 1, 1).

    Args:
        histogram: (C, 256) pixel counts.
        num_frames: number of images the histogram counts (LeRobot's ``count``).
    """
    h = np.asarray(histogram, dtype=np.float64)
    levels = np.arange(256) / 255.0
    total = h.sum(axis=1)
    if np.any(total <= 0):
        raise ValueError("cannot compute image statistics of an empty histogram")
    mean = (h * levels).sum(axis=1) / total
    var = (h * levels**2).sum(axis=1) / total - mean**2
    nonzero = h > 0
    lo = np.array([levels[np.flatnonzero(row)[0]] for row in nonzero])
    hi = np.array([levels[np.flatnonzero(row)[-1]] for row in nonzero])
    cdf = np.cumsum(h, axis=1) / total[:, None]

    def shaped(v: np.ndarray) -> list:
        return np.asarray(v, dtype=np.float64).reshape(-1, 1, 1).tolist()

    out = {"min": shaped(lo), "max": shaped(hi), "mean": shaped(mean), "std": shaped(np.sqrt(np.maximum(var, 0))),
           "count": [int(num_frames)]}
    for key, q in zip(QUANTILE_KEYS, QUANTILES, strict=True):
        out[key] = shaped([levels[np.searchsorted(row, q)] for row in cdf])
    return out
