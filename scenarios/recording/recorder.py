"""A runner subscriber that writes one episode as a rerun recording (.rrd), and the policy tap it reads the chunks
through. The loop is untouched: everything comes from the subscriber hooks (``scenarios.runner.subscribers``)
and from the replies the tap sees.

Rates: every entity of ``stream.STEP_ENTITIES`` gets one row per 15 Hz step; the F/T force and torque one row
per new sensor sample (the FT 300-S streams at 100 Hz: every 5th 500 Hz tick); the chunk path one row per
policy reply. Rows carry both time lines, ``step`` and ``sim_time`` (the episode's clock, as the series).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from scenarios.policies.wrappers import PolicyWrapper
from scenarios.recording import scene, stream
from twin import spec
from twin.tasks import task_by_name

MAX_STATUS_EVENTS = 200  # controller status changes logged per episode (a saturating controller flips often)


class ChunkTap(PolicyWrapper):
    """A policy that passes every call through and keeps the last reply (``last_reply``) for the recorder."""

    def __init__(self, policy: Any):
        super().__init__(policy)
        self.last_reply: dict[str, Any] | None = None

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The wrapped policy's reply, unchanged."""
        reply = self.inner.infer(obs)
        self.last_reply = reply
        return reply


class RerunRecorder:
    """Writes ``path`` (.rrd): the scene, the arm, the probe and its B-mode, cameras, forces, stage, SAMM's alpha
    (VLAs with SAMM), the action chunks and the episode's events.

    Args:
        path: the .rrd file (its folder is created).
        recording_id: rerun's recording id (default: the file's stem); name: shown in the viewer.
        cameras: log the wrist and side cameras (rendered here when the observation has not got them).
    """

    def __init__(self, path: str | Path, recording_id: str | None = None, name: str | None = None,
                 cameras: bool = True):
        from twin.kinematics import URDF_PATH, RobotKinematics

        self.path = Path(path)
        self.recording_id = recording_id or self.path.stem
        self.name = name or self.path.stem
        self.cameras = cameras
        self.urdf_path = URDF_PATH
        self.kin = RobotKinematics()  # its own: the controllers' instance memoises and must not be disturbed
        self.links = scene.link_names(URDF_PATH)
        self.tap: ChunkTap | None = None
        self.alpha = None
        self.rec = None
        self.steps = self.ft_rows = self.chunks = 0
        self._reset_episode()

    def _reset_episode(self) -> None:
        self.t0 = 0.0
        self.k = 0
        self.path_m: list[np.ndarray] = []
        self.stage = 0
        self.T_base_probe = np.eye(4)
        self.status_code = "ok"
        self.status_events = 0

    def wrap(self, policy: Any) -> ChunkTap:
        """The policy to run (a :class:`ChunkTap`), so the recorder sees each chunk; also finds SAMM's alpha."""
        self.tap = ChunkTap(policy)
        self.alpha = stream.samm_alpha(policy)
        return self.tap

    # ------------------------------------------------------------------ hooks
    def on_episode_start(self, episode_spec: Any, info: dict) -> None:
        self.episode = episode_spec
        self.geometry = info["us_geometry"]
        self.task_id = task_by_name(episode_spec.task).id
        self.setpoint_n = float(episode_spec.force_setpoint_n)
        self._reset_episode()
        self.rec = stream.open_recording(self.path, self.recording_id, self.name)
        stream.log_series_styles(self.rec, self.setpoint_n)

    def on_step(self, step: Any) -> None:
        rec, world, state = self.rec, step.world, step.state
        if step.step == 0:
            self.t0 = state.t_s - step.t_s
            stream.log_static_scene(rec, world.subject, self.task_id, self.geometry, self.urdf_path)
        self.k = step.step
        stream.set_time(rec, step.step, step.t_s)
        self._log_body(world, state.t_s)
        stream.log_robot(rec, scene.link_poses(self.kin, state.q, self.links))
        from twin.world import T_WORLD_BASE

        T_world_probe = T_WORLD_BASE @ state.T_base_probe
        self.T_base_probe = np.array(state.T_base_probe)
        self.path_m.append(T_world_probe[:3, 3].copy())
        bmode = step.obs[spec.ULTRASOUND] if spec.ULTRASOUND in step.obs else step.frame.bmode
        stream.log_probe(rec, T_world_probe, bmode, self.geometry, self.path_m)
        if self.cameras:
            stream.log_cameras(rec, *(self._camera(step, key, name) for key, name in
                                      ((spec.WRIST_IMAGE, "wrist"), (spec.SIDE_IMAGE, "side"))))
        force = step.obs.get(spec.FORCE, state.wrench)
        stream.log_step_scalars(rec, step.normal_force_n, self.setpoint_n, step.stage, step.force_target,
                                None if self.alpha is None else self.alpha(force), step.quality.get("ok"))
        if step.stage != self.stage:
            stream.log_event(rec, "skin contact" if step.stage else "contact lost")
            self.stage = step.stage
        self.steps += 1

    def _log_body(self, world: Any, t_world_s: float) -> None:
        """The torso's pose (a patient shift moves it) and the organs' breathing offsets at world time [s]."""
        from twin.anatomy.organs import group_offsets

        offsets = {g: v for g, v in group_offsets(world.breathing, t_world_s).items() if g != "static"}
        stream.log_torso(self.rec, world.T_world_torso, offsets)

    def _camera(self, step: Any, key: str, name: str) -> np.ndarray:
        img = step.obs.get(key)
        return img if img is not None else step.world.render_camera(name)

    def on_chunk(self, latency_s: float, accepted: bool) -> None:
        reply = self.tap.last_reply if self.tap is not None else None
        if reply is None:
            return
        actions = np.asarray(reply["actions"], float).reshape(-1, spec.ACTION_DIM)
        from twin.world import T_WORLD_BASE

        waypoints = spec.chunk_waypoints(self.T_base_probe, actions)
        points = np.vstack([self.T_base_probe[:3, 3], waypoints[:, :3, 3]])
        stream.log_chunk(self.rec, points @ T_WORLD_BASE[:3, :3].T + T_WORLD_BASE[:3, 3], accepted)
        if not accepted:
            stream.log_event(self.rec, f"chunk refused by the safety supervisor (latency {1e3 * latency_s:.0f} ms)",
                             "WARN")
        self.chunks += 1

    def on_tick(self, world: Any, state: Any, status: Any) -> None:
        if status.code != self.status_code and self.status_events < MAX_STATUS_EVENTS:
            stream.set_time(self.rec, self.k, state.t_s - self.t0)
            text = f"controller status {status.code}" + (f": {status.detail}" if status.detail else "")
            stream.log_event(self.rec, text, "INFO" if status.ok else "WARN")
            self.status_events += 1
        self.status_code = status.code

    def after_tick(self, world: Any) -> None:
        if round(world.t_s * spec.SIM_HZ) % world.ft.period_ticks:
            return  # no new F/T sample at this tick
        stream.set_time(self.rec, self.k, world.t_s - self.t0)
        stream.log_wrench(self.rec, world.ft.reading)
        self.ft_rows += 1

    def on_episode_end(self, result: Any) -> None:
        m = result.metrics
        text = (f"success at step {m.get('timesteps')}" if result.success else f"stopped: {result.stop_reason}")
        stream.log_event(self.rec, text, "INFO" if result.success else "ERROR")
        self.close()

    def close(self) -> None:
        """Flush and close the file (also after an error: what was recorded stays readable)."""
        if self.rec is None:
            return
        self.rec.flush()
        self.rec.disconnect()
        self.rec = None
