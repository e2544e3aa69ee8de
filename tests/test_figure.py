"""The run figure (``orchestration.figure``): titles fit, a diverged run draws without warnings."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from iwip_fmu.orchestration.figure import (
    PLOT_LIMIT,
    TITLE_SIZE,
    WIDTH,
    fit_title,
    plot_results,
    plottable,
)
from iwip_fmu.orchestration.scenario import load_scenario

pytestmark = pytest.mark.core


@pytest.mark.parametrize("name,too_long", [("paper_dostw", True), ("paper_stw", False)])
def test_shipped_titles_fit_the_figure_width(name, too_long):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    title = load_scenario(name).description
    fig = plt.figure(figsize=(WIDTH, 4))
    try:
        txt = fig.suptitle(fit_title(title), fontsize=TITLE_SIZE)
        fig.canvas.draw()
        box, page = txt.get_window_extent(), fig.bbox
        assert page.x0 <= box.x0 and box.x1 <= page.x1, (box, page)
        unwrapped = fig.text(0.5, 0.5, title, fontsize=TITLE_SIZE, ha="center")
        fig.canvas.draw()
        assert (
            unwrapped.get_window_extent().width > page.width
        ) == too_long  # cut off without the wrapping
    finally:
        plt.close(fig)
    assert fit_title(title).replace("\n", " ") == title


def test_plottable_drops_what_cannot_be_drawn():
    a = plottable([1.0, np.inf, -np.nan, 2 * PLOT_LIMIT, -PLOT_LIMIT])
    assert a[0] == 1.0 and a[4] == -PLOT_LIMIT and np.isnan(a[1:4]).all()


def test_diverged_run_draws_without_warnings(tmp_path):
    t = np.arange(1001) * 1e-3
    big = np.where(t > 0.5, 1.7e308, t)
    res = {
        "time": t,
        "plant.theta1": big,
        "plant.dtheta1": -big,
        "plant.dtheta2": np.where(t > 0.3, np.inf, t),
        "controller.tau": np.where(t > 0.5, np.nan, t),
        "observer.d1_hat": big,
        "observer.d2_hat": -big,
        "plant.d1": 0 * t,
        "plant.d2": 0 * t,
    }
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = plot_results(
            res, tmp_path / "figure.png", title=load_scenario("paper_dostw").description
        )
    assert [str(w.message) for w in caught] == []
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [f.name for f in tmp_path.iterdir()] == ["figure.png"]  # no temporary file left
