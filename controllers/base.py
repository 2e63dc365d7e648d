"""The Controller protocol and the small types every 500 Hz controller shares.

A controller sees a robot-state observation (``twin.world.RobotState``: time, joints, FT reading, measured probe
pose — never the PyBullet client) and a :class:`Reference` sampled from the smoothed trajectory, and returns a
:class:`JointCommand` like a UR accepts (servoj: joint positions with a velocity feed-forward; speedj: joint
velocities) and a :class:`ControlStatus`. Inside the loop nothing raises: a failure is a status.

Twists are ``(v; ω)`` [m/s, rad/s] in base_link axes at the probe_tip origin (Pinocchio's LOCAL_WORLD_ALIGNED,
the frame of ``RobotKinematics.jacobian``) unless a name says ``local`` (probe_tip axes).
"""

from __future__ import annotations

import math
import operator
from typing import TYPE_CHECKING, NamedTuple, Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from twin.errors import ForceuError
from twin.spec import SIM_DT

if TYPE_CHECKING:  # the world imports PyBullet; controllers only read its RobotState
    from twin.world import RobotState


class InvalidGain(ForceuError, ValueError):
    """A gain or limit outside its valid range; the message names it, the value and the range."""


def check_gain(name: str, value: float, low: float, high: float = math.inf) -> float:
    """Return ``value`` as float if ``low <= value <= high``, else raise InvalidGain naming it."""
    value = float(value)
    if not (low <= value <= high) or not math.isfinite(value):
        raise InvalidGain(f"{name} must lie in [{low}, {high}], got {value}")
    return value


def local_pose(dx: float = 0.0, dy: float = 0.0, yaw: float = 0.0, fan: float = 0.0, rock: float = 0.0,
               dz: float = 0.0) -> np.ndarray:
    """Probe-frame offset: translate (dx, dy, dz), then rotate about z (yaw), x (fan) and y (rock) [m, rad]."""
    def rot(axis: int, a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        R = np.eye(3)
        R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
        return R

    T = np.eye(4)
    T[:3, 3] = (dx, dy, dz)
    T[:3, :3] = rot(2, yaw) @ rot(0, fan) @ rot(1, rock)
    return T


class Reference(NamedTuple):
    """One tick of the smoothed trajectory.

    Attributes:
        T_base_probe: desired probe_tip pose in base_link (4×4).
        twist: desired probe twist (v; ω) in base axes [m/s, rad/s], shape (6,).
        force_n: normal-force target along the probe axis [N]; NaN when the chunk gave none.
    """

    T_base_probe: np.ndarray
    twist: np.ndarray
    force_n: float = math.nan


class JointCommand(NamedTuple):
    """A UR-style joint command.

    Attributes:
        q: joint position target [rad] (servoj), or None for a pure velocity command (speedj).
        qd: joint velocity [rad/s]: feed-forward with ``q``, the target without it.
    """

    q: np.ndarray | None
    qd: np.ndarray


class ControlStatus(NamedTuple):
    """What happened this tick. ``code`` is ``ok`` or a short name (``infeasible``, ``saturated``, ...)."""

    ok: bool
    code: str = "ok"
    detail: str = ""


OK = ControlStatus(True)


@runtime_checkable
class Controller(Protocol):
    """A 500 Hz low-level controller."""

    name: str

    def reset(self, state: RobotState) -> None:
        """Forget internal state (integrators, filters, commanded joints) and start from ``state``."""

    def compute(self, state: RobotState, ref: Reference) -> tuple[JointCommand, ControlStatus]:
        """Return the joint command for this tick and its status; never raises inside the loop."""

    def chunk_anchor(self, T_base_measured: np.ndarray, T_base_reference: np.ndarray) -> np.ndarray:
        """Optional: the pose a new chunk's increments start from (default: the measured pose, the action
        convention's T_0). A compliant controller whose probe rests at an intended offset from its reference
        returns the reference where that offset lies, so the offset is not re-applied with every chunk."""

    def sync(self, q: np.ndarray) -> None:
        """Continue any commanded joint state from joints ``q`` [rad] (the supervisor overrode a command)."""


def hold_command(state: RobotState) -> JointCommand:
    """Stand still where the robot is (the safe command of a failed tick)."""
    return JointCommand(state.q.copy(), np.zeros(6))


def pose_error(T_base_ref: np.ndarray, T_base_probe: np.ndarray) -> np.ndarray:
    """(p_ref − p; log(R_ref R^T)) in base axes [m, rad]: the twist that moves the probe onto the reference."""
    err = np.empty(6)
    err[:3] = T_base_ref[:3, 3] - T_base_probe[:3, 3]
    err[3:] = pin.log3(T_base_ref[:3, :3] @ T_base_probe[:3, :3].T)
    return err


def to_local(R_base_probe: np.ndarray, twist_base: np.ndarray) -> np.ndarray:
    """A base-axes twist expressed in probe axes."""
    out = np.empty(6)
    out[:3] = R_base_probe.T @ twist_base[:3]
    out[3:] = R_base_probe.T @ twist_base[3:]
    return out


def to_base(R_base_probe: np.ndarray, twist_local: np.ndarray) -> np.ndarray:
    """A probe-axes twist expressed in base axes."""
    out = np.empty(6)
    out[:3] = R_base_probe @ twist_local[:3]
    out[3:] = R_base_probe @ twist_local[3:]
    return out


def damped_joint_velocity(J: np.ndarray, twist: np.ndarray, damping: float = 1e-4) -> np.ndarray:
    """Damped least squares q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ twist: exact away from singularities, bounded near them."""
    JJt = J @ J.T
    JJt.flat[::7] += damping  # the diagonal (the same additions as indexing it, without building index arrays)
    return J.T @ np.linalg.solve(JJt, twist)


def scale_to_limit(qd: np.ndarray, v_limit: np.ndarray) -> tuple[np.ndarray, bool]:
    """Scale q̇ uniformly (direction kept) so that |q̇_i| ≤ v_limit_i; return (q̇, whether it was scaled)."""
    ratio = abs_max_ratio(qd.tolist(), v_limit.tolist())
    if ratio <= 1.0:
        return qd, False
    return qd / ratio, True


def all_finite(values) -> bool:
    """Whether every Python float of ``values`` is finite (``np.isfinite(a).all()`` without numpy's per-call cost)."""
    return all(map(math.isfinite, values))


def abs_max_ratio(values, bounds=None) -> float:
    """max_i |values_i| / bounds_i (bounds 1 when None) on Python floats, NaN if any term is NaN — what
    ``float(np.max(np.abs(values) / bounds))`` gives, bit for bit (the same divisions; the largest is exact), at a
    fraction of numpy's per-call cost on six joints."""
    terms = list(map(abs, values)) if bounds is None else list(map(operator.truediv, map(abs, values), bounds))
    total = sum(terms)  # of terms >= 0: NaN only if one of them is NaN
    return math.nan if total != total else max(terms)


class ForceFilter:
    """First-order low-pass of the probe-axis force at 500 Hz (the FT reading is a 100 Hz held sample + noise).

    Args:
        cutoff_hz: −3 dB frequency [Hz].
    """

    def __init__(self, cutoff_hz: float = 25.0, dt_s: float = SIM_DT):
        check_gain("cutoff_hz", cutoff_hz, 0.1, 0.5 / dt_s)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
        self.value = 0.0

    def reset(self, value_n: float = 0.0) -> None:
        """Restart the filter at ``value_n``."""
        self.value = float(value_n)

    def update(self, sample_n: float) -> float:
        """Feed one sample [N]; return the filtered force [N]."""
        self.value += self.alpha * (sample_n - self.value)
        return self.value


class ForceIntegral:
    """The integral term of a probe-axis force loop, with the anti-windup both force controllers share.

    It integrates the force error only in contact, within ``band_n`` of the target, not within ``hold_s`` of a
    move of the target (a set-point step is the proportional part's and the feed-forward's: integrating through it
    winds up and overshoots), and not while the loop's output is saturated in the error's direction; the integral
    is clamped so that ``k_i ∫`` alone stays within the output range [−v_out, v_in].

    Args:
        ki: k_i [m/s per N·s]; band_n: the error band [N]; hold_s: the wait after a move of the target [s];
        v_in, v_out: the loop's output bounds into / out of the tissue [m/s].
    """

    def __init__(self, ki: float, band_n: float, hold_s: float, v_in: float, v_out: float, dt_s: float = SIM_DT):
        self.ki, self.band, self.hold_s, self.v_in, self.v_out, self.dt = ki, band_n, hold_s, v_in, v_out, dt_s
        self.reset()

    def reset(self) -> None:
        """Empty, no target seen."""
        self.release()
        self._steady_s = math.inf  # time since the target last moved [s]

    def release(self) -> None:
        """Force mode ended: empty the integral and forget the target (the wait after a move runs on)."""
        self.integral = 0.0
        self._last_target = math.nan

    def drop_retreat(self) -> None:
        """Empty an integral that pulls out of the tissue (``integral < 0``): called by a loop out of contact,
        where no surface is left for it to track (``controllers.admittance``: "Losing contact")."""
        if self.integral < 0.0:
            self.integral = 0.0

    @property
    def speed(self) -> float:
        """k_i ∫(F_d − F) dt [m/s]."""
        return self.ki * self.integral

    def target_rate(self, target_n: float) -> float:
        """Feed this tick's target [N]; returns its rate [N/s] (0 for the first) and times the wait after a move."""
        rate = 0.0 if math.isnan(self._last_target) else (target_n - self._last_target) / self.dt
        self._steady_s = 0.0 if abs(rate) * self.dt > 1e-3 else self._steady_s + self.dt
        self._last_target = target_n
        return rate

    def integrate(self, error_n: float, in_contact: bool, saturated_same_way: bool) -> None:
        """One tick of the integral (after :meth:`target_rate` of the same tick)."""
        if in_contact and abs(error_n) < self.band and not saturated_same_way and self._steady_s >= self.hold_s:
            self.integral += error_n * self.dt
            if self.ki > 0:  # clamp: the integral alone never exceeds the output range
                self.integral = min(self.v_in / self.ki, max(-self.v_out / self.ki, self.integral))
