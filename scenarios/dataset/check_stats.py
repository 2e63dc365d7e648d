"""The statistics checks of ``forceu dataset check`` (``meta/stats.json``): a mixin of its checker.

Every feature needs its statistics as an object of lists (``scenarios.dataset.meta``), of the right length and
count, finite, ordered (min <= mean <= max, std >= 0), images in [0, 1], and the numeric ones equal to the
statistics recomputed from the data files the checker read.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from scenarios.dataset import layout as L
from scenarios.dataset import meta
from scenarios.dataset.stats import STAT_KEYS, numeric_stats

STATS_RTOL, STATS_ATOL = 1e-4, 1e-6  # stats.json against statistics recomputed from the data (float32 columns)


class StatsChecks:
    """``check_stats`` and its helpers; the checker provides ``root``, ``problem``, ``_read``, ``numeric`` and
    ``numeric_complete``."""

    def check_stats(self, info: dict) -> None:
        path = self.root / L.STATS_PATH
        if not path.exists():
            self.problem(L.STATS_PATH, "missing")
            return
        stats = self._read(L.STATS_PATH, meta.read_json_object)
        if stats is None:
            return
        for name, ft in info["features"].items():
            if name not in stats:
                self.problem(L.STATS_PATH, f"no statistics of {name!r}")
                continue
            problem = meta.stats_entry_problem(name, stats[name], STAT_KEYS)
            if problem is not None:
                self.problem(L.STATS_PATH, problem)
                continue
            want = ft["shape"][-1] if ft["dtype"] == "image" else int(np.prod(ft["shape"]))
            if len(stats[name]["mean"]) != want:
                self.problem(L.STATS_PATH, f"{name!r} mean has {len(stats[name]['mean'])} entries, expected {want}")
                continue
            if stats[name]["count"] != [info["total_frames"]]:
                self.problem(L.STATS_PATH, f"{name!r} count {stats[name]['count']}, expected "
                             f"[{info['total_frames']}]")
            if self._stats_values_ok(name, stats[name], ft["dtype"] == "image") and ft["dtype"] != "image":
                self._stats_match_data(name, stats[name])

    def _stats_values_ok(self, name: str, entry: dict, image: bool) -> bool:
        """Every statistic a finite number, std >= 0, min <= mean <= max, image statistics in [0, 1]."""
        values = {}
        for key in STAT_KEYS:
            try:
                values[key] = np.asarray(entry[key], dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                self.problem(L.STATS_PATH, f"{name!r} {key} is not a list of numbers")
                return False
            if not np.all(np.isfinite(values[key])):
                self.problem(L.STATS_PATH, f"{name!r} {key} has non-finite values (NaN or inf): training would "
                             "normalise by them; recompute the statistics (collect again)")
                return False
        if values["min"].shape != values["mean"].shape or values["max"].shape != values["mean"].shape:
            self.problem(L.STATS_PATH, f"{name!r} min, mean and max have different lengths")
            return False
        if np.any(values["std"] < 0) or np.any(values["min"] > values["mean"]) or np.any(values["mean"] > values["max"]):
            self.problem(L.STATS_PATH, f"{name!r}: needs std >= 0 and min <= mean <= max")
            return False
        if image and (np.any(values["min"] < 0) or np.any(values["max"] > 1)):
            self.problem(L.STATS_PATH, f"{name!r}: image statistics must lie in [0, 1] (pixels / 255)")
            return False
        return True

    def _stats_match_data(self, name: str, entry: dict) -> None:
        """The numeric statistics must be those of the data files (recomputed here), e.g. not a mean of 1e9."""
        if not self.numeric_complete or name not in self.numeric:
            return
        chunks = [c.combine_chunks() for c in self.numeric[name]]
        flat = [c.flatten() if pa.types.is_fixed_size_list(c.type) else c for c in chunks]
        width = chunks[0].type.list_size if pa.types.is_fixed_size_list(chunks[0].type) else 1
        data = np.concatenate([f.to_numpy(zero_copy_only=False) for f in flat]).reshape(-1, width)
        if len(data) == 0:
            return
        actual = numeric_stats(data)
        for key in ("min", "max", "mean", "std"):
            stored, real = np.asarray(entry[key], float).reshape(-1), np.asarray(actual[key], float)
            if stored.shape == real.shape and not np.allclose(stored, real, rtol=STATS_RTOL, atol=STATS_ATOL):
                i = int(np.argmax(np.abs(stored - real)))
                self.problem(L.STATS_PATH, f"{name!r} {key} differs from the data's (component {i}: {stored[i]:.6g} "
                             f"in stats.json, {real[i]:.6g} in the data files)")
