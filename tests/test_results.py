"""Trajectory's summaries: peaks skip NaN samples (a failed run's partial may hold some)."""

import numpy as np

from bxopt.results import Trajectory


def _traj(y):
    t = np.linspace(0.0, 1.0, len(y))
    zeros = np.zeros(len(y))
    ch = {n: zeros for n in ("F_toe_x", "F_toe_y", "F_toe_t", "F_toe_n", "F_body_x", "F_body_y", "M_body",
                             "tau1", "tau2", "tau3", "tau4")}
    ch = dict(ch, tau2=np.asarray(y, dtype=float), F_toe_x=np.asarray(y, dtype=float))
    return Trajectory(t, np.array(["F1"] * len(y)), ch, {n: "N" for n in ch}, [])


def test_peak_is_the_largest_magnitude_and_its_time():
    tr = _traj([0.0, -3.0, 2.0, 1.0])
    assert tr.peak("tau2") == (3.0, 1.0 / 3.0)
    assert tr.peaks()["F_toe"]["value"] == 3.0


def test_peak_skips_nan_samples():
    tr = _traj([0.5, np.nan, -2.5, 1.0])
    assert tr.peak("tau2") == (2.5, 2.0 / 3.0)
    assert tr.peaks()["F_toe"]["value"] == 2.5
