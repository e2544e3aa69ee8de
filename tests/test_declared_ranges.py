"""Declared ranges are the accepted ranges (issue 24 item 3), FMI 2.0 and 3.0.

For every parameter with a declared ``min``/``max`` (Reals, Integers and the integer-coded
enumerations ``reading``, ``tau_lag``, ``mode``), set before initialisation: the bound is
accepted (``fmi2ExitInitializationMode`` returns OK), the value just outside it
(``math.nextafter`` for Reals, one more or less for Integers) gives ``fmi2Error`` naming the
parameter. The table side: every declared ``min`` is the smallest value the model takes
(``iwip_fmu.model.params.FLOORS``, docs/model.md "Declared ranges").
"""

from __future__ import annotations

import math

import pytest
from fmi3_helpers import fmi3_fmus
from fmpy.fmi1 import FMICallException
from test_fmu_state import Fmu

from iwip_fmu.gateway.client import GatewayClient
from iwip_fmu.gateway.protocol import load_key, write_key
from iwip_fmu.model.params import FLOORS, IWIPParams, ParameterError
from iwip_fmu.model.variables import SPECS

pytestmark = pytest.mark.fmu

LOOP = ("IWIPPlant", "STWController", "DisturbanceObserver")
#: what HardwareGateway itself checks before the handshake (the plant's parameters go to
#: the bench, which checks them: docs/gateway-protocol.md)
GATEWAY_OWN = ("port", "mode", "step_timeout", "retries", "stale_after")


def _probes(spec):
    """``(name, value, accepted)`` for every declared bound of ``spec``'s parameters."""
    out = []
    for v in spec.variables:
        if v.causality != "parameter" or v.type not in ("Real", "Integer"):
            continue
        for bound, outward in ((v.min, -math.inf), (v.max, math.inf)):
            if bound is None:
                continue
            if v.type == "Real":
                outside = math.nextafter(float(bound), outward)
            else:
                outside = int(bound) + (1 if outward > 0 else -1)
            out += [(v.name, bound, True), (v.name, outside, False)]
    return out


@pytest.fixture(scope="module")
def fmus(built_fmus):
    return {2: dict(built_fmus), 3: fmi3_fmus()}


@pytest.mark.parametrize("version", (2, 3))
@pytest.mark.parametrize("name", LOOP)
def test_every_declared_bound_is_accepted_and_the_value_outside_refused(fmus, version, name):
    probes = _probes(SPECS[name])
    assert len(probes) >= 20
    wrong = []
    for k, (param, value, accepted) in enumerate(probes):
        f = Fmu(fmus[version][name], version, f"probe{k}")
        f.set(**{param: value})
        try:
            f.init()
            got = True
        except Exception:
            got = False
            errors = [m for s, m in f.msgs if s == 3]
            if not (errors and f"'{param}'" in errors[-1]):
                wrong.append((param, value, "error does not name it", errors[-1:]))
        if got and accepted:
            f.step(0.0, 1e-3)  # and it runs
        if got != accepted:
            wrong.append((param, value, "accepted" if got else "refused", f.msgs[-1:]))
        f.close()
    assert not wrong, wrong


@pytest.mark.parametrize("version", (2, 3))
def test_the_gateway_accepts_its_bounds_and_refuses_outside(fmus, version, tmp_path):
    """The gateway's own checks (its client's, before the handshake): a value outside a bound
    stops ``fmi2ExitInitializationMode`` naming it; the bound itself passes them (checked on the
    client the FMU builds, without a bench to shake hands with)."""
    key = write_key(tmp_path / "k.key")
    probes = [p for p in _probes(SPECS["HardwareGateway"]) if p[0] in GATEWAY_OWN]
    assert {p[0] for p in probes} == set(GATEWAY_OWN)
    defaults = {n: SPECS["HardwareGateway"].var(n).start for n in GATEWAY_OWN}
    wrong = []
    for k, (param, value, accepted) in enumerate(probes):
        if accepted:
            GatewayClient("127.0.0.1", key=load_key(key), **{**defaults, param: value})
            continue
        f = Fmu(fmus[version]["HardwareGateway"], version, f"gw{k}")
        f.f.setString([f.vr["key_file"]], [str(key)])
        f.set(**{param: value})
        with pytest.raises(FMICallException):
            f.init()
        text = next((m for s, m in reversed(f.msgs) if s == 3), "")
        if f"parameter '{param}'" not in text:
            wrong.append((param, value, text))
        f.close()
    assert not wrong, wrong


def test_every_floor_is_the_smallest_accepted_value():
    """The model side of the table: each floor accepted, the next double below refused; g = 0 ok."""
    for name, floor in FLOORS.items():
        IWIPParams().with_(**{name: floor}).validated()
        with pytest.raises(ParameterError, match=f"'{name}'"):
            IWIPParams().with_(**{name: math.nextafter(floor, -math.inf)}).validated()
    assert FLOORS["g"] == 0.0
    for spec in SPECS.values():
        for v in spec.variables:
            if v.name in FLOORS:
                assert v.min == FLOORS[v.name], (spec.name, v.name)
