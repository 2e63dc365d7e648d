"""What watches or disturbs an episode, as subscribers of the loop (openpi runner style).

A subscriber defines any of these hooks; the loop calls each at its moment and nothing else:

* ``on_episode_start(spec, info)`` — once, before the first step (``info``: subject, body type, task, controller,
  privileged, the B-mode geometry).
* ``on_step(step)`` — every 15 Hz step, after the observation is made (a :class:`Step`).
* ``on_chunk(latency_s, accepted)`` — after each policy reply (its latency: wall time less the host's CPU
  contention, ``scenarios.runner.latency``; whether the supervisor took it).
* ``on_command(action)`` — every step that goes on: the increment commanded for that step.
* ``on_tick(world, state, status)`` — every 500 Hz tick of the scan, after the command, before physics.
* ``after_tick(world)`` — after every physics tick (the scan's and a protective stop's retract).
* ``on_episode_end(result)`` — once, with the EpisodeResult.

Built in: :class:`MetricsLog` (the metrics and series of every episode), :class:`FrameRecorder` (``record=True``)
and :class:`PatientShift` (``EpisodeSpec.patient_shift_m``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from scenarios.runner.log import EpisodeLog
from twin import spec
from twin.tasks import Evaluation
from twin.ultrasound import UltrasoundFrame
from twin.world import RobotState, ScannerWorld

HOOKS = ("on_episode_start", "on_step", "on_chunk", "on_command", "on_tick", "after_tick", "on_episode_end")
PATIENT_SHIFT_AFTER_CONTACT_S = 0.5  # inside the 1 s success hold: scanners reach the plane ~1 s after contact
PATIENT_SHIFT_DURATION_S = 1.0


@dataclass
class Step:
    """One 15 Hz step as the subscribers see it.

    Attributes:
        step: index k; t_s: the episode's clock [s]; obs: what the policy sees (public unless it is privileged);
        labeller_obs: the observation with privileged keys (only when a labeller or a privileged policy needs it);
        quality: the plane quality dict; normal_force_n: F/T probe-axis force; stage: 1 in skin contact;
        done: the episode ends at this step; state: the RobotState; world: the ScannerWorld;
        T_torso_probe: the probe pose in the torso frame; force_target: the smoother's force reference [N];
        frame: the step's ``twin.ultrasound.UltrasoundFrame`` (``frame.bmode`` forms the image if the observation
        does not carry it); evaluation: the step judged by the task (``twin.tasks.Evaluation``: plane ok, force in
        band, contact, the hold so far; the success rule).
    """

    step: int
    t_s: float
    obs: dict[str, Any]
    labeller_obs: dict[str, Any] | None
    quality: dict[str, Any]
    normal_force_n: float
    stage: int
    done: bool
    state: RobotState
    world: ScannerWorld
    T_torso_probe: np.ndarray
    force_target: float
    frame: UltrasoundFrame | None = None
    evaluation: Evaluation | None = None

    def __getitem__(self, key: str) -> Any:  # subscribers written for the earlier dict form keep working
        return getattr(self, key)


def bind_hooks(subscribers: list[Any]) -> dict[str, list]:
    """{hook: [bound methods]} of the subscribers, looked up once per episode (the 500 Hz hooks are hot)."""
    return {hook: [fn for sub in subscribers if callable(fn := getattr(sub, hook, None))] for hook in HOOKS}


class MetricsLog:
    """The episode's series and metrics (``scenarios.runner.log.EpisodeLog``) fed from the loop's hooks."""

    def __init__(self, setpoint_n: float, t0: float, supervisor: Any = None):
        self.log = EpisodeLog(setpoint_n)
        self.t0 = t0
        self.supervisor = supervisor  # its ``force_setpoint_n``: the set-point the force loop regulated
        self._setpoint = float("nan")

    def on_step(self, step: Step) -> None:
        q, T, verdict = step.quality, step.T_torso_probe, step.evaluation
        self.log.step(t=step.t_s, normal_force=step.normal_force_n, contact_force=step.world.contact.normal_force_n,
                      force_target=step.force_target, force_setpoint=self._setpoint, visible_frac=q["visible_frac"],
                      angle_err_rad=q["angle_err_rad"], offset_err_m=q["offset_err_m"], probe_x_m=T[0, 3],
                      probe_y_m=T[1, 3], probe_z_m=T[2, 3], stage=step.stage, plane_ok=int(verdict.plane_ok),
                      in_band=int(verdict.force_in_band), step=step.step)

    def on_chunk(self, latency_s: float, accepted: bool) -> None:
        self.log.latencies_s.append(latency_s)

    def on_tick(self, world: ScannerWorld, state: RobotState, status: Any) -> None:
        self.log.status(status.ok, status.code)
        if self.supervisor is not None:
            self._setpoint = self.supervisor.force_setpoint_n
        if self.log.stop_t is None and status.code == "protective_stop":
            self.log.stop_t = state.t_s - self.t0

    def after_tick(self, world: ScannerWorld) -> None:
        f = world.ft.reading
        self.log.tick(world.t_s - self.t0, -float(f[2]), world.contact.normal_force_n, world.stage, world.qd,
                      self._setpoint, math.sqrt(float(f[0]) ** 2 + float(f[1]) ** 2 + float(f[2]) ** 2))


class FrameRecorder:
    """The recorded frames (``record=True``): the public observation, ``action``, ``stage`` and ``timestamp``.

    ``action`` is the labeller's label of the frame's state when a labeller is given (DAgger: the policy acts, the
    labeller labels), else the increment the policy commanded for that step; the last frame's is zero.
    """

    def __init__(self, labeller: Any = None):
        self.labeller = labeller
        self.frames: list[dict[str, Any]] = []

    def on_step(self, step: Step) -> None:
        if self.labeller is not None:
            label = np.asarray(self.labeller.label(step.labeller_obs), float)[0]
        else:
            label = np.zeros(spec.ACTION_DIM)
        source = step.labeller_obs if step.labeller_obs is not None else step.obs
        self.frames.append({**spec.public_observation(source), spec.ACTION: label.astype(np.float32),
                            spec.STAGE: int(step.stage), "timestamp": float(step.t_s)})

    def on_command(self, action: np.ndarray) -> None:
        if self.labeller is None:
            self.frames[-1][spec.ACTION] = np.asarray(action, np.float32)


class PatientShift:
    """The mid-scan patient shift: the patient slides ``shift_m`` along the bed (torso x) over
    ``PATIENT_SHIFT_DURATION_S``, starting ``PATIENT_SHIFT_AFTER_CONTACT_S`` after the first skin contact."""

    def __init__(self, shift_m: float):
        self.shift_m = float(shift_m)
        self.step_m = self.shift_m / (PATIENT_SHIFT_DURATION_S * spec.SIM_HZ)
        self.contact_since: float | None = None
        self.done_m = 0.0

    def on_step(self, step: Step) -> None:
        if self.contact_since is None and step.stage and not step.done:
            self.contact_since = step.state.t_s

    def on_tick(self, world: Any, state: Any, status: Any) -> None:
        if self.contact_since is not None and state.t_s >= self.contact_since + PATIENT_SHIFT_AFTER_CONTACT_S \
                and abs(self.done_m) < abs(self.shift_m):
            world.shift_patient(self.step_m)
            self.done_m += self.step_m
