"""Probe poses for the contact tests: the brute-force deepest point and poses of every orientation."""

import numpy as np
import pinocchio as pin

from twin.body import skin_pose
from twin.probe import DEFAULT_PROBE


def true_indentation(shape, T):
    """Depth of the deepest face point by brute force over a dense grid of the face (the reference)."""
    th = np.linspace(-DEFAULT_PROBE.half_sector, DEFAULT_PROBE.half_sector, 241)
    pts = np.concatenate([DEFAULT_PROBE.face_points(th, y) for y in np.linspace(-0.01, 0.01, 21)])
    d, _ = shape.signed_distance(pts @ T[:3, :3].T + T[:3, 3])
    return -float(d.min())


def random_touching_poses(shape, n, seed=0, depth_m=0.001):
    """``n`` probe poses of every orientation, each translated along the skin normal until the face's true deepest
    point is ``depth_m`` below the skin (most far beyond any scanning tilt: the search's hard cases)."""
    rng, poses = np.random.default_rng(seed), []
    for _ in range(n):
        R = pin.exp3(rng.normal(size=3) * 2.0)
        T = skin_pose(shape, rng.uniform(-0.1, 0.2), rng.uniform(-0.9, 0.9))
        inward = T[:3, 2].copy()
        T[:3, :3] = R
        T[:3, 3] += (depth_m - true_indentation(shape, T)) * inward
        poses.append(T)
    return poses
