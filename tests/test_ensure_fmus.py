"""``ensure_fmus``: FMUs found in the folder are used, and FMUs built from other sources are named."""

from __future__ import annotations

import shutil
import zipfile

import pytest

import iwip_fmu.orchestration.ensure as ensure_module
from iwip_fmu.export.builder import built_from_current_sources
from iwip_fmu.orchestration.ensure import ensure_fmus
from iwip_fmu.orchestration.ssp import SSD_PATH, read_ssd

pytestmark = pytest.mark.fmu


def test_current_fmus_are_used_silently(fmu_dir, capsys):
    ensure_fmus(None, fmu_dir)
    assert capsys.readouterr().err == ""
    assert built_from_current_sources(fmu_dir / "IWIPPlant.fmu", "IWIPPlant")


def test_fmus_from_other_sources_are_named(fmu_dir, tmp_path, capsys):
    d = tmp_path / "old"
    shutil.copytree(fmu_dir, d)
    src, dst = d / "IWIPPlant.fmu", d / "IWIPPlant.tmp"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "resources/slavemodule.txt":
                data = b"iwip_plant_0000000000"  # what a build of other sources would have written
            zout.writestr(info, data)
    dst.replace(src)
    assert not built_from_current_sources(src, "IWIPPlant")
    ensure_fmus(None, d)
    err = capsys.readouterr().err
    assert "IWIPPlant.fmu" in err and "STWController.fmu" not in err and "iwip-fmu build" in err


@pytest.mark.parametrize("command", ("run", "sweep", "compare"))
def test_the_build_message_names_the_command(tmp_path, capsys, monkeypatch, command):
    built = []
    monkeypatch.setattr(ensure_module, "build_fmus", lambda target: built.append(target))
    system = read_ssd(SSD_PATH)
    ensure_fmus(system, tmp_path / "empty", command=command)
    assert built == [tmp_path / "empty"]
    err = capsys.readouterr().err
    assert err.startswith(f"iwip-fmu {command}: building the FMUs into {tmp_path / 'empty'} ...")
