"""The pythonfmu slave scripts, one per FMU; ``iwip-fmu build`` reads them as package data."""

if __name__ != "iwip_fmu.fmus":  # the folder imported as a top-level package (cwd = repo root)
    raise ImportError(
        f"this is the package iwip_fmu.fmus, imported here as {__name__!r}: import iwip_fmu.fmus"
    )
