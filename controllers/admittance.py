"""QP admittance control: a compliant frame obeys M ẍ + D ẋ + K (x − x_ref) = F_ext − F_d; a joint-velocity QP
with joint position, joint speed and contact-force limits makes the probe follow it (servoj).

Per axis of the probe frame (x, y along the face, z the probe axis into the tissue), with e the compliant
frame's offset from the reference and F_ext the measured contact force on the probe (F_ext,z = −F_n):

* x, y and the rotations: M ë + D ė + K e = F_ext (stiff springs to the reference, critically damped; the
  rotations see no torque, so they follow the reference);
* z in force mode (the chunk gives a target or the probe is in contact): K_z = 0 and F_d,z = −F_target, so the
  compliant frame's own speed w along the axis obeys M ẇ + D w = F_target − F_n — zero steady-state force error
  on a static surface, an approach at F_target / D (bounded) before contact. w is relative to the patient,
  not to the reference, so re-anchoring the reference at each chunk does not move the compliant frame. The
  frame moves at w + k_i ∫(F_target − F_n) dt: on a surface that moves under the probe (breathing, a slide over
  a slope) the admittance alone holds the error D·v_skin (1.4–1.8 N in task 3's hold), the integral removes it;
* z otherwise: a stiff spring to the reference (position control with compliance).

**Losing contact.** Out of contact (the filtered force under half of ``contact_on``) the integral keeps no
retreat: a negative k_i ∫ is emptied at once (``ForceIntegral.drop_retreat``), a positive one is kept. The
integral may hold up to the retract speed (50 mm/s) out of the tissue, more than the admittance's own approach
(F_target / D, at most ``approach_speed_m_s``, 20 mm/s); frozen out of contact, as the integral is, a retreat
wound up against a capped target on an oblique window (the governor's ceiling, ``ForceCeiling``) carried the
probe away from the skin at 27 mm/s for as long as the chunks asked for force, and the scanner never touched again
(validation subject 169, task 3, lying lower: docs/control.md, "The admittance's lost contact").

Then ẋ_d = ẋ_c + K_t · e(T_c, T) tracks the compliant frame T_c, and the QP (``controllers.qp``) turns ẋ_d into
q̇. An infeasible QP (e.g. a joint beyond its limit cannot come back within the speed limit) or a solver error
gives a hold and the status ``infeasible`` (the compliant frame is stopped), never an exception.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pinocchio as pin

from controllers.base import (
    OK,
    ControlStatus,
    ForceFilter,
    ForceIntegral,
    JointCommand,
    Reference,
    check_gain,
    hold_command,
)
from controllers.held_force import ForceCeiling, capped_compute
from controllers.limits import ForceLimit, JointPositionLimit, JointVelocityLimit, Limit, QPContext
from controllers.qp import DEFAULT_SOLVER, build_velocity_qp, solve_velocity_qp
from twin.fast import compiled
from twin.kinematics import RobotKinematics
from twin.spec import DEFAULT_FORCE_SETPOINT_N, HARD_FORCE_LIMIT_N, SIM_DT


class AdmittanceController:
    """Admittance along the probe axis, stiff compliance along the face, through a joint-velocity QP.

    The rotations see no torque (the FT torques are not fed back), so the compliant frame keeps the reference's
    orientation; the admittance state is the 3-D offset e (probe axes of the reference) and its rate.

    Args:
        kinematics: the arm's Pinocchio model.
        mass_kg, damping_n_s_m: M and D of the probe axis in force mode.
        lateral_stiffness_n_m, free_axial_stiffness_n_m: K of x, y and of z outside force mode [N/m];
            their damping is critical for ``lateral_mass_kg``.
        tracking_gain: K_t of the robot on the compliant frame [1/s].
        approach_speed_m_s, retract_speed_m_s: bounds of w along the probe axis [m/s].
        contact_on_n: force that starts force mode [N]; release_m: an offset of the compliant frame this far
            above the reference, with no target, ends it [m].
        setpoint_n: force held in contact when the chunk gives no target [N].
        force_ki, integration_band_n, integration_hold_s: the integral of the force error added to w in force
            mode [m/s per N·s], the error band it runs in [N] and its wait after a move of the target [s].
        solver: a ``controllers.qp`` solver name; limits: the QP's limits (defaults: joint position,
            joint speed 1.5 rad/s, contact force 12 N).
    """

    name = "admittance"

    def __init__(self, kinematics: RobotKinematics | None = None, mass_kg: float = 2.0, damping_n_s_m: float = 150.0,
                 lateral_stiffness_n_m: float = 3000.0, free_axial_stiffness_n_m: float = 3000.0,
                 lateral_mass_kg: float = 2.0, tracking_gain: float = 30.0, approach_speed_m_s: float = 0.02,
                 retract_speed_m_s: float = 0.05, contact_on_n: float = 1.0, release_m: float = 0.01,
                 setpoint_n: float = DEFAULT_FORCE_SETPOINT_N, filter_hz: float = 8.0, force_ki: float = 0.16,
                 integration_band_n: float = 3.0, integration_hold_s: float = 0.3,
                 solver: str = DEFAULT_SOLVER, limits: Sequence[Limit] | None = None, dt_s: float = SIM_DT):
        self.kin = kinematics or RobotKinematics()
        self.mass = check_gain("mass_kg", mass_kg, 0.01, 100.0)
        self.damping = check_gain("damping_n_s_m", damping_n_s_m, 1.0, 1e5)
        k_lat = check_gain("lateral_stiffness_n_m", lateral_stiffness_n_m, 1.0, 1e6)
        k_free = check_gain("free_axial_stiffness_n_m", free_axial_stiffness_n_m, 1.0, 1e6)
        self.m_pos = check_gain("lateral_mass_kg", lateral_mass_kg, 0.01, 100.0)
        self.k_t = check_gain("tracking_gain", tracking_gain, 0.0, 0.5 / dt_s)
        self.v_in = check_gain("approach_speed_m_s", approach_speed_m_s, 1e-4, 0.2)
        self.v_out = check_gain("retract_speed_m_s", retract_speed_m_s, 1e-4, 0.5)
        self.contact_on = check_gain("contact_on_n", contact_on_n, 0.05, HARD_FORCE_LIMIT_N)
        self.release = check_gain("release_m", release_m, 0.0, 0.2)
        self.setpoint = check_gain("setpoint_n", setpoint_n, 0.0, HARD_FORCE_LIMIT_N)
        self.integrator = ForceIntegral(check_gain("force_ki", force_ki, 0.0, 1.0),
                                        check_gain("integration_band_n", integration_band_n, 0.0, HARD_FORCE_LIMIT_N),
                                        check_gain("integration_hold_s", integration_hold_s, 0.0, 10.0),
                                        self.v_in, self.v_out, dt_s)
        self.stiffness = (k_lat, k_lat, k_free)
        self.damping_pos = tuple(2.0 * (k * self.m_pos) ** 0.5 for k in self.stiffness)
        if solver != "daqp" and solver.removeprefix("qpsolvers:") not in __import__("qpsolvers").available_solvers:
            from controllers.qp import available_solvers

            raise ValueError(f"unknown QP solver {solver!r}; valid here: {', '.join(available_solvers())}")
        self.solver = solver
        self.limits = list(limits) if limits is not None else [
            JointPositionLimit(self.kin.q_lower, self.kin.q_upper), JointVelocityLimit(1.5), ForceLimit()]
        self.dt = dt_s
        self.filter = ForceFilter(filter_hz, dt_s)
        self.force_ceiling: ForceCeiling | None = None  # the governor's cap on the target (set_force_ceiling)
        self.reset_state()
        self._fast = None  # the compiled law and QP (FORCEU_TICK=compiled, controllers/fast.py); None: Python
        if compiled():
            from controllers.fast import admittance_params

            self._fast, self._fast_state = admittance_params(self), np.zeros(12)

    def reset_state(self) -> None:
        """Compliant frame on the reference, at rest; position mode."""
        self.e = [0.0, 0.0, 0.0]  # offset of the compliant frame, reference probe axes [m] (floats: 500 Hz path)
        self.e_dot = [0.0, 0.0, 0.0]
        self.w_z = 0.0  # speed of the compliant frame along the probe axis relative to the patient [m/s]
        self.integrator.reset()  # ∫(F_d − F) dt of force mode
        self.force_mode = False
        self.filter.reset()
        self.force_n = 0.0
        self.last_problem = None
        self._q_cmd: np.ndarray | None = None
        self._ticks = 0
        self.force_setpoint_n = math.nan  # the target the loop regulated last tick [N]
        if self.force_ceiling is not None:
            self.force_ceiling.reset()

    def reset(self, state) -> None:
        """Start from ``state``."""
        self.reset_state()
        self.filter.reset(state.normal_force_n)
        self._q_cmd = state.q.copy()

    def chunk_anchor(self, T_base_measured: np.ndarray, T_base_reference: np.ndarray) -> np.ndarray:
        """The pose a new chunk's increments start from: the reference across the probe axis, the measured pose
        along it.

        Across the axis the probe sits at the compliant offset F/K from the reference by design (e.g. 1.3 mm
        under a 4 N lateral contact force); anchoring there as well would add that offset once per chunk and
        make the probe creep (measured: 5 mm/s on an oblique subcostal window). Along the axis the compliant
        frame is free (force mode), so the measured depth is the truth.
        """
        T = np.array(T_base_reference, dtype=float)
        z = T[:3, 2]
        T[:3, 3] += z * float(z @ (T_base_measured[:3, 3] - T[:3, 3]))
        return T

    def sync(self, q) -> None:
        """Continue the servoj target from joints ``q`` [rad] (after the supervisor overrode a command)."""
        self._q_cmd = np.array(q, dtype=float)

    def _admittance(self, f_ext: tuple[float, float, float], v_ref_z: float, target_n: float) -> None:
        """Advance e, ė one tick (semi-implicit Euler); ``f_ext`` in the reference's probe axes [N]."""
        dt, e, e_dot = self.dt, self.e, self.e_dot
        (kx, ky, kz), (dx, dy, dz), m = self.stiffness, self.damping_pos, self.m_pos
        fx, fy, fz = f_ext
        e_dot[0] += dt * (fx - dx * e_dot[0] - kx * e[0]) / m  # the three axes written out (500 Hz path)
        e_dot[1] += dt * (fy - dy * e_dot[1] - ky * e[1]) / m
        e_dot[2] += dt * (fz - dz * e_dot[2] - kz * e[2]) / m
        if self.force_mode:  # z: the absolute compliant speed w = ė_z + v_ref,z, no spring
            w = self.w_z + dt * (target_n + fz - self.damping * self.w_z) / self.mass
            self.w_z = min(self.v_in, max(-self.v_out, w))
            e_dot[2] = min(self.v_in, max(-self.v_out, self.w_z + self._integral_speed(target_n, -fz))) - v_ref_z
        else:
            self.w_z = e_dot[2] + v_ref_z
        e[0] += dt * e_dot[0]
        e[1] += dt * e_dot[1]
        e[2] += dt * e_dot[2]

    def _integral_speed(self, target_n: float, force_n: float) -> float:
        """k_i ∫(F_d − F) dt [m/s] after this tick (``controllers.base.ForceIntegral``, as in the hybrid)."""
        error, integral = target_n - force_n, self.integrator
        integral.target_rate(target_n)
        in_contact = force_n > 0.5 * self.contact_on
        if not in_contact:  # losing contact: no retreat left in the integral (module docstring)
            integral.drop_retreat()
        out = self.w_z + integral.speed
        integral.integrate(error, in_contact,
                           (out >= self.v_in and error > 0) or (out <= -self.v_out and error < 0))
        return integral.speed

    def set_force_ceiling(self, ceiling: ForceCeiling | None) -> None:
        """Cap the force target at ``ceiling`` (``controllers.held_force.ForceCeiling``: the supervisor installs
        it while the held-force governor is on; None: no cap)."""
        self.force_ceiling = ceiling

    def compute(self, state, ref: Reference) -> tuple[JointCommand, ControlStatus]:
        """One tick: admittance at the target capped by the force ceiling, if any, then the QP; a failed QP holds
        and reports its status. ``force_setpoint_n`` is the target the loop regulated (NaN: not in force mode)."""
        return capped_compute(self, state, ref)

    def _law(self, state, ref: Reference) -> tuple[JointCommand, ControlStatus]:
        """The admittance and QP of one tick (compiled or Python)."""
        if self._fast is not None:
            from controllers.fast import admittance_compute

            return admittance_compute(self, state, ref)
        T, J = self.kin.forward_and_jacobian(state.q)
        T_ref = ref.T_base_probe
        R_ref = T_ref[:3, :3]
        force = self.filter.update(state.normal_force_n)
        self.force_n = force
        has_target = ref.force_n == ref.force_n  # not NaN
        if has_target or force > self.contact_on:
            self.force_mode = True
        elif self.force_mode and self.e[2] < -self.release:  # the target-less reference pulls away
            self.force_mode = False
            self.integrator.release()
        v_ref_z = float(R_ref[:, 2] @ ref.twist[:3])
        w = state.wrench  # sensor axes are probe axes (twin/assets/ur7e), ≈ the reference's
        self._admittance((float(w[0]), float(w[1]), -force), v_ref_z, ref.force_n if has_target else self.setpoint)
        k_t, e, e_dot = self.k_t, self.e, self.e_dot
        R = T[:3, :3]
        # ẋ_c + K_t (T_c ⊖ T): the compliant frame's twist and the pull onto it, plus the reference's twist;
        # the element-wise parts on Python floats (the same operations as numpy's, in the same order)
        vx, vy, vz = (R_ref @ (e_dot[0] + k_t * e[0], e_dot[1] + k_t * e[1], e_dot[2] + k_t * e[2])).tolist()
        (*_, px), (*_, py), (*_, pz), _ = T_ref.tolist()
        (*_, qx), (*_, qy), (*_, qz), _ = T.tolist()
        wx, wy, wz = pin.log3(R_ref @ R.T).tolist()
        t0, t1, t2, t3, t4, t5 = ref.twist.tolist()
        twist_des = np.array((vx + k_t * (px - qx) + t0, vy + k_t * (py - qy) + t1, vz + k_t * (pz - qz) + t2,
                              k_t * wx + t3, k_t * wy + t4, k_t * wz + t5))
        problem = build_velocity_qp(J, twist_des, QPContext(state.q, J, R, force, self.dt), self.limits)
        self.last_problem = problem
        return self._finish(state, solve_velocity_qp(problem, self.solver))

    def _finish(self, state, result) -> tuple[JointCommand, ControlStatus]:
        """The command from the QP's result: a hold (the compliant frame stopped) when it failed."""
        if not result.ok:
            self.e_dot, self.w_z = [0.0, 0.0, 0.0], 0.0
            self._q_cmd = state.q.copy()
            return hold_command(state), ControlStatus(False, "infeasible", result.status)
        q_cmd = self._q_cmd
        self._ticks += 1
        if q_cmd is None or (self._ticks % 25 == 0 and float(np.abs(q_cmd - state.q).max()) > 0.05):
            q_cmd = state.q  # the servo lost the target (checked every 50 ms: this path runs at 500 Hz)
        self._q_cmd = q_cmd + result.qd * self.dt
        return JointCommand(self._q_cmd, result.qd), OK
