"""The compiled 500 Hz tick (numba): one switch between the Python reference and the compiled kernels.

``FORCEU_TICK=compiled``, the default since 2026-12-24 (issue 33's equivalence rule held on the paper protocol:
docs/twin.md, "The compiled tick"; the goldens are recorded from it), runs the tissue contact, the F/T sensor model,
the tip pose (Pinocchio instead of PyBullet's ``getLinkState``), the hybrid / position / QP-admittance laws and the
smoother's sampling as numba kernels (``twin.fast.kernels``, ``controllers.fast``). ``FORCEU_TICK=python`` runs the
twin and the controllers as written in Python: the reference the kernels are tested against. The compiled path is
not bit identical to the reference: it equals it within the tolerances of ``tests/twin/test_twin_fast.py`` and
``tests/controllers/test_controllers_fast.py``, and its episodes the reference's by issue 33's equivalence rule.
The safety supervisor's per-tick checks (the F/T monitor, the tool-inertia compensation, the body-push and flange
tests, the held-force governor, the stoppable speed and the no-intervention decision) are compiled too
(``controllers.fast_safety``, bit for bit the reference's); its command correction and retract stay Python. Around
the stock position, hybrid and QP admittance laws, the checks, the law and the decision are one kernel call a tick
(``controllers.fast_tick``; the admittance's two), bit for bit the separate calls.

The mode is read when a world, controller or smoother is built, so a sweep's workers (which inherit the
environment) all run the same path.
"""

from __future__ import annotations

import os

from twin.errors import ForceuError

TICK_MODES = ("python", "compiled")
TICK_ENV = "FORCEU_TICK"
DEFAULT_TICK = "compiled"  # issue 33's rule met on the paper protocol: 450/450 classical successes identical, the
# headline VLA arm's 225 paired episodes not significantly different (docs/twin.md, "The compiled tick")


class TickModeError(ForceuError, ValueError):
    """An unknown ``FORCEU_TICK`` value (the message names the valid ones)."""


def tick_mode() -> str:
    """The 500 Hz path this process runs: ``compiled`` (default) or ``python`` (``$FORCEU_TICK``).

    Raises:
        TickModeError: ``FORCEU_TICK`` set to anything else.
    """
    mode = os.environ.get(TICK_ENV, DEFAULT_TICK).strip().lower() or DEFAULT_TICK
    if mode not in TICK_MODES:
        raise TickModeError(f"{TICK_ENV}={os.environ.get(TICK_ENV)!r} is not a tick mode; valid: "
                            f"{', '.join(TICK_MODES)}")
    return mode


def compiled() -> bool:
    """Whether this process runs the compiled tick (``FORCEU_TICK=compiled``)."""
    return tick_mode() == "compiled"


_WRITABLE: list = [None, None, None, None]  # (memoised T, memoised J, their writable copies)


def writable(T, J):
    """Writable copies of ``RobotKinematics.forward_and_jacobian``'s read-only memo (numba dispatches a read-only
    array about three times slower than a writable one: 3 µs against 1 µs a call), cached by identity: the
    world, the supervisor and the controller of a tick share one pair."""
    w = _WRITABLE
    if w[0] is not T or w[1] is not J:
        w[:] = [T, J, T.copy(), J.copy()]
    return w[2], w[3]
