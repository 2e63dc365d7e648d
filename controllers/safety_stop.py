"""The supervisor's stop path (``controllers.safety``, step 1 of its module docstring): the force checks on the
F/T and flange readings, the probe-tilt bound, and the retract a stop latches — a mixin of ``SafetySupervisor``,
whose ``reset`` creates the state these methods read (the compiled checks, ``controllers.fast_safety``, replace
``_force_checks`` where they apply)."""

from __future__ import annotations

import numpy as np

from controllers.barrier import push_direction
from controllers.base import JointCommand, damped_joint_velocity
from controllers.safety_limits import FORCE_RATE_NOISE_SIGMAS
from controllers.tool_inertia import compensated
from controllers.tool_inertia import magnitude as tool_magnitude


class StopChecks:
    """The force checks, the tilt bound and the stop's retract of :class:`controllers.safety.SafetySupervisor`."""

    def _retract(self, state, T: np.ndarray, J: np.ndarray) -> JointCommand:
        """The stop's retract along ``_stop_out`` (:meth:`_outward`), at the speed the stop chose, until
        ``retract_distance_m``."""
        if not self.retracted:
            moved = float(self._stop_out @ (T[:3, 3] - self._stop_point))
            if moved >= self.limits.retract_distance_m:
                self.retracted, self._hold_q = True, state.q.copy()
        if self.retracted:
            return JointCommand(self._hold_q.copy(), np.zeros(6))
        twist = np.zeros(6)
        twist[:3] = self._retract_speed * self._stop_out
        return JointCommand(None, damped_joint_velocity(J, twist))

    def _outward(self, state, T: np.ndarray, contact: float) -> np.ndarray:
        """The unit direction (base_link) a stop retracts in: at a force stop in contact (``contact``, the force
        the checks judged, ≥ ``touch_force_n``) against the direction the probe presses the tissue — the contact
        force, with the tool's inertia added back where the supervisor has it —, else back along the probe axis
        (an F/T fault: the reading is not trusted). Back along the axis alone drove a probe turned 118-124° from
        the skin normal (its axis pointing away from the body) 14 mm into the tissue, 10 -> 159 N in 100 ms
        (admittance, paper protocol t3-obese-007; docs/control.md, "The retract's direction")."""
        if self.stop_cause not in ("force", "tilt") or contact < self.limits.touch_force_n:
            return -T[:3, 2]
        # the last sample with the tool's inertia added back (written back from the compiled checks where they
        # run); without the compensation, or before a sample, the reading itself
        force = self._synced("_ft_contact") if self._tool_inertia is not None else None
        return -push_direction(state, T, force)

    def _tilted(self, state, contact: float) -> bool:
        """Whether the probe axis is turned more than ``max_tilt_rad`` from the direction the probe presses the
        tissue: minus the contact force the checks judged (``contact`` its magnitude), in the sensor's axes, which
        are the probe_tip's (``controllers.barrier.push_direction``), so the axis is z and cos(tilt) = -F_z / |F|."""
        if self._fast is not None:  # the compiled checks' contact force (controllers.fast_safety.force_pre)
            fz = float(self._fast.pre[5])
        else:
            fz = float(self._ft_contact[2] if self._tool_inertia is not None else state.wrench[2])
        return -fz < self._cos_tilt * contact

    def _force_checks(self, state, T: np.ndarray, J: np.ndarray, magnitude: float) -> tuple[str | None, float]:
        """(the fault this tick's force checks find, or None; the contact-force magnitude they judge [N]): the F/T
        monitor, the 100 Hz body-push test and the flange channel, on the readings with the tool's inertia added
        back (``controllers.tool_inertia``) where the supervisor has it, else on the raw readings."""
        if self._fast is not None:  # compiled (controllers.fast_safety.force_checks)
            return self._fast.force_checks(self, state, T, J)
        lim = self.limits
        fault = self._ft_monitor.check(state.wrench) if lim.ft_monitor else None
        fresh = self._ft_monitor.fresh
        inertia = self._tool_inertia
        if inertia is not None:  # the contact force the readings show once the tool's own inertia is added back
            inertia.update(T, J @ np.asarray(state.qd, dtype=float))
            w = state.wrench
            raw = (float(w[0]), float(w[1]), float(w[2]))
            if raw != self._ft_raw:  # a new sample: it holds the step it was taken on (0: the one just ended)
                self._ft_raw, self._ft_contact = raw, compensated(raw, inertia.load_n(0))
            ft_contact = self._ft_contact
        else:
            ft_contact = state.wrench
        contact = tool_magnitude(ft_contact) if inertia is not None else magnitude
        direction = ft_contact if inertia is not None else None  # the push direction the checks compare along
        if fault is None and lim.ft_monitor and fresh and self._body_pushes(state, T, J, contact, direction):
            fault = "force_rate"  # the force climbs faster than the probe's own motion explains: the body pushes
        flange = getattr(state, "flange_wrench", None)  # None: a state without the UR's flange sensor
        if fault is None and lim.ft_monitor and lim.flange is not None and flange is not None:
            if inertia is not None:  # the flange reading is one tick late: the step before the one just ended
                flange = compensated(flange, inertia.load_n(1))
            fault = self._flange_watch.check(flange, ft_contact, fresh,
                                            self._ft_monitor.force_noise_sigma_n(), self._tick,
                                            lambda: self._probe_motion(state, T, J, contact, direction))
        return fault, contact

    def _probe_motion(self, state, T: np.ndarray, J: np.ndarray, force: float, contact=None) -> tuple:
        """The probe's position [m], linear velocity from the joint states [m/s] and the unit direction it presses
        the tissue in (its axis below ``touch_force_n``), as the force checks compare them: minus ``contact``, the
        contact force in the sensor axes (the reading with the tool's inertia added back; the reading itself when
        None). A lurch's inertia tilted the reading 78° off the contact's direction, so that the own-motion bound
        along it explained nothing of a real 3 N rise: a false ``force_rate`` stop at 7.0 N true (5 mm press, task 5,
        validation subject 436)."""
        into = push_direction(state, T, contact) if force >= self.limits.touch_force_n else T[:3, 2]
        return T[:3, 3].copy(), J[:3] @ np.asarray(state.qd, dtype=float), into

    def _body_pushes(self, state, T: np.ndarray, J: np.ndarray, force: float, contact=None) -> bool:
        """Step 1's ``force_rate`` test at a new F/T sample: |F| rose since the last sample faster than the
        threshold, beyond what the probe's own motion into the tissue explains (``TissueBound.own_force_change_n``,
        along the push direction: a probe sliding up a slope deepens its contact without advancing on its axis)."""
        lim = self.limits
        p, v, into = self._probe_motion(state, T, J, force, contact)
        last, self._last_sample = self._last_sample, (self._tick, force, p, v)
        if last is None or force < lim.force_rate_from_n:
            return False
        tick0, force0, p0, v0 = last
        speed0, speed = float(into @ v0), float(into @ v)
        own = lim.tissue.own_force_change_n(force, float(into @ (p - p0)), max(speed0, speed), speed - speed0)
        rate = (force - force0 - own) / ((self._tick - tick0) * self.dt)
        noise = FORCE_RATE_NOISE_SIGMAS * self._ft_monitor.force_rate_noise_n_per_s()
        return rate >= max(lim.force_rate_stop_n_per_s, noise)
