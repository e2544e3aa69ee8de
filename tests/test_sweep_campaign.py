"""Campaign model and file validation: cases deterministic and paired per variant, targets
(presets, relative axes, integers), the [[variant]] / [[scheme]] spellings, errors that name
the file, the key and what was expected."""

from __future__ import annotations

import pytest

from iwip_fmu.orchestration.studies.sweep import (
    CampaignError,
    Variant,
    campaign_from_dict,
    load_campaign,
)

pytestmark = pytest.mark.integration

SMOKE = "smoke"


@pytest.fixture(scope="module")
def campaign(fmu_dir):
    return load_campaign(SMOKE)


def test_cases_deterministic_and_paired(campaign):
    a, b = campaign.cases(), campaign.cases()
    assert [(c.case, c.seed, c.inputs, c.key) for c in a] == [
        (c.case, c.seed, c.inputs, c.key) for c in b
    ]
    for stw, do in zip(a[0::2], a[1::2]):  # both schemes of a point: same draws and noise seed
        assert (stw.scheme, do.scheme) == ("STW", "DO-STW")
        assert stw.inputs == do.inputs and stw.seed == do.seed
        assert stw.scenario.value("plant", "seed") == stw.seed
        assert stw.scenario.value("controller", "use_observer") is False
        assert do.scenario.value("controller", "use_observer") is True
    assert len({c.seed for c in a}) == 10  # one seed per point


@pytest.mark.parametrize(
    "patch, expect",
    [
        ({"bogus": 1}, "top level: unknown key 'bogus'"),
        ({"base": "no_such_scenario"}, "base: expected a shipped scenario name"),
        (
            {"axis": [{"name": "plant.mass", "values": [1.0]}]},
            "component 'plant' has no variable 'mass'",
        ),
        ({"axis": [{"name": "plant.theta1", "values": [1.0]}]}, "expected a parameter or input"),
        (
            {"axis": [{"name": "plant.m", "dist": "gauss", "mean": 1.0}]},
            "dist: expected one of uniform, normal, choice",
        ),
        (
            {
                "axis": [{"name": "plant.m", "dist": "uniform", "low": 2.0, "high": 1.0}],
                "samples": 2,
            },
            "high: expected a number > low",
        ),
        (
            {"axis": [{"name": "plant.m", "dist": "uniform", "low": 1.0, "high": 2.0}]},
            "samples: missing key",
        ),
        ({"axis": [{"name": "plant.m", "values": []}]}, "values: expected a non-empty list"),
        (
            {"axis": [{"name": "push.3.magnitude", "values": [1.0]}]},
            "expects pulse #3, but the scenario (base + [scenario]) has 2",
        ),
        (
            {"axis": [{"name": "push.start", "values": [0.5, 40.0]}]},
            "case 1 (default, push.start = 40): ",
        ),
        ({"axis": [{"name": "plant.m", "values": ["heavy"]}]}, "[plant] m: expected a number"),
        (
            {"scheme": [{"name": "A", "overrides": {"controller.use_observe": True}}]},
            "did you mean 'use_observer'",
        ),
        ({"scheme": [{"name": "A"}, {"name": "A"}]}, "expected a unique scheme name"),
        ({"summary": {"versus": ["nope"]}}, "[summary] versus: expected a list of columns"),
        (
            {"scenario": {"simulation": {"stop_time": 5.0}}},
            "[[pulse]] #1 start: expected a time <= stop_time",
        ),
    ],
)
def test_validation_errors_name_file_and_key(tmp_path, fmu_dir, patch, expect):
    d = {"base": "paper_dostw", "seed": 1, **patch}
    src = str(tmp_path / "camp.toml")
    with pytest.raises(CampaignError) as ei:
        camp = campaign_from_dict(d, source=src, base_dir=tmp_path)
        camp.cases()
    msg = str(ei.value)
    assert msg.startswith(src) and expect in msg, msg


def test_shipped_campaigns_load_with_sane_sizes(fmu_dir):
    sizes = {n: load_campaign(n) for n in ("smoke", "gain_map", "dfki_robustness")}
    assert sizes["smoke"].n_cases == 20
    for name, c in sizes.items():
        cases = c.cases()
        assert len(cases) == c.n_cases <= 1000, name
        # 30 s of simulation ~ 1 s of master time: keep every campaign under ~15 min on one core
        assert c.n_cases * cases[0].scenario.stop_time / 30.0 < 900, name
    dfki = sizes["dfki_robustness"]
    rows = [c.row_inputs() for c in dfki.cases()]
    assert all(0.75 <= r["plant.m"] <= 1.25 and 0 <= r["plant.delay_steps"] <= 40 for r in rows)
    assert dfki.variants == (
        Variant("STW", {"controller.use_observer": False}),
        Variant("DO-STW", {"controller.use_observer": True}),
    )


def test_targets_presets_relative_and_integers(tmp_path, fmu_dir):
    from iwip_fmu.model.controller import PRESETS
    from iwip_fmu.model.params import DEFAULT

    d = {
        "base": "paper_dostw",
        "seed": 5,
        "samples": 3,
        "overrides": {"plant.tau_max": 5.0, "simulation.stop_time": 25.0},
        "scheme": [
            {"name": "printed"},
            {"name": "levant", "overrides": {"controller.preset": "levant-acceleration"}},
        ],
        "axis": [
            {
                "name": "scale",
                "targets": ["plant.m", "plant.M"],
                "relative": True,
                "dist": "uniform",
                "low": 0.75,
                "high": 1.25,
            },
            {"name": "push.2.magnitude", "relative": True, "values": [2.0]},
            {
                "name": "plant.delay_steps",
                "dist": "normal",
                "mean": 20.0,
                "std": 10.0,
                "low": 0.0,
                "high": 40.0,
            },
            {"name": "plant.encoder_cpr", "dist": "choice", "values": [0, 4096], "weights": [1, 3]},
        ],
    }
    camp = campaign_from_dict(d, source=str(tmp_path / "t.toml"), base_dir=tmp_path)
    cases = camp.cases()
    assert len(cases) == 6
    for c in cases:
        sc = c.scenario
        f = c.inputs["scale"]
        assert 0.75 <= f <= 1.25
        assert sc.value("plant", "m") == pytest.approx(DEFAULT.m * f) and sc.value(
            "plant", "M"
        ) == pytest.approx(DEFAULT.M * f)
        assert [p.magnitude for p in sc.pulses] == [
            0.5,
            1.0,
        ]  # only the 2nd push, relative to its 0.5 N.m
        assert (
            isinstance(sc.value("plant", "delay_steps"), int)
            and 0 <= sc.value("plant", "delay_steps") <= 40
        )
        assert sc.value("plant", "encoder_cpr") in (0, 4096)
        assert sc.value("plant", "tau_max") == 5.0 and sc.stop_time == 25.0
        assert c.inputs["plant.delay_steps"] == sc.value(
            "plant", "delay_steps"
        )  # the column holds the applied integer
        g = PRESETS["paper-torque" if c.scheme == "printed" else "levant-acceleration"]
        assert sc.value("controller", "k1") == g.k1 and sc.value("controller", "k2") == g.k2
    assert cases[0].inputs == cases[1].inputs and cases[0].inputs != cases[2].inputs


def test_variant_is_the_new_spelling_of_scheme(tmp_path, fmu_dir):
    """[[variant]] and the shipped files' [[scheme]] give the same cases; both at once is an error."""
    base = {
        "base": "paper_dostw",
        "seed": 2,
        "axis": [{"name": "push.magnitude", "values": [1.0, 3.0]}],
    }
    tabs = [
        {"name": "STW", "overrides": {"controller.use_observer": False}},
        {"name": "DO-STW", "overrides": {"controller.use_observer": True}},
    ]
    src = str(tmp_path / "v.toml")
    old = campaign_from_dict({**base, "scheme": tabs}, source=src, base_dir=tmp_path)
    new = campaign_from_dict({**base, "variant": tabs}, source=src, base_dir=tmp_path)
    assert old.variants == new.variants and [v.name for v in new.variants] == ["STW", "DO-STW"]
    assert [(c.key, c.variant, c.inputs) for c in old.cases()] == [
        (c.key, c.variant, c.inputs) for c in new.cases()
    ]
    assert [c.row_inputs()["scheme"] for c in new.cases()] == [
        "STW",
        "DO-STW",
    ] * 2  # the table's column
    with pytest.raises(CampaignError, match="not both"):
        campaign_from_dict(
            {**base, "scheme": tabs, "variant": tabs},
            source=src,
            base_dir=tmp_path,
        )
    with pytest.raises(
        CampaignError, match=r"\[\[variant\]\] #2 name: expected a unique variant name"
    ):
        campaign_from_dict({**base, "variant": [tabs[0], tabs[0]]}, source=src, base_dir=tmp_path)
    one = campaign_from_dict(base, source=src, base_dir=tmp_path)
    assert [v.name for v in one.variants] == ["default"] and one.n_cases == 2


def test_relative_axis_without_fmus_uses_table_i(tmp_path):
    """No FMU built (a folder without FMUs): the declared interface validates the campaign and a
    relative axis on a Table I parameter multiplies its Table I value."""
    from iwip_fmu.model.params import DEFAULT

    d = {
        "base": "paper_dostw",
        "seed": 9,
        "axis": [{"name": "plant.m", "relative": True, "values": [0.5, 2.0]}],
    }
    camp = campaign_from_dict(d, source=str(tmp_path / "r.toml"), base_dir=tmp_path)
    assert [c.scenario.value("plant", "m") for c in camp.cases()] == [
        0.5 * DEFAULT.m,
        2.0 * DEFAULT.m,
    ]
    # not a Table I parameter and not set by the base scenario: the declared start value (max_step = 1 ms)
    d2 = {**d, "axis": [{"name": "plant.max_step", "relative": True, "values": [0.5]}]}
    camp = campaign_from_dict(d2, source=str(tmp_path / "r.toml"), base_dir=tmp_path)
    assert "max_step" not in camp.base_dict.get("plant", {})
    assert camp.cases()[0].scenario.value("plant", "max_step") == 0.5 * 1e-3
    bad = {
        "base": "paper_dostw",
        "seed": 9,
        "axis": [{"name": "controller.preset", "relative": True, "values": [1.0]}],
    }
    with pytest.raises(CampaignError, match="relative = true needs numeric targets"):
        campaign_from_dict(bad, source=str(tmp_path / "r.toml"), base_dir=tmp_path)
