"""The twin as a Gymnasium environment, ``forceu/UltrasoundScan-v0``.

Task: bring the probe from its start pose onto the task's standard plane and hold it there with a contact force
in the stable band (3–8 N). Randomizations: ``reset(seed=..., options={...})`` takes any EpisodeSpec field
(task, subject, lying_position, start_direction, breathing, patient_shift_m, body_type) — the seed drives sensor
noise and the breathing phase. Success: ``twin.tasks.Task.evaluate`` — the plane held ≥ 1 s with the force in
band (the same rule as ``forceu run``); the episode also ends on a protective stop, and is truncated at the time limit.

Spaces follow the plug-in Policy interface (twin/spec.py): the observation is the dict of the spec's keys
(images uint8, state and force float32, the task instruction as text) and one action is one 15 Hz step of the
action convention, a probe-frame increment (dx, dy, dz, drx, dry, drz) [m, rad], executed through the same
ruckig smoothing, low-level controller and safety supervisor as every policy's chunks.

Reward (dense, per step): the task's view score (``twin.tasks.Task.view_score``: visible fraction of the target
section (0–1) − angle error / 30° − offset error / 3 cm, each clipped to [0, 1]), + 0.5 while the force is in band
in contact (``Task.evaluate``), − 1 per 10 N above the soft limit; + 10 on success and − 10 on a protective stop.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from twin import spec
from twin.tasks import task_by_name

ENV_ID = "forceu/UltrasoundScan-v0"
MAX_STEP_M = 0.005  # per 15 Hz step: 7.5 cm/s, above any scanning speed
MAX_STEP_RAD = 0.05


class _EnvPolicy:
    """The stand-in policy the episode loop talks to: one step per chunk, every camera rendered."""

    replan_steps = 1
    privileged = False
    required_keys = spec.OBS_KEYS

    def reset(self) -> None:
        """Nothing to forget: the environment's agent holds the state."""


class _Capture:
    """Subscriber keeping the last step's observation and diagnostics."""

    def __init__(self):
        self.last: dict[str, Any] | None = None

    def on_step(self, step: Any) -> None:
        self.last = step


class UltrasoundScanEnv(gym.Env):
    """Gymnasium environment over the twin's episode loop (see the module docstring).

    Args:
        task: task id 1–5 (default for resets without options).
        subject: subject id.
        controller: the low-level controller actions are executed through.
        max_duration_s: time limit [s].
        camera_size, us_size: image sizes.
        render_mode: ``rgb_array`` renders the side camera.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": spec.POLICY_HZ}

    def __init__(self, task: int = 1, subject: int = 0, controller: str = "position", max_duration_s: float = 40.0,
                 camera_size: tuple[int, int] = spec.DEFAULT_CAMERA_SIZE,
                 us_size: tuple[int, int] = spec.DEFAULT_US_SIZE, render_mode: str | None = None):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: rgb_array")
        task_by_name(task)
        self.defaults = {"task": int(task), "subject": int(subject), "max_duration_s": float(max_duration_s)}
        self.controller, self.render_mode = controller, render_mode
        self.camera_size, self.us_size = tuple(camera_size), tuple(us_size)
        h, w = self.camera_size
        self.observation_space = spaces.Dict({
            spec.WRIST_IMAGE: spaces.Box(0, 255, (h, w, 3), np.uint8),
            spec.SIDE_IMAGE: spaces.Box(0, 255, (h, w, 3), np.uint8),
            spec.ULTRASOUND: spaces.Box(0, 255, self.us_size, np.uint8),
            # joints ±2π [rad], probe position ±2 m, rotation vector ±π; the FT 300-S range ±300 N / ±30 N·m
            spec.STATE: spaces.Box(np.array([-2 * np.pi] * 6 + [-2.0] * 3 + [-np.pi] * 3, np.float32),
                                   np.array([2 * np.pi] * 6 + [2.0] * 3 + [np.pi] * 3, np.float32)),
            spec.FORCE: spaces.Box(np.array([-300.0] * 3 + [-30.0] * 3, np.float32),
                                   np.array([300.0] * 3 + [30.0] * 3, np.float32)),
            spec.PROMPT: spaces.Text(max_length=256, min_length=0,
                                     charset=frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
                                                       "0123456789 ()-,.'")),
        })
        limit = np.array([MAX_STEP_M] * 3 + [MAX_STEP_RAD] * 3, dtype=np.float32)
        self.action_space = spaces.Box(-limit, limit, dtype=np.float32)
        self._steps = None
        self._world = None
        self._capture = _Capture()
        self._result = None
        self._task = task_by_name(task)

    def _observation(self) -> dict[str, Any]:
        obs = self._capture.last["obs"]
        return {k: obs[k] for k in spec.OBS_KEYS}

    def _info(self) -> dict[str, Any]:
        last = self._capture.last
        return {"quality": dict(last["quality"]), "normal_force_n": float(last["normal_force_n"]),
                "stage": int(last["stage"]), "t_s": float(last["t_s"]), "step": int(last["step"])}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode; ``options`` may set any EpisodeSpec field (an unknown one raises, naming the valid)."""
        super().reset(seed=seed)
        from scenarios.runner.episode import EpisodeSpec, episode_steps
        from twin.world import ScannerWorld

        fields = {f.name for f in dataclasses.fields(EpisodeSpec)}
        unknown = sorted(set(options or {}) - fields)
        if unknown:
            raise ValueError(f"unknown reset options {unknown}; valid: {', '.join(sorted(fields))}")
        if seed is None:
            seed = int(self.np_random.integers(0, 2**31 - 1))
        episode = EpisodeSpec(**{**self.defaults, "seed": int(seed), **(options or {})})
        self.close_episode()
        self._world = self._world or ScannerWorld(camera_size=self.camera_size)
        self._capture = _Capture()
        self._task = task_by_name(episode.task)
        self._steps = episode_steps(_EnvPolicy(), episode, controller=self.controller, subscribers=[self._capture],
                                    world=self._world, camera_size=self.camera_size, us_size=self.us_size)
        next(self._steps)  # runs to the first policy call
        self._result = None
        return self._observation(), self._info()

    def step(self, action):
        """Execute one 15 Hz step of the action convention; returns (obs, reward, terminated, truncated, info)."""
        if self._steps is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        action = np.asarray(action, dtype=np.float64).reshape(spec.ACTION_DIM)
        try:
            self._steps.send({"actions": action[None, :]})
        except StopIteration as stop:
            self._result = stop.value
            self._steps = None
        info = self._info()
        verdict, force = self._capture.last.evaluation, info["normal_force_n"]
        reward = self._task.view_score(info["quality"])
        reward += 0.5 if (verdict.force_in_band and verdict.contact) else 0.0
        reward -= max(0.0, force - spec.SOFT_FORCE_LIMIT_N) / 10.0
        terminated = truncated = False
        if self._result is not None:
            info["episode"] = self._result.metrics
            terminated = self._result.stop_reason in ("success", "protective_stop")
            truncated = not terminated
            reward += 10.0 if self._result.success else (-10.0 if self._result.stop_reason == "protective_stop" else 0)
        return self._observation(), reward, terminated, truncated, info

    def render(self):
        """The side camera as an RGB array (``render_mode="rgb_array"``)."""
        if self.render_mode == "rgb_array" and self._world is not None:
            return self._world.render_camera("side", self.camera_size)
        return None

    def close_episode(self) -> None:
        """Abandon the running episode (its generator is closed; the world is kept for the next reset)."""
        if self._steps is not None:
            self._steps.close()
        self._steps = None

    def close(self) -> None:
        """Release the PyBullet world."""
        self.close_episode()
        if self._world is not None:
            self._world.close()
            self._world = None


def register() -> None:
    """Register ``forceu/UltrasoundScan-v0`` with Gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point="scenarios.runner.gym_env:UltrasoundScanEnv",
                     max_episode_steps=int(40.0 * spec.POLICY_HZ) + 1)


register()
