"""The report section of the third controller (:mod:`~iwip_fmu.orchestration.studies.compare.foreign`): its column next to STW and DO-STW.

:func:`foreign_verdicts` adds to ``data["foreign"]`` whether DO-STW beats it (C1-C4, the rule of
:mod:`~iwip_fmu.orchestration.studies.compare.cases` with the third controller in the STW's place) on the paper's scenario, on every
applicable sensitivity/robustness row and under the motor presets; :func:`foreign_lines`
renders the section; :func:`foreign_summary` the plain answer of the summary.
"""

from __future__ import annotations

from .cases import FAILS, HOLDS, MIXED, NA, PRESETS_COMPARED, VARIANTS
from .claims import claim_verdicts
from .fmt import num, seconds_short, table
from .foreign import CLAIMS_VS

_SHORT = {HOLDS: "yes", FAILS: "no", MIXED: "mixed", NA: "n/a"}
#: the noise row and the motor configuration the plain verdict names
NOISE_ROW, MOTOR_CONFIG = "encoder-noise", "delivered"


def _vs(third: dict, dostw: dict) -> dict[str, str]:
    v = claim_verdicts(third, dostw)
    return {cid: v[cid]["verdict"] for cid in CLAIMS_VS}


def foreign_verdicts(data: dict) -> None:
    """``data["foreign"]["verdicts"]``: ``{where: {preset: {claim: verdict}}}`` (DO-STW better?)."""
    f = data["foreign"]
    out: dict[str, dict] = {"paper": {}}
    for p in PRESETS_COMPARED:
        out["paper"][p] = _vs(f["main"]["metrics"], data["main"][f"{p}|equal|DO-STW"]["metrics"])
    for section in ("sensitivity", "robustness"):
        for key, row in f[section].items():
            out[key] = {
                p: _vs(row["metrics"], data[section][key][p]["metrics"]["DO-STW"])
                for p in PRESETS_COMPARED
                if key in data[section]
            }
    f["verdicts"] = out


def _cells(vs: dict[str, str]) -> str:
    return ", ".join(f"{c} {_SHORT[vs[c]]}" for c in CLAIMS_VS)


def _cols() -> list[tuple[str, str]]:
    return [(p, v) for p in PRESETS_COMPARED for v in VARIANTS]


def _head(label: str) -> list[str]:
    return [f"{v} ({p})" for p, v in _cols()] + [label]


def _push_rows(ms: list[dict], third: dict) -> list[list[str]]:
    rows = []
    for i in range(2):
        for name, key, fmt in (
            ("peak \\|θ1\\| [rad]", "peak_abs_theta1", num),
            ("settling [s]", "settling_time", seconds_short),
            ("θ1 crossings", "crossings_theta1", num),
            ("swing ratio", "swing_ratio", lambda x: num(x, 3)),
            ("std Δτ [N·m]", "dtau_std", num),
        ):
            cells = [fmt(m["pushes"][i].get(key)) if m.get("pushes") else "—" for m in ms]
            t = third.get("pushes")
            rows.append([f"push {i + 1}", name] + cells + [fmt(t[i].get(key)) if t else "—"])
    rows.append(
        ["run", "peak \\|τ\\| [N·m]"]
        + [num(m.get("tau_peak_abs")) for m in ms]
        + [num(third.get("tau_peak_abs"))]
    )
    return rows


def foreign_lines(data: dict) -> list[str]:
    """The section's Markdown lines."""
    f = data["foreign"]
    lab = f["label"]
    vd = f["verdicts"]
    L = [f"## A third controller: {lab}", ""]
    L.append(
        f"`{f['fmu']}` in the controller's place of the shipped SSD (connected by name: inputs "
        "θ1, θ̇1, θ̇2, d̂1, d̂2, output τ; names, causality and units checked before any run), at its "
        "own parameter defaults, on the same plant, pushes and metrics, equal timing (pushes at "
        "10 s and 20.5 s). The observer runs and is recorded but only DO-STW uses its estimates."
    )
    if f["fmu"].startswith("LQRController"):
        L.append(
            "The LQR baseline is a plain C FMU (`docs/lqr.md`): τ = −Kx with x = (θ1, θ̇1, θ̇2), "
            "K the continuous-time LQR gain of (12) linearised at the upright with Table I and "
            "Bryson's rule (θ1 0.05 rad, θ̇1 0.5 rad/s, θ̇2 50 rad/s, τ 0.5 N·m): "
            "k = (23.4242 N·m/rad, 3.14768 N·m·s/rad, 0.01 N·m·s/rad), poles −32.9, −9.24, "
            "−3.99 s⁻¹; no torque clamp (tau_max = 0, as the STW's default)."
        )
    L += ["", "### The paper's scenario", ""]
    ms = [data["main"][f"{p}|equal|{v}"]["metrics"] for p, v in _cols()]
    L += table(["", "metric"] + _head(lab), _push_rows(ms, f["main"]["metrics"]))
    L += [""]
    for p in PRESETS_COMPARED:
        L.append(f"- **DO-STW better than {lab}** · {p}: {_cells(vd['paper'][p])}")
    L += ["", "### Sensitivity and robustness (equal timing)", ""]
    rows = []
    for section in ("sensitivity", "robustness"):
        for key, row in f[section].items():
            pk = []
            for p, v in _cols():
                m = data[section][key][p]["metrics"][v]
                pk.append(_peak_settle(m))
            rows.append(
                [row["description"]]
                + pk
                + [_peak_settle(row["metrics"])]
                + [_cells(vd[key][p]) for p in PRESETS_COMPARED if p in vd[key]]
            )
    hdr = (
        ["row (push 1: peak \\|θ1\\| rad / settling s)"]
        + _head(lab)
        + [f"DO-STW better than {lab} ({p})" for p in PRESETS_COMPARED]
    )
    L += table(hdr, rows)
    if f["not_applicable"]:
        L += [
            "",
            f"Not run for {lab} (they change the STW's gains, the observer or the controllers' "
            "internal model): " + ", ".join(f"`{k}`" for k in f["not_applicable"]) + ".",
        ]
    L += ["", "### Largest recoverable push (single push at 10 s, run to 20 s)", ""]
    bis = [data["bisection"][f"{p}|{v}"] for p, v in _cols()] + [f["bisection"]]
    rows = [
        ["largest recoverable push [N·m]"] + [num(b["largest_recovered"]) for b in bis],
        ["peak \\|τ\\| at that push [N·m]"]
        + [num((b.get("at_largest") or {}).get("tau_peak_abs")) for b in bis],
    ]
    L += table([""] + _head(lab), rows)
    L += _motor_lines(data, f)
    L += ["", "### Verdict", ""] + [f"- {s}" for s in _plain(data, f)] + [""]
    return L


def _peak_settle(m: dict) -> str:
    if m.get("fell_at") is not None or not m.get("pushes"):
        return f"falls at {num(m.get('fell_at'))} s"
    p = m["pushes"][0]
    return f"{num(p['peak_abs_theta1'], 3)} / {seconds_short(p['settling_time'])}"


def _motor_lines(data: dict, f: dict) -> list[str]:
    a = data.get("actuator")
    if not a or not f["motors"]:
        return []
    lab = f["label"]
    L = ["", "### Under motor limits (observer fed the delivered torque, printed gains)", ""]
    rows = []
    for mo, r in f["motors"].items():
        for v in VARIANTS + (lab,):
            x = r if v == lab else a["rows"].get(f"{mo}|{MOTOR_CONFIG}|{v}", {})
            b = x.get("bisection") or {}
            rows.append(
                [
                    mo,
                    v,
                    num(x.get("fell_at")),
                    num(b.get("largest_recovered")),
                    num(x.get("peak_abs_dtheta2")),
                    num(x.get("saturated_fraction"), 3),
                ]
            )
    hdr = ["motor", "controller", "falls at [s]", "largest push [N·m]", "peak \\|θ̇2\\| [rad/s]"]
    return L + table(hdr + ["saturated share"], rows)


def _motor_pair(data: dict, f: dict, mo: str) -> tuple[float | None, float | None, dict, dict]:
    d = data.get("actuator", {}).get("rows", {}).get(f"{mo}|{MOTOR_CONFIG}|DO-STW", {})
    t = f["motors"][mo]
    return (
        (d.get("bisection") or {}).get("largest_recovered"),
        (t.get("bisection") or {}).get("largest_recovered"),
        d,
        t,
    )


def _plain(data: dict, f: dict) -> list[str]:
    lab, vd = f["label"], f["verdicts"]
    out = []
    for p in PRESETS_COMPARED:
        out.append(f"Paper scenario, {p}: DO-STW beats {lab} on " + _answer(vd["paper"][p]) + ".")
    if NOISE_ROW in vd:
        for p in PRESETS_COMPARED:
            out.append(
                f"Under encoder quantisation and velocity noise (`{NOISE_ROW}`), {p}: DO-STW beats "
                f"{lab} on " + _answer(vd[NOISE_ROW][p]) + "."
            )
    for mo in f["motors"]:
        dl, tl, d, t = _motor_pair(data, f, mo)
        fall = lambda x: (  # noqa: E731
            f"falls at {num(x.get('fell_at'))} s" if x.get("fell_at") is not None else "stays up"
        )
        push = (
            f"; largest recoverable push DO-STW {num(dl)} N·m, {lab} {num(tl)} N·m"
            if dl is not None and tl is not None
            else ""
        )
        out.append(
            f"Motor {mo} (printed gains): in the two-push run DO-STW {fall(d)}, {lab} {fall(t)}"
            + push
            + "."
        )
    b = {p: data["bisection"][f"{p}|DO-STW"] for p in PRESETS_COMPARED}
    out.append(
        f"Largest recoverable push with the ideal actuator (no torque limit): {lab} "
        f"{_push(f['bisection'])}, DO-STW "
        + ", ".join(_push(x) for x in b.values())
        + f" ({', '.join(PRESETS_COMPARED)})."
    )
    return out


def _push(b: dict) -> str:
    tau = (b.get("at_largest") or {}).get("tau_peak_abs")
    return f"{num(b['largest_recovered'])} N·m" + (
        f" (peak |τ| {num(tau)} N·m there)" if tau is not None else ""
    )


def _answer(vs: dict[str, str]) -> str:
    yes = [c for c in CLAIMS_VS if vs[c] == HOLDS]
    mixed = [c for c in CLAIMS_VS if vs[c] == MIXED]
    no = [c for c in CLAIMS_VS if vs[c] in (FAILS, NA)]
    parts = [f"{', '.join(yes) or 'none'} (at both pushes)"]
    if mixed:
        parts.append(f"{', '.join(mixed)} at one push of two")
    if no:
        parts.append(f"not on {', '.join(no)}")
    return "; ".join(parts)


def foreign_summary(data: dict) -> str:
    """One line for the report's summary."""
    f = data["foreign"]
    vd = f["verdicts"]
    return (
        f"- DO-STW against {f['label']} (C1–C4, paper scenario): "
        + "; ".join(f"{p} {_cells(vd['paper'][p])}" for p in PRESETS_COMPARED)
        + "."
    )
