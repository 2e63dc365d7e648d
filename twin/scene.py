"""The room around the robot: where the base and the bed stand, their static bodies, the patient's skin body, the
tool's calibrated load and the two RGB cameras of the PyBullet scene (:class:`twin.world.ScannerWorld` builds it;
the names are re-exported by twin.world).

Frames: world z up, the bed along world x, its top at ``BED_TOP_M``.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb

BED_TOP_M = 0.60
BED_SIZE_M = (1.9, 0.70, 0.10)  # length, width, thickness of the mattress block
# base beside the bed on the patient's left, placed by a reachability scan over all body types, lying positions
# and the five tasks' skin regions (see twin/assets/ur7e/README.md)
T_WORLD_BASE = np.array([[1.0, 0, 0, 0.15], [0, 1.0, 0, 0.65], [0, 0, 1.0, BED_TOP_M + 0.20], [0, 0, 0, 1]])
SIDE_CAMERA = {"eye": (0.15, -1.05, BED_TOP_M + 0.75), "target": (0.05, 0.12, BED_TOP_M + 0.12), "fov_deg": 50.0}
WRIST_CAMERA_FOV_DEG = 69.0  # RealSense D435 colour horizontal field of view


def add_static_bodies(client: int) -> None:
    """The pedestal under the base, the bed's mattress and its legs: static visuals, no collision."""
    c = client
    ped = pb.createVisualShape(pb.GEOM_CYLINDER, radius=0.09, length=T_WORLD_BASE[2, 3],
                               rgbaColor=[0.3, 0.3, 0.32, 1], physicsClientId=c)
    pb.createMultiBody(0, -1, ped, [T_WORLD_BASE[0, 3], T_WORLD_BASE[1, 3], T_WORLD_BASE[2, 3] / 2],
                       physicsClientId=c)
    bed = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[s / 2 for s in BED_SIZE_M],
                               rgbaColor=[0.55, 0.68, 0.78, 1], physicsClientId=c)
    pb.createMultiBody(0, -1, bed, [0.05, 0.0, BED_TOP_M - BED_SIZE_M[2] / 2], physicsClientId=c)
    legs = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[0.85, 0.3, (BED_TOP_M - 0.1) / 2],
                                rgbaColor=[0.35, 0.37, 0.4, 1], physicsClientId=c)
    pb.createMultiBody(0, -1, legs, [0.05, 0.0, (BED_TOP_M - 0.1) / 2], physicsClientId=c)


def add_patient(client: int, skins: dict, shape, torso_offset_m: np.ndarray) -> int:
    """The patient's body: a light visual mesh of the analytic skin at the torso offset [m] (no collision).

    Args:
        client: the PyBullet client.
        skins: the scene's skin cache (skin shape -> (visual shape id, shape)), added to for a new shape.
        shape: the subject's skin model (``mesh()``: vertices [m] and triangle indices).
        torso_offset_m: the torso frame's origin in the world.

    Returns:
        The body's PyBullet id.
    """
    key = shape
    try:
        hash(shape)
    except TypeError:  # an unhashable skin model: cached by identity (the entry keeps it alive)
        key = ("id", id(shape))
    entry = skins.get(key)
    if entry is None:
        verts, idx = shape.mesh()
        entry = skins[key] = (pb.createVisualShape(pb.GEOM_MESH, vertices=verts.tolist(), indices=idx.tolist(),
                                                   rgbaColor=[0.87, 0.68, 0.58, 1], physicsClientId=client), shape)
    return pb.createMultiBody(0, -1, entry[0], torso_offset_m.tolist(), physicsClientId=client)


def tool_inertia() -> tuple[float, np.ndarray]:
    """Calibrated mass [kg] and centre of mass (sensor frame) [m] of everything beyond the sensor face."""
    from twin.assets.ur7e import build_urdf as u

    parts = [(u.HOLDER_MASS, u.HOLDER_LENGTH / 2), (u.PROBE_MASS, u.HOLDER_LENGTH + 0.45 * u.PROBE_BODY_LENGTH)]
    mass = sum(m for m, _ in parts)
    return mass, np.array([0.0, 0.0, sum(m * z for m, z in parts) / mass])


def render_camera(client: int, name: str, size: tuple[int, int], T_world_wrist_camera: np.ndarray | None = None
                  ) -> np.ndarray:
    """RGB image (h, w, 3) uint8 of the ``wrist`` or ``side`` camera (TinyRenderer, no shadows).

    Args:
        client: the PyBullet client.
        name: ``wrist`` or ``side``.
        size: (height, width) [px].
        T_world_wrist_camera: the wrist camera link's world pose (it looks along its z, up is its -y); for ``wrist``.

    Raises:
        ValueError: an unknown camera name.
    """
    h, w = size
    if name == "wrist":
        T = T_world_wrist_camera
        eye = T[:3, 3]
        view = pb.computeViewMatrix(eye.tolist(), (eye + 0.2 * T[:3, 2]).tolist(), (-T[:3, 1]).tolist())
        fov = WRIST_CAMERA_FOV_DEG
    elif name == "side":
        view = pb.computeViewMatrix(SIDE_CAMERA["eye"], SIDE_CAMERA["target"], (0, 0, 1))
        fov = SIDE_CAMERA["fov_deg"]
    else:
        raise ValueError(f"unknown camera {name!r}; valid: wrist, side")
    proj = pb.computeProjectionMatrixFOV(fov, w / h, 0.02, 3.0)
    img = pb.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER, shadow=0,
                            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=client)
    return np.asarray(img[2], dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
