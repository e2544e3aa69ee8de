"""The FMI version of the slave base (:mod:`iwip_fmu.slave.base`): 2 in the source tree.

:func:`iwip_fmu.export.builder.build_fmus` writes this file anew into the core it vendors
into each FMU (``FMI_VERSION = 3`` in an FMI 3.0 FMU), so a slave script picks its base from
the core it runs with (``CORE``) and needs no rewritten import.
"""

FMI_VERSION = 2
