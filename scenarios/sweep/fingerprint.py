"""What a ``vla:`` arm's episodes are made with: a digest of its checkpoint folder, kept in the sweep's manifest,
so that a sweep resumed after the checkpoint was replaced refuses rather than mixing two models under one label
(:func:`scenarios.sweep.engine.run_sweep` checks it as the sweep starts)."""

from __future__ import annotations

import hashlib
from typing import TYPE_CHECKING

from scenarios.policies.registry import checkpoint_folder, split_name
from scenarios.sweep.store import SweepError
from twin.errors import ForceuError

if TYPE_CHECKING:
    from scenarios.sweep.engine import Arm


def arm_fingerprint(policy: str) -> str | None:
    """What a ``vla:`` arm's episodes are made with: a digest of its checkpoint folder's files (weights, config,
    normalisation, training state). The arm's record folder is named after the path, so without it a sweep resumed
    after the checkpoint there was replaced would mix two models under one label. None for other policies and for
    a name that does not resolve (its episodes report that error). Reads files only (no torch import)."""
    try:
        target, _ = split_name(policy)
        if not target.startswith("vla:"):
            return None
        folder = checkpoint_folder(target[len("vla:"):])
    except ForceuError:
        return None
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.iterdir() if p.is_file()):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def check_fingerprints(root, manifest: dict, arms: list[Arm]) -> None:
    """Refuse to resume an arm whose checkpoint changed since its records were made; note each arm's fingerprint
    (an arm of a manifest from before fingerprints gets the current one: its earlier records cannot be checked).

    Args:
        root: the sweep's directory (named in the error).
        manifest: the sweep's manifest (``sweep.json``), whose ``arms`` this updates in place.
        arms: the arms of this run.

    Raises:
        SweepError: names the arm, both fingerprints and what to do.
    """
    now = {a.slug: arm_fingerprint(a.policy) for a in arms}
    for entry in manifest["arms"]:
        fingerprint, recorded = now.get(entry["slug"]), entry.get("fingerprint")
        if recorded and fingerprint and recorded != fingerprint:
            raise SweepError(f"{root}: arm {entry['label']!r} was recorded with checkpoint {recorded}, but "
                             f"{entry['policy'][4:]} now holds {fingerprint} (another model); choose another --out, "
                             f"or move its records ({entry['slug']}/) away to run it again")
        if fingerprint and not recorded:
            entry["fingerprint"] = fingerprint
    known = {a["slug"] for a in manifest["arms"]}
    manifest["arms"] += [{**a.to_dict(), **({"fingerprint": now[a.slug]} if now[a.slug] else {})}
                         for a in arms if a.slug not in known]
