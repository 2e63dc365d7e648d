"""Helpers of the control-stack tests (a module of its own name: test files import it, never ``conftest``,
which names a different module in every test folder)."""

from types import SimpleNamespace

import numpy as np

from controllers.safety import SafetySupervisor
from twin.kinematics import HOME_Q, RobotKinematics


def robot_state(kin: RobotKinematics, q: np.ndarray, force_n: float = 0.0, lateral_n=(0.0, 0.0), t_s: float = 0.0):
    """A RobotState-like observation at joints q with a probe-axis force (positive pressing) [N]."""
    wrench = np.array([lateral_n[0], lateral_n[1], -force_n, 0.0, 0.0, 0.0])
    return SimpleNamespace(t_s=t_s, q=np.asarray(q, float).copy(), qd=np.zeros(6), wrench=wrench,
                           T_base_probe=kin.forward(q), normal_force_n=float(force_n))


def random_q(rng: np.random.Generator, spread: float = 0.4) -> np.ndarray:
    """Joints around HOME (the scanning region, away from singularities)."""
    return HOME_Q + rng.uniform(-spread, spread, 6)


def _script(name: str):
    """A module of scripts/ (not a package), loaded from its file."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scripts" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_scripts_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# the probe held still at a force on position control, then a cough (scripts/safety_cough_phases.py's, whose table
# docs/control.md quotes): (world, body_type, preload_n, onset_tick, ticks=300, limits=None, inertia=True) ->
# (the supervisor, the true force's peak [N], the stop's tick)
cough_under_position_control = _script("safety_cough_phases").held_cough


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
