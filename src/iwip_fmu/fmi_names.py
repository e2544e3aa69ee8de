"""What FMI 2.0 and FMI 3.0 name differently: the co-simulation calls, the status names and
the variable types (stdlib only; shared by the host side and the slave side).

Code names a call by its role (:class:`Call`) and asks for its name in one version with
:func:`call_name`, so no module outside this one spells ``fmi2...`` or ``fmi3...``::

    >>> call_name(Call.SET_REAL, 2), call_name(Call.SET_REAL, 3)
    ('fmi2SetReal', 'fmi3SetFloat64')
    >>> status_name(3, 3)
    'fmi3Error'

FMI 3.0 has no ``SetupExperiment``: its experiment is given to ``fmi3EnterInitializationMode``,
so :attr:`iwip_fmu.fmi_names.Call.SETUP` is named after that call in FMI 3.0 (as the slaves' messages do).
"""

from __future__ import annotations

import os
import zipfile
from enum import Enum
from xml.etree import ElementTree

__all__ = [
    "Call",
    "NAMES",
    "VERSIONS",
    "STATUS_NAMES",
    "TYPES3",
    "TYPES2",
    "call_name",
    "status_name",
    "setter_call",
    "prefix",
]


class Call(Enum):
    """An FMI co-simulation call by its role, the same in every FMI version."""

    INSTANTIATE = "instantiate"
    SETUP = "setup"
    ENTER_INIT = "enter_init"
    EXIT_INIT = "exit_init"
    SET_REAL = "set_real"
    GET_REAL = "get_real"
    SET_INTEGER = "set_integer"
    GET_INTEGER = "get_integer"
    SET_BOOLEAN = "set_boolean"
    GET_BOOLEAN = "get_boolean"
    SET_STRING = "set_string"
    GET_STRING = "get_string"
    DO_STEP = "do_step"
    TERMINATE = "terminate"
    RESET = "reset"
    FREE = "free"
    GET_STATE = "get_state"
    SET_STATE = "set_state"
    FREE_STATE = "free_state"
    STATE_SIZE = "state_size"
    SERIALIZE = "serialize"
    DESERIALIZE = "deserialize"


#: The FMI versions (major numbers) known here.
VERSIONS = (2, 3)

#: ``{fmi major version: {Call: the standard's function name}}``
NAMES: dict[int, dict[Call, str]] = {
    2: {
        Call.INSTANTIATE: "fmi2Instantiate",
        Call.SETUP: "fmi2SetupExperiment",
        Call.ENTER_INIT: "fmi2EnterInitializationMode",
        Call.EXIT_INIT: "fmi2ExitInitializationMode",
        Call.SET_REAL: "fmi2SetReal",
        Call.GET_REAL: "fmi2GetReal",
        Call.SET_INTEGER: "fmi2SetInteger",
        Call.GET_INTEGER: "fmi2GetInteger",
        Call.SET_BOOLEAN: "fmi2SetBoolean",
        Call.GET_BOOLEAN: "fmi2GetBoolean",
        Call.SET_STRING: "fmi2SetString",
        Call.GET_STRING: "fmi2GetString",
        Call.DO_STEP: "fmi2DoStep",
        Call.TERMINATE: "fmi2Terminate",
        Call.RESET: "fmi2Reset",
        Call.FREE: "fmi2FreeInstance",
        Call.GET_STATE: "fmi2GetFMUstate",
        Call.SET_STATE: "fmi2SetFMUstate",
        Call.FREE_STATE: "fmi2FreeFMUstate",
        Call.STATE_SIZE: "fmi2SerializedFMUstateSize",
        Call.SERIALIZE: "fmi2SerializeFMUstate",
        Call.DESERIALIZE: "fmi2DeSerializeFMUstate",
    },
    3: {
        Call.INSTANTIATE: "fmi3InstantiateCoSimulation",
        Call.SETUP: "fmi3EnterInitializationMode",
        Call.ENTER_INIT: "fmi3EnterInitializationMode",
        Call.EXIT_INIT: "fmi3ExitInitializationMode",
        Call.SET_REAL: "fmi3SetFloat64",
        Call.GET_REAL: "fmi3GetFloat64",
        Call.SET_INTEGER: "fmi3SetInt32",
        Call.GET_INTEGER: "fmi3GetInt32",
        Call.SET_BOOLEAN: "fmi3SetBoolean",
        Call.GET_BOOLEAN: "fmi3GetBoolean",
        Call.SET_STRING: "fmi3SetString",
        Call.GET_STRING: "fmi3GetString",
        Call.DO_STEP: "fmi3DoStep",
        Call.TERMINATE: "fmi3Terminate",
        Call.RESET: "fmi3Reset",
        Call.FREE: "fmi3FreeInstance",
        Call.GET_STATE: "fmi3GetFMUState",
        Call.SET_STATE: "fmi3SetFMUState",
        Call.FREE_STATE: "fmi3FreeFMUState",
        Call.STATE_SIZE: "fmi3SerializedFMUStateSize",
        Call.SERIALIZE: "fmi3SerializeFMUState",
        Call.DESERIALIZE: "fmi3DeserializeFMUState",
    },
}

#: Status codes 0..5 by the suffix of their names (``fmi2OK`` ... ``fmi2Pending``; FMI 3.0 has
#: no Pending, code 5 is kept for the message of a misbehaving FMU).
STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

#: FMI 2.0 variable type -> the FMI 3.0 type the IWIP FMUs declare for it.
TYPES3 = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}

#: FMI 3.0 variable type -> the FMI 2.0 name (the house's names for both versions).
TYPES2 = {
    "Float64": "Real",
    "Float32": "Real",
    "Int32": "Integer",
    "Int8": "Integer",
    "Int16": "Integer",
    "UInt8": "Integer",
    "UInt16": "Integer",
    "Boolean": "Boolean",
    "String": "String",
    "Enumeration": "Enumeration",
}

_SETTERS = {
    "Real": Call.SET_REAL,
    "Integer": Call.SET_INTEGER,
    "Enumeration": Call.SET_INTEGER,
    "Boolean": Call.SET_BOOLEAN,
}


def prefix(version: int) -> str:
    """``"fmi2"`` or ``"fmi3"``."""
    if version not in NAMES:
        raise ValueError(f"FMI version must be one of {VERSIONS}; got {version!r}")
    return f"fmi{version}"


def call_name(call: Call, version: int) -> str:
    """The standard's name of ``call`` in FMI ``version`` (2 or 3)."""
    try:
        return NAMES[version][call]
    except KeyError:
        raise ValueError(f"no FMI {version} name for {call!r}") from None


def status_name(status: int, version: int) -> str:
    """``"fmi2Error"``, ``"fmi3Warning"``... for the status code ``status`` (0..5)."""
    return prefix(version) + STATUS_NAMES[status]


def setter_call(vartype: str) -> Call:
    """The call setting a variable of the (FMI 2.0 named) type ``vartype``: ``"Real"`` ->
    :attr:`iwip_fmu.fmi_names.Call.SET_REAL`, ``"Integer"``/``"Enumeration"`` -> :attr:`iwip_fmu.fmi_names.Call.SET_INTEGER`,
    ``"Boolean"`` -> :attr:`iwip_fmu.fmi_names.Call.SET_BOOLEAN`, anything else :attr:`iwip_fmu.fmi_names.Call.SET_STRING`."""
    return _SETTERS.get(vartype, Call.SET_STRING)


def fmi_version_of(path: str | os.PathLike) -> str:
    """``fmiVersion`` of the ``.fmu`` at ``path`` (``"2.0"``, ``"3.0"``; ``""`` if unreadable)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return ElementTree.fromstring(zf.read("modelDescription.xml")).get("fmiVersion", "")
    except Exception:
        return ""
