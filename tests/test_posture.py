"""Resting start postures (initial = "rest", bxopt.hybrid.posture): static equilibrium on the
pallet, checked by the DAE's own accelerations, by simulation, and by the toe force of a
hanging bird."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from problems import f1

import bxopt
from bxopt.backends import compiled as engine
from bxopt.config import scenario_from_dict
from bxopt.errors import InputError
from bxopt.hybrid.phases import model_spec, pack_params
from bxopt.model.side import build_model
from bxopt.params import Bird, Contact, Phase

ANGLES = ("phi1", "phi2", "phi3", "phi4")


def _resting(bird: str | Bird = "medium", slope_deg: float = 30.0, contact: str = "rigid", duration: float = 1.0,
             formulation: str = "dae") -> bxopt.Scenario:
    """An F-1 phase (the shackle held at its slope, no finger) starting at rest."""
    s = f1(formulation=formulation)
    b = bxopt.preset(bird) if isinstance(bird, str) else bird
    ph = Phase(kind="F1", duration=duration, initial="rest", contact=Contact(model=contact))
    return replace(s, bird=b, shackle=replace(s.shackle, theta=math.radians(slope_deg)), phases=(ph,))


#: A user bird between the small and medium presets.
USER_BIRD = Bird(m=(0.028, 0.075, 0.095, 1.35), L=(0.065, 0.085, 0.075, 0.055), a=0.092, b=0.054, c=0.062,
                 phi5=math.radians(37.0))


@pytest.mark.parametrize("bird, slope, contact, mode", [
    ("medium", 30.0, "rigid", "slide"), ("small", 30.0, "rigid", "slide"), ("large", 90.0, "rigid", "slide"),
    ("medium", 90.0, "none", "free"), (USER_BIRD, 30.0, "rigid", "slide"), (USER_BIRD, 90.0, "none", "free")],
    ids=["medium-lying", "small-lying", "large-against-vertical", "medium-hanging", "user-lying", "user-hanging"])
def test_rest_posture_has_zero_rates_and_accelerations(bird, slope, contact, mode):
    """At the posture the joint rates are zero and the DAE's own KKT solution gives zero
    accelerations of all nine coordinates (< 1e-10, m/s^2 and rad/s^2); on the surface
    the normal force presses (N > 0)."""
    sc = _resting(bird, slope, contact, duration=0.002)
    tr = bxopt.simulate(sc)
    assert all(tr[f"d{n}"][0] == 0.0 for n in ANGLES)
    ph = sc.phases[0]
    m = build_model(model_spec(sc, ph, mode))
    p = pack_params(m, sc, ph, sc.shackle.theta, ph.duration)
    x0 = np.asarray(m.init([tr[n][0] for n in ANGLES], [0.0] * 4, p)).ravel()
    qdd = np.asarray(m.z_init(x0, p, 0.0)).ravel()[:m.nq]
    assert np.max(np.abs(qdd)) < 1e-10
    assert (tr["contact"][0] > 0.5) == (mode == "slide")
    if mode == "slide":
        assert tr["N"][0] > 0 and abs(tr["gap"][0]) < 1e-12


@pytest.mark.parametrize("formulation", ["dae", "compiled"])
def test_rest_posture_stays_put_for_a_second(formulation):
    """Simulated for 1 s with the pallet still, the resting bird (lying on the 30 deg
    pallet, in contact) does not move: angles within 1e-9 rad, rates below 1e-9 rad/s,
    no event."""
    if formulation == "compiled" and engine.compiler() is None:
        pytest.skip("no C compiler")
    tr = bxopt.simulate(_resting(formulation=formulation))
    assert tr.t[-1] == pytest.approx(1.0)
    for n in ANGLES:
        assert np.max(np.abs(tr[n] - tr[n][0])) < 1e-9, n
        assert np.max(np.abs(tr[f"d{n}"])) < 1e-9, n
    assert [e["kind"] for e in tr.events] == []


@pytest.mark.parametrize("bird, weight", [("medium", 17.7561), ("small", None), ("large", None)])
def test_hanging_bird_toe_force_is_its_weight(bird, weight):
    """A bird hanging from the vertical shackle, its body clear of it: the toe carries the
    weight m g (medium bird 17.756 N), relative 1e-9 (the force is the KKT solution at a
    root solved to 1e-12 rad/s^2)."""
    sc = _resting(bird, 90.0, "none", duration=0.002)
    tr = bxopt.simulate(sc)
    W = sc.bird.mass * sc.g
    if weight is not None:
        assert W == pytest.approx(weight, rel=1e-6)
    F = math.hypot(tr["F_toe_x"][0], tr["F_toe_y"][0])
    assert F == pytest.approx(W, rel=1e-9)
    assert tr["F_toe_y"][0] == pytest.approx(W, rel=1e-9)


def test_rest_start_of_a_motion_law_has_no_impulse():
    """SF-2b from the resting posture (lying on the 30 deg pallet) by the 3-4-5 law: the
    start is impulse-free and the run leaves the posture smoothly."""
    from bxopt.params import Motion

    s = _resting(duration=0.1)
    ph = Phase(kind="SF2b", duration=1.0, initial="rest", contact=Contact(model="rigid"),
               motion=Motion(law="3-4-5", time=0.12), dwell=0.02)
    tr = bxopt.simulate(replace(s, phases=(ph,)))
    start = next(e for e in tr.events if e["kind"] == "phase_start")
    assert np.hypot(*start["impulse_toe_Ns"]) < 1e-12
    assert tr["contact"][0] == 1.0


def test_rest_input_errors():
    d = {"bird": {"preset": "medium"}, "phase": [{"kind": "F1", "duration": 0.1, "initial": "resting"}]}
    with pytest.raises(InputError) as e:
        scenario_from_dict(d)
    assert e.value.field == "phase[0].initial"
    d["phase"][0].update(initial="rest", contact="compliant")
    with pytest.raises(InputError) as e:
        bxopt.simulate(scenario_from_dict(d))
    assert e.value.field == "phase[0].initial" and "compliant" in str(e.value)
