"""Child process that formats and writes ``results.csv`` for :mod:`~iwip_fmu.orchestration.results.csv` (stdlib only; run as a script).

Formatting floats with ``repr`` costs ~0.5 us a value, a fifth of a macro step; done here,
on another core, the master only copies raw float64 rows into a pipe. Protocol on stdin,
frames of ``<BQ`` (command, payload length) + payload:

* 1 OPEN  -- JSON ``{"path", "ncols", "header"}``: open (truncate) the file, write the header;
* 2 ROWS  -- raw little-endian float64, whole rows: append them (``repr``, comma separated), flush;
* 3 CLOSE -- close the file, answer ``K`` (or ``E<message>\\n``) on stdout.

EOF on stdin closes any open file and exits (so a master that dies leaves every row it
sent on disk). SIGINT is ignored: a Ctrl-C reaches the master, which closes properly.
"""

import json
import signal
import struct
import sys
from array import array

_HDR = struct.Struct("<BQ")


def _read(stream, n: int) -> bytes:
    chunks, got = [], 0
    while got < n:
        b = stream.read(n - got)
        if not b:
            break
        chunks.append(b)
        got += len(b)
    return b"".join(chunks)


def main() -> None:
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except Exception:  # pragma: no cover
        pass
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    f = None
    fmt = ""
    ncols = 1
    err = None
    while True:
        h = _read(inp, _HDR.size)
        if len(h) < _HDR.size:
            break
        cmd, n = _HDR.unpack(h)
        payload = _read(inp, n)
        try:
            if cmd == 1:
                if f is not None:
                    f.close()
                meta = json.loads(payload.decode("utf-8"))
                err = None
                ncols = int(meta["ncols"])
                fmt = ",".join(["{!r}"] * ncols) + "\n"
                f = open(meta["path"], "w", newline="\n")
                f.write(meta["header"])
                f.flush()
            elif cmd == 2 and f is not None and err is None:
                a = array("d")
                a.frombytes(payload)
                if sys.byteorder != "little":  # pragma: no cover
                    a.byteswap()
                f.write((fmt * (len(a) // ncols)).format(*a))
                f.flush()
            elif cmd == 3:
                if f is not None:
                    f.close()
                    f = None
                out.write(b"K" if err is None else b"E" + err.encode("utf-8", "replace") + b"\n")
                out.flush()
                err = None
        except Exception as e:  # reported at CLOSE; later rows of this file are dropped
            err = f"{type(e).__name__}: {e}".replace("\n", " ")
    if f is not None:
        f.close()


if __name__ == "__main__":
    main()
