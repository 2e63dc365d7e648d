"""The tool's inertial load on the wrist F/T sensors, from the joint states: what a reading holds beyond the contact.

Both force channels (the FT 300-S and the UR's flange sensor) carry everything beyond them — holder and probe,
0.32 kg (``twin.scene.tool_inertia``, the calibrated payload the gravity compensation already uses) — so a
gravity-compensated reading is the contact force minus the tool's inertia, F_read = F_contact − m a_com (sensor
axes). When the arm's servo lurches at contact onset (measured on issue 35's stopped presses: the probe's speed up
by 35–55 mm/s within one 2 ms tick, 18–27 m/s², then down by 107 mm/s, −53 m/s²), the readings carry 6–9 N that no
tissue exerts, and the brake reads as a 17 N pull, whose magnitude a check on |F| takes for a push. (That lurch
was the supervisor's own override restarting the servo's target a tick ahead, removed since
``SafetySupervisor._servo_target``; the supervisor's brakes at the stoppable speed's and the barrier's steps, up to
−21 m/s², a retract and a policy's own motion still load the readings.) This is the inertial compensation every
wrist F/T sensor on a moving arm needs (e.g. Kubus, Kröger and Wahl, "On-line
estimation of inertial parameters using a recursive total least-squares approach", IEEE/RSJ IROS 2008: the wrench
a wrist sensor measures is the load's inertial and gravitational wrench plus the contact's).

The acceleration is the change of the tool's centre-of-mass velocity over the physics step a reading reflects,
from the joint velocities (the same joint states the own-motion bound reads): v_com = v_tip + ω × r, r from
probe_tip to the centre of mass (88 mm behind the tip), so the rotation's share (α × r, ω × (ω × r)) is in it;
for a rigid tool m a_com is the whole inertial force (its rotational inertia adds torque only). The FT 300-S's new
sample at tick t reflects the step that ended at t; the flange reading at t, one tick late (``twin/flange_ft.py``),
the step before. Both are expressed in this tick's probe axes (the probe turns by at most 4 mrad a tick at the
2 rad/s joint-speed limit).
"""

from __future__ import annotations

import math

import numpy as np

from twin.spec import SIM_DT


def tool_load() -> tuple[float, np.ndarray]:
    """(the tool's calibrated mass [kg], its centre of mass from probe_tip in the probe frame [m])."""
    from twin.assets.ur7e import build_urdf as u
    from twin.scene import tool_inertia

    mass, com_sensor = tool_inertia()  # in the sensor frame, whose axes are probe_tip's
    tip_sensor = np.array([0.0, 0.0, u.HOLDER_LENGTH + u.PROBE_BODY_LENGTH])
    return mass, com_sensor - tip_sensor


class ToolInertia:
    """The tool's centre-of-mass velocity per tick, and the inertial force m a_com a reading of a given age carries.

    Args:
        mass_kg: the tool's mass beyond the sensors; com_from_tip_m: its centre of mass from probe_tip (probe frame).
    """

    def __init__(self, mass_kg: float | None = None, com_from_tip_m: np.ndarray | None = None, dt_s: float = SIM_DT):
        if mass_kg is None or com_from_tip_m is None:
            m, r = tool_load()
            mass_kg = m if mass_kg is None else mass_kg
            com_from_tip_m = r if com_from_tip_m is None else com_from_tip_m
        self.mass = float(mass_kg)
        self._r = tuple(float(x) for x in np.asarray(com_from_tip_m, dtype=float))
        self.dt = dt_s
        self.reset()

    def reset(self) -> None:
        """Forget the history (a new episode)."""
        self._v: list[tuple[float, float, float]] = []  # the centre of mass's velocity (base), last 3 ticks [m/s]
        self._R: list | None = None  # this tick's probe orientation in base_link, rows as lists

    def update(self, T_base_probe: np.ndarray, twist: np.ndarray) -> None:
        """Record this tick's velocity from the probe_tip twist (v; ω) in base axes (``J @ qd``).

        On Python floats (it runs every 500 Hz tick; numpy's cross product of three-vectors costs ten times more)."""
        vx, vy, vz, wx, wy, wz = np.asarray(twist, dtype=float)[:6].tolist()
        R = self._R = T_base_probe[:3, :3].tolist()
        r0, r1, r2 = self._r
        rx = R[0][0] * r0 + R[0][1] * r1 + R[0][2] * r2  # the centre of mass from the tip, base axes
        ry = R[1][0] * r0 + R[1][1] * r1 + R[1][2] * r2
        rz = R[2][0] * r0 + R[2][1] * r1 + R[2][2] * r2
        v = (vx + wy * rz - wz * ry, vy + wz * rx - wx * rz, vz + wx * ry - wy * rx)
        self._v = self._v[-2:] + [v]

    def load_n(self, age_ticks: int) -> tuple[float, float, float]:
        """m a_com in the sensor (probe) axes of this tick's pose, over the step a reading ``age_ticks`` old reflects
        (0: the step that ended this tick) [N]; zero until the joint states cover that step."""
        if len(self._v) < age_ticks + 2:
            return (0.0, 0.0, 0.0)
        (a0, a1, a2), (b0, b1, b2) = self._v[-1 - age_ticks], self._v[-2 - age_ticks]
        k = self.mass / self.dt
        a0, a1, a2 = (a0 - b0) * k, (a1 - b1) * k, (a2 - b2) * k
        R = self._R
        return (R[0][0] * a0 + R[1][0] * a1 + R[2][0] * a2, R[0][1] * a0 + R[1][1] * a1 + R[2][1] * a2,
                R[0][2] * a0 + R[1][2] * a1 + R[2][2] * a2)


def compensated(reading: np.ndarray, load: tuple[float, float, float]) -> tuple[float, float, float]:
    """The contact force a gravity-compensated reading shows once the tool's inertia is added back [N]."""
    return (float(reading[0]) + load[0], float(reading[1]) + load[1], float(reading[2]) + load[2])


def magnitude(f: tuple[float, float, float]) -> float:
    """|f| of a force triple [N]."""
    return math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
