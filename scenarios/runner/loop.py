"""The episode loop: it only steps — 15 Hz observations and policy chunks, 500 Hz control and physics — and tells
the subscribers (``scenarios.runner.subscribers``); recording, metrics and disturbances are subscribers.

Chunks: waypoint j of a chunk inferred at step k is due at step k + j + 1; the policy is asked again after
``replan_steps`` steps (the policy's attribute, default the whole chunk) or when the chunk is spent. The
waypoints start from the pose measured at the observation (the action convention), except where the controller
names another anchor (``chunk_anchor``: the admittance controller's intended compliant offset).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from controllers.safety import SafetySupervisor
from controllers.smoothing import ChunkSmoother
from scenarios.runner import setup as S
from scenarios.runner.latency import CallTimer, MeasuredReply
from scenarios.runner.subscribers import Step
from twin import spec
from twin.anatomy.subjects import Subject
from twin.spec import Policy
from twin.tasks import Task
from twin.ultrasound import UltrasoundSimulator
from twin.views import StandardPlane
from twin.world import RobotState, ScannerWorld

if TYPE_CHECKING:  # episode.py imports this module
    from scenarios.runner.episode import EpisodeSpec

STOP_RETRACT_S = 1.5  # simulated time given to a protective stop's retract before the episode ends


@dataclass
class Episode:
    """Everything one running episode is made of (built by ``scenarios.runner.episode.episode_steps``)."""

    spec: EpisodeSpec
    task: Task  # its evaluate() is the success rule
    subject: Subject
    truth: StandardPlane  # the subject's own standard plane (privileged)
    atlas: StandardPlane  # the population atlas plane (privileged)
    world: ScannerWorld
    sim: UltrasoundSimulator
    supervisor: SafetySupervisor  # around the low-level controller
    smoother: ChunkSmoother
    policy: Policy
    camera_size: tuple[int, int]
    record: bool  # render the cameras every step (a recorded episode keeps them)
    labeller: Policy | None = None
    t0: float = 0.0
    policy_queued_s: float = 0.0  # run-queue wait removed from the policy's latencies (scenarios.runner.latency)


def ticks_between(k: int) -> int:
    """500 Hz ticks from policy step k to k + 1 (33 or 34: 500/15 is not an integer)."""
    return round((k + 1) * spec.SIM_HZ / spec.POLICY_HZ) - round(k * spec.SIM_HZ / spec.POLICY_HZ)


def chunk_of(reply: dict[str, Any]) -> tuple[np.ndarray, np.ndarray | None]:
    """(actions (H, 6), force targets (H,) or None) of a reply; values are vetted by the supervisor, not here.

    Raises:
        twin.spec.SpecError: a reply without ``actions`` or of the wrong shape (a policy bug, not a value).
    """
    actions = spec.check_action(reply, require_finite=False)  # shapes and dtypes; values: the supervisor
    forces = reply.get("force_targets")
    if forces is not None:
        forces = np.asarray(forces, dtype=float).reshape(-1)
    return actions, forces


class ChunkSchedule:
    """When the policy is asked for a chunk, and which increment of the current chunk each step commands."""

    def __init__(self, replan_steps: int | None):
        self.replan_steps = replan_steps
        self.chunk = np.zeros((1, spec.ACTION_DIM))  # the chunk being executed (commanded increments)
        self.length, self.step = 0, 0

    @property
    def due(self) -> bool:
        """A new chunk is needed at this step."""
        return self.step >= (min(self.replan_steps, self.length) if self.replan_steps else self.length)

    def accept(self, ep: Episode, state: RobotState, reply: dict[str, Any], latency_s: float) -> bool:
        """Vet a reply with the supervisor and hand it to the smoother (or hold); returns whether it was taken."""
        actions, forces = chunk_of(reply)
        if reply.get("hold"):
            ep.supervisor.count_event("policy_hold")
        if reply.get("error"):
            ep.supervisor.count_event("policy_error")
        if not ep.supervisor.check_latency(latency_s) or ep.supervisor.check_chunk(actions, forces) is not None:
            ep.smoother.hold()
            self.chunk, self.length, self.step = np.zeros((1, spec.ACTION_DIM)), 1, 0
            return False
        T_anchor = ep.supervisor.chunk_anchor(state.T_base_probe, ep.smoother.reference().T_base_probe)
        ep.smoother.set_chunk(spec.chunk_waypoints(T_anchor, actions), state.t_s, forces)
        self.chunk, self.length, self.step = actions, len(actions), 0
        return True

    def advance(self) -> np.ndarray:
        """The increment commanded for this step; moves on to the next."""
        action = self.chunk[min(self.step, len(self.chunk) - 1)]
        self.step += 1
        return action


def observe(ep: Episode, k: int, privileged: bool, policy_due: bool = True) -> Step:
    """Render the B-mode frame at the measured pose and build the step's observation(s).

    ``policy_due``: the policy is asked for a chunk at this step; the cameras are rendered and the B-mode image
    formed only then (or when the episode is recorded) — between re-plans nobody looks at them, and neither changes
    anything in the world."""
    world, state = ep.world, ep.world.robot_state()
    T_torso_probe = np.linalg.inv(world.T_base_torso) @ state.T_base_probe
    frame = ep.sim.render(T_torso_probe, max(world.contact.normal_force_n, 0.0), state.t_s)
    quality = S.plane_quality(frame, ep.subject, ep.task.id, T_torso_probe, state.t_s, ep.sim.breathing)
    needs_keys = privileged or ep.labeller is not None
    priv = S.privileged_keys(world, ep.subject, ep.task.id, ep.atlas, ep.truth, frame, quality, state.t_s,
                             ep.spec.seed, ep.sim.breathing,
                             S.requested_keys(ep.policy if privileged else None, ep.labeller)) if needs_keys else None
    obs = S.observation(world, frame, state, ep.task.instruction, ep.policy, ep.record, priv, ep.camera_size,
                        due=policy_due)
    full = obs if priv else None
    if priv and not privileged:
        obs = spec.public_observation(obs)
    return Step(step=k, t_s=state.t_s - ep.t0, obs=obs, labeller_obs=full, quality=quality,
                normal_force_n=state.normal_force_n, stage=world.stage, done=False, state=state, world=world,
                T_torso_probe=T_torso_probe, force_target=ep.smoother.reference().force_n, frame=frame)


def scan_ticks(ep: Episode, n_ticks: int, hooks: dict[str, list]) -> None:
    """``n_ticks`` 500 Hz ticks: smoother → supervisor (→ controller) → command → on_tick → physics → after_tick."""
    world, supervisor, smoother = ep.world, ep.supervisor, ep.smoother
    on_tick, after_tick = hooks["on_tick"], hooks["after_tick"]
    sampled = getattr(supervisor, "compute_sampled", None)  # the reference sampled in the supervisor's kernel call
    for _ in range(n_ticks):
        if sampled is not None:
            smoother.advance()
            s = world.robot_state()
            cmd, status = sampled(s, smoother)  # = supervisor.compute(s, smoother.reference())
        else:
            ref = smoother.step()
            s = world.robot_state()
            cmd, status = supervisor.compute(s, ref)
        world.command(q=cmd.q, qd=cmd.qd)
        for fn in on_tick:
            fn(world, s, status)
        world.step(1)
        for fn in after_tick:
            fn(world)


def retract(ep: Episode, hooks: dict[str, list]) -> None:
    """Let a protective stop's retract finish (bounded by ``STOP_RETRACT_S``); it is part of the record."""
    world, supervisor = ep.world, ep.supervisor
    for _ in range(int(STOP_RETRACT_S * spec.SIM_HZ)):
        if supervisor.retracted:
            break
        s = world.robot_state()
        cmd, _ = supervisor.compute(s, ep.smoother.reference())
        world.command(q=cmd.q, qd=cmd.qd)
        world.step(1)
        for fn in hooks["after_tick"]:
            fn(world)


def run_loop(ep: Episode, hooks: dict[str, list]):
    """The steps of an episode as a generator (``reply = yield obs``); returns (success, timesteps, stop_reason,
    last step index)."""
    privileged = bool(spec.policy_attr(ep.policy, "privileged"))
    max_steps = int(math.floor(ep.spec.max_duration_s * spec.POLICY_HZ + 1e-9))
    held_steps, success, timesteps, stop_reason = 0, False, None, "time_limit"
    schedule = ChunkSchedule(spec.policy_attr(ep.policy, "replan_steps"))
    timer = CallTimer()
    for k in range(max_steps + 1):
        step = observe(ep, k, privileged, policy_due=schedule.due)
        step.evaluation = ep.task.evaluate(step.quality, step.normal_force_n, step.stage, held_steps)
        held_steps = step.evaluation.held_steps
        if step.evaluation.success:
            success, timesteps, stop_reason = True, k, "success"
        elif ep.supervisor.stopped:
            stop_reason = "protective_stop"
        step.done = success or ep.supervisor.stopped or k == max_steps
        for fn in hooks["on_step"]:
            fn(step)
        if step.done:
            break
        if schedule.due:
            timer.start()
            reply = yield step.obs  # the driver calls the policy (run_episode) or the agent acts (Gymnasium)
            latency, queued = timer.stop()  # wall time less the host's CPU contention (see runner.latency)
            if isinstance(reply, MeasuredReply):  # a batched call, timed by its driver (runner.lockstep)
                latency, queued = reply.latency_s, reply.queued_s
            ep.policy_queued_s += queued
            accepted = schedule.accept(ep, step.state, reply, latency)
            for fn in hooks["on_chunk"]:
                fn(latency, accepted)
        action = schedule.advance()
        for fn in hooks["on_command"]:
            fn(action)
        scan_ticks(ep, ticks_between(k), hooks)
    if stop_reason == "protective_stop":
        retract(ep, hooks)
    return success, timesteps, stop_reason, k
