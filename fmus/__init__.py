"""The pythonfmu slave scripts, one per FMU; ``iwip-fmu build`` reads them as package data."""
