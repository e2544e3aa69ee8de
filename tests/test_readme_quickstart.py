"""The README's Python quickstart runs as written, from an empty folder."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_readme_is_short_and_has_the_two_commands():
    assert len(README.splitlines()) <= 150
    assert "bash scripts/main.sh" in README and "bash scripts/test.sh" in README
    assert "../shared" not in README  # the paper is cited by title


@pytest.mark.parametrize("n", range(len(re.findall(r"```python\n", README))))
def test_python_block_runs(n, tmp_path, monkeypatch):
    block = re.findall(r"```python\n(.*?)```", README, re.S)[n]
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(block, f"README.md python block {n}", "exec"), scope)
    if "res" in scope:
        assert scope["res"].metrics["upright"] is True
        assert (tmp_path / "out" / "paper_dostw" / "results.csv").is_file()
    if "theta1" in scope:
        assert (
            0.05 < scope["theta1"] < 0.0501
        )  # 1 ms from 0.05 rad with no torque: gravity tips it further
