"""Benchmark: bxopt (CasADi DAE + IDAS) against peers at matched accuracy.

Command (from the repository root)::

    python -m studies.bench.bench [--rounds 5] [--batch 200] [--quick] [--out [DIR]]

What is measured, in one process:

* Cases: "F1 free chain 0.3 s" (Table 4-2's F-1 scenario, duration 0.3 s), "SF2b"
  (the shackle turning at 8.73 rad/s from 30 deg to vertical, from the F-1 start angles),
  and the full Table 4-2 run "F1 -> SF2a -> SF2b with contact" (``hybrid``; bxopt only,
  against a bxopt reference at reltol 1e-11, since the numpy reference has no contact).
* Reference: the independent numpy model of ``bxopt.reference`` integrated by scipy DOP853
  at rtol 1e-12, atol 1e-13 on the case's output grid (1 ms). bxopt's ``integrate`` at
  reltol 1e-12 / abstol 1e-14 is run against it and the difference printed (both must agree
  far below the 1e-6 rad target, else a warning is printed).
* Error of a run: the largest absolute joint-angle error (phi1..phi4, rad) over the whole
  output trajectory, and the one at the end, against the reference.
* Methods: bxopt ``integrate(...)`` (the IDAS call only; the model and the integrator are
  built and cached before timing) and the whole ``bxopt.simulate(scenario)``, both at the
  loosest reltol (abstol = reltol * 1e-2) of a scan that meets <= 1e-6 rad; the same
  ``integrate`` with ``jit=True`` at that reltol; the joint-angle ODE of ``bxopt.fast``
  (the CVODES call on [phi, dphi, W] only, built and cached) with its own scan, and the
  same compiled (jit) at its pick. A compiled integrator computes what the uncompiled
  one does (the table lists the largest difference) so it takes the uncompiled row's
  pick instead of a scan of compiles (~1 s each); the compile time is listed apart; scipy
  ``solve_ivp`` LSODA, DOP853 and Radau on the reference model's numpy right-hand side,
  each at the loosest rtol (atol = rtol * 1e-2) of the same scan meeting 1e-6 rad; the
  thesis's fixed-step RK5 at h = 0.4 ms (its error is what it is), and for information
  at the largest h of a scan that meets 1e-6 rad. "Loosest" means: the first value, going
  from loose to tight, that meets the target and whose next tighter value meets it too.
* Timing: interleaved rounds; in every round every method runs once per case (the order of
  the methods rotates from round to round); the table gives the median wall time. The
  scan runs are the warm-up and are not timed into the table.
* Right-hand-side evaluations: IDAS residual evaluations (``nfevals``; IDAS's Jacobians come
  from CasADi AD and are counted separately, ``njev`` in the JSON) for bxopt;
  ``ReferenceModel.rhs`` calls for the peers (scipy's finite-difference Jacobians of LSODA
  and Radau included).
* Model build: cold in a fresh ``python -c`` process (import, ``build_model``, first
  integrator construction, first and second run) and cached (second calls in that process).
* Batch: N birds with masses and lengths perturbed by a uniform +-10 % (fixed seed; the
  rod and body inertias recomputed from them), F1 case, bxopt ``init`` + ``integrate`` per
  run, on one core (a loop) and on all cores (a spawn ``multiprocessing.Pool`` whose
  initializer receives the built model once per worker). The same birds by the joint-ode
  + jit path (one CVODES call per run from the joint state), on one core and on a pool
  of 2 workers, each receiving the built JointODE once and compiling its integrator in
  the initializer; runs/s with and without the pool's start-up.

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
from bxopt import fast
from bxopt import kinematics as kin
from bxopt.params import Phase, Scenario
from bxopt.reference import ReferenceModel, rk5_thesis, solve_scipy
from bxopt.simulate import build_model, integrate, model_spec, output_grid, pack_params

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


def hybrid(rounds: int, quick: bool) -> dict:
    """The three-function run of Table 4-2 with contact events (bxopt only: the numpy
    reference has no contact). Error: max |phi_i - phi_i,ref| over the samples common to
    the run and a bxopt reference at reltol 1e-11 (event samples sit at slightly different
    times, so only the regular output times are compared), and at the end."""
    base = bxopt.load_scenario(HYBRID_TOML)

    def run(rt):
        sc = replace(base, solver=replace(base.solver, reltol=rt, abstol=rt * ATOL_FACTOR))
        t0 = time.perf_counter()
        tr = bxopt.simulate(sc)
        return tr, time.perf_counter() - t0

    ref, _ = run(1e-11)
    keyr = {(ph, round(t, 9)): i for i, (ph, t) in enumerate(zip(ref.phase, ref.t))}

    def err(tr):
        idx = [(i, keyr[(ph, round(t, 9))]) for i, (ph, t) in enumerate(zip(tr.phase, tr.t))
               if (ph, round(t, 9)) in keyr]
        a = np.array([i for i, _ in idx])
        b = np.array([j for _, j in idx])
        d = np.max([np.abs(tr[f"phi{k}"][a] - ref[f"phi{k}"][b]) for k in (1, 4)], axis=0)
        return float(np.max(d)), float(d[-1]), len(idx)

    picked, scan = None, []
    for rt in ([1e-5, 1e-7, 1e-9] if quick else [1e-5, 10 ** -5.5, 1e-6, 10 ** -6.5, 1e-7, 10 ** -7.5, 1e-8]):
        tr, _ = run(rt)
        e_max, e_end, n = err(tr)
        scan.append({"rtol": rt, "err_max": e_max})
        if e_max <= TARGET and picked is None:
            picked = (rt, e_max, e_end, n)
    if picked is None:
        picked = (scan[-1]["rtol"], scan[-1]["err_max"], float("nan"), 0)
    rt = picked[0]
    walls = []
    for _ in range(rounds):
        tr, w = run(rt)
        walls.append(w * 1e3)
    return {"case": "F1 -> SF2a -> SF2b with contact (Table 4-2)", "rtol": rt, "err_max": picked[1],
            "err_end": picked[2], "compared_samples": picked[3], "ms": statistics.median(walls), "ms_all": walls,
            "events": [e["kind"] for e in tr.events], "nsteps": sum(int(p.stats.get("nsteps", 0)) for p in tr.phases),
            "scan": scan}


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
    """The joint-angle ODE (``bxopt.fast``): the integrator call only (CVODES unless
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


def run_bx_simulate(c: Case, rtol: float) -> Out:
    sc = _scenario_tol(c, rtol)
    t0 = time.perf_counter()
    tr = bxopt.simulate(sc)
    wall = time.perf_counter() - t0
    if len(tr.t) != len(c.t) or float(np.abs(tr.t - c.t).max()) > 1e-12:
        raise RuntimeError(f"simulate() output grid differs from the bench's for {c.label}")
    phi = np.column_stack([tr[f"phi{i}"] for i in range(1, 5)])
    nfev = sum(int(ph.stats.get("nfevals", 0)) for ph in tr.phases)
    return Out(phi, nfev, wall, extra={"nsteps": sum(int(ph.stats.get("nsteps", 0)) for ph in tr.phases)})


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
        s = (f"reltol {v:.2g}, abstol {v * ATOL_FACTOR:.2g}" if m.key.startswith("bx")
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
from bxopt.simulate import build_model, integrate, model_spec, output_grid, pack_params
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
from bxopt import fast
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
        base = statistics.median(times[(c.key, "bx_int")])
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
    hyb = hybrid(rounds, quick)
    # ---- build times and batch
    f1 = next(c for c in cases if c.key == "f1")
    rt_f1 = picked[("f1", "bx_int")]["setting"]
    print("  cold build in fresh processes ...")
    build = build_times(1 if quick else min(rounds, 5), rt_f1)
    print(f"  batch of {batch_n} perturbed birds ...")
    bat = batch(f1, rt_f1, batch_n)
    rt_jo = picked[("f1", "jo_int")]["setting"]
    print(f"  batch of {batch_n} perturbed birds, joint-ode + jit ...")
    bat_jo = batch_joint_ode(f1, rt_jo, batch_n, rt_f1, scan_values)

    # ---- tables
    md = ["# bxopt benchmark", "",
          f"Command: `python -m studies.bench.bench{' --quick' if quick else ''} --rounds {rounds} --batch {batch_n}`. "
          f"Machine: {platform.machine()}, {n_cores()} cores, Python {platform.python_version()}, "
          f"casadi {casadi.__version__}, numpy {np.__version__}, scipy {scipy.__version__}.", "",
          f"Error = max |phi_i - phi_i,ref| (i = 1..4, rad) over the whole trajectory (1 ms output grid; "
          f"RK5 at its own steps) and at the end. Reference: the numpy model of bxopt/reference.py with "
          f"scipy DOP853 at rtol {REF_RTOL:g}, atol {REF_ATOL:g}. Target of the scans: <= {TARGET:g} rad, "
          f"atol = rtol x {ATOL_FACTOR:g}; the pick is the loosest value meeting it whose next tighter value "
          f"meets it too. Time: median of {rounds} interleaved round(s), ms per run "
          f"(bxopt integrate(): the IDAS call with the model and integrator built and cached; simulate(): "
          f"the whole call; joint-ode integrate(): the CVODES call of bxopt.fast's joint-angle ODE on "
          f"[phi, dphi, W], built and cached, Adams-Moulton with functional iteration; jit rows: the same "
          f"integrators with their functions compiled (gcc; -O2 IDAS, -O3 joint-ode), at the setting picked by the "
          f"uncompiled row's scan, compile time listed below). "
          f"x bxopt = time / bxopt integrate() time of the same case (> 1: slower than bxopt). "
          f"rhs evals: IDAS residual evaluations for bxopt (Jacobians by AD, not included), CVODES right-hand "
          f"side evaluations for the joint-ode rows, "
          f"ReferenceModel.rhs calls for scipy (finite-difference Jacobians included) and RK5.", "",
          "| case | method | setting | max err (rad) | end err (rad) | median ms | min ms | rhs evals | x bxopt |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        md.append(f"| {row['case']} | {row['method']} | {row['setting']} | {_fmt_e(row['err_max'])} | "
                  f"{_fmt_e(row['err_end'])} | {_fmt_ms(row['ms'])} | {_fmt_ms(row['ms_min'])} | {row['nfev']} | "
                  f"{row['ratio']:.2f} |")
    md.append(f"| {hyb['case']} | bxopt simulate() (whole, events) | reltol {hyb['rtol']:.2g} (scan pick) | "
              f"{_fmt_e(hyb['err_max'])} | {_fmt_e(hyb['err_end'])} | {_fmt_ms(hyb['ms'])} | "
              f"{_fmt_ms(min(hyb['ms_all']))} | - | 1.00 |")
    md.append("| (same) | scipy / thesis RK5 | - (the numpy reference has no contact model) | - | - | - | - | - | - |")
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
    md += [f"Hybrid run: error against bxopt at reltol 1e-11 over {hyb['compared_samples']} common output "
           f"samples; events {', '.join(hyb['events'])}; {hyb['nsteps']} IDAS steps; scan (rtol: max err): "
           + ", ".join(f"{x['rtol']:.2g}: {_fmt_e(x['err_max'])}" for x in hyb["scan"]) + ".", ""]
    wall = time.perf_counter() - t_all
    md.append(f"Benchmark wall time {wall:.1f} s.")
    text = "\n".join(md) + "\n"
    print()
    print(text)

    res = {"rows": rows, "skipped": skipped, "hybrid": hyb, "reference": ref_info, "build": build, "batch": bat,
           "batch_joint_ode": bat_jo,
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
