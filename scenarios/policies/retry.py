"""Retry on stall: a policy wrapper that lifts off and starts the approach again when a scan stalls in contact.

A learned policy that lands near the right pose and then wanders on the skin without reaching the view stays in
3-8 N until the time limit (every failure of ``forceu-vla+pool-dagger`` on the paper protocol did; docs/vla.md).
:class:`RetryOnStall` counts the time in contact since the last (re)approach; after ``stall_s`` seconds without the
episode ending (the runner ends it on success) it lifts the probe straight back along its axis by ``lift_m``, then
hands control back to the policy, reset with a fresh noise seed, which approaches again from the air.

It is a declared arm of its own: ``vla:PATH?retry=20`` (``scenarios.policies.registry``) wraps the checkpoint's
policy, so its arm name says ``retry`` and it is never mixed into the plain ``vla:PATH`` arm.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from scenarios.policies.base import executed_steps, in_contact
from scenarios.policies.wrappers import PolicyWrapper
from twin.spec import ACTION_DIM, POLICY_HZ, STATE, Policy

RETRY_SEED_STRIDE = 1_000_033  # the k-th retry's noise seed: the policy's seed + k * stride
PROBE_POSITION = slice(6, 9)  # probe_tip position [m] in base_link within observation/state (twin.spec)


class RetryOnStall(PolicyWrapper):
    """Lift off and re-approach after ``stall_s`` seconds in contact without success.

    Args:
        policy: the policy to wrap (a ``VLAPolicy``; any Policy whose ``seed`` attribute, if it has one, seeds
            its sampling on ``reset()``).
        stall_s: contact time since the last (re)approach after which it retries [s].
        lift_m: how far to lift along the probe axis, and at least until the probe is off the skin [m].
        lift_speed_m_s: lift speed [m/s].
        max_retries: retries per episode (None: as many as the time limit allows).

    Attributes:
        retries: retries made in this episode.
    """

    def __init__(self, policy: Policy, stall_s: float = 20.0, lift_m: float = 0.03, lift_speed_m_s: float = 0.02,
                 max_retries: int | None = None):
        super().__init__(policy)
        for name, value in (("stall_s", stall_s), ("lift_m", lift_m), ("lift_speed_m_s", lift_speed_m_s)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value <= 0:
                raise ValueError(f"retry {name}={value!r}: give a positive number (e.g. retry=20 for 20 s in "
                                 "contact before lifting off)")
        if max_retries is not None and (isinstance(max_retries, bool) or not isinstance(max_retries, int)
                                        or max_retries < 0):
            raise ValueError(f"max_retries={max_retries!r}: give an integer >= 0, or None for no limit")
        self.stall_s, self.lift_m, self.lift_speed = float(stall_s), float(lift_m), float(lift_speed_m_s)
        self.max_retries = max_retries
        self._base_seed = getattr(policy, "seed", None)
        self.reset()

    @property
    def metadata(self) -> dict[str, Any]:
        """The wrapped policy's metadata plus the retry settings (what a server announces)."""
        inner = getattr(self.inner, "metadata", None)
        return {**(inner if isinstance(inner, dict) else {}), "retry_stall_s": self.stall_s,
                "retry_lift_m": self.lift_m}

    def reset(self) -> None:
        """A new episode: the policy's own seed, no contact time counted, no retry made."""
        self.retries, self._contact_steps, self._lift_from, self._last_steps = 0, 0, None, 0
        self._reseed(self._base_seed)

    def _reseed(self, seed: int | None) -> None:
        if seed is not None:
            self.inner.seed = int(seed)
        self.inner.reset()

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The policy's chunk, or a lift chunk while retrying."""
        touching = in_contact(obs)
        position = np.asarray(obs[STATE], float)[PROBE_POSITION]
        if self._lift_from is None and touching:
            self._contact_steps += self._last_steps  # the last chunk's executed steps ended in contact
        may_retry = self.max_retries is None or self.retries < self.max_retries
        if self._lift_from is None and self._contact_steps >= self.stall_s * POLICY_HZ and may_retry:
            self._lift_from, self.retries = position, self.retries + 1
        if self._lift_from is not None:
            if np.linalg.norm(position - self._lift_from) < self.lift_m or touching:
                return self._lift_chunk()
            self._lift_from, self._contact_steps = None, 0  # lifted: approach again with a fresh seed
            self._reseed(None if self._base_seed is None else self._base_seed + self.retries * RETRY_SEED_STRIDE)
        reply = self.inner.infer(obs)
        self._last_steps = executed_steps(self.inner, len(np.asarray(reply["actions"])))
        return reply

    def _lift_chunk(self) -> dict[str, Any]:
        """Probe-frame increments straight back along the probe axis (its z points into the tissue)."""
        steps = executed_steps(self.inner, 10)
        actions = np.zeros((steps, ACTION_DIM), np.float32)
        actions[:, 2] = -self.lift_speed / POLICY_HZ
        self._last_steps = steps
        return {"actions": actions}
