"""Shared pieces of the thesis-reproduction studies (thesis_ch3, thesis_ch4, thesis_prelim,
appendix_a): comparison rows, ``comparison.json``, a logged simulate with a stated fallback,
rate solving on bxopt's initial-state map, and small figure helpers.

A comparison row is a dict with the keys the report reads:

* ``id``: stable key; ``quantity``: what is compared (words); ``where``: thesis section;
* ``thesis``: the thesis's literal value (a number, a ``[lo, hi]`` range, or None when the
  thesis quotes none for this row); ``ours``: computed by code from the run (a finite number);
* ``unit``; ``difference``: ours - thesis (0 inside a range, None without a thesis value);
  ``relative``: difference / |thesis| (None without one);
* ``reason``: why they differ (interpretation, erratum, modelling difference), or what the row
  shows; its numbers are formatted from the run, never typed in.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bxopt import Scenario, SolverError, simulate
from bxopt.results import Trajectory, jsonable

#: Looser IDAS tolerances of the stated fallback (see :func:`run_logged`).
FALLBACK_TOL = (1e-6, 1e-8)


def difference(ours: float, thesis) -> float | None:
    """ours - thesis for a number; for a [lo, hi] range 0 inside it, else the distance to
    the nearer bound (signed); None without a thesis value."""
    if thesis is None or isinstance(thesis, str):
        return None
    if isinstance(thesis, (list, tuple)):
        lo, hi = float(thesis[0]), float(thesis[1])
        return 0.0 if lo <= ours <= hi else (ours - lo if ours < lo else ours - hi)
    return float(ours) - float(thesis)


def row(id_: str, quantity: str, thesis, ours: float, unit: str, reason: str, where: str = "",
        **extra) -> dict:
    """One comparison row (see the module docstring); ``ours`` must be a finite number."""
    ours = float(ours)
    if not math.isfinite(ours):
        raise ValueError(f"row {id_}: ours is not finite ({ours!r})")
    d = difference(ours, thesis)
    ref = None
    if isinstance(thesis, (int, float)) and not isinstance(thesis, bool):
        ref = abs(float(thesis))
    elif isinstance(thesis, (list, tuple)):
        ref = abs(0.5 * (float(thesis[0]) + float(thesis[1])))
    rel = (d / ref) if (d is not None and ref) else None
    return {"id": id_, "quantity": quantity, "where": where, "thesis": thesis, "ours": ours, "unit": unit,
            "difference": d, "relative": rel, "reason": reason, **extra}


def write_comparison(out: Path, study: str, command: str, rows: list[dict], figures: list[str],
                     notes: list[str] | None = None, wall_s: float | None = None, extra: dict | None = None) -> Path:
    """Write ``out/comparison.json``: {study, command, rows, figures (relative to out), notes}.
    ``wall_s`` is printed, not written: committed results hold no timings (deterministic)."""
    out.mkdir(parents=True, exist_ok=True)
    doc = {"study": study, "command": command, "rows": rows, "figures": figures, "notes": notes or [],
           **(extra or {})}
    if wall_s is not None:
        print(f"{study}: {wall_s:.1f} s")
    p = out / "comparison.json"
    p.write_text(json.dumps(doc, indent=2, default=jsonable))
    return p


def with_old(rows: list[dict], old_rows: list[dict], label: str) -> list[dict]:
    """Each row with the old readings' value beside it (``ours_old``, ``old_reading``) where
    the old readings' run (``bxopt.readings.old_readings``) has the same row id."""
    old = {r["id"]: r for r in old_rows}
    out = []
    for r in rows:
        o = old.get(r["id"])
        if o is not None:
            r = {**r, "ours_old": o["ours"], "old_reading": label}
        out.append(r)
    return out


def with_output_dt(s: Scenario, output_dt: float | None) -> Scenario:
    """``s`` on a coarser (or finer) output grid; unchanged for None."""
    return s if output_dt is None else replace(s, solver=replace(s.solver, output_dt=output_dt))


def run_logged(s: Scenario, label: str, log: list[str]) -> tuple[Trajectory, dict]:
    """simulate(s); on an IDAS failure retry once with reltol, abstol = FALLBACK_TOL and say so.

    Returns (trajectory, info) with info = {wall_s, fallback (None or the first failure's
    message), status}. It was needed for IDACalcIC failures in event refinements (fixed in bxopt
    since); every use is logged in ``log`` and in the study's notes, none in the current results.
    If the retry fails too, the partial trajectory is returned with status "failed".
    """
    t0 = time.perf_counter()
    try:
        tr = simulate(s)
        return tr, {"wall_s": time.perf_counter() - t0, "fallback": None, "status": "ok"}
    except SolverError as e:
        first = str(e)
    s2 = replace(s, solver=replace(s.solver, reltol=FALLBACK_TOL[0], abstol=FALLBACK_TOL[1]))
    msg = (f"{label}: IDAS failed at reltol {s.solver.reltol:g} ({first.split('. Try:')[0]}); "
           f"re-run with reltol {FALLBACK_TOL[0]:g}, abstol {FALLBACK_TOL[1]:g}")
    try:
        tr = simulate(s2)
        status = "ok (fallback tolerances)"
    except SolverError as e2:
        tr = e2.partial
        status = "failed"
        msg += f"; that failed too ({str(e2).split('. Try:')[0]}), partial trajectory kept"
    log.append(msg)
    print(msg)
    return tr, {"wall_s": time.perf_counter() - t0, "fallback": first, "status": status}


def run_cases(scen: dict[str, Scenario], out: Path, subdir=None) -> tuple[dict, dict, list[str]]:
    """Simulate every scenario with :func:`run_logged`, write each run's trajectory.csv and
    summary.json to ``out / subdir(name)`` (default ``out / name``) and print a line per run.
    Returns (runs, info, log)."""
    log: list[str] = []
    runs, info = {}, {}
    for name, s in scen.items():
        runs[name], info[name] = run_logged(s, name, log)
        runs[name].write(out / (subdir(name) if subdir else name))
        print(f"{name}: {info[name]['status']}, {len(runs[name])} samples, {info[name]['wall_s']:.2f} s")
    return runs, info, log


def model_and_params(s: Scenario, phase_index: int = 0, mode: str = "free"):
    """(model, p) of a first-phase-like start of ``s.phases[phase_index]`` (its own initial
    state, the shackle at its initial slope, no pallet yaw), via bxopt's own builders."""
    from bxopt.hybrid.phases import model_spec, pack_params
    from bxopt.model.side import build_model

    ph = s.phases[phase_index]
    m = build_model(model_spec(s, ph, mode))
    theta0 = 0.0 if ph.kind == "SF2a" else s.shackle.theta
    plan = None
    if ph.kind == "SF2a":
        cp = math.cos(s.shackle.theta)
        b = s.bird
        plan = (ph.pallet.L_t if ph.pallet.L_t is not None else (b.L[0] + b.L[1] + b.L[2]) * cp,
                ph.pallet.L_b if ph.pallet.L_b is not None else b.L[3] * cp)
    p = pack_params(m, s, ph, theta0, ph.duration, slope=s.shackle.theta, plan=plan)
    return m, p


def initial_state(s: Scenario, phase_index: int = 0, dphi=None) -> np.ndarray:
    """x0 = [q, v] of a phase from its initial angles and the rates ``dphi`` (default its own)."""
    m, p = model_and_params(s, phase_index)
    ini = s.phases[phase_index].initial
    return np.asarray(m.init(ini.phi, ini.dphi if dphi is None else dphi, p)).ravel()


def solve_rates(s: Scenario, phase_index: int, targets: dict[int, float], free: tuple[int, ...]) -> tuple:
    """Joint rates (rad/s) that give the velocity entries ``targets`` ({index in v: value})
    at the phase start, varying the rate entries ``free`` (others kept); least squares,
    minimum norm. The initial-state map is affine in the rates, so it is exact when solvable."""
    m, p = model_and_params(s, phase_index)
    ini = s.phases[phase_index].initial
    nq = m.nq
    base = np.array(ini.dphi, float)

    def v(d):
        return np.asarray(m.init(ini.phi, tuple(d), p)).ravel()[nq:]

    v0 = v(base)
    idx = sorted(targets)
    A = np.zeros((len(idx), len(free)))
    for j, k in enumerate(free):
        d = base.copy()
        d[k] += 1.0
        A[:, j] = v(d)[idx] - v0[idx]
    rhs = np.array([targets[i] for i in idx]) - v0[idx]
    sol = np.linalg.lstsq(A, rhs, rcond=None)[0]
    out = base.copy()
    out[list(free)] += sol
    return tuple(float(x) for x in out)


def first_event(tr: Trajectory, kind: str = "touchdown", phase: str | None = None) -> dict | None:
    """The first event of ``kind`` (in ``phase`` if given), or None."""
    for e in tr.events:
        if e.get("kind") == kind and (phase is None or e.get("phase") == phase):
            return e
    return None


def fmt(x: float | None, digits: int = 3) -> str:
    """A number for prose and tables: ``digits`` significant digits, '-' for None/nan."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    x = float(x)
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{max(1, digits - 1)}e}"


def savefig(fig, path: Path, dpi: int = 120) -> Path:
    """Save a matplotlib Figure (object API) and release it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    fig.clear()
    return path
