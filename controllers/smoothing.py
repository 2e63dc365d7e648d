"""ruckig smoothing of 15 Hz action chunks into a jerk-limited probe trajectory sampled at 500 Hz.

Decision: the trajectory is generated in Cartesian 6-D, not joint space — position of probe_tip in base_link
plus the rotation vector of its orientation relative to an anchor orientation. The force controllers regulate
along the probe axis and track the pose in the other directions, so they need a Cartesian reference; Cartesian
limits are the ones a sonographer's motion is described in (cm/s). With the defaults below the UR7e's joints stay
inside their 180°/s: at the five tasks' planes, 8 cm/s and 0.5 rad/s at once in any direction need at most
1.7 rad/s of any joint (tests/controllers/test_controllers_smoothing.py); the supervisor bounds joint speed
regardless (2 rad/s).

How a chunk is followed: ruckig's community version has no intermediate waypoints offline (docs/design.md,
"Installing"), so the trajectory is state-to-state: while waypoint ``j`` is due at ``t0 + (j+1)/15 s``, the target is
that waypoint with the chunk's central-difference velocity there (zero at the last waypoint, so an unrenewed chunk ends
at rest; limited to what the gap allows without a run-up) and a minimum duration equal to the time left. A new chunk
replans from the current position, velocity and acceleration of the trajectory, so neither velocity nor acceleration
jumps at a chunk boundary.
"""

from __future__ import annotations

import math
import time
from bisect import bisect_left
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

from controllers.base import Reference, check_gain
from twin.fast import compiled
from twin.spec import POLICY_HZ, SIM_DT

_EYE4 = np.eye(4)
_EYE4.setflags(write=False)  # copied for each reference pose (a copy is cheaper than np.eye)
REANCHOR_RAD = 1.0  # re-anchor the rotation coordinates beyond this angle (the rotation vector stays far from π)


@dataclass(frozen=True)
class SmoothingLimits:
    """Kinematic limits of the probe trajectory (defaults suited to scanning: a sonographer moves 1–5 cm/s).

    Attributes:
        linear_velocity_m_s, angular_velocity_rad_s: per-axis speed limits.
        linear_acceleration_m_s2, angular_acceleration_rad_s2: per-axis acceleration limits.
        linear_jerk_m_s3, angular_jerk_rad_s3: per-axis jerk limits.
        force_rate_n_s: rate limit of the force target [N/s].
    """

    linear_velocity_m_s: float = 0.08
    angular_velocity_rad_s: float = 0.5
    linear_acceleration_m_s2: float = 0.5
    angular_acceleration_rad_s2: float = 3.0
    linear_jerk_m_s3: float = 5.0
    angular_jerk_rad_s3: float = 30.0
    force_rate_n_s: float = 20.0

    def __post_init__(self):
        check_gain("linear_velocity_m_s", self.linear_velocity_m_s, 1e-3, 1.0)
        check_gain("angular_velocity_rad_s", self.angular_velocity_rad_s, 1e-3, math.pi)
        for name in ("linear_acceleration_m_s2", "angular_acceleration_rad_s2", "linear_jerk_m_s3",
                     "angular_jerk_rad_s3", "force_rate_n_s"):
            check_gain(name, getattr(self, name), 1e-3, 1e4)

    def arrays(self) -> tuple[list[float], list[float], list[float]]:
        """(max velocity, max acceleration, max jerk) per coordinate (3 linear, 3 angular)."""
        return ([self.linear_velocity_m_s] * 3 + [self.angular_velocity_rad_s] * 3,
                [self.linear_acceleration_m_s2] * 3 + [self.angular_acceleration_rad_s2] * 3,
                [self.linear_jerk_m_s3] * 3 + [self.angular_jerk_rad_s3] * 3)


class ChunkSmoother:
    """Turns chunks of waypoints into a 500 Hz Reference stream (see the module docstring).

    Args:
        limits: kinematic limits.
        dt_s: control period [s]; step_s: the policy step (waypoint spacing) [s].

    Attributes:
        replan_us: wall time of each ruckig replanning call [µs] (a new target), for the bench;
            calculation_us: ruckig's own (C++) time of those calls [µs].
        errors: number of ruckig failures (each made the trajectory hold).
    """

    def __init__(self, limits: SmoothingLimits | None = None, dt_s: float = SIM_DT, step_s: float = 1.0 / POLICY_HZ):
        self.limits = limits or SmoothingLimits()
        self.dt, self.step_s = float(dt_s), float(step_s)
        self._otg = Ruckig(6, self.dt)
        self._inp = InputParameter(6)
        self._out = OutputParameter(6)
        v, a, j = self.limits.arrays()
        self._vmax, self._amax, self._jmax = np.array(v), np.array(a), np.array(j)
        self._inp.max_velocity, self._inp.max_acceleration, self._inp.max_jerk = v, a, j
        # each coordinate on its own profile: with time synchronisation a chunk renewed every step (receding
        # horizon) makes the lagging coordinates back up and oscillate (measured); the waypoints are 1/15 s
        # apart, so the path between them stays close to the straight one regardless
        self._inp.synchronization = Synchronization.No
        self.replan_us: list[float] = []
        self.calculation_us: list[float] = []
        self.errors = 0
        self._fast = None  # the compiled sampling (FORCEU_TICK=compiled, controllers/fast.py)
        if compiled():
            from controllers.fast import smoother_reference

            self._fast = smoother_reference

    # ------------------------------------------------------------------ state
    def reset(self, T_base_probe: np.ndarray, t_s: float = 0.0) -> None:
        """Start at rest at ``T_base_probe`` at time ``t_s`` with no chunk (the trajectory holds)."""
        self._R_anchor = np.asarray(T_base_probe, float)[:3, :3].copy()
        self._pos = np.concatenate([np.asarray(T_base_probe, float)[:3, 3], np.zeros(3)])
        self._vel, self._acc = np.zeros(6), np.zeros(6)
        self._synced = False  # ruckig's last output is the state (pass it on in C++, no list conversions)
        self._t = float(t_s)
        self._targets = np.zeros((0, 6))
        self._target_vel = np.zeros((0, 6))
        self._times = np.zeros(0)
        self._tlist: list[float] = []  # the same times as Python floats (bisect: numpy's per-call cost is 10x)
        self._forces: np.ndarray | None = None
        self._force_start, self._force_n = math.nan, math.nan
        self._t_chunk = self._t
        self._active = -1  # index of the waypoint being targeted; -1 none, -2 holding
        self.replan_us, self.calculation_us, self.errors = [], [], 0
        self._set_hold()

    @property
    def position(self) -> np.ndarray:
        """Current coordinates (probe position [m], rotation vector wrt the anchor [rad])."""
        return self._pos.copy()

    @property
    def velocity(self) -> np.ndarray:
        """Current coordinate velocities."""
        return self._vel.copy()

    @property
    def acceleration(self) -> np.ndarray:
        """Current coordinate accelerations."""
        return self._acc.copy()

    @property
    def idle(self) -> bool:
        """True when the chunk's last waypoint is due (or there is none) — the policy's next chunk is needed."""
        return self._times.size == 0 or self._t >= self._times[-1] - 0.5 * self.dt

    def _coords(self, T: np.ndarray) -> np.ndarray:
        return np.concatenate([T[:3, 3], pin.log3(self._R_anchor.T @ T[:3, :3])])

    def _reanchor(self) -> None:
        r = self._pos[3:]
        if float(np.linalg.norm(r)) <= REANCHOR_RAD:
            return
        Jr = pin.Jexp3(r)  # ω_body = J_r(r) ṙ, and at the new anchor the coordinates are body rotations
        self._R_anchor = self._R_anchor @ pin.exp3(r)
        self._synced = False
        self._pos[3:] = 0.0
        self._vel[3:] = Jr @ self._vel[3:]
        self._acc[3:] = Jr @ self._acc[3:]  # neglects J̇ṙ, of order |ṙ|², at a rare event

    # ------------------------------------------------------------------ chunks
    def set_chunk(self, waypoints: np.ndarray, t0_s: float, force_targets: np.ndarray | None = None) -> None:
        """Follow a new chunk: waypoint k (base_link poses, (H, 4, 4)) is due at ``t0_s + (k+1)·step``.

        Replans from the current state of the trajectory at the next tick. ``force_targets`` (H,) [N] are
        ramped between waypoints and rate limited; None leaves the force target NaN (none).
        """
        self._reanchor()
        self._t_chunk = float(t0_s)
        coords = np.array([self._coords(T) for T in waypoints])
        padded = np.vstack([self._pos, coords, coords[-1:]])
        vel = (padded[2:] - padded[:-2]) / (2.0 * self.step_s)
        vel[-1] = 0.0
        self._targets = coords
        self._target_vel = np.clip(vel, -0.9 * self._vmax, 0.9 * self._vmax)
        self._times = self._t_chunk + self.step_s * np.arange(1, len(coords) + 1)
        self._tlist = self._times.tolist()
        if force_targets is None:
            self._forces = None
        else:
            self._forces = np.asarray(force_targets, float).reshape(-1)
            self._force_start = self._force_n
        self._active = -1

    def hold(self) -> None:
        """Stop smoothly where the trajectory is (drop the chunk; keep the force target)."""
        self._targets, self._times, self._tlist = np.zeros((0, 6)), np.zeros(0), []
        self._set_hold()

    def _set_hold(self) -> None:
        inp = self._inp
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity, inp.target_acceleration = [0.0] * 6, [0.0] * 6
        inp.minimum_duration = None
        self._active = -2
        self._replan_pending = True

    def _feasible_velocity(self, j: int) -> np.ndarray:
        """The waypoint's velocity, limited to what can be reached over the remaining gap without backing up.

        A state-to-state planner asked to arrive faster than the gap allows from the current speed plans a
        run-up away from the target first; per coordinate the target speed is kept below the speed reachable
        from rest over the gap Δ under the acceleration and jerk limits, min(√(a Δ), (j Δ²)^⅓), or below the
        current speed towards the target, and is zero when it points away from the target.
        """
        gap = self._targets[j] - self._pos
        dist = np.abs(gap)
        reach = np.minimum(np.sqrt(self._amax * dist), np.cbrt(self._jmax * dist * dist))
        toward = np.where(np.sign(self._vel) == np.sign(gap), np.abs(self._vel), 0.0)
        bound = np.maximum(reach, toward)
        v = self._target_vel[j]
        return np.where(np.sign(v) == np.sign(gap), np.sign(v) * np.minimum(np.abs(v), bound), 0.0)

    def _retarget(self, j: int, t_next: float) -> None:
        inp = self._inp
        inp.control_interface = ControlInterface.Position
        inp.target_position = self._targets[j].tolist()
        inp.target_velocity = self._feasible_velocity(j).tolist()
        inp.target_acceleration = [0.0] * 6
        inp.minimum_duration = max(self.dt, self._times[j] - t_next + self.dt)
        self._active = j
        self._replan_pending = True

    # ------------------------------------------------------------------ sampling
    def step(self) -> Reference:
        """Advance one tick and return the reference for the new time (``t + dt``)."""
        self.advance()
        return self.reference()

    def advance(self) -> None:
        """Advance one tick without sampling the reference (:meth:`reference` samples it; the episode loop's fused
        supervisor call samples it inside its kernel: ``SafetySupervisor.compute_sampled``)."""
        t_next = self._t + self.dt
        times = self._tlist
        if times:
            j = min(bisect_left(times, t_next - 1e-9), len(times) - 1)  # np.searchsorted's side="left"
            if j != self._active:
                self._retarget(j, t_next)
        inp, out = self._inp, self._out
        if self._synced:  # the same doubles as the lists below, copied in C++
            out.pass_to_input(inp)
        else:
            inp.current_position, inp.current_velocity, inp.current_acceleration = (
                self._pos.tolist(), self._vel.tolist(), self._acc.tolist())
        replanning = self._replan_pending
        t_wall = time.perf_counter()
        try:
            result = self._otg.update(inp, out)
        except RuckigError:
            result = Result.Error
        if replanning:
            self.replan_us.append((time.perf_counter() - t_wall) * 1e6)
            self.calculation_us.append(float(out.calculation_duration))
            self._replan_pending = False
        if result not in (Result.Working, Result.Finished):
            self.errors += 1  # keep the state; hold from here
            self._targets, self._times, self._tlist = np.zeros((0, 6)), np.zeros(0), []
            self._set_hold()
            self._vel, self._acc = np.zeros(6), np.zeros(6)
            self._synced = False
        else:
            self._pos = np.array(out.new_position)
            self._vel = np.array(out.new_velocity)
            self._acc = np.array(out.new_acceleration)
            self._synced = True
        self._t = t_next
        self._update_force()

    def _update_force(self) -> None:
        """Advance the force target: ramp between waypoint targets, rate limited; NaN without targets."""
        if self._forces is None:
            self._force_n = math.nan
            return
        times = self._tlist
        if not times:
            return  # holding: keep the last target
        k = bisect_left(times, self._t - 1e-9)
        goal = float(self._forces[min(k, len(self._forces) - 1)])
        if k < len(self._forces):  # linear ramp from the previous waypoint's target over the step
            prev = self._forces[k - 1] if k > 0 else self._force_start
            if math.isfinite(prev):
                frac = min(1.0, max(0.0, 1.0 - (times[k] - self._t) / self.step_s))
                goal = float(prev + frac * (goal - prev))
        if math.isnan(self._force_n):
            self._force_n = goal
        else:
            step = self.limits.force_rate_n_s * self.dt
            self._force_n += min(step, max(-step, goal - self._force_n))

    def reference(self) -> Reference:
        """The Reference at the current time (pose, twist in base axes, force target)."""
        if self._fast is not None:
            T, twist = np.empty((4, 4)), np.empty(6)
            self._fast(self._R_anchor, self._pos, self._vel, T, twist)
            return Reference(T, twist, self._force_n)
        r = self._pos[3:]
        R = self._R_anchor @ pin.exp3(r)
        T = _EYE4.copy()
        T[:3, :3], T[:3, 3] = R, self._pos[:3]
        twist = np.empty(6)
        twist[:3] = self._vel[:3]
        twist[3:] = R @ (pin.Jexp3(r) @ self._vel[3:])
        return Reference(T, twist, self._force_n)
