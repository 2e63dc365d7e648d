"""Recordings of chosen sweep episodes (``forceu compare --rerun N``): the episodes are chosen as the report's
videos are (``scenarios.sweep.videos.choose_episodes``) but without the force figure's example first, so the N
episodes are those the arms disagree on (some arms solved it, some not; tasks taking turns), then the rest.
Each is run again from its job (same policy, controller, plan and seed: the same episode bit for bit) with a
:class:`~scenarios.recording.recorder.RerunRecorder`.

Files: ``DIR/rerun/<arm-slug>/<episode_id>.rrd``; open one episode's arms together with
``forceu view DIR/rerun/*/<episode_id>.rrd``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

RERUN_DIR = "rerun"


def rerun_path(root: str | Path, job: Any) -> Path:
    """Where the recording of a sweep job lives."""
    return Path(root) / RERUN_DIR / job.arm.slug / f"{job.plan.episode_id}.rrd"


def record_job(item: tuple[str, Any]) -> dict[str, Any]:
    """Run one job again with a recorder (a pool worker's job); returns its key, file and success."""
    from scenarios.recording.recorder import RerunRecorder
    from scenarios.sweep.videos import replay_job

    root, job = item
    path = rerun_path(root, job)
    recorder = RerunRecorder(path, recording_id=f"{job.plan.episode_id}/{job.arm.slug}",
                             name=f"{job.plan.episode_id} · {job.arm.slug}")
    result = replay_job(job, recorder, wrap=recorder.wrap)
    return {"key": job.key, "file": str(path.relative_to(root)), "success": bool(result.success),
            "steps": recorder.steps}


def record_sweep_episodes(root: str | Path, scenario: Any, arms: list, n: int, workers: int = 1) -> list[dict]:
    """Record the ``n`` episodes where the arms of the sweep in ``root`` disagree most, for every arm (those
    already on disk are kept); returns one entry per (arm, episode)."""
    from scenarios.sweep.engine import make_jobs
    from scenarios.sweep.pool import map_jobs
    from scenarios.sweep.store import SweepStore
    from scenarios.sweep.videos import choose_episodes

    slugs = [a.slug for a in arms]
    wanted = set(choose_episodes(SweepStore(root).load_records(slugs), slugs, None, n))
    jobs = [j for j in make_jobs(scenario, arms) if j.plan.episode_id in wanted]
    todo = [(str(root), j) for j in jobs if not rerun_path(root, j).is_file()]
    done = {j.key: {"key": j.key, "file": str(rerun_path(root, j).relative_to(root)), "success": None}
            for j in jobs}
    for result in map_jobs(record_job, todo, workers):
        done[result["key"]] = result
    return [done[j.key] for j in jobs]
