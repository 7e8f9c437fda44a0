"""SF-2a (plan view): kinematics, toe speed, invariants, sidewall impact, phase chaining."""

import math

import numpy as np
import pytest
from problems import chain_mapped, sf2a

import bxopt

R, DP, LSUM = 0.305, 0.178 * math.cos(math.radians(30)), 0.194


@pytest.fixture(scope="module")
def walls():
    return bxopt.simulate(sf2a(gravity=True, walls=(0.07, 0.07), contact="rigid", dphi=(3.0, 0.0, 0.0, 0.0)))


def test_plan_kinematics_by_hand():
    """At the start (theta_y = 0, beta = 0): toe at (D cos theta_p, 0) = (0.154, 0) m as
    Table 4-2, centre L_t + L_b = 0.194 m behind it at (-0.040, 0) m as Table 4-2."""
    tr = bxopt.simulate(sf2a(duration=0.01, output_dt=0.001))
    assert tr["J1x"][0] == pytest.approx(DP, abs=1e-12) and tr["J1y"][0] == pytest.approx(0.0, abs=1e-12)
    assert tr["J5x"][0] == pytest.approx(DP - LSUM, abs=1e-12) and tr["J5y"][0] == pytest.approx(0.0, abs=1e-12)
    assert DP == pytest.approx(0.154, abs=5e-4) and DP - LSUM == pytest.approx(-0.040, abs=5e-4)
    # the hip is L_t from the toe along the leg line at theta_y + beta1
    for k in range(len(tr)):
        a = tr["theta"][k] + tr["phi1"][k]
        assert tr["J4x"][k] == pytest.approx(tr["J1x"][k] - 0.1725 * math.cos(a), abs=1e-9)


def test_toe_speed_is_omega_times_distance_from_axis():
    """|V1| = omega_y (R + D cos theta_p) = 4.51 x 0.459 = 2.070 m/s (Table 4-2: 2.07)."""
    tr = bxopt.simulate(sf2a(duration=0.05, output_dt=0.0005))
    v = np.hypot(np.gradient(tr["J1x"], tr.t), np.gradient(tr["J1y"], tr.t))[1:-1]
    assert np.max(np.abs(v - 4.51 * (R + DP))) < 1e-4  # central differences: (omega h)^2/6 ~ 1e-6 relative
    d = np.hypot(tr["J1x"] + R, tr["J1y"])
    assert np.max(np.abs(d - (R + DP))) < 1e-9


@pytest.mark.parametrize("gravity", [False, True])
def test_sf2a_invariants(gravity):
    tr = bxopt.simulate(sf2a(gravity=gravity, output_dt=5e-5))
    assert np.max(tr["C_res"]) < 1e-8
    scale = np.max(np.abs(tr["T"])) + np.max(np.abs(tr["V"])) + np.max(np.abs(tr["W_in"]))
    assert np.max(np.abs(tr["E_res"])) < 1e-6 * scale
    # momentum: dp/dt = toe force + gravity along the incline (towards the pivot)
    m = np.array(tr.scenario["bird"]["m"])
    th = tr["theta"]
    gi = (9.81 * math.sin(math.radians(30)) * m.sum()) if gravity else 0.0
    t = tr.t
    dpx = np.gradient(tr["px"], t)[2:-2]
    dpy = np.gradient(tr["py"], t)[2:-2]
    fx = (tr["F_toe_x"] - gi * np.cos(th))[2:-2]
    fy = (tr["F_toe_y"] - gi * np.sin(th))[2:-2]
    err = np.hypot(dpx - fx, dpy - fy)
    assert np.max(err) < 1e-3 * np.max(np.hypot(tr["F_toe_x"], tr["F_toe_y"]))
    # the body really swings relative to the pallet
    assert np.ptp(tr["phi_e"] - tr["theta"]) > 0.05


def test_sidewall_impact(walls):
    ev = [e for e in walls.events if e["kind"] == "touchdown"]
    assert ev, walls.events
    e = ev[0]
    k = np.nonzero(np.abs(walls.t - e["t"]) < 1e-12)[0]
    assert k.size == 2
    k0, k1 = k
    assert walls["Cd_res"][k1] < 1e-10                  # zero normal velocity after the impact
    # (no "kinetic energy does not increase" here: the wall moves with the pallet at
    # ~1.4 m/s and sweeps the lagging body along, which adds energy, as a bat does)
    th = walls["theta"][k1]
    side = np.array([-math.sin(th), math.cos(th)])
    n_out = side if e["mode"] == "wall_left" else -side
    dp = np.array([walls["px"][k1] - walls["px"][k0], walls["py"][k1] - walls["py"][k0]])
    J = np.array(e["impulse_toe_Ns"]) - e["impulse_normal_Ns"] * n_out
    assert np.allclose(dp, J, atol=1e-9 + 1e-6 * np.abs(J).max())
    # along the wall the momentum changes only by the toe's impulse
    et = np.array([math.cos(th), math.sin(th)])
    assert dp @ et == pytest.approx(np.array(e["impulse_toe_Ns"]) @ et, abs=1e-9)
    assert e["avg_force_normal_N"] > 0


def test_sidewall_run_balances(walls):
    assert np.max(walls["C_res"]) < 1e-8
    k = walls["contact"] > 0.5
    assert np.all(walls["N"][k] >= -1e-6)
    scale = np.max(np.abs(walls["T"])) + np.max(np.abs(walls["V"])) + np.max(np.abs(walls["W_in"]))
    assert np.max(np.abs(walls["E_res"])) < 1e-6 * scale
    assert np.min(walls["gap"]) > -1e-8                  # the walls hold the body


def test_chained_run_continuity():
    """Positions continuous at F-1 -> SF-2a for the toe and the (flattened) body centre in
    3D; SF-2a -> SF-2b restarts from F-1's side-plane configuration turned with the pallet."""
    tr = bxopt.simulate(chain_mapped())
    names = [p.name for p in tr.phases]
    assert names == ["F1", "SF2a", "SF2b"]
    b1 = np.nonzero(tr.phase == "SF2a")[0][0]
    for c in ("J1X", "J1Y", "J1Z", "J5X", "J5Y", "J5Z"):
        assert tr[c][b1] == pytest.approx(tr[c][b1 - 1], abs=1e-9), c
    b2 = np.nonzero(tr.phase == "SF2b")[0][0]
    f_end = b1 - 1
    yaw = tr["theta"][b2 - 1]
    for j in (1, 5):
        x, y = tr[f"J{j}x"][f_end], tr[f"J{j}y"][f_end]
        assert tr[f"J{j}X"][b2] == pytest.approx(-R + (R + x) * math.cos(yaw), abs=1e-9)
        assert tr[f"J{j}Y"][b2] == pytest.approx(y, abs=1e-9)
        assert tr[f"J{j}Z"][b2] == pytest.approx((R + x) * math.sin(yaw), abs=1e-9)
    start = [e for e in tr.events if e["kind"] == "phase_start"]
    assert len(start) == 2 and "dropped_plan_swing" in start[1]
    assert np.max(tr["C_res"]) < 1e-8
    assert np.all(np.isfinite(tr["head_gamma"]))
