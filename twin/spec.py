"""The contract every part of forceu-twin shares: observation keys, action convention, rates (tasks: twin/tasks.py).

Stated once here and imported everywhere (twin, controllers, vla, scenarios, plug-ins). No heavy imports.

Conventions
-----------
* World frame: z up, the bed's long axis along world x. The **torso frame** has its origin on the bed's top
  surface under the body's mid-line at the umbilicus level, x cranial (towards the head), y towards the
  patient's left, z anterior (up, the patient lies supine).
* Probe frame ``probe_tip``: origin at the centre of the convex face, z out of the face into the tissue,
  x along the array (the 60 mm lateral direction, the imaging plane is the probe's x-z plane), y across it
  (the 20 mm elevation direction).
* **Action convention** (every policy): an action chunk is ``H`` steps at 15 Hz, each a probe-frame pose
  increment ``(dx, dy, dz, drx, dry, drz)`` [m, rad] (rotation vector). Waypoint k is
  ``T_k = T_{k-1} @ exp(a_k)`` starting from ``T_0``, the probe pose measured in the robot base frame at the
  observation the chunk was inferred from. An optional per-step normal-force target ``force_targets`` (H,) [N]
  tells force-controlling low-level controllers what to hold; position control ignores it.
* **Observation** (the plug-in interface, shaped like openpi's): keys in ``OBS_KEYS``; built-in classical
  scanners may also read keys that start with ``PRIVILEGED_PREFIX`` (the segmentation stand-in, the atlas
  prior, and for the expert the true plane); these are never sent to plug-in or remote policies.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from twin.errors import ForceuError, UnknownNameError  # noqa: F401 (re-exported: spec.UnknownNameError)

SIM_HZ = 500  # UR e-Series control rate [Hz]
POLICY_HZ = 15  # paper: data collection and inference at 15 Hz
FT_HZ = 100  # Robotiq FT 300-S stream rate [Hz]
SIM_DT = 1.0 / SIM_HZ

ACTION_DIM = 6
STATE_DIM = 12  # 6 joint positions [rad] + probe_tip position [m] and rotation vector [rad] in base_link
FORCE_DIM = 6  # Fx Fy Fz [N], Tx Ty Tz [N·m] in the ft_sensor frame, tool gravity compensated

WRIST_IMAGE = "observation/wrist_image"
SIDE_IMAGE = "observation/side_image"
ULTRASOUND = "observation/ultrasound"
STATE = "observation/state"
FORCE = "observation/force"
PROMPT = "prompt"
OBS_KEYS = (WRIST_IMAGE, SIDE_IMAGE, ULTRASOUND, STATE, FORCE, PROMPT)
PRIVILEGED_PREFIX = "privileged/"
ACTION = "action"  # recorded frames: the probe-frame increment to the next frame (action convention)
STAGE = "stage"  # recorded frames: 0 no contact, 1 skin contact (paper, Dataset section)
# LeRobotDataset feature name of each recorded frame key (scenarios/dataset writes them, vla/ reads them).
LEROBOT_FEATURES = {
    WRIST_IMAGE: "observation.images.wrist",
    SIDE_IMAGE: "observation.images.side",
    ULTRASOUND: "observation.images.ultrasound",
    STATE: "observation.state",
    FORCE: "observation.force",
    ACTION: "action",
    STAGE: "stage",
}

DEFAULT_CAMERA_SIZE = (96, 96)  # (height, width) of wrist and side RGB
DEFAULT_US_SIZE = (128, 128)  # (depth rows, scan-line columns) of the B-mode image

FORCE_BAND_N = (3.0, 8.0)  # stable contact band (paper, SAMM section)
DEFAULT_FORCE_SETPOINT_N = 5.0
# an episode's force set-point (forceu run --force-setpoint, a protocol's force_setpoint_n) [N]; a policy may hold a
# narrower range and says so (the classical scanners and the labeller: controllers.scanners.base.SETPOINT_RANGE_N)
FORCE_SETPOINT_RANGE_N = (0.5, 15.0)
# probe-axis push above which an observation counts as skin contact: the labeller's phase switch and the VLA's
# per-stage action statistics must agree on it
CONTACT_FORCE_N = 0.8
HARD_FORCE_LIMIT_N = 25.0
SOFT_FORCE_LIMIT_N = 15.0

BODY_TYPES = ("slim", "normal", "obese")
LYING_POSITIONS = {"nominal": 0.0, "higher": 0.06, "lower": -0.06}  # torso shift along the bed (x) [m]
START_DIRECTIONS = tuple(range(8))  # paper Fig. 3(c): approaches from 8 directions, 45° apart


class SpecError(ForceuError, ValueError):
    """An observation or action that does not follow the spec; the message names the key and what was expected."""


@runtime_checkable
class Policy(Protocol):
    """The plug-in interface (openpi's BasePolicy shape): ``reset()`` and ``infer(obs)``.

    Optional attributes, read with :func:`policy_attr` (their defaults in ``POLICY_DEFAULTS``), and ``close()``
    (called by :func:`close_policy` when the runner is done with the policy):

    * ``privileged`` (False) — the built-in scanners' flag: the runner adds the privileged keys
      (``controllers.scanners.keys``) to their observation; never honoured for plug-in, remote or learned policies.
    * ``replan_steps`` (None) — ask for a new chunk after this many steps (None: when the chunk is spent).
    * ``required_keys`` (None) — the observation keys the policy reads (None: all; the cameras and the B-mode
      image are formed only when read or recorded).
    * ``controller`` (None) — the low-level controller the policy expects (``position``, ``hybrid``,
      ``admittance``); None means position (``scenarios.policies.registry.default_controller``).
    * ``metadata`` (None) — a dict a policy server announces to its clients.

    Batch support (optional, :func:`supports_batch`): a policy that can answer several episodes in one call (one
    forward of a network for N observations) defines both, on its class:

    * ``fork() -> Policy`` — a policy for one more episode: the same weights, its own episode state (what
      ``reset`` resets: noise generator, history), reset;
    * ``infer_batch(members, observations) -> list[dict]`` — for forks of this policy and one observation each,
      the replies ``[m.infer(o) for m, o in zip(members, observations)]`` would give, each member's state moved
      as its ``infer`` would move it.

    The lockstep runner (``scenarios.runner.lockstep``) then runs N episodes in one process and asks once for all
    of them; it always passes N members (idle ones get a copy of another's observation, their replies dropped), so
    a policy sees one batch size. An optional ``warmup(batch_size)`` is called once before the first episode.
    """

    def reset(self) -> None:
        """Forget any state; called at the start of every episode."""

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Return ``{"actions": (H, 6) array}`` and optionally ``"force_targets": (H,)`` [N]."""


POLICY_DEFAULTS: dict[str, Any] = {"privileged": False, "replan_steps": None, "required_keys": None,
                                   "controller": None, "metadata": None}


def policy_attr(policy: Any, name: str) -> Any:
    """An optional Policy attribute, or its default (``POLICY_DEFAULTS``; a KeyError names an undeclared one)."""
    return getattr(policy, name, POLICY_DEFAULTS[name])


def supports_batch(policy: Any) -> bool:
    """Whether ``policy``'s class defines ``fork`` and ``infer_batch`` (the batch opt-in of :class:`Policy`).

    The class is asked, not the instance, so a wrapper that forwards unknown attributes to the policy it wraps
    does not pass the inner policy's batch methods off as its own (they would skip the wrapper)."""
    cls = type(policy)
    return callable(getattr(cls, "fork", None)) and callable(getattr(cls, "infer_batch", None))


def close_policy(policy: Any) -> None:
    """Call the policy's optional ``close()`` (a remote connection, a server's worker)."""
    close = getattr(policy, "close", None)
    if callable(close):
        close()


def check_observation(obs: dict[str, Any], camera_size=DEFAULT_CAMERA_SIZE, us_size=DEFAULT_US_SIZE) -> None:
    """Raise SpecError unless ``obs`` has every key of OBS_KEYS with the spec's shape, dtype and finite values."""
    expected = {
        WRIST_IMAGE: ((*camera_size, 3), np.uint8),
        SIDE_IMAGE: ((*camera_size, 3), np.uint8),
        ULTRASOUND: (tuple(us_size), np.uint8),
        STATE: ((STATE_DIM,), np.float32),
        FORCE: ((FORCE_DIM,), np.float32),
    }
    missing = [k for k in OBS_KEYS if k not in obs]
    if missing:
        raise SpecError(f"observation lacks keys {missing}; expected keys {list(OBS_KEYS)}")
    for key, (shape, dtype) in expected.items():
        value = np.asarray(obs[key])
        if value.shape != shape or value.dtype != dtype:
            raise SpecError(f"observation {key!r}: got {value.dtype}{list(value.shape)}, expected "
                            f"{np.dtype(dtype)}{list(shape)}")
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise SpecError(f"observation {key!r} has non-finite values")
    if not isinstance(obs[PROMPT], str):
        raise SpecError(f"observation 'prompt' must be a str, got {type(obs[PROMPT]).__name__}")


def check_action(result: Any, max_horizon: int = 200, require_finite: bool = True) -> np.ndarray:
    """Validate a policy's reply and return its actions as float64 (H, 6); raise SpecError naming the problem.

    Args:
        require_finite: also refuse non-finite actions and force targets. The episode runner passes False: there
            the safety supervisor rejects such values as an intervention (a hold) instead of an error.
    """
    if not isinstance(result, dict) or "actions" not in result:
        got = sorted(result) if isinstance(result, dict) else type(result).__name__
        raise SpecError(f"policy reply must be a dict with key 'actions'; got {got}")
    actions = np.asarray(result["actions"])
    if actions.ndim == 1:
        actions = actions[None, :]
    if actions.ndim != 2 or actions.shape[1] != ACTION_DIM or not 1 <= actions.shape[0] <= max_horizon:
        raise SpecError(f"'actions' must have shape (H, {ACTION_DIM}) with 1 <= H <= {max_horizon}; "
                        f"got {list(actions.shape)}")
    if actions.dtype.kind not in "fiu":
        raise SpecError(f"'actions' must be numeric, got dtype {actions.dtype}")
    if require_finite and not np.all(np.isfinite(actions)):
        raise SpecError("'actions' has non-finite values")
    if "force_targets" in result and result["force_targets"] is not None:
        ft = np.asarray(result["force_targets"], dtype=float).reshape(-1)
        if ft.shape[0] != actions.shape[0] or (require_finite and not np.all(np.isfinite(ft))):
            raise SpecError(f"'force_targets' must be {actions.shape[0]} finite values [N]; got shape {list(ft.shape)}")
    return actions.astype(np.float64)


def public_observation(obs: dict[str, Any]) -> dict[str, Any]:
    """The observation without privileged keys: what plug-in, remote and learned policies see."""
    return {k: v for k, v in obs.items() if not k.startswith(PRIVILEGED_PREFIX)}


# ---------------------------------------------------------------- the action convention as code (SE(3) exp / log)
_EYE3 = np.eye(3)
_EYE3.flags.writeable = False
_EYE4 = np.eye(4)
_EYE4.flags.writeable = False


def _hat(w: np.ndarray) -> np.ndarray:
    x, y, z = w.tolist()  # the same values as indexing the array, without three numpy scalars
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def pose_exp(increment: np.ndarray) -> np.ndarray:
    """SE(3) exponential of a probe-frame increment ``(dx, dy, dz, drx, dry, drz)`` [m, rad] as a 4×4 transform.

    ``T_k = T_{k-1} @ pose_exp(a_k)`` is the action convention; ``pose_log`` is its inverse.
    """
    a = np.asarray(increment, dtype=float).reshape(6)
    v, w = a[:3], a[3:]
    theta2 = float(w @ w)
    W = _hat(w)
    W2 = W @ W
    if theta2 < 1e-6:  # Taylor series: no cancellation at small angles
        A = 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0
        B = 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0
        C = 1.0 / 6.0 - theta2 / 120.0 + theta2 * theta2 / 5040.0
    else:
        theta = np.sqrt(theta2)
        A, B, C = np.sin(theta) / theta, (1.0 - np.cos(theta)) / theta2, (theta - np.sin(theta)) / (theta2 * theta)
    T = _EYE4.copy()  # identities as constants: the same sums and products as np.eye's, without building them
    T[:3, :3] = _EYE3 + A * W + B * W2
    T[:3, 3] = (_EYE3 + B * W + C * W2) @ v
    return T


def pose_log(T: np.ndarray) -> np.ndarray:
    """SE(3) logarithm: the increment ``a`` with ``pose_exp(a) == T`` (rotation angle in [0, π]) [m, rad]."""
    T = np.asarray(T, dtype=float)
    R, p = T[:3, :3], T[:3, 3]
    cos_theta = float(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0))
    axial = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    theta = float(np.arctan2(0.5 * np.linalg.norm(axial), cos_theta))  # atan2 keeps precision at small angles
    if theta < 1e-6:
        w = 0.5 * axial
    elif theta > np.pi - 1e-4:  # sin θ ≈ 0: the axis from the symmetric part
        M = 0.5 * (R + R.T) - cos_theta * _EYE3
        k = int(np.argmax(np.diag(M)))
        axis = M[:, k] / np.sqrt(max(M[k, k], 1e-300))
        if axis @ axial < 0:
            axis = -axis
        w = theta * axis
    else:
        w = theta / (2.0 * np.sin(theta)) * axial
    W = _hat(w)
    theta2 = float(w @ w)
    if theta2 < 1e-6:
        D = 1.0 / 12.0 + theta2 / 720.0
    else:
        theta = np.sqrt(theta2)
        D = (1.0 - theta * np.sin(theta) / (2.0 * (1.0 - np.cos(theta)))) / theta2
    v = (_EYE3 - 0.5 * W + D * (W @ W)) @ p
    return np.concatenate([v, w])


def chunk_waypoints(T_base_probe0: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Waypoints (H, 4, 4) of a chunk in base_link: ``T_k = T_{k-1} @ pose_exp(a_k)`` from ``T_0``."""
    out = np.empty((len(actions), 4, 4))
    T = np.asarray(T_base_probe0, dtype=float)
    for k, a in enumerate(np.asarray(actions, dtype=float)):
        T = T @ pose_exp(a)
        out[k] = T
    return out
