"""Honest peaks (Trajectory.peak_report): per phase and over the run, window-edge flags,
impacts' average forces, and the warning for a requested contact that never happened."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from problems import PHI_F1, ROOT, f1, f1_rigid

import bxopt
from bxopt.params import Contact, Initial, Motion, Phase
from bxopt.results import Trajectory

CH = ("F_toe_x", "F_toe_y", "F_toe_t", "F_toe_n", "F_body_x", "F_body_y", "M_body", "tau1", "tau2", "tau3", "tau4",
      "N", "F_fric", "gap", "contact")


def _two_phases(toe: list[float]) -> Trajectory:
    """Two phases A (t = 0..0.4) and B (t = 0.4..1), five samples each, B's first sample
    repeating A's last time; F_toe_x as given, everything else zero."""
    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.4, 0.55, 0.7, 0.85, 1.0])
    ph = np.array(["A"] * 5 + ["B"] * 5)
    z = np.zeros(len(t))
    ch = {n: z for n in CH}
    ch["F_toe_x"] = np.asarray(toe, dtype=float)
    return Trajectory(t, ph, ch, {n: "N" for n in CH}, [])


def test_flag_fires_on_a_window_edge_peak():
    """A's peak at its last sample (also the run's peak) is flagged, with the phase named;
    B's interior peak is not."""
    tr = _two_phases([1, 2, 3, 4, 9, 1, 2, 5, 2, 1])
    rep = tr.peak_report()
    assert rep["cycle"]["F_toe"] == {"value": 9.0, "t": 0.4, "unit": "N", "phase": "A", "at_window_edge": True,
                                     "edge": "last"}
    assert rep["phases"]["B"]["F_toe"]["at_window_edge"] is False and rep["phases"]["B"]["F_toe"]["t"] == 0.7
    assert len(rep["flags"]) == 1
    assert "F_toe peak 9 N of phase A" in rep["flags"][0] and "last sample" in rep["flags"][0]
    assert tr.peaks()["F_toe"]["at_window_edge"] and tr.peaks()["F_toe"]["phase"] == "A"


def test_no_flag_on_interior_peaks():
    tr = _two_phases([1, 2, 7, 4, 3, 3, 2, 5, 2, 1])
    rep = tr.peak_report()
    assert rep["flags"] == []
    assert rep["cycle"]["F_toe"]["phase"] == "A" and not rep["cycle"]["F_toe"]["at_window_edge"]
    assert not tr.peaks()["F_toe"]["at_window_edge"]


def test_first_sample_peak_of_a_run_is_flagged():
    """Table 4-2's SF-2b with rigid contact, as shipped: the peak is the joint springs'
    preload at t = 0, the phase's first sample."""
    tr = bxopt.simulate(bxopt.load_scenario(ROOT / "studies" / "scenarios" / "sf2b_contact_table4-2.toml"))
    pk = tr.peak_report()["cycle"]["F_toe"]
    assert pk["t"] == 0.0 and pk["edge"] == "first" and pk["phase"] == "SF2b"


def test_requested_contact_that_never_happened_is_a_warning():
    """The medium bird hanging from the vertical shackle (its resting posture clears the
    surface by ~6 mm) with rigid contact requested: one warning with the minimum gap."""
    s = f1()
    ph = Phase(kind="F1", duration=0.05, initial="rest", contact=Contact(model="rigid"))
    tr = bxopt.simulate(replace(s, shackle=replace(s.shackle, theta=math.pi / 2), phases=(ph,)))
    w = tr.peak_report()["warnings"]
    assert len(w) == 1 and w[0]["phase"] == "F1" and 1e-3 < w[0]["min_gap_m"] < 1e-2
    assert "never touched" in w[0]["message"] and "mm" in w[0]["message"]
    assert bxopt.simulate(f1_rigid()).peak_report()["warnings"] == []


@pytest.mark.parametrize("law, impulsive", [("constant-rate", True), ("cycloidal", False)])
def test_start_impact_of_constant_rate_and_not_of_a_smooth_law(law, impulsive):
    """The constant rate's velocity step at the start shows as an impact at the toe
    (impulse over the stated impact duration: tens of N); a smooth law's is zero."""
    s = f1()
    ph = Phase(kind="SF2b", duration=1.0, initial=Initial(phi=PHI_F1), motion=Motion(law=law, time=0.12), dwell=0.01)
    rep = bxopt.simulate(replace(s, phases=(ph,))).peak_report()
    start = next(i for i in rep["impacts"] if i["kind"] == "phase_start")
    stop = next(i for i in rep["impacts"] if i["kind"] == "motion_stop")
    if impulsive:
        assert start["toe_N"] > 1.0 and stop["toe_N"] > 1.0
    else:
        assert start["toe_N"] < 1e-9 and stop["toe_N"] < 1e-6
