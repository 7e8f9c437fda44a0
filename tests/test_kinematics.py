"""Kinematics against the thesis's own numbers (Table 4-2) and hand calculation."""

import math

import casadi as ca
import numpy as np
import pytest
from problems import PHI_F1, f1, sf2b

from bxopt import preset
from bxopt.model import kinematics as kin


def test_table_4_2_f1_state_gives_printed_J1_J5():
    """Table 4-2 F-1: theta = 30 deg, D = 0.178 m, phi = 15, 58.38, 55.27, 4.89 deg.

    The table prints J1 = (0.154, 0.089) and J5 = (0.127, 0.177) m to 3 decimals,
    truncated in x and rounded in y, so held to 1e-3 m; the notes give
    J5 = (0.1276, 0.1766) m, 4 digits truncated rather than rounded:
    the chain worked by hand link by link gives (0.12773, 0.17663) m, held
    here to 1e-5 m (the 5-digit rounding of the hand values).
    """
    b = preset("medium")
    th = math.radians(30)
    J1 = kin.toe_position(0.178, th)
    Js = kin.joints(J1, th, list(PHI_F1), list(b.L))
    J1 = np.array(ca.DM(Js[0])).ravel()
    J5 = np.array(ca.DM(Js[4])).ravel()
    assert J1 == pytest.approx([0.154, 0.089], abs=5e-4)
    assert J5 == pytest.approx([0.127, 0.177], abs=1e-3)
    assert J5 == pytest.approx([0.1276, 0.1766], abs=2e-4)
    assert J5 == pytest.approx([0.12773, 0.17663], abs=1e-5)


def test_phi5_preset_makes_table_4_2_orientation_zero():
    b = preset("medium")
    phie = float(kin.body_orientation(math.radians(30), list(PHI_F1), b.phi5))
    assert abs(math.degrees(phie)) < 0.01


def test_simulated_start_matches_forward_kinematics():
    tr = __import__("bxopt").simulate(f1(output_dt=0.01))
    assert tr["J5x"][0] == pytest.approx(0.12773, abs=1e-5)
    assert tr["J5y"][0] == pytest.approx(0.17663, abs=1e-5)
    # the joints keep their link lengths along the run
    b = preset("medium")
    for i, L in enumerate(b.L[:3], start=1):
        d = np.hypot(tr[f"J{i + 1}x"] - tr[f"J{i}x"], tr[f"J{i + 1}y"] - tr[f"J{i}y"])
        assert np.max(np.abs(d - L)) < 1e-12


def test_sf2b_toe_speed_is_omega_D():
    """In SF-2b the toe is carried by the shackle: |V1| = omega D (notes: 8.73 x 0.178 = 1.554)."""
    import bxopt

    tr = bxopt.simulate(sf2b(output_dt=0.0005, duration=0.05))
    t = tr.t
    v = np.hypot(np.gradient(tr["J1x"], t), np.gradient(tr["J1y"], t))
    # central differences on a 0.5 ms grid: relative error (omega dt)^2 / 6 ~ 3e-6
    assert np.max(np.abs(v[1:-1] - 8.73 * 0.178)) < 1e-4
    assert abs(8.73 * 0.178 - 1.554) < 1e-3
