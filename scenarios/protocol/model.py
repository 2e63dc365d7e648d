"""The scenario model: a declarative, validated, JSON-serialisable protocol and its expansion into episodes.

A :class:`Scenario` says *which* episodes a comparison runs: tasks, subjects per BMI class, trials per class,
start directions and a list of :class:`Condition` (lying position, breathing, patient shift). ``expand()`` turns
it into a deterministic list of :class:`EpisodePlan` — the same list, in the same order and with the same seeds,
on every machine. Every policy of a comparison runs the same plans (common random numbers: the policies see the
same subjects, starts and sensor-noise seeds, so their differences are not sampling noise between arms).

Trial ``i`` of body class ``b`` on task ``t`` (``j = b * trials_per_body_type + i`` counts the trials of a task):

* subject   = ``subjects[b][i % len(subjects[b])]``
* direction = ``start_directions[(j + task_position) % len(start_directions)]``
* condition = ``conditions[j % len(conditions)]``
* seed      = ``base_seed + 10_000 * task + 1_000 * b + i``

so with 15 trials per class, 8 directions and 3 conditions every class gets each condition 5 times and every
direction about twice, and a resumed sweep rebuilds exactly the same plans.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from twin import spec
from twin.tasks import TASKS
from twin.breathing import AMPLITUDES_M
from twin.errors import ForceuError

BREATHING_MODES = tuple(AMPLITUDES_M)  # none, normal, deep
# subjects that train policies (0-9, the paper's ten; 20-49, the wider pool of checkpoints/lines/forceu-vla+dagger-wide;
# 50-99, that of the pool-encoder line's later rounds; 104-153, the new-subject rounds of docs/vla.md); held-out
# protocols never use them (the pools: scenarios.protocol.pools)
TRAINING_SUBJECTS = frozenset((*range(10), *range(20, 100), *range(104, 154)))


def training_pool(dash: str = "-") -> str:
    """``TRAINING_SUBJECTS`` as ranges for messages and reports, e.g. ``0-9, 20-99``."""
    ids = sorted(TRAINING_SUBJECTS)
    starts = [i for i in ids if i - 1 not in TRAINING_SUBJECTS]
    ends = [i for i in ids if i + 1 not in TRAINING_SUBJECTS]
    return ", ".join(f"{a}{dash}{b}" if b > a else str(a) for a, b in zip(starts, ends))


MAX_TRIALS = 1_000  # trials per (task, body class); keeps the seed formula collision-free
MAX_SHIFT_M = 0.10


class ScenarioError(ForceuError, ValueError):
    """A scenario that is not valid; the message names the field, the value and the valid values."""

    def __init__(self, field_name: str, detail: str, source: str | None = None):
        where = f"{source}: " if source else ""
        super().__init__(f"{where}scenario field {field_name!r}: {detail}")
        self.field, self.detail, self.source = field_name, detail, source


def _as_json_object(obj: Any) -> dict[str, Any]:
    """A dataclass as a dict, without its ``fault`` and ``held_force`` when unset (JSON written before they existed
    stays equal)."""
    out = dataclasses.asdict(obj)
    for key in ("fault", "held_force"):
        if out.get(key) is None:
            out.pop(key, None)
    return out


def _fail(field_name: str, value: Any, valid: str) -> None:
    raise ScenarioError(field_name, f"got {value!r}; valid: {valid}")


@dataclass(frozen=True)
class Condition:
    """One set of patient conditions an episode runs under.

    Attributes:
        name: short label used in reports (``nominal``, ``lying_higher``, ``deep_breathing``, ...).
        lying_position: a key of ``twin.spec.LYING_POSITIONS`` (offset of the body along the bed).
        breathing: ``none``, ``normal`` or ``deep`` (``twin.breathing``).
        patient_shift_m: the patient moves this far along the bed (torso x, cranial positive) [m] in the
            middle of the scan; None for no shift.
        fault: an injected fault (``scenarios.runner.faults.FAULTS``: sensor, policy or patient) or None.
    """

    name: str
    lying_position: str = "nominal"
    breathing: str = "normal"
    patient_shift_m: float | None = None
    fault: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """As a JSON object; ``fault`` only when set (so protocols and sweeps from before faults stay equal)."""
        return _as_json_object(self)

    def validate(self, where: str = "conditions") -> None:
        """Raise ScenarioError naming the first invalid field."""
        if not isinstance(self.name, str) or not self.name.strip() or "/" in self.name:
            _fail(f"{where}.name", self.name, "a non-empty label without '/'")
        if not isinstance(self.lying_position, str) or self.lying_position not in spec.LYING_POSITIONS:
            _fail(f"{where}.lying_position", self.lying_position, ", ".join(spec.LYING_POSITIONS))
        if not isinstance(self.breathing, str) or self.breathing not in BREATHING_MODES:
            _fail(f"{where}.breathing", self.breathing, ", ".join(BREATHING_MODES))
        shift = self.patient_shift_m
        if shift is not None and (isinstance(shift, bool) or not isinstance(shift, (int, float))
                                  or not -MAX_SHIFT_M <= shift <= MAX_SHIFT_M):
            _fail(f"{where}.patient_shift_m", shift, f"null or a number in [-{MAX_SHIFT_M}, {MAX_SHIFT_M}] m")
        from scenarios.runner.faults import FAULTS  # a table of names only: no PyBullet

        if self.fault is not None and (not isinstance(self.fault, str) or self.fault not in FAULTS):
            _fail(f"{where}.fault", self.fault, "null or one of " + ", ".join(FAULTS))


@dataclass(frozen=True)
class EpisodePlan:
    """One episode of a protocol, JSON-serialisable; ``to_episode_spec()`` gives the runner's EpisodeSpec.

    Attributes:
        episode_id: stable key within the scenario, e.g. ``t2-obese-07``.
        scenario: name of the scenario it belongs to.
        task: task id 1-5.
        subject: subject id (``twin.anatomy.make_subject``).
        body_type: the BMI class the trial counts for (passed to the runner).
        trial: 0-based trial index within (task, body class).
        seed: episode seed (sensor noise, breathing phase, policy sampling).
        start_direction: approach direction 0-7 (paper Fig. 3(c), 45 degrees apart).
        condition: name of the Condition; its fields follow.
        max_duration_s: episode time limit [s]; None keeps the runner's default.
        force_setpoint_n: contact-force set-point [N]; None keeps the runner's default.
        fault: the condition's injected fault, or None.
        held_force: the supervisor's held-force governor on (true) or off (false); None keeps the runner's default.
    """

    episode_id: str
    scenario: str
    task: int
    subject: int
    body_type: str
    trial: int
    seed: int
    start_direction: int
    condition: str
    lying_position: str
    breathing: str
    patient_shift_m: float | None
    max_duration_s: float | None
    force_setpoint_n: float | None
    fault: str | None = None
    held_force: bool | None = None

    def to_dict(self) -> dict[str, Any]:
        """As a JSON object; ``fault`` and ``held_force`` only when set (records from before them stay equal)."""
        return _as_json_object(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "EpisodePlan":
        return cls(**{f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data})

    def to_episode_spec(self):
        """The runner's ``scenarios.runner.episode.EpisodeSpec`` (imports the runner, so PyBullet)."""
        from scenarios.runner.episode import EpisodeSpec

        kwargs: dict[str, Any] = dict(task=self.task, subject=self.subject, seed=self.seed, body_type=self.body_type,
                                      lying_position=self.lying_position, start_direction=self.start_direction,
                                      breathing=self.breathing, patient_shift_m=self.patient_shift_m,
                                      fault=self.fault)
        if self.max_duration_s is not None:
            kwargs["max_duration_s"] = self.max_duration_s
        if self.force_setpoint_n is not None:
            kwargs["force_setpoint_n"] = self.force_setpoint_n
        if self.held_force is not None:
            kwargs["held_force"] = self.held_force
        return EpisodeSpec(**kwargs)


def _int_tuple(value: Any, field_name: str, valid: str) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        _fail(field_name, value, f"a list of {valid}")
    items = list(value)
    if not items or any(isinstance(v, bool) or not isinstance(v, int) for v in items):
        _fail(field_name, value, f"a non-empty list of integers ({valid})")
    if len(set(items)) != len(items):
        _fail(field_name, value, "a list without repeated values")
    return tuple(items)


@dataclass(frozen=True)
class Scenario:
    """A comparison protocol (see the module docstring for how it expands).

    Attributes:
        name: the scenario's name (``paper``, ``quick``, ``robustness`` or a user's own).
        description: one paragraph for the report.
        tasks: task ids (``twin.tasks.TASKS``).
        subjects: BMI class (``twin.spec.BODY_TYPES``) -> subject ids; the trials of a class cycle over them.
        trials_per_body_type: trials per task and BMI class (the paper: 15).
        start_directions: approach directions cycled over the trials (``twin.spec.START_DIRECTIONS``).
        conditions: patient conditions cycled over the trials.
        held_out: when true, the training subjects (``TRAINING_SUBJECTS``: 0-9, 20-99, 104-153) are refused.
        base_seed: first seed of the seed formula.
        max_duration_s: episode time limit [s]; None keeps the runner's default.
        force_setpoint_n: contact-force set-point [N]; None keeps the runner's default.
        held_force: the safety supervisor's held-force governor (``controllers.held_force``) on (true) or off
            (false); None keeps the runner's default (docs/control.md).
    """

    name: str
    description: str
    tasks: tuple[int, ...]
    subjects: dict[str, tuple[int, ...]]
    trials_per_body_type: int
    start_directions: tuple[int, ...] = spec.START_DIRECTIONS
    conditions: tuple[Condition, ...] = (Condition("nominal"),)
    held_out: bool = True
    base_seed: int = 0
    max_duration_s: float | None = None
    force_setpoint_n: float | None = None
    held_force: bool | None = None
    source: str | None = field(default=None, compare=False, repr=False)  # file it was read from, for errors

    def __post_init__(self):
        self.validate()

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Raise ScenarioError naming the first invalid field and its valid values."""
        src = self.source
        try:
            if not isinstance(self.name, str) or not self.name.strip() or not self.name.replace("-", "_").replace(
                    ".", "_").isidentifier():
                _fail("name", self.name, "a non-empty identifier-like name, e.g. 'quick' or 'my-protocol'")
            if not isinstance(self.description, str):
                _fail("description", self.description, "a string")
            bad = [t for t in self.tasks if t not in TASKS]
            if bad or not self.tasks:
                _fail("tasks", list(self.tasks), f"a non-empty list of task ids from {list(TASKS)}")
            if not isinstance(self.subjects, dict) or not self.subjects:
                _fail("subjects", self.subjects, f"an object mapping body types {list(spec.BODY_TYPES)} to ids")
            for body, ids in self.subjects.items():
                if body not in spec.BODY_TYPES:
                    _fail(f"subjects.{body}", body, f"body types {', '.join(spec.BODY_TYPES)}")
                if any(i < 0 for i in ids):
                    _fail(f"subjects.{body}", list(ids), "non-negative subject ids")
                if self.held_out and any(i in TRAINING_SUBJECTS for i in ids):
                    _fail(f"subjects.{body}", list(ids), f"held-out subject ids outside {training_pool()} (the "
                          "training subjects; set held_out to false to evaluate on them)")
            trials = self.trials_per_body_type
            if isinstance(trials, bool) or not isinstance(trials, int) or not 1 <= trials < MAX_TRIALS:
                _fail("trials_per_body_type", trials, f"an integer in 1-{MAX_TRIALS - 1}")
            bad = [d for d in self.start_directions if d not in spec.START_DIRECTIONS]
            if bad:
                _fail("start_directions", list(self.start_directions), f"ids from {list(spec.START_DIRECTIONS)}")
            if not self.conditions:
                _fail("conditions", [], "a non-empty list of conditions")
            for k, cond in enumerate(self.conditions):
                cond.validate(f"conditions[{k}]")
            names = [c.name for c in self.conditions]
            if len(set(names)) != len(names):
                _fail("conditions", names, "conditions with distinct names")
            if not isinstance(self.held_out, bool):
                _fail("held_out", self.held_out, "true or false")
            if isinstance(self.base_seed, bool) or not isinstance(self.base_seed, int) or self.base_seed < 0:
                _fail("base_seed", self.base_seed, "a non-negative integer")
            for name, lo, hi in (("max_duration_s", 1.0, 3600.0), ("force_setpoint_n", *spec.FORCE_SETPOINT_RANGE_N)):
                value = getattr(self, name)
                if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                          or not lo <= value <= hi):
                    _fail(name, value, f"null (the runner's default) or a number in [{lo}, {hi}]")
            if self.held_force is not None and not isinstance(self.held_force, bool):
                _fail("held_force", self.held_force, "null (the runner's default), true (the held-force governor "
                      "on) or false (off)")
        except ScenarioError as exc:
            if src and exc.source is None:
                raise ScenarioError(exc.field, exc.detail, src) from None
            raise

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; ``Scenario.from_dict(s.to_dict()) == s``."""
        return {
            "name": self.name, "description": self.description, "tasks": list(self.tasks),
            "subjects": {b: list(ids) for b, ids in self.subjects.items()},
            "trials_per_body_type": self.trials_per_body_type, "start_directions": list(self.start_directions),
            "conditions": [c.to_dict() for c in self.conditions], "held_out": self.held_out,
            "base_seed": self.base_seed, "max_duration_s": self.max_duration_s,
            "force_setpoint_n": self.force_setpoint_n,
            **({} if self.held_force is None else {"held_force": self.held_force}),
        }

    @classmethod
    def from_dict(cls, data: Any, source: str | None = None) -> "Scenario":
        """Build and validate a scenario from a dict (a parsed JSON file).

        Raises:
            ScenarioError: an unknown or missing field, a wrong type or value (names it and the valid values).
        """
        if not isinstance(data, dict):
            raise ScenarioError("<root>", f"got a {type(data).__name__}; valid: a JSON object", source)
        known = [f.name for f in dataclasses.fields(cls) if f.name != "source"]
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ScenarioError(unknown[0], f"unknown field; valid fields: {', '.join(known)}", source)
        required = [f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING
                    and f.default_factory is dataclasses.MISSING]
        missing = [k for k in required if k not in data]
        if missing:
            raise ScenarioError(missing[0], f"missing; required fields: {', '.join(required)}", source)
        kwargs = dict(data)
        try:
            kwargs["tasks"] = _int_tuple(data["tasks"], "tasks", f"task ids {list(TASKS)}")
            subjects = data["subjects"]
            if not isinstance(subjects, dict):
                _fail("subjects", subjects, f"an object mapping body types {list(spec.BODY_TYPES)} to id lists")
            kwargs["subjects"] = {b: _int_tuple(ids, f"subjects.{b}", "subject ids") for b, ids in subjects.items()}
            if "start_directions" in data:
                kwargs["start_directions"] = _int_tuple(data["start_directions"], "start_directions",
                                                        f"directions {list(spec.START_DIRECTIONS)}")
            if "conditions" in data:
                kwargs["conditions"] = _conditions(data["conditions"])
        except ScenarioError as exc:
            raise ScenarioError(exc.field, exc.detail, source) from None
        return cls(**kwargs, source=source)

    def replace(self, **overrides: Any) -> "Scenario":
        """A copy with some fields replaced (validated like a file), e.g. ``quick.replace(trials_per_body_type=1)``."""
        data = self.to_dict()
        data.update(overrides)
        return Scenario.from_dict(data)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    # ------------------------------------------------------------------ expansion
    @property
    def body_types(self) -> tuple[str, ...]:
        """BMI classes in ``twin.spec.BODY_TYPES`` order."""
        return tuple(b for b in spec.BODY_TYPES if b in self.subjects)

    def expand(self) -> list[EpisodePlan]:
        """All episodes of the protocol, ordered by task, body class, trial."""
        plans = []
        n_dir, n_cond = len(self.start_directions), len(self.conditions)
        for t_pos, task in enumerate(self.tasks):
            for b_pos, body in enumerate(self.body_types):
                ids = self.subjects[body]
                b_index = spec.BODY_TYPES.index(body)
                for i in range(self.trials_per_body_type):
                    j = b_pos * self.trials_per_body_type + i
                    cond = self.conditions[j % n_cond]
                    plans.append(EpisodePlan(
                        episode_id=f"t{task}-{body}-{i:03d}", scenario=self.name, task=task, subject=ids[i % len(ids)],
                        body_type=body, trial=i, seed=self.base_seed + 10_000 * task + 1_000 * b_index + i,
                        start_direction=self.start_directions[(j + t_pos) % n_dir], condition=cond.name,
                        lying_position=cond.lying_position, breathing=cond.breathing,
                        patient_shift_m=cond.patient_shift_m, max_duration_s=self.max_duration_s,
                        force_setpoint_n=self.force_setpoint_n, fault=cond.fault, held_force=self.held_force))
        return plans


def _conditions(value: Any) -> tuple[Condition, ...]:
    if not isinstance(value, list) or not value:
        _fail("conditions", value, "a non-empty list of objects with fields name, lying_position, breathing, "
              "patient_shift_m")
    known = [f.name for f in dataclasses.fields(Condition)]
    out = []
    for k, item in enumerate(value):
        if not isinstance(item, dict):
            _fail(f"conditions[{k}]", item, f"an object with fields {', '.join(known)}")
        unknown = sorted(set(item) - set(known))
        if unknown:
            raise ScenarioError(f"conditions[{k}].{unknown[0]}", f"unknown field; valid fields: {', '.join(known)}")
        if "name" not in item:
            raise ScenarioError(f"conditions[{k}].name", "missing; every condition needs a name")
        out.append(Condition(**item))
    return tuple(out)


def load_scenario_file(path: str | Path) -> Scenario:
    """Read a scenario JSON file.

    Raises:
        ScenarioError: unreadable JSON or an invalid field (the message names the file and the field).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise ScenarioError("<file>", "no such file", str(path)) from None
    except IsADirectoryError:
        raise ScenarioError("<file>", "is a folder; give a scenario JSON file or a protocol name", str(path)) \
            from None
    except UnicodeDecodeError as exc:
        raise ScenarioError("<file>", f"not UTF-8 text ({exc.reason} at byte {exc.start})", str(path)) from None
    except json.JSONDecodeError as exc:
        raise ScenarioError("<file>", f"not valid JSON ({exc})", str(path)) from None
    return Scenario.from_dict(data, source=str(path))
