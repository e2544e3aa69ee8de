"""The Markdown report (``paper-reproduction.md``) and its JSON twin, from :func:`~iwip_fmu.orchestration.studies.compare.study.run_compare_study`'s data.

The text is built line by line with f-strings; every number comes from the data.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

from iwip_fmu.fileio import atomic_write, jsonable
from iwip_fmu.model.controller import PRESETS
from iwip_fmu.model.params import DEFAULT

from .actuator import actuator_lines
from .cases import (
    BISECT_PUSH_AT,
    BISECT_START,
    BISECT_STOP,
    CLAIM_TEXT,
    CLAIMS,
    FAILS,
    HOLDS,
    MIXED,
    NA,
    PRESETS_COMPARED,
    PUSH_DURATION,
    PUSH_MAGNITUDE,
    RECOVER_LAST,
    RECOVER_TOL,
    THETA1_0,
    TIMING_LABEL,
    TIMINGS,
    VARIANTS,
    WINDOW,
)
from .claims import c1_tolerance_rows
from .figures import plot_figures
from .fmt import num, seconds_short, table
from .foreign_report import foreign_lines, foreign_summary


def claim_line(cid: str, name: str, preset: str, timing: str, v: dict) -> str:
    """The report line of one verdict (the test compares these lines with the committed report)."""
    return f"- **{cid} {name}** · {preset} · {TIMING_LABEL[timing]}: **{v['verdict']}** — {v['detail']}"


def verdict_lines(text: str) -> list[str]:
    """The claim verdict lines of a report (what must not drift between code and docs)."""
    return [ln for ln in text.splitlines() if ln.startswith("- **C") and " · " in ln]


def _claims_lines(data: dict) -> list[str]:
    lines = []
    for cid, name in CLAIMS:
        lines.append(f"### {cid}: {name}")
        lines.append("")
        lines.append(f"Paper: {CLAIM_TEXT[cid]}.")
        lines.append("")
        for preset in PRESETS_COMPARED:
            for timing in TIMINGS:
                lines.append(
                    claim_line(cid, name, preset, timing, data["claims"][f"{preset}|{timing}"][cid])
                )
        lines.append("")
        if cid == "C1":
            lines += [
                "C1 depends on the settling tolerance; the same runs with other tolerances "
                "(settling time after push 1; push 2 [s], DO-STW vs STW):",
                "",
            ]
            lines += table(
                ["preset", "timing", "tolerance [rad]", "C1", "DO-STW vs STW"],
                c1_tolerance_rows(data),
            )
            lines.append("")
    return lines


def _main_tables(data: dict) -> list[str]:
    lines = ["Per push (window of 9 s from the push start; d̂ peaks in the first second):", ""]
    hdr = [
        "preset",
        "timing",
        "scheme",
        "push",
        "peak \\|θ1\\| [rad]",
        "settling [s]",
        "ISE θ1 [rad²·s]",
        "θ1 crossings",
        "swing ratio",
        "θ̇1 crossings",
        "std Δτ [N·m]",
        "TV τ [N·m]",
        "peak \\|d̂1\\| [N·m]",
        "peak \\|d̂2\\| [N·m]",
    ]
    rows = []
    for preset in PRESETS_COMPARED:
        for timing in TIMINGS:
            for variant in VARIANTS:
                m = data["main"][f"{preset}|{timing}|{variant}"]["metrics"]
                for i, p in enumerate(m["pushes"]):
                    rows.append(
                        [
                            preset,
                            timing,
                            variant,
                            f"{i + 1} ({p['time']:g} s)",
                            num(p["peak_abs_theta1"]),
                            num(p["settling_time"])
                            if p["settling_time"] is not None
                            else f"> {WINDOW:g}",
                            num(p["ise_theta1"]),
                            num(p["crossings_theta1"]),
                            num(p["swing_ratio"], 3),
                            num(p["crossings_dtheta1"]),
                            num(p["dtau_std"]),
                            num(p["tau_tv"]),
                            num(p.get("peak_abs_d1_hat")),
                            num(p.get("peak_abs_d2_hat")),
                        ]
                    )
    lines += table(hdr, rows)
    lines += ["", "Whole run (0–30 s):", ""]
    hdr = [
        "preset",
        "timing",
        "scheme",
        "settling after the last push [s]",
        "ISE θ1 [rad²·s]",
        "RMS τ [N·m]",
        "peak \\|τ\\| [N·m]",
        "std Δτ [N·m]",
        "TV τ [N·m]",
        "peak \\|θ̇2\\| [rad/s]",
        "final θ̇2 [rad/s]",
        "final \\|θ1\\| [rad]",
    ]
    rows = []
    for preset in PRESETS_COMPARED:
        for timing in TIMINGS:
            for variant in VARIANTS:
                m = data["main"][f"{preset}|{timing}|{variant}"]["metrics"]
                rows.append(
                    [
                        preset,
                        timing,
                        variant,
                        num(m["settling_time"]),
                        num(m["ise_theta1"]),
                        num(m["tau_rms"]),
                        num(m["tau_peak_abs"]),
                        num(m["dtau_std"]),
                        num(m["tau_total_variation"]),
                        num(m["peak_abs_dtheta2"]),
                        num(m["final_dtheta2"]),
                        num(m["final_abs_theta1"]),
                    ]
                )
    amb = data.get("ambiguities", {})
    for variant in VARIANTS:
        e = amb.get(f"printed-gains-acceleration|{variant}")
        if e is not None:
            rows.append(
                [
                    "printed gains, acceleration reading",
                    "(no push)",
                    variant,
                    f"falls at t = {num(e['fell_at'])} s",
                ]
                + ["—"] * (len(hdr) - 4)
            )
    lines += table(hdr, rows)
    acc = [
        f"{s} falls at t = {num(amb[f'printed-gains-acceleration|{s}']['fell_at'])} s"
        for s in VARIANTS
        if f"printed-gains-acceleration|{s}" in amb
    ]
    if acc:
        lines += [
            "",
            "The printed gains K1 = 1.2, K2 = 0.15, α1 = 0.1 in the **acceleration** reading do not stabilise: "
            + ", ".join(acc)
            + " (|θ1| ≥ π/2, from θ1(0) = 0.05 rad before any push); they are not compared.",
        ]
    return lines


def _verdict_cells(claims: dict, ref: dict) -> list[str]:
    cells = []
    for cid, _ in CLAIMS:
        v = claims[cid]["verdict"]
        flip = v != ref[cid]["verdict"]
        short = {HOLDS: "holds", FAILS: "no", MIXED: "mixed", NA: "n/a"}[v]
        cells.append(f"**{short} ⚑**" if flip else short)
    return cells


def _perturbation_rows(section: dict, data: dict, kind: str) -> tuple[list[str], list[str], dict]:
    """Verdict table and numbers table of the sensitivity or robustness section; flip counts."""
    hdr = ["variant", "preset"] + [cid for cid, _ in CLAIMS]
    rows, num_rows = [], []
    flips: dict[str, int] = {cid: 0 for cid, _ in CLAIMS}
    for key, entry in section.items():  # noqa: B007
        for preset in PRESETS_COMPARED:
            e = entry[preset]
            ref = data["claims"][f"{preset}|equal"]
            cells = _verdict_cells(e["claims"], ref)
            for (cid, _), c in zip(CLAIMS, cells):
                flips[cid] += "⚑" in c
            rows.append([entry["description"], preset] + cells)
            ms = e["metrics"]
            s, d = ms["STW"], ms["DO-STW"]

            def pp(m, k, i=0):
                ps = m.get("pushes") or []
                return ps[i].get(k) if len(ps) > i else None

            def fell(m):
                return f"falls at {num(m['fell_at'])} s" if m.get("fell_at") is not None else ""

            num_rows.append(
                [
                    entry["description"],
                    preset,
                    f"{num(pp(d, 'peak_abs_theta1'))} / {num(pp(s, 'peak_abs_theta1'))}",
                    f"{seconds_short(pp(d, 'settling_time'))} / {seconds_short(pp(s, 'settling_time'))}",
                    f"({num(pp(d, 'crossings_theta1'))}, {num(pp(d, 'swing_ratio'), 3)}) / ({num(pp(s, 'crossings_theta1'))}, {num(pp(s, 'swing_ratio'), 3)})",
                    f"{num(pp(d, 'dtau_std'))} / {num(pp(s, 'dtau_std'))}",
                    f"{num(pp(d, 'peak_abs_d1_hat'))} ({num(pp(d, 'peak_d1_hat_at'), 5)} s) / "
                    f"{num(pp(d, 'peak_abs_d2_hat'))} ({num(pp(d, 'peak_d2_hat_at'), 5)} s); quiet "
                    f"{num(d.get('d1_hat_quiet'), 2)} / {num(d.get('d2_hat_quiet'), 2)}",
                    f"{num(d.get('final_abs_theta1'))} / {num(s.get('final_abs_theta1'))}",
                    (fell(d) + " " + fell(s)).strip() or "—",
                ]
            )
    num_hdr = [
        "variant",
        "preset",
        "peak \\|θ1\\| push 1 [rad] DO / STW",
        "settling push 1 [s] DO / STW",
        "(θ1 crossings, swing) push 1 DO / STW",
        "std Δτ push 1 [N·m] DO / STW",
        "DO peak \\|d̂1\\| / \\|d̂2\\| push 1 [N·m] (time)",
        "final \\|θ1\\| [rad] DO / STW",
        "falls",
    ]
    return table(hdr, rows), table(num_hdr, num_rows), flips


def _flip_summary(data: dict, keys) -> str:
    """Verdict flips (vs nominal equal timing) over the given sensitivity rows, as one phrase."""
    present = [k for k in keys if k in data["sensitivity"]]
    if not present:
        return "not run in this configuration"
    flips = []
    for k in present:
        for preset in PRESETS_COMPARED:
            ref = data["claims"][f"{preset}|equal"]
            for cid, _ in CLAIMS:
                v = data["sensitivity"][k][preset]["claims"][cid]["verdict"]
                if v != ref[cid]["verdict"]:
                    flips.append(
                        f"{cid} {ref[cid]['verdict']} → {v} ({preset}, {data['sensitivity'][k]['description']})"
                    )
    return (
        f"{len(flips)} verdict flip(s) in {len(present) * len(PRESETS_COMPARED) * len(CLAIMS)} verdicts"
        + (": " + "; ".join(flips) if flips else "")
    )


def _preset_diff(data: dict) -> str:
    out = []
    for timing in TIMINGS:
        a, b = (data["claims"][f"{p}|{timing}"] for p in PRESETS_COMPARED)
        d = [
            f"{cid} ({a[cid]['verdict']} vs {b[cid]['verdict']})"
            for cid, _ in CLAIMS
            if a[cid]["verdict"] != b[cid]["verdict"]
        ]
        out.append(f"{TIMING_LABEL[timing]}: " + (", ".join(d) if d else "none"))
    return f"{PRESETS_COMPARED[0]} vs {PRESETS_COMPARED[1]}, " + "; ".join(out)


def _timing_diff(data: dict) -> str:
    out = []
    for preset in PRESETS_COMPARED:
        a, b = data["claims"][f"{preset}|paper"], data["claims"][f"{preset}|equal"]
        d = [
            f"{cid} ({a[cid]['verdict']} vs {b[cid]['verdict']})"
            for cid, _ in CLAIMS
            if a[cid]["verdict"] != b[cid]["verdict"]
        ]
        out.append(f"{preset}: " + (", ".join(d) if d else "none"))
    return "; ".join(out)


def render_report(data: dict, figures: dict[str, list[str]]) -> str:
    """The Markdown report (``docs/paper-reproduction.md``)."""
    L: list[str] = []
    L += [
        "# Paper reproduction: STW vs DO-STW on the IWIP (Sec. V, Figs. 3–5)",
        "",
        "<!-- Generated by `iwip-fmu compare` (orchestration/compare.py). Do not edit by hand: "
        "tests/test_compare.py checks that the claim verdict lines match a fresh run. -->",
        "",
    ]
    if data["quick"]:
        L += [
            "> **Quick configuration** (`--quick`): the main comparison and the claim verdicts are complete; "
            "the sensitivity, robustness and bisection sections are reduced.",
            "",
        ]
    L += [
        f"Generated by `iwip-fmu compare{' --quick' if data['quick'] else ''}`: {data['n_runs']} closed-loop runs "
        f"({data['simulated_seconds']:g} simulated seconds) through the fmpy master (`iwip_fmu.orchestration.master`) "
        f"in {data['run_time']:.0f} s of wall time with {data.get('jobs', 1)} worker process(es) (plus {data.get('figure_time', 0.0):.0f} s for the figures). Every number below comes from those runs; the noise is seeded, "
        "so re-running gives the same numbers. The same numbers are in `paper-reproduction.json`.",
        "",
    ]
    L += [
        "## Set-up",
        "",
        "- Plant (12) with Table I parameters, RK4 at the communication step h = 1 ms; Gauss-Seidel coupling "
        "plant → observer → controller (`orchestration/SystemStructure.ssd`).",
        f"- Initial tilt θ1(0) = {THETA1_0:g} rad, at rest; 30 s runs.",
        f"- Two pushes on the pendulum body (`plant.d1`), each {PUSH_MAGNITUDE:g} N·m for {1e3 * PUSH_DURATION:g} ms "
        "(the paper gives neither the magnitude nor the duration).",
        "- **paper timing**: STW pushed at 10 s and 20.5 s, DO-STW at 10.5 s and 21 s, as in Sec. V; "
        "**equal timing**: both at 10 s and 20.5 s (the fair comparison; the sensitivity and robustness rows use it).",
        "- STW = controller with `use_observer = false` (the observer still runs and is recorded; its estimates are not used); "
        "DO-STW = `use_observer = true`, L1 = diag(5, 5).",
        "- Presets (`iwip_fmu.model.controller.PRESETS`, README): `paper-torque` = the printed K1 = 1.2, K2 = 0.15, α1 = 0.1 with "
        "the STW output read as a torque; `levant-acceleration` = STW output read as the wheel acceleration "
        f"u = θ̈2 with Levant's gains (k1 = {num(PRESETS['levant-acceleration'].k1)}, k2 = {num(PRESETS['levant-acceleration'].k2)}, "
        f"α1 = {num(PRESETS['levant-acceleration'].alpha1)}). The printed gains in the acceleration reading fall "
        "(see *Ambiguities*), so they are not compared.",
        "- Per-push metrics use the 9 s after each push start (9 s fits after every push in both timings); "
        "settling = time after the push from which |θ1| stays below 1e-3 rad to the end of that window.",
        "",
    ]
    L += [
        "## Claims of Sec. V and whether they hold in simulation",
        "",
        "Metric definitions (the same rules are in the module docstring of `orchestration/compare.py`):",
        "",
        "- **C1 faster convergence**: settling time after each push (shorter is better).",
        "- **C2 fewer oscillations**: per push, the pair (zero crossings of θ1 counted with a ±1e-4 rad hysteresis, "
        "swing ratio = largest excursion against the push direction ÷ largest excursion along it, both from θ1 at the push start), compared "
        "lexicographically (fewer crossings first, then the smaller counter-swing); θ̇1 crossings (±1e-3 rad/s) are listed too.",
        "- **C3 better rejection**: peak |θ1| after each push (smaller is better); ISE of θ1 over the window listed too.",
        "- **C4 smoother control input**: std of Δτ per step over the window (smaller is better); total variation listed too.",
        "- **C5 d̂ peaks at the pushes** (d̂1 and d̂2 separately, DO-STW run): the peak of |d̂| in the second after the push "
        "comes ≤ 0.1 s after the push ends, is ≥ 10× the largest |d̂| over the quiet part of the run "
        "(t ≥ 5 s, outside the 2 s after each push) and ≥ 1e-6 N·m (above rounding).",
        "",
        f"A claim **{HOLDS}** if DO-STW is better at both pushes, **{FAILS}** if at neither, **{MIXED}** otherwise.",
        "",
    ]
    L += _claims_lines(data)
    L += ["## Metrics", ""]
    L += _main_tables(data)
    L += [""]
    L += [
        "## Figures",
        "",
        "Both schemes overlaid; the pushes are shaded (blue STW, red DO-STW). "
        "In Fig. 5 the STW curves are the estimates of the observer running alongside, not used by the controller.",
        "",
    ]
    for key, paths in figures.items():
        preset, timing = key.split("|")
        L.append(f"**{preset}, {TIMING_LABEL[timing]}**")
        L.append("")
        for p, title in zip(paths, ("Fig. 3: θ1 and θ̇1", "Fig. 4: θ̇2 and τ", "Fig. 5: d̂1 and d̂2")):
            L.append(f"![{title} — {preset}, {TIMING_LABEL[timing]}]({p})")
        L.append("")
    # -- ambiguities
    amb = data["ambiguities"]
    L += ["## Ambiguities of the paper, readings chosen and their effect", ""]
    rows = []
    e22 = "; ".join(
        f"{p} {s}: falls at {num(amb[f'eq22-printed|{p}|{s}']['fell_at'])} s"
        for p in PRESETS_COMPARED
        for s in VARIANTS
    )
    e28 = "; ".join(
        f"{p} {s}: falls at {num(amb[f'eq28-printed|{p}|{s}']['fell_at'])} s"
        for p in PRESETS_COMPARED
        for s in VARIANTS
    )
    acc = "; ".join(
        f"{s}: falls at {num(amb[f'printed-gains-acceleration|{s}']['fell_at'])} s"
        for s in VARIANTS
    )
    rows.append(
        [
            "(22) printed θ̇1d = +m0 g sin z2 /(1+z1²)",
            "θ̇1d = −ż1/(1+z1²), the derivative of (21)",
            f"printed sign (reference loop, same sampling): {e22} — no comparison possible, the verdicts cannot be assessed",
        ]
    )
    rows.append(
        [
            "(28) printed σ = (θ1d − θ1) + α1(θ1d − θ1)",
            "σ = (θ̇1d − θ̇1) + α1(θ1d − θ1) (the text below (28) names θ̇1d)",
            f"as printed (reference loop): {e28} — relative degree 2, the STW cannot hold σ = 0; verdicts cannot be assessed",
        ]
    )
    rows.append(
        [
            "units of K1 = 1.2, K2 = 0.15",
            "two presets: `paper-torque` (torque reading) and `levant-acceleration`",
            f"printed gains in the acceleration reading (master, 5 s runs): {acc}. Verdicts that differ between the two "
            f"stabilising presets: {_preset_diff(data)}",
        ]
    )
    rows.append(
        [
            "push magnitude and duration (not given)",
            f"{PUSH_MAGNITUDE:g} N·m for {1e3 * PUSH_DURATION:g} ms on the body",
            "×0.5 / ×2 and 20 / 100 ms (*Sensitivity*): "
            + _flip_summary(data, ("mag-x0.5", "mag-x2", "dur-20ms", "dur-100ms")),
        ]
    )
    rows.append(
        [
            "sample time (not given)",
            "1 ms, STW integral by forward Euler",
            "0.5 / 2 ms (*Sensitivity*): " + _flip_summary(data, ("h-0.5ms", "h-2ms")),
        ]
    )
    rows.append(
        [
            "α1 = 0.1 for which units",
            "α1 of the preset (0.1 s⁻¹ paper-torque, 1 s⁻¹ levant)",
            "×0.5 / ×2 (*Sensitivity*): " + _flip_summary(data, ("alpha1-x0.5", "alpha1-x2")),
        ]
    )
    rows.append(
        [
            "push times differ between the schemes (10/20.5 vs 10.5/21 s)",
            "both: paper timing and equal timing",
            "verdicts that differ between paper and equal timing: " + _timing_diff(data),
        ]
    )
    rows.append(
        ["(11), (13) write I1, (12) writes I", "the same inertia I = m l² + M L² + i1", "—"]
    )
    rows.append(
        [
            'observer accelerations by "numerical derivation"',
            "backward difference of the measured velocities over one sample; "
            "first-order filter discretised exactly",
            "—",
        ]
    )
    L += table(["paper", "reading chosen", "effect of the alternative"], rows)
    L += [""]
    # -- sensitivity
    L += [
        "## Sensitivity of the verdicts (equal timing)",
        "",
        "Each row reruns the equal-timing comparison with one reading changed; a verdict that differs from the "
        "nominal equal-timing verdict of the same preset is marked **⚑** (flip). holds = HOLDS, no = DOES NOT HOLD.",
        "",
    ]
    vt, nt, flips = _perturbation_rows(data["sensitivity"], data, "sensitivity")
    nominal = [
        ["nominal (equal timing)", p]
        + [
            {HOLDS: "holds", FAILS: "no", MIXED: "mixed", NA: "n/a"}[
                data["claims"][f"{p}|equal"][c]["verdict"]
            ]
            for c, _ in CLAIMS
        ]
        for p in PRESETS_COMPARED
    ]
    L += vt[:2] + ["| " + " | ".join(r) + " |" for r in nominal] + vt[2:]
    L += ["", "Numbers behind the rows (push 1; DO-STW / STW):", ""] + nt + [""]
    n_rows = len(data["sensitivity"]) * len(PRESETS_COMPARED)
    L += [
        f"Flips per claim over the {n_rows} sensitivity rows: "
        + ", ".join(f"{cid} {flips[cid]}" for cid, _ in CLAIMS)
        + ".",
        "",
    ]
    # -- robustness
    L += [
        "## Robustness (equal timing)",
        "",
        "The same comparison with non-ideal conditions; ⚑ marks a verdict differing from the nominal one. "
        "With the encoder and the delay the recorded θ1 is the measured (quantised, delayed) angle "
        "(the quantum 2π/4096 = 1.53e-3 rad exceeds the 1e-3 rad settling tolerance: a quantised angle below "
        "the tolerance is exactly 0).",
        "",
    ]
    vt, nt, rflips = _perturbation_rows(data["robustness"], data, "robustness")
    L += vt[:2] + ["| " + " | ".join(r) + " |" for r in nominal] + vt[2:]
    L += ["", "Numbers behind the rows (push 1; DO-STW / STW):", ""] + nt + [""]
    # -- bisection
    L += [
        "### Largest recoverable push",
        "",
        f"One push of {1e3 * PUSH_DURATION:g} ms on the body at {BISECT_PUSH_AT:g} s (after the recovery from the initial tilt), "
        f"run to {BISECT_STOP:g} s; *recovered* = |θ1| never reaches π/2 and stays below {RECOVER_TOL:g} rad over the last "
        f"{RECOVER_LAST:g} s. Magnitudes doubled from {BISECT_START:g} N·m until a failure, then bisected "
        f"({2 if data['quick'] else 7} steps). No torque or wheel-speed limit is modelled, so the wheel speed at the "
        "largest recovered push is listed.",
        "",
    ]
    rows = []
    for preset in PRESETS_COMPARED:
        for variant in VARIANTS:
            b = data["bisection"][f"{preset}|{variant}"]
            at = b.get("at_largest") or {}
            rows.append(
                [
                    preset,
                    variant,
                    num(b["largest_recovered"]),
                    num(b["smallest_failed"]),
                    num(b["largest_recovered"] * PUSH_DURATION),
                    num(at.get("peak_abs_theta1")),
                    num(at.get("peak_abs_dtheta2")),
                    num(at.get("tau_peak_abs")),
                ]
            )
    L += table(
        [
            "preset",
            "scheme",
            "largest recovered [N·m]",
            "smallest failed [N·m]",
            "impulse [N·m·s]",
            "peak \\|θ1\\| there [rad]",
            "peak \\|θ̇2\\| there [rad/s]",
            "peak \\|τ\\| there [N·m]",
        ],
        rows,
    )
    L += [""]
    L += _discussion(data)
    if "actuator" in data:
        L += actuator_lines(data)
    if "foreign" in data:
        L += foreign_lines(data)
    # -- summary
    L += ["## Summary", ""]
    for preset in PRESETS_COMPARED:
        for timing in TIMINGS:
            c = data["claims"][f"{preset}|{timing}"]
            L.append(
                f"- {preset}, {TIMING_LABEL[timing]}: "
                + ", ".join(f"{cid} {c[cid]['verdict']}" for cid, _ in CLAIMS)
                + "."
            )
    L.append(
        "- Sensitivity flips per claim: "
        + ", ".join(f"{cid} {flips[cid]}" for cid, _ in CLAIMS)
        + f" (of {n_rows}); robustness flips: "
        + ", ".join(f"{cid} {rflips[cid]}" for cid, _ in CLAIMS)
        + f" (of {len(data['robustness']) * len(PRESETS_COMPARED)})."
    )
    tol = [r for r in c1_tolerance_rows(data) if r[1] == "equal"]
    L.append(
        "- C1 against the settling tolerance (equal timing): "
        + "; ".join(
            f"{p}: " + ", ".join(f"{r[2].split()[0]} rad {r[3]}" for r in tol if r[0] == p)
            for p in PRESETS_COMPARED
        )
        + "."
    )
    bis = "; ".join(
        f"{p} {s} {num(data['bisection'][f'{p}|{s}']['largest_recovered'])} N·m"
        for p in PRESETS_COMPARED
        for s in VARIANTS
    )
    L.append(f"- Largest recoverable push: {bis}.")
    if "foreign" in data:
        L.append(foreign_summary(data))
    L.append("")
    return "\n".join(L)


def _discussion(data: dict) -> list[str]:
    """Observations drawn from the numbers (each sentence conditional on what the numbers show)."""
    L = ["## Reading of the results", ""]
    sens = data["sensitivity"]
    rob = data["robustness"]
    for preset in PRESETS_COMPARED:
        ms = {s: data["main"][f"{preset}|equal|{s}"]["metrics"] for s in VARIANTS}
        ps, pd = ms["STW"]["pushes"][0], ms["DO-STW"]["pushes"][0]
        m11 = DEFAULT.I + DEFAULT.i2
        txt = (
            f"- **{preset}** (equal timing, push 1): measured from θ1 at the push start, θ1 moves "
            f"{num(pd['swing_along'])} rad along the push and {num(pd['swing_against'])} rad against it with DO-STW "
            f"(STW: {num(ps['swing_along'])} / {num(ps['swing_against'])} rad). d̂1 peaks at "
            f"{num(pd.get('peak_abs_d1_hat'))} N·m at {num(pd.get('peak_d1_hat_at'), 5)} s, the end of the push "
            f"(0.5 N·m × (1 − e^(−φ·50 ms)) = {num(PUSH_MAGNITUDE * -math.expm1(-5.0 * PUSH_DURATION))} N·m for φ = 5 s⁻¹), "
            "and decays as e^(−φt) after the push has ended. The push is unmatched (it acts on the unactuated body): "
            "d̂1 reaches the controller only through ż1 in θ̇1d (22) and through β (10), scaled there by "
            f"i2/(I + i2) = {num(DEFAULT.i2 / m11, 3)}."
        )
        e = sens.get("phi-x4", {}).get(preset)
        if e and e["metrics"]["DO-STW"].get("pushes"):
            r4 = e["metrics"]["DO-STW"]["pushes"][0]
            lower = r4["swing_against"] < pd["swing_against"]
            txt += (
                f" If the estimate's lag behind the push drove the counter-swing, a faster observer would shrink it: with "
                f"φ = 20 s⁻¹ the DO-STW counter-swing is {num(r4['swing_against'])} rad (nominal {num(pd['swing_against'])} rad) "
                f"and its peak |θ1| {num(r4['peak_abs_theta1'])} rad (nominal {num(pd['peak_abs_theta1'])} rad): "
                + (
                    "it shrinks, consistent with that reading."
                    if lower
                    else "it grows, so the lag is not the cause (the faster observer's larger estimate comes with a larger counter-swing)."
                )
            )
        L.append(txt)
    d2 = max(
        (data["main"][f"{p}|{t}|DO-STW"]["metrics"]["pushes"][i].get("peak_abs_d2_hat") or 0.0)
        for p in PRESETS_COMPARED
        for t in TIMINGS
        for i in range(2)
    )
    txt = (
        f"- d̂2 stays at rounding level (at most {num(d2)} N·m) in the nominal runs: the push acts on the body and the "
        "observer's model equals the plant, so the wheel row of (30) measures no disturbance. The paper speaks of peaks "
        '"in the evolution of the estimated disturbances" (Fig. 5 plots both d̂1 and d̂2); in simulation a d̂2 response '
        "to a push on the body needs a model error:"
    )
    parts = []
    for key in ("model+20", "model-20", "encoder-noise"):
        if key in rob:
            for preset in PRESETS_COMPARED:
                pp_ = rob[key][preset]["metrics"]["DO-STW"].get("pushes") or []
                if pp_:
                    parts.append(
                        f"{key} {preset}: peak |d̂2| {num(pp_[0].get('peak_abs_d2_hat'))} N·m "
                        f"(C5b {rob[key][preset]['claims']['C5b']['verdict']})"
                    )
    L.append(
        txt
        + " "
        + ("; ".join(parts) if parts else "(no robustness rows in this configuration)")
        + "."
    )
    L.append("")
    return L


def write_report(data: dict, out: str | Path, figures: bool = True) -> tuple[Path, list[Path]]:
    """Write the figures, the Markdown report and the JSON into ``out``; return (report, figures)."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig_dir = out / "figures"
    figs: dict[str, list[str]] = {}
    written: list[Path] = []
    outcomes = data["_outcomes"]
    if figures:
        for preset in PRESETS_COMPARED:
            for timing in TIMINGS:
                runs = {s: outcomes[(preset, timing, s)] for s in VARIANTS}
                paths = plot_figures(runs, preset, timing, fig_dir)
                written += paths
                figs[f"{preset}|{timing}"] = [str(p.relative_to(out)) for p in paths]
    data["figure_time"] = time.perf_counter() - t0
    report = out / "paper-reproduction.md"
    atomic_write(report, render_report(data, figs))
    js = {k: v for k, v in data.items() if not k.startswith("_")}
    atomic_write(
        out / "paper-reproduction.json", json.dumps(jsonable(js), indent=1, sort_keys=True) + "\n"
    )
    return report, written
