"""The former single module of the host side, kept as a re-export of its new homes so
callers can move one at a time (new code imports from these directly):

* :mod:`~iwip_fmu.host.loading` and :mod:`~iwip_fmu.host.libraries` -- one load/extract/cache/log path for FMI 2.0 and
  3.0 (:func:`~iwip_fmu.host.loading.load_fmu`);
* :mod:`~iwip_fmu.host.instance`, :mod:`~iwip_fmu.host.fmi2`, :mod:`~iwip_fmu.host.fmi3`, :mod:`~iwip_fmu.host.cosim` -- one instance API with an
  adapter per FMI version (``instantiate``);
* :mod:`~iwip_fmu.host.session` -- fmpy's high-level ``FMU2Slave`` opened and closed safely (:func:`~iwip_fmu.host.session.open_slave`).
"""

from __future__ import annotations

from iwip_fmu.fmi_names import call_name, setter_call

from .cosim import instantiate
from .fmi2 import set_args
from .instance import Instance, free_instance, reset_instance, terminate_instance
from .libraries import (
    LOGS,
    before_finalize,
    instance_freed,
    instance_opened,
    keep_loaded,
    shared_unzip_dir,
)
from .loading import (
    DISCARD,
    ERROR,
    FATAL,
    OK,
    PENDING,
    STATUS,
    STATUS_NAMES,
    WARNING,
    CosimError,
    FmuLoadError,
    Interface,
    LoadedFMU,
    VarInfo,
    interface_of_fmus,
    load_fmu,
)
from .session import FMICallException, Slave, close_slave, open_slave, opened

__all__ = [
    "Slave",
    "open_slave",
    "close_slave",
    "opened",
    "FMICallException",
    "STATUS",
    "shared_unzip_dir",
    "keep_loaded",
    "instance_opened",
    "instance_freed",
    "OK",
    "WARNING",
    "DISCARD",
    "ERROR",
    "FATAL",
    "PENDING",
    "STATUS_NAMES",
    "CosimError",
    "FmuLoadError",
    "VarInfo",
    "LoadedFMU",
    "load_fmu",
    "interface_of_fmus",
    "Instance",
    "instantiate",
    "reset_instance",
    "terminate_instance",
    "free_instance",
    "before_finalize",
    "setter_of",
    "set_args",
    "Interface",
    "LOGS",
]


def setter_of(vartype: str) -> str:
    """The FMI 2.0 function setting a variable of ``vartype`` (``"Real"`` -> ``"fmi2SetReal"``)."""
    return call_name(setter_call(vartype), 2)
