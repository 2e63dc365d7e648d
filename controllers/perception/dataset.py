"""Frames for the segmentation: B-mode images and class images at the poses the scanners visit.

For each subject and task, probe poses are drawn around the subject's own standard plane and around the atlas
plane of its body type (where a classical scanner lands and searches), as perturbations in the search's five
parameters (``controllers.scanners.search``: elevation slide, fan, yaw, slide along the array, rock), put on the
skin (contact onset) and pressed with a force of 2–9 N; a share ``off_plane`` of them is drawn over the search's
full range (the frames a sweep and a failed candidate show), a share ``light`` pressed with 0.3–2 N (partly
coupled). The frame's time is drawn over a breathing cycle. Deterministic from (subject, task, seed).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.base import local_pose
from controllers.perception.classes import to_classes
from twin.anatomy import make_subject
from twin.breathing import Breathing
from twin.ultrasound import UltrasoundSimulator
from twin.views import atlas_plane, standard_plane
from twin.views.planes import contact_onset, pose_at_force

NEAR = np.array([0.012, math.radians(8.0), math.radians(10.0), 0.02, math.radians(8.0)])  # (sy, fan, yaw, sx, rock)
FAR = np.array([0.03, math.radians(25.0), math.radians(30.0), 0.04, math.radians(25.0)])  # the search's MAX_OFFSET


def sample_poses(subject, task_id: int, n: int, rng: np.random.Generator, off_plane: float = 0.2,
                 light: float = 0.1) -> list[tuple[np.ndarray, float]]:
    """``n`` (T_torso_probe pressed, force [N]) pairs around the subject's and the atlas plane of a task."""
    planes = (standard_plane(subject, task_id).T_torso_probe, atlas_plane(task_id, subject.body_type).T_torso_probe)
    out = []
    for _ in range(n):
        base = planes[int(rng.random() < 0.5)]
        span = FAR if rng.random() < off_plane else NEAR
        sy, fan, yaw, sx, rock = rng.uniform(-span, span)
        T = base @ local_pose(dx=sx, dy=sy, yaw=yaw, fan=fan, rock=rock)
        T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
        force = float(rng.uniform(0.3, 2.0) if rng.random() < light else rng.uniform(2.0, 9.0))
        out.append((pose_at_force(subject, T, force), force))
    return out


def render_frames(subject_id: int, task_id: int, n: int, seed: int = 0, size: tuple[int, int] = (128, 128),
                  body_type: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(B-mode (n, H, W) uint8, classes (n, H, W) uint8) of ``n`` frames of one subject and task."""
    subject = make_subject(int(subject_id), body_type)
    rng = np.random.default_rng([int(seed), int(subject_id), int(task_id), 0x5E6])
    sim = UltrasoundSimulator(subject, size=size, breathing=Breathing("normal", phase_rad=float(rng.uniform(0, 6.28))))
    bmode = np.zeros((n, *size), np.uint8)
    classes = np.zeros((n, *size), np.uint8)
    for k, (T, force) in enumerate(sample_poses(subject, task_id, n, rng)):
        frame = sim.render(T, force, t_s=float(rng.uniform(0.0, 1.0 / sim.breathing.rate_hz)))
        bmode[k], classes[k] = frame.bmode, to_classes(frame.labels)
    return bmode, classes


def build(subject_ids, per_task: int, seed: int = 0, tasks=(1, 2, 3, 4, 5), size=(128, 128),
          log=None) -> dict[str, np.ndarray]:
    """Frames of every subject and task: ``bmode``, ``classes``, ``subject``, ``task`` arrays."""
    parts = {"bmode": [], "classes": [], "subject": [], "task": []}
    for s in subject_ids:
        for t in tasks:
            b, c = render_frames(s, t, per_task, seed, size)
            parts["bmode"].append(b)
            parts["classes"].append(c)
            parts["subject"].append(np.full(per_task, s, np.int16))
            parts["task"].append(np.full(per_task, t, np.int8))
            if log:
                log(f"rendered subject {s} task {t}: {per_task} frames")
    return {k: np.concatenate(v) for k, v in parts.items()}
