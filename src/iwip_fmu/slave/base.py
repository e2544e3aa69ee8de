"""The slave base of this core's FMI version: what a slave script in ``fmus/`` derives from.

``AdapterSlave`` is :class:`iwip_fmu.slave.fmi2.AdapterSlave` (pythonfmu) or, in a core
vendored into an FMI 3.0 FMU (:mod:`iwip_fmu.slave.flavor`), :class:`iwip_fmu.slave.fmi3.AdapterSlave3`
(pythonfmu3), then also named ``Fmi3Slave`` (the text pythonfmu3 finds the slave class by).
``Call`` names the FMI calls in messages: ``self.fail(f"{self.call_name(Call.EXIT_INIT)}: ...")``.
"""

from ..fmi_names import Call
from .flavor import FMI_VERSION

if FMI_VERSION == 3:
    from .fmi3 import AdapterSlave3 as AdapterSlave
    from .fmi3 import Fmi3Slave
else:
    from .fmi2 import AdapterSlave

    Fmi3Slave = None

__all__ = ["AdapterSlave", "Call", "FMI_VERSION", "Fmi3Slave"]
