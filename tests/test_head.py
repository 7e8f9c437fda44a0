"""Head swing, section 4.6.1: (4-2) integrated vs the closed forms of (4-3)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from bxopt.errors import InputError
from bxopt.model import head
from bxopt.model.head import Neck, head_position, head_response, step_response_closed_form, transfer

NECK = Neck()


def test_table_a1_neck():
    # k = E I / l, I = pi a b^3 / 4 with a, b = 12, 8.45 mm, E = 6.1 MPa, l = 76.2 mm.
    assert head.FINGER_I == pytest.approx(5.6865e-9, rel=1e-4)
    assert NECK.k == pytest.approx(0.45521, rel=1e-4)
    assert NECK.J == pytest.approx(0.05 * 0.0762**2, rel=1e-12)
    assert NECK.zeta == pytest.approx(0.130, abs=5e-4)
    assert NECK.omega_n == pytest.approx(39.60, rel=1e-3)
    assert Neck.from_table_a1() == NECK
    # Table A-1's mass and "inertia" are a 76.2 mm solid elliptic rod's rho pi a b l and m (a^2 + b^2) / 5.
    a, b = head.FINGER_SEMI_MAJOR, head.FINGER_SEMI_MINOR
    assert 1000 * math.pi * a * b * head.FINGER_LENGTH == pytest.approx(head.FINGER_MASS, rel=2e-3)
    assert head.FINGER_MASS * (a * a + b * b) / 5 == pytest.approx(head.FINGER_INERTIA, rel=1e-3)
    # k follows the length: a shorter neck is stiffer.
    assert Neck(l=0.0381).k == pytest.approx(2 * NECK.k, rel=1e-12)


def test_neck_rejects_bad_parameters():
    for kw, field in [({"m_head": 0.0}, "neck.m_head"), ({"l": -0.1}, "neck.l"), ({"k": 0.0}, "neck.k"),
                      ({"b": -1e-3}, "neck.b"), ({"m_head": math.nan}, "neck.m_head")]:
        with pytest.raises(InputError) as e:
            Neck(**kw)
        assert e.value.field == field
    with pytest.raises(InputError):
        Neck.from_table_a1(zeta=-0.1)
    with pytest.raises(InputError):
        head_response([0.0, 0.0], [0.0, 1.0], NECK)
    with pytest.raises(InputError):
        head_response([0.0, 1.0], [0.0], NECK)


def test_private_expm_matches_scipy():
    A = np.random.default_rng(1).normal(size=(6, 4, 4)) * 3.0
    ref = np.array([expm(a) for a in A])
    assert np.max(np.abs(head._expm(A) - ref) / np.max(np.abs(ref), axis=(1, 2))[:, None, None]) < 1e-11


def _smoothed_step(w):
    """Raised-cosine step from 0 to 1 over [0, w] s, 50 samples across it; t to 1 s."""
    t = np.concatenate([np.linspace(-0.01, 0.0, 11)[:-1], np.linspace(0.0, w, 51),
                        np.linspace(w, 1.0, 10001)[1:]])
    return t, 0.5 - 0.5 * np.cos(np.pi * np.clip(t / w, 0.0, 1.0))


@pytest.mark.parametrize("zeta", [head.FINGER_ZETA, 1.0, 3.0, 0.0])
def test_smoothed_step_matches_closed_form(zeta):
    # A raised-cosine step of width w equals the ideal step delayed by w/2 up to
    # var(pulse)/2 * max|gamma''| = (w^2 (1/12 - 1/(2 pi^2)) / 2) * max|gamma''|, below 1e-6 here
    # (w = 1e-5 s, max|gamma''| ~ wn^2 (1 + 4 zeta^2) ~ 6e4 rad/s^2 at zeta = 3); gamma' to 1e-4 rad/s.
    neck = Neck(b=2 * zeta * math.sqrt(NECK.k * NECK.J))
    w = 1e-5
    t, beta = _smoothed_step(w)
    g, dg = head_response(t, beta, neck)
    gc, dgc = step_response_closed_form(t - w / 2, neck)
    after = t >= w
    assert np.max(np.abs(g - gc)[after]) < 1e-6
    assert np.max(np.abs(dg - dgc)[after]) < 1e-4
    assert np.all(g[t <= 0] == 0.0)


def test_closed_form_limits():
    # gamma(0+) = 0, gamma'(0+) = b/J (the b s zero of 4-3), gamma -> 1; continuous across zeta = 1.
    t = np.array([0.0, 0.05, 0.2, 5.0])
    g, dg = step_response_closed_form(t, NECK)
    assert g[0] == 0.0 and dg[0] == pytest.approx(NECK.b / NECK.J, rel=1e-12)
    assert g[-1] == pytest.approx(1.0, abs=1e-8)
    bc = 2 * math.sqrt(NECK.k * NECK.J)
    crit = step_response_closed_form(t, Neck(b=bc))[0]
    for eps in (1e-9, -1e-9):
        assert np.allclose(step_response_closed_form(t, Neck(b=bc * (1 + eps)))[0], crit, atol=1e-7)


def test_integration_matches_an_independent_ode_solver():
    # Arbitrary non-uniform samples; solve_ivp on the same linearly interpolated input.
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(2e-3, 8e-3, 60))
    beta = np.cumsum(rng.normal(0, 0.02, t.size))
    g, dg = head_response(t, beta, NECK, gamma0=0.1, dgamma0=-0.5)
    J, b, k = NECK.J, NECK.b, NECK.k

    def rhs(tau, y, i):
        s = (beta[i + 1] - beta[i]) / (t[i + 1] - t[i])
        be = beta[i] + s * (tau - t[i])
        return [y[1], (-b * (y[1] - s) - k * (y[0] - be)) / J]

    # Interval by interval, so the kinks of the input do not cost accuracy.
    y = np.array([0.1, -0.5])
    out = [y]
    for i in range(t.size - 1):
        y = solve_ivp(rhs, (t[i], t[i + 1]), y, args=(i,), method="DOP853", rtol=1e-12, atol=1e-14,
                      first_step=(t[i + 1] - t[i]) / 4).y[:, -1]
        out.append(y)
    ref = np.array(out)
    assert np.max(np.abs(g - ref[:, 0])) < 1e-9
    assert np.max(np.abs(dg - ref[:, 1])) < 1e-8


def test_dc_gain_is_one():
    assert transfer(0.0, NECK) == pytest.approx(1.0, abs=1e-15)
    t = np.linspace(0.0, 4.0, 4001)
    beta = np.full_like(t, 0.3)
    g, dg = head_response(t, beta, NECK)                      # relaxed start: stays put
    assert np.max(np.abs(g - 0.3)) < 1e-12 and np.max(np.abs(dg)) < 1e-12
    g, dg = head_response(t, beta, NECK, gamma0=0.0, dgamma0=0.0)
    assert g[-1] == pytest.approx(0.3, abs=1e-8)              # e^(-sigma t) ~ 1e-9 at 4 s
    assert abs(dg[-1]) < 1e-7


@pytest.mark.parametrize("ratio", [0.3, 1.0, 2.0, 5.0])
def test_frequency_response_matches_transfer_function(ratio):
    # beta = A sin(w t); after the transient (e^(-sigma t) ~ 1e-9 at t = 4 s) gamma is a sinusoid
    # of gain |G(i w)| and phase arg G(i w) of (4-3). Linear interpolation of the input at
    # h = 1e-4 s damps the fundamental by (w h)^2 / 12 <= 4e-5; tolerance 1e-4.
    w = ratio * NECK.omega_n
    h = 1e-4
    t = np.arange(0.0, 4.0 + 0.5 * h, h)
    A = 0.2
    g, _ = head_response(t, A * np.sin(w * t), NECK, gamma0=0.0, dgamma0=0.0)
    tail = t >= 4.0 - 2 * (2 * math.pi / w)
    X = np.stack([np.sin(w * t[tail]), np.cos(w * t[tail]), np.ones(tail.sum())], axis=1)
    cs, cc, _ = np.linalg.lstsq(X, g[tail], rcond=None)[0]
    G = transfer(1j * w, NECK)
    # gamma = |G| A sin(w t + arg G), so (cs + i cc) / A = G: gain and phase at once.
    assert abs((cs + 1j * cc) / A - G) < 1e-4 * abs(G)
    assert abs(math.hypot(cs, cc) / A - abs(G)) < 1e-4 * abs(G)


def test_head_position_geometry():
    p = head_position([1.0, 2.0], 0.0, math.pi / 2, a=0.1, l_neck=0.0762)
    assert np.allclose(p, [1.1, 2.0762])
    p3 = head_position([1.0, 5.0, 2.0], 0.0, math.pi / 2, a=0.1, l_neck=0.0762)
    assert np.allclose(p3, [1.1, 5.0, 2.0762])                 # plan = XZ, y kept
    c = np.zeros((3, 2))
    be = np.array([0.0, math.pi / 2, math.pi])
    p = head_position(c, be, be, a=0.099)                      # neck straight: a + l along beta_e
    r = 0.099 + head.NECK_LENGTH
    assert np.allclose(p, np.stack([r * np.cos(be), r * np.sin(be)], axis=1))
    with pytest.raises(InputError):
        head_position([1.0, 2.0, 3.0, 4.0], 0.0, 0.0, a=0.1)
    with pytest.raises(InputError):
        head_position([1.0, 2.0], 0.0, 0.0, a=-0.1)


def test_compiled_recurrence_equals_the_python_loop(monkeypatch):
    """The head recurrence runs compiled when a C compiler is there (bxopt/backends/csrc/util.c) and
    as a Python loop otherwise: the same arithmetic, equal to round-off."""
    from bxopt.backends import compiled as engine

    if engine.util() is None:
        pytest.skip("no C compiler")
    t = np.linspace(0.0, 0.5, 501)
    beta = 0.8 * np.sin(9.0 * t) + 0.3 * t
    g_c, v_c = head_response(t, beta, NECK)
    monkeypatch.setattr(engine, "util", lambda: None)
    g_p, v_p = head_response(t, beta, NECK)
    assert np.allclose(g_c, g_p, rtol=0, atol=1e-14) and np.allclose(v_c, v_p, rtol=0, atol=1e-12)
