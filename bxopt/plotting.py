"""Figures from a :class:`~bxopt.results.Trajectory` (matplotlib, object-oriented API).

The ``plot_*`` functions draw into axes the caller gives, so figures can be composed;
:func:`write_figures` builds the standard set and writes PNGs (and, on request, the
animated GIF of :func:`animate`). Channels are SI; lengths are shown in mm and angles in
degrees, converted only here, and every axis label names its unit. Nothing here computes
physics beyond trivial geometry (snapshot times, the shackle line, the body outline,
the pallet's turn read back from the toe, |v|).

Planes: F-1 and SF-2b run in the pallet's vertical plane, whose in-plane channels J*x,
J*y are (x along the pallet's plane, Y up); SF-2a runs in plan, its J*x, J*y holding the
global (X, Z). The J*X, J*Y, J*Z channels are global in every phase (Y vertical, the
pallet turning about the vertical axis at X = -R, Z = 0). 2D plots draw one plane per
axes; the 3D plots (:func:`plot_3d`, :func:`animate`) use the global channels, with
matplotlib's vertical axis carrying the global Y and the plot's Z axis reversed so that
the drawn X, Y, Z frame is right-handed. Plan views (X to the right, Z up) follow the
diagram in :mod:`bxopt.model.plan_view`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse
from mpl_toolkits.mplot3d.axes3d import Axes3D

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
#: Colour of the head and its path.
C_HEAD = "tab:purple"
#: Colour of the pallet (shackle) and the turning axis.
C_PALLET = "0.3"
#: 3D view (elevation, azimuth), deg.
VIEW = (22.0, -58.0)
#: Phase kinds drawn in plan (the in-plane channels hold X, Z).
PLAN_KINDS = ("SF2a",)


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


def _annotate_peak(ax: Axes, traj: Trajectory, name: str, color: str, fmt: str = "{:.3g}",
                   scale: float = 1.0, unit: str | None = None) -> None:
    """Mark max |channel| with a dot and a label "peak value unit / at t s" (signed) beyond the extreme.

    The label sits above a positive peak or below a negative one, in headroom added to
    that side of the y range, so it never covers its own curve. ``scale`` and ``unit``
    convert the channel as plotted (e.g. rad to deg).
    """
    if not len(traj):
        return
    y = traj[name] * scale
    j = int(np.nanargmax(np.abs(y)))
    up = bool(y[j] >= 0)
    padded = ax.__dict__.setdefault("_bxopt_padded", set())
    if up not in padded:
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.16 * (hi - lo)) if up else ax.set_ylim(lo - 0.16 * (hi - lo), hi)
        padded.add(up)
    unit = traj.units.get(name, "") if unit is None else unit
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


# --------------------------------------------------------------------- planes and global geometry

def phase_colour(traj: Trajectory, name: str) -> str:
    """Colour of a phase: C0, C1, ... in the order of ``traj.phases``."""
    names = [p.name for p in traj.phases]
    return f"C{names.index(name) % 10}" if name in names else "C0"


def _kind(traj: Trajectory, name: str) -> str:
    return next((p.kind for p in traj.phases if p.name == name), "")


def is_plan(traj: Trajectory) -> bool:
    """True when every phase of ``traj`` is drawn in plan (SF-2a: J*x, J*y hold X, Z)."""
    return bool(traj.phases) and all(p.kind in PLAN_KINDS for p in traj.phases)


def _plan_mask(traj: Trajectory) -> np.ndarray:
    kinds = {p.name: p.kind for p in traj.phases}
    return np.array([kinds.get(n, "") in PLAN_KINDS for n in traj.phase], dtype=bool)


def one_plane(traj: Trajectory, phase: str | None = None) -> Trajectory:
    """``traj.select(phase)`` if a phase is named; else ``traj`` when all its phases share a
    plane, or its first phase when they do not (SF-2a's plan next to F-1/SF-2b's side view)."""
    if phase is not None:
        if phase not in [p.name for p in traj.phases]:
            raise ValueError(f"no phase {phase!r}; phases: {', '.join(p.name for p in traj.phases)}")
        return traj.select(phase)
    if len({p.kind in PLAN_KINDS for p in traj.phases}) > 1:
        return traj.select(traj.phases[0].name)
    return traj


def has_global(traj: Trajectory) -> bool:
    """True when the trajectory has the global J1X..J5Z channels."""
    return all(f"J{j}{c}" in traj.channels for j in range(1, 6) for c in "XYZ")


def has_head(traj: Trajectory) -> bool:
    """True when the trajectory has the head channels (head_beta, head_gamma, head_X/Y/Z)."""
    return all(f"head_{c}" in traj.channels for c in ("beta", "gamma", "X", "Y", "Z"))


def turn_radius(traj: Trajectory) -> float:
    """R, m: distance of the pallet's pivot from the vertical turning axis (scenario shackle.R, else 0)."""
    try:
        return float((traj.scenario or {}).get("shackle", {}).get("R", 0.0) or 0.0)
    except (AttributeError, TypeError, ValueError):
        return 0.0


def pallet_yaw(traj: Trajectory) -> np.ndarray:
    """The pallet's turn about the vertical axis per sample, rad, read back from the toe:
    the toe sits on the pallet at R + (its distance from the pivot) from the axis in every
    phase, so the turn is atan2(J1Z, J1X + R). Zeros without the global channels."""
    if not has_global(traj):
        return np.zeros(len(traj))
    X, Z = traj["J1X"], traj["J1Z"]
    return np.where(np.abs(Z) < 1e-12, 0.0, np.arctan2(Z, X + turn_radius(traj)))


def _plane_yaw(traj: Trajectory) -> float:
    """The turn of the vertical plane of an XY trajectory (its first sample), rad."""
    return float(pallet_yaw(traj)[0]) if len(traj) else 0.0


def _plane_labels(traj: Trajectory, unit: str, what: str = "") -> tuple[str, str]:
    """Axis labels of the in-plane channels: (X, Z) in plan, (X, Y) in the side view, the
    side view's horizontal axis named x when the pallet's plane has been turned."""
    if is_plan(traj):
        return f"{what}X [{unit}]", f"{what}Z [{unit}]"
    yaw = _plane_yaw(traj)
    if abs(yaw) < 1e-6:
        return f"{what}X [{unit}]", f"{what}Y [{unit}]"
    return (f"{what}x [{unit}] (pallet plane, turned {math.degrees(yaw):.0f}° about Y)",
            f"{what}Y [{unit}]")


def _pivot_inplane(traj: Trajectory) -> np.ndarray:
    """The pallet pivot O in in-plane coordinates per sample, (n, 2): the origin in the
    side view, A + R u(theta_y) in plan (A = (-R, 0) the turning axis)."""
    if is_plan(traj):
        R = turn_radius(traj)
        th = traj["theta"]
        return np.column_stack([-R + R * np.cos(th), R * np.sin(th)])
    return np.zeros((len(traj), 2))


def scene(traj: Trajectory, bird: Bird, m: int = 48) -> dict[str, np.ndarray]:
    """Global geometry per sample, m, shape (n, ..., 3) with columns (X, Y, Z), Y vertical.

    ``joints`` (n, 5, 3) J1..J5; ``pallet`` (n, 2, 3) pivot to 1.4 times the toe's
    distance along the pallet; ``yaw`` (n,) the pallet's turn (:func:`pallet_yaw`);
    ``axis`` (2, 3) the vertical turning axis, only if the pallet turns; ``body`` and
    ``body2`` (n, m, 3) outlines of the body ellipsoid, the first in its plane of motion
    (a x b in the side view at phi_e, a x c in plan at beta_e), the second the ellipse
    through the major axis and the remaining semi-axis; with head channels ``head``
    (n, 3) and ``neck`` (n, 2, 3) from the body's front (a from J5 against u(head_beta),
    at J5's height) to the head.
    """
    if not has_global(traj):
        raise ValueError("no global channels J1X..J5Z in the trajectory")
    n = len(traj)
    R = turn_radius(traj)
    J = np.stack([np.column_stack([traj[f"J{j}X"], traj[f"J{j}Y"], traj[f"J{j}Z"]]) for j in range(1, 6)], axis=1)
    yaw = pallet_yaw(traj)
    O = np.column_stack([-R + R * np.cos(yaw), np.zeros(n), R * np.sin(yaw)])
    out = {"joints": J, "pallet": np.stack([O, O + 1.4 * (J[:, 0] - O)], axis=1), "yaw": yaw}
    plan = _plan_mask(traj)[:, None]
    if plan.any() or float(np.nanmax(np.abs(yaw))) > 1e-6:          # the pallet turns: show its axis
        out["axis"] = np.array([[-R, 0.0, 0.0], [-R, 1.1 * max(float(np.nanmax(J[..., 1])), 0.0), 0.0]])
    pe = traj["phi_e"]
    cp, sp, cy, sy = np.cos(pe), np.sin(pe), np.cos(yaw), np.sin(yaw)
    zero, one = np.zeros(n), np.ones(n)
    e1 = np.where(plan, np.column_stack([cp, zero, sp]), np.column_stack([cp * cy, sp, cp * sy]))
    e2 = np.where(plan, np.column_stack([-sp, zero, cp]), np.column_stack([-sp * cy, cp, -sp * sy]))
    e3 = np.where(plan, np.column_stack([zero, one, zero]), np.column_stack([-sy, zero, cy]))
    r2 = np.where(plan[:, 0], bird.c, bird.b)[:, None, None]
    r3 = np.where(plan[:, 0], bird.b, bird.c)[:, None, None]
    u = np.linspace(0.0, 2 * np.pi, m)[None, :, None]
    C5 = J[:, 4][:, None, :]
    out["body"] = C5 + bird.a * np.cos(u) * e1[:, None, :] + r2 * np.sin(u) * e2[:, None, :]
    out["body2"] = C5 + bird.a * np.cos(u) * e1[:, None, :] + r3 * np.sin(u) * e3[:, None, :]
    if has_head(traj):
        H = np.column_stack([traj["head_X"], traj["head_Y"], traj["head_Z"]])
        b = traj["head_beta"]
        front = J[:, 4] - bird.a * np.column_stack([np.cos(b), zero, np.sin(b)])
        out["head"] = H
        out["neck"] = np.stack([front, H], axis=1)
    return out


def _p3(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Global (X, Y, Z) points (..., 3) in m -> matplotlib's 3D (x, y, z) = (X, Z, Y) in mm."""
    P = np.asarray(P) * MM
    return P[..., 0], P[..., 2], P[..., 1]


def _set_3d_limits(ax: Axes3D, pts: np.ndarray, margin: float = 0.04, zoom: float = 1.0) -> None:
    """Limits from global points (k, 3) in m, equal scale on all axes (box aspect from the
    data ranges), the Z axis reversed (right-handed X, Y-up, Z)."""
    x, y, z = _p3(pts.reshape(-1, 3))
    lo = np.array([np.nanmin(x), np.nanmin(y), np.nanmin(z)])
    hi = np.array([np.nanmax(x), np.nanmax(y), np.nanmax(z)])
    span = np.maximum(hi - lo, 0.08 * float(np.max(hi - lo)) + 1e-9)
    mid = 0.5 * (lo + hi)
    lo, hi = mid - (0.5 + margin) * span, mid + (0.5 + margin) * span
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(hi[1], lo[1])                 # global Z reversed: X, Y (up), Z right-handed
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo), zoom=zoom)
    ax.set_xlabel("X [mm]")
    ax.set_ylabel("Z [mm]")
    ax.set_zlabel("Y, vertical [mm]")


def _scene_points(sc: dict[str, np.ndarray], idx: np.ndarray | None = None) -> np.ndarray:
    """All points of the scene (k, 3), for limits; the samples ``idx`` only when given."""
    keys = ("joints", "pallet", "body", "body2", "head", "neck")
    parts = [sc[k] if idx is None else sc[k][idx] for k in keys if k in sc]
    return np.concatenate([q.reshape(-1, 3) for q in parts] + ([sc["axis"]] if "axis" in sc else []))


# --------------------------------------------------------------------- public plots

def plot_snapshots(ax: Axes, traj: Trajectory, bird: Bird, n: int = 8, cmap: str = "viridis",
                   colorbar: bool = True, unit: str = "mm", phase: str | None = None) -> list[Ellipse]:
    """Shackle, leg chain and body ellipse at ``n`` evenly spread times (thesis Figs 3-4a, 4-2).

    Shackle lines run from the pivot O to 1.4 D at each snapshot's theta, lighter for
    earlier; colours follow ``cmap`` over time (colourbar when ``colorbar``); lengths in
    ``unit``, "mm" or "m". Returns the body ellipses drawn.

    One plane per axes: ``phase`` names the phase to draw; by default all of ``traj``
    when its phases share a plane, else its first phase (see :func:`one_plane`). An
    SF-2a phase is drawn in plan (X, Z): the pallet's centreline from its pivot, which
    turns about the axis A at R, and the body's a x c ellipse at beta_e.
    """
    full, traj = traj, one_plane(traj, phase)
    s = MM if unit == "mm" else 1.0
    idx = snapshot_indices(traj, n)
    if len(idx) == 0:
        return []
    plan = is_plan(traj)
    t0, t1 = float(traj.t[0]), float(traj.t[-1])
    norm = Normalize(t0, t1 if t1 > t0 else t0 + 1.0)
    cm = ListedColormap(colormaps[cmap](np.linspace(0.0, 0.88, 256)))   # drop the palest end
    colour = [cm(norm(traj.t[i])) for i in idx]
    O = _pivot_inplane(traj) * s
    J1 = np.column_stack([traj["J1x"], traj["J1y"]]) * s
    ellipses = []
    for k, (i, c) in enumerate(zip(idx, colour)):
        w = (k + 1) / len(idx)                       # 0..1, later is stronger
        end = O[i] + 1.4 * (J1[i] - O[i])            # the shackle to 1.4 D (its projection in plan)
        ax.plot([O[i, 0], end[0]], [O[i, 1], end[1]],
                color="0.25", alpha=0.15 + 0.65 * w, linewidth=2.5, solid_capstyle="round", zorder=1)
        x = [traj[f"J{j}x"][i] * s for j in range(1, 6)]
        y = [traj[f"J{j}y"][i] * s for j in range(1, 6)]
        e = Ellipse((x[4], y[4]), 2 * bird.a * s, 2 * (bird.c if plan else bird.b) * s,
                    angle=math.degrees(traj["phi_e"][i]),
                    facecolor=(*c[:3], 0.05), edgecolor=c, linewidth=1.4, zorder=2)
        ax.add_patch(e)
        ellipses.append(e)
        ax.plot(x[:4], y[:4], "-o", color=c, linewidth=1.8, markersize=3.5, zorder=3)
        ax.plot(x[3:], y[3:], ":", color=c, linewidth=1.2, zorder=3)
        ax.plot(x[4], y[4], "+", color=c, markersize=7, markeredgewidth=1.4, zorder=3)
    if plan:
        R = turn_radius(traj) * s
        ax.plot(O[idx, 0], O[idx, 1], "o", color="black", markersize=3, zorder=4)
        for i in idx:
            ax.plot([-R, O[i, 0]], [0.0, O[i, 1]], color="0.55", linewidth=0.8, linestyle="--", zorder=1)
        ax.plot(-R, 0.0, "o", color="black", markersize=6, zorder=4)
        ax.annotate("A (turning axis)", (-R, 0.0), xytext=(0, -7), textcoords="offset points",
                    ha="center", va="top", fontsize="small")
    else:
        ax.plot(0.0, 0.0, "o", color="black", markersize=6, zorder=4)
        ax.annotate("O", (0.0, 0.0), xytext=(-6, -4), textcoords="offset points", ha="right", va="top")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    _style(ax, *_plane_labels(traj, unit))
    where = ""
    if len(traj.phases) == 1 and (len(full.phases) > 1 or phase is not None or plan):
        where = f"{traj.phases[0].name}{' in plan' if plan else ''}: "
    ax.set_title(f"{where}posture at {len(idx)} times, {t0:.3f} to {t1:.3f} s")
    ax.legend(handles=[Line2D([], [], color="0.25", linewidth=2.5,
                              label="pallet (plan)" if plan else "shackle"),
                       Line2D([], [], color="0.4", marker="o", markersize=3.5, label="toe-hock-knee-hip"),
                       Line2D([], [], color="0.4", linestyle=":", label="hip-centre (L4)"),
                       Ellipse((0, 0), 1, 1, facecolor="none", edgecolor="0.4", label="body")],
              loc="upper center", bbox_to_anchor=(0.5, -0.09), ncols=2 if plan or where else 4,
              fontsize="small", frameon=False)
    if colorbar:
        cb = ax.figure.colorbar(ScalarMappable(norm=norm, cmap=cm), ax=ax, shrink=0.8, pad=0.02)
        cb.set_ticks([float(traj.t[i]) for i in idx], labels=[f"{traj.t[i]:.3f}" for i in idx])
        cb.set_label("snapshot time t [s]")
    return ellipses


def _centre_path(ax: Axes, traj: Trajectory, names: list[str], full: Trajectory) -> None:
    """J5 path of the phases ``names`` of ``traj`` (one plane), coloured as in ``full``."""
    x, y = traj["J5x"] * MM, traj["J5y"] * MM
    keep = np.isin(traj.phase, names)
    if len(full.phases) > 1:
        for name in names:
            k = traj.phase == name
            ax.plot(x[k], y[k], color=phase_colour(full, name), linewidth=1.8, label=name)
    else:
        ax.plot(x, y, color=C1, linewidth=1.8, label="J5")
    i0, i1 = np.flatnonzero(keep)[[0, -1]]
    ax.plot(x[i0], y[i0], "o", color="black", markersize=5, label=f"start {traj.t[i0]:.3f} s")
    ax.plot(x[i1], y[i1], "s", color="black", markersize=5, markerfacecolor="white",
            label=f"end {traj.t[i1]:.3f} s")
    ax.margins(0.12)
    ax.set_aspect("equal", adjustable="datalim")
    sub = traj.select(names[0]) if len(names) == 1 else traj
    _style(ax, *_plane_labels(sub, "mm", "J5 "))
    plan = _kind(full, names[0]) in PLAN_KINDS
    ax.set_title(f"body centre path{', ' + names[0] if len(names) == 1 and len(full.phases) > 1 else ''}"
                 f"{' (plan)' if plan else ''}")
    ax.legend(fontsize="small")


def plot_centre(ax_path: Axes | Sequence[Axes], ax_orient: Axes, traj: Trajectory) -> None:
    """Body-centre path J5 (Y vs X, mm) and orientation phi_e (deg) vs time, shackle slope theta for reference.

    ``ax_path`` is one axes, or one per phase: a single axes gets the phases that share
    the first phase's plane (SF-2a's plan path next to F-1/SF-2b's side view would mix
    coordinates), a sequence one phase each, SF-2a's labelled X, Z. In SF-2a the
    orientation curves are its plan angles: the body's beta_e and the pallet's turn.
    """
    if isinstance(ax_path, Axes):
        first = traj.phases[0].kind in PLAN_KINDS if traj.phases else False
        names = [p.name for p in traj.phases if (p.kind in PLAN_KINDS) == first] or [str(traj.phase[0])]
        _centre_path(ax_path, traj, names, traj)
    else:
        axs = list(ax_path)
        if len(axs) != len(traj.phases):
            raise ValueError(f"plot_centre needs one path axes per phase ({len(traj.phases)}), got {len(axs)}")
        for ax, p in zip(axs, traj.phases):
            _centre_path(ax, traj, [p.name], traj)

    plan = _plan_mask(traj).any()
    ax_orient.plot(traj.t, np.degrees(traj["phi_e"]), color=C1, linewidth=1.8,
                   label=r"body $\varphi_e$" + (r" (plan: $\beta_e$)" if plan else ""))
    ax_orient.plot(traj.t, np.degrees(traj["theta"]), color="0.35", linewidth=1.2, linestyle="--",
                   label=r"shackle $\theta$" + (r" (plan: pallet turn $\theta_y$)" if plan else ""))
    _time_axis(ax_orient, traj)
    ax_orient.set_ylabel("angle [deg]")
    ax_orient.set_title("body orientation")
    ax_orient.legend(fontsize="small", loc="best")


def plot_centre_velocity(ax: Axes, traj: Trajectory) -> None:
    """Body-centre velocity V5x, V5y and |V5| (m/s) vs time (in SF-2a V5y is the Z component)."""
    plan = _plan_mask(traj).any()
    ax.plot(traj.t, traj["V5x"], color=C1, linewidth=1.5, label="$V_{5x}$")
    ax.plot(traj.t, traj["V5y"], color=C2, linewidth=1.5, label="$V_{5y}$" + (" (plan: $V_{5z}$)" if plan else ""))
    ax.plot(traj.t, np.hypot(traj["V5x"], traj["V5y"]), color="0.2", linewidth=1.2, linestyle="--",
            label="$|V_5|$")
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    _time_axis(ax, traj)
    ax.set_ylabel("velocity [m/s]")
    ax.set_title("body centre velocity" + (" (in-plane components)" if plan else ""))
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


def plot_3d(ax3d: Axes3D, traj: Trajectory, bird: Bird, n: int = 10, legend: bool = True) -> None:
    """The whole motion in 3D from the global channels, mm (thesis Figs 4-2, 4-27).

    The body-centre path J5 coloured by phase and, at ``n`` evenly spread times (labelled
    with their time), the pallet from its pivot (greyer earlier), the leg chain
    toe-hock-knee-hip (solid) and hip-centre (dotted) in the snapshot's phase colour, the
    body ellipsoid as two outlines (in its plane of motion, and through the major axis and
    the third semi-axis), and with the head channels the neck and head and the dashed
    head path; the vertical turning axis when the pallet turns. Equal scale on all axes;
    matplotlib's vertical axis is the global Y (see the module docstring).
    """
    sc = scene(traj, bird)
    idx = snapshot_indices(traj, n)
    head = "head" in sc
    for p in traj.phases:
        k = traj.phase == p.name
        ax3d.plot(*_p3(sc["joints"][k, 4]), color=phase_colour(traj, p.name), linewidth=2.4,
                  label=f"{p.name}: body centre", zorder=4)
    if head:
        for j, p in enumerate(traj.phases):
            k = traj.phase == p.name
            ax3d.plot(*_p3(sc["head"][k]), color=C_HEAD, linewidth=1.3, linestyle=(0, (4, 2)),
                      label="head path" if j == 0 else None)
    if "axis" in sc:
        ax3d.plot(*_p3(sc["axis"]), color=C_PALLET, linewidth=1.0, linestyle="-.", label="turning axis")
    for k, i in enumerate(idx):
        c = phase_colour(traj, str(traj.phase[i]))
        w = (k + 1) / len(idx)
        ax3d.plot(*_p3(sc["pallet"][i]), color=C_PALLET, alpha=0.2 + 0.5 * w, linewidth=2.6,
                  solid_capstyle="round")
        ax3d.plot(*_p3(sc["joints"][i, :4]), "-o", color=c, linewidth=1.5, markersize=2.5)
        ax3d.plot(*_p3(sc["joints"][i, 3:]), ":", color=c, linewidth=1.1)
        ax3d.plot(*_p3(sc["body"][i]), color=c, linewidth=1.1)
        ax3d.plot(*_p3(sc["body2"][i]), color=c, linewidth=0.6, alpha=0.45)
        if head:
            ax3d.plot(*_p3(sc["neck"][i]), color=C_HEAD, linewidth=1.1)
            ax3d.plot(*_p3(sc["head"][i]), "o", color=C_HEAD, markersize=3.5)
    placed: list[np.ndarray] = []
    for i in idx:                           # snapshot times above the body, skipping crowded ones
        at = sc["joints"][i, 4] + np.array([0.0, 1.15 * bird.b, 0.0])
        if all(np.linalg.norm(at - q) > 0.35 * bird.a for q in placed):
            placed.append(at)
            ax3d.text(*_p3(at), f"{traj.t[i]:.3f}", fontsize=7, color=phase_colour(traj, str(traj.phase[i])),
                      ha="center", va="bottom", zorder=8,
                      bbox=dict(boxstyle="round,pad=0.12", facecolor="white", edgecolor="none", alpha=0.75))
    _set_3d_limits(ax3d, _scene_points(sc, idx), zoom=1.08)
    ax3d.set_title(f"motion in 3D, {len(idx)} snapshots, {traj.t[0]:.3f} to {traj.t[-1]:.3f} s "
                   "(times in s above the body)", fontsize="medium")
    if legend:
        extra = [Line2D([], [], color=C_PALLET, linewidth=2.6, label="pallet (shackle)"),
                 Line2D([], [], color="0.4", marker="o", markersize=2.5, label="toe-hock-knee-hip"),
                 Line2D([], [], color="0.4", linestyle=":", label="hip-centre"),
                 Line2D([], [], color="0.4", linewidth=1.1, label="body outlines")]
        if head:
            extra.append(Line2D([], [], color=C_HEAD, marker="o", markersize=3.5, label="neck and head"))
        h, _ = ax3d.get_legend_handles_labels()
        ax3d.legend(handles=h + extra, loc="upper left", bbox_to_anchor=(0.0, 1.0), fontsize="small",
                    framealpha=0.85)


def plot_head(ax_angle: Axes, ax_path: Axes, traj: Trajectory, n: int = 8) -> None:
    """Head swing (section 4.6.1, thesis Figs 4-22 to 4-24).

    ``ax_angle``: the input, the body's orientation in plan head_beta (the pallet's turn
    in the side-view phases, beta_e in SF-2a), the output, the head angle head_gamma, and
    the neck's bend gamma - beta, deg vs time, peaks marked. ``ax_path``: plan view
    (X right, Z up, mm) of the head path with the body-centre path per phase, the neck at
    ``n`` times (when the scenario gives the neck length) and the turning axis A.
    """
    if not has_head(traj):
        raise ValueError("no head channels (head_beta, head_gamma, head_X/Y/Z) in the trajectory")
    deg = math.degrees(1.0)
    ax_angle.plot(traj.t, np.degrees(traj["head_beta"]), color=C1, linewidth=1.6,
                  label=r"body plan orientation $\beta$ (input)")
    ax_angle.plot(traj.t, np.degrees(traj["head_gamma"]), color=C_HEAD, linewidth=1.8,
                  label=r"head angle $\gamma$ (output)")
    ax_angle.plot(traj.t, np.degrees(traj["head_gamma"] - traj["head_beta"]), color="0.4", linewidth=1.0,
                  linestyle="--", label=r"neck bend $\gamma - \beta$")
    ax_angle.axhline(0.0, color="0.6", linewidth=0.8)
    _time_axis(ax_angle, traj)
    if float(np.nanmax(np.abs(traj["head_gamma"]))) > 1e-9:
        _annotate_peak(ax_angle, traj, "head_gamma", C_HEAD, fmt="{:.1f}", scale=deg, unit="deg")
    elif float(np.nanmax(np.abs(traj["head_beta"]))) <= 1e-9:
        ax_angle.text(0.5, 0.5, "no turn in plan: the head stays in line with the body", transform=ax_angle.transAxes,
                      ha="center", va="center", color="0.35")
    ax_angle.set_ylabel("angle in plan [deg]")
    ax_angle.set_title("head swing: body orientation in, head angle out")
    ax_angle.legend(fontsize="small", loc="upper left")

    for p in traj.phases:
        k = traj.phase == p.name
        ax_path.plot(traj["J5X"][k] * MM, traj["J5Z"][k] * MM, color=phase_colour(traj, p.name),
                     linewidth=1.3, alpha=0.8, label=f"{p.name}: body centre")
    hx, hz = traj["head_X"] * MM, traj["head_Z"] * MM
    for j, p in enumerate(traj.phases):                 # per phase: a phase start may jump
        k = np.flatnonzero(traj.phase == p.name)
        ax_path.plot(hx[k], hz[k], color=C_HEAD, linewidth=2.0, label="head" if j == 0 else None, zorder=3)
        if len(traj.phases) > 1 and len(k):
            ax_path.annotate(p.name, (hx[k[0]], hz[k[0]]), xytext=(-4, 4), textcoords="offset points",
                             ha="right", fontsize="small", color=phase_colour(traj, p.name))
    l_neck = (traj.scenario or {}).get("head", {}).get("l") if isinstance(traj.scenario, Mapping) else None
    if l_neck:
        g = traj["head_gamma"]
        idx = snapshot_indices(traj, n)
        for i in idx:                                   # centre -> body front -> head
            fx, fz = hx[i] + l_neck * MM * math.cos(g[i]), hz[i] + l_neck * MM * math.sin(g[i])
            ax_path.plot([traj["J5X"][i] * MM, fx], [traj["J5Z"][i] * MM, fz], color="0.55", linewidth=0.9,
                         zorder=2)
            ax_path.plot([fx, hx[i]], [fz, hz[i]], color=C_HEAD, linewidth=1.0, alpha=0.7, zorder=2)
            ax_path.plot(hx[i], hz[i], "o", color=C_HEAD, markersize=3, zorder=4)
        ax_path.plot([], [], color="0.55", linewidth=0.9, label="centre to front (a)")
        ax_path.plot([], [], color=C_HEAD, linewidth=1.0, alpha=0.7, marker="o", markersize=3,
                     label=f"neck and head at {len(idx)} times")
    ax_path.plot(hx[0], hz[0], "o", color="black", markersize=5, label=f"start {traj.t[0]:.3f} s")
    ax_path.plot(hx[-1], hz[-1], "s", color="black", markersize=5, markerfacecolor="white",
                 label=f"end {traj.t[-1]:.3f} s")
    if _plan_mask(traj).any():
        R = turn_radius(traj) * MM
        ax_path.plot(-R, 0.0, "+", color="black", markersize=8, markeredgewidth=1.4)
        ax_path.annotate("A", (-R, 0.0), xytext=(4, 4), textcoords="offset points", fontsize="small")
    ax_path.margins(0.08)
    ax_path.set_aspect("equal", adjustable="datalim")
    _style(ax_path, "X [mm]", "Z [mm]")
    ax_path.set_title("head and body centre in plan")
    ax_path.legend(fontsize="small", loc="best")


def animate(traj: Trajectory, bird: Bird, path: str | Path, fps: int = 25, every: int | None = None,
            frames: int = 100, dpi: int = 80, figsize: tuple[float, float] = (6.4, 5.2)) -> Path:
    """Write an animated GIF of the 3D motion (PillowWriter); returns its path.

    Every ``every``-th sample is a frame (by default the stride giving about ``frames``
    frames; the last sample always ends the film), shown at ``fps``. Each frame: the
    pallet, leg chain, body outlines, neck and head at that time over the faint
    whole-run paths, the trail of the body centre so far, and a label with the time and
    phase. Same view and scale as :func:`plot_3d`.
    """
    from matplotlib.animation import PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if not len(traj):
        raise ValueError(f"nothing to animate: the trajectory has no samples ({traj.message})")
    sc = scene(traj, bird)
    head = "head" in sc
    step = max(1, int(every) if every else round(len(traj) / max(1, frames)))
    idx = list(range(0, len(traj), step))
    if idx[-1] != len(traj) - 1:
        idx.append(len(traj) - 1)

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    ax.view_init(*VIEW)
    fig.subplots_adjust(left=0.0, right=0.93, bottom=0.03, top=0.97)
    for p in traj.phases:
        k = traj.phase == p.name
        ax.plot(*_p3(sc["joints"][k, 4]), color=phase_colour(traj, p.name), linewidth=1.0, alpha=0.45)
    if head:
        for p in traj.phases:
            k = traj.phase == p.name
            ax.plot(*_p3(sc["head"][k]), color=C_HEAD, linewidth=0.8, alpha=0.45, linestyle=(0, (4, 2)))
    if "axis" in sc:
        ax.plot(*_p3(sc["axis"]), color=C_PALLET, linewidth=1.0, linestyle="-.")
    _set_3d_limits(ax, _scene_points(sc), zoom=1.05)
    pallet, = ax.plot([], [], [], color=C_PALLET, linewidth=4.0, solid_capstyle="round")
    trail, = ax.plot([], [], [], linewidth=2.0)
    chain, = ax.plot([], [], [], "-o", linewidth=2.0, markersize=3.5)
    hip, = ax.plot([], [], [], ":", linewidth=1.5)
    body, = ax.plot([], [], [], linewidth=1.6)
    body2, = ax.plot([], [], [], linewidth=0.8, alpha=0.6)
    neck, = ax.plot([], [], [], color=C_HEAD, linewidth=1.6)
    hd, = ax.plot([], [], [], "o", color=C_HEAD, markersize=5)
    label = ax.text2D(0.02, 0.97, "", transform=ax.transAxes, fontsize="medium", va="top", family="monospace")
    title = (traj.scenario or {}).get("title") if isinstance(traj.scenario, Mapping) else None
    if title:
        fig.suptitle(title, fontsize="small")
    J5 = sc["joints"][:, 4]

    path = Path(path)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi):
        for i in idx:
            name = str(traj.phase[i])
            c = phase_colour(traj, name)
            k0 = np.flatnonzero(traj.phase == name)[0]
            pallet.set_data_3d(*_p3(sc["pallet"][i]))
            trail.set_data_3d(*_p3(J5[k0:i + 1]))
            for art, key in ((chain, None), (hip, None), (body, "body"), (body2, "body2")):
                art.set_color(c)
                if key:
                    art.set_data_3d(*_p3(sc[key][i]))
            trail.set_color(c)
            chain.set_data_3d(*_p3(sc["joints"][i, :4]))
            hip.set_data_3d(*_p3(sc["joints"][i, 3:]))
            if head:
                neck.set_data_3d(*_p3(sc["neck"][i]))
                hd.set_data_3d(*_p3(sc["head"][i:i + 1]))
            kind = _kind(traj, name)
            label.set_text(f"t = {traj.t[i]:.3f} s\n{name}" + (f" ({kind})" if kind and kind != name else ""))
            label.set_color(c)
            writer.grab_frame()
    fig.clear()
    return path


# --------------------------------------------------------------------- files

def _freeze_layout(fig: Figure) -> None:
    """Run the constrained layout once and fix every axes at its position rounded to 1e-7
    of the figure, layout engine off: the solver's result differed between processes in
    its last bits (measured: the same run's centre.png came out in two pixel variants in
    about one process of three; their SVGs differed only in the clip boxes' hashed ids,
    the boxes equal to 6 decimals)."""
    if fig.get_layout_engine() is None:
        return
    fig.draw_without_rendering()
    boxes = [(ax, np.round(ax.get_position().bounds, 7)) for ax in fig.axes]
    fig.set_layout_engine("none")
    for ax, b in boxes:
        ax.set_position(b)


def _title(fig: Figure, traj: Trajectory) -> None:
    """Scenario title and, for a failed run, its message as the figure's title."""
    lines = [t] if (t := (traj.scenario or {}).get("title")) else []
    if not traj.ok:
        lines.append(f"run FAILED: {traj.message}")
    if lines:
        fig.suptitle("\n".join(lines), fontsize="medium", color="black" if traj.ok else "tab:red")


def write_figures(traj: Trajectory, bird: Bird, out_dir: str | Path, prefix: str = "",
                  animation: bool = False) -> list[Path]:
    """Write the standard figures as PNGs into ``out_dir``; returns their paths.

    Files: ``snapshots``, ``centre``, ``shackle_forces``, ``body_load``, ``joint_torques``
    and ``energy`` (``.png``, each name preceded by ``prefix``); then ``motion3d.png``
    (:func:`plot_3d`) when the trajectory has the global J*X channels, ``head.png``
    (:func:`plot_head`) when it has the head channels, and with ``animation`` the GIF
    ``motion.gif`` (:func:`animate`). A multi-phase run gets one snapshot and one
    centre-path panel per phase.
    """
    if not len(traj):
        raise ValueError(f"nothing to plot: the trajectory has no samples ({traj.message})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs: list[tuple[str, Figure]] = []
    nph = len(traj.phases)

    if nph > 1:
        fig = Figure(figsize=(5.0 * nph, 6.0), layout="constrained")
        for ax, p in zip(fig.subplots(1, nph, squeeze=False)[0], traj.phases):
            plot_snapshots(ax, traj, bird, n=6, phase=p.name)
    else:
        fig = Figure(figsize=(8.0, 6.5), layout="constrained")
        plot_snapshots(fig.add_subplot(), traj, bird)
    _title(fig, traj)
    figs.append(("snapshots", fig))

    if nph > 1:
        fig = Figure(figsize=(max(12.0, 4.4 * nph), 8.4), layout="constrained")
        gs = fig.add_gridspec(2, 2 * nph, height_ratios=(1.15, 1.0))
        paths = [fig.add_subplot(gs[0, 2 * i:2 * i + 2]) for i in range(nph)]
        ax_o = fig.add_subplot(gs[1, :nph])
        ax_v = fig.add_subplot(gs[1, nph:], sharex=ax_o)
        plot_centre(paths, ax_o, traj)
        plot_centre_velocity(ax_v, traj)
    else:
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

    if has_global(traj):
        fig = Figure(figsize=(9.0, 7.5), layout="constrained")
        ax3 = fig.add_subplot(projection="3d")
        plot_3d(ax3, traj, bird)
        ax3.view_init(*VIEW)
        _title(fig, traj)
        figs.append(("motion3d", fig))

    if has_head(traj):
        fig = Figure(figsize=(12.0, 4.8), layout="constrained")
        a = fig.subplots(1, 2, width_ratios=(1.25, 1.0))
        plot_head(a[0], a[1], traj)
        _title(fig, traj)
        figs.append(("head", fig))

    paths = []
    for name, fig in figs:
        p = out / f"{prefix}{name}.png"
        _freeze_layout(fig)
        fig.savefig(p, dpi=DPI)
        fig.clear()
        paths.append(p)
    if animation and has_global(traj):
        paths.append(animate(traj, bird, out / f"{prefix}motion.gif"))
    return paths
