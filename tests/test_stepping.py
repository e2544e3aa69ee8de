"""The step loops (orchestration.master.stepping, host.native): the generated Python step and
the native ``iwip_run`` on fake FMI functions, their agreement on the real FMUs, and what
happens when the native stepper is not built (said once, an error when asked for)."""

from __future__ import annotations

import ctypes
import subprocess
import sys
import textwrap
from dataclasses import replace

import numpy as np
import pytest
from master_helpers import short
from stepping_native import require_native

from iwip_fmu.host.fmi2 import Fmi2Instance
from iwip_fmu.host.loading import CosimError
from iwip_fmu.host.native import unit_array
from iwip_fmu.orchestration import Master
from iwip_fmu.orchestration.master.stepping import python_step, resolve_stepper

SR = ctypes.CFUNCTYPE(
    ctypes.c_int,
    ctypes.c_void_p,
    ctypes.POINTER(ctypes.c_uint),
    ctypes.c_size_t,
    ctypes.POINTER(ctypes.c_double),
)
DS = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)


def fail(u, call, t, status):
    u.failed = True
    raise CosimError(
        f"{u.name}: {u.name_of(call)} failed at t = {t:.3f} s: {u.last_log()} (status {status})"
    )


def check(u, t):
    bad = [
        f"{n} = {u.out_view[j]!r}"
        for j, n in enumerate(u.out_names)
        if not np.isfinite(u.out_view[j])
    ]
    if bad:
        raise CosimError(
            f"{u.name}: fmi2DoStep at t = {t:.3f} s returned a non-finite output: {', '.join(bad)}"
        )


def fake_unit(
    sig, calls, keep, name, gather, out_off, do_status=0, out_value=1.5, fail_at=None, native=False
):
    """An FMI 2.0 instance over fake FMI functions: records its calls, writes ``out_value`` to sig[out_off]."""
    u = Fmi2Instance(name)
    u.component, u.n_in, u.n_out = 1, len(gather), 1
    u.in_vr, u.in_buf = (ctypes.c_uint * 2)(0, 1), (ctypes.c_double * 2)()
    u.out_vr = (ctypes.c_uint * 1)(0)
    u.out_view = (ctypes.c_double * 1).from_buffer(sig, 8 * out_off)
    u.out_names, u.gather = ["y0"], tuple(enumerate(gather))

    def sr(c, vr, n, buf):
        calls.append((name, "set", buf[0]))
        return 0

    def ds(c, t, h, flag):
        calls.append((name, "step", round(t, 9)))
        return do_status if fail_at is None or round(t / h) == fail_at else 0

    def gr(c, vr, n, view):
        view[0] = out_value
        return 0

    u.setReal, u.doStep, u.getReal = (SR(sr), DS(ds), SR(gr)) if native else (sr, ds, gr)
    keep.extend([u.setReal, u.doStep, u.getReal])
    return u


@pytest.mark.core
def test_generated_step_order_status_and_finiteness():
    sig = (ctypes.c_double * 4)(0.0, 1.0, 2.0, 0.0)
    calls, keep = [], []
    a = fake_unit(sig, calls, keep, "a", [3], 1)  # a reads sig[3] (written by b), writes sig[1]
    b = fake_unit(sig, calls, keep, "b", [1], 3, out_value=7.0)  # b reads sig[1], writes sig[3]
    python_step([a, b], True, sig, 1e-3, fail, check)(0.0)
    assert calls == [
        ("a", "set", 0.0),
        ("a", "step", 0.0),
        ("b", "set", 1.5),
        ("b", "step", 0.0),
    ]  # Gauss-Seidel
    calls.clear()
    sig[1], sig[3] = 5.0, 6.0
    python_step([a, b], False, sig, 1e-3, fail, check)(0.001)
    assert calls == [
        ("a", "set", 6.0),
        ("a", "step", 0.001),
        ("b", "set", 5.0),
        ("b", "step", 0.001),
    ]  # Jacobi
    bad = fake_unit(sig, calls, keep, "ctrl", [1], 2, out_value=float("nan"))
    with pytest.raises(
        CosimError,
        match=r"^ctrl: fmi2DoStep at t = 0.012 s returned a non-finite output: y0 = nan$",
    ):
        python_step([bad], True, sig, 1e-3, fail, check)(0.012)
    failing = fake_unit(sig, calls, keep, "obs", [1], 2, do_status=3)
    failing.log.append((3, "obs: something broke\ntraceback..."))
    with pytest.raises(
        CosimError,
        match=r"^obs: fmi2DoStep failed at t = 12.345 s: obs: something broke \(status 3\)$",
    ):
        python_step([failing], True, sig, 1e-3, fail, check)(12.345)
    assert failing.failed and not failing.fatal


@pytest.mark.core
def test_native_step_order_status_and_finiteness():
    """iwip_run (C) on fake FMI functions (ctypes callbacks): order, failing status, non-finite output."""
    lib = require_native()
    sig = (ctypes.c_double * 4)(0.0, 1.0, 2.0, 0.0)
    data = np.zeros((5, 4))
    calls, keep = [], []

    def unit(*a, **kw):
        return fake_unit(sig, calls, keep, *a, native=True, **kw)

    def run(units, gs, k0, k1):
        arr, _k = unit_array(units)
        f = (ctypes.c_int * 3)()
        r = lib.iwip_run(
            arr, len(units), int(gs), ctypes.addressof(sig), 4, data.ctypes.data, k0, k1, 1e-3, f
        )
        return r, list(f)

    a, b = unit("a", [3], 1), unit("b", [1], 3, out_value=7.0)
    assert run([a, b], True, 0, 1) == (1, [0, 0, 0])
    assert calls == [
        ("a", "set", 0.0),
        ("a", "step", 0.0),
        ("b", "set", 1.5),
        ("b", "step", 0.0),
    ]  # Gauss-Seidel
    assert list(data[0]) == [0.0, 1.0, 2.0, 0.0]  # row k recorded before the step
    calls.clear()
    sig[1], sig[3] = 5.0, 6.0
    assert run([a, b], False, 1, 2)[0] == 2
    assert calls == [
        ("a", "set", 6.0),
        ("a", "step", 0.001),
        ("b", "set", 5.0),
        ("b", "step", 0.001),
    ]  # Jacobi
    assert data[1, 0] == 1e-3 and list(sig) == [1e-3, 1.5, 2.0, 7.0]
    assert run([unit("c", [1], 2, out_value=float("nan"))], True, 2, 5) == (
        2,
        [0, 3, 0],
    )  # non-finite at k = 2
    assert run([unit("d", [1], 2, do_status=3, fail_at=3)], True, 2, 5) == (
        3,
        [0, 1, 3],
    )  # doStep Error at k = 3
    assert run([unit("e", [1], 2, do_status=1)], True, 0, 5)[0] == 5  # Warning is not a failure


@pytest.mark.core
def test_resolve_stepper():
    assert resolve_stepper("python") == ("python", None)
    with pytest.raises(ValueError, match=r"stepper must be one of auto, native, python; got 'c'"):
        resolve_stepper("c")
    require_native()
    assert resolve_stepper("auto")[0] == resolve_stepper("native")[0] == "native"


@pytest.mark.integration
def test_native_and_python_loops_agree(fmu_dir, tmp_path):
    """The native step loop (C) and the generated Python step give the same bits, both schemes."""
    require_native()
    master = Master(fmu_dir=fmu_dir)
    for scheme in ("gauss-seidel", "jacobi"):
        sc = replace(short("paper_dostw", stop=1.0), scheme=scheme)
        a = master.run(sc, out_dir=tmp_path / "c", figure=False, stepper="native")
        b = master.run(sc, out_dir=tmp_path / "py", figure=False, stepper="python")
        assert (a.stepper, b.stepper) == ("native", "python")
        for c in a.results:
            np.testing.assert_array_equal(a.results[c], b.results[c], err_msg=f"{scheme} {c}")
        assert (tmp_path / "c" / "results.csv").read_bytes() == (
            tmp_path / "py" / "results.csv"
        ).read_bytes()


@pytest.mark.integration
def test_without_the_extension_auto_warns_once_and_native_raises(fmu_dir, tmp_path):
    """The extension hidden from the import system: stepper="auto" says why once and runs the
    Python step (recorded in metrics.json); stepper="native" is a clear error."""
    script = textwrap.dedent(f"""
        import sys, warnings, json
        class Hide:
            def find_spec(self, name, path=None, target=None):
                if name == "iwip_fmu.native._cstep":
                    raise ImportError("hidden by the test")
        sys.meta_path.insert(0, Hide())
        from iwip_fmu.orchestration import Master, Scenario
        from iwip_fmu.orchestration.master import NativeUnavailable
        try:
            Master(fmu_dir={str(fmu_dir)!r}, stepper="native")
            print("NO ERROR")
        except NativeUnavailable as e:
            print("ERROR", e)
        m = Master(fmu_dir={str(fmu_dir)!r})
        sc = Scenario.from_dict({{"simulation": {{"stop_time": 0.05}}}}, source="s")
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            r1 = m.run(sc, out_dir={str(tmp_path / "o")!r}, figure=False)
            r2 = m.run(sc, figure=False)
        print("WARNINGS", len(w), str(w[0].message) if w else "")
        print("STEPPERS", r1.stepper, r2.stepper, json.load(open({str(tmp_path / "o" / "metrics.json")!r}))["stepper"])
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = dict(line.split(" ", 1) for line in r.stdout.splitlines())
    assert lines["ERROR"].startswith(
        "stepper 'native' requested, but the native stepper is unavailable: "
        "the extension iwip_fmu.native._cstep is not built"
    )
    assert lines["WARNINGS"].startswith(
        "1 iwip-fmu: the native stepper is unavailable (the extension"
    )
    assert lines["STEPPERS"] == "python python python"
