"""Helpers of the LQR baseline tests: open the plain-C FMU through fmpy with a message log."""

from __future__ import annotations

import shutil
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)

from iwip_fmu.export.lqr import VARIABLES

VR = {v.name: i for i, v in enumerate(VARIABLES)}


def callbacks(messages: list[str]) -> fmi2CallbackFunctions:
    """fmi2CallbackFunctions whose logger appends each message to ``messages`` (kept alive by
    the returned structure's ``_keep``)."""

    def log(env, inst, status, cat, msg):
        messages.append(msg.decode())

    cb = fmi2CallbackFunctions()
    cb._keep = fmi2CallbackLoggerTYPE(log)
    cb.logger = cb._keep
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return cb


class Opened:
    """An instantiated FMU2Slave of LQRController with its logged messages ``(status, text)``."""

    def __init__(self, fmu: Path, name: str = "m"):
        md = read_model_description(str(fmu))
        self.dir = extract(str(fmu))
        self.messages: list[tuple[int, str]] = []

        def log(env, inst, status, cat, msg):
            self.messages.append((status, msg.decode()))

        self._cb = fmi2CallbackFunctions()
        self._cb.logger = fmi2CallbackLoggerTYPE(log)
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self.fmu.instantiate(callbacks=self._cb)

    def errors(self) -> list[str]:
        return [m for st, m in self.messages if st == 3]

    def init(self, **values) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if values:
            self.fmu.setReal([VR[k] for k in values], list(values.values()))
        self.fmu.exitInitializationMode()

    def close(self) -> None:
        self.fmu.freeInstance()
        self.fmu.freeLibrary()
        shutil.rmtree(self.dir, ignore_errors=True)


def status_of(call) -> int:
    """fmpy's status of ``call()`` (0 when it returned without raising)."""
    try:
        call()
    except FMICallException as e:
        return int(e.status)
    return 0
