"""Sweeps: every (policy, episode) of a protocol, in a local process pool or on Ray, resumable, reproducible.

* **Determinism.** An episode is a pure function of its job (policy name, controller, EpisodePlan with its seed,
  options): each episode starts from a reset world and policy (the worker's one world; a policy built for it, or
  the worker's kept ``vla:`` checkpoint, ``scenarios.sweep.policy_cache``) and seeds Python's, NumPy's and (if
  loaded) torch's global generators from the plan's seed, so records do not depend on which process ran them or in
  which order — a parallel or Ray sweep writes the same records as a serial one.
* **Processes.** The one pool of ``scenarios.sweep.pool`` (spawn processes or Ray; its docstring says why).
* **Records.** Only the driver writes: each finished episode's record is written atomically as it arrives
  (``scenarios.sweep.store``). A resumed sweep skips recorded episodes and re-runs only those that never
  finished (or raised: their error files are retried).
* **Injectable episode function.** ``episode_fn(job) -> {"success", "metrics", "series"}``, default
  :func:`run_twin_episode` (the twin's runner); ``scenarios.sweep.synthetic`` gives a cheap deterministic one.
"""

from __future__ import annotations

import random
import sys
import time
import traceback
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Callable, Iterator

from scenarios.policies.registry import episode_setpoint, resolve
from scenarios.protocol import EpisodePlan, Scenario
from scenarios.sweep.arms import CONTROLLERS, Arm, arm_labels, natural_controller  # noqa: F401 (re-exported)
from scenarios.provenance import code_version
from scenarios.runner.log import episode_force_stats
from scenarios.sweep.fingerprint import check_fingerprints
from scenarios.sweep.pool import map_jobs, progress_bar
from scenarios.sweep.store import SweepError, SweepStore, canonical_episode_fn
from twin.errors import ForceuError
from twin.io import json_safe, load_attr
from twin.spec import UnknownNameError, close_policy

# the 15 Hz series a record keeps: time, force and contact, and the terms of the success rule (the view's plane
# distance, angle and visible fraction, whether it is acceptable, whether the force is in 3-8 N), rounded to
# well under their tolerances (0.1 mm, 1 mrad, 0.1 %) so that a record stays small; flags as integers
# and, beside them, what a learned-perception scanner believed of the same frame (its own score, its terms, its phase;
# controllers.scanners.search.PlaneSearchScanner.view_belief, NaN -> null where not scored): in no other arm's series
BELIEF_KEYS = ("scanner_score", "scanner_share", "scanner_hilum_distance_m", "scanner_best", "scanner_survey_best",
               "scanner_phase", "scanner_hilum_points")
SERIES_KEYS = ("t", "normal_force", "stage", "plane_ok", "in_band", "visible_frac", "angle_err_rad",
               "offset_err_m") + BELIEF_KEYS
SERIES_DECIMALS = {"visible_frac": 3, "angle_err_rad": 3, "scanner_score": 3, "scanner_share": 3,
                   "scanner_best": 3, "scanner_survey_best": 3}  # others: 4 decimals
SERIES_INT_KEYS = ("stage", "plane_ok", "in_band")
RECORD_FORMAT = "forceu-episode/1"
DEFAULT_EPISODE_FN = "scenarios.sweep:run_twin_episode"

EpisodeFn = Callable[["EpisodeJob"], dict]


@dataclass(frozen=True)
class EpisodeJob:
    """What a worker needs to run one episode (picklable)."""

    arm: Arm
    plan: EpisodePlan
    options: dict[str, Any] = field(default_factory=dict, hash=False)

    @property
    def key(self) -> str:
        return f"{self.arm.slug}/{self.plan.episode_id}"

    @property
    def policy(self) -> str:
        return self.arm.policy

    @property
    def controller(self) -> str:
        return self.arm.controller


def make_jobs(scenario: Scenario, arms: list[Arm], options: dict[str, Any] | None = None) -> list[EpisodeJob]:
    """Every (arm, episode) of the scenario, episode-major so all arms progress together."""
    return [EpisodeJob(arm, plan, dict(options or {})) for plan in scenario.expand() for arm in arms]


# ---------------------------------------------------------------------- episode functions
def episode_setup(policy_name: str, plan: EpisodePlan):
    """(policy, kept, episode spec) for an arm's policy name and an episode's plan, as a worker builds them: the
    name read once, the episode's one force set-point (``registry.episode_setpoint``) in both the policy's arguments
    and the spec, the policy from ``scenarios.sweep.policy_cache`` (``kept``: a worker's cached ``vla:`` policy,
    which the caller must not close)."""
    import dataclasses

    from scenarios.sweep.policy_cache import episode_policy

    name = resolve(policy_name)  # read once, for the set-point and the policy
    kwargs, setpoint_n = episode_setpoint(name, plan.force_setpoint_n)  # the episode's one set-point
    policy, kept = episode_policy(name, kwargs)
    return policy, kept, dataclasses.replace(plan.to_episode_spec(), force_setpoint_n=setpoint_n)


def run_twin_episode(job: EpisodeJob) -> dict[str, Any]:
    """The default episode function: the twin's runner with the arm's policy, which holds the episode's force
    set-point (``registry.episode_setpoint``: the protocol's, else the policy name's, else 5 N). The policy is built
    for the episode, except a ``vla:`` checkpoint's, which the worker builds once and the runner resets
    (``scenarios.sweep.policy_cache``: the same episode bit for bit)."""
    from scenarios.runner.episode import run_episode  # PyBullet: imported in the worker
    from twin.world import process_world

    policy, kept, episode = episode_setup(job.policy, job.plan)
    try:
        result = run_episode(policy, episode, controller=job.controller, record=False,
                             world=process_world())  # one world per worker, reset between episodes
    finally:
        if not kept:
            close_policy(policy)
    series = getattr(result, "series", None) or {}
    return {"success": bool(result.success), "metrics": dict(result.metrics),
            "series": {k: series[k] for k in SERIES_KEYS if k in series}}


def episode_fn_name(fn: str | EpisodeFn) -> str:
    """``module:function`` of an episode function (how the manifest and the CLI name it)."""
    return fn if isinstance(fn, str) else f"{fn.__module__}:{fn.__qualname__}"


def resolve_episode_fn(fn: str | EpisodeFn) -> EpisodeFn:
    """The callable of ``module:function`` (or ``fn`` itself).

    Raises:
        SweepError: the name does not import or is not callable.
    """
    if callable(fn):
        return fn
    fn = canonical_episode_fn(str(fn))
    try:
        target = load_attr(str(fn), f"episode function {fn!r}", SweepError)
    except SweepError as exc:
        raise SweepError(f"{exc}; write it as module:function, e.g. {DEFAULT_EPISODE_FN}") from None
    if not callable(target):
        raise SweepError(f"episode function {fn!r} is not callable")
    return target


def _seed_globals(seed: int) -> None:
    random.seed(seed)
    import numpy as np

    np.random.seed(seed % 2**32)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.manual_seed(seed)


def _round_series(series: dict[str, Any]) -> dict[str, list]:
    import numpy as np

    out = {}
    for key, values in series.items():
        arr = np.asarray(values)
        out[key] = arr.astype(int).tolist() if key in SERIES_INT_KEYS else \
            np.round(arr.astype(float), SERIES_DECIMALS.get(key, 4)).tolist()
    return out


def _record_base(job: EpisodeJob, episode_fn: str) -> dict[str, Any]:
    """What every record of ``job`` holds: format, key, arm, policy, controller, the plan, episode function, code."""
    return {"format": RECORD_FORMAT, "key": job.key, "arm": job.arm.label, "policy": job.policy,
            "controller": job.controller, "episode_id": job.plan.episode_id, "plan": job.plan.to_dict(),
            "episode_fn": episode_fn, "code_version": code_version()}


def episode_record(job: EpisodeJob, episode_fn: str, out: dict[str, Any], wall_s: float) -> dict[str, Any]:
    """The record (``RECORD_FORMAT``) of one finished episode: what a sweep stores per (arm, episode) and
    ``forceu run --out`` writes as episode.json.

    Args:
        job: the arm and the plan (policy, controller, seed, start direction, condition, ...).
        episode_fn: ``module:function`` that ran it. out: its ``success``, ``metrics`` and ``series``.
        wall_s: its wall time [s].
    """
    metrics = json_safe(dict(out.get("metrics") or {}))
    series = _round_series({k: v for k, v in (out.get("series") or {}).items() if k in SERIES_KEYS})
    return {**_record_base(job, episode_fn), "success": bool(out["success"]), "metrics": metrics,
            "force": episode_force_stats(series, metrics), "series": series, "wall_s": float(wall_s)}


def execute(job: EpisodeJob, fn: str | EpisodeFn) -> dict[str, Any]:
    """Run one episode and return its record (or an error record); never raises for an episode's exception."""
    t0 = time.perf_counter()
    base = _record_base(job, episode_fn_name(fn))
    try:
        _seed_globals(job.plan.seed)
        out = resolve_episode_fn(fn)(job)
        return episode_record(job, base["episode_fn"], out, time.perf_counter() - t0)
    except Exception as exc:  # an episode's failure is data for the report, not the end of the sweep
        return {**base, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(),
                "wall_s": time.perf_counter() - t0}


def iter_results(jobs: list[EpisodeJob], fn: str | EpisodeFn, workers: int = 1, backend: str = "local",
                 address: str | None = None, lockstep: int = 1) -> Iterator[dict]:
    """Records of ``jobs`` in completion order, on the one pool (``scenarios.sweep.pool``); ``lockstep`` > 1 runs
    the batchable arms' episodes that many together (``scenarios.sweep.lockstep``).

    Raises:
        SweepError: a worker died or Ray cannot be reached (the records written so far are kept).
    """
    try:
        if lockstep == 1:
            yield from map_jobs(partial(execute, fn=fn), jobs, workers, backend, address)
        else:
            from scenarios.sweep.lockstep import iter_unit_results

            yield from iter_unit_results(jobs, fn, lockstep, workers, backend, address)
    except ForceuError as exc:
        if isinstance(exc, UnknownNameError):
            raise
        raise SweepError(str(exc)) from None


# ---------------------------------------------------------------------- the sweep
@dataclass
class SweepSummary:
    """What one call of :func:`run_sweep` did.

    Attributes:
        total: episodes of the protocol for these arms.
        already_done: episodes recorded before this call (skipped).
        ran: keys of the episodes this call recorded.
        errors: keys of the episodes that raised (error files, retried on resume).
        successes: successful episodes among all recorded ones of these arms.
        wall_s: wall time of this call [s].
        interrupted: a Ctrl-C stopped the call; the records written so far are kept.
    """

    total: int
    already_done: int
    ran: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    successes: int = 0
    wall_s: float = 0.0
    interrupted: bool = False

    @property
    def complete(self) -> bool:
        return self.already_done + len(self.ran) == self.total


def _run_entry(**settings) -> dict[str, Any]:
    """A run's manifest entry as it starts: interrupted until it finishes, so a kill leaves it saying so."""
    return {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "code_version": code_version(), **settings,
            "ran": 0, "errors": 0, "interrupted": True, "finished": None}


def run_sweep(out_dir, scenario: Scenario, arms: list[Arm], *, episode_fn: str | EpisodeFn = DEFAULT_EPISODE_FN,
              episode_options: dict[str, Any] | None = None, workers: int = 1, backend: str = "local",
              address: str | None = None, resume: bool = False, progress: bool = True,
              argv: list[str] | None = None, lockstep: int = 1) -> SweepSummary:
    """Run (or resume) the episodes of ``scenario`` for ``arms`` and record each one in ``out_dir``.

    Args:
        out_dir: output directory (created); see ``scenarios.sweep.store`` for its layout.
        scenario: the protocol.
        arms: the (policy, controller) pairs to compare.
        episode_fn: ``module:function`` or a picklable callable ``fn(job) -> {"success", "metrics", "series"}``.
        episode_options: JSON-serialisable options every job carries (``job.options``).
        workers: parallel episodes (local processes, or Ray CPUs of a new local Ray instance).
        backend: ``local`` or ``ray``.
        address: Ray address of an existing cluster (``auto``, ``ray://host:10001``); None starts one locally.
        resume: continue a sweep that already has records in ``out_dir``.
        progress: show a tqdm bar on stderr (episodes done, successes so far, time left).
        argv: the command line, kept in the manifest.
        lockstep: episodes of a batchable arm run together per worker, one policy call for all
            (``scenarios.sweep.lockstep``; 1: one at a time). Its records say so.

    Returns:
        A SweepSummary. A Ctrl-C ends the sweep early with ``interrupted`` set (never a half-written record).

    Raises:
        SweepError: the directory holds another protocol, is busy, or has records and ``resume`` is false.
        LockstepError: a bad ``lockstep``.
    """
    from scenarios.runner.lockstep import check_lockstep  # no PyBullet: the runner's modules load lazily

    lockstep = check_lockstep(lockstep)
    options = json_safe(dict(episode_options or {}))
    fn_name = episode_fn_name(episode_fn)
    resolve_episode_fn(episode_fn)  # fail here, not once per episode in the workers
    store = SweepStore(out_dir)
    store.lock()
    t0 = time.perf_counter()
    try:
        store.remove_stale_temp_files()
        manifest = store.check_compatible(scenario.to_dict(), fn_name, options, resume)
        check_fingerprints(out_dir, manifest, arms)
        run_entry = _run_entry(backend=backend, address=address, workers=workers, lockstep=lockstep, argv=argv)
        manifest["runs"].append(run_entry)
        store.write_manifest(manifest)
        jobs = make_jobs(scenario, arms, options)

        def count(progress_so_far: SweepSummary) -> None:  # the manifest keeps the true count through a kill -9
            run_entry.update(ran=len(progress_so_far.ran), errors=len(progress_so_far.errors))
            store.write_manifest(manifest)

        summary = _run_jobs(store, jobs, {a.slug for a in arms}, episode_fn,
                            dict(workers=workers, backend=backend, address=address, lockstep=lockstep), progress,
                            on_record=count)
        summary.wall_s = time.perf_counter() - t0
        run_entry.update(ran=len(summary.ran), errors=len(summary.errors), interrupted=summary.interrupted,
                         finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"), wall_s=round(summary.wall_s, 3))
        store.write_manifest(manifest)
        return summary
    finally:
        store.unlock()


def _run_jobs(store: SweepStore, jobs: list[EpisodeJob], slugs: set[str], episode_fn: str | EpisodeFn,
              pool: dict[str, Any], progress: bool, on_record: Callable[[SweepSummary], None] | None = None
              ) -> SweepSummary:
    """Run the jobs not yet recorded, writing each record (or error) as it arrives, then calling
    ``on_record(summary)``; Ctrl-C stops early."""
    done = {k for k in store.done_keys() if k.split("/", 1)[0] in slugs}
    todo = [j for j in jobs if j.key not in done]
    summary = SweepSummary(total=len(jobs), already_done=len(jobs) - len(todo))
    summary.successes = sum(1 for r in store.load_records(sorted(slugs)) if r["success"])
    bar = progress_bar(len(jobs), summary.already_done, "episodes", progress, summary.successes)
    try:
        for record in iter_results(todo, episode_fn, **pool):
            if "error" in record:
                store.write_error(record)
                summary.errors.append(record["key"])
            else:
                store.write_record(record)
                summary.ran.append(record["key"])
                summary.successes += bool(record["success"])
            if on_record is not None:
                on_record(summary)
            if bar is not None:
                bar.set_postfix_str(f"successes {summary.successes}/{summary.already_done + len(summary.ran)}"
                                    + (f", errors {len(summary.errors)}" if summary.errors else ""), refresh=False)
                bar.update(1)
    except KeyboardInterrupt:
        summary.interrupted = True
    finally:
        if bar is not None:
            bar.close()
    return summary
