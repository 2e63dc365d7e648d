"""Paired comparisons of two arms over the same episodes (common random numbers), and the paper's numbers.

Every arm of a sweep runs the same episodes (subject, start, conditions, seed), so two arms are compared episode by
episode rather than by overlapping intervals:

* **success** — the difference of success rates [percentage points] with the exact McNemar test: under "no
  difference" the discordant episodes (one arm succeeds, the other not) split 50/50, so the two-sided p-value is
  ``min(1, 2 · P(X ≤ min(b, c)))`` for X ~ Binomial(b + c, ½) (McNemar 1947; the exact form, Fagerland et al.,
  BMC Med Res Methodol 2013, for the small counts of a 45-trial protocol);
* **timesteps** — over the episodes both arms solved: the relative difference of the mean timesteps, with a paired
  bootstrap 95 % interval (episodes resampled with replacement, 2000 resamples, percentile interval; Efron &
  Tibshirani 1993);
* **force** — the mean difference of the per-episode peak force and of the per-episode fraction of contact time in
  3–8 N, with paired bootstrap intervals.

Where the common episodes hold several of some subject (the paper protocol: 75 per subject; the population
protocol: five), the episodes are not independent, and every figure resamples **subjects** instead
(``scenarios.report.clustered``): the success difference's interval by the cluster bootstrap, its p by the
subject-level sign-flip test (the exact McNemar test when each subject has one episode), the timesteps and force
intervals by the cluster bootstrap. ``method`` says which (``episodes`` or ``subjects (k)``); the McNemar counts
and p are kept either way.

The bootstrap generator is seeded, so a report is reproducible bit for bit.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from scenarios.report.clustered import (BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, bootstrap_ratio, cluster_sums,
                                        is_clustered, percentile_interval, sign_flip_p, subject_of)

# The paper (Wu et al., ACM MM 2026; ../shared/seed): Table 2 (ablation on π0.5, success per task 1–5 and average
# [%]) and Table 1 (timesteps per task 1–5 and average), by the twin's preset names.
PAPER_SUCCESS = {
    "pi0.5": (80.0, 66.7, 62.2, 68.9, 84.4, 72.4),
    "pi0.5+us": (84.4, 71.1, 71.1, 84.4, 91.1, 80.4),
    "pi0.5+us+f": (91.1, 77.8, 80.0, 91.1, 97.8, 87.6),
    "forceu-vla": (97.8, 86.7, 84.4, 97.8, 100.0, 93.3),
}
PAPER_TIMESTEPS = {
    "pi0": (593, 831, 611, 557, 399, 598.2),
    "pi0+us": (461, 735, 601, 457, 351, 521.0),
    "pi0+us+f": (420, 702, 586, 410, 342, 492.0),
    "pi0+us+f+s": (414, 695, 536, 435, 328, 481.6),
    "forcevla": (450, 742, 669, 466, 365, 538.4),
    "pi0.5": (580, 645, 532, 440, 301, 499.6),
    "pi0.5+us": (423, 576, 476, 351, 287, 422.6),
    "pi0.5+us+f": (351, 563, 447, 274, 260, 379.0),
    "forceu-vla": (329, 528, 419, 237, 243, 351.2),
}
# The paper's claims a paired comparison can test: (arm preset, baseline preset, what, the paper's value).
PAPER_CLAIMS = (
    ("pi0.5+us", "pi0.5", "success_pts", 8.0, "US: +8.0 points success (Table 2)"),
    ("pi0.5+us+f", "pi0.5+us", "success_pts", 7.2, "FUSFM: +7.2 points success (Table 2)"),
    ("forceu-vla", "pi0.5+us+f", "success_pts", 5.7, "SAMM: +5.7 points success (Table 2)"),
    ("forceu-vla", "pi0.5", "timesteps_rel", -0.297, "ForceU-VLA vs π0.5: −29.7 % timesteps (Table 1)"),
    ("forceu-vla", "forcevla", "success_pts", 50.2, "ForceU-VLA vs ForceVLA: +50.2 points success (Fig. 4)"),
    ("forceu-vla", "forcevla", "timesteps_rel", -0.348, "ForceU-VLA vs ForceVLA: −34.8 % timesteps (Table 1)"),
    ("forceu-vla", "pi0+us+f+s", "success_pts", 35.1, "ForceU-VLA vs π0+US+F+S: +35.1 points success (Fig. 4)"),
    ("forceu-vla", "pi0", "timesteps_rel", -0.413, "ForceU-VLA vs π0: −41.3 % timesteps (Table 1)"),
)


class Interval(NamedTuple):
    """A point estimate with its 95 % interval (None where there is nothing to estimate)."""

    value: float | None
    low: float | None
    high: float | None
    n: int


class PairedComparison(NamedTuple):
    """Arm ``a`` minus arm ``b`` over their common episodes."""

    a: str
    b: str
    episodes: int
    success_pts: float | None  # a's success rate minus b's [percentage points]
    a_only: int  # episodes only a solved (McNemar's b)
    b_only: int  # episodes only b solved (McNemar's c)
    mcnemar_p: float | None
    timesteps_rel: Interval  # mean timesteps of a / of b − 1, over episodes both solved
    peak_force_n: Interval  # mean per-episode peak force difference [N]
    in_band_pts: Interval  # mean per-episode in-band fraction difference [points]
    success_ci: Interval = Interval(None, None, None, 0)  # success_pts with its 95 % bootstrap interval
    p_value: float | None = None  # the method's test: mcnemar_p (episodes) or the sign-flip test (subjects)
    method: str = "episodes"  # "episodes", or "subjects (k)" when the episodes cluster on k subjects


def mcnemar_exact(a_only: int, b_only: int) -> float | None:
    """Two-sided exact McNemar p-value from the discordant counts (None without discordant pairs)."""
    n = a_only + b_only
    if n == 0:
        return None
    k = min(a_only, b_only)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0 ** n
    return min(1.0, 2.0 * tail)


def _bootstrap(stat, columns: tuple[np.ndarray, ...], rng: np.random.Generator) -> Interval:
    n = len(columns[0])
    if n == 0:
        return Interval(None, None, None, 0)
    value = stat(*columns)
    if n == 1:
        return Interval(float(value), None, None, 1)
    idx = rng.integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))
    draws = np.array([stat(*(c[i] for c in columns)) for i in idx])
    draws = draws[np.isfinite(draws)]
    low, high = (np.percentile(draws, [2.5, 97.5]) if draws.size else (None, None))
    return Interval(float(value), None if low is None else float(low), None if high is None else float(high), n)


def _peak(record: dict) -> float | None:
    value = (record.get("force") or {}).get("peak_n")
    return None if value is None else float(value)


def _in_band(record: dict) -> float | None:
    value = (record.get("force") or {}).get("in_band_frac")
    return None if value is None else float(value)


def _pairs(ra: list[dict], rb: list[dict], value) -> tuple[np.ndarray, np.ndarray, list]:
    """(a's values, b's values, subjects) over the common episodes where both have ``value(record)``."""
    rows = [(value(x), value(y), subject_of(x)) for x, y in zip(ra, rb)]
    rows = [r for r in rows if r[0] is not None and r[1] is not None]
    return (np.array([r[0] for r in rows], float), np.array([r[1] for r in rows], float), [r[2] for r in rows])


def _steps(record: dict) -> float | None:
    value = record["metrics"].get("timesteps") if record["success"] else None
    return float(value) if value else None


def _cluster_interval(num: np.ndarray, den: np.ndarray, clusters: list, rng: np.random.Generator,
                      offset: float = 0.0) -> Interval:
    """Σ num / Σ den (+ offset) with its cluster-bootstrap percentile interval."""
    if not num.size:
        return Interval(None, None, None, 0)
    low, high = percentile_interval(bootstrap_ratio(num, den, clusters, rng))
    return Interval(float(num.sum() / den.sum()) + offset, None if low is None else low + offset,
                    None if high is None else high + offset, int(num.size))


def _by_subjects(ra: list[dict], rb: list[dict], sa: np.ndarray, sb: np.ndarray, clusters: list,
                 rng: np.random.Generator) -> tuple[Interval, Interval, Interval, Interval, float | None]:
    """The paired figures resampling subjects: timesteps, peak, in-band, success (with the sign-flip p)."""
    ta, tb, ct = _pairs(ra, rb, _steps)
    pa, pb, cp = _pairs(ra, rb, _peak)
    ba, bb, cb = _pairs(ra, rb, _in_band)
    steps = _cluster_interval(ta, tb, ct, rng, offset=-1.0)
    peak = _cluster_interval(pa - pb, np.ones_like(pa), cp, rng)
    band = _cluster_interval(100.0 * (ba - bb), np.ones_like(ba), cb, rng)
    diff = 100.0 * (sa.astype(float) - sb.astype(float))
    success = _cluster_interval(diff, np.ones_like(diff), clusters, rng)
    p = sign_flip_p(cluster_sums(sa.astype(float) - sb.astype(float), clusters).tolist())
    return steps, peak, band, success, p


def compare_pair(records: list[dict], a: str, b: str) -> PairedComparison:
    """Arm ``a`` against arm ``b`` over the episodes (``episode_id``) both recorded; by subjects where the episodes
    cluster on two or more subjects with several episodes (see the module docstring), else by episodes."""
    by_arm: dict[str, dict[str, dict]] = {a: {}, b: {}}
    for r in records:
        if r["arm"] in by_arm:
            by_arm[r["arm"]][r["episode_id"]] = r
    common = sorted(set(by_arm[a]) & set(by_arm[b]))
    ra, rb = [by_arm[a][e] for e in common], [by_arm[b][e] for e in common]
    sa = np.array([bool(r["success"]) for r in ra])
    sb = np.array([bool(r["success"]) for r in rb])
    a_only, b_only = int(np.sum(sa & ~sb)), int(np.sum(~sa & sb))
    pts = 100.0 * float(sa.mean() - sb.mean()) if common else None
    mcnemar = mcnemar_exact(a_only, b_only)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    clusters = [subject_of(r) for r in ra]
    if is_clustered(clusters) and len(set(clusters)) >= 2:
        steps, peak, band, success, p = _by_subjects(ra, rb, sa, sb, clusters, rng)
        return PairedComparison(a, b, len(common), pts, a_only, b_only, mcnemar, steps, peak, band, success, p,
                                f"subjects ({len(set(clusters))})")
    ta, tb, _ = _pairs(ra, rb, _steps)
    steps = _bootstrap(lambda x, y: x.mean() / y.mean() - 1.0, (ta, tb), rng)
    pa, pb, _ = _pairs(ra, rb, _peak)
    peak = _bootstrap(lambda x, y: float(np.mean(x - y)), (pa, pb), rng)
    ba, bb, _ = _pairs(ra, rb, _in_band)
    band = _bootstrap(lambda x, y: float(np.mean(x - y)), (100.0 * ba, 100.0 * bb), rng)
    success = _bootstrap(lambda x, y: float(np.mean(x - y)), (100.0 * sa, 100.0 * sb), rng)
    return PairedComparison(a, b, len(common), pts, a_only, b_only, mcnemar, steps, peak, band, success, mcnemar)


def as_dict(c: PairedComparison) -> dict[str, Any]:
    """A comparison as JSON-ready nested dicts."""
    out = c._asdict()
    for key in ("timesteps_rel", "peak_force_n", "in_band_pts", "success_ci"):
        out[key] = getattr(c, key)._asdict()
    return out
