"""``iwip-fmu bench``: the virtual test bench over the gateway protocol."""
from iwip_fmu.gateway.bench import add_bench_arguments as add_arguments, run_bench as run  # noqa: F401
