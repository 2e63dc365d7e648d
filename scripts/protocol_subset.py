"""A stated, stratified subset of a protocol's episodes for some arms, run one by one into a sweep folder (resumable).

Issue 33's equivalence evidence on the paper protocol when not all of its episodes fit the CPU budget: the same
episode plans as ``forceu compare --protocol paper`` (ids, seeds, start directions, lying positions), of which the
trials ``i`` with ``i % every == offset`` in every (task, BMI class) stratum, so every task, class, start and
lying position keeps its share. Records are the sweep's own (``scenarios.sweep.engine.execute``), written where
``forceu compare --out DIR`` writes them, so ``python -m scenarios.report.equivalence --common`` pairs them with a
recorded whole sweep:

    FORCEU_TICK=compiled python scripts/protocol_subset.py --protocol paper --policies hybrid admittance \\
        --every 3 --out logs/eq33/paper-compiled
    python -m scenarios.report.equivalence docs/results/paper logs/eq33/paper-compiled --common --success-agree 0.97

A re-run skips the episodes already recorded; ``--dry-run`` lists the episodes and stops; ``--ids`` runs named
episode ids only (comma-separated, e.g. to re-run a few recorded ones bit for bit), ``--tasks`` some tasks only
(to alternate two stacks task by task, so that an interrupted pair of runs still pairs); ``--set FIELD=VALUE``
replaces a protocol field first, as ``forceu compare --set`` does (the same plans as that sweep). ``--lockstep N``
runs a batchable (VLA) arm's episodes N to a policy forward, as ``forceu compare --lockstep N`` does: a VLA
record of such a sweep says ``"lockstep": 4`` and is re-run bit for bit only with ``--lockstep 4`` (its bits are a
function of its seed and N, docs/twin.md, "Batched policy calls"); the default 1 runs every episode alone.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):  # one thread, as a sweep's worker
    os.environ.setdefault(_var, "1")

from scenarios.commands.compare import _parse_pairs as parse_pairs
from scenarios.protocol import resolve_scenario
from scenarios.runner.lockstep import check_lockstep
from scenarios.sweep.engine import DEFAULT_EPISODE_FN, Arm, EpisodeJob, natural_controller
from scenarios.sweep.lockstep import execute_unit, lockstep_units, runs_batched
from scenarios.sweep.store import SweepStore
from twin.errors import ForceuError


def select_plans(plans: list, every: int, offset: int, ids: set[str] | None, tasks: set[int] | None = None) -> list:
    """The plans of trial ``i % every == offset`` in each (task, class) stratum, or the named ``ids``; of the
    ``tasks`` only, when given."""
    plans = [p for p in plans if tasks is None or p.task in tasks]
    if ids is not None:
        unknown = sorted(ids - {p.episode_id for p in plans})
        if unknown:
            raise ForceuError(f"--ids: {unknown[0]} is not an episode of the protocol (e.g. {plans[0].episode_id})")
        return [p for p in plans if p.episode_id in ids]
    return [p for p in plans if p.trial % every == offset]


def _tasks(text: str) -> set[int]:
    try:
        return {int(t) for t in text.split(",") if t.strip()}
    except ValueError:
        raise ForceuError(f"--tasks {text!r}: valid: comma-separated task numbers, e.g. 1,5") from None


def main(argv: list[str] | None = None) -> int:
    """Run the subset's episodes not yet recorded in ``--out``; print one line per episode and a summary."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--protocol", default="paper", help="a built-in protocol or a protocol JSON file, as forceu "
                        "compare --protocol (default paper)")
    parser.add_argument("--policies", nargs="+", required=True)
    parser.add_argument("--every", type=int, default=1, help="keep every k-th trial of each stratum (default 1)")
    parser.add_argument("--offset", type=int, default=0, help="which trial of each k (0 .. every-1)")
    parser.add_argument("--ids", help="comma-separated episode ids (instead of --every)")
    parser.add_argument("--tasks", help="comma-separated tasks (default: the protocol's)")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", dest="overrides",
                        help="replace a protocol field before its plans are made, as forceu compare --set (e.g. "
                             "--set 'tasks=[5]': that protocol's own plans, whose start directions differ from "
                             "--tasks 5's); repeatable")
    parser.add_argument("--lockstep", type=int, default=1, metavar="N",
                        help="a batchable (VLA) arm's episodes N to a forward, each alone padded to N (default 1: "
                             "one at a time); pass a record's \"lockstep\" to re-run it bit for bit")
    parser.add_argument("--out", required=True)
    parser.add_argument("--dry-run", action="store_true")
    args = parser.parse_args(argv)
    try:
        if args.every < 1 or not 0 <= args.offset < args.every:
            raise ForceuError(f"--every {args.every} --offset {args.offset}: valid: every >= 1, 0 <= offset < every")
        scenario = resolve_scenario(args.protocol, **parse_pairs(args.overrides, "--set"))
        plans = select_plans(scenario.expand(), args.every, args.offset,
                             None if args.ids is None else {s.strip() for s in args.ids.split(",") if s.strip()},
                             None if args.tasks is None else _tasks(args.tasks))
        arms = [Arm(p, natural_controller(p)) for p in args.policies]
        check_lockstep(args.lockstep)
    except ForceuError as exc:
        print(f"protocol_subset: error: {exc}", file=sys.stderr)
        return 2
    store = SweepStore(args.out)
    store.lock()  # one run per folder
    try:
        done = store.done_keys()
        jobs = [EpisodeJob(arm, plan) for plan in plans for arm in arms]
        todo = [j for j in jobs if j.key not in done]
        print(f"{len(jobs)} episodes in the subset, {len(jobs) - len(todo)} already recorded", flush=True)
        if args.dry_run:
            print("\n".join(j.key for j in todo))
            return 0
        t0 = time.process_time()
        for unit in lockstep_units(todo, args.lockstep, DEFAULT_EPISODE_FN):
            pad = args.lockstep > 1 and runs_batched(unit[0])
            for record in execute_unit(unit, DEFAULT_EPISODE_FN, args.lockstep, pad=pad):
                (store.write_error if "error" in record else store.write_record)(record)
                print(f"{record['key']} success={record.get('success')} "
                      f"steps={record.get('metrics', {}).get('timesteps')} lockstep={record.get('lockstep', 1)} "
                      f"wall={record['wall_s']:.1f}s cpu_total={time.process_time() - t0:.0f}s", flush=True)
    finally:
        store.unlock()
    return 0


if __name__ == "__main__":
    sys.exit(main())
