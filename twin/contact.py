"""Compliant probe–tissue contact: a smooth, monotonic, damped force law on the probe's indentation of the skin.

Why not PyBullet's contact: its default contact is rigid (a 3 mm press gives ~300 N) and its per-contact-point
stiffness makes the force jump whenever the contact manifold changes. Here the probe–patient collision pair is
disabled and this model applies the tissue force as an external force every physics tick.

Model
-----
Indentation δ [m] is the depth of the probe face's deepest point below the skin: along the curved array, the
face's support point along the inward skin normal; across the flat 20 mm elevation, the vertex of the parabola
through the two edges and the centre line (exact for a locally quadric skin); up to three passes, re-evaluating the
normal. Where those passes leave the arc's sector (the probe tilted past its half sector, or turned away from the
skin) or do not settle, a scan of the whole arc decides (``ContactModel._arc_scan``; docs/twin.md, "The contact
chatter"). The normal force is an
exponential (Fung-type) elastic law with Hunt–Crossley damping:

    F_el(δ) = A (exp(B δ) − 1),           stiffness dF/dδ = B (A + F_el), rising with depth
    F_n     = max(0, F_el(δ) (1 + c δ̇)),   δ̇ the indentation rate [m/s]

The friction of gel-coated skin is regularised Coulomb, F_t = −μ F_n tanh(|v_t| / v_s) v̂_t, with μ = 0.08
(ultrasound-gel lubricated skin, μ ≈ 0.05–0.1: Gerhardt et al., "Friction of human skin against a probe",
and Sivamani et al., Skin Res Technol 2003, skin friction falls several-fold when lubricated).

Parameters per body type come from docs/design.md, "Tissue and contact": an abdominal-wall modulus of 20–50 kPa gives,
for the probe's flat-punch footprint, 1.0–2.6 N/mm near 5 N (5 N ≈ 2–5 mm, 10 N ≈ 4–10 mm), stiffening with depth; fat
is softer and thicker in obese subjects. With the defaults below 5 N is reached at 2.8 / 2.9 / 6.4 mm (slim / normal /
obese) with stiffness 2.6 / 2.4 / 1.4 N/mm there.

Simplifications (say so when you cite the twin): the force depends on the deepest indentation only — the growth
of contact area with depth is folded into the exponential law, and tilting the probe at constant deepest
indentation does not change the force; the tissue has no memory beyond the damping (no viscoelastic relaxation);
the skin is a smooth analytic surface (twin/body.py), so ribs and organs do not change the local stiffness; only the
face touches the skin (the housing and holder do not), which matters only past about 65° of tilt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import atan2, cos, sin

import numpy as np

from twin.body import TorsoShape, distance_function
from twin.probe import ConvexProbe


# The deepest-point search's fallback where its passes leave the arc's sector or do not settle (ContactModel.deepest_point)
ARC_SCAN_POINTS = 9  # 9.1° apart on the 73° sector: 8 mm of arc at the 50 mm radius
GOLDEN_STEPS = 12  # the bracket of two grid steps shrinks to 0.006 of itself: 0.1° (0.1 mm of arc)
# a normal still moving this much after the third pass (1e-4 settles): scanning at the flank leaves at most 6e-4
# (hybrid, task 5, subjects 101 and 102; docs/twin.md "The contact chatter")
UNSETTLED_STEP = 1e-3
_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass(frozen=True)
class TissueContact:
    """Parameters of the contact law.

    Attributes:
        scale_n: A [N] of F_el = A (exp(B δ) − 1).
        rate_per_m: B [1/m].
        damping_s_per_m: Hunt–Crossley c [s/m].
        friction: Coulomb coefficient μ of gel-coated skin.
        slip_speed_m_s: v_s, the regularisation speed of friction [m/s].
    """

    scale_n: float = 4.7
    rate_per_m: float = 250.0
    damping_s_per_m: float = 15.0
    friction: float = 0.08
    slip_speed_m_s: float = 0.002

    def elastic_force(self, indentation_m: float) -> float:
        """F_el(δ) [N]; zero for δ ≤ 0."""
        if indentation_m <= 0.0:
            return 0.0
        return self.scale_n * math.expm1(self.rate_per_m * indentation_m)

    def stiffness(self, indentation_m: float) -> float:
        """dF_el/dδ [N/m]."""
        return self.rate_per_m * (self.scale_n + self.elastic_force(indentation_m))

    def indentation_for(self, force_n: float) -> float:
        """Inverse of the elastic law: δ [m] at which F_el = force_n."""
        return math.log1p(max(force_n, 0.0) / self.scale_n) / self.rate_per_m


TISSUE_BY_BODY: dict[str, TissueContact] = {
    "slim": TissueContact(scale_n=4.5, rate_per_m=270.0),
    "normal": TissueContact(scale_n=4.7, rate_per_m=250.0),
    "obese": TissueContact(scale_n=2.0, rate_per_m=195.0, damping_s_per_m=20.0),
}


@dataclass
class ContactState:
    """One evaluation of the contact (all vectors in the torso frame).

    Attributes:
        in_contact: the face is below the skin.
        indentation_m: δ, depth of the deepest face point.
        normal_force_n: F_n ≥ 0.
        force: total force on the probe (normal + friction) [N], a 3-tuple.
        point: application point on the face [m], a 3-tuple.
        normal: outward skin normal at the contact, a 3-tuple.
    """

    in_contact: bool
    indentation_m: float
    normal_force_n: float
    force: tuple
    point: tuple
    normal: tuple


class ContactModel:
    """Evaluates the tissue force on the probe each physics tick; keeps δ of the last tick for δ̇."""

    def __init__(self, shape: TorsoShape, tissue: TissueContact, probe: ConvexProbe, dt_s: float):
        self.shape, self.tissue, self.probe, self.dt = shape, tissue, probe, dt_s
        self._distance = distance_function(shape) if isinstance(shape, TorsoShape) else shape.distance_at
        self._half_w, self._half_sector, self._radius = 0.5 * probe.width_m, probe.half_sector, probe.radius_m
        self._arc_support = None if type(probe).arc_support is ConvexProbe.arc_support else probe.arc_support
        self._last_indentation = 0.0
        self._normal_hint = None

    def reset(self) -> None:
        """Forget the indentation history."""
        self._last_indentation = 0.0
        self._normal_hint = None

    def deepest_point(self, R_torso_probe, p_torso_probe, wall_lift_m: float = 0.0, normal_hint=None):
        """Return (point, signed distance, outward normal) of the face point deepest into the skin.

        Args:
            R_torso_probe: probe orientation, a 3×3 array or PyBullet's row-major 9-tuple.
            p_torso_probe: probe_tip position in the torso frame [m].
            normal_hint: the skin normal found at the previous tick; passes repeat (up to three) until the
                normal moves by less than 1e-4 — in steady scanning a single pass.

        Within 1 cm of the skin (this tick or the last), where the support direction falls outside the arc's
        sector (the probe tilted more than the half sector from the skin normal, or pointing away from it) or the
        normal still moves by more than ``UNSETTLED_STEP`` after the third pass, the passes can alternate between
        two answers on successive ticks; then :meth:`_arc_scan` searches the whole arc (module docstring).
        """
        R = R_torso_probe if isinstance(R_torso_probe, tuple) else tuple(np.asarray(R_torso_probe, float).reshape(9))
        px, py, pz = p_torso_probe
        if normal_hint is None:
            d, nx, ny, nz = self._distance(px, py, pz, wall_lift_m)
        else:
            nx, ny, nz = normal_hint
        hs, r, arc, across = self._half_sector, self._radius, self._arc_support, self._across
        clamped = converged = False
        for _ in range(3):
            ux, uy, uz = nx, ny, nz
            # along the arc: the support point of the curved face along the inward normal (probe axes: Rᵀ(−n));
            # ConvexProbe.arc_support written out (the same operations)
            dx, dz = -(R[0] * nx + R[3] * ny + R[6] * nz), -(R[2] * nx + R[5] * ny + R[8] * nz)
            if arc is None:
                a = atan2(dx, dz) if (dx or dz) else 0.0
                th = min(hs, max(-hs, a))
                clamped = clamped or th != a
                lx, lz = r * sin(th), r * cos(th) - r
            else:  # a probe model with its own face
                lx, lz = arc(dx, dz)
            q, d, (nx, ny, nz) = across(R, px, py, pz, lx, lz, wall_lift_m)
            step = abs(nx - ux) + abs(ny - uy) + abs(nz - uz)
            if step < 1e-4:
                converged = True
                break
        near = normal_hint is not None or d < 0.01  # the last tick's answer or this one's within 1 cm of the skin
        if arc is None and near and (clamped or (not converged and step > UNSETTLED_STEP)):
            return self._arc_scan(R, px, py, pz, wall_lift_m, (q, d, (nx, ny, nz)))
        return q, d, (nx, ny, nz)

    def _arc_scan(self, R, px, py, pz, wall_lift_m, best):
        """The deepest of ``best`` (the passes' answer) and a scan of the arc: ``ARC_SCAN_POINTS`` angles from end
        to end, then a golden-section search between the best one's neighbours (``GOLDEN_STEPS`` steps)."""
        hs, r, across = self._half_sector, self._radius, self._across

        def at(th):
            return across(R, px, py, pz, r * sin(th), r * cos(th) - r, wall_lift_m)

        step = 2.0 * hs / (ARC_SCAN_POINTS - 1)
        grid, th_grid = None, 0.0
        for k in range(ARC_SCAN_POINTS):
            th = -hs + k * step
            c = at(th)
            if grid is None or c[1] < grid[1]:
                grid, th_grid = c, th
        a, b = max(-hs, th_grid - step), min(hs, th_grid + step)
        t1, t2 = b - _INV_PHI * (b - a), a + _INV_PHI * (b - a)
        f1, f2 = at(t1), at(t2)
        for _ in range(GOLDEN_STEPS):
            if f1[1] < f2[1]:
                b, t2, f2 = t2, t1, f1
                t1 = b - _INV_PHI * (b - a)
                f1 = at(t1)
            else:
                a, t1, f1 = t1, t2, f2
                t2 = a + _INV_PHI * (b - a)
                f2 = at(t2)
        for c in (grid, f1, f2):
            if c[1] < best[1]:
                best = c
        return best

    def _across(self, R, px, py, pz, lx, lz, wall_lift_m):
        """(point, signed distance, normal) of the deepest face point across the flat elevation at the arc point
        (lx, 0, lz) of the probe frame: the vertex of a parabola through the two edges and the centre line."""
        half_w, dist = self._half_w, self._distance
        ex, ey, ez = R[1], R[4], R[7]  # the probe's elevation axis (y) in the torso frame
        cx = R[0] * lx + R[2] * lz + px
        cy = R[3] * lx + R[5] * lz + py
        cz = R[6] * lx + R[8] * lz + pz
        dm = dist(cx - half_w * ex, cy - half_w * ey, cz - half_w * ez, wall_lift_m)[0]
        d0 = dist(cx, cy, cz, wall_lift_m)[0]
        dp = dist(cx + half_w * ex, cy + half_w * ey, cz + half_w * ez, wall_lift_m)[0]
        curv = dp + dm - 2.0 * d0
        if curv > 1e-12:
            y = min(half_w, max(-half_w, -0.5 * half_w * (dp - dm) / curv))
        else:
            y = half_w if dp < dm else -half_w
        qx, qy, qz = cx + y * ex, cy + y * ey, cz + y * ez
        d, nx, ny, nz = dist(qx, qy, qz, wall_lift_m)
        return (qx, qy, qz), d, (nx, ny, nz)

    def evaluate(self, R_torso_probe, p_torso_probe, v_torso_point: np.ndarray | None = None,
                 wall_lift_m: float = 0.0) -> ContactState:
        """Contact of the probe at pose (R, p) in the torso frame; ``v_torso_point`` is the face velocity [m/s]."""
        point, d, n = self.deepest_point(R_torso_probe, p_torso_probe, wall_lift_m, self._normal_hint)
        self._normal_hint = n if d < 0.01 else None
        delta = -d
        rate = (delta - self._last_indentation) / self.dt
        self._last_indentation = max(delta, 0.0)
        if delta <= 0.0:
            return ContactState(False, delta, 0.0, (0.0, 0.0, 0.0), point, n)
        f_el = self.tissue.elastic_force(delta)
        f_n = max(0.0, f_el * (1.0 + self.tissue.damping_s_per_m * rate))
        state = ContactState(True, delta, f_n, (f_n * n[0], f_n * n[1], f_n * n[2]), point, n)
        return state if v_torso_point is None else self.friction(state, v_torso_point)

    def friction(self, state: ContactState, v_torso_point) -> ContactState:
        """Add gel-skin friction for a face point moving at ``v_torso_point`` [m/s] (torso frame)."""
        nx, ny, nz = state.normal
        vx, vy, vz = v_torso_point
        vn = vx * nx + vy * ny + vz * nz
        tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
        speed = math.sqrt(tx * tx + ty * ty + tz * tz)
        if speed > 1e-9:
            t = self.tissue
            k = t.friction * state.normal_force_n * math.tanh(speed / t.slip_speed_m_s) / speed
            fx, fy, fz = state.force
            state.force = (fx - k * tx, fy - k * ty, fz - k * tz)
        return state


def bare_subject(body_type: str = "normal"):
    """A subject with only what the physics reads — the body type's default skin and tissue law — for tests,
    benchmarks and demonstrations that need no anatomy."""
    from types import SimpleNamespace

    from twin.body import shape_for

    if body_type not in TISSUE_BY_BODY:
        raise ValueError(f"unknown body type {body_type!r}; valid: {', '.join(TISSUE_BY_BODY)}")
    return SimpleNamespace(id=0, name=f"bare-{body_type}", body_type=body_type, shape=shape_for(body_type),
                           tissue=TISSUE_BY_BODY[body_type])
