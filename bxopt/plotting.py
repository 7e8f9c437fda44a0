"""Figures from a :class:`~bxopt.results.Trajectory` (matplotlib, object-oriented API).

The ``plot_*`` functions draw into axes the caller gives, so figures can be composed;
:func:`write_figures` builds the standard set and writes PNGs. Channels are SI; lengths
are shown in mm and angles in degrees, converted only here, and every axis label names
its unit. Nothing here computes physics beyond trivial geometry (snapshot times,
the shackle line, |v|).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse

from .params import Bird
from .results import Trajectory

#: Length scale of the plots: metres -> millimetres.
MM = 1e3
#: Resolution of the written PNGs.
DPI = 120
#: Line colours (matplotlib's tab palette).
C1, C2, C3, C4 = "tab:blue", "tab:orange", "tab:green", "tab:red"
#: Joint names of tau1..tau4 (torques at toe, hock, knee, hip).
JOINT_NAMES = ("toe", "hock", "knee", "hip")


# --------------------------------------------------------------------- helpers

def _style(ax: Axes, xlabel: str | None, ylabel: str | None) -> None:
    if xlabel:
        ax.set_xlabel(xlabel)
    if ylabel:
        ax.set_ylabel(ylabel)
    ax.grid(True, color="0.88", linewidth=0.7)
    ax.set_axisbelow(True)


def _time_axis(ax: Axes, traj: Trajectory) -> None:
    """Time axis over the run with phases marked; "t [s]" only on the bottom row of a shared-x stack."""
    if len(traj):
        ax.set_xlim(float(traj.t[0]), float(traj.t[-1]))
    mark_phases(ax, traj)
    ss = ax.get_subplotspec()
    inner = ss is not None and not ss.is_last_row() and len(ax.get_shared_x_axes().get_siblings(ax)) > 1
    _style(ax, None if inner else "t [s]", None)


def mark_phases(ax: Axes, traj: Trajectory) -> None:
    """Shade every other phase, draw the boundaries and name the phases on a top axis (only if several)."""
    if len(traj.phases) < 2:
        return
    for i, p in enumerate(traj.phases):
        if i % 2:
            ax.axvspan(p.t_start, p.t_end, color="0.93", zorder=0, linewidth=0)
        if i:
            ax.axvline(p.t_start, color="0.45", linewidth=0.9, linestyle="--", zorder=1)
    top = ax.secondary_xaxis("top")
    top.set_xticks([0.5 * (p.t_start + p.t_end) for p in traj.phases], labels=[p.name for p in traj.phases])
    top.tick_params(axis="x", length=0, labelsize="small", labelcolor="0.3", pad=2)


def _annotate_peak(ax: Axes, traj: Trajectory, name: str, color: str, fmt: str = "{:.3g}") -> None:
    """Mark max |channel| with a dot and a label "peak value unit / at t s" (signed) beyond the extreme.

    The label sits above a positive peak or below a negative one, in headroom added to
    that side of the y range, so it never covers its own curve.
    """
    if not len(traj):
        return
    y = traj[name]
    j = int(np.nanargmax(np.abs(y)))
    up = bool(y[j] >= 0)
    padded = ax.__dict__.setdefault("_bxopt_padded", set())
    if up not in padded:
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.16 * (hi - lo)) if up else ax.set_ylim(lo - 0.16 * (hi - lo), hi)
        padded.add(up)
    unit = traj.units.get(name, "")
    ax.plot(traj.t[j], y[j], "o", color=color, markersize=5, markeredgecolor="white", zorder=5, clip_on=False)
    right = traj.t[j] <= 0.4 * traj.t[0] + 0.6 * traj.t[-1]      # label toward the middle
    ax.annotate(f"peak {fmt.format(y[j])} {unit}\nat {traj.t[j]:.3f} s", (traj.t[j], y[j]),
                xytext=(4 if right else -4, 4 if up else -4), textcoords="offset points",
                ha="left" if right else "right", va="bottom" if up else "top", fontsize="small", color=color,
                bbox=dict(boxstyle="round,pad=0.15", facecolor="white", edgecolor="none", alpha=0.7), zorder=6)


def snapshot_indices(traj: Trajectory, n: int) -> np.ndarray:
    """Indices of the samples nearest to ``n`` times evenly spread over the run (first and last included)."""
    if not len(traj):
        return np.zeros(0, dtype=int)
    ts = np.linspace(traj.t[0], traj.t[-1], max(1, n))
    return np.array([int(np.argmin(np.abs(traj.t - tt))) for tt in ts], dtype=int)


# --------------------------------------------------------------------- public plots

def plot_snapshots(ax: Axes, traj: Trajectory, bird: Bird, n: int = 8, cmap: str = "viridis",
                   colorbar: bool = True, unit: str = "mm") -> list[Ellipse]:
    """Shackle, leg chain and body ellipse at ``n`` evenly spread times (thesis Figs 3-4a, 4-2).

    Shackle lines run from the pivot O to 1.4 D at each snapshot's theta, lighter for
    earlier; colours follow ``cmap`` over time (colourbar when ``colorbar``); lengths in
    ``unit``, "mm" or "m". Returns the body ellipses drawn.
    """
    s = MM if unit == "mm" else 1.0
    idx = snapshot_indices(traj, n)
    if len(idx) == 0:
        return []
    t0, t1 = float(traj.t[0]), float(traj.t[-1])
    norm = Normalize(t0, t1 if t1 > t0 else t0 + 1.0)
    cm = ListedColormap(colormaps[cmap](np.linspace(0.0, 0.88, 256)))   # drop the palest end
    colour = [cm(norm(traj.t[i])) for i in idx]
    D = float(np.hypot(traj["J1x"][idx[0]], traj["J1y"][idx[0]]))
    ellipses = []
    for k, (i, c) in enumerate(zip(idx, colour)):
        w = (k + 1) / len(idx)                       # 0..1, later is stronger
        th = float(traj["theta"][i])
        ax.plot([0.0, 1.4 * D * s * math.cos(th)], [0.0, 1.4 * D * s * math.sin(th)],
                color="0.25", alpha=0.15 + 0.65 * w, linewidth=2.5, solid_capstyle="round", zorder=1)
        x = [traj[f"J{j}x"][i] * s for j in range(1, 6)]
        y = [traj[f"J{j}y"][i] * s for j in range(1, 6)]
        e = Ellipse((x[4], y[4]), 2 * bird.a * s, 2 * bird.b * s, angle=math.degrees(traj["phi_e"][i]),
                    facecolor=(*c[:3], 0.05), edgecolor=c, linewidth=1.4, zorder=2)
        ax.add_patch(e)
        ellipses.append(e)
        ax.plot(x[:4], y[:4], "-o", color=c, linewidth=1.8, markersize=3.5, zorder=3)
        ax.plot(x[3:], y[3:], ":", color=c, linewidth=1.2, zorder=3)
        ax.plot(x[4], y[4], "+", color=c, markersize=7, markeredgewidth=1.4, zorder=3)
    ax.plot(0.0, 0.0, "o", color="black", markersize=6, zorder=4)
    ax.annotate("O", (0.0, 0.0), xytext=(-6, -4), textcoords="offset points", ha="right", va="top")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    _style(ax, f"X [{unit}]", f"Y [{unit}]")
    ax.set_title(f"posture at {len(idx)} times, {t0:.3f} to {t1:.3f} s")
    ax.legend(handles=[Line2D([], [], color="0.25", linewidth=2.5, label="shackle"),
                       Line2D([], [], color="0.4", marker="o", markersize=3.5, label="toe-hock-knee-hip"),
                       Line2D([], [], color="0.4", linestyle=":", label="hip-centre (L4)"),
                       Ellipse((0, 0), 1, 1, facecolor="none", edgecolor="0.4", label="body")],
              loc="upper center", bbox_to_anchor=(0.5, -0.09), ncols=4, fontsize="small", frameon=False)
    if colorbar:
        cb = ax.figure.colorbar(ScalarMappable(norm=norm, cmap=cm), ax=ax, shrink=0.8, pad=0.02)
        cb.set_ticks([float(traj.t[i]) for i in idx], labels=[f"{traj.t[i]:.3f}" for i in idx])
        cb.set_label("snapshot time t [s]")
    return ellipses


def plot_centre(ax_path: Axes, ax_orient: Axes, traj: Trajectory) -> None:
    """Body-centre path J5 (Y vs X, mm) and orientation phi_e (deg) vs time, shackle slope theta for reference."""
    x, y = traj["J5x"] * MM, traj["J5y"] * MM
    if len(traj.phases) > 1:
        for i, p in enumerate(traj.phases):
            k = traj.phase == p.name
            ax_path.plot(x[k], y[k], color=f"C{i}", linewidth=1.8, label=p.name)
    else:
        ax_path.plot(x, y, color=C1, linewidth=1.8, label="J5")
    ax_path.plot(x[0], y[0], "o", color="black", markersize=5, label=f"start {traj.t[0]:.3f} s")
    ax_path.plot(x[-1], y[-1], "s", color="black", markersize=5, markerfacecolor="white",
                 label=f"end {traj.t[-1]:.3f} s")
    ax_path.set_aspect("equal", adjustable="datalim")
    _style(ax_path, "J5 X [mm]", "J5 Y [mm]")
    ax_path.set_title("body centre path")
    ax_path.legend(fontsize="small")

    ax_orient.plot(traj.t, np.degrees(traj["phi_e"]), color=C1, linewidth=1.8, label=r"body $\varphi_e$")
    ax_orient.plot(traj.t, np.degrees(traj["theta"]), color="0.35", linewidth=1.2, linestyle="--",
                   label=r"shackle $\theta$")
    _time_axis(ax_orient, traj)
    ax_orient.set_ylabel("angle [deg]")
    ax_orient.set_title("body orientation")
    ax_orient.legend(fontsize="small", loc="best")


def plot_centre_velocity(ax: Axes, traj: Trajectory) -> None:
    """Body-centre velocity V5x, V5y and |V5| (m/s) vs time."""
    ax.plot(traj.t, traj["V5x"], color=C1, linewidth=1.5, label="$V_{5x}$")
    ax.plot(traj.t, traj["V5y"], color=C2, linewidth=1.5, label="$V_{5y}$")
    ax.plot(traj.t, np.hypot(traj["V5x"], traj["V5y"]), color="0.2", linewidth=1.2, linestyle="--",
            label="$|V_5|$")
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    _time_axis(ax, traj)
    ax.set_ylabel("velocity [m/s]")
    ax.set_title("body centre velocity")
    ax.legend(fontsize="small", loc="best")


def plot_shackle_forces(ax: Axes, traj: Trajectory) -> None:
    """Shackle force on the toe along (F_toe_t) and normal to (F_toe_n) the shackle, N, peaks annotated."""
    ax.plot(traj.t, traj["F_toe_t"], color=C1, linewidth=1.6, label="$F_t$ along shackle")
    ax.plot(traj.t, traj["F_toe_n"], color=C2, linewidth=1.6, label="$F_n$ normal to shackle")
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    _time_axis(ax, traj)
    _annotate_peak(ax, traj, "F_toe_t", C1)
    _annotate_peak(ax, traj, "F_toe_n", C2)
    ax.set_ylabel("force on toe [N]")
    ax.set_title("shackle force on the toe")
    ax.legend(fontsize="small", loc="best")


def plot_body_load(ax_f: Axes, ax_m: Axes, traj: Trajectory) -> None:
    """Force (N) and moment (N m) on the body through the hip vs time."""
    ax_f.plot(traj.t, traj["F_body_x"], color=C1, linewidth=1.5, label="$F_x$")
    ax_f.plot(traj.t, traj["F_body_y"], color=C2, linewidth=1.5, label="$F_y$")
    ax_f.plot(traj.t, np.hypot(traj["F_body_x"], traj["F_body_y"]), color="0.2", linewidth=1.2,
              linestyle="--", label="$|F|$")
    ax_f.axhline(0.0, color="0.6", linewidth=0.8)
    _time_axis(ax_f, traj)
    _annotate_peak(ax_f, traj, "F_body_x", C1)
    _annotate_peak(ax_f, traj, "F_body_y", C2)
    ax_f.set_ylabel("force [N]")
    ax_f.set_title("load on the body through the hip")
    ax_f.legend(fontsize="small", loc="best")

    ax_m.plot(traj.t, traj["M_body"], color=C3, linewidth=1.5, label="$M$")
    ax_m.axhline(0.0, color="0.6", linewidth=0.8)
    _time_axis(ax_m, traj)
    _annotate_peak(ax_m, traj, "M_body", C3)
    ax_m.set_ylabel("moment [N m]")
    ax_m.legend(fontsize="small", loc="best")


def plot_joint_torques(axs: Sequence[Axes], traj: Trajectory) -> None:
    """Joint constraint torques tau1..tau4 (N m) at toe, hock, knee and hip, one per axes, peaks annotated."""
    if len(axs) != 4:
        raise ValueError(f"plot_joint_torques needs 4 axes, got {len(axs)}")
    for i, ax in enumerate(axs):
        name = f"tau{i + 1}"
        c = f"C{i}"
        ax.plot(traj.t, traj[name], color=c, linewidth=1.5)
        ax.axhline(0.0, color="0.6", linewidth=0.8)
        _time_axis(ax, traj)
        _annotate_peak(ax, traj, name, c)
        ax.set_ylabel(rf"$\tau_{i + 1}$ [N m]")
        ax.set_title(f"{JOINT_NAMES[i]} ($\\tau_{i + 1}$)")


def plot_energy(ax: Axes, traj: Trajectory) -> Axes:
    """T, V, W_diss and W_in (J) vs time, the balance residual E_res on a twin axis; returns the twin."""
    ax.plot(traj.t, traj["T"], color=C1, linewidth=1.6, label="$T$ kinetic")
    ax.plot(traj.t, traj["V"], color=C2, linewidth=1.6, label="$V$ potential")
    ax.plot(traj.t, traj["W_diss"], color=C3, linewidth=1.6, label=r"$W_\mathrm{diss}$ dissipated")
    ax.plot(traj.t, traj["W_in"], color=C4, linewidth=1.6, label=r"$W_\mathrm{in}$ input")
    _time_axis(ax, traj)
    ax.set_ylabel("energy [J]")
    ax.set_title("energy balance")
    tw = ax.twinx()
    tw.plot(traj.t, traj["E_res"], color="0.5", linewidth=0.8, alpha=0.8,
            label=r"$E_\mathrm{res} = \Delta(T+V) + W_\mathrm{diss} - W_\mathrm{in}$ (right axis)")
    tw.set_ylabel(r"balance residual $E_\mathrm{res}$ [J]", color="0.35")
    tw.tick_params(axis="y", colors="0.35")
    tw.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = tw.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncols=3,
              fontsize="small", frameon=False)
    return tw


# --------------------------------------------------------------------- files

def _title(fig: Figure, traj: Trajectory) -> None:
    """Scenario title and, for a failed run, its message as the figure's title."""
    lines = [t] if (t := (traj.scenario or {}).get("title")) else []
    if not traj.ok:
        lines.append(f"run FAILED: {traj.message}")
    if lines:
        fig.suptitle("\n".join(lines), fontsize="medium", color="black" if traj.ok else "tab:red")


def write_figures(traj: Trajectory, bird: Bird, out_dir: str | Path, prefix: str = "") -> list[Path]:
    """Write the standard figures as PNGs into ``out_dir``; returns their paths.

    Files: ``snapshots``, ``centre``, ``shackle_forces``, ``body_load``, ``joint_torques``
    and ``energy`` (``.png``, each name preceded by ``prefix``).
    """
    if not len(traj):
        raise ValueError(f"nothing to plot: the trajectory has no samples ({traj.message})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs: list[tuple[str, Figure]] = []

    fig = Figure(figsize=(8.0, 6.5), layout="constrained")
    plot_snapshots(fig.add_subplot(), traj, bird)
    _title(fig, traj)
    figs.append(("snapshots", fig))

    fig = Figure(figsize=(12.0, 4.2), layout="constrained")
    a = fig.subplots(1, 3, width_ratios=(1.0, 1.1, 1.1))
    plot_centre(a[0], a[1], traj)
    plot_centre_velocity(a[2], traj)
    _title(fig, traj)
    figs.append(("centre", fig))

    fig = Figure(figsize=(8.0, 4.5), layout="constrained")
    plot_shackle_forces(fig.add_subplot(), traj)
    _title(fig, traj)
    figs.append(("shackle_forces", fig))

    fig = Figure(figsize=(8.0, 6.0), layout="constrained")
    a = fig.subplots(2, 1, sharex=True)
    plot_body_load(a[0], a[1], traj)
    _title(fig, traj)
    figs.append(("body_load", fig))

    fig = Figure(figsize=(10.0, 6.5), layout="constrained")
    a = fig.subplots(2, 2, sharex=True)
    plot_joint_torques(list(a.flat), traj)
    _title(fig, traj)
    figs.append(("joint_torques", fig))

    fig = Figure(figsize=(8.0, 4.8), layout="constrained")
    plot_energy(fig.add_subplot(), traj)
    _title(fig, traj)
    figs.append(("energy", fig))

    paths = []
    for name, fig in figs:
        p = out / f"{prefix}{name}.png"
        fig.savefig(p, dpi=DPI)
        fig.clear()
        paths.append(p)
    return paths
