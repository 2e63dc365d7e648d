"""The pieces of ``forceu train``'s recipe (docs/vla.md "Recipe"): the frozen encoders and their cached tokens,
the frames they are pretrained on, the checkpoint a run starts from, and the closed-loop validation of each
checkpoint. The verb itself (arguments, plan, summary) is :mod:`scenarios.commands.train`.

torch and the vla model code are imported inside the functions, never at import time.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from twin.errors import UsageError


def cached_tokens(args: argparse.Namespace, config, roots: list, encoders: Path):
    """(frame store, tokens, cache folders): the frozen encoders' tokens of every frame, pretraining the encoders
    (``--pretrain-encoders``) where they are missing and caching each data root once (``vla.token_cache``: a root
    already cached under these encoders, e.g. an earlier DAgger round's, is read, not encoded again)."""
    from vla.config import get_config
    from vla.model import VLAModel
    from vla.pretrain import ENCODERS_FILE, load_encoders, load_frames, pretrain_encoders
    from vla.token_stream import streamed_frames

    progress = not args.no_progress
    decoded = {}
    if not (encoders / ENCODERS_FILE).is_file():
        if not args.pretrain_encoders:
            raise UsageError(f"{encoders} holds no pretrained encoders: add --pretrain-encoders to make them")
        stores = [load_frames([root], config.horizon, progress=progress) for root in roots]
        pretrain_encoders(config, pretraining_frames(stores), encoders, steps=args.pretrain_steps,
                          progress=progress)
        decoded = {str(root): s for root, s in zip(roots, stores)}  # cached below without decoding them again
        del stores
    probe = VLAModel(get_config("pi0.5+us", size=config.size, camera_size=config.camera_size,
                                us_size=config.us_size))  # builds both encoders whatever the preset
    load_encoders(probe, encoders)
    # a root not decoded above is cached a batch at a time (bounded memory); the result is memory-mapped
    return streamed_frames(roots, config.horizon, encoders, probe, decoded, progress=progress)


def encoders_from(checkpoint: str, encoders: Path) -> None:
    """Export a checkpoint's frozen encoders into ``encoders`` (if it has none), else check they are the same."""
    from vla.pretrain import ENCODERS_FILE, export_encoders, same_encoders

    if not (encoders / ENCODERS_FILE).is_file():
        export_encoders(checkpoint, encoders)
    elif not same_encoders(checkpoint, encoders):
        raise UsageError(f"{encoders} holds other encoders than checkpoint {checkpoint}: choose an empty "
                         "--encoders DIR for --encoders-from, or drop --encoders-from")


def learner_stats(init_from: str | None) -> dict | None:
    """The normalisation statistics of the checkpoint a run starts from (None without --init-from): its weights
    were learned with them, so a continued run keeps them rather than recomputing them over new data."""
    if not init_from:
        return None
    from vla.checkpoint import STATS, resolve_checkpoint

    return json.loads((resolve_checkpoint(init_from) / STATS).read_text())


def prepare_model(model, encoders: Path, init_from: str | None) -> None:
    """Load the frozen encoders and, for a DAgger round, the previous learner's weights."""
    from vla.pretrain import load_encoders

    if init_from:
        from vla.checkpoint import load_model

        previous = load_model(init_from)
        if previous.config.name != model.config.name:
            raise UsageError(f"--init-from {init_from} is preset {previous.config.name!r}, not {model.config.name!r}")
        if model.config.us_history and not previous.config.us_history:
            load_adding_history(model, previous, init_from)
        elif previous.config.us_history and not model.config.us_history:
            raise UsageError(f"--init-from {init_from} was trained with --us-history: add --us-history")
        else:
            model.load_state_dict(previous.state_dict())
    load_encoders(model, encoders)


def load_adding_history(model, previous, init_from: str) -> None:
    """Start a ``us_history`` model from a checkpoint without it: every weight is the checkpoint's, the previous
    frame's marker keeps its fresh initialisation. Only FUSFM models qualify (their prefix keeps its length; a
    'prefix' ultrasound model gains 64 prefix positions that the checkpoint has no weights for)."""
    if model.config.ultrasound != "fusfm":
        raise UsageError(f"--us-history with --init-from {init_from}: only FUSFM presets can start from a checkpoint "
                         f"without the history ({model.config.name!r} puts the frames in the prefix, whose positions "
                         "would change); train it from scratch")
    missing, unexpected = model.load_state_dict(previous.state_dict(), strict=False)
    if unexpected or set(missing) != {"us_prev_embed"}:
        raise UsageError(f"--init-from {init_from}: weights do not fit the --us-history model (missing {missing}, "
                         f"unexpected {unexpected})")


def pretraining_frames(stores):
    """The frames the encoders are pretrained on: those of the training subjects (``TRAINING_SUBJECTS``: 0-9 and
    the wider pool 20-99), never a validation (10-19) or held-out subject's, whichever datasets were given.

    ``stores``: one ``vla.pretrain.FrameStore`` or several (one a data root), joined by
    ``vla.token_cache.concat_stores`` keeping the training subjects' rows only (the peak memory is the stores plus
    the result, not a concatenation of the stores besides).

    Raises:
        UsageError: the data hold no frame of a training subject.
    """
    import numpy as np

    from scenarios.protocol.model import TRAINING_SUBJECTS, training_pool
    from vla.pretrain import FrameStore
    from vla.token_cache import concat_stores

    stores = [stores] if isinstance(stores, FrameStore) else list(stores)
    masks = [np.isin(s.subjects, sorted(TRAINING_SUBJECTS)) for s in stores]
    if not any(m.any() for m in masks):
        found = sorted({int(v) for s in stores for v in s.subjects})
        raise UsageError(f"the data hold no frame of a training subject ({training_pool()}) to pretrain the encoders "
                         f"on (subjects found: {found}); collect demonstrations with `forceu collect` first")
    return concat_stores(stores, rows=masks)


class Validator:
    """Closed-loop success of each checkpoint on the validation subjects (never a protocol's: ``validation_success``
    refuses them); the best is copied to OUT/best."""

    def __init__(self, out: Path, episodes: int, layout: str = "crossed"):
        self.out, self.episodes, self.layout, self.history, self.best = out, episodes, layout, [], -1.0

    def __call__(self, step: int, checkpoint: Path) -> None:
        """Run the episodes on the checkpoint written at ``step``; copy it to OUT/best when its success is the best
        so far (ties go to the later checkpoint)."""
        import shutil

        from scenarios.dataset.validation import validation_success
        from scenarios.protocol.pools import id_ranges

        rate, details = validation_success(str(checkpoint), self.episodes, self.layout)
        self.history.append({"step": step, "success": rate, **details})
        with (self.out / "validation.jsonl").open("a") as fh:
            fh.write(json.dumps(self.history[-1]) + "\n")
        subjects = details.get("subjects")
        print(f"validation at step {step}: {rate:.0%} of {self.episodes} episodes "
              f"{'on subjects ' + id_ranges(subjects) + ' ' if subjects else ''}({self.layout})",
              file=sys.stderr)
        if rate >= self.best:
            self.best = rate
            shutil.rmtree(self.out / "best", ignore_errors=True)
            unneeded = shutil.ignore_patterns("trainer_state.pt", "online.safetensors")  # inference reads neither
            shutil.copytree(checkpoint, self.out / "best", ignore=unneeded)
