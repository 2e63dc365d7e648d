"""Closed-loop validation of a learned policy on the validation subjects (DESIGN §8: ids 10-19).

Validation subjects are disjoint from the training pool (0-9 and 20-99) and from every evaluation protocol's subjects
(101-103), so choosing a checkpoint by its validation success does not tune anything on held-out subjects.
The episodes are a fixed function of their index (subject, task, start direction, lying position), so every
checkpoint of a run is scored on the same episodes.
"""

from __future__ import annotations

from typing import Any

from twin import spec

VALIDATION_SUBJECTS = tuple(range(10, 20))
LYING = ("nominal", "higher", "lower")
VALIDATION_MAX_DURATION_S = 25.0


LAYOUTS = ("crossed", "paired", "bodies")


def validation_episodes(n: int, layout: str = "crossed") -> list[Any]:
    """The first ``n`` validation EpisodeSpecs: subjects, tasks, directions and lying positions interleaved.

    ``layout`` ``"crossed"`` (the default since 2026-12-21): episode i scans task 1 + i mod 5 on subject
    (3i + i div 10) mod 10, so the first 50 episodes cover every (task, subject) pair of the 10 validation subjects
    once, 100 twice. ``"paired"`` (the
    layout until 2026-12-21): subject 3i mod 10, which ties each task to two subjects (task 5 is only ever scanned
    on subjects 12 and 17), however many episodes are run. ``"bodies"``: the crossed episodes with the body type
    set in blocks of 15 (slim, normal, obese, …; every task three times in a block), as the evaluation protocols set
    it on their subjects, instead of each subject's own (one obese body among the ten validation subjects, against
    one in three in the protocols).

    Raises:
        ValueError: an unknown ``layout``.
    """
    from scenarios.runner.episode import EpisodeSpec

    if layout not in LAYOUTS:
        raise ValueError(f"unknown validation layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
    out = []
    for i in range(n):
        k = (i * 3 + (i // 10 if layout != "paired" else 0)) % len(VALIDATION_SUBJECTS)
        body = spec.BODY_TYPES[(i // 15) % 3] if layout == "bodies" else None  # slim, normal, obese
        out.append(EpisodeSpec(task=1 + i % 5, subject=VALIDATION_SUBJECTS[k], body_type=body,
                               seed=1000 + i, start_direction=(i * 3) % 8, lying_position=LYING[(i // 5) % 3],
                               max_duration_s=VALIDATION_MAX_DURATION_S))
    return out


def validation_success(policy_name: str, n: int, layout: str = "crossed") -> tuple[float, dict[str, Any]]:
    """Success rate of a policy (a ``vla:`` checkpoint path or any policy name) over ``n`` validation episodes
    (``validation_episodes(n, layout)``), on the controller the policy names; returns (rate, details with
    per-episode outcomes, tasks, subjects and force figures)."""
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import run_episode
    from twin.world import process_world

    name = policy_name if ":" in policy_name or policy_name in ("hybrid", "admittance", "expert") \
        else f"vla:{policy_name}"
    policy = make_policy(name)
    controller = default_controller(policy)
    episodes = validation_episodes(n, layout)
    outcomes, in_band, peaks = [], [], []
    for episode in episodes:
        result = run_episode(policy, episode, controller=controller, world=process_world())
        outcomes.append(bool(result.success))
        in_band.append(float(result.metrics.get("force_in_band_frac", float("nan"))))
        peaks.append(float(result.metrics.get("force_peak_n", float("nan"))))
    rate = sum(outcomes) / max(len(outcomes), 1)
    return rate, {"controller": controller, "outcomes": outcomes, "force_in_band_frac": in_band,
                  "force_peak_n": peaks, "subjects": list(VALIDATION_SUBJECTS), "fps": spec.POLICY_HZ,
                  "layout": layout, "episode_tasks": [e.task for e in episodes],
                  "episode_subjects": [e.subject for e in episodes]}
