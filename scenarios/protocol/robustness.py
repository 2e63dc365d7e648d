"""Generalisation under patient disturbances."""

from __future__ import annotations

from typing import Any

from scenarios.protocol.builtin import builtin
from scenarios.protocol.model import Scenario


def robustness(**overrides: Any) -> Scenario:
    """Disturbances the policies never saw at this strength (defaults in ``robustness.json``).

    Task:
        The five standard-plane tasks, 4 trials per task and BMI class on the held-out subjects 101-103
        (60 episodes per policy), each under one disturbance; the report breaks results down per disturbance
        (the paper's Generalization Ability section, Fig. 7, extended with breathing and motion).

    Randomizations:
        Disturbances cycled over the trials, 3 per task each: lying higher (+6 cm along the bed), lying lower
        (-6 cm), deep breathing (liver and kidney excursion about 40 mm, docs/design.md, "Breathing"), and a patient
        shift of 3 cm cranially in the middle of the scan; approach directions cycled over the 8 of the paper; seeded
        breathing phase and sensor noise, the same for every policy.

    Success:
        As ``paper``: the standard plane held for at least 1 s with the force in 3-8 N, before the 90 s time
        limit and without a protective stop; after a patient shift the plane is the shifted patient's.

    Args:
        **overrides: scenario fields to replace.
    """
    return builtin("robustness", **overrides)
