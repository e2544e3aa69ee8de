"""Build helpers for the firmware tests (tests/test_firmware_*.py): run ``make -C firmware``.

Under ``CI=true`` a missing compiler or a failed build is a test failure; elsewhere a missing
``cc``/``make`` skips, a failed build still fails.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parents[1]
BUILD = FIRMWARE / "build"
BENCH = BUILD / "iwip-bench"
ASAN_BENCH = BUILD / "asan" / "iwip-bench"
PLANT_SO = BUILD / "libiwip_plant.so"


def make(*targets: str, timeout: float = 300.0) -> None:
    """``make -C firmware TARGETS``; fails (CI) or skips (no toolchain) with the compiler's output."""
    ci = os.environ.get("CI", "").lower() == "true"
    missing = [t for t in ("make", os.environ.get("CC", "cc")) if shutil.which(t) is None]
    if missing:
        msg = f"cannot build firmware/: {', '.join(missing)} not found"
        if ci:
            pytest.fail(msg)
        pytest.skip(msg)
    r = subprocess.run(
        ["make", "-C", str(FIRMWARE), *targets], capture_output=True, text=True, timeout=timeout
    )
    if r.returncode != 0:
        pytest.fail(
            f"make -C firmware {' '.join(targets)} failed (rc={r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        )


def c_bench_class(exe: Path = BENCH):
    """:func:`cbench.c_bench_class` (a ``BenchProcess`` running the C bench ``exe``)."""
    from cbench import c_bench_class as cls

    return cls(exe)


def rerun_with_c_bench(
    module, names, namespace: dict, exe: Path = BENCH, prefix: str = "test_c_"
) -> None:
    """Define ``prefix + name`` in ``namespace`` for every test ``name`` of ``module``: the same test, with the
    ``BenchProcess`` the module uses swapped for the C bench while it runs (marks and fixtures kept).

    The C bench is built first (``make -C firmware``); the swap is undone after each call.
    """
    import functools

    for name in names:
        fn = getattr(module, name)

        def make(fn=fn):
            @functools.wraps(fn)
            def wrapper(*a, **kw):
                make_bench(exe)
                orig = module.BenchProcess
                module.BenchProcess = cls = c_bench_class(exe)
                try:
                    result = fn(*a, **kw)
                finally:
                    module.BenchProcess = orig
                assert cls.started > 0, f"{fn.__name__} started no C bench"
                return result

            wrapper.__name__ = (
                prefix + name[len("test_") :] if name.startswith("test_") else prefix + name  # noqa: B023
            )
            return wrapper

        namespace[make().__name__] = make()


_built: set[str] = set()


def make_bench(exe: Path = BENCH) -> None:
    """Build ``exe`` once per test session (``build/iwip-bench`` or the sanitizer build ``build/asan/iwip-bench``)."""
    target = str(exe.relative_to(FIRMWARE))
    if target not in _built:
        make(target)
        _built.add(target)
