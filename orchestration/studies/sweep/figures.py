"""The campaign's summary figures: success rate against each axis, the largest recoverable
push per bin, and a success-rate map over two axes (one panel per variant)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from iwip_fmu.fileio import atomic_write

from .campaign import Campaign
from .summary import bin_column, largest_recoverable, recoverable_push


def _label(v: Any) -> str:
    return (
        f"{v:.3g}"
        if isinstance(v, (int, float, np.number)) and not isinstance(v, (bool, np.bool_))
        else str(v)
    )


def write_figures(out: str | Path, camp: Campaign, df) -> list[Path]:
    """``success_vs_axes.png``, ``largest_push.png`` (with [summary] versus), ``success_map.png``
    (with [summary] map) in ``out``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out = Path(out)
    nb = camp.summary["bins"]
    variants = [v.name for v in camp.variants]
    paths = []
    axes = [a.name for a in camp.axes if a.name in df]
    if axes:
        n = len(axes)
        ncol = min(3, n)
        nrow = math.ceil(n / ncol)
        fig, axs = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
        for ax, name in zip(axs.flat, axes):
            lab, order, cat = bin_column(df[name], nb)
            xs = list(range(len(order))) if cat else [c for _, c in order]
            for sch in variants:
                sel = df["scheme"] == sch
                ys = [
                    float(df["success"][sel & (lab == v)].mean())
                    if (sel & (lab == v)).any()
                    else np.nan
                    for v, _ in order
                ]
                ax.plot(xs, ys, "o-", label=sch)
            if cat:
                ax.set_xticks(xs, [_label(v) for v, _ in order], rotation=30)
            ax.set_xlabel(
                name
                + (" (factor)" if next(a for a in camp.axes if a.name == name).relative else "")
            )
            ax.set_ylabel("success rate")
            ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
        for ax in list(axs.flat)[n:]:
            ax.axis("off")
        axs.flat[0].legend(fontsize=8)
        fig.suptitle(
            f"{camp.name}: success (|theta1| < {camp.success_tol:g} rad after the last event)\nvs each axis",
            fontsize=10,
        )
        fig.tight_layout()
        p = out / "success_vs_axes.png"
        atomic_write(p, lambda q: fig.savefig(q, dpi=110, format="png"))
        plt.close(fig)
        paths.append(p)
    push = camp.summary["push"]
    versus = [v for v in camp.summary["versus"] if v in df]
    if versus and push in df:
        fig, axs = plt.subplots(1, len(versus), figsize=(4.6 * len(versus), 3.8), squeeze=False)
        for ax, v in zip(axs.flat, versus):
            lab, order, cat = bin_column(df[v], nb)
            xs = list(range(len(order))) if cat else [c for _, c in order]
            for sch in variants:
                sel = df["scheme"] == sch
                ys, lows, worst = [], [], []
                for val, _ in order:
                    s2 = sel & (lab == val)
                    p50, lower = recoverable_push(df[push][s2], df["success"][s2])
                    best, _lw = largest_recoverable(df[push][s2], df["success"][s2])
                    ys.append(np.nan if p50 is None else p50)
                    worst.append(np.nan if best is None else best)
                    lows.append(lower)
                (line,) = ax.plot(xs, ys, "o-", label=f"{sch}: recovered in >= 50 %")
                ax.plot(
                    xs,
                    worst,
                    "s--",
                    color=line.get_color(),
                    alpha=0.6,
                    ms=4,
                    label=f"{sch}: every smaller push recovered",
                )
                lx = [x for x, lw, y in zip(xs, lows, ys) if lw and np.isfinite(y)]
                ly = [y for lw, y in zip(lows, ys) if lw and np.isfinite(y)]
                if lx:
                    ax.plot(lx, ly, "^", mfc="white", color=line.get_color())
            if cat:
                ax.set_xticks(xs, [_label(val) for val, _ in order], rotation=30)
            ax.set_xlabel(v)
            ax.set_ylabel(f"largest recoverable {push}")
            ax.grid(alpha=0.3)
        axs.flat[0].legend(fontsize=8)
        fig.suptitle(
            f"{camp.name}: largest recoverable push per bin\nsolid: recovered in >= 50 % of the bin's cases "
            "(isotonic fit); dashed: every smaller push recovered; open triangles: lower bounds",
            fontsize=9,
        )
        fig.tight_layout()
        p = out / "largest_push.png"
        atomic_write(p, lambda q: fig.savefig(q, dpi=110, format="png"))
        plt.close(fig)
        paths.append(p)
    mp = camp.summary.get("map")
    if mp and all(m in df for m in mp):
        xa, ya = mp
        xv = sorted(df[xa].dropna().unique())
        yv = sorted(df[ya].dropna().unique())
        fig, axs = plt.subplots(
            1,
            len(variants),
            figsize=(4.6 * len(variants) + 1.0, 4.0),
            squeeze=False,
            layout="constrained",
        )
        for ax, sch in zip(axs.flat, variants):
            g = df[df["scheme"] == sch]
            z = np.full((len(yv), len(xv)), np.nan)
            for i, yy in enumerate(yv):
                for j, xx in enumerate(xv):
                    s2 = (g[xa] == xx) & (g[ya] == yy)
                    if s2.any():
                        z[i, j] = g["success"][s2].mean()
            im = ax.imshow(z, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
            ax.set_xticks(range(len(xv)), [_label(x) for x in xv], rotation=45, fontsize=7)
            ax.set_yticks(range(len(yv)), [_label(y) for y in yv], fontsize=7)
            ax.set_xlabel(xa)
            ax.set_ylabel(ya)
            ax.set_title(sch)
        fig.suptitle(
            f"{camp.name}: success rate (|theta1| < {camp.success_tol:g} rad after the last event)",
            fontsize=10,
        )
        fig.colorbar(im, ax=list(axs.flat), label="success rate")
        p = out / "success_map.png"
        atomic_write(p, lambda q: fig.savefig(q, dpi=110, format="png"))
        plt.close(fig)
        paths.append(p)
    return paths
