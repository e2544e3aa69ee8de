"""The master's entry points to the host side, one for both FMI versions.

:func:`~iwip_fmu.host.loading.load_fmu` reads, extracts and loads an FMI 2.0 or 3.0 FMU (:mod:`~iwip_fmu.host.loading`);
:func:`instantiate` picks the adapter of its version (:mod:`~iwip_fmu.host.fmi2`, :mod:`~iwip_fmu.host.fmi3`), whose
instances share one API (:class:`iwip_fmu.host.instance.Instance`):
``setup``/``enter_init``/``exit_init``/``set_reals``/``get_reals``/``do_step``/``set_value``/
``terminate``/``reset``/``free`` and ``name_of(call)`` for messages.
"""

from __future__ import annotations

from . import fmi2, fmi3
from .instance import Instance, free_instance, reset_instance, terminate_instance
from .libraries import before_finalize
from .loading import (
    FATAL,
    OK,
    WARNING,
    CosimError,
    FmuLoadError,
    Interface,
    LoadedFMU,
    VarInfo,
    interface_of_fmus,
    load_fmu,
)

__all__ = [
    "ADAPTERS",
    "instantiate",
    "load_fmu",
    "interface_of_fmus",
    "Instance",
    "LoadedFMU",
    "VarInfo",
    "Interface",
    "CosimError",
    "FmuLoadError",
    "OK",
    "WARNING",
    "FATAL",
    "reset_instance",
    "terminate_instance",
    "free_instance",
    "before_finalize",
]

#: ``{FMI major version: the adapter module's instantiate(loaded FMU, name)}``
ADAPTERS = {2: fmi2.instantiate, 3: fmi3.instantiate}


def instantiate(f: LoadedFMU, name: str) -> Instance:
    """Instantiate the loaded FMU ``f`` as ``name`` with the adapter of its FMI version.

    Raises :exc:`~iwip_fmu.host.loading.CosimError` naming the instance, the file and the FMU's last log message.
    """
    return ADAPTERS[f.fmi_major](f, name)
