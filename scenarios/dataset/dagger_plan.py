"""The learner episodes of a DAgger round, weighted towards what fails on the validation pool.

The validation failures of the pool-encoder line are task 5 (the left renal hilum), the lying positions
``higher`` and ``lower`` (the policy must read the torso's shift from the cameras) and obese bodies (docs/vla.md).
A round's plan therefore draws its episodes from the full plan over the training subjects (every task, nine
repetitions, so every start direction and lying position of ``make_plan``) with a weight per entry, the product
of the weights of its task, lying position and the subject's body type (``task5=3,higher=2,lower=2,obese=2`` by
default: a task-5 episode of an obese subject lying higher counts 3 x 2 x 2 = 12 times a nominal task-1 episode of
a slim one). The draw is without replacement and a fixed function of its seed (the round), so a resumed round
plans the same episodes.
"""

from __future__ import annotations

import numpy as np

from scenarios.dataset.errors import PlanError
from scenarios.protocol.collection import LYING_ORDER, PAPER_REPETITIONS, PlanEntry, make_plan
from twin.spec import BODY_TYPES

DEFAULT_OVERSAMPLE = "task5=3,higher=2,lower=2,obese=2"
WEIGHT_KEYS = (*(f"task{t}" for t in range(1, 6)), *LYING_ORDER, *BODY_TYPES)


def parse_oversample(text: str) -> dict[str, float]:
    """``"task5=3,higher=2"`` -> ``{"task5": 3.0, "higher": 2.0}``; ``"none"`` -> ``{}`` (a uniform plan).

    Raises:
        PlanError: an unknown key or a weight that is not a positive number (names the valid keys).
    """
    if text.strip().lower() in ("", "none"):
        return {}
    weights = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        try:
            weight = float(value)
        except ValueError:
            weight = float("nan")
        if not sep or key.strip() not in WEIGHT_KEYS or not np.isfinite(weight) or weight <= 0:
            raise PlanError(f"--oversample {text!r}: write KEY=WEIGHT,... with positive weights, KEY one of "
                            f"{', '.join(WEIGHT_KEYS)} (e.g. {DEFAULT_OVERSAMPLE}), or none")
        weights[key.strip()] = weight
    return weights


def entry_weight(entry: PlanEntry, body_type: str, weights: dict[str, float]) -> float:
    """The weight of one plan entry: the product of its task's, lying position's and body type's (1 if unset)."""
    return weights.get(f"task{entry.task}", 1.0) * weights.get(entry.lying_position, 1.0) \
        * weights.get(body_type, 1.0)


def oversampled_plan(subjects, tasks, episodes: int, weights: dict[str, float], seed: int,
                     repetitions: int = PAPER_REPETITIONS) -> list[PlanEntry]:
    """``episodes`` entries of ``make_plan(subjects, tasks, repetitions)`` drawn without replacement with
    probability proportional to :func:`entry_weight` (Efraimidis and Spirakis 2006: the entries with the largest
    ``u ** (1 / w)``), returned in the full plan's order.

    Raises:
        PlanError: more episodes than the full plan holds, or fewer than one.
    """
    from twin.anatomy.subjects import subject_body_type

    candidates = make_plan(subjects, tasks, repetitions)
    if not 1 <= episodes <= len(candidates):
        raise PlanError(f"--episodes {episodes} outside 1..{len(candidates)} (the plan of {len(subjects)} subjects "
                        f"x {len(tasks)} tasks x {repetitions} repetitions)")
    bodies = {s: subject_body_type(s) for s in subjects}
    w = np.array([entry_weight(e, bodies[e.subject], weights) for e in candidates])
    keys = np.random.default_rng([int(seed), 0xDA66E4]).random(len(candidates)) ** (1.0 / w)
    chosen = np.sort(np.argsort(-keys, kind="stable")[:episodes])
    return [candidates[i] for i in chosen]


def plan_shares(plan: list[PlanEntry]) -> dict[str, float]:
    """The share of the plan's episodes per weight key (task, lying position, body type), for the round's record."""
    from twin.anatomy.subjects import subject_body_type

    n = max(len(plan), 1)
    counts = dict.fromkeys(WEIGHT_KEYS, 0)
    for e in plan:
        for key in (f"task{e.task}", e.lying_position, subject_body_type(e.subject)):
            counts[key] += 1
    return {k: round(v / n, 4) for k, v in counts.items()}
