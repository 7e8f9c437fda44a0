"""Figures from a simulated F1 run: files written, snapshots drawn (headless)."""

import dataclasses
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402

import bxopt  # noqa: E402
from bxopt import plotting  # noqa: E402
from bxopt.results import PhaseInfo, Trajectory  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FILES = ("snapshots", "centre", "shackle_forces", "body_load", "joint_torques", "energy")


@pytest.fixture(scope="module")
def run():
    s = bxopt.load_scenario(ROOT / "studies/scenarios/f1_table4-2.toml")
    s = dataclasses.replace(s, solver=dataclasses.replace(s.solver, output_dt=0.005))
    return s, bxopt.simulate(s)


def _two_phases(traj: Trajectory) -> Trajectory:
    """The same samples relabelled as two phases split at the middle."""
    tm = float(traj.t[len(traj) // 2])
    phase = np.where(traj.t <= tm, "A", "B")
    ph = [PhaseInfo("A", "F1", float(traj.t[0]), tm), PhaseInfo("B", "F1", tm, float(traj.t[-1]))]
    return dataclasses.replace(traj, phase=phase, phases=ph)


def test_write_figures(run, tmp_path):
    s, tr = run
    paths = plotting.write_figures(tr, s.bird, tmp_path / "figs", prefix="f1_")
    assert [p.name for p in paths] == [f"f1_{n}.png" for n in FILES]
    for p in paths:
        assert p.is_file()
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC
        assert len(data) > 10_000, p
    assert plt.get_fignums() == []


@pytest.mark.parametrize("n", [1, 5, 8])
def test_snapshots_draw_n_ellipses(run, n):
    s, tr = run
    fig, ax = plt.subplots()
    try:
        drawn = plotting.plot_snapshots(ax, tr, s.bird, n=n)
        ellipses = [p for p in ax.patches if isinstance(p, Ellipse)]
        assert len(ellipses) == len(drawn) == n
        assert ellipses[-1].width == pytest.approx(2 * s.bird.a * 1e3)
        assert ellipses[-1].height == pytest.approx(2 * s.bird.b * 1e3)
        k = plotting.snapshot_indices(tr, n)
        assert k[0] == 0 and (n == 1 or k[-1] == len(tr) - 1)
        assert [e.angle for e in ellipses] == pytest.approx(np.degrees(tr["phi_e"][k]))
        centres = np.array([e.center for e in ellipses])
        np.testing.assert_allclose(centres, np.column_stack([tr["J5x"][k], tr["J5y"][k]]) * 1e3)
    finally:
        plt.close(fig)


def test_phase_boundaries_marked(run):
    _, tr = run
    fig, ax = plt.subplots()
    try:
        plotting.plot_shackle_forces(ax, _two_phases(tr))
        fig.canvas.draw()
        xs = [ln.get_xdata() for ln in ax.get_lines()]
        tm = float(tr.t[len(tr) // 2])
        assert any(len(x) == 2 and x[0] == x[1] == tm for x in xs)   # the boundary's axvline
        assert [t.get_text() for t in ax.child_axes[0].get_xticklabels()] == ["A", "B"]
    finally:
        plt.close(fig)


def test_joint_torques_need_four_axes(run):
    _, tr = run
    fig, axs = plt.subplots(1, 3)
    try:
        with pytest.raises(ValueError, match="4 axes"):
            plotting.plot_joint_torques(axs, tr)
    finally:
        plt.close(fig)
