"""bxopt's constrained Lagrange DAE (CasADi AD + IDAS) against the independent
minimal-coordinate Newton-Euler/Kane model in ``studies.bench.peers.reference`` (numpy + scipy).

Tolerance (stated): bxopt integrates at reltol 1e-8 / abstol 1e-10, the reference at
rtol 1e-11 / atol 1e-12, so the difference is bxopt's global integration error. It
was measured at 0.03-0.8 (angles, positions, energies) to 2.3-4 (rates, shackle force)
times reltol * scale (scale = the channel's largest magnitude, F1 and SF2b), and it
falls 100-fold per 100-fold tightening of bxopt's reltol (1e-8 -> 1e-10 -> 1e-12),
i.e. it is solver error, not model error. The bound K * reltol * scale with K = 20 (about 4e-7 rad for the F1
angles) leaves a margin of 5x or more, while a 0.1 % change of the foot mass (the
smallest mass) moves the angles by 1.2e-5 rad, 30x the bound (tested below).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson, solve_ivp

import bxopt
from bxopt.readings import old_readings
from studies.bench.peers.reference import ReferenceModel, rk5_thesis, solve_scipy

SCENARIO = Path(__file__).resolve().parents[1] / "studies" / "scenarios" / "f1_table4-2.toml"
K_TOL = 20.0
REF_RTOL, REF_ATOL = 1e-11, 1e-12
#: Table 3-5's SF-2b state, deg, with made-up nonzero initial rates (rad/s) so the
#: velocity initialization and the omega-coupled terms are exercised.
SF2B_PHI_DEG = (15.0, 40.0, 68.75, 36.76)
SF2B_DPHI = (0.5, -0.3, 0.2, 1.0)


def _y0(phase: bxopt.Phase) -> np.ndarray:
    return np.r_[phase.initial.phi, phase.initial.dphi]


def _reference_channels(model: ReferenceModel, t: np.ndarray, Y: np.ndarray) -> dict[str, np.ndarray]:
    ch: dict[str, list] = {k: [] for k in ("F_toe_x", "F_toe_y", "T", "V", "J5x", "J5y", "phi_e", "theta")}
    for ti, yi in zip(t, Y):
        fx, fy = model.shackle_force(ti, yi)
        T, V = model.energy(ti, yi)
        pos = model.positions(ti, yi)
        for k, val in (("F_toe_x", fx), ("F_toe_y", fy), ("T", T), ("V", V), ("J5x", pos["J5"][0]),
                       ("J5y", pos["J5"][1]), ("phi_e", pos["phi_e"]), ("theta", pos["theta"])):
            ch[k].append(val)
    out = {k: np.asarray(v) for k, v in ch.items()}
    for i in range(4):
        out[f"phi{i + 1}"] = Y[:, i]
        out[f"dphi{i + 1}"] = Y[:, 4 + i]
    return out


def _ratios(traj: bxopt.Trajectory, ref: dict[str, np.ndarray], reltol: float) -> dict[str, float]:
    """max |bxopt - reference| / (reltol * scale) per channel group."""
    groups = {
        "phi": [f"phi{i}" for i in range(1, 5)] + ["phi_e", "theta"],
        "dphi": [f"dphi{i}" for i in range(1, 5)],
        "J5": ["J5x", "J5y"],
        "F_toe": ["F_toe_x", "F_toe_y"],
        "T": ["T"],
        "V": ["V"],
    }
    out = {}
    for g, names in groups.items():
        scale = max(float(np.abs(ref[n]).max()) for n in names)
        diff = max(float(np.abs(traj[n] - ref[n]).max()) for n in names)
        out[g] = diff / (reltol * scale)
    return out


@pytest.fixture(scope="module")
def f1():
    sc = bxopt.load_scenario(SCENARIO)
    traj = bxopt.simulate(sc)
    assert traj.ok
    model = ReferenceModel(sc, sc.phases[0])
    Y = solve_scipy(model, _y0(sc.phases[0]), traj.t, "DOP853", REF_RTOL, REF_ATOL)
    return sc, traj, model, Y


@pytest.fixture(scope="module")
def sf2b():
    base = bxopt.load_scenario(SCENARIO)
    ini = bxopt.Initial(phi=tuple(math.radians(x) for x in SF2B_PHI_DEG), dphi=SF2B_DPHI)
    ph = bxopt.Phase(kind="SF2b", duration=0.12, omega=8.73, initial=ini)
    sc = dataclasses.replace(base, phases=(ph,))
    traj = bxopt.simulate(sc)
    assert traj.ok
    model = ReferenceModel(sc, ph)
    Y = solve_scipy(model, _y0(ph), traj.t, "DOP853", REF_RTOL, REF_ATOL)
    return sc, traj, model, Y


@pytest.mark.parametrize("case", ["f1", "sf2b"])
def test_bxopt_matches_reference(case, request):
    sc, traj, model, Y = request.getfixturevalue(case)
    assert traj.t[0] == 0.0 and traj.t[-1] > 0.1
    ratios = _ratios(traj, _reference_channels(model, traj.t, Y), sc.solver.reltol)
    bad = {g: r for g, r in ratios.items() if not r < K_TOL}
    assert not bad, f"bxopt vs reference beyond {K_TOL} * reltol * scale: {bad} (all: {ratios})"


def test_sf2b_ends_at_vertical(sf2b):
    _, traj, model, Y = sf2b
    assert traj["theta"][-1] == pytest.approx(math.pi / 2, abs=1e-12)
    assert model.positions(traj.t[-1], Y[-1])["theta"] == pytest.approx(math.pi / 2, abs=1e-12)


def test_comparison_detects_a_small_model_change(f1):
    """The bound is tight enough to see a 0.1 % change of the foot mass m1."""
    sc, traj, _, _ = f1
    bird = dataclasses.replace(sc.bird, m=(sc.bird.m[0] * 1.001, *sc.bird.m[1:]), I=sc.bird.I)
    model = ReferenceModel(dataclasses.replace(sc, bird=bird), sc.phases[0])
    Y = solve_scipy(model, _y0(sc.phases[0]), traj.t, "DOP853", 1e-10, 1e-12)
    ratio = _ratios(traj, _reference_channels(model, traj.t, Y), sc.solver.reltol)["phi"]
    assert ratio > 10 * K_TOL


@pytest.mark.parametrize("case", ["f1_undamped_free", "f1_finger", "sf2b_undamped", "sf2b"])
def test_reference_energy_balance(case):
    """T + V - (T + V)(0) = int (P_in - P_diss) dt: a check of the reference alone
    (undamped and unforced on a fixed shackle: energy conserved)."""
    sc = old_readings(bxopt.load_scenario(SCENARIO))     # pinned to the readings before issue 12
    if case.startswith("sf2b"):
        ini = bxopt.Initial(phi=tuple(math.radians(x) for x in SF2B_PHI_DEG), dphi=SF2B_DPHI)
        phase = bxopt.Phase(kind="SF2b", duration=0.12, omega=8.73, initial=ini)
    else:
        phase = sc.phases[0]
        if case == "f1_undamped_free":
            phase = dataclasses.replace(phase, finger=bxopt.Finger())
    if "undamped" in case:
        sc = dataclasses.replace(sc, joints=dataclasses.replace(sc.joints, damping=(0.0,) * 4))
    model = ReferenceModel(sc, phase)
    t = np.linspace(0.0, 0.1, 1201)
    Y = solve_scipy(model, _y0(phase), t, "DOP853", REF_RTOL, REF_ATOL)
    E = np.array([sum(model.energy(a, b)) for a, b in zip(t, Y)])
    P = np.array([model.power(a, b) for a, b in zip(t, Y)])
    W = cumulative_simpson(P[:, 0] - P[:, 1], x=t, initial=0.0)
    assert np.abs(E - E[0] - W).max() < 1e-9                 # J; E changes by ~0.1 J when driven
    if case == "f1_undamped_free":
        assert np.all(P == 0.0) and np.ptp(E) < 1e-10


def test_nfev_counts_rhs_calls(f1):
    sc, _, _, _ = f1
    model = ReferenceModel(sc, sc.phases[0])
    y0 = _y0(sc.phases[0])
    model.rhs(0.0, y0)
    model.rhs(0.01, y0)
    assert model.nfev == 2


def _smooth(t, y):
    return np.array([y[0] * math.cos(t), -y[1] + math.sin(t) * y[0]])


def test_rk5_thesis_is_fifth_order():
    """Error at t = 3 s for h = 3/n, n = 6..96: log-log slope 5, halving ratio ~ 32."""
    exact = solve_ivp(_smooth, (0.0, 3.0), [1.0, 0.5], method="DOP853", rtol=3e-14, atol=1e-16).y[:, -1]
    assert exact[0] == pytest.approx(math.exp(math.sin(3.0)), rel=1e-13)
    hs = 3.0 / np.array([6, 12, 24, 48, 96])
    err = np.array([np.abs(rk5_thesis(_smooth, 0.0, [1.0, 0.5], 3.0, h)[1][-1] - exact).max() for h in hs])
    slope = np.polyfit(np.log(hs), np.log(err), 1)[0]
    assert 4.8 < slope < 5.2, (slope, err)
    ratios = err[:-1] / err[1:]
    assert np.all((ratios > 26) & (ratios < 38)), ratios


def test_rk5_thesis_grid_lands_on_t_end():
    t, Y = rk5_thesis(lambda t, y: -y, 0.0, [1.0], 1.0, 0.3)
    np.testing.assert_allclose(t, [0.0, 0.3, 0.6, 0.9, 1.0], rtol=0, atol=1e-15)
    assert t[-1] == 1.0 and Y.shape == (5, 1)
    assert Y[-1, 0] == pytest.approx(math.exp(-1.0), rel=1e-6)


def test_rk5_thesis_on_reference_matches_dop853(f1):
    """The thesis's integrator at h = 0.2 ms (the finger's end, 60 ms, on the grid) on
    the F1 case agrees with DOP853 far below bxopt's error (measured 3e-14 rad)."""
    sc, traj, model, Y = f1
    m = ReferenceModel(sc, sc.phases[0])
    t, Yr = rk5_thesis(m.rhs, 0.0, _y0(sc.phases[0]), float(traj.t[-1]), 2e-4)
    assert t[-1] == traj.t[-1]
    assert m.nfev == 6 * (len(t) - 1)
    assert np.abs(Yr[-1, :4] - Y[-1, :4]).max() < 1e-11
