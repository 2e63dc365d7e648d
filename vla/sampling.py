"""Source-weighted batches: each training batch draws a chosen share of its rows from each data source.

``forceu train --data A B`` trains on the union of its roots; uniform sampling gives each root its share of the
frames (a DAgger round's 14k frames beside 47k demonstrations: 23 % of every batch). ``--data-shares 0.5,0.5``
(``TrainConfig.data_shares``) fixes the shares instead. :class:`SharedStepBatchSampler` is, like
``vla.train.StepBatchSampler``, a function of (seed, step) only, so a resumed run continues the same batches:

* the rows of step ``s`` are positions ``s * B`` .. ``(s + 1) * B - 1`` of one stream; of its first ``t`` positions,
  source ``g`` owns ``floor(t * P_g) - floor(t * P_{g-1})`` (``P_g`` the cumulative share), so every batch holds
  each source's share of ``B`` rounded one way or the other, and the counts add up to ``B``;
* each source walks its own frames in a fresh permutation per pass over them, drawn from (seed, source, pass).

The weights are stored as given (not normalised) and normalised here, so a stored config replays bit for bit.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch


def check_shares(weights: Sequence[float] | None, what: str = "data_shares") -> tuple[float, ...] | None:
    """The per-source weights as a tuple of floats (None: uniform over the frames).

    Raises:
        ValueError: a weight that is not a finite number >= 0, or weights that are all zero or empty.
    """
    if weights is None:
        return None
    values = tuple(weights)
    for value in values:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{what}={list(values)!r}: {value!r} is not a share; every share must be a finite "
                             "number >= 0 (e.g. 0.5,0.5: half of each batch from each --data folder)")
    if not values or not sum(values) > 0:
        raise ValueError(f"{what}={list(values)!r}: the shares are all zero; give at least one positive share")
    return tuple(float(v) for v in values)


def normalised(weights: Sequence[float]) -> list[float]:
    """The weights divided by their sum (each source's expected share of a batch)."""
    total = math.fsum(weights)
    return [w / total for w in weights]


class SharedStepBatchSampler(torch.utils.data.Sampler):
    """Batches of steps ``start`` .. ``end - 1`` over consecutive sources of ``sizes`` frames, each source's rows
    in the share ``weights`` gives it (see the module docstring).

    Args:
        sizes: frames of each source, in dataset order (source ``g`` holds rows ``sum(sizes[:g])`` onwards).
        weights: a weight >= 0 per source (``check_shares``); a source of weight 0 is never drawn.
        batch_size, seed, start, end: as ``vla.train.StepBatchSampler``.

    Raises:
        ValueError: bad weights, a count that differs from ``sizes``', or a source with a share and no frames.
    """

    def __init__(self, sizes: Sequence[int], weights: Sequence[float], batch_size: int, seed: int, start: int,
                 end: int):
        weights = check_shares(weights)
        self.sizes = [int(n) for n in sizes]
        if weights is None or len(weights) != len(self.sizes):
            raise ValueError(f"data_shares={list(weights or ())}: give one share per data source "
                             f"({len(self.sizes)} sources)")
        empty = [g for g, (n, w) in enumerate(zip(self.sizes, weights)) if w > 0 and n < 1]
        if empty:
            raise ValueError(f"data sources {empty} have a share but no frames")
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)]).astype(np.int64)
        cumulative = np.cumsum(normalised(weights)).tolist()
        cumulative[-1] = 1.0  # the last boundary is every row, whatever the rounding of the sum
        self.cumulative = [0.0, *cumulative]
        self.batch_size, self.seed, self.start, self.end = batch_size, seed, start, end
        self._perms: dict[int, tuple[int, np.ndarray]] = {}

    def __len__(self) -> int:
        return max(self.end - self.start, 0)

    def owned(self, source: int, rows: int) -> int:
        """How many of the stream's first ``rows`` positions belong to ``source``."""
        return math.floor(rows * self.cumulative[source + 1]) - math.floor(rows * self.cumulative[source])

    def _frame(self, source: int, position: int) -> int:
        """The dataset row of ``source``'s ``position``-th draw (a fresh permutation every pass)."""
        n = self.sizes[source]
        epoch = position // n
        cached = self._perms.get(source)
        if cached is None or cached[0] != epoch:
            cached = self._perms[source] = (epoch, np.random.default_rng([self.seed, source, epoch]).permutation(n))
        return int(self.offsets[source] + cached[1][position % n])

    def batch(self, step: int) -> list[int]:
        """The dataset rows of optimiser step ``step``: each source's rows in source order."""
        rows = []
        for g in range(len(self.sizes)):
            lo, hi = self.owned(g, step * self.batch_size), self.owned(g, (step + 1) * self.batch_size)
            rows += [self._frame(g, p) for p in range(lo, hi)]
        return rows

    def __iter__(self):
        for step in range(self.start, self.end):
            yield self.batch(step)
