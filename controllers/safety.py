"""The safety supervisor: wraps any controller and filters its joint commands, and vets chunks and latencies.

Per tick, in order (each intervention is counted by kind, as events — a condition becoming active — and ticks):

1. **Protective stop** (``protective_stop``): the FT force's magnitude (all three axes: on a tilted contact the
   probe axis sees only part of it) reaches the hard limit (25 N), or the reading is one a
   real sensor cannot produce (``controllers.ft_monitor``: zeroed, stale or a saturated axis; counted as
   ``ft_zero``, ``ft_stale``, ``ft_saturated``), or, at a new 100 Hz sample above 6 N, the magnitude rose since the
   last sample faster than 150 N/s (or 8 standard deviations of the rate's measured noise, if more) beyond what the
   probe's own motion into the tissue explains for the stiffest tissue (``controllers.tissue_bound``;
   ``force_rate``: the body pushing back, a cough), or, at any 500 Hz tick, the UR's coarse flange F/T reading
   shows the same beyond its noise or the hard limit (``controllers.flange_watch``; ``flange_force``). Every one
   of these force tests reads the contact force: each reading with the tool's own inertia over the physics step it
   reflects added back (``controllers.tool_inertia``: m a of the 0.32 kg tool from the joint states; the servo's
   lurch at contact onset read 12-16 N on a 4-7 N contact and stopped presses for nothing), and the own-motion
   bounds run along that contact force's direction; or, in contact (``touch_force_n``), the probe axis turned
   more than ``max_tilt`` (90°) from the direction the probe presses the tissue (``probe_tilt``: the tissue
   presses the probe from behind its face, where a real probe's housing would touch) → latched at this very tick:
   the command becomes a retract — out of the tissue along the contact force for a force or tilt stop in contact,
   back along the probe axis (−z of probe_tip) after an F/T fault or below ``touch_force_n`` —, at ``probe_speed``
   from the start for a force stop (a rising body, a cough at up to 16 cm/s, must not outrun it) and at
   ``retract_speed`` after a tilt stop or an F/T fault, until the probe is ``retract_distance`` away from where it
   stopped, then a hold. Only ``reset`` clears it.
2. **Non-finite command** (``non_finite_command``) → hold.
3. **Entry into the tissue**, along the probe axis and, from ``touch_force_n`` on, along the direction the probe
   presses the tissue (minus the F/T force, which on a tilted contact leans away from the probe axis): at most
   the lower of two bounds of |F|.

   * **Stoppable speed** (``stoppable_speed``; ``controllers.tissue_bound``): the fastest entry whose stop, one
     reaction time later (a sample, a tick, the arm's reversal: 20 ms), leaves the stiffest, most damped tissue
     below 20 N — 139 mm/s in free space, 62 mm/s at 5 N, 43 mm/s at 7.5 N. It falls at once with the force and
     recovers at ``entry_recovery_m_s2``: a reading taken while the probe brakes misses the damping's share of
     the force, and an immediate release re-entered at 72 mm/s (24 N true) every 20 ms.
   * **Soft force limit** (``soft_force``, 15 N), a barrier: from half the soft limit on,
     ``k_b · (F_soft − |F|)`` (``soft_barrier_m_s_per_n``; 1.5 cm/s at 7.5 N, zero at the limit, a retreat of at
     most 1 cm/s above it), always the lower of the two there. A continuous bound rather than a switch: a
     position-controlled reference that keeps pushing would otherwise make the force oscillate about the limit
     (measured: 13–28 N) each time it let go.
   * **Held force** (``held_force``; ``controllers.held_force``; on by default): from 6.5 N of |F| the entry slows to
     zero at 7 N, and above 7 N the probe backs off in proportion to the excess and its integral — a governor, not
     a stop, for every policy: a cough on more than about 7.5 N held outruns the stop
     (``scripts/safety_cough_phases.py``). Above a 5 N set-point the limit is the set-point + 2 N. It bounds the
     push direction only, and its correction is along the probe axis, not the smallest change. A wrapped hybrid or
     admittance controller gets its level as a ceiling on its force target (``ForceCeiling``), so a scan on an
     oblique window holds under it instead of pressing into it.
   * **Contact slew** (``contact_slew``): in contact the commanded linear velocity changes by at most
     ``contact_accel_m_s2`` per second, the bounds above still met: a step makes the servo lurch off its path.
4. **Workspace** (``workspace``): the probe may not leave a box in base_link (nor the reach sphere) → the
   outward components of the commanded velocity are removed.

   Steps 3 and 4 change the probe's linear velocity by the smallest amount that meets every bound at once
   (``half_space_change``), and the joint velocity by the smallest change that realises it
   (``corrected_joint_velocity``; both in ``controllers.barrier``); the rest of the command is left as it was.
5. **Probe speed** (``probe_speed``) and **joint speed** (``joint_speed``) → the command is scaled down.
6. **Joint position** (``joint_limit``): a target beyond a limit (minus a margin) is clamped, that joint stopped.

Before a chunk is used (``controllers.chunk_vetting``): ``check_chunk`` rejects non-finite or out-of-range
increments and force targets (``action_rejected``), ``check_latency`` a policy answer later than the deadline
(``deadline``); the runner then holds. While the supervisor overrides a servoj command it integrates its own joint
target (re-targeting to the measured joints each tick would let a loaded arm creep): from the wrapped controller's
own last target, each tick by the velocity the servo was last sent, so the target stays where the joints are and
the safe velocity reaches the servo as its feed-forward, with no jump where the override begins (restarted from the
measured joints a tick ahead, the servo lurched: ``_servo_target``); and it re-synchronises the wrapped controller
to that target (``sync``), so the controller does not jump when the intervention ends.

With ``FORCEU_TICK=compiled`` (the default; ``twin.fast``) step 1's checks, the governor's bound, the stoppable
speed's recovery and the decision that a command needs no change run as numba kernels (``controllers.fast_safety``),
bit for bit this module's Python, which ``FORCEU_TICK=python`` runs and a supervisor with a replaced or disabled
check falls back to; a command the supervisor changes (``_filter``, steps 3–6, in ``controllers.safety_filter``) is
changed by a kernel too (``controllers.fast_filter``, to about 1e-12 of the Python reference, which ``FORCEU_TICK=python``
and a supervisor with replaced filter methods run). Around the stock position, hybrid and QP admittance laws the
checks, the law, the decision and the filter are one kernel call a tick (the admittance's two, DAQP between them:
``controllers.fast_tick``).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.barrier import contact_force_magnitude, push_direction
from controllers.base import ControlStatus, JointCommand, Reference, all_finite, hold_command
from controllers.chunk_vetting import ChunkVetting
from controllers.flange_watch import FlangeLimits, FlangeWatch
from controllers.ft_monitor import FTMonitor
from controllers.held_force import ForceCeiling, HeldForceGovernor
from controllers.safety_limits import (FORCE_RATE_NOISE_SIGMAS, SHOULDER_HEIGHT_M, UR7E_REACH_M,  # noqa: F401
                                       SafetyLimits, Workspace)  # re-exported: where callers import them from
from controllers.safety_filter import CommandFilter
from controllers.safety_stop import StopChecks
from controllers.tool_inertia import ToolInertia
from twin.fast import compiled
from twin.kinematics import RobotKinematics
from twin.spec import DEFAULT_FORCE_SETPOINT_N, SIM_DT

_NONE: frozenset = frozenset()  # no intervention this tick
class SafetySupervisor(StopChecks, ChunkVetting, CommandFilter):
    """A Controller that wraps another and makes its commands safe (see the module docstring).

    Args:
        controller: the wrapped controller.
        kinematics: the arm's model (defaults to the controller's).
        limits: thresholds; workspace: optional box for the probe in base_link.
        force_setpoint_n: the episode's force set-point [N], which the held-force governor's limit follows.

    Attributes:
        interventions: events per kind; intervention_ticks: ticks per kind; protective_stops: latched stops;
        stopped: a protective stop is active; retracted: its retract is complete.
    """

    def __init__(self, controller, kinematics: RobotKinematics | None = None, limits: SafetyLimits | None = None,
                 workspace: Workspace | None = None, dt_s: float = SIM_DT,
                 force_setpoint_n: float = DEFAULT_FORCE_SETPOINT_N):
        self.controller = controller
        self.kin = kinematics or getattr(controller, "kin", None) or RobotKinematics()
        self.limits = limits or SafetyLimits()
        self.workspace = workspace
        self.dt = dt_s
        self._lo = self.kin.q_lower + self.limits.joint_margin_rad
        self._hi = self.kin.q_upper - self.limits.joint_margin_rad
        self._lo_list, self._hi_list = self._lo.tolist(), self._hi.tolist()
        self.interventions: dict[str, int] = {}
        self.intervention_ticks: dict[str, int] = {}
        self._active: set[str] = set()
        self.protective_stops = 0
        self.stopped = self.retracted = False
        self.stop_cause: str | None = None  # "force", "tilt" or the F/T fault that stopped the arm
        self._compiled = compiled()  # the checks' kernels where they apply (controllers/fast_safety.py), at reset
        self._fast = self._fused = None
        self._ft_monitor = FTMonitor()
        self._flange_watch = FlangeWatch(self.limits.flange or FlangeLimits(), self.limits.tissue)
        # the tool's inertial load, added back to both readings before the force checks (None: the raw readings)
        self._tool_inertia: ToolInertia | None = ToolInertia()
        self._held = None if self.limits.held is None else HeldForceGovernor(self.limits.held, dt_s, force_setpoint_n)
        install = getattr(controller, "set_force_ceiling", None)  # the force loops keep |F| under the governor
        if install is not None:
            held = self.limits.held
            install(None if held is None else ForceCeiling(held.loop_level_at(force_setpoint_n), dt_s,
                                                           held.loop_share_hz, self.limits.touch_force_n))

    def _synced(self, name: str):
        if self._fast is not None:  # the compiled checks hold the state: write it back before it is read
            from controllers.fast_safety import sync_python
            sync_python(self)
        return getattr(self, name)

    def _setter(name: str):
        return lambda self, value: setattr(self, name, value)

    ft_monitor = property(lambda self: self._synced("_ft_monitor"), _setter("_ft_monitor"),
                          doc="The F/T health monitor (``controllers.ft_monitor.FTMonitor``).")
    flange_watch = property(lambda self: self._synced("_flange_watch"), _setter("_flange_watch"),
                            doc="The flange channel's check (``controllers.flange_watch.FlangeWatch``).")
    tool_inertia = property(lambda self: self._synced("_tool_inertia"), _setter("_tool_inertia"),
                            doc="The tool's inertial load added back to both readings (None: the raw readings).")
    held = property(lambda self: self._synced("_held"), _setter("_held"),
                    doc="The held-force governor (``controllers.held_force``), or None.")
    del _setter

    @property
    def workspace(self) -> Workspace | None:
        """The box the probe_tip must stay in (base_link), or None."""
        return self._workspace

    @workspace.setter
    def workspace(self, box: Workspace | None) -> None:
        self._workspace = box
        self._box = None if box is None else (np.asarray(box.lower, float).tolist(),
                                              np.asarray(box.upper, float).tolist())
        self._box_arr = np.zeros(7) if box is None else np.array([*self._box[0], *self._box[1], 1.0])

    @property
    def force_setpoint_n(self) -> float:
        """The force set-point the wrapped controller regulated this tick [N]: the target it was given, capped by
        the governor's ceiling where it is on; NaN for a controller without a force loop or out of force mode."""
        return getattr(self.controller, "force_setpoint_n", math.nan)

    @property
    def name(self) -> str:
        """The wrapped controller's name."""
        return self.controller.name

    def chunk_anchor(self, T_base_measured: np.ndarray, T_base_reference: np.ndarray) -> np.ndarray:
        """The wrapped controller's chunk anchor (the measured pose unless it defines one)."""
        anchor = getattr(self.controller, "chunk_anchor", None)
        return T_base_measured if anchor is None else anchor(T_base_measured, T_base_reference)

    def reset(self, state) -> None:
        """Clear the stop and the counters; reset the wrapped controller."""
        self.controller.reset(state)
        self.interventions, self.intervention_ticks, self._active = {}, {}, set()
        self.protective_stops = 0
        self.stopped = self.retracted = False
        self.stop_cause = None
        tilt = self.limits.max_tilt_rad
        self._cos_tilt = None if tilt is None else math.cos(tilt)
        self._retract_speed = 0.0
        self._tick = 0
        self._entry_cap = math.inf  # the stoppable speed as the supervisor lets it recover [m/s]
        self._stoppable = (math.nan, 0.0)  # (|F|, its stoppable speed) of the last solve
        self._last_sample = None  # (tick, |F|, probe position, velocity) at the last F/T sample
        self._v_out: tuple | None = None  # the probe's linear velocity as last commanded [m/s]
        self._held_bound = None  # the held-force governor's entry bound this tick [m/s], None: not acting
        self._held_pressed = False  # the last tick's command pressed against it
        if self._held is not None:
            self._held.reset()
        self._ft_monitor.reset()
        self._flange_watch.reset()
        self._ft_raw = None  # the last FT 300-S sample's force, as read [N]
        self._ft_contact = None  # that sample with the tool's inertia over its step added back [N]
        if self._tool_inertia is not None:
            self._tool_inertia.reset()
        self._hold_q = None
        self._q_target = None  # the supervisor's own servoj target while it overrides
        self._qd_sent = None  # the joint velocity the servo was sent last tick (servoj's feed-forward)
        self._fast = self._fused = None
        if self._compiled:
            from controllers.fast_safety import FastChecks, eligible
            from controllers.fast_tick import fused_for
            self._fast = FastChecks(self) if eligible(self, REFERENCE_CHECKS) else None
            self._fused = fused_for(self)  # the controller's law inside the same kernel call, where it can be

    # ------------------------------------------------------------------ counting
    def _count(self, kinds: set[str]) -> None:
        for kind in kinds:
            self.intervention_ticks[kind] = self.intervention_ticks.get(kind, 0) + 1
            if kind not in self._active:
                self.interventions[kind] = self.interventions.get(kind, 0) + 1
        self._active = kinds

    def count_event(self, kind: str) -> None:
        """Count one intervention outside the tick filter (chunk rejections, deadlines)."""
        self.interventions[kind] = self.interventions.get(kind, 0) + 1

    # ------------------------------------------------------------------ the tick
    def compute(self, state, ref: Reference) -> tuple[JointCommand, ControlStatus]:
        """The wrapped controller's command for this tick, made safe."""
        return self._compute(state, ref, None)

    def compute_sampled(self, state, smoother) -> tuple[JointCommand, ControlStatus]:
        """``compute(state, smoother.reference())`` — the episode loop's call: where the fused kernel runs
        (``controllers.fast_tick``) it samples the smoother's reference itself, the same arithmetic; a
        ``compute`` replaced on the class (a script's recorder) is called as before."""
        if self._fused is None or self.stopped or smoother._fast is None or type(self).compute is not _COMPUTE:
            return self.compute(state, smoother.reference())
        return self._compute(state, None, smoother)

    def _compute(self, state, ref: Reference | None, smoother) -> tuple[JointCommand, ControlStatus]:
        """:meth:`compute` at ``ref``, or at ``smoother``'s reference (sampled in the fused kernel: only where it
        runs, :meth:`compute_sampled`)."""
        lim = self.limits
        T, J = self.kin.forward_and_jacobian(state.q)
        magnitude = contact_force_magnitude(state)
        self._tick += 1
        if self._fused is not None and not self.stopped:  # checks, law and decision in one kernel call
            done = self._fused.tick(self, state, ref, smoother, T, J, magnitude)
            if done[0] is not None:
                return done
            fault, contact = done[1], done[2]  # the checks found a stop: latched below as the reference does
        else:
            fault, contact = self._force_checks(state, T, J, magnitude)
            if (fault is None and not self.stopped and self._cos_tilt is not None and lim.touch_force_n <= contact
                    < lim.hard_force_n and self._tilted(state, contact)):
                fault = "probe_tilt"
        if not self.stopped and (contact >= lim.hard_force_n or fault is not None):
            self.stopped, self.protective_stops = True, self.protective_stops + 1
            self.stop_cause = ("force" if fault in (None, "force_rate", "flange_force")
                               else "tilt" if fault == "probe_tilt" else fault)
            self._stop_point, self._stop_out = T[:3, 3].copy(), self._outward(state, T, contact)
            # a force stop gets out of the way at once and at full speed: a body that rises into the probe (a cough,
            # up to 0.16 m/s) outran the 13 cm/s of a retract that scaled with the force above the soft limit, and a
            # retract that slowed with the force let it catch up and press again (25 -> 12 -> 29 N)
            self._retract_speed = lim.probe_speed_m_s if self.stop_cause == "force" else lim.retract_speed_m_s
            if fault is not None:
                self.count_event(fault)
        if self.stopped:
            self._v_out = None
            self._count({"protective_stop"})
            return (self._retract(state, T, J),
                    ControlStatus(False, "protective_stop", f"force {magnitude:.1f} N"))
        cmd, status = self.controller.compute(state, smoother.reference() if ref is None else ref)
        return self._checked(state, cmd, status, T, J, magnitude)

    def _checked(self, state, cmd: JointCommand, status: ControlStatus, T: np.ndarray, J: np.ndarray,
                 magnitude: float) -> tuple[JointCommand, ControlStatus]:
        """The wrapped controller's command made safe: a non-finite one held, else the decision and, where it does
        not leave the command alone, :meth:`_filter`."""
        qd = np.asarray(cmd.qd, dtype=float)
        if not all_finite(qd.tolist()) or (cmd.q is not None and not all_finite(np.asarray(cmd.q, float).tolist())):
            self._count({"non_finite_command"})
            self._sync(state.q)
            self._v_out, self._qd_sent = (0.0, 0.0, 0.0), np.zeros(6)
            return hold_command(state), ControlStatus(False, "non_finite_command")
        # the motion the command asks for: its joint velocity (servoj's feed-forward dominates the UR-like servo;
        # the target's sub-micrometre lead over the measured joints is no intent of its own)
        if self._fast is not None:  # the command's twist J q̇ and the decision in one kernel call
            push, alone, v = self._fast.decision(self, state, T, J, qd, magnitude)
        else:
            v = J @ qd
            push, alone = self._decide(state, T, J, v, qd, magnitude)
        if alone:
            self._count(_NONE)
            self._q_target, self._qd_sent = None, qd
            self._v_out = tuple(v[:3].tolist())
            return cmd, status
        return self._filter(state, cmd, status, T, J, qd, v, magnitude, push)

    def _decide(self, state, T: np.ndarray, J: np.ndarray, v: np.ndarray, qd: np.ndarray,
                magnitude: float) -> tuple[np.ndarray | None, bool]:
        """(the push direction from ``touch_force_n`` on, else None; whether :meth:`_filter` would leave the command
        alone): the governor's bound, the stoppable speed's recovery and :meth:`_no_intervention`; the Python
        reference of ``controllers.fast_safety.decision``, which :meth:`compute` calls instead where the kernels
        apply."""
        lim = self.limits
        push = push_direction(state, T) if magnitude >= lim.touch_force_n else None
        self._held_bound = None if self._held is None else self._held_entry(magnitude, push, T)
        self._held_pressed = False
        if magnitude != self._stoppable[0]:  # the reading is held between 100 Hz samples: solve once per sample
            self._stoppable = (magnitude, lim.tissue.stoppable_speed_m_s(magnitude))
        self._entry_cap = min(self._stoppable[1], self._entry_cap + lim.entry_recovery_m_s2 * self.dt)
        return push, self._no_intervention(state, T, v, qd, magnitude, push)

    def _held_entry(self, force: float, push: np.ndarray | None, T: np.ndarray) -> float | None:
        """This tick's held-force bound [m/s] along the push (the axis where there is none), or None: the
        governor's, but in contact never more than ``contact_accel_m_s2`` below the speed last commanded along it.
        A press reaching the ramp between two 100 Hz samples (1.5 N a sample at 45 mm/s) met a back-off at once:
        the probe braked from 40 mm/s in a tick, the tool's inertia read on the flange sensor as 25.7 N over the
        contact's 7.4 N, a false ``flange_force`` stop (5 of 10 fast presses, evaluation subjects 500-504)."""
        bound = self._held.update(force, self._held_pressed)
        if bound is None or self._v_out is None or force < self.limits.touch_force_n:
            return bound
        n = T[:3, 2] if push is None else push
        a0, a1, a2 = self._v_out
        last = float(n[0]) * a0 + float(n[1]) * a1 + float(n[2]) * a2
        return max(bound, last - self.limits.contact_accel_m_s2 * self.dt)

    def _entry_bound(self, force: float, held: bool = True) -> tuple[float, str]:
        """(the fastest the probe may enter the tissue at |F| = ``force`` [m/s], the kind that sets it): the
        stoppable speed (step 3, ``stoppable_speed``), from half the soft limit on the barrier (``soft_force``; a
        retreat of at most 1 cm/s above the limit), and with ``held`` the held-force governor (``held_force``), the
        lowest. The governor bounds the push direction only (the probe axis where there is none): it holds the
        force, which lies along the push (see ``controllers.held_force.held_axis_change``)."""
        lim = self.limits
        allowed, kind = self._entry_cap, "stoppable_speed"
        if force >= 0.5 * lim.soft_force_n:
            barrier = max(-0.01, lim.soft_barrier_m_s_per_n * (lim.soft_force_n - force))
            if barrier <= allowed:
                allowed, kind = barrier, "soft_force"
        if held and self._held_bound is not None and self._held_bound < allowed:
            allowed, kind = self._held_bound, "held_force"
        return allowed, kind

    def _no_intervention(self, state, T: np.ndarray, v: np.ndarray, qd: np.ndarray, force: float,
                         push: np.ndarray | None) -> bool:
        """Whether :meth:`_filter` would leave the command alone — the common case, decided on Python floats
        with the same operations as ``_filter``'s numpy (element-wise, and dot products summed in order as numpy
        sums them), so the decision is the same; anything near a limit goes through ``_filter`` itself."""
        lim, dt = self.limits, self.dt
        (_, _, z0, p0), (_, _, z1, p1), (_, _, z2, p2), _ = T.tolist()
        v0, v1, v2, *_ = v.tolist()
        if self._v_out is not None and force >= lim.touch_force_n:
            a0, a1, a2 = self._v_out
            if (v0 - a0) ** 2 + (v1 - a1) ** 2 + (v2 - a2) ** 2 > (lim.contact_accel_m_s2 * dt) ** 2:
                return False
        if z0 * v0 + z1 * v1 + z2 * v2 > self._entry_bound(force, held=push is None)[0]:
            return False
        if push is not None:
            d0, d1, d2 = push.tolist()
            if d0 * v0 + d1 * v1 + d2 * v2 > self._entry_bound(force)[0]:
                return False
        n0, n1, n2 = p0 + v0 * dt, p1 + v1 * dt, p2 + v2 * dt
        if self.workspace is not None:
            (l0, l1, l2), (u0, u1, u2) = self._box
            if not (l0 <= n0 <= u0 and l1 <= n1 <= u1 and l2 <= n2 <= u2):
                return False
        r2 = n2 - SHOULDER_HEIGHT_M
        if math.sqrt(n0 * n0 + n1 * n1 + r2 * r2) > UR7E_REACH_M - lim.reach_margin_m:
            return False
        if math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) > lim.probe_speed_m_s:
            return False
        qds = qd.tolist()
        if max(map(abs, qds)) / lim.joint_speed_rad_s > 1.0:
            return False
        return all(lo <= q + x * dt <= hi for q, x, lo, hi in zip(state.q.tolist(), qds, self._lo_list, self._hi_list))


_COMPUTE = SafetySupervisor.compute  # compute_sampled defers to a compute replaced on the class

# the checks as this module defines them, taken at import (before any test's patch or script's subclass): the
# compiled checks (controllers/fast_safety.py) run only where these are what a supervisor would call
REFERENCE_CHECKS = {**{name: getattr(SafetySupervisor, name) for name in (
    "_force_checks", "_body_pushes", "_probe_motion", "_held_entry", "_entry_bound", "_no_intervention", "_decide")},
    "FTMonitor.check": FTMonitor.check, "FlangeWatch.check": FlangeWatch.check,
    "ToolInertia.update": ToolInertia.update, "HeldForceGovernor.update": HeldForceGovernor.update}
