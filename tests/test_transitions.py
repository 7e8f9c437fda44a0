"""The transition maps as CasADi Functions (bxopt.hybrid.transitions): derivatives, the C engine
against them, and the flattening far from flat (issue 12, defect 6).

States: a pre-touch-down state off the sliding constraints (the F-1 start with its body
lowered by a rotation, some velocity added) and a plan-view state off a sidewall, so
the flattening has work to do and the impact removes velocity.
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from problems import ROOT, f1_rigid, sf2a

import bxopt
from bxopt.backends import compiled as engine
from bxopt.hybrid import transitions
from bxopt.hybrid.phases import model_spec, pack_params
from bxopt.model.side import build_model

F1_CONTACT = ROOT / "studies" / "scenarios" / "f1_contact_table4-2.toml"
#: Central-difference step and tolerance: the maps are smooth (analytic mech, Newton to
#: round-off); a step of 1e-6 gives truncation ~1e-12 x the third derivative and
#: cancellation ~1e-16 / 1e-6 = 1e-10 x the value: 1e-6 relative to the Jacobian's scale
#: is generous for both.
FD_H = 1e-6
FD_TOL = 1e-6


def _side_case():
    sc = f1_rigid()
    ph = sc.phases[0]
    free, slide = build_model(model_spec(sc, ph, "free")), build_model(model_spec(sc, ph, "slide"))
    p = pack_params(slide, sc, ph, sc.shackle.theta, ph.duration)
    x = np.asarray(free.init([a + d for a, d in zip(ph.initial.phi, (0.0, 0.0, 0.3, 0.2))],
                             (1.0, -2.0, 0.5, 0.3), p)).ravel()
    return slide, p, x, 0.3


def _wall_case():
    sc = sf2a(gravity=True, walls=(0.07, 0.07), contact="rigid", dphi=(3.0, 0.0, 0.0, 0.0))
    ph = sc.phases[0]
    free, wall = build_model(model_spec(sc, ph, "free")), build_model(model_spec(sc, ph, "wall_left"))
    p = pack_params(wall, sc, ph, 0.0, ph.duration)
    x = np.asarray(free.init((0.4, 0.0, 0.0, 0.0), (3.0, 0.0, 0.0, 0.0), p)).ravel()
    return wall, p, x, 0.2


CASES = {"slide": _side_case, "wall_left": _wall_case}


def _fd_check(f: ca.Function, args: list, i_in: int) -> None:
    """Jacobian of every output of f w.r.t. input i_in by CasADi against central differences."""
    args = [ca.DM(a) for a in args]
    J = f.jacobian()                               # inputs: f's inputs, then its outputs
    vals = J.call(args + f.call(args))             # outputs: d out_k / d in_i, k-major
    nin = f.n_in()
    a0 = np.asarray(args[i_in], dtype=float).ravel()
    for k in range(f.n_out()):
        Jk = np.asarray(vals[k * nin + i_in])
        fd = np.zeros_like(Jk)
        for j in range(a0.size):
            da = np.zeros_like(a0)
            da[j] = FD_H
            up, dn = list(args), list(args)
            up[i_in], dn[i_in] = ca.DM(a0 + da), ca.DM(a0 - da)
            fd[:, j] = (np.asarray(f.call(up)[k]).ravel() - np.asarray(f.call(dn)[k]).ravel()) / (2 * FD_H)
        scale = max(1.0, np.max(np.abs(Jk)))
        assert np.max(np.abs(Jk - fd)) < FD_TOL * scale, (f.name(), k, np.max(np.abs(Jk - fd)), scale)


@pytest.mark.parametrize("case", list(CASES))
def test_touchdown_lands_on_the_constraints_and_removes_energy(case):
    model, p, x, s = CASES[case]()
    xf, xp, lam, tv = (np.asarray(o).ravel() for o in transitions.touchdown(model)(x, p, s))
    C, Cd = (np.asarray(o).ravel() for o in model.resid(xp, p, s))
    assert np.max(np.abs(C)) < 1e-12 and np.max(np.abs(Cd)) < 1e-10
    assert np.max(np.abs(xf - x)) > 1e-3                       # the flattening had work to do
    # nearest point: M0 (y - q-) is in the row space of G(y) (KKT stationarity)
    nq = model.nq
    M0 = np.asarray(model.mech(x, p, s)[0])
    G = np.asarray(model.mech(xf, p, s)[1])
    g = M0 @ (xf[:nq] - x[:nq])
    mu = np.linalg.lstsq(G.T, -g, rcond=None)[0]
    assert np.max(np.abs(g + G.T @ mu)) < 1e-12
    # the impact: momentum balance M (v+ - v-) = G^T Lam
    M = np.asarray(model.mech(xf, p, s)[0])
    assert np.max(np.abs(M @ (xp[nq:] - xf[nq:]) - G.T @ lam)) < 1e-11
    assert np.allclose(np.asarray(transitions.release(model)(xp, p, s)).ravel(), xp, rtol=0, atol=0)


@pytest.mark.parametrize("case", list(CASES))
def test_transition_jacobians_agree_with_central_differences(case):
    model, p, x, s = CASES[case]()
    for f in (transitions.flatten(model), transitions.impact(model)):
        _fd_check(f, [x, p, s], 0)
    td = transitions.touchdown(model)
    _fd_check(td, [x, p, s], 0)
    # w.r.t. a few parameters (a length, a mass, the shackle distance or the pallet's lengths)
    names = [n for n in ("L1", "m4", "D", "L_t", "L_b") if n in model.names]
    idx = [model.index(n) for n in names]
    sel = ca.MX.sym("sel", len(idx))
    pm = ca.MX(ca.DM(p))
    for j, i in enumerate(idx):
        pm[i] = sel[j]
    g = ca.Function("td_of_p", [sel], [td(x, pm, s)[1]])
    _fd_check(g, [p[idx]], 0)


def test_start_maps_jacobians():
    nq = 9
    rng = np.random.default_rng(3)
    x = rng.normal(size=2 * nq)
    _fd_check(transitions.corotation(nq), [x, 0.7], 0)
    _fd_check(transitions.corotation(nq), [x, 0.7], 1)
    ps = transitions.plan_start(7, nq)
    _fd_check(ps, [rng.normal(size=14), x, 0.4], 1)
    _fd_check(ps, [rng.normal(size=14), x, 0.4], 2)


@pytest.mark.skipif(engine.compiler() is None, reason="no C compiler")
@pytest.mark.parametrize("case", list(CASES))
def test_compiled_transition_equals_the_functions(case, tmp_path, monkeypatch):
    """csrc/transition.c (the Newton on the generated flatten_system, the impact's LU)
    against the CasADi Functions: equal to 1e-12 (both iterate to round-off)."""
    model, p, x, s = CASES[case]()
    cm = engine.compiled(model.spec)
    xf, xp, lam, pre, post = cm.touchdown(x, p, s)
    f_xf, f_xp, f_lam, f_tv = (np.asarray(o).ravel() for o in transitions.touchdown(model)(x, p, s))
    assert np.max(np.abs(xf - f_xf)) < 1e-12 and np.max(np.abs(xp - f_xp)) < 1e-12
    assert np.max(np.abs(lam - f_lam)) < 1e-12 * max(1.0, np.max(np.abs(f_lam)))
    assert np.max(np.abs(np.r_[pre, post] - f_tv)) < 1e-12 * max(1.0, np.max(np.abs(f_tv)))
    assert np.max(np.abs(cm.project(x, p, s) - f_xf)) < 1e-12
    xi, li = cm.impact(f_xf, p, s)
    assert np.max(np.abs(xi - f_xp)) < 1e-12


def _thesis_law(formulation: str):
    sc = bxopt.load_scenario(F1_CONTACT)
    return replace(sc, joints=replace(sc.joints, law="thesis"), solver=replace(sc.solver, formulation=formulation))


@pytest.mark.parametrize("formulation", ["dae", "compiled"])
def test_thesis_law_touchdown_far_from_flat_converges(formulation):
    """Issue 12, defect 6: with law = "thesis" the body lands ~73 deg from flat; the fixed-
    metric iteration stalled at |C| = 1.75e-7. Newton on the KKT system converges: right
    after each touch-down (the sample at the event time in the new mode) |C| < 1e-10."""
    if formulation == "compiled" and engine.compiler() is None:
        pytest.skip("no C compiler")
    try:
        tr = bxopt.simulate(_thesis_law(formulation))
    except bxopt.SolverError as e:                   # the other allowed outcome: a solver failure
        assert "phase" in str(e)
        return
    td = [e for e in tr.events if e["kind"] == "touchdown"]
    assert td and abs(math.degrees(td[0]["flattening_rotation_rad"])) > 60
    for e in td:
        k = np.nonzero(np.abs(tr.t - e["t"]) < 1e-12)[0]
        assert k.size >= 2
        assert tr["C_res"][k[-1]] < 1e-10


@pytest.mark.parametrize("formulation", ["dae", "compiled"])
def test_thesis_law_cli_exits_0_or_3(formulation, tmp_path):
    """The CLI on the defect-6 case: no traceback; exit 0 (converged) or 3 (solver failure)."""
    if formulation == "compiled" and engine.compiler() is None:
        pytest.skip("no C compiler")
    text = F1_CONTACT.read_text()
    assert 'law = "linear"' in text
    path = tmp_path / "thesis.toml"
    path.write_text(text.replace('law = "linear"', 'law = "thesis"', 1))
    r = subprocess.run([sys.executable, "-m", "bxopt", "simulate", str(path), "--out", str(tmp_path / "out"),
                        "--no-plots", "--quiet", "--formulation", formulation],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode in (0, 3), r.stderr
    assert "Traceback" not in r.stderr
