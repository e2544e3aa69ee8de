"""Third-party FMI tools (ecos, libcosim, fmpy's container) running the project's FMUs."""
