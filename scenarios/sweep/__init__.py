"""Many episodes: a protocol's (policy, episode) jobs on one pool, with one record store and one progress bar.

* :mod:`~scenarios.sweep.arms` — the arms (policy on a controller), their labels and record folders;
  :mod:`~scenarios.sweep.engine` — jobs, :func:`run_sweep` (resumable, reproducible) and the twin's
  episode function :func:`run_twin_episode`; :mod:`~scenarios.sweep.fingerprint` — the digest of a ``vla:`` arm's
  checkpoint that a resumed sweep checks.
* :mod:`~scenarios.sweep.pool` — the one pool (serial | spawn processes | Ray) and its worker set-up, used by
  ``run``, ``compare``, ``collect`` and ``dagger``; the one progress bar.
* :mod:`~scenarios.sweep.store` — the sweep's files (atomic JSON records, manifest, lock).
* :mod:`~scenarios.sweep.synthetic` — a cheap deterministic episode function for report tests.
"""

from __future__ import annotations

from scenarios.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "Arm": "arms",
    "EpisodeJob": "engine",
    "SweepSummary": "engine",
    "make_jobs": "engine",
    "run_sweep": "engine",
    "run_twin_episode": "engine",
    "natural_controller": "arms",
    "SweepError": "store",
    "SweepStore": "store",
})  # lazy (PEP 562): importing the package imports none of its modules
