"""The base of the wrappers that are themselves Policies (:mod:`scenarios.policies.wrappers`), and the hold chunk
they answer with when the wrapped policy cannot.

A wrapper forwards ``privileged`` and ``required_keys`` of the policy it wraps (so the runner decides what to render
and what to pass as it would for the bare policy), and any other public attribute it does not define itself.
The wrappers that count steps in contact (``retry``, ``handover``) count them with :func:`in_contact` and
:func:`executed_steps`: a reply's executed steps count when the next observation is in contact.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from twin.spec import ACTION_DIM, CONTACT_FORCE_N, FORCE, Policy, policy_attr


class PolicyWrapper:
    """Base of the wrappers: holds ``inner`` and forwards ``reset``, ``privileged``, ``required_keys``."""

    def __init__(self, policy: Policy):
        if not callable(getattr(policy, "infer", None)) or not callable(getattr(policy, "reset", None)):
            raise TypeError(f"{type(policy).__name__} is not a Policy: it needs infer(obs) -> dict and reset()")
        self.inner = policy

    @property
    def privileged(self) -> bool:
        """Whether the runner may pass privileged observation keys (as the wrapped policy says)."""
        return bool(policy_attr(self.inner, "privileged"))

    @property
    def required_keys(self) -> tuple[str, ...] | None:
        """Observation keys the wrapped policy needs, or None for all of them."""
        keys = policy_attr(self.inner, "required_keys")
        return None if keys is None else tuple(keys)

    def __getattr__(self, name: str) -> Any:
        # Only called when normal lookup fails; never forward private names (avoids recursion before __init__).
        if name.startswith("_") or "inner" not in self.__dict__:
            raise AttributeError(name)
        return getattr(self.__dict__["inner"], name)

    def reset(self) -> None:
        """Reset the wrapped policy."""
        self.inner.reset()

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:  # pragma: no cover - overridden
        return self.inner.infer(obs)


def hold_chunk(force_target_n: float | None = None) -> dict[str, Any]:
    """A one-step chunk of zero pose increments (the robot holds); keeps a force target if one is given [N]."""
    reply: dict[str, Any] = {"actions": np.zeros((1, ACTION_DIM)), "hold": True}
    if force_target_n is not None:
        reply["force_targets"] = np.array([force_target_n], dtype=float)
    return reply


def in_contact(obs: dict[str, Any]) -> bool:
    """Whether the observation's probe-axis push (-Fz of its F/T reading) is above ``CONTACT_FORCE_N`` [N]."""
    return -float(np.asarray(obs[FORCE])[2]) > CONTACT_FORCE_N


def executed_steps(policy: Policy, chunk_length: int) -> int:
    """Steps of a chunk the runner executes before it asks again: ``policy``'s ``replan_steps``, at most the chunk
    (the whole chunk where it has none)."""
    replan = policy_attr(policy, "replan_steps")
    return min(int(replan), chunk_length) if replan else chunk_length
