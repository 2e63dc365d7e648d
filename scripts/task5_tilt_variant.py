"""Diagnostic (issue 31, docs/results/task5-tilt-bound/): ``tilt=turn`` without its bound (the window turned, the
search's box left symmetric about the turned window), by replacing ``controllers.scanners.tilt.bounded_limits`` in
this process, then ``scripts/task5_validation_pair.py`` or ``scripts/protocol_subset.py`` with the remaining arguments.

    PYTHONPATH=.:scripts python scripts/task5_tilt_variant.py unbounded pair "hybrid?perception=learned&tilt=turn" \
        --episodes 40 --indices 39,87 --out turn-unbounded.jsonl
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import numpy as np

SCRIPTS = {"pair": "task5_validation_pair.py", "subset": "protocol_subset.py"}


def main() -> None:
    """Patch the bound away, then run the named script as ``__main__``."""
    if len(sys.argv) < 3 or sys.argv[1] != "unbounded" or sys.argv[2] not in SCRIPTS:
        sys.exit(f"usage: task5_tilt_variant.py unbounded {{{'|'.join(SCRIPTS)}}} ARGS...")
    import controllers.scanners.tilt as tilt

    tilt.bounded_limits = lambda limits, fan, yaw: (-np.asarray(limits, float), np.asarray(limits, float).copy())
    script = Path(__file__).with_name(SCRIPTS[sys.argv[2]])
    sys.argv = [str(script)] + sys.argv[3:]
    runpy.run_path(str(script), run_name="__main__")


if __name__ == "__main__":
    main()
