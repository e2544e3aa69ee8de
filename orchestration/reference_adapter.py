"""Scenario -> reference :class:`iwip_fmu.reference.LoopConfig` (for tests and cross-checks only).

The monolithic reference (:func:`iwip_fmu.reference.simulate`) has the master's sampling
semantics; running it on the same configuration gives the numbers the co-simulation must
reproduce to rounding. Its columns are renamed to the master's qualified names by
:func:`reference_results`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from iwip_fmu.model.controller import READINGS, ControllerConfig, STWGains
from iwip_fmu.model.observer import ObserverConfig
from iwip_fmu.model.params import DEFAULT
from iwip_fmu.model.plant import PlantConfig
from iwip_fmu.model.variables import MODEL_NAMES, PLANT, PLANT_OPTIONS, X0_NAMES
from iwip_fmu.reference import LoopConfig, simulate

from .scenario import Scenario

#: reference column -> master column
COLUMN_MAP = {
    "time": "time",
    "theta1": "plant.theta1",
    "dtheta1": "plant.dtheta1",
    "theta2": "plant.theta2",
    "dtheta2": "plant.dtheta2",
    "tau": "controller.tau",
    "d1_hat": "observer.d1_hat",
    "d2_hat": "observer.d2_hat",
    "d1": "plant.d1",
    "d2": "plant.d2",
}


def to_loop_config(sc: Scenario) -> LoopConfig:
    """The reference configuration equivalent to ``sc``.

    Raises ``ValueError`` for what the reference cannot express: ``[[change]]`` events,
    pulses on other targets than ``plant.d1``/``plant.d2``, a controller sample time
    ``h`` different from the step, unknown variables.
    """
    if sc.changes:
        raise ValueError(f"{sc.source}: the reference simulation has no [[change]] events")
    for p in sc.pulses:
        if p.target not in ("plant.d1", "plant.d2"):
            raise ValueError(
                f"{sc.source}: the reference simulation only pulses plant.d1/plant.d2, not {p.target}"
            )
    pv = dict(sc.start_values.get("plant", {}))
    cv = dict(sc.start_values.get("controller", {}))
    ov = dict(sc.start_values.get("observer", {}))

    def take(vals: dict, names) -> dict:
        return {n: float(vals.pop(n)) for n in list(names) if n in vals}

    pparams = DEFAULT.with_(**take(pv, MODEL_NAMES))
    x0 = tuple(float(pv.pop(n, 0.0)) for n in X0_NAMES)
    popts = {
        n: cast(pv.pop(n, PLANT.var(n).start)) for n, cast in PLANT_OPTIONS.items()
    }  # the FMU's defaults
    if pv:
        raise ValueError(f"{sc.source}: [plant] {', '.join(pv)} have no reference equivalent")
    plant = PlantConfig(params=pparams, **popts)

    cparams = DEFAULT.with_(**take(cv, MODEL_NAMES))
    g = STWGains()
    gains = STWGains(
        float(cv.pop("k1", g.k1)),
        float(cv.pop("k2", g.k2)),
        float(cv.pop("alpha1", g.alpha1)),
        READINGS[int(cv.pop("reading", READINGS.index(g.reading)))],
    )
    h = float(cv.pop("h", sc.step))
    if h != sc.step:
        raise ValueError(
            f"{sc.source}: [controller] h = {h} differs from the step; the reference samples at the step"
        )
    ctrl = ControllerConfig(
        gains=gains,
        params=cparams,
        use_observer=bool(cv.pop("use_observer", False)),
        tau_max=float(cv.pop("tau_max", 0.0)),
    )
    if cv:
        raise ValueError(f"{sc.source}: [controller] {', '.join(cv)} have no reference equivalent")

    oparams = DEFAULT.with_(**take(ov, MODEL_NAMES))
    obs = ObserverConfig(
        phi=float(ov.pop("phi", 5.0)),
        params=oparams,
        tau_lag=int(ov.pop("tau_lag", 0 if sc.scheme == "gauss-seidel" else 1)),
    )
    if ov:
        raise ValueError(f"{sc.source}: [observer] {', '.join(ov)} have no reference equivalent")
    return LoopConfig(
        plant=plant,
        controller=ctrl,
        observer=obs,
        x0=x0,
        stop_time=sc.stop_time,
        step=sc.step,
        scheme=sc.scheme,
        pulses=tuple(sc.pulses),
    )


def reference_results(sc: Scenario, **overrides) -> dict[str, np.ndarray]:
    """Run the reference on ``sc`` (optionally ``LoopConfig`` fields replaced) with master column names."""
    cfg = to_loop_config(sc)
    if overrides:
        cfg = replace(cfg, **overrides)
    r = simulate(cfg)
    return {COLUMN_MAP[k]: v for k, v in r.items()}
