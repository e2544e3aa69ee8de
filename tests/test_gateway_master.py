"""The paper scenario through the fmpy master with the plant swapped for HardwareGateway + virtual bench.

The swap is the one ``source`` attribute of the ``plant`` component in a copy of
``orchestration/SystemStructure.ssd``; the bench runs as a real subprocess on 127.0.0.1.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from iwip_fmu.gateway import protocol as P
from iwip_fmu.gateway.benchproc import BenchProcess

pytestmark = [pytest.mark.network, pytest.mark.integration]

ROOT = Path(__file__).resolve().parents[1]
SSD = ROOT / "orchestration" / "SystemStructure.ssd"


@pytest.fixture(scope="module")
def loop_dir(tmp_path_factory):
    """A folder with the three loop FMUs, HardwareGateway.fmu and the gateway copy of the SSD."""
    build = pytest.importorskip("iwip_fmu.export.builder")
    d = tmp_path_factory.mktemp("gateway_loop")
    built = build.build_fmus(d)
    # registered in iwip_fmu.export.FMUS; built by hand otherwise
    if "HardwareGateway" not in built:
        build.build_fmu("HardwareGateway", ROOT / "fmus" / "hardware_gateway.py", d)
    text = SSD.read_text()
    old = 'name="plant" type="application/x-fmu-sharedlibrary" source="resources/IWIPPlant.fmu"'
    assert text.count(old) == 1
    (d / "gateway.ssd").write_text(
        text.replace(old, old.replace("IWIPPlant.fmu", "HardwareGateway.fmu"))
    )
    return d


@pytest.fixture(scope="module")
def key_file(tmp_path_factory):
    return P.write_key(tmp_path_factory.mktemp("keys") / "bench.key")


def with_gateway(sc, key_file, port, **extra):
    """The scenario with the gateway's connection parameters added to the plant's start values."""
    sv = {c: dict(v) for c, v in sc.start_values.items()}
    sv.setdefault("plant", {}).update(key_file=str(key_file), port=port, **extra)
    return dataclasses.replace(sc, start_values=sv)


def test_paper_scenario_gateway_equals_plant_fmu(loop_dir, key_file, tmp_path):
    from iwip_fmu.orchestration.master import Master
    from iwip_fmu.orchestration.scenario import load_scenario

    sc = load_scenario(ROOT / "orchestration" / "scenarios" / "paper_dostw.toml")
    want = Master(SSD, loop_dir).run(sc, out_dir=tmp_path / "plant", figure=False).results
    with BenchProcess(key_file) as bench:
        got = (
            Master(loop_dir / "gateway.ssd", loop_dir)
            .run(with_gateway(sc, key_file, bench.port), out_dir=tmp_path / "gateway", figure=False)
            .results
        )
        counts = bench.stop()
    assert counts["accepted.COMMAND"] == sc.n_steps and counts["rejected"] == 0
    assert len(got["time"]) == sc.n_steps + 1
    for col in ("plant.theta1", "plant.dtheta1", "plant.dtheta2", "controller.tau"):
        assert np.max(np.abs(got[col] - want[col])) <= 1e-12, col
    # in fact bit for bit, every column
    for col in want:
        np.testing.assert_array_equal(got[col], want[col], err_msg=col)
    assert abs(got["plant.theta1"][-1]) < 1e-3
    # the key is nowhere in the results, the FMU or the bench's log
    secret = Path(key_file).read_text().strip()
    files = list((tmp_path / "gateway").iterdir()) + [loop_dir / "HardwareGateway.fmu"]
    for f in files:
        data = f.read_bytes()
        assert secret.encode() not in data and bytes.fromhex(secret) not in data, f
    assert secret not in bench.stderr


def test_bench_dying_mid_scenario_stops_master_with_partial_results(loop_dir, key_file, tmp_path):
    """The bench process exits at bench time 1 s: the master stops with the gateway's message, rows kept."""
    from iwip_fmu.orchestration.master import CosimError, Master
    from iwip_fmu.orchestration.scenario import load_scenario

    sc = dataclasses.replace(
        load_scenario(ROOT / "orchestration" / "scenarios" / "paper_dostw.toml"), stop_time=3.0
    )
    out = tmp_path / "run"
    with BenchProcess(key_file, "--crash-after", "1.0") as bench:
        with pytest.raises(CosimError) as e:
            Master(loop_dir / "gateway.ssd", loop_dir).run(
                with_gateway(sc, key_file, bench.port, step_timeout=0.5, retries=3),
                out_dir=out,
                figure=False,
            )
        bench.proc.wait(5)
        assert bench.proc.returncode == 3
    msg = str(e.value)
    assert "plant" in msg and "fmi2DoStep" in msg and "seq=1001" in msg and "t=0.999 s" in msg, msg
    with open(out / "results.csv") as f:
        rows = list(csv.reader(f))
    assert len(rows) - 1 == 1000  # t = 0 .. 0.999 s, every step before the failing one
    assert float(rows[-1][0]) == pytest.approx(0.999)


def test_shipped_gateway_ssd_differs_from_the_plant_ssd_in_one_line():
    a = SSD.read_text().splitlines()
    b = (ROOT / "orchestration" / "SystemStructure_gateway.ssd").read_text().splitlines()
    assert len(a) == len(b)
    diff = [(x, y) for x, y in zip(a, b) if x != y]
    assert len(diff) == 1 and "IWIPPlant.fmu" in diff[0][0] and "HardwareGateway.fmu" in diff[0][1]


def test_shipped_hil_scenario_runs_against_a_bench(loop_dir, key_file, tmp_path):
    """`paper_dostw_gateway` (the shipped SSD variant, lockstep) equals `paper_dostw` on the plant FMU.

    Shortened to 2 s and pointed at a bench on a free port with a test key; otherwise as shipped.
    """
    from iwip_fmu.orchestration.master import Master
    from iwip_fmu.orchestration.scenario import load_scenario

    sc = load_scenario("paper_dostw_gateway", fmu_dir=loop_dir)
    assert sc.system is not None and sc.system.name == "SystemStructure_gateway.ssd"
    assert sc.value("plant", "mode") == 0 and sc.value("plant", "key_file") == "bench.key"
    plant_sc = load_scenario("paper_dostw", fmu_dir=loop_dir)
    assert sc.pulses == plant_sc.pulses
    short = dict(stop_time=2.0)
    want = Master(SSD, loop_dir).run(dataclasses.replace(plant_sc, **short), figure=False).results
    with BenchProcess(key_file) as bench:
        got = (
            Master(sc.system, loop_dir)
            .run(with_gateway(dataclasses.replace(sc, **short), key_file, bench.port), figure=False)
            .results
        )
        bench.stop()
    for col in want:
        np.testing.assert_array_equal(got[col], want[col], err_msg=col)
