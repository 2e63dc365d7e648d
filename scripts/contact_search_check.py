"""The deepest-point search on hard poses: probes of every orientation 1 mm into the skin (docs/twin.md, "The
contact chatter").

For each body type, ``--poses`` random orientations (``tests/twin/contact_poses.py``), each evaluated ``--ticks``
ticks running as the world does (each tick seeded by the last): how many still poses change depth from tick to
tick, how many flip in and out of contact, how many are more than 0.2 mm from a dense-grid brute force of the face
on some tick. ``--base REV`` also runs ``twin/contact.py`` as it was at a git revision, side by side; ``--bench``
times ``ContactModel.evaluate`` and the kernel on a scanning sweep (best of 9, interleaved with the base's).

    python scripts/contact_search_check.py --base 29406ca --bench
"""

from __future__ import annotations

import argparse
import importlib.util
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "twin"))

from contact_poses import random_touching_poses, true_indentation  # noqa: E402

from twin.body import skin_pose  # noqa: E402
from twin.contact import ContactModel, bare_subject  # noqa: E402
from twin.probe import DEFAULT_PROBE  # noqa: E402


def module_at(rev: str, path: str, name: str):
    """The module ``path`` of the repository as it was at ``rev``, imported under ``name``."""
    source = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], check=True, capture_output=True,
                            text=True).stdout
    file = pathlib.Path(tempfile.mkdtemp()) / f"{name}.py"
    file.write_text(source)
    spec = importlib.util.spec_from_file_location(name, file)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def check(model_cls, body_type: str, poses: int, ticks: int, seed: int) -> dict:
    s = bare_subject(body_type)
    out = {"depth_changes": 0, "in_out": 0, "off_0.2mm": 0}
    for T in random_touching_poses(s.shape, poses, seed=seed):
        m = model_cls(s.shape, s.tissue, DEFAULT_PROBE, 0.002)
        truth = true_indentation(s.shape, T)
        depth = [m.evaluate(T[:3, :3], tuple(T[:3, 3])).indentation_m for _ in range(ticks)]
        out["depth_changes"] += bool(np.max(np.abs(np.diff(depth[1:]))) > 1e-6)
        out["in_out"] += len({d > 0 for d in depth[1:]}) > 1
        out["off_0.2mm"] += bool(np.max(np.abs(np.array(depth) - truth)) > 2e-4)
    return out


def sweep(shape):
    """A slow scanning sweep at about 5 N: slide and tilt within ±20°."""
    rows = []
    for k in range(2000):
        T = skin_pose(shape, 0.05 + 0.05 * np.sin(k / 300), 0.3 * np.sin(k / 500), tilt_rad=0.35 * np.sin(k / 200))
        T[:3, 3] += 0.0025 * T[:3, 2]
        rows.append((tuple(T[:3, :3].reshape(9)), tuple(T[:3, 3]), T[:3, :3].copy(), T[:3, 3].copy()))
    return rows


def bench(models: dict, kernels: dict) -> dict:
    from twin.fast.world import contact_arrays

    s = bare_subject("normal")
    sh, t, rows = s.shape, s.tissue, sweep(s.shape)
    arrays = contact_arrays(ContactModel(sh, t, DEFAULT_PROBE, 0.002))
    zero, best = np.zeros(3), {}
    for _ in range(9):
        for name, cls in models.items():
            m, t0 = cls(sh, t, DEFAULT_PROBE, 0.002), time.perf_counter()
            for R9, p, _, _ in rows:
                m.evaluate(R9, p)
            best[f"python {name}"] = min(best.get(f"python {name}", 1e9), (time.perf_counter() - t0) / len(rows))
        for name, kernel in kernels.items():
            st, out = np.zeros(5), np.zeros(12)
            kernel(rows[0][2], rows[0][3], zero, zero, 0.0, *arrays, 0.002, st, out)  # compiled before timing
            t0 = time.perf_counter()
            for _, _, R, p in rows:
                kernel(R, p, zero, zero, 0.0, *arrays, 0.002, st, out)
            best[f"kernel {name}"] = min(best.get(f"kernel {name}", 1e9), (time.perf_counter() - t0) / len(rows))
    return {k: f"{1e6 * v:.2f} us" for k, v in best.items()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=1500)
    ap.add_argument("--ticks", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--base", metavar="REV", help="also run twin/contact.py (and the kernel) as at this revision")
    ap.add_argument("--bench", action="store_true", help="time the Python model and the kernel on a sweep")
    a = ap.parse_args(argv)
    models = {"current": ContactModel}
    from twin.fast import kernels as current_kernels

    kernels = {"current": current_kernels.contact_tick}
    if a.base:
        models["base"] = module_at(a.base, "twin/contact.py", "contact_base").ContactModel
        kernels["base"] = module_at(a.base, "twin/fast/kernels.py", "kernels_base").contact_tick
    for body in ("slim", "normal", "obese"):
        for name, cls in models.items():
            print(body, name, check(cls, body, a.poses, a.ticks, a.seed), flush=True)
    if a.bench:
        print(bench(models, kernels))


if __name__ == "__main__":
    main()
