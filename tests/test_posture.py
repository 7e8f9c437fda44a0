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


#: Population sizes (``bxopt.sweep.bird_of_size``) of studies/bird_population.py's birds for
#: which the posture search failed (0.868, 0.860, 1.000: Newton on the free equations at a
#: minimum on the surface) or ended 190-2800 deg from the rest angles (0.691, 0.446, 0.512,
#: 0.685, 0.724) before the settling steps; 0.5 and 0.0 as ordinary birds.
HARD_SIZES = (0.8680602371493602, 0.8602901143335271, 0.999877452830549, 0.6907630750475499, 0.4464806299534342,
              0.5115309147824133, 0.6852755797677119, 0.7236094373825062, 0.5, 0.0)


@pytest.mark.parametrize("size", HARD_SIZES, ids=[f"s{s:.3f}" for s in HARD_SIZES])
def test_population_birds_find_a_posture_near_their_rest_angles(size):
    """Each bird of the population (lying on the 30 deg pallet, rigid contact, the joints'
    rest angles the thesis's equilibria) has a resting posture: on the surface, pressing,
    with zero accelerations of the DAE (< 1e-10), and every joint within 120 deg of its
    rest angle (the 200 birds of the study lie within 50-110 deg of theirs)."""
    from bxopt.sweep import bird_of_size

    b = bird_of_size(size)
    bird = Bird(m=tuple(b["m"]), L=tuple(b["L"]), a=b["a"], b=b["b"], c=b["c"], phi5=math.radians(b["phi5_deg"]))
    sc = _resting(bird, 30.0, "rigid", duration=0.002)
    sc = replace(sc, joints=replace(sc.joints, rest=tuple(math.radians(a) for a in (15.0, 80.0, 120.0, 4.89))))
    tr = bxopt.simulate(sc)
    phi = np.array([tr[n][0] for n in ANGLES])
    assert np.max(np.abs(np.degrees(phi - np.asarray(sc.joints.rest)))) < 120.0
    ph = sc.phases[0]
    m = build_model(model_spec(sc, ph, "slide"))
    p = pack_params(m, sc, ph, sc.shackle.theta, ph.duration)
    x0 = np.asarray(m.init(phi, [0.0] * 4, p)).ravel()
    assert np.max(np.abs(np.asarray(m.z_init(x0, p, 0.0)).ravel()[:m.nq])) < 1e-10
    assert tr["N"][0] > 0 and abs(tr["gap"][0]) < 1e-12


@pytest.mark.parametrize("size", (0.0, 0.5, 0.999877452830549))
def test_newtons_minimizations_give_ipopts_postures(size, monkeypatch):
    """The posture's minimizations by Newton on their KKT equations (``_Kkt``) reach the
    postures IPOPT reaches (to 1e-12 rad, the same mode), and on these birds IPOPT is not
    called at all (Newton's minima are all accepted)."""
    import casadi as ca

    from bxopt.hybrid import posture
    from bxopt.sweep import bird_of_size

    b = bird_of_size(size)
    bird = Bird(m=tuple(b["m"]), L=tuple(b["L"]), a=b["a"], b=b["b"], c=b["c"], phi5=math.radians(b["phi5_deg"]))
    sc = _resting(bird, 30.0, "rigid", duration=0.002)
    sc = replace(sc, joints=replace(sc.joints, rest=tuple(math.radians(a) for a in (15.0, 80.0, 120.0, 4.89))))
    ph = sc.phases[0]
    specs = {m: model_spec(sc, ph, m) for m in ("free", "slide")}
    p = pack_params(build_model(specs["free"]), sc, ph, sc.shackle.theta, ph.duration)
    calls = []
    plain = ca.Function.__call__
    monkeypatch.setattr(ca.Function, "__call__", lambda f, *a, **k: calls.append(f.name()) or plain(f, *a, **k))
    newton = posture.rest_posture(specs, p, np.asarray(sc.joints.rest), "rigid", "phase[0].initial")
    assert "rest_kkt_c" in calls and "rest_min" not in calls
    monkeypatch.setattr(posture._Kkt, "minimum", lambda self, x, par, bounded, on_first=False: None)
    ipopt = posture.rest_posture(specs, p, np.asarray(sc.joints.rest), "rigid", "phase[0].initial")
    assert "rest_min" in calls
    assert newton.mode == ipopt.mode == "slide"
    assert np.max(np.abs(np.subtract(newton.phi, ipopt.phi))) < 1e-12
