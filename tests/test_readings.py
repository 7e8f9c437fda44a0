"""The thesis readings of issue 12 (bxopt/readings.py, the joint-law registry): defaults,
names and what each does."""

from __future__ import annotations

import math
import tomllib
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from problems import ROOT

import bxopt
from bxopt.config import scenario_from_dict
from bxopt.errors import InputError
from bxopt.model.laws import THESIS_STIFFNESS, thesis_stiffness_potential
from bxopt.readings import FINGER_DIRECTIONS

F1 = ROOT / "studies" / "scenarios" / "f1_table4-2.toml"
DEG = math.pi / 180


def _f1(**finger):
    d = tomllib.loads(F1.read_text())
    d["phase"][0]["finger"].pop("direction", None)
    d["phase"][0]["finger"].update(finger)
    d["solver"]["formulation"] = "compiled"
    return scenario_from_dict(d)


def test_the_f1_body_moves_toward_the_pivot_under_the_default_direction():
    """The default finger reading pushes the body centre toward the pivot (X falls, as the
    thesis's Xc 0.127 -> 0.0478 m); the printed 30 deg pushes it away."""
    s = _f1()
    assert s.phases[0].finger.direction == pytest.approx(210 * DEG)
    tr = bxopt.simulate(s)
    end = tr.t <= s.phases[0].finger.start + s.phases[0].finger.duration + 1e-12
    assert tr["J5x"][end][-1] < tr["J5x"][0] - 0.01           # by more than a centimetre
    old = bxopt.simulate(_f1(direction="as-printed"))
    assert old["J5x"][end][-1] > old["J5x"][0]


def test_default_rest_angles_are_the_equilibria_for_hock_and_knee():
    s = bxopt.load_scenario(F1)
    phi0 = s.phases[0].initial.phi
    assert s.joints.rest == pytest.approx((phi0[0], 80 * DEG, 120 * DEG, phi0[3]))
    d = tomllib.loads(F1.read_text())
    d["joints"]["rest"] = "initial"
    assert scenario_from_dict(d).joints.rest == pytest.approx(phi0)


@pytest.mark.parametrize("key,value", [("direction", "sideways"), ("rest", "loose")])
def test_unknown_reading_is_an_input_error(key, value):
    d = tomllib.loads(F1.read_text())
    (d["phase"][0]["finger"] if key == "direction" else d["joints"])[key] = value
    with pytest.raises(InputError) as e:
        scenario_from_dict(d)
    assert key in e.value.field and "\n" not in str(e.value)


def test_printed_and_named_direction_are_not_both_given():
    d = tomllib.loads(F1.read_text())
    d["phase"][0]["finger"]["direction_deg"] = 30.0
    with pytest.raises(InputError):
        scenario_from_dict(d)
    assert set(FINGER_DIRECTIONS) == {"toward-pivot", "as-printed"}


@pytest.mark.parametrize("i", [1, 2])
def test_thesis_stiffness_law_is_the_literal_stiffness(i):
    """Away from the branch change (beyond 15 blend widths) the law's moment -dV/dphi is
    -k(phi) (phi - rest) with k the printed polynomial in the angle (AD against the
    formula to 1e-5 relative: the logistic weight's tail, ~exp(-d / blend) at d >= 15 blend)."""
    eq, lo, hi = THESIS_STIFFNESS[i]
    phi, rest = ca.SX.sym("phi"), ca.SX.sym("rest")
    V = thesis_stiffness_potential(i, phi, 0.0, rest, 0.02)
    M = ca.Function("M", [phi, rest], [-ca.gradient(V, phi)])
    for ang, r in ((eq - 0.6, eq), (eq + 0.3, eq), (eq - 0.5, eq - 0.9)):
        c = lo if ang < eq else hi
        k = np.polyval(c, ang)
        assert float(M(ang, r)) == pytest.approx(-k * (ang - r), rel=1e-5, abs=1e-12)
    # at the F-1 angles the literal stiffness is the 0.66 (hock) and 36.8 (knee) N m/rad
    f1_angle = {1: 58.38 * DEG, 2: 55.27 * DEG}[i]
    assert np.polyval(lo, f1_angle) == pytest.approx({1: 0.664, 2: 36.82}[i], abs=5e-3)


def test_printed_velocities_need_the_dae_path():
    s = bxopt.load_scenario(ROOT / "studies" / "scenarios" / "sf2b_contact_table3-5_printed.toml")
    with pytest.raises(InputError) as e:
        bxopt.simulate(replace(s, solver=replace(s.solver, formulation="compiled")))
    assert "initial.dq" in e.value.field


def test_resting_bird_under_the_default_readings_carries_its_weight_and_fc1_is_the_legs():
    """The medium bird hanging at rest from the vertical shackle (``initial = "rest"``, the
    default rest angles): the toe carries the weight m g = 17.756 N (relative 1e-9: the
    KKT solution at a posture solved to 1e-12), and the thesis's Fc1 = F_toe - F_body is
    the legs' weight (m1 + m2 + m3) g only (Table 3-4's constraint force, bxopt.model.forces)."""
    from bxopt.params import Phase

    s = bxopt.load_scenario(F1)
    ph = Phase(kind="F1", duration=0.002, initial="rest")
    s = replace(s, shackle=replace(s.shackle, theta=90 * DEG), phases=(ph,))
    assert s.joints.rest == pytest.approx((15 * DEG, 80 * DEG, 120 * DEG, 4.89 * DEG))
    tr = bxopt.simulate(s)
    W = s.bird.mass * s.g
    assert W == pytest.approx(17.756, abs=5e-4)
    assert math.hypot(tr["F_toe_x"][0], tr["F_toe_y"][0]) == pytest.approx(W, rel=1e-9)
    legs = sum(s.bird.m[:3]) * s.g
    assert tr["Fc1_mag"][0] == pytest.approx(legs, rel=1e-9)
    assert tr["Fc1_y"][0] == pytest.approx(legs, rel=1e-9)
