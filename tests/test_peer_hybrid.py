"""The plain-numpy peer of the hybrid Table 4-2 run (``studies/bench/peers/peer_hybrid.py``)
against ``studies.bench.peers.reference`` and bxopt's CasADi/IDAS model.

What is compared, and the measured agreement (stated next to each tolerance):

* right-hand sides, state by state: the free chain against ``ReferenceModel.rhs``; the
  sliding mode (accelerations, N, M_c, states off the sliding manifold so the Baumgarte
  terms count) and the plan view against bxopt's exact KKT solve ``z_init``;
* the touch-down map (projection and plastic impact) against ``bxopt.hybrid.transitions.apply_flatten``
  and ``apply_impact`` at the same state, and its own properties;
* the whole hybrid run F1 -> SF2a -> SF2b at tight tolerances (peer DOP853 rtol 1e-10,
  bxopt IDAS reltol 1e-10): event times and joint angles along the trajectory;
* the fixed-step RK5 peer (``run_peer_rk5``, thesis eq 3-21) against the scipy peer at tight
  tolerance, and its convergence in the step.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bxopt.config import load_scenario
from bxopt.hybrid.phases import model_spec, pack_params
from bxopt.hybrid.transitions import apply_flatten as project
from bxopt.hybrid.transitions import apply_impact as impact
from bxopt.model import kinematics as kin
from bxopt.model.side import build_model
from bxopt.readings import old_readings
from studies.bench.peers.peer_hybrid import (
    HYBRID_TOML,
    RK5_EVENT_XTOL,
    S_INV,
    PlanView,
    SidePlane,
    bxopt_reference,
    compare,
    output_grid,
    rk5_lattice,
    rk5_step,
    run_peer,
    run_peer_rk5,
    to_chi,
)
from studies.bench.peers.reference import ReferenceModel, rk5_thesis

PHI = list(kin.PHI_IDX)

#: Relative rhs agreement (max |diff| / max |value| over random states). Measured: free chain
#: vs ReferenceModel 7e-14, slide mode vs bxopt 7e-13 (accelerations) and 4e-13 (N, M_c),
#: plan view vs bxopt 2e-13.
RHS_RTOL = 5e-12
#: Hybrid run, peer DOP853 rtol 1e-10 / atol 1e-12 against bxopt reltol 1e-10 / abstol 1e-12.
#: Event times: measured 1.3e-10 s (bxopt's event refinement stops at a 1e-10 s bracket).
EVENT_T_TOL = 1e-9
#: Joint angles along the whole run: measured 1.29e-7 rad, right after the F1 touch-down;
#: bxopt's flattening projection stops at |C| < 1e-13 while its fixed-point iteration
#: converges only linearly, 1.3e-7 rad short of the point it converges to (which the peer
#: reproduces to 2e-16, test_projection_matches_bxopt). For scale: +1 % on eps_v moves F1 by
#: 2.7e-6 rad, +0.1 % on the foot mass by 4.8e-6 rad (test_hybrid_detects_model_change).
PHI_TOL = 1e-6
#: Joint angles where no flattening came yet (F1 up to its touch-down, SF2a): measured 2.3e-11 rad.
PHI_TOL_SMOOTH = 2e-10


@pytest.fixture(scope="module")
def scenario():
    return old_readings(load_scenario(HYBRID_TOML))      # pinned to the readings before issue 12


@pytest.fixture(scope="module")
def bx_traj(scenario):
    return bxopt_reference(scenario, 1e-10, 1e-12)


@pytest.fixture(scope="module")
def peer(scenario):
    return run_peer(scenario, "DOP853", 1e-10, 1e-12, scenario.solver.output_dt)


def _random_states(phase, rng, n, spread=0.3):
    for _ in range(n):
        yield (float(rng.uniform(0.0, 0.1)),
               np.r_[np.asarray(phase.initial.phi) + spread * rng.normal(size=4), 2.0 * rng.normal(size=4)])


# ------------------------------------------------------------------------- (a) right-hand sides
@pytest.mark.parametrize("idx", [0, 2], ids=["F1-finger", "SF2b-turning"])
def test_free_rhs_equals_reference(scenario, idx):
    ph = scenario.phases[idx]
    ref, pe = ReferenceModel(scenario, ph), SidePlane(scenario, ph)
    rng = np.random.default_rng(1)
    for t, y in _random_states(ph, rng, 30):
        a, b = ref.rhs(t, y), pe.rhs_free(t, y)
        assert np.max(np.abs(a - b)) <= RHS_RTOL * np.max(np.abs(a)), (t, y)
    assert pe.nfev == 30


def test_free_rhs_sees_the_finger_load(scenario):
    """The F1 states above are drawn inside the finger pulse (0..60 ms): the peer's load matters."""
    ph = scenario.phases[0]
    pe = SidePlane(scenario, ph)
    nof = SidePlane(scenario, dataclasses.replace(ph, finger=dataclasses.replace(ph.finger, peak=0.0)))
    y = np.r_[ph.initial.phi, np.zeros(4)]
    assert np.max(np.abs(pe.rhs_free(0.03, y) - nof.rhs_free(0.03, y))) > 1.0


@pytest.mark.parametrize("idx", [0, 2], ids=["F1", "SF2b"])
def test_slide_rhs_equals_bxopt(scenario, idx):
    ph = scenario.phases[idx]
    th0 = scenario.shackle.theta
    pe = SidePlane(scenario, ph, th0)
    model = build_model(model_spec(scenario, ph, "slide"))
    rng = np.random.default_rng(2)
    for t, y in _random_states(ph, rng, 15):
        p = pack_params(model, scenario, ph, th0, 0.1, t_off=t)
        x = np.asarray(model.init(y[:4], y[4:], p)).ravel()
        z = np.asarray(model.z_init(x, p, 0.0)).ravel()
        acc, N, Mc = z[PHI], z[model.nq + model.normal_index], z[model.nq + model.moment_index]
        a = pe.rhs_slide(t, y)[4:]
        n_p, m_p = pe.contact_forces(t, y)
        assert np.max(np.abs(a - acc)) <= RHS_RTOL * np.max(np.abs(acc))
        assert abs(n_p - N) <= RHS_RTOL * max(abs(N), 1.0)
        assert abs(m_p - Mc) <= RHS_RTOL * max(abs(Mc), 1.0)
        assert pe.normal_force(t, y) == n_p              # the cached indicator at the last rhs state


@pytest.mark.parametrize("gravity", [False, True])
def test_plan_rhs_equals_bxopt(scenario, gravity):
    ph = scenario.phases[1]
    ph = dataclasses.replace(ph, pallet=dataclasses.replace(ph.pallet, gravity=gravity, rest=(0.1, -0.2)))
    slope, yaw, L = scenario.shackle.theta, 0.3, (ph.pallet.L_t, ph.pallet.L_b)
    pv = PlanView(scenario, ph, yaw, slope, L)
    model = build_model(model_spec(scenario, ph, "free"))
    rng = np.random.default_rng(3)
    for _ in range(15):
        t, y = float(rng.uniform(0.0, 0.1)), rng.normal(size=4)
        p = pack_params(model, scenario, ph, yaw, 0.1, t_off=t, yaw=yaw, slope=slope, plan=L)
        x = np.asarray(model.init([y[0], 0, 0, y[1]], [y[2], 0, 0, y[3]], p)).ravel()
        acc = np.asarray(model.z_init(x, p, 0.0)).ravel()[[4, 6]]
        assert np.max(np.abs(pv.rhs(t, y)[2:] - acc)) <= RHS_RTOL * np.max(np.abs(acc))


# ------------------------------------------------------------------------- (c) touch-down map
def _touchdown(peer, phase="F1"):
    return next(e for e in peer["events"] if e["kind"] == "touchdown" and e["phase"] == phase)


def _fd_constraint_rate(pe, phi, dphi, h=1e-6):
    """d/dt of (C1, C2) along phi + s dphi by central differences (independent of the peer's G)."""
    return (pe.slide_residuals(0.0, np.r_[phi + h * dphi, dphi])[0]
            - pe.slide_residuals(0.0, np.r_[phi - h * dphi, dphi])[0]) / (2 * h)


@pytest.mark.parametrize("momentum", ["bxopt", "joint"])
def test_impact_keeps_position_and_meets_velocity_constraints(scenario, peer, momentum):
    ph = scenario.phases[0]
    pe = SidePlane(scenario, ph)
    ev = _touchdown(peer)
    t, y_m = ev["t_local"], ev["y_before"]
    phi_p = pe.project(t, y_m[:4])
    C = pe.slide_residuals(t, np.r_[phi_p, y_m[4:]])[0]
    assert np.max(np.abs(C)) < 1e-13
    y_in = np.r_[phi_p, y_m[4:]]
    assert np.max(np.abs(_fd_constraint_rate(pe, phi_p, y_m[4:]))) > 0.1   # the approach violates them (5)
    y_p, lam = pe.impact(t, y_in, y_m[:4] if momentum == "bxopt" else None)
    assert np.array_equal(y_p[:4], y_in[:4])
    assert np.max(np.abs(_fd_constraint_rate(pe, phi_p, y_p[4:]))) < 1e-9    # measured 6e-11 (the FD's error)
    assert np.max(np.abs(pe.slide_residuals(t, y_p)[1])) < 1e-12
    assert lam[0] > 0                                                         # a compressive impulse
    y_pp, lam2 = pe.impact(t, y_p)                                            # idempotent
    assert np.max(np.abs(y_pp - y_p)) < 1e-11 and np.max(np.abs(lam2)) < 1e-12
    if momentum == "joint":                      # F1's shackle is at rest: a plastic impact loses energy
        T_m, T_p = pe.energy(t, y_in)[0], pe.energy(t, y_p)[0]
        assert 0.0 < T_p < T_m


def test_projection_matches_bxopt(scenario, peer):
    """The flattened configuration against bxopt's ``project`` at the same pre-event state."""
    ph = scenario.phases[0]
    ev = _touchdown(peer)
    t, y_m = ev["t_local"], ev["y_before"]
    pe = SidePlane(scenario, ph)
    phi_p = pe.project(t, y_m[:4])
    model = build_model(model_spec(scenario, ph, "slide"))
    p = pack_params(model, scenario, ph, scenario.shackle.theta, 0.22 - t, t_off=t)
    x = np.asarray(model.init(y_m[:4], y_m[4:], p)).ravel()
    xb = project(model, x, p, 0.0)
    # measured 1.3e-7 rad: bxopt stops at |C| < 1e-13, short of its fixed point (PHI_TOL's note)
    assert np.max(np.abs(xb[PHI] - phi_p)) < 1e-6
    # bxopt's own iteration run on until its step vanishes: measured 2e-16 rad
    nq = model.nq
    M0 = np.asarray(model.mech(x, p, 0.0)[0])
    y = xb.copy()
    for _ in range(100):
        _, G, C, *_ = (np.asarray(o) for o in model.mech(y, p, 0.0))
        K = np.block([[M0, G.T], [G, np.zeros((G.shape[0], G.shape[0]))]])
        dq = np.linalg.solve(K, np.concatenate([M0 @ (x[:nq] - y[:nq]), -C.ravel()]))[:nq]
        y[:nq] += dq
        if np.max(np.abs(dq)) < 1e-15:
            break
    assert np.max(np.abs(y[PHI] - phi_p)) < 1e-12
    # the minimal-coordinate metric is a different map (2.8e-2 rad here)
    assert np.max(np.abs(pe.project(t, y_m[:4], metric="joint") - phi_p)) > 1e-4


def test_impact_matches_bxopt(scenario, peer):
    """dphi+ and the contact impulses against bxopt's ``impact`` (full coordinates) at the
    flattened configuration with the pre-event velocities."""
    ph = scenario.phases[0]
    ev = _touchdown(peer)
    t, y_m = ev["t_local"], ev["y_before"]
    pe = SidePlane(scenario, ph)
    phi_p = pe.project(t, y_m[:4])
    y_p, lam = pe.impact(t, np.r_[phi_p, y_m[4:]], y_m[:4])
    model = build_model(model_spec(scenario, ph, "slide"))
    p = pack_params(model, scenario, ph, scenario.shackle.theta, 0.22 - t, t_off=t)
    x = np.asarray(model.init(y_m[:4], y_m[4:], p)).ravel()
    nq = model.nq
    xf = np.r_[np.asarray(model.init(phi_p, np.zeros(4), p)).ravel()[:nq], x[nq:]]
    xp, Lam = impact(model, xf, p, 0.0)
    # measured 5e-14 rad/s, 0 N s and 1e-17 N m s
    assert np.max(np.abs(xp[nq:][PHI] - y_p[4:])) < 1e-12
    assert abs(Lam[model.normal_index] - lam[0]) < 1e-12
    assert abs(Lam[model.moment_index] - lam[1]) < 1e-12
    # carrying the joint rates instead of the body centre's velocity is a different map (0.94 rad/s here)
    y_j, _ = pe.impact(t, np.r_[phi_p, y_m[4:]])
    assert np.max(np.abs(y_j[4:] - y_p[4:])) > 1e-2


def test_to_chi_inverts():
    phi = np.array([0.3, -1.2, 2.0, 0.7])
    assert np.allclose(S_INV @ to_chi(phi), phi, rtol=0, atol=1e-15)


# ------------------------------------------------------------------------- (b) the hybrid run
def test_hybrid_matches_bxopt(peer, bx_traj):
    r = compare(peer, bx_traj)
    assert r["event_kinds_match"] and r["n_events"] == (3, 3)
    assert [e["kind"] for e in peer["events"]] == ["touchdown", "touchdown", "release"]
    assert r["dt_event_max"] < EVENT_T_TOL
    assert all(v["paired_by"] == "sample" for v in r["per_phase"].values())     # same samples, events too
    assert r["dphi_max"] < PHI_TOL
    # before any flattening (F1 up to the touch-down's pre-event sample, all of SF2a)
    ph = peer["phases"][0]
    sel = np.nonzero(bx_traj.phase == "F1")[0]
    k = int(np.nonzero(np.diff(ph["t"]) == 0)[0][0]) + 1
    bx = np.column_stack([bx_traj[f"phi{i}"][sel] for i in range(1, 5)])
    assert np.max(np.abs(ph["phi"][:k] - bx[:k])) < PHI_TOL_SMOOTH
    assert r["per_phase"]["SF2a"]["dphi_max"] < PHI_TOL_SMOOTH


def test_hybrid_time_and_durations(peer, scenario):
    """Phase durations (SF2b capped at vertical), phase-local 1 ms grids, event samples twice."""
    d = [ph["duration"] for ph in peer["phases"]]
    assert d[:2] == [0.22, 0.174]
    assert d[2] == min(0.116, (math.pi / 2 - scenario.shackle.theta) / 8.73)
    assert [ph["t_start"] for ph in peer["phases"]] == pytest.approx([0.0, 0.22, 0.394], abs=1e-15)
    for ph in peer["phases"]:
        t = ph["t"]
        assert t[0] == 0.0 and t[-1] == pytest.approx(ph["duration"], abs=1e-15)
        assert np.all(np.diff(t) >= 0) and np.max(np.diff(t)) <= 1e-3 + 1e-12
    ev = peer["events"][0]
    assert ev["t"] == ev["t_local"] + peer["phases"][0]["t_start"]
    assert peer["nfev"] > 0


def test_hybrid_detects_model_change(scenario, bx_traj):
    """The tolerances are tight enough to see a 0.1 % change of the foot mass (4.8e-6 rad,
    1.9e-7 s measured)."""
    b = scenario.bird
    sc = dataclasses.replace(scenario, bird=dataclasses.replace(b, m=(b.m[0] * 1.001, *b.m[1:]), I=b.I))
    r = compare(run_peer(sc, "DOP853", 1e-10, 1e-12), bx_traj)
    assert r["dphi_max"] > 3 * PHI_TOL and r["dt_event_max"] > 30 * EVENT_T_TOL


# ------------------------------------------------------------------------- (d) the fixed-step RK5 peer
#: run_peer_rk5 at h = 0.4 ms (h' = 1/3 ms on the 1 ms grid) against the scipy peer at DOP853
#: rtol 1e-10 (fixture ``peer``). Event times: measured 1.3e-11, 1.4e-11, 1.4e-12 s (7.7e-11 s
#: at h = 0.2 ms). They are set by the bisection, which stops at a 1e-10 s bracket and takes its
#: late end: with the bracket shrunk to 1e-14 s the difference is 5e-15..2.3e-13 s (RK5's own
#: error in the event time, DOP853's included), so the bound is the bracket; 2x it here.
RK5_EVENT_T_TOL = 2 * RK5_EVENT_XTOL
#: Angles per phase. F1: measured 4.51e-7 rad (4.8e-8 at h = 0.2 ms), made after t = 0.10 s
#: where the sliding velocity reverses and the friction tanh(v / eps_v), eps_v = 1 mm/s,
#: switches within about 0.35 ms, one step; before that 1e-10. SF2a: 2.7e-11 (DOP853's own
#: error, the same against rtol 1e-13; RK5 is at 3e-14). SF2b: 6.7e-11 (3.8e-10 at h = 0.2 ms):
#: the event samples and the post-event states, moved by where the event time fell in the
#: 1e-10 s bracket times rates of a few rad/s (2e-12 with a 1e-14 s bracket).
RK5_PHI_TOL = {"F1": 1e-6, "SF2a": 1e-10, "SF2b": 1e-9}


@pytest.fixture(scope="module")
def rk5(scenario):
    return run_peer_rk5(scenario, 4e-4, scenario.solver.output_dt)


def test_rk5_step_is_rk5_thesis(scenario):
    """``rk5_step`` is one step of ``studies.bench.peers.reference.rk5_thesis``, bit for bit (a1 given or not)."""
    ph = scenario.phases[0]
    rng = np.random.default_rng(4)
    for t, y in _random_states(ph, rng, 5):
        for h in (4e-4, 1.234e-5):
            pe = SidePlane(scenario, ph)
            ts, Y = rk5_thesis(pe.rhs_free, t, y, t + h, h)
            assert len(ts) == 2
            hh = min(h, (t + h) - t)          # the step rk5_thesis takes
            assert np.array_equal(rk5_step(pe.rhs_free, t, y, hh), Y[-1])
            assert np.array_equal(rk5_step(pe.rhs_free, t, y, hh, pe.rhs_free(t, y)), Y[-1])


def test_rk5_lattice_hits_the_output_grid():
    grid = output_grid(0.22, 1e-3)
    lat, h_step = rk5_lattice(grid, 4e-4)
    assert h_step == pytest.approx(1e-3 / 3, rel=1e-12)
    assert np.array_equal(lat[::3], grid) and len(lat) == 3 * 220 + 1
    assert np.max(np.diff(lat)) <= 4e-4
    assert rk5_lattice(grid, 2e-4)[1] == pytest.approx(2e-4, rel=1e-12)
    assert rk5_lattice(grid, 5e-3)[1] == pytest.approx(1e-3, rel=1e-12)     # at most the grid step


def test_rk5_matches_tight_peer(rk5, peer):
    assert [e["kind"] for e in rk5["events"]] == [e["kind"] for e in peer["events"]]
    assert [e["kind"] for e in rk5["events"]] == ["touchdown", "touchdown", "release"]
    assert [e["phase"] for e in rk5["events"]] == [e["phase"] for e in peer["events"]]
    dt_ev = max(abs(a["t"] - b["t"]) for a, b in zip(rk5["events"], peer["events"]))
    assert dt_ev < RK5_EVENT_T_TOL
    for a, b in zip(rk5["phases"], peer["phases"]):
        assert a.keys() == b.keys() and (a["name"], a["duration"], a["t_start"]) == (b["name"], b["duration"],
                                                                                 b["t_start"])
        assert a["t"].shape == b["t"].shape and a["phi"].shape == b["phi"].shape
        assert np.max(np.abs(a["t"] - b["t"])) < RK5_EVENT_T_TOL        # the grid exact, event samples twice
        assert np.max(np.abs(a["phi"] - b["phi"])) < RK5_PHI_TOL[a["name"]], a["name"]
    assert rk5["h_steps"] == pytest.approx([1e-3 / 3] * 3, rel=1e-12)
    # six calls a lattice step (1530 of them); on top, measured 363: the event bisections
    # (5 calls a halving, a1 reused), the steps split at events and dwell ends, first stages
    n_steps = sum(round(ph["duration"] / hs) for ph, hs in zip(rk5["phases"], rk5["h_steps"]))
    assert 6 * n_steps <= rk5["nfev"] <= 6 * n_steps + 1000


def test_rk5_events_are_located(rk5, scenario):
    """The pre-event state is the bisection bracket's late end: the indicator just crossed."""
    by_name = {ph.name: ph for ph in scenario.phases}
    for ev in rk5["events"]:
        pe = SidePlane(scenario, by_name[ev["phase"]], scenario.shackle.theta)    # F1 does not turn
        t, y = ev["t_local"], ev["y_before"]
        if ev["kind"] == "touchdown":          # gap rate ~0.1 m/s: measured -6.8e-12, -2.7e-12 m
            assert -1e-10 < pe.gap(t, y) <= 0.0
        else:                                  # measured -3.9e-10 N
            assert -1e-8 < pe.contact_forces(t, y)[0] <= 0.0


def test_rk5_converges(scenario):
    """Halving h (0.4 -> 0.2 ms, on a 2 ms grid so h' = h): the angle error against DOP853 rtol
    1e-10 shrinks by a factor 22 (1.06e-6 -> 4.8e-8 rad, both F1's; order 5 asymptotically gives
    32, the friction reversal is still resolved by only one or two steps; 0.2 -> 0.1 ms: 57)."""
    dt = 2e-3
    ref = run_peer(scenario, "DOP853", 1e-10, 1e-12, dt)

    def err(h):
        r = run_peer_rk5(scenario, h, dt)
        assert r["h_steps"] == pytest.approx([h] * 3, rel=1e-12)
        assert [e["kind"] for e in r["events"]] == [e["kind"] for e in ref["events"]]
        return max(float(np.max(np.abs(a["phi"] - b["phi"]))) for a, b in zip(r["phases"], ref["phases"]))

    e1, e2 = err(4e-4), err(2e-4)
    assert e1 < 3e-6
    assert e1 / e2 > 8
