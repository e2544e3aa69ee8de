"""Build-time part of the packaging (metadata in pyproject.toml): the native parts.

* ``iwip_fmu.native._cstep`` is ``src/iwip_fmu/native/cstep.c`` built as a CPython extension
  (the wheel is a platform wheel) and loaded with ``ctypes.PyDLL`` by
  :mod:`iwip_fmu.host.native`. It is optional: without a C compiler the install still
  succeeds, the build prints why, and the master warns once at run time and uses the
  generated Python step (same results, slower); ``stepper="native"`` then raises.
* The FMUs' loaders (``iwip_fmu/native/prebuilt/loader{2,3}-{linux64.so,win64.dll}``, each
  with the hash of the sources it was built from) are compiled into the wheel by
  ``build_py``: the Linux one with the system C compiler (glibc 2.17 floor, see
  :mod:`iwip_fmu.export.loader`), the win64 one with ``x86_64-w64-mingw32-gcc``. So
  ``iwip-fmu build`` on the installed package needs no compiler. A loader this machine cannot
  build is named in the build output and left out (``iwip-fmu build`` then compiles it if it
  can, else says what the FMUs lack). An editable install builds none: the checkout's loaders
  are compiled from its sources when FMUs are built.
"""

import importlib.util
import sys
import types
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_py import build_py

SRC = Path(__file__).resolve().parent / "src" / "iwip_fmu"


def loader_module():
    """``iwip_fmu.export.loader`` from the source tree, without importing the package (stdlib only)."""
    for name, path in (("_iwip_src", SRC), ("_iwip_src.export", SRC / "export")):
        pkg = types.ModuleType(name)
        pkg.__path__ = [str(path)]
        sys.modules.setdefault(name, pkg)
    spec = importlib.util.spec_from_file_location(
        "_iwip_src.export.loader", SRC / "export" / "loader.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


class BuildPyWithLoaders(build_py):
    """``build_py`` that also compiles the FMUs' loaders into the build tree (not for editable installs)."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        out = Path(self.build_lib) / "iwip_fmu" / "native" / "prebuilt"
        for name, why in loader_module().build_prebuilt(out).items():
            print(
                f"iwip-fmu: loader {name} not prebuilt ({why}); `iwip-fmu build` compiles it if it can"
            )


setup(
    cmdclass={"build_py": BuildPyWithLoaders},
    ext_modules=[
        Extension(
            "iwip_fmu.native._cstep",
            sources=["src/iwip_fmu/native/cstep.c"],
            depends=["src/iwip_fmu/native/cstep.h"],
            optional=True,
        )
    ],
)
