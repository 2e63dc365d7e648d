"""The geometry a recording shows, as plain numpy (no rerun): the arm's visuals from the URDF, the organs grouped by
name, the B-mode fan as a textured mesh in the probe's imaging plane, and the link poses of a joint vector.

Frames: the world is PyBullet's (z up, the bed along x, ``twin.world``); the arm's links are posed in
``base_link`` (``twin.world.T_WORLD_BASE`` places it); the organs and the skin are in the torso frame; the B-mode
fan is in the ``probe_tip`` frame (x along the array, z into the tissue: the imaging plane is x–z).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.anatomy.labels import LABEL_NAMES, LABELS

# Labels not drawn as organs: the wall layers are the skin's depth bands, soft tissue is everything else inside.
HIDDEN_LABELS = frozenset(LABELS[n] for n in ("none", "skin", "fat", "muscle", "soft_tissue"))
ORGAN_RGBA = {  # by label name; anything else is a neutral tan
    "liver": (150, 60, 50, 255), "hepatic_vein": (60, 90, 200, 255), "portal_vein": (80, 110, 220, 255),
    "gallbladder": (90, 160, 70, 255), "aorta": (210, 40, 40, 255), "ivc": (50, 70, 190, 255),
    "left_kidney": (160, 80, 110, 255), "right_kidney": (160, 80, 110, 255),
    "left_renal_sinus": (230, 200, 120, 255), "right_renal_sinus": (230, 200, 120, 255),
    "renal_vessel": (200, 60, 90, 255), "perirenal_fat": (235, 215, 140, 120), "spleen": (120, 50, 90, 255),
    "pancreas": (220, 170, 100, 255), "psoas": (170, 70, 60, 255), "vertebra": (235, 230, 215, 255),
    "rib": (235, 230, 215, 255), "cartilage": (200, 220, 230, 255), "bowel_gas": (40, 40, 40, 200),
    "lung": (240, 170, 180, 90), "heart": (180, 30, 40, 255), "stomach": (200, 140, 120, 255),
    "sternum": (235, 230, 215, 255), "artery": (210, 40, 40, 255),
}
SKIN_RGBA = (222, 173, 148, 70)  # translucent, so the organs show through
FAN_GRID = (17, 17)  # (depth, scan-line) vertices of the B-mode fan mesh
FAN_TEXTURE_PX = 64  # B-mode texture resampled to this square size: the 3D view needs no full resolution


@dataclass(frozen=True)
class Visual:
    """One URDF visual: ``kind`` cylinder | box | mesh, its ``T_link_visual`` (4×4), size and colour.

    Attributes:
        radius_m, length_m: cylinder (axis z); half_size_m: box half extents; mesh_path: an OBJ file.
    """

    link: str
    kind: str
    T_link_visual: np.ndarray
    rgba: tuple[int, int, int, int]
    radius_m: float = 0.0
    length_m: float = 0.0
    half_size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mesh_path: Path | None = None


def rpy_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw [rad] → rotation ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _floats(text: str | None, default: str) -> list[float]:
    return [float(v) for v in (text or default).split()]


def urdf_visuals(urdf_path: str | Path) -> list[Visual]:
    """Every link's visuals in a URDF (cylinders, boxes, meshes), with their material colours."""
    urdf_path = Path(urdf_path)
    root = ET.parse(urdf_path).getroot()
    colours = {m.get("name"): m.find("color") for m in root.findall("material")}
    out = []
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            origin = vis.find("origin")
            T = np.eye(4)
            if origin is not None:
                T[:3, :3] = rpy_matrix(_floats(origin.get("rpy"), "0 0 0"))
                T[:3, 3] = _floats(origin.get("xyz"), "0 0 0")
            mat = vis.find("material")
            colour = colours.get(mat.get("name")) if mat is not None else None
            rgba = tuple(int(round(255 * v)) for v in _floats(colour.get("rgba") if colour is not None else None,
                                                                "0.6 0.6 0.6 1"))
            geom = vis.find("geometry")
            cyl, box, mesh = geom.find("cylinder"), geom.find("box"), geom.find("mesh")
            name = link.get("name")
            if cyl is not None:
                out.append(Visual(name, "cylinder", T, rgba, radius_m=float(cyl.get("radius")),
                                  length_m=float(cyl.get("length"))))
            elif box is not None:
                half = tuple(0.5 * v for v in _floats(box.get("size"), "0 0 0"))
                out.append(Visual(name, "box", T, rgba, half_size_m=half))
            elif mesh is not None:
                out.append(Visual(name, "mesh", T, rgba, mesh_path=urdf_path.parent / mesh.get("filename")))
    return out


def link_names(urdf_path: str | Path) -> list[str]:
    """The URDF's link names, in file order."""
    return [link.get("name") for link in ET.parse(urdf_path).getroot().findall("link")]


def link_poses(kin, q: np.ndarray, links: list[str]) -> dict[str, np.ndarray]:
    """T_base_link of each link at joints ``q`` [rad] (Pinocchio, the same model the controllers use)."""
    return {name: kin.forward(q, frame=name) for name in links}


def read_obj(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (N, 3), triangles (M, 3)) of a small OBJ file (polygons fanned into triangles)."""
    verts, faces = [], []
    for line in Path(path).read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(v) for v in parts[1:4]])
        elif parts[0] == "f":
            idx = [int(p.split("/")[0]) - 1 for p in parts[1:]]
            faces += [[idx[0], idx[i], idx[i + 1]] for i in range(1, len(idx) - 1)]
    return np.asarray(verts, float).reshape(-1, 3), np.asarray(faces, np.uint32).reshape(-1, 3)


def z_to(direction: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of the shortest rotation taking +z to ``direction``."""
    d = np.asarray(direction, float) / max(np.linalg.norm(direction), 1e-12)
    axis = np.cross([0.0, 0.0, 1.0], d)
    s, c = np.linalg.norm(axis), float(d[2])
    if s < 1e-9:
        return np.array([0.0, 0.0, 0.0, 1.0]) if c > 0 else np.array([1.0, 0.0, 0.0, 0.0])
    half = 0.5 * np.arctan2(s, c)
    return np.concatenate([axis / s * np.sin(half), [np.cos(half)]])


def matrix_quat(R: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R, float)).as_quat()


@dataclass(frozen=True)
class OrganBatch:
    """The organ primitives of one breathing motion group (``twin.anatomy.organs.GROUPS``), in the torso frame
    [m], each with its tissue label as class id (``twin.anatomy.labels.LABELS``): ellipsoids (centres, half sizes,
    quaternions x y z w, class ids) and capsules (starts, segment lengths, radii, quaternions taking +z along the
    segment, class ids); None where the group has none."""

    group: str
    ellipsoids: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None
    capsules: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None


def organ_batches(subject) -> list[OrganBatch]:
    """The subject's organs batched by motion group (the wall layers and soft tissue left out): a few entities
    for the viewer instead of one per organ."""
    out = []
    for group in sorted({p.group for p in subject.organs}):
        prims = [p for p in subject.organs if p.group == group and p.label not in HIDDEN_LABELS]
        ells = [p for p in prims if hasattr(p, "axes")]
        caps = [p for p in prims if hasattr(p, "radius")]
        ell = None if not ells else (np.array([p.centre for p in ells]), np.array([p.axes for p in ells]),
                                     np.array([matrix_quat(p.rot) for p in ells]),
                                     np.array([p.label for p in ells], np.uint16))
        cap = None if not caps else (np.array([p.a for p in caps]),
                                     np.array([np.linalg.norm(p.b - p.a) for p in caps]),
                                     np.array([p.radius for p in caps]), np.array([z_to(p.b - p.a) for p in caps]),
                                     np.array([p.label for p in caps], np.uint16))
        if ell is not None or cap is not None:
            out.append(OrganBatch(group, ell, cap))
    return out


def organ_classes() -> list[tuple[int, str, tuple[int, int, int, int]]]:
    """(label id, tissue name, colour) of every drawn tissue label (the organs' annotation context)."""
    return [(i, name, ORGAN_RGBA.get(name, (200, 170, 140, 255))) for i, name in LABEL_NAMES.items()
            if i not in HIDDEN_LABELS]


def fan_mesh(geometry, grid: tuple[int, int] = FAN_GRID) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The B-mode image's fan in the probe frame: (vertices (N, 3) [m], triangles (M, 3), texture coordinates
    (N, 2)) such that the scan-line image itself (row = depth, column = scan line) is the texture."""
    h, w = geometry.size
    nr, nc = grid
    rows = np.linspace(-0.5, h - 0.5, nr)
    cols = np.linspace(-0.5, w - 0.5, nc)
    verts = np.array([geometry.point(r, c) for r in rows for c in cols])
    uv = np.array([[(c + 0.5) / w, (r + 0.5) / h] for r in rows for c in cols])
    tris = []
    for i in range(nr - 1):
        for j in range(nc - 1):
            a, b, c, d = i * nc + j, i * nc + j + 1, (i + 1) * nc + j, (i + 1) * nc + j + 1
            tris += [[a, c, b], [b, c, d]]
    return verts, np.asarray(tris, np.uint32), np.clip(uv, 0.0, 1.0)


def fan_outline(geometry, n: int = 24) -> np.ndarray:
    """(K, 3) closed outline of the imaging sector in the probe frame [m] (face arc, far arc, the two edges)."""
    h, w = geometry.size
    cols = np.linspace(-0.5, w - 0.5, n)
    near = [geometry.point(-0.5, c) for c in cols]
    far = [geometry.point(h - 0.5, c) for c in cols[::-1]]
    return np.array([*near, *far, near[0]])


def bmode_texture(bmode: np.ndarray, size_px: int = FAN_TEXTURE_PX) -> np.ndarray:
    """(size, size, 3) uint8 texture of a grey scan-line B-mode image (nearest-neighbour resampling)."""
    img = np.asarray(bmode)
    if img.ndim == 3:
        img = img[..., 0]
    h, w = img.shape
    r = (np.arange(size_px) * h // size_px).clip(0, h - 1)
    c = (np.arange(size_px) * w // size_px).clip(0, w - 1)
    small = img[r][:, c].astype(np.uint8)
    return np.repeat(small[..., None], 3, axis=2)


class FanConverter:
    """``twin.ultrasound.geometry.scan_convert`` (bilinear) with its sampling map computed once per geometry: the
    recorder converts every step's B-mode image to the 2D fan."""

    def __init__(self, geometry, width_px: int = 256):
        row, col, valid, _ = geometry.fan_map(width_px)
        h, w = geometry.size
        self.r0 = np.clip(np.floor(row), 0, h - 2).astype(int)
        self.c0 = np.clip(np.floor(col), 0, w - 2).astype(int)
        self.fr = np.clip(row - self.r0, 0, 1).astype(np.float32)
        self.fc = np.clip(col - self.c0, 0, 1).astype(np.float32)
        self.valid = valid

    def __call__(self, bmode: np.ndarray) -> np.ndarray:
        """(H_fan, W_fan) uint8 fan of a grey (H, W) scan-line image; black outside the sector."""
        img = np.asarray(bmode)
        f = (img[..., 0] if img.ndim == 3 else img).astype(np.float32)
        r0, c0, fr, fc = self.r0, self.c0, self.fr, self.fc
        out = ((1 - fr) * ((1 - fc) * f[r0, c0] + fc * f[r0, c0 + 1])
               + fr * ((1 - fc) * f[r0 + 1, c0] + fc * f[r0 + 1, c0 + 1]))
        return np.where(self.valid, np.clip(np.rint(out), 0, 255), 0).astype(np.uint8)
