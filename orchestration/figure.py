"""The run figure: theta1, dtheta1, dtheta2, tau (and the disturbance estimates when the observer runs)."""

from __future__ import annotations

import textwrap
import warnings
from pathlib import Path

import numpy as np

from iwip_fmu.fileio import atomic_write

#: Largest ``|value|`` drawn [same unit as the signal]: beyond it (a diverged run) matplotlib's
#: autoscaling overflows, so such samples, like NaN and inf, are left out of the curve.
PLOT_LIMIT = 1e100
#: Figure width [in] and title font size [pt] of the run figure.
WIDTH, TITLE_SIZE = 8.0, 9

_PANELS = (
    ("plant.theta1", r"$\theta_1$ [rad]"),
    ("plant.dtheta1", r"$\dot\theta_1$ [rad/s]"),
    ("plant.dtheta2", r"$\dot\theta_2$ [rad/s]"),
    ("controller.tau", r"$\tau$ [N m]"),
)


def fit_title(title: str, width_in: float = WIDTH, fontsize: float = TITLE_SIZE) -> str:
    """``title`` wrapped into lines that fit a figure ``width_in`` inches wide at ``fontsize``
    (an average glyph is taken as 0.6 em wide, with a margin)."""
    chars = max(20, int(0.92 * width_in * 72.0 / (0.6 * fontsize)))
    return "\n".join(textwrap.wrap(title, chars)) if title else ""


def plottable(x) -> np.ndarray:
    """``x`` as floats with NaN for the samples matplotlib cannot draw (non-finite or beyond
    :data:`PLOT_LIMIT`)."""
    a = np.asarray(x, dtype=float)
    with np.errstate(invalid="ignore"):
        bad = ~(np.abs(a) <= PLOT_LIMIT)
    return np.where(bad, np.nan, a) if bad.any() else a


def plot_results(
    results: dict[str, np.ndarray], path: str | Path, title: str = "", observer: bool | None = None
) -> Path:
    """Write a PNG of the run to ``path`` (matplotlib, Agg backend) and return ``path``.

    The disturbance-estimate panel (``observer.d1_hat``, ``observer.d2_hat`` with the
    applied ``plant.d1``/``plant.d2``) is drawn when ``observer`` is true, or, with
    ``observer=None``, when the estimates are present and not identically zero. The title
    is wrapped to the figure's width (:func:`fit_title`); samples of a diverged run that
    cannot be drawn are left out (:func:`plottable`), and no numpy warning is printed.
    """
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return _plot(results, Path(path), title, observer)


def _plot(results: dict[str, np.ndarray], path: Path, title: str, observer: bool | None) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    t = plottable(results["time"])
    panels = [(k, lab) for k, lab in _PANELS if k in results]
    has_dh = "observer.d1_hat" in results
    if observer is None:
        observer = has_dh and bool(
            np.any(results["observer.d1_hat"]) or np.any(results.get("observer.d2_hat", 0.0))
        )
    if observer and has_dh:
        panels.append(("d_hat", r"$\hat d$, $d$ [N m]"))
    fig, axes = plt.subplots(
        len(panels), 1, sharex=True, figsize=(WIDTH, 1.9 * len(panels) + 0.6), squeeze=False
    )
    for ax, (k, lab) in zip(axes[:, 0], panels):
        if k == "d_hat":
            for name, style in (
                ("observer.d1_hat", "-"),
                ("observer.d2_hat", "-"),
                ("plant.d1", "--"),
                ("plant.d2", "--"),
            ):
                if name in results:
                    ax.plot(t, plottable(results[name]), style, lw=0.9, label=name)
            ax.legend(fontsize=7, loc="upper right", ncol=2)
        else:
            ax.plot(t, plottable(results[k]), lw=0.9)
        ax.set_ylabel(lab)
        ax.grid(True, lw=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    if title:
        fig.suptitle(fit_title(title), fontsize=TITLE_SIZE)
    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    finally:
        plt.close(fig)
    return path
