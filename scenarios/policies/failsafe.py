"""Hold the robot when a policy fails mid-episode, instead of losing the episode (what ``forceu run`` wraps).

A real robot whose policy server dies, or whose plug-in raises, does not vanish: it holds its pose. So after the
policy has answered once, a failure (any :class:`twin.errors.ForceuError`: a remote server that went away, a
plug-in's exception as ``PluginFailedError``) is kept in ``failure`` and every later step holds without calling
the policy again; the episode runs to its end (time limit or protective stop) and its metrics, series and video
are written as for any episode, with the failure counted as a ``policy_error`` intervention. The caller then
reports ``failure``. A failure on the first call (nothing ran yet) is raised as it is.
"""

from __future__ import annotations

from typing import Any

from scenarios.policies.wrappers import PolicyWrapper, hold_chunk
from twin.errors import ForceuError


class PolicyFailedError(ForceuError, RuntimeError):
    """The policy failed mid-episode; the message says when and what of the episode was still written."""


class HoldOnFailure(PolicyWrapper):
    """Hold for the rest of the episode once the wrapped policy fails.

    Attributes:
        failure: the first error (None while the policy works); failed_at_call: the 1-based ``infer`` call it
        came from; calls: ``infer`` calls since the last ``reset``.
    """

    def __init__(self, policy: Any):
        super().__init__(policy)
        self.failure: ForceuError | None = None
        self.failed_at_call: int | None = None
        self.calls = 0

    def reset(self) -> None:
        """Forget the failure and reset the wrapped policy."""
        self.failure, self.failed_at_call, self.calls = None, None, 0
        self.inner.reset()

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """The wrapped policy's reply, or a hold once it has failed.

        Raises:
            ForceuError: a failure on the first call.
        """
        self.calls += 1
        if self.failure is not None:
            return hold_chunk()
        try:
            return self.inner.infer(obs)
        except ForceuError as exc:
            if self.calls == 1:
                raise
            self.failure, self.failed_at_call = exc, self.calls
            return {**hold_chunk(), "error": str(exc)}
