"""bxopt.names: one setter of design names for designs, sweeps, sensitivities and problem
files' [set] (bxopt.design.apply_design, bxopt.sweep, bxopt.optimize.problem)."""

import math

import pytest

from bxopt.config import read_toml, scenario_from_dict
from bxopt.design import apply_design
from bxopt.errors import InputError
from bxopt.names import name_path, parse_name, set_value
from bxopt.sweep import case_dict, parse_spec

CYCLE = "studies/scenarios/cycle_table4-2_medium_constant-rate.toml"


def test_a_copy_with_the_path_copied_and_preset_lists_written_out():
    raw = read_toml(CYCLE)
    base = scenario_from_dict(raw)
    d = set_value(raw, "bird.L[2]", 0.09, base)         # the file leaves bird.L to the preset
    assert "L" not in raw.get("bird", {}) and d["bird"]["L"][2] == 0.09
    assert d["bird"]["L"][:2] == pytest.approx(list(base.bird.L[:2]), rel=0)
    assert d["joints"] is raw["joints"]                  # untouched tables are shared
    with pytest.raises(InputError, match="the total mass needs"):
        set_value(raw, "bird.m", 2.0)                    # a derived name needs the base
    assert sum(scenario_from_dict(set_value(raw, "bird.m", 2.0, lambda: base)).bird.m) == pytest.approx(2.0)
    assert name_path("phase[1].finger.start") == ["phase", 1, "finger", "start"]
    assert parse_name("bird.L[2]") == [("bird", None), ("L", 2)]


def test_motion_time_replaces_the_omega_shorthand_in_designs_and_sweeps_alike():
    """A constant-rate phase given by omega: its motion time as a design value or as a
    sweep's parameter replaces the shorthand (travel / time), the same scenario both ways."""
    raw = read_toml(CYCLE)
    assert "omega" in raw["phase"][1]
    by_design = apply_design(raw, {"phase[1].motion.time": 0.2})
    spec = parse_spec({"base": raw, "method": "list", "parameters": {"phase[1].motion.time": {"values": [0.2]}}})
    by_sweep = scenario_from_dict(case_dict(spec, (0.2,)))
    assert by_design == by_sweep
    assert by_design.phases[1].motion.time == pytest.approx(0.2)
    assert by_design.phases[1].motion.travel == pytest.approx(math.radians(45.0))
    assert "omega" in raw["phase"][1]                    # the base dict is not changed


def test_apply_design_validates_the_base_only_when_a_preset_list_needs_it(monkeypatch):
    """The base is validated lazily: a plain key costs one validation (the result's), an
    entry of a preset's list two (the base's, to write the list out, and the result's)."""
    import bxopt.design as design

    calls = []
    real = design.scenario_from_dict
    monkeypatch.setattr(design, "scenario_from_dict", lambda d: calls.append(1) or real(d))
    raw = read_toml(CYCLE)
    apply_design(raw, {"shackle.D": 0.17, "phase[1].motion.time": 0.2})
    assert len(calls) == 1
    apply_design(raw, {"bird.L[2]": 0.09})
    assert len(calls) == 3
