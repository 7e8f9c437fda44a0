"""Joint laws and finger profiles against their definitions."""

import math

import casadi as ca
import numpy as np
import pytest

from bxopt.model.laws import THESIS_FITS, half_sine, linear_potential, table, thesis_potential

x = ca.SX.sym("x")


def _moment(i, blend=0.02):
    V = thesis_potential(i, x, 0.0, 0.0, blend)
    return ca.Function("M", [x], [ca.gradient(V, x)]), ca.Function("dM", [x], [ca.hessian(V, x)[0]])


@pytest.mark.parametrize("i", [1, 2])
def test_thesis_fit_follows_printed_branches_away_from_equilibrium(i):
    """Beyond ~10 blend widths the moment is the printed branch (3-22): the logistic
    weight is then within e^-10 ~ 5e-5 of 0 or 1 (and its potential term decays faster)."""
    M, _ = _moment(i)
    eq, lo, hi = THESIS_FITS[i]
    for d in (-0.4, -0.25):
        assert float(M(eq + d)) == pytest.approx(np.polyval(lo, d), rel=1e-3, abs=1e-3)
    for d in (0.25, 0.4):
        assert float(M(eq + d)) == pytest.approx(np.polyval(hi, d), rel=1e-3, abs=1e-3)


@pytest.mark.parametrize("i", [1, 2])
def test_thesis_fit_is_smooth_at_equilibrium(i):
    """The joined moment is continuous with a bounded slope through the equilibrium."""
    M, dM = _moment(i)
    eq = THESIS_FITS[i][0]
    ds = np.linspace(-0.1, 0.1, 2001)
    m = np.array([float(M(eq + d)) for d in ds])
    assert np.max(np.abs(np.diff(m))) < 0.05  # no jump (printed offsets differ by 0.26 / 1.21 N m)
    slopes = np.array([float(dM(eq + d)) for d in ds])
    assert np.all(np.isfinite(slopes)) and np.max(np.abs(slopes)) < 200


def test_thesis_law_uses_linear_toe_and_hip():
    assert float(ca.substitute(thesis_potential(0, x, 2.0, 0.1, 0.02), x, 0.6)) == pytest.approx(0.25)
    assert float(ca.substitute(linear_potential(3, x, 2.0, 0.1, 0.02), x, 0.6)) == pytest.approx(0.25)


def test_half_sine_and_table():
    f = ca.Function("f", [x], [half_sine(x, 25.35, 0.01, 0.06)])
    assert float(f(0.0)) == 0.0 and float(f(0.08)) == 0.0
    assert float(f(0.04)) == pytest.approx(25.35)
    assert float(f(0.025)) == pytest.approx(25.35 * math.sin(math.pi / 4))
    g = ca.Function("g", [x], [table(x, [0.0, 0.02, 0.05], [0.0, 20.0, 5.0])])
    assert float(g(0.01)) == pytest.approx(10.0)
    assert float(g(0.035)) == pytest.approx(12.5)
    assert float(g(0.06)) == 0.0 and float(g(-0.01)) == 0.0
