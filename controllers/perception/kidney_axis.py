"""How far the imaging plane is tilted off the kidney's transverse plane, from the segmented frames of a sweep.

Task 5's standard plane is the kidney's transverse plane: its normal is the kidney's long axis (``twin.views.planes``),
and the criterion rejects a view more than 10° from it. The learned scanner starts from the atlas plane (the
population-mean subject's axis) and its compass search keeps the plane's tilt within 3° of that (``survey.
SURVEY_LIMITS``), so a subject whose axis lies 10° from the atlas's is never imaged within the criterion (validation
subject 194 as obese: 9.8° between the axes, the search ending at 11.7°).

A sonographer sees the tilt in a sweep: sliding a plane perpendicular to the kidney's axis through the kidney keeps the
section where it is on the screen; a tilted plane's section drifts across the screen as the sweep goes, in the direction
of the tilt. For an ellipsoid the centres of parallel sections lie on a line through its centre (in direction ``A n``
for the plane normal ``n`` and the ellipsoid's quadric ``A``), nearly the long axis when the plane is nearly
transverse, so the section centre's drift per metre of elevation is about ``tan(tilt)`` (less by the minor/long axis
ratio squared, 0.2-0.3 here). The drift across the image (along the array) is spoilt by the ribs' shadows, which take
whole scan lines out of the section; the drift in depth (along the beam) is not, since a shadow removes a scan line
whole: the section's depth centre tracks the kidney's axis within 1-2 mm on still sweeps where its lateral centre
swings by ±8 mm (validation subjects, ``scripts/task5_tilt_still.py``). So the estimate is the depth part only: the
slope of the segmented section's centroid depth against the plane's elevation over a sweep, less the same slope on the
atlas subject's own sweep (``atlas_depth_slope``: the part of the slope the twin's image makes at zero tilt, from the
sector's geometry, the far wall beyond the image's depth on obese subjects and the shadows), read as the plane's tilt
about the array (the search's ``fan``). Only the segmentation and the (estimated) probe poses are read.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.perception.hilum import KIDNEY_CLASS, VESSEL_CLASS, _dilate, pixel_points
from twin.probe import DEFAULT_PROBE
from twin.ultrasound.geometry import ImageGeometry

MIN_SECTION_PX = 60  # frames with fewer segmented kidney pixels than this are left out (the sweep's ends, the poles)
MIN_FRAMES = 6  # fewer frames with a full section: no estimate
# a frame counts where its section has at least this share of the sweep's largest: a shadow that hides part of the
# section moves its centre (the section is an ellipse turned in the plane, the shadow takes scan lines from one side),
# by up to 4 mm in depth on the normal atlas's window, where the full sections track the kidney's axis within 0.5 mm
FULL_SECTION = 0.6
MIN_SPREAD_M = 0.015  # the frames' elevations must span this much: no estimate from a sweep's one end
# tilt=bound: frames whose section reaches the image's last rows are left out: the obese kidney lies at 13-15 cm in the
# 16 cm image, its far wall cut there or fading, and the section's apparent centre then drifts with the probe's depth
# (the skin's slope over the sweep), not the tilt (10 obese: +9.8° read against +2.4°; 176 obese +4.3° against -3.8°)
DEPTH_LIMIT_ROWS = 4
SWEEP_M = np.arange(-0.03, 0.0301, 0.003)  # the atlas subject's calibration sweep (as roi_calibration's)
_SLOPES: dict = {}


def section_mask(classes: np.ndarray) -> np.ndarray:
    """The segmented kidney with its sinus and the vessels inside it (vessel pixels within 3 px of the kidney's): the
    whole section, so the vessels' pixels at the hilum do not move its centre."""
    classes = np.asarray(classes)
    kidney = classes == KIDNEY_CLASS
    return kidney | ((classes == VESSEL_CLASS) & _dilate(kidney, 3))


def section_centre(classes: np.ndarray, T_torso_probe: np.ndarray) -> np.ndarray | None:
    """The segmented section's area-weighted centre (torso frame, m; each pixel its ``r·dr·dθ``), None under
    ``MIN_SECTION_PX`` pixels."""
    from controllers.perception.own_section import pixel_areas

    mask = section_mask(classes)
    if np.count_nonzero(mask) < MIN_SECTION_PX:
        return None
    geometry = ImageGeometry(DEFAULT_PROBE, tuple(np.shape(classes)))
    rows, cols = np.nonzero(mask)
    weights = pixel_areas(geometry)[rows, cols]
    points = pixel_points(geometry, rows, cols, T_torso_probe)
    return (points * weights[:, None]).sum(axis=0) / weights.sum()


def depth_slope(frames: list, T_reference: np.ndarray, far_wall_inside: bool = False) -> float | None:
    """The slope of the section centre's depth (along ``T_reference``'s beam, its z axis) against its elevation (along
    ``T_reference``'s plane normal, its y axis) over a sweep's segmented frames ``[(classes, T_torso_probe), ...]``
    (least squares), the frames whose section has at least ``FULL_SECTION`` of the largest's pixels; None where fewer
    than ``MIN_FRAMES`` frames count or they span under ``MIN_SPREAD_M``. ``far_wall_inside``: the frames whose
    section reaches the image's last ``DEPTH_LIMIT_ROWS`` rows are left out first (``tilt=bound``)."""
    if far_wall_inside:
        frames = [(cls, T) for cls, T in frames if not reaches_depth_limit(cls)]
    R = np.asarray(T_reference, float)[:3, :3]
    sizes = [int(np.count_nonzero(section_mask(cls))) for cls, _ in frames]
    least = max(MIN_SECTION_PX, FULL_SECTION * max(sizes, default=0))
    centres = [section_centre(cls, T) for (cls, T), size in zip(frames, sizes) if size >= least]
    centres = [c for c in centres if c is not None]
    if len(centres) < MIN_FRAMES:
        return None
    local = np.asarray(centres) @ R  # (elevation y, depth z) in the reference probe's axes
    y, z = local[:, 1], local[:, 2]
    if float(y.max() - y.min()) < MIN_SPREAD_M:
        return None
    return float(np.polyfit(y, z, 1)[0])


def reaches_depth_limit(classes: np.ndarray) -> bool:
    """Whether the segmented section reaches the image's last ``DEPTH_LIMIT_ROWS`` rows (its far wall cut by the
    image's depth, or lost in the far field's speckle there)."""
    return bool(section_mask(classes)[-DEPTH_LIMIT_ROWS:].any())


def fan_tilt(slope: float, atlas_slope: float) -> float:
    """The plane's estimated tilt about the array [rad] from a sweep's ``depth_slope`` less the atlas's: positive where
    the plane's normal is turned towards the beam from the kidney's axis (the search's ``fan``: rotating the plane by
    minus this brings it perpendicular)."""
    return -math.atan(slope - atlas_slope)


def atlas_depth_slope(task_id: int, T_window: np.ndarray, T_atlas: np.ndarray, segmenter, sweep_m: float,
                      far_wall_inside: bool = False) -> float | None:
    """``depth_slope`` on the atlas subject's own still sweep of the window ``T_window`` (the atlas plane or one the
    survey turned it to, at contact onset on the atlas's skin), ±``sweep_m`` 3 mm apart, 5 N: the slope the image makes
    with the plane perpendicular to the atlas kidney's axis. Cached per (task, atlas, window, range, filter); 0 where
    the sweep gives none (None with ``far_wall_inside``: the calibration is then missing, not zero)."""
    from controllers.base import local_pose
    from controllers.perception.segmenter import atlas_for
    from twin.breathing import Breathing
    from twin.spec import DEFAULT_US_SIZE
    from twin.ultrasound.simulator import UltrasoundSimulator
    from twin.views.planes import WINDOW_FORCE_N, contact_onset, pose_at_force

    key = (int(task_id), np.round(np.asarray(T_atlas, float), 6).tobytes(),
           np.round(np.asarray(T_window, float), 6).tobytes(), round(sweep_m, 4), bool(far_wall_inside))
    if key not in _SLOPES:
        _, subject = atlas_for(int(task_id), T_atlas)
        sim = UltrasoundSimulator(subject, DEFAULT_PROBE, DEFAULT_US_SIZE, Breathing("none"))
        frames = []
        for dy in SWEEP_M[np.abs(SWEEP_M) <= sweep_m + 1e-9]:
            T = np.asarray(T_window, float) @ local_pose(dy=float(dy))
            T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
            T = pose_at_force(subject, T, WINDOW_FORCE_N)
            frames.append((segmenter.segment(sim.render(T, WINDOW_FORCE_N).bmode), T))
        slope = depth_slope(frames, T_window, far_wall_inside)
        _SLOPES[key] = (None if far_wall_inside else 0.0) if slope is None else slope
    return _SLOPES[key]
