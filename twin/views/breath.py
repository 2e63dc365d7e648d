"""The target landmark through a breath (``twin.breathing``): where it moves, the largest offset of the imaging plane
from it over a whole breath at a pose, and the pose that keeps that offset smallest (the standard plane moved by the
landmark's mean displacement). The success rule's breath-long terms (``twin.views.quality``) and the runner's
``breath_shift`` key (``scenarios.runner.setup``) read them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from twin.anatomy.organs import group_offsets
from twin.breathing import Breathing
from twin.views.planes import check_task, standard_plane


def breath_extremes(breathing: Breathing | None, group: str) -> tuple[np.ndarray, np.ndarray]:
    """The displacement of breathing group ``group`` at end-expiration and at end-inspiration [m] (torso frame):
    every displacement of the breath lies on the segment between the two (the excursion is a scaled direction)."""
    if breathing is None:
        return np.zeros(3), np.zeros(3)
    # the breathing signal is 1 at t = 0 with the phase at pi: the full excursion, whatever the rate
    end_in = group_offsets(dataclasses.replace(breathing, phase_rad=math.pi), 0.0)[group]
    return np.zeros(3), np.asarray(end_in, float)


def breath_offset(subject, task_id: int, T_torso_probe: np.ndarray, breathing: Breathing | None = None) -> float:
    """The largest offset [m] of the target landmark from the probe's imaging plane over a whole breath, at this
    pose: the offset is |n · (target − p)| with the target moving along a segment, so its largest value is at one
    of the segment's ends (end-expiration or end-inspiration)."""
    plane = standard_plane(subject, check_task(task_id))
    T = np.asarray(T_torso_probe, float)
    n, p = T[:3, 1], T[:3, 3]
    return max(abs(float(n @ (plane.target_point + d - p))) for d in breath_extremes(breathing, plane.target_group))


def breath_centre_shift(subject, task_id: int, breathing: Breathing | None = None) -> np.ndarray:
    """The target landmark's mean displacement over a breath [m] (torso frame): the standard plane moved by it is
    the pose whose offset stays smallest through the breath (half the excursion instead of all of it). Constant
    over an episode, so cached on the subject (the runner asks at every step)."""
    key = ("breath_centre_shift", check_task(task_id), breathing)
    if key not in subject.cache:
        a, b = breath_extremes(breathing, standard_plane(subject, task_id).target_group)
        subject.cache[key] = 0.5 * (a + b)
    return subject.cache[key].copy()
