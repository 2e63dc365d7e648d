"""Episode sources: what ``collect`` calls once per plan entry attempt to get recorded frames.

A source is a callable ``source(entry, seed, max_duration_s=...) -> SourceEpisode``; an attempt that has not
succeeded within ``max_duration_s`` fails. Names:

* ``expert`` (default): the twin's episode runner with the ``expert`` policy and the hybrid controller.
* ``synthetic[:frames=LO-HI,fail_rate=P,delay_s=S]``: plausible generated frames, no physics (tests, speed
  of the writer alone).
* ``module:function``: any importable callable with the same signature.

Sources are resolved by name inside each worker process, so they never need to be pickled.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable

from scenarios.dataset.errors import SourceError
from scenarios.dataset.plan import PlanEntry
from twin import spec

BUILTIN_SOURCES = ("expert", "synthetic")


@dataclass
class SourceEpisode:
    """One recorded attempt.

    Attributes:
        frames: per-frame dicts: spec observation keys + ``action`` + ``stage`` (+ ``timestamp``).
        success: whether the attempt reached the standard plane (only successes are kept).
        body_type: the subject's body type (a value of ``twin.spec.BODY_TYPES``).
        metrics: the runner's metrics (JSON-serialisable values are kept in the staging record).
        retry: False when another seed cannot help (an unreachable start pose): the entry is given up.
    """

    frames: list[dict[str, Any]]
    success: bool
    body_type: str
    metrics: dict[str, Any] = field(default_factory=dict)
    retry: bool = True


EpisodeSource = Callable[..., SourceEpisode]  # (entry: PlanEntry, seed: int, max_duration_s: float)
DEFAULT_MAX_DURATION_S = 20.0  # expert successes take 4-11 s; failures run to the limit, so it sets their cost

_POLICY_CACHE: dict[str, Any] = {}


def expert_source(entry: PlanEntry, seed: int, max_duration_s: float = DEFAULT_MAX_DURATION_S) -> SourceEpisode:
    """Record one expert episode with the twin's runner (hybrid force/position control)."""
    from scenarios.episode import EpisodeSpec, run_episode  # the runner loads PyBullet; import in the worker
    from scenarios.episode_setup import EpisodeSetupError
    from scenarios.policies.registry import make_policy
    from twin.anatomy import make_subject

    policy = _POLICY_CACHE.get("expert")
    if policy is None:
        policy = _POLICY_CACHE["expert"] = make_policy("expert")
    episode_spec = EpisodeSpec(task=entry.task, subject=entry.subject, seed=seed,
                               lying_position=entry.lying_position, start_direction=entry.start_direction,
                               body_type=None, max_duration_s=max_duration_s)
    try:
        result = run_episode(policy, episode_spec, controller="hybrid", record=True)
    except EpisodeSetupError as exc:
        # An unreachable start pose, say. Retried like a failure: one such start (s09-t5-r07, "IK error 0.5 mm")
        # failed in one run and succeeded when the collection was resumed, so it is not fixed by the entry.
        return SourceEpisode(frames=[], success=False, body_type=make_subject(entry.subject).body_type,
                             metrics={"stop_reason": "setup_error", "error": str(exc)})
    metrics = dict(getattr(result, "metrics", {}) or {})
    return SourceEpisode(frames=list(result.frames), success=bool(result.success),
                         body_type=_body_type(result, metrics), metrics=metrics)


def _body_type(result: Any, metrics: dict[str, Any]) -> str:
    """The body type the runner used (the subject's own when the spec leaves it None)."""
    for candidate in (metrics.get("body_type"), getattr(result, "body_type", None),
                      getattr(getattr(result, "spec", None), "body_type", None)):
        if candidate in spec.BODY_TYPES:
            return str(candidate)
    raise SourceError("the episode runner's result names no body type (looked in result.metrics['body_type'], "
                      f"result.body_type, result.spec.body_type); valid: {list(spec.BODY_TYPES)}")


def _parse_options(text: str) -> dict[str, str]:
    options = {}
    for part in filter(None, text.split(",")):
        key, sep, value = part.partition("=")
        if not sep:
            raise SourceError(f"source option {part!r} must be key=value")
        options[key.strip()] = value.strip()
    return options


def resolve_source(name: str) -> EpisodeSource:
    """Return the source callable a name denotes.

    Raises:
        SourceError: unknown built-in, bad options, or a ``module:function`` that does not import.
    """
    head, _, rest = name.partition(":")
    if head == "expert" and not rest:
        return expert_source
    if head == "synthetic":
        from scenarios.dataset.synthetic import SyntheticSource

        try:
            return SyntheticSource.from_options(_parse_options(rest))
        except (TypeError, ValueError) as exc:
            raise SourceError(f"bad synthetic source options {rest!r}: {exc}; valid: frames=LO-HI, "
                              "fail_rate=P, delay_s=S") from None
    if rest:
        try:
            fn = getattr(importlib.import_module(head), rest)
        except (ImportError, AttributeError) as exc:
            raise SourceError(f"cannot load episode source {name!r}: {exc}") from None
        if not callable(fn):
            raise SourceError(f"episode source {name!r} is not callable")
        return fn
    raise SourceError(f"unknown episode source {name!r}; valid: {', '.join(BUILTIN_SOURCES)}, "
                      "synthetic:frames=LO-HI,fail_rate=P,delay_s=S, or module:function")
