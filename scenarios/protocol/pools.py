"""Which subjects do what: the training pool, the validation pool and the protocols' held-out subjects, disjoint.

* **training** (``TRAINING_SUBJECTS``): demonstrations and DAgger rounds (0-9, the paper's ten; 20-99 and 104-153,
  the wider pools of later lines, ``docs/vla.md``);
* **validation** (``VALIDATION_SUBJECTS``): choosing checkpoints, closed loop during training and DAgger
  (10-19, and 160-199 for the stratified layout of ``scenarios.dataset.validation``);
* **protocols** (:func:`protocol_subject_ids`): what the built-in evaluation protocols scan (101-103 for quick,
  paper, robustness and faults; 200-244 for population). Nothing is chosen or trained on them: every selection
  (in-training validation, DAgger, demonstrations) calls :func:`refuse_protocol_subjects`.
"""

from __future__ import annotations

from typing import Iterable

from scenarios.protocol.model import TRAINING_SUBJECTS, training_pool
from twin.errors import ForceuError

VALIDATION_SUBJECTS = (*range(10, 20), *range(160, 200))


class SubjectPoolError(ForceuError, ValueError):
    """Subjects asked for a use their pool forbids (a protocol's subjects for selection or training)."""


def id_ranges(ids: Iterable[int], dash: str = "-") -> str:
    """Ids as ranges, e.g. ``10-19, 160-199``."""
    ids = sorted(set(ids))
    starts = [i for i in ids if i - 1 not in ids]
    ends = [i for i in ids if i + 1 not in ids]
    return ", ".join(f"{a}{dash}{b}" if b > a else str(a) for a, b in zip(starts, ends))


def protocol_subject_ids() -> set[int]:
    """Every subject a built-in evaluation protocol scans."""
    from scenarios.protocol import held_out_subject_ids  # the catalogue imports this module's neighbours

    return held_out_subject_ids()


def refuse_protocol_subjects(subjects: Iterable[int], what: str) -> None:
    """Refuse to select or train on any protocol's subjects.

    Args:
        subjects: the subject ids a selection or training step would use.
        what: who asks, for the message (e.g. ``"validation"``, ``"forceu dagger --subjects"``).

    Raises:
        SubjectPoolError: names the protocol subjects among ``subjects`` and the pools to use instead.
    """
    reserved = sorted(set(int(s) for s in subjects) & protocol_subject_ids())
    if reserved:
        raise SubjectPoolError(
            f"{what}: {'subjects' if len(reserved) > 1 else 'subject'} {id_ranges(reserved)} "
            f"{'belong' if len(reserved) > 1 else 'belongs'} to an evaluation protocol (its subjects: "
            f"{id_ranges(protocol_subject_ids())}) and never choose or train a policy; validate on "
            f"{id_ranges(VALIDATION_SUBJECTS)}, train on {training_pool()}")
