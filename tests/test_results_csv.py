"""The results.csv sink (orchestration.results.csv): exact repr floats, the same bytes inline
and through the formatting child, fallbacks, fork safety."""

from __future__ import annotations

import os

import numpy as np
import pytest
from master_helpers import nan_scenario, read_csv, short

from iwip_fmu.orchestration import CosimError, Master, load_scenario
from iwip_fmu.orchestration.results.csv import CsvSink, format_rows, shutdown_writer, writer_process

COLS = ["time", "a.x", "b.y"]


def rows(n: int = 2500, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-300, 300, (n, 3))
    d[:, 0] = np.arange(n) * 1e-3
    d[7] = [0.0, -0.0, float("nan")]
    d[8] = [float("inf"), float("-inf"), 5e-324]
    return d


def write(path, data, recorder, chunk=1000) -> str:
    s = CsvSink(path, COLS, recorder)
    mode = s.mode
    for a in range(0, len(data), chunk):
        s.write(data, a, min(len(data), a + chunk))
    s.close(data, len(data))
    return mode


@pytest.mark.core
def test_format_rows_is_repr():
    rng = np.random.default_rng(1)
    data = np.concatenate(
        [
            rng.standard_normal((200, 6)) * 10.0 ** rng.integers(-320, 300, (200, 6)),
            np.array([[0.0, -0.0, 0.1, float("inf"), float("-inf"), float("nan")]] * 2),
        ]
    )
    want = "".join(",".join(repr(float(x)) for x in row) + "\n" for row in data)
    assert format_rows(data, 0, len(data)) == want
    assert format_rows(data, 5, 9) == "".join(want.splitlines(True)[5:9])
    assert format_rows(data, 4, 4) == ""
    assert format_rows(np.asfortranarray(data), 0, 3) == "".join(
        want.splitlines(True)[:3]
    )  # non-contiguous: Python path


@pytest.mark.core
def test_inline_and_child_write_the_same_bytes(tmp_path):
    data = rows()
    want = '"time","a.x","b.y"\n' + "".join(
        ",".join(repr(float(x)) for x in r) + "\n" for r in data
    )
    assert write(tmp_path / "i.csv", data, "inline") == "inline"
    assert write(tmp_path / "p.csv", data, "process") == "process"
    assert writer_process() is not None and writer_process().poll() is None
    assert (tmp_path / "i.csv").read_text() == (tmp_path / "p.csv").read_text() == want
    shutdown_writer()
    assert writer_process() is None


@pytest.mark.core
def test_a_dead_child_is_replaced_and_a_broken_one_is_survived(tmp_path):
    data = rows(300)
    write(tmp_path / "a.csv", data, "process")
    p = writer_process()
    p.kill()
    p.wait()
    assert write(tmp_path / "b.csv", data, "process") == "process"  # a new child is started
    assert writer_process() is not p
    s = CsvSink(tmp_path / "c.csv", COLS, "process")
    s.write(data, 0, 100)
    writer_process().kill()  # dies mid-file: the sink rewrites everything in-process
    writer_process().wait()
    s.write(data, 100, 300)
    s.close(data, 300)
    assert s.mode == "inline"
    assert (tmp_path / "c.csv").read_text() == (tmp_path / "a.csv").read_text()
    shutdown_writer()


@pytest.mark.core
def test_unknown_recorder_is_refused(tmp_path):
    with pytest.raises(
        ValueError, match=r"recorder must be one of auto, inline, process; got 'fast'"
    ):
        CsvSink(tmp_path / "x.csv", COLS, "fast")


@pytest.fixture(scope="module")
def master(fmu_dir) -> Master:
    return Master(fmu_dir=fmu_dir)


@pytest.mark.integration
def test_recorder_process_with_the_master(master, tmp_path):
    """recorder="process": the same file; a failing run still leaves its rows; a dead child is survived."""
    sc = short("paper_dostw", stop=2.5)
    res = master.run(sc, out_dir=tmp_path / "a", figure=False, recorder="process")
    assert (
        res.recorder == "process"
        and writer_process() is not None
        and writer_process().poll() is None
    )
    header, data = read_csv(tmp_path / "a" / "results.csv")
    assert header == list(res.results) and data.shape[0] == sc.n_steps + 1
    assert all(np.array_equal(data[:, i], res.results[c]) for i, c in enumerate(header))
    with pytest.raises(CosimError):
        master.run(
            load_scenario(nan_scenario(tmp_path)),
            out_dir=tmp_path / "b",
            figure=False,
            recorder="process",
        )
    assert read_csv(tmp_path / "b" / "results.csv")[1].shape[0] == 1001
    writer_process().kill()
    writer_process().wait()
    res = master.run(
        sc, out_dir=tmp_path / "c", figure=False, recorder="process"
    )  # a new child is started
    assert read_csv(tmp_path / "c" / "results.csv")[1].shape[0] == sc.n_steps + 1
    shutdown_writer()


@pytest.mark.integration
def test_forked_child_does_not_share_the_writer(master, tmp_path):
    sc = short("paper_stw", stop=0.5)
    master.run(sc, out_dir=tmp_path / "parent", figure=False, recorder="process")
    parent_writer = writer_process()
    assert parent_writer is not None
    pid = os.fork()
    if pid == 0:  # child: its own writer (or inline), the parent's untouched
        code = 1
        try:
            code = 0 if writer_process() is None else 2
            master.run(sc, out_dir=tmp_path / "child", figure=False, recorder="process")
        except BaseException:
            code = 3
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.waitstatus_to_exitcode(status) == 0
    assert writer_process() is parent_writer and parent_writer.poll() is None
    a = (tmp_path / "parent" / "results.csv").read_text()
    assert (tmp_path / "child" / "results.csv").read_text() == a
    master.run(sc, out_dir=tmp_path / "again", figure=False, recorder="process")
    assert (tmp_path / "again" / "results.csv").read_text() == a
    shutdown_writer()
