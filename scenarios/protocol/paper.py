"""The paper's evaluation protocol."""

from __future__ import annotations

from typing import Any

from scenarios.protocol.builtin import builtin
from scenarios.protocol.model import Scenario


def paper(**overrides: Any) -> Scenario:
    """The paper's evaluation protocol (Experiments section, Evaluation Metrics; defaults in ``paper.json``).

    Task:
        Each of the five standard-plane tasks (``twin.tasks.TASKS``): approach the patient from the start pose,
        establish skin contact and bring the probe to the task's standard plane. 45 trials per task, 15 per BMI
        class (slim, normal, obese), on held-out subjects 101 (slim), 102 (normal), 103 (obese) — never the
        training subjects 0-9; the paper averages "over three subjects". 225 episodes per policy.

    Randomizations:
        The start pose cycles over the paper's 8 approach directions (Fig. 3(c)); the lying position cycles
        over nominal / higher / lower (+-6 cm along the bed, Fig. 7), 5 trials of each per class; normal free
        breathing with a seeded phase; FT-sensor noise seeded per episode. Seeds: ``10000 * task + 1000 *
        body_index + trial`` (``base_seed`` 0), the same for every policy.

    Success:
        The runner's criterion: the standard plane reached and held for at least 1 s with the contact force in
        the 3-8 N band, before the 90 s time limit and without a protective stop (force above 25 N). Reported:
        success rate with a Wilson 95% interval, timesteps (15 Hz) to success, force profile in contact, safety
        interventions.

    Args:
        **overrides: scenario fields to replace (e.g. ``trials_per_body_type=5``).
    """
    return builtin("paper", **overrides)
