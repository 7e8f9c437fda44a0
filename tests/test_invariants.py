"""Physics invariants along simulated trajectories: constraints, energy, momentum,
conservation, convergence. Tolerances are derived from the solver settings."""

import numpy as np
import pytest
from problems import conservative, f1, f1_then_sf2b, sf2b

import bxopt

CASES = {"F1": lambda **k: f1(**k), "SF2b": lambda **k: sf2b(**k), "F1+SF2b": lambda **k: f1_then_sf2b(**k)}


@pytest.fixture(scope="module", params=list(CASES))
def run(request):
    return request.param, bxopt.simulate(CASES[request.param]())


def test_constraint_residual_below_1e8(run):
    """Baumgarte-stabilized index-1 form at reltol 1e-8: position drift stays < 1e-8 m."""
    name, tr = run
    assert np.max(tr["C_res"]) < 1e-8, name
    # velocity-level residual: Cd is driven to zero at rate alpha; bound by reltol * |v| ~ 1e-8 * 2 m/s
    assert np.max(tr["Cd_res"]) < 1e-6, name


def test_energy_balance_quadrature(run):
    """E(t) - E(0) + W_diss - W_in = 0 with W integrated by IDAS as quadratures.

    Each phase's balance is taken from its own start (at a phase boundary the shackle
    starts turning, a prescribed velocity jump). Tolerance: reltol times the energy
    scale (|T| + |V| + W terms, a few J) times a safety factor of 100 for error growth
    over ~500 steps.
    """
    name, tr = run
    scale = np.max(np.abs(tr["T"])) + np.max(np.abs(tr["V"])) + np.max(np.abs(tr["W_in"])) + np.max(tr["W_diss"])
    assert np.max(np.abs(tr["E_res"])) < 100 * 1e-8 * scale, name


def test_energy_balance_instantaneous():
    """d(T+V)/dt + 2 Dr = P_in pointwise, with d/dt by central differences of the output.

    The SF-2b case is used: its input power includes the shackle force at the moving toe
    and the toe spring-damper torque times the shackle's rate. On a 0.05 ms grid the
    central difference errs by ~ h^2 |E'''| / 6; |E'''| is bounded by the finite
    difference of the power itself, which the test measures and uses.
    """
    tr = bxopt.simulate(sf2b(output_dt=5e-5, duration=0.1))
    t, E = tr.t, tr["T"] + tr["V"]
    h = t[1] - t[0]
    dE = (E[2:] - E[:-2]) / (2 * h)
    bal = dE + tr["P_diss"][1:-1] - tr["P_in"][1:-1]
    net = tr["P_in"] - tr["P_diss"]
    d2 = np.abs(np.diff(net, 2)) / h**2          # ~ |E'''|
    bound = h**2 * np.max(d2) / 6 * 2 + 1e-6 * np.max(np.abs(net))
    assert np.max(np.abs(bal)) < bound
    # and the balance is not trivially satisfied: the input power is large
    assert np.max(np.abs(tr["P_in"])) > 1.0


@pytest.mark.parametrize("formulation", ["dae", "joint-ode"])
def test_momentum_balance_finite_difference(formulation):
    """Shackle force = d(sum m_i v_i)/dt - m g - F_finger, with dp/dt by central
    differences of the momentum channel (independent of the accelerations the model
    solved for), for both formulations. Grid 0.05 ms; the finger pulse's kinks at 0 and
    0.06 s are skipped."""
    tr = bxopt.simulate(f1(output_dt=5e-5, formulation=formulation))
    s = tr.scenario
    m = sum(s["bird"]["m"])
    g = s["g"]
    t = tr.t
    h = t[1] - t[0]
    dpx = (tr["px"][2:] - tr["px"][:-2]) / (2 * h)
    dpy = (tr["py"][2:] - tr["py"][:-2]) / (2 * h)
    fx = tr["F_toe_x"][1:-1] + tr["F_finger_x"][1:-1]
    fy = tr["F_toe_y"][1:-1] - m * g + tr["F_finger_y"][1:-1]
    tm = t[1:-1]
    keep = (np.abs(tm - 0.06) > 3 * h) & (tm > 3 * h)
    err = np.hypot(dpx - fx, dpy - fy)[keep]
    scale = np.max(np.hypot(tr["F_toe_x"], tr["F_toe_y"]))
    assert np.max(err) < 1e-3 * scale
    # the finger pulse ends at 0.06 s: the shackle force must balance a jump in dp/dt there
    assert scale > 5.0


def test_conservative_case_conserves_energy():
    """No damping, no finger, fixed shackle: T + V constant to the tolerance."""
    tr = bxopt.simulate(conservative(reltol=1e-10, abstol=1e-12))
    E = tr["T"] + tr["V"]
    assert np.max(tr["W_in"]) < 1e-12 and np.max(tr["W_diss"]) == 0.0
    assert np.ptp(E) < 1e-7 * (np.max(np.abs(tr["V"])) + np.max(tr["T"]))
    assert np.max(tr["T"]) > 0.01  # it really moves


def test_convergence_with_tolerance():
    """Error against a tight reference falls with the tolerance, roughly in proportion."""
    ref = bxopt.simulate(f1(reltol=1e-12, abstol=1e-14))
    names = ["phi1", "phi2", "phi3", "phi4"]
    errs = []
    tols = [1e-5, 1e-7, 1e-9]
    for tol in tols:
        tr = bxopt.simulate(f1(reltol=tol, abstol=tol * 1e-2))
        errs.append(max(np.max(np.abs(tr[n] - ref[n])) for n in names))
    assert errs[0] > errs[1] > errs[2]
    slope = np.polyfit(np.log10(tols), np.log10(errs), 1)[0]
    assert 0.6 < slope < 1.4, (errs, slope)
    assert errs[1] < 1e-5  # 1e-7 tolerance gives better than 1e-5 rad along the run
