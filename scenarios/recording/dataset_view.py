"""One episode of a collected LeRobot dataset (``forceu collect``, v3.0 or v2.1) as a rerun recording
(``forceu dataset view PATH --episode K``): one row per parquet row, on ``step`` = ``frame_index`` and
``sim_time`` = ``timestamp``.

What a dataset holds is less than a live episode: the F/T reading at 15 Hz (the frames' ``observation.force``),
no controller status, no force target, no breathing phase (the organs are drawn at rest), no patient shift. The
chunk path at frame k is the next ``horizon`` recorded actions from the frame's probe pose (the chunk a policy
trained on this dataset is taught to produce there). The arm is posed by the URDF's kinematics at the recorded
joints; the probe entity at the recorded probe pose (``observation.state[6:12]``, base_link).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from scenarios.recording import scene, stream
from scenarios.recording.errors import RecordingError
from twin import spec

NAMES = spec.LEROBOT_FEATURES
CHUNK_HORIZON = 10  # the VLA presets' action horizon [frames]


def _episode_row(root: Path, episode: int) -> tuple[dict, dict]:
    """(info.json, the episode's row of the episodes table).

    Raises:
        DatasetError: not a readable dataset. RecordingError: no such episode (the valid range named).
    """
    from scenarios.dataset.describe import describe, episode_rows

    describe(root)  # validates info.json and the episodes table, naming what is wrong
    info = json.loads((root / "meta/info.json").read_text())
    rows = {int(r["episode_index"]): r for r in episode_rows(root, info)}
    if episode not in rows:
        valid = f"0-{max(rows)}" if rows else "none (the dataset is empty)"
        raise RecordingError(f"{root}: no episode {episode}; valid episode indices: {valid}")
    return info, rows[episode]


def _data_path(root: Path, info: dict, row: dict) -> Path:
    """The parquet file holding the episode's frames (either layout)."""
    from scenarios.dataset import layout as L

    if info["codebase_version"] == "v3.0":
        return root / L.V3_DATA_PATH.format(chunk_index=int(row["data/chunk_index"]),
                                            file_index=int(row["data/file_index"]))
    k = int(row["episode_index"])
    return root / L.V21_DATA_PATH.format(episode_chunk=k // L.CHUNKS_SIZE, episode_index=k)


def read_episode_frames(root: str | Path, episode: int) -> tuple[dict, dict]:
    """(the episode's metadata row, its frames as columns: numpy arrays and image PNG bytes) in frame order.

    Raises:
        DatasetError, RecordingError: as ``_episode_row``; a data file that cannot be read.
    """
    import pyarrow as pa
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    root = Path(root)
    info, row = _episode_row(root, int(episode))
    path = _data_path(root, info, row)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise RecordingError(f"{path}: cannot be read as parquet ({exc}); run forceu dataset check {root}") from None
    table = table.filter(pc.equal(table.column("episode_index"), int(episode)))
    table = table.take(pc.sort_indices(table, [("frame_index", "ascending")]))

    def numeric(name: str) -> np.ndarray:
        col = table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(col.type):
            return col.flatten().to_numpy().reshape(len(col), col.type.list_size)
        return col.to_numpy()

    frames = {k: numeric(k) for k in ("frame_index", "timestamp", NAMES[spec.STATE], NAMES[spec.FORCE],
                                      NAMES[spec.ACTION], NAMES[spec.STAGE])}
    for key in (spec.WRIST_IMAGE, spec.SIDE_IMAGE, spec.ULTRASOUND):
        frames[NAMES[key]] = table.column(NAMES[key]).combine_chunks().field("bytes").to_pylist()
    frames["us_size"] = tuple(info["features"][NAMES[spec.ULTRASOUND]]["shape"][:2])
    return row, frames


def _pose(state: np.ndarray) -> np.ndarray:
    """T_base_probe from a state row (probe position [m] and rotation vector [rad] at [6:12])."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.asarray(state[9:12], float)).as_matrix()
    T[:3, 3] = state[6:9]
    return T


def record_dataset_episode(root: str | Path, episode: int, out: str | Path) -> dict:
    """Write episode ``episode`` of the dataset at ``root`` to ``out`` (.rrd); returns its metadata row and the
    number of frames logged.

    Raises:
        DatasetError, RecordingError: not a dataset, no such episode, an unreadable data file.
    """
    from PIL import Image

    from twin.anatomy import make_subject
    from twin.kinematics import URDF_PATH, RobotKinematics
    from twin.probe import DEFAULT_PROBE
    from twin.ultrasound.geometry import ImageGeometry
    from twin.world import BED_TOP_M, T_WORLD_BASE

    root = Path(root)
    row, f = read_episode_frames(root, episode)
    rr = stream.rr_module()
    rec = stream.open_recording(out, f"{root.name}/episode_{int(episode):06d}", f"{root.name} episode {episode}")
    subject = make_subject(int(row["subject"]), row.get("body_type"))
    geometry = ImageGeometry(DEFAULT_PROBE, f["us_size"])
    stream.log_series_styles(rec, spec.DEFAULT_FORCE_SETPOINT_N)
    stream.log_static_scene(rec, subject, row.get("task_id"), geometry, URDF_PATH)
    T_world_torso = np.eye(4)
    T_world_torso[:3, 3] = (spec.LYING_POSITIONS.get(row.get("lying_position"), 0.0), 0.0, BED_TOP_M)
    kin, links = RobotKinematics(), scene.link_names(URDF_PATH)
    states, forces, actions = f[NAMES[spec.STATE]], f[NAMES[spec.FORCE]], f[NAMES[spec.ACTION]]
    path_m: list[np.ndarray] = []
    stage_before = 0
    for i, k in enumerate(f["frame_index"]):
        stream.set_time(rec, int(k), float(f["timestamp"][i]))
        stream.log_torso(rec, T_world_torso)
        stream.log_robot(rec, scene.link_poses(kin, states[i, :6].astype(float), links))
        T_base_probe = _pose(states[i])
        T_world_probe = T_WORLD_BASE @ T_base_probe
        path_m.append(T_world_probe[:3, 3])
        bmode = np.asarray(Image.open(io.BytesIO(f[NAMES[spec.ULTRASOUND]][i])))
        stream.log_probe(rec, T_world_probe, bmode, geometry, path_m)
        for entity, key in ((stream.WRIST, spec.WRIST_IMAGE), (stream.SIDE, spec.SIDE_IMAGE)):
            rec.log(entity, rr.EncodedImage(contents=f[NAMES[key]][i], media_type="image/png"))
        stream.log_wrench(rec, forces[i])
        stage = int(f[NAMES[spec.STAGE]][i])
        stream.log_step_scalars(rec, -float(forces[i][2]), spec.DEFAULT_FORCE_SETPOINT_N, stage)
        if stage != stage_before:
            stream.log_event(rec, "skin contact" if stage else "contact lost")
            stage_before = stage
        chunk = spec.chunk_waypoints(T_base_probe, actions[i:i + CHUNK_HORIZON].astype(float))
        points = np.vstack([T_base_probe[:3, 3], chunk[:, :3, 3]])
        stream.log_chunk(rec, points @ T_WORLD_BASE[:3, :3].T + T_WORLD_BASE[:3, 3])
    stream.log_event(rec, f"end of the recorded episode ({'success' if row.get('success') else 'not a success'})",
                     "INFO" if row.get("success") else "WARN")
    rec.flush()
    rec.disconnect()
    return {"episode": int(episode), "frames": len(f["frame_index"]), "out": str(out),
            **{k: row.get(k) for k in ("subject", "task", "body_type", "success")}}
