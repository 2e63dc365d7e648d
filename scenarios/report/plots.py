"""The report's figures (matplotlib, Agg): success per task (Fig. 4), timesteps table (Table 1), force over time
(Fig. 6), per-BMI breakdown. Each function writes one PNG and returns its path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from twin.spec import FORCE_BAND_N, HARD_FORCE_LIMIT_N, POLICY_HZ, SOFT_FORCE_LIMIT_N

DPI = 130
MAX_WIDTH_IN = 16.0  # a bar figure wider than this is unreadable in the HTML report: its bars get narrower instead
LEGEND_INSIDE_MAX = 6  # more labelled lines than this and the legend moves below its axis, off the curves


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def arm_colors(arms: list[str]) -> dict[str, Any]:
    """One colour per arm, the same in every figure: tab10 up to ten arms, tab20 beyond (distinct up to 20)."""
    plt = _plt()
    n = 10 if len(arms) <= 10 else 20
    cmap = plt.get_cmap(f"tab{n}")
    return {arm: cmap(i % n) for i, arm in enumerate(arms)}


def _grouped_bars(ax, groups: list[str], arms: list[str], values, lows, highs, colors, percent: bool) -> None:
    """Bars per group (x) and arm (colour) with asymmetric error bars; NaN values are skipped."""
    width = 0.8 / max(1, len(arms))
    x = np.arange(len(groups))
    for k, arm in enumerate(arms):
        v = np.array(values[k], dtype=float)
        err = np.array([np.maximum(0, v - np.array(lows[k], float)), np.maximum(0, np.array(highs[k], float) - v)])
        pos = x - 0.4 + width * (k + 0.5)
        ok = np.isfinite(v)
        ax.bar(pos[ok], v[ok], width * 0.92, color=colors[arm], label=arm, zorder=2)
        ax.errorbar(pos[ok], v[ok], yerr=err[:, ok], fmt="none", ecolor="0.25", elinewidth=0.9, capsize=2.5,
                    zorder=3)
        if len(arms) * len(groups) <= 36 and ok.any():  # value labels above the error bar, while legible
            pad = 1.0 if percent else 0.012 * float(np.nanmax(np.asarray(highs, float)))
            for px, pv, ph in zip(pos[ok], v[ok], np.array(highs[k], float)[ok]):
                ax.text(px, max(pv, ph) + pad, f"{pv:.0f}", ha="center", va="bottom", fontsize=6.5, color="0.2",
                        zorder=4)
    ax.set_xticks(x, groups)
    ax.grid(axis="y", color="0.9", zorder=0)
    ax.spines[["top", "right"]].set_visible(False)


def plot_success_per_task(path: Path, metrics: dict, arms: list[str], tasks: list[int]) -> Path:
    """Grouped bars of the success rate per task (+ average) with 95% error bars (paper Fig. 4; each group's
    ``success_ci95``: Wilson, or resampling subjects where they have several episodes)."""
    plt = _plt()
    groups = [f"Task{t}" for t in tasks] + ["Average"]
    values, lows, highs = [], [], []
    for arm in arms:
        per = [metrics["per_task"][arm][str(t)] for t in tasks] + [metrics["overall"][arm]]
        rate = [np.nan if s["success_rate"] is None else 100 * s["success_rate"] for s in per]
        rate[-1] = np.nan if metrics["task_average"][arm]["success_rate"] is None else \
            100 * metrics["task_average"][arm]["success_rate"]
        values.append(rate)
        lows.append([100 * s["success_ci95"][0] for s in per])
        highs.append([100 * s["success_ci95"][1] for s in per])
    width = min(MAX_WIDTH_IN, max(6.0, 1.0 + 0.45 * len(groups) * max(2, len(arms))))
    fig, ax = plt.subplots(figsize=(width, 3.6))
    _grouped_bars(ax, groups, arms, values, lows, highs, arm_colors(arms), percent=True)
    ax.set_ylim(0, 112)
    ax.set_ylabel("success rate [%]")
    ax.set_title("Success rate per task (error bars: 95% interval; Average: the overall one)", fontsize=10)
    ax.legend(fontsize=7.5, ncol=min(len(arms), 5), loc="upper center", bbox_to_anchor=(0.5, -0.1), frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_timesteps_table(path: Path, rows: list[list[str]], header: list[str], best: list[list[bool]]) -> Path:
    """The timesteps table in the paper's Table 1 layout, best (lowest) value of each column in bold."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(1.6 + 0.95 * len(header), 0.45 + 0.3 * (len(rows) + 1)))
    ax.axis("off")
    table = ax.table(cellText=rows, colLabels=header, loc="center", cellLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(8.5)
    table.scale(1.0, 1.25)
    for (r, c), cell in table.get_celld().items():
        cell.set_edgecolor("0.75")
        if r == 0:
            cell.set_text_props(weight="bold")
            cell.set_facecolor("0.93")
        elif c > 0 and best[r - 1][c - 1]:
            cell.set_text_props(weight="bold")
        if c == 0:
            cell.set_text_props(ha="left")
    ax.set_title("Scanning timesteps to success (15 Hz steps, mean over successful episodes)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _band(ax, top: float) -> None:
    """The 3-8 N band and the two limits, labelled on the plot itself (legends stay for the policies)."""
    lo, hi = FORCE_BAND_N
    ax.axhspan(lo, hi, color="tab:green", alpha=0.12, lw=0)
    ax.text(0.995, hi - 0.2, f"stable contact {lo:.0f}-{hi:.0f} N", transform=ax.get_yaxis_transform(),
            ha="right", va="top", fontsize=6.5, color="tab:green")
    for level, color, ls, name in ((SOFT_FORCE_LIMIT_N, "tab:orange", "--", "soft limit"),
                                   (HARD_FORCE_LIMIT_N, "tab:red", ":", "hard limit (protective stop)")):
        if level < top:
            ax.axhline(level, color=color, lw=0.9, ls=ls)
            ax.text(0.995, level + 0.25, f"{name} {level:.0f} N", transform=ax.get_yaxis_transform(),
                    ha="right", va="bottom", fontsize=6.5, color=color)


def _legends(*axes) -> None:
    """A legend on each axis that has labelled artists (an arm without contact in a task draws no line); with
    more than ``LEGEND_INSIDE_MAX`` of them it goes below the axis, where it hides no curve."""
    for ax in axes:
        labels = ax.get_legend_handles_labels()[1]
        if len(labels) > LEGEND_INSIDE_MAX:
            ax.legend(fontsize=6.5, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, frameon=False)
        elif labels:
            ax.legend(fontsize=7, loc="upper left", framealpha=0.9, edgecolor="none")


def plot_force_profiles(path: Path, task: int, example: dict[str, dict], aligned: dict[str, list[np.ndarray]],
                        arms: list[str], example_title: str) -> Path:
    """Normal force over time on one task (paper Fig. 6).

    Args:
        path: PNG to write.
        task: task id shown.
        example: arm -> record of the same episode (same subject, start and seed) for every arm.
        aligned: arm -> list of contact-phase force traces [N] (from first contact) of all the task's episodes.
        arms: arm labels in order.
        example_title: subtitle naming the example episode.
    """
    plt = _plt()
    colors = arm_colors(arms)
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11.0, 4.0), sharey=True)
    top = 10.0
    for arm in arms:
        rec = example.get(arm)
        if rec is None or not rec["series"].get("normal_force"):
            continue
        f = np.asarray(rec["series"]["normal_force"], float)
        steps = np.arange(f.size)
        tag = "success" if rec["success"] else "failure"
        ax_a.plot(steps, f, color=colors[arm], lw=1.1, label=f"{arm} ({tag})")
        top = max(top, float(f.max()))
    for arm in arms:
        traces = aligned.get(arm) or []
        if not traces:
            continue
        length = max(len(t) for t in traces)
        mat = np.full((len(traces), length), np.nan)
        for i, tr in enumerate(traces):
            mat[i, : len(tr)] = tr
        enough = np.sum(np.isfinite(mat), axis=0) >= min(3, len(traces))
        if not enough.any():
            continue
        cut = int(np.flatnonzero(enough)[-1]) + 1
        q25, q50, q75 = np.nanpercentile(mat[:, :cut], [25, 50, 75], axis=0)
        steps = np.arange(cut)
        ax_b.fill_between(steps, q25, q75, color=colors[arm], alpha=0.2, lw=0)
        ax_b.plot(steps, q50, color=colors[arm], lw=1.2, label=f"{arm} (n={len(traces)})")
        top = max(top, float(np.nanmax(q75)))
    ylim = max(SOFT_FORCE_LIMIT_N + 3.0, min(1.1 * top, HARD_FORCE_LIMIT_N + 8.0))
    for ax in (ax_a, ax_b):
        _band(ax, ylim)
        ax.grid(color="0.92")
        ax.spines[["top", "right"]].set_visible(False)
        ax.set_ylim(0, ylim)
    ax_a.set_xlabel(f"timestep ({POLICY_HZ} Hz)")
    ax_b.set_xlabel(f"timesteps since first contact ({POLICY_HZ} Hz)")
    ax_a.set_ylabel("normal force [N]")
    fig.suptitle(f"Normal force on Task {task}", fontsize=10)
    ax_a.set_title(f"one episode, every policy\n{example_title}", fontsize=8.5)
    ax_b.set_title("all episodes of the task, aligned at first contact\nmedian and 25-75% band", fontsize=8.5)
    fig.tight_layout()  # before the legends: ones below the axes then widen the image, not squeeze the axes
    _legends(ax_a, ax_b)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")  # the legends below the axes stay in the image
    plt.close(fig)
    return path


def plot_per_bmi(path: Path, metrics: dict, arms: list[str], body_types: list[str]) -> Path:
    """Success rate (its ``success_ci95``) and timesteps (mean +- std) per BMI class and policy."""
    plt = _plt()
    colors = arm_colors(arms)
    legend_rows = -(-len(arms) // 5)
    height = 3.5 + 0.2 * legend_rows
    width = min(MAX_WIDTH_IN, max(8.0, 3.0 + 1.1 * len(body_types) * len(arms)))
    fig, (ax_s, ax_t) = plt.subplots(1, 2, figsize=(width, height))
    rates, lows, highs, steps, steps_lo, steps_hi = [], [], [], [], [], []
    for arm in arms:
        per = [metrics["per_body_type"][arm][b] for b in body_types]
        rates.append([np.nan if s["success_rate"] is None else 100 * s["success_rate"] for s in per])
        lows.append([100 * s["success_ci95"][0] for s in per])
        highs.append([100 * s["success_ci95"][1] for s in per])
        mean = [np.nan if s["timesteps"]["mean"] is None else s["timesteps"]["mean"] for s in per]
        std = [0.0 if s["timesteps"]["std"] is None else s["timesteps"]["std"] for s in per]
        steps.append(mean)
        steps_lo.append(list(np.subtract(mean, std)))
        steps_hi.append(list(np.add(mean, std)))
    _grouped_bars(ax_s, list(body_types), arms, rates, lows, highs, colors, percent=True)
    ax_s.set_ylim(0, 112)
    ax_s.set_ylabel("success rate [%]")
    ax_s.set_title("Success per BMI class (95% interval)", fontsize=9)
    _grouped_bars(ax_t, list(body_types), arms, steps, steps_lo, steps_hi, colors, percent=False)
    ax_t.set_ylabel(f"timesteps to success ({POLICY_HZ} Hz)")
    ax_t.set_title("Timesteps per BMI class (mean +- std, successes)", fontsize=9)
    ax_t.set_ylim(bottom=0)
    handles, labels = ax_s.get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7.5, ncol=min(len(arms), 5), loc="lower center", frameon=False)
    fig.tight_layout(rect=(0, (0.2 * legend_rows + 0.1) / height, 1, 1))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_search_paths(path: Path, episode_id: str, traces: dict[str, dict], target_xy: tuple[float, float] | None,
                      arms: list[str]) -> Path:
    """Fig. 5: each arm's search path on the same episode (probe position in the torso frame, seen from above;
    thin where the probe is in the air, thick on the skin) and its B-mode frames at the snapshot steps."""
    plt = _plt()
    colors = arm_colors(arms)
    names = [a for a in arms if a in traces]
    steps = sorted({int(k) for t in traces.values() for k in t["snapshot_steps"]}) or [0]
    fig = plt.figure(figsize=(4.2 + 2.0 * len(steps), 1.2 + 2.0 * max(len(names), 1)), dpi=DPI)
    grid = fig.add_gridspec(max(len(names), 1), 1 + len(steps), width_ratios=[2.2] + [1.0] * len(steps))
    ax = fig.add_subplot(grid[:, 0])
    for arm in names:
        p, stage = traces[arm]["path_m"] * 1e3, traces[arm]["stage"].astype(bool)
        ax.plot(p[:, 0], p[:, 1], color=colors[arm], lw=0.8, alpha=0.6)
        ax.plot(np.where(stage, p[:, 0], np.nan), np.where(stage, p[:, 1], np.nan), color=colors[arm], lw=2.2,
                label=f"{arm} ({len(p) - 1} steps)")
        ax.plot(*p[0, :2], "o", color=colors[arm], ms=5)
        ax.plot(*p[-1, :2], "s", color=colors[arm], ms=5)
    if target_xy is not None:
        ax.plot(target_xy[0] * 1e3, target_xy[1] * 1e3, "*", color="k", ms=12,
                label="the subject's plane (at rest; it moves with breathing)")
    ax.set_xlabel("torso x (cranial) [mm]")
    ax.set_ylabel("torso y [mm]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="best")
    ax.set_title(f"Search paths, episode {episode_id} (o start, ■ end)", fontsize=9)
    for row, arm in enumerate(names):
        shots = dict(zip((int(k) for k in traces[arm]["snapshot_steps"]), traces[arm]["snapshots"]))
        for col, k in enumerate(steps):
            sub = fig.add_subplot(grid[row, 1 + col])
            image = shots.get(k)
            label = f"step {k}"
            if image is None:
                image, label = traces[arm]["last_bmode"], f"ended at step {len(traces[arm]['path_m']) - 1}"
            sub.imshow(image, cmap="gray", vmin=0, vmax=255, aspect="auto")
            sub.set_xticks([])
            sub.set_yticks([])
            sub.set_title(label, fontsize=7, color=colors[arm])
            if col == 0:  # the arm names its row at the side: in a title it ran into the next panel's
                sub.set_ylabel(arm.replace(":", ":\n", 1), fontsize=7, color=colors[arm])
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
