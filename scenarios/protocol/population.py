"""A population of held-out subjects, so that a comparison says something about patients, not three anatomies."""

from __future__ import annotations

from typing import Any

from scenarios.protocol.builtin import builtin
from scenarios.protocol.model import Scenario


def population(**overrides: Any) -> Scenario:
    """45 held-out subjects, one trial per task on each (defaults in ``population.json``).

    Task:
        The five standard-plane tasks of ``paper`` on 45 subjects that nothing else uses
        (``scenarios.protocol.pools``): 200-214 scanned as slim, 215-229 as normal, 230-244 as obese (the protocol
        sets the body type, as ``paper`` does on 101-103). Trial i of a BMI class scans its i-th subject, so every
        subject is scanned once per task: 225 episodes per policy, five per subject.

    Randomizations:
        Each subject's own anatomy (drawn from its id); the start pose cycles over the 8 approach directions; the
        lying position cycles over nominal / higher / lower across the subjects (5 subjects of each per class,
        each keeping its position for its five tasks); normal breathing with a seeded phase; FT-sensor noise
        seeded per episode (``base_seed`` 200000, so no seed is shared with ``paper``), the same for every policy.

    Success:
        As ``paper``: the standard plane held for at least 1 s with the force in 3-8 N, before the 90 s limit and
        without a protective stop. With five episodes per subject the report's intervals and paired tests resample
        subjects (``scenarios.report.clustered``), not episodes.

    Args:
        **overrides: scenario fields to replace.
    """
    return builtin("population", **overrides)
