"""The safety supervisor's thresholds (``SafetyLimits``) and workspace box, apart from the supervisor that applies them
(``controllers.safety``, whose module docstring says what each check does and why; it re-exports these names)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from controllers.base import check_gain
from controllers.flange_watch import FlangeLimits
from controllers.held_force import HeldForceLimits
from controllers.tissue_bound import TissueBound
from twin.spec import HARD_FORCE_LIMIT_N, SOFT_FORCE_LIMIT_N

UR7E_REACH_M = 0.85
SHOULDER_HEIGHT_M = 0.1625  # d1 of the UR7e (docs/design.md, "The UR7e arm")
# a force_rate stop also needs more than 8 standard deviations of the rate's noise (controllers.ft_monitor): a fixed
# threshold is 2 under five times the FT 300-S's noise, where 150 N/s stopped 4 of 6 VLA episodes for nothing
FORCE_RATE_NOISE_SIGMAS = 8.0


@dataclass(frozen=True)
class SafetyLimits:
    """Thresholds of the supervisor (forces [N], distances [m], angles [rad], speeds per second, times [s])."""

    hard_force_n: float = HARD_FORCE_LIMIT_N
    soft_force_n: float = SOFT_FORCE_LIMIT_N
    retract_distance_m: float = 0.02
    retract_speed_m_s: float = 0.03  # after an F/T fault; a force stop retracts at ``probe_speed_m_s``
    # a stop when the force rises this fast above ``force_rate_from_n``: ten times the sensor's noise on the 10 ms
    # rate and five times the fastest rise a scan makes (a probe sliding up a slope, deep breathing: <= 30 N/s);
    # a cough's first 10 ms already exceed it, and each 10 ms of waiting let the true force climb 5-10 N
    force_rate_stop_n_per_s: float = 150.0
    force_rate_from_n: float = 6.0
    ft_monitor: bool = True  # watch the F/T reading for faults (controllers.ft_monitor)
    joint_margin_rad: float = 0.01
    joint_speed_rad_s: float = 2.0
    probe_speed_m_s: float = 0.25
    max_step_m: float = 0.02  # one 15 Hz increment: 0.3 m/s
    max_step_rad: float = 0.3
    max_force_target_n: float = SOFT_FORCE_LIMIT_N
    deadline_s: float = 1.0
    reach_margin_m: float = 0.03
    soft_barrier_m_s_per_n: float = 0.002
    tissue: TissueBound = TissueBound()  # the stiffest tissue: the stoppable speed, the own force change
    touch_force_n: float = 1.0  # from this |F| on the push direction is bounded too (10 times the sensor's noise)
    # the stoppable speed falls at once with a rising force but comes back at most this fast: a reading taken while
    # the probe brakes or backs off misses the damping's share and understates the elastic force (measured: a
    # 7 N reading over 9 N elastic; releasing at once re-entered at 72 mm/s, 24 N true, every 20 ms)
    entry_recovery_m_s2: float = 1.0
    # in contact the commanded linear velocity changes by at most this much per second: a step (a chunk re-anchored
    # after the barrier held its reference 4 cm deep: +1 -> -43 mm/s in a tick) made the servo lurch sideways at
    # 123 mm/s into an obese flank, 27 N true
    contact_accel_m_s2: float = 2.0
    flange: FlangeLimits | None = FlangeLimits()  # the 500 Hz check on the flange F/T reading (None: off)
    # the held-force governor, 7 N, on by default (off: held=None, EpisodeSpec.held_force=False, a protocol's
    # "held_force": false): safety wins over the 5 N probe-axis hold on oblique windows; the hybrid and admittance
    # loops keep |F| under it (controllers.held_force.ForceCeiling), so on task 3 they hold 3.5-4.1 N on the axis
    held: HeldForceLimits | None = HeldForceLimits()
    # in contact (|F| >= touch_force_n) the probe axis may turn at most this far from the direction it presses the
    # tissue, else a protective stop (``probe_tilt``; None: off). Past 90 deg the tissue presses the probe from
    # behind its face, where a real probe's housing, not its face, is on the skin and the twin's face-only contact
    # model no longer holds (docs/twin.md, "The contact chatter"); ordinary scans stay within 57-67 deg of the push
    # (docs/results/tilt-survey/), the two defects that reached it were at 118-124 deg (docs/control.md, "The tilt bound")
    max_tilt_rad: float | None = math.pi / 2

    def __post_init__(self):
        check_gain("soft_force_n", self.soft_force_n, 0.5, self.hard_force_n)
        check_gain("hard_force_n", self.hard_force_n, 1.0, 300.0)
        check_gain("joint_speed_rad_s", self.joint_speed_rad_s, 0.01, math.pi)
        check_gain("deadline_s", self.deadline_s, 1e-3)
        check_gain("touch_force_n", self.touch_force_n, 0.01, self.hard_force_n)
        for name in ("retract_distance_m", "retract_speed_m_s", "probe_speed_m_s", "max_step_m", "max_step_rad",
                     "entry_recovery_m_s2", "contact_accel_m_s2"):
            check_gain(name, getattr(self, name), 1e-6)
        if self.max_tilt_rad is not None:
            check_gain("max_tilt_rad", self.max_tilt_rad, 1e-3, math.pi)


class Workspace(NamedTuple):
    """An axis-aligned box in base_link that the probe_tip must stay in [m]."""

    lower: np.ndarray
    upper: np.ndarray
