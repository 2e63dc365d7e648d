"""The report's sections about where a sweep's results come from — provenance (subjects, seeds, code, packages,
machine, command, what each arm observed) — and its episode videos with the search-path figure (paper Fig. 5).

Split from ``scenarios.report.document``, which assembles the report; ``d`` is its ``SweepData``.
"""

from __future__ import annotations

import json
import shlex
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scenarios.protocol import Scenario
from scenarios.protocol.model import training_pool
from scenarios.report import plots
from scenarios.provenance import code_version, machine, package_versions
from scenarios.report.render import Code, Image, Section, Video
from scenarios.report.stats import body_type_of

if TYPE_CHECKING:
    from scenarios.report.document import SweepData

SEARCH_FIGURE = "search_paths.png"


def provenance(scenario: Scenario, records: list[dict], manifest: dict) -> dict[str, Any]:
    subjects = {}
    for plan in scenario.expand():
        subjects[plan.subject] = plan.body_type
    for r in records:  # the runner's own body type wins where it reports one
        subjects[r["plan"]["subject"]] = body_type_of(r)
    seeds = sorted({p.seed for p in scenario.expand()})
    return {
        "subjects": {str(k): v for k, v in sorted(subjects.items())},
        "seeds": seeds, "seed_formula": "base_seed + 10000 * task + 1000 * body_index + trial",
        "base_seed": scenario.base_seed,
        "code_versions_of_records": sorted({r.get("code_version", "unknown") for r in records}),
        "code_version_of_report": code_version(), "packages": package_versions(), "machine": machine(),
        "episode_fn": manifest.get("episode_fn"), "episode_options": manifest.get("episode_options", {}),
        "runs": manifest.get("runs", []), "generated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def videos_section(d: SweepData) -> list[Section]:
    """The recorded episode videos of the reported arms (``forceu compare --videos N``), if any."""
    from scenarios.sweep.videos import VIDEO_DIR

    by_id = {(r["arm"], r["episode_id"]): r for r in d.records}
    blocks = []
    for arm, label in zip(d.arms, d.labels):
        for path in sorted((d.root / VIDEO_DIR / arm.slug).glob("*.mp4")):
            record = by_id.get((label, path.stem))
            outcome = "" if record is None else (" — success" if record["success"] else " — no success")
            blocks.append(Video(str(path.relative_to(d.root)), f"{label}, episode {path.stem}{outcome}: side "
                                "camera, B-mode, force in contact"))
    if not blocks:
        return []
    figure = search_path_figure(d)
    return [Section("Episode videos", blocks)] + ([Section("Search paths (paper Fig. 5)", [
        Image(figure.name, "Search path of each arm on the same episode over the body (torso frame, from above) "
              "and its B-mode frames at steps 150, 200, 300")])] if figure else [])


def search_path_figure(d: SweepData) -> Path | None:
    """Fig. 5 from the videos' traces of the first episode every reported arm has a video of."""
    from scenarios.sweep.videos import VIDEO_DIR

    ids = [{p.stem for p in (d.root / VIDEO_DIR / a.slug).glob("*.npz")} for a in d.arms]
    common = sorted(set.intersection(*ids)) if ids else []
    if not common:
        return None
    episode = common[0]
    traces = {label: dict(np.load(d.root / VIDEO_DIR / a.slug / f"{episode}.npz"))
              for a, label in zip(d.arms, d.labels)}
    plan = next(r["plan"] for r in d.records if r["episode_id"] == episode)
    target = None
    try:
        from twin.anatomy import make_subject
        from twin.views import standard_plane

        subject = make_subject(int(plan["subject"]), plan.get("body_type"))
        target = tuple(standard_plane(subject, int(plan["task"])).T_torso_probe[:2, 3])
    except (ImportError, KeyError, ValueError):
        pass
    return plots.plot_search_paths(d.root / SEARCH_FIGURE, episode, traces, target, d.labels)


def provenance_section(d: SweepData) -> Section:
    prov, scenario = d.prov, d.scenario
    last_argv = next((r.get("argv") for r in reversed(prov["runs"]) if r.get("argv")), None)
    subjects = ", ".join(f"{k} ({v})" for k, v in prov["subjects"].items())
    seeds = prov["seeds"]
    runs = "; ".join(f"{r['started']} {r['backend']} ×{r['workers']}: {r['ran']} episodes "
                     + (f"in {r['wall_s']:.0f} s" if r.get("finished") else "(interrupted)") for r in prov["runs"])
    return Section("Provenance", [
        "- " + "\n- ".join([
            f"Subjects: {subjects} (held-out: {'yes' if scenario.held_out else 'no'}; {training_pool('–')} train "
            "the policies).",
            f"Seeds: {len(seeds)} per policy, {seeds[0]}–{seeds[-1]} (`{prov['seed_formula']}`, base_seed "
            f"{scenario.base_seed}); each episode's seed is in metrics.json and its record.",
            f"Code: {', '.join(prov['code_versions_of_records']) or 'no records'} (records); "
            f"{prov['code_version_of_report']} (this report).",
            "Packages: " + ", ".join(f"{k} {v}" for k, v in prov["packages"].items()) + ".",
            f"Machine: {prov['machine']['platform']}, {prov['machine']['cpu_count']} CPUs; episode function "
            f"`{prov['episode_fn']}`; runs: " + runs + ".",
            "Policies: " + "; ".join(f"{label} = `{a.policy}` on the {a.controller} controller"
                                     for a, label in zip(d.arms, d.labels))
            + ".",
        ]),
        _privileges_paragraph(d),
        *([f"Command: `{shlex.join(['forceu', *last_argv])}`"] if last_argv else []),
        "The protocol (pass this file to `--protocol` to rebuild it):",
        Code(json.dumps(scenario.to_dict(), indent=2), "json")])


def arm_privileges(d: SweepData) -> dict[str, list[str] | None]:
    """What each arm observed beyond the public observation, as its episodes' records say (None: not recorded,
    a sweep from before privileges were recorded)."""
    out: dict[str, list[str] | None] = {}
    for label in d.labels:
        seen = [r["metrics"].get("privileges") for r in d.records if r["arm"] == label]
        known = [tuple(p) for p in seen if p is not None]
        out[label] = sorted({name for p in known for name in p}) if known else None
    return out


def _privileges_paragraph(d: SweepData) -> str:
    from controllers.scanners.privileges import PRIVILEGES

    privileges = arm_privileges(d)
    parts = []
    for label, names in privileges.items():
        parts.append(f"{label}: " + ("not recorded" if names is None else ", ".join(names) if names
                                     else "nothing (the public observation only)"))
    used = sorted({n for names in privileges.values() if names for n in names})
    meaning = "; ".join(f"*{n}* = {PRIVILEGES.get(n, n)}" for n in used)
    return ("What each arm observed beyond the public observation (B-mode, cameras, state, force, prompt): "
            + "; ".join(parts) + "." + (f" ({meaning}.)" if meaning else "") +
            " An arm with a perfect segmentation or registration sees what no real system does, so its results "
            "bound what perception could give; compare it with its `?perception=learned` variant (image-based "
            "segmentation, registration error) and with the learned policies, which observe nothing more.")
