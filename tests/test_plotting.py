"""Figures from simulated runs (F1; F-1 -> SF-2a -> SF-2b): files written, snapshots, 3D, head, GIF (headless)."""

import dataclasses
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402
from PIL import Image  # noqa: E402

import bxopt  # noqa: E402
from bxopt import plotting  # noqa: E402
from bxopt.readings import old_readings  # noqa: E402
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
    assert [p.name for p in paths] == [f"f1_{n}.png" for n in FILES + ("motion3d", "head")]
    for p in paths:
        assert p.is_file()
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC
        assert len(data) > 10_000, p
    assert plt.get_fignums() == []


def test_layout_is_frozen_at_rounded_positions(run):
    """Before saving, a figure's constrained layout is run once and fixed: the engine off,
    every axes at a position rounded to 1e-7 of the figure and the same as the solver's to
    that (the solver's last bits differ between processes: the same run's centre.png came
    out in two pixel variants, ~1 in 3 runs of the main job, before)."""
    s, tr = run
    fig = Figure(figsize=(12.0, 4.2), layout="constrained")
    a = fig.subplots(1, 3)
    plotting.plot_centre(a[0], a[1], tr)
    plotting.plot_centre_velocity(a[2], tr)
    fig.draw_without_rendering()
    solved = [np.array(ax.get_position().bounds) for ax in fig.axes]
    plotting._freeze_layout(fig)
    assert fig.get_layout_engine() is None or type(fig.get_layout_engine()).__name__ == "PlaceHolderLayoutEngine"
    for ax, b in zip(fig.axes, solved):
        got = np.array(ax.get_position().bounds)
        np.testing.assert_allclose(got, b, rtol=0, atol=5e-8)
        np.testing.assert_allclose(got, np.round(got, 7), rtol=0, atol=1e-15)   # (width = x1 - x0: round-off)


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


# --------------------------------------------------------------------- three functions (3D, head, GIF)

@pytest.fixture(scope="module")
def run3():
    s = old_readings(bxopt.load_scenario(ROOT / "studies/scenarios/three_functions_table4-2.toml"))  # pre-issue-12
    s = dataclasses.replace(s, solver=dataclasses.replace(s.solver, output_dt=0.005))
    tr = bxopt.simulate(s)
    assert [p.kind for p in tr.phases] == ["F1", "SF2a", "SF2b"]
    return s, tr


def test_three_functions_figures(run3, tmp_path):
    s, tr = run3
    paths = plotting.write_figures(tr, s.bird, tmp_path, animation=True)
    names = [p.name for p in paths]
    assert names == [f"{n}.png" for n in FILES + ("motion3d", "head")] + ["motion.gif"]
    for p in paths[:-1]:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 10_000, p
    gif = paths[-1]
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    assert gif.stat().st_size < 4_000_000
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames > 10
    assert plt.get_fignums() == []


def test_without_global_channels_no_3d(run3, tmp_path):
    s, tr = run3
    drop = {f"J{j}{c}" for j in range(1, 6) for c in "XYZ"} | {f"head_{c}" for c in ("beta", "gamma", "X", "Y", "Z")}
    bare = dataclasses.replace(tr, channels={k: v for k, v in tr.channels.items() if k not in drop})
    paths = plotting.write_figures(bare.select("F1"), s.bird, tmp_path)
    assert [p.stem for p in paths] == list(FILES)


def test_plot_3d_draws_every_phase(run3):
    s, tr = run3
    fig = Figure()
    ax = fig.add_subplot(projection="3d")
    plotting.plot_3d(ax, tr, s.bird, n=6)
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert {f"{p.name}: body centre" for p in tr.phases} <= set(labels)
    assert "head path" in labels and "turning axis" in labels
    # the body-centre path of SF-2a: plot (x, y, z) = global (X, Z, Y) in mm
    ln = next(ln for ln in ax.get_lines() if ln.get_label() == "SF2a: body centre")
    x, y, z = ln.get_data_3d()
    k = tr.phase == "SF2a"
    np.testing.assert_allclose(x, tr["J5X"][k] * 1e3)
    np.testing.assert_allclose(y, tr["J5Z"][k] * 1e3)
    np.testing.assert_allclose(z, tr["J5Y"][k] * 1e3)
    assert ax.get_ylim()[0] > ax.get_ylim()[1]            # Z reversed: right-handed X, Y up, Z
    assert ax.get_zlabel().startswith("Y")


def test_pallet_turn_read_back(run3):
    _, tr = run3
    yaw = plotting.pallet_yaw(tr)
    k = tr.phase == "SF2a"
    np.testing.assert_allclose(yaw[k], tr["theta"][k], atol=1e-9)
    for name in ("F1", "SF2b"):                           # the side-view phases: the turn head_beta carries
        k = tr.phase == name
        np.testing.assert_allclose(yaw[k], tr["head_beta"][k], atol=1e-9)


def test_plot_head(run3):
    _, tr = run3
    fig = Figure()
    a, b = fig.subplots(1, 2)
    plotting.plot_head(a, b, tr)
    ys = {ln.get_label(): ln.get_ydata() for ln in a.get_lines()}
    np.testing.assert_allclose(ys[r"head angle $\gamma$ (output)"], np.degrees(tr["head_gamma"]))
    np.testing.assert_allclose(ys[r"body plan orientation $\beta$ (input)"], np.degrees(tr["head_beta"]))
    assert b.get_xlabel() == "X [mm]" and b.get_ylabel() == "Z [mm]"


def test_multi_phase_snapshots_and_centre(run3):
    s, tr = run3
    fig = Figure()
    ax = fig.add_subplot()
    drawn = plotting.plot_snapshots(ax, tr, s.bird, n=4, colorbar=False)   # mixed planes: first phase only
    sel = tr.select("F1")
    k = plotting.snapshot_indices(sel, 4)
    np.testing.assert_allclose([e.center for e in drawn], np.column_stack([sel["J5x"][k], sel["J5y"][k]]) * 1e3)
    ax = fig.add_subplot()
    drawn = plotting.plot_snapshots(ax, tr, s.bird, n=3, colorbar=False, phase="SF2a")
    assert drawn[0].height == pytest.approx(2 * s.bird.c * 1e3)           # plan: the a x c ellipse
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("X [mm]", "Z [mm]")
    axs = fig.subplots(1, 4)
    plotting.plot_centre(list(axs[:3]), axs[3], tr)
    assert axs[1].get_ylabel() == "J5 Z [mm]"
    assert axs[2].get_xlabel().startswith("J5 x [mm] (pallet plane, turned 45")
    with pytest.raises(ValueError, match="one path axes per phase"):
        plotting.plot_centre(list(axs[:2]), axs[3], tr)


def test_animate_every(run3, tmp_path):
    s, tr = run3
    p = plotting.animate(tr.select("SF2a"), s.bird, tmp_path / "a.gif", every=3)
    with Image.open(p) as im:
        assert im.n_frames == len(range(0, len(tr.select("SF2a")), 3)) + (1 if (len(tr.select("SF2a")) - 1) % 3 else 0)
