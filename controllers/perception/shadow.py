"""How much of the segmented kidney section an acoustic shadow hides: the learned task-5 share's shadow check.

The learned task-5 share (``segmenter.ImageQuality.share``) counts the segmented kidney round the hilum and divides it
by the *atlas* subject's expected section, capped at 1. A rib's shadow hides part of the subject's own section, and
the segmentation (trained on the visible label image) leaves it out, but where the subject's section is larger than
the atlas's the share still reaches its cap: on the test sets' failures it read 0.75-1.00 while the oracle saw
0.36-0.56 of the section (docs/results/task5-learned-diagnosis/). A sonographer sees the kidney's outline run into a
black column and knows the section goes on under it.

In the scan-line image (rows: depth, columns: scan lines) a rib's or the bowel gas's shadow, and an uncoupled
line, is a dark run down the column. ``hidden_pixels`` estimates the kidney pixels lying in such dark runs next to the
segmented section: between two segmented columns the kidney's top and bottom rows are interpolated across the
dark columns; past the section's last column on either side, where the next column is dark at the kidney's depths,
its top and bottom are extrapolated along their trend over the last ``TREND_COLS`` columns until they meet, the
columns stop being dark, or the run reaches ``MAX_EXTRAP_FRAC`` of the segmented width. Only dark pixels are counted,
so a lit column without kidney adds nothing. ``visible_ratio`` is then seen / (seen + hidden) within the ROI: the
share of the section in view that the image shows, 1 without a shadow. Only the B-mode frame and the segmentation
are read.
"""

from __future__ import annotations

import numpy as np

DARK_LEVEL = 12.0  # a pixel is dark where the B-mode's mean over DARK_ROWS rows about it is below this (of 255)
DARK_ROWS = 7  # shadowed samples: median 0, 90 % under 33; lit tissue: 1 % under 11 (validation subject 10)
TREND_COLS = 4  # columns over which the kidney's top and bottom rows are fitted for an extrapolation
MAX_EXTRAP_FRAC = 1.0  # an extrapolation runs at most this share of the segmented columns' width


def dark_mask(bmode: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels whose B-mode value, averaged over ``DARK_ROWS`` rows about it, is below
    ``DARK_LEVEL`` (acoustic shadow, an uncoupled line)."""
    img = np.asarray(bmode, float)
    pad = DARK_ROWS // 2
    padded = np.pad(img, ((pad, pad), (0, 0)), mode="edge")
    csum = np.concatenate([np.zeros((1, img.shape[1])), np.cumsum(padded, axis=0)], axis=0)
    mean = (csum[DARK_ROWS:] - csum[:-DARK_ROWS]) / DARK_ROWS
    return mean < DARK_LEVEL


def _intervals(section: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(columns holding section pixels, their top rows, their bottom rows)."""
    cols = np.nonzero(section.any(axis=0))[0]
    top = np.argmax(section[:, cols], axis=0)
    bottom = section.shape[0] - 1 - np.argmax(section[::-1, cols], axis=0)
    return cols, top.astype(float), bottom.astype(float)


def _fill(hidden: np.ndarray, dark: np.ndarray, col: int, top: float, bottom: float) -> bool:
    """Mark the dark pixels of column ``col`` between rows ``top`` and ``bottom``; whether the column was dark over
    at least half of that interval (the section can go on under it)."""
    lo, hi = int(round(max(top, 0.0))), int(round(min(bottom, dark.shape[0] - 1.0)))
    if hi < lo:
        return False
    run = dark[lo:hi + 1, col]
    hidden[lo:hi + 1, col] |= run
    return bool(run.mean() >= 0.5)


def _extrapolate(hidden: np.ndarray, dark: np.ndarray, cols, top, bottom, side: int) -> None:
    """Continue the section past its first (``side`` = -1) or last (+1) column into dark columns."""
    n = min(TREND_COLS, len(cols))
    edge = slice(0, n) if side < 0 else slice(len(cols) - n, len(cols))
    c, t, b = cols[edge], top[edge], bottom[edge]
    slope_t = np.polyfit(c, t, 1)[0] if n >= 2 else 0.0
    slope_b = np.polyfit(c, b, 1)[0] if n >= 2 else 0.0
    c0 = cols[0] if side < 0 else cols[-1]
    t0, b0 = (top[0], bottom[0]) if side < 0 else (top[-1], bottom[-1])
    limit = max(1, int(round(MAX_EXTRAP_FRAC * (cols[-1] - cols[0] + 1))))
    for k in range(1, limit + 1):
        col = c0 + side * k
        if not 0 <= col < dark.shape[1]:
            return
        # the trend seen from the edge inwards, continued outwards: top and bottom close in
        t_k = t0 + slope_t * side * k
        b_k = b0 + slope_b * side * k
        if b_k < t_k or not _fill(hidden, dark, col, t_k, b_k):
            return


def hidden_pixels(section: np.ndarray, dark: np.ndarray) -> np.ndarray:
    """(H, W) bool: the ``dark`` pixels (``dark_mask`` of the frame) where the segmented ``section`` (H, W bool, the
    kidney) goes on under a shadow (the module docstring); empty without a segmented section."""
    section = np.asarray(section, bool)
    hidden = np.zeros_like(section)
    if not section.any():
        return hidden
    dark = np.asarray(dark, bool)
    cols, top, bottom = _intervals(section)
    for k in range(len(cols) - 1):  # gaps between segmented columns: interpolate top and bottom
        a, b = cols[k], cols[k + 1]
        for col in range(a + 1, b):
            w = (col - a) / (b - a)
            _fill(hidden, dark, col, (1 - w) * top[k] + w * top[k + 1], (1 - w) * bottom[k] + w * bottom[k + 1])
    for side in (-1, 1):
        _extrapolate(hidden, dark, cols, top, bottom, side)
    return hidden & ~section


def visible_ratio(seen: np.ndarray, hidden: np.ndarray) -> float:
    """seen / (seen + hidden) pixels (both H, W bool, already cut to the ROI); 1 where neither has any."""
    n_seen, n_hidden = int(np.count_nonzero(seen)), int(np.count_nonzero(hidden & ~seen))
    return 1.0 if n_seen + n_hidden == 0 else n_seen / (n_seen + n_hidden)
