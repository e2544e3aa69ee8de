"""The run figure: theta1, dtheta1, dtheta2, tau (and the disturbance estimates when the observer runs)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

_PANELS = (
    ("plant.theta1", r"$\theta_1$ [rad]"),
    ("plant.dtheta1", r"$\dot\theta_1$ [rad/s]"),
    ("plant.dtheta2", r"$\dot\theta_2$ [rad/s]"),
    ("controller.tau", r"$\tau$ [N m]"),
)


def plot_results(results: dict[str, np.ndarray], path: str | Path, title: str = "", observer: bool | None = None) -> Path:
    """Write a PNG of the run to ``path`` (matplotlib, Agg backend) and return ``path``.

    The disturbance-estimate panel (``observer.d1_hat``, ``observer.d2_hat`` with the
    applied ``plant.d1``/``plant.d2``) is drawn when ``observer`` is true, or, with
    ``observer=None``, when the estimates are present and not identically zero.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    t = np.asarray(results["time"])
    panels = [(k, lab) for k, lab in _PANELS if k in results]
    has_dh = "observer.d1_hat" in results
    if observer is None:
        observer = has_dh and bool(np.any(results["observer.d1_hat"]) or np.any(results.get("observer.d2_hat", 0.0)))
    if observer and has_dh:
        panels.append(("d_hat", r"$\hat d$, $d$ [N m]"))
    fig, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(8, 1.9 * len(panels) + 0.6), squeeze=False)
    for ax, (k, lab) in zip(axes[:, 0], panels):
        if k == "d_hat":
            for name, style in (("observer.d1_hat", "-"), ("observer.d2_hat", "-"), ("plant.d1", "--"), ("plant.d2", "--")):
                if name in results:
                    ax.plot(t, results[name], style, lw=0.9, label=name)
            ax.legend(fontsize=7, loc="upper right", ncol=2)
        else:
            ax.plot(t, results[k], lw=0.9)
        ax.set_ylabel(lab)
        ax.grid(True, lw=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
