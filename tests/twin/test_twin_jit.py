"""twin.jit: numba's njit with compiled-function ids that no other process gives out (numba issue 10486)."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BLOCK = 1 << 20

CALLEE = '''import os
import numpy as np
if os.environ.get("STOCK"):
    from numba import njit
else:
    from twin.jit import njit


@njit(cache=True)
def g(x):
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = x[i] * j
    return out
'''
CALLER = '''from kb import g, njit


@njit(cache=True)
def f(x):
    return g(x)[1, 1] + 1.0
'''


def test_every_kernel_module_takes_the_projects_njit_and_is_listed():
    offenders, takers = [], []
    for package in ("twin", "controllers", "vla", "scenarios"):
        for path in (ROOT / package).rglob("*.py"):
            text, rel = path.read_text(), path.relative_to(ROOT).as_posix()
            if rel != "twin/jit.py" and ("from numba import njit" in text or "numba.njit" in text
                                         or "from numba import jit" in text):
                offenders.append(rel)
            if "from twin.jit import njit" in text:
                takers.append(rel)
    assert offenders == []
    from twin.jit import KERNEL_MODULES
    assert sorted(takers) == sorted(KERNEL_MODULES)


def test_the_import_scan_finds_what_the_parser_finds():
    import ast

    from twin import jit
    text = ("from twin.a import (b,  # a comment, with a comma\n    c as d,\n)\nfrom twin.e import f, \\\n    g\n"
            "import twin.h\nif X:\n    from twin.i import j\nfrom .k import m\nfrom twin.n import *\n")
    assert list(jit._imported(text)) == [("twin.a", ["b", "c"]), ("twin.e", ["f", "g"]), ("twin.n", ["*"])]
    for package in ("twin", "controllers", "vla", "scenarios"):  # every top-level absolute one of the project's
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text()
            found = list(jit._imported(text))
            for node in ast.parse(text).body:
                if isinstance(node, ast.ImportFrom) and node.level == 0:
                    assert (node.module, [a.name for a in node.names]) in found, (path, node.module)


def test_the_cache_folder_is_named_after_the_kernels_sources_and_what_they_import(tmp_path):
    from twin import jit
    names = [p.relative_to(ROOT).as_posix() for p in jit.kernel_sources()]
    assert {"twin/jit.py", "twin/contact.py", "controllers/fast_safety_layout.py", "controllers/ft_monitor.py",
            *jit.KERNEL_MODULES} <= set(names)
    assert "controllers/scanners/search.py" not in names and "controllers/safety.py" not in names
    for rel in names:  # a copy of just those files: the same digest; an edit of any one of them: another
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes((ROOT / rel).read_bytes())
    assert jit.sources_digest(tmp_path) == jit.sources_digest()
    (tmp_path / "controllers" / "unrelated.py").write_text("X = 1\n")
    assert jit.sources_digest(tmp_path) == jit.sources_digest()
    (tmp_path / "twin" / "contact.py").write_text((ROOT / "twin" / "contact.py").read_text() + "# edited\n")
    assert jit.sources_digest(tmp_path) != jit.sources_digest()
    import numba.core.config
    assert numba.core.config.CACHE_DIR == str(jit.CACHE_FOLDER)
    assert jit.CACHE_FOLDER.name == jit.sources_digest() and jit.CACHE_FOLDER.parent == jit.cache_base()


def test_numba_cache_dir_is_the_base_and_old_folders_go(tmp_path):
    from twin import jit
    old, recent, other = tmp_path / ("a" * 16), tmp_path / ("b" * 16), tmp_path / "keep-me"
    for folder in (old, recent, other):
        folder.mkdir()
    month = time.time() - jit.STALE_AFTER_S - 60
    os.utime(old, (month, month))
    os.utime(other, (month, month))
    code = "import twin.jit as j; print(j.CACHE_FOLDER)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(tmp_path)})
    assert Path(out.stdout.strip()) == tmp_path / jit.sources_digest()
    assert not old.exists() and recent.exists() and other.exists()


def _first_id(env=None) -> int:
    code = "import twin.jit; from numba.core.bytecode import FunctionIdentity as F; print(next(F._unique_ids))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})
    return int(out.stdout)


def test_each_process_starts_its_ids_in_its_own_random_block():
    a, b = _first_id(), _first_id()
    assert a >= BLOCK and b >= BLOCK and a % BLOCK == 0 and b % BLOCK == 0
    assert a != b


def _child_id(queue):
    from numba.core.bytecode import FunctionIdentity
    queue.put(next(FunctionIdentity._unique_ids))


@pytest.mark.skipif(sys.platform == "win32", reason="fork only")
def test_a_forked_child_draws_its_own_block():
    import twin.jit  # noqa: F401  (the draw at import, the redraw at fork)
    from numba.core.bytecode import FunctionIdentity
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_child_id, args=(queue,))
    child.start()
    theirs = queue.get(timeout=60)
    child.join(60)
    ours = next(FunctionIdentity._unique_ids)
    assert theirs % BLOCK == 0 and abs(theirs - ours) >= BLOCK // 2


def _run(tmp, calls: str, stock: bool) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{tmp}", "NUMBA_CACHE_DIR": str(tmp / "cache")}
    env.pop("STOCK", None)
    if stock:
        env["STOCK"] = "1"
    code = f"import numpy as np, ka, kb; {calls}; print('ok')"
    return subprocess.run([sys.executable, "-c", code], cwd=tmp, capture_output=True, text=True, env=env)


@pytest.mark.parametrize("stock", [True, False], ids=["numba-njit", "twin-jit"])
def test_a_callee_compiled_again_beside_a_cached_caller_keeps_its_environment(tmp_path, stock):
    """The sequence that broke tests/twin/test_twin_fast.py in a working tree, on two tiny modules: both compiled
    and cached (the callee first); the callee's file edited, so a process that loads the caller from the cache
    compiles the callee again; a third process loads both. numba's own ids give the new callee the name of the copy
    inside the cached caller and its array comes back without a dtype; twin.jit's do not."""
    (tmp_path / "kb.py").write_text(CALLEE)
    (tmp_path / "ka.py").write_text(CALLER)
    g, f = "kb.g(np.ones(3))", "ka.f(np.ones(3))"
    assert _run(tmp_path, f"{g}; {f}", stock).stdout.strip() == "ok"
    (tmp_path / "kb.py").write_text(CALLEE + "# edited\n")
    assert _run(tmp_path, f"{f}; {g}", stock).stdout.strip() == "ok"
    last = _run(tmp_path, f"{f}; x = {g}; assert x[1, 1] == 1.0", stock)
    if stock:
        assert "'descr' is NULL" in last.stderr  # the reproduction is real: numba 0.68's sequential ids collide
    else:
        assert last.returncode == 0 and last.stdout.strip() == "ok", last.stderr
