"""``forceu dataset check``: verify a dataset's layout, counts, checksums and contents; name what is wrong.

Every problem is reported as ``<file>: <what is wrong>``; checks that depend on an unreadable file are
skipped for it (the unreadable file is the problem reported).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from scenarios.dataset import layout as L
from scenarios.dataset import meta
from scenarios.dataset.errors import DatasetError
from scenarios.dataset.features import CODEBASE_V3, CODEBASE_V21, INDEX_FEATURES, frame_features
from scenarios.dataset.check_data import DataChecks
from scenarios.dataset.check_stats import StatsChecks

INFO_KEYS = ("codebase_version", "total_episodes", "total_frames", "total_tasks", "fps", "data_path", "features")
DECODE_MODES = ("none", "ends", "all")


@dataclass
class CheckReport:
    """What ``check_dataset`` found."""

    root: str
    format: str | None = None
    episodes: int = 0
    frames: int = 0
    files_hashed: int = 0
    images_decoded: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        return {**asdict(self), "ok": self.ok}


class _Checker(DataChecks, StatsChecks):
    def __init__(self, root: Path, decode: str):
        self.root, self.decode = root, decode
        self.report = CheckReport(str(root))
        self.numeric: dict[str, list] = {}  # numeric columns of every data file read, for check_stats
        self.numeric_complete = True  # False once a data file could not be read whole

    def problem(self, where: str, what: str) -> None:
        self.report.problems.append(f"{where}: {what}")

    def _read(self, rel: str, reader):
        """``reader(path)`` of a meta file, or None with its DatasetError reported as the file's problem."""
        path = self.root / rel
        try:
            return reader(path)
        except DatasetError as exc:
            self.problem(rel, str(exc).removeprefix(f"{path}: "))
            return None

    def run(self, meta_only: bool = False) -> CheckReport:
        info = self.check_info()
        if not meta_only:
            self.check_manifest()
        if info is None:
            return self.report
        v3 = info["codebase_version"] == CODEBASE_V3
        tasks = self.check_tasks_v3(info) if v3 else self.check_tasks_v21(info)
        episodes = self.check_episodes_v3(info, tasks) if v3 else self.check_episodes_v21(info, tasks)
        if episodes is not None and not meta_only:
            self.check_data(info, episodes, tasks)
        self.numeric_complete = self.numeric_complete and not meta_only  # no data read: stats unmatched
        self.check_stats(info)
        return self.report

    # -- meta ------------------------------------------------------------------------------------------
    def check_info(self) -> dict | None:
        path = self.root / L.INFO_PATH
        if not path.exists():
            self.problem(L.INFO_PATH, f"missing; {self.root} is not a LeRobot dataset (or its collection was "
                         "interrupted: run the same forceu collect again)")
            return None
        info = self._read(L.INFO_PATH, meta.read_json_object)
        if info is None:
            return None
        missing = [k for k in INFO_KEYS if k not in info]
        if missing:
            self.problem(L.INFO_PATH, f"lacks keys {missing}")
            return None
        problem = meta.info_problem(info) or meta.features_problem(info["features"])
        if problem is not None:  # every later check reads these
            self.problem(L.INFO_PATH, problem)
            return None
        if info["codebase_version"] not in (CODEBASE_V3, CODEBASE_V21):
            self.problem(L.INFO_PATH, f"codebase_version {info['codebase_version']!r}; valid: {CODEBASE_V3}, "
                         f"{CODEBASE_V21}")
            return None
        for name, ft in info["features"].items():
            if not {"dtype", "shape", "names"} <= set(ft):
                self.problem(L.INFO_PATH, f"feature {name!r} lacks dtype/shape/names")
        for name in INDEX_FEATURES:
            if name not in info["features"]:
                self.problem(L.INFO_PATH, f"features lack LeRobot's {name!r}")
        self._check_twin_features(info["features"])
        self.report.format = info["codebase_version"]
        self.report.episodes, self.report.frames = info["total_episodes"], info["total_frames"]
        return info

    def _check_twin_features(self, features: dict) -> None:
        """The features the twin records (``frame_features``) must all be there, by name and dtype; others are
        reported too (a renamed feature shows as one missing and one unknown)."""
        required = {f.name: f for f in frame_features()}
        missing = [n for n in required if n not in features]
        unknown = [n for n in features if n not in required and n not in INDEX_FEATURES]
        if missing:
            self.problem(L.INFO_PATH, f"features lack {missing}, which forceu's loaders and training need"
                         + (f"; it has features forceu does not record: {unknown} (renamed?)" if unknown else ""))
        elif unknown:
            self.problem(L.INFO_PATH, f"features forceu does not record: {unknown}; valid: {sorted(required)}")
        for name, feature in required.items():
            ft = features.get(name)
            if isinstance(ft, dict) and "dtype" in ft and ft["dtype"] != feature.dtype:
                self.problem(L.INFO_PATH, f"feature {name!r} has dtype {ft['dtype']!r}, expected {feature.dtype!r}")
            elif isinstance(ft, dict) and not feature.is_image and list(ft.get("shape", [])) != list(feature.shape):
                self.problem(L.INFO_PATH, f"feature {name!r} has shape {ft.get('shape')}, expected "
                             f"{list(feature.shape)}")

    def check_manifest(self) -> None:
        path = self.root / L.MANIFEST_PATH
        if not path.exists():
            self.problem(L.MANIFEST_PATH, "missing: no checksums to verify (not written by forceu collect?)")
            return
        manifest = self._read(L.MANIFEST_PATH, meta.read_json_object)
        if manifest is None:  # every file would show as "not listed": the unreadable manifest is the problem
            return
        files = manifest.get("files", {})
        bad = not isinstance(files, dict) or any(
            not isinstance(w, dict) or not isinstance(w.get("bytes"), int) or not isinstance(w.get("sha256"), str)
            for w in files.values())
        if bad:
            self.problem(L.MANIFEST_PATH, "'files' must map each path to {bytes, sha256}; rewrite it with "
                         "forceu collect (the same command again)")
            return
        for rel, want in files.items():
            p = self.root / rel
            if not p.exists():
                self.problem(rel, "missing (listed in the manifest)")
                continue
            size = p.stat().st_size
            if size != want["bytes"]:
                self.problem(rel, f"{size} bytes, the manifest says {want['bytes']} "
                             f"({'truncated' if size < want['bytes'] else 'grown'})")
            elif L.sha256_file(p) != want["sha256"]:
                self.problem(rel, "SHA-256 differs from the manifest (the file was modified or corrupted)")
            self.report.files_hashed += 1
        listed = set(files) | {L.MANIFEST_PATH}
        for folder in ("meta", "data", "videos"):
            for p in sorted((self.root / folder).rglob("*")) if (self.root / folder).exists() else []:
                rel = str(p.relative_to(self.root))
                if p.is_file() and rel not in listed:
                    self.problem(rel, "not listed in the manifest (left over or added by hand)")

    def _read_parquet(self, rel: str, columns: list[str] | None = None) -> pa.Table | None:
        try:
            return pq.read_table(self.root / rel, columns=columns)
        except (OSError, pa.ArrowException) as exc:
            self.problem(rel, f"cannot be read as parquet ({exc})")
            return None

    def check_tasks_v3(self, info: dict) -> list[str] | None:
        if not (self.root / L.V3_TASKS_PATH).exists():
            self.problem(L.V3_TASKS_PATH, "missing")
            return None
        table = self._read_parquet(L.V3_TASKS_PATH)
        if table is None:
            return None
        if not {"task_index", "task"} <= set(table.column_names):
            self.problem(L.V3_TASKS_PATH, f"columns {table.column_names}; needs task_index and task")
            return None
        return self._tasks(L.V3_TASKS_PATH, table.column("task_index").to_pylist(),
                           table.column("task").to_pylist(), info)

    def check_tasks_v21(self, info: dict) -> list[str] | None:
        if not (self.root / L.V21_TASKS_PATH).exists():
            self.problem(L.V21_TASKS_PATH, "missing")
            return None
        rows = self._read(L.V21_TASKS_PATH, meta.read_jsonl)
        if rows is None:
            return None
        return self._tasks(L.V21_TASKS_PATH, [r.get("task_index") for r in rows], [r.get("task") for r in rows],
                           info)

    def _tasks(self, rel: str, indices: list, prompts: list, info: dict) -> list[str] | None:
        if indices != list(range(len(indices))):
            self.problem(rel, f"task_index must be 0..{len(indices) - 1} in order, got {indices}")
            return None
        if len(prompts) != info["total_tasks"]:
            self.problem(rel, f"{len(prompts)} tasks, info.json total_tasks says {info['total_tasks']}")
        return prompts

    def _episodes_common(self, rel: str, rows: list[dict], info: dict, tasks: list[str] | None) -> bool:
        problem = meta.episode_rows_problem(rows)
        if problem is not None:
            self.problem(rel, problem)
            return False
        indices = [r.get("episode_index") for r in rows]
        if indices != list(range(len(rows))):
            self.problem(rel, "episode_index must be 0..N-1 in order")
            return False
        if len(rows) != info["total_episodes"]:
            self.problem(rel, f"{len(rows)} episodes, info.json total_episodes says {info['total_episodes']}")
        frames = sum(int(r.get("length", 0)) for r in rows)
        if frames != info["total_frames"]:
            self.problem(rel, f"episode lengths sum to {frames} frames, info.json total_frames says "
                         f"{info['total_frames']}")
        missing = [k for k in ("tasks", "length", *L.EPISODE_META_COLUMNS) if rows and k not in rows[0]]
        if missing:
            self.problem(rel, f"episodes lack columns {missing}")
        for r in rows:
            if tasks is not None and any(t not in tasks for t in r.get("tasks", [])):
                self.problem(rel, f"episode {r['episode_index']} names a task not in the tasks table")
        return True

    def check_episodes_v3(self, info: dict, tasks: list[str] | None) -> list[dict] | None:
        paths = sorted((self.root / "meta" / "episodes").glob("*/*.parquet"))
        if not paths:
            self.problem("meta/episodes", "no episodes parquet files")
            return None
        rows: list[dict] = []
        for path in paths:
            rel = str(path.relative_to(self.root))
            table = self._read_parquet(rel)
            if table is None:
                return None
            cols = [c for c in table.column_names if not c.startswith("stats/")]
            missing = [c for c in L.V3_EPISODE_COLUMNS if c not in cols]
            if missing:
                self.problem(rel, f"lacks LeRobot columns {missing}")
                return None
            rows.extend(table.select(cols).to_pylist())
        rel = "meta/episodes"
        if not self._episodes_common(rel, rows, info, tasks):
            return None
        start = 0
        for r in rows:
            if r["dataset_from_index"] != start or r["dataset_to_index"] != start + r["length"]:
                self.problem(rel, f"episode {r['episode_index']}: dataset_from/to_index {r['dataset_from_index']}"
                             f"..{r['dataset_to_index']}, expected {start}..{start + r['length']}")
                return None
            start += r["length"]
            r["_file"] = info["data_path"].format(chunk_index=r["data/chunk_index"], file_index=r["data/file_index"])
        return rows

    def check_episodes_v21(self, info: dict, tasks: list[str] | None) -> list[dict] | None:
        path = self.root / L.V21_EPISODES_PATH
        if not path.exists():
            self.problem(L.V21_EPISODES_PATH, "missing")
            return None
        rows = self._read(L.V21_EPISODES_PATH, meta.read_jsonl)
        if rows is None or not self._episodes_common(L.V21_EPISODES_PATH, rows, info, tasks):
            return None
        stats_path = self.root / L.V21_EPISODES_STATS_PATH
        if not stats_path.exists():
            self.problem(L.V21_EPISODES_STATS_PATH, f"missing; needs one line per episode ({len(rows)})")
        else:
            episode_stats = self._read(L.V21_EPISODES_STATS_PATH, meta.read_jsonl)
            if episode_stats is not None and len(episode_stats) != len(rows):
                self.problem(L.V21_EPISODES_STATS_PATH, f"{len(episode_stats)} lines, not one per episode "
                             f"({len(rows)})")
        start = 0
        for r in rows:
            r["dataset_from_index"], r["dataset_to_index"] = start, start + r["length"]
            start += r["length"]
            r["_file"] = info["data_path"].format(episode_chunk=r["episode_index"] // info.get("chunks_size", 1000),
                                                  episode_index=r["episode_index"])
        return rows


def check_dataset(root: str | Path, decode: str = "ends") -> CheckReport:
    """Verify a dataset directory (either layout).

    Args:
        root: the dataset directory.
        decode: which images to decode: ``none``, ``ends`` (first and last frame of each episode) or ``all``.

    Returns:
        The report; ``report.ok`` is True when no problem was found.
    """
    if decode not in DECODE_MODES:
        raise ValueError(f"unknown decode mode {decode!r}; valid: {', '.join(DECODE_MODES)}")
    return _Checker(Path(root), decode).run()


def check_dataset_meta(root: str | Path) -> CheckReport:
    """The meta-file checks of ``check_dataset`` alone (info, tasks, episodes, stats; no checksums, no data
    files): what ``forceu train`` runs on each ``--data`` before reading it, in well under a second."""
    return _Checker(Path(root), "none").run(meta_only=True)
