"""The episode loop: any Policy on any low-level controller, under the safety supervisor.

::

    reset twin (subject, lying position, breathing, start pose) ─ policy.reset()
    every 15 Hz step k (t = k / 15 s):
        render ultrasound (+ cameras only if the policy needs them or the episode is recorded)
        plane quality → success check: standard plane held ≥ 1 s with the force in band (3–8 N)
        when the chunk is due: policy.infer(obs) → supervisor vets it → smoother.set_chunk (replans)
        ~33 ticks at 500 Hz: smoother → controller → supervisor → world.command → world.step
    end: success, time limit, or a protective stop (after its retract)

The loop itself is ``scenarios.runner.loop``; recording, metrics and the patient shift are subscribers
(``scenarios.runner.subscribers``), and any object with their hooks may join them.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np

from controllers import make_controller
from controllers.base import Controller
from controllers.held_force import HeldForceLimits
from controllers.safety import SafetyLimits, SafetySupervisor
from controllers.scanners.privileges import privileges_of
from controllers.smoothing import ChunkSmoother, SmoothingLimits
from scenarios.runner import faults
from scenarios.runner import setup as S
from scenarios.runner.belief import BeliefLog
from scenarios.runner.loop import Episode, run_loop
from scenarios.runner.subscribers import FrameRecorder, MetricsLog, PatientShift, bind_hooks
from twin import spec
from twin.anatomy import Subject, make_subject
from twin.breathing import Breathing
from twin.spec import Policy
from twin.tasks import Task, task_by_name
from twin.ultrasound import UltrasoundSimulator
from twin.views import StandardPlane, atlas_planes, standard_plane
from twin.world import ScannerWorld

SETTLE_TICKS = 10  # let the motors take the start pose: two FT samples before the episode's clock starts


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode.

    Attributes:
        task: task id 1–5; subject: subject id (``twin.anatomy.make_subject``); seed: sensor noise, breathing phase.
        body_type: override of the subject's body type (None: the subject's own).
        lying_position: a key of ``twin.spec.LYING_POSITIONS``; start_direction: 0–7 (45° apart).
        breathing: ``none``, ``normal``, ``deep``.
        patient_shift_m: the patient slides this far along the bed (torso x) [m], over 1 s starting 0.5 s after
            the first skin contact (mid-scan); None for no shift.
        max_duration_s: time limit [s]; force_setpoint_n: the set-point of the force metrics and scanners [N].
        fault: an injected fault (``scenarios.runner.faults.FAULTS``) or None.
        held_force: the supervisor's held-force governor (``controllers.held_force``) on (True) or off (False);
            None: as the ``safety`` limits say (``SafetyLimits``' default: on). Its limit follows the set-point.
    """

    task: int
    subject: int
    seed: int = 0
    body_type: str | None = None
    lying_position: str = "nominal"
    start_direction: int = 0
    breathing: str = "normal"
    patient_shift_m: float | None = None
    max_duration_s: float = 40.0
    force_setpoint_n: float = spec.DEFAULT_FORCE_SETPOINT_N
    fault: str | None = None
    held_force: bool | None = None


@dataclass
class EpisodeResult:
    """The outcome: ``success``, ``metrics`` (dict), ``series`` (15 Hz arrays, plus the 500 Hz force trace),
    ``frames`` (recorded frames when ``record=True``), ``body_type`` and ``stop_reason``."""

    spec: EpisodeSpec
    success: bool
    metrics: dict[str, Any]
    series: dict[str, np.ndarray]
    frames: list[dict[str, Any]] = field(default_factory=list)
    body_type: str = ""
    stop_reason: str = ""


def run_episode(policy: Policy, episode: EpisodeSpec, controller: str | Controller = "position", record: bool = False,
                subscribers: Iterable[Any] = (), **kwargs: Any) -> EpisodeResult:
    """Run one episode of ``policy`` on the twin: ``episode_steps`` driven by ``policy.infer``.

    Args and Raises: as ``episode_steps``.
    """
    policy, fault_subscribers = faults.apply(policy, episode)
    hold_on_error = episode.fault is not None  # under a fault the runner outlives the policy, as a robot would
    steps = episode_steps(policy, episode, controller, record, [*fault_subscribers, *subscribers], **kwargs)
    try:
        obs = next(steps)
        while True:
            try:
                reply = policy.infer(obs)
            except Exception as exc:  # noqa: BLE001 (only under an injected fault; a bug raises otherwise)
                if not hold_on_error:
                    raise
                reply = {"actions": np.zeros((1, spec.ACTION_DIM)), "hold": True, "error": repr(exc)}
            obs = steps.send(reply)
    except StopIteration as stop:
        return stop.value


def episode_steps(policy: Policy, episode: EpisodeSpec, controller: str | Controller = "position",
                  record: bool = False, subscribers: Iterable[Any] = (), *, world: ScannerWorld | None = None,
                  controller_kwargs: dict | None = None, safety: SafetyLimits | None = None,
                  smoothing: SmoothingLimits | None = None,
                  camera_size: tuple[int, int] = spec.DEFAULT_CAMERA_SIZE,
                  us_size: tuple[int, int] = spec.DEFAULT_US_SIZE, labeller: Policy | None = None):
    """The episode as a generator: it yields each observation a policy call needs and receives the reply
    (``reply = yield obs``); its return value (``StopIteration.value``) is the EpisodeResult. ``run_episode``
    drives it with ``policy.infer``; the Gymnasium environment drives it with the agent's actions.

    Args:
        policy: any Policy; it sees privileged keys only if it has ``privileged = True``.
        episode: the EpisodeSpec.
        controller: ``position``, ``hybrid``, ``admittance`` or a Controller instance.
        record: keep the frames (spec observation keys + ``action``, ``stage``, ``timestamp``).
        subscribers: objects with optional ``on_episode_start``/``on_step``/``on_episode_end``.
        world: a ScannerWorld to reuse (one is created and closed otherwise).
        controller_kwargs: keyword arguments of the named controller.
        labeller: a privileged labeller (``label(obs) -> (H, 6)``, e.g. ``MarkovLabeller``); when recording, each
            frame's ``action`` is its label of that frame's state (DAgger: the policy acts, the labeller labels).
            Without one, a recorded frame's ``action`` is the increment the policy commanded for that step.

    Raises:
        EpisodeSetupError: unknown lying position or breathing mode, start direction, or an unreachable start.
        twin.spec.UnknownNameError: unknown task or controller name.
        twin.spec.SpecError: a policy reply that is not a valid chunk.
    """
    wall0 = time.perf_counter()
    task, limits = _validated_task(episode), _safety_limits(safety, episode)  # both before any world is built
    subject = make_subject(int(episode.subject), episode.body_type)
    # every body type's atlas plane now, not inside a timed policy call (twin.views.planes.atlas_planes)
    truth, atlas = standard_plane(subject, task.id), atlas_planes(task.id)[subject.body_type]
    own_world = world is None
    world = world or ScannerWorld(camera_size=camera_size)
    try:
        _place_at_start(world, episode, task, subject, atlas)
        sim = UltrasoundSimulator(subject, size=us_size, breathing=Breathing(episode.breathing,
                                                                              phase_rad=world.breathing.phase_rad))
        low = controller if not isinstance(controller, str) else make_controller(controller, world.kin,
                                                                                  **(controller_kwargs or {}))
        supervisor = SafetySupervisor(low, world.kin, limits,
                                      S.workspace(subject.shape, world.T_base_torso),
                                      force_setpoint_n=episode.force_setpoint_n)
        ep = Episode(episode, task, subject, truth, atlas, world, sim, supervisor, ChunkSmoother(smoothing), policy,
                     camera_size, record, labeller if record else None)
        return (yield from _run(ep, list(subscribers), wall0))
    finally:
        if own_world:
            world.close()


def _safety_limits(safety: SafetyLimits | None, episode: EpisodeSpec) -> SafetyLimits:
    """The supervisor's limits: ``safety`` (the defaults if None) with the episode's held-force switch applied.

    Raises:
        EpisodeSetupError: ``held_force`` that is not True, False or None.
    """
    limits = safety or SafetyLimits()
    if episode.held_force is None:
        return limits
    if not isinstance(episode.held_force, bool):
        raise S.EpisodeSetupError(f"held_force {episode.held_force!r}: valid: True (the held-force governor on), "
                                  "False (off) or None (as the safety limits say)")
    if episode.held_force == (limits.held is not None):
        return limits
    return dataclasses.replace(limits, held=HeldForceLimits() if episode.held_force else None)


def _validated_task(episode: EpisodeSpec):
    """The episode's task, after checking its names before any world is built.

    Raises:
        EpisodeSetupError: unknown lying position or breathing mode. twin.spec.UnknownNameError: unknown task.
    """
    task = task_by_name(episode.task)
    if episode.lying_position not in spec.LYING_POSITIONS:
        raise S.EpisodeSetupError(f"unknown lying position {episode.lying_position!r}; valid: "
                                  f"{', '.join(spec.LYING_POSITIONS)}")
    try:
        Breathing(mode=episode.breathing)
    except ValueError as exc:
        raise S.EpisodeSetupError(str(exc)) from exc
    return task


def _place_at_start(world: ScannerWorld, episode: EpisodeSpec, task: Task, subject: Subject,
                    atlas: StandardPlane) -> None:
    """Reset the world with the probe at the episode's start pose (IK in the world's frames: the torso frame is
    known once the world is reset at HOME) and let the motors settle.

    Raises:
        EpisodeSetupError: the start pose is unreachable.
    """
    world.reset(seed=episode.seed, subject=subject, lying_position=episode.lying_position,
                breathing=episode.breathing)
    T_start = S.start_pose(subject.shape, atlas.T_torso_probe, int(episode.start_direction))
    ik = S.start_configuration(world.kin, world.T_base_torso @ T_start, world.q)
    if not ik.success:
        raise S.EpisodeSetupError(f"start pose of direction {episode.start_direction} for task {task.id} on "
                                  f"{subject.name} is unreachable (IK error {ik.pos_err * 1e3:.1f} mm)")
    world.reset(seed=episode.seed, subject=subject, lying_position=episode.lying_position,
                breathing=episode.breathing, q0=ik.q)
    world.step(SETTLE_TICKS)


def _run(ep: Episode, subscribers: list[Any], wall0: float):
    """Reset the episode's parts, run the loop with the built-in and the given subscribers, build the result."""
    state = ep.world.robot_state()
    ep.t0 = state.t_s  # the episode's clock (series, timestamps) starts here; the world's keeps breathing in phase
    ep.supervisor.reset(state)
    ep.smoother.reset(state.T_base_probe, state.t_s)
    ep.policy.reset()
    metrics_log = MetricsLog(ep.spec.force_setpoint_n, ep.t0, ep.supervisor)
    recorder = FrameRecorder(ep.labeller) if ep.record else None
    shift = PatientShift(ep.spec.patient_shift_m) if ep.spec.patient_shift_m else None
    belief = BeliefLog(ep.policy)  # the policy's own view score per step, where it states one
    hooks = bind_hooks([s for s in (metrics_log, recorder, shift, belief) if s is not None] + subscribers)
    info = {"subject": ep.subject.name, "body_type": ep.subject.body_type, "task": ep.task.name,
            "controller": ep.supervisor.name, "privileged": bool(spec.policy_attr(ep.policy, "privileged")),
            "us_geometry": ep.sim.geometry}
    for fn in hooks["on_episode_start"]:
        fn(ep.spec, info)
    success, timesteps, stop_reason, k = yield from run_loop(ep, hooks)
    metrics = metrics_log.log.metrics(success, timesteps, stop_reason, ep.supervisor, time.perf_counter() - wall0,
                                      {"body_type": ep.subject.body_type, "subject": int(ep.spec.subject),
                                       "task": ep.task.id, "controller": ep.supervisor.name, "timesteps_run": k,
                                       "smoother_errors": ep.smoother.errors,
                                       "privileges": list(privileges_of(ep.policy))})
    metrics["policy_latency_ms"]["queued_total"] = 1e3 * ep.policy_queued_s  # CPU contention left out of them
    result = EpisodeResult(ep.spec, success, metrics, {**metrics_log.log.series(), **belief.series()},
                           recorder.frames if recorder else [],
                           ep.subject.body_type, stop_reason)
    for fn in hooks["on_episode_end"]:
        fn(result)
    return result
