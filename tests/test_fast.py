"""The joint-angle ODE (bxopt.model.joint_ode, solver.formulation = "joint-ode") against the DAE.

Both formulations integrate the same equations (the ODE is the DAE's dynamics projected
on its constraint manifold), so along a free-chain trajectory they differ only by their
integration errors. Tolerances are derived from the solver tolerance: each solution's
global error is at most ``AMPLIFICATION`` x reltol x the scale of the quantity (the
benchmark's scans show error / reltol up to ~20 along these cases; 1000 leaves room), and
a channel computed from the state errs by at most its sensitivity to the state times the
state's error (the sensitivity taken from the channel's Jacobian by CasADi AD).
"""

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from problems import F1_TOML, f1, f1_rigid, f1_then_sf2b, sf2b

import bxopt
from bxopt import SolverError
from bxopt.errors import InputError
from bxopt.hybrid.phases import model_spec, pack_params, phase_duration
from bxopt.model import joint_ode as fast
from bxopt.model import kinematics as kin
from bxopt.model.side import build_model

RTOL = 1e-10
AMPLIFICATION = 1e3
ANGLES = [f"phi{i}" for i in range(1, 5)]
RATES = [f"dphi{i}" for i in range(1, 5)]
CASES = {"F1": f1, "SF2b": sf2b}


@pytest.fixture(scope="module", params=list(CASES))
def pair(request):
    mk = CASES[request.param]
    dae = bxopt.simulate(mk(reltol=RTOL, abstol=RTOL * 1e-2))
    ode = bxopt.simulate(mk(reltol=RTOL, abstol=RTOL * 1e-2, formulation="joint-ode"))
    return request.param, mk(), dae, ode


def _toe_force_sensitivity(scenario, ode):
    """max over the trajectory of sum_j |dF_toe_k / dx_j| * tol_j (N) for the toe force's
    two components, with tol_j the derived bound on the error of the reduced state x_j."""
    ph = scenario.phases[0]
    model = build_model(model_spec(scenario, ph))
    jo = fast.build_joint_ode(model.spec)
    T = phase_duration(ph, scenario.shackle.theta)
    p = pack_params(model, scenario, ph, scenario.shackle.theta, T)
    x, s = ca.SX.sym("x", 8), ca.SX.sym("s")
    lam_toe = jo.z_full(x, p, s)[model.nq:model.nq + 2]
    jac = ca.Function("dF_toe_dx", [x, s], [ca.jacobian(lam_toe, x)])
    X = np.column_stack([ode[n] for n in ANGLES + RATES])
    S = (ode.t - ode.t[0]) / T
    tol_x = AMPLIFICATION * RTOL * np.r_[np.full(4, max(1.0, np.max(np.abs(X[:, :4])))),
                                          np.full(4, max(1.0, np.max(np.abs(X[:, 4:]))))]
    bound = 0.0
    for k in range(0, len(S), 10):
        Jk = np.abs(np.asarray(jac(X[k], S[k])))
        bound = max(bound, float(np.max(Jk @ tol_x)))
    return bound, tol_x


def test_joint_ode_agrees_with_dae(pair):
    name, scenario, dae, ode = pair
    assert np.array_equal(dae.t, ode.t)
    tol_phi = AMPLIFICATION * RTOL * max(1.0, max(np.max(np.abs(dae[n])) for n in ANGLES))
    tol_rate = AMPLIFICATION * RTOL * max(1.0, max(np.max(np.abs(dae[n])) for n in RATES))
    d_phi = max(np.max(np.abs(dae[n] - ode[n])) for n in ANGLES)
    d_rate = max(np.max(np.abs(dae[n] - ode[n])) for n in RATES)
    assert d_phi < tol_phi, (name, d_phi, tol_phi)
    assert d_rate < tol_rate, (name, d_rate, tol_rate)
    assert tol_phi <= 2e-7                     # the target: angles within ~1e-7 rad
    # shackle force: its sensitivity to the state times the state's error bound
    tol_F, _ = _toe_force_sensitivity(scenario, ode)
    assert tol_F <= 1e-4, tol_F                # ~1e-5 N
    for ch in ("F_toe_x", "F_toe_y", "F_toe_t", "F_toe_n"):
        d = np.max(np.abs(dae[ch] - ode[ch]))
        assert d < tol_F, (name, ch, d, tol_F)
    assert np.max(np.abs(ode["F_toe_n"])) > 1.0           # the force is not trivially small
    # positions follow from the angles: their errors are bounded by the chain length times
    # the angle error
    L = sum(scenario.bird.L)
    for ch in ("J5x", "J5y", "J2x", "J2y"):
        assert np.max(np.abs(dae[ch] - ode[ch])) < 4 * L * tol_phi


def test_joint_ode_residual_channels(pair):
    """Constraints hold by construction; the energy balance (W integrated in the ODE's
    state, P_in from the exact multipliers) and the momentum balance stay small."""
    name, _, dae, ode = pair
    assert np.max(ode["C_res"]) < 1e-14 and np.max(ode["Cd_res"]) < 1e-12
    scale = np.max(np.abs(ode["T"])) + np.max(np.abs(ode["V"])) + np.max(np.abs(ode["W_in"])) \
        + np.max(ode["W_diss"])
    assert np.max(np.abs(ode["E_res"])) < 100 * RTOL * scale, name       # as tests/test_invariants.py
    F_scale = np.max(np.hypot(ode["F_toe_x"], ode["F_toe_y"]))
    for ch in ("mom_res_x", "mom_res_y"):
        assert np.max(np.abs(ode[ch])) < 1e-9 * F_scale, (name, ch)
    # the work channels mean the same in both formulations
    for ch in ("W_in", "W_diss"):
        assert np.max(np.abs(dae[ch] - ode[ch])) < AMPLIFICATION * RTOL * scale, (name, ch)


def test_maps_match_the_dae_model():
    """to_full reproduces the DAE's consistent initial state, z_full its exact KKT solve,
    and the parameter vector is the DAE's."""
    s = f1()
    ph = s.phases[0]
    model = build_model(model_spec(s, ph))
    jo = fast.build_joint_ode(model.spec)
    assert jo.names == model.names
    p = pack_params(model, s, ph, s.shackle.theta, ph.duration)
    x0 = np.asarray(model.init(ph.initial.phi, (0.3, -0.2, 0.5, 1.0), p)).ravel()
    xr = jo.from_full(x0)
    assert np.array_equal(xr[:4], np.asarray(ph.initial.phi))
    assert np.max(np.abs(np.asarray(jo.to_full(xr, p, 0.0)).ravel() - x0)) < 1e-15
    z_dae = np.asarray(model.z_init(x0, p, 0.0)).ravel()
    z_ode = np.asarray(jo.z_full(xr, p, 0.0)).ravel()
    assert np.max(np.abs(z_dae - z_ode)) < 1e-10 * np.max(np.abs(z_dae))
    # the ODE's accelerations are the DAE's joint-angle accelerations
    acc = np.asarray(jo.ode(xr, p, 0.0)).ravel()[4:] / ph.duration
    assert np.max(np.abs(acc - z_dae[list(kin.PHI_IDX)])) < 1e-10 * np.max(np.abs(z_dae))
    with pytest.raises(ValueError):
        fast.build_joint_ode(replace(model.spec, mode="slide"))


def test_phase_chaining_and_contact_phases():
    """F1 -> SF2b continues from the DAE-state mapping as before; a contact phase keeps the
    DAE (identical results with either formulation)."""
    a = bxopt.simulate(f1_then_sf2b(reltol=1e-9, abstol=1e-11))
    b = bxopt.simulate(f1_then_sf2b(reltol=1e-9, abstol=1e-11, formulation="joint-ode"))
    assert np.array_equal(a.t, b.t) and [p.name for p in a.phases] == [p.name for p in b.phases]
    assert max(np.max(np.abs(a[n] - b[n])) for n in ANGLES) < AMPLIFICATION * 1e-9 * 3
    assert all(p.stats["nsteps"] > 0 for p in b.phases)
    c = bxopt.simulate(f1_rigid())
    d = bxopt.simulate(f1_rigid(formulation="joint-ode"))
    assert np.array_equal(c.t, d.t) and np.array_equal(c["F_toe_n"], d["F_toe_n"])
    assert [e["kind"] for e in c.events] == [e["kind"] for e in d.events]


def test_formulation_key_validates(tmp_path):
    text = F1_TOML.read_text()
    good = tmp_path / "good.toml"
    good.write_text(text.replace("[solver]", '[solver]\nformulation = "joint-ode"'))
    assert bxopt.load_scenario(good).solver.formulation == "joint-ode"
    assert bxopt.load_scenario(F1_TOML).solver.formulation == "dae"
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[solver]", '[solver]\nformulation = "ode"'))
    with pytest.raises(InputError) as ei:
        bxopt.load_scenario(bad)
    assert ei.value.field == "solver.formulation"
    msg = str(ei.value)
    assert "\n" not in msg and "dae" in msg and "joint-ode" in msg
    with pytest.raises(InputError):
        bxopt.Solver(formulation=3)


def test_joint_ode_failure_keeps_partial_trajectory():
    """A failing joint-ode phase raises the same SolverError with the partial run."""
    s = f1_then_sf2b(reltol=1e-12, abstol=1e-14, max_steps=10, formulation="joint-ode")
    with pytest.raises(SolverError) as ei:
        bxopt.simulate(s)
    e = ei.value
    assert e.phase == "F1" and "joint-ode" in str(e)
    assert e.partial is not None and e.partial.status == "failed"
    assert 0.0 <= e.partial.t[-1] <= 0.22


def test_jit_matches_no_jit():
    """The compiled integrator (one jit compile) computes what the uncompiled one does."""
    a = bxopt.simulate(f1(formulation="joint-ode"))
    b = bxopt.simulate(f1(formulation="joint-ode", jit=True))
    for n in ANGLES + ["F_toe_n", "E_res"]:
        assert np.max(np.abs(a[n] - b[n])) <= 1e-12 * max(1.0, np.max(np.abs(a[n]))), n
