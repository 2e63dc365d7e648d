"""Where the renal hilum is, from the segmented B-mode frames of a sweep: the learned task-5 scanner's landmark.

The oracle's task-5 quality counts the kidney's pixels within 3 cm of the *subject's own* hilum (moved by the
breath); the learned quality had only the *atlas* hilum, placed through the estimated registration. On the paper
protocol's subject 102 the two lie 18 mm apart (11 mm in elevation, 14 mm in depth), so the 3 cm ROI round the
atlas hilum cut the subject's kidney section in half and the learned score peaked where the plane passed the
atlas hilum, not the subject's: on the window where the oracle's view is acceptable (elevation +6 to +18 mm) the
learned share fell from 0.58 to 0.28 (``docs/control.md``, "Realistic perception").

A sonographer finds the hilum on the screen: where the renal vessels enter the kidney's sinus. The sweeps of the
search (``controllers.scanners.search``) pass the imaging plane through it, so every frame of a sweep that shows
segmented vessel pixels next to segmented kidney pixels marks points of the hilum; their median (torso frame,
in the estimated registration) is the landmark the learned quality centres its ROI on. Vessel pixels away from
the kidney (the renal vein's course to the IVC) do not count, and neither do points more than ``SEARCH_RADIUS_M``
from the atlas hilum (a false positive elsewhere). Only the segmentation and the estimated probe pose are read.
"""

from __future__ import annotations

import numpy as np

from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry

KIDNEY_CLASS, VESSEL_CLASS = 3, 4  # controllers.perception.classes.CLASSES
ADJACENT_PX = 2  # a vessel pixel within this many pixels (8-neighbourhood steps) of the kidney's is at the hilum
SEARCH_RADIUS_M = 0.04  # hilum points farther than this from the atlas hilum are ignored (subjects: 5-18 mm apart)
MIN_POINTS = 20  # fewer hilum pixels over the sweeps than this: no estimate (the atlas hilum stays)
# task 5's standard plane passes the hilum slid 0 or ±6 mm along the kidney's axis, whichever view the twin's window
# shows best (twin.views.planes, _kidney_candidates); on training subjects 0-9 ±6 mm on 9 of 10
SIDE_SLIDE_M = 0.006


def _dilate(mask: np.ndarray, steps: int) -> np.ndarray:
    """Binary dilation by ``steps`` 8-neighbourhood steps (numpy shifts; no scipy)."""
    out = mask.copy()
    for _ in range(steps):
        grown = out.copy()
        grown[1:, :] |= out[:-1, :]
        grown[:-1, :] |= out[1:, :]
        grown[:, 1:] |= out[:, :-1]
        grown[:, :-1] |= out[:, 1:]
        grown[1:, 1:] |= out[:-1, :-1]
        grown[:-1, :-1] |= out[1:, 1:]
        grown[1:, :-1] |= out[:-1, 1:]
        grown[:-1, 1:] |= out[1:, :-1]
        out = grown
    return out


def hilum_pixels(classes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the segmented vessel pixels within ``ADJACENT_PX`` of both segmented kidney pixels and the
    background: where the vessels leave the kidney's contour."""
    classes = np.asarray(classes)
    vessels = classes == VESSEL_CLASS
    if not vessels.any():
        return np.zeros(0, int), np.zeros(0, int)
    # at the kidney's contour: next to kidney pixels and to the surrounding tissue (not the vessels in the sinus)
    near = vessels & _dilate(classes == KIDNEY_CLASS, ADJACENT_PX) & _dilate(classes == 0, ADJACENT_PX)
    return np.nonzero(near)


def pixel_points(geometry: ImageGeometry, rows: np.ndarray, cols: np.ndarray,
                 T_torso_probe: np.ndarray) -> np.ndarray:
    """(N, 3) torso-frame points [m] of image pixels of a frame taken at ``T_torso_probe``."""
    radius = geometry.probe.radius_m
    r = radius + geometry.depths[rows]
    th = geometry.angles[cols]
    local = np.stack([r * np.sin(th), np.zeros_like(th), r * np.cos(th) - radius], axis=1)
    T = np.asarray(T_torso_probe, float)
    return local @ T[:3, :3].T + T[:3, 3]


class HilumEstimate:
    """The hilum's torso-frame position from the hilum pixels of the frames added so far.

    Args:
        atlas_hilum: the atlas landmark (torso frame) [m]; points beyond ``SEARCH_RADIUS_M`` of it are ignored.
    """

    def __init__(self, atlas_hilum: np.ndarray):
        self.atlas_hilum = np.asarray(atlas_hilum, float)
        self._points: list[np.ndarray] = []
        self.n_points = 0

    def add(self, classes: np.ndarray, T_torso_probe: np.ndarray) -> int:
        """Add one segmented frame's hilum pixels (a frame of the default probe taken at ``T_torso_probe``,
        estimated registration); returns how many counted."""
        rows, cols = hilum_pixels(classes)
        if rows.size == 0:
            return 0
        pts = pixel_points(ImageGeometry(DEFAULT_PROBE, tuple(np.shape(classes))), rows, cols, T_torso_probe)
        pts = pts[np.linalg.norm(pts - self.atlas_hilum, axis=1) <= SEARCH_RADIUS_M]
        if len(pts):
            self._points.append(pts)
            self.n_points += len(pts)
        return len(pts)

    def point(self) -> np.ndarray | None:
        """The per-axis median of the hilum points, or None with fewer than ``MIN_POINTS``."""
        if self.n_points < MIN_POINTS:
            return None
        return np.median(np.concatenate(self._points), axis=0)


def plane_distance(T_torso_probe: np.ndarray, point: np.ndarray) -> float:
    """Distance [m] of a torso-frame point from the imaging plane of a probe at ``T_torso_probe`` (its normal is
    the probe's y axis): the criterion's offset term, taken to the located hilum instead of the subject's own."""
    T = np.asarray(T_torso_probe, float)
    return abs(float(T[:3, 1] @ (np.asarray(point, float) - T[:3, 3])))


def side_points(point: np.ndarray, normal: np.ndarray, slide_m: float = SIDE_SLIDE_M) -> tuple[np.ndarray, np.ndarray]:
    """The two points ``slide_m`` [m] either side of a located hilum along ``normal`` (the atlas plane's, nearly the
    kidney's axis; made unit here), the minus side first: where the standard plane's target can lie."""
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    p = np.asarray(point, float)
    return p - slide_m * n, p + slide_m * n
