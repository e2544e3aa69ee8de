"""The run's row buffer (orchestration/results/recorder.py): a bounded window, streamed metrics
equal to compute_metrics, one-line errors for impossible outputs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from iwip_fmu.orchestration.metrics import compute_metrics
from iwip_fmu.orchestration.results.csv import CsvSink
from iwip_fmu.orchestration.results.recorder import (
    OutputError,
    Recorder,
    StreamMetrics,
    check_memory,
    check_output_folder,
)

pytestmark = pytest.mark.core

COLUMNS = ["time", "plant.theta1", "plant.dtheta2", "controller.tau", "observer.d1_hat"]
EXACT = (
    "t_end",
    "n_samples",
    "peak_abs_theta1_after_event",
    "settling_time",
    "settled_at",
    "settling_reference_time",
    "peak_abs_theta1",
    "final_abs_theta1",
    "upright",
    "tau_peak_abs",
    "final_dtheta2",
    "peak_abs_dtheta2",
)


def _rows(n: int, settle: bool = True) -> np.ndarray:
    rng = np.random.default_rng(n)
    t = np.arange(n + 1) * 1e-3
    decay = np.exp(-3.0 * t) if settle else np.ones_like(t)
    th = 0.05 * decay * np.sin(40 * t) + 1e-5 * rng.standard_normal(n + 1) * decay
    return np.column_stack(
        [t, th, 3 * np.cos(t), 0.2 * np.sin(7 * t) + 0.01 * rng.standard_normal(n + 1), th * 2]
    )


def _stream(rows: np.ndarray, chunks: list[int], events) -> dict:
    sm = StreamMetrics(COLUMNS, events)
    a = 0
    for c in chunks + [rows.shape[0]]:
        b = min(rows.shape[0], a + c)
        sm.add(rows[a:b])
        a = b
    return sm.result()


@pytest.mark.parametrize("events", ((), (0.5,), (0.2, 1.1, 2.5)))
@pytest.mark.parametrize("settle", (True, False))
def test_stream_metrics_equal_compute_metrics(events, settle):
    rows = _rows(3000, settle)
    ref = compute_metrics({c: rows[:, i] for i, c in enumerate(COLUMNS)}, events)
    got = _stream(rows, [1, 7, 500, 999, 2, 1000], events)
    assert set(got) == set(ref)
    for k in EXACT:
        assert got[k] == ref[k], k
    for k in ("ise_theta1", "tau_rms", "tau_total_variation", "dtau_std"):
        assert math.isclose(got[k], ref[k], rel_tol=1e-12), (k, got[k], ref[k])


def test_stream_metrics_propagate_nan_like_numpy():
    rows = _rows(400)
    rows[250, 1] = math.nan
    ref = compute_metrics({c: rows[:, i] for i, c in enumerate(COLUMNS)}, (0.1,))
    got = _stream(rows, [100, 100], (0.1,))
    assert math.isnan(got["peak_abs_theta1"]) and math.isnan(ref["peak_abs_theta1"])
    assert (
        got["peak_abs_theta1_after_event"][0]["at"] == ref["peak_abs_theta1_after_event"][0]["at"]
    )


@pytest.mark.parametrize("chunk", (1, 3, 64, 5000))
def test_a_window_writes_the_bytes_of_a_full_buffer(tmp_path, chunk):
    rows = _rows(1000)
    n = rows.shape[0] - 1
    files = []
    for keep in (True, False):
        path = tmp_path / f"{keep}.csv"
        rec = Recorder(COLUMNS, n, chunk, keep, CsvSink(path, COLUMNS, "inline", rewind=keep))
        assert rec.data.shape[0] == (n + 1 if keep else min(n, chunk) + 1)
        base = 0
        for k in range(n + 1):  # as the loops do: row k, then the flush at each chunk
            rec.data[k - base] = rows[k]
            if k and k % chunk == 0:
                base = rec.flush(k)
        rec.flush(n + 1)
        rec.close()
        files.append(path.read_bytes())
        if not keep:
            trace = rec.results()
            assert np.array_equal(trace["time"], rows[:, 0])  # n + 1 < TRACE_ROWS: every row
    assert files[0] == files[1]


def test_output_folder_that_cannot_be_created_is_named(tmp_path):
    check_output_folder(tmp_path / "a" / "b")
    assert (tmp_path / "a" / "b").is_dir()
    with pytest.raises(OutputError, match=r"^output folder /proc/nope: cannot be created"):
        check_output_folder(Path("/proc/nope"))


def test_in_memory_results_that_cannot_fit_are_refused():
    check_memory(1000, 12, "small")
    with pytest.raises(
        OutputError, match=r"^huge: 1000000000001 rows x 12 columns .* GiB available"
    ):
        check_memory(10**12 + 1, 12, "huge")
