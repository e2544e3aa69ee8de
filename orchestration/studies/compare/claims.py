"""Claim verdicts: DO-STW against STW, push by push, for the claims C1-C5 (definitions in :mod:`~iwip_fmu.orchestration.studies.compare.cases`)."""

from __future__ import annotations

import math

from .cases import (
    CLAIMS,
    DHAT_FLOOR,
    DHAT_LAG,
    DHAT_RATIO,
    FAILS,
    HOLDS,
    MIXED,
    NA,
    PRESETS_COMPARED,
    PUSH_DURATION,
    SETTLE_TOL,
    SETTLE_TOLS_EXTRA,
    TIMINGS,
    VARIANTS,
)
from .fmt import at_time, num, seconds, seconds_short


def better(a, b) -> bool:
    """``a`` strictly better (smaller) than ``b``, None meaning infinitely bad."""
    if a is None:
        return False
    return b is None or a < b


def verdict_of(flags: list[bool]) -> str:
    """HOLDS if better at every push, DOES NOT HOLD at none, MIXED otherwise."""
    return HOLDS if flags and all(flags) else (FAILS if not any(flags) else MIXED)


def claim_verdicts(stw: dict, do: dict, duration: float = PUSH_DURATION) -> dict[str, dict]:
    """``{claim id: {"verdict", "per_push": [bool], "detail": str}}`` from the two variants' metrics (:mod:`~iwip_fmu.orchestration.studies.compare.metrics`)."""
    out: dict[str, dict] = {}
    if (
        stw.get("fell_at") is not None
        or do.get("fell_at") is not None
        or "pushes" not in stw
        or "pushes" not in do
    ):
        for cid, _ in CLAIMS:
            out[cid] = {
                "verdict": NA,
                "per_push": [],
                "detail": f"STW falls at {at_time(stw.get('fell_at'))}, DO-STW falls at {at_time(do.get('fell_at'))}",
            }
        return out
    ps, pd = stw["pushes"], do["pushes"]
    n = min(len(ps), len(pd))

    def fmt_pushes(f) -> str:
        return "; ".join(f"push {i + 1}: {f(pd[i], ps[i])}" for i in range(n))

    flags = [better(pd[i]["settling_time"], ps[i]["settling_time"]) for i in range(n)]
    out["C1"] = {
        "verdict": verdict_of(flags),
        "per_push": flags,
        "detail": "settling time to |θ1| < 1e-3 rad within 9 s of the push, DO-STW vs STW: "
        + fmt_pushes(
            lambda d, s: f"{seconds(d['settling_time'])} vs {seconds(s['settling_time'])}"
        ),
    }

    def osc(p):
        return (
            p["crossings_theta1"],
            p["swing_ratio"] if p["swing_ratio"] is not None else math.inf,
        )

    flags = [osc(pd[i]) < osc(ps[i]) for i in range(n)]
    out["C2"] = {
        "verdict": verdict_of(flags),
        "per_push": flags,
        "detail": "(zero crossings of θ1 with ±1e-4 rad hysteresis, swing ratio against/along the push) in the 9 s after the push, DO-STW vs STW: "
        + fmt_pushes(
            lambda d, s: (
                f"({d['crossings_theta1']}, {num(d['swing_ratio'], 3)}) vs ({s['crossings_theta1']}, {num(s['swing_ratio'], 3)})"
            )
        )
        + "; θ̇1 crossings (±1e-3 rad/s): "
        + fmt_pushes(lambda d, s: f"{d['crossings_dtheta1']} vs {s['crossings_dtheta1']}"),
    }
    flags = [pd[i]["peak_abs_theta1"] < ps[i]["peak_abs_theta1"] for i in range(n)]
    out["C3"] = {
        "verdict": verdict_of(flags),
        "per_push": flags,
        "detail": "peak |θ1| after the push [rad], DO-STW vs STW: "
        + fmt_pushes(lambda d, s: f"{num(d['peak_abs_theta1'])} vs {num(s['peak_abs_theta1'])}")
        + "; ISE of θ1 in the 9 s window [rad²·s]: "
        + fmt_pushes(lambda d, s: f"{num(d['ise_theta1'])} vs {num(s['ise_theta1'])}"),
    }
    flags = [pd[i]["dtau_std"] < ps[i]["dtau_std"] for i in range(n)]
    out["C4"] = {
        "verdict": verdict_of(flags),
        "per_push": flags,
        "detail": "std of Δτ per step in the 9 s window [N·m], DO-STW vs STW: "
        + fmt_pushes(lambda d, s: f"{num(d['dtau_std'])} vs {num(s['dtau_std'])}")
        + "; total variation of τ [N·m]: "
        + fmt_pushes(lambda d, s: f"{num(d['tau_tv'])} vs {num(s['tau_tv'])}")
        + f"; whole run std Δτ {num(do.get('dtau_std'))} vs {num(stw.get('dtau_std'))}",
    }
    for cid, name in (("C5a", "d1_hat"), ("C5b", "d2_hat")):
        quiet = do.get(f"{name}_quiet") or 0.0
        flags = []
        for i in range(n):
            p = pd[i]
            pk, at = p.get(f"peak_abs_{name}"), p.get(f"peak_{name}_at")
            flags.append(
                pk is not None
                and pk >= DHAT_RATIO * quiet
                and pk >= DHAT_FLOOR
                and at <= p["time"] + duration + DHAT_LAG + 1e-9
            )
        out[cid] = {
            "verdict": verdict_of(flags),
            "per_push": flags,
            "detail": f"DO-STW peak |{name}| in the 1 s after the push [N·m] (time): "
            + "; ".join(
                f"push {i + 1}: {num(pd[i].get(f'peak_abs_{name}'))} at {num(pd[i].get(f'peak_{name}_at'), 5)} s"
                for i in range(n)
            )
            + f"; quiet level (t ≥ 5 s, outside 2 s after the pushes) {num(quiet)} N·m; criterion: peak ≥ 10 × quiet and ≥ 1e-6 N·m, "
            f"≤ 0.1 s after the push ends",
        }
    return out


def c1_tolerance_rows(data: dict) -> list[list[str]]:
    """C1 re-evaluated on the same runs with other settling tolerances: [preset, timing, tol, verdict, numbers]."""
    rows = []
    for preset in PRESETS_COMPARED:
        for timing in TIMINGS:
            ps, pd = (data["main"][f"{preset}|{timing}|{s}"]["metrics"]["pushes"] for s in VARIANTS)
            for tol in (SETTLE_TOLS_EXTRA[0], SETTLE_TOL) + SETTLE_TOLS_EXTRA[1:]:
                key = f"{tol:g}"

                def st(p):
                    return p["settling_time"] if tol == SETTLE_TOL else p["settling_by_tol"][key]  # noqa: B023

                flags = [better(st(d), st(s_)) for d, s_ in zip(pd, ps)]
                v = HOLDS if all(flags) else (FAILS if not any(flags) else MIXED)
                rows.append(
                    [
                        preset,
                        timing,
                        key + (" (default)" if tol == SETTLE_TOL else ""),
                        v,
                        "; ".join(
                            f"{seconds_short(st(d))} vs {seconds_short(st(s_))}"
                            for d, s_ in zip(pd, ps)
                        ),
                    ]
                )
    return rows
