"""Build-time part of the packaging (metadata in pyproject.toml): the master's native stepper.

``iwip_fmu.native._cstep`` is ``src/iwip_fmu/native/cstep.c`` built as a CPython extension
(the wheel is a platform wheel) and loaded with ``ctypes.PyDLL`` by
:mod:`iwip_fmu.host.native`. It is optional: without a C compiler the install still
succeeds, the build prints why, and the master warns once at run time and uses the
generated Python step (same results, slower); ``stepper="native"`` then raises.
"""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "iwip_fmu.native._cstep",
            sources=["src/iwip_fmu/native/cstep.c"],
            depends=["src/iwip_fmu/native/cstep.h"],
            optional=True,
        )
    ]
)
