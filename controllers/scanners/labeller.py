"""The Markov privileged labeller: the demonstrator of the dataset and the DAgger expert.

Its chunk is a pure function of the current observation's state and force plus privileged truth (the subject's
true standard plane and the torso registration) — no per-episode randomness, no partial moves, no timed pauses,
no memory — so the same state always gets the same label, whatever came before (``tests/controllers``
checks this). The same function labels the demonstrations and the states a learner visits under DAgger
(Ross et al., AISTATS 2011).

It commands what a position-controlled policy must command (the paper's VLAs command motion on position
control), the probe-axis force regulation included:

* **Off the skin** (probe-axis force below ``twin.spec.CONTACT_FORCE_N``): it moves towards a hover pose above the task's
  population atlas plane (the prior a sonographer starts from: the task, the body type and where the patient
  lies, all of which a policy can see), along that plane's probe axis, at a height that shrinks with the
  remaining lateral and angular error: ``h = clip(k_h * (e_lat + r_rot * e_ang - e_land), 0, h_max)``. Far off
  it flies high; once the error drops below the landing allowance ``e_land`` the hover height is zero and the
  probe descends onto the skin (slowing near it: speed proportional to the distance, bounded below).
* **On the skin, view not yet acceptable** (the privileged plane quality is not ``ok``): the lateral and angular
  parts slide straight (in SE(3)) towards the subject's true plane at search speeds — the search on the skin
  under image guidance.
* **On the skin, view acceptable**: no lateral motion — the hold.
* ``hold="breath"`` (an experiment of 2026-12-22, not the default: docs/vla.md, "The breathing hold") holds only
  on a view that stays acceptable through the whole breath (the quality's ``ok_breath``) and slides towards the
  true plane moved by the target's mean breathing displacement (``BREATH_SHIFT``). Its demonstrations end in
  the middle of the tolerance rather than at its edge, but a learner fine-tuned on them scanned worse (validation
  86 % against 91 %), so the instantaneous hold stays the default.
* ``target="nearest"`` (an experiment of 2026-12-22, not the default: docs/vla.md, "The nearest clear window and
  fifty new subjects") slides towards the clear acoustic window nearest the atlas plane
  (``twin.views.windows.nearest_clear_plane``) instead of the least-shadowed one, where that is clearly nearer:
  for task 5 both image the same plane, so the criterion accepts either, and the label no longer turns far away
  from an atlas window the image shows clear. It moves the target on 7 of the 103 subjects 0-99 and 101-103.
  Other tasks: unchanged.
* ``target="window"`` (an experiment of 2026-12-24, not the default: docs/vla.md, "The teacher inside the set: task
  5's nearest acceptable window") slides towards the task-5 acoustic window nearest the atlas plane's approach angle
  whose view passes the criterion with a margin (visible share >= 0.7 at 5 N, >= 0.6 at end-inspiration;
  ``controllers.scanners.task5_windows``, privileged ``window_target``): the same imaging plane as the standard
  plane's, so inside the success set with no change to the success rule. Where no window passes with the margin,
  and on tasks 1-4, it is the default target.
* In both contact cases the probe-axis part is a force loop towards the set-point, spread over the chunk as the
  expected indentation change ``(F* − F) / k_tissue`` (a first-order plan, ``FORCE_SHARE`` of the rest per
  step), so that a chunk executed open loop on the position controller still regulates the force.

Variety comes only from what a policy observes: start direction, body type, lying position, breathing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.scanners import keys as K
from controllers.scanners.base import DT_STEP, check_setpoint, local_pose, normal_force, probe_pose
from twin.spec import CONTACT_FORCE_N, DEFAULT_FORCE_SETPOINT_N, FORCE, STATE, pose_exp, pose_log

# planning stiffness: abdominal wall 1.0-2.6 N/mm (docs/design.md, "Tissue and contact")
TISSUE_STIFFNESS_N_PER_M = 1500.0
FORCE_SHARE = 0.35  # share of the remaining indentation change planned per step
MAX_INDENT_STEP_M = 0.0012  # bound of one step's probe-axis advance [m]
DESCENT_M_S = 0.01  # advance along the probe axis over the landing point until contact [m/s]
HOLD_RULES = ("view", "breath")  # when the labeller holds: see the module docstring
TARGETS = ("standard", "nearest", "window")  # where the labeller slides on the skin: see the module docstring


class MarkovLabeller:
    """Approach the atlas → land → slide to the true plane until the view is acceptable → hold, as a function of
    (state, force, atlas, truth, registration, plane quality) only.

    Args:
        force_setpoint_n: the contact force to hold, 2-10 N (``base.SETPOINT_RANGE_N``).
        approach_speed_m_s, approach_speed_rad_s: bounds of the speed in free space.
        search_speed_m_s, search_speed_rad_s: bounds of the speed on the skin.
        hover_max_m: highest hover above the plane's skin point.
        land_error_m: lateral (+ weighted angular) error below which the probe descends onto the skin.
        horizon: steps per chunk (15 Hz).
        hold: ``view`` holds while the view is acceptable (``ok``); ``breath`` holds on a view acceptable
            through the breath (``ok_breath``) and aims at the breath-centred plane (see the module docstring).
        target: ``standard`` slides towards the subject's standard plane (the teacher target); ``nearest`` towards the
            clear acoustic window nearest the atlas plane; ``window`` towards the acceptable window nearest the atlas
            plane's approach angle (task 5; see the module docstring).
    """

    controller = "position"
    privileged = True
    replan_steps = 1
    required_keys = (STATE, FORCE, K.T_BASE_TORSO, K.ATLAS_PLANE, K.STANDARD_PLANE, K.NEAREST_WINDOW, K.TEACHER_TARGET,
                     K.BREATH_SHIFT, K.PLANE_QUALITY)  # and K.WINDOW_TARGET with target="window" (__init__)
    privileges = ("true_plane", "plane_quality", "registration", "atlas")  # controllers.scanners.privileges
    ROT_WEIGHT_M_PER_RAD = 0.03  # 1 rad of orientation error counts as 30 mm in the hover height
    HOVER_GAIN = 1.5

    def __init__(self, force_setpoint_n: float = DEFAULT_FORCE_SETPOINT_N, approach_speed_m_s: float = 0.04,
                 approach_speed_rad_s: float = 0.4, search_speed_m_s: float = 0.012,
                 search_speed_rad_s: float = 0.2, hover_max_m: float = 0.03, land_error_m: float = 0.008,
                 horizon: int = 10, hold: str = "view", target: str = "standard"):
        if hold not in HOLD_RULES:
            raise ValueError(f"hold must be one of {', '.join(HOLD_RULES)}, got {hold!r}")
        if target not in TARGETS:
            raise ValueError(f"target must be one of {', '.join(TARGETS)}, got {target!r}")
        if target == "window":  # the runner computes the window target only for whoever asks for it
            self.required_keys = (*type(self).required_keys, K.WINDOW_TARGET)
        check_setpoint(force_setpoint_n, "the Markov labeller")
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        for name, value in (("approach_speed_m_s", approach_speed_m_s), ("search_speed_m_s", search_speed_m_s),
                            ("approach_speed_rad_s", approach_speed_rad_s),
                            ("search_speed_rad_s", search_speed_rad_s), ("hover_max_m", hover_max_m)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value}")
        self.setpoint = float(force_setpoint_n)
        self.approach_speed, self.approach_rad = float(approach_speed_m_s), float(approach_speed_rad_s)
        self.search_speed, self.search_rad = float(search_speed_m_s), float(search_speed_rad_s)
        self.hover_max, self.land_error = float(hover_max_m), float(land_error_m)
        self.horizon = int(horizon)
        self.hold, self.target = hold, target

    def reset(self) -> None:
        """Nothing to forget: the labeller has no memory."""

    # ------------------------------------------------------------------ the pieces
    def goal(self, obs: dict[str, Any]) -> np.ndarray:
        """T_base_probe of the true plane (contact onset on the undeformed skin), moved by the target's mean
        breathing displacement with ``hold="breath"`` (none when the observation has no ``BREATH_SHIFT``); the
        nearest clear window instead with ``target="nearest"``, task 5's nearest acceptable window with
        ``target="window"``."""
        if self.target == "nearest":
            T_torso_goal = np.array(obs[K.NEAREST_WINDOW], float)
        elif self.target == "window":
            T_torso_goal = np.array(obs[K.WINDOW_TARGET], float)
        else:  # an acceptable pose: the standard plane where its view passes (observations without the key: it)
            T_torso_goal = np.array(obs[K.TEACHER_TARGET] if K.TEACHER_TARGET in obs else obs[K.STANDARD_PLANE], float)
        shift = obs.get(K.BREATH_SHIFT) if self.hold == "breath" else None
        if shift is not None:
            T_torso_goal[:3, 3] += np.asarray(shift, float)
        return np.asarray(obs[K.T_BASE_TORSO], float) @ T_torso_goal

    def landing(self, obs: dict[str, Any]) -> np.ndarray:
        """T_base_probe of the atlas plane of the task and body type, where the probe lands."""
        return np.asarray(obs[K.T_BASE_TORSO], float) @ np.asarray(obs[K.ATLAS_PLANE], float)

    def hover_height(self, T_goal_now: np.ndarray) -> float:
        """Hover height above the plane for the probe pose expressed in the goal frame [m]."""
        lateral = float(np.linalg.norm(T_goal_now[:2, 3]))
        angle = float(np.linalg.norm(pose_log(T_goal_now)[3:]))
        excess = lateral + self.ROT_WEIGHT_M_PER_RAD * angle - self.land_error
        return float(np.clip(self.HOVER_GAIN * excess, 0.0, self.hover_max))

    def _free_chunk(self, T_now: np.ndarray, T_goal: np.ndarray) -> np.ndarray:
        """Increments in free space: each step re-plans the hover target from the pose it reaches."""
        out = np.zeros((self.horizon, 6))
        W = T_now
        for k in range(self.horizon):
            G = np.linalg.inv(T_goal) @ W  # the probe in the goal frame
            h = self.hover_height(G)
            xi = pose_log(np.linalg.inv(W) @ T_goal @ local_pose(dz=-h))
            if h == 0.0:  # over the plane: keep advancing along the probe axis until the skin pushes back
                xi[2] = max(xi[2], DESCENT_M_S * DT_STEP)
            lin, ang = float(np.linalg.norm(xi[:3])), float(np.linalg.norm(xi[3:]))
            # slow down near the skin: the speed bound falls with the distance to go (>= the descent speed)
            speed = min(self.approach_speed, max(DESCENT_M_S, 1.5 * lin))
            s = min(1.0, speed * DT_STEP / lin if lin > 1e-12 else 1.0,
                    self.approach_rad * DT_STEP / ang if ang > 1e-12 else 1.0)
            out[k] = s * xi
            W = W @ pose_exp(out[k])
        return out

    def _contact_chunk(self, T_now: np.ndarray, T_goal: np.ndarray, force_n: float, hold: bool) -> np.ndarray:
        """Increments on the skin: lateral/angular to the plane (none when holding), probe axis from the force loop."""
        out = np.zeros((self.horizon, 6))
        W = T_now
        indent_left = (self.setpoint - force_n) / TISSUE_STIFFNESS_N_PER_M
        for k in range(self.horizon):
            xi = np.zeros(6) if hold else pose_log(np.linalg.inv(W) @ T_goal)
            xi[2] = 0.0  # the depth is the force loop's
            lin, ang = float(np.linalg.norm(xi[:3])), float(np.linalg.norm(xi[3:]))
            s = min(1.0, self.search_speed * DT_STEP / lin if lin > 1e-12 else 1.0,
                    self.search_rad * DT_STEP / ang if ang > 1e-12 else 1.0)
            step = s * xi
            dz = float(np.clip(FORCE_SHARE * indent_left, -MAX_INDENT_STEP_M, MAX_INDENT_STEP_M))
            indent_left -= dz
            step[2] = dz
            out[k] = step
            W = W @ pose_exp(step)
        return out

    # ------------------------------------------------------------------ Policy
    def label(self, obs: dict[str, Any]) -> np.ndarray:
        """The chunk (H, 6) for one observation: the labeller's action, a function of this observation only."""
        T_now = probe_pose(obs)
        force = normal_force(obs)
        if force < CONTACT_FORCE_N:
            return self._free_chunk(T_now, self.landing(obs))
        return self._contact_chunk(T_now, self.goal(obs), force, self._acceptable(obs))

    def _acceptable(self, obs: dict[str, Any]) -> bool:
        """The view is acceptable by the task's own criterion under the hold rule (``ok``, or ``ok_breath`` with
        ``hold="breath"``): where the labeller holds."""
        quality = obs[K.PLANE_QUALITY]
        return bool(quality.get("ok_breath", quality["ok"]) if self.hold == "breath" else quality["ok"])

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The next chunk, with the force set-point as per-step targets (used by force controllers only)."""
        actions = self.label(obs)
        return {"actions": actions.astype(np.float32),
                "force_targets": np.full(self.horizon, self.setpoint, np.float32)}
