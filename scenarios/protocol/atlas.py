"""The atlas table: the success set (``twin.views.success_set``) of many (subject, body type, task) triples, and
the check of a protocol's triples against it.

A row says whether the standard plane's view is acceptable at the nominal force, the best view found, the
teacher's target and its margin, and whether any acceptable pose exists; a triple without one is a twin defect
(no policy can succeed there). ``forceu atlas`` computes rows (resumable: ``rows.jsonl`` grows one line per
row) and writes ``atlas.csv``, ``atlas.json`` and ``summary.md``; ``check_protocol`` says which of a protocol's
triples are defects, which fail at the standard plane and which the table lacks. The shipped protocols' triples
are in ``ATLAS_TABLE`` (``forceu atlas --protocol paper --protocol population ... --out ...``, docs/results/atlas/).
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any, Iterable, NamedTuple

from twin.errors import ForceuError
from twin.io import read_json_lines

ATLAS_TABLE = Path(__file__).resolve().parent / "atlas.csv"  # the shipped protocols' triples
COLUMNS = ("subject", "body_type", "task", "standard_ok", "standard_visible", "standard_angle_deg",
           "standard_offset_mm", "standard_slack", "best_visible", "best_slack", "best_dist_mm", "best_rot_deg",
           "acceptable", "target_visible", "target_slack", "target_dist_mm", "target_rot_deg", "margin_mm",
           "margin_deg", "evaluations", "cpu_s")


class AtlasError(ForceuError, ValueError):
    """An atlas table that cannot be read; the message names the file and the problem."""


def _r(value: float, digits: int = 3) -> float | None:
    return None if value is None or math.isnan(value) else round(float(value), digits)


def atlas_row(subject_id: int, body_type: str | None, task_id: int) -> dict[str, Any]:
    """The table row of one triple (``body_type`` None: the subject's own), with the poses (``T_*``, 4x4 lists)."""
    from twin.anatomy import make_subject
    from twin.views.success_set import pose_distance, success_set

    subject = make_subject(int(subject_id), body_type)
    cpu0 = time.process_time()
    s = success_set(subject, int(task_id))
    cpu = time.process_time() - cpu0
    best_d = pose_distance(s.standard.T_torso_probe, s.best.T_torso_probe)
    target_d = s.target_distance
    return {"subject": s.subject_id, "body_type": s.body_type, "task": s.task_id, "standard_ok": s.standard_ok,
            "standard_visible": _r(s.standard.visible_frac), "standard_angle_deg": _r(math.degrees(
                s.standard.angle_err_rad), 2), "standard_offset_mm": _r(1e3 * s.standard.offset_err_m, 2),
            "standard_slack": _r(s.standard.slack), "best_visible": _r(s.best.visible_frac),
            "best_slack": _r(s.best.slack), "best_dist_mm": _r(1e3 * best_d[0], 2),
            "best_rot_deg": _r(math.degrees(best_d[1]), 2), "acceptable": s.acceptable,
            "target_visible": _r(s.target.visible_frac), "target_slack": _r(s.target.slack),
            "target_dist_mm": _r(1e3 * target_d[0], 2), "target_rot_deg": _r(math.degrees(target_d[1]), 2),
            "margin_mm": _r(1e3 * s.target_margin.m, 1), "margin_deg": _r(math.degrees(s.target_margin.rad), 1),
            "evaluations": s.evaluations, "cpu_s": _r(cpu, 2),
            "margin_per_move": {k: _r(v, 4) for k, v in s.target_margin.per_move.items()},
            "T_best": s.best.T_torso_probe.round(6).tolist(), "T_target": s.target.T_torso_probe.round(6).tolist()}


def subject_rows(job: tuple[int, str | None, tuple[int, ...]]) -> list[dict[str, Any]]:
    """The rows of one subject's tasks: ``(subject_id, body_type or None, task ids)`` (a pool job)."""
    subject_id, body_type, tasks = job
    return [atlas_row(subject_id, body_type, t) for t in tasks]


def key_of(row: dict[str, Any]) -> tuple[int, str, int]:
    """(subject, body type, task) of a row."""
    return int(row["subject"]), str(row["body_type"]), int(row["task"])


def read_rows(path: Path) -> dict[tuple[int, str, int], dict[str, Any]]:
    """The rows of a ``rows.jsonl`` (an incomplete last line, from an interruption, is skipped) or an
    ``atlas.csv``, by key.

    Raises:
        AtlasError: a CSV without the table's columns.
    """
    path = Path(path)
    if not path.exists():
        return {}
    if path.suffix == ".csv":
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            missing = {"subject", "body_type", "task", "standard_ok", "acceptable"} - set(reader.fieldnames or ())
            if missing:
                raise AtlasError(f"{path}: not an atlas table (missing columns {sorted(missing)})")
            rows = [dict(r, standard_ok=r["standard_ok"] == "True", acceptable=r["acceptable"] == "True")
                    for r in reader]
    else:
        rows = read_json_lines(path)
    return {key_of(r): r for r in rows}


def write_tables(out: Path, rows: Iterable[dict[str, Any]], command: str) -> dict[str, Any]:
    """Write ``atlas.csv``, ``atlas.json`` and ``summary.md`` of the rows into ``out``; returns the summary."""
    from twin.io import atomic_write_text

    rows = sorted(rows, key=key_of)
    summary = summarise(rows)
    lines = [",".join(COLUMNS)]
    lines += [",".join("" if r.get(c) is None else str(r[c]) for c in COLUMNS) for r in rows]
    atomic_write_text(Path(out) / "atlas.csv", "\n".join(lines) + "\n")
    atomic_write_text(Path(out) / "atlas.json", json.dumps({"command": command, "summary": summary, "rows": rows},
                                                           separators=(",", ":")) + "\n")
    atomic_write_text(Path(out) / "summary.md", summary_markdown(summary, command))
    return summary


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts of a table: triples, those failing at the standard plane, those with no acceptable pose (defects),
    per task, and the median CPU time per triple."""
    import numpy as np

    fail = [key_of(r) for r in rows if not _truth(r["standard_ok"])]
    defects = [key_of(r) for r in rows if not _truth(r["acceptable"])]
    cpu = [float(r["cpu_s"]) for r in rows if r.get("cpu_s") not in (None, "")]
    per_task = {}
    for task in sorted({int(r["task"]) for r in rows}):
        sel = [r for r in rows if int(r["task"]) == task]
        per_task[task] = {"pairs": len(sel), "failing_standard": sum(not _truth(r["standard_ok"]) for r in sel),
                          "defects": sum(not _truth(r["acceptable"]) for r in sel)}
    return {"pairs": len(rows), "failing_standard": [list(k) for k in fail], "defects": [list(k) for k in defects],
            "per_task": per_task, "cpu_s_median": float(np.median(cpu)) if cpu else None,
            "cpu_s_total": float(np.sum(cpu)) if cpu else None}


def _truth(value: Any) -> bool:
    return value is True or value == "True"


def summary_markdown(summary: dict[str, Any], command: str) -> str:
    """The short Markdown summary of a table."""
    out = ["# The success-set atlas", "", f"Command: `{command}`", "",
           f"{summary['pairs']} (subject, body type, task) triples; {len(summary['failing_standard'])} fail at the "
           f"standard plane; {len(summary['defects'])} have no acceptable pose found (twin defects).", "",
           "| task | triples | fail at the standard plane | no acceptable pose |", "|---|---|---|---|"]
    for task, c in summary["per_task"].items():
        out.append(f"| {task} | {c['pairs']} | {c['failing_standard']} | {c['defects']} |")
    if summary["cpu_s_median"] is not None:
        out += ["", f"CPU time per triple: median {summary['cpu_s_median']:.2f} s, total "
                    f"{summary['cpu_s_total'] / 60:.1f} min (the standard plane's window search included)."]
    for title, keys in (("Failing at the standard plane", summary["failing_standard"]),
                        ("No acceptable pose (twin defects)", summary["defects"])):
        out += ["", f"## {title}", ""]
        out += [f"- subject {s} ({b}), task {t}" for s, b, t in keys] or ["none"]
    return "\n".join(out) + "\n"


class ProtocolCheck(NamedTuple):
    """A protocol's triples against an atlas table.

    Attributes:
        triples: every (subject, body type, task) the protocol runs.
        defects: those with no acceptable pose; failing_standard: those whose standard plane fails;
        unchecked: those the table lacks.
    """

    triples: list
    defects: list
    failing_standard: list
    unchecked: list

    def describe(self, name: str) -> str:
        """One line for a report or the console."""
        checked = len(self.triples) - len(self.unchecked)
        text = (f"atlas: {checked} of the {len(self.triples)} (subject, body, task) triples of {name} checked; "
                f"{len(self.defects)} without an acceptable pose")
        text += "".join(f" [{s} {b} task {t}]" for s, b, t in self.defects)
        text += f"; {len(self.failing_standard)} failing at the standard plane"
        return text + "".join(f" [{s} {b} task {t}]" for s, b, t in self.failing_standard)


def protocol_triples(scenario) -> list[tuple[int, str, int]]:
    """The (subject, body type, task) triples a scenario's episodes use."""
    return sorted({(int(p.subject), str(p.body_type), int(p.task)) for p in scenario.expand()})


def check_protocol(scenario, table: Path | dict = ATLAS_TABLE) -> ProtocolCheck:
    """Check a scenario's triples against an atlas table (a path or ``read_rows``'s dict)."""
    rows = read_rows(table) if isinstance(table, (str, Path)) else table
    triples = protocol_triples(scenario)
    unchecked = [k for k in triples if k not in rows]
    defects = [k for k in triples if k in rows and not _truth(rows[k]["acceptable"])]
    failing = [k for k in triples if k in rows and not _truth(rows[k]["standard_ok"])]
    return ProtocolCheck(triples, defects, failing, unchecked)
