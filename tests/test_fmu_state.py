"""FMU state (issue 23 items 1-3, 5): get, set, serialize and deserialize in FMI 2.0 and 3.0.

Through fmpy's ``FMU2Slave``/``FMU3Slave`` (the third-party host): after ``SetFMUstate`` the
loop continues bit for bit as after the matching ``GetFMUstate`` (noise, delay, quantisation,
motor, anti-windup on), in the same instance, in a new one and in another process; every
refused buffer class gives ``fmi2Error``/``fmi3Error`` naming the reason and leaves the instance
usable; the calls are allowed in every state FMI allows them; memory stays bounded.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import struct
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import pytest
from fmi3_helpers import fmi3_fmus
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)
from fmpy.fmi3 import FMU3Slave

from iwip_fmu.export.builder import FMUS, SLAVE_DIR, build_fmu
from iwip_fmu.slave.state import LAYOUT, MAGIC, MAX_BYTES

pytestmark = pytest.mark.fmu

ERROR = 3
LOOP = ("IWIPPlant", "STWController", "DisturbanceObserver")
Y = ("theta1", "dtheta1", "theta2", "dtheta2", "tau_m", "i_m")
_UNZIPPED: dict[str, str] = {}

#: every non-ideal effect on: noise, delay, quantisation, motor (voltage and current limits)
PLANT = dict(
    noise_std=0.003,
    seed=11,
    delay_steps=3,
    encoder_cpr=4096,
    motor_kt=0.08,
    motor_R=0.6,
    motor_V_max=12.0,
    motor_I_max=4.0,
    b_visc=1e-4,
    theta1_0=0.08,
)
CONTROLLER = dict(use_observer=True, anti_windup=True, tau_max=0.5)


class Fmu:
    """One fmpy instance (FMI 2.0 or 3.0) with values by name and the log kept."""

    def __init__(self, path: Path, version: int, name: str = "s"):
        md = read_model_description(str(path))
        self.version = version
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.type = {v.name: v.type for v in md.modelVariables}
        self.msgs: list[tuple[int, str]] = []
        key = str(path)
        if key not in _UNZIPPED:
            _UNZIPPED[key] = extract(key)
        ident = md.coSimulation.modelIdentifier
        cls = FMU2Slave if version == 2 else FMU3Slave
        self.f = cls(
            guid=md.guid, unzipDirectory=_UNZIPPED[key], modelIdentifier=ident, instanceName=name
        )
        if version == 2:
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(self._log2)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self._cb = cb
            self.f.instantiate(callbacks=cb)
        else:
            self.f.instantiate(logMessage=self._log3)

    def _log2(self, env, instance, status, category, message):
        self.msgs.append((status, message.decode().replace("%%", "%")))

    def _log3(self, env, status, category, message):
        self.msgs.append((status, message.decode()))

    def set(self, **values) -> None:
        for name, v in values.items():
            t, vr = self.type[name], [self.vr[name]]
            if t in ("Real", "Float64"):
                (self.f.setReal if self.version == 2 else self.f.setFloat64)(vr, [float(v)])
            elif t in ("Integer", "Int32"):
                (self.f.setInteger if self.version == 2 else self.f.setInt32)(vr, [int(v)])
            else:
                self.f.setBoolean(vr, [bool(v)])

    def get(self, *names) -> list[float]:
        vrs = [self.vr[n] for n in names]
        return list(self.f.getReal(vrs) if self.version == 2 else self.f.getFloat64(vrs))

    def init(self, t0: float = 0.0) -> None:
        if self.version == 2:
            self.f.setupExperiment(startTime=t0)
            self.f.enterInitializationMode()
        else:
            self.f.enterInitializationMode(startTime=t0)
        self.f.exitInitializationMode()

    def step(self, t: float, h: float) -> None:
        self.f.doStep(t, h)

    def get_state(self):
        return self.f.getFMUstate() if self.version == 2 else self.f.getFMUState()

    def set_state(self, s) -> None:
        (self.f.setFMUstate if self.version == 2 else self.f.setFMUState)(s)

    def free_state(self, s) -> None:
        (self.f.freeFMUstate if self.version == 2 else self.f.freeFMUState)(s)

    def serialize(self, s) -> bytes:
        f = self.f
        return bytes(f.serializeFMUstate(s) if self.version == 2 else f.serializeFMUState(s))

    def deserialize(self, buf: bytes):
        f = self.f
        return f.deSerializeFMUstate(buf) if self.version == 2 else f.deserializeFMUState(buf)

    def fails(self, call, *needles) -> str:
        """``call()`` returns Error; the last logged error names every needle; returns it."""
        n = len(self.msgs)
        with pytest.raises(FMICallException) as e:
            call()
        assert e.value.status == ERROR
        errors = [m for s, m in self.msgs[n:] if s == ERROR]
        assert errors, f"no error logged by {call}"
        for needle in needles:
            assert needle in errors[-1], errors[-1]
        return errors[-1]

    def close(self) -> None:
        self.f.freeInstance()


@pytest.fixture(scope="module")
def fmus(built_fmus):
    return {2: dict(built_fmus), 3: fmi3_fmus()}


def _loop(fmus, version, tag="x"):
    p, c, o = (Fmu(fmus[version][n], version, f"{n}-{tag}") for n in LOOP)
    p.set(**PLANT)
    c.set(**CONTROLLER)
    for f in (p, c, o):
        f.init()
    return p, c, o


def _run(loop, t: float, n: int, h: float = 1e-3, push: float = 0.0) -> tuple[list, float]:
    """``n`` Gauss-Seidel steps plant -> observer -> controller; every output of every step."""
    p, c, o = loop
    rows = []
    for k in range(n):
        tau = c.get("tau")[0]
        p.set(tau=tau, d1=push if k % 50 < 5 else 0.0)
        p.step(t, h)
        y = p.get(*Y)
        o.set(theta1=y[0], dtheta1=y[1], dtheta2=y[3], tau=tau)
        o.step(t, h)
        d = o.get("d1_hat", "d2_hat")
        c.set(theta1=y[0], dtheta1=y[1], dtheta2=y[3], d1_hat=d[0], d2_hat=d[1], tau_m=y[4])
        c.step(t, h)
        t += h
        rows.append(y + d + c.get("tau", "sigma", "theta1d"))
    return rows, t


# --- declared ------------------------------------------------------------------------------


@pytest.mark.parametrize("version", (2, 3))
def test_the_model_descriptions_declare_the_state(fmus, version):
    keys = ("canGetAndSetFMUstate", "canSerializeFMUstate")
    if version == 3:
        keys = ("canGetAndSetFMUState", "canSerializeFMUState")
    for name, path in fmus[version].items():
        with zipfile.ZipFile(path) as zf:
            cs = ElementTree.fromstring(zf.read("modelDescription.xml")).find("CoSimulation")
        flags = tuple(cs.get(k) == "true" for k in keys)
        want = name != "HardwareGateway"
        assert flags == (want, want), name
    md = read_model_description(str(fmus[version]["HardwareGateway"]))
    assert "cannot save or restore its state" in md.description
    assert "physical system" in md.description


# --- round trips ---------------------------------------------------------------------------


@pytest.mark.parametrize("version", (2, 3))
def test_set_state_continues_bit_for_bit_whatever_happened_in_between(fmus, version):
    """Random save times, then steps, input changes and extra saves in between, then restore:
    the same rows, bit for bit (noise, delay, quantisation, motor, observer, anti-windup)."""
    rnd = random.Random(1000 + version)
    loop = _loop(fmus, version)
    t = 0.0
    for _ in range(3):
        rows, t = _run(loop, t, rnd.randrange(5, 120), push=0.4)
        states = [f.get_state() for f in loop]
        ahead, t_end = _run(loop, t, 60, push=0.3)
        # anything in between: other inputs, more steps, another saved state
        loop[0].set(tau=0.7, d1=-1.0, d2=0.2)
        loop[2].set(theta1=3.0, tau=-9.0)
        _run(loop, t_end, rnd.randrange(1, 40), push=-2.0)
        other = [f.get_state() for f in loop]
        for f, s in zip(loop, states):
            f.set_state(s)
        again, t_again = _run(loop, t, 60, push=0.3)
        assert again == ahead and t_again == t_end
        for f, s in zip(loop, states + other):
            f.free_state(s)
        t = t_end
    for f in loop:
        f.close()


@pytest.mark.parametrize("version", (2, 3))
def test_a_serialized_state_continues_in_a_new_instance(fmus, version):
    """Serialize -> a fresh instance (only instantiated) -> deserialize -> set: identical rows."""
    loop = _loop(fmus, version, "a")
    _, t = _run(loop, 0.0, 137, push=0.5)
    blobs = []
    for f in loop:
        s = f.get_state()
        blobs.append(f.serialize(s))
        f.free_state(s)
    ahead, _ = _run(loop, t, 80, push=0.5)
    fresh = tuple(Fmu(fmus[version][n], version, f"{n}-b") for n in LOOP)
    for f, blob in zip(fresh, blobs):
        s = f.deserialize(blob)
        f.set_state(s)
        f.free_state(s)
    again, _ = _run(fresh, t, 80, push=0.5)
    assert again == ahead
    for f in loop + fresh:
        f.close()


_CHILD = """
import json, sys
sys.path.insert(0, {tests!r})
from test_fmu_state import Fmu, _run, LOOP
paths, version, t, blobs = json.loads(open(sys.argv[1]).read())
loop = tuple(Fmu(paths[n], version, n + "-child") for n in LOOP)
for f, blob in zip(loop, blobs):
    s = f.deserialize(bytes.fromhex(blob))
    f.set_state(s)
rows, _ = _run(loop, t, 80, push=0.5)
print(json.dumps([[x.hex() for x in r] for r in rows]))
"""


@pytest.mark.parametrize("version", (2, 3))
def test_a_serialized_state_continues_in_another_process(fmus, version, tmp_path):
    loop = _loop(fmus, version, "p")
    _, t = _run(loop, 0.0, 91, push=0.5)
    blobs = [f.serialize(f.get_state()) for f in loop]
    ahead, _ = _run(loop, t, 80, push=0.5)
    job = tmp_path / "job.json"
    paths = {n: str(fmus[version][n]) for n in LOOP}
    job.write_text(json.dumps([paths, version, t, [b.hex() for b in blobs]]))
    script = tmp_path / "child.py"
    script.write_text(_CHILD.format(tests=str(Path(__file__).parent)))
    out = subprocess.run(
        [sys.executable, str(script), str(job)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    rows = json.loads(out.stdout.strip().splitlines()[-1])
    assert rows == [[x.hex() for x in r] for r in ahead]
    for f in loop:
        f.close()


# --- the state machine ---------------------------------------------------------------------


@pytest.mark.parametrize("version", (2, 3))
def test_get_and_set_state_in_every_state_fmi_allows(fmus, version):
    """Instantiated, Initialization Mode, Step Mode, Terminated, and after an error (restore a
    state saved before it, FMI 2.0 section 2.1.3): each saved state brings its mode back."""
    path = fmus[version]["IWIPPlant"]
    f = Fmu(path, version, "modes")
    f.set(theta1_0=0.2)
    s_inst = f.get_state()
    if version == 2:
        f.f.setupExperiment(startTime=0.0)
        f.f.enterInitializationMode()
    else:
        f.f.enterInitializationMode(startTime=0.0)
    s_init = f.get_state()
    f.f.exitInitializationMode()
    f.step(0.0, 1e-3)
    s_step = f.get_state()
    y_step = f.get(*Y)
    f.f.terminate()
    s_term = f.get_state()
    # back to step mode from Terminated: stepping works again, from the saved point
    f.set_state(s_step)
    assert f.get(*Y) == y_step
    f.step(1e-3, 1e-3)
    # an error (wrong communication point) puts the instance in the error state ...
    f.fails(lambda: f.step(5.0, 1e-3), "currentCommunicationPoint")
    f.fails(lambda: f.step(2e-3, 1e-3), "error state")
    # ... from which a saved state restores it (and Get works there too)
    f.free_state(f.get_state())
    f.set_state(s_step)
    f.step(1e-3, 1e-3)
    # Terminated again: setters refused, as in Terminated
    f.set_state(s_term)
    f.fails(lambda: f.set(tau=1.0), "after")
    # Instantiated again: a fixed parameter may be set, the initialisation runs again
    f.set_state(s_inst)
    f.set(theta1_0=0.3)
    f.set_state(s_init)  # Initialization Mode, theta1_0 = 0.2 again
    f.f.exitInitializationMode()
    f.step(0.0, 1e-3)
    assert f.get(*Y) == y_step
    for s in (s_inst, s_init, s_step, s_term):
        f.free_state(s)
    f.close()


@pytest.mark.parametrize("version", (2, 3))
def test_a_state_of_another_fmu_is_refused_by_set(fmus, version):
    p = Fmu(fmus[version]["IWIPPlant"], version, "p")
    c = Fmu(fmus[version]["STWController"], version, "c")
    mine = c.get_state()
    s = p.get_state()
    c.fails(lambda: c.set_state(s), "the state is of FMU 'IWIPPlant'")
    c.set_state(mine)  # the refused state changed nothing: its own state brings it back
    c.init()
    c.step(0.0, 1e-3)
    p.free_state(s)
    p.close()
    c.close()


@pytest.mark.parametrize("version", (2, 3))
def test_the_gateway_refuses_every_state_call(fmus, version):
    g = Fmu(fmus[version]["HardwareGateway"], version, "gw")
    g.fails(g.get_state, "canGetAndSetFMUstate is false", "physical system")
    p = Fmu(fmus[version]["IWIPPlant"], version, "p")
    blob = p.serialize(p.get_state())
    g.fails(lambda: g.deserialize(blob), "canGetAndSetFMUstate is false")
    p.close()
    g.close()


# --- refused buffers -----------------------------------------------------------------------


def _reseal(body: bytes, layout: int = LAYOUT) -> bytes:
    head = MAGIC + struct.pack("<HI", layout, len(body)) + body
    return head + hashlib.sha256(head).digest()


def _body(blob: bytes) -> dict:
    n = struct.unpack_from("<I", blob, len(MAGIC) + 2)[0]
    start = len(MAGIC) + 6
    return json.loads(blob[start : start + n])


def _edit(blob: bytes, change) -> bytes:
    doc = _body(blob)
    change(doc)
    return _reseal(json.dumps(doc).encode())


@pytest.fixture(scope="module")
def other_build(tmp_path_factory):
    """IWIPPlant built from a script that differs by one comment line: another build."""
    d = tmp_path_factory.mktemp("other_build")
    src = (SLAVE_DIR / FMUS["IWIPPlant"]).read_text() + "\n# another build\n"
    script = d / "iwip_plant.py"
    script.write_text(src)
    return build_fmu("IWIPPlant", script, d / "out")


def _cases(blob: bytes, controller_blob: bytes, fmi3_blob: bytes, other_blob: bytes) -> dict:
    return {
        "another FMU": (controller_blob, "the state is of FMU 'STWController'"),
        "another FMI version": (fmi3_blob, "the state is of an FMI"),
        "another build": (other_blob, "the state is from another build of IWIPPlant"),
        "another token": (
            _edit(blob, lambda d: d["identity"].update(token="{0}")),
            "instantiation token",
        ),
        "truncated": (blob[:-7], "truncated"),
        "truncated header": (blob[:20], "truncated"),
        "empty": (b"", "truncated"),
        "trailing bytes": (blob + b"\0", "after the end of the state"),
        "oversized": (blob + bytes(MAX_BYTES), "oversized"),
        "altered": (blob[:40] + bytes([blob[40] ^ 1]) + blob[41:], "altered"),
        "wrong magic": (b"X" + blob[1:], "not a serialized IWIP FMU state"),
        "layout": (_reseal(json.dumps(_body(blob)).encode(), LAYOUT + 1), "layout version"),
        "not JSON": (_reseal(b"{not json"), "not valid JSON"),
        "no state": (
            _reseal(json.dumps({"identity": _body(blob)["identity"]}).encode()),
            "no state",
        ),
        "bad value": (
            _edit(blob, lambda d: d["state"]["values"].__setitem__(0, "heavy")),
            "values[i1] must be a number",
        ),
        "missing value": (
            _edit(blob, lambda d: d["state"]["values"].pop()),
            "state field values must have",
        ),
        "bad mode": (_edit(blob, lambda d: d["state"].update(mode="flying")), "mode"),
        "delay line too long": (
            _edit(blob, lambda d: d["state"]["model"]["delay"].extend([[0.0] * 4] * 9)),
            "delay must have at most 4 items",
        ),
        "noise state": (
            _edit(blob, lambda d: d["state"]["model"]["rng"][1].__setitem__(3, -1)),
            "rng[1][3]",
        ),
    }


@pytest.mark.parametrize("version", (2, 3))
def test_every_refused_buffer_class_is_an_error_and_the_instance_steps_on(
    fmus, version, other_build
):
    p = Fmu(fmus[version]["IWIPPlant"], version, "victim")
    p.set(**PLANT)
    p.init()
    for k in range(20):
        p.step(k * 1e-3, 1e-3)
    s = p.get_state()
    blob = p.serialize(s)
    c = Fmu(fmus[version]["STWController"], version, "c")
    p3 = Fmu(fmus[5 - version]["IWIPPlant"], 5 - version, "other-version")
    if version == 2:
        ob = Fmu(other_build, 2, "other-build")
        other_blob = ob.serialize(ob.get_state())
        ob.close()
    else:  # the FMI 3.0 twin of another build: a build id of another core
        other_blob = _edit(blob, lambda d: d["identity"].update(build="iwip_fmu_core_0000000000"))
    cases = _cases(blob, c.serialize(c.get_state()), p3.serialize(p3.get_state()), other_blob)
    for what, (buf, needle) in cases.items():
        text = p.fails(lambda buf=buf: p.deserialize(buf), needle)
        assert ("fmi2DeSerializeFMUstate" if version == 2 else "fmi3DeserializeFMUState") in text
        ahead = p.get(*Y)
        p.step(20e-3, 1e-3)  # usable: the error did not change it, nor put it in the error state
        p.set_state(s)
        assert p.get(*Y) == ahead, what
    good = p.deserialize(blob)
    p.set_state(good)
    for f in (c, p3, p):
        f.close()


# --- memory --------------------------------------------------------------------------------


def _rss_kb() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


@pytest.mark.parametrize("version", (2, 3))
def test_memory_is_bounded_over_10000_get_free_cycles(fmus, version):
    p = Fmu(fmus[version]["IWIPPlant"], version, "mem")
    p.set(noise_std=0.01, delay_steps=100)
    p.init()
    for k in range(150):  # a full delay line: about 10 kB per state
        p.step(k * 1e-3, 1e-3)
    s = p.get_state()
    assert len(p.serialize(s)) > 8000
    p.free_state(s)
    for _ in range(1000):
        p.free_state(p.get_state())
    before = _rss_kb()
    for _ in range(10_000):
        s = p.get_state()
        p.free_state(s)
    for _ in range(300):
        mine = p.get_state()
        s = p.deserialize(p.serialize(mine))
        p.set_state(s)
        p.free_state(s)
        p.free_state(mine)
    grown = _rss_kb() - before
    assert grown < 4 * 1024, f"RSS grew {grown} kB over 10 000 get/free cycles"
    p.close()


def test_the_size_bound_holds_for_the_largest_state(fmus):
    """delay_steps at its maximum: the serialized state stays under MAX_BYTES (at most about
    1.03 MB: 10 001 x 4 floats of at most 24 characters, the 625 noise words, the variables)."""
    p = Fmu(fmus[2]["IWIPPlant"], 2, "big")
    p.set(delay_steps=10_000, noise_std=0.01)
    p.init()
    for k in range(10_001):
        p.step(k * 1e-3, 1e-3)
    s = p.get_state()
    blob = p.serialize(s)
    assert 300_000 < len(blob) < MAX_BYTES
    q = Fmu(fmus[2]["IWIPPlant"], 2, "big2")
    q.set_state(q.deserialize(blob))
    assert q.get(*Y) == p.get(*Y)
    p.close()
    q.close()


@pytest.mark.parametrize("version", (2, 3))
def test_after_reset_a_refusal_is_still_reported_by_the_call(fmus, version):
    """fmi2Reset makes a new Python instance: the state calls still report to it."""
    p = Fmu(fmus[version]["IWIPPlant"], version, "reset")
    p.set(**PLANT)
    p.init()
    p.step(0.0, 1e-3)
    s = p.get_state()
    blob = p.serialize(s)
    p.f.reset()
    p.fails(lambda: p.deserialize(blob[:-1]), "truncated")
    good = p.deserialize(blob)
    p.set_state(good)
    p.step(1e-3, 1e-3)
    for x in (s, good):
        p.free_state(x)
    p.close()
