"""Choose a checkpoint to ship: the candidate against the shipped one on the same >= 200 validation-pool episodes,
exact McNemar test (scenarios/dataset/selection.py; protocol subjects are refused before anything runs). The AVX2
kernels of tests/conftest.py are pinned before numpy or torch is imported (a variable already set wins) and
recorded in every outcome file (``kernels``); records of other kernels are run again, older ones without the field
reused.

    python scripts/select_checkpoint.py vla:runs/r/final/best vla:checkpoints/forceu-vla+pool-dagger \
        --episodes 200 --layout stratified --out out/select

With ``--noise-seeds 0,1`` each model runs every episode once per noise seed (the policy's ``seed``, as
``NAME?seed=K``; seed 0 reuses the single-seed record), and the decision is paired per episode over the seeds: the
mean success difference and the episode-level sign-flip test, the pooled discordant counts beside it
(scenarios/dataset/noise_seeds.py). ``--status`` then shows each model's finished episodes per seed.

    python scripts/select_checkpoint.py vla:runs/r/final/best vla:checkpoints/forceu-vla+pool-dagger \
        --episodes 200 --layout stratified --out out/select --noise-seeds 0,1
"""

import sys

from scenarios.dataset.selection import main

if __name__ == "__main__":
    sys.exit(main())
