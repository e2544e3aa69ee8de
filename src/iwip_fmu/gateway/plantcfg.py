"""The plant configuration a HELLO carries, as a flat ``{name: value}`` dict of the plant FMU's names."""

from __future__ import annotations

from ..errors import ParameterError
from ..model.params import DEFAULT, PARAM_INFO
from ..model.plant import STATE_BOUND, PlantConfig
from ..model.variables import GATEWAY_PLANT_OPTIONS, X0_NAMES

#: plant options settable from the command line and from a HELLO (name -> type); from the
#: declaration table (``iwip_fmu.model.variables``)
PLANT_OPTIONS = GATEWAY_PLANT_OPTIONS


def plant_from_config(cfg: dict) -> tuple[PlantConfig, tuple[float, float, float, float]]:
    """Build a validated :class:`~iwip_fmu.model.plant.PlantConfig` and ``x0`` from a flat ``{name: value}`` dict.

    Missing names take the core defaults; raises :exc:`~iwip_fmu.errors.ParameterError` naming the parameter
    (the core's checks and bounds, and finite ``|x0| <= STATE_BOUND``).
    """
    params = DEFAULT.with_(**{k: float(cfg[k]) for k in PARAM_INFO if k in cfg})
    opts = {k: t(cfg[k]) for k, t in PLANT_OPTIONS.items() if k in cfg}
    pc = PlantConfig(params=params, **opts).validated()
    x0 = tuple(float(cfg.get(k, 0.0)) for k in X0_NAMES)
    for name, v in zip(X0_NAMES, x0):
        if not abs(v) <= STATE_BOUND:  # NaN too
            raise ParameterError(
                f"parameter '{name}' must be finite and within +-{STATE_BOUND:g}, got {v!r}"
            )
    return pc, x0  # type: ignore[return-value]


def config_dict(pc: PlantConfig = PlantConfig(), x0=(0.0, 0.0, 0.0, 0.0)) -> dict:
    """Inverse of :func:`plant_from_config`: the flat dict a HELLO carries."""
    d = pc.params.as_dict()
    d.update({k: getattr(pc, k) for k in PLANT_OPTIONS})
    d.update(dict(zip(X0_NAMES, x0)))
    return d


def complete_config(partial: dict) -> dict:
    """``partial`` on top of the core defaults (Table I, every option off, x0 = 0)."""
    d = config_dict()
    unknown = set(partial) - set(d)
    if unknown:
        raise KeyError(f"unknown plant configuration names: {sorted(unknown)}")
    d.update(partial)
    return d
