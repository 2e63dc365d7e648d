"""The data-file checks of ``forceu dataset check`` (``data/``): a mixin of its checker.

Each data file its episodes point to must exist and be readable parquet, with every feature's column of the type
info.json gives and one row per frame; per episode, the index columns count as expected, timestamps are
frame_index / fps, numbers are finite and stage labels are 0 or 1; the images asked for (``decode``: the first and
last frame of each episode, or all) decode at the size and mode info.json gives.
"""

from __future__ import annotations

import io

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

from scenarios.dataset import meta
from scenarios.dataset.features import arrow_type


class DataChecks:
    """``check_data`` and its helpers; the checker provides ``root``, ``decode``, ``problem``, ``report``,
    ``numeric`` and ``numeric_complete``."""

    def check_data(self, info: dict, episodes: list[dict], tasks: list[str] | None) -> None:
        """Check every data file the episodes point to (what is checked: the module docstring)."""
        by_file: dict[str, list[dict]] = {}
        for r in episodes:
            by_file.setdefault(r["_file"], []).append(r)
        features = info["features"]
        for rel, eps in by_file.items():
            path = self.root / rel
            if not path.exists():
                self.problem(rel, f"missing (episodes {eps[0]['episode_index']}..{eps[-1]['episode_index']} point "
                             "to it)")
                self.numeric_complete = False
                continue
            try:
                pf = pq.ParquetFile(path)
            except (OSError, pa.ArrowException) as exc:
                self.problem(rel, f"cannot be read as parquet ({exc})")
                self.numeric_complete = False
                continue
            schema = pf.schema_arrow
            for name, ft in features.items():
                if name not in schema.names:
                    self.problem(rel, f"lacks column {name!r}")
                elif schema.field(name).type != arrow_type(ft["dtype"], ft["shape"]):
                    self.problem(rel, f"column {name!r} has type {schema.field(name).type}, info.json "
                                 f"({ft['dtype']}, {ft['shape']}) needs {arrow_type(ft['dtype'], ft['shape'])}")
            rows = sum(e["length"] for e in eps)
            if pf.metadata.num_rows != rows:
                self.problem(rel, f"{pf.metadata.num_rows} rows, its episodes have {rows} frames")
                self.numeric_complete = False
                continue
            numeric = [n for n, ft in features.items() if ft["dtype"] != "image" and n in schema.names]
            try:
                table = pf.read(columns=numeric)
            except (OSError, pa.ArrowException) as exc:
                self.problem(rel, f"cannot read its columns ({exc})")
                self.numeric_complete = False
                continue
            for name in numeric:
                self.numeric.setdefault(name, []).append(table.column(name))
            self._check_rows(rel, table, eps, info, tasks)
            if self.decode != "none":
                self._check_images(rel, pf, eps, features)

    def _check_rows(self, rel: str, table: pa.Table, eps: list[dict], info: dict, tasks: list[str] | None) -> None:
        col = {n: table.column(n).combine_chunks() for n in table.column_names}
        offset = 0
        for e in eps:
            n, ep = e["length"], e["episode_index"]
            sl = {k: v.slice(offset, n) for k, v in col.items()}
            offset += n
            checks = {
                "episode_index": np.full(n, ep),
                "frame_index": np.arange(n),
                "index": np.arange(e["dataset_from_index"], e["dataset_to_index"]),
            }
            if tasks is not None and e.get("tasks") and e["tasks"][0] in tasks:  # else reported with the episodes
                checks["task_index"] = np.full(n, tasks.index(e["tasks"][0]))
            for name, want in checks.items():
                if name in sl and not np.array_equal(sl[name].to_numpy(), want):
                    self.problem(rel, f"episode {ep}: column {name!r} is not {want[0]}..{want[-1]} as expected")
            if "timestamp" in sl:
                ts = sl["timestamp"].to_numpy()
                if np.max(np.abs(ts - np.arange(n) / info["fps"])) > 1e-4:
                    self.problem(rel, f"episode {ep}: timestamps are not frame_index / fps")
            for name, values in sl.items():
                flat = values.flatten() if pa.types.is_fixed_size_list(values.type) else values
                arr = flat.to_numpy(zero_copy_only=False)
                if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
                    self.problem(rel, f"episode {ep}: column {name!r} has non-finite values")
            if "stage" in sl and not np.all(np.isin(sl["stage"].to_numpy(), (0, 1))):
                self.problem(rel, f"episode {ep}: stage labels outside {{0, 1}}")

    def _check_images(self, rel: str, pf: pq.ParquetFile, eps: list[dict], features: dict) -> None:
        images = [n for n, ft in features.items() if ft["dtype"] == "image"]
        offset = 0
        wanted = []
        for e in eps:
            n = e["length"]
            wanted += list(range(offset, offset + n)) if self.decode == "all" else sorted({offset, offset + n - 1})
            offset += n
        try:
            table = pf.read(columns=images)
        except (OSError, pa.ArrowException) as exc:
            self.problem(rel, f"cannot read image columns ({exc})")
            return
        for name in images:
            h, w, c = features[name]["shape"]
            column = table.column(name)
            for row in wanted:
                value = column[row].as_py()
                try:
                    img = Image.open(io.BytesIO(value["bytes"]))
                    img.load()
                except Exception as exc:  # noqa: BLE001 - any decoder failure is the finding
                    self.problem(rel, f"row {row}: {name!r} is not a decodable image ({exc})")
                    continue
                mode = meta.IMAGE_CHANNELS[c]
                if img.size != (w, h) or img.mode != mode:
                    self.problem(rel, f"row {row}: {name!r} is {img.mode} {img.size[1]}x{img.size[0]}, info.json "
                                 f"says {mode} {h}x{w}")
                self.report.images_decoded += 1
