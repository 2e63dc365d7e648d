"""What ``forceu serve`` checks in each frame, before the policy sees it and before its reply is sent.

* An observation frame: every key the policy reads is there; state and force are float (12,) and (6,), finite,
  and handed to the policy as float32 (float16 and float64, numpy's default and what openpi clients send, are
  converted explicitly; a value beyond float32's range is refused); images uint8 (H, W, 3) and the ultrasound
  uint8 (H, W), of the size the policy announces in its metadata (``camera_size``, ``us_size``; ``vla:`` policies
  do), else with sides within ``IMAGE_SIDE_RANGE_PX``; the prompt a str.
* A control frame (one holding ``__forceu_ctrl__``): only ``{"__forceu_ctrl__": "reset"}`` exists.
* A reply: a dict whose numbers are all finite — a policy's NaN or inf never reaches a client's robot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scenarios.policies.remote import RESET_CONTROL
from twin import spec

# spec key -> (dtype kinds accepted, the shape's rank, the last axis' size or None)
OBSERVATION_LAYOUT = {
    spec.STATE: ("f", 1, spec.STATE_DIM), spec.FORCE: ("f", 1, spec.FORCE_DIM),
    spec.WRIST_IMAGE: ("u8", 3, 3), spec.SIDE_IMAGE: ("u8", 3, 3), spec.ULTRASOUND: ("u8", 2, None),
}
# Image sides a policy that announces no sizes may be sent [px]: the twin renders 96×96 cameras and a 128×128
# B-mode, openpi models take 224×224; the B-mode simulator itself refuses less than 8×8.
IMAGE_SIDE_RANGE_PX = (8, 1024)
# metadata key -> the spec keys whose (height, width) it fixes (``VLAPolicy.metadata`` announces both)
ANNOUNCED_SIZES = {"camera_size": (spec.WRIST_IMAGE, spec.SIDE_IMAGE), "us_size": (spec.ULTRASOUND,)}


def sizes_of(metadata: dict[str, Any]) -> dict[str, tuple[int, int]]:
    """Spec image key -> the (height, width) the policy announces in its metadata (``camera_size``, ``us_size``)."""
    sizes = {}
    for name, keys in ANNOUNCED_SIZES.items():
        value = metadata.get(name)
        if isinstance(value, (list, tuple)) and len(value) == 2 and all(isinstance(n, int) for n in value):
            sizes.update({key: (int(value[0]), int(value[1])) for key in keys})
    return sizes


def _as_float32(key: str, value: np.ndarray) -> tuple[np.ndarray | None, str | None]:
    """State and force in float32, the spec's dtype: float16 and float64 (numpy's default, what openpi clients
    send) are converted explicitly; a value beyond float32's range (±3.4e38) is refused, not turned into inf."""
    if value.dtype == np.float32:
        return value, None
    with np.errstate(over="ignore", invalid="ignore"):
        converted = value.astype(np.float32)
    if np.all(np.isfinite(value)) and not np.all(np.isfinite(converted)):
        return None, f"{key!r} has values beyond float32's range (±3.4e38)"
    return converted, None


def _layout_problem(key: str, value: Any, sizes: dict[str, tuple[int, int]]) -> str | None:
    """What is wrong with the array of one spec key (dtype kind, rank, last axis, image size), or None."""
    kind, rank, last = OBSERVATION_LAYOUT[key]
    if not isinstance(value, np.ndarray):
        return f"{key!r} is a {type(value).__name__}, expected an array"
    dtype_ok = value.dtype == np.uint8 if kind == "u8" else value.dtype.kind == "f"
    shape_ok = value.ndim == rank and (last is None or value.shape[-1] == last) and value.size > 0
    if not dtype_ok or not shape_ok:
        want = "uint8" if kind == "u8" else "float32"
        dims = ", ".join(["N"] * (rank - 1) + [str(last) if last else "N"])
        return f"{key!r} is {value.dtype}{list(value.shape)}, expected {want} of shape ({dims})"
    if kind != "u8":
        return None
    hw = tuple(value.shape[:2])
    if key in sizes and hw != sizes[key]:
        return f"{key!r} is {hw[0]}x{hw[1]} px, the policy reads {sizes[key][0]}x{sizes[key][1]} px"
    lo, hi = IMAGE_SIDE_RANGE_PX
    if key not in sizes and not all(lo <= n <= hi for n in hw):
        return f"{key!r} is {hw[0]}x{hw[1]} px; each side must be {lo}-{hi} px"
    return None


def check_observation_frame(obs: dict[str, Any], required: tuple[str, ...] | None,
                            sizes: dict[str, tuple[int, int]] | None = None) -> tuple[dict[str, Any], str | None]:
    """Validate an observation frame for a policy reading ``required`` keys (None: every public key).

    Args:
        sizes: spec image key -> the (height, width) the policy reads; other images must have sides within
            ``IMAGE_SIDE_RANGE_PX``.

    Returns:
        (the observation with state and force as float32, None) when valid, else (obs, what is wrong).
    """
    wanted = [k for k in (spec.OBS_KEYS if required is None else required) if not k.startswith(spec.PRIVILEGED_PREFIX)]
    missing = [k for k in wanted if k not in obs]
    if missing:
        return obs, f"lacks keys {missing}; the policy reads {wanted}"
    checked = dict(obs)
    for key in OBSERVATION_LAYOUT:
        if key not in obs:
            continue
        problem = _layout_problem(key, obs[key], sizes or {})
        if problem is None and OBSERVATION_LAYOUT[key][0] == "f":
            if not np.all(np.isfinite(obs[key])):
                problem = f"{key!r} has non-finite values (NaN or inf)"
            else:
                checked[key], problem = _as_float32(key, obs[key])
        if problem is not None:
            return obs, problem
    if spec.PROMPT in obs and not isinstance(obs[spec.PROMPT], str):
        return obs, f"'prompt' is a {type(obs[spec.PROMPT]).__name__}, expected a str"
    return checked, None


def observation_problem(obs: dict[str, Any], required: tuple[str, ...] | None,
                        sizes: dict[str, tuple[int, int]] | None = None) -> str | None:
    """What is wrong with an observation frame (see ``check_observation_frame``), or None when it is valid."""
    return check_observation_frame(obs, required, sizes)[1]


def control_problem(obs: dict[str, Any]) -> str | None:
    """What is wrong with a control frame (one holding ``__forceu_ctrl__``), or None for ``{"__forceu_ctrl__":
    "reset"}``, the only control there is: a frame that names another, or mixes a control with observation
    keys, is refused rather than passed to the policy unchecked."""
    value = obs.get(RESET_CONTROL)
    is_reset = isinstance(value, str) and value == "reset"  # an array value must not compare elementwise
    if is_reset and len(obs) == 1:
        return None
    if not is_reset:
        shown = repr(value) if len(repr(value)) <= 40 else f"a {type(value).__name__}"
        return f"unknown control {shown}; the controls are ['reset'], sent alone as {{{RESET_CONTROL!r}: 'reset'}}"
    others = sorted(str(k) for k in obs if k != RESET_CONTROL)
    return f"a control frame holds only {RESET_CONTROL!r}; this one also has {others}"


def reply_problem(reply: Any) -> str | None:
    """What is wrong with a policy's reply before it is sent, or None: it must be a dict, and every number in
    it finite (a NaN or inf action would reach the client's robot; finite but huge inputs can produce them)."""
    if not isinstance(reply, dict):
        return f"infer returned a {type(reply).__name__}, expected a dict with 'actions'"
    for key, value in reply.items():
        try:
            values = np.asarray(value)
        except (TypeError, ValueError):  # a ragged list: nothing numeric to vet as one array
            continue
        if values.dtype.kind in "fc" and not np.all(np.isfinite(values)):
            bad = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
            return (f"returned non-finite values (NaN or inf) in {key!r} ({bad} of {values.size}); refused, not "
                    "sent: the observation may be outside what the policy was trained on")
    return None
