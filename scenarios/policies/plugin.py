"""The spec check of a plug-in policy (``module:Class``, an entry point): :class:`SpecCheckedPolicy` checks the
first observation and reply it exchanges against the spec, strips privileged keys, and turns the plug-in's own
exceptions into :class:`PluginFailedError` naming it and where it raised.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scenarios.policies.base import PolicyWrapper
from twin.errors import ForceuError
from twin.spec import (
    DEFAULT_CAMERA_SIZE,
    DEFAULT_US_SIZE,
    FORCE,
    FORCE_DIM,
    OBS_KEYS,
    PROMPT,
    SIDE_IMAGE,
    STATE,
    STATE_DIM,
    ULTRASOUND,
    WRIST_IMAGE,
    Policy,
    SpecError,
    check_action,
    check_observation,
    public_observation,
)


class PluginSpecError(SpecError):
    """An observation or action exchanged with a plug-in policy does not follow the spec."""


class PluginFailedError(ForceuError, RuntimeError):
    """A plug-in policy raised in ``infer`` or ``reset``; the message names it, the exception and where."""


def _plugin_failure(name: str, call: str, exc: Exception) -> PluginFailedError:
    """The plug-in's exception as a user-facing error: its type, message and the innermost frame (the plug-in's
    own code, where the fix goes) instead of a traceback through the twin."""
    import traceback

    frames = traceback.extract_tb(exc.__traceback__)
    where = f" at {frames[-1].filename}:{frames[-1].lineno} in {frames[-1].name}" if frames else ""
    return PluginFailedError(f"policy {name!r} raised {type(exc).__name__} in {call}{where}: {exc}")


def _placeholder(key: str, camera_size: tuple[int, int], us_size: tuple[int, int]) -> Any:
    """A valid value for a key the plug-in does not need (so check_observation checks only the others)."""
    shapes = {WRIST_IMAGE: (*camera_size, 3), SIDE_IMAGE: (*camera_size, 3), ULTRASOUND: tuple(us_size)}
    if key in shapes:
        return np.zeros(shapes[key], np.uint8)
    if key in (STATE, FORCE):
        return np.zeros(STATE_DIM if key == STATE else FORCE_DIM, np.float32)
    return "" if key == PROMPT else None


class SpecCheckedPolicy(PolicyWrapper):
    """Check the first observation and reply exchanged with a plug-in against the spec; strip privileged keys.

    The first observation after construction must carry every key of ``OBS_KEYS`` (or of the plug-in's
    ``required_keys``) with the spec's dtype, shape and finite values; the first reply must pass
    ``check_action``. Image sizes are taken from the first observation's images when not given (the runner may
    render at another size than the spec default); image dtype, channels and wrist/side agreement are checked.

    Raises (from ``infer``):
        PluginSpecError: naming the policy, the key and what was expected.
    """

    def __init__(self, policy: Policy, name: str | None = None, camera_size: tuple[int, int] | None = None,
                 us_size: tuple[int, int] | None = None):
        super().__init__(policy)
        self.name = name or type(policy).__name__
        self.camera_size, self.us_size = camera_size, us_size
        self.checked_observation = self.checked_action = False

    @property
    def privileged(self) -> bool:
        """Always False: plug-in policies see the public observation only."""
        return False

    def _check_observation(self, obs: dict[str, Any]) -> None:
        needed = self.required_keys or OBS_KEYS
        missing = [k for k in needed if k not in obs]
        if missing:
            raise PluginSpecError(f"observation for policy {self.name!r} lacks keys {missing}; it needs "
                                  f"{list(needed)}")
        wrist = np.asarray(obs.get(WRIST_IMAGE, np.zeros((0, 0))))
        us = np.asarray(obs.get(ULTRASOUND, np.zeros((0,))))
        camera_size = self.camera_size or (tuple(wrist.shape[:2]) if wrist.ndim == 3 else None)
        us_size = self.us_size or (tuple(us.shape) if us.ndim == 2 else None)
        camera_size, us_size = camera_size or DEFAULT_CAMERA_SIZE, us_size or DEFAULT_US_SIZE
        filled = {k: (obs[k] if k in obs else _placeholder(k, camera_size, us_size)) for k in OBS_KEYS}
        try:
            check_observation(filled, camera_size=camera_size, us_size=us_size)
        except SpecError as exc:
            raise PluginSpecError(f"observation for policy {self.name!r} does not follow the spec: {exc}") from exc

    def reset(self) -> None:
        """Reset the plug-in; its exception becomes a PluginFailedError."""
        try:
            self.inner.reset()
        except ForceuError:
            raise
        except Exception as exc:  # noqa: BLE001 - as in infer
            raise _plugin_failure(self.name, "reset", exc) from exc

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Forward the public observation; check it and the reply the first time.

        Raises:
            PluginSpecError: the first observation or reply does not follow the spec.
            PluginFailedError: the plug-in raised (anything but a ForceuError, which passes as it is).
        """
        obs = public_observation(obs)
        if not self.checked_observation:
            self._check_observation(obs)
            self.checked_observation = True
        try:
            reply = self.inner.infer(obs)
        except ForceuError:  # already names its problem (a remote policy's error, a spec error further in)
            raise
        except Exception as exc:  # noqa: BLE001 - the plug-in's own bug, reported as its, not the twin's
            raise _plugin_failure(self.name, "infer", exc) from exc
        self.check_first_action(reply)
        return reply

    def check_first_action(self, reply: Any) -> None:
        """Check the first reply of an episode against the spec (later ones are not: the cost stays off the loop).

        Raises:
            PluginSpecError: the reply does not follow the spec.
        """
        if self.checked_action:
            return
        try:
            check_action(reply)
        except SpecError as exc:
            raise PluginSpecError(f"policy {self.name!r} replied with an action that does not follow the "
                                  f"spec: {exc}") from exc
        self.checked_action = True
