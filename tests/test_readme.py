"""The README documents what the code does: the two fresh-machine commands, CI; fmus/README.md the FMUs' I/O tables."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from iwip_fmu.export.docs import fmus_readme, io_table
from iwip_fmu.model.variables import SPECS

pytestmark = pytest.mark.core

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


FMUS_README = ROOT / "fmus" / "README.md"


def test_fmus_readme_is_the_generated_one():
    """fmus/README.md is exactly what ``python -m iwip_fmu.export.docs`` writes from the tables."""
    assert FMUS_README.read_text() == fmus_readme(), (
        "fmus/README.md is out of date: run python -m iwip_fmu.export.docs"
    )


@pytest.mark.parametrize("name", sorted(SPECS))
def test_fmus_readme_has_one_row_per_variable_with_its_unit(name):
    table = io_table(SPECS[name])
    assert table in FMUS_README.read_text()
    for v in SPECS[name].variables:
        row = next(line for line in table.splitlines() if line.startswith(f"| `{v.name}` |"))
        assert f"| {v.unit or '-'} |" in row and v.description in row


def test_readme_holds_no_generated_io_table():
    assert "| variable | causality |" not in README
    assert "fmus/README.md" in README, "the README should link the FMUs' I/O tables"


def test_readme_has_the_two_commands_and_ci_runs_the_test_command():
    block = README.split("## On a fresh machine", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"```sh\n(.+?)\n```", block, re.S)
    assert commands == ["bash scripts/main.sh", "bash scripts/test.sh"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert re.search(r"^exec bash scripts/test\.sh", ci, re.M)
    assert "pytest" in (ROOT / "scripts" / "test.sh").read_text()
