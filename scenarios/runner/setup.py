"""Pieces of an episode that are not the loop: start pose, workspace, observation, plane quality.

Start pose (paper Fig. 3(c), eight approach directions 45° apart): around the task's atlas plane (the pose a
protocol knows before it has seen the patient), direction d puts the probe ``START_RADIUS_M`` from the plane's
skin point along cos(d·45°)·x + sin(d·45°)·y of the plane's probe axes, lifted ``START_LIFT_M`` back along the
probe axis, with the plane's orientation — then raised further until the face is ``START_CLEARANCE_M`` clear of
the skin and above the bed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin

from controllers.safety import Workspace
from controllers.scanners import keys as K
from twin import spec
from twin.errors import ForceuError
from twin.probe import DEFAULT_PROBE
from twin.views import plane_quality as view_quality
from twin.views.breath import breath_centre_shift
from twin.views.planes import target_labels
from twin.views.windows import nearest_clear_plane

START_RADIUS_M = 0.05
START_LIFT_M = 0.04
START_CLEARANCE_M = 0.025
BED_CLEARANCE_M = 0.05


class EpisodeSetupError(ForceuError, RuntimeError):
    """An episode cannot start (unreachable start pose, unknown option); the message names the cause."""


def start_pose(shape, T_torso_plane: np.ndarray, direction: int, probe=None) -> np.ndarray:
    """T_torso_probe of the start for approach ``direction`` (0–7) around a plane pose."""
    if direction not in spec.START_DIRECTIONS:
        raise EpisodeSetupError(f"start_direction must be one of {list(spec.START_DIRECTIONS)}, got {direction!r}")
    probe = probe or DEFAULT_PROBE
    R = T_torso_plane[:3, :3]
    phi = math.radians(45.0 * direction)
    p = T_torso_plane[:3, 3] + START_RADIUS_M * (math.cos(phi) * R[:, 0] + math.sin(phi) * R[:, 1]) \
        - START_LIFT_M * R[:, 2]
    face = probe.face_points(np.linspace(-probe.half_sector, probe.half_sector, 9))
    for _ in range(40):
        d, _ = shape.signed_distance(face @ R.T + p)
        if float(np.min(d)) >= START_CLEARANCE_M:
            break
        p = p - 0.005 * R[:, 2]
    if p[2] < BED_CLEARANCE_M:
        p[2] = BED_CLEARANCE_M
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def start_configuration(kin, T_base_probe: np.ndarray, q_seed: np.ndarray, tries: int = 6):
    """A well-conditioned IK solution for a probe pose: of several converged solutions (elbow within ±π), the one
    whose probe Jacobian has the largest smallest singular value (farthest from a wrist or elbow singularity,
    where resolved-rate control is slow and imprecise). Returns the IKResult (``success`` False if none converged).
    """
    best, best_sigma = None, -1.0
    upper = np.array([np.inf, np.inf, np.pi, np.inf, np.inf, np.inf])
    for k in range(tries):
        guess = q_seed if k == 0 else q_seed + np.random.default_rng(k).uniform(-0.8, 0.8, 6)
        result = kin.ik(T_base_probe, "probe_tip", q0=guess, seed=k, upper_limits=upper, lower_limits=-upper)
        if not result.success:
            if best is None:
                best = result
            continue
        sigma = float(np.linalg.svd(kin.jacobian(result.q), compute_uv=False)[-1])
        if sigma > best_sigma:
            best, best_sigma = result, sigma
    return best


def workspace(shape, T_base_torso: np.ndarray):
    """The supervisor's box for the probe: the torso ± 10–15 cm, from 2 cm above the bed to 35 cm over the skin."""
    top = shape.sagittal_diameter_m + 0.35
    lower = np.array([shape.x_min_m - 0.10, -shape.half_width_m - 0.15, 0.02])
    upper = np.array([shape.x_max_m + 0.10, shape.half_width_m + 0.15, top])
    offset = T_base_torso[:3, 3]  # the torso frame has the base's axes (a translation)
    return Workspace(lower + offset, upper + offset)


def state_vector(q: np.ndarray, T_base_probe: np.ndarray) -> np.ndarray:
    """``observation/state``: 6 joints [rad], probe_tip position [m] and rotation vector [rad] in base_link."""
    return np.concatenate([q, T_base_probe[:3, 3], pin.log3(T_base_probe[:3, :3])]).astype(np.float32)


def needs(policy: Any, key: str) -> bool:
    """Whether the policy wants observation ``key`` (``required_keys`` None means every key)."""
    required = spec.policy_attr(policy, "required_keys")
    return required is None or key in tuple(required)


def plane_quality(frame, subject, task_id: int, T_torso_probe: np.ndarray, t_s: float, breathing=None) -> dict:
    """The plane quality of a frame as a plain dict (visible_frac, angle_err_rad, offset_err_m, ok, and the
    breath-long breath_offset_m and ok_breath of ``twin.views.PlaneQuality``).

    With ``breathing`` the target landmark moves with the subject's breathing (the episode's criterion).
    """
    q = view_quality(frame.labels, subject, task_id, T_torso_probe, t_s, breathing)
    return {"visible_frac": float(q.visible_frac), "angle_err_rad": float(q.angle_err_rad),
            "offset_err_m": float(q.offset_err_m), "ok": bool(q.ok), "breath_offset_m": float(q.breath_offset_m),
            "ok_breath": bool(q.ok_breath)}


def observation(world, us_frame, state, prompt: str, policy: Any, record: bool, privileged: dict | None,
                camera_size: tuple[int, int], due: bool = True) -> dict[str, Any]:
    """The spec observation (plus privileged keys when given). The images — the cameras and the B-mode image —
    when the episode is recorded, or when the policy reads them (its ``required_keys``) and is asked for a chunk
    at this step (``due``): between re-plans nobody looks at them. A frame forms its B-mode image when first read
    (``twin.ultrasound.UltrasoundFrame``), so a policy that does not read it (the privileged scanners read the
    labels) does not pay for it; subscribers find it as ``Step.frame.bmode``."""
    obs: dict[str, Any] = {
        spec.STATE: state_vector(state.q, state.T_base_probe),
        spec.FORCE: state.wrench.astype(np.float32),
        spec.PROMPT: prompt,
    }
    if record or (due and needs(policy, spec.ULTRASOUND)):
        obs[spec.ULTRASOUND] = us_frame.bmode
    for key, camera in ((spec.WRIST_IMAGE, "wrist"), (spec.SIDE_IMAGE, "side")):
        if record or (due and needs(policy, key)):
            obs[key] = world.render_camera(camera, camera_size)
    if privileged:
        obs.update(privileged)
    return obs


def requested_keys(*consumers: Any) -> tuple[str, ...]:
    """The privileged keys computed on request (``controllers.scanners.keys.ON_REQUEST``) that any of the
    ``consumers`` (the privileged policy, the labeller; None: none) reads."""
    return tuple(k for k in K.ON_REQUEST if any(c is not None and needs(c, k) for c in consumers))


def privileged_keys(world, subject, task_id: int, atlas, truth, us_frame, quality: dict, t_s: float,
                    seed: int, breathing=None, requested: tuple[str, ...] = K.ON_REQUEST) -> dict:
    """The privileged keys of one step (see controllers.scanners.keys); ``breathing``: the subject's;
    ``requested``: which of ``keys.ON_REQUEST`` to compute (``requested_keys``)."""
    from controllers.scanners.task5_windows import nearest_window_target
    from twin.views.success_set import teacher_target

    keys = {K.T_BASE_TORSO: world.T_base_torso.copy(), K.ATLAS_PLANE: atlas.T_torso_probe.copy(),
            K.STANDARD_PLANE: truth.T_torso_probe.copy(),
            K.NEAREST_WINDOW: nearest_clear_plane(subject, task_id, atlas.T_torso_probe).T_torso_probe.copy(),
            K.TEACHER_TARGET: teacher_target(subject, task_id),
            K.BREATH_SHIFT: breath_centre_shift(subject, task_id, breathing), K.US_LABELS: us_frame.labels,
            K.TARGET_LABELS: np.asarray(target_labels(task_id)), K.PLANE_QUALITY: dict(quality),
            K.TIME_S: float(t_s), K.TASK_ID: int(task_id), K.SEED: int(seed)}
    if K.WINDOW_TARGET in requested:  # task 5: ~22 label images once per subject and process (memoised), 1-2 CPU-s
        keys[K.WINDOW_TARGET] = nearest_window_target(subject, task_id, atlas.T_torso_probe)
    return keys
