"""Every shipped scenario's results.csv, pinned by SHA-256 (issue 18: "every result stays").

The checksums were taken from the FMUs and master of commit 1929917, before the redesign.
A change that moves any number of any shipped scenario, under either coupling scheme, fails
here; an issue that changes results on purpose updates this table and says so.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace

import pytest

from iwip_fmu.orchestration import Master, load_scenario

pytestmark = pytest.mark.integration

#: (scenario, coupling scheme) -> sha256 of results.csv
PINNED = {
    (
        "encoder_noise",
        "gauss-seidel",
    ): "309c313ef25e68087773f8a7b151b1609dc1084b97c55011017ebbee8687f9e0",
    ("encoder_noise", "jacobi"): "2e212da986969bf6e924371194e49b3140afc554337a7052fae19d2f61af349f",
    (
        "mismatch",
        "gauss-seidel",
    ): "def1e172ea23b051862906bd0a0cc244b88c6190289f68f36f141a7dfcf0cd59",
    ("mismatch", "jacobi"): "34b9702f3a8c765d4396a43d4fae987136ef4958b4f5335c75373478a1c1f583",
    (
        "paper_dostw",
        "gauss-seidel",
    ): "f7987aab728ca22ce1208dedfe8694e0e8874a3aa74e6bf4ca5ce33b46592c38",
    ("paper_dostw", "jacobi"): "95ca8a3593f6b08ce7c86748d99daa5d96b5b7328b4611e0a03d7db06ea4c82c",
    (
        "paper_dostw_levant",
        "gauss-seidel",
    ): "b4bd06e2d8be7a9bbcca24ec009c4c7eabb7299b5a3e6a8ce71e3f8e11c4d966",
    (
        "paper_dostw_levant",
        "jacobi",
    ): "539b22d4f57438679d0b30fbf2ef294f755561c07ed6de6e40784c5588f2a971",
    (
        "paper_stw",
        "gauss-seidel",
    ): "decc7e918d003eda48e4a0a928a35ebc2e48617c1560a4b18aa6941a1083f7bd",
    ("paper_stw", "jacobi"): "5c2e374edaf086454490bd0f69b7711518ac0a258d271d5b428a82cc97eb2e20",
    (
        "paper_stw_levant",
        "gauss-seidel",
    ): "506a3b82e21cbd049d77b72a95dd878bac8681daa726c49e6380324303fcf017",
    (
        "paper_stw_levant",
        "jacobi",
    ): "15b22c4ac70cc002bda519ab12fe8da4e9ca60dc00a409d6904e9c97eddda340",
    (
        "tilt_recovery",
        "gauss-seidel",
    ): "16faf8c2f9ded8c295446e912513095a16b482e1b0b8b9a28511e6067db5c739",
    ("tilt_recovery", "jacobi"): "1d1c04dd767f997f7a13270ca737c2705e45532ebe75f761552a69e55a5fbac9",
}


@pytest.fixture(scope="module")
def master(fmu_dir) -> Master:
    return Master(fmu_dir=fmu_dir)


@pytest.mark.parametrize("name,scheme", sorted(PINNED))
def test_results_csv_byte_identical(master, tmp_path, name, scheme):
    sc = replace(load_scenario(name), scheme=scheme)
    res = master.run(sc, out_dir=tmp_path, figure=False)
    digest = hashlib.sha256((res.out_dir / "results.csv").read_bytes()).hexdigest()
    assert digest == PINNED[(name, scheme)], f"{name} ({scheme}): results.csv changed"
