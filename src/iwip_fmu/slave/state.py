"""The FMU state of the IWIP slaves: the in-memory snapshot and its serialized layout (stdlib only).

``fmi2GetFMUstate``/``fmi3GetFMUState`` give the host an :class:`FmuState`: the FMU's identity
and a tree of plain values (``None``, bool, int, float, str, lists) that decides every future
output (:meth:`iwip_fmu.slave.common.SlaveCore.capture_state`). Serialized
(``fmi2SerializeFMUstate``), it is the byte string

====================  =========================================================================
bytes                 content
====================  =========================================================================
0..11                 :data:`MAGIC` ``b"IWIPFMUSTATE"``
12..13                layout version, uint16 little-endian (:data:`LAYOUT`, today 1)
14..17                ``n``: length of the body, uint32 little-endian
18..18+n-1            the body: UTF-8 JSON ``{"identity": {...}, "state": {...}}`` (plain numbers;
                      floats in shortest round-trip form, so every bit comes back; ``NaN``,
                      ``Infinity`` as Python's ``json`` writes them)
18+n..18+n+31         SHA-256 of bytes 0..18+n-1
====================  =========================================================================

never pickle. The identity is the model identifier, the FMI version, the GUID (FMI 2.0) or
instantiation token (FMI 3.0) and the build (the vendored core's name, which carries the
hash of the core, the slave script and the version it was built from). :func:`decode`
refuses, with a :class:`~iwip_fmu.errors.StateError` naming the reason, a buffer larger than
:data:`MAX_BYTES`, a truncated one, one with another magic or layout version, an altered one
(checksum) and malformed JSON; the slave then checks the identity and every value.

The size is bounded: at most :data:`MAX_BYTES` (2 MiB). The largest state is the plant's with
``delay_steps`` at its maximum (10 000: a delay line of 10 001 measurements, about 1.1 MB of
JSON); without a delay line a state takes about 8 kB (the noise generator's 625 words).
"""

from __future__ import annotations

import hashlib
import json
import struct

from ..errors import StateError

__all__ = ["FmuState", "LAYOUT", "MAGIC", "MAX_BYTES", "decode", "encode"]

#: first bytes of every serialized IWIP FMU state
MAGIC = b"IWIPFMUSTATE"
#: the layout version this code writes and reads
LAYOUT = 1
#: the largest serialized state accepted (and written) [bytes]
MAX_BYTES = 2 * 1024 * 1024

_HEAD = struct.Struct("<HI")
_DIGEST = 32
_OVERHEAD = len(MAGIC) + _HEAD.size + _DIGEST


class FmuState:
    """One saved state (what the host holds as ``fmi2FMUstate``): identity and plain values.

    ``refused`` is the reason when the state came from a buffer the FMU refused
    (``fmi2DeSerializeFMUstate`` returned ``fmi2Error``); setting such a state fails again.
    The serialized form is computed once (:meth:`FmuState.blob`).
    """

    __slots__ = ("identity", "data", "refused", "_blob")

    def __init__(self, identity: dict | None, data: dict | None, refused: str = ""):
        self.identity = identity
        self.data = data
        self.refused = refused
        self._blob: bytes | None = None

    def blob(self) -> bytes:
        """The serialized state (:func:`encode`), computed on first use."""
        if self._blob is None:
            self._blob = encode(self.identity or {}, self.data or {})
        return self._blob


def encode(identity: dict, data: dict) -> bytes:
    """The serialized layout (module docstring) of ``identity`` and ``data``.

    Raises :class:`~iwip_fmu.errors.StateError` when the result would exceed :data:`MAX_BYTES`.
    """
    body = json.dumps(
        {"identity": identity, "state": data}, separators=(",", ":"), allow_nan=True
    ).encode()
    head = MAGIC + _HEAD.pack(LAYOUT, len(body)) + body
    if len(head) + _DIGEST > MAX_BYTES:
        raise StateError(
            f"the serialized state would take {len(head) + _DIGEST} bytes, more than {MAX_BYTES}"
        )
    return head + hashlib.sha256(head).digest()


def decode(buf: bytes) -> tuple[dict, dict]:
    """``(identity, state)`` of a serialized state; :class:`~iwip_fmu.errors.StateError` naming why not."""
    n = len(buf)
    if n > MAX_BYTES:
        raise StateError(f"the buffer is oversized: {n} bytes, at most {MAX_BYTES} accepted")
    if n < _OVERHEAD:
        raise StateError(f"the buffer is truncated: {n} bytes, a state has at least {_OVERHEAD}")
    if buf[: len(MAGIC)] != MAGIC:
        raise StateError("the buffer is not a serialized IWIP FMU state (wrong magic bytes)")
    layout, size = _HEAD.unpack_from(buf, len(MAGIC))
    if layout != LAYOUT:
        raise StateError(f"the buffer has state layout version {layout}; this FMU reads {LAYOUT}")
    start = len(MAGIC) + _HEAD.size
    if n < start + size + _DIGEST:
        raise StateError(
            f"the buffer is truncated: {n} bytes, its header announces {start + size + _DIGEST}"
        )
    if n > start + size + _DIGEST:
        raise StateError(
            f"the buffer has {n - (start + size + _DIGEST)} bytes after the end of the state"
        )
    if hashlib.sha256(buf[: start + size]).digest() != buf[start + size :]:
        raise StateError("the buffer is altered: its SHA-256 checksum does not match")
    try:
        doc = json.loads(buf[start : start + size].decode())
    except (UnicodeDecodeError, ValueError) as e:
        raise StateError(f"the buffer's body is not valid JSON ({e})") from None
    if not (isinstance(doc, dict) and isinstance(doc.get("identity"), dict)):
        raise StateError("the buffer's body has no identity")
    if not isinstance(doc.get("state"), dict):
        raise StateError("the buffer's body has no state")
    return doc["identity"], doc["state"]
