"""Scenario and file helpers shared by the master's tests (not a test module)."""

from __future__ import annotations

import csv
import tomllib
from pathlib import Path

import numpy as np

from iwip_fmu.orchestration import Scenario
from iwip_fmu.orchestration.scenario import SCENARIO_DIR
from iwip_fmu.orchestration.ssp import SSD_PATH


def raw(name: str) -> dict:
    """A shipped scenario as its TOML dict."""
    with open(SCENARIO_DIR / f"{name}.toml", "rb") as f:
        return tomllib.load(f)


def short(name: str = "paper_dostw", stop: float = 0.2, **kw) -> Scenario:
    """A shipped scenario cut at ``stop`` seconds (pulses after it dropped)."""
    d = raw(name)
    d["simulation"]["stop_time"] = stop
    d["pulse"] = [p for p in d.get("pulse", []) if p["start"] <= stop]
    d.update(kw)
    return Scenario.from_dict(d, source=f"{name}-short")


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """``(header, rows)`` of a results.csv."""
    with open(path, newline="") as f:
        r = csv.reader(f)
        header = next(r)
        rows = [[float(x) for x in row] for row in r]
    return header, np.array(rows)


def nan_scenario(tmp_path: Path) -> Path:
    """paper_dostw with ``plant.d2 = nan`` from t = 1 s: the plant fails at fmi2DoStep(t = 1 s)."""
    text = (SCENARIO_DIR / "paper_dostw.toml").read_text()
    text += '\n[[change]]\ntime = 1.0\ntarget = "plant.d2"\nvalue = nan\n'
    p = tmp_path / "nan_at_1s.toml"
    p.write_text(text)
    return p


def ssd_with(tmp_path: Path, old: str, new: str) -> Path:
    """The shipped SSD with ``old`` replaced by ``new``, written into ``tmp_path``."""
    text = SSD_PATH.read_text()
    assert old in text
    p = tmp_path / "SystemStructure.ssd"
    p.write_text(text.replace(old, new))
    return p
