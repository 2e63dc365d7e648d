"""Choose a checkpoint to ship: the candidate against the shipped one on the same >= 200 validation-pool episodes,
exact McNemar test (scenarios/dataset/selection.py; protocol subjects are refused before anything runs). The AVX2
kernels of tests/conftest.py are pinned before numpy or torch is imported (a variable already set wins) and
recorded in every outcome file (``kernels``); records of other kernels are run again, older ones without the field
reused.

    python scripts/select_checkpoint.py vla:runs/r/final/best vla:checkpoints/forceu-vla+pool-dagger \
        --episodes 200 --layout stratified --out out/select
"""

import sys

from scenarios.dataset.selection import main

if __name__ == "__main__":
    sys.exit(main())
