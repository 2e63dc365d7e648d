"""The project's ``njit``: numba's, with compiled-function names that no other process can give out.

numba names the symbols of every function it compiles after a per-process counter
(``numba.core.bytecode.FunctionIdentity._unique_ids``: 1, 2, 3, ...), and a cached kernel (``cache=True``) carries
copies of the symbols of the kernels it calls. When some kernels are compiled again in a process that loads the
others from the cache — after an edit of one file, a ``git pull``, a cache entry deleted — their counter starts at
1 again, so they can be given the very names that another process gave to the copies inside cached callers.
Loaded into one process, the two definitions are merged and the callee runs with the other copy's environment:
found on 2026-12-25 as ``RuntimeError: In 'NRT_adapt_ndarray_to_python', 'descr' is NULL`` when
``twin.fast.kernels.exp3`` returned its array to Python after an episode (tests/twin/test_twin_fast.py, in a
working tree whose caches came from many processes; never in a clean clone, whose caches come from one). It is
numba's open issue 10486 ("Compile error when loading code cached by a fork": sequential ids collide across
processes). Here the counter of this process starts at a random multiple of 2**20, drawn at import and drawn again
in every child a fork makes (a forked sweep worker would otherwise go on from its parent's count, as its siblings
do), so two processes give out the same name only if they draw the same multiple (about 2**-44 for a pair). A name is only a
name: the machine code, and so every number an episode computes, is the same whichever id it carries.

Every kernel module imports ``njit`` from here (tests/twin/test_twin_jit.py checks that none takes numba's own).
"""

from __future__ import annotations

import itertools
import os
import secrets

from numba import njit
from numba.core.bytecode import FunctionIdentity

ID_BLOCK_BITS = 20  # ids a process may give out before it could reach another process's block (about 10^6)
ID_OFFSET_BITS = 44  # the random block number's bits


def _draw() -> None:
    FunctionIdentity._unique_ids = itertools.count((secrets.randbits(ID_OFFSET_BITS) + 1) << ID_BLOCK_BITS)


def unique_ids() -> None:
    """Make this process's compiled-function ids start at a random block, and each forked child's at its own
    (idempotent)."""
    if not getattr(FunctionIdentity, "_forceu_unique_ids", False):
        _draw()
        os.register_at_fork(after_in_child=_draw)
        FunctionIdentity._forceu_unique_ids = True


unique_ids()

__all__ = ["njit", "unique_ids"]
