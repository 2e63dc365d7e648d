"""Choosing a checkpoint to ship: both models on the same ≥ 200 validation-pool episodes, a paired test.

The rule of issue 32 (docs/vla.md, "The recipe for held-out subjects (issue 32)"): a candidate replaces the
shipped checkpoint only if, on the same ``episodes`` (at least ``MIN_EPISODES``) episodes of the validation pool
(``scenarios.dataset.validation``; the ``stratified`` layout covers 10-19 and 160-199), it solves more of them and
the exact McNemar test on the discordant episodes (``scenarios.report.paired.mcnemar_exact``) gives p < ``alpha``.
Nothing here ever runs on a protocol's subjects, nor on training subjects: both are refused before any episode
runs. Each model's outcomes are written to ``OUT/<name>.json`` once all are known, and each episode's to
``OUT/<name>.partial.jsonl`` as it ends, so a killed selection resumes at the episodes it had not finished;
``--only previous`` runs the shipped model's half alone (e.g. while the candidate trains).

The kernels: the command line asks for the AVX2 kernels that tests/conftest.py sets (``AVX2_KERNELS``; a variable
already set in the environment wins) before numpy and torch are imported, because the last bits of the AVX-512
kernels move outcomes (docs/results/survey-finetune: 5 of 67 task-5 outcomes of one model), and writes the
settings in effect into every outcome file (``kernels``). An outcome file or partial run is reused only under the
same kernels; one written before they were recorded (no ``kernels``) is reused as before, and says nothing of them.

    python scripts/select_checkpoint.py CANDIDATE SHIPPED --episodes 200 --layout stratified --out out/select

``--noise-seeds 0,1``: every episode once per noise seed, paired per episode (scenarios/dataset/noise_seeds.py).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import zlib
from pathlib import Path
from typing import Any, Sequence

from twin.cpu_kernels import AVX2_KERNELS, ask_avx2, kernels, unset_avx2  # noqa: F401 (re-exported)
from twin.errors import ForceuError

MIN_EPISODES = 200
ALPHA = 0.05
ONLY = ("candidate", "previous")
class SelectionError(ForceuError, ValueError):
    """A selection that would not follow the shipping rule (too few episodes, subjects outside the validation
    pool); names the problem and what is allowed."""


def pin_kernels(env: dict[str, str] | None = None) -> dict[str, str | None]:
    """Ask for the AVX2 kernels on x86-64 (``twin.cpu_kernels.AVX2_KERNELS``; a variable already set wins) and
    return the settings in effect.

    Raises:
        SelectionError: a variable to set when numpy or torch is already imported (they chose their kernels then).
    """
    env = os.environ if env is None else env
    missing, loaded = unset_avx2(env), [m for m in ("numpy", "torch") if m in sys.modules]
    if missing and loaded and env is os.environ:
        raise SelectionError(f"{', '.join(loaded)} imported before the kernels were pinned "
                             f"({', '.join(missing)} unset): set them first (scripts/select_checkpoint.py does)")
    ask_avx2(env)
    return kernels(env)


def _same_kernels(stored: dict, now: dict | None) -> bool:
    """Whether a stored record may be reused under the kernels ``now``: the same, or not recorded (older files)."""
    return stored.get("kernels") is None or stored.get("kernels") == now


def code_version(root: Path | None = None) -> str:
    """``git describe --always --dirty`` of the code that runs the episodes (``-dirty``: uncommitted changes, whose
    episodes no later run can reproduce; ``unknown`` outside a git checkout)."""
    here = root or Path(__file__).resolve().parents[2]
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], cwd=here, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def check_code(allow_dirty: bool = False) -> str:
    """The code version a selection's outcome files are keyed by.

    Raises:
        SelectionError: the work tree has uncommitted changes and ``allow_dirty`` is not set (its episodes could not
            be rerun: the shipped model's 2026-12-23 half was, and its first 153 episodes do not reproduce).
    """
    version = code_version()
    if version.endswith("-dirty") and not allow_dirty:
        raise SelectionError(f"the code has uncommitted changes ({version}): a selection's episodes must be "
                             "reproducible; commit them, or run from a clean tree (git worktree add DIR COMMIT), "
                             "or pass --allow-dirty")
    return version


def check_episodes(n: int, layout: str, subjects: Sequence[int] | None, min_episodes: int = MIN_EPISODES):
    """The validation episodes of a selection, refusing too few of them and any subject outside the validation
    pool (a protocol's subjects first of all).

    Raises:
        SelectionError: fewer than ``min_episodes`` episodes, or a subject that is not a validation subject.
    """
    from scenarios.dataset.validation import validation_episodes
    from scenarios.protocol.pools import VALIDATION_SUBJECTS, id_ranges, protocol_subject_ids

    if n < min_episodes:
        raise SelectionError(f"{n} episodes: the shipping rule compares models on at least {min_episodes} "
                             "validation-pool episodes")
    asked = set(subjects) if subjects is not None else set()
    protocol = sorted(asked & protocol_subject_ids())
    if protocol:
        raise SelectionError(f"subjects {protocol} belong to an evaluation protocol: no checkpoint is ever chosen on "
                             f"them; choose among the validation subjects {id_ranges(VALIDATION_SUBJECTS)}")
    try:
        episodes = validation_episodes(n, layout, subjects)
    except ForceuError as exc:  # the validation module's own refusal of protocol subjects
        raise SelectionError(str(exc)) from exc
    outside = sorted({e.subject for e in episodes} - set(VALIDATION_SUBJECTS))
    if outside:
        raise SelectionError(f"subjects {outside} are not validation subjects: a checkpoint is chosen only on "
                             f"{id_ranges(VALIDATION_SUBJECTS)}")
    return episodes


def paired_decision(candidate: Sequence[bool], previous: Sequence[bool], alpha: float = ALPHA) -> dict[str, Any]:
    """The paired comparison of two models' outcomes on the same episodes, and whether the candidate ships.

    Returns:
        successes of each, gains (episodes only the candidate solved), losses (only the previous one), the exact
        McNemar p-value and ``ship``: more successes and p < ``alpha``.

    Raises:
        SelectionError: outcome lists of different lengths (not the same episodes).
    """
    if len(candidate) != len(previous):
        raise SelectionError(f"{len(candidate)} and {len(previous)} outcomes: a paired test needs the same episodes")
    from scenarios.report.paired import mcnemar_exact

    gains = sum(1 for a, b in zip(candidate, previous) if a and not b)
    losses = sum(1 for a, b in zip(candidate, previous) if b and not a)
    p = mcnemar_exact(gains, losses)
    return {"episodes": len(candidate), "candidate_successes": sum(map(bool, candidate)),
            "previous_successes": sum(map(bool, previous)), "gains": gains, "losses": losses,
            "mcnemar_p": p, "alpha": alpha, "ship": gains > losses and p is not None and p < alpha}


_POLICIES: dict[str, Any] = {}  # per process: each worker builds a policy once, not once per episode


def episode_record(policy_name: str, episode: Any) -> dict[str, Any]:
    """One validation episode of a policy (built once per process; ``reset`` reseeds it, so an episode's outcome
    does not depend on which episodes ran before it in the process): success, force figures, duration [s]."""
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import run_episode
    from twin.world import process_world

    if policy_name not in _POLICIES:
        name = policy_name if ":" in policy_name or policy_name in ("hybrid", "admittance", "expert") \
            else f"vla:{policy_name}"
        policy = make_policy(name)
        _POLICIES[policy_name] = (policy, default_controller(policy))
    policy, controller = _POLICIES[policy_name]
    result = run_episode(policy, episode, controller=controller, world=process_world())
    metrics = result.metrics
    return {"success": bool(result.success), "controller": str(controller),
            "force_in_band_frac": float(metrics.get("force_in_band_frac", float("nan"))),
            "force_peak_n": float(metrics.get("force_peak_n", float("nan"))),
            "duration_s": float(metrics.get("duration_s", float("nan"))), "stop_reason": result.stop_reason}


def _job(job: tuple) -> dict[str, Any]:
    policy, n, layout, subjects, index = job
    from scenarios.dataset.validation import validation_episodes

    return {"index": index, **episode_record(policy, validation_episodes(n, layout, subjects)[index])}


def read_indexed(file: Path) -> tuple[dict | None, dict[int, dict]]:
    """A resumable run's file (its key on the first line, then one record with an ``index`` per line): the key (None
    for a missing or empty file) and the records by index; a line cut by a kill is skipped."""
    lines = file.read_text().splitlines() if file.is_file() else []
    if not lines:
        return None, {}
    done = {}
    for line in lines[1:]:
        try:
            record = json.loads(line)
        except json.JSONDecodeError:  # a line cut by the kill
            continue
        done[int(record["index"])] = record
    return json.loads(lines[0]), done


def _read_partial(file: Path, key: dict, now: dict | None = None) -> tuple[dict[int, dict], bool]:
    """The episodes an interrupted run finished (``OUT/<name>.partial.jsonl``: the key and the kernels, then one
    line each), and whether they were run under recorded kernels (False: a file from before they were recorded)."""
    stored, done = read_indexed(file)
    if stored is None or {k: stored.get(k) for k in key} != key or not _same_kernels(stored, now):
        return {}, True
    return done, stored.get("kernels") is not None or not done


def outcomes(policy: str, n: int, layout: str, subjects: Sequence[int] | None, out: Path | None,
             workers: int = 1, code: str = "unknown", kernel_set: dict | None = None) -> list[bool]:
    """A policy's outcomes on the selection's episodes. With ``out``: read from ``OUT/<name>.json`` when an earlier
    run of the same ``code`` (``code_version``) and kernels (``kernel_set``, recorded as ``kernels``; a file
    without them is reused) finished them; else each episode is appended to ``OUT/<name>.partial.jsonl`` as it
    ends, so a killed run resumes at the episodes it had not finished (on any number of ``workers``, each a
    process). Outcomes of other code or kernels are run again, never mixed in."""
    from scenarios.dataset.validation import validation_episodes
    from scenarios.sweep.pool import map_jobs
    from twin import spec

    file = out / f"{_slug(policy)}.json" if out is not None else None
    key = {"policy": policy, "episodes": n, "layout": layout, "subjects": list(subjects) if subjects else None,
           "code": code}
    if file is not None and file.is_file():
        stored = json.loads(file.read_text())
        if {k: stored.get(k) for k in key} == key and _same_kernels(stored, kernel_set):
            return [bool(o) for o in stored["outcomes"]]
    partial = file.with_suffix(".partial.jsonl") if file is not None else None
    done, known = _read_partial(partial, key, kernel_set) if partial is not None else ({}, True)
    kernel_set = kernel_set if known else None  # episodes of unrecorded kernels kept: the record says nothing
    if partial is not None:
        partial.parent.mkdir(parents=True, exist_ok=True)
        with partial.open("w") as stream:  # rewritten whole: the key and kernels, then what is kept
            stream.write(json.dumps({**key, "kernels": kernel_set}) + "\n"
                         + "".join(json.dumps(done[i]) + "\n" for i in sorted(done)))
    jobs = [(policy, n, layout, list(subjects) if subjects else None, i) for i in range(n) if i not in done]
    for record in map_jobs(_job, jobs, workers=workers):
        done[record["index"]] = record
        if partial is not None:
            with partial.open("a") as stream:
                stream.write(json.dumps(record) + "\n")
    records = [done[i] for i in range(n)]
    episodes = validation_episodes(n, layout, subjects)
    results = [bool(r["success"]) for r in records]
    details = {"controller": records[0]["controller"] if records else None, "outcomes": results,
               **{f: [r[f] for r in records] for f in ("force_in_band_frac", "force_peak_n", "duration_s")},
               "pool_subjects": sorted({e.subject for e in episodes}), "fps": spec.POLICY_HZ, "layout": layout,
               "episode_tasks": [e.task for e in episodes], "episode_subjects": [e.subject for e in episodes],
               "episode_lying": [e.lying_position for e in episodes],
               "episode_bodies": [e.body_type for e in episodes]}
    if file is not None:
        # the key last: it is what a resumed run compares (its "subjects" is what was asked, None for the default)
        file.write_text(json.dumps({**details, "success": sum(results) / max(n, 1), "kernels": kernel_set, **key})
                        + "\n")
        partial.unlink(missing_ok=True)
    return results


def select(candidate: str, previous: str, episodes: int = MIN_EPISODES, layout: str = "stratified",
           subjects: Sequence[int] | None = None, out: str | Path | None = None, alpha: float = ALPHA,
           min_episodes: int = MIN_EPISODES, workers: int = 1, only: str | None = None,
           allow_dirty: bool = False) -> dict[str, Any]:
    """Run both policies on the same validation-pool episodes and decide whether the candidate ships.

    ``only`` (``"candidate"`` or ``"previous"``) runs that policy's episodes alone and decides nothing (its
    outcomes are kept in ``out`` for the full selection later: e.g. the shipped model's while a candidate trains).

    Raises:
        SelectionError: before any episode runs, for too few episodes or a subject outside the validation pool,
            or an unknown ``only``, or with ``out`` from a work tree with uncommitted changes (``check_code``).
    """
    if only not in (None, *ONLY):
        raise SelectionError(f"only={only!r}: choose one of {', '.join(ONLY)} (or neither, for the decision)")
    check_episodes(episodes, layout, subjects, min_episodes)
    folder = Path(out) if out is not None else None
    code = check_code(allow_dirty) if folder is not None else code_version()
    now = kernels()
    if only is not None:
        policy = candidate if only == "candidate" else previous
        alone = outcomes(policy, episodes, layout, subjects, folder, workers, code, now)
        return {"policy": policy, "layout": layout, "episodes": episodes, "successes": sum(alone), "code": code,
                "kernels": now}
    from scenarios.dataset.validation import validation_episodes

    new = outcomes(candidate, episodes, layout, subjects, folder, workers, code, now)
    old = outcomes(previous, episodes, layout, subjects, folder, workers, code, now)
    decision = {"candidate": candidate, "previous": previous, "layout": layout, "code": code, "kernels": now,
                **paired_decision(new, old, alpha),
                "breakdown": breakdown(new, old, validation_episodes(episodes, layout, subjects))}
    if folder is not None:
        (folder / "selection.json").write_text(json.dumps(decision, indent=1) + "\n")
    return decision


def breakdown(candidate: Sequence[bool], previous: Sequence[bool], episodes: Sequence[Any]) -> dict[str, dict]:
    """Per task, lying position and body type of the paired episodes: episodes, each model's successes, gains
    (only the candidate solved) and losses (only the previous one)."""
    keys = {"task": lambda e: f"task{e.task}", "lying": lambda e: e.lying_position, "body": lambda e: e.body_type or "the subject's own"}
    out: dict[str, dict] = {}
    for name, key in keys.items():
        table: dict[str, dict[str, int]] = {}
        for episode, a, b in zip(episodes, candidate, previous):
            row = table.setdefault(key(episode), dict.fromkeys(("episodes", "candidate", "previous", "gains",
                                                                "losses"), 0))
            row["episodes"] += 1
            row["candidate"] += bool(a)
            row["previous"] += bool(b)
            row["gains"] += bool(a and not b)
            row["losses"] += bool(b and not a)
        out[name] = dict(sorted(table.items()))
    return out


def status(candidate: str, previous: str, episodes: int, layout: str, subjects: Sequence[int] | None,
           out: str | Path) -> dict[str, Any]:
    """What a selection in ``out`` has finished, running nothing: each model's finished episodes, and the paired
    table on the episodes both finished. Before both have all ``episodes`` it is an interim table and decides
    nothing (``ship`` False): the shipping rule needs every episode, both run on one code version (``codes``) and,
    where both recorded them, the same kernels (``kernels``)."""
    from scenarios.dataset.validation import validation_episodes

    check_episodes(episodes, layout, subjects)
    folder = Path(out)
    done, codes, used = {}, {}, {}
    for policy in (candidate, previous):
        done[policy], codes[policy], used[policy] = finished(folder, policy, episodes, layout, subjects)
    common = sorted(set(done[candidate]) & set(done[previous]))
    new, old = [done[candidate][i] for i in common], [done[previous][i] for i in common]
    table = paired_decision(new, old)
    complete = len(common) == episodes and codes[candidate] == codes[previous] is not None and \
        (None in used.values() or used[candidate] == used[previous])
    all_episodes = validation_episodes(episodes, layout, subjects)
    return {"candidate": candidate, "previous": previous, "layout": layout,
            "finished": {candidate: len(done[candidate]), previous: len(done[previous])}, "codes": codes,
            "kernels": used, "complete": complete,
            **table, "ship": table["ship"] and complete,
            "breakdown": breakdown(new, old, [all_episodes[i] for i in common])}


def finished(folder: Path, policy: str, n: int, layout: str,
             subjects: Sequence[int] | None) -> tuple[dict[int, bool], str | None, dict | None]:
    """What ``folder`` holds of ``policy``'s outcomes on the ``n`` episodes of ``layout`` and ``subjects``, running
    nothing: the outcomes by episode index (its outcome file's, else its partial run's; none of another key), and
    the code and kernels they record."""
    key = {"policy": policy, "episodes": n, "layout": layout, "subjects": list(subjects) if subjects else None}
    file = folder / f"{_slug(policy)}.json"
    stored = json.loads(file.read_text()) if file.is_file() else {}
    if stored and {k: stored.get(k) for k in key} == key:
        return dict(enumerate(bool(o) for o in stored["outcomes"])), stored.get("code"), stored.get("kernels")
    stored_key, partial = read_indexed(file.with_suffix(".partial.jsonl"))
    stored_key = stored_key or {}
    matches = bool(stored_key) and {k: stored_key.get(k) for k in key} == key
    return ({i: bool(r["success"]) for i, r in partial.items()} if matches else {}, stored_key.get("code"),
            stored_key.get("kernels"))


def main(argv: list[str] | None = None) -> int:
    """The command line of ``scripts/select_checkpoint.py``; exit status 0, or 2 on a refused selection. The AVX2
    kernels are pinned first (``pin_kernels``), before anything imports numpy or torch."""
    try:
        pin_kernels()
    except SelectionError as exc:
        print(f"select_checkpoint: error: {exc}", file=sys.stderr)
        return 2
    from scenarios.dataset.validation import LAYOUTS
    from scenarios.protocol.collection import parse_index_list

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("candidate", help="the candidate policy (a vla: checkpoint path or a policy name)")
    parser.add_argument("previous", help="the shipped policy it would replace")
    parser.add_argument("--episodes", type=int, default=MIN_EPISODES)
    parser.add_argument("--layout", default="stratified", choices=LAYOUTS)
    parser.add_argument("--subjects", default=None, help="validation subjects, e.g. 10-19,160-199")
    parser.add_argument("--out", default=None, help="folder of the outcomes and selection.json (resumable, "
                        "episode by episode)")
    parser.add_argument("--workers", type=int, default=1, help="episode worker processes")
    parser.add_argument("--only", default=None, choices=ONLY,
                        help="run this policy's episodes alone into --out, no decision (the other's can run later)")
    parser.add_argument("--allow-dirty", action="store_true",
                        help="run from a work tree with uncommitted changes (its outcomes cannot be reproduced)")
    parser.add_argument("--status", action="store_true",
                        help="run nothing: what --out has finished, and the paired table on the episodes both "
                             "finished (an interim table decides nothing)")
    parser.add_argument("--noise-seeds", default=None, help="each model on every episode once per noise seed, "
                        "e.g. 0,1 (default 0 alone: the single-seed selection); scenarios/dataset/noise_seeds.py")
    args = parser.parse_args(argv)
    try:
        if args.workers < 1:
            raise SelectionError(f"--workers {args.workers}: must be an integer >= 1")
        subjects = parse_index_list(args.subjects, what="subject") if args.subjects else None
        if args.status and args.out is None:
            raise SelectionError("--status reads a selection's --out folder: name it")
        from scenarios.dataset.noise_seeds import from_command_line

        seeded = from_command_line(args, subjects)  # None: no --noise-seeds, or 0 alone (the single-seed path)
        decision = seeded if seeded is not None else \
            status(args.candidate, args.previous, args.episodes, args.layout, subjects, args.out) \
            if args.status else select(args.candidate, args.previous, args.episodes, args.layout, subjects,
                                       args.out, workers=args.workers, only=args.only,
                                       allow_dirty=args.allow_dirty)
    except ForceuError as exc:
        print(f"select_checkpoint: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(decision))
    return 0


def _slug(policy: str) -> str:
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", policy).strip("._")[:60]
    return f"{safe}-{zlib.crc32(policy.encode()):08x}"
