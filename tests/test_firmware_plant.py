"""The C plant (firmware/src/plant.c) against the Python core, double for double.

The C library is loaded with ctypes (firmware/build/libiwip_plant.so, built by ``make -C
firmware``) and driven with the same commands as :class:`Plant`; every measurement and every
state component must be the same IEEE-754 double (compared as bit patterns, so that -0.0
and NaN payloads count too). This is what makes a lockstep run against the C bench
byte-identical to the plant FMU.
"""

from __future__ import annotations

import ctypes
import random
import struct
import sys
import zlib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "firmware" / "tests"))
import fwbuild  # noqa: E402

try:
    from iwip_fmu.model.params import DEFAULT, ParameterError
    from iwip_fmu.model.plant import Plant, PlantConfig
except ImportError:  # before the redesign moved them
    from iwip_fmu.params import DEFAULT, ParameterError
    from iwip_fmu.plant import Plant, PlantConfig

pytestmark = pytest.mark.core

try:
    from iwip_fmu.model.actuator import MOTOR_PRESETS

    MOTOR = {k: v.plant_options() for k, v in MOTOR_PRESETS.items()}
except ImportError:  # before issue 14
    MOTOR = {
        "gimbal-gm4108": {
            "motor_kt": 0.354,
            "motor_R": 11.1,
            "motor_V_max": 12.0,
            "motor_I_max": 0.415,
        },
        "neo550-vesc": {
            "motor_kt": 0.0104,
            "motor_R": 0.12,
            "motor_V_max": 12.0,
            "motor_I_max": 20.0,
        },
    }

F64 = (
    "i1",
    "i2",
    "l",
    "L",
    "m",
    "M",
    "g",
    "theta1_0",
    "dtheta1_0",
    "theta2_0",
    "dtheta2_0",
    "tau_max",
    "b_visc",
    "tau_coulomb",
    "noise_std",
)
U32 = ("substeps", "encoder_cpr", "seed", "delay_steps")
EXTRA = ("max_step", "motor_kt", "motor_R", "motor_V_max", "motor_I_max")  # not in a HELLO


@pytest.fixture(scope="module")
def lib():
    fwbuild.make("build/libiwip_plant.so")
    so = ctypes.CDLL(str(fwbuild.PLANT_SO))
    d4 = ctypes.c_double * 4
    so.ffi_plant_init.argtypes = [
        ctypes.c_double * 15,
        ctypes.c_uint32 * 4,
        ctypes.c_double * 5,
        ctypes.c_char_p,
        ctypes.c_int,
    ]
    so.ffi_plant_init.restype = ctypes.c_int
    so.ffi_plant_step.argtypes = [ctypes.c_double] * 4 + [d4]
    so.ffi_plant_step.restype = ctypes.c_int
    so.ffi_plant_state.argtypes = [d4]
    so.ffi_plant_state.restype = None
    so.ffi_mt_gauss.argtypes = [ctypes.c_int32, ctypes.c_int]
    so.ffi_mt_gauss.restype = ctypes.c_double
    return so


def bits(xs) -> tuple[int, ...]:
    return tuple(struct.unpack("<Q", struct.pack("<d", x))[0] for x in xs)


class CPlant:
    def __init__(self, lib, cfg: dict):
        self.lib = lib
        f = (ctypes.c_double * 15)(*(float(cfg.get(k, 0.0)) for k in F64))
        u = (ctypes.c_uint32 * 4)(*(int(cfg.get(k, 0)) & 0xFFFFFFFF for k in U32))  # seed: i32 bits
        x = (ctypes.c_double * 5)(*(float(cfg.get(k, 0.0)) for k in EXTRA))
        err = ctypes.create_string_buffer(200)
        self.rc = lib.ffi_plant_init(f, u, x, err, 200)
        self.err = err.value.decode()

    def step(self, tau, d1, d2, h):
        y = (ctypes.c_double * 4)()
        if self.lib.ffi_plant_step(tau, d1, d2, h, y) != 0:
            raise ValueError("refused")
        return tuple(y)

    @property
    def x(self):
        x = (ctypes.c_double * 4)()
        self.lib.ffi_plant_state(x)
        return tuple(x)


def full(cfg: dict) -> dict:
    d = DEFAULT.as_dict()
    d.update(
        {
            "substeps": 1,
            "encoder_cpr": 0,
            "seed": 0,
            "delay_steps": 0,
            "theta1_0": 0.0,
            "dtheta1_0": 0.0,
            "theta2_0": 0.0,
            "dtheta2_0": 0.0,
        }
    )
    d.update(cfg)
    return d


def py_plant(cfg: dict) -> Plant:
    params = DEFAULT.with_(**{k: cfg[k] for k in DEFAULT.as_dict()})
    pc = PlantConfig(
        params=params,
        **{
            k: cfg[k]
            for k in (
                "substeps",
                "tau_max",
                "b_visc",
                "tau_coulomb",
                "encoder_cpr",
                "noise_std",
                "seed",
                "delay_steps",
            )
            + EXTRA
            if k in cfg
        },
    )
    return Plant(
        pc, tuple(cfg.get(k, 0.0) for k in ("theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0"))
    )


CASES = {
    "ideal": {"theta1_0": 0.05},
    "friction": {"theta1_0": -0.2, "dtheta2_0": 3.0, "b_visc": 1e-4, "tau_coulomb": 2e-3},
    "coulomb_only_from_rest": {"tau_coulomb": 0.01},
    "saturation": {"theta1_0": 0.3, "tau_max": 0.2},
    "encoder": {"theta1_0": 0.1, "encoder_cpr": 4096},
    "noise_seed0": {"theta1_0": 0.05, "noise_std": 0.01},
    "noise_seed_max": {"theta1_0": 0.05, "noise_std": 0.5, "seed": 2**31 - 1},
    "noise_seed_negative": {"theta1_0": 0.05, "noise_std": 0.1, "seed": -1},
    "noise_seed_min": {"theta1_0": 0.05, "noise_std": 0.1, "seed": -(2**31)},
    "delay": {"theta1_0": 0.05, "delay_steps": 7},
    "substeps": {"theta1_0": 0.05, "substeps": 4},
    "everything": {
        "theta1_0": 0.5,
        "dtheta1_0": -1.0,
        "theta2_0": 3.0,
        "dtheta2_0": 40.0,
        "tau_max": 0.3,
        "b_visc": 2e-4,
        "tau_coulomb": 1e-3,
        "encoder_cpr": 2000,
        "noise_std": 0.02,
        "seed": 12345,
        "delay_steps": 3,
        "substeps": 3,
    },
    # issue 14: the current-controlled DC motor (presets of iwip_fmu.model.actuator), and max_step sub-stepping
    "motor_gimbal": {"theta1_0": 0.3, "dtheta2_0": 20.0, **MOTOR["gimbal-gm4108"]},
    "motor_neo550_friction": {
        "theta1_0": -0.2,
        "b_visc": 1e-4,
        "tau_coulomb": 1e-3,
        **MOTOR["neo550-vesc"],
    },
    "motor_current_limit_only": {"theta1_0": 0.1, "motor_kt": 0.05, "motor_I_max": 2.0},
    "motor_voltage_limit_only": {
        "theta1_0": 0.1,
        "dtheta2_0": 100.0,
        "motor_kt": 0.2,
        "motor_R": 1.5,
        "motor_V_max": 12.0,
    },
    "max_step": {"theta1_0": 0.05, "max_step": 3e-4, "substeps": 2},
    "other_params": {
        "i1": 0.05,
        "i2": 1e-3,
        "l": 0.1,
        "L": 0.08,
        "m": 1.5,
        "M": 0.4,
        "g": 9.81,
        "theta1_0": 1.0,
    },
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_c_plant_equals_python_plant_bit_for_bit(lib, name):
    cfg = full(CASES[name])
    py, c = py_plant(cfg), CPlant(lib, cfg)
    assert c.rc == 0, c.err
    rng = random.Random(zlib.crc32(name.encode()))
    for k in range(3000):
        tau = rng.uniform(-0.5, 0.5) if k % 97 else rng.choice([0.0, -0.0, 7.5, -7.5])
        d1 = 0.5 if 500 <= k < 550 else 0.0
        d2 = rng.uniform(-0.01, 0.01) if k % 5 == 0 else 0.0
        h = 1e-3 if k % 11 else rng.choice([1e-4, 2.5e-3, 1e-2])
        yp, yc = py.step(tau, d1, d2, h), c.step(tau, d1, d2, h)
        assert bits(yc) == bits(yp), f"{name}: measurement differs at step {k}: C {yc} Python {yp}"
        assert bits(c.x) == bits(py.x), f"{name}: state differs at step {k}: C {c.x} Python {py.x}"
    assert py.x != tuple(
        cfg[k] for k in ("theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0")
    )  # it did move


def test_gauss_stream_equals_python_random(lib):
    for seed in (0, 1, 42, 2**31 - 1, -1, -42, -(2**31)):
        r = random.Random(seed)
        for n in (1, 2, 3, 624, 1001):
            r.seed(seed)
            r.gauss_next = None
            z = [r.gauss(0.0, 1.0) for _ in range(n)][-1]
            assert bits([lib.ffi_mt_gauss(seed, n)]) == bits([z]), (seed, n)


@pytest.mark.parametrize(
    "bad,name",
    [
        ({"i1": -1.0}, "i1"),
        ({"g": float("nan")}, "g"),
        ({"M": 0.0}, "M"),
        ({"substeps": 0}, "substeps"),
        ({"tau_max": -0.1}, "tau_max"),
        ({"noise_std": float("inf")}, "noise_std"),
        ({"theta1_0": float("nan")}, "theta1_0"),
        ({"dtheta2_0": float("-inf")}, "dtheta2_0"),
        ({"max_step": 2.0}, "max_step"),
        ({"max_step": 1e-7}, "max_step"),
        ({"motor_kt": -1.0}, "motor_kt"),
        ({"motor_kt": 1001.0}, "motor_kt"),
        ({"motor_kt": 0.1, "motor_V_max": 12.0, "motor_R": 0.0}, "motor_R"),
        ({"motor_I_max": float("nan")}, "motor_I_max"),
    ],
)
def test_invalid_configuration_is_refused_naming_the_parameter(lib, bad, name):
    cfg = full(bad)
    c = CPlant(lib, cfg)
    assert c.rc == -1
    assert c.err.startswith(f"parameter '{name}' must be"), c.err
    with pytest.raises(ParameterError, match=f"'{name}'"):
        py_plant(cfg)


@pytest.mark.parametrize(
    "tau,d1,d2,h",
    [
        (1000.0, 0.0, 0.0, 1e-3),
        (-1000.0, 1000.0, -1000.0, 1.0),  # on the bounds: accepted
        (1000.5, 0.0, 0.0, 1e-3),
        (0.0, 1e3 + 1e-9, 0.0, 1e-3),
        (0.0, 0.0, -2e3, 1e-3),
        (float("nan"), 0.0, 0.0, 1e-3),
        (0.0, 0.0, 0.0, 0.0),
        (0.0, 0.0, 0.0, -1e-3),
        (0.0, 0.0, 0.0, 1.0 + 1e-12),
        (0.0, 0.0, 0.0, float("nan")),
        (0.0, float("inf"), 0.0, 1e-3),
    ],
)
@pytest.mark.parametrize("tau_max", [0.0, 2000.0, 0.5])
def test_step_bounds_equal_python(lib, tau, d1, d2, h, tau_max):
    """Per-step bounds (R45; the core refuses them too): the C plant refuses exactly what the Python core refuses."""
    cfg = full({"theta1_0": 0.05, "tau_max": tau_max})
    py, c = py_plant(cfg), CPlant(lib, cfg)
    try:
        yp = py.step(tau, d1, d2, h)
    except ParameterError:
        yp = None
    try:
        yc = c.step(tau, d1, d2, h)
    except ValueError:
        yc = None
    assert (yp is None) == (yc is None), (tau, d1, d2, h, tau_max, yp, yc)
    if yp is not None:
        assert bits(yc) == bits(yp)
    assert bits(c.x) == bits(py.x)  # a refused step leaves the state alone


def test_bounds_of_substeps_and_delay(lib):
    assert CPlant(lib, full({"substeps": 1000, "delay_steps": 10000})).rc == 0
    c = CPlant(lib, full({"substeps": 1001}))
    assert c.rc == -1 and "'substeps'" in c.err and "1001" in c.err
    c = CPlant(lib, full({"delay_steps": 10001}))
    assert c.rc == -1 and "'delay_steps'" in c.err and "10001" in c.err
    for name in ("theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0"):
        assert CPlant(lib, full({name: -1e6})).rc == 0
        c = CPlant(lib, full({name: 1.0000001e6}))
        assert c.rc == -1 and f"'{name}'" in c.err
        with pytest.raises(ParameterError, match=name):
            py_plant(full({name: 1.0000001e6}))
