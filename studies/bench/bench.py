"""Benchmark: bxopt against peers at matched accuracy.

Command (from the repository root)::

    python -m studies.bench.bench [--rounds 5] [--batch 200] [--quick] [--out [DIR]]

What is measured, in one process:

* Cases: "F1 free chain 0.3 s" (Table 4-2's F-1 scenario, duration 0.3 s), "SF2b"
  (the shackle turning at 8.73 rad/s from 30 deg to vertical, from the F-1 start angles),
  and the full Table 4-2 run "F1 -> SF2a -> SF2b with contact" (``hybrid``).
* Reference of the single-phase cases: the independent numpy model of ``studies.bench.peers.reference``
  integrated by scipy DOP853 at rtol 1e-12, atol 1e-13 on the case's output grid (1 ms).
  bxopt's ``integrate`` at reltol 1e-12 / abstol 1e-14 is run against it and the
  difference printed (both must agree far below the 1e-6 rad target, else a warning).
* Reference of the hybrid run: bxopt's DAE at reltol 1e-11, cross-checked against the
  independent numpy peer of ``studies/bench/peers/peer_hybrid.py`` (joint angles, hand-written
  contact modes, scipy DOP853 at rtol 1e-11; the difference is printed).
* Error of a run: the largest absolute joint-angle error (phi1..phi4, rad) over the whole
  output trajectory, and the one at the end, against the reference (hybrid: over the
  regular output samples; a run must also produce the reference's contact events).
* Methods: bxopt's compiled engine (``solver.formulation = "compiled"``: the whole
  ``simulate`` with its libraries cached, and its integrator call alone); bxopt
  ``integrate(...)`` (the IDAS call only; the model and the integrator are built and
  cached before timing) and the whole ``bxopt.simulate(scenario)`` on the DAE, at the
  loosest reltol (abstol = reltol * 1e-2) of a scan that meets <= 1e-6 rad; the same
  ``integrate`` with ``jit=True`` at that reltol; the joint-angle ODE of ``bxopt.model.joint_ode``
  (the CVODES call on [phi, dphi, W] only, built and cached) with its own scan, and the
  same compiled (jit) at its pick; CasADi's ``erk`` (rk45) on the same ODE, for
  comparison. A compiled integrator computes what the uncompiled one does (the table
  lists the largest difference) so it takes the uncompiled row's pick instead of a scan
  of compiles (~1 s each); the compile time is listed apart; scipy ``solve_ivp`` LSODA,
  DOP853 and Radau on the reference model's numpy right-hand side (hybrid: on the peer,
  with terminal events), each at the loosest rtol (atol = rtol * 1e-2) of the same scan
  meeting 1e-6 rad; the thesis's fixed-step RK5 at h = 0.4 ms (its error is what it is;
  hybrid: on the peer with bisection-located events), and for information at the largest
  h of a scan that meets 1e-6 rad. "Loosest" means: the first value, going from loose to
  tight, that meets the target and whose next tighter value meets it too.
* Timing: interleaved rounds; in every round every method runs once per case (the order of
  the methods rotates from round to round); the table gives the median wall time. The
  scan runs are the warm-up and are not timed into the table. Ratios are to bxopt's
  compiled whole ``simulate`` of the same case.
* Right-hand-side evaluations: the engine's right-hand side for the compiled rows; IDAS
  residual evaluations (``nfevals``; IDAS's Jacobians come from CasADi AD and are counted
  separately, ``njev`` in the JSON) for the DAE; ``ReferenceModel.rhs`` / the peer's rhs
  calls for the peers (scipy's finite-difference Jacobians of LSODA and Radau included).
* Model build: the DAE's cold in a fresh ``python -c`` process (import, ``build_model``,
  first integrator construction, first and second run) and cached (second calls in that
  process); the compiled engine's cold (fresh process, empty cache directory) and cached
  (fresh process, filled directory) for the F1 case (1 spec) and the hybrid run (3 specs).
* Batch: N birds with masses and lengths perturbed by a uniform +-10 % (fixed seed; the
  rod and body inertias recomputed from them), F1 case, bxopt ``init`` + ``integrate`` per
  run, on one core (a loop) and on all cores (a spawn ``multiprocessing.Pool`` whose
  initializer receives the built model once per worker). The same birds by the joint-ode
  + jit path (one CVODES call per run from the joint state), on one core and on a pool
  of 2 workers, each receiving the built JointODE once and compiling its integrator in
  the initializer; runs/s with and without the pool's start-up. Then 5 N full runs by
  ``bxopt.batch.run_batch`` on the compiled engine (whole ``simulate`` + the default
  summary, streamed to JSON lines), of the hybrid run and of the F1 case: one core, the
  batch's own spawn pool (start-up included) and an already started executor; this
  process's memory before and after.

Honesty rules: the numbers are what the machine gave; if bxopt is slower than a peer the
ratio column shows it. Nothing here asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import casadi
import numpy as np
import scipy

import bxopt
from bxopt.backends import compiled as engine
from bxopt.backends.idas import integrate
from bxopt.batch import run_batch
from bxopt.hybrid.phases import model_spec, output_grid, pack_params
from bxopt.model import joint_ode as fast
from bxopt.model import kinematics as kin
from bxopt.model.side import build_model
from bxopt.params import Phase, Scenario
from bxopt.readings import old_readings
from studies.bench.peers.reference import ReferenceModel, rk5_thesis, solve_scipy

from .peers import peer_hybrid

ROOT = Path(__file__).resolve().parents[2]
F1_TOML = ROOT / "studies" / "scenarios" / "f1_table4-2.toml"
DEG = math.pi / 180
#: Table 4-2's F-1 initial joint angles, rad (as tests/problems.py).
PHI_F1 = tuple(x * DEG for x in (15.0, 58.38, 55.27, 4.89))

TARGET = 1e-6                       # rad, the accuracy every matched method must reach
ATOL_FACTOR = 1e-2                  # atol = rtol * ATOL_FACTOR for every tolerance scan
REF_RTOL, REF_ATOL = 1e-12, 1e-13   # reference: scipy DOP853 on the numpy model
BX_TIGHT = (1e-12, 1e-14)           # bxopt cross-check of the reference
RK5_H = 4e-4                        # s, the thesis's step
SCAN_FULL = tuple(10.0 ** (-k / 2) for k in range(8, 25))   # 1e-4 .. 1e-12, half decades
SCAN_QUICK = tuple(10.0 ** -k for k in range(4, 13))        # 1e-4 .. 1e-12, decades
H_SCAN = (5e-3, 4e-3, 2.5e-3, 2e-3, 1.25e-3, 1e-3, 8e-4, 5e-4, 4e-4)   # s, RK5 matched
BATCH_SEED = 20090601
F1_DURATION = 0.3                   # s, the free-chain F1 case
PHI_IDX = list(kin.PHI_IDX)         # positions of phi1..phi4 in bxopt's state q


# ---------------------------------------------------------------------------- cases
def scenario_f1(duration: float = F1_DURATION) -> Scenario:
    """Table 4-2 F-1 (medium bird, linear joints, half-sine finger) for ``duration`` s."""
    s = bxopt.load_scenario(F1_TOML)
    return replace(s, phases=(replace(s.phases[0], duration=duration),))


def scenario_sf2b(omega: float = 8.73, duration: float = 0.2) -> Scenario:
    """SF-2b from the F-1 start angles at rest, as ``tests/problems.py``'s ``sf2b()``."""
    s = bxopt.load_scenario(F1_TOML)
    ph = Phase(kind="SF2b", duration=duration, omega=omega,
               initial=bxopt.Initial(phi=PHI_F1, dphi=(0.0, 0.0, 0.0, 0.0)))
    return replace(s, phases=(ph,))


def _duration(phase: Phase, theta0: float) -> float:
    """Simulated duration, s (an SF2b phase stops at vertical); checked against simulate()."""
    if phase.kind == "SF2b":
        return min(phase.duration, (math.pi / 2 - theta0) / phase.omega)
    return phase.duration


@dataclass
class Case:
    """One single-phase case, everything but the timed solve prepared."""

    key: str
    label: str
    scenario: Scenario
    phase: Phase
    T: float
    model: object
    p: np.ndarray
    x0: np.ndarray
    grid: np.ndarray              # normalized, bxopt's
    t: np.ndarray                 # physical, s (the reference's t_eval)
    ref: ReferenceModel
    y0: np.ndarray
    Yref: np.ndarray = field(default=None)          # (n, 8) on t
    _ref_cache: dict = field(default_factory=dict)

    def reference_at(self, t: np.ndarray) -> np.ndarray:
        """Reference joint angles (n, 4) at other times (the RK5 step grids)."""
        key = (len(t), float(t[-1]), float(t[1] - t[0]))
        if key not in self._ref_cache:
            self._ref_cache[key] = solve_scipy(self.ref, self.y0, t, "DOP853", REF_RTOL, REF_ATOL)[:, :4]
        return self._ref_cache[key]


def make_case(key: str, label: str, scenario: Scenario) -> Case:
    if len(scenario.phases) != 1:
        raise ValueError("make_case takes single-phase scenarios")
    ph = scenario.phases[0]
    theta0 = scenario.shackle.theta
    T = _duration(ph, theta0)
    model = build_model(model_spec(scenario, ph))
    p = pack_params(model, scenario, ph, theta0, T)
    x0 = np.asarray(model.init(ph.initial.phi, ph.initial.dphi, p)).ravel()
    grid = output_grid(T, scenario.solver.output_dt)
    ref = ReferenceModel(scenario, ph, theta0)
    y0 = np.r_[ph.initial.phi, ph.initial.dphi]
    c = Case(key, label, scenario, ph, T, model, p, x0, grid, T * grid, ref, y0)
    c.Yref = solve_scipy(ref, y0, c.t, "DOP853", REF_RTOL, REF_ATOL)
    return c


def _grid_samples(phases, t_local, phi, durations) -> dict:
    """{(phase name, output index k): phi (4,)} at the regular output times t = k dt of each
    phase (event samples and samples that occur twice are left out)."""
    out, seen = {}, set()
    for name, t, y in zip(phases, t_local, phi):
        k = int(round(t / HYBRID_DT))
        if abs(t - k * HYBRID_DT) > 1e-9 and abs(t - durations[name]) > 1e-9:
            continue
        key = (name, k)
        if key in seen:
            out.pop(key, None)
            continue
        seen.add(key)
        out[key] = y
    return out


def _traj_samples(tr) -> dict:
    names = list(tr.phase)
    starts = {ph.name: ph.t_start for ph in tr.phases}
    durs = {ph.name: ph.t_end - ph.t_start for ph in tr.phases}
    t_loc = [t - starts[n] for n, t in zip(names, tr.t)]
    phi = np.column_stack([tr[f"phi{i}"] for i in range(1, 5)])
    return _grid_samples(names, t_loc, phi, durs)


def _peer_samples(res: dict) -> dict:
    names, t_loc, phi, durs = [], [], [], {}
    for ph in res["phases"]:
        names += [ph["name"]] * len(ph["t"])
        t_loc += list(ph["t"])
        phi.append(ph["phi"])
        durs[ph["name"]] = ph["duration"]
    return _grid_samples(names, t_loc, np.vstack(phi), durs)


def _sample_error(samples: dict, ref: dict) -> tuple[float, float, int]:
    """(max over the common samples, at the last common sample, count) of |phi - phi_ref|."""
    keys = [k for k in ref if k in samples]
    if not keys:
        return math.inf, math.inf, 0
    d = np.array([np.max(np.abs(samples[k] - ref[k])) for k in keys])
    if not np.all(np.isfinite(d)):
        return math.inf, math.inf, len(keys)
    return float(d.max()), float(d[-1]), len(keys)


HYBRID_DT = 1e-3                    # s, the hybrid scenario's output spacing (checked below)
HYBRID_METHODS = [
    # key, label, kind ("bx" simulate with a formulation, "peer" scipy method, "rk5" fixed h)
    ("cx_sim", "bxopt compiled simulate() (whole, events)", "bx", "compiled"),
    ("bx_sim", "bxopt DAE simulate() (IDAS, whole, events)", "bx", "dae"),
    ("lsoda", "scipy LSODA (numpy peer, events)", "peer", "LSODA"),
    ("dop853", "scipy DOP853 (numpy peer, events)", "peer", "DOP853"),
    ("radau", "scipy Radau (numpy peer, events)", "peer", "Radau"),
    ("rk5", "thesis RK5 (numpy peer, fixed h, events)", "rk5", RK5_H),
]


def hybrid(rounds: int, quick: bool) -> dict:
    """The three-function run of Table 4-2 with contact events: bxopt's compiled engine and
    DAE (the whole ``simulate``) against scipy's ``solve_ivp`` on the numpy peer of
    ``studies/bench/peers/peer_hybrid.py`` (terminal events, the same transitions) and the
    thesis's RK5 at 0.4 ms on it. Reference: bxopt DAE at reltol 1e-11, cross-checked
    against the peer at rtol 1e-11 (independent formulation). Error: max |phi_i -
    phi_i,ref| (i = 1..4) over the regular output samples (event samples sit at slightly
    different times and are left out), and at the last one."""
    # the readings before issue 12 (bxopt.readings.old_readings): the peer
    # (studies/bench/peer_hybrid.py) implements the hybrid rules with the 1 ms release dwell
    base = old_readings(bxopt.load_scenario(HYBRID_TOML))
    if abs(base.solver.output_dt - HYBRID_DT) > 1e-15:
        raise ValueError("the hybrid scenario's output_dt changed; update HYBRID_DT")

    def run(key: str, v: float):
        _, _, kind, arg = next(m for m in HYBRID_METHODS if m[0] == key)
        if kind == "bx":
            sc = replace(base, solver=replace(base.solver, reltol=v, abstol=v * ATOL_FACTOR, formulation=arg))
            t0 = time.perf_counter()
            tr = bxopt.simulate(sc)
            wall = time.perf_counter() - t0
            nfev = sum(int(p.stats.get("nfevals", 0)) for p in tr.phases)
            return _traj_samples(tr), wall, nfev, [e["kind"] for e in tr.events if e["kind"] in CONTACT_KINDS]
        if kind == "peer":
            t0 = time.perf_counter()
            res = peer_hybrid.run_peer(base, arg, v, v * ATOL_FACTOR, HYBRID_DT)
        else:
            t0 = time.perf_counter()
            res = peer_hybrid.run_peer_rk5(base, v, HYBRID_DT)
        wall = time.perf_counter() - t0
        return _peer_samples(res), wall, int(res["nfev"]), [e["kind"] for e in res["events"]]

    ref, _, _, ref_events = run("bx_sim", 1e-11)
    peer_tight, _, _, peer_events = run("dop853", 1e-11)
    ref_check = _sample_error(peer_tight, ref)
    scan_vals = [1e-5, 1e-6, 1e-7, 1e-8, 1e-9] if quick else [10 ** (-k / 2) for k in range(10, 19)]
    rows = []
    for key, label, kind, arg in HYBRID_METHODS:
        if kind == "rk5" and not hasattr(peer_hybrid, "run_peer_rk5"):
            continue
        scan, cand, picked = [], None, None
        if kind == "rk5":
            smp, w, nf, ev = run(key, arg)
            e_max, e_end, n = _sample_error(smp, ref)
            picked = {"setting": arg, "met": e_max <= TARGET, "err_max": e_max, "err_end": e_end, "n": n,
                      "nfev": nf, "events": ev}
        else:
            for v in scan_vals:
                try:
                    smp, w, nf, ev = run(key, v)
                    e_max, e_end, n = _sample_error(smp, ref)
                except (RuntimeError, bxopt.SolverError) as exc:
                    print(f"    {label} at {v:.3g}: failed ({str(exc).splitlines()[-1][:80]})")
                    e_max = e_end = math.inf
                    n, nf, ev = 0, 0, []
                rec = {"setting": v, "err_max": e_max, "err_end": e_end, "n": n, "nfev": nf, "events": ev,
                       "met": e_max <= TARGET and ev == ref_events}
                scan.append(rec)
                if cand is not None:
                    if rec["met"]:
                        picked = cand
                        break
                    cand = None
                    continue
                if rec["met"]:
                    cand = rec
            if picked is None:
                picked = cand or dict(min(scan, key=lambda r: r["err_max"]), met=False)
        rows.append({"key": key, "method": label, "kind": kind, **picked, "scan": scan})
        print(f"  hybrid {label:44s} setting {picked['setting']:.3g} err {_fmt_e(picked['err_max'])}"
              f"{'' if picked['met'] else ' (NOT MET)'}")
    # ---- timed rounds, interleaved
    times = {r["key"]: [] for r in rows}
    for k in range(rounds):
        order = rows[k % len(rows):] + rows[:k % len(rows)]
        for r in order:
            times[r["key"]].append(run(r["key"], r["setting"])[1] * 1e3)
    base_ms = statistics.median(times["cx_sim"])
    for r in rows:
        r["ms"] = statistics.median(times[r["key"]])
        r["ms_min"] = min(times[r["key"]])
        r["ms_all"] = times[r["key"]]
        r["ratio"] = r["ms"] / base_ms
    return {"case": "F1 -> SF2a -> SF2b with contact (Table 4-2)", "rows": rows, "reference_events": ref_events,
            "peer_events": peer_events, "reference_check": {"max": ref_check[0], "end": ref_check[1],
                                                           "samples": ref_check[2]}}


CONTACT_KINDS = ("touchdown", "release")


CASE_SLOTS: list[tuple[str, str, Callable[[], Case | None]]] = [
    ("f1", "F1 free chain 0.3 s", lambda: make_case("f1", "F1 free chain 0.3 s", scenario_f1(F1_DURATION))),
    ("sf2b", "SF2b", lambda: make_case("sf2b", "SF2b", scenario_sf2b())),
]
HYBRID_TOML = Path(__file__).resolve().parents[1] / "scenarios" / "three_functions_table4-2.toml"


# ---------------------------------------------------------------------------- runners
@dataclass
class Out:
    """One run: joint angles (n, 4), their times (None: the case's output grid), rhs
    evaluations, wall time of the solve alone (s) and extras."""

    phi: np.ndarray
    nfev: int
    wall: float
    t: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


def run_bx_integrate(c: Case, rtol: float) -> Out:
    atol = rtol * ATOL_FACTOR
    t0 = time.perf_counter()
    r = integrate(c.model, c.p, c.x0, c.grid, rtol, atol)
    wall = time.perf_counter() - t0
    st = c.model.integrator(tuple(c.grid), rtol, atol).stats()     # the cached Function just used
    extra = {"nsteps": r["stats"]["nsteps"], "njev": int(st.get("n_call_jacF", 0)),
             "idas_wall_ms": r["stats"]["wall_s"] * 1e3}
    return Out(r["x"][:, PHI_IDX], r["stats"]["nfevals"], wall, extra=extra)


#: First construction time (ms) of each jit-compiled integrator, by (method key, case key,
#: rtol): the compile cost, reported apart from the timed runs.
JIT_COMPILE_MS: dict[tuple[str, str, float], float] = {}


def _timed_build(key: str, c: Case, rtol: float, build: Callable):
    """Build (or fetch from the cache) an integrator; record the first build's time."""
    t0 = time.perf_counter()
    F = build()
    JIT_COMPILE_MS.setdefault((key, c.key, rtol), (time.perf_counter() - t0) * 1e3)
    return F


def run_bx_integrate_jit(c: Case, rtol: float) -> Out:
    """bxopt integrate() with ``jit=True`` (IDAS, the DAE's functions compiled)."""
    atol = rtol * ATOL_FACTOR
    _timed_build("bx_jit", c, rtol, lambda: c.model.integrator(tuple(c.grid), rtol, atol, 20000, True))
    t0 = time.perf_counter()
    r = integrate(c.model, c.p, c.x0, c.grid, rtol, atol, jit=True)
    wall = time.perf_counter() - t0
    extra = {"nsteps": r["stats"]["nsteps"], "idas_wall_ms": r["stats"]["wall_s"] * 1e3}
    return Out(r["x"][:, PHI_IDX], r["stats"]["nfevals"], wall, extra=extra)


def run_joint_ode(key: str, jit: bool, method: str = fast.DEFAULT_METHOD) -> Callable[[Case, float], Out]:
    """The joint-angle ODE (``bxopt.model.joint_ode``): the integrator call only (CVODES unless
    ``method`` says otherwise), on x = [phi, dphi, W] with the model and the integrator
    built and cached (the first build, a jit compile when ``jit``, is recorded in
    JIT_COMPILE_MS). The angles are states: no mapping."""

    def run(c: Case, rtol: float) -> Out:
        atol = rtol * ATOL_FACTOR
        jo = fast.build_joint_ode(c.model.spec)
        xw0 = np.concatenate([jo.from_full(c.x0), np.zeros(fast.NW)])
        F = _timed_build(key, c, rtol, lambda: jo.integrator(tuple(c.grid), rtol, atol, jit=jit, method=method))
        t0 = time.perf_counter()
        r = F(x0=xw0, p=c.p)
        wall = time.perf_counter() - t0
        X = np.asarray(r["xf"])
        st = fast.solver_stats(F)
        phi = np.vstack([xw0[None, :4], X[:4].T])
        return Out(phi, st["nfevals"], wall, extra={"nsteps": st["nsteps"], "method": method})
    return run


def _scenario_tol(c: Case, rtol: float) -> Scenario:
    return replace(c.scenario, solver=replace(c.scenario.solver, reltol=rtol, abstol=rtol * ATOL_FACTOR))


def _run_simulate(c: Case, rtol: float, formulation: str) -> Out:
    """The whole ``bxopt.simulate`` of a case with the given ``solver.formulation``."""
    sc = _scenario_tol(c, rtol)
    sc = replace(sc, solver=replace(sc.solver, formulation=formulation))
    t0 = time.perf_counter()
    tr = bxopt.simulate(sc)
    wall = time.perf_counter() - t0
    if len(tr.t) != len(c.t) or float(np.abs(tr.t - c.t).max()) > 1e-12:
        raise RuntimeError(f"simulate() output grid differs from the bench's for {c.label}")
    phi = np.column_stack([tr[f"phi{i}"] for i in range(1, 5)])
    nfev = sum(int(ph.stats.get("nfevals", 0)) for ph in tr.phases)
    return Out(phi, nfev, wall, extra={"nsteps": sum(int(ph.stats.get("nsteps", 0)) for ph in tr.phases)})


def run_bx_simulate(c: Case, rtol: float) -> Out:
    """The whole ``bxopt.simulate`` on the DAE (IDAS)."""
    return _run_simulate(c, rtol, "dae")


def run_cx_simulate(c: Case, rtol: float) -> Out:
    """The whole ``bxopt.simulate`` with ``solver.formulation = "compiled"``."""
    return _run_simulate(c, rtol, "compiled")


def run_cx_run(c: Case, rtol: float) -> Out:
    """The compiled engine's integrator call alone (``CModel.run``: Dormand-Prince 5(4),
    outputs on the case's grid; no contact, so no indicator is active)."""
    atol = rtol * ATOL_FACTOR
    cm = engine.compiled(c.model.spec)
    xr0 = cm.from_full(c.x0)
    off = np.full(max(cm.nind, 1), np.inf)
    t0 = time.perf_counter()
    r = cm.run(xr0, c.p, 0.0, 1.0, c.grid[1:], off, rtol, atol, 20000, 1.0)
    wall = time.perf_counter() - t0
    if r["rc"] != 0:
        raise RuntimeError(f"compiled engine: {r['message']}")
    phi = np.vstack([xr0[None, :4], r["x"][:, :4]])
    return Out(phi, r["stats"]["nfevals"], wall, extra={"nsteps": r["stats"]["nsteps"]})


def run_scipy(method: str) -> Callable[[Case, float], Out]:
    def run(c: Case, rtol: float) -> Out:
        c.ref.nfev = 0
        t0 = time.perf_counter()
        Y = solve_scipy(c.ref, c.y0, c.t, method, rtol, rtol * ATOL_FACTOR)
        wall = time.perf_counter() - t0
        return Out(Y[:, :4], c.ref.nfev, wall)
    return run


def run_rk5(c: Case, h: float) -> Out:
    c.ref.nfev = 0
    t0 = time.perf_counter()
    with np.errstate(all="ignore"):
        ts, Y = rk5_thesis(c.ref.rhs, 0.0, c.y0, c.T, h)
    wall = time.perf_counter() - t0
    return Out(Y[:, :4], c.ref.nfev, wall, t=ts, extra={"nsteps": len(ts) - 1})


def errors(c: Case, out: Out) -> tuple[float, float]:
    """(max over the trajectory, at the end) of |phi - phi_ref|, rad; inf if not finite."""
    ref = c.Yref[:, :4] if out.t is None else c.reference_at(out.t)
    d = np.abs(out.phi - ref)
    if not np.all(np.isfinite(d)):
        return math.inf, math.inf
    return float(d.max()), float(d[-1].max())


@dataclass
class Method:
    key: str
    label: str
    run: Callable[[Case, float], Out]
    kind: str                         # "tol" (scan reltol), "h" (scan step), "fixed"
    fixed: float | None = None        # the setting of a fixed method
    same_as: str | None = None        # take the setting picked for another method


METHODS = [
    Method("cx_sim", "bxopt compiled simulate() (whole)", run_cx_simulate, "tol"),
    Method("cx_run", "bxopt compiled engine run() (integration only)", run_cx_run, "tol", same_as="cx_sim"),
    Method("bx_int", "bxopt integrate() (IDAS)", run_bx_integrate, "tol"),
    Method("bx_sim", "bxopt simulate() (whole)", run_bx_simulate, "tol", same_as="bx_int"),
    Method("bx_jit", "bxopt integrate() (IDAS) jit", run_bx_integrate_jit, "tol", same_as="bx_int"),
    Method("jo_int", "bxopt joint-ode integrate() (CVODES)", run_joint_ode("jo_int", False), "tol"),
    Method("jo_jit", "bxopt joint-ode integrate() (CVODES) jit", run_joint_ode("jo_jit", True), "tol",
           same_as="jo_int"),
    Method("jo_erk", "bxopt joint-ode, CasADi erk rk45 (for comparison)", run_joint_ode("jo_erk", False, "erk-rk45"),
           "tol"),
    Method("jo_erk_jit", "bxopt joint-ode, CasADi erk rk45 jit (for comparison)",
           run_joint_ode("jo_erk_jit", True, "erk-rk45"), "tol", same_as="jo_erk"),
    Method("lsoda", "scipy LSODA", run_scipy("LSODA"), "tol"),
    Method("dop853", "scipy DOP853", run_scipy("DOP853"), "tol"),
    Method("radau", "scipy Radau", run_scipy("Radau"), "tol"),
    Method("rk5", "thesis RK5 (fixed h)", run_rk5, "fixed", fixed=RK5_H),
    Method("rk5_m", "thesis RK5 (matched h)", run_rk5, "h"),
]


#: The row every ratio is taken against: bxopt's fastest whole run.
BASE_KEY = "cx_sim"


def pick(c: Case, m: Method, values) -> tuple[float, bool, list[dict], Out]:
    """Scan ``values`` from loose to tight; return the loosest one meeting TARGET whose next
    tighter value also meets it (setting, met, scan records, its run)."""
    scan, outs, cand = [], [], None
    for i, v in enumerate(values):
        try:
            out = m.run(c, v)
            e_max, e_end = errors(c, out)
        except RuntimeError as exc:          # an integrator giving up counts as a miss
            out, e_max, e_end = None, math.inf, math.inf
            print(f"    {m.label} at {v:.3g}: failed ({str(exc).splitlines()[-1][:80]})")
        scan.append({"setting": v, "err_max": e_max, "err_end": e_end,
                     "ms": out.wall * 1e3 if out else None, "nfev": out.nfev if out else None})
        outs.append(out)
        ok = e_max <= TARGET
        if cand is not None:
            if ok:
                break
            cand = None
            continue
        if ok:
            cand = i
    if cand is not None:
        return values[cand], True, scan, outs[cand]
    finite = [j for j, s in enumerate(scan) if math.isfinite(s["err_max"])]
    j = min(finite, key=lambda k: scan[k]["err_max"]) if finite else len(scan) - 1
    return values[j], False, scan, outs[j]


def setting_text(m: Method, v: float, met: bool, picked: bool) -> str:
    if m.kind == "tol":
        s = (f"reltol {v:.2g}, abstol {v * ATOL_FACTOR:.2g}" if m.key.startswith(("bx", "cx"))
             else f"rtol {v:.2g}, atol {v * ATOL_FACTOR:.2g}")
    else:
        s = f"h = {v * 1e3:.3g} ms"
    if picked and m.same_as:
        label = next(x.label for x in METHODS if x.key == m.same_as)
        s += f" (pick of the {label} scan{'' if met else '; NOT MET'})"
    elif picked:
        s += " (scan pick)" if met else " (NOT MET: best of scan)"
    else:
        s += " (fixed)"
    return s


# ---------------------------------------------------------------------------- build times
_COLD_CODE = r"""
import json, sys, time
t0 = time.perf_counter()
import bxopt
from bxopt.backends.idas import integrate
from bxopt.hybrid.phases import model_spec, output_grid, pack_params
from bxopt.model.side import build_model
t1 = time.perf_counter()
from dataclasses import replace
import numpy as np
rt, at, duration = float(sys.argv[1]), float(sys.argv[2]), float(sys.argv[4])
s = bxopt.load_scenario(sys.argv[3])
s = replace(s, phases=(replace(s.phases[0], duration=duration),))
ph = s.phases[0]
spec = model_spec(s, ph)
t2 = time.perf_counter()
m = build_model(spec)
t3 = time.perf_counter()
grid = output_grid(ph.duration, s.solver.output_dt)
m.integrator(tuple(grid), rt, at)
t4 = time.perf_counter()
p = pack_params(m, s, ph, s.shackle.theta, ph.duration)
x0 = np.asarray(m.init(ph.initial.phi, ph.initial.dphi, p)).ravel()
t5 = time.perf_counter()
integrate(m, p, x0, grid, rt, at)
t6 = time.perf_counter()
integrate(m, p, x0, grid, rt, at)
t7 = time.perf_counter()
m2 = build_model(spec)
t8 = time.perf_counter()
m2.integrator(tuple(grid), rt, at)
t9 = time.perf_counter()
m2.integrator(tuple(grid), rt * 0.5, at * 0.5)
t10 = time.perf_counter()
from bxopt.model import joint_ode as fast
jo = fast.build_joint_ode(spec)
t11 = time.perf_counter()
F = jo.integrator(tuple(grid), rt, at)
t12 = time.perf_counter()
F(x0=np.concatenate([jo.from_full(x0), np.zeros(2)]), p=p)
t13 = time.perf_counter()
print(json.dumps({"import_ms": (t1 - t0) * 1e3, "build_ms": (t3 - t2) * 1e3, "integrator_ms": (t4 - t3) * 1e3,
                  "first_run_ms": (t6 - t5) * 1e3, "second_run_ms": (t7 - t6) * 1e3,
                  "cached_build_ms": (t8 - t7) * 1e3, "cached_integrator_ms": (t9 - t8) * 1e3,
                  "new_tol_integrator_ms": (t10 - t9) * 1e3, "jo_build_ms": (t11 - t10) * 1e3,
                  "jo_integrator_ms": (t12 - t11) * 1e3, "jo_first_run_ms": (t13 - t12) * 1e3}))
"""

BUILD_ROWS = [
    ("import_ms", "cold: import bxopt (casadi included)"),
    ("build_ms", "cold: build_model(spec) (AD of the energies, Functions)"),
    ("integrator_ms", "cold: first IDAS integrator construction"),
    ("first_run_ms", "cold: first integrate() run"),
    ("second_run_ms", "second integrate() run, same process"),
    ("cached_build_ms", "cached: build_model(spec) again (lru_cache hit)"),
    ("cached_integrator_ms", "cached: model.integrator(same grid, tol) again"),
    ("new_tol_integrator_ms", "built model, integrator for new tolerances"),
    ("jo_build_ms", "joint-ode: build_joint_ode(spec) (the DAE model built)"),
    ("jo_integrator_ms", "joint-ode: first CVODES integrator construction (no jit)"),
    ("jo_first_run_ms", "joint-ode: first integrator call"),
]


def build_times(repeats: int, rtol: float) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-c", _COLD_CODE, repr(rtol), repr(rtol * ATOL_FACTOR),
                            str(F1_TOML), repr(F1_DURATION)],
                           cwd=ROOT, env=env, capture_output=True, text=True, check=True)
        d = json.loads(r.stdout.strip().splitlines()[-1])
        d["process_ms"] = (time.perf_counter() - t0) * 1e3
        runs.append(d)
    return {k: statistics.median(d[k] for d in runs) for k in runs[0]} | {"repeats": repeats}


_CX_COLD_CODE = r"""
import json, os, sys, time
os.environ["BXOPT_CACHE_DIR"] = sys.argv[1]
t0 = time.perf_counter()
import bxopt
from bxopt.backends import compiled as engine
from bxopt.backends.compiled import compiled_specs
from dataclasses import replace
t1 = time.perf_counter()
s = bxopt.load_scenario(sys.argv[2])
if len(sys.argv) > 3:
    s = replace(s, phases=(replace(s.phases[0], duration=float(sys.argv[3])),))
s = replace(s, solver=replace(s.solver, formulation="compiled"))
specs = compiled_specs(s)
cached = all(engine._cached(sp) for sp in specs)
t2 = time.perf_counter()
engine.prepare(specs)
for sp in specs:
    engine.compiled(sp)
t3 = time.perf_counter()
bxopt.simulate(s)
t4 = time.perf_counter()
bxopt.simulate(s)
t5 = time.perf_counter()
print(json.dumps({"cached": cached, "n_specs": len(specs), "import_ms": (t1 - t0) * 1e3,
                  "build_ms": (t3 - t2) * 1e3, "first_run_ms": (t4 - t3) * 1e3, "second_run_ms": (t5 - t4) * 1e3}))
"""


def build_times_compiled(repeats: int) -> list[dict]:
    """The compiled engine's build, cold (a fresh process and an empty cache directory:
    generation and compilation of every spec the scenario uses) and cached (a fresh
    process on the filled directory: the libraries are loaded, nothing is built)."""
    import tempfile

    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    out = []
    for label, args in (("F1 free chain 0.3 s (1 spec)", [str(F1_TOML), repr(F1_DURATION)]),
                        ("F1 -> SF2a -> SF2b with contact (3 specs)", [str(HYBRID_TOML)])):
        runs = {"cold": [], "cached": []}
        for _ in range(repeats):
            with tempfile.TemporaryDirectory(prefix="bxopt-bench-cache-") as d:
                for mode in ("cold", "cached"):
                    r = subprocess.run([sys.executable, "-c", _CX_COLD_CODE, d, *args], cwd=ROOT, env=env,
                                       capture_output=True, text=True, check=True)
                    rec = json.loads(r.stdout.strip().splitlines()[-1])
                    if rec["cached"] != (mode == "cached"):
                        raise RuntimeError(f"compiled build bench: expected a {mode} cache")
                    runs[mode].append(rec)
        for mode, recs in runs.items():
            out.append({"case": label, "mode": mode, "n_specs": recs[0]["n_specs"], "repeats": repeats,
                        **{k: statistics.median(r[k] for r in recs) for k in
                           ("import_ms", "build_ms", "first_run_ms", "second_run_ms")}})
    return out


# ---------------------------------------------------------------------------- batch
_W: dict = {}


def _worker_init(model, grid, rtol, atol) -> None:
    """Pool initializer: receives the built model once per worker, builds its integrator."""
    _W.update(model=model, grid=np.asarray(grid), rtol=rtol, atol=atol)
    model.integrator(tuple(grid), rtol, atol)


def _worker_run(task) -> np.ndarray:
    """One perturbed bird: consistent x0 from the joint state, then IDAS. Returns the final
    joint angles (nan on an IDAS failure)."""
    p, phi, dphi = task
    m = _W["model"]
    x0 = np.asarray(m.init(phi, dphi, p)).ravel()
    try:
        r = integrate(m, p, x0, _W["grid"], _W["rtol"], _W["atol"])
    except RuntimeError:
        return np.full(4, np.nan)
    return r["x"][-1, PHI_IDX]


def _ping(_) -> int:
    return os.getpid()


def _ping_slow(_) -> int:
    """A worker's pid, after a pause long enough that one worker cannot take every ping."""
    time.sleep(0.05)
    return os.getpid()


def batch_tasks(c: Case, n: int, seed: int = BATCH_SEED) -> list:
    rng = np.random.default_rng(seed)
    fm = rng.uniform(0.9, 1.1, (n, 4))
    fl = rng.uniform(0.9, 1.1, (n, 4))
    sc, ph = c.scenario, c.phase
    tasks = []
    for i in range(n):
        bird = replace(sc.bird, m=tuple(np.asarray(sc.bird.m) * fm[i]), L=tuple(np.asarray(sc.bird.L) * fl[i]),
                       I=())                              # inertias recomputed from m, L
        s = replace(sc, bird=bird)
        p = pack_params(c.model, s, ph, sc.shackle.theta, c.T)
        tasks.append((p, np.asarray(ph.initial.phi), np.asarray(ph.initial.dphi)))
    return tasks


def n_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def batch(c: Case, rtol: float, n: int) -> dict:
    atol = rtol * ATOL_FACTOR
    tasks = batch_tasks(c, n)
    _worker_init(c.model, c.grid, rtol, atol)
    t0 = time.perf_counter()
    loop = np.array([_worker_run(t) for t in tasks])
    t_loop = time.perf_counter() - t0
    k = n_cores()
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(k, initializer=_worker_init, initargs=(c.model, c.grid, rtol, atol)) as pool:
        pool.map(_ping, range(k), chunksize=1)
        t_start = time.perf_counter() - t0
        t1 = time.perf_counter()
        par = np.array(pool.map(_worker_run, tasks, chunksize=max(1, n // (4 * k))))
        t_map = time.perf_counter() - t1
    spread = np.nanmax(np.abs(loop - loop.mean(axis=0))) if n > 1 else 0.0
    return {"case": c.label, "n": n, "rtol": rtol, "seed": BATCH_SEED, "cores": k,
            "loop_s": t_loop, "loop_runs_per_s": n / t_loop,
            "pool_startup_s": t_start, "pool_map_s": t_map, "pool_runs_per_s": n / t_map,
            "pool_runs_per_s_with_startup": n / (t_start + t_map),
            "failed": int(np.isnan(loop).any(axis=1).sum()),
            "pool_vs_loop_max_abs_diff": float(np.nanmax(np.abs(par - loop))),
            "final_phi_spread_rad": float(spread)}


_JW: dict = {}
JO_WORKERS = 2                      # the speed issue's target is stated for 2 cores


def _jo_worker_init(jo, grid, rtol, atol) -> None:
    """Pool initializer: receives the built JointODE once per worker and compiles its
    integrator there (jit; the compiled code does not survive pickling, CasADi rebuilds it)."""
    t0 = time.perf_counter()
    F = jo.integrator(tuple(grid), rtol, atol, jit=True)
    _JW.update(jo=jo, F=F, compile_s=time.perf_counter() - t0)


def _jo_worker_run(task) -> np.ndarray:
    """One perturbed bird by the joint-angle ODE: x = [phi, dphi, W = 0], one CVODES call.
    Returns the final joint angles (nan on a failure)."""
    p, phi, dphi = task
    try:
        r = _JW["F"](x0=np.concatenate([phi, dphi, np.zeros(fast.NW)]), p=p)
    except RuntimeError:
        return np.full(4, np.nan)
    return np.asarray(r["xf"])[:4, -1]


def _final_angles_tight(c: Case, tasks: list) -> np.ndarray:
    """Final joint angles of the given birds by IDAS at the bench's tight tolerance."""
    out = []
    for p, phi, dphi in tasks:
        x0 = np.asarray(c.model.init(phi, dphi, p)).ravel()
        out.append(integrate(c.model, p, x0, c.grid, *BX_TIGHT)["x"][-1, PHI_IDX])
    return np.array(out)


def batch_joint_ode(c: Case, rtol_nominal: float, n: int, dae_rtol: float, scan_values) -> dict:
    """The batch of ``batch`` by the joint-ode + jit path: a loop on one core and a spawn
    Pool of JO_WORKERS workers (the JointODE shipped once per worker by the initializer,
    which compiles its integrator: part of the pool's start-up).

    Tolerance: the nominal bird's pick need not hold for the perturbed ones, so the batch
    runs at the loosest scan value, from the nominal pick on, at which the final angles of
    the first (up to) 20 birds are within TARGET of IDAS at the tight tolerance (scanned
    uncompiled; the compiled run computes the same). The DAE batch's error at its own
    tolerance is reported next to it."""
    tasks = batch_tasks(c, n)
    m = min(n, 20)
    tight = _final_angles_tight(c, tasks[:m])
    jo = fast.build_joint_ode(c.model.spec)
    tol_scan = []
    rtol = None
    for rt in [v for v in scan_values if v <= rtol_nominal * (1 + 1e-9)]:
        _JW.update(F=jo.integrator(tuple(c.grid), rt, rt * ATOL_FACTOR))
        err = float(np.nanmax(np.abs(np.array([_jo_worker_run(t) for t in tasks[:m]]) - tight)))
        tol_scan.append({"rtol": rt, "final_err_max": err})
        if err <= TARGET:
            rtol = rt
            break
    if rtol is None:
        rtol = tol_scan[-1]["rtol"]
    atol = rtol * ATOL_FACTOR
    t0 = time.perf_counter()
    _jo_worker_init(jo, c.grid, rtol, atol)
    # the compile happened here, or earlier for the jit row at the same setting
    compile_s = JIT_COMPILE_MS.get(("jo_jit", c.key, rtol), (time.perf_counter() - t0) * 1e3) / 1e3
    t0 = time.perf_counter()
    loop = np.array([_jo_worker_run(t) for t in tasks])
    t_loop = time.perf_counter() - t0
    k = JO_WORKERS
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(k, initializer=_jo_worker_init, initargs=(jo, c.grid, rtol, atol)) as pool:
        # start-up ends when every worker has run its initializer (its compile included)
        while len(set(pool.map(_ping_slow, range(k), chunksize=1))) < k:
            pass
        t_start = time.perf_counter() - t0
        t1 = time.perf_counter()
        par = np.array(pool.map(_jo_worker_run, tasks, chunksize=max(1, n // (4 * k))))
        t_map = time.perf_counter() - t1
        pool.close()         # let the workers exit normally: CasADi then removes its jit temporaries
        pool.join()
    _worker_init(c.model, c.grid, dae_rtol, dae_rtol * ATOL_FACTOR)
    dae = np.array([_worker_run(t) for t in tasks[:m]])
    return {"case": c.label, "n": n, "rtol": rtol, "rtol_nominal_pick": rtol_nominal, "tol_scan": tol_scan,
            "seed": BATCH_SEED, "workers": k, "cores": n_cores(),
            "compile_s": compile_s, "loop_s": t_loop, "loop_runs_per_s": n / t_loop,
            "pool_startup_s": t_start, "pool_map_s": t_map, "pool_runs_per_s": n / t_map,
            "pool_runs_per_s_with_startup": n / (t_start + t_map),
            "failed": int(np.isnan(loop).any(axis=1).sum()),
            "pool_vs_loop_max_abs_diff": float(np.nanmax(np.abs(par - loop))),
            "final_err_vs_tight_max": float(np.nanmax(np.abs(loop[:m] - tight))),
            "dae_batch_final_err_vs_tight_max": float(np.nanmax(np.abs(dae - tight))), "dae_rtol": dae_rtol,
            "compared_birds": m}


def hybrid_batch_scenarios(n: int, seed: int = BATCH_SEED, rtol: float = 1e-6) -> list[Scenario]:
    """The hybrid scenario for n birds with masses x U(0.9, 1.1) and lengths x U(0.98, 1.02)
    (inertias recomputed), compiled formulation at ``rtol``. The lengths vary less than in
    the F1 batch: Table 4-2's SF-2b start angles leave the body only ~1 mm above the
    shackle, and longer legs put it inside (an invalid input: 45 of 200 birds at +-10 %,
    1 of 200 at +-3 %)."""
    return _perturbed(bxopt.load_scenario(HYBRID_TOML), n, seed, rtol, 0.02)


def _warm_compiled(sc) -> None:
    """Pool initializer: import bxopt and run one scenario (loads the cached libraries)."""
    bxopt.simulate(sc)


def _rss_mb() -> float:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return float(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def f1_batch_scenarios(n: int, seed: int = BATCH_SEED, rtol: float = 1e-7) -> list[Scenario]:
    """The F1 free-chain case for n birds, masses and lengths x U(0.9, 1.1) (as the DAE
    batch), compiled formulation at ``rtol``."""
    return _perturbed(scenario_f1(F1_DURATION), n, seed, rtol, 0.1)


def _perturbed(base: Scenario, n: int, seed: int, rtol: float, dl: float) -> list[Scenario]:
    """n copies of ``base`` on the compiled engine at ``rtol``, masses x U(0.9, 1.1),
    lengths x U(1 - dl, 1 + dl), inertias recomputed."""
    base = replace(base, solver=replace(base.solver, reltol=rtol, abstol=rtol * ATOL_FACTOR, formulation="compiled"))
    rng = np.random.default_rng(seed)
    fm = rng.uniform(0.9, 1.1, (n, 4))
    fl = rng.uniform(1 - dl, 1 + dl, (n, 4))
    return [replace(base, bird=replace(base.bird, m=tuple(np.asarray(base.bird.m) * fm[i]),
                                       L=tuple(np.asarray(base.bird.L) * fl[i]), I=())) for i in range(n)]


def batch_compiled(n: int, rtol: float, workers: int = 2, kind: str = "hybrid") -> dict:
    """N full runs (perturbed birds; ``kind`` "hybrid" or "f1") by ``bxopt.batch.run_batch`` with the compiled
    formulation, records streamed to JSON lines: in this process (one core), on a spawn
    pool of ``workers`` (run_batch's own, start-up included) and on an already started
    ProcessPoolExecutor of ``workers`` (after start-up). Memory: this process's RSS
    before and after the streamed loop over the n runs and over n/5 of them."""
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    scs = hybrid_batch_scenarios(n, rtol=rtol) if kind == "hybrid" else f1_batch_scenarios(n, rtol=rtol)
    bxopt.simulate(scs[0])
    with tempfile.TemporaryDirectory(prefix="bxopt-bench-batch-") as d:
        d = Path(d)
        rss0 = _rss_mb()
        small = run_batch(scs[:max(1, n // 5)], workers=1, out=d / "small.jsonl")
        rss_small = _rss_mb()
        loop = run_batch(scs, workers=1, out=d / "loop.jsonl")
        rss1 = _rss_mb()
        pool = run_batch(scs, workers=workers, out=d / "pool.jsonl", chunksize=max(1, n // (8 * workers)))
        ctx = mp.get_context("spawn")
        t0 = time.perf_counter()
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_warm_compiled, initargs=(scs[0],)) as ex:
            while len(set(ex.map(_ping_slow, range(workers)))) < workers:
                pass
            t_start = time.perf_counter() - t0
            warm = run_batch(scs, executor=ex, out=d / "warm.jsonl", chunksize=max(1, n // (8 * workers)))
        recs = {name: [json.loads(x) for x in (d / f"{name}.jsonl").read_text().splitlines()]
                for name in ("loop", "pool", "warm")}
    peak = {name: np.array([r["peaks"]["F_toe"]["value"] if r["status"] == "ok" else np.nan for r in v])
            for name, v in recs.items()}
    statuses = [r["status"] for r in recs["loop"]]
    case = ("F1 -> SF2a -> SF2b with contact (Table 4-2)" if kind == "hybrid" else
            "F1 free chain 0.3 s")
    spread = ("masses x U(0.9, 1.1), lengths x U(0.98, 1.02)" if kind == "hybrid" else
              "masses and lengths x U(0.9, 1.1)")
    return {"case": case, "perturbation": spread, "n": n, "rtol": rtol,
            "seed": BATCH_SEED, "workers": workers, "cores": n_cores(),
            "ok": statuses.count("ok"), "invalid": statuses.count("invalid"), "failed": statuses.count("failed"),
            "loop_s": loop.wall_s, "loop_runs_per_s": loop.runs_per_s,
            "pool_s": pool.wall_s, "pool_runs_per_s_with_startup": pool.runs_per_s,
            "warm_startup_s": t_start, "warm_s": warm.wall_s, "warm_runs_per_s": warm.runs_per_s,
            "pool_vs_loop_max_abs_diff_N": float(np.nanmax(np.abs(peak["pool"] - peak["loop"]))),
            "warm_vs_loop_max_abs_diff_N": float(np.nanmax(np.abs(peak["warm"] - peak["loop"]))),
            "peak_F_toe_range_N": [float(np.nanmin(peak["loop"])), float(np.nanmax(peak["loop"]))],
            "rss_mb": {"before": rss0, "after_n_over_5": rss_small, "after_n": rss1},
            "small_n": small.n}


# ---------------------------------------------------------------------------- main
def _fmt_e(x) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.1e}"


def _fmt_ms(x: float) -> str:
    return f"{x:.3g}" if x < 100 else f"{x:.0f}"


def _jsonable(o):
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.generic):
        return _jsonable(o.item())
    return o


def main(out: str | Path | None = None, quick: bool = False, rounds: int | None = None,
         batch_n: int | None = None) -> dict:
    """Run the benchmark, print the tables, write ``out``/bench.md and bench.json if given.
    Returns the results as a dict (``rows``, ``reference``, ``build``, ``batch``, ``md``)."""
    rounds = rounds if rounds is not None else (1 if quick else 5)
    batch_n = batch_n if batch_n is not None else (6 if quick else 200)
    scan_values = SCAN_QUICK if quick else SCAN_FULL
    t_all = time.perf_counter()
    print(f"bxopt bench: {rounds} round(s), batch {batch_n}, {'quick' if quick else 'full'} scans")

    # ---- cases and the reference check
    cases, skipped = [], []
    for _key, _label, factory in CASE_SLOTS:
        cases.append(factory())
    ref_info = []
    for c in cases:
        r = integrate(c.model, c.p, c.x0, c.grid, *BX_TIGHT)
        e_max, e_end = errors(c, Out(r["x"][:, PHI_IDX], r["stats"]["nfevals"], 0.0))
        ref_info.append({"case": c.label, "bx_tight_vs_ref_max": e_max, "bx_tight_vs_ref_end": e_end,
                         "agree": e_max < 1e-2 * TARGET})
        print(f"  reference check {c.label}: bxopt reltol {BX_TIGHT[0]:g} vs DOP853 {REF_RTOL:g}: "
              f"max {e_max:.1e} rad, end {e_end:.1e} rad")
        if e_max >= 1e-2 * TARGET:
            print(f"  WARNING: the two tight solutions of {c.label} differ by {e_max:.1e} rad, "
                  f"more than 1 % of the target; the errors below are not trustworthy")

    # ---- settings: scans (also the warm-up)
    picked: dict[tuple[str, str], dict] = {}
    for c in cases:
        for m in METHODS:
            if m.same_as:
                v = picked[(c.key, m.same_as)]["setting"]
                o = m.run(c, v)
                e_max, e_end = errors(c, o)
                picked[(c.key, m.key)] = {"setting": v, "met": e_max <= TARGET, "scan": [], "out": o,
                                          "err_max": e_max, "err_end": e_end, "picked": True}
                if m.key.endswith("_jit"):   # compiled code against the same method uncompiled
                    ref_o = picked[(c.key, m.same_as)]["out"]
                    picked[(c.key, m.key)]["jit_vs_nojit_max_diff"] = float(np.max(np.abs(o.phi - ref_o.phi)))
                    if o.nfev == 0:          # erk keeps no statistics when compiled: the same run's count
                        o.nfev = ref_o.nfev
            elif m.kind == "fixed":
                o = m.run(c, m.fixed)
                e_max, e_end = errors(c, o)
                picked[(c.key, m.key)] = {"setting": m.fixed, "met": e_max <= TARGET, "scan": [], "out": o,
                                          "err_max": e_max, "err_end": e_end, "picked": False}
            else:
                vals = scan_values if m.kind == "tol" else H_SCAN
                v, met, scan, o = pick(c, m, vals)
                e_max, e_end = errors(c, o)
                picked[(c.key, m.key)] = {"setting": v, "met": met, "scan": scan, "out": o,
                                          "err_max": e_max, "err_end": e_end, "picked": True}
            d = picked[(c.key, m.key)]
            print(f"  {c.label:22s} {m.label:42s} {setting_text(m, d['setting'], d['met'], d['picked']):44s} "
                  f"err {_fmt_e(d['err_max'])}")

    # ---- timed rounds, interleaved
    times: dict[tuple[str, str], list[float]] = {k: [] for k in picked}
    extras: dict[tuple[str, str], list[dict]] = {k: [] for k in picked}
    for r in range(rounds):
        order = METHODS[r % len(METHODS):] + METHODS[:r % len(METHODS)]
        for c in cases:
            for m in order:
                o = m.run(c, picked[(c.key, m.key)]["setting"])
                times[(c.key, m.key)].append(o.wall * 1e3)
                extras[(c.key, m.key)].append(o.extra)
        print(f"  round {r + 1}/{rounds} done")

    rows = []
    for c in cases:
        base = statistics.median(times[(c.key, BASE_KEY)])
        for m in METHODS:
            d = picked[(c.key, m.key)]
            ms = statistics.median(times[(c.key, m.key)])
            o = d["out"]
            row = {"case": c.label, "method": m.label, "key": m.key,
                   "setting": setting_text(m, d["setting"], d["met"], d["picked"]),
                   "setting_value": d["setting"], "met": bool(d["met"]),
                   "err_max": d["err_max"], "err_end": d["err_end"], "ms": ms,
                   "ms_all": times[(c.key, m.key)], "ms_min": min(times[(c.key, m.key)]), "nfev": int(o.nfev),
                   "ratio": ms / base,
                   "scan": d["scan"]}
            for k in ("nsteps", "njev"):
                if k in o.extra:
                    row[k] = o.extra[k]
            if m.key in ("bx_int", "bx_jit"):
                row["idas_wall_ms_median"] = statistics.median(e["idas_wall_ms"] for e in extras[(c.key, m.key)])
            if (m.key, c.key, d["setting"]) in JIT_COMPILE_MS and m.key.endswith("_jit"):
                row["jit_compile_ms"] = JIT_COMPILE_MS[(m.key, c.key, d["setting"])]
            if "jit_vs_nojit_max_diff" in d:
                row["jit_vs_nojit_max_diff"] = d["jit_vs_nojit_max_diff"]
            rows.append(row)

    print("  hybrid three-function run ...")
    hyb = hybrid(rounds if quick else 3 * rounds, quick)     # a short case: more rounds for its median
    # ---- build times and batch
    f1 = next(c for c in cases if c.key == "f1")
    rt_f1 = picked[("f1", "bx_int")]["setting"]
    print("  cold build in fresh processes ...")
    build = build_times(1 if quick else min(rounds, 5), rt_f1)
    build_cx = build_times_compiled(1 if quick else min(rounds, 3))
    print(f"  batch of {batch_n} perturbed birds ...")
    bat = batch(f1, rt_f1, batch_n)
    rt_jo = picked[("f1", "jo_int")]["setting"]
    print(f"  batch of {batch_n} perturbed birds, joint-ode + jit ...")
    bat_jo = batch_joint_ode(f1, rt_jo, batch_n, rt_f1, scan_values)
    n_cx = 5 * batch_n
    rt_cx = next(r for r in hyb["rows"] if r["key"] == "cx_sim")["setting"]
    print(f"  batch of {n_cx} full hybrid runs, compiled ...")
    bat_cx = batch_compiled(n_cx, rt_cx)
    rt_cx1 = picked[("f1", "cx_sim")]["setting"]
    print(f"  batch of {n_cx} F1 free-chain runs, compiled ...")
    bat_cx1 = batch_compiled(n_cx, rt_cx1, kind="f1")

    # ---- tables
    md = ["# bxopt benchmark", "",
          f"Command: `python -m studies.bench.bench{' --quick' if quick else ''} --rounds {rounds} --batch {batch_n}`. "
          f"Machine: {platform.machine()}, {n_cores()} cores, Python {platform.python_version()}, "
          f"casadi {casadi.__version__}, numpy {np.__version__}, scipy {scipy.__version__}.", "",
          f"Error = max |phi_i - phi_i,ref| (i = 1..4, rad) over the whole trajectory (1 ms output grid; "
          f"RK5 at its own steps) and at the end. Reference: the numpy model of studies/bench/peers/reference.py with "
          f"scipy DOP853 at rtol {REF_RTOL:g}, atol {REF_ATOL:g}. Target of the scans: <= {TARGET:g} rad, "
          f"atol = rtol x {ATOL_FACTOR:g}; the pick is the loosest value meeting it whose next tighter value "
          f"meets it too. Time: median of {rounds} interleaved round(s), ms per run "
          f"(bxopt compiled simulate(): the whole call with solver.formulation = \"compiled\", the engine's "
          f"libraries cached; compiled engine run(): its integrator call alone (our Dormand-Prince 5(4) in C on "
          f"the joint-angle ODE, outputs on the grid); bxopt integrate(): the IDAS call with the model and integrator "
          f"built and cached; simulate(): the whole call, DAE; joint-ode integrate(): the CVODES call of "
          f"bxopt.model.joint_ode's joint-angle ODE on [phi, dphi, W], built and cached, Adams-Moulton with functional "
          f"iteration; jit rows: the same integrators with their functions compiled (gcc; -O2 IDAS, -O3 joint-ode), "
          f"at the setting picked by the uncompiled row's scan, compile time listed below). "
          f"x bxopt = time / bxopt compiled simulate() time of the same case (> 1: slower than bxopt's whole run). "
          f"rhs evals: the engine's right-hand side evaluations for the compiled rows, IDAS residual evaluations "
          f"for the DAE (Jacobians by AD, not included), CVODES right-hand side evaluations for the joint-ode rows, "
          f"ReferenceModel.rhs calls for scipy (finite-difference Jacobians included) and RK5.", "",
          "| case | method | setting | max err (rad) | end err (rad) | median ms | min ms | rhs evals | x bxopt |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        md.append(f"| {row['case']} | {row['method']} | {row['setting']} | {_fmt_e(row['err_max'])} | "
                  f"{_fmt_e(row['err_end'])} | {_fmt_ms(row['ms'])} | {_fmt_ms(row['ms_min'])} | {row['nfev']} | "
                  f"{row['ratio']:.2f} |")
    for r in hyb["rows"]:
        st = (f"h = {r['setting'] * 1e3:.3g} ms (fixed)" if r["kind"] == "rk5" else
              f"{'reltol' if r['kind'] == 'bx' else 'rtol'} {r['setting']:.2g}, "
              f"{'abstol' if r['kind'] == 'bx' else 'atol'} {r['setting'] * ATOL_FACTOR:.2g} "
              f"({'scan pick' if r['met'] else 'NOT MET: best of scan'})")
        md.append(f"| {hyb['case']} | {r['method']} | {st} | {_fmt_e(r['err_max'])} | {_fmt_e(r['err_end'])} | "
                  f"{_fmt_ms(r['ms'])} | {_fmt_ms(r['ms_min'])} | {r['nfev']} | {r['ratio']:.2f} |")
    md += ["", "jit compile (first construction of the compiled integrator at the row's setting; not in the "
           "timed runs) and the compiled runs' largest difference from the uncompiled ones:", "",
           "| case | method | compile ms | max abs diff (rad) |", "| --- | --- | --- | --- |"]
    for row in rows:
        if "jit_compile_ms" in row:
            md.append(f"| {row['case']} | {row['method']} | {row['jit_compile_ms']:.0f} | "
                      f"{row.get('jit_vs_nojit_max_diff', float('nan')):.1e} |")
    md += ["", "Reference check (bxopt integrate() at reltol "
           f"{BX_TIGHT[0]:g}, abstol {BX_TIGHT[1]:g} against the DOP853 reference):", ""]
    for ri in ref_info:
        md.append(f"- {ri['case']}: max {_fmt_e(ri['bx_tight_vs_ref_max'])} rad, end "
                  f"{_fmt_e(ri['bx_tight_vs_ref_end'])} rad ({'agree' if ri['agree'] else 'DISAGREE'})")
    md += ["", "Scans (setting: max err), loose to tight:", ""]
    for c in cases:
        for m in METHODS:
            d = picked[(c.key, m.key)]
            if d["scan"]:
                unit = 1e3 if m.kind == "h" else 1.0
                md.append(f"- {c.label}, {m.label}: " + ", ".join(
                    f"{s['setting'] * unit:.2g}{' ms' if m.kind == 'h' else ''}: {_fmt_e(s['err_max'])}"
                    for s in d["scan"]))
    md += ["", f"Model build (F1 spec, reltol {rt_f1:.2g}; fresh `python -c` process, median of "
           f"{build['repeats']}):", "", "| what | ms |", "| --- | --- |"]
    for k, label in BUILD_ROWS:
        md.append(f"| {label} | {build[k]:.3g} |")
    md.append(f"| whole fresh process (python start to exit) | {build['process_ms']:.0f} |")
    md += ["", f"Batch: {bat['n']} F1 runs, masses and lengths x U(0.9, 1.1) (seed {bat['seed']}), "
           f"init + integrate() at reltol {bat['rtol']:.2g}; {bat['failed']} failed; pool results equal the "
           f"loop's to {bat['pool_vs_loop_max_abs_diff']:.1e} rad; final angles spread over the birds "
           f"{bat['final_phi_spread_rad']:.2g} rad.", "",
           "| mode | workers | wall s | runs/s |", "| --- | --- | --- | --- |",
           f"| one core, loop | 1 | {bat['loop_s']:.2f} | {bat['loop_runs_per_s']:.0f} |",
           f"| all cores, spawn Pool (after start-up) | {bat['cores']} | {bat['pool_map_s']:.2f} | "
           f"{bat['pool_runs_per_s']:.0f} |",
           f"| all cores, incl. pool start-up {bat['pool_startup_s']:.2f} s | {bat['cores']} | "
           f"{bat['pool_startup_s'] + bat['pool_map_s']:.2f} | {bat['pool_runs_per_s_with_startup']:.0f} |", ""]
    bj = bat_jo
    md += [f"Batch, joint-ode + jit: the same {bj['n']} birds, CVODES call on [phi, dphi, W] from the joint state at "
           f"reltol {bj['rtol']:.2g}, final angles returned; {bj['failed']} failed; pool results equal the loop's to "
           f"{bj['pool_vs_loop_max_abs_diff']:.1e} rad. Tolerance: the loosest scan value from the nominal bird's "
           f"pick ({bj['rtol_nominal_pick']:.2g}) on at which the final angles of the first {bj['compared_birds']} "
           f"birds are within {TARGET:g} rad of IDAS at reltol {BX_TIGHT[0]:g} ("
           + ", ".join(f"{x['rtol']:.2g}: {_fmt_e(x['final_err_max'])}" for x in bj["tol_scan"])
           + f"); error at it {bj['final_err_vs_tight_max']:.1e} rad (the DAE batch at reltol {bj['dae_rtol']:.2g}: "
           f"{bj['dae_batch_final_err_vs_tight_max']:.1e} rad). The built JointODE is shipped once per worker "
           f"(spawn Pool initializer), which compiles its integrator (in the start-up); the compile in this "
           f"process took {bj['compile_s']:.2f} s (not in the loop's time).", "",
           "| mode | workers | wall s | runs/s |", "| --- | --- | --- | --- |",
           f"| one core, loop | 1 | {bj['loop_s']:.3f} | {bj['loop_runs_per_s']:.0f} |",
           f"| spawn Pool (after start-up) | {bj['workers']} | {bj['pool_map_s']:.3f} | {bj['pool_runs_per_s']:.0f} |",
           f"| spawn Pool, incl. start-up {bj['pool_startup_s']:.2f} s | {bj['workers']} | "
           f"{bj['pool_startup_s'] + bj['pool_map_s']:.2f} | {bj['pool_runs_per_s_with_startup']:.0f} |", ""]
    rc = hyb["reference_check"]
    md += [f"Hybrid run: reference bxopt DAE at reltol 1e-11 (events {', '.join(hyb['reference_events'])}); the "
           f"numpy peer at rtol 1e-11 (DOP853) agrees with it to {_fmt_e(rc['max'])} rad over {rc['samples']} output "
           f"samples (events {', '.join(hyb['peer_events'])}). A row meets the target when its error is <= "
           f"{TARGET:g} rad and its contact events are the reference's. rhs evals: the engine's right-hand side "
           f"(compiled row), IDAS residuals (DAE row), the peer's rhs calls (scipy's finite-difference Jacobians "
           f"included) for the others. Its rows' times: median of {len(hyb['rows'][0]['ms_all'])} interleaved "
           f"rounds. Scans (setting: max err):", ""]
    for r in hyb["rows"]:
        if r["scan"]:
            md.append(f"- {r['method']}: " + ", ".join(f"{x['setting']:.2g}: {_fmt_e(x['err_max'])}"
                                                      for x in r["scan"]))
    md.append("")
    md += ["Compiled engine build (`solver.formulation = \"compiled\"`; fresh `python -c` processes; cold: an "
           "empty cache directory, every spec of the scenario generated and compiled, in parallel; cached: a "
           "fresh process on the filled directory, the libraries loaded; medians):", "",
           "| case | cache | specs | import ms | build/load ms | first simulate() ms | second simulate() ms |",
           "| --- | --- | --- | --- | --- | --- | --- |"]
    for b in build_cx:
        md.append(f"| {b['case']} | {b['mode']} | {b['n_specs']} | {b['import_ms']:.0f} | {b['build_ms']:.3g} | "
                  f"{b['first_run_ms']:.3g} | {b['second_run_ms']:.3g} |")
    for bc in (bat_cx, bat_cx1):
        md += ["", f"Batch, compiled: {bc['n']} full runs of {bc['case']} ({bc['perturbation']}, seed "
               f"{bc['seed']}, reltol {bc['rtol']:.2g}) by `bxopt.batch.run_batch`, whole `simulate` + the default "
               f"summary per run, records streamed to JSON lines: {bc['ok']} ok, {bc['invalid']} invalid input, "
               f"{bc['failed']} failed; peak toe force {bc['peak_F_toe_range_N'][0]:.1f}.."
               f"{bc['peak_F_toe_range_N'][1]:.1f} N; pool results equal the loop's to "
               f"{bc['pool_vs_loop_max_abs_diff_N']:.1e} N. Memory of this process (RSS) before / after "
               f"{bc['small_n']} / after {bc['n']} streamed runs: {bc['rss_mb']['before']:.0f} / "
               f"{bc['rss_mb']['after_n_over_5']:.0f} / {bc['rss_mb']['after_n']:.0f} MB.",
               "", "| mode | workers | wall s | runs/s |", "| --- | --- | --- | --- |",
               f"| one core, loop | 1 | {bc['loop_s']:.2f} | {bc['loop_runs_per_s']:.0f} |",
               f"| spawn pool of run_batch, incl. start-up | {bc['workers']} | {bc['pool_s']:.2f} | "
               f"{bc['pool_runs_per_s_with_startup']:.0f} |",
               f"| started ProcessPoolExecutor (start-up {bc['warm_startup_s']:.2f} s not included) | "
               f"{bc['workers']} | {bc['warm_s']:.2f} | {bc['warm_runs_per_s']:.0f} |", ""]
    wall = time.perf_counter() - t_all
    md.append(f"Benchmark wall time {wall:.1f} s.")
    text = "\n".join(md) + "\n"
    print()
    print(text)

    res = {"rows": rows, "skipped": skipped, "hybrid": hyb, "reference": ref_info, "build": build, "batch": bat,
           "batch_joint_ode": bat_jo, "build_compiled": build_cx, "batch_compiled": bat_cx,
           "batch_compiled_f1": bat_cx1,
           "meta": {"rounds": rounds, "batch": batch_n, "quick": quick, "target_rad": TARGET,
                    "atol_factor": ATOL_FACTOR, "ref": {"method": "DOP853", "rtol": REF_RTOL, "atol": REF_ATOL},
                    "machine": platform.machine(), "cores": n_cores(), "python": platform.python_version(),
                    "casadi": casadi.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
                    "wall_s": wall},
           "md": text}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "bench.md").write_text(text)
        (out / "bench.json").write_text(json.dumps(_jsonable({k: v for k, v in res.items() if k != "md"}),
                                                   indent=1) + "\n")
        print(f"wrote {out / 'bench.md'} and {out / 'bench.json'}")
    return res


def cli(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Benchmark bxopt against peers at matched accuracy.")
    ap.add_argument("--rounds", type=int, default=None, help="interleaved timing rounds (default 5; quick 1)")
    ap.add_argument("--batch", type=int, default=None, help="perturbed-bird batch size (default 200; quick 6)")
    ap.add_argument("--quick", action="store_true", help="1 round, small batch, decade scans (smoke test)")
    ap.add_argument("--out", nargs="?", const="results/bench", default=None,
                    help="also write bench.md and bench.json to this directory (default results/bench)")
    a = ap.parse_args(argv)
    main(out=a.out, quick=a.quick, rounds=a.rounds, batch_n=a.batch)


if __name__ == "__main__":
    cli()
