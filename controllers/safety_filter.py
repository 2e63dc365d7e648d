"""Steps 3–6 of the safety supervisor's tick (``controllers.safety``'s module docstring): a finite command the
no-intervention decision did not pass is changed by the smallest amount that meets the entry, workspace, slew,
speed and joint-limit bounds, and the servo target and the wrapped controller follow it.

``CommandFilter`` is a mixin of ``controllers.safety.SafetySupervisor`` (as ``controllers.safety_stop.StopChecks``
and ``controllers.chunk_vetting.ChunkVetting`` are): it reads the supervisor's ``limits``, ``dt``, ``workspace``,
joint bounds and ``_entry_bound``/``_count``, and keeps the override's state (``_q_target``, ``_qd_sent``,
``_v_out``, ``_held_pressed``). On the compiled tick (``FORCEU_TICK=compiled``, where the supervisor's checks are
compiled) ``_filter`` runs as one kernel call (``controllers.fast_filter``; inside the fused tick's call where
``controllers.fast_tick`` applies); ``_filter_python`` is the Python reference, which ``FORCEU_TICK=python`` runs
and a supervisor whose filter methods (:data:`FILTER_METHODS`) or helpers (:data:`HELPERS`) are replaced falls
back to.
"""

from __future__ import annotations

import numpy as np

from controllers.barrier import corrected_joint_velocity, half_space_change, outward_directions
from controllers.base import ControlStatus, JointCommand
from controllers.held_force import bounded_change, held_axis_change
from controllers.safety_limits import SHOULDER_HEIGHT_M, UR7E_REACH_M


class CommandFilter:
    """The supervisor's command change (steps 3–6); see the module docstring."""

    def _filter(self, state, cmd: JointCommand, status: ControlStatus, T: np.ndarray, J: np.ndarray,
                qd: np.ndarray, v: np.ndarray, force: float,
                push: np.ndarray | None) -> tuple[JointCommand, ControlStatus]:
        """Steps 3–6 of the module docstring on a finite command (``force``: the contact force's magnitude,
        ``push``: the unit direction the probe presses the tissue in, from ``touch_force_n`` on): the kernel
        (``controllers.fast_filter.run``) where it applies, else :meth:`_filter_python`."""
        if self._fast is not None and self._filter_compiled():
            from controllers.fast_filter import run
            return run(self, state, cmd, status, T, J, qd, v, force, push)
        return self._filter_python(state, cmd, status, T, J, qd, v, force, push)

    def _filter_compiled(self) -> bool:
        """Whether the kernel applies to this supervisor (:func:`kernel_eligible`), decided once per
        compiled state (``self._fast``, new at each reset); its buffer made where it does."""
        kept = getattr(self, "_filter_for", None)
        if kept is None or kept[0] is not self._fast:
            from controllers.fast_filter import FilterBuf
            ok = kernel_eligible(self)
            self._filter_buf = FilterBuf() if ok else None
            self._filter_for = kept = (self._fast, ok)
        return kept[1]

    def _filter_python(self, state, cmd: JointCommand, status: ControlStatus, T: np.ndarray, J: np.ndarray,
                       qd: np.ndarray, v: np.ndarray, force: float,
                       push: np.ndarray | None) -> tuple[JointCommand, ControlStatus]:
        """:meth:`_filter`'s Python reference."""
        lim = self.limits
        kinds: set[str] = set()
        qd_eff = qd
        # half-spaces n · v ≤ bound for the probe's linear velocity v: the entry into the tissue along the probe
        # axis and, in contact, along the direction the probe presses the tissue: on a tilted contact the two
        # differ, and a bound on either alone leaks a fast command's component along the other
        normals: list[np.ndarray] = [T[:3, 2]] if push is None else [T[:3, 2], push]
        bounds: list[float] = []
        for k, n in enumerate(normals):  # the governor on the last: the push, or the axis where there is none
            allowed, entry_kind = self._entry_bound(force, held=k == len(normals) - 1)
            bounds.append(allowed)
            if float(n @ v[:3]) > allowed:
                kinds.add(entry_kind)
        axis_change = held_axis_change(v[:3], normals, bounds[-1]) if "held_force" in kinds else None
        self._held_pressed = "held_force" in kinds
        change = bounded_change(v[:3], normals, bounds, axis_change) if kinds else np.zeros(3)
        p_next = T[:3, 3] + (v[:3] + change) * self.dt
        for axis in outward_directions(p_next, self.workspace, SHOULDER_HEIGHT_M,
                                       UR7E_REACH_M - lim.reach_margin_m):
            normals.append(axis)
            bounds.append(0.0)
            if float(axis @ (v[:3] + change)) > 0.0:
                kinds.add("workspace")
        if "workspace" in kinds:
            change = bounded_change(v[:3], normals, bounds, axis_change)
        change = self._slew(v, change, normals, bounds, force, kinds)
        if kinds:
            qd_eff = corrected_joint_velocity(J, qd, change)
        speed = float(np.linalg.norm(v[:3] + change))
        scale = 1.0
        if speed > lim.probe_speed_m_s:
            scale, _ = lim.probe_speed_m_s / speed, kinds.add("probe_speed")
        qd_eff = qd_eff * scale
        ratio = float(np.max(np.abs(qd_eff))) / lim.joint_speed_rad_s
        if ratio > 1.0:
            qd_eff, _ = qd_eff / ratio, kinds.add("joint_speed")
        q_next = state.q + qd_eff * self.dt
        beyond = (q_next < self._lo) | (q_next > self._hi)
        if beyond.any():
            qd_eff = np.where(beyond, 0.0, qd_eff)
            kinds.add("joint_limit")
        self._count(kinds)
        if not kinds:
            self._q_target, self._qd_sent = None, qd
            self._v_out = tuple(v[:3].tolist())
            return cmd, status
        self._v_out = tuple((J[:3] @ qd_eff).tolist())
        q_target = self._servo_target(cmd, qd, qd_eff)
        self._sync(state.q if q_target is None else q_target)
        return JointCommand(q_target, qd_eff), ControlStatus(status.ok, status.code if not status.ok else
                                                             "safety_" + "+".join(sorted(kinds)), status.detail)

    def _servo_target(self, cmd: JointCommand, qd: np.ndarray, qd_eff: np.ndarray) -> np.ndarray | None:
        """The servoj target of an overridden command (None for a speedj one), within the joint limits: the target
        the servo was sent last tick advanced by the velocity it was sent with it, so the target stays where the
        joints are and the safe velocity ``qd_eff`` goes to the servo as its feed-forward alone.

        The twin's servo (``twin.world``: PyBullet's joint motor, position gain 0.6, velocity gain 1) drives each
        joint at q̇_ff + 0.6 (q_t − q) / Δt over the step. Every controller sends q_c ← q_c + q̇ Δt, whose lead over the
        joints decays to nothing at a steady speed, so at an override's first tick the last target is the wrapped
        controller's own, ``cmd.q − q̇ Δt`` (the measured joints where it re-synchronised this tick); later ticks
        continue the supervisor's, to which the controller is synced, and hand back from it. Restarted from the
        measured joints, q + q̇_safe Δt, the target was a tick ahead and the servo ran 60 % over the safe speed for a
        tick (113 → 165 mm/s at 1.6 N, then −53 m/s²; docs/control.md, "Contact-onset transients"); advanced by the
        safe velocity instead of the last one, it ran 60 % over each change of it."""
        if cmd.q is None:
            self._qd_sent = qd_eff
            return None
        start = np.asarray(cmd.q, dtype=float) - qd * self.dt if self._q_target is None else self._q_target
        last = qd_eff if self._qd_sent is None else self._qd_sent
        self._q_target, self._qd_sent = np.clip(start + last * self.dt, self._lo, self._hi), qd_eff
        return self._q_target

    def _slew(self, v: np.ndarray, change: np.ndarray, normals: list[np.ndarray], bounds: list[float], force: float,
              kinds: set[str]) -> np.ndarray:
        """In contact the probe's commanded linear velocity ramps at ``contact_accel_m_s2`` instead of stepping
        (step 3's contact slew in the module docstring); the half-space bounds still win. Adds ``contact_slew`` to ``kinds``."""
        lim = self.limits
        if self._v_out is None or force < lim.touch_force_n:
            return change
        jump = v[:3] + change - np.asarray(self._v_out)
        step = lim.contact_accel_m_s2 * self.dt
        if float(np.linalg.norm(jump)) > step:
            change = change - jump * (1.0 - step / float(np.linalg.norm(jump)))
            change = change + half_space_change(v[:3] + change, normals, bounds)
            kinds.add("contact_slew")
        return change

    def _sync(self, q: np.ndarray) -> None:
        sync = getattr(self.controller, "sync", None)
        if sync is not None:
            sync(q)


# the filter as this module defines it, taken at import: the kernel (controllers/fast_filter.py) runs only where
# these are what a supervisor would call
FILTER_METHODS = ("_filter", "_slew", "_servo_target")
REFERENCE = {name: getattr(CommandFilter, name) for name in FILTER_METHODS}
HELPERS = {"corrected_joint_velocity": corrected_joint_velocity, "half_space_change": half_space_change,
           "outward_directions": outward_directions, "bounded_change": bounded_change,
           "held_axis_change": held_axis_change}


def kernel_eligible(sup, fused: bool = False) -> bool:
    """Whether ``controllers.fast_filter.filter_tick`` does what ``sup._filter`` would: the supervisor's checks
    compiled (``sup._fast``), its filter's methods and helpers as this module defines them (none replaced on the
    class, the instance or the module: those run the Python reference); with ``fused`` (the fused tick calls the
    kernel in place of ``sup._filter``) ``_filter`` itself too."""
    if sup._fast is None:
        return False
    names = FILTER_METHODS if fused else FILTER_METHODS[1:]
    cls, own, module = type(sup), vars(sup), globals()
    return (all(getattr(cls, n) is REFERENCE[n] and n not in own for n in names)
            and all(module[n] is f for n, f in HELPERS.items()))
