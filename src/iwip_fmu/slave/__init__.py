"""The FMU slave side: the pythonfmu adapter base class the slave scripts in ``fmus/`` build on."""
