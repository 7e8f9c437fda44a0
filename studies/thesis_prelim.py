"""Thesis §4.6: the preliminary studies, head swing (§4.6.1, Figs 4-22 to 4-24) and the shackle's
sidewalls with gravity in SF-2a (§4.6.2, Figs 4-25 to 4-27).

Head swing: the head_* channels of the Table 4-2 three-function run
(``three_functions_table4-2.toml``), i.e. (4-2) driven by the body's plan orientation, with
bxopt's default neck (``bxopt.model.head.Neck``: Table A-1's rubber finger as a 3-inch beam,
k = E I / l, Appendix A's damping ratio 0.130, an assumed 0.05 kg head); and the step response
of (4-3), closed form against the sampled integration.

Sidewalls: SF-2a of Table 4-2 on its own with gravity along the incline and rigid walls
(``sf2a_walls_table4-2.toml``: walls at w = c + 5 mm = 71 mm), against the same without walls,
and without walls and gravity. The thesis gives no wall positions: a sweep of the clearance
w - c shows how the first-contact time depends on it.

``prepare(output_dt)`` returns the scenarios; ``main(out, quick)`` writes
``results/thesis_prelim/``: ``head/`` and ``walls/``, ``nowalls/``, ``nowalls_nogravity/``
(trajectory.csv, summary.json), ``fig4-22_head_angles.png``, ``fig4-23_neck_motion.png``,
``fig4-24_neck_path.png``, ``fig_head_step.png``, ``fig4-25_walls_snapshots.png``,
``fig4-26_walls_trajectory.png``, ``fig4-27_walls_3d.png``, ``fig_walls_sweep.png``,
``walls_sweep.csv`` and ``comparison.json``.

Command: ``python -m studies.thesis_prelim`` (or ``python -m studies --only thesis_prelim``).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bxopt import Scenario, load_scenario
from bxopt.model.head import head_response, step_response_closed_form, transfer
from bxopt.params import Contact
from bxopt.plotting import plot_3d, plot_head

from .thesis_common import fmt, row, run_cases, run_logged, savefig, with_output_dt, write_comparison

HERE = Path(__file__).resolve().parent
CHAIN = HERE / "scenarios" / "three_functions_table4-2.toml"
WALLS = HERE / "scenarios" / "sf2a_walls_table4-2.toml"
#: Clearances w - c of the sweep, m.
CLEARANCES = (0.002, 0.003, 0.004, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.04)
CLEARANCES_QUICK = (0.003, 0.005, 0.02)
#: §4.6.2's numbers: first wall contact at t = 0.024 s with 30.1 N (the only literals here).
THESIS_T_WALL, THESIS_F_WALL = 0.024, 30.1


# --------------------------------------------------------------------------- scenarios


def walls_at(s: Scenario, w: float) -> Scenario:
    """``s`` (one SF-2a phase) with both walls at lateral offset w (m)."""
    ph = s.phases[0]
    return replace(s, phases=(replace(ph, pallet=replace(ph.pallet, walls=(w, w))),))


def prepare(output_dt: float | None = None) -> dict[str, Scenario]:
    """chain (for the head), walls, nowalls, nowalls_nogravity."""
    chain = with_output_dt(load_scenario(CHAIN), output_dt)
    walls = with_output_dt(load_scenario(WALLS), output_dt)
    ph = walls.phases[0]
    nowalls = replace(walls, title="SF-2a (Table 4-2) with gravity, no sidewalls",
                      phases=(replace(ph, pallet=replace(ph.pallet, walls=None), contact=Contact()),))
    ph0 = nowalls.phases[0]
    nograv = replace(nowalls, title="SF-2a (Table 4-2), no sidewalls, no gravity",
                     phases=(replace(ph0, pallet=replace(ph0.pallet, gravity=False)),))
    return {"chain": chain, "walls": walls, "nowalls": nowalls, "nowalls_nogravity": nograv}


# --------------------------------------------------------------------------- head


def head_step_check(neck, t_end: float = 1.5, n: int = 15001) -> dict:
    """Step response of (4-3): closed form vs ``head_response`` on a step sampled with a 1e-9 s
    rise (so the linear interpolation is a step to ~1e-9); overshoot and settling."""
    t = np.linspace(0.0, t_end, n)
    g_cf, _ = step_response_closed_form(t, neck)
    ts = np.concatenate([[-1e-9], t])
    beta = np.concatenate([[0.0], np.ones_like(t)])
    g_num, _ = head_response(ts, beta, neck, gamma0=0.0, dgamma0=0.0)
    err = float(np.max(np.abs(g_num[1:] - g_cf)))
    over = float(np.max(g_cf) - 1.0)
    outside = np.nonzero(np.abs(g_cf - 1.0) > 0.02)[0]
    settle = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < n else float("nan")
    return {"t": t, "closed": g_cf, "numeric": g_num[1:], "max_err": err, "overshoot": over, "settle_2pc": settle}


def figure_head_angles(q, path: Path) -> Path:
    """Figs 4-22 and 4-24 in one: input/output angles and the plan paths (bxopt.plotting.plot_head)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14.0, 5.2), layout="constrained")
    a, b = fig.subplots(1, 2, width_ratios=(1.2, 1.0))
    plot_head(a, b, q, n=8)
    fig.suptitle("Fig 4-22 like: body orientation (input) and head angle (output) during SF-2a, "
                 "Table 4-2 medium bird, neck of Table A-1")
    return savefig(fig, path)


def figure_neck_motion(q, bird, l_neck: float, path: Path, n: int = 9) -> Path:
    """Fig 4-23 like: the pseudo-rigid model in plan during SF-2a at n times: body ellipse (a x c at
    beta_e), the neck link from the body's front to the head, the head mass."""
    from matplotlib.cm import viridis
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse

    fig = Figure(figsize=(9.0, 7.0), layout="constrained")
    ax = fig.add_subplot()
    idx = np.unique(np.linspace(0, len(q) - 1, n).round().astype(int))
    mm = 1e3
    for k, i in enumerate(idx):
        c = viridis(0.9 * k / max(1, len(idx) - 1))
        be = q["head_beta"][i]
        cx, cz = q["J5X"][i], q["J5Z"][i]
        ax.add_patch(Ellipse((cx * mm, cz * mm), 2 * bird.a * mm, 2 * bird.c * mm, angle=math.degrees(be),
                             facecolor=(*c[:3], 0.04), edgecolor=c, linewidth=1.0))
        fx, fz = cx - bird.a * math.cos(be), cz - bird.a * math.sin(be)
        hx, hz = q["head_X"][i], q["head_Z"][i]
        ax.plot([fx * mm, hx * mm], [fz * mm, hz * mm], "-", color=c, linewidth=2.2)
        ax.plot(hx * mm, hz * mm, "o", color=c, markersize=7)
        ax.plot(fx * mm, fz * mm, "s", color=c, markersize=4)
        if k in (0, len(idx) // 2, len(idx) - 1):
            ax.annotate(f"{q.t[i]:.3f} s", (hx * mm, hz * mm), xytext=(-6, 4), textcoords="offset points",
                        fontsize="small", color=c, ha="right")
    ax.plot(q["head_X"] * mm, q["head_Z"] * mm, ":", color="tab:purple", linewidth=1.2, label="head path")
    ax.plot([], [], "s-", color="0.4", markersize=4, label="neck link: pin at the body's front -> head")
    ax.plot([], [], "o", color="0.4", markersize=7, label=f"head (point mass), neck l = {l_neck * mm:.1f} mm")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.margins(0.08)
    ax.set_xlabel("X [mm]")
    ax.set_ylabel("Z [mm]")
    ax.grid(True, color="0.9")
    ax.legend(fontsize="small", loc="best")
    ax.set_title(f"Fig 4-23 like: pseudo-rigid neck and head in plan during SF-2a, {len(idx)} times "
                 f"{q.t[0]:.3f}-{q.t[-1]:.3f} s", fontsize="medium")
    return savefig(fig, path)


def figure_neck_path(q, bird, path: Path, n: int = 12) -> Path:
    """Fig 4-24 like: the link's trajectory without the body: the pin (body front) path, the head path
    and the link at n times."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.5, 6.5), layout="constrained")
    ax = fig.add_subplot()
    mm = 1e3
    be = q["head_beta"]
    fx, fz = q["J5X"] - bird.a * np.cos(be), q["J5Z"] - bird.a * np.sin(be)
    ax.plot(fx * mm, fz * mm, color="0.35", linewidth=1.6, label="pin (front of the body)")
    ax.plot(q["head_X"] * mm, q["head_Z"] * mm, color="tab:purple", linewidth=2.0, label="head")
    idx = np.unique(np.linspace(0, len(q) - 1, n).round().astype(int))
    for i in idx:
        ax.plot([fx[i] * mm, q["head_X"][i] * mm], [fz[i] * mm, q["head_Z"][i] * mm], color="tab:purple",
                alpha=0.45, linewidth=1.0)
    ax.plot(q["head_X"][0] * mm, q["head_Z"][0] * mm, "o", color="black", label=f"start {q.t[0]:.3f} s")
    ax.plot(q["head_X"][-1] * mm, q["head_Z"][-1] * mm, "s", color="black", markerfacecolor="white",
            label=f"end {q.t[-1]:.3f} s")
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.1)
    ax.set_xlabel("X [mm]")
    ax.set_ylabel("Z [mm]")
    ax.grid(True, color="0.9")
    ax.legend(fontsize="small")
    ax.set_title("Fig 4-24 like: the pseudo-rigid link's trajectory in plan (SF-2a), link at "
                 f"{len(idx)} times", fontsize="medium")
    return savefig(fig, path)


def figure_head_step(chk: dict, neck, path: Path) -> Path:
    """Step response of (4-3) (closed form and sampled integration) and |gamma / beta_e|(j w)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13.0, 4.6), layout="constrained")
    a, b = fig.subplots(1, 2)
    a.plot(chk["t"] * 1e3, chk["closed"], color="tab:purple", linewidth=2.0, label="closed form (4-3)")
    a.plot(chk["t"][::250] * 1e3, chk["numeric"][::250], "o", color="0.2", markersize=3.5,
           label=f"head_response (max diff {chk['max_err']:.1e} rad)")
    a.axhline(1.0, color="0.5", linewidth=0.8, linestyle="--")
    a.set_xlabel("t [ms]")
    a.set_ylabel(r"$\gamma$ per unit step of $\beta_e$ [-]")
    a.set_title(f"step response: overshoot {chk['overshoot'] * 100:.0f} %, 2 % settling "
                f"{chk['settle_2pc'] * 1e3:.0f} ms", fontsize="medium")
    a.grid(True, color="0.9")
    a.legend(fontsize="small")
    w = np.logspace(0, 3, 400)
    H = np.abs(transfer(1j * w, neck))
    b.loglog(w, H, color="tab:purple", linewidth=2.0)
    b.axvline(neck.omega_n, color="0.4", linestyle=":", label=f"$\\omega_n$ = {neck.omega_n:.1f} rad/s")
    b.axvline(4.51, color="tab:blue", linestyle="--", label="pallet rate 4.51 rad/s (SF-2a)")
    b.set_xlabel(r"$\omega$ [rad/s]")
    b.set_ylabel(r"$|\gamma / \beta_e|(j\omega)$ [-]")
    b.set_title(f"(4-3): k = {neck.k:.3f} N m/rad, b = {neck.b:.2e} N m s/rad, J = {neck.J:.2e} kg m$^2$, "
                f"$\\zeta$ = {neck.zeta:.3f}", fontsize="small")
    b.grid(True, which="both", color="0.9")
    b.legend(fontsize="small")
    fig.suptitle("Head swing model (4-2)-(4-4): neck as a pseudo-rigid link, Table A-1's finger")
    return savefig(fig, path)


# --------------------------------------------------------------------------- walls


def _wall_lines(ax, tr, w: float, idx, Dp: float, s_back: float, mm: float = 1e3) -> None:
    R = float(tr.scenario["shackle"]["R"])
    for k, i in enumerate(idx):
        th = float(tr["theta"][i])
        O = np.array([-R + R * math.cos(th), R * math.sin(th)])
        u, n = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
        for sgn in (1, -1):
            p0, p1 = O - s_back * u + sgn * w * n, O + 1.3 * Dp * u + sgn * w * n
            ax.plot([p0[0] * mm, p1[0] * mm], [p0[1] * mm, p1[1] * mm], color="tab:brown",
                    alpha=0.25 + 0.6 * (k + 1) / len(idx), linewidth=1.6, zorder=1)


def figure_walls_snapshots(tr, s: Scenario, w: float, path: Path) -> Path:
    """Fig 4-25 like: SF-2a with sidewalls and gravity in plan at four times (start, first wall
    contact, between, end): pallet centreline from its pivot, the walls, leg, body ellipse (a x c)."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Ellipse

    mm = 1e3
    b = s.bird
    R = s.shackle.R
    Dp = s.shackle.D * math.cos(s.shackle.theta)
    e = next((e for e in tr.events if e.get("kind") == "touchdown"), None)
    t_c = e["t"] if e else 0.5 * (tr.t[0] + tr.t[-1])
    times = [("start", tr.t[0]), ("first wall contact" if e else "middle", t_c),
             ("between", 0.5 * (t_c + tr.t[-1])), ("end", tr.t[-1])]
    fig = Figure(figsize=(12.0, 10.0), layout="constrained")
    axs = fig.subplots(2, 2).ravel()
    for ax, (label, tt) in zip(axs, times):
        i = int(np.argmin(np.abs(tr.t - tt)))
        if e and label.startswith("first"):
            i = int(np.nonzero(np.abs(tr.t - t_c) < 1e-12)[0][-1])      # the post-impact sample
        th = float(tr["theta"][i])
        O = np.array([-R + R * math.cos(th), R * math.sin(th)])
        u, n = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
        for sgn in (1, -1):
            p0, p1 = O - 0.17 * u + sgn * w * n, O + 1.3 * Dp * u + sgn * w * n
            ax.plot([p0[0] * mm, p1[0] * mm], [p0[1] * mm, p1[1] * mm], color="tab:brown", linewidth=3.0,
                    label=f"sidewalls at +-{w * mm:.0f} mm (left: +Z side)" if sgn > 0 else None)
        p1 = O + 1.3 * Dp * u
        ax.plot([O[0] * mm, p1[0] * mm], [O[1] * mm, p1[1] * mm], color="0.3", linewidth=1.2, linestyle="--",
                label="pallet centreline")
        ax.plot([-R * mm, O[0] * mm], [0.0, O[1] * mm], color="0.6", linewidth=0.8, linestyle=":")
        ax.plot(-R * mm, 0.0, "o", color="black", markersize=5)
        ax.plot(O[0] * mm, O[1] * mm, "o", color="0.3", markersize=4)
        x = [tr[f"J{j}x"][i] * mm for j in range(1, 6)]
        z = [tr[f"J{j}y"][i] * mm for j in range(1, 6)]
        ax.plot(x[:4], z[:4], "-o", color="tab:blue", linewidth=2.0, markersize=3.5, label="toe-hip (plan)")
        ax.plot(x[3:], z[3:], ":", color="tab:blue", linewidth=1.4)
        ax.add_patch(Ellipse((x[4], z[4]), 2 * b.a * mm, 2 * b.c * mm, angle=math.degrees(tr["phi_e"][i]),
                             facecolor=(0.12, 0.47, 0.71, 0.08), edgecolor="tab:blue", linewidth=1.6))
        ax.plot(tr["J5x"][: i + 1] * mm, tr["J5y"][: i + 1] * mm, color="tab:orange", linewidth=1.4,
                label="centre path so far")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlim(-330, 230)
        ax.set_ylim(-120, 330)
        ax.set_xlabel("X [mm]")
        ax.set_ylabel("Z [mm]")
        ax.grid(True, color="0.9")
        ax.set_title(f"{label}: t = {tr.t[i]:.4f} s, theta_y = {math.degrees(th):.1f} deg", fontsize="medium")
        ax.annotate("A", (-R * mm, 0.0), xytext=(-4, -10), textcoords="offset points", fontsize="small")
    axs[0].legend(fontsize="small", loc="upper left")
    side = f" ({e['mode'].replace('wall_', '')} wall)" if e else ""
    fig.suptitle(f"Fig 4-25 like: SF-2a with sidewalls at +-{w * mm:.0f} mm and gravity, Table 4-2 medium bird; "
                 f"first contact at {t_c:.4f} s{side}", fontsize="medium")
    return savefig(fig, path)


def figure_walls_trajectory(runs: dict, path: Path) -> Path:
    """Fig 4-26 like: body centre X, Z and orientation with and without the walls."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15.0, 4.8), layout="constrained")
    a, b, c = fig.subplots(1, 3)
    style = {"walls": ("tab:brown", "-", "with sidewalls + gravity"),
             "nowalls": ("tab:blue", "--", "no sidewalls, gravity"),
             "nowalls_nogravity": ("0.5", ":", "no sidewalls, no gravity")}
    for name, tr in runs.items():
        col, ls, lab = style[name]
        a.plot(tr["J5X"] * 1e3, tr["J5Z"] * 1e3, color=col, linestyle=ls, linewidth=1.8, label=lab)
        b.plot(tr.t, tr["J5X"] * 1e3, color=col, linestyle=ls, linewidth=1.6, label=f"X, {lab}")
        b.plot(tr.t, tr["J5Z"] * 1e3, color=col, linestyle=ls, linewidth=1.0, alpha=0.7)
        c.plot(tr.t, np.degrees(tr["phi_e"]), color=col, linestyle=ls, linewidth=1.8, label=lab)
    tr = runs["nowalls"]
    c.plot(tr.t, np.degrees(tr["theta"]), color="0.3", linewidth=0.9, linestyle="-.", label="pallet turn")
    for e in runs["walls"].events:
        if e.get("kind") == "touchdown":
            for ax in (b, c):
                ax.axvline(e["t"], color="tab:brown", linewidth=0.9, linestyle=":")
    a.set_aspect("equal", adjustable="datalim")
    a.set_xlabel("J5 X [mm]")
    a.set_ylabel("J5 Z [mm]")
    a.set_title("body centre in plan")
    b.set_xlabel("t [s]")
    b.set_ylabel("J5 X (thick) and Z (thin) [mm]")
    b.set_title("body centre coordinates (dotted: wall contact)")
    c.set_xlabel("t [s]")
    c.set_ylabel(r"$\beta_e$ [deg]")
    c.set_title("body orientation in plan")
    for ax in (a, b, c):
        ax.grid(True, color="0.9")
        ax.legend(fontsize="small")
    fig.suptitle("Fig 4-26 like: SF-2a trajectory with and without the sidewalls")
    return savefig(fig, path)


def figure_walls_3d(runs: dict, scen: dict, path: Path) -> Path:
    """Fig 4-27 like: the motion in 3D with and without the walls (bxopt.plotting.plot_3d)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(15.0, 7.0), layout="constrained")
    for k, (name, lab) in enumerate((("walls", "with sidewalls and gravity"), ("nowalls", "without sidewalls"))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        plot_3d(ax, runs[name], scen[name].bird, n=6, legend=(k == 0))
        ax.view_init(28, -62)
        ax.set_title(f"{lab}: " + ax.get_title(), fontsize="small")
    fig.suptitle("Fig 4-27 like: bird motion in 3D during SF-2a")
    return savefig(fig, path)


def wall_sweep(s: Scenario, clearances, log: list[str]) -> list[dict]:
    """First wall contact (time, wall, average force over impact_duration) per clearance w - c."""
    c = s.bird.c
    out = []
    for cl in clearances:
        w = c + cl
        tr, info = run_logged(walls_at(s, w), f"walls w = {w * 1e3:.1f} mm", log)
        e = next((e for e in tr.events if e.get("kind") == "touchdown"), None)
        out.append({"clearance_m": cl, "w_m": w, "t_first_s": None if e is None else float(e["t"]),
                    "wall": None if e is None else e["mode"],
                    "force_avg_N": None if e is None else float(e["avg_force_normal_N"]),
                    "impulse_Ns": None if e is None else float(e["impulse_normal_Ns"]),
                    "contacts": sum(1 for e in tr.events if e.get("kind") == "touchdown"),
                    "status": info["status"]})
    return out


def figure_wall_sweep(sweep: list[dict], w_main: float, c: float, path: Path) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.5, 4.8), layout="constrained")
    ax = fig.add_subplot()
    pts = [e for e in sweep if e["t_first_s"] is not None]
    x = np.array([e["clearance_m"] for e in pts]) * 1e3
    ax.plot(x, [e["t_first_s"] for e in pts], "o-", color="tab:brown", linewidth=1.8, label="first wall contact t")
    ax.axhline(THESIS_T_WALL, color="tab:red", linestyle="--", linewidth=1.0, label="thesis: t = 0.024 s")
    ax.axvline((w_main - c) * 1e3, color="0.4", linestyle=":", label=f"chosen w = c + {(w_main - c) * 1e3:.0f} mm")
    ax.set_xlabel(f"clearance w - c [mm] (c = {c * 1e3:.0f} mm, plan semi-minor axis)")
    ax.set_ylabel("time of the first wall contact [s]")
    ax.grid(True, color="0.9")
    tw = ax.twinx()
    tw.plot(x, [e["force_avg_N"] for e in pts], "s--", color="tab:blue", linewidth=1.2,
            label="average impact force (impulse / 6.8 ms)")
    tw.axhline(THESIS_F_WALL, color="tab:blue", linestyle=":", linewidth=1.0, label="thesis: 30.1 N")
    tw.set_ylabel("average impact force [N]", color="tab:blue")
    tw.set_ylim(0, 1.3 * max(max(e["force_avg_N"] for e in pts), THESIS_F_WALL))
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = tw.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize="small", loc="upper left")
    none = [e["clearance_m"] * 1e3 for e in sweep if e["t_first_s"] is None]
    ax.set_title("SF-2a sidewalls: sensitivity of the first contact to the wall position"
                 + (f"\n(no contact for clearances {', '.join(f'{v:g}' for v in none)} mm)" if none else ""),
                 fontsize="medium")
    return savefig(fig, path)


# --------------------------------------------------------------------------- comparison


def comparison(head: dict, walls: dict) -> list[dict]:
    rows = []
    q, neck, chk = head["q"], head["neck"], head["step"]
    bend = np.degrees(np.abs(q["head_gamma"] - q["head_beta"]))
    j = int(np.argmax(bend))
    rows.append(row("head_bend_max", "head swing: largest neck bend |gamma - beta_e| during SF-2a", None,
                    float(bend[j]), "deg",
                    f"At t = {fmt(float(q.t[j]))} s. The thesis shows the head swing only in its lost Figs 4-22 to "
                    f"4-24 and quotes no number. Neck: k = E I / l = {fmt(neck.k)} N m/rad (Table A-1, bending "
                    f"across the minor semi-axis), assumed head mass {fmt(neck.m_head)} kg, zeta {fmt(neck.zeta)}.",
                    "§4.6.1, Fig 4-22"))
    r0 = float(q["dphi_e"][0])
    rows.append(row("head_lag_end", "head swing: head angle lag beta_e - gamma at the end of SF-2a", None,
                    float(np.degrees(q["head_beta"][-1] - q["head_gamma"][-1])), "deg",
                    f"The body's plan rate jumps from 0 to {fmt(r0)} rad/s when SF-2a starts (the pallet turns); "
                    f"the neck answers with a damped swing at omega_n = {fmt(neck.omega_n)} rad/s of amplitude about "
                    f"rate / omega_n = {fmt(math.degrees(r0 / neck.omega_n))} deg ((4-3) follows a ramp without a "
                    "steady lag).", "§4.6.1"))
    rows.append(row("head_step_overshoot", "head model (4-3): step-response overshoot", None, chk["overshoot"] * 100,
                    "%", f"zeta = {fmt(neck.zeta)} (Appendix A's 0.130): overshoot exp(-pi zeta / sqrt(1 - zeta^2)) "
                    "plus the b s zero of (4-3); 2 % settling "
                    f"{fmt(chk['settle_2pc'] * 1e3)} ms.", "§4.6.1, (4-3)"))
    rows.append(row("head_step_check", "head model: max |sampled integration - closed form| of the step response",
                    None, chk["max_err"], "rad", "A check of bxopt.model.head: the exact first-order-hold integration "
                    "against the closed form.", "(4-3)"))
    w, tw = walls["w"], walls["tr"]
    e = next((e for e in tw.events if e.get("kind") == "touchdown"), None)
    sweep = walls["sweep"]
    pts = sorted((x for x in sweep if x["t_first_s"] is not None), key=lambda x: x["clearance_m"])
    cl_match = None
    for a, b in zip(pts, pts[1:]):
        if (a["t_first_s"] - THESIS_T_WALL) * (b["t_first_s"] - THESIS_T_WALL) <= 0:
            cl_match = a["clearance_m"] + (THESIS_T_WALL - a["t_first_s"]) * (b["clearance_m"] - a["clearance_m"]) / (
                b["t_first_s"] - a["t_first_s"])
            break
    slope = None
    if len(pts) >= 2:
        slope = (pts[-1]["t_first_s"] - pts[0]["t_first_s"]) / (pts[-1]["clearance_m"] - pts[0]["clearance_m"]) / 1e3
    c = walls["c"]
    if e is not None:
        side = e["mode"].replace("wall_", "")
        rows.append(row("walls_t_first", "SF-2a with sidewalls: first wall contact", THESIS_T_WALL,
                        float(e["t"]), "s",
                        f"Walls at w = c + {fmt((w - c) * 1e3)} mm = {fmt(w * 1e3)} mm (the thesis gives no wall "
                        "positions; stated choice). The time depends on the clearance almost linearly, about "
                        f"{fmt(slope)} s per mm over {fmt(pts[0]['clearance_m'] * 1e3)}-"
                        f"{fmt(pts[-1]['clearance_m'] * 1e3)} mm"
                        + (f"; 0.024 s is reached at a clearance of {fmt(cl_match * 1e3)} mm (interpolated)"
                           if cl_match is not None else "")
                        + f". Ours touches the {side} wall (bxopt's left = +Z side at theta_y = 0); the thesis says "
                        "the left one, with its left/right convention not stated.", "§4.6.2"))
        forces = [x["force_avg_N"] for x in pts]
        dt_eq = e["impulse_normal_Ns"] / THESIS_F_WALL
        rows.append(row("walls_force", "SF-2a with sidewalls: first contact force (impulse / 6.8 ms)", THESIS_F_WALL,
                        float(e["avg_force_normal_N"]), "N",
                        f"Our plastic impact's normal impulse {fmt(e['impulse_normal_Ns'])} N s averaged over the "
                        f"thesis's F-1 impact duration 6.8 ms (bxopt's impact_duration). Over the sweep the force "
                        f"stays within {fmt(min(forces))}-{fmt(max(forces))} N: the lateral approach speed hardly "
                        f"depends on the wall position. 30.1 N would mean an impact of {fmt(dt_eq * 1e3)} ms for our "
                        "impulse; the thesis's Delta t of (3-18) for this impact is not given (erratum 10: (3-18) "
                        "leaves it under-determined).", "§4.6.2, (3-18)"))
    tn, tg = walls["nowalls"], walls["nograv"]
    rows.append(row("walls_z_effect", "SF-2a: final body-centre Z, with sidewalls minus without", None,
                    float(tw["J5Z"][-1] - tn["J5Z"][-1]), "m",
                    ("Agrees in sign" if tw["J5Z"][-1] > tn["J5Z"][-1] else "Disagrees")
                    + " with the thesis: with the walls 'the Z-displacement of the body center is larger than that "
                    f"without the sidewalls'. Ours: Z at the end {fmt(tw['J5Z'][-1] * 1e3)} mm with, "
                    f"{fmt(tn['J5Z'][-1] * 1e3)} mm without.", "§4.6.2, Fig 4-26"))
    rel_w = float(np.degrees(np.max(np.abs(tw["phi_e"] - tw["theta"]))))
    rel_n = float(np.degrees(np.max(np.abs(tn["phi_e"] - tn["theta"]))))
    rows.append(row("walls_orient_effect", "SF-2a: largest body swing relative to the pallet, with sidewalls", None,
                    rel_w, "deg", f"Without the walls {fmt(rel_n)} deg: "
                    + ("agrees with" if rel_w < rel_n else "disagrees with")
                    + " the thesis, the walls 'reduce the changes in the body orientation'.", "§4.6.2, Fig 4-26"))
    rows.append(row("gravity_x_effect", "SF-2a: final body-centre X, with gravity minus without (no walls)", None,
                    float(tn["J5X"][-1] - tg["J5X"][-1]), "m",
                    ("Agrees with" if abs(tn["J5X"][-1] - tn["J5X"][0]) > abs(tg["J5X"][-1] - tg["J5X"][0])
                     else "Disagrees with")
                    + " the thesis: gravity 'increases the X-displacement of the body center since it pulls the body "
                    f"downward along the shackle'. Ours: X at the end {fmt(tn['J5X'][-1] * 1e3)} mm with gravity, "
                    f"{fmt(tg['J5X'][-1] * 1e3)} mm without (gravity along the incline, m g sin 30 deg towards "
                    "the pivot; erratum 9).", "§4.6.2"))
    return rows


# --------------------------------------------------------------------------- main


def main(out: str | Path = "results/thesis_prelim", quick: bool = False) -> Path:
    """Run the head-swing and sidewall studies; write runs, figures, the sweep and comparison.json."""
    import matplotlib

    matplotlib.use("Agg")
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scen = prepare(0.004 if quick else None)
    runs, info, log = run_cases(scen, out, subdir=lambda name: "head" if name == "chain" else name)
    chain = runs["chain"]
    q = chain.select("SF2a")
    neck = scen["chain"].head
    chk = head_step_check(neck)
    figs = [figure_head_angles(q, out / "fig4-22_head_angles.png"),
            figure_neck_motion(q, scen["chain"].bird, neck.l, out / "fig4-23_neck_motion.png"),
            figure_neck_path(q, scen["chain"].bird, out / "fig4-24_neck_path.png"),
            figure_head_step(chk, neck, out / "fig_head_step.png")]
    ws = scen["walls"]
    w = ws.phases[0].pallet.walls[0]
    sweep = wall_sweep(ws, CLEARANCES_QUICK if quick else CLEARANCES, log)
    with (out / "walls_sweep.csv").open("w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(sweep[0]))
        wr.writeheader()
        wr.writerows(sweep)
    wall_runs = {k: runs[k] for k in ("walls", "nowalls", "nowalls_nogravity")}
    figs += [figure_walls_snapshots(runs["walls"], ws, w, out / "fig4-25_walls_snapshots.png"),
             figure_walls_trajectory(wall_runs, out / "fig4-26_walls_trajectory.png"),
             figure_walls_3d(wall_runs, scen, out / "fig4-27_walls_3d.png"),
             figure_wall_sweep(sweep, w, ws.bird.c, out / "fig_walls_sweep.png")]
    rows = comparison({"q": q, "neck": neck, "step": chk},
                      {"w": w, "c": ws.bird.c, "tr": runs["walls"], "nowalls": runs["nowalls"],
                       "nograv": runs["nowalls_nogravity"], "sweep": sweep})
    notes = [f"{k}: {v['status']}" for k, v in info.items()] + log
    write_comparison(out, "thesis_prelim", "python -m studies.thesis_prelim", rows,
                     [str(p.relative_to(out)) for p in figs], notes, time.perf_counter() - t_start,
                     {"walls_sweep": sweep, "quick": quick})
    print(f"thesis_prelim: wrote {out} in {time.perf_counter() - t_start:.1f} s")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/thesis_prelim")
    ap.add_argument("--quick", action="store_true", help="coarse output grid and a short clearance sweep")
    a = ap.parse_args()
    main(a.out, a.quick)
