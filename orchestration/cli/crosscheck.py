"""``iwip-fmu crosscheck``: the paper scenario in the master, ecos and libcosim."""
from ..studies.interop.crosscheck import add_crosscheck_arguments as add_arguments, run_crosscheck as run  # noqa: F401
