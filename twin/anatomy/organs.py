"""Analytic organ geometry in the torso frame: ellipsoids and capsules with a tissue label, painted in order.

The anatomy is a list of primitives in *paint order*: where two overlap, the later one wins (so an organ can be
carved by a later one, e.g. the renal sinus inside the kidney, a vessel inside the liver). The abdominal and
chest wall (skin, subcutaneous fat, muscle) are not primitives: they are layers defined by the depth below the
one analytic skin (``TorsoShape.signed_distance``) and are painted after every primitive except those flagged
``after_wall`` (ribs, cartilage, sternum, which lie inside the wall). Everything inside the wall that no
primitive covers is ``soft_tissue`` (bowel and mesentery).

Breathing: every primitive belongs to a motion group. ``liver`` (liver, its vessels, gallbladder, the lung bases
and spleen that follow the diaphragm) moves cranio-caudally by ``Breathing.displacement_m("liver")``,
``kidney`` (kidneys, sinus, perirenal fat, renal vessels) by the kidney excursion; ``static`` does not move.
The anterior wall lift is applied to the skin itself (``wall_lift_m``), as the contact physics does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.anatomy.labels import LABELS
from twin.body import TorsoShape
from twin.breathing import Breathing

GROUPS = ("static", "liver", "kidney")


def axes_from(long_axis: np.ndarray, second: np.ndarray) -> np.ndarray:
    """Rotation whose columns are ``long_axis`` and ``second`` (orthogonalised) and their cross product."""
    e1 = np.asarray(long_axis, float) / np.linalg.norm(long_axis)
    e2 = np.asarray(second, float) - float(np.dot(second, e1)) * e1
    e2 /= np.linalg.norm(e2)
    return np.stack([e1, e2, np.cross(e1, e2)], axis=1)


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """Solid ellipsoid {p : |diag(1/axes) rot^T (p − centre)| ≤ 1}.

    Attributes:
        label: tissue label id.
        centre: (3,) centre in the torso frame [m].
        axes: (3,) semi-axes [m] along the columns of ``rot``.
        rot: (3, 3) rotation, columns = the ellipsoid's axes in the torso frame.
        group: breathing motion group.
        name: anatomical name (for inspection and landmarks).
        after_wall: painted after the wall layers.
    """

    label: int
    centre: np.ndarray
    axes: np.ndarray
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    group: str = "static"
    name: str = ""
    after_wall: bool = False

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask of (N, 3) torso points inside."""
        q = (np.asarray(points) - self.centre) @ self.rot / self.axes
        return np.einsum("ij,ij->i", q, q) <= 1.0


@dataclass(frozen=True, eq=False)
class Capsule:
    """Solid capsule: points within ``radius`` of the segment a–b (torso frame, metres)."""

    label: int
    a: np.ndarray
    b: np.ndarray
    radius: float
    group: str = "static"
    name: str = ""
    after_wall: bool = False

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask of (N, 3) torso points inside."""
        p = np.asarray(points)
        ab = self.b - self.a
        t = np.clip((p - self.a) @ ab / float(ab @ ab), 0.0, 1.0)
        d = p - (self.a + t[:, None] * ab)
        return np.einsum("ij,ij->i", d, d) <= self.radius ** 2


def tube(label: int, points, radius: float, group: str = "static", name: str = "",
         after_wall: bool = False) -> list[Capsule]:
    """A polyline tube as a chain of capsules."""
    pts = [np.asarray(p, float) for p in points]
    return [Capsule(label, pts[i], pts[i + 1], radius, group, name, after_wall) for i in range(len(pts) - 1)]


@dataclass
class Anatomy:
    """One subject's internal anatomy.

    Attributes:
        shape: the skin (the same object the contact physics uses).
        primitives: organs in paint order.
        skin_m, fat_m, muscle_m: wall layer thicknesses below the skin [m].
        landmarks: named points and unit vectors in the torso frame at end-expiration (plane construction).
        landmark_groups: breathing group of each point landmark.
        costal_margin: (K, 2) polyline of (cross-section angle [rad], x [m]) of the right costal margin (the left
            is its mirror, angle → −angle).
    """

    shape: TorsoShape
    primitives: list
    skin_m: float
    fat_m: float
    muscle_m: float
    landmarks: dict = field(default_factory=dict)
    landmark_groups: dict = field(default_factory=dict)
    costal_margin: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    @property
    def wall_m(self) -> float:
        """Total thickness of skin, fat and muscle [m]."""
        return self.skin_m + self.fat_m + self.muscle_m

    def costal_margin_x(self, angle_rad: float) -> float:
        """Cranio-caudal position [m] of the costal margin at cross-section angle |angle| (either side)."""
        cm = self.costal_margin
        return float(np.interp(abs(angle_rad), cm[:, 0], cm[:, 1]))

    def landmark(self, name: str, breathing: Breathing | None = None, t_s: float = 0.0) -> np.ndarray:
        """A point landmark moved by breathing at time ``t_s``; raises KeyError listing the valid names."""
        if name not in self.landmarks:
            raise KeyError(f"unknown landmark {name!r}; valid: {', '.join(sorted(self.landmarks))}")
        p = np.asarray(self.landmarks[name], float)
        group = self.landmark_groups.get(name)
        if group is None or breathing is None:
            return p.copy()
        return p + group_offsets(breathing, t_s)[group]

    def labels_at(self, points: np.ndarray, breathing: Breathing | None = None, t_s: float = 0.0) -> np.ndarray:
        """Tissue label (uint8) of each of the (N, 3) torso points, with breathing at ``t_s``."""
        p = np.atleast_2d(np.asarray(points, float))
        off = group_offsets(breathing, t_s) if breathing is not None else {g: np.zeros(3) for g in GROUPS}
        wall = breathing.displacement_m("wall", t_s) if breathing is not None else 0.0
        labels = np.full(len(p), LABELS["soft_tissue"], dtype=np.uint8)
        late = []
        for prim in self.primitives:
            if prim.after_wall:
                late.append(prim)
                continue
            labels[prim.contains(p - off[prim.group])] = prim.label
        d, _ = self.shape.signed_distance(p, wall)
        depth = -np.atleast_1d(d)
        labels[depth < self.wall_m] = LABELS["muscle"]
        labels[depth < self.skin_m + self.fat_m] = LABELS["fat"]
        labels[depth < self.skin_m] = LABELS["skin"]
        for prim in late:
            labels[prim.contains(p - off[prim.group])] = prim.label
        labels[(depth <= 0.0) | (p[:, 2] < 0.0)] = LABELS["none"]
        return labels


def group_offsets(breathing: Breathing | None, t_s: float) -> dict[str, np.ndarray]:
    """Translation [m] of each motion group at time t (inspiration moves organs caudally, −x)."""
    if breathing is None:
        return {g: np.zeros(3) for g in GROUPS}
    return {"static": np.zeros(3),
            "liver": np.array([-breathing.displacement_m("liver", t_s), 0.0, 0.0]),
            "kidney": np.array([-breathing.displacement_m("kidney", t_s), 0.0, 0.0])}
