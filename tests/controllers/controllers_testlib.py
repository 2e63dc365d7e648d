"""Helpers of the control-stack tests (a module of its own name: test files import it, never ``conftest``,
which names a different module in every test folder)."""

import math
from types import SimpleNamespace

import numpy as np

from controllers.base import Reference
from controllers.position import PositionController
from controllers.safety import SafetyLimits, SafetySupervisor
from twin.body import skin_pose
from twin.contact import bare_subject
from twin.kinematics import HOME_Q, RobotKinematics
from twin.spec import SIM_DT


def robot_state(kin: RobotKinematics, q: np.ndarray, force_n: float = 0.0, lateral_n=(0.0, 0.0), t_s: float = 0.0):
    """A RobotState-like observation at joints q with a probe-axis force (positive pressing) [N]."""
    wrench = np.array([lateral_n[0], lateral_n[1], -force_n, 0.0, 0.0, 0.0])
    return SimpleNamespace(t_s=t_s, q=np.asarray(q, float).copy(), qd=np.zeros(6), wrench=wrench,
                           T_base_probe=kin.forward(q), normal_force_n=float(force_n))


def random_q(rng: np.random.Generator, spread: float = 0.4) -> np.ndarray:
    """Joints around HOME (the scanning region, away from singularities)."""
    return HOME_Q + rng.uniform(-spread, spread, 6)


def cough_under_position_control(world, body_type: str, preload_n: float, onset_tick: int, ticks: int = 300,
                                  limits=None, inertia: bool = True):
    """The probe held still at ``preload_n`` on position control (what a motion-commanding policy does), then the
    body rises 5 mm in 50 ms from ``onset_tick`` on (scenarios.runner.faults.COUGH); the F/T samples at ticks
    0, 5, 10, ... of the world's clock; ``inertia=False``: the force checks on the raw readings (no
    ``controllers.tool_inertia`` compensation). Returns (the supervisor, the true force's peak [N], the stop's tick)."""
    from scenarios.runner.faults import PatientCough

    subject = bare_subject(body_type)
    world.reset(seed=0, subject=subject, breathing="none")
    world.place_probe(skin_pose(subject.shape, 0.0, 0.1), preload_n)
    sup = SafetySupervisor(PositionController(world.kin), world.kin, limits or SafetyLimits())
    if not inertia:
        sup.tool_inertia = None
    state = world.robot_state()
    sup.reset(state)
    T = state.T_base_probe.copy()
    cough, lift, peak, stop_tick = PatientCough(), 0.0, 0.0, None
    for i in range(ticks):
        target = cough._profile((i - onset_tick) * SIM_DT) if i >= onset_tick else 0.0
        if target != lift:
            world.shift_patient(0.0, 0.0, target - lift)
            lift = target
        cmd, _ = sup.compute(world.robot_state(), Reference(T, np.zeros(6), math.nan))
        if sup.stopped and stop_tick is None:
            stop_tick = i
        world.command(q=cmd.q, qd=cmd.qd)
        world.step(1)
        peak = max(peak, world.contact.normal_force_n)
    return sup, peak, stop_tick


def restart_overrides_at_the_measured_joints(patch) -> None:
    """Make the supervisor start each override's servoj target at the measured joints a tick ahead, q + q̇_safe Δt,
    as it did before ``SafetySupervisor._servo_target`` (``patch``: a pytest ``monkeypatch`` or its context): the
    servo then lurches at 60 % over the safe speed for a tick (docs/control.md, "Contact-onset transients"), the
    tool's inertia a tool-inertia test needs on the readings."""
    compute, seen = SafetySupervisor.compute, {}

    def recorded(self, state, ref):
        seen["q"] = state.q
        return compute(self, state, ref)

    def from_measured(self, cmd, qd, qd_eff):
        if cmd.q is None:
            return None
        start = seen["q"] if self._q_target is None else self._q_target
        self._q_target = np.clip(start + qd_eff * self.dt, self._lo, self._hi)
        return self._q_target

    patch.setattr(SafetySupervisor, "compute", recorded)
    patch.setattr(SafetySupervisor, "_servo_target", from_measured)
