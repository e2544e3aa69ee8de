"""Build-time tooling: building, vendoring and validating the FMUs, and their native loader."""
