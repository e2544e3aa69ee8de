"""``iwip-fmu sweep CAMPAIGN``: a robustness campaign on Dask."""
from ..studies.sweep import add_sweep_arguments as add_arguments, run_sweep as run  # noqa: F401
