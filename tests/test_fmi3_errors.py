"""The FMI 3.0 error matrix (issue 13): misuse gives fmi3Error with a message naming the call and variable."""

from __future__ import annotations

import pytest
from fmi3_helpers import fmi3_fmus

pytestmark = pytest.mark.fmu

ERROR = 3


@pytest.fixture
def plant():
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    path = fmi3_fmus()["IWIPPlant"]
    md = read_model_description(str(path))
    msgs = []
    f = FMU3Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier="IWIPPlant",
        instanceName="p",
    )
    f.instantiate(logMessage=lambda env, status, cat, msg: msgs.append((status, msg.decode())))
    yield f, {v.name: v.valueReference for v in md.modelVariables}, msgs
    f.freeInstance()


def _fails(call, msgs, *needles):
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException) as e:
        call()
    assert e.value.status == ERROR
    status, text = msgs[-1]
    assert status == ERROR
    for n in needles:
        assert n in text, text


@pytest.mark.parametrize(
    "case",
    [
        "fixed",
        "output",
        "unknown",
        "type",
        "time",
        "step_before_init",
        "negative_step",
        "wrong_time",
        "after_terminate",
        "bad_param",
    ],
)
def test_misuse_is_fmi3_error(plant, case):
    f, vr, msgs = plant
    if case == "step_before_init":
        return _fails(lambda: f.doStep(0.0, 1e-3), msgs, "fmi3DoStep", "instantiated")
    if case == "bad_param":
        f.enterInitializationMode(startTime=0.0)
        f.setFloat64([vr["i2"]], [-1.0])
        return _fails(f.exitInitializationMode, msgs, "fmi3ExitInitializationMode", "i2")
    f.enterInitializationMode(startTime=0.25)
    f.exitInitializationMode()
    assert f.getFloat64([vr["time"]]) == [0.25]  # the start time reached the slave
    calls = {
        "fixed": (lambda: f.setFloat64([vr["i1"]], [1.0]), "fmi3SetFloat64", "'i1' is fixed"),
        "output": (
            lambda: f.setFloat64([vr["theta1"]], [1.0]),
            "fmi3SetFloat64",
            "'theta1' is an output",
        ),
        "unknown": (lambda: f.getFloat64([999]), "fmi3GetFloat64", "unknown value reference 999"),
        "type": (lambda: f.getInt32([vr["i1"]]), "fmi3GetInt32", "'i1'", "is Float64, not Int32"),
        "time": (
            lambda: f.setFloat64([vr["time"]], [1.0]),
            "fmi3SetFloat64",
            "'time' is the independent variable",
        ),
        "negative_step": (lambda: f.doStep(0.25, -1e-3), "fmi3DoStep", "communicationStepSize"),
        "wrong_time": (lambda: f.doStep(0.0, 1e-3), "fmi3DoStep", "currentCommunicationPoint"),
    }
    if case == "after_terminate":
        f.doStep(0.25, 1e-3)
        f.terminate()
        return _fails(
            lambda: f.setFloat64([vr["tau"]], [0.0]), msgs, "fmi3SetFloat64", "after fmi3Terminate"
        )
    call, *needles = calls[case]
    _fails(call, msgs, *needles)
    # the instance is in the error state: a stateful call is refused, fmi3Reset brings it back
    _fails(lambda: f.doStep(0.25, 1e-3), msgs, "instance is in error state")
    f.reset()
    f.enterInitializationMode(startTime=0.0)
    f.exitInitializationMode()
    f.doStep(0.0, 1e-3)
    assert f.getFloat64([vr["time"]]) == [1e-3]
    f.terminate()
