"""Batch support through the registry: which policy names answer several episodes in one call, and the spec check
of a plug-in that does (``twin.spec``'s opt-in: ``fork`` and ``infer_batch``).

* ``vla:PATH`` checkpoints support batches (``vla.policy.VLAPolicy``); ``vla:PATH?retry=S`` does not (the retry
  wrapper decides per episode whether to ask the model at all).
* A plug-in (``module:Class``, an entry point) supports them when its class defines both methods; it is then
  wrapped in :class:`BatchSpecCheckedPolicy`, which checks each episode's first exchange as
  :class:`~scenarios.policies.wrappers.SpecCheckedPolicy` does and forwards the batch.
* The classical scanners and remote policies do not (nothing to batch; one server per connection).
"""

from __future__ import annotations

from typing import Any, Sequence

from scenarios.policies.plugin import PluginSpecError, SpecCheckedPolicy, _plugin_failure
from twin.errors import ForceuError
from twin.spec import Policy, public_observation, supports_batch


class BatchSpecCheckedPolicy(SpecCheckedPolicy):
    """:class:`SpecCheckedPolicy` of a plug-in with batch support: its forks are checked as it is, each on its own
    first exchange, and their batches go to the plug-in's ``infer_batch`` with the public observations."""

    def fork(self) -> BatchSpecCheckedPolicy:
        """A checked fork of the plug-in (its own first exchange to check)."""
        return type(self)(self.inner.fork(), name=self.name, camera_size=self.camera_size, us_size=self.us_size)

    def infer_batch(self, members: Sequence[BatchSpecCheckedPolicy],
                    observations: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
        """The plug-in's replies for its forks' public observations, each member's first exchange checked.

        Raises:
            PluginSpecError: an observation or reply that does not follow the spec, or a reply count that is not
                one per member. PluginFailedError: the plug-in raised (a ForceuError passes as it is).
        """
        public = [public_observation(obs) for obs in observations]
        for member, obs in zip(members, public):
            if not member.checked_observation:
                member._check_observation(obs)
                member.checked_observation = True
        try:
            replies = list(self.inner.infer_batch([m.inner for m in members], public))
        except ForceuError:
            raise
        except Exception as exc:  # noqa: BLE001 - the plug-in's own bug, reported as its
            raise _plugin_failure(self.name, "infer_batch", exc) from exc
        if len(replies) != len(members):
            raise PluginSpecError(f"policy {self.name!r}: infer_batch returned {len(replies)} replies for "
                                  f"{len(members)} observations (one per member)")
        for member, reply in zip(members, replies):
            member.check_first_action(reply)
        return replies


def checked_plugin(policy: Policy, name: str) -> SpecCheckedPolicy:
    """A plug-in wrapped for the runner: :class:`BatchSpecCheckedPolicy` if it supports batches, else
    :class:`SpecCheckedPolicy`."""
    return (BatchSpecCheckedPolicy if supports_batch(policy) else SpecCheckedPolicy)(policy, name=name)


def batchable(name: Any) -> bool:
    """Whether the policy ``name`` (or :class:`~scenarios.policies.registry.PolicyName`) would be built with batch
    support, decided without building it (a plug-in's class is imported; no checkpoint is read). A name that does
    not resolve is not batchable (its episodes report the error one by one)."""
    from scenarios.policies.registry import RETRY_OPTIONS, resolve

    try:
        resolved = resolve(name)
        if resolved.form == "vla":
            return not any(k in resolved.kwargs for k in RETRY_OPTIONS)
        if resolved.form in ("builtin", "remote"):
            return False
        factory = resolved.factory
    except ForceuError:
        return False
    cls = factory if isinstance(factory, type) else type(factory)
    return callable(getattr(cls, "fork", None)) and callable(getattr(cls, "infer_batch", None))
