"""Choosing a checkpoint to ship: both models on the same ≥ 200 validation-pool episodes, a paired test.

The rule of issue 32 (docs/vla.md, "The recipe for held-out subjects (issue 32)"): a candidate replaces the
shipped checkpoint only if, on the same ``episodes`` (at least ``MIN_EPISODES``) episodes of the validation pool
(``scenarios.dataset.validation``; the ``stratified`` layout covers 10-19 and 160-199), it solves more of them and
the exact McNemar test on the discordant episodes (``scenarios.report.paired.mcnemar_exact``) gives p < ``alpha``.
Nothing here ever runs on a protocol's subjects, nor on training subjects: both are refused before any episode
runs. Each model's outcomes are written to ``OUT/<name>.json`` as soon as they are known, so a killed selection
resumes where it stopped.

    python scripts/select_checkpoint.py CANDIDATE SHIPPED --episodes 200 --layout stratified --out out/select
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import zlib
from pathlib import Path
from typing import Any, Sequence

from twin.errors import ForceuError

MIN_EPISODES = 200
ALPHA = 0.05


class SelectionError(ForceuError, ValueError):
    """A selection that would not follow the shipping rule (too few episodes, subjects outside the validation
    pool); names the problem and what is allowed."""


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


def outcomes(policy: str, n: int, layout: str, subjects: Sequence[int] | None, out: Path | None) -> list[bool]:
    """A policy's outcomes on the selection's episodes, read from ``out`` when an earlier run wrote them."""
    from scenarios.dataset.validation import validation_success

    file = out / f"{_slug(policy)}.json" if out is not None else None
    key = {"policy": policy, "episodes": n, "layout": layout, "subjects": list(subjects) if subjects else None}
    if file is not None and file.is_file():
        stored = json.loads(file.read_text())
        if {k: stored.get(k) for k in key} == key:
            return [bool(o) for o in stored["outcomes"]]
    rate, details = validation_success(policy, n, layout, subjects)
    if file is not None:
        file.parent.mkdir(parents=True, exist_ok=True)
        file.write_text(json.dumps({**key, "success": rate, **details}) + "\n")
    return [bool(o) for o in details["outcomes"]]


def select(candidate: str, previous: str, episodes: int = MIN_EPISODES, layout: str = "stratified",
           subjects: Sequence[int] | None = None, out: str | Path | None = None, alpha: float = ALPHA,
           min_episodes: int = MIN_EPISODES) -> dict[str, Any]:
    """Run both policies on the same validation-pool episodes and decide whether the candidate ships.

    Raises:
        SelectionError: before any episode runs, for too few episodes or a subject outside the validation pool.
    """
    check_episodes(episodes, layout, subjects, min_episodes)
    folder = Path(out) if out is not None else None
    new = outcomes(candidate, episodes, layout, subjects, folder)
    old = outcomes(previous, episodes, layout, subjects, folder)
    decision = {"candidate": candidate, "previous": previous, "layout": layout, **paired_decision(new, old, alpha)}
    if folder is not None:
        (folder / "selection.json").write_text(json.dumps(decision, indent=1) + "\n")
    return decision


def main(argv: list[str] | None = None) -> int:
    """The command line of ``scripts/select_checkpoint.py``; exit status 0, or 2 on a refused selection."""
    from scenarios.dataset.validation import LAYOUTS
    from scenarios.protocol.collection import parse_index_list

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("candidate", help="the candidate policy (a vla: checkpoint path or a policy name)")
    parser.add_argument("previous", help="the shipped policy it would replace")
    parser.add_argument("--episodes", type=int, default=MIN_EPISODES)
    parser.add_argument("--layout", default="stratified", choices=LAYOUTS)
    parser.add_argument("--subjects", default=None, help="validation subjects, e.g. 10-19,160-199")
    parser.add_argument("--out", default=None, help="folder of the outcomes and selection.json (resumable)")
    args = parser.parse_args(argv)
    try:
        subjects = parse_index_list(args.subjects, what="subject") if args.subjects else None
        decision = select(args.candidate, args.previous, args.episodes, args.layout, subjects, args.out)
    except ForceuError as exc:
        print(f"select_checkpoint: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(decision))
    return 0


def _slug(policy: str) -> str:
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", policy).strip("._")[:60]
    return f"{safe}-{zlib.crc32(policy.encode()):08x}"
