"""Thesis §4.2-4.5: the three consecutive functions F-1 -> SF-2a -> SF-2b (Figs 4-2 to 4-17) and
the bird sizes (Figs 4-18 to 4-20).

* ``medium``: ``three_functions_table4-2.toml`` as it is (Table 4-2, medium bird, rigid contact).
* ``small``, ``large``: the same chain with the preset swapped. Table 4-2 gives initial states
  for the medium bird only; the other birds get them by two stated rules, computed on bxopt's
  own initial-state map: SF-2a's plan lengths L_t, L_b scale with the bird's L1 + L2 + L3 and
  L4, and its toe rate dbeta1 gives the medium bird's initial lateral centre velocity V5z;
  SF-2b keeps Table 4-2's hock, knee and hip angles and sets the toe angle phi1 so that the
  body starts as far from the shackle as the medium bird's (with the printed angles the small
  bird would start just inside it). Continuing each function from the previous one's end
  (the thesis's words in §4.2) is not usable: F-1 ends with the leg folded under the body,
  whose horizontal projection is a leg of nearly zero (even negative) length in plan
  (bxopt warns of it).

``prepare(output_dt)`` returns the scenarios; ``main(out, quick)`` writes
``results/thesis_ch4/``: ``<bird>/`` (trajectory.csv, summary.json; for the medium bird the
standard figures of the whole run and of each phase, ``<phase>_*.png``), the bird-size figures
``fig4-18_trajectory.png``, ``fig4-19_velocity.png``, ``fig4-20_shackle_force.png``,
``fig4-5b_body_contact.png``, ``sizes.csv`` and ``comparison.json``.

Readings stated in the comparison: SF-2a's "orientation" is the body's beta_e in the global
plan frame (it includes the pallet's turn theta_y, 0 -> 45 deg) and its "angular rate" is
beta_e'; the same relative to the pallet is the second reading. Peak shackle forces are the
smooth toe forces of the output grid; a rigid impact's impulse is not a force sample, so its
average over the thesis's impact duration 6.8 ms is the second reading.

Command: ``python -m studies.thesis_ch4`` (or ``python -m studies --only thesis_ch4``).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bxopt import Scenario, load_scenario, preset
from bxopt.model import forces
from bxopt.plotting import write_figures
from bxopt.readings import old_readings

from .thesis_common import (
    fmt,
    initial_state,
    model_and_params,
    row,
    run_cases,
    run_logged,
    savefig,
    solve_rates,
    with_old,
    with_output_dt,
    write_comparison,
)

HERE = Path(__file__).resolve().parent
FILE = HERE / "scenarios" / "three_functions_table4-2.toml"
SIZES = ("small", "medium", "large")
COLOURS = {"small": "tab:green", "medium": "tab:blue", "large": "tab:red"}
PHASES = ("F1", "SF2a", "SF2b")
#: The thesis's numbers quoted for these runs (§4.4, §4.5.2): the only literals of the comparison.
THESIS = {
    "f1_xc_td": 0.0478, "f1_vx_post": -0.17, "f1_vy_post": -0.2, "f1_ft_impact": 50.0,
    "sf2a_max_orient": 60.0, "sf2a_max_rate": 8.7, "sf2a_fn_sign": 0.13,
    "sf2b_vy_drop": [0.09, 0.1], "sf2b_force": 30.0,
    "f1_large_fn": 60.0, "f1_large_ft": 30.0,
}
DEG = math.pi / 180
#: SF-2b's window of §4.4's force peaks ("t = 0.09-0.1 s", Fig 4-15), phase-local, s.
SF2B_WINDOW = (0.08, 0.12)


# --------------------------------------------------------------------------- scenarios


def _bisect(f, lo: float, hi: float, n: int = 60) -> float:
    flo = f(lo)
    if flo * f(hi) > 0:
        raise ValueError(f"no sign change of the gap condition on [{lo}, {hi}]")
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        fm = f(mid)
        if (fm < 0) == (flo < 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _gap0(s: Scenario, idx: int) -> float:
    m, p = model_and_params(s, idx)
    return float(m.mech(initial_state(s, idx), p, 0.0)[6])


def size_scenario(base: Scenario, name: str) -> Scenario:
    """The Table 4-2 chain for preset ``name`` by the module docstring's rules (medium: as is)."""
    if name == "medium":
        return base
    med, b = base.bird, preset(name)
    f1, a, sb = base.phases
    # SF-2a: plan lengths scaled; dbeta1 giving the medium bird's initial V5z (q[3] = J5z)
    nq = 7
    v5z = float(initial_state(base, 1)[nq + 3])
    a = replace(a, pallet=replace(a.pallet, L_t=a.pallet.L_t * sum(b.L[:3]) / sum(med.L[:3]),
                                  L_b=a.pallet.L_b * b.L[3] / med.L[3]))
    s = replace(base, bird=b, phases=(f1, a, sb), title=f"{base.title.split(',')[0]}, {name} bird")
    dphi = solve_rates(s, 1, {3: v5z}, (0,))
    a = replace(a, initial=replace(a.initial, dphi=dphi))
    # SF-2b: phi1 such that the initial gap equals the medium bird's
    g_ref = _gap0(base, 2)
    phi = sb.initial.phi

    def cond(d: float) -> float:
        ss = replace(s, phases=(f1, a, replace(sb, initial=replace(sb.initial, phi=(phi[0] + d, *phi[1:])))))
        return _gap0(ss, 2) - g_ref

    d = _bisect(cond, -0.3, 0.3)
    sb = replace(sb, initial=replace(sb.initial, phi=(phi[0] + d, *phi[1:])))
    return replace(s, phases=(f1, a, sb))


def prepare(output_dt: float | None = None) -> dict[str, Scenario]:
    """The chain for each bird size (see the module docstring), optionally on another grid."""
    base = with_output_dt(load_scenario(FILE), output_dt)
    return {name: size_scenario(base, name) for name in SIZES}


# --------------------------------------------------------------------------- measures


def local(tr, phase: str):
    """(phase trajectory, its phase-local time)."""
    q = tr.select(phase)
    return q, q.t - q.t[0]


def impact_toe_force(tr, e: dict) -> tuple[float, float]:
    """(tangential, normal) toe force of a touch-down averaged over its impact duration, N:
    the toe's impulse resolved along / normal to the shackle at the event, / impact_duration."""
    th = float(np.interp(e["t"], tr.t, tr["theta"]))
    J = np.array(e["impulse_toe_Ns"])
    et, en = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
    return float(J @ et) / e["impact_duration_s"], float(J @ en) / e["impact_duration_s"]


def largest_drop(t: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """(time, size) of the largest decrease of |v| between successive samples (an impact's jump
    shows at its event time, where two samples share t)."""
    a = np.abs(v)
    d = a[:-1] - a[1:]
    i = int(np.argmax(d))
    return float(t[i + 1]), float(d[i])


def last_sign_change(t: np.ndarray, y: np.ndarray) -> float | None:
    """Time of the last sign change of y (linear interpolation), or None."""
    s = np.sign(y)
    k = np.nonzero(s[:-1] * s[1:] < 0)[0]
    if not k.size:
        return None
    i = int(k[-1])
    return float(t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i]))


# --------------------------------------------------------------------------- figures


def figure_trajectory(runs: dict, path: Path) -> Path:
    """Fig 4-18: body-centre path (top) and orientation (bottom) per function, three birds."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(16.0, 9.0), layout="constrained")
    axs = fig.subplots(2, 3)
    for j, ph in enumerate(PHASES):
        for name, tr in runs.items():
            q, t = local(tr, ph)
            c = COLOURS[name]
            axs[0, j].plot(q["J5x"] * 1e3, q["J5y"] * 1e3, color=c, linewidth=1.8, label=name)
            axs[0, j].plot(q["J5x"][0] * 1e3, q["J5y"][0] * 1e3, "o", color=c, markersize=4)
            axs[1, j].plot(t, np.degrees(q["phi_e"]), color=c, linewidth=1.8, label=name)
        q, t = local(runs["medium"], ph)
        axs[1, j].plot(t, np.degrees(q["theta"]), color="0.4", linestyle="--", linewidth=1.0,
                       label="pallet turn $\\theta_y$" if ph == "SF2a" else "shackle slope $\\theta$")
        plan = ph == "SF2a"
        axs[0, j].set_aspect("equal", adjustable="datalim")
        axs[0, j].set_xlabel("J5 X [mm]")
        axs[0, j].set_ylabel("J5 Z [mm]" if plan else ("J5 Y [mm]" if ph == "F1" else "J5 Y [mm] (pallet plane)"))
        axs[0, j].set_title(f"({'ace'[j]}) body centre, {ph}{' (plan, start = dot)' if plan else ' (start = dot)'}")
        axs[1, j].set_xlabel(f"t - t({ph} start) [s]")
        axs[1, j].set_ylabel(r"$\beta_e$ in plan [deg]" if plan else r"$\varphi_e$ [deg]")
        axs[1, j].set_title(f"({'bdf'[j]}) orientation, {ph}")
        for a in axs[:, j]:
            a.grid(True, color="0.9")
            a.legend(fontsize="small")
    fig.suptitle("Fig 4-18 like: trajectory of the three birds through the three functions (Table 4-2 chain)")
    return savefig(fig, path)


def figure_velocity(runs: dict, path: Path) -> Path:
    """Fig 4-19: body-centre velocity components per function, three birds."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(16.0, 8.0), layout="constrained")
    axs = fig.subplots(2, 3, sharex="col")
    for j, ph in enumerate(PHASES):
        for name, tr in runs.items():
            q, t = local(tr, ph)
            axs[0, j].plot(t, q["V5x"], color=COLOURS[name], linewidth=1.6, label=name)
            axs[1, j].plot(t, q["V5y"], color=COLOURS[name], linewidth=1.6, label=name)
        second = "Z" if ph == "SF2a" else "Y"
        axs[0, j].set_title(f"({'abc'[j]}) {ph}: $V_{{5X}}$")
        axs[1, j].set_title(f"{ph}: $V_{{5{second}}}$")
        axs[0, j].set_ylabel("$V_{5X}$ [m/s]" + (" (pallet plane x)" if ph == "SF2b" else ""))
        axs[1, j].set_ylabel(f"$V_{{5{second}}}$ [m/s]")
        axs[1, j].set_xlabel(f"t - t({ph} start) [s]")
        for a in axs[:, j]:
            a.axhline(0.0, color="0.6", linewidth=0.8)
            a.grid(True, color="0.9")
            a.legend(fontsize="small")
    fig.suptitle("Fig 4-19 like: body-centre velocity of the three birds per function")
    return savefig(fig, path)


def figure_shackle_force(runs: dict, path: Path) -> Path:
    """Fig 4-20: normal (top) and tangential (bottom) shackle force on the toe per function, three birds;
    crosses: the touch-downs' impulses averaged over the impact duration (6.8 ms)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(16.0, 8.0), layout="constrained")
    axs = fig.subplots(2, 3, sharex="col")
    for j, ph in enumerate(PHASES):
        for name, tr in runs.items():
            q, t = local(tr, ph)
            c = COLOURS[name]
            axs[0, j].plot(t, q["F_toe_n"], color=c, linewidth=1.5, label=name)
            axs[1, j].plot(t, q["F_toe_t"], color=c, linewidth=1.5, label=name)
            for e in tr.events:
                if e.get("kind") == "touchdown" and e.get("phase") == ph and "impulse_toe_Ns" in e \
                        and ph != "SF2a":
                    ft, fn = impact_toe_force(tr, e)
                    te = e["t"] - q.t[0]
                    axs[0, j].plot(te, fn, "x", color=c, markersize=8, markeredgewidth=2)
                    axs[1, j].plot(te, ft, "x", color=c, markersize=8, markeredgewidth=2)
        axs[0, j].set_title(f"({'abc'[j]}) {ph}: normal force $F_n$")
        axs[1, j].set_title(f"{ph}: tangential force $F_t$")
        axs[0, j].set_ylabel("$F_n$ on toe [N]")
        axs[1, j].set_ylabel("$F_t$ on toe [N]")
        axs[1, j].set_xlabel(f"t - t({ph} start) [s]")
        for a in axs[:, j]:
            a.axhline(0.0, color="0.6", linewidth=0.8)
            a.grid(True, color="0.9")
            a.plot([], [], "x", color="0.3", markeredgewidth=2, label="touch-down impulse / 6.8 ms")
            a.legend(fontsize="small")
    fig.suptitle("Fig 4-20 like: shackle force on the toe of the three birds per function "
                 "(lines: smooth force; crosses: impact averages)")
    return savefig(fig, path)


def figure_body_contact(tr, path: Path) -> Path:
    """Fig 4-5(b) like: the shackle's force on the body after contact (normal N, friction), F-1 and SF-2b."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13.0, 4.5), layout="constrained")
    axs = fig.subplots(1, 2)
    for a, ph in zip(axs, ("F1", "SF2b")):
        q, t = local(tr, ph)
        a.plot(t, q["N"], color="tab:blue", linewidth=1.6, label="normal force $N$ on the body")
        a.plot(t, q["F_fric"], color="tab:orange", linewidth=1.6, label="friction on the body")
        for e in q.events:
            if e.get("kind") in ("touchdown", "release"):
                a.axvline(e["t"] - q.t[0], color="0.4", linestyle=":", linewidth=1.0)
                a.annotate(e["kind"], (e["t"] - q.t[0], 0.95), xycoords=("data", "axes fraction"), rotation=90,
                           fontsize="small", va="top", ha="right", color="0.3")
        a.axhline(0.0, color="0.6", linewidth=0.8)
        a.set_xlabel(f"t - t({ph} start) [s]")
        a.set_ylabel("force [N]")
        a.set_title(f"{ph}: shackle force on the body (rigid contact, mu = 0.3)")
        a.grid(True, color="0.9")
        a.legend(fontsize="small")
    fig.suptitle("Fig 4-5(b) like: shackle force on the body after contact, medium bird")
    return savefig(fig, path)


# --------------------------------------------------------------------------- comparison


def measures(tr) -> dict:
    """The numbers the comparison and sizes.csv need, from one chain run."""
    out: dict = {}
    for ph in PHASES:
        q, t = local(tr, ph)
        if not len(q):
            continue
        out[f"{ph}_fn_max"] = float(np.max(np.abs(q["F_toe_n"])))
        out[f"{ph}_ft_max"] = float(np.max(np.abs(q["F_toe_t"])))
        out[f"{ph}_orient_max_deg"] = float(np.degrees(np.max(np.abs(q["phi_e"]))))
        out[f"{ph}_rate_max"] = float(np.max(np.abs(q["dphi_e"])))
        td = next((e for e in tr.events if e.get("kind") == "touchdown" and e.get("phase") == ph), None)
        if td is not None:
            out[f"{ph}_td_t"] = float(td["t"] - q.t[0])
            out[f"{ph}_td_xc"] = float(td["centre_before_m"][0])
            out[f"{ph}_td_v_after"] = list(td["centre_velocity_after_m_per_s"])
            out[f"{ph}_td_ft_avg"], out[f"{ph}_td_fn_avg"] = impact_toe_force(tr, td)
            out[f"{ph}_td_body_n_avg"] = float(td["avg_force_normal_N"])
    # the three readings of "shackle force" (bxopt.model.forces): F-1 whole phase, SF-2b in the
    # thesis's 0.08-0.12 s window
    for ph, win, tag in (("F1", None, "F1"), ("SF2b", SF2B_WINDOW, "SF2b_win")):
        if not len(tr.select(ph)):
            continue
        fs = forces.summary(tr, ph, win)
        for key in ("toe", "Fc1", "body"):
            out[f"{tag}_{key}_t_max"] = fs[key]["tangential_max_N"]
            out[f"{tag}_{key}_n_max"] = fs[key]["normal_max_N"]
        if fs["impacts"]:
            out[f"{tag}_body_muN_impact"] = fs["impacts"][0]["body_friction_mu_N"]
    q, t = local(tr, "SF2a")
    if len(q):
        out["SF2a_rel_orient_max_deg"] = float(np.degrees(np.max(np.abs(q["phi_e"] - q["theta"]))))
        omega = next(p["omega"] for p in tr.scenario["phases"] if p["kind"] == "SF2a")
        out["SF2a_rel_rate_max"] = float(np.max(np.abs(q["dphi_e"] - omega)))
        out["SF2a_fn_last_sign_change"] = last_sign_change(t, q["F_toe_n"])
        out["SF2a_fn_min"], out["SF2a_fn_max"] = float(np.min(q["F_toe_n"])), float(np.max(q["F_toe_n"]))
        out["SF2a_ft_min"], out["SF2a_ft_max_signed"] = float(np.min(q["F_toe_t"])), float(np.max(q["F_toe_t"]))
    q, t = local(tr, "SF2b")
    if len(q):
        out["SF2b_vy_drop_t"], out["SF2b_vy_drop"] = largest_drop(t, q["V5y"])
        rel = next((e for e in tr.events if e.get("kind") == "release" and e.get("phase") == "SF2b"), None)
        out["SF2b_release_t"] = None if rel is None else float(rel["t"] - q.t[0])
        out["SF2b_ft_max_t"] = float(t[int(np.argmax(np.abs(q["F_toe_t"])))])
        out["SF2b_fn_max_t"] = float(t[int(np.argmax(np.abs(q["F_toe_n"])))])
    return out


def comparison(ms: dict, info: dict) -> list[dict]:
    rows = []
    m, lg = ms["medium"], ms["large"]
    T = THESIS
    f1_note = ("Default readings (docs/model.md, Readings: the finger toward the pivot, hock and knee resting at "
               "(3-22)'s equilibria); studies/contact_cases.py analyses this F-1 under the old readings in depth and "
               "studies/calibration.py fits its unknowns (finger profile lost, phi5 derived). ")
    if "F1_td_xc" in m:
        rows.append(row("f1_xc_td", "F-1: body centre Xc at touch-down", T["f1_xc_td"], m["F1_td_xc"], "m",
                        f1_note + f"Ours lands at t = {fmt(m['F1_td_t'])} s; how close the unknowns can bring it: "
                        "studies/calibration.py.", "§4.4"))
        vx, vy = m["F1_td_v_after"]
        rows.append(row("f1_vx_post", "F-1: centre velocity after impact, Vx", T["f1_vx_post"], vx, "m/s",
                        f1_note + f"Ours after the plastic impact: ({fmt(vx)}, {fmt(vy)}) m/s.", "§4.4"))
        rows.append(row("f1_vy_post", "F-1: centre velocity after impact, Vy", T["f1_vy_post"], vy, "m/s",
                        f1_note + "See Vx.", "§4.4"))
        rows.append(row("f1_ft_impact", "F-1: peak tangential shackle force at impact (toe impulse / 6.8 ms)",
                        T["f1_ft_impact"], abs(m["F1_td_ft_avg"]), "N",
                        f1_note + f"The smooth toe force peaks at {fmt(m['F1_ft_max'])} N; the body-surface "
                        f"impulse takes the landing ({fmt(m['F1_td_body_n_avg'])} N on the body over 6.8 ms), "
                        "the sprung leg passes little of it to the toe.", "§4.4, Fig 4-5"))
    if "F1_body_muN_impact" in m:
        rows.append(row("f1_ft_impact_body", "F-1: body friction mu N at the impact (impulse / 6.8 ms x mu)",
                        T["f1_ft_impact"], m["F1_body_muN_impact"], "N",
                        "Like with like: the thesis's 50 N fits the body-surface friction F_T = mu N at the impact "
                        "(mu = 0.3 assumed), not the toe.", "§4.4, Fig 4-5"))
        rows.append(row("f1_ft_fc1", "F-1: peak tangential Fc1 = F_toe - F_body (Table 3-4's constraint force)",
                        T["f1_ft_impact"], m["F1_Fc1_t_max"], "N",
                        f"The thesis's Table 3-4 Fc1 is the toe force less the leg's force on the body; the physical "
                        f"toe force peaks at {fmt(m['F1_toe_t_max'])} N tangential.", "§4.4, Table 3-4"))
    rows.append(row("sf2a_max_orient", "SF-2a: maximum body orientation, beta_e in the global plan frame",
                    T["sf2a_max_orient"], m["SF2a_orient_max_deg"], "deg",
                    f"Reading: beta_e includes the pallet's turn (0 -> 45 deg). Relative to the pallet the body "
                    f"swings at most {fmt(m['SF2a_rel_orient_max_deg'])} deg. The swing comes from Table 4-2's "
                    "initial V5 = (0, 1) m/s (dbeta1 = 1.0 rad/s, three_functions_table4-2.toml) and the soft "
                    "toe and hip springs (k1 = 1, k4 = 0.1 N m/rad)"
                    + ("; within 10 % of the thesis." if abs(m["SF2a_orient_max_deg"] / T["sf2a_max_orient"] - 1) < 0.1
                       else "."), "§4.4, Fig 4-8"))
    rows.append(row("sf2a_max_rate", "SF-2a: maximum angular rate of the body, |beta_e'|", T["sf2a_max_rate"],
                    m["SF2a_rate_max"], "rad/s",
                    f"Reading: absolute rate in plan (pallet 4.51 rad/s + swing). Relative to the pallet "
                    f"{fmt(m['SF2a_rel_rate_max'])} rad/s. Ours is "
                    f"{'lower' if m['SF2a_rate_max'] < T['sf2a_max_rate'] else 'higher'}: the thesis's SF-2a start "
                    "(L_t, L_b, rates) is only partly given (Table 4-2: J1, J5, V1, V5), so the swing amplitude "
                    "is an interpretation.", "§4.4, Fig 4-8"))
    sc = {n: ms[n].get("SF2a_fn_last_sign_change") for n in SIZES}
    if sc["medium"] is not None:
        rows.append(row("sf2a_fn_sign", "SF-2a: the normal shackle force changes direction after t (from SF-2a's "
                        "start)", T["sf2a_fn_sign"], sc["medium"], "s",
                        f"Last sign change of F_n in SF-2a, medium bird; small {fmt(sc['small'])}, large "
                        f"{fmt(sc['large'])} s.", "§4.5.2, Fig 4-20(b)"))
    else:
        rows.append(row("sf2a_fn_sign", "SF-2a: smallest normal shackle force on the toe, medium bird (the thesis: "
                        "F_n < 0 most of the time, changing direction after t = 0.13 s)", None, m["SF2a_fn_min"], "N",
                        f"Ours does not change sign in SF-2a for the medium bird (F_n from {fmt(m['SF2a_fn_min'])} to "
                        f"{fmt(m['SF2a_fn_max'])} N; tangential {fmt(m['SF2a_ft_min'])} to "
                        f"{fmt(m['SF2a_ft_max_signed'])} N); last sign change for the small bird "
                        f"{fmt(sc['small'])} s, the large {fmt(sc['large'])} s (from SF-2a's start). The thesis "
                        "states no sign convention for its normal force, and its SF-2a start is an interpretation "
                        "here, so its 0.13 s is not comparable.", "§4.5.2, Fig 4-20(b)"))
    rel = m.get("SF2b_release_t")
    rows.append(row("sf2b_vy_drop", "SF-2b: time of the largest drop of |V5y| (from SF-2b's start)",
                    T["sf2b_vy_drop"], m["SF2b_vy_drop_t"], "s",
                    f"Reading: 'the Y-velocity reduces ... the bird suddenly decelerates' as the largest drop of "
                    f"the Y speed. Ours ({fmt(m['SF2b_vy_drop'])} m/s) is the touch-down impact at "
                    f"{fmt(m.get('SF2b_td_t'))} s"
                    + (f"; the body leaves the surface again at {fmt(rel)} s, inside the thesis's window, without a "
                       "drop" if rel is not None else "")
                    + ". bxopt has no joint range-of-motion limits, to which the thesis attributes the drop "
                    "('the foot and leg move to their limits at t = 0.1 s'): a modelling difference.",
                    "§4.4, Fig 4-14"))
    if "SF2b_win_toe_n_max" in m:
        w = f"{SF2B_WINDOW[0]:g}-{SF2B_WINDOW[1]:g} s"
        for comp, cname in (("n", "normal"), ("t", "tangential")):
            others = (f"Fc1 {fmt(m[f'SF2b_win_Fc1_{comp}_max'])} N, the body's "
                      f"{'N' if comp == 'n' else 'friction'} {fmt(m[f'SF2b_win_body_{comp}_max'])} N")
            rows.append(row(f"sf2b_f{comp}_win", f"SF-2b: peak {cname} shackle force on the toe in {w}",
                            T["sf2b_force"], m[f"SF2b_win_toe_{comp}_max"], "N",
                            f"The thesis's window (the legs at their limits, Fig 4-15), not t = 0; in the same "
                            f"window {others}.", "§4.4, Fig 4-15"))
    rows.append(row("sf2b_fn_peak", "SF-2b: peak normal shackle force on the toe (smooth)", T["sf2b_force"],
                    m["SF2b_fn_max"], "N",
                    f"Ours peaks at t = {fmt(m['SF2b_fn_max_t'])} s from SF-2b's start; at the touch-down "
                    f"the toe impulse averages {fmt(abs(m.get('SF2b_td_fn_avg', float('nan'))))} N normal over "
                    "6.8 ms. The thesis ties its 30 N to the deceleration at the legs' limits, which bxopt lacks.",
                    "§4.4, Fig 4-15"))
    rows.append(row("sf2b_ft_peak", "SF-2b: peak tangential shackle force on the toe (smooth)", T["sf2b_force"],
                    m["SF2b_ft_max"], "N",
                    f"At t = {fmt(m['SF2b_ft_max_t'])} s from SF-2b's start; touch-down impulse average "
                    f"{fmt(abs(m.get('SF2b_td_ft_avg', float('nan'))))} N. Same reasons as the normal force"
                    + ("; the order of magnitude agrees." if 1 / 3 < m["SF2b_ft_max"] / T["sf2b_force"] < 3 else "."),
                    "§4.4, Fig 4-15"))
    large_note = ("Large bird (Table 4-1), the Table 4-2 chain. "
                  + ("Its run needed the fallback tolerances (see notes). " if info["large"]["fallback"] else ""))
    rows.append(row("f1_large_fn", "F-1, large bird: maximum normal shackle force (smooth)", T["f1_large_fn"],
                    lg["F1_fn_max"], "N",
                    large_note + f"The toe impulse at the touch-down averages {fmt(abs(lg.get('F1_td_fn_avg', 0.0)))}"
                    f" N normal and {fmt(abs(lg.get('F1_td_ft_avg', 0.0)))} N tangential over 6.8 ms; the thesis's "
                    f"values are {fmt(T['f1_large_fn'] / lg['F1_fn_max'], 2)}x and "
                    f"{fmt(T['f1_large_ft'] / lg['F1_ft_max'], 2)}x ours, as F-1's 50 N is for the medium bird (see "
                    "contact_cases): the impact force on the toe is where the models differ.", "§4.5.2, Fig 4-20(a)"))
    rows.append(row("f1_large_ft", "F-1, large bird: maximum tangential shackle force (smooth)", T["f1_large_ft"],
                    lg["F1_ft_max"], "N",
                    large_note + f"Per bird (small, medium, large): tangential {fmt(ms['small']['F1_ft_max'])}, "
                    f"{fmt(m['F1_ft_max'])}, {fmt(lg['F1_ft_max'])} N (normal: "
                    f"{fmt(ms['small']['F1_fn_max'])}, {fmt(m['F1_fn_max'])}, {fmt(lg['F1_fn_max'])} N).",
                    "§4.5.2, Fig 4-20(a)"))
    if "F1_td_fn_avg" in lg:
        rows.append(row("f1_large_fn_impact", "F-1, large bird: normal toe force at the impact (impulse / 6.8 ms)",
                        T["f1_large_fn"], abs(lg["F1_td_fn_avg"]), "N",
                        "Second reading of the 60 N: the touch-down's toe impulse averaged over the thesis's "
                        "impact duration.", "§4.5.2"))
        rows.append(row("f1_large_ft_impact", "F-1, large bird: tangential toe force at the impact (impulse / 6.8 ms)",
                        T["f1_large_ft"], abs(lg["F1_td_ft_avg"]), "N",
                        "Second reading of the 30 N (see the normal force).", "§4.5.2"))
    return rows


def _write_sizes_csv(ms: dict, path: Path) -> None:
    keys = sorted({k for m in ms.values() for k in m if not isinstance(m[k], list)})
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["quantity", *ms])
        for k in keys:
            w.writerow([k, *(fmt(ms[n].get(k), 6) for n in ms)])


# --------------------------------------------------------------------------- main


def main(out: str | Path = "results/thesis_ch4", quick: bool = False) -> Path:
    """Run the chain for the three birds; write runs, figures, sizes.csv and comparison.json."""
    import matplotlib

    matplotlib.use("Agg")
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scen = prepare(0.005 if quick else None)
    runs, info, log = run_cases(scen, out)
    med = runs["medium"]
    figs = []
    if not quick:
        bird = scen["medium"].bird
        figs += write_figures(med, bird, out / "medium")
        for ph in PHASES:
            figs += write_figures(med.select(ph), bird, out / "medium", prefix=f"{ph}_")
    figs += [figure_trajectory(runs, out / "fig4-18_trajectory.png"),
             figure_velocity(runs, out / "fig4-19_velocity.png"),
             figure_shackle_force(runs, out / "fig4-20_shackle_force.png"),
             figure_body_contact(med, out / "fig4-5b_body_contact.png")]
    ms = {name: measures(tr) for name, tr in runs.items()}
    _write_sizes_csv(ms, out / "sizes.csv")
    rows = comparison(ms, info)
    # the old readings (30 deg finger, rest at the start, 1 ms dwell) beside the new defaults
    old = {name: old_readings(sc) for name, sc in scen.items()}
    log_old: list[str] = []
    runs_old = {name: run_logged(sc, name + " (old readings)", log_old)[0] for name, sc in old.items()}
    ms_old = {name: measures(tr) for name, tr in runs_old.items()}
    rows = with_old(rows, comparison(ms_old, {n: {"fallback": None} for n in old}),
                    "finger 30 deg as printed, rest at the F-1 start, 1 ms dwell")
    headline = ["medium/snapshots.png", "medium/motion3d.png", "medium/centre.png", "medium/F1_shackle_forces.png",
                "medium/SF2a_centre.png", "medium/SF2b_shackle_forces.png", "fig4-5b_body_contact.png",
                "fig4-18_trajectory.png", "fig4-19_velocity.png", "fig4-20_shackle_force.png"]
    names = {str(p.relative_to(out)) for p in figs}
    notes = [f"{k}: {v['status']}" for k, v in info.items()] + log + log_old
    for name in ("small", "large"):
        sb = scen[name].phases
        notes.append(f"{name}: SF-2a L_t = {sb[1].pallet.L_t * 1e3:.1f} mm, L_b = {sb[1].pallet.L_b * 1e3:.1f} mm, "
                     f"dbeta1 = {sb[1].initial.dphi[0]:.3f} rad/s; SF-2b phi1 = "
                     f"{math.degrees(sb[2].initial.phi[0]):.2f} deg (Table 4-2: 88.8)")
    write_comparison(out, "thesis_ch4", "python -m studies.thesis_ch4", rows, [h for h in headline if h in names],
                     notes, time.perf_counter() - t_start, {"measures": ms, "quick": quick})
    print(f"thesis_ch4: wrote {out} in {time.perf_counter() - t_start:.1f} s")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/thesis_ch4")
    ap.add_argument("--quick", action="store_true", help="coarse output grid, no per-phase standard figures")
    a = ap.parse_args()
    main(a.out, a.quick)
