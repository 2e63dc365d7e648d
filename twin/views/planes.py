"""The five standard planes of the paper (docs/design.md, "The five tasks"), computed from each subject's own anatomy.

A standard plane is a target probe pose ``T_torso_probe`` (probe_tip on the skin at contact onset: the deepest
face point touches the undeformed skin, so pressing along the probe axis z by the tissue law's indentation
gives the scanning force), the imaging plane (the probe's x–z plane) being the clinical plane:

1. **Aorta sagittal (long axis)**: the plane contains the proximal abdominal aorta's axis (coeliac to renal
   arteries) and the antero-posterior direction; probe on the epigastrium, cranial on the screen's left.
2. **Subxiphoid transverse**: transverse plane 1–3 cm below the xiphoid tip, tilted 10–25° cranially under the
   costal arch, through the left lobe of the liver; the patient's right on the screen's left.
3. **Right subcostal oblique through the hepatic dome**: probe just below the right costal margin near the
   mid-clavicular line, the array along the margin, the beam aimed cranially at the right hepatic dome.
4. **Left kidney long axis**: the plane contains the left kidney's bipolar axis; the probe on the left flank
   (coronal approach of a supine patient), cranial on the screen's left.
5. **Left kidney transverse through the hilum**: the plane perpendicular to the kidney's long axis through
   the renal hilum, the beam through the kidney towards the hilum from the flank.

Where the definition leaves a free choice (where along the aorta, the cranial tilt, the contact point along the
costal margin, the approach angle around the kidney's axis), the sonographer's choice is modelled: the
candidate with the best acoustic window, i.e. the largest visible section of the target structure in the
simulated label image at 5 N (ribs, bowel gas and lung shadow some candidates). The plane error (``plane_error``)
does not depend on that choice where the clinical definition does not: for task 4 any plane containing the
long axis is a long-axis view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twin.anatomy.labels import LABELS
from twin.anatomy.organs import group_offsets
from twin.anatomy.subjects import mean_subject
from twin.breathing import Breathing
from twin.errors import UnknownNameError
from twin.probe import DEFAULT_PROBE
from twin.spec import BODY_TYPES
from twin.tasks import TASKS, Tolerance
from twin.ultrasound.simulator import UltrasoundSimulator  # the window choice renders label images

WINDOW_FORCE_N = 5.0
WINDOW_IMAGE_SIZE = (64, 64)  # label images of the acoustic-window search
PROBE_BODY_M = 0.15  # probe housing, holder and sensor behind the face, along −z (the arm's wrist is further back)
BED_CLEARANCE_M = 0.02  # the probe and its holder stay this far above the bed top
MAX_UPWARD = 0.1  # largest upward (torso +z) component of the probe axis (about 6 degrees)


@dataclass(frozen=True, eq=False)
class StandardPlane:
    """The standard plane of one task for one subject.

    Attributes:
        task_id: 1–5.
        T_torso_probe: 4x4 target probe_tip pose in the torso frame (contact onset, end-expiration).
        target_structure: organ name (twin.tasks.Task.organ).
        target_labels: label ids counted as the target's section.
        target_point: (3,) landmark the plane passes through (torso frame, end-expiration) [m].
        target_group: its breathing group.
        normal: (3,) imaging-plane normal (probe y axis).
        expected_labels: tissue names the view shows.
        tolerance: acceptance thresholds.
        subject_name: the subject it was computed for.
    """

    task_id: int
    T_torso_probe: np.ndarray
    target_structure: str
    target_labels: tuple
    target_point: np.ndarray
    target_group: str
    normal: np.ndarray
    expected_labels: tuple
    tolerance: Tolerance
    subject_name: str


def frame_from(z_axis, x_hint) -> np.ndarray:
    """Rotation with z along ``z_axis`` and x the part of ``x_hint`` orthogonal to it (y = z × x)."""
    z = np.asarray(z_axis, float) / np.linalg.norm(z_axis)
    x = np.asarray(x_hint, float) - float(np.dot(x_hint, z)) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def skin_crossing(shape, point: np.ndarray, outward: np.ndarray, max_m: float = 0.5) -> np.ndarray:
    """Where the ray from an inner ``point`` along ``outward`` leaves the skin (bisection) [m]."""
    lo, hi = 0.0, max_m
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        d, _ = shape.signed_distance(point + mid * outward)
        lo, hi = (mid, hi) if d < 0 else (lo, mid)
    return point + hi * outward


def contact_onset(shape, R: np.ndarray, p: np.ndarray, probe=DEFAULT_PROBE) -> np.ndarray:
    """Move ``p`` along the probe axis until the deepest face point just touches the skin."""
    th = np.linspace(-probe.half_sector, probe.half_sector, 33)
    local = np.concatenate([probe.face_points(th, y) for y in (-0.5 * probe.width_m, 0.0, 0.5 * probe.width_m)])
    p = np.asarray(p, float).copy()
    for _ in range(8):
        d, n = shape.signed_distance(local @ R.T + p)
        k = int(np.argmin(d))
        cos = max(0.2, float(-(n[k] @ R[:, 2])))
        p = p + (d[k] / cos) * R[:, 2]
        if abs(d[k]) < 1e-6:
            break
    return p


def pose_at_force(subject, T_torso_probe: np.ndarray, force_n: float) -> np.ndarray:
    """The pose pressed along its z axis by the subject's indentation for ``force_n`` (as the world places it)."""
    T = np.array(T_torso_probe, dtype=float)
    T[:3, 3] += subject.tissue.indentation_for(force_n) * T[:3, 2]
    return T


def _pose(R, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _candidates(subject, task_id: int) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Candidate (T_torso_probe, target_point, group) of a task, before the acoustic-window choice."""
    if task_id in (4, 5):
        return _kidney_candidates(subject, task_id)
    return {1: _aorta_candidates, 2: _subxiphoid_candidates, 3: _subcostal_candidates}[task_id](subject)


def _aorta_candidates(subject) -> list:
    """Task 1: the sagittal plane through the aorta's axis, the probe slid along it by up to ±2 cm."""
    anat, shape = subject.anatomy, subject.shape
    down = np.array([0.0, 0.0, -1.0])
    a = anat.landmarks["aorta_axis"]
    target = anat.landmarks["aorta_target"]
    z = down - float(down @ a) * a
    R = frame_from(z, -a)
    out = []
    for shift in (0.0, -0.01, 0.01, -0.02, 0.02):
        c = skin_crossing(shape, target + shift * a, -R[:, 2])
        out.append((_pose(R, contact_onset(shape, R, c)), target, "static"))
    return out


def _subxiphoid_candidates(subject) -> list:
    """Task 2: transverse, 1.5-3.5 cm below the xiphoid tip, tilted 10-25° cranially, aimed at the liver."""
    anat, shape = subject.anatomy, subject.shape
    tip = anat.landmarks["xiphoid_tip_skin"]
    out = []
    for below in (0.015, 0.025, 0.035):
        for tilt_deg in (15.0, 10.0, 20.0, 25.0):
            t = math.radians(tilt_deg)
            R = frame_from((math.sin(t), 0.0, -math.cos(t)), (0.0, 1.0, 0.0))
            c, _ = shape.surface_point(tip[0] - below, 0.0)
            p = contact_onset(shape, R, c)
            target = _beam_midpoint(subject, p, R[:, 2], LABELS["liver"])
            if target is not None:
                out.append((_pose(R, p), target, "liver"))
    return out


def _subcostal_candidates(subject) -> list:
    """Task 3: just below the right costal margin, the array along it, the beam aimed at the hepatic dome."""
    anat, shape = subject.anatomy, subject.shape
    dome = anat.landmarks["liver_dome"]
    out = []
    for phi in (-0.55, -0.45, -0.65, -0.75, -0.35, -0.85):
        for below in (0.012, 0.022, 0.035):
            c, n = shape.surface_point(anat.costal_margin_x(phi) - below, phi)
            z = (dome - c) / np.linalg.norm(dome - c)
            if math.degrees(math.acos(float(np.clip(-(n @ z), -1, 1)))) > 60.0:
                continue  # a probe cannot be tilted further against the skin
            m0, _ = shape.surface_point(anat.costal_margin_x(phi - 0.1) - below, phi - 0.1)
            m1, _ = shape.surface_point(anat.costal_margin_x(phi + 0.1) - below, phi + 0.1)
            along = np.cross(z, n)  # the array flat on the skin, the beam tilted cranially in elevation
            along *= np.sign(float(along @ (m1 - m0)))  # pointing medially along the margin
            R = frame_from(z, along)  # the patient's right on the screen's left
            out.append((_pose(R, contact_onset(shape, R, c)), dome, "liver"))
    return out


def kidney_basis(subject) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(axis e, lateral, back) of the subject's left kidney: an approach at angle ``psi`` about the axis points the
    probe axis along ``-(cos psi lateral + sin psi back)``; positive angles turn it towards posterior."""
    e = subject.anatomy.landmarks["left_kidney_axis"]
    lateral = np.array([0.0, 1.0, 0.0]) - e[1] * e
    lateral /= np.linalg.norm(lateral)
    back = np.cross(e, lateral)
    if back[2] > 0:
        back = -back
    return e, lateral, back


def _kidney_candidates(subject, task_id: int) -> list:
    """Tasks 4 and 5: the left kidney from the flank, long axis (4) or transverse through the hilum (5)."""
    anat, shape = subject.anatomy, subject.shape
    centre = anat.landmarks["left_kidney_centre"]
    hilum = anat.landmarks["left_hilum"]
    e, lateral, back = kidney_basis(subject)
    # task 4: rotate the plane about the long axis (psi), slide the probe along it and rock the beam
    # cranially within the plane (under the ribs); task 5: the approach angle within the transverse plane
    # (intercostal windows), the plane within ±6 mm of the hilum's centre along the axis (the hilum is 2-3 cm)
    if task_id == 4:
        grid = [(slide, psi, rock) for slide in (0.0, -0.015, -0.03) for psi in (0, 10, -10, 20, -20, 30)
                for rock in (0.0, 15.0, 30.0)]
    else:
        grid = [(slide, psi, 0.0) for slide in (0.0, -0.006, 0.006) for psi in range(-40, 60, 4)]
    out = []
    for slide, psi_deg, rock_deg in grid:
        through = centre + slide * e if task_id == 4 else centre + e * float(e @ (hilum - centre) + slide)
        target = centre if task_id == 4 else hilum + slide * e
        psi, rock = math.radians(psi_deg), math.radians(rock_deg)
        v = math.cos(psi) * lateral + math.sin(psi) * back
        z = -math.cos(rock) * v + math.sin(rock) * e  # rocking towards the upper pole keeps the plane
        c = skin_crossing(shape, through, -z)
        R = frame_from(z, -e) if task_id == 4 else frame_from(z, np.cross(e, z))
        T = _pose(R, contact_onset(shape, R, c))
        if clear_of_bed(T):
            out.append((T, target, "kidney"))
    return out


def clear_of_bed(T_torso_probe: np.ndarray) -> bool:
    """Whether a robot can hold the probe there: the probe and its holder (``PROBE_BODY_M`` behind the face)
    stay above the bed top (z = 0), and the probe axis points at most ``MAX_UPWARD`` upwards (a sonographer
    pushes the hand into the mattress for a posterior flank view; the arm's wrist cannot)."""
    tip = T_torso_probe[:3, 3]
    back = tip - PROBE_BODY_M * T_torso_probe[:3, 2]
    return bool(tip[2] >= BED_CLEARANCE_M and back[2] >= BED_CLEARANCE_M and T_torso_probe[2, 2] <= MAX_UPWARD)


def _beam_midpoint(subject, p, z, label, depth_m: float = 0.12) -> np.ndarray | None:
    """Middle of the first run of ``label`` along the probe axis from ``p`` (None if the axis misses it)."""
    s = np.linspace(0.0, depth_m, 241)
    lab = subject.anatomy.labels_at(p[None, :] + s[:, None] * z[None, :])
    idx = np.nonzero(lab == label)[0]
    if idx.size == 0:
        return None
    breaks = np.nonzero(np.diff(idx) > 1)[0]
    last = idx[breaks[0]] if breaks.size else idx[-1]
    return p + 0.5 * (s[idx[0]] + s[last]) * z


def target_labels(task_id: int) -> tuple:
    """Label ids of the target structure of a task (``twin.tasks.Task.target_labels``)."""
    return tuple(LABELS[name] for name in TASKS[task_id].target_labels)


def check_task(task_id) -> int:
    """The task id as an int; raises UnknownNameError listing the valid ids."""
    if int(task_id) not in TASKS:
        raise UnknownNameError("task", str(task_id), [str(t) for t in TASKS])
    return int(task_id)


def window_shares(subject, task_id: int) -> tuple[list, np.ndarray, np.ndarray]:
    """The candidate poses of ``task_id`` with their target section in the label image at ``WINDOW_FORCE_N``:
    (candidates as ``(T_torso_probe, target_point, group)``, visible target pixels, target pixels without the
    shadows and uncoupled lines); memoised on the subject.

    Raises:
        RuntimeError: the task has no candidate pose on this subject.
    """
    task_id = check_task(task_id)
    key = ("window_shares", task_id)
    if key in subject.cache:
        return subject.cache[key]
    sim = UltrasoundSimulator(subject, size=WINDOW_IMAGE_SIZE, breathing=Breathing("none"))
    tol = TASKS[task_id].tolerance
    labels = np.array(target_labels(task_id))
    cands = _candidates(subject, task_id)
    if not cands:
        raise RuntimeError(f"no standard plane for task {task_id} on {subject.name}: no candidate pose")
    seen, section = np.zeros(len(cands)), np.zeros(len(cands))
    for i, (T, target, _) in enumerate(cands):
        frame = sim.render(pose_at_force(subject, T, WINDOW_FORCE_N), WINDOW_FORCE_N)
        seen[i] = np.count_nonzero(target_section_mask(frame.labels, labels, sim.geometry, T, target, tol.roi_m))
        section[i] = np.count_nonzero(target_section_mask(frame.anatomy, labels, sim.geometry, T, target, tol.roi_m))
    subject.cache[key] = (cands, seen, section)
    return subject.cache[key]


def candidate_plane(subject, task_id: int, candidate) -> StandardPlane:
    """The StandardPlane of one ``(T_torso_probe, target_point, group)`` candidate of ``window_shares``."""
    T, target, group = candidate
    task = TASKS[task_id]
    return StandardPlane(task_id, T, task.organ, tuple(int(v) for v in target_labels(task_id)), np.asarray(target),
                         group, T[:3, 1].copy(), task.expected_labels, task.tolerance, subject.name)


def standard_plane(subject, task_id: int) -> StandardPlane:
    """The standard plane of ``task_id`` (1–5) for ``subject`` (memoised on the subject)."""
    task_id = check_task(task_id)
    key = ("standard_plane", task_id)
    if key in subject.cache:
        return subject.cache[key]
    cands, seen, section = window_shares(subject, task_id)
    plane = candidate_plane(subject, task_id, cands[best_window_index(seen, section)])
    subject.cache[key] = plane
    return plane


def best_window_index(seen: np.ndarray, section: np.ndarray) -> int:
    """Index of the standard plane's candidate: the unobstructed share of the section first, its size second;
    earlier (more standard) candidates win ties."""
    score = seen / np.maximum(section, 1.0) + 0.25 * seen / max(float(seen.max()), 1.0)
    return int(np.argmax(score >= score.max() - 0.02))


_PIXEL_POINTS: dict[tuple, np.ndarray] = {}


def _pixel_points(geo) -> np.ndarray:
    """(H, W, 3) probe-frame points of an image's pixels (r sin θ, 0, r cos θ − R), r = R + depth: computed once
    per geometry with the elementwise operations ``target_section_mask`` did on its selected pixels (the same
    values: an elementwise result does not depend on the other elements), so a frame only indexes them."""
    key = (float(geo.probe.radius_m), geo.depths.tobytes(), geo.angles.tobytes())
    pts = _PIXEL_POINTS.get(key)
    if pts is None:
        r = (geo.probe.radius_m + geo.depths)[:, None] + np.zeros(len(geo.angles))[None, :]  # (H, W): exact
        th = np.zeros(len(geo.depths))[:, None] + geo.angles[None, :]
        pts = _PIXEL_POINTS[key] = np.stack([r * np.sin(th), np.zeros_like(th), r * np.cos(th) - geo.probe.radius_m],
                                             axis=-1)
    return pts


def target_section_mask(label_img, labels, geo, T, target, roi_m) -> np.ndarray:
    """Pixels of ``labels`` in ``label_img`` (an image of ``geo``, taken at probe pose ``T``) lying within ``roi_m``
    of the torso point ``target`` (all of them for an infinite ROI)."""
    mask = np.isin(label_img, labels)
    if math.isinf(roi_m) or not mask.any():
        return mask
    flat = np.flatnonzero(mask)  # row-major, the order of np.nonzero
    pts = np.take(_pixel_points(geo).reshape(-1, 3), flat, axis=0)  # (n, 3), C-contiguous as the stack it replaced
    local_target = (np.asarray(target) - T[:3, 3]) @ T[:3, :3]
    near = np.linalg.norm(pts - local_target, axis=1) <= roi_m
    out = np.zeros(mask.size, bool)
    out[flat[near]] = True
    return out.reshape(mask.shape)


def plane_error(subject, task_id: int, T_torso_probe: np.ndarray, t_s: float = 0.0,
                breathing: Breathing | None = None) -> tuple[float, float]:
    """(angle [rad], offset [m]) of the probe's imaging plane from the task's standard plane.

    The angle is between the plane normals (for task 4: between the kidney's long axis and the imaging plane,
    so any plane containing the axis is a long-axis view); the offset is the distance of the target landmark,
    moved by breathing at ``t_s``, from the imaging plane.
    """
    task_id = check_task(task_id)
    plane = standard_plane(subject, task_id)
    T = np.asarray(T_torso_probe, float)
    n = T[:3, 1]
    if task_id == 4:
        e = subject.anatomy.landmarks["left_kidney_axis"]
        angle = math.asin(min(1.0, abs(float(n @ e))))
    else:
        angle = math.acos(min(1.0, abs(float(n @ plane.normal))))
    target = plane.target_point.copy()
    if breathing is not None:
        target = target + group_offsets(breathing, t_s)[plane.target_group]
    return angle, abs(float(n @ (target - T[:3, 3])))


def atlas_plane(task_id: int, body_type: str) -> StandardPlane:
    """The population prior of a classical scanner: the standard plane of the population-mean subject of
    ``body_type`` (not any real subject's plane)."""
    return standard_plane(mean_subject(body_type), task_id)


def atlas_planes(task_id: int) -> dict[str, StandardPlane]:
    """The atlas planes of a task for every body type (``atlas_plane`` of each, memoised on the mean subjects).

    The episode runner computes them before an episode's first policy call: a scanner that recovers its atlas
    from the observed atlas pose (``controllers.perception.segmenter.atlas_for``) compares it with every body
    type's, and the first computation of a plane takes about a second, which inside a timed policy call would
    meet the supervisor's deadline and make an episode depend on what the process ran before it.
    """
    return {body_type: atlas_plane(task_id, body_type) for body_type in BODY_TYPES}
