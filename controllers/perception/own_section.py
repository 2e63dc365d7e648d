"""The learned task-5 share of the subject's *own* kidney section: the segmented section's area over the area it has.

The learned share (``segmenter.ImageQuality.share``) divides the segmented kidney's pixels round the hilum by the
*atlas* subject's expected section in pixels, capped at 1. The oracle divides by the subject's own. On still views of
70 validation (subject, body type) pairs the subject's own section was 0.82-1.52 times the atlas's in pixels
(``scripts/task5_own_section_design.py``), and two things make it so:

* **depth**: the image is a sector (rows: depth, columns: scan lines at fixed angles), so a pixel at radius ``r`` from
  the convex array's centre covers ``r·dr·dθ`` of the plane: the same kidney lying deeper covers fewer pixels. The
  atlas's section lies at its own depth, the subject's elsewhere (the atlas/subject radius ratio 0.81-1.18 there);
* **the cut**: in this twin the kidney's width varies by 6 % (1 SD) and its thickness not at all, but the standard
  plane passes the hilum or 6 mm to either side of it, whichever view is best (``twin.views.planes``): where it
  passes the hilum (23 of the 70 pairs) the section (ROI applied) has 1.26-1.37 times the atlas's area, where it lies
  6 mm off (47 pairs, and every atlas's) 0.86-1.16 times.

The first is seen in the image; the second is not (which cut the twin calls standard is its own choice). So the own
share counts the segmented section's *area* in the plane (each pixel its ``r·dr·dθ``, the section's depth as
segmented) and divides it by ``OWN_SECTION_SCALE`` times the atlas section's area: the kidney's physical section
placed where this subject's kidney is seen, whatever the atlas's depth. Only the segmentation, the estimated probe
pose and the atlas (a prior) are read.
"""

from __future__ import annotations

import numpy as np

from controllers.perception.classes import task_classes
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry
from twin.views.planes import target_labels, target_section_mask

# the subject's section area / the atlas's: 0.86-1.16 where the twin's standard plane lies 6 mm off the hilum (as every
# atlas's), 1.26-1.37 where it passes the hilum, on the 70 validation pairs. Of the 832 near-plane views there (offset
# <= 8 mm, angle <= 10 deg) 1.1 over-counts 47 and under-counts 58 against the oracle's 0.6 (the atlas share 69 and 55;
# 1.0: 78 and 51, 1.2: 28 and 86): the scale that balances them (scripts/task5_own_section_design.py,
# docs/results/validation-task5-learned-v4/)
OWN_SECTION_SCALE = 1.1


def pixel_areas(geometry: ImageGeometry) -> np.ndarray:
    """(H, W) [m²]: the area of the imaging plane each pixel of a sector image covers, ``r·dr·dθ`` (``r`` from the
    convex array's centre of curvature)."""
    depths, angles = geometry.depths, geometry.angles
    dr = float(geometry.probe.depth_m) / len(depths)
    dtheta = float(geometry.probe.sector_rad) / len(angles)
    r = geometry.probe.radius_m + depths
    return np.repeat((r * dr * dtheta)[:, None], len(angles), axis=1)


def section_area_m2(mask: np.ndarray, geometry: ImageGeometry) -> float:
    """The plane area [m²] the ``True`` pixels of ``mask`` (an image of ``geometry``) cover."""
    return float(pixel_areas(geometry)[np.asarray(mask, bool)].sum())


def atlas_section_area_m2(task_id: int, T_atlas: np.ndarray, size: tuple[int, int] = (128, 128)) -> float:
    """The atlas subject's target section area [m²] at its standard plane, pressed with the window force, ROI applied:
    the section ``twin.views.quality.expected_section_px`` counts, as an area (cached on the atlas subject)."""
    from controllers.perception.segmenter import atlas_for
    from twin.breathing import Breathing
    from twin.ultrasound.simulator import UltrasoundSimulator
    from twin.views.planes import WINDOW_FORCE_N, pose_at_force

    plane, subject = atlas_for(task_id, T_atlas)
    key = ("atlas_section_area_m2", int(task_id), tuple(size))
    if key not in subject.cache:
        sim = UltrasoundSimulator(subject, DEFAULT_PROBE, size, Breathing("none"))
        T = pose_at_force(subject, plane.T_torso_probe, WINDOW_FORCE_N)
        frame = sim.render(T, WINDOW_FORCE_N)
        mask = target_section_mask(frame.anatomy, np.array(plane.target_labels), sim.geometry, T, plane.target_point,
                                   plane.tolerance.roi_m)
        subject.cache[key] = max(section_area_m2(mask, sim.geometry), 1e-9)
    return subject.cache[key]


def own_share(classes: np.ndarray, task_id: int, T_atlas: np.ndarray, T_torso_probe: np.ndarray,
              centre: np.ndarray | None = None, scale: float = OWN_SECTION_SCALE) -> float:
    """The share of the subject's own section a segmented frame shows: the segmented target's area within the task's
    ROI round ``centre`` (default the atlas landmark; estimated registration) over ``scale`` times the atlas section's
    area (``atlas_section_area_m2``), at most 1."""
    from controllers.perception.segmenter import atlas_for

    plane, _ = atlas_for(task_id, T_atlas)
    point = plane.target_point if centre is None else np.asarray(centre, float)
    geometry = ImageGeometry(DEFAULT_PROBE, tuple(np.shape(classes)))
    seen = target_section_mask(classes, np.array(task_classes(target_labels(task_id))), geometry,
                               np.asarray(T_torso_probe, float), point, plane.tolerance.roi_m)
    area = section_area_m2(seen, geometry)
    return min(1.0, area / (float(scale) * atlas_section_area_m2(task_id, T_atlas, tuple(np.shape(classes)))))
