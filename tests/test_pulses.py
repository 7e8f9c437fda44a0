"""Smooth finger pulses: the raised cosine (sin^2) is differentiable in its timing at
every output sample, edges included; the half-sine is not (the reason it was added)."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from problems import f1

import bxopt
from bxopt.hybrid.phases import model_spec, output_grid, pack_params
from bxopt.model.side import build_model

#: Pulse on the output grid's samples: start 10 ms, duration 60 ms, 1 ms samples, so both
#: edges fall on samples.
START, DUR = 0.01, 0.06
H = 1e-7          # central-difference step, s (truncation ~ H^2 F''' ~ 1e-8 of the slope scale)


def _sampled_force(profile: str):
    """(AD Jacobian, central differences) of the finger force F_finger_x at every output
    sample of Table 4-2's F-1 w.r.t. (F_start, F_dur), from the model's own channels."""
    s = f1()
    ph = s.phases[0]
    ph = replace(ph, finger=replace(ph.finger, profile=profile, start=START, duration=DUR))
    sc = replace(s, phases=(ph,))
    m = build_model(model_spec(sc, ph))
    assert m.spec.finger == profile
    p0 = pack_params(m, sc, ph, sc.shackle.theta, ph.duration)
    grid = output_grid(ph.duration, sc.solver.output_dt)
    x0 = np.asarray(m.init(ph.initial.phi, ph.initial.dphi, p0)).ravel()
    pm = ca.MX.sym("p", p0.size)
    k = m.channel_names.index("F_finger_x")
    ys = ca.vertcat(*[m.out(x0, np.zeros(m.nz), pm, float(sg), np.zeros(2))[k] for sg in grid])
    idx = [m.index("F_start"), m.index("F_dur")]
    J = ca.Function("J", [pm], [ys, ca.jacobian(ys, pm)[:, idx]])
    y0, ad = (np.asarray(o) for o in J(p0))
    fd = np.empty_like(ad)
    for c, i in enumerate(idx):
        pp, pn = p0.copy(), p0.copy()
        pp[i] += H
        pn[i] -= H
        fd[:, c] = (np.asarray(J(pp)[0]).ravel() - np.asarray(J(pn)[0]).ravel()) / (2 * H)
    t = ph.duration * grid
    return t, y0.ravel(), ad, fd


def test_raised_cosine_timing_gradient_at_every_sample():
    """AD = finite differences at every sample (relative 1e-5 of the slope's scale,
    peak pi / duration), both edges being samples."""
    t, y, ad, fd = _sampled_force("raised-cosine")
    edges = [int(np.argmin(np.abs(t - START))), int(np.argmin(np.abs(t - START - DUR)))]
    assert all(abs(t[e] - x) < 1e-12 for e, x in zip(edges, (START, START + DUR)))
    assert np.max(np.abs(y)) > 10.0                     # the pulse is there
    scale = np.max(np.abs(ad), axis=0)
    assert np.all(np.abs(ad - fd) <= 1e-5 * scale), np.max(np.abs(ad - fd) / scale, axis=0)


def test_half_sine_timing_gradient_breaks_at_an_edge():
    """The same check fails for the half-sine at its edge samples (its slope jumps there):
    the test above can fail."""
    t, _, ad, fd = _sampled_force("half-sine")
    scale = np.max(np.abs(ad), axis=0)
    assert np.max(np.abs(ad - fd) / scale) > 0.1


def test_raised_cosine_profile():
    """Peak at mid-pulse, sin^2 shape, zero outside, through a simulation too."""
    from bxopt.model.laws import raised_cosine

    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [raised_cosine(x, 20.0, 0.01, 0.06)])
    assert float(f(0.04)) == pytest.approx(20.0)
    assert float(f(0.025)) == pytest.approx(20.0 * np.sin(np.pi / 4) ** 2)
    assert float(f(0.0)) == 0.0 and float(f(0.08)) == 0.0
    s = f1()
    ph = s.phases[0]
    tr = bxopt.simulate(replace(s, phases=(replace(ph, finger=replace(ph.finger, profile="raised-cosine")),)))
    F = np.hypot(tr["F_finger_x"], tr["F_finger_y"])
    assert F.max() == pytest.approx(ph.finger.peak, rel=1e-6)
