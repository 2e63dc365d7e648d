"""Plane quality from the label image: how much of the target's expected section the scan shows, and how far
the imaging plane is from the standard plane.

``frame.labels`` (the structures visible in the image: no uncoupled columns, no acoustic shadow) stands in for
a segmentation network that a real system would run on the B-mode image; the success criterion and the
classical scanners read it, learned policies see only the B-mode image (``observation/ultrasound``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from twin.anatomy.organs import group_offsets
from twin.breathing import Breathing
from twin.probe import DEFAULT_PROBE
from twin.tasks import TASKS
from twin.ultrasound.geometry import ImageGeometry
from twin.ultrasound.simulator import UltrasoundSimulator
from twin.views.breath import breath_offset
from twin.views.planes import (
    WINDOW_FORCE_N,
    check_task,
    plane_error,
    pose_at_force,
    standard_plane,
    target_section_mask,
)

__all__ = ["PlaneQuality", "plane_quality", "expected_section_px", "pose_at_force"]


class PlaneQuality(NamedTuple):
    """Quality of one frame for one task.

    Attributes:
        visible_frac: visible target pixels / the target's section at the standard plane (same image size),
            in [0, 1].
        angle_err_rad: angle between the imaging plane and the standard plane (plane_error).
        offset_err_m: distance of the target landmark from the imaging plane.
        ok: visible_frac and both errors within the task's tolerances (``twin.tasks.Task.view_ok``).
        breath_offset_m: the largest offset over a whole breath at this pose (``breath.breath_offset``; the
            offset itself without breathing).
        ok_breath: ``ok`` with the offset tolerance met through the whole breath — a view that stays acceptable
            while the patient breathes, not only at this instant (the privileged labeller holds on it).
    """

    visible_frac: float
    angle_err_rad: float
    offset_err_m: float
    ok: bool
    breath_offset_m: float = math.nan
    ok_breath: bool = False


def expected_section_px(subject, task_id: int, size: tuple[int, int]) -> int:
    """Pixels of the target's anatomical section (ROI applied) at the standard plane, pressed with 5 N."""
    key = ("expected_section_px", int(task_id), tuple(size))
    if key not in subject.cache:
        plane = standard_plane(subject, task_id)
        sim = UltrasoundSimulator(subject, DEFAULT_PROBE, size, Breathing("none"))
        T = pose_at_force(subject, plane.T_torso_probe, WINDOW_FORCE_N)
        frame = sim.render(T, WINDOW_FORCE_N)
        mask = target_section_mask(frame.anatomy, np.array(plane.target_labels), sim.geometry, T, plane.target_point,
                         plane.tolerance.roi_m)
        subject.cache[key] = max(1, int(np.count_nonzero(mask)))
    return subject.cache[key]


def plane_quality(frame_labels: np.ndarray, subject, task_id: int, T_torso_probe: np.ndarray, t_s: float = 0.0,
                  breathing: Breathing | None = None) -> PlaneQuality:
    """Quality of a frame's label image for ``task_id``.

    Args:
        frame_labels: ``UltrasoundFrame.labels`` of the frame (visible structures), (H, W) uint8.
        subject: the scanned subject.
        task_id: 1–5.
        T_torso_probe: the probe pose the frame was rendered at.
        t_s: time of the frame [s]; with ``breathing`` the target landmark is moved by breathing.
        breathing: the subject's breathing (None: the end-expiration landmark).
    """
    task_id = check_task(task_id)
    plane = standard_plane(subject, task_id)
    labels = np.asarray(frame_labels)
    T = np.asarray(T_torso_probe, float)
    target = plane.target_point
    if breathing is not None:
        target = target + group_offsets(breathing, t_s)[plane.target_group]
    geometry = ImageGeometry(DEFAULT_PROBE, labels.shape)
    seen = target_section_mask(labels, np.array(plane.target_labels), geometry, T, target, plane.tolerance.roi_m)
    visible = min(1.0, np.count_nonzero(seen) / expected_section_px(subject, task_id, labels.shape))
    angle, offset = plane_error(subject, task_id, T, t_s, breathing)
    task = TASKS[task_id]
    ok = task.view_ok(visible, angle, offset)
    worst = breath_offset(subject, task_id, T, breathing) if breathing is not None else offset
    return PlaneQuality(float(visible), float(angle), float(offset), ok, float(worst),
                        ok and task.view_ok(visible, angle, worst))
