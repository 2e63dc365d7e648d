"""Fixtures for the physics tests: bare subjects of each body type (no anatomy needed)."""

from types import SimpleNamespace

import numpy as np
import pytest

from twin.body import BODY_SHAPES
from twin.contact import TISSUE_BY_BODY


def bare_subject(body_type: str = "normal") -> SimpleNamespace:
    """A subject with only what the physics reads: the skin shape and the tissue law."""
    return SimpleNamespace(id=0, body_type=body_type, shape=BODY_SHAPES[body_type], tissue=TISSUE_BY_BODY[body_type])


def skin_pose(shape, x: float, angle: float, tilt: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """T_torso_probe with the probe tip on the skin at (x, angle), z into the body, x along the body axis."""
    p, n = shape.surface_point(x, angle)
    z = -n
    xa = np.array([1.0, 0.0, 0.0]) - z * z[0]
    xa /= np.linalg.norm(xa)
    R = np.stack([xa, np.cross(z, xa), z], axis=1)
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    c, s = np.cos(tilt), np.sin(tilt)
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    T = np.eye(4)
    T[:3, :3] = R @ Rz @ Ry
    T[:3, 3] = p
    return T


@pytest.fixture(scope="module")
def world():
    from twin.world import ScannerWorld

    w = ScannerWorld()
    yield w
    w.close()
