"""The abdominal organs of one subject, from the reference layout, the subject's parameters and its torso.

Reference positions (torso frame of the mean normal subject; umbilicus at x = 0 over the L3/L4 disc, bed top at
z = 0; vertebral levels 35 mm apart: L4 −0.015, L3 0.02, L2 0.055, L1 0.09, T12 0.125 m). Typical adult values:
kidneys 10–12 cm long, 5–6 cm wide, 4 cm thick, the left hilum at L1/L2 and the right kidney 1–2 cm lower, upper
poles tilted medially (~12°) and posteriorly (~15°), hila facing anteromedially (~30°) (Standring, Gray's
Anatomy, 42nd ed.; Emamian et al., AJR 1993, renal size by ultrasound); abdominal aorta 2.0–2.2 cm wide, left
of the midline on the vertebral bodies, bifurcating at L4; IVC right of it, entering the liver's posterior
surface; right hepatic dome at about the 5th intercostal space; liver cranio-caudal span ~15–17 cm in the
mid-clavicular line.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from twin.anatomy.labels import LABELS as L
from twin.anatomy.organs import Ellipsoid, axes_from, tube
from twin.anatomy.params import REF_FLOOR_M, AnatomyParams, Layout

VERTEBRA_X_M = {"L5": -0.050, "L4": -0.015, "L3": 0.020, "L2": 0.055, "L1": 0.090, "T12": 0.125, "T11": 0.160,
                "T10": 0.195, "T9": 0.230, "T8": 0.265}
VERTEBRA_Z_M = 0.075  # centre of the vertebral bodies above the bed (reference subject)
KIDNEY_THICKNESS_M = 0.042
PERIRENAL_FAT_M = 0.012


def _kidney_frame(side: int, p: AnatomyParams) -> np.ndarray:
    """Columns: long axis (to the upper pole), lateral (width) direction, their cross product; side +1 = left."""
    tm, tp, rho = p.kidney_medial_tilt_rad, p.kidney_posterior_tilt_rad, p.kidney_hilum_rotation_rad
    e1 = np.array([1.0, -side * np.tan(tm), -np.tan(tp)])
    lateral = np.array([0.0, side * np.cos(rho), -np.sin(rho)])  # lateral border faces posterolaterally
    return axes_from(e1, lateral)


class _Viscera:
    """The organs being built: primitives in paint order, landmarks and their breathing groups."""

    def __init__(self, lay: Layout):
        self.lay, self.P = lay, lay.point
        self.prims: list = []
        self.marks: dict = {}
        self.groups: dict = {}

    def ell(self, label, centre, axes, rot=None, group="static", name=""):
        """An ellipsoid given in the reference body, mapped into the subject."""
        self.prims.append(Ellipsoid(label, self.P(centre), np.asarray(axes, float), np.eye(3) if rot is None else rot,
                                    group, name))

    def tub(self, label, pts, radius, group="static", name=""):
        """A tube through reference-body points, mapped into the subject."""
        self.prims.extend(tube(label, [self.P(q) for q in pts], radius, group, name))


class _Lobes(NamedTuple):
    """The liver's two lobes in the reference body: centre [m], half axes [m], rotation."""

    right: np.ndarray
    right_axes: np.ndarray
    right_rot: np.ndarray
    left: np.ndarray
    left_axes: np.ndarray
    left_rot: np.ndarray


def build_viscera(p: AnatomyParams, lay: Layout, top_ref_m: float) -> tuple[list, dict, dict]:
    """Organ primitives (paint order), point/vector landmarks and the breathing group of each point landmark.

    Args:
        p: the subject's anatomical parameters.
        lay: reference → subject map.
        top_ref_m: height of the reference cavity's inner anterior wall (bowel gas sits below it).
    """
    v = _Viscera(lay)
    lobes = _thorax_and_diaphragm(v, p)
    _stomach_and_bowel_gas(v, p, top_ref_m)
    _retroperitoneal_muscles(v)
    _spleen_and_pancreas(v, p)
    _liver(v, p, lobes)
    aorta_z = VERTEBRA_Z_M + 0.016 + p.aorta_radius_m + 0.0005
    for side in (1, -1):
        _kidney(v, p, side, aorta_z)
    aorta_pts = _great_vessels(v, p, aorta_z)
    for level, x in VERTEBRA_X_M.items():  # vertebral bodies (discs between them are soft tissue)
        v.ell(L["vertebra"], (x, 0.0, VERTEBRA_Z_M), (0.0125, 0.022, 0.016), name=level)
    _landmarks(v, p, lobes, aorta_pts, aorta_z)
    return v.prims, v.marks, v.groups


def _thorax_and_diaphragm(v: _Viscera, p: AnatomyParams) -> _Lobes:
    """Lung bases and heart above the diaphragm (they follow it: group liver), and the diaphragm over the liver's
    lobes, which are defined here so it can be laid over them before the abdominal organs."""
    for side in (-1, 1):
        v.ell(L["lung"], (0.335, side * 0.08, 0.11), (0.155, 0.085, 0.09), group="liver", name="lung")
    v.ell(L["heart"], (0.29, 0.02, 0.13), (0.075, 0.06, 0.05), group="liver", name="heart")
    k, dx = p.liver_scale, p.liver_dx_m
    right_lobe = np.array([0.140 + dx, -0.062, 0.118])
    right_axes = np.array([0.080, 0.082, 0.080]) * k
    right_rot = axes_from((1, 0, -0.12), (0, 1, 0))
    kl = p.left_lobe_scale
    left_lobe = np.array([0.150 + dx, 0.035, 0.158])
    left_axes = np.array([0.050, 0.078, 0.030]) * kl
    left_rot = axes_from((1, 0, 0), (0, 1, -0.2))
    # diaphragm: a 6 mm muscular shell over the upper half of each lobe (the lower half is taken back by the
    # abdominal cavity), with the lung bases above it
    for centre, axes, rot in ((right_lobe, right_axes, right_rot), (left_lobe, left_axes, left_rot)):
        v.ell(L["muscle"], centre, axes + 0.006, rot, "liver", "diaphragm")
    for centre, axes, rot in ((right_lobe, right_axes, right_rot), (left_lobe, left_axes, left_rot)):
        v.ell(L["soft_tissue"], centre - 0.45 * axes[0] * rot[:, 0], axes + np.array([0.0, 0.012, 0.012]), rot,
              "liver", "below_diaphragm")
    return _Lobes(right_lobe, right_axes, right_rot, left_lobe, left_axes, left_rot)


def _stomach_and_bowel_gas(v: _Viscera, p: AnatomyParams, top_ref_m: float) -> None:
    """The stomach with its gas bubble, and eight bowel-gas pockets under the anterior wall (seeded)."""
    v.ell(L["stomach"], (0.125, 0.068, 0.14), (0.055, 0.042, 0.035), name="stomach")
    v.ell(L["bowel_gas"], (0.13, 0.068, 0.163), (0.03, 0.025, 0.009), name="stomach_gas")
    rng = np.random.default_rng([p.gas_seed, 31])
    n_gas = 0
    while n_gas < 8:
        x, y = rng.uniform(-0.22, 0.02), rng.uniform(-0.11, 0.11)
        if abs(y - p.aorta_dy_m) < 0.045 and x > -0.09:
            continue  # keep the epigastric aortic window clear (sonographers displace gas there by pressing)
        z = top_ref_m - rng.uniform(0.012, 0.04)
        v.ell(L["bowel_gas"], (x, y, z),
              (rng.uniform(0.01, 0.02), rng.uniform(0.008, 0.015), rng.uniform(0.004, 0.007)), name="bowel_gas")
        n_gas += 1


def _retroperitoneal_muscles(v: _Viscera) -> None:
    """Paraspinal muscles and the psoas on each side."""
    for side in (-1, 1):
        v.tub(L["muscle"], [(0.26, side * 0.036, 0.036), (-0.16, side * 0.036, 0.036)], 0.022, name="paraspinal")
        v.tub(L["psoas"], [(0.125, side * 0.030, 0.076), (0.04, side * 0.042, 0.076)], 0.012, name="psoas")
        v.tub(L["psoas"], [(0.04, side * 0.042, 0.076), (-0.10, side * 0.060, 0.082)], 0.019, name="psoas")


def _spleen_and_pancreas(v: _Viscera, p: AnatomyParams) -> None:
    """The spleen (it follows the diaphragm) and the pancreas's head, body and tail."""
    s = p.spleen_scale
    v.ell(L["spleen"], (0.168, 0.098, 0.082), (0.058 * s, 0.028 * s, 0.043 * s),
          axes_from((1, 0.35, -0.3), (0, 0.6, 0.8)), group="liver", name="spleen")
    v.ell(L["pancreas"], (0.080, -0.020, 0.131), (0.020, 0.022, 0.014), name="pancreas")
    v.ell(L["pancreas"], (0.095, 0.022, 0.129), (0.014, 0.036, 0.011), axes_from((0.2, 1, -0.1), (1, 0, 0)),
          name="pancreas")
    v.ell(L["pancreas"], (0.118, 0.070, 0.112), (0.014, 0.030, 0.010), axes_from((0.4, 1, -0.5), (1, 0, 0)),
          name="pancreas")


def _liver(v: _Viscera, p: AnatomyParams, lobes: _Lobes) -> None:
    """The liver (right lobe dome under the right hemidiaphragm, left lobe across to the subxiphoid region), the
    gallbladder, and the portal and hepatic veins."""
    k, dx = p.liver_scale, p.liver_dx_m
    v.ell(L["liver"], lobes.right, lobes.right_axes, lobes.right_rot, group="liver", name="liver_right_lobe")
    v.ell(L["liver"], (0.075 + dx, -0.088, 0.130), np.array([0.048, 0.050, 0.048]) * k, group="liver", name="liver")
    v.ell(L["liver"], (0.150 + dx, -0.012, 0.132), np.array([0.052, 0.050, 0.048]) * k, group="liver", name="liver")
    v.ell(L["liver"], lobes.left, lobes.left_axes, lobes.left_rot, group="liver", name="liver_left_lobe")
    v.ell(L["gallbladder"], (0.070 + dx, -0.055, 0.150), (0.038, 0.014, 0.015), axes_from((1, 0.2, -0.4), (0, 1, 0)),
          group="liver", name="gallbladder")
    hv = (0.205 + dx, -0.020, 0.126)  # hepatic vein confluence at the IVC
    pv = (0.118 + dx, -0.035, 0.123)  # portal bifurcation in the porta hepatis
    v.tub(L["portal_vein"], [(0.085, -0.005, 0.118), pv], 0.0065, "liver", "portal_vein")
    v.tub(L["portal_vein"], [pv, (0.135 + dx, -0.085, 0.120)], 0.0045, "liver", "portal_vein")
    v.tub(L["portal_vein"], [pv, (0.140 + dx, 0.005, 0.142), (0.150 + dx, 0.040, 0.152)], 0.0045, "liver",
          "portal_vein")
    v.tub(L["portal_vein"], [(0.085, -0.005, 0.118), (0.095, 0.050, 0.108), (0.140, 0.090, 0.090)], 0.004,
          name="splenic_vein")
    for end in ((0.140 + dx, -0.110, 0.110), (0.130 + dx, -0.040, 0.160), (0.160 + dx, 0.030, 0.165)):
        v.tub(L["hepatic_vein"], [hv, end], 0.0048, "liver", "hepatic_vein")


def _kidney(v: _Viscera, p: AnatomyParams, side: int, aorta_z: float) -> None:
    """One kidney (side +1 left, −1 right) with its perirenal fat, renal sinus (opening medially: the hilum),
    renal vein and artery, and its landmarks."""
    P, lay = v.P, v.lay
    if side == 1:
        name, centre0, shift, length = "left", (0.078, 0.072, 0.066), p.kidney_left_m, p.kidney_length_m[0]
    else:
        name, centre0, shift, length = "right", (0.062, -0.072, 0.066), p.kidney_right_m, p.kidney_length_m[1]
    c_ref = np.asarray(centre0) + np.asarray(shift)
    frame = _kidney_frame(side, p)
    rot = np.stack([lay.vector(frame[:, i]) for i in range(3)], axis=1)
    rot = axes_from(rot[:, 0], rot[:, 1])
    c = P(c_ref)
    half = np.array([length / 2, p.kidney_width_m / 2, KIDNEY_THICKNESS_M / 2])
    v.prims.append(Ellipsoid(L["perirenal_fat"], c, half + PERIRENAL_FAT_M, rot, "kidney", f"{name}_perirenal_fat"))
    v.prims.append(Ellipsoid(L[f"{name}_kidney"], c, half, rot, "kidney", f"{name}_kidney"))
    medial = -rot[:, 1]
    sinus_c = c + medial * 0.45 * half[1]
    v.prims.append(Ellipsoid(L[f"{name}_renal_sinus"], sinus_c, half * np.array([0.62, 0.55, 0.5]), rot, "kidney",
                             f"{name}_renal_sinus"))
    hilum = c + medial * half[1]
    out = hilum + medial * 0.012
    ivc = P((c_ref[0], -0.024, 0.101))
    if side == 1:  # left renal vein passes in front of the aorta, under the SMA, to the IVC
        front = P((c_ref[0], p.aorta_dy_m, aorta_z + p.aorta_radius_m + 0.004))
        vein = [sinus_c, out, front, ivc]
        artery = [P((c_ref[0] + 0.004, p.aorta_dy_m + 0.008, aorta_z - 0.002)), out - np.array([0, 0, 0.005]),
                  sinus_c]
    else:  # right renal artery runs behind the IVC
        vein = [sinus_c, out, ivc]
        artery = [P((c_ref[0] + 0.004, p.aorta_dy_m - 0.006, aorta_z - 0.004)), P((c_ref[0], -0.03, 0.088)),
                  out - np.array([0, 0, 0.004]), sinus_c]
    v.prims.extend(tube(L["renal_vessel"], vein, 0.0045, "kidney", f"{name}_renal_vein"))
    v.prims.extend(tube(L["renal_vessel"], artery, 0.0028, "kidney", f"{name}_renal_artery"))
    v.marks[f"{name}_kidney_centre"], v.groups[f"{name}_kidney_centre"] = c, "kidney"
    v.marks[f"{name}_hilum"], v.groups[f"{name}_hilum"] = hilum, "kidney"
    v.marks[f"{name}_kidney_axis"] = rot[:, 0].copy()
    v.marks[f"{name}_kidney_lateral"] = rot[:, 1].copy()
    v.marks[f"{name}_kidney_half_axes"] = half


def _great_vessels(v: _Viscera, p: AnatomyParams, aorta_z: float) -> list:
    """The IVC, the aorta with its iliac, superior mesenteric and coeliac branches; returns the aorta's points."""
    dy, r, dx = p.aorta_dy_m, p.aorta_radius_m, p.liver_dx_m
    aorta_pts = [(-0.015, dy, aorta_z - 0.002), (0.05, dy, aorta_z), (0.13, 0.6 * dy, aorta_z - 0.002),
                 (0.22, 0.3 * dy, aorta_z - 0.008)]
    v.tub(L["ivc"], [(-0.010, -0.020, 0.098), (0.060, -0.022, 0.101), (0.120, -0.024, 0.106)], p.ivc_radius_m,
          name="ivc")
    v.tub(L["ivc"], [(0.120, -0.024, 0.106), (0.175 + dx, -0.022, 0.118), (0.215 + dx, -0.018, 0.128)],
          p.ivc_radius_m, "liver", "ivc")
    v.tub(L["aorta"], aorta_pts[:2], 0.92 * r, name="aorta")
    v.tub(L["aorta"], aorta_pts[1:], r, name="aorta")
    for side in (-1, 1):
        v.tub(L["artery"], [aorta_pts[0], (-0.12, dy + side * 0.05, 0.090)], 0.0055, name="iliac_artery")
    v.tub(L["artery"], [(0.105, dy, aorta_z + 0.006), (0.095, dy, aorta_z + 0.019), (0.060, dy, aorta_z + 0.024),
                        (0.000, dy + 0.005, aorta_z + 0.026)], 0.0035, name="superior_mesenteric_artery")
    v.tub(L["artery"], [(0.122, dy, aorta_z + 0.006), (0.128, dy, aorta_z + 0.022)], 0.0035, name="coeliac_trunk")
    return aorta_pts


def _landmarks(v: _Viscera, p: AnatomyParams, lobes: _Lobes, aorta_pts: list, aorta_z: float) -> None:
    """The planes' landmarks: reference-body definitions mapped into the subject."""
    P, dy, r = v.P, p.aorta_dy_m, p.aorta_radius_m
    a0, a1 = P(aorta_pts[1]), P(aorta_pts[2])
    v.marks["aorta_axis"] = (a1 - a0) / np.linalg.norm(a1 - a0)
    v.marks["aorta_target"] = P((0.085, 0.8 * dy, aorta_z - 0.001))  # proximal abdominal aorta, coeliac–renal
    v.marks["aorta_radius"] = np.array([r])
    v.groups["aorta_target"] = "static"
    v.marks["liver_dome"] = P(lobes.right + (lobes.right_axes[0] - 0.008) * lobes.right_rot[:, 0])
    v.groups["liver_dome"] = "liver"
    v.marks["left_lobe"] = P(lobes.left + np.array([0.0, -0.02, 0.0]))
    v.groups["left_lobe"] = "liver"
    v.marks["floor_z"] = np.array([REF_FLOOR_M])
