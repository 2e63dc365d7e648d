"""The report's sections that set the twin against the paper: paired comparisons, the ablation (Table 2) beside
the paper's numbers, and which of the paper's claims the twin reproduces (``scenarios.report.paired``)."""

from __future__ import annotations

from typing import Any

from scenarios.policies.registry import checkpoint_config_json
from scenarios.report.paired import (
    PAPER_CLAIMS,
    PAPER_SUCCESS,
    PAPER_TIMESTEPS,
    PairedComparison,
    as_dict,
    compare_pair,
)
from scenarios.report.render import Section, Table
from twin.errors import ForceuError

ALPHA = 0.05
ABLATION_ORDER = ("pi0.5", "pi0.5+us", "pi0.5+us+f", "forceu-vla", "pi0", "pi0+us", "pi0+us+f", "pi0+us+f+s",
                  "forcevla")


def arm_preset(policy: str) -> str | None:
    """The VLA preset of a ``vla:PATH`` arm (read from its ``config.json``, no torch), else None."""
    if not policy.startswith("vla:"):
        return None
    try:
        config = checkpoint_config_json(policy[len("vla:"):]).get("config") or {}
    except ForceuError:  # a report of an old sweep whose checkpoint has moved still renders
        return None
    return config.get("name") if isinstance(config, dict) else None


def _fmt(value: float | None, spec: str = ".1f", scale: float = 1.0) -> str:
    return "—" if value is None else format(scale * value, spec)


def _interval(iv, spec: str = ".1f", scale: float = 1.0) -> str:
    if iv.value is None:
        return "—"
    if iv.low is None:
        return f"{_fmt(iv.value, spec, scale)} (n={iv.n})"
    return f"{_fmt(iv.value, spec, scale)} [{_fmt(iv.low, spec, scale)}, {_fmt(iv.high, spec, scale)}] (n={iv.n})"


def reference_arm(labels: list[str], presets: dict[str, str | None], reference: str | None = None,
                  policies: list[str] | None = None) -> str:
    """The arm the others are compared with: ``reference`` (an arm's report label or its policy name, as given to
    ``--policies``) when given, else the first forceu-vla arm, else the first arm.

    Raises:
        ForceuError: ``reference`` is none of the arms.
    """
    if reference is None:
        return next((a for a in labels if presets.get(a) == "forceu-vla"), labels[0])
    for i, label in enumerate(labels):
        if reference == label or (policies is not None and reference == policies[i]):
            return label
    options = ", ".join(dict.fromkeys([*labels, *(policies or ())]))
    raise ForceuError(f"--reference {reference!r} is not an arm of this comparison; choose one of: {options}")


def paired_section(records: list[dict], labels: list[str], ref: str) -> tuple[Section, list]:
    """Every arm against the reference arm ``ref`` (a report label, ``reference_arm``), episode by episode."""
    comparisons = [compare_pair(records, a, ref) for a in labels if a != ref]
    rows = [[c.a, str(c.episodes), _interval(c.success_ci, "+.1f"), f"{c.a_only} / {c.b_only}",
             _fmt(c.p_value, ".3g"), _fmt(c.mcnemar_p, ".3g") if c.method != "episodes" else "(same)", c.method,
             _interval(c.timesteps_rel, "+.1f", 100.0), _interval(c.peak_force_n, "+.1f"),
             _interval(c.in_band_pts, "+.1f")] for c in comparisons]
    table = Table(["Arm", "common episodes", "success − ref [pts, 95% CI]", "only arm / only ref solved", "p",
                   "McNemar p (episodes)", "resampled", "timesteps vs ref [%, 95% CI]",
                   "peak force − ref [N, 95% CI]", "in 3–8 N − ref [pts, 95% CI]"], rows)
    return Section(f"Paired comparisons (against {ref})", [
        "Every arm ran the same episodes, so each is compared with the reference episode by episode. Column "
        "*resampled* says how: `episodes` (each subject has one episode) — success by the exact McNemar test on "
        "the discordant episodes, intervals by the paired bootstrap over episodes; `subjects (k)` (the episodes "
        "cluster on k subjects) — success by the subject-level sign-flip test (whose smallest p is 2^(1−k)), "
        "every interval by the cluster bootstrap over subjects, the episode-level McNemar p beside it for "
        "reference (it treats a subject's episodes as independent). Timesteps over the episodes both solved, "
        "force per episode; 2000 resamples, seeded (`scenarios.report.clustered`).", table]), comparisons


def ablation_section(d, presets: dict[str, str | None]) -> Section | None:
    """Success and timesteps per task of the preset arms, each beside the paper's value (Table 1, Table 2)."""
    arms = sorted((a for a in d.labels if presets.get(a) in ABLATION_ORDER),
                  key=lambda a: ABLATION_ORDER.index(presets[a]))
    if len(arms) < 2:
        return None
    tasks, m = d.tasks, d.metrics
    rows = []
    for a in arms:
        paper_s, paper_t = PAPER_SUCCESS.get(presets[a]), PAPER_TIMESTEPS.get(presets[a])
        cells = [a, presets[a]]
        for t in tasks:
            s = m["per_task"][a][str(t)]
            cells.append(f"{_fmt(s['success_rate'], '.1f', 100.0)}"
                         + (f" ({paper_s[t - 1]:.1f})" if paper_s and 1 <= t <= 5 else ""))
        cells.append(_fmt(m["task_average"][a]["success_rate"], ".1f", 100.0)
                     + (f" ({paper_s[5]:.1f})" if paper_s else ""))
        cells.append(_fmt(m["task_average"][a]["timesteps"], ".0f")
                     + (f" ({paper_t[5]:.0f})" if paper_t else ""))
        rows.append(cells)
    table = Table(["Arm", "preset", *(f"Task{t} success [%]" for t in tasks), "Average success [%]",
                   "Average timesteps"], rows)
    return Section("Ablation (paper Table 2)", [
        "Success per task and mean timesteps of the preset arms, the paper's value in parentheses (Table 2 for "
        "the π0.5 family, Table 1 for timesteps; the paper's 45 trials per task on real subjects, the twin's "
        "protocol here). A difference in the table is not a test: see the paired comparisons and claims.", table])


def _verdict(estimate: float | None, paper: float, p: float | None, interval=None) -> str:
    if estimate is None:
        return "not measurable (no common episodes)"
    same = (estimate > 0) == (paper > 0) and estimate != 0
    significant = (p is not None and p < ALPHA) if interval is None else \
        (interval.low is not None and (interval.low > 0 or interval.high < 0))
    if same and significant:
        return "reproduced (same sign, significant)"
    if same:
        return "same direction, not significant"
    return "not reproduced"


def claims_section(records: list[dict], labels: list[str], presets: dict[str, str | None], metrics: dict,
                   reference: str | None = None) -> tuple[Section | None, list[dict]]:
    """The paper's claims that the sweep's arms can test, each with the twin's paired estimate and a verdict.

    A claim is tested for every arm of its preset (a ForceU-VLA preset trained with the shared recipe and a DAgger
    checkpoint of the same preset each get their row: which rows compare equal recipes is for the reader, as the
    checkpoints do not record their training data), against the first arm of the baseline's preset; the
    ``reference`` arm (a report label) comes first in both."""
    by_preset: dict[str, list[str]] = {}
    for a in ([reference] if reference in labels else []) + labels:
        if presets.get(a) and a not in by_preset.get(presets[a], []):
            by_preset.setdefault(presets[a], []).append(a)
    out, rows = [], []
    for arm_p, base_p, what, paper, text in PAPER_CLAIMS:
        if arm_p not in by_preset or base_p not in by_preset:
            continue
        for arm in by_preset[arm_p]:
            c: PairedComparison = compare_pair(records, arm, by_preset[base_p][0])
            if what == "success_pts":
                test = "McNemar" if c.method == "episodes" else f"sign-flip over {c.method}"
                est, shown, verdict = c.success_pts, f"{_fmt(c.success_pts, '+.1f')} pts ({test} p "\
                    f"{_fmt(c.p_value, '.3g')})", _verdict(c.success_pts, paper, c.p_value)
            else:
                est, shown = c.timesteps_rel.value, _interval(c.timesteps_rel, "+.1f", 100.0) + " %"
                verdict = _verdict(est, paper, None, c.timesteps_rel)
            rows.append([text, f"{c.a} vs {c.b}", shown, verdict])
            out.append({"claim": text, "paper": paper, "arm": c.a, "baseline": c.b, "estimate": est,
                        "verdict": verdict, "comparison": as_dict(c)})
    force_rows = _force_claims(by_preset, metrics)
    rows += force_rows
    if not rows:
        return None, out
    return Section("The paper's claims in the twin", [
        "Each claim of the paper that this sweep's arms can test, with the twin's paired estimate (95% interval or "
        "the p of the paired test, resampling subjects where the episodes cluster on them: see the paired "
        "comparisons) and whether it is reproduced (same sign and significant at 5%). A claim has a row for "
        "every arm of its preset; the paper's claims compare models trained alike, so read the rows whose arms "
        "share a recipe.",
        Table(["Claim", "arms", "twin", "verdict"], rows)]), out


def _force_claims(by_preset: dict[str, list[str]], metrics: dict) -> list[list[str]]:
    rows = []
    for arm in by_preset.get("forceu-vla", []):
        f = metrics["overall"][arm]["force"]
        rows.append(["ForceU-VLA holds about 7.5 N (Fig. 6)", arm,
                     f"mean {_fmt(f['mean_n'], '.2f')} ± {_fmt(f['std_n'], '.2f')} N in contact",
                     "descriptive (the twin's set-point is 5 N)"])
    if "pi0.5" in by_preset:  # the claim is about π0.5 itself: its first arm (the reference first)
        arm = by_preset["pi0.5"][0]
        f = metrics["overall"][arm]["force"]
        rows.append(["π0.5 peaks at about 30 N (Fig. 6)", arm,
                     f"peak max {_fmt(f['peak_n'], '.1f')} N, median {_fmt(f['peak_n_median'], '.1f')} N",
                     "descriptive"])
    return rows


def paper_sections(d, reference: str | None = None) -> tuple[list[Section], dict[str, Any]]:
    """The sections comparing arms with each other and with the paper, and what metrics.json keeps of them;
    ``reference`` picks the paired comparisons' reference arm (``reference_arm``).

    Raises:
        ForceuError: ``reference`` is none of the arms.
    """
    presets = {label: arm_preset(a.policy) for a, label in zip(d.arms, d.labels)}
    sections, data = [], {"presets": presets}
    if len(d.labels) >= 2:
        ref = reference_arm(d.labels, presets, reference, [a.policy for a in d.arms])
        section, comparisons = paired_section(d.records, d.labels, ref)
        sections.append(section)
        data["paired"] = [as_dict(c) for c in comparisons]
        data["paired_reference"] = ref
    ablation = ablation_section(d, presets)
    if ablation is not None:
        sections.append(ablation)
    ref = data.get("paired_reference")
    claims, data["claims"] = claims_section(d.records, d.labels, presets, d.metrics, ref)
    if claims is not None:
        sections.append(claims)
    return sections, data
