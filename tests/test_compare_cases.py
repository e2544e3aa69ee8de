"""Cases of the comparison (``studies.compare.cases``): scenarios, perturbations, printed readings."""

from __future__ import annotations

import pytest

from iwip_fmu.model.controller import PRESETS, desired_trajectory_printed, sliding_variable_printed
from iwip_fmu.model.params import DEFAULT
from iwip_fmu.orchestration.scenario import STATIC_INTERFACE, Scenario
from iwip_fmu.orchestration.studies.compare import (
    PRINTED_READINGS,
    TIMINGS,
    VARIANTS,
    Case,
    main_case,
    perturbed_cases,
    robustness_rows,
    sensitivity_rows,
)

pytestmark = pytest.mark.core


def test_main_case_per_variant_and_timing():
    for timing, times in TIMINGS.items():
        for variant in VARIANTS:
            c = main_case("paper-torque", variant, timing)
            assert (
                c.variant == variant
                and c.observer == (variant == "DO-STW")
                and c.times == times[variant]
            )


def test_scenario_dict_is_a_valid_scenario():
    c = main_case(
        "levant-acceleration",
        "DO-STW",
        "paper",
        encoder_cpr=4096,
        noise_std=0.002,
        seed=1,
        model_scale=1.2,
    )
    d = c.scenario_dict()
    sc = Scenario.from_dict(d, source="test", interface=STATIC_INTERFACE)
    assert [p.start for p in sc.pulses] == [10.5, 21.0]
    assert d["simulation"]["scheme"] == "gauss-seidel"  # the coupling scheme, not the variant
    assert d["controller"]["use_observer"] is True and d["plant"]["encoder_cpr"] == 4096
    assert d["controller"]["i2"] == d["observer"]["i2"] == pytest.approx(1.2 * DEFAULT.i2)
    assert "g" not in d["controller"]  # gravity is not part of the model mismatch
    assert "model_scale = 1.2" in c.label() and "DO-STW" in c.label()


def test_perturbations_scale_alpha1_per_preset():
    changes = {key: ch for key, _desc, ch in sensitivity_rows(False)}["alpha1-x2"]
    for preset in PRESETS:
        stw, do = perturbed_cases(preset, changes)
        assert (stw.variant, do.variant) == VARIANTS
        assert stw.alpha1 == do.alpha1 == 2.0 * PRESETS[preset].alpha1
        assert stw.times == do.times == TIMINGS["equal"]["STW"]


def test_quick_keeps_one_row_each():
    assert [r[0] for r in sensitivity_rows(True)] == ["mag-x2"]
    assert [r[0] for r in robustness_rows(True)] == ["encoder-noise"]
    assert len(sensitivity_rows(False)) == 9 and len(robustness_rows(False)) == 4


def test_printed_readings_inject_the_printed_equations():
    assert PRINTED_READINGS["eq22-printed"] == {"desired_rate": desired_trajectory_printed}
    assert PRINTED_READINGS["eq28-printed"] == {"sliding": sliding_variable_printed}
    assert (
        Case("paper-torque", False, printed="eq22-printed")
        .label()
        .endswith("printed = eq22-printed")
    )
