"""Acoustic coupling of each array element to the skin, from the probe face's penetration into the same skin
the contact physics presses (``TorsoShape.signed_distance`` of the face points).

Model, per scan line j (element strip of the face at arc angle θ_j, across the 20 mm elevation):

* The strip's gap d_j is the smallest signed distance of its points (centre and both elevation edges) to the
  skin; gel bridges gaps up to ``GEL_GAP_M`` = 1.5 mm.
* Under load the soft wall wraps the convex face over a contact patch centred on the deepest point. Its
  half-width is Hertz's line contact of a cylinder (radius R, length L = the elevation) on an elastic
  half-space, a = √(4 F R / (π L E*)), E* = E/(1 − ν²), E the wall's Young's modulus (subject, 12–30 kPa),
  ν = 0.45; beyond a the face lifts off as (u² − a²)/2R, so gel keeps coupling out to u = √(a² + 2 R g).
  With the normal subject (E = 20 kPa) the patch covers 40 % of the sector at 1 N, ~95 % at 6 N, all of it
  beyond ~7 N: coupling improves with force and saturates.
* A global transmission factor q(F) = q₀ + (1 − q₀)(1 − e^(−F/F_q)) (q₀ = 0.25 with gel alone, F_q = 1.5 N)
  stands for the air pockets and skin roughness that pressure squeezes out.

An element is coupled when its coupling c_j ≥ ½; uncoupled scan lines are black.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.body import TorsoShape
from twin.probe import ConvexProbe

GEL_GAP_M = 0.0015
POISSON = 0.45
EDGE_M = 0.002  # width of the coupling roll-off at the patch edge (arc length)
Q0 = 0.25
FORCE_Q_N = 1.5


@dataclass
class Coupling:
    """Coupling of one frame.

    Attributes:
        c: (W,) coupling of each scan line in [0, 1].
        gap_m: (W,) smallest signed distance of each element strip to the skin [m] (negative = pressed in).
        indentation_m: depth of the deepest face point below the skin [m] (negative: lifted off).
        force_n: contact force used for the patch [N].
        patch_half_width_m: Hertz half-width a [m].
        quality: q(F), the global intensity transmission.
    """

    c: np.ndarray
    gap_m: np.ndarray
    indentation_m: float
    force_n: float
    patch_half_width_m: float
    quality: float

    @property
    def coupled(self) -> np.ndarray:
        """(W,) bool: scan lines that image."""
        return self.c >= 0.5

    @property
    def fraction(self) -> float:
        """Fraction of coupled scan lines."""
        return float(np.mean(self.coupled))


def hertz_half_width(force_n: float, probe: ConvexProbe, modulus_pa: float) -> float:
    """Half-width [m] of the contact patch of the face (cylinder) pressed with ``force_n`` into the wall."""
    if force_n <= 0.0:
        return 0.0
    e_star = modulus_pa / (1.0 - POISSON ** 2)
    return math.sqrt(4.0 * force_n * probe.radius_m / (math.pi * probe.width_m * e_star))


def element_coupling(angles: np.ndarray, probe: ConvexProbe, R_torso_probe: np.ndarray, p_torso_probe: np.ndarray,
                     shape: TorsoShape, wall_lift_m: float, modulus_pa: float, force_n: float | None,
                     tissue=None) -> Coupling:
    """Coupling of the scan lines at ``angles`` for a probe pose in the torso frame.

    Args:
        angles: (W,) arc angles of the scan lines [rad].
        R_torso_probe, p_torso_probe: probe_tip pose in the torso frame.
        wall_lift_m: breathing lift of the anterior wall (the contact physics uses the same).
        modulus_pa: the wall's Young's modulus.
        force_n: measured contact force; None derives it from the indentation with ``tissue`` (TissueContact).
    """
    d, _ = shape.signed_distance(face_local(angles, probe) @ R_torso_probe.T + p_torso_probe, wall_lift_m)
    return coupling_from_gap(d.reshape(3, len(angles)).min(axis=0), angles, probe, modulus_pa, force_n, tissue)


def face_local(angles: np.ndarray, probe: ConvexProbe) -> np.ndarray:
    """(3W, 3) the face's points at ``angles`` on its two edges and its centre line, in the probe frame."""
    half = 0.5 * probe.width_m
    return np.concatenate([probe.face_points(angles, y) for y in (-half, 0.0, half)])


def coupling_from_gap(gap: np.ndarray, angles: np.ndarray, probe: ConvexProbe, modulus_pa: float,
                      force_n: float | None, tissue=None) -> Coupling:
    """:func:`element_coupling` from each line's gap to the skin (its face points' least signed distance) [m]."""
    deepest = int(np.argmin(gap))
    indentation = -float(gap[deepest])
    if force_n is None:
        force_n = tissue.elastic_force(indentation) if tissue is not None else 0.0
    force_n = max(0.0, float(force_n))
    c = np.clip((GEL_GAP_M - gap) / 0.0005, 0.0, 1.0)
    a = 0.0
    if indentation > -GEL_GAP_M:
        a = hertz_half_width(force_n, probe, modulus_pa)
        u = probe.radius_m * (angles - angles[deepest])
        reach = math.sqrt(a * a + 2.0 * probe.radius_m * GEL_GAP_M)
        c = np.maximum(c, np.clip((reach - np.abs(u)) / EDGE_M + 0.5, 0.0, 1.0))
    else:
        c[:] = 0.0
    q = Q0 + (1.0 - Q0) * (1.0 - math.exp(-force_n / FORCE_Q_N))
    return Coupling(c, gap, indentation, force_n, a, q)
