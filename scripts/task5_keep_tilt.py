"""Diagnostic (issue 31; docs/results/task5-tilt/, "Keeping the window's tilt"): the learned task-5 search without
fan and yaw steps, i.e. the survey window's tilt kept, by zeroing the search's fan and yaw steps in this process,
then ``scripts/task5_validation_pair.py`` with the remaining arguments.

    PYTHONPATH=.:scripts python scripts/task5_keep_tilt.py keep "admittance?perception=learned" --episodes 40 \
        --out stratified40-keep-tilt.jsonl        # `default` instead of `keep`: the scanner as it is
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

VARIANTS = ("default", "keep")


def main() -> None:
    """Patch the search's steps for ``keep``, then run the pairing script as ``__main__``."""
    if len(sys.argv) < 2 or sys.argv[1] not in VARIANTS:
        sys.exit(f"usage: task5_keep_tilt.py {{{'|'.join(VARIANTS)}}} ARM... --episodes N --out FILE")
    if sys.argv[1] == "keep":
        import controllers.scanners.search as search

        search.INITIAL_STEP[1] = search.INITIAL_STEP[2] = 0.0  # fan, yaw: below MIN_STEP, so never stepped
    script = Path(__file__).with_name("task5_validation_pair.py")
    sys.argv = [str(script)] + sys.argv[2:]
    runpy.run_path(str(script), run_name="__main__")


if __name__ == "__main__":
    main()
