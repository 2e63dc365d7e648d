"""The retry arm against its plain policy on validation episodes, running only the episodes where they can differ.

``vla:PATH?retry=S`` (``scenarios.policies.retry.RetryOnStall``) passes every reply of the plain ``vla:PATH`` through,
and seeds it the same way, until the episode has spent ``S`` seconds in contact; contact time never exceeds the
episode's duration, so an episode the plain policy ends in under ``S`` seconds is the retry arm's episode bit for
bit (tests/scenarios/policies/test_policies_retry.py checks the pass-through). This module runs the plain policy on
the chosen validation episodes (or reads a plain record known to come from the same code), runs the retry arm only
where the plain episode lasted ``S`` seconds or more, and makes the paired table of ``selection.paired_decision``.

Each episode's pair is appended to ``OUT/pairs.jsonl`` as it ends (a killed run resumes); the key line names the
policies, the episodes, the layout and the code (``git describe``), and a file with another key is refused, not
mixed.

    python scripts/retry_paired.py vla:checkpoints/forceu-vla+pool-dagger --stall 20 --indices 154-199 \
        --out out/retry-paired
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

from scenarios.dataset.selection import SelectionError, code_version, episode_record, paired_decision, read_indexed


def retry_name(policy: str, stall_s: float) -> str:
    """The retry arm's policy name: ``policy?retry=S`` (``&retry=S`` after an existing query)."""
    return f"{policy}{'&' if '?' in policy else '?'}retry={stall_s:g}"


def _read_pairs(file: Path, key: dict) -> dict[int, dict]:
    stored, done = read_indexed(file)
    if stored is not None and stored != key:
        raise SelectionError(f"{file} holds pairs of another run ({json.dumps(stored)}); this one is "
                             f"{json.dumps(key)}: give another --out")
    return done


def pair(policy: str, stall_s: float, episode: Any, plain: dict | None = None) -> dict[str, Any]:
    """One episode's plain and retry outcomes; the retry episode runs only if the plain one lasted ``stall_s``."""
    plain = plain or episode_record(policy, episode)
    if plain["duration_s"] < stall_s:
        return {"plain": plain, "retry": plain, "retry_ran": False}
    return {"plain": plain, "retry": episode_record(retry_name(policy, stall_s), episode), "retry_ran": True}


def retry_paired(policy: str, stall_s: float, indices: Sequence[int], out: str | Path, episodes: int = 200,
                 layout: str = "stratified", plain_records: dict[int, dict] | None = None) -> dict[str, Any]:
    """The paired table of the retry arm against ``policy`` on validation episodes ``indices`` of the
    ``episodes``-episode ``layout``; ``plain_records`` (index → ``episode_record``) are used instead of running the
    plain policy, and must come from this code. Resumes from ``OUT/pairs.jsonl``.

    Raises:
        SelectionError: an index outside the layout, a non-positive stall time, or an ``out`` of another run.
    """
    from scenarios.dataset.validation import validation_episodes

    if not stall_s > 0:
        raise SelectionError(f"stall {stall_s!r} s: give a positive number of seconds in contact")
    all_episodes = validation_episodes(episodes, layout, None)
    bad = [i for i in indices if not 0 <= i < len(all_episodes)]
    if bad:
        raise SelectionError(f"episode indices {bad}: the {layout} layout has episodes 0-{len(all_episodes) - 1}")
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    file = folder / "pairs.jsonl"
    key = {"policy": policy, "stall_s": stall_s, "episodes": episodes, "layout": layout, "code": code_version()}
    done = _read_pairs(file, key)
    if not file.is_file():
        file.write_text(json.dumps(key) + "\n")
    for index in indices:
        if index in done:
            continue
        record = {"index": index, **pair(policy, stall_s, all_episodes[index], (plain_records or {}).get(index))}
        done[index] = record
        with file.open("a") as stream:
            stream.write(json.dumps(record) + "\n")
    rows = [done[i] for i in indices]
    table = paired_decision([r["retry"]["success"] for r in rows], [r["plain"]["success"] for r in rows])
    table.pop("ship")  # a retry arm is its own arm: it never replaces the headline checkpoint
    summary = {**key, "indices": list(indices), "paired": table.pop("episodes"),
               "retry_episodes_run": sum(r["retry_ran"] for r in rows), **table}
    (folder / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
