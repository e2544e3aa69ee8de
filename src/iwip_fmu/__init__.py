"""iwip-fmu: FMI co-simulation of the inertia wheel inverted pendulum under DO-based super-twisting control.

Layers, each importing only those before it: :mod:`iwip_fmu.model` (pure physics, stdlib
only); :mod:`iwip_fmu.slave` (pythonfmu slave side), :mod:`iwip_fmu.gateway` (bench protocol)
and :mod:`iwip_fmu.host` (fmpy host side); :mod:`iwip_fmu.export`; then
:mod:`iwip_fmu.orchestration` (SSP, scenarios, master), its ``studies`` and its ``cli``.
"""

__version__ = "0.1.0"
