"""Videos of chosen sweep episodes: each episode is run again from its job (same policy, controller, plan and
seed, so the same episode bit for bit) with a ``scenarios.runner.video.VideoRecorder`` subscriber.

Files: ``DIR/videos/<arm-slug>/<episode_id>.mp4``. ``forceu compare --videos N`` records the force figure's
example episode and the next N − 1 episodes that every arm recorded; the report embeds them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from scenarios.sweep.engine import EpisodeJob, _seed_globals, make_jobs
from scenarios.sweep.pool import map_jobs
from twin.spec import close_policy

VIDEO_DIR = "videos"


def video_path(root: Path, job: EpisodeJob) -> Path:
    """Where the video of a job lives."""
    return Path(root) / VIDEO_DIR / job.arm.slug / f"{job.plan.episode_id}.mp4"


def replay_job(job: EpisodeJob, recorder: Any, wrap: Callable[[Any], Any] | None = None) -> Any:
    """Run one job again (same policy, controller, plan and seed as the sweep ran it) with ``recorder`` subscribed,
    the policy passed through ``wrap`` if given; closes the recorder and the policy. Returns the EpisodeResult."""
    from scenarios.policies.registry import make_policy
    from scenarios.runner.episode import run_episode
    from twin.world import process_world

    _seed_globals(job.plan.seed)
    policy = make_policy(job.policy)
    if wrap is not None:
        policy = wrap(policy)
    try:
        return run_episode(policy, job.plan.to_episode_spec(), controller=job.controller, subscribers=[recorder],
                           world=process_world())
    finally:
        recorder.close()
        close_policy(policy)


def record_video(item: tuple[str, EpisodeJob]) -> dict[str, Any]:
    """Run one job again with a video recorder (a pool worker's job); returns its key, file and success."""
    from scenarios.runner.video import VideoRecorder

    root, job = item
    path = video_path(Path(root), job)
    recorder = VideoRecorder(path)
    result = replay_job(job, recorder)
    return {"key": job.key, "file": str(path.relative_to(root)), "success": bool(result.success),
            "frames": recorder.frames}


def choose_episodes(records: list[dict], slugs: list[str], first: str | None, n: int) -> list[str]:
    """``n`` episode ids every arm (by record folder) recorded: ``first`` (the force figure's example) if given,
    then the episodes the arms disagree on (some solved it, some not), then the rest; within each group the tasks
    take turns (task 1, 2, ... then again), so that a few videos show different tasks and what tells the arms
    apart rather than the first trials of task 1."""
    per_arm = [{r["episode_id"] for r in records if r["key"].split("/", 1)[0] == s} for s in slugs]
    common = sorted(set.intersection(*per_arm)) if per_arm else []
    task: dict[str, int] = {}
    outcomes: dict[str, set] = {}
    for r in records:
        if r["key"].split("/", 1)[0] in slugs:
            task.setdefault(r["episode_id"], int((r.get("plan") or {}).get("task") or 0))
            outcomes.setdefault(r["episode_id"], set()).add(bool(r.get("success")))
    rest = [e for e in common if e != first]
    disagree = [e for e in rest if len(outcomes.get(e, ())) > 1]
    agree = [e for e in rest if len(outcomes.get(e, ())) <= 1]
    ordered = ([first] if first in common else []) + _tasks_in_turn(disagree, task) + _tasks_in_turn(agree, task)
    return ordered[:max(n, 0)]


def _tasks_in_turn(episode_ids: list[str], task: dict[str, int]) -> list[str]:
    """``episode_ids`` reordered so that the tasks take turns, each task's episodes in their given order."""
    queues: dict[int, list[str]] = {}
    for e in episode_ids:
        queues.setdefault(task.get(e, 0), []).append(e)
    out: list[str] = []
    while any(queues.values()):
        for t in sorted(queues):
            if queues[t]:
                out.append(queues[t].pop(0))
    return out


def record_videos(root: str | Path, scenario, arms: list, episode_ids: list[str], workers: int = 1) -> list[dict]:
    """Record the videos of ``episode_ids`` for every arm (skipping those already on disk)."""
    wanted = set(episode_ids)
    jobs = [j for j in make_jobs(scenario, arms) if j.plan.episode_id in wanted]
    todo = [(str(root), j) for j in jobs if not video_path(Path(root), j).is_file()]
    done = {j.key: {"key": j.key, "file": str(video_path(Path(root), j).relative_to(root)), "success": None}
            for j in jobs}
    for result in map_jobs(record_video, todo, workers):
        done[result["key"]] = result
    return [done[j.key] for j in jobs]
