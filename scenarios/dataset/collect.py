"""Collect expert demonstrations into a LeRobotDataset, in parallel, resumable after a kill at any moment.

Flow: plan -> (workers) run attempts of each entry until one succeeds, stage it atomically -> consolidate
all staged episodes into the chosen layout -> delete the staging folder. State lives only in files:

* ``DIR/.staging/<key>.parquet`` + ``<key>.json`` — a kept episode (the JSON commits it).
* ``DIR/.staging/<key>.a<k>.fail.json`` — a discarded attempt k (unsuccessful), so resumed runs count it
  and go on with attempt k+1 (its own seed).
* ``DIR/.staging/plan.json`` — seed base and image sizes; a resume with other values is refused.
* ``DIR/.collect.lock`` — an ``flock`` so two collections never share a directory.

Workers are spawned processes (PyBullet state must not be forked) that die with their parent (Linux
``PR_SET_PDEATHSIG``), so a killed collection leaves no orphan writing into the staging folder.
"""

from __future__ import annotations

import fcntl
import json
import shutil
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

from scenarios.dataset import layout as L
from scenarios.dataset.episode_file import encode_episode, scan_staging, write_failure, write_staged
from scenarios.dataset.errors import DatasetError, FrameError, PlanError
from scenarios.dataset.features import FORMATS, frame_features
from scenarios.dataset.sources import DEFAULT_MAX_DURATION_S, resolve_source
from scenarios.dataset.writer import consolidate
from scenarios.protocol.collection import PAPER_REPETITIONS, PAPER_SUBJECTS, PAPER_TASKS, PlanEntry, make_plan
from scenarios.sweep.pool import map_jobs, progress_bar
from twin import spec
from twin.tasks import TASKS
from twin.io import json_safe

STAGING_DIR = ".staging"
LOCK_FILE = ".collect.lock"


@dataclass
class CollectConfig:
    """What to collect and how.

    Attributes:
        out: the dataset directory.
        subjects, tasks, repetitions, episodes: the plan (``episodes`` keeps its first N entries).
        plan: an explicit plan instead (e.g. a DAgger round's, ``scenarios.dataset.dagger_plan``); the four
            fields above are then only recorded.
        workers: parallel worker processes (1 runs in this process).
        fmt: ``v3`` (LeRobot >= 0.4) or ``v2.1`` (openpi's pinned LeRobot).
        source: episode source name (see ``scenarios.dataset.sources``).
        base_seed: seeds are ``base_seed + f(subject, task, repetition, attempt)``.
        max_attempts: attempts per entry before it is given up (reported as missing).
        max_duration_s: time limit of one attempt [s] (an attempt not successful by then is discarded).
        keep_staging: keep ``.staging/`` after consolidation (doubles the disk use).
        png_level: zlib level of the PNG images.
        data_file_mb: v3 data file size limit [MB].
        progress: show a progress bar on stderr.
    """

    out: Path
    subjects: tuple[int, ...] = PAPER_SUBJECTS
    tasks: tuple[int, ...] = PAPER_TASKS
    repetitions: int = PAPER_REPETITIONS
    episodes: int | None = None
    workers: int = 1
    fmt: str = "v3"
    source: str = "expert"
    base_seed: int = 0
    max_attempts: int = 3
    max_duration_s: float = DEFAULT_MAX_DURATION_S
    keep_staging: bool = False
    png_level: int = 1
    data_file_mb: float = L.DATA_FILE_MB
    progress: bool = True
    camera_size: tuple[int, int] = spec.DEFAULT_CAMERA_SIZE
    us_size: tuple[int, int] = spec.DEFAULT_US_SIZE
    plan: tuple[PlanEntry, ...] | None = None


@dataclass
class CollectSummary:
    """The outcome of a collection (also stored in the manifest)."""

    out: str
    format: str
    planned: int
    kept: int
    discarded: int  # unsuccessful attempts, over this and earlier (killed) runs
    missing: list[str] = field(default_factory=list)  # plan entries without a success after max_attempts
    missing_reasons: dict[str, str] = field(default_factory=dict)  # key -> the last attempt's stop reason
    frames: int = 0
    episodes_run_now: int = 0
    wall_s: float = 0.0
    bytes_on_disk: int = 0
    already_complete: bool = False

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)



def _scalar_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """The metrics that are JSON scalars (nested values and non-finite numbers left out)."""
    return {k: v for k, v in json_safe(metrics).items() if isinstance(v, (bool, int, float, str))}


def run_entry(job: dict[str, Any]) -> dict[str, Any]:
    """Run attempts of one plan entry until one succeeds; stage the result. Runs in a worker process.

    Args:
        job: ``entry`` (PlanEntry fields), ``staging``, ``source``, ``base_seed``, ``first_attempt``,
            ``max_attempts``, ``max_duration_s``, ``camera_size``, ``us_size``, ``png_level``.

    Returns:
        ``{"key", "kept", "discarded", "frames", "wall_s"}``.
    """
    entry = PlanEntry(**job["entry"])
    staging = Path(job["staging"])
    source = resolve_source(job["source"])
    features = frame_features(tuple(job["camera_size"]), tuple(job["us_size"]))
    discarded, t0 = 0, time.perf_counter()
    for attempt in range(job["first_attempt"], job["max_attempts"]):
        seed = entry.seed(job["base_seed"], attempt)
        t_attempt = time.perf_counter()
        try:
            episode = source(entry, seed, max_duration_s=job["max_duration_s"])
        except Exception as exc:  # a crash of the runner is a bug to fix, not a discard: stop, name the episode
            tail = traceback.format_exc(limit=-3).strip().splitlines()
            raise DatasetError(f"episode source {job['source']!r} failed on {entry.key} (seed {seed}): {exc!r}\n"
                               + "\n".join(tail[-6:])) from None
        meta = {**entry.as_dict(), "task_id": entry.task, "task": TASKS[entry.task].name,
                "body_type": episode.body_type, "attempt": attempt, "seed": seed,
                "success": bool(episode.success), "source": getattr(episode, "source", "expert"),
                "metrics": _scalar_metrics(episode.metrics)}
        if not getattr(episode, "kept", episode.success):
            write_failure(staging, entry.key, attempt, {**meta, "length": len(episode.frames),
                                                        "final": not episode.retry,
                                                        "wall_s": time.perf_counter() - t_attempt})
            discarded += 1
            if not episode.retry:
                break
            continue
        try:
            encoded = encode_episode(episode.frames, features, png_level=job["png_level"])
        except FrameError as exc:
            raise FrameError(f"{entry.key} (seed {seed}): {exc}") from None
        write_staged(staging, entry.key, encoded, {**meta, "wall_s": time.perf_counter() - t_attempt})
        return {"key": entry.key, "kept": True, "discarded": discarded, "frames": encoded.length,
                "wall_s": time.perf_counter() - t0}
    return {"key": entry.key, "kept": False, "discarded": discarded, "frames": 0, "wall_s": time.perf_counter() - t0}



def _given_up(failures: list[dict], max_attempts: int) -> bool:
    return len(failures) >= max_attempts or any(f.get("final") for f in failures)


def _reason(failures: list[dict]) -> str:
    last = max(failures, key=lambda f: f["attempt"], default={}).get("metrics", {})
    return str(last.get("error") or last.get("stop_reason") or "unsuccessful")


def _check_plan_file(staging: Path, config: CollectConfig) -> None:
    want = {"base_seed": config.base_seed, "camera_size": list(config.camera_size),
            "us_size": list(config.us_size), "source": config.source, "max_duration_s": config.max_duration_s}
    path = staging / "plan.json"
    if path.exists():
        have = json.loads(path.read_text())
        diff = {k: (have.get(k), v) for k, v in want.items() if have.get(k) != v}
        if diff and not any(p.name != "plan.json" for p in staging.iterdir()):
            L.write_json(path, want)  # nothing was staged under the old settings: nothing to protect
        elif diff:
            raise PlanError(f"{staging.parent} holds a collection with other settings {diff} (have, asked); "
                            "resume with the same settings or collect into another --out")
    else:
        L.write_json(path, want)



def collect(config: CollectConfig, on_result: Callable[[dict], None] | None = None) -> CollectSummary:
    """Collect (or resume collecting) the planned episodes into ``config.out``.

    Raises:
        PlanError: the directory holds a different complete dataset or a staging folder of other settings.
        DatasetError: another collection holds the directory, or no episode succeeded.
    """
    if config.fmt not in FORMATS:
        raise PlanError(f"unknown format {config.fmt!r}; valid: {', '.join(FORMATS)}")
    if not 1.0 / spec.POLICY_HZ <= config.max_duration_s <= 3600.0:  # NaN fails too; checked before any file
        raise PlanError(f"max_duration_s {config.max_duration_s}: the time limit of an attempt must be "
                        f"{1.0 / spec.POLICY_HZ:.3g}-3600 s")
    if config.max_attempts < 1:
        raise PlanError(f"max_attempts {config.max_attempts}: must be >= 1 (attempts per plan entry)")
    t0 = time.perf_counter()
    plan = list(config.plan) if config.plan is not None else \
        make_plan(config.subjects, config.tasks, config.repetitions, config.episodes)
    root = Path(config.out)
    root.mkdir(parents=True, exist_ok=True)
    lock = open(root / LOCK_FILE, "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise DatasetError(f"another collection is writing {root} (it holds {root / LOCK_FILE})") from None
    try:
        staging = root / STAGING_DIR
        if (root / L.INFO_PATH).exists() and not staging.exists():
            return _already_complete(root, plan, config)
        staging.mkdir(exist_ok=True)
        _check_plan_file(staging, config)
        records, failures = scan_staging(staging)
        outside = sorted((set(records) | set(failures)) - {e.key for e in plan})
        if outside and not config.keep_staging:
            raise PlanError(f"{staging} holds {len(outside)} staged entries outside this plan (e.g. {outside[0]}), "
                            "which consolidating would delete; rerun the plan that made them, or pass "
                            "--keep-staging to keep them")
        run_now = _run_pending(plan, records, failures, staging, config, on_result)
        records, failures = scan_staging(staging)
        kept = [records[e.key] for e in plan if e.key in records]
        if not kept:
            raise DatasetError(f"no successful episode among {len(plan)} plan entries "
                               f"({sum(len(v) for v in failures.values())} attempts discarded)")
        summary = _consolidate(root, staging, plan, records, failures, kept, config, run_now)
        if not config.keep_staging:
            shutil.rmtree(staging)
        summary.wall_s = time.perf_counter() - t0
        summary.bytes_on_disk = _dataset_bytes(root)
        return summary
    finally:
        if (root / L.INFO_PATH).exists() and not (root / STAGING_DIR).exists():
            (root / LOCK_FILE).unlink(missing_ok=True)  # complete: leave only the dataset
        fcntl.flock(lock, fcntl.LOCK_UN)
        lock.close()


def _run_pending(plan: list[PlanEntry], records: dict, failures: dict, staging: Path, config: CollectConfig,
                 on_result: Callable[[dict], None] | None) -> int:
    """Run every plan entry not yet staged nor given up, on the one pool; returns the attempts run now."""
    jobs = [{"entry": e.as_dict(), "staging": str(staging), "source": config.source,
             "base_seed": config.base_seed, "first_attempt": len(failures.get(e.key, [])),
             "max_attempts": config.max_attempts, "max_duration_s": config.max_duration_s,
             "camera_size": list(config.camera_size),
             "us_size": list(config.us_size), "png_level": config.png_level}
            for e in plan if e.key not in records and not _given_up(failures.get(e.key, []), config.max_attempts)]
    bar = progress_bar(len(plan), len(plan) - len(jobs), "collect", config.progress)
    run_now, kept_now, discarded_now = 0, 0, 0
    try:
        for result in map_jobs(run_entry, jobs, config.workers):
            run_now += result["discarded"] + int(result["kept"])
            kept_now += int(result["kept"])
            discarded_now += result["discarded"]
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"kept {kept_now} discarded {discarded_now} (this run)")
            if on_result is not None:
                on_result(result)
    finally:
        if bar is not None:
            bar.close()
    return run_now


def _consolidate(root: Path, staging: Path, plan: list[PlanEntry], records: dict, failures: dict, kept: list,
                 config: CollectConfig, run_now: int) -> CollectSummary:
    """Write the staged episodes as the LeRobot dataset; returns the summary (wall time and size still unset)."""
    summary = CollectSummary(
        out=str(root), format=FORMATS[config.fmt], planned=len(plan), kept=len(kept),
        discarded=sum(len(failures.get(e.key, [])) for e in plan),
        missing=[e.key for e in plan if e.key not in records],
        missing_reasons={e.key: _reason(failures.get(e.key, [])) for e in plan if e.key not in records},
        frames=sum(r["length"] for r in kept),
        episodes_run_now=run_now)
    collection = {**summary.as_dict(), "plan": {"subjects": list(config.subjects), "tasks": list(config.tasks),
                                                "repetitions": config.repetitions, "episodes": config.episodes,
                                                "base_seed": config.base_seed, "source": config.source,
                                                "max_attempts": config.max_attempts,
                                                "max_duration_s": config.max_duration_s},
                  "keys": [e.key for e in plan], "episode_wall_s": sum(r.get("wall_s", 0.0) for r in kept)}
    consolidate(root, staging, kept, frame_features(config.camera_size, config.us_size), config.fmt,
                summary=collection, data_file_mb=config.data_file_mb)
    return summary


def _dataset_bytes(root: Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file() and STAGING_DIR not in p.parts)


def _already_complete(root: Path, plan: list[PlanEntry], config: CollectConfig) -> CollectSummary:
    manifest_path = root / L.MANIFEST_PATH
    if not manifest_path.exists():
        raise PlanError(f"{root} holds a dataset not written by forceu collect (no {L.MANIFEST_PATH}); "
                        "collect into an empty --out")
    collection = json.loads(manifest_path.read_text()).get("collection", {})
    if collection.get("format") != FORMATS[config.fmt]:
        raise PlanError(f"{root} holds a complete {collection.get('format')} dataset, asked {FORMATS[config.fmt]}; "
                        "collect into another --out")
    if collection.get("keys") != [e.key for e in plan]:
        raise PlanError(f"{root} holds a complete dataset of another plan ({len(collection.get('keys', []))} "
                        f"entries, asked {len(plan)}); collect into another --out")
    return CollectSummary(out=str(root), format=collection.get("format", ""), planned=len(plan),
                          kept=collection.get("kept", 0), discarded=collection.get("discarded", 0),
                          missing=collection.get("missing", []),
                          missing_reasons=collection.get("missing_reasons", {}), frames=collection.get("frames", 0),
                          bytes_on_disk=_dataset_bytes(root), already_complete=True)
