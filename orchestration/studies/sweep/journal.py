"""The campaign journal: one file per finished case, written atomically, and the folder lock.

``OUT/journal/case-NNNNNN.json`` holds ``{"key", "worker", "row"}``; a restart skips the
cases whose entry has the same key (see docs/campaigns.md, "Execution and resume").
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
from pathlib import Path

from iwip_fmu.fileio import atomic_write, jsonable

from .targets import CampaignError


def journal_path(out: str | Path, case: int) -> Path:
    """``out/journal/case-NNNNNN.json``."""
    return Path(out) / "journal" / f"case-{case:06d}.json"


def read_journal(out: str | Path) -> dict[int, dict]:
    """``{case: entry}`` of the readable journal entries under ``out/journal``."""
    jd = Path(out) / "journal"
    got: dict[int, dict] = {}
    if not jd.is_dir():
        return got
    for p in jd.glob("case-*.json"):
        try:
            e = json.loads(p.read_text())
            got[int(e["row"]["case"])] = e
        except (OSError, ValueError, KeyError, TypeError):
            continue  # unreadable: the case reruns
    return got


def write_entry(out: str | Path, case: int, key: str, row: dict, worker: str | None = None) -> Path:
    """Journal one finished case (atomically: an entry is complete or absent)."""
    p = journal_path(out, case)
    p.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(p, json.dumps(jsonable({"key": key, "worker": worker, "row": row})) + "\n")


@contextlib.contextmanager
def out_lock(out: str | Path):
    """``OUT/.sweep.lock`` while a run uses ``out`` (two coordinators would run cases twice).

    A lock left by a dead process on this host is taken over; a live one raises
    ``iwip_fmu.orchestration.studies.sweep.CampaignError`` naming its pid and host.
    """
    p = Path(out) / ".sweep.lock"
    me = f"{os.getpid()} {socket.gethostname()}"
    for _ in range(3):
        try:
            fd = os.open(p, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                pid_s, host = p.read_text().split()[:2]
                pid = int(pid_s)
            except (OSError, ValueError):
                pid, host = None, ""
            if pid is not None and (host != socket.gethostname() or _alive(pid)):
                raise CampaignError(
                    f"{out}: another sweep (pid {pid} on {host}) is using this folder; wait for it, "
                    f"or delete {p} if it is gone"
                ) from None
            try:
                p.unlink()
            except FileNotFoundError:
                pass
            continue
        with os.fdopen(fd, "w") as f:
            f.write(me + "\n")
        break
    else:  # pragma: no cover - lost three races in a row
        raise CampaignError(f"{out}: cannot take the lock {p}")
    try:
        yield
    finally:
        try:
            if p.read_text().strip() == me:
                p.unlink()
        except OSError:
            pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
