"""What a recording holds and how it is logged: the entity paths, the two time lines, the static scene (bed, skin,
organs, the arm's visuals, the standard plane's target) and the per-step pieces. Shared by the live recorder
(``scenarios.recording.recorder``) and the dataset viewer (``scenarios.recording.dataset_view``).

Only the functions here touch rerun, and they import it when called: ``import scenarios.recording`` stays cheap.
"""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.recording import scene
from twin import spec

APPLICATION_ID = "forceu-twin"
FLUSH_TICK_S, FLUSH_BYTES, FLUSH_ROWS = 60.0, 16 << 20, 1 << 20  # the recording's chunk batching (open_recording)
STEP, SIM_TIME = "step", "sim_time"  # the 15 Hz policy step (sequence) and the episode's clock [s] (duration)

WORLD = "world"
BED = "world/bed"
TORSO = "world/torso"
SKIN = "world/torso/skin"
ORGANS = "world/torso/organs"  # ORGANS/<motion group>/{ellipsoids,capsules}, class id = tissue label; the group
# entity moves with breathing
TARGET = "world/torso/target"  # the standard plane's target probe pose, with its imaging sector
ROBOT = "world/robot"  # ROBOT/<link>: each link posed in base_link, its URDF visuals below it
PROBE = "world/probe"  # probe_tip pose; PROBE/bmode: the B-mode image in its imaging plane
PROBE_BMODE = "world/probe/bmode"
PROBE_PATH = "world/probe_path"
CHUNK = "world/chunk"  # the last action chunk's waypoints as a 3D path
BMODE = "bmode"  # the B-mode fan as a 2D image
WRIST, SIDE = "cameras/wrist", "cameras/side"
FT_FORCE, FT_TORQUE = "plots/force/ft", "plots/torque/ft"  # the F/T reading at the sensor's 100 Hz
NORMAL_FORCE = "plots/force/normal"  # the probe-axis force at each step
SETPOINT, BAND, FORCE_TARGET = "plots/force/setpoint", "plots/force/band", "plots/force/target"
STAGE, ALPHA, PLANE_OK = "plots/stage/stage", "plots/stage/alpha", "plots/stage/plane_ok"
EVENTS = "events"

STEP_ENTITIES = (ROBOT + "/probe_tip", PROBE, PROBE_BMODE, PROBE_PATH, BMODE, WRIST, SIDE, NORMAL_FORCE,
                 SETPOINT, BAND, STAGE)  # one row per 15 Hz step (live and dataset recordings alike)
EYE_POSITION_M, EYE_TARGET_M = (0.6, -0.95, 1.45), (0.08, 0.2, 0.72)  # the patient's right, above the bed
BED_TOP_RGBA, BED_LEGS_RGBA = (140, 173, 199, 255), (89, 94, 102, 255)


def rr_module():
    """rerun, imported on first use (the SDK takes ~1 s to import)."""
    import rerun

    return rerun


def open_recording(path: str | Path, recording_id: str, name: str):
    """A RecordingStream writing ``path`` (.rrd), without the wall-clock time line (same episode, same file
    contents) and with the default layout (``blueprint``)."""
    rr = rr_module()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # few, large chunks: a viewer ingests a chunk at a time, and the web viewer on a software renderer took
    # minutes over the ~30 small chunks per step that rerun's default 8 ms batching makes of an episode
    batching = rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=FLUSH_TICK_S), flush_num_bytes=FLUSH_BYTES,
                                     flush_num_rows=FLUSH_ROWS)
    rec = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=recording_id, batcher_config=batching)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.save(str(path), default_blueprint=blueprint())
    rec.send_recording_name(name)
    return rec


def blueprint():
    """The default layout: the 3D scene, the B-mode and the cameras beside it, the force plots below, the time
    panel on the episode's clock."""
    import rerun.blueprint as rrb

    eye = rrb.EyeControls3D(position=EYE_POSITION_M, look_target=EYE_TARGET_M, eye_up=(0.0, 0.0, 1.0))
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(origin=WORLD, name="scene", eye_controls=eye),
                rrb.Vertical(rrb.Spatial2DView(origin=BMODE, name="B-mode"),
                             rrb.Horizontal(rrb.Spatial2DView(origin=WRIST, name="wrist camera"),
                                            rrb.Spatial2DView(origin=SIDE, name="side camera"))),
                column_shares=[3, 2]),
            rrb.Horizontal(rrb.TimeSeriesView(origin="plots/force", name="force [N]"),
                           rrb.TimeSeriesView(origin="plots/torque", name="torque [N·m]"),
                           rrb.TimeSeriesView(origin="plots/stage", name="stage, alpha, plane ok"),
                           rrb.TextLogView(origin=EVENTS, name="events")),
            row_shares=[3, 1]),
        rrb.TimePanel(timeline=SIM_TIME, state="expanded"),
        collapse_panels=True)


def set_time(rec, step: int, t_s: float) -> None:
    """Put the next rows at 15 Hz step ``step`` and episode time ``t_s`` [s]."""
    rec.set_time(STEP, sequence=int(step))
    rec.set_time(SIM_TIME, duration=float(t_s))


def log_series_styles(rec, setpoint_n: float) -> None:
    """Names and colours of the plotted series (static)."""
    rr = rr_module()
    rec.log(FT_FORCE, rr.SeriesLines(names=["Fx", "Fy", "Fz"], colors=[[220, 60, 60], [60, 160, 60],
                                                                        [60, 90, 220]], widths=1.0), static=True)
    rec.log(FT_TORQUE, rr.SeriesLines(names=["Tx", "Ty", "Tz"], colors=[[220, 60, 60], [60, 160, 60],
                                                                         [60, 90, 220]], widths=1.0), static=True)
    rec.log(NORMAL_FORCE, rr.SeriesLines(names=["probe-axis force"], colors=[[20, 20, 20]], widths=2.0),
            static=True)
    rec.log(SETPOINT, rr.SeriesLines(names=[f"set-point {setpoint_n:g} N"], colors=[[230, 140, 0]]), static=True)
    lo, hi = spec.FORCE_BAND_N
    rec.log(BAND, rr.SeriesLines(names=[f"band {lo:g} N", f"band {hi:g} N"], colors=[[60, 170, 90]] * 2),
            static=True)
    rec.log(FORCE_TARGET, rr.SeriesLines(names=["force target"], colors=[[150, 60, 200]]), static=True)
    rec.log(STAGE, rr.SeriesLines(names=["stage (1 = skin contact)"], colors=[[60, 90, 220]]), static=True)
    rec.log(ALPHA, rr.SeriesLines(names=["SAMM alpha"], colors=[[220, 60, 60]]), static=True)
    rec.log(PLANE_OK, rr.SeriesLines(names=["standard plane ok"], colors=[[120, 60, 160]]), static=True)


def log_static_scene(rec, subject, task_id: int | None, geometry, urdf_path: str | Path) -> None:
    """The world's axes, the bed, the skin, the organs, the standard plane's target, the arm's visuals and the
    imaging sector's outline on the probe (all static)."""
    from twin.world import BED_SIZE_M, BED_TOP_M, T_WORLD_BASE

    rr = rr_module()
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(BED, rr.Boxes3D(centers=[[0.05, 0.0, BED_TOP_M - BED_SIZE_M[2] / 2], [0.05, 0.0, (BED_TOP_M - 0.1) / 2]],
                            half_sizes=[[s / 2 for s in BED_SIZE_M], [0.85, 0.3, (BED_TOP_M - 0.1) / 2]],
                            colors=[BED_TOP_RGBA, BED_LEGS_RGBA], fill_mode="solid"), static=True)
    verts, idx = subject.shape.mesh()
    rec.log(SKIN, rr.Mesh3D(vertex_positions=verts, triangle_indices=np.asarray(idx).reshape(-1, 3),
                            albedo_factor=scene.SKIN_RGBA), static=True)
    rec.log(ORGANS, rr.AnnotationContext([rr.AnnotationInfo(id=i, label=name, color=rgba)
                                          for i, name, rgba in scene.organ_classes()]), static=True)
    for batch in scene.organ_batches(subject):
        if batch.ellipsoids is not None:
            c, half, quat, ids = batch.ellipsoids
            rec.log(f"{ORGANS}/{batch.group}/ellipsoids", rr.Ellipsoids3D(
                centers=c, half_sizes=half, quaternions=quat, class_ids=ids, fill_mode="solid", show_labels=False),
                static=True)
        if batch.capsules is not None:
            a, length, radius, quat, ids = batch.capsules
            rec.log(f"{ORGANS}/{batch.group}/capsules", rr.Capsules3D(
                translations=a, lengths=length, radii=radius, quaternions=quat, class_ids=ids, show_labels=False),
                static=True)
    if task_id is not None:
        from twin.views import standard_plane

        T = standard_plane(subject, int(task_id)).T_torso_probe
        rec.log(TARGET, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), rr.TransformAxes3D(0.05),
                static=True)
        rec.log(TARGET + "/sector", rr.LineStrips3D([scene.fan_outline(geometry)], colors=[[255, 200, 0]],
                                                    radii=0.0015), static=True)
    rec.log(ROBOT, rr.Transform3D(translation=T_WORLD_BASE[:3, 3], mat3x3=T_WORLD_BASE[:3, :3]), static=True)
    _log_arm_visuals(rec, urdf_path)
    rec.log(PROBE + "/sector", rr.LineStrips3D([scene.fan_outline(geometry)], colors=[[80, 200, 255]],
                                               radii=0.001), static=True)
    verts, tris, uv, _ = _fan(geometry)  # the fan's geometry once; each step logs only its texture
    rec.log(PROBE_BMODE, rr.Mesh3D(vertex_positions=verts, triangle_indices=tris, vertex_texcoords=uv), static=True)


def _log_arm_visuals(rec, urdf_path: str | Path) -> None:
    """Each URDF visual under its link's entity (cylinders, boxes, the probe head's OBJ)."""
    rr = rr_module()
    for i, vis in enumerate(scene.urdf_visuals(urdf_path)):
        path = f"{ROBOT}/{vis.link}/visual_{i}"
        T = vis.T_link_visual
        quat = scene.matrix_quat(T[:3, :3])
        if vis.kind == "cylinder":
            rec.log(path, rr.Cylinders3D(lengths=[vis.length_m], radii=[vis.radius_m], centers=[T[:3, 3]],
                                         quaternions=[quat], colors=[vis.rgba], fill_mode="solid"), static=True)
        elif vis.kind == "box":
            rec.log(path, rr.Boxes3D(half_sizes=[vis.half_size_m], centers=[T[:3, 3]], quaternions=[quat],
                                     colors=[vis.rgba], fill_mode="solid"), static=True)
        else:
            v, f = scene.read_obj(vis.mesh_path)
            v = v @ T[:3, :3].T + T[:3, 3]
            rec.log(path, rr.Mesh3D(vertex_positions=v, triangle_indices=f, albedo_factor=vis.rgba), static=True)


def log_torso(rec, T_world_torso: np.ndarray, organ_offsets: dict[str, np.ndarray] | None = None) -> None:
    """The torso's pose in the world (it moves with a patient shift) and the breathing offsets of the organs'
    motion groups [m] (``twin.anatomy.organs.group_offsets``)."""
    rr = rr_module()
    rec.log(TORSO, rr.Transform3D(translation=T_world_torso[:3, 3], mat3x3=T_world_torso[:3, :3]))
    for group, offset in (organ_offsets or {}).items():
        rec.log(f"{ORGANS}/{group}", rr.Transform3D(translation=np.asarray(offset, float)))


def log_robot(rec, poses: dict[str, np.ndarray]) -> None:
    """Each link's pose in base_link (``scene.link_poses``)."""
    rr = rr_module()
    for link, T in poses.items():
        rec.log(f"{ROBOT}/{link}", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))


def log_probe(rec, T_world_probe: np.ndarray, bmode: np.ndarray, geometry, path_m: list[np.ndarray]) -> None:
    """The probe's pose, its B-mode image on the imaging plane (3D: the texture of the fan mesh that
    ``log_static_scene`` logged) and as a fan (2D), and its path so far."""
    rr = rr_module()
    rec.log(PROBE, rr.Transform3D(translation=T_world_probe[:3, 3], mat3x3=T_world_probe[:3, :3]))
    to_fan = _fan(geometry)[3]
    texture = scene.bmode_texture(bmode)
    h, w = texture.shape[:2]
    rec.log(PROBE_BMODE, rr.Mesh3D.from_fields(  # on the static fan geometry (log_static_scene)
        albedo_texture_buffer=texture.tobytes(),
        albedo_texture_format=rr.components.ImageFormat(width=w, height=h, color_model="RGB", channel_datatype="U8")))
    rec.log(BMODE, rr.Image(to_fan(bmode), color_model="L").compress(jpeg_quality=85))
    rec.log(PROBE_PATH, rr.LineStrips3D([np.asarray(path_m)], colors=[[255, 120, 0]], radii=0.0015))


_FAN_CACHE: dict[int, tuple] = {}


def _fan(geometry) -> tuple:
    """(vertices, triangles, texture coordinates, FanConverter) of a geometry, computed once."""
    key = id(geometry)
    if key not in _FAN_CACHE:
        _FAN_CACHE.clear()  # one geometry per episode; the entry keeps it alive, so its id stays unique
        _FAN_CACHE[key] = (*scene.fan_mesh(geometry), scene.FanConverter(geometry), geometry)
    return _FAN_CACHE[key][:4]


def log_cameras(rec, wrist: np.ndarray | None, side: np.ndarray | None) -> None:
    """The wrist and side RGB images (JPEG)."""
    rr = rr_module()
    for path, img in ((WRIST, wrist), (SIDE, side)):
        if img is not None:
            rec.log(path, rr.Image(np.ascontiguousarray(img, np.uint8), color_model="RGB").compress(jpeg_quality=85))


def log_step_scalars(rec, normal_force_n: float, setpoint_n: float, stage: int, force_target_n: float | None = None,
                     alpha: float | None = None, plane_ok: bool | None = None) -> None:
    """The step's probe-axis force, set-point, band, force target, stage, SAMM alpha and plane flag."""
    rr = rr_module()
    rec.log(NORMAL_FORCE, rr.Scalars(float(normal_force_n)))
    rec.log(SETPOINT, rr.Scalars(float(setpoint_n)))
    rec.log(BAND, rr.Scalars(list(map(float, spec.FORCE_BAND_N))))
    if force_target_n is not None and np.isfinite(force_target_n):
        rec.log(FORCE_TARGET, rr.Scalars(float(force_target_n)))
    rec.log(STAGE, rr.Scalars(float(stage)))
    if alpha is not None:
        rec.log(ALPHA, rr.Scalars(float(alpha)))
    if plane_ok is not None:
        rec.log(PLANE_OK, rr.Scalars(float(bool(plane_ok))))


def log_wrench(rec, wrench: np.ndarray) -> None:
    """One F/T reading: force (Fx, Fy, Fz) [N] and torque (Tx, Ty, Tz) [N·m] in the ft_sensor frame."""
    rr = rr_module()
    w = np.asarray(wrench, float)
    rec.log(FT_FORCE, rr.Scalars(w[:3]))
    rec.log(FT_TORQUE, rr.Scalars(w[3:6]))


def log_chunk(rec, waypoints_world: np.ndarray, accepted: bool = True) -> None:
    """An action chunk's waypoints (world positions [m]) as a 3D path; refused chunks in red."""
    rr = rr_module()
    colour = [40, 200, 90] if accepted else [230, 40, 40]
    rec.log(CHUNK, rr.LineStrips3D([waypoints_world], colors=[colour], radii=0.001),
            rr.Points3D(waypoints_world, colors=[colour], radii=0.002))


def log_event(rec, text: str, level: str = "INFO") -> None:
    """A text event (skin contact, chunk refused, protective stop, success, time limit)."""
    rr = rr_module()
    rec.log(EVENTS, rr.TextLog(text, level=level))


def samm_alpha(policy: Any) -> Any:
    """``alpha(force)`` of a VLA with SAMM (``alpha = a_low + (a_high - a_low) sigmoid((|f| - tau) / gamma)``,
    with the checkpoint's learnt tau and gamma [N]), or None for a policy without one."""
    inner = policy
    for _ in range(8):  # through the wrappers (each holds ``inner``)
        samm = getattr(getattr(inner, "model", None), "samm", None)
        if samm is not None or getattr(inner, "inner", None) is None:
            break
        inner = inner.inner
    if samm is None or not getattr(getattr(inner, "config", None), "samm", True):
        return None
    def scalar(value) -> float:  # a torch parameter (detached: no gradient is wanted) or a number
        return float(value.detach()) if hasattr(value, "detach") else float(value)

    tau, gamma = scalar(samm.tau), scalar(samm.gamma)
    lo, hi = scalar(samm.alpha_low), scalar(samm.alpha_high)

    def alpha(force: np.ndarray) -> float:
        magnitude_n = float(np.linalg.norm(np.asarray(force, float)[:3]))
        return lo + (hi - lo) / (1.0 + np.exp(-(magnitude_n - tau) / gamma))

    return alpha
