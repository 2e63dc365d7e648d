"""Episode sources: what ``collect`` calls once per plan entry attempt to get recorded frames.

A source is a callable ``source(entry, seed, max_duration_s=...) -> SourceEpisode``; an attempt that has not
succeeded within ``max_duration_s`` fails. Names:

* ``expert`` (default): the twin's episode runner with the ``expert`` policy (the Markov privileged labeller,
  ``controllers.scanners.labeller``) on the controller it names (position); each frame's action is the increment
  it commanded. ``expert?hold=RULE&target=TARGET``: its options (``LABELLER_OPTIONS``), e.g. ``target=window``,
  task 5's acceptable acoustic window nearest the atlas plane (``controllers.scanners.task5_windows``); the DAgger
  and DART sources take the same two options.
* ``expert-survey`` (``expert-survey?task5=RULE&dwell_steps=N&hold_at=WHERE&hold=RULE&target=TARGET``): the same
  with task 5's surveying labeller (``controllers.survey_labeller``: the atlas window, then the orbited ones, scored
  with the learned score, then the best one seen, then the Markov convergence; ``task5=truth`` gives the Markov
  labels; ``hold_at=acceptable`` labels the hold wherever the view is acceptable, the survey's label elsewhere).
  ``dagger:CHECKPOINT?labeller=expert-survey`` (and its ``task5``, ``dwell_steps``) makes it the DAgger labeller:
  it is reset at each episode and labels the learner's states in order, so its survey advances on the learner's
  own frames (a window counts as visited when the learner's probe is on it, or after ``MOVE_STEPS`` steps of the
  labeller's slide towards it wherever the probe is, and is scored from the learner's B-mode frames there), the
  labeller replayed along the learner's episode. A labeller with memory is refused with ``beta`` > 0 and in DART,
  where the acting and the labelling copies would each advance a survey of their own.
* ``dagger:CHECKPOINT`` (also ``dagger:CHECKPOINT?round=K``): the learner of a VLA checkpoint acts on its own
  controller, the labeller labels every state it visits (DAgger); every attempt is kept, successful or not.
  ``&beta=B``: each chunk is the labeller's with probability B, else the learner's (the β-mixture of Ross et al.
  2011); the labels stay the labeller's.
* ``dart`` (``dart?round=K&sigma_mm=S&sigma_deg=A``): the labeller acts with Gaussian noise added to each executed
  step (S mm and A degrees per step, the probe axis left to its force loop), its clean labels recorded (DART,
  Laskey et al., CoRL 2017); every attempt kept.
* ``synthetic[:frames=LO-HI,fail_rate=P,delay_s=S]``: plausible generated frames, no physics (tests, speed
  of the writer alone).
* ``module:function``: any importable callable with the same signature.

Sources are resolved by name inside each worker process, so they never need to be pickled.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, Callable

from scenarios.dataset.errors import SourceError
from scenarios.protocol.collection import PlanEntry
from twin import spec
from twin.io import load_attr

BUILTIN_SOURCES = ("expert", "expert-survey", "dagger:CHECKPOINT", "dart", "synthetic")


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
    keep: bool | None = None  # None: keep the attempt when it succeeded (DAgger keeps every attempt)
    source: str = "expert"  # the per-episode source recorded in the dataset (expert, dagger-1, ...)

    @property
    def kept(self) -> bool:
        """Whether the attempt goes into the dataset."""
        return self.success if self.keep is None else bool(self.keep)


EpisodeSource = Callable[..., SourceEpisode]  # (entry: PlanEntry, seed: int, max_duration_s: float)
DEFAULT_MAX_DURATION_S = 20.0  # expert successes take 4-11 s; failures run to the limit, so it sets their cost
# the evaluation's time limit (the paper protocol's, scenarios/protocol/paper.json): DAgger's learner episodes and the
# closed-loop validation run as long, so the states a learner drifts into before the limit are labelled and scored
EVALUATION_MAX_DURATION_S = 90.0
EPISODE_SOURCES = {"expert": "labeller", "dagger": "learner", "mix": "learner+labeller", "dart": "labeller+noise"}

_POLICY_CACHE: dict[str, Any] = {}


def _cached_policy(name: str) -> Any:
    from scenarios.policies.registry import make_policy

    policy = _POLICY_CACHE.get(name)
    if policy is None:
        policy = _POLICY_CACHE[name] = make_policy(name)
    return policy


LABELLER_OPTIONS = ("hold", "target")  # MarkovLabeller's options a source name may carry
LABELLERS = ("expert", "expert-survey")  # the labellers a source may name (scenarios.policies.registry)
SURVEY_OPTIONS = ("task5", "dwell_steps", "hold_at")  # expert-survey's own (controllers.survey_labeller)


def _survey_options(labeller: str, survey: dict[str, Any]) -> list[tuple[str, str]]:
    """``expert-survey``'s options other than the defaults as (key, value) pairs, checked."""
    if labeller not in LABELLERS:
        raise SourceError(f"unknown labeller {labeller!r}; valid: {', '.join(LABELLERS)}")
    unknown = sorted(set(survey) - set(SURVEY_OPTIONS))
    if unknown or (survey and labeller != "expert-survey"):
        valid = ", ".join(SURVEY_OPTIONS) if labeller == "expert-survey" else "none (they are expert-survey's)"
        raise SourceError(f"labeller {labeller} takes no option(s) {', '.join(unknown or sorted(survey))}; "
                          f"valid: hold, target and {valid}")
    from controllers.survey_labeller import DWELL_STEPS, HOLD_AT, TASK5_RULES

    task5, dwell = str(survey.get("task5", TASK5_RULES[0])), survey.get("dwell_steps", DWELL_STEPS)
    hold_at = str(survey.get("hold_at", HOLD_AT[0]))
    if task5 not in TASK5_RULES:
        raise SourceError(f"unknown expert-survey task5 rule {task5!r}; valid: {', '.join(TASK5_RULES)}")
    if hold_at not in HOLD_AT:
        raise SourceError(f"unknown expert-survey hold_at {hold_at!r}; valid: {', '.join(HOLD_AT)}")
    try:
        dwell_ok = int(str(dwell)) >= 1
    except ValueError:
        dwell_ok = False
    if not dwell_ok:
        raise SourceError(f"expert-survey dwell_steps must be an integer >= 1, got {dwell!r}")
    return [(k, str(v)) for k, v, default in (("task5", task5, TASK5_RULES[0]),
                                              ("dwell_steps", int(str(dwell)), DWELL_STEPS),
                                              ("hold_at", hold_at, HOLD_AT[0])) if v != default]


def labeller_options(hold: str = "view", target: str = "standard", labeller: str = "expert", **survey: Any) -> str:
    """The labeller's options other than the defaults as a query, e.g. ``hold=breath&target=nearest``
    (empty for the default labeller); the form both ``expert?…`` and ``dagger:CKPT?round=K&…`` carry. With
    ``labeller="expert-survey"`` it starts ``labeller=expert-survey`` and carries the survey's options (``task5``,
    ``dwell_steps``, ``hold_at``; the form of ``dagger:…`` and ``dart?…``).

    Raises:
        SourceError: an unknown labeller, hold rule, target or survey option (the message lists the valid ones).
    """
    from controllers.scanners.labeller import HOLD_RULES, TARGETS

    if hold not in HOLD_RULES:
        raise SourceError(f"unknown labeller hold rule {hold!r}; valid: {', '.join(HOLD_RULES)}")
    if target not in TARGETS:
        raise SourceError(f"unknown labeller target {target!r}; valid: {', '.join(TARGETS)}")
    pairs = [(k, v) for k, v, default in (("hold", hold, "view"), ("target", target, "standard")) if v != default]
    pairs += _survey_options(labeller, survey)
    head = [("labeller", labeller)] if labeller != "expert" else []
    return "&".join(f"{k}={v}" for k, v in head + pairs)


def labeller_name(hold: str = "view", target: str = "standard", labeller: str = "expert", **survey: Any) -> str:
    """The policy name of the labeller (``expert``: the Markov labeller of ``controllers.scanners.labeller``;
    ``expert-survey``: ``controllers.survey_labeller``) with hold rule ``hold``, slide target ``target`` and the
    survey's options, e.g. ``expert-survey?task5=truth``."""
    options = labeller_options(hold, target, labeller, **survey).removeprefix(f"labeller={labeller}")
    return labeller + ("?" + options.lstrip("&") if options else "")


def has_memory(labeller: str = "expert", **survey: Any) -> bool:
    """Whether the labeller's label depends on the episode so far (the survey labeller on task 5)."""
    return labeller == "expert-survey" and str(survey.get("task5", "survey")) != "truth"


def parse_labeller(text: str) -> dict[str, Any]:
    """``expert``, ``expert-survey`` or ``expert-survey?task5=RULE&dwell_steps=N`` as the keyword arguments of
    :func:`labeller_name` (``labeller`` and the survey's options; the hold rule and target are their own flags).

    Raises:
        SourceError: an unknown labeller or option, or a hold rule / target in the query.
    """
    name, _, query = str(text).strip().partition("?")
    options = _parse_options(query.replace("&", ","))
    if set(options) & set(LABELLER_OPTIONS):
        raise SourceError(f"labeller {text!r}: give the hold rule and target as their own options (--hold, "
                          "--target), not in the labeller's name")
    labeller_options(labeller=name, **options)  # refuses an unknown labeller or option now
    return {"labeller": name, **options}


def _labeller_kwargs(options: dict[str, str]) -> dict[str, Any]:
    """The labeller's keyword arguments of a source's options (``labeller``, ``hold``, ``target``, the survey's),
    checked."""
    kwargs = {k: options[k] for k in ("labeller", *LABELLER_OPTIONS, *SURVEY_OPTIONS) if k in options}
    labeller_options(**kwargs)
    return kwargs


def expert_source(entry: PlanEntry, seed: int, max_duration_s: float = DEFAULT_MAX_DURATION_S,
                  hold: str = "view", target: str = "standard", labeller: str = "expert",
                  **survey: Any) -> SourceEpisode:
    """Record one demonstration of the labeller (``expert``: Markov, ``expert-survey``: task 5's survey first) on
    the controller it names (position control)."""
    policy = _cached_policy(labeller_name(hold, target, labeller, **survey))
    return _record(policy, entry, seed, max_duration_s, labeller=None, source="expert")


def episode_source(name: str) -> tuple[int, str]:
    """(round, who acted) of a per-episode source: ``expert`` -> (0, "labeller"), ``dagger-3`` -> (3, "learner"),
    ``mix-1`` -> (1, "learner+labeller"), ``dart-2`` -> (2, "labeller+noise").

    Raises:
        SourceError: a name of no known form.
    """
    head, _, index = str(name).partition("-")
    if head in EPISODE_SOURCES and (index.isdigit() or (head == "expert" and not index)):
        return int(index or 0), EPISODE_SOURCES[head]
    raise SourceError(f"episode source {name!r} is none of expert, dagger-K, mix-K, dart-K")


def dagger_source(checkpoint: str, round_index: int = 1, hold: str = "view",
                  target: str = "standard", beta: float = 0.0, labeller: str = "expert",
                  **survey: Any) -> EpisodeSource:
    """A DAgger source: the checkpoint's policy acts (each chunk the labeller's with probability ``beta``), the
    labeller labels each visited state; all attempts kept. A labeller with memory (``expert-survey``) is reset
    at each episode and advances on the learner's states (the module docstring); it is refused with ``beta`` > 0.
    """
    from scenarios.dataset.mixing import LabellerMixture, check_share

    name = labeller_name(hold, target, labeller, **survey)
    beta = check_share(beta, "beta")
    if beta > 0 and has_memory(labeller, **survey):
        raise SourceError(f"beta={beta:g} with {name}: a labeller with memory cannot both act in the mixture and "
                          "label every frame (its survey would advance twice a step); use beta=0")

    def source(entry: PlanEntry, seed: int, max_duration_s: float = DEFAULT_MAX_DURATION_S) -> SourceEpisode:
        learner = _cached_policy(f"vla:{checkpoint}")
        labeller = _cached_policy(name)
        labeller.reset()  # the runner resets the acting policy only; the survey starts afresh with the episode
        actor = LabellerMixture(learner, labeller, beta, seed) if beta > 0 else learner
        kind = "mix" if beta > 0 else "dagger"
        episode = _record(actor, entry, seed, max_duration_s, labeller=labeller, source=f"{kind}-{round_index}")
        episode.keep = bool(episode.frames)
        return episode

    source.__name__ = f"dagger_round_{round_index}"
    return source


def dart_source(round_index: int = 1, sigma_mm: float = 1.0, sigma_deg: float = 0.5, hold: str = "view",
                target: str = "standard", labeller: str = "expert", **survey: Any) -> EpisodeSource:
    """A DART source: the labeller acts with noise injected into its executed steps, its clean labels are
    recorded; all attempts kept. A labeller with memory is refused (the acting and the labelling copy would
    each advance a survey)."""
    from scenarios.dataset.mixing import NoisyActions

    name = labeller_name(hold, target, labeller, **survey)
    if has_memory(labeller, **survey):
        raise SourceError(f"DART with {name}: a labeller with memory cannot both act and label every frame")
    NoisyActions.check(sigma_mm, sigma_deg)

    def source(entry: PlanEntry, seed: int, max_duration_s: float = DEFAULT_MAX_DURATION_S) -> SourceEpisode:
        labeller = _cached_policy(name)
        actor = NoisyActions(labeller, sigma_mm, sigma_deg, seed)
        episode = _record(actor, entry, seed, max_duration_s, labeller=labeller, source=f"dart-{round_index}")
        episode.keep = bool(episode.frames)
        return episode

    source.__name__ = f"dart_round_{round_index}"
    return source


def _record(policy: Any, entry: PlanEntry, seed: int, max_duration_s: float, labeller: Any,
            source: str) -> SourceEpisode:
    from scenarios.policies.registry import default_controller
    from scenarios.runner.episode import EpisodeSpec, run_episode  # the runner loads PyBullet; import in the worker
    from scenarios.runner.setup import EpisodeSetupError
    from twin.anatomy import make_subject
    from twin.world import process_world

    refused = refuse_defect(entry)
    if refused is not None:
        return refused
    episode_spec = EpisodeSpec(task=entry.task, subject=entry.subject, seed=seed,
                               lying_position=entry.lying_position, start_direction=entry.start_direction,
                               body_type=None, max_duration_s=max_duration_s)
    try:
        result = run_episode(policy, episode_spec, controller=default_controller(policy), record=True,
                             labeller=labeller, world=process_world())  # one world per worker, reset each time
    except EpisodeSetupError as exc:
        # An unreachable start pose, say. Retried like a failure: one such start (s09-t5-r07, "IK error 0.5 mm")
        # failed in one run and succeeded when the collection was resumed, so it is not fixed by the entry.
        return SourceEpisode(frames=[], success=False, body_type=make_subject(entry.subject).body_type,
                             metrics={"stop_reason": "setup_error", "error": str(exc)})
    metrics = dict(getattr(result, "metrics", {}) or {})
    return SourceEpisode(frames=list(result.frames), success=bool(result.success),
                         body_type=_body_type(result, metrics), metrics=metrics, source=source)


def refuse_defect(entry: PlanEntry) -> SourceEpisode | None:
    """An empty, final attempt where the labeller's target view does not pass the task's criterion (no acceptable
    pose found: a twin defect, ``forceu atlas``), so that no demonstration or DAgger label teaches it; None where it
    passes (everywhere the atlas found an acceptable pose)."""
    from twin.anatomy import make_subject
    from twin.views.success_set import teacher_view

    subject = make_subject(entry.subject)
    view = teacher_view(subject, entry.task)
    if view.ok:
        return None
    return SourceEpisode(frames=[], success=False, body_type=subject.body_type, retry=False,
                         metrics={"stop_reason": "teacher_target_not_acceptable",
                                  "error": f"subject {entry.subject} task {entry.task}: the labeller's target view "
                                           f"fails the criterion (visible {view.visible_frac:.2f}); a twin defect"})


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


def _number(options: dict[str, str], key: str, default, kind, what: str):
    try:
        return kind(options.get(key, default))
    except ValueError:
        raise SourceError(f"{what} option {key} must be {'an integer' if kind is int else 'a number'}, got "
                          f"{options[key]!r}") from None


def resolve_source(name: str) -> EpisodeSource:
    """Return the source callable a name denotes.

    Raises:
        SourceError: unknown built-in, bad options, or a ``module:function`` that does not import.
    """
    head, _, rest = name.partition(":")
    if head == "expert" and not rest:
        return expert_source
    labeller, _, query = head.partition("?")
    if labeller in LABELLERS and not rest:  # expert?hold=breath&target=nearest, expert-survey?task5=truth
        options = _parse_options(query.replace("&", ","))
        allowed = (*LABELLER_OPTIONS, *(SURVEY_OPTIONS if labeller == "expert-survey" else ()))
        if set(options) - set(allowed):
            from controllers.scanners.labeller import HOLD_RULES, TARGETS

            raise SourceError(f"bad {labeller} source {name!r}; write {labeller} or {labeller}?"
                              + "&".join(f"{k}={k.upper()}" for k in allowed)
                              + f" (HOLD: {', '.join(HOLD_RULES)}; TARGET: {', '.join(TARGETS)})")
        # an unknown rule, target or survey option is refused now, not at the first episode
        named = {"labeller": labeller} if labeller != "expert" else {}
        return functools.partial(expert_source, **_labeller_kwargs({**options, **named}))
    if head == "dagger":
        path, _, query = rest.partition("?")
        options = _parse_options(query.replace("&", ","))
        if not path or set(options) - {"round", "beta", "labeller", *LABELLER_OPTIONS, *SURVEY_OPTIONS}:
            raise SourceError(f"bad DAgger source {name!r}; write dagger:CHECKPOINT or dagger:CHECKPOINT?round=K "
                              "(&beta=B&hold=RULE&target=TARGET&labeller=expert-survey&task5=RULE&dwell_steps=N"
                              "&hold_at=WHERE)")
        return dagger_source(path, _number(options, "round", 1, int, "DAgger source"),
                             beta=_number(options, "beta", 0.0, float, "DAgger source"),
                             **_labeller_kwargs(options))  # it refuses an unknown labeller, rule or target
    if head.startswith("dart") and head[4:5] in ("", "?") and not rest:  # dart?round=K&sigma_mm=S&sigma_deg=A
        options = _parse_options(head[5:].replace("&", ","))
        if set(options) - {"round", "sigma_mm", "sigma_deg", "labeller", *LABELLER_OPTIONS, *SURVEY_OPTIONS}:
            raise SourceError(f"bad DART source {name!r}; write dart?round=K&sigma_mm=S&sigma_deg=A")
        numbers = [_number(options, key, default, kind, "DART source")
                   for key, default, kind in (("round", 1, int), ("sigma_mm", 1.0, float), ("sigma_deg", 0.5, float))]
        return dart_source(*numbers, **_labeller_kwargs(options))
    if head == "synthetic":
        from scenarios.dataset.synthetic import SyntheticSource

        try:
            return SyntheticSource.from_options(_parse_options(rest))
        except (TypeError, ValueError) as exc:
            raise SourceError(f"bad synthetic source options {rest!r}: {exc}; valid: frames=LO-HI, "
                              "fail_rate=P, delay_s=S") from None
    if rest:
        fn = load_attr(name, f"episode source {name!r}", SourceError)
        if not callable(fn):
            raise SourceError(f"episode source {name!r} is not callable")
        return fn
    raise SourceError(f"unknown episode source {name!r}; valid: {', '.join(BUILTIN_SOURCES)}, "
                      "synthetic:frames=LO-HI,fail_rate=P,delay_s=S, or module:function")
