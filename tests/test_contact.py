"""Body-shackle contact: events, impact, sliding with friction, release and re-contact,
and the compliant model. Tolerances follow from the solver and event tolerances."""

from dataclasses import replace

import numpy as np
import pytest
from problems import ROOT, f1, f1_rigid, lift_and_land, slide_conservative, with_contact

import bxopt
from bxopt import InputError
from bxopt.hybrid.phases import model_spec, pack_params
from bxopt.hybrid.transitions import apply_impact as impact
from bxopt.model.side import build_model


@pytest.fixture(scope="module")
def rigid():
    return bxopt.simulate(f1_rigid())


@pytest.fixture(scope="module")
def lifted():
    return bxopt.simulate(lift_and_land())


def _event_rows(tr, ev):
    """Indices of the pre- and post-event samples (two samples share the event time)."""
    k = np.nonzero(np.abs(tr.t - ev["t"]) < 1e-12)[0]
    assert k.size == 2, k
    return k[0], k[1]


def test_gap_is_zero_at_touchdown(rigid):
    """The located event's gap is zero to the solver tolerance: each refinement trial is
    an IDAS run whose positions err by ~ abstol + reltol |J5| (1e-10 + 1e-8 x 0.2 m), so
    |gap| < 10 x that = 2e-8 m; the event-time tolerance (1e-10 s x ~1 m/s) is smaller."""
    ev = [e for e in rigid.events if e["kind"] == "touchdown"]
    assert len(ev) == 1
    tol = 10 * (1e-10 + 1e-8 * 0.2)
    assert abs(ev[0]["gap_at_event_m"]) < tol
    k0, k1 = _event_rows(rigid, ev[0])
    assert abs(rigid["gap"][k0]) < tol and abs(rigid["gap"][k1]) < 1e-12
    assert np.all(rigid["gap"][:k0] > 0)  # no earlier crossing was missed on the grid


def test_touchdown_time_converges_with_tolerance():
    ref = [e["t"] for e in bxopt.simulate(f1_rigid(reltol=1e-12, abstol=1e-14)).events if e["kind"] == "touchdown"]
    errs = []
    for tol in (1e-6, 1e-8, 1e-10):
        tr = bxopt.simulate(f1_rigid(reltol=tol, abstol=tol * 1e-2))
        t = [e["t"] for e in tr.events if e["kind"] == "touchdown"]
        errs.append(abs(t[0] - ref[0]))
    assert errs[0] > errs[2]
    assert errs[1] < 1e-6 and errs[2] < 1e-8


def test_impact_is_plastic_and_dissipative(rigid):
    ev = next(e for e in rigid.events if e["kind"] == "touchdown")
    k0, k1 = _event_rows(rigid, ev)
    assert rigid["Cd_res"][k1] < 1e-10          # constraint velocities zero after impact
    assert rigid["C_res"][k1] < 1e-12           # flattened: on the sliding constraints
    assert ev["T_after_J"] <= ev["T_before_J"]
    assert ev["kinetic_energy_lost_J"] > 0.1    # a real impact (0.4 J of 0.42 J)
    assert rigid["contact"][k0] == 0 and rigid["contact"][k1] == 1


def test_impact_balances_linear_momentum(rigid):
    """Independent of the impact map's own algebra: the whole bird's linear momentum
    (from the kinematics) changes by the external impulses, toe + N n (frictionless)."""
    ev = next(e for e in rigid.events if e["kind"] == "touchdown")
    k0, k1 = _event_rows(rigid, ev)
    th = rigid["theta"][k1]
    n = np.array([-np.sin(th), np.cos(th)])
    dp = np.array([rigid["px"][k1] - rigid["px"][k0], rigid["py"][k1] - rigid["py"][k0]])
    J = np.array(ev["impulse_toe_Ns"]) + ev["impulse_normal_Ns"] * n
    # the flattening moves the configuration too: compare at the post-flattening state
    assert np.allclose(dp, J, atol=5e-3 * np.abs(J).max()), (dp, J)


def test_impact_map_generalized_momentum():
    """M (v+ - v-) = G^T Lam and G v+ + Ct = 0 at a generic state, turning shackle included."""
    s = f1_rigid()
    ph = replace(s.phases[0], kind="SF2b", omega=8.73, finger=bxopt.Finger())
    model = build_model(model_spec(s, ph, "slide"))
    p = pack_params(model, s, ph, s.shackle.theta, 0.1)
    x = np.asarray(model.init(ph.initial.phi, (1.0, -2.0, 0.5, 3.0), p)).ravel()
    xp, Lam = impact(model, x, p, 0.0)
    M, G, _, Ct, *_ = (np.asarray(o) for o in model.mech(xp, p, 0.0))
    assert np.allclose(M @ (xp[9:] - x[9:]), G.T @ Lam, atol=1e-12)
    assert np.max(np.abs(G @ xp[9:] + Ct.ravel())) < 1e-12


def test_sliding_normal_force_and_friction(rigid):
    k = rigid["contact"] > 0.5
    N, Ff, v = rigid["N"][k], rigid["F_fric"][k], rigid["v_slide"][k]
    assert np.all(N >= 0)
    mu, eps = 0.3, 1e-3
    fast = np.abs(v) > 20 * eps                  # tanh(20) = 1 - 8e-18: Coulomb proper
    assert fast.sum() > 10
    assert np.allclose(Ff[fast], -mu * N[fast] * np.sign(v[fast]), rtol=1e-12)
    assert np.all(np.abs(Ff) <= mu * N + 1e-12)
    assert np.max(rigid["C_res"][k]) < 1e-8


def test_energy_balance_with_friction_and_impact(rigid, lifted):
    for tr in (rigid, lifted):
        scale = np.max(np.abs(tr["T"])) + np.max(np.abs(tr["V"]))
        assert np.max(np.abs(tr["E_res"])) < 1e-6 * scale
        assert tr["W_events"][-1] > 0.1            # the impact losses are in the balance


def test_frictionless_sliding_conserves_energy():
    tr = bxopt.simulate(slide_conservative(reltol=1e-10, abstol=1e-12))
    k = tr["contact"] > 0.5
    assert k.sum() > 50
    E = (tr["T"] + tr["V"])[k]
    assert np.ptp(E) < 1e-7 * np.max(np.abs(tr["V"]))
    assert np.max(tr["W_diss"]) < 1e-12


def test_release_and_land_again(lifted):
    kinds = [e["kind"] for e in lifted.events]
    assert kinds == ["touchdown", "release", "touchdown"]
    rel = lifted.events[1]
    k0, k1 = _event_rows(lifted, rel)
    assert abs(lifted["N"][k0]) < 1e-6              # N crosses zero at the release
    # velocities continuous through a release
    for c in ("V5x", "V5y", "dphi1", "dphi2"):
        assert lifted[c][k1] == pytest.approx(lifted[c][k0], abs=1e-12)
    k = lifted["contact"] > 0.5
    assert np.all(lifted["N"][k] >= -1e-6)


def test_momentum_balance_in_sliding():
    """Finite-difference dp/dt = toe force + contact force (N n + Ff e_t) + weight + finger.

    Skipped: samples within 3 steps of the event and of the finger pulse's end (kinks),
    and where the slip speed is within 20 eps_v of zero, where the regularized friction
    sign switches over ~1e-5 s, faster than the 5e-5 s difference step resolves."""
    tr = bxopt.simulate(f1_rigid(output_dt=5e-5))
    m = sum(tr.scenario["bird"]["m"])
    g = tr.scenario["g"]
    t, h = tr.t, 5e-5
    th = tr["theta"]
    Fx = tr["F_toe_x"] + tr["N"] * -np.sin(th) + tr["F_fric"] * np.cos(th) + tr["F_finger_x"]
    Fy = tr["F_toe_y"] + tr["N"] * np.cos(th) + tr["F_fric"] * np.sin(th) + tr["F_finger_y"] - m * g
    ev = next(e["t"] for e in tr.events if e["kind"] == "touchdown")
    j = np.arange(1, len(t) - 1)
    ok = (np.abs(t[j] - ev) > 3 * h) & (np.abs(t[j] - 0.06) > 3 * h) & (t[j] > 3 * h)
    ok &= (t[j + 1] - t[j - 1]) > 1.5 * h          # skip the duplicated event sample
    ok &= np.abs(tr["v_slide"][j]) > 20 * 1e-3
    j = j[ok]
    dpx = (tr["px"][j + 1] - tr["px"][j - 1]) / (t[j + 1] - t[j - 1])
    dpy = (tr["py"][j + 1] - tr["py"][j - 1]) / (t[j + 1] - t[j - 1])
    err = np.hypot(dpx - Fx[j], dpy - Fy[j])
    assert np.max(err) < 1e-3 * np.max(np.hypot(Fx, Fy))


def test_zeno_guard_holds_contact():
    s = lift_and_land()
    s = replace(s, phases=(replace(s.phases[0], contact=replace(s.phases[0].contact, max_contacts=1)),))
    tr = bxopt.simulate(s)
    assert [e["kind"] for e in tr.events] == ["touchdown", "zeno_guard"]


def test_initial_penetration_is_refused():
    s = f1_rigid()
    ini = replace(s.phases[0].initial, phi=(0.3, 1.8, 0.4, 0.0))
    with pytest.raises(InputError, match="inside the shackle"):
        bxopt.simulate(replace(s, phases=(replace(s.phases[0], initial=ini),)))


def test_compliant_force_never_pulls_and_balances_energy():
    tr = bxopt.simulate(with_contact(f1(), "compliant", mu=0.3))
    assert np.all(tr["N"] >= 0)
    assert np.all(np.abs(tr["M_c"]) <= tr["N"] * tr.scenario["bird"]["a"] * (1 + 1e-9) + 1e-9)
    scale = np.max(np.abs(tr["T"])) + np.max(np.abs(tr["V"]))
    assert np.max(np.abs(tr["E_res"])) < 1e-6 * scale
    assert np.max(tr["N"]) > 20                      # it did land


def test_compliant_approaches_rigid_as_stiffness_grows(rigid):
    """End-state distance to the rigid model falls as the contact stiffens. The damping
    grows with the stiffness (c ~ k), so the stiff limit is overdamped: a plastic impact,
    as the rigid model's (with c ~ sqrt(k) a fixed restitution would remain). The path in
    between differs by up to ~2 mm: with c ~ k the relaxation times c/k do not shrink, so
    the compliant body flattens over tens of ms where the rigid rule flattens at once."""
    d = []
    for f in (0.1, 1.0, 10.0):
        s = with_contact(f1(), "compliant", mu=0.3, k_n=2e4 * f, c_n=360 * f, k_rot=20 * f, c_rot=0.6 * f)
        tr = bxopt.simulate(s)
        d.append(np.hypot(tr["J5x"][-1] - rigid["J5x"][-1], tr["J5y"][-1] - rigid["J5y"][-1]))
    assert d[0] > d[1] > d[2]
    assert d[2] < 1e-3


def test_patch_moment_ratio_reported(rigid):
    c = rigid.contact_summary()
    assert c["samples_in_contact"] > 100
    k = (rigid["contact"] > 0.5) & (rigid["N"] > 1e-9)
    a = rigid.scenario["bird"]["a"]
    assert c["patch_moment_ratio_max"] == pytest.approx(np.max(np.abs(rigid["M_c"][k]) / (rigid["N"][k] * a)))
    assert c["patch_moment_exceeded_first_t"] is None      # F-1's sliding body needs < 10 % of N a
    assert "contact" in rigid.summary()


def test_release_during_dwell_waits_for_the_dwell():
    """A touch-down whose normal force is already negative releases when min_dwell ends,
    not at the previous output point (Table 4-2 SF-2b, large bird). Pinned to a 1 ms dwell
    (the default is 0 since issue 12) and to the old readings (rest at the F-1 start)."""
    s = bxopt.load_scenario(ROOT / "studies" / "scenarios" / "three_functions_table4-2.toml")
    ph = s.phases[2]
    s = replace(s, bird=bxopt.preset("large"), joints=replace(s.joints, rest=s.phases[0].initial.phi),
                phases=(replace(ph, contact=replace(ph.contact, min_dwell=1e-3)),))
    tr = bxopt.simulate(s)
    kinds = [e["kind"] for e in tr.events]
    if "release" in kinds:
        td = next(e for e in tr.events if e["kind"] == "touchdown")
        rel = next(e for e in tr.events if e["kind"] == "release")
        assert rel["t"] >= td["t"] + s.phases[0].contact.min_dwell - 1e-12


@pytest.mark.parametrize("formulation", ["dae", "compiled"])
def test_release_waits_for_the_dwell_inside_an_output_interval(formulation):
    """The normal force crosses zero 0.3 ms before the dwell ends, both inside one 1 ms
    output interval: the release is due at the dwell's end (it released at the crossing,
    before the dwell was over, when the DAE path refined the unmasked root)."""
    from bxopt.backends import compiled as engine

    if formulation == "compiled" and engine.compiler() is None:
        pytest.skip("no C compiler")
    sc = lift_and_land()
    free = bxopt.simulate(sc)
    td, rel = (e["t"] for e in free.events[:2])
    dwell = rel - td + 3e-4
    sc = replace(sc, phases=(replace(sc.phases[0], contact=replace(sc.phases[0].contact, min_dwell=dwell)),),
                 solver=replace(sc.solver, formulation=formulation))
    ev = [e for e in bxopt.simulate(sc).events if e["kind"] in ("touchdown", "release")]
    assert [e["kind"] for e in ev[:2]] == ["touchdown", "release"]
    assert abs(ev[1]["t"] - (ev[0]["t"] + dwell)) < 1e-9
