"""Structural checks of a dataset's meta files, shared by ``forceu dataset check``, ``describe`` and ``train``.

A meta file damaged by hand or by a tool (truncated, not an object, a list where LeRobot writes an object, a
number where it writes statistics) must give a sentence naming the file and what is wrong, not a KeyError deep
in a loader. Each function here either returns the parsed value or raises :class:`DatasetError`, or returns the
problem as a string (None: fine), for the checker to collect.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from scenarios.dataset.errors import DatasetError

IMAGE_CHANNELS = {3: "RGB", 1: "L"}  # channels of an image feature -> the PIL mode its PNGs decode to


def read_json(path: Path) -> Any:
    """Parse a JSON file; raises DatasetError naming the file (missing, not UTF-8, not JSON)."""
    try:
        return json.loads(Path(path).read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing") from None
    except IsADirectoryError:
        raise DatasetError(f"{path}: is a folder, not a JSON file") from None
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc}); truncated?") from None


def read_json_object(path: Path) -> dict[str, Any]:
    """``read_json`` of a file that must hold a JSON object."""
    value = read_json(path)
    if not isinstance(value, dict):
        raise DatasetError(f"{path}: holds a JSON {type(value).__name__}, expected an object")
    return value


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The objects of a JSON-lines file, one per non-blank line; raises DatasetError naming the line."""
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing") from None
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    rows = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{path}: line {number} is not valid JSON ({exc}); truncated?") from None
        if not isinstance(row, dict):
            raise DatasetError(f"{path}: line {number} holds a JSON {type(row).__name__}, expected an object")
        rows.append(row)
    return rows


def info_problem(info: dict[str, Any]) -> str | None:
    """What is wrong with info.json's scalar fields (types, ranges, the data path template), or None."""
    for key in ("codebase_version", "data_path"):
        if not isinstance(info.get(key), str):
            return f"{key} is {info.get(key)!r}, expected a string"
    for key in ("total_episodes", "total_frames", "total_tasks"):
        value = info.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            return f"{key} is {value!r}, expected an integer >= 0"
    fps, chunks = info.get("fps"), info.get("chunks_size", 1000)
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps < 1e6:
        return f"fps is {fps!r}, expected a positive number (15 for the twin)"
    if isinstance(chunks, bool) or not isinstance(chunks, int) or chunks < 1:
        return f"chunks_size is {chunks!r}, expected an integer >= 1"
    try:
        info["data_path"].format(chunk_index=0, file_index=0, episode_chunk=0, episode_index=0)
    except (KeyError, IndexError, ValueError, AttributeError):
        return (f"data_path {info['data_path']!r} is not a path template like "
                "'data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet'")
    return None


def episode_rows_problem(rows: list[dict[str, Any]]) -> str | None:
    """What is wrong with the episode rows' types (episode_index and length integers, tasks a list of strings)."""
    for r in rows:
        index, length, tasks = r.get("episode_index"), r.get("length", 0), r.get("tasks", [])
        if not isinstance(index, int) or not isinstance(length, int) or length < 0 or \
                not isinstance(tasks, list) or not all(isinstance(t, str) for t in tasks):
            return (f"episode {index!r}: episode_index and length must be integers (length >= 0) and tasks a list "
                    f"of strings; got {index!r}, {length!r}, {tasks!r}")
    return None


def features_problem(features: Any) -> str | None:
    """What is wrong with info.json's ``features`` (an object of {dtype, shape, names} objects), or None."""
    if not isinstance(features, dict):
        return f"features is a JSON {type(features).__name__}, expected an object of feature name -> feature"
    for name, ft in features.items():
        if not isinstance(ft, dict):
            return f"feature {name!r} is a JSON {type(ft).__name__}, expected an object with dtype, shape, names"
        shape = ft.get("shape")
        if not isinstance(ft.get("dtype"), str) or not isinstance(shape, list) or not all(
                isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in shape):
            return f"feature {name!r} needs a dtype string and a shape list of positive integers, got " \
                   f"dtype {ft.get('dtype')!r}, shape {shape!r}"
        if ft["dtype"] == "image" and (len(shape) != 3 or shape[-1] not in IMAGE_CHANNELS):
            return f"image feature {name!r} has shape {shape}; expected [height, width, channels] with " \
                   f"channels {' or '.join(map(str, IMAGE_CHANNELS))}"
    return None


def stats_entry_problem(name: str, entry: Any, keys: tuple[str, ...]) -> str | None:
    """What is wrong with the statistics of one feature (an object with ``keys``, each a list), or None."""
    if not isinstance(entry, dict):
        return f"{name!r} statistics are a JSON {type(entry).__name__}, expected an object with {list(keys)}"
    missing = [k for k in keys if k not in entry]
    if missing:
        return f"{name!r} lacks {missing}"
    scalar = [k for k in keys if not isinstance(entry[k], list)]
    if scalar:
        return f"{name!r} {scalar[0]} is a JSON {type(entry[scalar[0]]).__name__}, expected a list of numbers"
    return None
