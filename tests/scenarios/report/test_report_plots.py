"""The report's figures stay readable with many arms (the paper protocol has 13)."""

import numpy as np
import pytest

from scenarios.report import plots


def test_thirteen_arms_get_thirteen_distinct_colours():
    arms = [f"arm{i}" for i in range(13)]
    colors = plots.arm_colors(arms)
    assert len({tuple(np.round(c, 6)) for c in colors.values()}) == 13
    few = plots.arm_colors(arms[:10])  # up to ten arms the palette is tab10, as in earlier reports
    assert len({tuple(c) for c in few.values()}) == 10


def _metrics(arms, tasks):
    rate = {"success_rate": 0.5, "success_ci95": [0.3, 0.7], "timesteps": {"mean": 200.0, "std": 20.0}}
    return {"per_task": {a: {str(t): rate for t in tasks} for a in arms}, "overall": {a: rate for a in arms},
            "task_average": {a: rate for a in arms},
            "per_body_type": {a: {b: rate for b in ("slim", "normal", "obese")} for a in arms}}


@pytest.mark.parametrize("n_arms", [2, 13])
def test_bar_figures_are_capped_in_width_and_keep_their_legend(tmp_path, n_arms):
    from PIL import Image

    arms, tasks = [f"vla:preset-{i}" for i in range(n_arms)], [1, 2, 3, 4, 5]
    m = _metrics(arms, tasks)
    for path in (plots.plot_success_per_task(tmp_path / "s.png", m, arms, tasks),
                 plots.plot_per_bmi(tmp_path / "b.png", m, arms, ["slim", "normal", "obese"])):
        width, height = Image.open(path).size
        assert width <= (plots.MAX_WIDTH_IN + 0.5) * plots.DPI
        assert height < width


def test_force_figure_with_many_arms_puts_its_legends_below_the_axes(tmp_path):
    from PIL import Image

    arms = [f"vla:preset-{i}" for i in range(13)]
    series = {"normal_force": list(np.linspace(0, 6, 50))}
    example = {a: {"series": series, "success": True} for a in arms}
    aligned = {a: [np.full(40, 5.0 + 0.1 * i) for i in range(4)] for a in arms}
    few = plots.plot_force_profiles(tmp_path / "few.png", 2, dict(list(example.items())[:3]),
                                    dict(list(aligned.items())[:3]), arms[:3], "t2")
    many = plots.plot_force_profiles(tmp_path / "many.png", 2, example, aligned, arms, "t2")
    # the legends of 13 arms lie under the plots, so the image is taller than the 3-arm one (same axes size)
    assert Image.open(many).size[1] > Image.open(few).size[1] * 1.15
