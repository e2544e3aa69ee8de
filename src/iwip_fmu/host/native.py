"""ctypes binding of the master's native stepper (``iwip_fmu/native/cstep.c``).

The C file is built at install time as the extension ``iwip_fmu.native._cstep``
(``setup.py``; optional, so an install without a C compiler still succeeds) and loaded here
with ``ctypes.PyDLL``: the GIL stays held across the FMI calls, so the pythonfmu FMUs'
``PyGILState_Ensure`` is cheap. Nothing is compiled or written at run time.

:func:`library` returns the loaded library or raises :exc:`NativeUnavailable` saying why
(not built, not loadable, or its formatter disagrees with ``repr``); the answer is cached
for the process. Functions: ``iwip_run`` (steps ``k0..k1-1`` of the loop over an array of
:class:`Unit`) and ``iwip_format`` (rows as CSV lines of ``repr`` floats, see
:func:`format_rows`).
"""

from __future__ import annotations

import ctypes
import importlib.util
import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from iwip_fmu.errors import IwipError

__all__ = [
    "NativeUnavailable",
    "Unit",
    "library",
    "unavailable_reason",
    "unit_array",
    "format_rows",
    "EXTENSION",
]

#: The extension module holding the compiled ``cstep.c``.
EXTENSION = "iwip_fmu.native._cstep"


class NativeUnavailable(IwipError):
    """The native stepper cannot be used here; the message says why."""


class Unit(ctypes.Structure):
    """One FMU as ``iwip_run`` sees it (``iwip_unit_t`` of ``cstep.h``)."""

    _fields_ = [
        ("c", ctypes.c_void_p),
        ("sr", ctypes.c_void_p),
        ("ds", ctypes.c_void_p),
        ("gr", ctypes.c_void_p),
        ("in_vr", ctypes.c_void_p),
        ("n_in", ctypes.c_long),
        ("in_buf", ctypes.c_void_p),
        ("gather", ctypes.c_void_p),
        ("out_vr", ctypes.c_void_p),
        ("n_out", ctypes.c_long),
        ("out", ctypes.c_void_p),
        ("fmi3", ctypes.c_int),
    ]


#: ``IWIP_CSTEP_ABI`` of ``cstep.h`` this binding matches (the layout of :class:`Unit`)
ABI = 2


_lock = threading.Lock()
_state: dict[str, Any] = {}  # "lib" or "reason", once tried


def _load() -> ctypes.PyDLL:
    try:
        spec = importlib.util.find_spec(EXTENSION)
    except ImportError:
        spec = None
    if spec is None or not spec.origin:
        raise NativeUnavailable(
            f"the extension {EXTENSION} is not built (install iwip-fmu with a C compiler "
            "present: pip install ., or pip install -e . in a checkout)"
        )
    try:
        lib = ctypes.PyDLL(spec.origin)
    except OSError as e:
        raise NativeUnavailable(f"{spec.origin}: cannot load: {e}") from None
    abi = getattr(lib, "iwip_abi", None)
    if abi is None or abi() != ABI:
        raise NativeUnavailable(
            f"{spec.origin}: built from an older cstep.c (ABI {abi() if abi else 1}, "
            f"want {ABI}); reinstall (pip install -e .)"
        )
    lib.iwip_run.restype = ctypes.c_long
    lib.iwip_run.argtypes = [
        ctypes.POINTER(Unit),
        ctypes.c_int,
        ctypes.c_int,
        ctypes.c_void_p,
        ctypes.c_long,
        ctypes.c_void_p,
        ctypes.c_long,
        ctypes.c_long,
        ctypes.c_double,
        ctypes.POINTER(ctypes.c_int),
    ]
    lib.iwip_format.restype = ctypes.c_long
    lib.iwip_format.argtypes = [
        ctypes.c_void_p,
        ctypes.c_long,
        ctypes.c_long,
        ctypes.c_long,
        ctypes.c_char_p,
        ctypes.c_long,
    ]
    probe = np.array(
        [
            [
                0.0,
                -0.0,
                0.1,
                1e300,
                5e-324,
                -1.2345678901234567e-308,
                float("inf"),
                float("nan"),
                1e16,
                123456789.125,
                2.5e-5,
                1.0 / 3.0,
            ]
        ]
    )
    buf = ctypes.create_string_buffer(probe.size * 32)
    m = lib.iwip_format(probe.ctypes.data, 0, 1, probe.shape[1], buf, len(buf))
    want = ",".join(repr(float(x)) for x in probe[0]) + "\n"
    if m < 0 or buf.raw[:m].decode() != want:
        raise NativeUnavailable(
            f"{spec.origin}: its CSV formatter disagrees with repr() (a stale build?)"
        )
    return lib


def library() -> ctypes.PyDLL:
    """The loaded native stepper; raises :exc:`NativeUnavailable` (the same answer every call)."""
    lib = _state.get("lib")
    if lib is not None:
        return lib
    if "reason" not in _state:
        with _lock:
            if "lib" not in _state and "reason" not in _state:
                try:
                    _state["lib"] = _load()
                except NativeUnavailable as e:
                    _state["reason"] = str(e)
    if "lib" in _state:
        return _state["lib"]
    raise NativeUnavailable(_state["reason"])


def unavailable_reason() -> str | None:
    """Why the native stepper cannot be used, or None if it can."""
    try:
        library()
    except NativeUnavailable as e:
        return str(e)
    return None


def unit_array(insts: Sequence[Any]) -> tuple[ctypes.Array, list]:
    """A :class:`Unit` array for ``insts`` and the objects it points into (keep them alive).

    Each item needs ``component``, ``setReal``/``doStep``/``getReal`` (ctypes functions),
    ``in_vr``, ``n_in``, ``in_buf``, ``gather`` (``((j, signal index), ...)``), ``out_vr``,
    ``n_out`` and ``out_view`` (ctypes arrays), as :class:`iwip_fmu.host.instance.Instance` after
    the master's run has prepared it.
    """
    arr = (Unit * len(insts))()
    keep = []
    for u, inst in zip(arr, insts):
        gather = (ctypes.c_long * max(1, inst.n_in))(*[si for _, si in inst.gather])
        keep.append(gather)
        u.c = inst.component
        u.sr = ctypes.cast(inst.setReal, ctypes.c_void_p).value
        u.ds = ctypes.cast(inst.doStep, ctypes.c_void_p).value
        u.gr = ctypes.cast(inst.getReal, ctypes.c_void_p).value
        u.in_vr, u.n_in, u.in_buf = (
            ctypes.addressof(inst.in_vr),
            inst.n_in,
            ctypes.addressof(inst.in_buf),
        )
        u.gather = ctypes.addressof(gather)
        u.out_vr, u.n_out, u.out = (
            ctypes.addressof(inst.out_vr),
            inst.n_out,
            ctypes.addressof(inst.out_view),
        )
        u.fmi3 = 1 if inst.fmi_major == 3 else 0
    return arr, keep


def format_rows(data: np.ndarray, a: int, b: int) -> str | None:
    """Rows ``a..b-1`` of the float64 C-contiguous ``data`` as CSV lines of ``repr`` floats,
    natively; None if the library is unavailable or ``data`` is not of that kind."""
    lib = _state.get("lib")
    if lib is None:
        try:
            lib = library()
        except NativeUnavailable:
            return None
    if b <= a or data.dtype != np.float64 or not data.flags.c_contiguous:
        return None
    ncol = data.shape[1]
    cap = (b - a) * ncol * 26 + 1
    buf = ctypes.create_string_buffer(cap)
    m = lib.iwip_format(data.ctypes.data, a, b, ncol, buf, cap)
    return buf.raw[:m].decode("ascii") if m >= 0 else None
