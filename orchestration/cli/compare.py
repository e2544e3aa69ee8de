"""``iwip-fmu compare``: STW vs DO-STW, the paper's figures and claim verdicts."""
from ..studies.compare import add_compare_arguments as add_arguments, run_compare as run  # noqa: F401
