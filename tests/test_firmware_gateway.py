"""The gateway tests of the Python bench, run again against the C bench (firmware/build/iwip-bench).

Each ``test_c_*`` below is a test of ``tests/test_gateway_bench.py``, ``tests/test_gateway_master.py``
or ``tests/test_gateway_hardening.py`` that starts a bench subprocess, unchanged, with that module's
``BenchProcess`` swapped for one that starts the C bench (same flags, same ready line, same exit
counts; ``firmware/tests/fwbuild.py``): lockstep exactness against the core plant, the closed loop
through the HardwareGateway FMU, drops and latency, the hostile relay, a killed bench, a bench that
stops answering, the wrong key, the clamp and a refused configuration, the 10 000-datagram flood,
real time with the watchdog, SIGINT, the paper scenario through the master, a bench dying
mid-scenario, the review's H1 triggers against a real process, heartbeats with drops.
The in-process tests of the hardening module drive the Python ``Bench`` class directly and have no C
counterpart here; their rules are covered by the C unit tests (``make -C firmware check``).

Plus the shipped HIL scenario, full length, against the C bench: its results.csv is byte-identical
to the plant-FMU run.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "tests"))
import fwbuild  # noqa: E402
import test_gateway_bench as gb  # noqa: E402
import test_gateway_hardening as gh  # noqa: E402
import test_gateway_master as gm  # noqa: E402
from test_gateway_bench import gateway_fmu, key_file, wrong_key_file  # noqa: E402,F401  (fixtures)
from test_gateway_master import loop_dir  # noqa: E402,F401  (fixture)

pytestmark = [pytest.mark.network, pytest.mark.integration]

GATEWAY_BENCH_TESTS = [
    "test_lockstep_client_equals_core_plant",
    "test_fmu_closed_loop_equals_reference",
    "test_drops_and_latency_still_exact",
    "test_hostile_relay_lockstep_still_exact",
    "test_bench_killed_mid_run_fails_within_timeout",
    "test_stop_answering_gives_timeout_naming_seq_and_time",
    "test_wrong_key_actuates_nothing",
    "test_wrong_key_message_from_fmu",
    "test_torque_clamp_and_config_refusal",
    "test_flood_of_bad_datagrams_is_counted_and_harmless",
    "test_realtime_mode_pacing_watchdog_and_age",
    "test_sigint_logs_counts",
]
GATEWAY_MASTER_TESTS = [
    "test_paper_scenario_gateway_equals_plant_fmu",
    "test_bench_dying_mid_scenario_stops_master_with_partial_results",
    "test_shipped_hil_scenario_runs_against_a_bench",
]
HARDENING_PROCESS_TESTS = [
    "test_h1_real_bench_process_survives_every_trigger",
    "test_m2_client_heartbeats_between_steps_with_drops",
]

fwbuild.rerun_with_c_bench(gb, GATEWAY_BENCH_TESTS, globals())
fwbuild.rerun_with_c_bench(gm, GATEWAY_MASTER_TESTS, globals())
fwbuild.rerun_with_c_bench(gh, HARDENING_PROCESS_TESTS, globals())
# the flood once more against the sanitizer build: no crash, no sanitizer report, every drop counted
fwbuild.rerun_with_c_bench(
    gb,
    ["test_flood_of_bad_datagrams_is_counted_and_harmless"],
    globals(),
    exe=fwbuild.ASAN_BENCH,
    prefix="test_asan_",
)


def test_c_shipped_gateway_scenario_results_csv_byte_identical(loop_dir, key_file, tmp_path):  # noqa: F811
    """`paper_dostw_gateway` as shipped (30 s, lockstep, pushes at 10.5 s and 21 s) against the C bench:
    results.csv is byte for byte the plant-FMU run's (`paper_dostw`)."""
    from iwip_fmu.orchestration.master import Master
    from iwip_fmu.orchestration.scenario import load_scenario

    fwbuild.make_bench()
    sc = load_scenario("paper_dostw_gateway", fmu_dir=loop_dir)
    plant_sc = load_scenario("paper_dostw", fmu_dir=loop_dir)
    assert sc.stop_time == plant_sc.stop_time == 30.0 and sc.value("plant", "mode") == 0
    Master(gm.SSD, loop_dir).run(plant_sc, out_dir=tmp_path / "plant", figure=False)
    with fwbuild.c_bench_class()(key_file) as bench:
        Master(sc.system, loop_dir).run(
            gm.with_gateway(sc, key_file, bench.port), out_dir=tmp_path / "gateway", figure=False
        )
        counts = bench.stop()
    want = (tmp_path / "plant" / "results.csv").read_bytes()
    got = (tmp_path / "gateway" / "results.csv").read_bytes()
    assert counts["accepted.COMMAND"] == round(sc.stop_time / sc.step) and counts["rejected"] == 0
    assert len(want) > 1_000_000 and got == want
    assert "session.opened" in counts and counts.get("safety.fault", 0) == 0
