"""The episode loop: any Policy on any low-level controller, under the safety supervisor.

::

    reset twin (subject, lying position, breathing, start pose) ─ policy.reset()
    every 15 Hz step k (t = k / 15 s):
        render ultrasound (+ cameras only if the policy needs them or the episode is recorded)
        plane quality → success check: standard plane held ≥ 1 s with the force in band (3–8 N)
        when the chunk is due: policy.infer(obs) → supervisor vets it → smoother.set_chunk (replans)
        ~33 ticks at 500 Hz: smoother → controller → supervisor → world.command → world.step
    end: success, time limit, or a protective stop (after its retract)

Chunks: waypoint j of a chunk inferred at step k is due at step k + j + 1; the policy is asked again after
``replan_steps`` steps (the policy's attribute, default the whole chunk) or when the chunk is spent. The
waypoints start from the pose measured at the observation (the action convention), except where the controller
names another anchor (``chunk_anchor``: the admittance controller's intended compliant offset).

Subscribers (openpi runner style) may define ``on_episode_start(spec, info)``, ``on_step(step)`` and
``on_episode_end(result)``; recording to disk, video and metric collectors are subscribers, not loop code.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np

from controllers import make_controller
from controllers.safety import SafetyLimits, SafetySupervisor
from controllers.smoothing import ChunkSmoother, SmoothingLimits
from scenarios import episode_setup as S
from scenarios.episode_log import EpisodeLog
from twin import spec

SUCCESS_HOLD_S = 1.0
STOP_RETRACT_S = 1.5  # simulated time given to a protective stop's retract before the episode ends
PATIENT_SHIFT_AFTER_CONTACT_S = 0.5  # inside the 1 s success hold: scanners reach the plane ~1 s after contact
PATIENT_SHIFT_DURATION_S = 1.0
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


def _notify(subscribers: Iterable[Any], hook: str, *args: Any) -> None:
    for sub in subscribers:
        fn = getattr(sub, hook, None)
        if callable(fn):
            fn(*args)


def _ticks_between(k: int) -> int:
    """500 Hz ticks from policy step k to k + 1 (33 or 34: 500/15 is not an integer)."""
    return round((k + 1) * spec.SIM_HZ / spec.POLICY_HZ) - round(k * spec.SIM_HZ / spec.POLICY_HZ)


def _chunk_of(reply: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """(actions (H, 6), force targets (H,) or None) of a reply; values are vetted by the supervisor, not here.

    Raises:
        twin.spec.SpecError: a reply without ``actions`` or of the wrong shape (a policy bug, not a value).
    """
    actions = spec.check_action(reply, require_finite=False)  # shapes and dtypes; values: the supervisor
    forces = reply.get("force_targets")
    if forces is not None:
        forces = np.asarray(forces, dtype=float).reshape(-1)
    return actions, forces


def run_episode(policy: Any, episode: EpisodeSpec, controller: Any = "position", record: bool = False,
                subscribers: Iterable[Any] = (), **kwargs: Any) -> EpisodeResult:
    """Run one episode of ``policy`` on the twin: ``episode_steps`` driven by ``policy.infer``.

    Args and Raises: as ``episode_steps``.
    """
    steps = episode_steps(policy, episode, controller, record, subscribers, **kwargs)
    try:
        obs = next(steps)
        while True:
            obs = steps.send(policy.infer(obs))
    except StopIteration as stop:
        return stop.value


def episode_steps(policy: Any, episode: EpisodeSpec, controller: Any = "position", record: bool = False,
                  subscribers: Iterable[Any] = (), *, world: Any = None, controller_kwargs: dict | None = None,
                  safety: SafetyLimits | None = None, smoothing: SmoothingLimits | None = None,
                  camera_size: tuple[int, int] = spec.DEFAULT_CAMERA_SIZE,
                  us_size: tuple[int, int] = spec.DEFAULT_US_SIZE, labeller: Any = None):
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
    from twin.anatomy import atlas_plane, make_subject, standard_plane
    from twin.breathing import Breathing
    from twin.ultrasound import UltrasoundSimulator
    from twin.world import ScannerWorld

    wall0 = time.perf_counter()
    task = spec.task_by_name(episode.task)
    if episode.lying_position not in spec.LYING_POSITIONS:
        raise S.EpisodeSetupError(f"unknown lying position {episode.lying_position!r}; valid: "
                                  f"{', '.join(spec.LYING_POSITIONS)}")
    try:
        Breathing(mode=episode.breathing)  # validates the mode before any world is built
    except ValueError as exc:
        raise S.EpisodeSetupError(str(exc)) from exc
    subject = make_subject(int(episode.subject), episode.body_type)
    truth, atlas = standard_plane(subject, task.id), atlas_plane(task.id, subject.body_type)
    own_world = world is None
    world = world or ScannerWorld(camera_size=camera_size)
    try:
        # the start: IK in the world's frames (torso frame known once the world is reset at HOME)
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
        sim = UltrasoundSimulator(subject, size=us_size, breathing=Breathing(episode.breathing,
                                                                              phase_rad=world.breathing.phase_rad))
        low = controller if not isinstance(controller, str) else make_controller(controller, world.kin,
                                                                                  **(controller_kwargs or {}))
        supervisor = SafetySupervisor(low, world.kin, safety, S.workspace(subject.shape, world.T_base_torso))
        smoother = ChunkSmoother(smoothing)
        return (yield from _loop(policy, episode, task, subject, truth, atlas, world, sim, supervisor, smoother,
                                 record, list(subscribers), camera_size, wall0, labeller))
    finally:
        if own_world:
            world.close()


def _loop(policy, episode, task, subject, truth, atlas, world, sim, supervisor, smoother, record, subscribers,
          camera_size, wall0, labeller=None) -> EpisodeResult:
    state = world.robot_state()
    t0 = state.t_s  # the episode's clock (series, timestamps) starts here; the world's keeps breathing in phase
    supervisor.reset(state)
    smoother.reset(state.T_base_probe, state.t_s)
    policy.reset()
    privileged = bool(getattr(policy, "privileged", False))
    log = EpisodeLog(episode.force_setpoint_n)
    frames: list[dict[str, Any]] = []
    info = {"subject": subject.name, "body_type": subject.body_type, "task": task.name,
            "controller": supervisor.name, "privileged": privileged}
    _notify(subscribers, "on_episode_start", episode, info)
    max_steps = int(math.floor(episode.max_duration_s * spec.POLICY_HZ + 1e-9))
    good_steps, success, timesteps, stop_reason = 0, False, None, "time_limit"
    chunk_len, chunk_step = 0, 0
    replan_every = getattr(policy, "replan_steps", None)
    contact_since, shift_done = None, 0.0
    lo, hi = spec.FORCE_BAND_N
    chunk = np.zeros((1, spec.ACTION_DIM))  # the chunk being executed (commanded increments)
    for k in range(max_steps + 1):
        state = world.robot_state()
        T_torso_probe = np.linalg.inv(world.T_base_torso) @ state.T_base_probe
        frame = sim.render(T_torso_probe, max(world.contact.normal_force_n, 0.0), state.t_s)
        quality = S.plane_quality(frame, subject, task.id, T_torso_probe, state.t_s, sim.breathing)
        force_n = state.normal_force_n
        in_band = lo <= force_n <= hi
        good_steps = good_steps + 1 if (quality["ok"] and in_band and world.stage) else 0
        log.step(t=state.t_s - t0, normal_force=force_n, contact_force=world.contact.normal_force_n,
                 force_target=smoother.reference().force_n, visible_frac=quality["visible_frac"],
                 angle_err_rad=quality["angle_err_rad"], offset_err_m=quality["offset_err_m"],
                 probe_x_m=T_torso_probe[0, 3], probe_y_m=T_torso_probe[1, 3], probe_z_m=T_torso_probe[2, 3],
                 stage=world.stage, plane_ok=int(quality["ok"]), in_band=int(in_band), step=k)
        if good_steps >= round(SUCCESS_HOLD_S * spec.POLICY_HZ):
            success, timesteps, stop_reason = True, k, "success"
        elif supervisor.stopped:
            stop_reason = "protective_stop"
        done = success or supervisor.stopped or k == max_steps
        labelling = record and labeller is not None
        priv = S.privileged_keys(world, subject, task.id, atlas, truth, frame, quality, state.t_s, episode.seed) \
            if privileged or labelling else None
        obs = S.observation(world, frame, state, task.instruction, policy, record, priv, camera_size)
        if record:
            label = np.asarray(labeller.label(obs), float)[0] if labelling else np.zeros(spec.ACTION_DIM)
            frames.append({**spec.public_observation(obs), spec.ACTION: label.astype(np.float32),
                           spec.STAGE: int(world.stage), "timestamp": float(state.t_s - t0)})
        if priv and not privileged:
            obs = spec.public_observation(obs)
        _notify(subscribers, "on_step", {"step": k, "t_s": state.t_s - t0, "obs": obs, "quality": quality,
                                         "normal_force_n": force_n, "stage": world.stage, "done": done})
        if done:
            break
        # a new chunk when due
        if chunk_step >= (min(replan_every, chunk_len) if replan_every else chunk_len):
            t_call = time.perf_counter()
            reply = yield obs  # the driver calls the policy (run_episode) or the agent acts (Gymnasium)
            latency = time.perf_counter() - t_call
            log.latencies_s.append(latency)
            actions, forces = _chunk_of(reply)
            if reply.get("hold"):
                supervisor.count_event("policy_hold")
            if not supervisor.check_latency(latency) or supervisor.check_chunk(actions, forces) is not None:
                smoother.hold()
                chunk, chunk_len, chunk_step = np.zeros((1, spec.ACTION_DIM)), 1, 0
            else:
                T_anchor = supervisor.chunk_anchor(state.T_base_probe, smoother.reference().T_base_probe)
                smoother.set_chunk(spec.chunk_waypoints(T_anchor, actions), state.t_s, forces)
                chunk, chunk_len, chunk_step = actions, len(actions), 0
        if record and not labelling:  # the increment commanded for this step (what a policy must output)
            frames[-1][spec.ACTION] = np.asarray(chunk[min(chunk_step, len(chunk) - 1)], np.float32)
        chunk_step += 1
        # mid-scan patient shift
        if episode.patient_shift_m and contact_since is None and world.stage:
            contact_since = state.t_s
        n_ticks = _ticks_between(k)
        for _ in range(n_ticks):
            ref = smoother.step()
            s = world.robot_state()
            cmd, status = supervisor.compute(s, ref)
            log.status(status.ok, status.code)
            world.command(q=cmd.q, qd=cmd.qd)
            if contact_since is not None and s.t_s >= contact_since + PATIENT_SHIFT_AFTER_CONTACT_S and \
                    abs(shift_done) < abs(episode.patient_shift_m):
                step_m = episode.patient_shift_m / (PATIENT_SHIFT_DURATION_S * spec.SIM_HZ)
                world.shift_patient(step_m)
                shift_done += step_m
            world.step(1)
            log.tick(world.t_s - t0, -float(world.ft.reading[2]), world.contact.normal_force_n, world.stage, world.qd)
    if stop_reason == "protective_stop":  # let the retract finish (bounded), it is part of the record
        for _ in range(int(STOP_RETRACT_S * spec.SIM_HZ)):
            if supervisor.retracted:
                break
            s = world.robot_state()
            cmd, status = supervisor.compute(s, smoother.reference())
            world.command(q=cmd.q, qd=cmd.qd)
            world.step(1)
            log.tick(world.t_s - t0, -float(world.ft.reading[2]), world.contact.normal_force_n, world.stage, world.qd)
    metrics = log.metrics(success, timesteps, stop_reason, supervisor, time.perf_counter() - wall0,
                          {"body_type": subject.body_type, "subject": int(episode.subject), "task": task.id,
                           "controller": supervisor.name, "timesteps_run": k,
                           "smoother_errors": smoother.errors})
    result = EpisodeResult(episode, success, metrics, log.series(), frames, subject.body_type, stop_reason)
    _notify(subscribers, "on_episode_end", result)
    return result
