"""Calibration: the unknowns the thesis does not give, fitted to the numbers it quotes (issue 12).

Unknowns: the friction coefficient mu, the finger pulse's shape (Fig 4-1 is lost: a half-sine
of the printed peak 25.35 N, its start and duration free), the reading of the joint law and
rest angles (discrete: every combination of ``bxopt.readings`` and the joint-law registry
that runs), and the sidewall positions of §4.6.2 (one offset for both walls).

Quoted numbers and the runs that answer them (each residual relative to the quoted value):

* F-1 (``f1_contact_table4-2.toml``, compiled engine): the body centre at touch-down
  Xc = 0.0478 m, its velocity after the impact (-0.17, -0.2) m/s, and the 50 N read like with
  like as the body's friction mu N at the impact (impulse / 6.8 ms x mu; ``bxopt.model.forces``).
* SF-2a with sidewalls (``sf2a_walls_table4-2.toml``): the first wall contact at 0.024 s and
  its force 30.1 N (impulse / 6.8 ms).
* SF-2b, Table 3-5 (``sf2b_contact_table3-5_printed.toml``, the printed start): touch-down at
  ~0.01 s. None of the unknowns acts before the touch-down (no finger in SF-2b, mu only in
  contact), so it is reported for each rest reading, not fitted.

Method (derivative-free, documented): the events (touch-down, impact) make the outputs
non-smooth in the unknowns (a small change can move the touch-down past a finger pulse's
end), so the F-1 least-squares problem sum r_j^2 is minimized by Nelder-Mead (our own, a
dozen lines of numpy; standard coefficients 1, 2, 0.5, 0.5) on the unknowns mapped to the
unit box, from three starts per discrete reading; the wall offset, one unknown, by a grid
and golden-section refinement. A run that fails (a solver failure, no touch-down) scores a
residual of 10 per quoted number.

``prepare()`` returns the base scenarios; ``main(out)`` writes ``<out>/calibration.json``,
``<out>/README.md`` (the fitted values, the residual per quoted number, the readings sweep
and what stays out of reach) and ``comparison.json`` rows. Command:
``python -m studies.calibration --out results/calibration`` (~30-60 s on two cores).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

import bxopt
from bxopt import Scenario, load_scenario
from bxopt.errors import InputError, SolverError
from bxopt.params import DEFAULT_REST
from bxopt.readings import finger_direction, rest_angles

from .thesis_common import fmt, row, write_comparison

HERE = Path(__file__).resolve().parent
F1_FILE = HERE / "scenarios" / "f1_contact_table4-2.toml"
WALLS_FILE = HERE / "scenarios" / "sf2a_walls_table4-2.toml"
T35_FILE = HERE / "scenarios" / "sf2b_contact_table3-5_printed.toml"
#: The thesis's quoted numbers (the notes' table): the only literals of the fit.
QUOTED = {"f1_xc_td": (0.0478, "m", "§4.4"), "f1_vx_post": (-0.17, "m/s", "§4.4"),
          "f1_vy_post": (-0.2, "m/s", "§4.4"), "f1_ft_impact": (50.0, "N", "§4.4"),
          "walls_t_first": (0.024, "s", "§4.6.2"), "walls_force": (30.1, "N", "§4.6.2"),
          "sf2b_td": (0.01, "s", "§3.5")}
F1_KEYS = ("f1_xc_td", "f1_vx_post", "f1_vy_post", "f1_ft_impact")
#: Box of the F-1 unknowns: mu, finger start (s), finger duration (s).
BOX = np.array([[0.0, 1.0], [0.0, 0.1], [0.02, 0.3]])
UNKNOWNS = ("mu", "finger.start", "finger.duration")
#: The discrete readings (joint law, rest reading); "thesis" is omitted: with the thesis's
#: angles it loads the toe with ~700 N in F-1 (docs/model.md, Readings).
READINGS = (("linear", "thesis-equilibria"), ("linear", "initial"), ("thesis-stiffness", "initial"),
            ("thesis-stiffness", "thesis-equilibria"))
FAIL = 10.0


def prepare() -> dict[str, Scenario]:
    """The base scenarios of the fit (F-1 on the compiled engine, SF-2a walls, Table 3-5)."""
    f1 = load_scenario(F1_FILE)
    walls = load_scenario(WALLS_FILE)
    fast = replace(f1.solver, formulation="compiled", reltol=1e-7, abstol=1e-9)
    return {"f1": replace(f1, solver=fast),
            "walls": replace(walls, solver=replace(walls.solver, formulation="compiled")),
            "t35": load_scenario(T35_FILE)}


# --------------------------------------------------------------------------- F-1


def f1_case(base: Scenario, law: str, rest: str, x: np.ndarray) -> Scenario:
    """F-1 under a joint law, a rest reading and the unknowns x = (mu, start, duration)."""
    ph = base.phases[0]
    mu, start, dur = (float(v) for v in x)
    ph = replace(ph, contact=replace(ph.contact, mu=mu),
                 finger=replace(ph.finger, start=start, duration=dur, direction=finger_direction("toward-pivot")))
    joints = replace(base.joints, law=law, rest=rest_angles(rest, ph.initial.phi, DEFAULT_REST), rest_reading=rest)
    return replace(base, joints=joints, phases=(ph,))


def f1_outputs(s: Scenario) -> dict | None:
    """The F-1 quoted quantities of a run, or None (failed, or no touch-down)."""
    try:
        tr = bxopt.simulate(s)
    except (SolverError, InputError):
        return None
    td = next((e for e in tr.events if e["kind"] == "touchdown"), None)
    if td is None:
        return None
    v = td["centre_velocity_after_m_per_s"]
    return {"f1_xc_td": td["centre_before_m"][0], "f1_vx_post": v[0], "f1_vy_post": v[1],
            "f1_ft_impact": s.phases[0].contact.mu * td["avg_force_normal_N"], "t_td": td["t"]}


def residuals(out: dict | None, keys) -> np.ndarray:
    """Relative residuals (ours - thesis) / |thesis| of the quoted numbers ``keys``."""
    if out is None:
        return np.full(len(keys), FAIL)
    return np.array([(out[k] - QUOTED[k][0]) / abs(QUOTED[k][0]) for k in keys])


def nelder_mead(f, x0: np.ndarray, step: float = 0.15, iters: int = 120, tol: float = 1e-6):
    """Minimize f on the unit box (points clipped into it) by Nelder-Mead; returns (x, f(x), evaluations)."""
    n = x0.size
    pts = [np.clip(x0, 0, 1)] + [np.clip(x0 + step * np.eye(n)[i], 0, 1) for i in range(n)]
    vals = [f(p) for p in pts]
    nev = len(pts)
    for _ in range(iters):
        order = np.argsort(vals)
        pts, vals = [pts[i] for i in order], [vals[i] for i in order]
        if vals[-1] - vals[0] < tol:
            break
        c = np.mean(pts[:-1], axis=0)
        xr = np.clip(c + (c - pts[-1]), 0, 1)
        fr = f(xr)
        nev += 1
        if fr < vals[0]:
            xe = np.clip(c + 2 * (c - pts[-1]), 0, 1)
            fe = f(xe)
            nev += 1
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = np.clip(c + 0.5 * (pts[-1] - c), 0, 1)
            fc = f(xc)
            nev += 1
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                pts = [pts[0]] + [pts[0] + 0.5 * (p - pts[0]) for p in pts[1:]]
                vals = [vals[0]] + [f(p) for p in pts[1:]]
                nev += n
    i = int(np.argmin(vals))
    return pts[i], vals[i], nev


def fit_f1(base: Scenario, readings=READINGS, starts: int = 3, iters: int = 120) -> list[dict]:
    """Per discrete reading: the printed-shape start (mu 0.3, 0-0.06 s) and the fit."""
    lo, hi = BOX[:, 0], BOX[:, 1]

    def to_x(u):
        return lo + u * (hi - lo)

    out = []
    for law, rest in readings:
        seen: list[dict] = []

        def obj(u, law=law, rest=rest, seen=seen):
            o = f1_outputs(f1_case(base, law, rest, to_x(u)))
            if o is not None:
                seen.append(o)
            r = residuals(o, F1_KEYS)
            return float(r @ r)

        x_ref = np.array([0.3, 0.0, 0.06])
        ref = f1_outputs(f1_case(base, law, rest, x_ref))
        best = None
        nev = 0
        for u0 in ((x_ref - lo) / (hi - lo), np.array([0.5, 0.2, 0.2]), np.array([0.8, 0.5, 0.6]))[:starts]:
            u, fu, k = nelder_mead(obj, u0, iters=iters)
            nev += k
            if best is None or fu < best[1]:
                best = (u, fu)
        x = to_x(best[0])
        fit = f1_outputs(f1_case(base, law, rest, x))
        out.append({"law": law, "rest": rest, "x": dict(zip(UNKNOWNS, x.tolist())), "cost": best[1],
                    "evaluations": nev, "fitted": fit, "reference": ref,
                    "residuals": dict(zip(F1_KEYS, residuals(fit, F1_KEYS).tolist())),
                    "reference_residuals": dict(zip(F1_KEYS, residuals(ref, F1_KEYS).tolist())),
                    "best_single": {k: min((abs(float(residuals(o, (k,))[0])) for o in seen), default=FAIL)
                                    for k in F1_KEYS},
                    "min_speed_near_pivot": min((math.hypot(o["f1_vx_post"], o["f1_vy_post"]) for o in seen
                                                 if o["f1_xc_td"] < 1.5 * QUOTED["f1_xc_td"][0]), default=None)})
    return out


# --------------------------------------------------------------------------- walls


def walls_outputs(base: Scenario, w: float) -> dict | None:
    ph = base.phases[0]
    s = replace(base, phases=(replace(ph, pallet=replace(ph.pallet, walls=(w, w))),))
    try:
        tr = bxopt.simulate(s)
    except (SolverError, InputError):
        return None
    e = next((e for e in tr.events if e["kind"] == "touchdown"), None)
    return None if e is None else {"walls_t_first": e["t"], "walls_force": e["avg_force_normal_N"]}


def fit_walls(base: Scenario, n_grid: int = 14, n_golden: int = 25) -> dict:
    """One offset for both walls: a grid, then golden section on sum r^2 around its best."""
    keys = ("walls_t_first", "walls_force")

    def cost(w):
        r = residuals(walls_outputs(base, w), keys)
        return float(r @ r)

    c = base.bird.c
    grid = np.linspace(c + 1e-3, c + 0.04, n_grid)
    outs = [walls_outputs(base, w) for w in grid]
    costs = [float(residuals(o, keys) @ residuals(o, keys)) for o in outs]
    forces_grid = [o["walls_force"] for o in outs if o]
    k = int(np.argmin(costs))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    g = (math.sqrt(5) - 1) / 2
    x1, x2 = b - g * (b - a), a + g * (b - a)
    f1, f2 = cost(x1), cost(x2)
    for _ in range(n_golden):
        if f1 < f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - g * (b - a)
            f1 = cost(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + g * (b - a)
            f2 = cost(x2)
    w = 0.5 * (a + b)
    fit = walls_outputs(base, w)
    ref = walls_outputs(base, base.phases[0].pallet.walls[0])
    return {"w": w, "clearance_m": w - c, "fitted": fit, "reference": ref,
            "reference_w": base.phases[0].pallet.walls[0],
            "residuals": dict(zip(keys, residuals(fit, keys).tolist())),
            "force_range_N": [min(forces_grid), max(forces_grid)] if forces_grid else None,
            "grid": [{"w": float(x), "cost": float(cc), **(o or {})} for x, cc, o in zip(grid, costs, outs)]}


# --------------------------------------------------------------------------- Table 3-5


def t35_touchdowns(base: Scenario) -> dict:
    """Touch-down time (s) of Table 3-5's printed start under the file's rest angles (hock
    and knee at the equilibria, toe and hip at the table's start) and the reading "initial"."""
    out = {}
    for rest, joints in (("equilibria (the file's)", base.joints),
                         ("initial", replace(base.joints, rest=rest_angles("initial", base.phases[0].initial.phi,
                                                                           DEFAULT_REST), rest_reading="initial"))):
        tr = bxopt.simulate(replace(base, joints=joints))
        td = next((e for e in tr.events if e["kind"] == "touchdown"), None)
        out[rest] = None if td is None else td["t"]
    return out


# --------------------------------------------------------------------------- report


def _table(head, body):
    return ["| " + " | ".join(head) + " |", "|" + "|".join(" --- " for _ in head) + "|",
            *("| " + " | ".join(str(c) for c in r) + " |" for r in body)]


def main(out: str | Path = "results/calibration", quick: bool = False) -> Path:
    """Fit, write README.md, calibration.json and comparison.json (``quick``: one reading, one
    start, few iterations: a smoke run for the tests, not a fit)."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sc = prepare()
    f1 = fit_f1(sc["f1"], READINGS[:1], 1, 8) if quick else fit_f1(sc["f1"])
    walls = fit_walls(sc["walls"], 4, 3) if quick else fit_walls(sc["walls"])
    t35 = t35_touchdowns(sc["t35"])
    best = min(f1, key=lambda r: r["cost"])
    wall_s = time.perf_counter() - t0
    L = ["# Calibration: the thesis's unknowns fitted to its quoted numbers", "",
         "Generated by `python -m studies.calibration` (method: the module docstring). Residuals are "
         "(ours - thesis) / |thesis|.", "",
         "## F-1: mu and the finger pulse, per reading (Nelder-Mead, 3 starts)", ""]
    body = []
    for r in f1:
        x, fit = r["x"], r["fitted"] or {}
        body.append([r["law"], r["rest"], fmt(x["mu"]), fmt(x["finger.start"]), fmt(x["finger.duration"]),
                     *(f"{fmt(fit.get(k))} ({r['residuals'][k]:+.2f})" for k in F1_KEYS), fmt(r["cost"]),
                     r["evaluations"]])
    L += _table(["law", "rest", "mu", "start [s]", "duration [s]", "Xc td [m] (0.0478)", "Vx [m/s] (-0.17)",
                 "Vy [m/s] (-0.2)", "mu N [N] (50)", "cost", "runs"], body)
    L += ["", "The same readings at the printed-shape start (mu = 0.3, a half-sine from 0 to 0.06 s; the readings "
          "sweep of docs/model.md):", ""]
    body = [[r["law"], r["rest"], *(fmt((r["reference"] or {}).get(k)) for k in F1_KEYS),
             fmt((r["reference"] or {}).get("t_td"))] for r in f1]
    L += _table(["law", "rest", "Xc td [m]", "Vx [m/s]", "Vy [m/s]", "mu N [N]", "touch-down [s]"], body)
    wf = walls["fitted"] or {}
    L += ["", "## SF-2a sidewalls: one offset for both walls", "",
          f"Fitted offset w = {fmt(walls['w'] * 1e3)} mm (clearance {fmt(walls['clearance_m'] * 1e3)} mm beyond the "
          f"body's c): first contact at {fmt(wf.get('walls_t_first'))} s (0.024; residual "
          f"{walls['residuals']['walls_t_first']:+.3f}), force {fmt(wf.get('walls_force'))} N (30.1; residual "
          f"{walls['residuals']['walls_force']:+.3f}). The shipped {fmt(walls['reference_w'] * 1e3)} mm gives "
          f"{fmt((walls['reference'] or {}).get('walls_t_first'))} s and "
          f"{fmt((walls['reference'] or {}).get('walls_force'))} N.", "",
          "## SF-2b, Table 3-5, the printed start: touch-down (thesis ~0.01 s; not fitted)", "",
          *(f"- rest `{k}`: {fmt(v)} s" for k, v in t35.items()), "",
          "## Out of reach", ""]
    r = best["residuals"]
    L += [f"Best F-1 reading (least cost): `{best['law']}`, rest `{best['rest']}`, mu = {fmt(best['x']['mu'])}, "
          f"finger {fmt(best['x']['finger.start'])}-{fmt(best['x']['finger.start'] + best['x']['finger.duration'])} s "
          f"(cost {fmt(best['cost'])}). A quoted number is out of reach when no reading's fit comes within 10 %; "
          "the smallest residual any evaluated run reached for it alone (any reading, any unknowns) is given too.", ""]
    ok = [q for q in f1 if q["fitted"] is not None]
    for k in F1_KEYS:
        joint = min(abs(q["residuals"][k]) for q in ok)
        single = min(q["best_single"][k] for q in ok)
        state = ("reached" if joint <= 0.1 else
                 "reached alone, not with the others" if single <= 0.1 else "out of reach")
        L.append(f"- {k} (thesis {QUOTED[k][0]} {QUOTED[k][1]}): best fit residual {joint:.0%}, alone {single:.0%}: "
                 f"{state}.")
    vx, vy = best["fitted"]["f1_vx_post"], best["fitted"]["f1_vy_post"]
    speeds = [q["min_speed_near_pivot"] for q in ok if q["min_speed_near_pivot"] is not None]
    L += ["", "Why (computed from the runs above):", "",
          f"- The velocity after the impact lies along the shackle surface: the sliding constraint n . J5 = b on a "
          f"fixed F-1 shackle leaves the centre no normal velocity (the fitted run's points at "
          f"{math.degrees(math.atan2(vy, vx)) % 360:.1f} deg; the surface runs at 210 deg). "
          "The thesis's (-0.17, -0.2) m/s points at "
          f"{math.degrees(math.atan2(-0.2, -0.17)) % 360:.1f} deg, so no reading of this impact gives both components.",
          f"- Landing near the pivot needs a long push: among the runs that touch down within 1.5 x 0.0478 m the "
          f"slowest slides at {fmt(min(speeds)) if speeds else '-'} m/s after the impact, against the thesis's "
          f"|V| = {fmt(math.hypot(0.17, 0.2))} m/s: Xc and the post-impact speed pull the fit apart.",
          f"- The sidewall force: over wall offsets c + 1 to c + 40 mm the first impact's force stays within "
          f"{fmt(walls['force_range_N'][0])}-{fmt(walls['force_range_N'][1])} N (impulse / 6.8 ms): the lateral "
          "approach speed hardly depends on the wall position, so 30.1 N is out of reach of this unknown (the "
          "thesis's Delta t of (3-18) for this impact is not given)." if walls["force_range_N"] else "",
          f"- SF-2b's ~0.01 s: the printed start touches down at {fmt(min(v for v in t35.values() if v is not None))} "
          "s; none of the fitted unknowns acts before the touch-down (no finger in SF-2b, mu only in contact), so it "
          "stays out of reach."]
    (out / "README.md").write_text("\n".join(L) + "\n")
    doc = {"f1": f1, "walls": walls, "t35_touchdown_s": t35, "best": best}     # no timings: deterministic
    (out / "calibration.json").write_text(json.dumps(doc, indent=2, default=float))
    rows = [row(f"cal_{k}", f"calibrated ({best['law']}, rest {best['rest']}): {k}", QUOTED[k][0],
                best["fitted"][k], QUOTED[k][1], f"fitted mu = {fmt(best['x']['mu'])}, finger "
                f"{fmt(best['x']['finger.start'])} + {fmt(best['x']['finger.duration'])} s", QUOTED[k][2])
            for k in F1_KEYS]
    if wf:
        rows += [row(f"cal_{k}", f"calibrated wall offset {fmt(walls['w'] * 1e3)} mm: {k}", QUOTED[k][0], wf[k],
                     QUOTED[k][1], "one offset for both walls, golden section", QUOTED[k][2])
                 for k in ("walls_t_first", "walls_force")]
    write_comparison(out, "calibration", "python -m studies.calibration", rows, [], [], wall_s)
    print("\n".join(L))
    print(f"calibration: wrote {out} in {wall_s:.1f} s")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/calibration")
    ap.add_argument("--quick", action="store_true", help="a smoke run: one reading, few iterations")
    a = ap.parse_args()
    main(a.out, a.quick)
