"""The noise-seed axis of a checkpoint selection (issue 32): each model on every episode once per noise seed.

``VLAPolicy`` seeds its initial-noise generator once an episode (``seed``, default 0), so a single-seed selection
pairs one draw of each model's randomness: the shipped model solves 39, 41 and 44 of the stratified layout's 67
task-5 episodes with seeds 0, 1 and 2 (docs/results/noise-seed), and a single-seed +4 is within that spread.
``scripts/select_checkpoint.py CANDIDATE SHIPPED --noise-seeds 0,1`` runs both models on the same validation
episodes once per seed, by the policy name ``NAME?seed=K`` (``seeded``; a name that already sets ``seed`` is
refused). Seed 0 is the name itself, so the single-seed record is reused as that draw; the other seeds' outcomes
go to ``OUT/<slug of NAME?seed=K>.json`` (their key's ``policy`` names the seed, so no single-seed selection reads
them), each resumable episode by episode as ``scenarios.dataset.selection.outcomes`` writes them.

The decision is paired per episode over the seeds: each episode's success rate over the seeds for each model, the
candidate's mean minus the previous one's, and the **subject-level sign-flip test**
(``scenarios.report.clustered.sign_flip_p``) with the episode as the cluster: per episode d = the candidate's
successes minus the previous one's over the seeds, p = P(|Σ ±d| ≥ |Σ d|) under random signs (exact up to 16
episodes with d ≠ 0, else 20,000 seeded draws). The draws of one episode share its subject, pose and start, so they
are not independent: pooled over (episode, seed) pairs McNemar's test would count an episode solved by all seeds of
one model and none of the other's as several discordant pairs, and shrink p by merely repeating it; the sign-flip
test weighs it as one episode (with one seed it is McNemar's test, exact up to 16 discordant episodes). The
candidate ships when its mean is higher and p < ``alpha``. The pooled discordant counts and their McNemar p
(``pooled_*``, draws taken as independent) and each seed's own paired table (``per_seed``) are reported beside it,
and decide nothing.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

from scenarios.dataset import selection
from scenarios.dataset.selection import ALPHA, MIN_EPISODES, ONLY, SelectionError

VLA_BUILTINS = ("hybrid", "admittance", "expert")  # the classical scanners: no noise to seed
SEED_MAX = 2 ** 63 - 1  # torch.Generator.manual_seed's range


def parse_noise_seeds(text: str) -> tuple[int, ...]:
    """``"0,1,2"`` as sorted seeds.

    Raises:
        SelectionError: an empty entry, one that is not an integer, a negative or too large seed, or a repeated one.
    """
    parts = [part.strip() for part in str(text).split(",")]
    seeds = []
    for part in parts:
        if not part:
            raise SelectionError(f"--noise-seeds {text!r}: an empty entry; write the seeds as e.g. 0,1,2")
        try:
            seed = int(part)
        except ValueError:
            raise SelectionError(f"--noise-seeds {text!r}: {part!r} is not an integer seed; write e.g. 0,1,2") \
                from None
        if not 0 <= seed <= SEED_MAX:
            raise SelectionError(f"--noise-seeds {text!r}: seed {seed} is outside 0..{SEED_MAX}")
        if seed in seeds:
            raise SelectionError(f"--noise-seeds {text!r}: seed {seed} is given twice; each draw runs once")
        seeds.append(seed)
    return tuple(sorted(seeds))


def check_policy(policy: str) -> None:
    """Refuse a policy that has no noise seed to set (a classical scanner, a plug-in or remote policy) and one whose
    name already sets ``seed`` (the axis sets each draw's).

    Raises:
        SelectionError: either case, naming the policy.
    """
    from scenarios.policies.registry import split_name

    target, kwargs = split_name(policy)
    if "seed" in kwargs:
        raise SelectionError(f"policy {policy!r} already sets seed={kwargs['seed']}: --noise-seeds sets each "
                             "draw's seed; give the name without it")
    if target in VLA_BUILTINS or (":" in target and not target.startswith("vla:")):
        raise SelectionError(f"policy {policy!r} is not a vla: checkpoint: only ForceU-VLA draws initial noise, "
                             "so --noise-seeds has nothing to set")


def seeded(policy: str, seed: int) -> str:
    """The name of ``policy`` drawing noise seed ``seed``: the name itself for seed 0 (``VLAPolicy``'s default, so
    the single-seed record is that draw), else with ``seed=K`` added to its query."""
    if seed == 0:
        return policy
    return f"{policy}{'&' if '?' in policy else '?'}seed={seed}"


def seed_outcomes(policy: str, seeds: Sequence[int], n: int, layout: str, subjects: Sequence[int] | None,
                  out: Path | None, workers: int, code: str, kernel_set: dict | None) -> dict[int, list[bool]]:
    """A policy's outcomes on the selection's episodes once per noise seed (``selection.outcomes`` of each seeded
    name: its own files, resumable)."""
    return {seed: selection.outcomes(seeded(policy, seed), n, layout, subjects, out, workers, code, kernel_set)
            for seed in seeds}


def clustered_decision(candidate: Mapping[int, Sequence[bool]], previous: Mapping[int, Sequence[bool]],
                       alpha: float = ALPHA) -> dict[str, Any]:
    """The paired comparison per episode over the noise seeds, and whether the candidate ships.

    Returns:
        the seeds, episodes, each model's per-episode success rates and their means, the mean difference, the
        episodes each model did better on, the sign-flip p (1.0 when no episode differs), ``ship`` (a higher mean
        and p < ``alpha``), and beside it the pooled discordant draws, their McNemar p and each seed's table.

    Raises:
        SelectionError: other seeds, or outcome lists of other lengths, for the two models (not the same draws).
    """
    from scenarios.report.clustered import sign_flip_p
    from scenarios.report.paired import mcnemar_exact

    seeds = sorted(candidate)
    if seeds != sorted(previous) or not seeds:
        raise SelectionError(f"noise seeds {seeds} and {sorted(previous)}: a paired test needs the same draws")
    n = len(candidate[seeds[0]])
    if any(len(candidate[s]) != n or len(previous[s]) != n for s in seeds):
        raise SelectionError("outcome lists of different lengths: a paired test needs the same episodes")
    wins = [sum(bool(candidate[s][i]) for s in seeds) for i in range(n)]
    old_wins = [sum(bool(previous[s][i]) for s in seeds) for i in range(n)]
    differences = [a - b for a, b in zip(wins, old_wins)]
    p = sign_flip_p(differences)
    p = 1.0 if p is None else p
    per_seed = {str(s): selection.paired_decision(candidate[s], previous[s], alpha) for s in seeds}
    gains = sum(t["gains"] for t in per_seed.values())
    losses = sum(t["losses"] for t in per_seed.values())
    draws = max(n * len(seeds), 1)
    mean_difference = sum(differences) / draws
    return {"noise_seeds": seeds, "episodes": n, "candidate_mean": sum(wins) / draws,
            "previous_mean": sum(old_wins) / draws, "mean_difference": mean_difference,
            "episodes_better": sum(d > 0 for d in differences), "episodes_worse": sum(d < 0 for d in differences),
            "sign_flip_p": p, "test": "sign flip per episode over the seeds (scenarios.report.clustered)",
            "alpha": alpha, "ship": mean_difference > 0 and p < alpha,
            "pooled_gains": gains, "pooled_losses": losses, "pooled_mcnemar_p": mcnemar_exact(gains, losses),
            "per_seed": per_seed, "episode_rates": {"candidate": [w / len(seeds) for w in wins],
                                                    "previous": [w / len(seeds) for w in old_wins]}}


def decision_file(folder: Path, seeds: Sequence[int]) -> Path:
    """``OUT/selection-seeds-0_1.json``: never the single-seed ``selection.json``."""
    return folder / f"selection-seeds-{'_'.join(map(str, seeds))}.json"


def select_seeds(candidate: str, previous: str, seeds: Sequence[int], episodes: int = MIN_EPISODES,
                 layout: str = "stratified", subjects: Sequence[int] | None = None, out: str | Path | None = None,
                 alpha: float = ALPHA, min_episodes: int = MIN_EPISODES, workers: int = 1, only: str | None = None,
                 allow_dirty: bool = False) -> dict[str, Any]:
    """``selection.select`` once per noise seed: both policies on the same validation episodes with each seed, the
    decision paired per episode (``clustered_decision``), written to ``decision_file``. ``only`` runs one model's
    seeds alone and decides nothing.

    Raises:
        SelectionError: before any episode runs, as ``selection.select`` does, and for a policy ``check_policy``
            refuses.
    """
    if only not in (None, *ONLY):
        raise SelectionError(f"only={only!r}: choose one of {', '.join(ONLY)} (or neither, for the decision)")
    for policy in (candidate, previous):
        check_policy(policy)
    selection.check_episodes(episodes, layout, subjects, min_episodes)
    folder = Path(out) if out is not None else None
    code = selection.check_code(allow_dirty) if folder is not None else selection.code_version()
    now = selection.kernels()
    def run(policy: str) -> dict[int, list[bool]]:
        return seed_outcomes(policy, seeds, episodes, layout, subjects, folder, workers, code, now)

    if only is not None:
        policy = candidate if only == "candidate" else previous
        alone = run(policy)
        return {"policy": policy, "layout": layout, "episodes": episodes, "noise_seeds": list(seeds),
                "successes": {str(s): sum(o) for s, o in alone.items()}, "code": code, "kernels": now}
    new, old = run(candidate), run(previous)
    decision = {"candidate": candidate, "previous": previous, "layout": layout, "code": code, "kernels": now,
                **clustered_decision(new, old, alpha), "breakdown": _pooled_breakdown(new, old, episodes, layout,
                                                                                      subjects)}
    if folder is not None:
        decision_file(folder, seeds).write_text(json.dumps(decision, indent=1) + "\n")
    return decision


def _pooled_breakdown(new: Mapping[int, list[bool]], old: Mapping[int, list[bool]], n: int, layout: str,
                      subjects: Sequence[int] | None, indices: Sequence[int] | None = None) -> dict[str, dict]:
    """``selection.breakdown`` over every (episode, seed) draw (counts of draws, not of episodes)."""
    from scenarios.dataset.validation import validation_episodes

    everything = validation_episodes(n, layout, subjects)
    indices = range(n) if indices is None else indices
    pairs = [(new[s][i], old[s][i], everything[i]) for s in sorted(new) for i in indices]
    return selection.breakdown([a for a, _, _ in pairs], [b for _, b, _ in pairs], [e for _, _, e in pairs])


def status_seeds(candidate: str, previous: str, seeds: Sequence[int], episodes: int, layout: str,
                 subjects: Sequence[int] | None, out: str | Path) -> dict[str, Any]:
    """What a noise-seed selection in ``out`` has finished, running nothing: each model's finished episodes per
    seed, and the per-episode table on the episodes every seed of both finished. Before that is every episode, on
    one code version and (where recorded) one set of kernels, it is an interim table and decides nothing."""
    for policy in (candidate, previous):
        check_policy(policy)
    selection.check_episodes(episodes, layout, subjects)
    folder = Path(out)
    done: dict[str, dict[int, dict[int, bool]]] = {candidate: {}, previous: {}}
    codes, used = set(), set()
    for policy in (candidate, previous):
        for seed in seeds:
            done[policy][seed], code, kernel_set = selection.finished(folder, seeded(policy, seed), episodes, layout,
                                                                       subjects)
            codes.add(code)
            if kernel_set is not None:
                used.add(json.dumps(kernel_set, sort_keys=True))
    common = sorted(set.intersection(*(set(d) for model in done.values() for d in model.values())))
    table = {model: {s: [done[model][s][i] for i in common] for s in seeds} for model in done}
    decision = clustered_decision(table[candidate], table[previous])
    complete = len(common) == episodes and len(codes) == 1 and None not in codes and len(used) <= 1
    return {"candidate": candidate, "previous": previous, "layout": layout,
            "finished": {model: {str(s): len(d) for s, d in done[model].items()} for model in done},
            "codes": sorted(c or "none" for c in codes), "complete": complete, **decision,
            "ship": decision["ship"] and complete,
            "breakdown": _pooled_breakdown(done[candidate], done[previous], episodes, layout, subjects, common)}


def from_command_line(args: Any, subjects: Sequence[int] | None) -> dict[str, Any] | None:
    """The noise-seed part of ``selection.main``: None without ``--noise-seeds`` or with seed 0 alone (the
    single-seed selection then runs, unchanged, once the names are checked), else the seeded status or selection.

    Raises:
        SelectionError: bad ``--noise-seeds``, a policy ``check_policy`` refuses, or what the selection refuses.
    """
    if args.noise_seeds is None:
        return None
    seeds = parse_noise_seeds(args.noise_seeds)
    for policy in (args.candidate, args.previous):
        check_policy(policy)
    if seeds == (0,):
        return None
    if args.status:
        return status_seeds(args.candidate, args.previous, seeds, args.episodes, args.layout, subjects, args.out)
    return select_seeds(args.candidate, args.previous, seeds, args.episodes, args.layout, subjects, args.out,
                        workers=args.workers, only=args.only, allow_dirty=args.allow_dirty)
