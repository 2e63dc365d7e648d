"""What produced a result: code version, package versions, machine. Reads metadata only (never imports torch)."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

PACKAGES = ("forceu-twin", "numpy", "scipy", "pybullet", "pin", "ruckig", "qpsolvers", "daqp", "osqp", "torch",
            "ray", "matplotlib")


def source_root(start: Path | None = None) -> Path | None:
    """The git work tree holding ``start`` (default: this package's source), found by walking up to a ``.git``;
    None for an installed wheel."""
    here = Path(start or __file__).resolve()
    for folder in (here, *here.parents):
        if (folder / ".git").exists():
            return folder
    return None


@lru_cache(maxsize=8)
def code_version(start: Path | None = None) -> str:
    """``git describe --always --dirty --tags`` of the source checkout holding ``start`` (default: this package),
    else ``forceu-twin <version>``."""
    repo = source_root(start)
    if repo is not None:
        try:
            out = subprocess.run(["git", "-C", str(repo), "describe", "--always", "--dirty", "--tags"],
                                 capture_output=True, text=True, timeout=10, check=True)
            if out.stdout.strip():
                return f"git {out.stdout.strip()}"
        except (OSError, subprocess.SubprocessError):
            pass
    return f"forceu-twin {package_versions().get('forceu-twin', 'unknown')}"


def package_versions(names: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """Installed versions of the packages that shape results (absent ones are left out)."""
    versions = {"python": platform.python_version()}
    for name in names:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return versions


def machine() -> dict[str, str | int]:
    """Platform and core count of this machine."""
    return {"platform": platform.platform(), "processor": platform.machine(), "cpu_count": os.cpu_count() or 1,
            "python_executable": Path(sys.executable).name}
