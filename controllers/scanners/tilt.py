"""Task 5's tilt correction of the learned scanner (``tilt=``): after the survey, turn the chosen window's plane
perpendicular to the kidney's axis as the sweep showed it (controllers.perception.kidney_axis).

The compass search keeps the plane's tilt within 3° of the window's (``survey.SURVEY_LIMITS``), so the window's own
tilt, the atlas kidney's, is what the view inherits. With ``tilt=depth`` the scanner estimates, from the chosen window's
sweep, how far the plane is turned about the array off the subject's kidney (``kidney_axis.fan_tilt``), and where that
is at least ``MIN_TILT_RAD`` it rotates the window about the array axis through the section's centre (at the chosen
elevation, so the view stays on the kidney) by minus the estimate, at most ``MAX_TILT_RAD``; the search then starts
there with its usual bounds about the new plane. ``off`` (the default) leaves the window as it was.

``tilt=bound`` turns nothing: it bounds the compass search's fan and yaw steps on the side that tilts the plane further
from the kidney's axis. The search walks off an acceptable view 8° off the axis onto a fuller one at 11-15° because a
tilted cut shows more kidney (docs/results/task5-tilt/); a bound needs the estimate's sign only, where the turn needed
its size, which the sweep gives at 0.5-0.9 of the truth. Each window the survey swept gives the plane's tilt about its
own array (``kidney_axis.depth_slope`` with the far wall inside the image); the windows image the same plane with beams
40° apart (``survey.orbit``), so two or more give the tilt's two parts in the chosen window (``plane_tilt``): about the
array (fan) and about the beam (yaw), one window the fan part only. Where a part's estimate is at least
``MIN_TILT_RAD``, the search's parameter is kept from the side that tilts further (``bounded_limits``); the other side
keeps the survey's 3°. ``tilt=turn`` bounds the same way and, where the estimate's size (fan and yaw parts together) is
at least ``TURN_MIN_RAD``, first turns the chosen window by minus it about the section's centre (``turned_window``), as
``depth`` does with the fan part: the bound keeps the search from walking back (the estimate runs under the truth, so
the turned plane's rest of the tilt has the estimate's sign). ``tilt=try`` is ``turn`` that tries the turned window:
where the search's first view there scores under ``TURN_KEEP`` of the survey's best bin (the turn led into a shadow:
validation subject 160 as normal, 0.14 visible 4° off the axis, where the window as it was held 0.81 at 7.6°), the
window as it was is taken back, with the search from its best elevation and no bound (the default's search). None of the
three is adopted (docs/results/task5-tilt-bound/: ``bound`` lost on the tilt set, ``turn`` and ``try`` on the stratified
validation layout, ``turn`` gained nothing on a fresh tilt set).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.scanners.base import local_pose

TILTS = ("off", "depth", "bound", "turn", "try")
DEFAULT_TILT = "off"
MIN_TILT_RAD = math.radians(2.0)  # smaller estimates are left alone (the estimate's spread on still sweeps: 1-4°)
MAX_TILT_RAD = math.radians(12.0)  # the largest turn made (axes differ from the atlas's by up to 12.4° on 300 pairs)
# tilt=turn: a smaller estimate only bounds the search: the criterion allows 10°, the search's box 3° about the window,
# and the estimate runs at 0.5-0.9 of the truth, so an estimate under 4° is a plane under about 8° off the axis
TURN_MIN_RAD = math.radians(4.0)
# tilt=try: a turned window whose first view scores under this share of the survey's best bin is given up (a shadow
# takes most of the section, a turn of up to 12° of an unshadowed one changes its share by a few per cent)
TURN_KEEP = 0.5


def check_tilt(tilt: str | None, perception: str) -> str:
    """``tilt`` (default ``DEFAULT_TILT``) if one of ``TILTS`` (all but ``off`` with ``perception="learned"`` only),
    else a ValueError naming them."""
    tilt = DEFAULT_TILT if tilt is None else tilt
    if tilt not in TILTS or (tilt != "off" and perception != "learned"):
        raise ValueError(f"tilt must be one of {', '.join(TILTS)} (all but off with perception=learned only), got "
                         f"{tilt!r} with perception={perception!r}")
    return tilt


def turned_window(T_window: np.ndarray, offset_m: float, frames: list, fan_rad: float,
                  yaw_rad: float = 0.0) -> np.ndarray:
    """The window ``T_window`` moved ``offset_m`` in elevation and turned by ``-fan_rad`` about its array axis (and by
    ``-yaw_rad`` about its beam) through the segmented section's mean centre over the sweep's ``frames`` (its depth
    along the beam; 0 where none)."""
    from controllers.perception.kidney_axis import section_centre

    T1 = np.asarray(T_window, float) @ local_pose(dy=float(offset_m))
    centres = [c for c in (section_centre(cls, T) for cls, T in frames) if c is not None]
    depth = float(np.mean([(np.linalg.inv(T1) @ np.append(c, 1.0))[2] for c in centres])) if centres else 0.0
    pivot = local_pose(dz=depth)
    return T1 @ pivot @ local_pose(yaw=-float(yaw_rad), fan=-float(fan_rad)) @ np.linalg.inv(pivot)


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


def window_tilts(task_id: int, T_atlas: np.ndarray, swept: list, first_sweep_m: float, sweep_m: float,
                 segmenter) -> list[tuple[np.ndarray, float]]:
    """(window, its plane's estimated tilt about its array [rad]) for each window of the survey ``swept`` [(base or
    None for the atlas's, samples, frames), ...] whose sweep gives one (the atlas window swept ±``first_sweep_m``, the
    others ±``sweep_m``; frames reaching the image's depth limit left out, in the atlas's calibration too, and a window
    whose calibration has too few frames left out)."""
    from controllers.perception.kidney_axis import atlas_depth_slope, depth_slope, fan_tilt

    out = []
    for index, (base, _, frames) in enumerate(swept):
        T_window = np.asarray(T_atlas if base is None else base, float)
        slope = depth_slope([f for f in frames if f is not None], T_window, far_wall_inside=True)
        if slope is None:
            continue
        span = first_sweep_m if index == 0 else sweep_m
        atlas = atlas_depth_slope(task_id, T_window, T_atlas, segmenter, span, far_wall_inside=True)
        if atlas is not None:
            out.append((T_window, fan_tilt(slope, atlas)))
    return out


def plane_tilt(T_chosen: np.ndarray, tilts: list[tuple[np.ndarray, float]]) -> tuple[float, float]:
    """(fan, yaw) [rad]: the plane's tilt off the kidney's axis about the chosen window's array and about its beam (the
    search is perpendicular at ``fan = -fan``, ``yaw = -yaw``; NaN where unseen), from the windows' tilts about their
    own arrays (``window_tilts``; the windows share the plane, so each sees the tilt vector's part along its beam):
    least squares over two or more, the chosen window's own fan part alone from one."""
    T_chosen = np.asarray(T_chosen, float)
    x, z = T_chosen[:3, 0], T_chosen[:3, 2]
    A = np.array([[x @ T[:3, 2], z @ T[:3, 2]] for T, _ in tilts]).reshape(-1, 2)
    b = np.array([f for _, f in tilts])
    if len(tilts) >= 2 and np.linalg.matrix_rank(A, tol=0.1) == 2:
        along_x, along_z = np.linalg.lstsq(A, b, rcond=None)[0]
        return float(along_z), float(-along_x)
    own = [f for (T, f), (ax, az) in zip(tilts, A) if az > 0.99]
    return (float(own[0]) if own else math.nan), math.nan


def bounded_limits(limits: np.ndarray, fan: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) bounds of the search parameters (sy, fan, yaw, sx, rock): ``±limits``, with the fan and the yaw kept
    at or below 0 where the plane's estimated tilt in that part is at least ``MIN_TILT_RAD`` (a positive step would tilt
    it further), at or above 0 where it is at most ``-MIN_TILT_RAD``."""
    low, high = -np.asarray(limits, float), np.asarray(limits, float).copy()
    for index, tilt in ((1, fan), (2, yaw)):
        if tilt >= MIN_TILT_RAD:
            high[index] = 0.0
        elif tilt <= -MIN_TILT_RAD:
            low[index] = 0.0
    return low, high


def turn_of(fan: float, yaw: float) -> tuple[float, float] | None:
    """``tilt=turn``'s (fan, yaw) turn [rad] from the estimate's parts (an unseen one, NaN, taken as 0): None where its
    size is under ``TURN_MIN_RAD``, scaled down to ``MAX_TILT_RAD`` where over."""
    fan, yaw = (0.0 if math.isnan(v) else float(v) for v in (fan, yaw))
    size = math.hypot(fan, yaw)
    if size < TURN_MIN_RAD:
        return None
    scale = min(1.0, MAX_TILT_RAD / size)
    return fan * scale, yaw * scale
