"""The collection plan: which (subject, task, repetition) episodes to record, from where, with which seed.

The paper's design (Dataset section): 10 subjects x 5 tasks x 9 repetitions = 450 trajectories, starts from 8
directions 45 degrees apart, three body types (a property of each subject). Each entry's start direction and
lying position are fixed functions of its indices, so the 9 repetitions of a (subject, task) cover all 8
directions and the three lying positions three times each, and a resumed collection rebuilds the same plan.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from scenarios.protocol.pools import refuse_protocol_subjects
from twin import spec
from twin.errors import ForceuError
from twin.tasks import TASKS


class PlanError(ForceuError, RuntimeError):
    """A collection plan that cannot be made or resumed (bad range, different plan in the same directory)."""


PAPER_SUBJECTS = tuple(range(10))
PAPER_TASKS = tuple(TASKS)
PAPER_REPETITIONS = 9
LYING_ORDER = ("nominal", "higher", "lower")
ATTEMPT_SEED_STRIDE = 1_000_003  # a retried entry's seed moves by a prime stride, away from all first seeds


@dataclass(frozen=True)
class PlanEntry:
    """One episode to record (retried with new seeds until it succeeds or runs out of attempts).

    Attributes:
        subject: subject index (its anatomy and body type come from the subject catalogue).
        task: task id 1-5 (``twin.tasks.TASKS``).
        repetition: 0-based repetition of this (subject, task).
        start_direction: approach direction 0-7 (45 degrees apart).
        lying_position: a key of ``twin.spec.LYING_POSITIONS``.
    """

    subject: int
    task: int
    repetition: int
    start_direction: int
    lying_position: str

    @property
    def key(self) -> str:
        """The entry's file stem in the staging folder, e.g. ``s03-t2-r05``."""
        return f"s{self.subject:02d}-t{self.task}-r{self.repetition:02d}"

    def seed(self, base_seed: int, attempt: int = 0) -> int:
        """The episode seed of an attempt (0 is the first)."""
        return base_seed + self.subject * 10_000 + self.task * 100 + self.repetition + attempt * ATTEMPT_SEED_STRIDE

    def as_dict(self) -> dict:
        return asdict(self)


def parse_index_list(text: str, valid: tuple[int, ...] | range | None = None, what: str = "index") -> list[int]:
    """Parse ``"0-9"``, ``"0,3,5-7"`` or ``"4"`` into a sorted list of unique ints.

    Raises:
        PlanError: malformed text or an index outside ``valid``.
    """
    out: set[int] = set()
    for part in str(text).replace(" ", "").split(","):
        if not part:
            continue
        try:
            lo, _, hi = part.partition("-")
            a, b = int(lo), int(hi) if hi else int(lo)
        except ValueError:
            raise PlanError(f"cannot read {what} list {text!r}; write e.g. '0-9' or '0,3,5-7'") from None
        if b < a:
            raise PlanError(f"{what} range {part!r} runs backwards")
        out.update(range(a, b + 1))
    if not out:
        raise PlanError(f"empty {what} list {text!r}")
    if valid is not None:
        bad = sorted(out - set(valid))
        if bad:
            raise PlanError(f"{what} {bad} out of range; valid: {min(valid)}-{max(valid)}")
    return sorted(out)


def make_plan(subjects: list[int] | tuple[int, ...] = PAPER_SUBJECTS,
              tasks: list[int] | tuple[int, ...] = PAPER_TASKS,
              repetitions: int = PAPER_REPETITIONS,
              episodes: int | None = None) -> list[PlanEntry]:
    """The ordered plan; ``episodes`` keeps its first N entries.

    The order is repetition-major (rep 0 of every subject and task first), so a short plan still spreads
    over tasks and subjects, and episode indices follow this order.

    Raises:
        PlanError: unknown task, no subjects, repetitions < 1, or episodes outside 1..len(plan).
        scenarios.protocol.pools.SubjectPoolError: an evaluation protocol's subject among ``subjects`` (a
            demonstration or a DAgger episode trains on it).
    """
    refuse_protocol_subjects(subjects, "the collection plan (demonstrations and DAgger episodes train a policy)")
    bad_tasks = [t for t in tasks if t not in TASKS]
    if bad_tasks:
        raise PlanError(f"unknown task ids {bad_tasks}; valid: {sorted(TASKS)}")
    if not subjects:
        raise PlanError("the plan needs at least one subject")
    if repetitions < 1:
        raise PlanError(f"repetitions must be >= 1, got {repetitions}")
    plan = []
    for rep in range(repetitions):
        for subject in subjects:
            for task in tasks:
                direction = (rep + subject + task) % len(spec.START_DIRECTIONS)
                lying = LYING_ORDER[(rep + subject) % len(LYING_ORDER)]
                plan.append(PlanEntry(int(subject), int(task), rep, direction, lying))
    if episodes is not None:
        if not 1 <= episodes <= len(plan):
            raise PlanError(f"--episodes {episodes} outside 1..{len(plan)} (the plan of {len(subjects)} subjects "
                            f"x {len(tasks)} tasks x {repetitions} repetitions)")
        plan = plan[:episodes]
    return plan
