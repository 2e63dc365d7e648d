"""Small example policies: templates for plug-ins and simple peers for tests and ``forceu serve``.

Load them by name like any plug-in: ``scenarios.policies.examples:PressAlongProbeZ?step_m=0.002``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twin.spec import ACTION_DIM, DEFAULT_FORCE_SETPOINT_N, FORCE, STATE


class PressAlongProbeZ:
    """Push the probe along its own z axis (into the tissue) until the contact force reaches a target, then hold.

    Each call returns ``horizon`` probe-frame increments ``(0, 0, dz, 0, 0, 0)``: ``dz = step_m`` per 15 Hz step
    while the measured force magnitude is below ``target_force_n``, 0 once it is reached. The force target is
    sent as ``force_targets`` so force-controlling low-level controllers hold it.

    Args:
        step_m: probe advance per 15 Hz step [m].
        horizon: chunk length H (steps).
        target_force_n: contact force at which to stop pressing [N].
    """

    required_keys = (STATE, FORCE)  # no cameras needed: the runner may skip rendering them

    def __init__(self, step_m: float = 0.002, horizon: int = 10, target_force_n: float = DEFAULT_FORCE_SETPOINT_N):
        if not 0.0 <= step_m <= 0.01:
            raise ValueError(f"step_m must be within [0, 0.01] m per step, got {step_m}")
        if not 1 <= int(horizon) <= 200:
            raise ValueError(f"horizon must be within [1, 200] steps, got {horizon}")
        self.step_m, self.horizon, self.target_force_n = float(step_m), int(horizon), float(target_force_n)
        self.calls = 0

    def reset(self) -> None:
        """Forget the call count."""
        self.calls = 0

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Return ``{"actions": (H, 6), "force_targets": (H,)}`` [m, rad], [N]."""
        self.calls += 1
        force_n = float(np.linalg.norm(np.asarray(obs[FORCE], dtype=float)[:3]))
        actions = np.zeros((self.horizon, ACTION_DIM), np.float32)
        if force_n < self.target_force_n:
            actions[:, 2] = self.step_m  # probe z points out of the face into the tissue
        return {"actions": actions, "force_targets": np.full(self.horizon, self.target_force_n, np.float32)}


class HoldStill:
    """Never move: one zero increment per call. A baseline and a peer for protocol tests."""

    required_keys = (STATE,)

    def __init__(self, horizon: int = 1):
        self.horizon = int(horizon)

    def reset(self) -> None:
        """Nothing to forget."""

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Return ``{"actions": zeros (H, 6)}``."""
        return {"actions": np.zeros((self.horizon, ACTION_DIM), np.float32)}


class PressAlongProbeZBatch(PressAlongProbeZ):
    """:class:`PressAlongProbeZ` with batch support (the template of ``twin.spec``'s opt-in): the lockstep runner
    asks once for N episodes, and the N force magnitudes are computed in one array operation."""

    def fork(self) -> PressAlongProbeZBatch:
        """A policy for one more episode: the same settings, its own call count."""
        return type(self)(self.step_m, self.horizon, self.target_force_n)

    def infer_batch(self, members: list[PressAlongProbeZBatch], observations: list[dict[str, Any]]) -> list[dict]:
        """The replies of ``members[i].infer(observations[i])``, every force compared at once."""
        forces = np.stack([np.asarray(obs[FORCE], dtype=float)[:3] for obs in observations])  # (N, 3) [N]
        pressing = np.sqrt(np.einsum("ij,ij->i", forces, forces)) < np.array([m.target_force_n for m in members])
        replies = []
        for member, press in zip(members, pressing):
            member.calls += 1
            actions = np.zeros((member.horizon, ACTION_DIM), np.float32)
            actions[:, 2] = member.step_m if press else 0.0
            replies.append({"actions": actions,
                            "force_targets": np.full(member.horizon, member.target_force_n, np.float32)})
        return replies
