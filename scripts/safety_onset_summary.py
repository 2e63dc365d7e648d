"""The contact-onset validation's table: false and true protective stops of press sweeps, and how cough sweeps stopped.

Reads what ``scripts/safety_press.py`` wrote (JSON lines) and what ``forceu compare --protocol
scripts/safety_cough_onset.json`` wrote (``DIR/episodes/<arm>/<episode>.json``) and prints a Markdown table per kind.
A press's stop is *false* when the true tissue force stayed under the 15 N soft limit (nothing the supervisor must
stop), *true* otherwise. A cough's stop is *early* when it came before the cough's onset (0.5 s after the first skin
contact, which the 15 Hz series gives to within a step).

``--lurch`` reads either kind's lurch figures (``scripts/safety_lurch.py``: a press line's ``lurch``, a cough
record's ``metrics["lurch"]`` from ``--episode-fn safety_lurch:lurch_episode``) into a table of the servo's motion
where the supervisor's first override in contact began and where it handed back.

Usage:
    python scripts/safety_onset_summary.py --press base=out/onset/press-base.jsonl fix=out/onset/press-fix.jsonl \
        --cough base=out/onset/cough-hybrid-base fix=out/onset/cough-hybrid-fix
    python scripts/safety_onset_summary.py --lurch base=out/lurch/press-base.jsonl fix=out/lurch/cough-hybrid-fix
    python scripts/safety_onset_summary.py --pair out/lurch/cough-hybrid-base out/lurch/cough-hybrid-fix
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

SOFT_N, HARD_N = 15.0, 25.0
COUGH_AFTER_CONTACT_S = 0.5  # scenarios.runner.faults: the cough starts 0.5 s after the first skin contact
STEP_S = 1.0 / 15.0


def press_row(label: str, path: Path) -> str:
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    stops = [r for r in rows if r["protective_stop_s"] is not None]
    false = [r for r in stops if r["true_force_peak_n"] < SOFT_N]
    causes = {}
    for r in stops:
        kind = next((k for k in ("flange_force", "force_rate") if r["interventions"].get(k)), "hard limit")
        causes[kind] = causes.get(kind, 0) + 1
    named = "; ".join(f"{r['step_mm']} mm t{r['task']} s{r['subject']} {r['true_force_peak_n']:.1f} N"
                      for r in false) or "none"
    return (f"| {label} | {len(rows)} | {len(stops)} | {len(false)} ({named}) | {len(stops) - len(false)} | "
            f"{max(r['true_force_peak_n'] for r in rows):.1f} | "
            f"{sum(r['true_force_peak_n'] >= HARD_N for r in rows)} | "
            f"{max(r['ft_magnitude_peak_n'] for r in rows):.1f} | "
            f"{', '.join(f'{k} {v}' for k, v in sorted(causes.items())) or '-'} |")


def cough_rows(label: str, folder: Path) -> list[str]:
    out = []
    by_task: dict[int, list[dict]] = {}
    for f in sorted((folder / "episodes").glob("*/*.json")):
        if f.name.endswith(".error.json"):
            continue
        rec = json.loads(f.read_text())
        by_task.setdefault(int(rec["plan"]["task"]), []).append(rec)
    for task, recs in sorted(by_task.items()):
        peaks = [r["metrics"]["contact_force_peak_n"] for r in recs]
        stopped = [r for r in recs if r["metrics"]["protective_stop_s"] is not None]
        early = 0
        for r in stopped:
            s = r["series"]
            first = next((t for t, g in zip(s["t"], s["stage"]) if g), None)
            if first is not None and r["metrics"]["protective_stop_s"] < first - STEP_S + COUGH_AFTER_CONTACT_S:
                early += 1
        flange = sum(bool(r["metrics"]["interventions"].get("flange_force")) for r in stopped)
        rate = sum(bool(r["metrics"]["interventions"].get("force_rate")) for r in stopped)
        out.append(f"| {label} | {task} | {len(recs)} | {len(stopped)} | {early} | {max(peaks):.1f} | "
                   f"{sum(p >= HARD_N for p in peaks)} | {flange} / {rate} / {len(stopped) - flange - rate} |")
    return out


def _records(folder: Path) -> dict[str, dict]:
    """A sweep's records by key."""
    recs = [json.loads(f.read_text()) for f in sorted((folder / "episodes").glob("*/*.json"))
            if not f.name.endswith(".error.json")]
    return {r["key"]: r for r in recs}


def cough_pairs(base: Path, other: Path) -> list[str]:
    """Episode by episode: how many have the base's stop time, true peak and interventions, and the others."""
    a, b = _records(base), _records(other)
    keys = sorted(set(a) & set(b))
    fields = ("protective_stop_s", "contact_force_peak_n", "interventions")
    same = [k for k in keys if all(a[k]["metrics"][f] == b[k]["metrics"][f] for f in fields)]
    out = [f"{len(same)} of {len(keys)} identical (stop time, true peak, interventions)"]
    for k in keys:
        if k not in same:
            ma, mb = a[k]["metrics"], b[k]["metrics"]
            out.append(f"{k}: stop {ma['protective_stop_s']} -> {mb['protective_stop_s']} s, true peak "
                       f"{ma['contact_force_peak_n']:.2f} -> {mb['contact_force_peak_n']:.2f} N, "
                       f"{ma['interventions']} -> {mb['interventions']}")
    return out


def lurch_figures(path: Path) -> list[dict]:
    """The lurch figures of every episode in a press file or a cough sweep's folder."""
    if path.is_dir():
        recs = [json.loads(f.read_text()) for f in sorted((path / "episodes").glob("*/*.json"))
                if not f.name.endswith(".error.json")]
        return [r["metrics"]["lurch"] for r in recs]
    return [json.loads(line)["lurch"] for line in path.read_text().splitlines() if line.strip()]


def _spread(values: list[float], worst=max) -> str:
    """'median / worst' of the finite values, '-' without any."""
    finite = sorted(v for v in values if v is not None and v == v)
    return f"{finite[len(finite) // 2]:.1f} / {worst(finite):.1f}" if finite else "-"


def lurch_row(label: str, path: Path) -> str:
    figs = lurch_figures(path)
    first = [f["first_contact"] for f in figs if f["first_contact"]]
    back = [f["handback"] for f in figs if f["handback"]]
    worst = [f["worst"] for f in figs if f["worst"]]

    def col(rows, key, worst_of=max, scale=1.0):
        return _spread([r[key] * scale if r.get(key) is not None else None for r in rows], worst_of)

    return (f"| {label} | {len(figs)} | {len(first)} | {col(first, 'servo_push_mm_s')} | "
            f"{col(first, 'overrun_mm_s')} | {col(first, 'accel_m_s2')} | "
            f"{col(first, 'brake_m_s2', min)} | {col(first, 'force_step_n')} | {col(first, 'force_step_pre_n')} | "
            f"{col(back, 'accel_m_s2')} | {col(worst, 'accel_m_s2')} | {col(worst, 'brake_m_s2', min)} | "
            f"{col(worst, 'force_step_n')} |")


LURCH_HEADER = ("code", "episodes", "overridden in contact", "first override: servo push [mm/s]", "overrun [mm/s]",
                "accel [m/s²]", "brake [m/s²]", "true-force step [N]", "the step before [N]", "hand-back: accel [m/s²]",
                "every onset: accel [m/s²]", "brake [m/s²]", "true-force step [N]")
PRESS_HEADER = ("code", "presses", "stops", "false stops (true < 15 N)", "true stops", "true peak [N]", "true >= 25 N",
                "F/T peak [N]", "stopped by")
COUGH_HEADER = ("code", "task", "episodes", "stopped", "before the onset", "true peak [N]", "true >= 25 N",
                "stops: flange / 100 Hz rate / hard limit")


def table(header: tuple[str, ...], items: list[str], rows) -> None:
    """Print a Markdown table: ``header``, then ``rows(label, path)``'s lines for each ``LABEL=PATH`` item."""
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for item in items:
        label, path = item.split("=", 1)
        for line in rows(label, Path(path)):
            print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--press", nargs="*", default=[], help="LABEL=FILE.jsonl")
    parser.add_argument("--cough", nargs="*", default=[], help="LABEL=DIR (a forceu compare --out)")
    parser.add_argument("--lurch", nargs="*", default=[], help="LABEL=FILE.jsonl or LABEL=DIR")
    parser.add_argument("--pair", nargs=2, metavar="DIR", help="two cough sweeps compared episode by episode")
    args = parser.parse_args()
    if args.pair:
        print("\n".join(cough_pairs(Path(args.pair[0]), Path(args.pair[1]))))
    if args.lurch:
        table(LURCH_HEADER, args.lurch, lambda label, path: [lurch_row(label, path)])
    if args.press:
        table(PRESS_HEADER, args.press, lambda label, path: [press_row(label, path)])
    if args.cough:
        print()
        table(COUGH_HEADER, args.cough, cough_rows)


if __name__ == "__main__":
    main()
