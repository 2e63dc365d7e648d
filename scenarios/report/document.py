"""The comparison report of a sweep directory: report.md, report.html (self-contained), metrics.json, PNGs.

Everything is computed from the episode records in the directory (``scenarios.sweep.store``), so a report can
be regenerated at any time (``forceu compare --report-only``) and its numbers checked against the records.
What the files contain is described in ``docs/report.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from scenarios.protocol import Scenario
from scenarios.report import plots
from scenarios.report.failures import classify_failure, failures_section, view_summary
from scenarios.report.faults_section import faults_section
from scenarios.report.paper_sections import paper_sections
from scenarios.report.render import Image, Section, Table, to_html, to_markdown
from scenarios.report.sources_sections import (SEARCH_FIGURE, arm_privileges, provenance, provenance_section,
                                                videos_section)
from scenarios.report.stats import body_type_of, compute_metrics
from scenarios.sweep.engine import Arm, arm_labels, make_jobs
from scenarios.sweep.store import SweepError, SweepStore
from twin.io import atomic_write_json, json_safe
from twin.tasks import TASKS

REPORT_FORMAT = "forceu-report/1"
FILES = {"success": "success_per_task.png", "timesteps": "timesteps_table.png", "force": "force_profile_task{task}.png",
         "bmi": "per_bmi.png", "search": SEARCH_FIGURE}


@dataclass
class ReportFiles:
    """Paths of what :func:`write_report` wrote."""

    markdown: Path
    html: Path
    metrics: Path
    images: list[Path]
    data: dict = field(default_factory=dict)  # what metrics.json holds (so callers need not read it back)


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f}"


def _rate_cell(stats: dict) -> str:
    if not stats["n"]:
        return "—"
    lo, hi = stats["success_ci95"]
    return f"{_pct(stats['success_rate'])} [{100 * lo:.0f}–{100 * hi:.0f}]"


def _best(values: list[list[float | None]], lower: bool, decimals: list[int]) -> list[list[bool]]:
    """Mark each column's best value as shown (rounded to the column's decimals; ties all marked), when at
    least two rows have one."""
    marks = [[False] * len(r) for r in values]
    for c in range(len(values[0]) if values else 0):
        col = [(r, round(v[c], decimals[c])) for r, v in enumerate(values) if v[c] is not None]
        if len(col) < 2:
            continue
        best = min(v for _, v in col) if lower else max(v for _, v in col)
        for r, v in col:
            marks[r][c] = v == best
    return marks


def _force_task(scenario: Scenario, asked: int | None) -> int:
    if asked is not None:
        if asked not in scenario.tasks:
            raise SweepError(f"--force-task {asked} is not a task of protocol {scenario.name!r}; "
                             f"valid: {list(scenario.tasks)}")
        return asked
    return 2 if 2 in scenario.tasks else scenario.tasks[0]  # the paper's Fig. 6 shows Task 2


def _force_data(records: list[dict], arms: list[str], task: int):
    """The example episode (common to all arms, most successes, first id) and the aligned contact traces."""
    by_arm = {a: {r["episode_id"]: r for r in records if r["arm"] == a and r["plan"]["task"] == task} for a in arms}
    common = sorted(set.intersection(*(set(v) for v in by_arm.values()))) if arms else []
    example_id = max(common, key=lambda e: (sum(by_arm[a][e]["success"] for a in arms), -common.index(e)),
                     default=None)
    example = {a: by_arm[a][example_id] for a in arms} if example_id else {}
    aligned = {}
    for a in arms:
        traces = []
        for rec in by_arm[a].values():
            stage = np.asarray(rec["series"].get("stage", []))
            force = np.asarray(rec["series"].get("normal_force", []), float)
            touch = np.flatnonzero(stage[: force.size] >= 1)
            if touch.size:
                traces.append(force[touch[0]:])
        aligned[a] = traces
    return example_id, example, aligned


def _shift_note(scenario: Scenario, records: list[dict], labels: list[str]) -> str | None:
    """How many patient-shift episodes lasted long enough for the shift to happen (the runner shifts the
    patient a fixed time after the first skin contact; an episode that succeeds sooner never sees it)."""
    if not any(c.patient_shift_m for c in scenario.conditions):
        return None
    try:
        from scenarios.runner.subscribers import PATIENT_SHIFT_AFTER_CONTACT_S as after_s
    except ImportError:
        return None
    parts = []
    for a in labels:
        mine = [r for r in records if r["arm"] == a and r["plan"]["patient_shift_m"]]
        applied = 0
        for r in mine:
            t = np.asarray(r["series"].get("t", []), float)
            touch = np.flatnonzero(np.asarray(r["series"].get("stage", []))[: t.size] >= 1)
            applied += bool(touch.size) and float(t[-1]) >= float(t[touch[0]]) + after_s
        if mine:
            parts.append(f"{a} {applied}/{len(mine)}")
    return (f"Patient shift: the runner moves the patient {after_s:g} s after the first skin contact; episodes "
            f"that reached the plane sooner never saw it. Episodes that saw the shift: {', '.join(parts)}.")


class SweepData(NamedTuple):
    """What a report is made of: the sweep's manifest, protocol, arms, records and errors, and their metrics."""

    root: Path
    manifest: dict
    scenario: Scenario
    arms: list
    labels: list[str]
    records: list[dict]
    errors: list[dict]
    expected: int
    tasks: list[int]
    bodies: list[str]
    conds: list[str]
    metrics: dict
    prov: dict
    task: int  # the force figure's task


class Tables(NamedTuple):
    """The report's tables (and the timesteps table's rows and bold marks, which its figure draws too)."""

    success: Table
    steps: Table
    step_rows: list
    step_best: list
    force: Table
    bmi: Table
    safety: Table


def load_sweep(out_dir: str | Path, arms: list[Arm] | None = None, force_task: int | None = None) -> SweepData:
    """Read a sweep directory and compute its metrics.

    Raises:
        SweepError: not a sweep directory, or ``force_task`` not in the protocol.
    """
    store = SweepStore(out_dir)
    manifest = store.read_manifest()
    if manifest is None:
        raise SweepError(f"{out_dir} is not a sweep directory (no sweep.json); run forceu compare --out {out_dir}")
    scenario = Scenario.from_dict(manifest["scenario"])
    arms = arms or [Arm(a["policy"], a["controller"]) for a in manifest["arms"]]
    labels = arm_labels(arms)
    label_of = {a.slug: label for a, label in zip(arms, labels)}
    records = store.load_records([a.slug for a in arms])
    errors = [e for e in store.load_errors() if e["key"].split("/", 1)[0] in label_of]
    for r in (*records, *errors):  # the labels of this report's arms (a record keeps its arm's lone label)
        r["arm"] = label_of[r["key"].split("/", 1)[0]]
    tasks, bodies, conds = list(scenario.tasks), list(scenario.body_types), [c.name for c in scenario.conditions]
    return SweepData(Path(out_dir), manifest, scenario, arms, labels, records, errors, len(make_jobs(scenario, arms)),
                     tasks, bodies, conds, compute_metrics(records, labels, tasks, bodies, conds),
                     provenance(scenario, records, manifest), _force_task(scenario, force_task))


def write_report(out_dir: str | Path, arms: list[Arm] | None = None, force_task: int | None = None,
                 reference: str | None = None) -> ReportFiles:
    """Compute the metrics of a sweep directory and write the report files into it.

    Args:
        out_dir: a directory written by ``scenarios.sweep.run_sweep``.
        arms: the arms to report, in order (default: every arm of the manifest).
        force_task: task of the force-profile figure (default 2, as the paper's Fig. 6).
        reference: the paired comparisons' reference arm, by report label or policy name (default: the first
            forceu-vla arm, else the first arm).

    Raises:
        SweepError: not a sweep directory, or ``force_task`` not in the protocol.
        ForceuError: ``reference`` is none of the arms (raised before any file is written).
    """
    d = load_sweep(out_dir, arms, force_task)
    comparisons, comparison_data = paper_sections(d, reference)  # before any file: a wrong reference writes none
    tables = _tables(d)
    images, example_id, force_png = _figures(d, tables)
    fault_section, comparison_data["faults"] = faults_section(d.records, d.labels, d.conds, d.scenario.name)
    if fault_section is not None:
        comparisons.insert(0, fault_section)
    failure_section, failures = failures_section(d.records, d.errors, d.labels)
    sections = [_protocol_section(d), *_result_sections(d, tables, force_png), failure_section, *comparisons,
                *videos_section(d), provenance_section(d)]
    title = f"forceu-twin comparison — protocol {d.scenario.name}"
    (d.root / "report.md").write_text(to_markdown(title, sections))
    (d.root / "report.html").write_text(to_html(title, sections, d.root))
    (d.root / "scenario.json").write_text(json.dumps(d.scenario.to_dict(), indent=2) + "\n")
    data = _write_metrics_json(d, example_id, comparison_data, failures)
    return ReportFiles(d.root / "report.md", d.root / "report.html", d.root / "metrics.json", images, data)


def _success_and_steps(d: SweepData) -> tuple[Table, Table, list, list]:
    m, tasks, labels = d.metrics, d.tasks, d.labels
    head_tasks = [f"Task{t}" for t in tasks]
    succ_values = [[m["per_task"][a][str(t)]["success_rate"] for t in tasks]
                   + [m["task_average"][a]["success_rate"]] for a in labels]
    succ_best = _best([[None if v is None else 100 * v for v in row] for row in succ_values], lower=False,
                      decimals=[1] * (len(tasks) + 1))  # compared as shown, in percent
    success = Table(["Policy", *head_tasks, "Average", "Overall [95% CI]"],
                    [[a, *(_rate_cell(m["per_task"][a][str(t)]) for t in tasks),
                      _pct(m["task_average"][a]["success_rate"]), _rate_cell(m["overall"][a])] for a in labels],
                    [[False, *b, False] for b in succ_best])
    step_values = [[m["per_task"][a][str(t)]["timesteps"]["mean"] for t in tasks]
                   + [m["task_average"][a]["timesteps"]] for a in labels]
    step_rows = [[a, *("—" if v is None else f"{v:.0f}" for v in vals[:-1]),
                  "—" if vals[-1] is None else f"{vals[-1]:.1f}"] for a, vals in zip(labels, step_values)]
    step_best = _best(step_values, lower=True, decimals=[0] * len(tasks) + [1])
    steps = Table(["Method", *head_tasks, "Average"], step_rows, [[False] + b for b in step_best])
    return success, steps, step_rows, step_best


def _tables(d: SweepData) -> Tables:
    m, labels, bodies = d.metrics, d.labels, d.bodies
    success, steps, step_rows, step_best = _success_and_steps(d)
    force_rows = []
    for a in labels:
        f, n = m["overall"][a]["force"], m["overall"][a]["n"]
        force_rows.append([a, "—" if not n else f"{f['contact_s'] / n:.1f}",
                           "—" if f["mean_n"] is None else f"{f['mean_n']:.2f} ± {f['std_n']:.2f}",
                           _pct(f["in_band_frac"]),
                           "—" if f["peak_n"] is None else f"{f['peak_n']:.1f} / {f['peak_n_median']:.1f}",
                           "—" if f["time_above_15n_s"] is None else f"{f['time_above_15n_s']:.2f}",
                           "—" if f.get("hold_rmse_n_max") is None
                           else f"{f['hold_rmse_n_median']:.2f} / {f['hold_rmse_n_max']:.2f}"])
    force = Table(["Policy", "contact per episode [s]", "force mean ± std [N]", "in 3–8 N [%]",
                   "peak max / median [N]", "above 15 N per episode [s]", "hold RMSE median / max [N]"],
                  force_rows)
    per_body = m["per_body_type"]
    bmi = Table(["Policy", *(f"{b}: success [CI]" for b in bodies), *(f"{b}: timesteps" for b in bodies)],
                [[a, *(_rate_cell(per_body[a][b]) for b in bodies),
                  *("—" if per_body[a][b]["timesteps"]["mean"] is None
                    else f"{per_body[a][b]['timesteps']['mean']:.0f}" for b in bodies)] for a in labels])
    safety_rows = []
    for a in labels:
        s = m["overall"][a]["safety"]
        kinds = ", ".join(f"{k}: {v}" for k, v in s["interventions"].items() if v) or "none"
        safety_rows.append([a, str(s["protective_stops"]), f"{s['episodes_with_protective_stop']}/"
                            f"{m['overall'][a]['n']}", kinds])
    safety = Table(["Policy", "protective stops", "episodes with a stop", "interventions (count)"], safety_rows)
    return Tables(success, steps, step_rows, step_best, force, bmi, safety)


def _figures(d: SweepData, tables: Tables) -> tuple[list[Path], str | None, str]:
    """The figures' PNGs; returns (their paths, the force figure's example episode, the force figure's name)."""
    root, labels, task = d.root, d.labels, d.task
    images = [plots.plot_success_per_task(root / FILES["success"], d.metrics, labels, d.tasks),
              plots.plot_timesteps_table(root / FILES["timesteps"], tables.step_rows, tables.steps.header,
                                         tables.step_best)]
    example_id, example, aligned = _force_data(d.records, labels, task)
    force_png = FILES["force"].format(task=task)
    subtitle = "no episode common to all policies"
    if example_id:
        p = example[labels[0]]["plan"]
        subtitle = (f"{example_id} · subject {p['subject']} ({p['body_type']}) · start {p['start_direction']} · "
                    f"{p['condition']} · seed {p['seed']}")
    images.append(plots.plot_force_profiles(root / force_png, task, example, aligned, labels, subtitle))
    images.append(plots.plot_per_bmi(root / FILES["bmi"], d.metrics, labels, d.bodies))
    return images, example_id, force_png


def _synthetic(d: SweepData) -> bool:
    return "synthetic" in str(d.manifest.get("episode_fn"))


def _protocol_section(d: SweepData) -> Section:
    scenario = d.scenario
    intro = [f"Protocol `{scenario.name}`: {scenario.description}",
             f"{len(scenario.expand())} episodes per policy ({len(d.tasks)} tasks × {len(d.bodies)} BMI classes × "
             f"{scenario.trials_per_body_type} trials), {len(d.labels)} policies, the same subjects, starts and "
             "seeds for every policy."]
    if _synthetic(d):
        intro.insert(0, "> SYNTHETIC DATA: these episodes come from `scenarios.sweep.synthetic` (invented "
                        "numbers, no physics). They show the report's layout only; do not cite them.")
    if len(d.records) < d.expected:
        intro.append(f"> INCOMPLETE: {len(d.records)} of {d.expected} episodes recorded"
                     + (f", {len(d.errors)} raised" if d.errors else "") + "; resume the sweep with `--resume`.")
    else:
        intro.append(f"Complete: {len(d.records)} of {d.expected} episodes recorded.")
    return Section("Protocol", intro)


def _ci_note(d: SweepData, grouping: str | None = None) -> str:
    """Which interval each grouping's success figures use (``success_ci95_method`` of ``scenarios.report.stats``:
    Wilson, or the cluster bootstrap over subjects where a subject has several episodes in the group)."""
    m = d.metrics

    def methods(groups: list[dict]) -> str:
        return ", ".join(sorted({g.get("success_ci95_method", "wilson") for g in groups if g["n"]})) or "—"

    where = {"per_task": ("per task", [m["per_task"][a][str(t)] for a in d.labels for t in d.tasks]),
             "overall": ("overall", [m["overall"][a] for a in d.labels]),
             "per_body_type": ("per BMI class", [s for a in d.labels for s in m["per_body_type"][a].values()]),
             "per_condition": ("per condition", [s for a in d.labels for s in m["per_condition"][a].values()])}
    keys = [grouping] if grouping else ["per_task", "overall"]
    return "Intervals: " + "; ".join(f"{where[k][0]}: {methods(where[k][1])}" for k in keys) + \
        " (`scenarios.report.clustered`: the cluster bootstrap resamples subjects, never narrower than Wilson)."


def _result_sections(d: SweepData, t: Tables, force_png: str) -> list[Section]:
    task, labels, conds = d.task, d.labels, d.conds
    sections = [
        Section("Success rate per task (paper Fig. 4)", [
            Image(FILES["success"], "Success rate per task and policy, 95% error bars"),
            "Success rate [%] with its 95% interval; Average is the mean of the task rates (as the paper). "
            "Best point estimate per column in bold. " + _ci_note(d), t.success,
            "An episode succeeds at the step that completes the hold (twin.tasks.Task.evaluate): "
            + "; ".join(TASKS[task].describe() for task in d.tasks) + "."]),
        Section("Timesteps to success (paper Table 1)", [
            "Mean 15 Hz policy steps from the start to success, over successful episodes; Average is the mean "
            "of the task means (— where a task had no success). Lowest in bold. The same table drawn in the "
            f"paper's layout, for slides: `{FILES['timesteps']}` beside this report.", t.steps]),
        Section(f"Force in contact (paper Fig. 6, Task {task})", [
            Image(force_png, f"Normal force over time on Task {task}"),
            "Normal force while the probe touches the skin (stage 1), pooled over all episodes of each policy; "
            "per-episode values come from the runner's 500 Hz metrics (the 15 Hz series where a record lacks "
            "them). Peak: the largest and the median episode peak.", t.force]),
        Section("Per BMI class", [Image(FILES["bmi"], "Success and timesteps per BMI class"), t.bmi,
                                  _ci_note(d, "per_body_type")]),
    ]
    if len(conds) > 1:
        per_condition = d.metrics["per_condition"]
        blocks = ["Success [%] and 95% interval under each patient condition of the protocol. "
                  + _ci_note(d, "per_condition"),
                  Table(["Policy", *conds], [[a, *(_rate_cell(per_condition[a][c]) for c in conds)]
                                            for a in labels])]
        shifted = _shift_note(d.scenario, d.records, labels)
        if shifted:
            blocks.append(shifted)
        sections.append(Section("Per condition", blocks))
    sections.append(Section("Safety interventions", [
        "Counted by the safety supervisor over all episodes (a protective stop ends the episode).", t.safety]))
    if d.errors:
        sections.append(Section("Episodes that raised", [
            f"{len(d.errors)} episodes raised instead of finishing; they are not counted above and are retried by "
            "`--resume`.", Table(["Episode", "Error"], [[e["key"], e["error"][:160]] for e in d.errors[:50]])]))
    return sections


def _episode_entry(r: dict) -> dict:
    """One episode in metrics.json; a failure with its class and what its view did (``scenarios.report.failures``)."""
    entry = {"key": r["key"], "arm": r["arm"], "episode_id": r["episode_id"], "task": r["plan"]["task"],
             "subject": r["plan"]["subject"], "body_type": body_type_of(r), "condition": r["plan"]["condition"],
             "seed": r["plan"]["seed"], "success": r["success"], "timesteps": r["metrics"].get("timesteps")}
    if not r["success"]:
        entry.update(failure=classify_failure(r), view=view_summary(r.get("series") or {}))
    return entry


def _write_metrics_json(d: SweepData, example_id: str | None, comparisons: dict, failures: list[dict]) -> dict:
    records, privileges = d.records, arm_privileges(d)
    episodes = [_episode_entry(r) for r in records]
    data = {
        "format": REPORT_FORMAT, "scenario": d.scenario.to_dict(), "synthetic": _synthetic(d),
        "arms": [{**a.to_dict(), "label": label, "records": sum(r["arm"] == label for r in records),
                  "privileges": privileges[label]} for a, label in zip(d.arms, d.labels)],
        "expected_episodes": d.expected, "recorded_episodes": len(records), "complete": len(records) == d.expected,
        "errors": [{"key": e["key"], "error": e["error"]} for e in d.errors], "force_task": d.task,
        "force_example_episode": example_id, "metrics": d.metrics, "comparisons": comparisons, "failures": failures,
        "episodes": episodes,
        "provenance": d.prov}
    atomic_write_json(d.root / "metrics.json", data, compact=True)
    return json_safe(data)
