"""The machine cycle: motion laws against their closed forms, the start, stop and dwell,
the energy balance over a whole cycle, the scenario keys and their errors."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from problems import PHI_F1, f1

import bxopt
from bxopt.config import scenario_from_dict
from bxopt.errors import InputError
from bxopt.model.lagrange import Sym
from bxopt.model.laws import MOTION_LAWS, motion_param_names, shackle_angle
from bxopt.params import Initial, Motion, Phase

TWO_PI = 2 * math.pi


def _closed(law: str, x: np.ndarray):
    """(f, f', f'') of the normalized laws on tau in [0, 1], written out independently."""
    if law == "constant-rate":
        return x, np.ones_like(x), np.zeros_like(x)
    if law == "cycloidal":
        return (x - np.sin(TWO_PI * x) / TWO_PI, 1 - np.cos(TWO_PI * x), TWO_PI * np.sin(TWO_PI * x))
    if law in ("3-4-5", "servo"):
        return (10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5, 30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4,
                60 * x - 180 * x ** 2 + 120 * x ** 3)
    raise KeyError(law)


def _trig_accel(law: str, x: np.ndarray) -> np.ndarray:
    """The defining acceleration of the modified trapezoid and modified sine (Norton, Cam
    Design and Manufacturing Handbook: peak factors C_a = 4.8881 and 5.5280)."""
    q = 4 * math.pi
    if law == "modified-trapezoid":
        A = 4.8881
        return A * np.piecewise(x, [x < 1 / 8, (x >= 1 / 8) & (x < 3 / 8), (x >= 3 / 8) & (x < 5 / 8),
                                    (x >= 5 / 8) & (x < 7 / 8), x >= 7 / 8],
                                [lambda u: np.sin(q * u), 1.0, lambda u: np.cos(q * (u - 3 / 8)), -1.0,
                                 lambda u: -np.cos(q * (u - 7 / 8))])
    A = 5.5280
    return A * np.piecewise(x, [x < 1 / 8, (x >= 1 / 8) & (x < 7 / 8), x >= 7 / 8],
                            [lambda u: np.sin(q * u), lambda u: np.cos(q / 3 * (u - 1 / 8)),
                             lambda u: -np.cos(q * (u - 7 / 8))])


def _law_functions(law: str, coeffs=()):
    """theta(t), its rate and acceleration by AD, for theta0 = 0.3 rad, travel 1.1 rad,
    t_motion 0.12 s: the model's own expression (bxopt.model.laws.shackle_angle)."""
    names = ("theta0", "omega", "T") + motion_param_names(law, len(coeffs))
    P = Sym(names)
    t = ca.SX.sym("t")
    th = shackle_angle(law, len(coeffs), t, P)
    d1 = ca.jacobian(th, t)
    d2 = ca.jacobian(d1, t)
    f = ca.Function("f", [t, P.vec], [th, d1, d2])
    vals = {"theta0": 0.3, "omega": 1.1 / 0.12, "T": 1.0, "travel": 1.1, "t_motion": 0.12, "hold": 0.0}
    vals.update({f"mc{j}": c for j, c in enumerate(coeffs)})
    p = np.array([vals[n] for n in names])
    return f, p, vals


@pytest.mark.parametrize("law", ["constant-rate", "cycloidal", "3-4-5", "servo"])
def test_law_angle_rate_acceleration_closed_form(law):
    """theta, theta' and theta'' of the model's expression (AD) against the closed forms
    at 101 points of the motion, to round-off (1e-12 relative to their scales)."""
    f, p, v = _law_functions(law)
    Tm, h = v["t_motion"], v["travel"]
    x = np.linspace(0, 1, 101)
    out = np.array([[float(o) for o in f(xi * Tm, p)] for xi in x])
    s, ds, dds = _closed(law, x)
    assert np.max(np.abs(out[:, 0] - (0.3 + h * s))) < 1e-12
    assert np.max(np.abs(out[:, 1] - h * ds / Tm)) < 1e-12 * h / Tm
    assert np.max(np.abs(out[:, 2] - h * dds / Tm ** 2)) < 1e-9 * h / Tm ** 2


@pytest.mark.parametrize("law", ["modified-trapezoid", "modified-sine"])
def test_piecewise_laws_against_their_acceleration(law):
    """The modified trapezoid and sine: the AD acceleration equals the defining piecewise
    acceleration with the handbook's peak factor (printed to 4 decimals: 1e-4 relative),
    the displacement reaches the travel, and the rate is the integral of the acceleration
    (trapezoid rule on 4001 points: 1e-6)."""
    f, p, v = _law_functions(law)
    Tm, h = v["t_motion"], v["travel"]
    x = np.linspace(0, 1, 4001)
    out = np.array([[float(o) for o in f(xi * Tm, p)] for xi in x])
    a_ref = _trig_accel(law, x) * h / Tm ** 2
    assert np.max(np.abs(out[:, 2] - a_ref)) < 1e-4 * np.max(np.abs(a_ref))
    assert out[-1, 0] == pytest.approx(0.3 + h, abs=1e-12)
    rate = np.concatenate([[0.0], np.cumsum(0.5 * (out[1:, 2] + out[:-1, 2]) * np.diff(x * Tm))])
    assert np.max(np.abs(rate - out[:, 1])) < 1e-6 * np.max(out[:, 1])


@pytest.mark.parametrize("law", [n for n, lw in MOTION_LAWS.items() if lw.finite_acceleration])
def test_finite_acceleration_laws_start_and_stop_at_rest(law):
    """Rate zero at both ends (and the acceleration zero there for the laws that have it
    so), the travel reached, and with hold = 1 (the dwell) the end angle at rest."""
    coeffs = (0.2, 0.9) if law == "servo" else ()
    f, p, v = _law_functions(law, coeffs)
    Tm = v["t_motion"]
    for t in (0.0, Tm):
        th, d1, d2 = (float(o) for o in f(t, p))
        assert abs(d1) < 1e-12 * v["travel"] / Tm
        assert abs(d2) < 1e-9 * v["travel"] / Tm ** 2
    assert float(f(Tm, p)[0]) == pytest.approx(0.3 + v["travel"], abs=1e-12)
    ph = np.array(p)
    names = ("theta0", "omega", "T") + motion_param_names(law, len(coeffs))
    ph[names.index("hold")] = 1.0
    for t in (0.0, 0.05, 0.3):
        th, d1, _ = (float(o) for o in f(t, ph))
        assert th == pytest.approx(0.3 + v["travel"], abs=1e-12) and d1 == 0.0


def test_servo_is_a_bezier_curve():
    """The servo law against a direct Bernstein sum of its control points."""
    c = (0.1, 0.4, 0.8)
    f, p, v = _law_functions("servo", c)
    b = [0, 0, 0, *c, 1, 1, 1]
    n = len(b) - 1
    for x in (0.1, 0.37, 0.8):
        ref = sum(b[k] * math.comb(n, k) * x ** k * (1 - x) ** (n - k) for k in range(n + 1))
        assert float(f(x * v["t_motion"], p)[0]) == pytest.approx(0.3 + v["travel"] * ref, abs=1e-13)


# --------------------------------------------------------------------------- scenarios

def _sf2b_cycle(law: str, dwell: float = 0.08, contact: str = "none", **solver) -> bxopt.Scenario:
    """F-1's start angles tipped by a motion law from 30 deg to vertical in 0.12 s, then
    held (the issue's SF-2b with a stop and a dwell)."""
    s = f1(**solver)
    from bxopt.params import Contact

    ph = Phase(kind="SF2b", duration=1.0, initial=Initial(phi=PHI_F1), motion=Motion(law=law, time=0.12),
               dwell=dwell, contact=Contact(model=contact))
    return replace(s, phases=(ph,))


def test_motion_resolves_travel_time_and_duration():
    """SF2b's default travel is to vertical; omega is the shorthand time = travel / omega;
    duration = time + dwell."""
    s = f1()
    ph = Phase(kind="SF2b", duration=1.0, omega=8.73, initial=Initial(phi=PHI_F1), motion=Motion(law="cycloidal"))
    r = replace(s, phases=(ph,)).phases[0]
    assert r.motion.travel == pytest.approx(math.pi / 3)
    assert r.motion.time == pytest.approx(math.pi / 3 / 8.73)
    assert r.dwell == bxopt.hybrid.cycle.DEFAULT_DWELL
    assert r.duration == pytest.approx(r.motion.time + r.dwell)
    assert r.omega == 0.0


@pytest.mark.parametrize("law", ["constant-rate", "cycloidal"])
@pytest.mark.parametrize("formulation", ["dae", "compiled"])
def test_energy_balance_over_the_cycle_with_the_dwell(law, formulation):
    """E - E0 + W_diss - W_in + W_events = 0 over the motion, the stop and the dwell: the
    pallet's input power integrated as a quadrature; the stop's impact enters W_events
    (by exactly its kinetic energy removed). Tolerance 100 x reltol x the energy scale."""
    from bxopt.backends import compiled as engine

    if formulation == "compiled" and engine.compiler() is None:
        pytest.skip("no C compiler")
    tr = bxopt.simulate(_sf2b_cycle(law, reltol=1e-9, abstol=1e-11, formulation=formulation))
    stop = [e for e in tr.events if e["kind"] == "motion_stop"]
    assert len(stop) == 1 and stop[0]["t"] == pytest.approx(0.12)
    assert tr.t[-1] == pytest.approx(0.2)
    scale = np.max(np.abs(tr["T"])) + np.max(np.abs(tr["V"]))
    assert np.max(np.abs(tr["E_res"])) < 100 * 1e-9 * scale
    assert tr["W_events"][-1] == pytest.approx(stop[0]["energy_removed_J"], abs=1e-15)
    assert np.max(np.abs(tr["W_in"][-1] - tr["W_in"][tr.t > 0.12 + 1e-9])) < 1e-9   # the pallet at rest: no input
    assert np.allclose(tr["theta"][tr.t >= 0.12], math.pi / 2, atol=1e-12, rtol=0)
    if law == "constant-rate":
        assert stop[0]["energy_removed_J"] > 1e-3
    else:
        assert abs(stop[0]["energy_removed_J"]) < 1e-12


def test_constant_rate_start_has_an_impulse_and_a_smooth_law_none():
    """The constant rate's velocity step at the start is a plastic impact on the toe (an
    impulse of the order m_foot D omega); a finite-acceleration law starts at rest with no
    impulse (zero to round-off)."""
    def start(law):
        tr = bxopt.simulate(_sf2b_cycle(law, dwell=0.0))
        return next(e for e in tr.events if e["kind"] == "phase_start")

    ramp, smooth = start("constant-rate"), start("3-4-5")
    assert np.hypot(*ramp["impulse_toe_Ns"]) > 0.01
    assert np.hypot(*smooth["impulse_toe_Ns"]) < 1e-12 and abs(smooth["energy_removed_J"]) < 1e-12


def test_summary_reports_the_cycle_against_the_line_rate():
    s = _sf2b_cycle("cycloidal")
    s = replace(s, line=bxopt.params.Line(birds_per_minute=150))
    summ = bxopt.simulate(s).summary()["cycle"]
    assert summ["cycle_time_s"] == pytest.approx(0.4)
    assert summ["duration_s"] == pytest.approx(0.2)
    assert summ["duration_over_cycle_time"] == pytest.approx(0.5) and summ["fits_cycle_time"]
    assert summ["phases"][0]["law"] == "cycloidal" and summ["phases"][0]["dwell_s"] == pytest.approx(0.08)


BASE = {"bird": {"preset": "medium"}, "shackle": {"theta_deg": 30.0},
        "phase": [{"kind": "SF2b", "initial": {"phi_deg": [88.8, 69.4, 116.0, 99.0]},
                   "motion": {"law": "cycloidal", "time": 0.12}}]}


def _with(phase=None, motion=None, top=None):
    import copy

    d = copy.deepcopy(BASE)
    d["phase"][0].update(phase or {})
    d["phase"][0]["motion"].update(motion or {})
    d.update(top or {})
    return d


@pytest.mark.parametrize("change, field", [
    ({"motion": {"law": "sinusoid"}}, "phase[0].motion.law"),
    ({"phase": {"duration": 0.2}}, "phase[0].duration"),
    ({"phase": {"omega": 8.0}}, "phase[0].omega"),
    ({"motion": {"travel_deg": 70.0}}, "phase[0].motion.travel_deg"),
    ({"motion": {"coeffs": [0.5]}}, "phase[0].motion.coeffs"),
    ({"motion": {"time": -1.0}}, "phase[0].motion.time"),
    ({"motion": {"speed": 1.0}}, "phase[0].motion.speed"),
    ({"phase": {"dwell": -0.1}}, "phase[0].dwell"),
    ({"top": {"line": {"birds_per_minute": 0.0}}}, "line.birds_per_minute"),
    ({"top": {"line": {"rate": 150}}}, "line.rate"),
])
def test_motion_keys_bad_input_is_one_line(change, field):
    d = _with(**change)
    with pytest.raises(InputError) as e:
        scenario_from_dict(d)
    assert e.value.field == field and "\n" not in str(e.value)


def test_dwell_without_a_motion_and_sf2a_without_travel_are_refused():
    d = _with()
    del d["phase"][0]["motion"]
    d["phase"][0].update(duration=0.1, omega=8.0, dwell=0.1)
    with pytest.raises(InputError, match="dwell"):
        scenario_from_dict(d)
    d = {"bird": {"preset": "medium"},
         "phase": [{"kind": "SF2a", "initial": {"phi_deg": [0, 0, 0, 0]}, "motion": {"time": 0.17}}]}
    with pytest.raises(InputError) as e:
        scenario_from_dict(d)
    assert e.value.field == "phase[0].motion.travel_deg"


@pytest.mark.parametrize("formulation", ["dae", "compiled"])
def test_a_stop_that_would_pull_the_lying_body_releases_it(formulation):
    """The medium bird lying on the pallet (its resting posture) tipped 20 deg at a
    constant rate in 50 ms: at the stop the plastic map onto the flattened body's
    constraints would pull it (N impulse < 0), so the map is onto the free chain and the
    body leaves the surface; the energy balance holds across it."""
    from bxopt.backends import compiled as engine
    from bxopt.params import Contact

    if formulation == "compiled" and engine.compiler() is None:
        pytest.skip("no C compiler")
    s = f1(formulation=formulation)
    ph = Phase(kind="SF2b", duration=1.0, initial="rest", contact=Contact(model="rigid"),
               motion=Motion(law="constant-rate", time=0.05, travel=math.radians(20.0)), dwell=0.05)
    tr = bxopt.simulate(replace(s, phases=(ph,)))
    stop = next(e for e in tr.events if e["kind"] == "motion_stop")
    assert stop["released"] and stop["energy_removed_J"] > 0
    k = np.flatnonzero(tr.t > 0.05 + 1e-9)[0]
    assert tr["contact"][k - 2] == 1.0 and tr["contact"][k] == 0.0 and tr["gap"][k] > 0
    scale = np.max(np.abs(tr["T"])) + np.max(np.abs(tr["V"]))
    assert np.max(np.abs(tr["E_res"])) < 100 * s.solver.reltol * scale


def test_motion_coefficients_are_parameters_with_derivatives():
    """travel, t_motion and the servo's coefficients are entries of the model's p: the
    shackle angle channel's derivative by AD equals central differences (1e-7 relative)."""
    from bxopt.hybrid.phases import model_spec, pack_params
    from bxopt.model.side import build_model

    s = f1()
    ph = Phase(kind="SF2b", duration=1.0, initial=Initial(phi=PHI_F1),
               motion=Motion(law="servo", time=0.12, coeffs=(0.3, 0.8)), dwell=0.0)
    sc = replace(s, phases=(ph,))
    ph = sc.phases[0]
    m = build_model(model_spec(sc, ph))
    p0 = pack_params(m, sc, ph, sc.shackle.theta, ph.duration)
    idx = [m.index(n) for n in ("travel", "t_motion", "mc0", "mc1")]
    x0 = np.asarray(m.init(PHI_F1, (0.0,) * 4, p0)).ravel()
    pm = ca.MX.sym("p", p0.size)
    k = m.channel_names.index("theta")
    ys = ca.vertcat(*[m.out(x0, np.zeros(m.nz), pm, sg, np.zeros(2))[k] for sg in (0.2, 0.5, 0.9)])
    f = ca.Function("f", [pm], [ys, ca.jacobian(ys, pm)[:, idx]])
    ad = np.asarray(f(p0)[1])
    h = 1e-6
    for c, i in enumerate(idx):
        pp, pn = p0.copy(), p0.copy()
        pp[i] += h
        pn[i] -= h
        fd = (np.asarray(f(pp)[0]) - np.asarray(f(pn)[0])).ravel() / (2 * h)
        assert np.allclose(ad[:, c], fd, rtol=1e-7, atol=1e-9), (c, ad[:, c], fd)
        assert np.max(np.abs(ad[:, c])) > 1e-3


@pytest.mark.parametrize("law", ["constant-rate", "modified-trapezoid"])
def test_energy_balance_over_the_shipped_cycle(law):
    """The Table 4-2 cycle (F-1, SF-2a and SF-2b with their stops and dwells): in every
    phase E - E0 + W_diss - W_in + W_events = 0 to 1e3 x reltol x the energy scale (the
    engine's tolerance rule, tests/test_engine.py). Between phases the models differ (the
    plan view has no hock, knee or gravity): the phase_start records carry that map."""
    from problems import ROOT

    from bxopt.backends import compiled as engine

    s = bxopt.load_scenario(ROOT / "studies" / "scenarios" / f"cycle_table4-2_medium_{law}.toml")
    form = "compiled" if engine.compiler() is not None else "dae"
    tr = bxopt.simulate(replace(s, solver=replace(s.solver, formulation=form)))
    assert [p.name for p in tr.phases] == ["F1", "SF2a", "SF2b"]
    assert sum(e["kind"] == "motion_stop" for e in tr.events) == 2
    for ph in tr.phases:
        k = tr.phase == ph.name
        scale = np.max(np.abs(tr["T"][k])) + np.max(np.abs(tr["V"][k]))
        assert np.max(np.abs(tr["E_res"][k])) < 1e3 * s.solver.reltol * scale, ph.name


@pytest.mark.parametrize("law, n", [("cycloidal", 0), ("servo", 2)])
@pytest.mark.parametrize("plane", ["XY", "XZ"])
def test_motion_entries_of_p_are_declared(law, n, plane):
    """The motion laws' p entries (travel, t_motion, hold, mc..) are declared with units and
    sources in bxopt.hybrid.param_vector, like every other entry."""
    from bxopt.hybrid.param_vector import declared
    from bxopt.model.side import ModelSpec, build_model

    spec = ModelSpec(shackle_law=law, n_motion=n, plane=plane, joint_law="linear")
    m = build_model(spec)
    decl = declared(spec)
    assert set(m.names) == set(decl)
    assert {"travel", "t_motion", "hold", *(f"mc{j}" for j in range(n))} <= set(m.names)
    assert decl["t_motion"].unit == "s" and decl["travel"].unit == "rad"
