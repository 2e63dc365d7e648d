"""Hybrid force/position control (Raibert & Craig 1981) in the probe frame, through servoj.

The probe's z axis (out of the face, into the tissue) is force controlled; x, y and the three rotations are
position controlled. In probe axes, with S = diag(1, 1, 0, 1, 1, 1) selecting the position-controlled directions:

    v_local = S (ẋ_ref + K_p e)  +  (I − S) v_f,
    v_f     = k_p ε + k_i ∫ε dt + Ḟ_d / k̂,     ε = F_d − F (filtered, positive = pressing)

``v_f`` is a PI on the force error with a feed-forward of the target's rate through a nominal tissue stiffness
k̂; it saturates at ``approach_speed`` into the tissue and ``retract_speed`` out of it. Anti-windup: the
integrator (``controllers.base.ForceIntegral``) only runs in contact, within ``integration_band_n`` of the target,
not within ``integration_hold_s`` of a move of the target (so a set-point step is taken by the P term and the
feed-forward alone) and while the output is not saturated in the direction of the error; it is clamped to the
output range. Out of contact a retreat in it is emptied (``ForceIntegral.drop_retreat``): frozen at its bound
(5 cm/s out) it outweighs the proportional approach at a capped target (3 N: 2.4 cm/s in) and the probe drifts
off the skin for good (docs/control.md, "The admittance's lost contact"). The velocity-level loop on a tissue of
stiffness k has bandwidth k·k_p (≈ 19 rad/s at 5 N on the normal tissue, 2.4 N/mm). The tissue's Hunt–Crossley damping c feeds the commanded speed straight into the force
(∂F/∂v = F·c), a loop of gain k_p·F·c closed through the sensor delay; the force low-pass (8 Hz) keeps it stable
up to the hard limit (measured: k_p = 0.006 with a 25 Hz filter rings at 14 N, 0.008 with 8 Hz does not).

The joint velocities are integrated into a servoj target (a position-servoed robot holds gravity and contact
loads without the velocity droop of speedj; measured here: P-only force control has no steady-state error
through servoj and 0.15 N through speedj).

Force mode (the z row force controlled) starts when the chunk gives a force target or the measured force exceeds
``contact_on_n``; it ends when the chunk gives none and asks to lift the probe more than ``release_m`` above the
measured pose (z position controlled again). Without a target the default set-point is held in contact.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.base import (
    OK,
    ControlStatus,
    ForceFilter,
    ForceIntegral,
    JointCommand,
    Reference,
    abs_max_ratio,
    check_gain,
    damped_joint_velocity,
    pose_error,
    scale_to_limit,
    to_base,
    to_local,
)
from controllers.held_force import ForceCeiling, capped_compute
from twin.fast import compiled
from twin.kinematics import RobotKinematics
from twin.spec import DEFAULT_FORCE_SETPOINT_N, HARD_FORCE_LIMIT_N, SIM_DT


class HybridForceController:
    """Raibert–Craig hybrid force/position control.

    Args:
        kinematics: the arm's Pinocchio model.
        force_kp: proportional gain [m/s per N]; force_ki: integral gain [m/s per N·s].
        nominal_stiffness_n_m: k̂ of the feed-forward Ḟ_d / k̂ [N/m].
        position_gain, orientation_gain: K_p of the position-controlled directions [1/s].
        approach_speed_m_s: largest force-mode speed into the tissue; retract_speed_m_s: out of it.
        contact_on_n: measured force that starts force mode [N].
        release_m: lift asked by a target-less reference that ends force mode [m].
        setpoint_n: force held in contact when the chunk gives no target [N].
        filter_hz: cutoff of the force low-pass [Hz].
        integration_band_n: the integrator runs only within this force error [N].
        integration_hold_s: after the target moves, the integrator waits this long [s] (the step is the P
            term's and the feed-forward's; integrating through it winds up and overshoots).
        joint_speed_limit_rad_s: per-joint bound of the command.
        resync_rad: re-synchronise the servoj target to the measured joints beyond this gap [rad].
    """

    name = "hybrid"

    def __init__(self, kinematics: RobotKinematics | None = None, force_kp: float = 0.008, force_ki: float = 0.16,
                 nominal_stiffness_n_m: float = 2500.0, position_gain: float = 20.0, orientation_gain: float = 20.0,
                 approach_speed_m_s: float = 0.02, retract_speed_m_s: float = 0.05, contact_on_n: float = 1.0,
                 release_m: float = 0.01, setpoint_n: float = DEFAULT_FORCE_SETPOINT_N, filter_hz: float = 8.0,
                 integration_band_n: float = 3.0, integration_hold_s: float = 0.3,
                 joint_speed_limit_rad_s: float = 1.5, resync_rad: float = 0.05,
                 dt_s: float = SIM_DT):
        self.kin = kinematics or RobotKinematics()
        self.kp_f = check_gain("force_kp", force_kp, 0.0, 0.02)
        self.ki_f = check_gain("force_ki", force_ki, 0.0, 1.0)
        self.k_nominal = check_gain("nominal_stiffness_n_m", nominal_stiffness_n_m, 10.0, 1e6)
        self.kp_pos = check_gain("position_gain", position_gain, 0.0, 0.5 / dt_s)
        self.kp_rot = check_gain("orientation_gain", orientation_gain, 0.0, 0.5 / dt_s)
        self.v_in = check_gain("approach_speed_m_s", approach_speed_m_s, 1e-4, 0.2)
        self.v_out = check_gain("retract_speed_m_s", retract_speed_m_s, 1e-4, 0.5)
        self.contact_on = check_gain("contact_on_n", contact_on_n, 0.05, HARD_FORCE_LIMIT_N)
        self.release = check_gain("release_m", release_m, 0.0, 0.2)
        self.setpoint = check_gain("setpoint_n", setpoint_n, 0.0, HARD_FORCE_LIMIT_N)
        self.band = check_gain("integration_band_n", integration_band_n, 0.0, HARD_FORCE_LIMIT_N)
        self.v_limit = np.full(6, check_gain("joint_speed_limit_rad_s", joint_speed_limit_rad_s, 0.01, np.pi))
        self.resync = check_gain("resync_rad", resync_rad, 1e-4, 1.0)
        self.dt = dt_s
        self._q_cmd: np.ndarray | None = None
        self.filter = ForceFilter(filter_hz, dt_s)
        self.integrator = ForceIntegral(self.ki_f, self.band,
                                        check_gain("integration_hold_s", integration_hold_s, 0.0, 10.0),
                                        self.v_in, self.v_out, dt_s)
        self.gains = np.array([self.kp_pos] * 3 + [self.kp_rot] * 3)
        self.force_ceiling: ForceCeiling | None = None  # the governor's cap on the target (set_force_ceiling)
        self.reset_state()
        self._fast = None  # the compiled law's parameters (FORCEU_TICK=compiled, controllers/fast.py)
        if compiled():
            from controllers.fast import hybrid_params

            self._fast, self._fast_state = hybrid_params(self), np.zeros(5)

    def reset_state(self) -> None:
        """Zero the integrator, the filter and the mode."""
        self.integrator.reset()
        self.force_mode = False
        self.filter.reset()
        self.force_n = 0.0
        self.force_setpoint_n = math.nan  # the target the loop regulated last tick [N]
        if self.force_ceiling is not None:
            self.force_ceiling.reset()

    def reset(self, state) -> None:
        """Start from ``state`` (filter at its force, integrator empty, position mode)."""
        self.reset_state()
        self.filter.reset(state.normal_force_n)
        self._q_cmd = state.q.copy()

    def sync(self, q) -> None:
        """Continue the servoj target from joints ``q`` [rad] (after the supervisor overrode a command)."""
        self._q_cmd = np.array(q, dtype=float)

    def force_velocity(self, target_n: float, force_n: float, in_contact: bool) -> float:
        """The PI + feed-forward probe-axis speed [m/s] (positive into the tissue), updating the integrator."""
        error = target_n - force_n
        rate = self.integrator.target_rate(target_n)
        if not in_contact:  # losing contact: no retreat left in the integral (docs/control.md)
            self.integrator.drop_retreat()
        unsat = self.kp_f * error + self.integrator.speed + rate / self.k_nominal
        v = min(self.v_in, max(-self.v_out, unsat))
        saturated_same_way = (unsat > self.v_in and error > 0) or (unsat < -self.v_out and error < 0)
        self.integrator.integrate(error, in_contact, saturated_same_way)
        return v

    def set_force_ceiling(self, ceiling: ForceCeiling | None) -> None:
        """Cap the force target at ``ceiling`` (``controllers.held_force.ForceCeiling``: the supervisor installs
        it while the held-force governor is on; None: no cap)."""
        self.force_ceiling = ceiling

    def compute(self, state, ref: Reference) -> tuple[JointCommand, ControlStatus]:
        """One tick: probe-axis force control at the target capped by the force ceiling, if any, pose control in
        the other five directions; ``force_setpoint_n`` is the target the loop regulated (NaN: position mode)."""
        return capped_compute(self, state, ref)

    def _law(self, state, ref: Reference) -> tuple[JointCommand, ControlStatus]:
        """The control law of one tick (compiled or Python)."""
        if self._fast is not None:
            from controllers.fast import hybrid_compute

            return hybrid_compute(self, state, ref)
        T, J = self.kin.forward_and_jacobian(state.q)
        R = T[:3, :3]
        force = self.filter.update(state.normal_force_n)
        self.force_n = force
        has_target = not math.isnan(ref.force_n)
        local = to_local(R, ref.twist + self.gains * pose_error(ref.T_base_probe, T))
        if has_target or force > self.contact_on:
            self.force_mode = True
        elif self.force_mode and local[2] < -self.kp_pos * self.release:  # the reference lifts away
            self.force_mode = False
            self.integrator.release()
        if self.force_mode:
            target = ref.force_n if has_target else self.setpoint
            local[2] = self.force_velocity(target, force, force > 0.5 * self.contact_on)
        qd, scaled = scale_to_limit(damped_joint_velocity(J, to_base(R, local)), self.v_limit)
        if self._q_cmd is None or abs_max_ratio((self._q_cmd - state.q).tolist()) > self.resync:
            self._q_cmd = state.q.copy()
        self._q_cmd = self._q_cmd + qd * self.dt
        return JointCommand(self._q_cmd.copy(), qd), (ControlStatus(True, "saturated", "joint speed limit")
                                                      if scaled else OK)
