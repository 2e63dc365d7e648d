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

**The cache folder follows the kernels' sources.** numba checks a cached kernel against its own file only, while
a kernel carries the code of the kernels it calls from other files and the module constants it reads: after an edit
of ``controllers/fast.py`` a cached kernel of ``controllers/fast_tick.py`` would go on running the old
``smoother_reference``. So the cache lives in a folder named after a digest of every kernel module
(:data:`KERNEL_MODULES`) and of the project modules they import from (their constants are compiled in):
``$NUMBA_CACHE_DIR/<digest>/`` where the user set one, else ``~/.cache/forceu-twin/numba/<digest>/`` (``$XDG_CACHE_HOME``
if set). An edit of any of them starts a new folder, compiled afresh in one go (about 45 s of CPU for an episode's
kernels); digest folders (16 hex digits) unused for 30 days are removed, a process touching the one it uses.
numba still keeps each source path's entries apart inside it.

Every kernel module imports ``njit`` from here (tests/twin/test_twin_jit.py checks that none takes numba's own, and
that :data:`KERNEL_MODULES` lists exactly those that take this one).
"""

from __future__ import annotations

import hashlib
import itertools
import os
import re
import secrets
import shutil
import time
from pathlib import Path

import numba.core.config
from numba import njit
from numba.core.bytecode import FunctionIdentity

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("twin", "controllers")  # the project packages whose modules a kernel may read constants from
KERNEL_MODULES = ("controllers/fast.py", "controllers/fast_filter.py", "controllers/fast_safety_decide.py",
                  "controllers/fast_safety_kernels.py", "controllers/fast_tick.py", "twin/fast/kernels.py",
                  "twin/ultrasound/kernels.py", "twin/ultrasound/ray_kernels.py")
STALE_AFTER_S = 30 * 86400  # a digest folder no process has used this long is removed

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


def _module_file(module: str, root: Path) -> Path | None:
    """The file of a project module (``a.b``: ``a/b.py`` or ``a/b/__init__.py``), None if neither exists."""
    base = root.joinpath(*module.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


# a top-level ``from m import a, b`` (one line, parenthesised or continued by backslashes over several): a statement
# at column 0, as every module-level import is; one in a docstring's first column would only add a file to the
# digest, never drop one
_FROM_IMPORT = re.compile(r"^from[ \t]+(\w[\w.]*)[ \t]+import[ \t]*(\([^)]*\)|(?:[^\n]*\\\n)*[^\n]*)", re.M)


def _imported(text: str):
    """(module, imported names) of each top-level ``from m import ...`` of a module's text (a regular expression:
    ``ast.parse`` of the seven kernel modules was 30 ms of every process's start)."""
    for match in _FROM_IMPORT.finditer(text):
        names = []
        for line in match.group(2).strip("()").replace("\\\n", "\n").splitlines():
            for part in line.split("#", 1)[0].split(","):
                if part.strip():
                    names.append(part.split()[0])
        yield match.group(1), names


def kernel_sources(root: Path = ROOT) -> list[Path]:
    """This module, the kernel modules and every project module they import from (``from m import n``: ``m``'s
    file, and ``m/n.py`` where ``n`` is a submodule), sorted."""
    files = {root / "twin" / "jit.py"}
    for rel in KERNEL_MODULES:
        path = root / rel
        files.add(path)
        for module, names in _imported(path.read_text()):
            if module.split(".")[0] not in PACKAGES:
                continue
            for name in (module, *(f"{module}.{n}" for n in names)):
                found = _module_file(name, root)
                if found is not None:
                    files.add(found)
    return sorted(files)


def sources_digest(root: Path = ROOT) -> str:
    """A digest of :func:`kernel_sources`' names and bytes (16 hex digits)."""
    h = hashlib.sha256()
    for path in kernel_sources(root):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def cache_base() -> Path:
    """Where the digest folders go: ``$NUMBA_CACHE_DIR``, else ``$XDG_CACHE_HOME`` or ``~/.cache``, then
    ``forceu-twin/numba``."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "forceu-twin" / "numba"


def _is_digest(name: str) -> bool:
    """Whether ``name`` is a :func:`sources_digest` (16 lowercase hex digits): only such folders are pruned."""
    return len(name) == 16 and all(c in "0123456789abcdef" for c in name)


def _prune(base: Path, keep: Path) -> None:
    now = time.time()
    try:
        folders = [p for p in base.iterdir() if p != keep and _is_digest(p.name) and p.is_dir()]
    except OSError:
        return
    for folder in folders:
        try:
            if now - folder.stat().st_mtime > STALE_AFTER_S:
                shutil.rmtree(folder, ignore_errors=True)
        except OSError:
            pass


def use_source_cache() -> Path:
    """Point numba's cache at this source digest's folder (before any kernel is decorated) and prune old ones."""
    base = cache_base()
    folder = base / sources_digest()
    numba.core.config.CACHE_DIR = str(folder)
    try:
        os.utime(folder)  # in use: not stale, though loading writes nothing into it
    except OSError:
        pass  # not made yet (numba makes it at the first cached compile)
    _prune(base, folder)
    return folder


unique_ids()
CACHE_FOLDER = use_source_cache()

__all__ = ["CACHE_FOLDER", "KERNEL_MODULES", "njit", "sources_digest", "unique_ids"]
