"""The README documents what the code does: I/O tables, the two fresh-machine commands, CI."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from iwip_fmu.build.fmus import io_table

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


@pytest.mark.fmu
@pytest.mark.parametrize("name", ["IWIPPlant", "STWController", "DisturbanceObserver", "HardwareGateway"])
def test_readme_has_the_io_table_of_each_fmu(built_fmus, name):
    table = io_table(built_fmus[name])
    assert table in README, f"README's I/O table of {name} is out of date; expected:\n{table}"


def test_readme_has_the_two_commands_and_ci_runs_the_test_command():
    block = README.split("## On a fresh machine", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"```sh\n(.+?)\n```", block, re.S)
    assert commands == ["bash scripts/main.sh", "bash scripts/test.sh"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert re.search(r"^exec bash scripts/test\.sh", ci, re.M)
    assert "pytest" in (ROOT / "scripts" / "test.sh").read_text()
