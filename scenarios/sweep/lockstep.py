"""A sweep's episodes in lockstep (``forceu compare --lockstep N``): a worker runs N episodes of one arm together
and asks the policy once for all of them (``scenarios.runner.lockstep``).

Which jobs: those of the twin's own episode function, of an arm whose policy supports batches
(``scenarios.policies.batch.batchable``: ``vla:`` checkpoints, plug-ins that opt in), without an injected fault.
They are grouped by arm (and set-point and options), in the sweep's order, into units of ``UNIT_ROUNDS * N``
episodes: the pool runs a unit as one job and its records arrive together when it ends. The others stay one
episode a job, as without lockstep.

Records. Each record says ``"lockstep": N``. The batched forward changes an action's last bits (docs/twin.md,
"Batched policy calls"), so an arm's records under N match those under 1 to float tolerance, not bit for bit; under
one N they are reproducible whichever units the episodes fell into (a resumed sweep regroups them). Python's,
NumPy's and torch's global generators are seeded once per unit, from its first episode (the twin and the VLA draw
from generators of their own; a plug-in must not rely on the globals under lockstep).
"""

from __future__ import annotations

import dataclasses
import json
import time
import traceback
from functools import partial
from typing import Any, Iterator

from scenarios.policies.batch import batchable
from scenarios.policies.registry import episode_setpoint, resolve
from scenarios.runner.lockstep import check_lockstep
from scenarios.sweep.policy_cache import episode_policy
from scenarios.sweep.pool import map_jobs
from scenarios.sweep.store import canonical_episode_fn
from twin.spec import close_policy

UNIT_ROUNDS = 2  # a unit holds 2N episodes: each slot is refilled once, so the idle rows of the tail weigh less


def _is_twin_episode_fn(fn: Any) -> bool:
    from scenarios.sweep.engine import DEFAULT_EPISODE_FN, episode_fn_name

    return canonical_episode_fn(episode_fn_name(fn)) in (DEFAULT_EPISODE_FN, "scenarios.sweep.engine:run_twin_episode")


def runs_batched(job, able: dict[str, bool] | None = None) -> bool:
    """Whether ``job`` runs in lockstep when the sweep asks for it: a batchable policy and no fault (``able``:
    policy name -> batchable, a cache the caller keeps)."""
    if able is None:
        able = {}
    if job.policy not in able:
        able[job.policy] = batchable(job.policy)
    return able[job.policy] and job.plan.fault is None


def lockstep_units(jobs: list, lockstep: int, fn: Any) -> list[list]:
    """The jobs as the pool's units: lists of up to ``UNIT_ROUNDS * lockstep`` jobs to run in lockstep, or of one.

    Raises:
        LockstepError: a bad ``lockstep``.
    """
    n = check_lockstep(lockstep)
    if n == 1 or not _is_twin_episode_fn(fn):
        return [[job] for job in jobs]
    able: dict[str, bool] = {}
    groups: dict[tuple, list] = {}
    units: list[list] = []
    for job in jobs:
        if not runs_batched(job, able):
            units.append([job])
            continue
        key = (job.arm, job.plan.force_setpoint_n, json.dumps(job.options, sort_keys=True, default=str))
        group = groups.get(key)
        if group is None or len(group) == UNIT_ROUNDS * n:
            group = groups[key] = []
            units.append(group)
        group.append(job)
    return units


def iter_unit_results(jobs: list, fn: Any, lockstep: int, workers: int = 1, backend: str = "local",
                      address: str | None = None) -> Iterator[dict[str, Any]]:
    """Records of ``jobs`` in completion order, their lockstep units on the one pool (``scenarios.sweep.pool``):
    the units of several episodes first (each in the sweep's order), then the single episodes, so that the pool's last
    jobs are short ones rather than a unit whose records all wait for its slowest episode (the last unit of an arm
    holds its task-5 episodes, the VLA arms' longest). Records do not depend on the order (``engine``'s docstring)."""
    units = lockstep_units(jobs, lockstep, fn)
    units = [u for u in units if len(u) > 1] + [u for u in units if len(u) == 1]
    for records in map_jobs(partial(execute_unit, fn=fn, lockstep=lockstep), units, workers, backend, address):
        yield from records


def execute_unit(unit: list, fn: Any, lockstep: int, pad: bool = False) -> list[dict[str, Any]]:
    """The records (or error records) of a unit's episodes, in the order they ended; never raises for an
    episode's exception. A unit of one runs alone (N = 1), as the sweep's single jobs do, unless ``pad``: then in
    lockstep ``lockstep`` with the idle slots filled, which is how a record that says ``"lockstep": N`` is re-run
    bit for bit on its own (an episode is a function of its seed and N; scripts/protocol_subset.py --lockstep)."""
    from scenarios.sweep.engine import _seed_globals, episode_fn_name, episode_record, execute

    if len(unit) == 1 and not pad:
        return [execute(unit[0], fn)]
    from scenarios.runner.lockstep import iter_lockstep

    t0, fn_name, first = time.perf_counter(), episode_fn_name(fn), unit[0]
    try:
        _seed_globals(first.plan.seed)
        name = resolve(first.policy)
        kwargs, setpoint_n = episode_setpoint(name, first.plan.force_setpoint_n)  # one set-point per unit
        policy, kept = episode_policy(name, kwargs)  # a vla: checkpoint: the worker's, built once
    except Exception as exc:  # noqa: BLE001 - every episode of the unit reports it
        return [_error(job, fn_name, exc, time.perf_counter() - t0) for job in unit]
    episodes = [dataclasses.replace(job.plan.to_episode_spec(), force_setpoint_n=setpoint_n) for job in unit]
    records = []
    try:
        for index, outcome in iter_lockstep(policy, episodes, first.controller, lockstep):
            job = unit[index]
            if isinstance(outcome, BaseException):
                records.append(_error(job, fn_name, outcome, time.perf_counter() - t0))
                continue
            record = episode_record(job, fn_name, _outcome(outcome), float(outcome.metrics.get("wall_s", 0.0)))
            records.append({**record, "lockstep": int(lockstep)})
    finally:
        if not kept:
            close_policy(policy)
    return records


def _outcome(result) -> dict[str, Any]:
    """What ``run_twin_episode`` returns of an EpisodeResult."""
    from scenarios.sweep.engine import SERIES_KEYS

    series = getattr(result, "series", None) or {}
    return {"success": bool(result.success), "metrics": dict(result.metrics),
            "series": {k: series[k] for k in SERIES_KEYS if k in series}}


def _error(job, fn_name: str, exc: BaseException, wall_s: float) -> dict[str, Any]:
    from scenarios.sweep.engine import _record_base

    return {**_record_base(job, fn_name), "error": f"{type(exc).__name__}: {exc}",
            "traceback": "".join(traceback.format_exception(exc)), "wall_s": wall_s}
