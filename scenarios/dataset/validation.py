"""Closed-loop validation of a learned policy on the validation subjects (``scenarios.protocol.pools``).

Validation subjects (10-19, and 160-199 for the stratified layout) are disjoint from the training pool and from
every evaluation protocol's subjects (101-103, 200-244), so choosing a checkpoint by its validation success does not
tune anything on held-out subjects: :func:`validation_episodes` refuses a protocol's subjects. The episodes are a
fixed function of their index (subject, task, start direction, lying position, body type), so every checkpoint of a
run is scored on the same episodes.
"""

from __future__ import annotations

from typing import Any, Sequence

from scenarios.dataset.sources import EVALUATION_MAX_DURATION_S
from scenarios.protocol.pools import VALIDATION_SUBJECTS, refuse_protocol_subjects
from twin import spec

FIRST_TEN = VALIDATION_SUBJECTS[:10]  # 10-19: the crossed, paired and bodies layouts (those of earlier sessions)
LYING = ("nominal", "higher", "lower")
# as long as the evaluation's episodes (90 s; 25 s until 2026-12-23): a learner that drifts after landing
# fails here as it would there, instead of being cut before it could fail or recover
VALIDATION_MAX_DURATION_S = EVALUATION_MAX_DURATION_S
# the stratified layout oversamples what fails on the protocols (docs/results.md): task 5 (a third of the episodes),
# lying higher or lower (four in five), obese bodies (three in seven); cycle lengths 6, 5 and 7 are coprime, so the
# three cross evenly (every combination in 210 episodes) and any run of episodes mixes them
STRATIFIED_TASKS = (5, 1, 2, 5, 3, 4)
STRATIFIED_LYING = ("higher", "lower", "nominal", "higher", "lower")
STRATIFIED_BODIES = ("obese", "slim", "obese", "normal", "obese", "slim", "normal")

LAYOUTS = ("crossed", "paired", "bodies", "stratified")


def _stratified(i: int, subjects: Sequence[int]) -> dict[str, Any]:
    """Episode i of the stratified layout: every subject of the pool once per len(subjects) episodes."""
    n = len(subjects)
    return dict(task=STRATIFIED_TASKS[i % 6], subject=subjects[(7 * i + i // n) % n],
                body_type=STRATIFIED_BODIES[i % 7], seed=5000 + i,
                start_direction=spec.START_DIRECTIONS[(i + i // 6) % len(spec.START_DIRECTIONS)],
                lying_position=STRATIFIED_LYING[i % 5])


def validation_episodes(n: int, layout: str = "crossed", subjects: Sequence[int] | None = None) -> list[Any]:
    """The first ``n`` validation EpisodeSpecs: subjects, tasks, directions and lying positions interleaved.

    ``layout`` ``"crossed"`` (the default since 2026-12-21): episode i scans task 1 + i mod 5 on subject
    (3i + i div 10) mod 10, so the first 50 episodes cover every (task, subject) pair of the 10 validation subjects
    once, 100 twice. ``"paired"`` (the
    layout until 2026-12-21): subject 3i mod 10, which ties each task to two subjects (task 5 is only ever scanned
    on subjects 12 and 17), however many episodes are run. ``"bodies"``: the crossed episodes with the body type
    set in blocks of 15 (slim, normal, obese, …; every task three times in a block), as the evaluation protocols set
    it on their subjects, instead of each subject's own (one obese body among the ten validation subjects, against
    one in three in the protocols). ``"stratified"``: the whole validation pool (10-19, 160-199), oversampling what
    fails (``STRATIFIED_*``: task 5, lying higher and lower, obese bodies).

    Args:
        n: episodes.
        layout: one of ``LAYOUTS``.
        subjects: the subjects the layout cycles over (default: 10-19, or the whole pool for ``stratified``).

    Raises:
        ValueError: an unknown ``layout``.
        scenarios.protocol.pools.SubjectPoolError: a subject of an evaluation protocol among ``subjects``.
    """
    from scenarios.runner.episode import EpisodeSpec

    if layout not in LAYOUTS:
        raise ValueError(f"unknown validation layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
    pool = tuple(subjects) if subjects is not None else (VALIDATION_SUBJECTS if layout == "stratified"
                                                         else FIRST_TEN)
    refuse_protocol_subjects(pool, "validation")
    out = []
    for i in range(n):
        if layout == "stratified":
            out.append(EpisodeSpec(**_stratified(i, pool), max_duration_s=VALIDATION_MAX_DURATION_S))
            continue
        k = (i * 3 + (i // 10 if layout != "paired" else 0)) % len(pool)
        body = spec.BODY_TYPES[(i // 15) % 3] if layout == "bodies" else None  # slim, normal, obese
        out.append(EpisodeSpec(task=1 + i % 5, subject=pool[k], body_type=body,
                               seed=1000 + i, start_direction=(i * 3) % 8, lying_position=LYING[(i // 5) % 3],
                               max_duration_s=VALIDATION_MAX_DURATION_S))
    return out


def validation_success(policy_name: str, n: int, layout: str = "crossed",
                       subjects: Sequence[int] | None = None) -> tuple[float, dict[str, Any]]:
    """Success rate of a policy (a ``vla:`` checkpoint path or any policy name) over ``n`` validation episodes
    (``validation_episodes(n, layout, subjects)``, which refuses protocol subjects before anything runs), on the
    controller the policy names; returns (rate, details with per-episode outcomes, tasks, subjects and force
    figures)."""
    from scenarios.policies.registry import default_controller, make_policy
    from scenarios.runner.episode import run_episode
    from twin.world import process_world

    episodes = validation_episodes(n, layout, subjects)
    name = policy_name if ":" in policy_name or policy_name in ("hybrid", "admittance", "expert") \
        else f"vla:{policy_name}"
    policy = make_policy(name)
    controller = default_controller(policy)
    outcomes, in_band, peaks = [], [], []
    for episode in episodes:
        result = run_episode(policy, episode, controller=controller, world=process_world())
        outcomes.append(bool(result.success))
        in_band.append(float(result.metrics.get("force_in_band_frac", float("nan"))))
        peaks.append(float(result.metrics.get("force_peak_n", float("nan"))))
    rate = sum(outcomes) / max(len(outcomes), 1)
    return rate, {"controller": controller, "outcomes": outcomes, "force_in_band_frac": in_band,
                  "force_peak_n": peaks, "subjects": sorted({e.subject for e in episodes}), "fps": spec.POLICY_HZ,
                  "layout": layout, "episode_tasks": [e.task for e in episodes],
                  "episode_subjects": [e.subject for e in episodes],
                  "episode_lying": [e.lying_position for e in episodes],
                  "episode_bodies": [e.body_type for e in episodes]}
