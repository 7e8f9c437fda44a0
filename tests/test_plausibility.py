"""Types, degenerate values and implausible inputs: one-line errors in the file's words
(``_deg`` keys in degrees, ``[head]`` keys as head.*), warnings with stated ranges, and
the run limits checked before any integration."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from problems import F1_TOML

import bxopt
from bxopt import InputError, scenario_from_dict
from bxopt.plausibility import RANGES, check_run_size, warnings

ROOT = Path(__file__).resolve().parents[1]
THREE = ROOT / "studies" / "scenarios" / "three_functions_table4-2.toml"
WALLS = ROOT / "studies" / "scenarios" / "sf2a_walls_table4-2.toml"


def _d(path=THREE) -> dict:
    return tomllib.loads(path.read_text())


def _err(d: dict) -> InputError:
    with pytest.raises(InputError) as e:
        scenario_from_dict(d)
    return e.value


def test_deg_key_reported_in_degrees():
    d = _d()
    d["shackle"]["theta_deg"] = 1000.0
    e = _err(d)
    assert e.field == "shackle.theta_deg" and str(e) == "shackle.theta_deg: must be in [-90, 90] deg, got 1000"
    d = _d()
    d["joints"]["rest_deg"] = [15.0, 80.0, 120.0, 4.89]    # the file uses the default reading
    d["joints"]["rest_deg"][2] = 1500.0
    assert str(_err(d)).startswith("joints.rest_deg[2]: must be in [-360, 360] deg, got 1500")
    d = _d()
    d["phase"][1]["initial"]["dphi"][0] = 1e6
    assert _err(d).field == "phase[1].initial.dphi[0]"


def test_head_keys_named_head():
    d = _d()
    d["head"] = {"k": -1.0}
    assert _err(d).field == "head.k"


@pytest.mark.parametrize("edit, field, words", [
    (lambda d: d["bird"].update(preset=["medium"]), "bird.preset", "must be a string"),
    (lambda d: d["joints"].update(law=["linear"]), "joints.law", "must be a string"),
    (lambda d: d["phase"][0].update(duration=1e-12), "phase[0].duration", "[1e-06, 100]"),
    (lambda d: d["phase"][1].update(L_t=0.0, L_b=0.0), "phase[1].L_t", "degenerate"),
    (lambda d: d["phase"][0].update(contact_params={"max_contacts": 2.5}), "phase[0].contact_params.max_contacts",
     "whole number"),
    (lambda d: d["bird"].update(I={}), "bird.I", "must be a list"),
    (lambda d: d["bird"].update(I=[]), "bird.I", "4 entries"),
    (lambda d: d.update(title=["a"]), "title", "must be a string"),
    (lambda d: d["phase"][0].update(name={"a": 1}), "phase[0].name", "must be a string"),
    (lambda d: d["phase"][0]["finger"].update(profile="none"), "phase[0].finger.peak", "no effect"),
    (lambda d: d["shackle"].update(D=10 ** 400), "shackle.D", "finite"),
])
def test_types_and_degenerate_values(edit, field, words):
    d = _d()
    edit(d)
    e = _err(d)
    assert e.field == field and words in e.message, str(e)


def test_walls_inside_the_body_blame_the_walls():
    d = _d(WALLS)
    d["phase"][0]["walls"] = [0.01, 0.01]
    s = scenario_from_dict(d)
    with pytest.raises(InputError) as e:
        bxopt.simulate(s)
    assert e.value.field == "phase[0].walls" and "widen the walls" in e.value.message


def test_stiff_joint_refused_before_integration():
    d = _d()
    d["joints"]["k"] = [1e9, 0.8, 0.8, 0.1]
    s = scenario_from_dict(d)
    with pytest.raises(InputError) as e:
        check_run_size(s)
    assert e.value.field == "joints.k[0]" and "max_run_steps" in e.value.message
    d["solver"]["max_run_steps"] = 10 ** 8       # the user may raise the limit
    check_run_size(scenario_from_dict(d))


def test_samples_limit_checked_up_front():
    d = _d(F1_TOML)
    d["phase"][0]["duration"] = 100.0
    d["solver"]["output_dt"] = 1e-6
    with pytest.raises(InputError) as e:
        bxopt.simulate(scenario_from_dict(d))
    assert e.value.field == "solver.output_dt" and "max_samples" in e.value.message


def test_shipped_scenarios_have_no_warnings():
    for f in sorted((ROOT / "studies" / "scenarios").glob("*.toml")):
        assert warnings(bxopt.load_scenario(f)) == [], f.name


@pytest.mark.parametrize("edit, words", [
    (lambda d: d["bird"].update(m=[1e8, 1e8, 1e8, 1e9]), "bird mass"),
    (lambda d: d["bird"].update(a=10.0, b=10.0, c=10.0), "bird.a"),
    (lambda d: d["bird"].update(a=1e-9, b=1e-9, c=1e-9), "body density"),
    (lambda d: d["bird"].update(I=[1e-20] * 4), "bird.I[0] / default"),
    (lambda d: d["phase"][1]["initial"].update(dphi=[1000.0, 0.0, 0.0, 0.0]), "phase[1].initial.dphi[0]"),
    (lambda d: d["shackle"].update(D=1e-9), "shackle.D"),
    (lambda d: d["phase"][1].update(L_t=-0.17), "phase[1].L_t = -0.17 m is negative"),
    (lambda d: d["phase"][0]["finger"].update(start=0.5), "after the phase ends"),
    (lambda d: d["phase"][0]["finger"].update(start=0.2), "cut off"),
    (lambda d: d.update(phase=d["phase"] + [dict(d["phase"][0])]), "after an SF2b"),
])
def test_implausible_inputs_warn_with_range(edit, words):
    d = _d()
    edit(d)
    ws = warnings(scenario_from_dict(d))
    assert any(words in w for w in ws), ws


def test_ranges_are_ordered():
    for k, (lo, hi, _, _) in RANGES.items():
        assert lo < hi, k
