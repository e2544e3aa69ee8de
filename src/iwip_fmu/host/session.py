"""Open and close pythonfmu FMI 2.0 FMUs through fmpy's high-level ``FMU2Slave`` in one
long-lived process, safely (the validator's probes, the gateway bench, the tests).

Use :func:`open_slave` / :func:`close_slave` (or ``with opened(path) as s:``) instead of
``FMU2Slave(...).instantiate()`` / ``freeInstance()``; the FMI calls in between are plain
fmpy calls on ``slave.fmu``. The extraction, the library registry and the ``sys.path``
bookkeeping are :mod:`~iwip_fmu.host.libraries`' (see its docstring for why).

* A failed instance (``fmi2Error`` or ``fmi2Fatal``) is freed without calling
  ``fmi2Terminate`` (refused in the error state); after ``fmi2Fatal`` the FMU's loader frees
  only its own record, not pythonfmu's dead instance (whose references pythonfmu's exception
  handler has already released), so freeing is safe either way.
* fmpy raises ``fmpy.fmi1.FMICallException`` (``.function``, ``.status == 3``) for a failing
  call; the slave's message (``"<Model> '<instance>': parameter 'i2' must be finite and > 0,
  got -1.0"``) reaches the logger with status 3, category ``logStatusError``, and is collected
  in ``slave.messages`` (error and warning messages also with ``logging_on=False``; the others
  only with it). An unexpected Python exception in the slave is ``fmi2Fatal`` (``.status == 4``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    defaultCallbacks,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from .libraries import instance_freed, instance_opened, keep_loaded, shared_unzip_dir

__all__ = ["Slave", "open_slave", "close_slave", "opened", "FMICallException"]


@dataclass(eq=False)
class Slave:
    """One instantiated FMU.

    Attributes
    ----------
    name : str
        Instance name.
    fmu : fmpy.fmi2.FMU2Slave
        The fmpy object; call FMI functions on it directly.
    model_description : fmpy.model_description.ModelDescription
        The FMU's parsed modelDescription.
    vr : dict
        Variable name -> value reference (from the model description).
    types : dict
        Variable name -> ``"Real"``, ``"Integer"`` or ``"Boolean"``.
    messages : list of (status, category, message)
        Log messages of this instance (status as int, texts decoded).
    state : str
        ``"instantiated"``, ``"initialized"``, ``"failed"`` or ``"freed"``.
    """

    name: str
    fmu: FMU2Slave
    model_description: object
    vr: dict[str, int]
    types: dict[str, str]
    unzip_dir: str
    messages: list[tuple[int, str, str]] = field(default_factory=list)
    state: str = "instantiated"
    _callbacks: object = None

    def set(self, **values: float | int | bool) -> None:
        """Set variables by name (type dispatched from the model description)."""
        real, integer, boolean = [], [], []
        for n, v in values.items():
            {"Real": real, "Integer": integer, "Boolean": boolean}[self.types[n]].append(
                (self.vr[n], v)
            )
        try:
            if real:
                self.fmu.setReal([r for r, _ in real], [float(v) for _, v in real])
            if integer:
                self.fmu.setInteger([r for r, _ in integer], [int(v) for _, v in integer])
            if boolean:
                self.fmu.setBoolean([r for r, _ in boolean], [bool(v) for _, v in boolean])
        except FMICallException:
            self.state = "failed"
            raise

    def get(self, *names: str) -> list:
        """Values of Real variables by name."""
        return self.fmu.getReal([self.vr[n] for n in names])

    def initialize(self, start_time: float = 0.0, **parameters: float | int | bool) -> None:
        """``setupExperiment``, ``enterInitializationMode``, set ``parameters``, ``exitInitializationMode``."""
        try:
            self.fmu.setupExperiment(startTime=start_time)
            self.fmu.enterInitializationMode()
            if parameters:
                self.set(**parameters)
            self.fmu.exitInitializationMode()
        except FMICallException:
            self.state = "failed"
            raise
        self.state = "initialized"

    def do_step(self, t: float, h: float) -> None:
        """``doStep(t, h)``; marks the slave failed if the call fails."""
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException:
            self.state = "failed"
            raise

    def errors(self) -> list[str]:
        """Messages logged with status error or fatal."""
        return [m for s, _, m in self.messages if s >= 3]


def open_slave(
    fmu_path: str | os.PathLike,
    instance_name: str | None = None,
    *,
    logging_on: bool = True,
    on_message: Callable[[int, str, str], None] | None = None,
) -> Slave:
    """Instantiate the co-simulation FMU ``fmu_path`` and return a :class:`Slave`.

    Parameters
    ----------
    fmu_path : path
        The ``.fmu`` file (extracted once per process and reused).
    instance_name : str, optional
        Defaults to the model identifier.
    logging_on : bool
        ``loggingOn`` of ``fmi2Instantiate``; without it only warnings and errors are forwarded.
    on_message : callable, optional
        Called as ``on_message(status, category, message)`` for every log message, in
        addition to collecting it in ``slave.messages``.
    """
    fmu_path = Path(fmu_path)
    md = read_model_description(str(fmu_path))
    unzip_dir = shared_unzip_dir(fmu_path)
    ident = md.coSimulation.modelIdentifier
    name = instance_name or ident
    messages: list[tuple[int, str, str]] = []

    def log(component, instance, status, category, message):
        # the message is a printf format; our FMUs (and the LQR FMU) pass it with no arguments
        # and every '%' doubled, so formatting it is undoing that
        text = (message or b"").decode("utf-8", "replace").replace("%%", "%")
        item = (int(status), (category or b"").decode("utf-8", "replace"), text)
        messages.append(item)
        if on_message is not None:
            on_message(*item)

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    # No fmpy.logging.addLoggerProxy here: it keeps ONE process-wide pointer to the last logger
    # registered, which fmpy's default callbacks also call; once this slave's logger is collected
    # that pointer dangles (a later default-callback message crashed the process), and meanwhile
    # every proxied instance's messages went to this slave. The project's FMUs (their loader)
    # and the LQR FMU pass messages already formatted, as plain strings.
    fmu = FMU2Slave(
        guid=md.guid, unzipDirectory=unzip_dir, modelIdentifier=ident, instanceName=name
    )
    keep_loaded(fmu.dll._name)
    fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
    instance_opened(unzip_dir)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    slave = Slave(name, fmu, md, vr, types, unzip_dir, messages, _callbacks=callbacks)
    return slave


def close_slave(slave: Slave) -> None:
    """Terminate (if initialised and not failed) and free ``slave``; idempotent.

    The library stays loaded (see the module docstring); the resources folder leaves
    ``sys.path`` with the last instance of its unzip directory.
    """
    if slave.state == "freed":
        return
    fmu = slave.fmu
    try:
        if slave.state == "initialized":
            try:
                fmu.terminate()
            except FMICallException:
                pass
    finally:
        fmu.fmi2FreeInstance(fmu.component)
        fmu.component = None
        fmu.freeLibrary()  # dlclose: drops fmpy's reference; _libraries keeps the library mapped
        slave.state = "freed"
        instance_freed(slave.unzip_dir)


@contextmanager
def opened(
    fmu_path: str | os.PathLike, instance_name: str | None = None, **kwargs
) -> Iterator[Slave]:
    """``with opened(path) as slave:`` -- :func:`open_slave`, then :func:`close_slave` on exit."""
    slave = open_slave(fmu_path, instance_name, **kwargs)
    try:
        yield slave
    finally:
        close_slave(slave)
