"""Thesis §3.5: the verification cases of Table 3-5 (Figs 3-4, 3-5) and the convergence check (Fig 3-3).

Cases (scenario files in ``studies/scenarios/``):

* ``sf2a``: SF-2a of Table 3-5 as printed (``sf2a_table3-5.toml``): omega_y = 4.514 rad/s,
  theta_y 0 -> 30 deg in 0.116 s, D cos(theta_p) = 0.281 m, R = 0.152 m, L_b = 0.0215 m,
  gravity off, zero joint rates;
* ``sf2a_rest``: the same with the body at rest at the start (V5 = 0, beta_e' = 0, the rates
  solved on bxopt's initial-state map): the table's "V5x = V5z = 0" row read for SF-2a (its
  column heads carry the XZ plane's labels, erratum 3);
* ``sf2b``: SF-2b of Table 3-5 with the printed slope, 30 deg (``sf2b_table3-5_slope30.toml``),
  rigid contact; ``sf2b_rest`` (body at rest at the start) and ``sf2b_32deg`` (Fig 3-4's
  caption: 32 -> 90 deg, phi5 = 38.99 deg so phi_e starts at 0) as explanations of the touch-down
  time (studies/contact_cases.py analyses these cases in depth).

Convergence (Fig 3-3): the final SF-2a body orientation beta_e(t_max) against the step h of
the thesis's fixed-step Butcher RK5 (3-21) (``studies.bench.peers.reference.rk5_thesis``) applied to the
DAE's state-space form x' = [v, qdd(x)], qdd from the exact KKT solve ``model.z_init`` at every
stage as the thesis solves (3-7), and against IDAS's reltol, each as |relative difference| to
a tight IDAS reference, with the cost (right-hand-side evaluations; wall times are printed only).

``prepare(output_dt)`` returns the scenarios; ``main(out, quick)`` writes
``results/thesis_ch3/``: per case ``<case>/trajectory.csv``, ``summary.json`` (and the standard
figures for ``sf2a``, ``sf2b``), ``fig3-3_convergence.png``, ``fig3-4_sf2b.png``,
``fig3-5_sf2a.png``, ``convergence.csv`` and ``comparison.json``.

Command: ``python -m studies.thesis_ch3`` (or ``python -m studies --only thesis_ch3``).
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
from bxopt.backends.idas import integrate
from bxopt.plotting import plot_centre, plot_snapshots, write_figures
from bxopt.readings import old_readings
from studies.bench.peers.reference import rk5_thesis

from .thesis_common import (
    fmt,
    model_and_params,
    row,
    run_cases,
    savefig,
    solve_rates,
    with_output_dt,
    write_comparison,
)

HERE = Path(__file__).resolve().parent
FILES = {"sf2a": HERE / "scenarios" / "sf2a_table3-5.toml",
         "sf2b": HERE / "scenarios" / "sf2b_table3-5_slope30.toml",
         "sf2b_printed": HERE / "scenarios" / "sf2b_contact_table3-5_printed.toml",
         "sf2b_consistent": HERE / "scenarios" / "sf2b_contact_table3-5.toml"}
#: RK5 steps of the convergence check, ms (the thesis: 0.01 ms to 10 ms; it uses 0.4 ms).
H_MS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.4, 0.5, 1.0, 2.0, 5.0, 10.0)
H_MS_QUICK = (0.4, 2.0, 10.0)
#: IDAS relative tolerances of the check (abstol = reltol x ABS_RATIO, the scenarios' ratio).
TOLS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12)
TOLS_QUICK = (1e-6, 1e-9)
ABS_RATIO = 1e-2
#: Reference: RK5 at this step, ms (not one of the sweep's), checked against IDAS at REF_TOL.
REF_H_MS = 0.025
REF_H_MS_QUICK = 0.2
REF_TOL = 1e-13
REF_TOL_QUICK = 1e-11
#: The thesis's threshold and step (§3.5): "< 1e-4 when h < 1 ms"; h = 0.4 ms chosen.
THESIS_BOUND, THESIS_H_MAX_MS, THESIS_H_MS = 1e-4, 1.0, 0.4
#: Index of beta_e in the plan model's q (bxopt.model.plan_view: [J1x, J1z, J5x, J5z, beta1, beta_e, beta4]).
IDX_BE = 5
#: Times at which §3.5 quotes the SF-2a body centre's Z (for its FEA error maxima), s; the values.
ZC_TIMES = ((0.03, 0.004), (0.11, 0.063))
#: §3.5: the SF-2b body touches the shackle at about 0.01 s and slides until vertical (90 deg) at 0.116 s.
THESIS_TD_SF2B, THESIS_END_SLOPE = 0.01, 90.0
DEG = math.pi / 180


# --------------------------------------------------------------------------- scenarios


def _with_rates(s: Scenario, dphi) -> Scenario:
    ph = s.phases[0]
    return replace(s, phases=(replace(ph, initial=replace(ph.initial, dphi=tuple(dphi))),))


def rest_rates(s: Scenario) -> tuple:
    """Joint rates putting the body at rest at t = 0 (V5 = 0 and phi_e' = 0 / beta_e' = 0)."""
    if s.phases[0].kind == "SF2a":          # q = [J1x, J1z, J5x, J5z, beta1, beta_e, beta4]
        return solve_rates(s, 0, {2: 0.0, 3: 0.0, 5: 0.0}, (0, 3))
    return solve_rates(s, 0, {2: 0.0, 3: 0.0, 7: 0.0}, (0, 1, 2, 3))   # q[7] = phi_e


def prepare(output_dt: float | None = None) -> dict[str, Scenario]:
    """The study's scenarios (see the module docstring), optionally on another output grid."""
    a = with_output_dt(load_scenario(FILES["sf2a"]), output_dt)
    b = with_output_dt(load_scenario(FILES["sf2b"]), output_dt)
    b32 = replace(b, bird=replace(b.bird, phi5=38.99 * DEG), shackle=replace(b.shackle, theta=32.0 * DEG),
                  title="SF-2b verification case (Table 3-5), 32 -> 90 deg as Fig 3-4's caption")
    return {
        "sf2a": a,
        "sf2a_rest": replace(_with_rates(a, rest_rates(a)),
                             title="SF-2a verification case (Table 3-5), body at rest at the start"),
        "sf2b": b,
        "sf2b_rest": replace(_with_rates(b, rest_rates(b)),
                             title="SF-2b verification case (Table 3-5), body at rest at the start"),
        "sf2b_32deg": b32,
        # the default reading of Table 3-5's start (printed velocities, Baumgarte off) and the
        # old one (the consistent start under the readings before issue 12) beside it
        "sf2b_printed": with_output_dt(load_scenario(FILES["sf2b_printed"]), output_dt),
        "sf2b_consistent_old": with_output_dt(old_readings(load_scenario(FILES["sf2b_consistent"])), output_dt),
    }


# --------------------------------------------------------------------------- convergence


def convergence(s: Scenario, h_ms=H_MS, tols=TOLS, ref_h_ms=REF_H_MS, ref_tol=REF_TOL) -> dict:
    """Final beta_e of the SF-2a scenario ``s`` by RK5 at each h and by IDAS at each reltol.

    The reference is RK5 at ``ref_h_ms`` (converged to round-off: the successive differences
    of the finest steps are ~1e-13), cross-checked by IDAS at ``ref_tol``.
    Returns {"ref": beta_ref (rad), "ref_h_ms", "ref_idas", "ref_tol", "rk5": [...], "idas": [...]},
    each entry with
    the final beta_e (rad), |relative difference| to the reference, the successive relative
    difference |b(h) - b(h_smaller)| / |b(h)| (the thesis's wording: "with respect to the
    solution evaluated at the current time step"), RHS evaluations (wall times printed) and, for
    RK5, the final constraint residual max|C| (m or rad).
    """
    m, p = model_and_params(s)
    ph = s.phases[0]
    T = ph.duration
    x0 = np.asarray(m.init(ph.initial.phi, ph.initial.dphi, p)).ravel()
    nq = m.nq
    z_of = m.z_init
    count = [0]

    def f(t: float, x: np.ndarray) -> np.ndarray:
        count[0] += 1
        z = np.asarray(z_of(x, p, t / T)).ravel()
        return np.concatenate([x[nq:], z[:nq]])

    ref_idas = float(integrate(m, p, x0, np.array([0.0, 1.0]), ref_tol, ref_tol * ABS_RATIO,
                               10 ** 6)["x"][-1, IDX_BE])
    ref = float(rk5_thesis(f, 0.0, x0, T, ref_h_ms * 1e-3)[1][-1, IDX_BE])
    rk = []
    for h in sorted(h_ms):
        count[0] = 0
        t0 = time.perf_counter()
        _, Y = rk5_thesis(f, 0.0, x0, T, h * 1e-3)
        wall = time.perf_counter() - t0
        C = np.asarray(m.resid(Y[-1], p, 1.0)[0]).ravel()
        rk.append({"h_ms": h, "beta_e": float(Y[-1, IDX_BE]), "wall_s": wall, "rhs_evals": count[0],
                   "steps": len(Y) - 1, "C_max": float(np.max(np.abs(C)))})
    idas = []
    for tol in sorted(tols, reverse=True):
        integrate(m, p, x0, np.array([0.0, 1.0]), tol, tol * ABS_RATIO, 10 ** 6)      # build + warm up
        r = integrate(m, p, x0, np.array([0.0, 1.0]), tol, tol * ABS_RATIO, 10 ** 6)
        st = r["stats"]
        idas.append({"reltol": tol, "abstol": tol * ABS_RATIO, "beta_e": float(r["x"][-1, IDX_BE]),
                     "wall_s": st["wall_s"], "rhs_evals": st["nfevals"], "steps": st["nsteps"]})
    for lst in (rk, idas):
        for j, e in enumerate(lst):
            e["rel_diff"] = abs(e["beta_e"] - ref) / abs(ref)
            e["rel_diff_successive"] = (abs(e["beta_e"] - lst[j - 1]["beta_e"]) / abs(e["beta_e"])
                                        if j else float("nan"))
    # wall times go to the console only: the committed results are deterministic
    for name, lst, key in (("RK5 h [ms]", rk, "h_ms"), ("IDAS reltol", idas, "reltol")):
        print("convergence: " + name + " / wall [s]: "
              + ", ".join(f"{e[key]:g}: {e.pop('wall_s'):.3g}" for e in lst))
    return {"ref": ref, "ref_h_ms": ref_h_ms, "ref_idas": ref_idas, "ref_tol": ref_tol, "rk5": rk, "idas": idas}


def _write_convergence_csv(conv: dict, path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "h [ms] / reltol [-]", "final beta_e [rad]", "|rel diff| to reference [-]",
                    "|rel diff| to next finer [-]", "RHS evaluations", "steps", "final max|C|"])
        for e in conv["rk5"]:
            w.writerow(["RK5 (3-21)", e["h_ms"], f"{e['beta_e']:.15g}", f"{e['rel_diff']:.3e}",
                        f"{e['rel_diff_successive']:.3e}", e["rhs_evals"], e["steps"], f"{e['C_max']:.2e}"])
        for e in conv["idas"]:
            w.writerow(["IDAS", e["reltol"], f"{e['beta_e']:.15g}", f"{e['rel_diff']:.3e}",
                        f"{e['rel_diff_successive']:.3e}", e["rhs_evals"], e["steps"], ""])
        w.writerow(["reference RK5", conv["ref_h_ms"], f"{conv['ref']:.15g}", "", "", "", "", ""])
        w.writerow(["check IDAS", conv["ref_tol"], f"{conv['ref_idas']:.15g}",
                    f"{abs(conv['ref_idas'] - conv['ref']) / abs(conv['ref']):.3e}", "", "", "", ""])


def _floor(y: np.ndarray, lo: float = 1e-17) -> np.ndarray:
    return np.maximum(np.asarray(y, float), lo)


def figure_convergence(conv: dict, conv_rigid: dict | None, path: Path) -> Path:
    """Fig 3-3 like: |relative difference| of the final orientation vs h (RK5, bottom axis) and
    vs reltol (IDAS, top axis) on one log-log axes; then accuracy against cost."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 5.0), layout="constrained")
    ax, axc = fig.subplots(1, 2, width_ratios=(1.25, 1.0))
    rk, ida = conv["rk5"], conv["idas"]
    h = np.array([e["h_ms"] for e in rk])
    tol = np.array([e["reltol"] for e in ida])
    c_rk, c_id = "tab:blue", "tab:orange"
    ax.loglog(h, _floor([e["rel_diff"] for e in rk]), "o-", color=c_rk, linewidth=1.8,
              label="RK5 (3-21), fixed step $h$ (bottom axis)")
    ax.loglog(h, _floor([e["rel_diff_successive"] for e in rk]), "o", color=c_rk, markerfacecolor="white",
              linestyle=":", linewidth=1.0, label="RK5, difference to the next finer $h$")
    if conv_rigid:
        ax.loglog([e["h_ms"] for e in conv_rigid["rk5"]], _floor([e["rel_diff"] for e in conv_rigid["rk5"]]),
                  "x", color="0.4", markersize=7, label="RK5, the printed zero-rate case (rigid turn)")
    ax.axhline(THESIS_BOUND, color="tab:red", linewidth=1.0, linestyle="--")
    ax.axvline(THESIS_H_MAX_MS, color="tab:red", linewidth=1.0, linestyle="--")
    lo_y = 1e-16
    ax.fill_between([h.min() / 1.5, THESIS_H_MAX_MS], lo_y, THESIS_BOUND, color="tab:red", alpha=0.07,
                    label="thesis: $< 10^{-4}$ for $h < 1$ ms")
    ax.axvline(THESIS_H_MS, color="0.4", linewidth=0.8, linestyle="-.", label="thesis's step $h$ = 0.4 ms")
    ax.set_xlim(h.min() / 1.5, h.max() * 1.5)
    ax.set_xlabel("RK5 step $h$ [ms]")
    ax.set_ylabel(r"|relative difference| of final $\beta_e$ [-]")
    ax.grid(True, which="both", color="0.9", linewidth=0.6)
    top = ax.twiny()
    top.set_xscale("log")
    top.loglog(tol, _floor([e["rel_diff"] for e in ida]), "s-", color=c_id, linewidth=1.8,
               label="IDAS, reltol (top axis)")
    top.set_xlim(tol.min() / 3, tol.max() * 3)
    top.set_xlabel("IDAS reltol [-] (abstol = reltol x 0.01)", color=c_id)
    top.tick_params(axis="x", colors=c_id)
    ax.set_ylim(lo_y / 3, 1.0)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = top.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize="small", loc="upper left", framealpha=0.9)
    ax.set_title(f"SF-2a (Table 3-5, body at rest at start): final $\\beta_e$ vs step and tolerance\n"
                 f"reference RK5 h = {conv['ref_h_ms']:g} ms: $\\beta_e$ = {math.degrees(conv['ref']):.6f} deg "
                 f"(IDAS {conv['ref_tol']:g}: rel. diff. "
                 f"{abs(conv['ref_idas'] - conv['ref']) / abs(conv['ref']):.1e})", fontsize="medium")
    for a, key, xl in ((axc, "rhs_evals", "right-hand-side evaluations"),):
        a.loglog([e[key] for e in rk], _floor([e["rel_diff"] for e in rk]), "o-", color=c_rk, label="RK5 (3-21)")
        for e in rk:
            if e["h_ms"] in (0.01, 0.4, 1.0, 10.0):
                a.annotate(f"h={e['h_ms']:g} ms", (e[key], max(e["rel_diff"], lo_y)), xytext=(4, 4),
                           textcoords="offset points", fontsize="x-small", color=c_rk)
        a.loglog([e[key] for e in ida], _floor([e["rel_diff"] for e in ida]), "s-", color=c_id, label="IDAS")
        for e in ida:
            if e["reltol"] in (1e-4, 1e-8, 1e-12):
                a.annotate(f"reltol {e['reltol']:g}", (e[key], max(e["rel_diff"], lo_y)), xytext=(-6, -2),
                           textcoords="offset points", fontsize="x-small", color=c_id, ha="right", va="top")
        a.axhline(THESIS_BOUND, color="tab:red", linewidth=1.0, linestyle="--")
        a.set_ylim(lo_y / 3, 1.0)
        a.set_xlabel(xl)
        a.grid(True, which="both", color="0.9", linewidth=0.6)
        a.legend(fontsize="small", loc="lower left")
    axc.set_ylabel(r"|relative difference| [-]")
    axc.set_title("accuracy against right-hand-side evaluations\n(RK5: 6 KKT solves a step; IDAS: residuals)",
                  fontsize="medium")
    return savefig(fig, path)


# --------------------------------------------------------------------------- figures 3-4, 3-5


def figure_case(runs: list[tuple[str, object, object]], path: Path, title: str) -> Path:
    """One row per run: snapshots, centre path, orientation (thesis Figs 3-4, 3-5 (a)-(c))."""
    from matplotlib.figure import Figure

    n = len(runs)
    fig = Figure(figsize=(17.0, 5.6 * n), layout="constrained")
    axs = fig.subplots(n, 3, squeeze=False, width_ratios=(1.35, 1.0, 1.0))
    for k, (label, tr, bird) in enumerate(runs):
        plot_snapshots(axs[k, 0], tr, bird, n=7)
        axs[k, 0].set_title(f"{label}: " + axs[k, 0].get_title(), fontsize="medium")
        plot_centre(axs[k, 1], axs[k, 2], tr)
        axs[k, 1].set_title(f"{label}: body centre", fontsize="medium")
        axs[k, 2].set_title(f"{label}: body orientation", fontsize="medium")
        for e in tr.events:
            if e.get("kind") == "touchdown":
                axs[k, 2].axvline(e["t"], color="tab:red", linewidth=0.9, linestyle=":")
                axs[k, 2].annotate(f"touch-down {e['t']:.3f} s", (e["t"], 0.03), xycoords=("data", "axes fraction"),
                                   xytext=(3, 0), textcoords="offset points", fontsize="small", color="tab:red")
    fig.suptitle(title)
    return savefig(fig, path)


# --------------------------------------------------------------------------- comparison


def _at(tr, name: str, t: float) -> float:
    return float(np.interp(t, tr.t, tr[name]))


def _touchdown(tr) -> float | None:
    e = next((e for e in tr.events if e.get("kind") == "touchdown"), None)
    return None if e is None else float(e["t"] - tr.t[0])


def comparison(tr: dict, scen: dict, conv: dict, conv_rigid: dict) -> list[dict]:
    rows = []
    sa = scen["sf2a"]
    v1 = sa.phases[0].omega * (sa.shackle.R + sa.shackle.D * math.cos(sa.shackle.theta))
    rk = conv["rk5"]
    below = [e for e in rk if e["h_ms"] < THESIS_H_MAX_MS]
    worst = max(below, key=lambda e: e["rel_diff"]) if below else max(rk, key=lambda e: e["rel_diff"])
    at = {e["h_ms"]: e for e in rk}
    e1, e04 = at.get(1.0), at.get(THESIS_H_MS)
    finest = rk[0]
    ida = {e["reltol"]: e for e in conv["idas"]}
    first_over = next((e for e in rk if e["rel_diff"] > THESIS_BOUND), None)
    rig = max(e["rel_diff"] for e in conv_rigid["rk5"])
    rows.append(row(
        "conv_h_lt_1ms", "convergence: largest |relative difference| of the final SF-2a orientation, RK5 with "
        f"h < 1 ms (vs RK5 at h = {conv['ref_h_ms']:g} ms)", THESIS_BOUND, worst["rel_diff"], "-",
        f"Agrees with the claim (an upper bound): the largest value for h < 1 ms is at h = {worst['h_ms']:g} ms; "
        + (f"at h = 1 ms it is {fmt(e1['rel_diff'])}; " if e1 else "")
        + (f"the first h above 1e-4 is {first_over['h_ms']:g} ms. " if first_over
           else "no h of the sweep exceeds 1e-4. ")
        + f"Our errors are far below the thesis's: RK5's fifth order shows as a slope of ~5 down to round-off "
        f"(finest h = {finest['h_ms']:g} ms: {fmt(finest['rel_diff'])}; IDAS at reltol {conv['ref_tol']:g} agrees "
        f"with the reference to {fmt(abs(conv['ref_idas'] - conv['ref']) / abs(conv['ref']))}); the thesis's curve "
        "(lost) reached 1e-4 near 1 ms, so its SF-2a was rougher or its error measure different. "
        "Case: the 'body at rest at the start' reading of Table 3-5 (the printed zero joint rates make SF-2a a "
        f"rigid turn with the pallet, whose RK5 error is at most {fmt(rig)} over the whole sweep, which tests "
        "nothing).",
        "§3.5, Fig 3-3", relation="<"))
    if e04:
        rows.append(row(
            "conv_h_04", "convergence: |relative difference| at the thesis's step h = 0.4 ms", None, e04["rel_diff"],
            "-", f"The thesis quotes no value at its chosen step; ours is {fmt(e04['rel_diff'])} with "
            f"{e04['rhs_evals']} KKT solves "
            f"(final constraint residual {fmt(e04['C_max'])}).", "§3.5"))
    succ = [e["rel_diff_successive"] for e in below if math.isfinite(e["rel_diff_successive"])]
    if succ:
        rows.append(row(
            "conv_succ", "convergence: largest |relative difference| to the next finer h, h < 1 ms (the thesis's "
            "wording, 'with respect to the solution at the current time step')", THESIS_BOUND, max(succ), "-",
            "The other reading of Fig 3-3's ordinate (successive steps instead of a fixed reference): same conclusion.",
            "§3.5, Fig 3-3", relation="<"))
    if 1e-8 in ida:
        e = ida[1e-8]
        rows.append(row(
            "conv_idas_1e-8", "convergence: IDAS at the scenarios' reltol 1e-8, |relative difference|", None,
            e["rel_diff"], "-",
            f"IDAS needs {e['rhs_evals']} residual evaluations ({e['steps']} steps); "
            + (f"RK5 at h = 0.4 ms needs {e04['rhs_evals']} KKT solves for "
               f"{fmt(e04['rel_diff'])}." if e04 else ""), "§3.4"))
    # ---- SF-2a positions quoted for the FEA error maxima
    a, ar = tr["sf2a"], tr["sf2a_rest"]
    for t_q, z_q in ZC_TIMES:
        rows.append(row(
            f"sf2a_zc_{t_q:g}", f"SF-2a: body centre Zc at t = {t_q:g} s (where §3.5 puts an FEA error maximum)",
            z_q, _at(a, "J5y", t_q), "m",
            f"Printed zero rates: the body turns rigidly with the pallet, Zc = {fmt(_at(a, 'J5y', t_q))} m; with the "
            f"body at rest at the start Zc = {fmt(_at(ar, 'J5y', t_q))} m. Neither reading reproduces both quoted "
            "positions, and Table 3-5's SF-2a initial velocities (V1 = 1.917, V5 = (0.32, 0.9711) m/s) fit neither "
            f"omega_y (R + D cos theta_p) = {fmt(v1)} m/s nor a straight chain at beta = 0 (which has V5x = 0): "
            "the thesis's SF-2a start is not recoverable.",
            "§3.5, Fig 3-7"))
    # ---- SF-2b
    b, br, b32 = tr["sf2b"], tr["sf2b_rest"], tr["sf2b_32deg"]
    td, tdr, td32 = _touchdown(b), _touchdown(br), _touchdown(b32)
    gap0 = float(b["gap"][0])
    rel0 = math.degrees(float(b["phi_e"][0] - b["theta"][0]))
    if td is not None:
        rows.append(row(
            "sf2b_td", "SF-2b verification: body touches the shackle (touch-down time)", THESIS_TD_SF2B, td, "s",
            f"Ours is {fmt(td / THESIS_TD_SF2B, 2)}x the thesis's. With the printed zero joint rates the bird turns "
            "with the pallet, so the body "
            f"starts {fmt(gap0 * 1e3)} mm above the surface and {fmt(-rel0)} deg from flat and only closes that "
            "under gravity and the leg springs. "
            + (f"Starting with the body at rest (Table 3-5's V5 = 0 read literally) it touches at "
               f"{fmt(tdr)} s, the thesis's order: the shackle, turning at 8.727 rad/s, sweeps into a body at rest. "
               if tdr is not None else "Starting with the body at rest it never touches. ")
            + (f"With Fig 3-4's 32 deg start: {fmt(td32)} s. " if td32 is not None else "")
            + "Interpretation of contradictory initial data (zero joint rates with V5 = 0), not a model difference; "
            "see studies/contact_cases.py for these cases in depth.", "§3.5"))
    tdp, tdo = _touchdown(tr["sf2b_printed"]), _touchdown(tr["sf2b_consistent_old"])
    if tdp is not None:
        drift = float(np.max(np.abs(tr["sf2b_printed"]["C_res"])))
        extra = {} if tdo is None else {"ours_old": tdo, "old_reading": "consistent start (joint rates 0), rest at "
                                                                       "the start"}
        rows.append(row(
            "sf2b_td_printed", "SF-2b verification: touch-down, Table 3-5's printed start (V5 = 0, Baumgarte off)",
            THESIS_TD_SF2B, tdp, "s",
            "The default reading of the start (docs/model.md, Readings): the velocities as printed, integrated as "
            "the thesis's integrator does (acceleration-level constraints only), from Fig 3-4's 32 deg. They break "
            f"the velocity constraints, which drift to {fmt(drift)} m by the end: what the thesis computed, not a "
            "physical start. " + (f"The consistent start touches down at {fmt(tdo)} s." if tdo is not None else ""),
            "§3.5, Table 3-5", **extra))
    rows.append(row(
        "sf2b_end_slope", "SF-2b verification: shackle slope at t_max = 0.116 s", THESIS_END_SLOPE,
        math.degrees(float(b["theta"][-1])), "deg",
        f"Erratum of the slope row: from 30 deg at 8.727 rad/s the shackle is vertical only after "
        f"{fmt(60 * DEG / 8.727)} s; t_max = 0.116 s is the time from 32 deg (Fig 3-4's caption), where ours ends "
        f"at {fmt(math.degrees(float(b32['theta'][-1])))} deg.", "§3.5, Table 3-5, Fig 3-4"))
    rows.append(row(
        "sf2b_slides", "SF-2b verification: body sliding on the shackle at the end (1 = in contact)", 1.0,
        float(b["contact"][-1]), "-",
        "Ours slides from its touch-down to the end, as the thesis describes." if b["contact"][-1] > 0.5 else
        "Ours has left the surface by the end (released).", "§3.5"))
    return rows


# --------------------------------------------------------------------------- main


def main(out: str | Path = "results/thesis_ch3", quick: bool = False) -> Path:
    """Run the cases and the convergence check; write results, figures and comparison.json."""
    import matplotlib

    matplotlib.use("Agg")
    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scen = prepare(0.004 if quick else None)
    tr, info, log = run_cases(scen, out)
    if not quick:
        for name in ("sf2a", "sf2b"):
            write_figures(tr[name], scen[name].bird, out / name)
    t0 = time.perf_counter()
    hs, tols, ref_h, ref = ((H_MS_QUICK, TOLS_QUICK, REF_H_MS_QUICK, REF_TOL_QUICK) if quick
                            else (H_MS, TOLS, REF_H_MS, REF_TOL))
    conv = convergence(scen["sf2a_rest"], hs, tols, ref_h, ref)
    conv_rigid = convergence(scen["sf2a"], (min(hs), max(hs)), (), ref_h, ref)
    print(f"convergence: {time.perf_counter() - t0:.1f} s")
    _write_convergence_csv(conv, out / "convergence.csv")
    figs = [figure_convergence(conv, conv_rigid, out / "fig3-3_convergence.png"),
            figure_case([("printed slope 30 deg", tr["sf2b"], scen["sf2b"].bird),
                         ("body at rest at the start", tr["sf2b_rest"], scen["sf2b_rest"].bird)],
                        out / "fig3-4_sf2b.png", "Fig 3-4 like: SF-2b verification case (Table 3-5), "
                        "omega_z = 8.727 rad/s, rigid contact"),
            figure_case([("zero joint rates (printed)", tr["sf2a"], scen["sf2a"].bird),
                         ("body at rest at the start", tr["sf2a_rest"], scen["sf2a_rest"].bird)],
                        out / "fig3-5_sf2a.png", "Fig 3-5 like: SF-2a verification case (Table 3-5), "
                        "omega_y = 4.514 rad/s, gravity off")]
    rows = comparison(tr, scen, conv, conv_rigid)
    notes = [f"{k}: {v['status']}" for k, v in info.items()] + log
    write_comparison(out, "thesis_ch3", "python -m studies.thesis_ch3", rows,
                     [str(p.relative_to(out)) for p in figs], notes, time.perf_counter() - t_start,
                     {"convergence": conv, "quick": quick})
    print(f"thesis_ch3: wrote {out} in {time.perf_counter() - t_start:.1f} s")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/thesis_ch3")
    ap.add_argument("--quick", action="store_true", help="coarse output grid and few sweep points")
    a = ap.parse_args()
    main(a.out, a.quick)
