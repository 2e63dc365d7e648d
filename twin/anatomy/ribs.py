"""Ribs 5–12, costal cartilages, sternum and xiphoid, laid inside the subject's own chest wall.

Each rib is a polyline of (cross-section angle, cranio-caudal x) pairs on the wall, from the back (|angle| 2.3
rad, at its vertebra) to its anterior end, and on to the sternum through its costal cartilage for ribs 5–10; it
sits at a fixed depth below the skin (under the fat and the outer muscle). Reference levels for the mean normal
subject: rib heads at their thoracic vertebrae (35 mm apart), the ribs descending ~15 cm to their anterior ends;
the costal margin runs from the xiphisternal joint (x ≈ 0.20 m) down to the 10th costal cartilage at the
subcostal plane (L3, x ≈ 0.04 m), with an infrasternal angle of about 90°; the xiphoid tip lies 16 cm above the
umbilicus; ribs 11 and 12 are floating and end in the flank (Standring, Gray's Anatomy, 42nd ed., surface
anatomy of the thorax).
"""

from __future__ import annotations

import numpy as np

from twin.anatomy.labels import LABELS as L
from twin.anatomy.organs import Capsule, Ellipsoid
from twin.body import TorsoShape

# rib -> (bony polyline, cartilage polyline) as (|angle| [rad], x [m]) of the reference subject
RIBS = {
    5: ([(2.3, 0.340), (1.6, 0.270), (1.0, 0.235), (0.45, 0.215)], [(0.45, 0.215), (0.2, 0.245), (0.07, 0.255)]),
    6: ([(2.3, 0.310), (1.6, 0.240), (1.0, 0.200), (0.50, 0.175)], [(0.50, 0.175), (0.25, 0.205), (0.07, 0.225)]),
    7: ([(2.3, 0.280), (1.7, 0.215), (1.1, 0.160), (0.62, 0.125)],
        [(0.62, 0.125), (0.40, 0.150), (0.20, 0.180), (0.07, 0.200)]),
    8: ([(2.3, 0.250), (1.7, 0.180), (1.2, 0.125), (0.82, 0.095)], [(0.82, 0.095), (0.62, 0.118)]),
    9: ([(2.3, 0.220), (2.0, 0.180), (1.6, 0.135), (1.3, 0.098), (1.00, 0.068)], [(1.00, 0.068), (0.82, 0.090)]),
    10: ([(2.3, 0.190), (2.0, 0.152), (1.6, 0.105), (1.4, 0.078), (1.17, 0.042)], [(1.17, 0.042), (1.00, 0.062)]),
    11: ([(2.3, 0.160), (2.0, 0.127), (1.75, 0.098), (1.55, 0.078)], []),
    12: ([(2.3, 0.130), (2.05, 0.108), (1.85, 0.094)], []),
}
# lower border of the costal arch (right side angles; the left is the mirror), then the floating rib tips
COSTAL_MARGIN = [(0.0, 0.190), (0.07, 0.195), (0.20, 0.172), (0.40, 0.142), (0.62, 0.110), (0.82, 0.083),
                 (1.00, 0.056), (1.17, 0.036), (1.55, 0.070), (1.85, 0.088), (2.3, 0.125)]
RIB_RADIUS_M = 0.0050
CARTILAGE_RADIUS_M = 0.0050
XIPHOID_TIP_X_M = 0.160
XIPHISTERNAL_X_M = 0.205


def _resample(poly, step_rad: float = 0.12) -> list[tuple[float, float]]:
    """Densify a (angle, x) polyline so its capsules follow the curved wall."""
    out = []
    for (a0, x0), (a1, x1) in zip(poly[:-1], poly[1:]):
        n = max(1, int(np.ceil(abs(a1 - a0) / step_rad)))
        out += [(a0 + (a1 - a0) * i / n, x0 + (x1 - x0) * i / n) for i in range(n)]
    return out + [poly[-1]]


def build_ribcage(shape: TorsoShape, sx: float, dx: float, depth_m: float, fat_m: float, skin_m: float):
    """Ribs, cartilages, sternum and xiphoid (``after_wall`` primitives) and the costal-margin polyline.

    Args:
        shape: the subject's skin.
        sx, dx: cranio-caudal scale and shift of the rib cage.
        depth_m: depth of the rib centre line below the skin [m].
        fat_m, skin_m: subcutaneous fat and skin thickness (the sternum lies under thinner fat) [m].

    Returns:
        (primitives, costal_margin (K, 2) array of (|angle|, x)).
    """
    prims: list = []

    def wall_point(angle: float, x: float, depth: float) -> np.ndarray:
        p, n = shape.surface_point(x * sx + dx, angle)
        return p - depth * n

    for rib, (bone, cartilage) in RIBS.items():
        for side in (-1.0, 1.0):  # −1: patient's right
            for poly, label, radius in ((bone, L["rib"], RIB_RADIUS_M), (cartilage, L["cartilage"], CARTILAGE_RADIUS_M)):
                if not poly:
                    continue
                pts = [wall_point(side * a, x, depth_m) for a, x in _resample(poly)]
                prims += [Capsule(label, pts[i], pts[i + 1], radius, "static", f"rib{rib}", True)
                          for i in range(len(pts) - 1)]
    sternum_depth = skin_m + 0.5 * fat_m + 0.007
    top = wall_point(0.0, 0.355, sternum_depth)
    bottom = wall_point(0.0, XIPHISTERNAL_X_M, sternum_depth)
    centre = 0.5 * (top + bottom)
    e1 = (top - bottom) / np.linalg.norm(top - bottom)
    e2 = np.array([0.0, 1.0, 0.0])
    rot = np.stack([e1, e2, np.cross(e1, e2)], axis=1)
    prims.append(Ellipsoid(L["sternum"], centre, np.array([0.5 * np.linalg.norm(top - bottom), 0.017, 0.0065]), rot,
                           "static", "sternum", True))
    tip = wall_point(0.0, XIPHOID_TIP_X_M, sternum_depth + 0.006)
    prims.append(Capsule(L["sternum"], bottom, tip, 0.0055, "static", "xiphoid", True))
    margin = np.array([(a, x * sx + dx) for a, x in COSTAL_MARGIN])
    return prims, margin
