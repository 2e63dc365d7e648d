"""Task 5's tilt correction of the learned scanner (``tilt=``): after the survey, turn the chosen window's plane
perpendicular to the kidney's axis as the sweep showed it (controllers.perception.kidney_axis).

The compass search keeps the plane's tilt within 3° of the window's (``survey.SURVEY_LIMITS``), so the window's own
tilt, the atlas kidney's, is what the view inherits. With ``tilt=depth`` the scanner estimates, from the chosen
window's sweep, how far the plane is turned about the array off the subject's kidney (``kidney_axis.fan_tilt``), and
where that is at least ``MIN_TILT_RAD`` it rotates the window about the array axis through the section's centre (at
the chosen elevation, so the view stays on the kidney) by minus the estimate, at most ``MAX_TILT_RAD``; the search then
starts there with its usual bounds about the new plane. ``off`` (the default) leaves the window as it was.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.scanners.base import local_pose

TILTS = ("off", "depth")
DEFAULT_TILT = "off"
MIN_TILT_RAD = math.radians(2.0)  # smaller estimates are left alone (the estimate's spread on still sweeps: 1-4°)
MAX_TILT_RAD = math.radians(12.0)  # the largest turn made (axes differ from the atlas's by up to 12.4° on 300 pairs)


def check_tilt(tilt: str | None, perception: str) -> str:
    """``tilt`` (default ``DEFAULT_TILT``) if one of ``TILTS`` (``depth`` with ``perception="learned"`` only), else a
    ValueError naming them."""
    tilt = DEFAULT_TILT if tilt is None else tilt
    if tilt not in TILTS or (tilt != "off" and perception != "learned"):
        raise ValueError(f"tilt must be one of {', '.join(TILTS)} (depth with perception=learned only), got {tilt!r} "
                         f"with perception={perception!r}")
    return tilt


def turned_window(T_window: np.ndarray, offset_m: float, frames: list, fan_rad: float) -> np.ndarray:
    """The window ``T_window`` moved ``offset_m`` in elevation and turned by ``-fan_rad`` about its array axis through
    the segmented section's mean centre over the sweep's ``frames`` (its depth along the beam; 0 where none)."""
    from controllers.perception.kidney_axis import section_centre

    T1 = np.asarray(T_window, float) @ local_pose(dy=float(offset_m))
    centres = [c for c in (section_centre(cls, T) for cls, T in frames) if c is not None]
    depth = float(np.mean([(np.linalg.inv(T1) @ np.append(c, 1.0))[2] for c in centres])) if centres else 0.0
    pivot = local_pose(dz=depth)
    return T1 @ pivot @ local_pose(fan=-float(fan_rad)) @ np.linalg.inv(pivot)


def corrected_window(task_id: int, T_window: np.ndarray, T_atlas: np.ndarray, offset_m: float, frames: list,
                     sweep_m: float, segmenter) -> tuple[np.ndarray | None, float]:
    """(the turned window, or None where the estimate is missing or under ``MIN_TILT_RAD``; the estimate [rad], NaN
    where missing) from the chosen window's sweep ``frames`` (±``sweep_m``; estimated probe poses)."""
    from controllers.perception.kidney_axis import atlas_depth_slope, depth_slope, fan_tilt

    slope = depth_slope(frames, T_window)
    if slope is None:
        return None, math.nan
    fan = fan_tilt(slope, atlas_depth_slope(task_id, T_window, T_atlas, segmenter, sweep_m))
    if abs(fan) < MIN_TILT_RAD:
        return None, fan
    return turned_window(T_window, offset_m, frames, float(np.clip(fan, -MAX_TILT_RAD, MAX_TILT_RAD))), fan
