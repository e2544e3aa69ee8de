"""The paper's Figs. 3-5 for one preset and timing, STW and DO-STW overlaid (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

from iwip_fmu.fileio import atomic_write

from .cases import PUSH_DURATION, PUSH_MAGNITUDE, TIMING_LABEL, VARIANTS
from .runner import RunOutcome


def plot_figures(
    runs: dict[str, RunOutcome], preset: str, timing: str, fig_dir: Path
) -> list[Path]:
    """Figs. 3-5 for one preset and timing, STW and DO-STW overlaid; returns the PNG paths."""
    import matplotlib  # imported on use: the CLI and the library start without it

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    specs = (
        (
            "fig3",
            "Fig. 3",
            (
                ("plant.theta1", r"pendulum angle $\theta_1$ [rad]"),
                ("plant.dtheta1", r"pendulum rate $\dot\theta_1$ [rad/s]"),
            ),
        ),
        (
            "fig4",
            "Fig. 4",
            (
                ("plant.dtheta2", r"wheel rate $\dot\theta_2$ [rad/s]"),
                ("controller.tau", r"torque $\tau$ [N m]"),
            ),
        ),
        (
            "fig5",
            "Fig. 5",
            (("observer.d1_hat", r"$\hat d_1$ [N m]"), ("observer.d2_hat", r"$\hat d_2$ [N m]")),
        ),
    )
    style = {"STW": dict(color="tab:blue", lw=0.8), "DO-STW": dict(color="tab:red", lw=0.8)}
    paths = []
    for key, title, panels in specs:
        fig, axes = plt.subplots(2, 1, sharex=True, figsize=(8, 5.2))
        for ax, (col, ylabel) in zip(axes, panels):
            for variant in VARIANTS:
                r = runs[variant]
                if r.results is None:
                    continue
                lab = variant
                if key == "fig5" and variant == "STW":
                    lab = "STW (observer runs, estimates unused)"
                ax.plot(
                    r.results["time"],
                    r.results[col],
                    label=lab,
                    **style[variant],
                    ls="--" if key == "fig5" and variant == "STW" else "-",
                )
                for tp in r.case.times:
                    ax.axvspan(
                        tp, tp + r.case.duration, color=style[variant]["color"], alpha=0.25, lw=0
                    )
            ax.set_ylabel(ylabel)
            ax.grid(True, lw=0.3)
        axes[0].legend(fontsize=8, loc="upper right")
        axes[-1].set_xlabel("time [s]")
        fig.suptitle(
            f"{title} (simulated): {preset}, {TIMING_LABEL[timing]}; push {PUSH_MAGNITUDE:g} N·m × "
            f"{1e3 * PUSH_DURATION:g} ms on the body (shaded)",
            fontsize=9,
        )
        fig.tight_layout()
        p = fig_dir / f"{key}_{preset}_{timing}.png"
        atomic_write(p, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))  # noqa: B023
        plt.close(fig)
        paths.append(p)
    return paths
