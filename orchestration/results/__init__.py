"""Recording a run: the ``results.csv`` sink (:mod:`~iwip_fmu.orchestration.results.csv`) and the run's result and ``metrics.json`` (:mod:`~iwip_fmu.orchestration.results.result`)."""

from .csv import RECORDERS, CsvSink, format_rows, shutdown_writer, writer_process
from .result import RunResult, run_metrics, write_metrics

__all__ = [
    "RECORDERS",
    "CsvSink",
    "RunResult",
    "format_rows",
    "run_metrics",
    "shutdown_writer",
    "write_metrics",
    "writer_process",
]
