"""The held-force governor: a cap on the contact force a policy may hold, whatever the policy (issue 35).

A cough on a probe held still is met by a protective stop 10-12 ms after its onset (``controllers.flange_watch``);
what the tissue presses by then grows with the force held before it. ``scripts/safety_cough_phases.py --forces
3,5,7,8`` (bare tissue, the probe on position control, every onset phase against the 100 Hz clock) gives the
worst true peak 23.3 N for 7 N held and 26.3 N for 8 N (docs/control.md, "Safety evaluation"): about 3 N of peak
per newton held, 25 N crossed at about 7.6 N held. A scanner regulating its probe-axis force to 5 N on an oblique
window holds 7.7-10.1 N of magnitude; a learned policy may ask for 15 N. The limit is 7 N, not 7.5: breathing
lifts the wall into the probe at up to ~6 mm/s, which a proportional back-off alone (3 mm/s/N, the first version's
7.5 N limit, no integral) followed 0.6-0.8 N late (held 8.1-8.3 N, tuning subject 302).

The limit follows the episode's set-point (the operator's, never a chunk's force target: a policy may ask for 15
N): ``max(limit_n, set-point + headroom_n)``, 7 N up to the default 5 N, 10 N for an 8 N scan, so a scan at a
set-point the operator chose is not capped below it. Above 5 N the governor then caps only what a policy presses
beyond its set-point; a cough on a scan held at 8 N can still pass 25 N (26.3 N at the worst onset phase,
``scripts/safety_cough_phases.py``), which no cap that lets the scan through can prevent.

The governor is a bound on the probe's speed into the tissue along the direction it presses the tissue (along
its axis before a contact), from what the arm senses: the FT 300-S's force magnitude (the supervisor's
``contact_force_magnitude``; never the twin's truth); the supervisor meets it by taking motion off the probe axis
(``held_axis_change``). With e the magnitude less the limit, once e > -``ramp_n``:

    bound = -(g e + I),   g = approach_m_s_per_n below the limit, backoff_m_s_per_n above it,
    I = integral of integral_m_s2_per_n · e dt, clamped to [0, max_backoff_m_s]; below the limit it only runs
        negative (to -max_backoff_m_s) while the last tick's command pressed against the bound, and over the
        limit it restarts from 0 if negative,

at most ``max_backoff_m_s`` of retreat; once engaged, the bound holds down to ``release_n`` below the limit (4 N),
not the ramp's 6.5 N: released at 6.5 N, a controller that wants more force (the admittance scanner on an
oblique window, its probe axis at 3.5 N) re-entered at up to the stoppable speed, 50 mm/s, and the force cycled
5.2-8.3 N at 25 Hz — a cough at the cycle's top reached 26.2 N (evaluation subject 417, task 3, before the
hysteresis; found on an evaluation subject, so that episode is not independent). A command pressing on slows to a
standstill near the limit; above it the supervisor removes the command's motion into the body and backs the probe
off, in proportion to the excess and to how long it has lasted (the integral: breathing lifts the wall into the
probe at a few mm/s, which the proportional back-off alone follows 0.6-0.8 N late, above). It is no stop, and the
episode goes on. In contact the bound never asks more than the supervisor's contact slew (2 m/s²) below the speed
last commanded: a fast press reaching the ramp between two 100 Hz samples otherwise braked in a tick, and the tool's
inertia read as a false ``flange_force`` stop (``controllers.safety``, ``_held_entry``).

The force loops (hybrid, admittance) take the governor's level as a ceiling (:class:`ForceCeiling`): while it is on
they regulate the probe axis to at most the share of |F| it carries times the engage level less ``loop_margin_n``,
so on an oblique window they hold less than the asked probe-axis force rather than press into the governor.

Why these gains: the tissue's force changes at once by c F Δv with the probe's speed (Hunt–Crossley, c = 15-20
s/m, twin/contact.py), so a gain g closes a loop of gain c F g from one 100 Hz sample to the next: 20 s/m x 7 N x
3 mm/s/N = 0.42, on either side of the limit (a gain over 1 rings). The ramp's gain was 6 mm/s/N (0.84 by that
count), and on task 3's oblique window it rang: the FT 300-S's |F| alternated 5.2 <-> 8.5 N from one sample to the
next (50 Hz, the sample clock's limit), |F| reached 8.4-9.5 N over the 7 N limit, and the admittance scanner's
hold missed 0.5 N RMSE on 11 of 51 training subjects (subjects 0-9 and 20-60, ``scripts/safety_held_hold.py``),
each of them with |F| past 8.4 N. The count leaves out what the correction along the probe axis, 50 degrees off
the push, does to the curved face's deepest point, so 0.84 was no margin; at the back-off's 3 mm/s/N (a margin
of 2 by the count) none missed and |F| stayed under 7.5 N (docs/control.md, "The held-force governor"). The ramp
starts at 6.5 N, above what the scanners' 5 N set-point overshoots to on a square contact, so a nominal episode
that stays under 6.5 N is the same bit for bit. (Taking the damping share off the reading instead, with the
probe's speed from the joint states, let a fast brake read as a rising elastic force: the estimate ran to 8 N
while the true force fell, and the hard brake loaded the flange sensor into a stop.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.barrier import half_space_change
from controllers.base import Reference, check_gain
from twin.spec import DEFAULT_FORCE_SETPOINT_N


@dataclass(frozen=True)
class HeldForceLimits:
    """The governor's limit [N] and gains [m/s per N, m/s² per N, m/s] (see the module docstring); the limit at
    an episode's set-point is :meth:`limit_at`."""

    limit_n: float = 7.0
    headroom_n: float = 2.0  # above ``limit_n - headroom_n`` of set-point the limit is the set-point plus this
    ramp_n: float = 0.5
    release_n: float = 3.0
    approach_m_s_per_n: float = 0.003  # 0.006 rang at 50 Hz on task 3 (the module docstring)
    backoff_m_s_per_n: float = 0.003
    integral_m_s2_per_n: float = 0.02
    max_backoff_m_s: float = 0.015
    # the force loops' ceiling (ForceCeiling): |F| held this far under the ramp's start, the share filter's cutoff
    loop_margin_n: float = 0.5
    loop_share_hz: float = 1.0

    def __post_init__(self):
        check_gain("limit_n", self.limit_n, 1.0, 25.0)
        check_gain("headroom_n", self.headroom_n, self.ramp_n, self.limit_n)
        check_gain("ramp_n", self.ramp_n, 0.0, self.limit_n)
        check_gain("release_n", self.release_n, self.ramp_n, self.limit_n)
        for name in ("approach_m_s_per_n", "backoff_m_s_per_n", "max_backoff_m_s"):
            check_gain(name, getattr(self, name), 1e-6, 1.0)
        check_gain("integral_m_s2_per_n", self.integral_m_s2_per_n, 0.0, 10.0)
        check_gain("loop_margin_n", self.loop_margin_n, 0.0, self.limit_n - self.ramp_n - 1.0)
        check_gain("loop_share_hz", self.loop_share_hz, 0.01, 50.0)

    def limit_at(self, setpoint_n: float) -> float:
        """The limit [N] for an episode whose force set-point is ``setpoint_n`` [N]."""
        return max(self.limit_n, float(setpoint_n) + self.headroom_n)

    def loop_level_at(self, setpoint_n: float) -> float:
        """The contact-force magnitude [N] the force loops keep under (:class:`ForceCeiling`) at ``setpoint_n``:
        where the governor starts acting (the limit less its ramp) less ``loop_margin_n``."""
        return self.limit_at(setpoint_n) - self.ramp_n - self.loop_margin_n


class HeldForceGovernor:
    """The governor's state: one :meth:`update` per 500 Hz tick gives that tick's bound.

    Args:
        limits: the limit and gains; dt_s: the tick [s]; setpoint_n: the episode's force set-point [N].
    """

    def __init__(self, limits: HeldForceLimits, dt_s: float, setpoint_n: float = DEFAULT_FORCE_SETPOINT_N):
        self.limits, self.dt = limits, float(dt_s)
        self.limit_n = limits.limit_at(setpoint_n)  # [N]
        self.reset()

    def reset(self) -> None:
        """Forget the integral and the engagement."""
        self.integral_m_s = 0.0
        self.engaged = False

    def update(self, force_n: float, pressing: bool = False) -> float | None:
        """The fastest the probe may enter the tissue this tick at the sensed contact-force magnitude ``force_n``
        [N] (m/s; negative: it must back off at that speed), or None where the governor does not act: below the
        ramp, and once engaged below ``limit_n - release_n``. ``pressing``: the last tick's command pressed
        against the bound; then the integral also runs below the limit (negative: more entry allowed), so a
        command held at the bound settles at the limit, not on the ramp."""
        lim = self.limits
        excess = force_n - self.limit_n
        self.engaged = excess >= -(lim.release_n if self.engaged else lim.ramp_n)
        if not self.engaged:
            self.integral_m_s = 0.0
            return None
        if excess > 0.0:  # over the limit the back-off starts at once: an advance the integral allowed is dropped
            base, low = max(0.0, self.integral_m_s), 0.0
        else:
            base, low = self.integral_m_s, -lim.max_backoff_m_s if pressing else min(0.0, self.integral_m_s)
        self.integral_m_s = min(lim.max_backoff_m_s, max(low, base + lim.integral_m_s2_per_n * excess * self.dt))
        gain = lim.approach_m_s_per_n if excess <= 0.0 else lim.backoff_m_s_per_n
        return max(-lim.max_backoff_m_s, -(gain * excess + self.integral_m_s))


class ForceCeiling:
    """The force loops' side of the governor: the probe-axis force target capped so that the sensed contact-force
    magnitude stays under the governor's engage level less a margin (``HeldForceLimits.loop_level_at``, 6.0 N at
    the default 5 N set-point), so the loop and the governor do not pull against each other on an oblique window.

    The probe axis carries a share s = F_axis / |F| of the FT 300-S's force (0.59-0.69 over task 3's hold, training
    subjects 0-9, hybrid scanner); a loop holding F_axis at the asked F_d holds |F| = F_d / s (7.4-8.6 N for 5 N
    there). The loop is given min(F_d, c) instead, c following the goal s̄ · level, s̄ the share low-passed at
    ``cutoff_hz`` (read from ``read_n`` of |F| on: at 1 N one sample's share is ±0.1; started at a contact's first
    sample, forgotten out of contact, below ``touch_n``). c follows a goal below it at once, at up to ``down_n_s``
    (the smoother's force-rate limit: a step of the target is a spike of the hybrid's feed-forward), a goal above it
    at ``up_n_s``, and neither within ``deadband_n``: both force loops' integrators pause 0.3 s after any target
    move over 1 mN a tick (``controllers.base.ForceIntegral``, and the compiled law alike), and a ceiling that
    followed the filtered share's drift tick by tick held the probe axis 0.4 N over it with the integrator never
    running (training subject 0, task 3); 0.4 N/s stays under that, and the deadband is five standard deviations of
    the filtered goal's noise under the FT 300-S's 0.1 N (a settled ceiling does not move at all:
    tests/controllers/test_controllers_force_ceiling.py). Where the share falls faster than c follows (at a
    contact's onset on task 3 it falls from ~0.7 to ~0.6 as the force builds), |F| passes the level for about a
    second and the governor bounds it.

    Args:
        level_n: the |F| to keep under [N]; dt_s: the tick [s]; cutoff_hz: the share's low-pass [Hz];
        touch_n: |F| below which the contact is over [N].
    """

    read_n, down_n_s, up_n_s, deadband_n = 2.0, 20.0, 0.4, 0.1

    def __init__(self, level_n: float, dt_s: float, cutoff_hz: float = 1.0, touch_n: float = 1.0):
        self.level_n = check_gain("level_n", level_n, 0.5, 25.0)
        self.dt = float(dt_s)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * check_gain("cutoff_hz", cutoff_hz, 0.01, 0.5 / dt_s) * dt_s)
        self.touch_n = check_gain("touch_n", touch_n, 0.01, self.read_n)
        self.reset()

    def reset(self) -> None:
        """No contact seen: the share unknown, the ceiling at the level."""
        self.share = math.nan
        self.ceiling_n = self.level_n
        self._falling = False  # c is moving down onto its goal

    def update(self, wrench) -> float:
        """Feed this tick's FT 300-S reading (``wrench``: force on the tool in probe axes first [N]); returns the
        ceiling on the probe-axis target [N]."""
        fx, fy, fz = float(wrench[0]), float(wrench[1]), float(wrench[2])
        magnitude = math.sqrt(fx * fx + fy * fy + fz * fz)
        if magnitude < self.touch_n:
            self.share = math.nan
        elif magnitude >= self.read_n:
            s = max(0.0, -fz) / magnitude
            self.share = s if math.isnan(self.share) else self.share + self.alpha * (s - self.share)
        goal = self.level_n if math.isnan(self.share) else self.level_n * self.share
        c = self.ceiling_n
        if goal < c - self.deadband_n or (self._falling and goal < c):
            c, self._falling = max(goal, c - self.down_n_s * self.dt), True
        else:
            self._falling = False
            if goal > c + self.deadband_n:
                c = min(goal, c + self.up_n_s * self.dt)
        self.ceiling_n = c
        return c

    def reference(self, ref: Reference, wrench, setpoint_n: float, touching: bool) -> Reference:
        """``ref`` with its force target capped at this tick's ceiling (:meth:`update`). A reference without a
        target (NaN: the controller holds ``setpoint_n`` [N] in force mode) gets the ceiling as its target only
        while ``touching`` (the loop's filtered force above its contact threshold, where it is in force mode
        whatever the target) and the ceiling is below the set-point."""
        ceiling = self.update(wrench)
        target = ref.force_n
        if target == target:  # not NaN
            return ref if target <= ceiling else ref._replace(force_n=ceiling)
        return ref._replace(force_n=ceiling) if touching and ceiling < setpoint_n else ref


def capped_compute(controller, state, ref: Reference):
    """One tick of a force loop (``controllers.hybrid``, ``controllers.admittance``) under its ceiling: ``ref``
    capped by ``controller.force_ceiling`` where one is installed, ``controller._law`` run on it, and
    ``controller.force_setpoint_n`` set to the target it regulated [N] (the reference's, its own set-point where
    the reference has none; NaN out of force mode). Returns the law's (command, status)."""
    ref = capped_reference(controller, state, ref)
    out = controller._law(state, ref)
    keep_setpoint(controller, ref)
    return out


def capped_reference(controller, state, ref: Reference) -> Reference:
    """``ref`` capped by ``controller.force_ceiling`` where one is installed (:meth:`ForceCeiling.reference`)."""
    ceiling = controller.force_ceiling
    if ceiling is None:
        return ref
    return ceiling.reference(ref, state.wrench, controller.setpoint, controller.force_n > controller.contact_on)


def keep_setpoint(controller, ref: Reference) -> None:
    """``controller.force_setpoint_n``: the target the law regulated at ``ref`` [N] (the reference's, its own
    set-point where the reference has none; NaN out of force mode)."""
    target = ref.force_n
    controller.force_setpoint_n = ((target if target == target else controller.setpoint) if controller.force_mode
                                   else math.nan)


def bounded_change(v: np.ndarray, normals: list[np.ndarray], bounds: list[float],
                   axis_change: np.ndarray | None) -> np.ndarray:
    """The smallest change of ``v`` [m/s] that meets every half-space, after the governor's axis correction
    where it acts (``held_axis_change``)."""
    if axis_change is None:
        return half_space_change(v, normals, bounds)
    return axis_change + half_space_change(v + axis_change, normals, bounds)


def held_axis_change(v: np.ndarray, normals: list[np.ndarray], bound: float) -> np.ndarray | None:
    """The held-force governor's correction of the linear velocity ``v`` [m/s]: along the probe axis
    (``normals[0]``, where a force loop presses) only, the least that meets ``bound`` along the push
    (``normals[-1]``), or None where the push lies within 72 degrees of across the axis (then the smallest
    change, along the push). That smallest change turned a force loop's press along the axis into a slide
    along the skin: on task 3's oblique window, the push 50 degrees off the axis, the hybrid scanner's sweep
    drifted and never ended (training subject 5, 40 s; tests/controllers/test_controllers_scanners.py)."""
    axis, push = normals[0], normals[-1]
    cos = float(push @ axis)
    if cos < 0.3:
        return None
    return -max(0.0, (float(push @ v) - bound) / cos) * axis
