"""Intervals and paired tests that resample subjects, for protocols with several episodes per subject.

Episodes of one subject share an anatomy, so their outcomes are correlated: 225 episodes on three subjects say
less about patients than 225 on 225 subjects, and an interval or test that treats them as independent is too
narrow. Where a group holds more than one episode of some subject, the report therefore uses:

* **cluster bootstrap** (Davison & Hinkley 1997, §3.8; Field & Welsh 2007): resample *subjects* with replacement
  (2000 resamples, seeded), keep all of each drawn subject's episodes, recompute the statistic; the 95 % percentile
  interval. Every statistic here is a ratio of sums (a rate, a mean, a ratio of means), so a resample is a sum of
  per-subject sums. With one episode per subject it is the ordinary (episode) bootstrap, draw for draw.
* **subject-level sign-flip test** for paired success (a randomisation test; the clustered form of McNemar's,
  cf. Durkalski et al., Stat Med 2003): per subject d = episodes only arm a solved − episodes only arm b solved;
  under "no difference" each subject's d is as likely negative, so p = P(|Σ ±d| ≥ |Σ d|) over the 2^k sign
  patterns (exact up to 16 subjects with d ≠ 0, else 20,000 seeded draws). With one episode per subject this is
  the exact McNemar test; with k subjects the smallest p it can reach is 2^(1−k).

A success rate's cluster interval is never reported narrower than its Wilson interval (the interval if the
episodes were independent): a percentile bootstrap has no width at 0 % or 100 %, and clustering adds uncertainty.
"""

from __future__ import annotations

import itertools
from typing import Any, Sequence

import numpy as np

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20261217
SIGN_FLIP_EXACT_MAX = 16  # subjects with d != 0 up to which all 2^k sign patterns are enumerated
SIGN_FLIP_DRAWS = 20_000


def subject_of(record: dict[str, Any]) -> Any:
    """The cluster of a record: its plan's subject (a record without one is its own cluster)."""
    subject = (record.get("plan") or {}).get("subject")
    return ("episode", record.get("key")) if subject is None else int(subject)


def is_clustered(clusters: Sequence[Any]) -> bool:
    """Whether some cluster holds more than one item."""
    return len(set(clusters)) < len(clusters)


def cluster_sums(values: np.ndarray, clusters: Sequence[Any]) -> np.ndarray:
    """Per-cluster sums of ``values`` (rows: items; columns kept), clusters in order of first appearance."""
    values = np.asarray(values, dtype=float)
    order = {c: i for i, c in enumerate(dict.fromkeys(clusters))}
    out = np.zeros((len(order), *values.shape[1:]))
    np.add.at(out, np.array([order[c] for c in clusters], dtype=int), values)
    return out


def bootstrap_ratio(numerator: np.ndarray, denominator: np.ndarray, clusters: Sequence[Any] | None,
                    rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES) -> np.ndarray:
    """Bootstrap draws of Σ numerator / Σ denominator, resampling clusters (``None``: every item its own).

    Returns:
        The finite draws (a resample whose denominator sums to 0 is dropped).
    """
    num, den = np.asarray(numerator, dtype=float), np.asarray(denominator, dtype=float)
    if clusters is not None:
        sums = cluster_sums(np.stack([num, den], axis=1), clusters)
        num, den = sums[:, 0], sums[:, 1]
    k = num.size
    idx = rng.integers(0, k, size=(resamples, k))
    with np.errstate(divide="ignore", invalid="ignore"):
        draws = num[idx].sum(axis=1) / den[idx].sum(axis=1)
    return draws[np.isfinite(draws)]


def percentile_interval(draws: np.ndarray) -> tuple[float | None, float | None]:
    """The 95 % percentile interval of bootstrap draws (None, None without draws)."""
    if not np.asarray(draws).size:
        return None, None
    low, high = np.percentile(draws, [2.5, 97.5])
    return float(low), float(high)


def success_interval(successes: Sequence[bool], clusters: Sequence[Any], wilson: tuple[float, float],
                     seed: int = BOOTSTRAP_SEED) -> tuple[tuple[float, float], str]:
    """The 95 % interval of a success rate and the method that gave it.

    Args:
        successes: per-episode outcomes.
        clusters: per-episode subject (:func:`subject_of`).
        wilson: the rate's Wilson interval (used as is without clustering, as the floor with it).
        seed: the bootstrap's seed.

    Returns:
        ((low, high), method): ``wilson`` when no subject has two episodes, ``wilson (one subject)`` when all
        episodes are one subject's (nothing to resample), else ``cluster bootstrap (k subjects)``.
    """
    k = len(set(clusters))
    if not is_clustered(clusters):
        return wilson, "wilson"
    if k < 2:
        return wilson, "wilson (one subject)"
    s = np.asarray(successes, dtype=float)
    low, high = percentile_interval(bootstrap_ratio(s, np.ones_like(s), clusters, np.random.default_rng(seed)))
    return (min(low, wilson[0]), max(high, wilson[1])), f"cluster bootstrap ({k} subjects)"


def sign_flip_p(differences: Sequence[float], seed: int = BOOTSTRAP_SEED) -> float | None:
    """Two-sided p of the subject-level sign-flip test of Σ d = 0 (None when every d is 0)."""
    d = np.asarray([x for x in differences if x != 0], dtype=float)
    if not d.size:
        return None
    observed = abs(d.sum())
    if d.size <= SIGN_FLIP_EXACT_MAX:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=d.size)))
        return float(np.mean(np.abs(signs @ d) >= observed - 1e-9))
    signs = np.random.default_rng(seed).choice((1.0, -1.0), size=(SIGN_FLIP_DRAWS, d.size))
    extreme = int(np.count_nonzero(np.abs(signs @ d) >= observed - 1e-9))
    return (extreme + 1) / (SIGN_FLIP_DRAWS + 1)  # the observed pattern counts (Phipson & Smyth 2010)
