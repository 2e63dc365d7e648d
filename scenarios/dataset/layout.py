"""Path templates and file-level facts of the two LeRobotDataset layouts (v3.0 and v2.1).

v3.0 (lerobot >= 0.4): many episodes per file, ``data/chunk-XXX/file-YYY.parquet``,
``meta/episodes/chunk-XXX/file-YYY.parquet``, ``meta/tasks.parquet``, ``meta/stats.json``.
v2.1 (the lerobot openpi pins): one parquet per episode, ``data/chunk-XXX/episode_NNNNNN.parquet``,
``meta/episodes.jsonl``, ``meta/tasks.jsonl``, ``meta/episodes_stats.jsonl`` (and ``meta/stats.json``).
Both: ``meta/info.json``. forceu adds ``meta/forceu_manifest.json`` (file sizes, SHA-256, collection summary),
which LeRobot ignores.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from twin.io import atomic_write_json, atomic_write_text, json_safe

INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
MANIFEST_PATH = "meta/forceu_manifest.json"
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
V3_DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
V3_EPISODES_PATH = "meta/episodes/" + CHUNK_FILE + ".parquet"
V3_TASKS_PATH = "meta/tasks.parquet"
V3_VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
V21_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V21_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
V21_EPISODES_PATH = "meta/episodes.jsonl"
V21_TASKS_PATH = "meta/tasks.jsonl"
V21_EPISODES_STATS_PATH = "meta/episodes_stats.jsonl"
CHUNKS_SIZE = 1000  # files (v3) or episodes (v2.1) per chunk folder, LeRobot's default
DATA_FILE_MB = 100  # LeRobot's default data file size [MB]
VIDEO_FILE_MB = 200

# Columns of the v3 episodes table that LeRobot reads, then the forceu episode metadata.
V3_EPISODE_COLUMNS = ("episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                      "dataset_from_index", "dataset_to_index", "meta/episodes/chunk_index",
                      "meta/episodes/file_index")
EPISODE_META_COLUMNS = ("subject", "task", "task_id", "body_type", "lying_position", "start_direction",
                        "repetition", "attempt", "seed", "success", "source")


def write_json(path: Path, data: object) -> None:
    """Write JSON (indented, UTF-8) atomically."""
    atomic_write_json(path, data, indent=2)


def write_jsonl(path: Path, rows: list[dict]) -> None:
    """Write JSON lines atomically."""
    atomic_write_text(path, "".join(json.dumps(json_safe(r), ensure_ascii=False) + "\n" for r in rows))


def read_jsonl(path: Path) -> list[dict]:
    """The objects of a JSON-lines file (DatasetError naming the line when one is not an object)."""
    from scenarios.dataset.meta import read_jsonl as read_objects

    return read_objects(path)


def sha256_file(path) -> str:
    """SHA-256 hex digest of a file, read in 4 MiB blocks (the manifest's checksum)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()
