"""FMI 3.0 variants (issue 13): built from the same tables and slave scripts, valid, equal to FMI 2.0."""

from __future__ import annotations

import math
import random
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from fmi3_helpers import fmi3_fmus

from iwip_fmu.errors import BuildError
from iwip_fmu.export.builder import FLAVORS, FMUS, SLAVE_DIR
from iwip_fmu.export.fmi3 import (
    fmi_version,
    is_native_loadable,
    needs_libpython,
    pythonfmu3_dir,
)
from iwip_fmu.model.variables import SPECS

pytestmark = pytest.mark.fmu

FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


@pytest.fixture(scope="module")
def fmus3():
    return fmi3_fmus()


def _md(path):
    with zipfile.ZipFile(path) as zf:
        return ElementTree.fromstring(zf.read("modelDescription.xml"))


def test_every_fmu_validates_with_zero_problems(fmus3):
    from fmpy.validation import validate_fmu

    assert set(fmus3) == set(FMUS)
    for name, path in fmus3.items():
        assert path.name == f"{name}.fmu"
        assert fmi_version(path) == "3.0"
        assert validate_fmu(str(path)) == [], name


def test_model_description_is_the_table(fmus3, built_fmus):
    from fmpy import read_model_description

    for name, path in fmus3.items():
        spec = SPECS[name]
        root = _md(path)
        cs = root.find("CoSimulation")
        assert cs.get("canHandleVariableCommunicationStepSize") == "true"
        assert cs.get("needsExecutionTool") == "false"
        de = root.find("DefaultExperiment")
        assert (
            float(de.get("stepSize")) == spec.step and float(de.get("stopTime")) == spec.stop_time
        )
        nodes = list(root.find("ModelVariables"))
        table = {v.name: v for v in spec.variables}
        # the table's variables (same value references as FMI 2.0) + the independent variable time
        md2 = read_model_description(str(built_fmus[name]))
        vr2 = {v.name: v.valueReference for v in md2.modelVariables}
        assert [n.get("name") for n in nodes] == list(table) + ["time"]
        for n in nodes[:-1]:
            v = table[n.get("name")]
            assert n.tag == FMI3_TYPE[v.type]
            assert int(n.get("valueReference")) == vr2[v.name]
            assert n.get("causality") == v.causality and n.get("variability") == v.variability
            if v.type == "Real":
                assert n.get("unit") == (v.unit or None)
            for key in ("min", "max"):
                b = getattr(v, key)
                assert (n.get(key) is None) == (b is None or v.type not in ("Real", "Integer")), (
                    v.name,
                    key,
                )
            if v.start is None:
                assert n.get("start") is None and n.get("initial") == "calculated"
            elif v.type == "Real":
                assert float(n.get("start")) == v.start
            elif v.type == "Integer":
                assert int(n.get("start")) == v.start
            elif v.type == "Boolean":
                assert n.get("start") == ("true" if v.start else "false")
            else:
                assert n.find("Start").get("value") == v.start
        t = nodes[-1]
        assert (t.tag, t.get("causality"), t.get("variability")) == (
            "Float64",
            "independent",
            "continuous",
        )
        units = {u.get("name") for u in root.find("UnitDefinitions")}
        assert set(spec.units()) <= units
        ms = root.find("ModelStructure")
        outs = [int(u.get("valueReference")) for u in ms.findall("Output")]
        assert outs == [vr2[o] for o in spec.names("output")]
        for u in ms.findall("Output"):
            name_ = nodes[int(u.get("valueReference"))].get("name")
            deps = u.get("dependencies")
            want = sorted(vr2[d] for d in spec.output_dependencies.get(name_, ()))
            assert (deps.split() if deps else []) == [str(d) for d in want]


def _run(path, dt, n, starts):
    from fmpy import simulate_fmu

    return simulate_fmu(
        str(path), stop_time=n * dt, step_size=dt, output_interval=dt, start_values=starts
    )


@pytest.mark.parametrize("name", ["IWIPPlant", "STWController", "DisturbanceObserver"])
def test_fmi3_run_equals_fmi2_bit_for_bit(fmus3, built_fmus, name):
    starts = {"theta1_0": 0.1, "dtheta2_0": 3.0} if name == "IWIPPlant" else {}
    for dt in (1e-3, 0.0037):  # the nominal step and another one (any step)
        r2 = _run(built_fmus[name], dt, 200, starts)
        r3 = _run(fmus3[name], dt, 200, starts)
        assert r2.dtype.names == r3.dtype.names
        for k in r2.dtype.names:
            assert np.array_equal(r2[k], r3[k]), (name, dt, k)
    if name == "IWIPPlant":
        assert not np.all(r3["theta1"] == r3["theta1"][0])  # the run did move


def test_any_step_sequence_equals_fmi2(fmus3, built_fmus):
    """Random positive steps through FMU3Slave and FMU2Slave give the same plant outputs."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    from fmpy.fmi3 import FMU3Slave

    rng = random.Random(13)
    steps = [rng.uniform(1e-4, 5e-3) for _ in range(60)]
    out = {}
    for ver, path, cls in (
        ("2", built_fmus["IWIPPlant"], FMU2Slave),
        ("3", fmus3["IWIPPlant"], FMU3Slave),
    ):
        md = read_model_description(str(path))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        f = cls(
            guid=md.guid,
            unzipDirectory=extract(str(path)),
            modelIdentifier="IWIPPlant",
            instanceName="p",
        )
        f.instantiate()
        if ver == "2":
            f.setupExperiment(startTime=0.0)
            f.enterInitializationMode()
            f.setReal([vr["theta1_0"]], [0.05])
            f.exitInitializationMode()
            get, set_ = f.getReal, f.setReal
        else:
            f.enterInitializationMode(startTime=0.0)
            f.setFloat64([vr["theta1_0"]], [0.05])
            f.exitInitializationMode()
            get, set_ = f.getFloat64, f.setFloat64
        t, ys = 0.0, []
        for k, h in enumerate(steps):
            set_([vr["tau"]], [0.01 * math.sin(k)])
            f.doStep(t, h)
            t += h
            ys.append(get([vr[n] for n in ("theta1", "dtheta1", "theta2", "dtheta2")]))
        if ver == "3":
            assert get([vr["time"]]) == [t]
        f.terminate()
        f.freeInstance()
        out[ver] = ys
    assert out["2"] == out["3"]


def test_the_binary_needs_the_loader_and_has_it(fmus3):
    real = pythonfmu3_dir() / "resources" / "binaries" / "x86_64-linux" / "libpythonfmu-export.so"
    assert needs_libpython(real)  # why the loader: pythonfmu3's .so does not link libpython
    for path in fmus3.values():
        assert is_native_loadable(path)
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
        ident = path.stem
        assert {
            f"binaries/x86_64-linux/{ident}.so",
            f"binaries/x86_64-linux/{ident}_pythonfmu.so",
        } <= names


@pytest.mark.parametrize("script", sorted({str(p) for p in FMUS.values()}))
def test_the_one_rewrite_of_a_script_is_checked(script):
    """FMI 3.0 changes one line of a script (the base class text pythonfmu3 looks for);
    FMI 2.0 none; the import of the base is the same in both (slave/flavor.py picks it)."""
    src = (SLAVE_DIR / script).read_text()
    assert FLAVORS[2].script(src) == src
    out = FLAVORS[3].script(src)
    assert "(_slave.Fmi3Slave):" in out and 'import_module(CORE + ".slave.base")' in out
    diff = [(a, b) for a, b in zip(src.splitlines(), out.splitlines()) if a != b]
    assert len(diff) == 1 and len(src.splitlines()) == len(out.splitlines())
    with pytest.raises(BuildError, match="exactly one"):
        FLAVORS[3].script(src.replace("(_slave.AdapterSlave)", "(Base)"))


def test_the_slave_code_spells_no_fmi_call_name():
    """Messages are built from the call table (iwip_fmu.fmi_names), never by regex: no quoted
    fmi2.../fmi3... call name in the slave scripts nor in the shared slave core."""
    import re

    from iwip_fmu.export.builder import CORE_DIR

    files = [SLAVE_DIR / p for p in {str(p) for p in FMUS.values()}]
    files.append(CORE_DIR / "slave" / "common.py")
    for f in files:
        code = [ln for ln in f.read_text().splitlines() if not ln.lstrip().startswith("#")]
        hits = [ln for ln in code if re.search(r"[\"'{]fmi[23][A-Z]", ln)]
        assert not hits, f"{f.name}: {hits}"


def test_docs_tables_are_generated_from_the_tables():
    from pathlib import Path

    from iwip_fmu.export.fmi3 import DOC_BEGIN, DOC_END, io_tables

    text = (Path(__file__).resolve().parents[1] / "docs" / "fmi3.md").read_text()
    part = text.split(DOC_BEGIN, 1)[1].split(DOC_END, 1)[0]
    assert part.strip() == io_tables().strip()
    assert "| 0 | `i1` | parameter | Real | Float64 |" in io_tables()


def test_the_slave_base_follows_the_vendored_flavor(fmus3, built_fmus):
    """The source tree's core is FMI 2.0 (``slave/base.py`` picks pythonfmu's base); the build
    writes ``FMI_VERSION = 3`` into the core it vendors into an FMI 3.0 FMU, 2 into an FMI 2.0 one."""
    from iwip_fmu.slave import base, flavor, fmi2

    assert flavor.FMI_VERSION == 2 and base.AdapterSlave is fmi2.AdapterSlave
    assert base.Fmi3Slave is None
    for path, version in ((fmus3["IWIPPlant"], 3), (built_fmus["IWIPPlant"], 2)):
        with zipfile.ZipFile(path) as zf:
            (name,) = [n for n in zf.namelist() if n.endswith("/slave/flavor.py")]
            assert f"FMI_VERSION = {version}" in zf.read(name).decode()
