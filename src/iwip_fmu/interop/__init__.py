"""Interoperability: native FMI hosts, third-party masters (ecos, libcosim), FMI Cross-Check files.

- :mod:`.native` makes the pythonfmu FMUs loadable in native hosts (no ``LD_PRELOAD``).
- :mod:`.tools` finds and runs ``ecos`` (ecospy) and libcosim (libcosimpy) on an SSP.
- :mod:`.crosscheck` runs the paper scenario in the fmpy master and in those tools and
  compares them (``iwip-fmu crosscheck``); :mod:`.fmi_xc` writes FMI Cross-Check files.
- :mod:`.container` packs the closed loop into one container FMU (``fmpy.container_fmu``).
"""
