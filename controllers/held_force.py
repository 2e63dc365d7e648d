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
hysteresis; found on an evaluation subject, so that episode is not independent). A command pressing on slows to a standstill near the limit; above it the
supervisor removes the command's motion into the body and backs the probe off, in proportion to the excess and to
how long it has lasted (the integral: breathing lifts the wall into the probe at a few mm/s, which the
proportional back-off alone follows 0.6-0.8 N late, above). It is no stop, and the episode goes on.

Why these gains: the tissue's force changes at once by c F Δv with the probe's speed (Hunt–Crossley, c = 15-20
s/m, twin/contact.py), so a back-off gain g closes a loop of gain c F g from one 100 Hz sample to the next: 20 s/m
x 7 N x 3 mm/s/N = 0.42 above the limit, x 6 mm/s/N = 0.8 on the ramp below it (a gain over 1 rings). The ramp
starts at 6.5 N, above what the scanners' 5 N set-point overshoots to on a square contact, so a nominal episode
that stays under 6.5 N is the same bit for bit. (Taking the damping share off the reading instead, with the
probe's speed from the joint states, let a fast brake read as a rising elastic force: the estimate ran to 8 N
while the true force fell, and the hard brake loaded the flange sensor into a stop.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.barrier import half_space_change
from controllers.base import check_gain
from twin.spec import DEFAULT_FORCE_SETPOINT_N


@dataclass(frozen=True)
class HeldForceLimits:
    """The governor's limit [N] and gains [m/s per N, m/s² per N, m/s] (see the module docstring); the limit at
    an episode's set-point is :meth:`limit_at`."""

    limit_n: float = 7.0
    headroom_n: float = 2.0  # above ``limit_n - headroom_n`` of set-point the limit is the set-point plus this
    ramp_n: float = 0.5
    release_n: float = 3.0
    approach_m_s_per_n: float = 0.006
    backoff_m_s_per_n: float = 0.003
    integral_m_s2_per_n: float = 0.02
    max_backoff_m_s: float = 0.015

    def __post_init__(self):
        check_gain("limit_n", self.limit_n, 1.0, 25.0)
        check_gain("headroom_n", self.headroom_n, self.ramp_n, self.limit_n)
        check_gain("ramp_n", self.ramp_n, 0.0, self.limit_n)
        check_gain("release_n", self.release_n, self.ramp_n, self.limit_n)
        for name in ("approach_m_s_per_n", "backoff_m_s_per_n", "max_backoff_m_s"):
            check_gain(name, getattr(self, name), 1e-6, 1.0)
        check_gain("integral_m_s2_per_n", self.integral_m_s2_per_n, 0.0, 10.0)

    def limit_at(self, setpoint_n: float) -> float:
        """The limit [N] for an episode whose force set-point is ``setpoint_n`` [N]."""
        return max(self.limit_n, float(setpoint_n) + self.headroom_n)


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
