"""``optimize(problem) -> OptResult``: global stage, gradient-based polish, verification.

1. Global stage (``solver.global``): CMA-ES (the ``cma`` package) or a coarse scan over the
   box, each point a simulation on the compiled engine (the DAE if no C compiler), the
   objective of ``objectives.trajectory_peak`` (worst bird) plus a penalty on violated
   constraints. Its best ``solver.starts`` distinct points seed the polish.
2. Polish, per start: the NLP of ``transcription`` along the mode sequences of a DAE
   simulation at the start, solved by the ``solver.nlp`` entry of ``NLP_SOLVERS`` (IPOPT,
   or CasADi's SQP with qpOASES; exact first derivatives by IDAS forward sensitivities,
   limited-memory Hessian); then every bird is re-simulated at the result (or, when that
   is not taken, at the best earlier iterate that meets every constraint). When a
   re-simulated sequence (events and their times) differs from the NLP's, or the re-simulated peak
   differs from the NLP's by more than ``solver.peak_rtol``, the NLP is rebuilt there
   and solved again (at most ``solver.outer_rounds`` rounds; each is reported).
3. The best verified result (lowest re-simulated peak with every constraint holding)
   is returned, with the constraint values and multipliers, the solver's status and
   iterations, the outer rounds, the global stage and the counts of simulations.

An infeasible problem raises ``InfeasibleError`` naming the constraint; a failing NLP
solver raises ``OptimizeError`` saying what to try.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..backends.compiled import compiler
from ..backends.idas import quiet_streams
from ..errors import InputError, SolverError
from ..gradients import DifferentiableRun, apply_design, design_value
from ..simulate import simulate
from .objectives import objective, over_birds, tail_level, trajectory_peak
from .parallel import JointGraph, workers_for
from .problem import Problem
from .transcription import run_channels, transcribe

#: A violated constraint's weight in the global stage's penalty (N per unit of the
#: group's violation: s of cycle time, N m of torque, rad of end angle).
PENALTY = 1e3
#: Largest accepted constraint violation at a reported optimum (the NLP's scaled units:
#: mm, N, ms, s, N m, rad), IPOPT's constr_viol_tol.
FEAS_TOL = 1e-6
#: A re-simulated event and the NLP's switching time count as the same event within this, s
#: (the NLP meets its switching conditions to ~1e-6 mm or N, i.e. ~1e-8 s; samples are ~1 ms apart).
EVENT_TIME_TOL = 1e-4
#: Two peak terms count as both active (the optimum on a kink) within this relative gap.
KINK_RTOL = 1e-4
#: Further global-stage points tried when a start cannot be polished (a chattering
#: sequence, an IDAS failure), beyond ``solver.starts``.
MAX_SPARE_STARTS = 4


def _ipopt(so) -> tuple[str, dict]:
    """IPOPT with its own defaults on the NLP in s and N (unscaled): measured on the thesis
    run's three birds (table4-2_three_birds.toml) 9 iterations, 47.6 s, where the scaled NLP
    took 30 without converging, and 16 (86.8 s) with a warm start's barrier (mu_init 1e-5,
    bounds pushed 1e-8). On the machine cycle it backs off into the interior from the
    feasible start (3300 epigraph terms lift s by about their number x mu): use "sqp" there."""
    return "ipopt", {"ipopt.hessian_approximation": "limited-memory", "ipopt.max_iter": so.max_iter,
                     "ipopt.tol": so.tol, "ipopt.constr_viol_tol": FEAS_TOL, "ipopt.print_level": 0,
                     "ipopt.sb": "yes"}


def _sqp(so) -> tuple[str, dict]:
    """CasADi's SQP (line search on a merit function, limited-memory BFGS) with qpOASES's
    active-set QPs: from a feasible start with the epigraph's terms active it keeps them
    active instead of backing off into the interior; on the machine cycle's three birds 10
    iterations took the worst peak from 51.95 to 47.35 N re-simulated, where IPOPT's 15 reached
    50.69 N (studies/problems/cycle_three_birds.toml, trust 0.05; both on the scaled NLP,
    IPOPT with a warm start's barrier). The NLP scaled (``transcribe(scaled=True)``)."""
    return "sqpmethod", {"hessian_approximation": "limited-memory", "qpsol": "qpoases",
                         "qpsol_options": {"printLevel": "none", "error_on_fail": False},
                         "max_iter": so.max_iter, "tol_du": so.tol, "tol_pr": FEAS_TOL, "print_header": False,
                         "print_iteration": False, "print_status": False, "error_on_fail": False}


#: The polish's NLP solvers by ``solver.nlp``: (options builder, whether the NLP is scaled,
#: the name in messages), each as measured (their docstrings).
NLP_SOLVERS = {"ipopt": (_ipopt, False, "IPOPT"), "sqp": (_sqp, True, "SQP")}
#: The solver's iterates re-simulated, best objective first, when its last point is not taken.
MAX_ITERATE_TRIES = 2


class _Iterates(ca.Callback):
    """The NLP solver's iteration callback: keeps every iterate's x, objective and g (NLP units)."""

    def __init__(self, nx: int, ng: int) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng = nx, ng
        self.rows: list[tuple[np.ndarray, float, np.ndarray]] = []
        self.construct("iterates", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        self.rows.append((np.asarray(arg[0], dtype=float).ravel(), float(arg[1]),
                          np.asarray(arg[2], dtype=float).ravel()))
        return [0]


def _best_iterate(problem: Problem, tr, rows, tried: np.ndarray, ev_start: dict, dae_bases, counter) -> tuple | None:
    """The best of the solver's earlier iterates that meets every constraint (as its last point
    must) and whose re-simulation is below the start's peak: (index, x, g, evaluation), or
    None. Tried best objective first, at most MAX_ITERATE_TRIES re-simulations."""
    if not rows or not ev_start["feasible"]:
        return None
    f0 = rows[0][1]
    ok = []
    for k, (x, f, g) in enumerate(rows[1:], start=1):
        viol = max(rec["max_violation"] for rec in _group_report(tr, g, 0 * g).values())
        if viol <= 1e3 * FEAS_TOL and f < f0 and not np.array_equal(tr.design(x), tried):
            ok.append((f, k))
    for _, k in sorted(ok)[:MAX_ITERATE_TRIES]:
        x, _, g = rows[k]
        ev = evaluate_design(problem, dae_bases, tr.design(x))
        counter.sims["verify"] += len(dae_bases)
        if ev["feasible"] and ev["peak"] < ev_start["peak"]:
            return k, x, g, ev
    return None


class InfeasibleError(InputError):
    """The problem has no feasible point IPOPT could find: names the constraint."""


class OptimizeError(RuntimeError):
    """IPOPT failed: says what to try."""


@dataclass
class OptResult:
    """What ``optimize`` found; ``to_json`` is optimum.json (no timings)."""

    names: list[str]
    design: dict[str, float]
    base_design: dict[str, float]
    objective: str
    unit: str
    peak_nlp: float
    peak_sim: float
    peak_base: float
    birds: list[dict]
    constraints: dict
    ipopt: dict
    rounds: list[dict]
    history: list[dict]
    global_stage: dict
    counts: dict
    agreement_rel: float
    sequence_agrees: bool
    smooth_gap: float | None = None
    kink: dict | None = None
    tail: dict | None = None
    starts: list[dict] = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    trajectories: dict = field(default_factory=dict, repr=False)

    def to_json(self) -> dict:
        skip = {"timings", "trajectories"}
        return {k: v for k, v in self.__dict__.items() if k not in skip}


class _Counter:
    def __init__(self) -> None:
        self.sims = {"global": 0, "build": 0, "verify": 0, "map": 0}


def bird_runs(problem: Problem, formulation: str | None) -> list[tuple[str, dict]]:
    """The birds' scenario dicts on ``formulation`` (None: each file's own); on "dae" with
    the problem's solver.compiled_dae (the re-simulations and the NLP's integrators call the
    compiled DAE)."""
    out = []
    for label, raw in problem.bird_bases():
        raw = copy.deepcopy(raw)
        if formulation:
            raw.setdefault("solver", {})["formulation"] = formulation
        if formulation == "dae":
            raw["solver"]["compiled_dae"] = problem.solver.compiled_dae
        out.append((label, raw))
    return out


def _without_compiler(problem: Problem, log) -> Problem:
    """The problem to solve: solver.compiled_dae off, said once, where there is no C compiler."""
    if not problem.solver.compiled_dae or compiler() is not None:
        return problem
    log("no C compiler (cc or gcc on PATH, or $CC): the DAE runs in CasADi's virtual machine "
        "(solver.compiled_dae = false; slower Jacobians, the same numbers)")
    problem = copy.copy(problem)
    problem.solver = replace(problem.solver, compiled_dae=False)
    return problem


def _violations(problem: Problem, traj) -> dict[str, float]:
    """Constraint violations of one bird's simulated trajectory (0 where they hold)."""
    v = {}
    if problem.cycle_time is not None:
        v["cycle_time"] = max(0.0, float(traj.t[-1] - traj.t[0]) - problem.cycle_time)
    if problem.max_joint_torque is not None:
        m = max(float(np.max(np.abs(traj[c]))) for c in ("tau1", "tau2", "tau3", "tau4"))
        v["joint_torque"] = max(0.0, m - problem.max_joint_torque)
    if problem.end_theta_min_deg is not None:
        kinds = {p.name: p.kind for p in traj.phases}
        xy = np.array([kinds[n] != "SF2a" for n in traj.phase])
        th = float(np.asarray(traj["theta"])[xy][-1])
        v["end_theta"] = max(0.0, np.radians(problem.end_theta_min_deg) - th)
    return v


def evaluate_design(problem: Problem, bases: list[tuple[str, dict]], d: np.ndarray) -> dict:
    """Simulate every bird at design d: per bird (label, peak, time, sequence,
    violations, trajectory), the objective over the birds (``peak``: the worst bird's,
    or their tail mean with ``objective.percentile``), the worst and the penalized value."""
    obj = objective(problem.objective)
    birds = []
    for label, raw in bases:
        tr = simulate(apply_design(raw, dict(zip(problem.names, d))))
        pk, tp = trajectory_peak(obj, tr, problem.phases)
        seq = [(e["phase"], e["kind"]) for e in tr.events if e["kind"] in ("touchdown", "release")]
        birds.append({"bird": label, "peak": pk, "t_peak": tp, "sequence": seq, "violations": _violations(problem, tr),
                      "trajectory": tr})
    peaks = [b["peak"] for b in birds]
    value = over_birds(peaks, problem.percentile)
    viol = sum(sum(b["violations"].values()) for b in birds)
    return {"birds": birds, "peak": value, "worst": max(peaks), "penalized": value + PENALTY * viol,
            "feasible": viol <= 1e-9}


def _sequence_check(ev: dict, runs: list[DifferentiableRun], taus: list[np.ndarray]) -> tuple[bool, str]:
    """Whether every bird's re-simulation goes through the NLP's events: the same touch-downs
    and releases (``DifferentiableRun.sequence``) at the NLP's switching times, within
    EVENT_TIME_TOL (a grazing contact can keep the kinds and move a touch-down by tens of ms:
    the NLP's body passes the surface at a gap of ~0 where the simulator touches down).
    Returns (agrees, a note naming the first difference)."""
    for b, r, tau in zip(ev["birds"], runs, taus):
        names = [ph.name for ph in r.scenario.phases]
        want = [(names[k], kind) for k, kind in r.sequence]
        if b["sequence"] != want:
            return False, f"{b['bird']}: {len(b['sequence'])} events against the NLP's {len(want)}"
        tr = b["trajectory"]
        start = {p.name: p.t_start for p in tr.phases}
        located = []
        for e in tr.events:
            if e["kind"] not in ("touchdown", "release"):
                continue
            if located and e["kind"] == "release" and located[-1][0] == e["phase"] and located[-1][1] == e["t"]:
                continue                    # released at once: the touch-down's own event
            located.append((e["phase"], e["t"]))
        for (ph, t), (_, kind, _), tk in zip(located, r.events, np.asarray(tau, dtype=float)):
            if abs((t - start[ph]) - tk) > EVENT_TIME_TOL:
                return False, (f"{b['bird']}: {ph} {kind} at {t - start[ph]:.4f} s, the NLP's at {tk:.4f} s "
                               "phase-local")
    return True, ""


def tail_report(problem: Problem, ev: dict) -> dict:
    """The birds' distribution at one evaluated design: the tail mean (the objective),
    the percentile itself (numpy's linear interpolation between the birds), the tail's
    level t, the worst bird and the birds at or above t, N."""
    peaks = np.array([b["peak"] for b in ev["birds"]])
    q = problem.percentile
    level = tail_level(peaks, q)
    return {"tail_mean": float(ev["peak"]), "percentile_value": float(np.percentile(peaks, q)), "level": level,
            "worst": float(peaks.max()), "median": float(np.median(peaks)),
            "tail_birds": [b["bird"] for b in ev["birds"] if b["peak"] >= level]}


def _global_stage(problem: Problem, bases, counter: _Counter, log) -> tuple[list[np.ndarray], dict]:
    lo = np.array([v.lower for v in problem.variables])
    hi = np.array([v.upper for v in problem.variables])
    so = problem.solver
    hist: list[tuple[float, np.ndarray]] = []

    def f(u):
        d = lo + (hi - lo) * np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        counter.sims["global"] += len(bases)
        try:
            val = evaluate_design(problem, bases, d)["penalized"]
        except (SolverError, InputError, RuntimeError):
            val = 1e6
        hist.append((val, d))
        return val

    t0 = time.perf_counter()
    if so.global_stage == "cma":
        import cma

        u0 = np.clip((_start(problem) - lo) / (hi - lo), 0.0, 1.0)
        es = cma.CMAEvolutionStrategy(u0.tolist(), 0.3, {"bounds": [0.0, 1.0], "maxfevals": so.global_evals,
                                                         "seed": so.seed, "verbose": -9})
        if len(u0) == 1:
            raise InputError("solver.global", "CMA-ES needs at least two variables; use global = \"scan\"")
        while not es.stop():
            X = es.ask()
            es.tell(X, [f(x) for x in X])
    elif so.global_stage == "scan":
        k = len(lo)
        n = max(2, int(np.floor(so.global_evals ** (1.0 / k))))
        axes = np.meshgrid(*[np.linspace(0.0, 1.0, n)] * k, indexing="ij")
        for u in np.stack([a.ravel() for a in axes], axis=1):
            f(u)
    wall = time.perf_counter() - t0
    hist.sort(key=lambda h: h[0])
    starts: list[np.ndarray] = []
    for val, d in hist:
        if val >= 1e6:
            continue
        if all(np.max(np.abs((d - s0) / (hi - lo))) > 0.05 for s0 in starts):
            starts.append(d)
        if len(starts) >= so.starts + MAX_SPARE_STARTS:
            break
    info = {"method": so.global_stage, "simulations": counter.sims["global"],
            "best_penalized": float(hist[0][0]) if hist else None,
            "best_design": dict(zip(problem.names, map(float, hist[0][1]))) if hist else None}
    log(f"global stage ({so.global_stage}): {counter.sims['global']} simulations, best {info['best_penalized']:.4g}, "
        f"{wall:.1f} s")
    return starts, info | {"wall_s": wall}


def _start(problem: Problem) -> np.ndarray:
    """The base design clipped into the bounds."""
    d = np.array([design_value(problem.base, n) for n in problem.names])
    return np.clip(d, [v.lower for v in problem.variables], [v.upper for v in problem.variables])


def _group_report(tr, g: np.ndarray, lam: np.ndarray) -> dict:
    out = {}
    for name, sl in tr.groups:
        gv, lo, hi, lm = g[sl], tr.lbg[sl], tr.ubg[sl], lam[sl]
        viol = np.maximum(np.maximum(lo - gv, gv - hi), 0.0)
        slack = np.minimum(np.where(np.isfinite(hi), hi - gv, np.inf), np.where(np.isfinite(lo), gv - lo, np.inf))
        rec = {"count": int(gv.size), "max_violation": float(np.max(viol)),
               "min_slack": float(np.min(slack)) if np.any(np.isfinite(slack)) else None,
               "max_abs_multiplier": float(np.max(np.abs(lm))), "active": int(np.sum(np.abs(lm) > 1e-8))}
        if gv.size == 1:
            rec["value"] = float(gv[0])
            rec["multiplier"] = float(lm[0])
        out[name] = rec
    return out


def _infeasible_message(problem: Problem, name: str, rec: dict) -> str:
    if name == "cycle_time":
        need = rec["value"] + problem.cycle_time
        return (f"constraint cycle_time cannot hold: the simulated phases take {need:.4g} s at the closest design "
                f"found, but {problem.birds_per_minute:g} birds per minute leave {problem.cycle_time:.4g} s "
                "(60 / birds_per_minute - other_time); lower constraints.birds_per_minute or widen the bounds of "
                "the motion times/rates")
    what = {"joint_torque": "the joint-torque limit (constraints.max_joint_torque)",
            "end_theta": "the bird ends inverted (constraints.end_theta_min_deg)",
            "guard_gap": "the body stays clear of the shackle in free modes (the mode sequence)",
            "guard_N": "the contact stays compressive in contact modes (the mode sequence)",
            "guard_pull": "a contact released at once keeps pulling after its impact (the mode sequence)",
            "events": "the switching conditions", "order": "the order of the events"}.get(name, name)
    return (f"constraint {name} cannot hold ({what}): violated by {rec['max_violation']:.3g} at the closest design "
            "found; loosen it or widen the variables' bounds")


def _check_cycle_time(problem: Problem, run: DifferentiableRun) -> None:
    """Before the NLP: the shortest cycle the bounds allow (the phase durations are
    explicit in the design: a small IPOPT problem without integrations); raise
    InfeasibleError if even that does not fit."""
    if problem.cycle_time is None:
        return
    lo = np.array([v.lower for v in problem.variables])
    hi = np.array([v.upper for v in problem.variables])
    u = ca.MX.sym("u", lo.size)
    total = ca.sum1(run.durations(ca.DM(lo) + ca.DM(hi - lo) * u))
    S = ca.nlpsol("cycle", "ipopt", {"x": u, "f": total},
                  {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-10})
    best = float(S(x0=np.full(lo.size, 0.5), lbx=0.0, ubx=1.0)["f"])
    if best > problem.cycle_time + 1e-9:
        raise InfeasibleError("constraints.cycle_time",
                              f"constraint cycle_time cannot hold: the shortest cycle the variables' bounds allow "
                              f"takes {best:.4g} s, but {problem.birds_per_minute:g} birds per minute leave "
                              f"{problem.cycle_time:.4g} s (60 / birds_per_minute - other_time); lower "
                              "constraints.birds_per_minute or widen the bounds of the phase durations/rates")


def _polish(problem: Problem, start: np.ndarray, dae_bases, counter: _Counter, log, hist_all: list) -> dict:
    so = problem.solver
    channels = run_channels(problem)
    d = start.copy()
    rounds = []
    best = None
    for rnd in range(so.outer_rounds):
        t0 = time.perf_counter()
        try:
            runs = [DifferentiableRun(raw, problem.names, channels=channels, values=dict(zip(problem.names, d)))
                    for _, raw in dae_bases]
        except (InputError, RuntimeError) as e:
            if best is None:
                raise
            msg = str(e).strip().splitlines()[-1][:200]
            rounds.append({"round": rnd, "start": dict(zip(problem.names, map(float, d))), "status": "not built",
                           "error": msg})
            log(f"  round {rnd}: the NLP cannot be rebuilt at the previous round's result ({msg}); that result "
                "stands, verified by its re-simulation")
            break
        counter.sims["build"] += len(runs)
        if rnd == 0:
            _check_cycle_time(problem, runs[0])
        # several birds: their graphs evaluated side by side on the cores (bxopt.optimize.parallel)
        workers = workers_for(len(runs))
        joint = JointGraph(runs, workers) if workers > 1 else None
        build, scaled, label = NLP_SOLVERS[so.nlp]
        tr = transcribe(problem, runs, d, joint, scaled=scaled)
        its = _Iterates(tr.x0.size, tr.lbg.size)
        plugin, opts = build(so)
        with quiet_streams():                  # qpOASES prints its banner when it is built
            solver = ca.nlpsol("opt", plugin, tr.nlp, {**opts, "print_time": False, "iteration_callback": its})
        lbx, ubx = tr.lbx.copy(), tr.ubx.copy()
        if so.trust < 1.0:          # this round's box around its start (a fraction of each range)
            u0 = tr.x0[:tr.n_design]
            lbx[:tr.n_design] = np.maximum(0.0, u0 - so.trust)
            ubx[:tr.n_design] = np.minimum(1.0, u0 + so.trust)
        try:
            with quiet_streams():              # qpOASES's banner, CasADi's warnings on a NaN evaluation
                sol = solver(x0=tr.x0, lbx=lbx, ubx=ubx, lbg=tr.lbg, ubg=tr.ubg)
            st = solver.stats()
        except RuntimeError as e:
            if len(its.rows) < 2:
                raise OptimizeError(f"{label} stopped: an evaluation failed ({str(e).splitlines()[-1][:160]}); try "
                                    "a start closer to a feasible design, narrower bounds or looser solver "
                                    "tolerances in the base scenario") from None
            # an evaluation failed past the start: its last iterate stands for its result (and
            # is checked like one; the best earlier iterate is the fallback)
            x_l, _, g_l = its.rows[-1]
            sol = {"x": x_l, "g": g_l, "lam_g": np.zeros_like(g_l), "f": its.rows[-1][1]}
            st = {"return_status": "Evaluation_Failed", "success": False, "iter_count": len(its.rows) - 1}
        finally:
            if joint is not None:       # later evaluations of tr run in this process
                joint.close()
        fails = list(joint.failures) if joint is not None else []
        if fails:
            log(f"  round {rnd}: {len(fails)} evaluations of the birds' runs failed in IDAS (NaN to the solver); the "
                f"last: {fails[-1]}")
        if not st["success"] and st["iter_count"] == 0:
            raise OptimizeError(f"{label} stopped at the start ({st['return_status']}): the derivatives could not be "
                                "evaluated there (IDAS sensitivities failed); try another start")
        x = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        lam = np.asarray(sol["lam_g"]).ravel()
        cons = _group_report(tr, g, lam)
        it = st.get("iterations", {})
        if it.get("obj"):                       # IPOPT's own record
            for k, (fo, ip, idu) in enumerate(zip(it["obj"], it["inf_pr"], it["inf_du"])):
                hist_all.append({"round": rnd, "iter": k, "objective": tr.objective_value(fo), "inf_pr": float(ip),
                                 "inf_du": float(idu)})
        else:                                   # from the iteration callback (the SQP)
            for k, (_, fo, gk) in enumerate(its.rows):
                viol = max(rec["max_violation"] for rec in _group_report(tr, gk, 0 * gk).values())
                hist_all.append({"round": rnd, "iter": k, "objective": tr.objective_value(fo), "inf_pr": viol,
                                 "inf_du": float("nan")})
        d_new = tr.design(x)
        terms = np.asarray(tr.terms(x)).ravel()
        peak_nlp = tr.peak(terms)
        worst = max(cons.items(), key=lambda kv: kv[1]["max_violation"])
        violated = worst[1]["max_violation"] > 1e3 * FEAS_TOL
        if st["return_status"] == "Infeasible_Problem_Detected" or (violated and worst[0] == "cycle_time"):
            raise InfeasibleError(f"constraints.{worst[0]}", _infeasible_message(problem, *worst))
        if rnd == 0:
            ev_start = evaluate_design(problem, dae_bases, start)
            counter.sims["verify"] += len(dae_bases)
        else:
            ev_start = best["eval"]                     # this round starts at the last result
        ev = evaluate_design(problem, dae_bases, d_new)
        counter.sims["verify"] += len(dae_bases)
        taken, f_val = None, float(sol["f"])
        rejected = violated or not ev["feasible"] or (ev_start["feasible"] and ev["peak"] > ev_start["peak"])
        if rejected:
            # the solver's last point is not taken: the best earlier iterate that meets every
            # constraint and re-simulates below the start (an IDAS failure or the iteration
            # limit can end the solver past it)
            found = _best_iterate(problem, tr, its.rows, d_new, ev_start, dae_bases, counter)
            if found is not None:
                taken, x, g, ev = found
                f_val = its.rows[taken][1]
                lam = 0 * g                 # an iterate's multipliers are not the solver's final ones
                cons = _group_report(tr, g, lam)
                d_new = tr.design(x)
                terms = np.asarray(tr.terms(x)).ravel()
                peak_nlp = tr.peak(terms)
                log(f"  round {rnd}: {label} {st['return_status']} in {st['iter_count']} iterations; its iterate "
                    f"{taken} (the best that meets every constraint) re-simulates at {ev['peak']:.5g}, below the "
                    f"start's {ev_start['peak']:.5g}: taken")
        if rejected and taken is None:
            # the solver stopped away from a feasible improvement (its iteration limit with a
            # switching condition or guard still violated, or a re-simulated peak above the
            # start's): the start stands, verified by its own re-simulation
            why = (f"constraint {worst[0]} still violated by {worst[1]['max_violation']:.2g}" if violated else
                   f"re-simulated peak {ev['peak']:.5g} above the start's {ev_start['peak']:.5g}"
                   if ev_start["feasible"] else "the result violates a constraint")
            log(f"  round {rnd}: {label} {st['return_status']} in {st['iter_count']} iterations: {why}; "
                + ("the previous round's result stands" if best is not None else "the start stands"))
            rounds.append({"round": rnd, "start": dict(zip(problem.names, map(float, d))),
                           "status": st["return_status"], "success": False, "iterations": int(st["iter_count"]),
                           "kept": "start", "reason": why, "integration_failures": len(fails),
                           "nlp_evals": {k: int(v) for k, v in st.items() if k.startswith("n_call_")}})
            # the design that stands, as this round's NLP (built there, at its own switching
            # times) sees it: its start point
            x0 = tr.x0
            t0_terms = np.asarray(tr.terms(x0)).ravel()
            g0 = np.asarray(ca.Function("g", [tr.nlp["x"]], [tr.nlp["g"]])(x0)).ravel()
            pk0 = tr.peak(t0_terms)
            same0, _ = _sequence_check(ev_start, runs, tr.taus(x0))
            at_start = {"x": x0, "f": pk0, "tr": tr, "cons": _group_report(tr, g0, 0 * g0), "peak_nlp": pk0,
                        "same": same0, "agree": abs(ev_start["peak"] - pk0) / max(abs(ev_start["peak"]), 1e-12),
                        "terms": t0_terms, "kink": None, "runs": runs}
            if best is None:
                best = {"d": start.copy(), "stats": st, "eval": ev_start, "kept_start": True, **at_start}
            else:
                best.update(at_start)
            break
        same, seq_note = _sequence_check(ev, runs, tr.taus(x))
        agree = abs(ev["peak"] - peak_nlp) / max(abs(ev["peak"]), 1e-12)
        wall = time.perf_counter() - t0
        rec = {"round": rnd, "start": dict(zip(problem.names, map(float, d))),
               "result": dict(zip(problem.names, map(float, d_new))), "status": st["return_status"],
               "success": bool(st["success"]), "iterations": int(st["iter_count"]), "peak_nlp": peak_nlp,
               "peak_sim": ev["peak"], "agreement_rel": agree, "same_sequence": same,
               "sequence_note": seq_note,
               "integration_failures": len(fails), "taken": "last" if taken is None else f"iterate {taken}",
               "nlp_evals": {k: int(v) for k, v in st.items() if k.startswith("n_call_")}}
        rounds.append(rec)
        log(f"  round {rnd}: {label} {st['return_status']} in {st['iter_count']} iterations, NLP {peak_nlp:.5g}, "
            f"re-simulated {ev['peak']:.5g} (rel {agree:.1e}), sequence {'same' if same else f'changed ({seq_note})'}, "
            f"{wall:.1f} s")
        kink = None
        active = [lab for lab, v in zip(tr.term_labels, terms) if v >= peak_nlp * (1 - KINK_RTOL)]
        if len(active) > 1 and problem.percentile is None:
            times = []
            for bb, i in active:
                times.append({"bird": dae_bases[bb][0], "t": (float(runs[bb].evaluate(d_new)["t"][i])
                                                               if isinstance(i, int) else i)})
            kink = {"active_terms": len(active), "where": times,
                    "note": "the peak is attained at several samples: the optimum sits on a kink of max"}
        best = {"d": d_new, "x": x, "f": tr.objective_value(f_val), "tr": tr, "cons": cons, "stats": st,
                "peak_nlp": peak_nlp, "eval": ev, "same": same, "agree": agree, "terms": terms,
                "kink": kink, "runs": runs}
        d = d_new
        u_new = x[:tr.n_design]
        boxed = so.trust < 1.0 and bool(np.any((np.abs(u_new - lbx[:tr.n_design]) < 1e-6) & (lbx[:tr.n_design] > 0))
                                        | np.any((np.abs(u_new - ubx[:tr.n_design]) < 1e-6) & (ubx[:tr.n_design] < 1)))
        if same and agree <= so.peak_rtol and not boxed and taken is None and st["success"]:
            break
    best["rounds"] = rounds
    return best


def optimize(problem: Problem, progress: Callable[[str], None] | None = None) -> OptResult:
    """Solve ``problem`` (module doc). ``progress`` gets one line per stage and round."""
    log = progress or (lambda s: None)
    t_all = time.perf_counter()
    problem = _without_compiler(problem, log)
    counter = _Counter()
    obj = objective(problem.objective)
    dae_bases = bird_runs(problem, "dae")
    try:
        fast_bases = bird_runs(problem, "compiled")
        evaluate_design(problem, fast_bases, _start(problem))
    except InputError:
        fast_bases = dae_bases
    d_base = np.array([design_value(problem.base, n) for n in problem.names])
    base_eval = evaluate_design(problem, dae_bases, d_base)
    what = "peak" if problem.percentile is None else f"tail mean above p{problem.percentile:g}"
    log(f"base design: {what} {base_eval['peak']:.5g} {obj.unit}" +
        ("" if base_eval["feasible"] else " (violates a constraint)"))
    starts, ginfo = ([_start(problem)], {"method": "none", "simulations": 0})
    if problem.solver.global_stage != "none":
        starts, ginfo = _global_stage(problem, fast_bases, counter, log)
        if not starts:
            starts = [_start(problem)]
    hist: list[dict] = []
    results = []
    t_pol = time.perf_counter()
    failures = []
    for i, s0 in enumerate(starts):
        if len(results) >= problem.solver.starts:
            break
        log(f"polish from start {i}: " + ", ".join(f"{n} = {v:.5g}" for n, v in zip(problem.names, s0)))
        try:
            results.append(_polish(problem, s0, dae_bases, counter, log, hist))
        except (OptimizeError, SolverError, RuntimeError, InputError) as e:
            if isinstance(e, InfeasibleError):
                raise
            msg = str(e).strip().splitlines()[-1][:200]
            failures.append({"start": dict(zip(problem.names, map(float, s0))), "error": msg})
            log(f"  start {i} failed: {msg}")
    if not results:
        raise OptimizeError(f"every start failed ({len(failures)}; the last: {failures[-1]['error']}); try more "
                            "starts (solver.starts), another global stage (solver.global) or narrower bounds")
    t_pol = time.perf_counter() - t_pol
    ok = [r for r in results if r["eval"]["feasible"]] or results
    best = min(ok, key=lambda r: r["eval"]["peak"])
    st = best["stats"]
    smooth_gap = None
    if problem.smooth != "none":
        smooth_gap = best["f"] - best["peak_nlp"]
    counts = dict(counter.sims)
    counts["simulations_total"] = sum(counter.sims.values())
    ev = [r.get("nlp_evals", {}) for res in results for r in res["rounds"]]
    counts["nlp_evaluations"] = sum(e.get("n_call_nlp_f", 0) + e.get("n_call_nlp_g", 0) + e.get("n_call_nlp_fg", 0)
                                    for e in ev)
    counts["nlp_jacobians"] = sum(e.get("n_call_nlp_jac_g", 0) + e.get("n_call_nlp_grad_f", 0)
                                  + e.get("n_call_nlp_jac_fg", 0) for e in ev)
    tail = None
    if problem.percentile is not None:
        tail = {"percentile": float(problem.percentile), "base": tail_report(problem, base_eval),
                "opt": tail_report(problem, best["eval"])}
    birds = []
    for b, bb in zip(best["eval"]["birds"], base_eval["birds"]):
        birds.append({"bird": b["bird"], "peak_opt": b["peak"], "t_peak_opt": b["t_peak"], "peak_base": bb["peak"],
                      "t_peak_base": bb["t_peak"], "sequence_opt": b["sequence"], "sequence_base": bb["sequence"],
                      "violations_opt": b["violations"]})
    res = OptResult(
        names=problem.names, design=dict(zip(problem.names, map(float, best["d"]))),
        base_design=dict(zip(problem.names, map(float, d_base))), objective=problem.objective, unit=obj.unit,
        peak_nlp=best["peak_nlp"], peak_sim=best["eval"]["peak"], peak_base=base_eval["peak"], birds=birds,
        constraints=best["cons"],
        ipopt={"nlp": problem.solver.nlp, "status": st["return_status"], "success": bool(st["success"]),
               "iterations": int(st["iter_count"]),
               "kept_start": bool(best.get("kept_start", False))},
        rounds=best["rounds"], history=hist, global_stage={k: v for k, v in ginfo.items() if k != "wall_s"},
        counts=counts, agreement_rel=best["agree"], sequence_agrees=best["same"], smooth_gap=smooth_gap,
        kink=best["kink"], tail=tail,
        starts=[{"start": r["rounds"][0]["start"], "peak_sim": r["eval"]["peak"]} for r in results] + failures,
        timings={"total_s": time.perf_counter() - t_all, "global_s": ginfo.get("wall_s", 0.0), "polish_s": t_pol},
        trajectories={"base": [b["trajectory"] for b in base_eval["birds"]],
                      "opt": [b["trajectory"] for b in best["eval"]["birds"]]})
    log(f"optimum: {what} {res.peak_sim:.5g} {obj.unit} (base {res.peak_base:.5g}); " +
        ", ".join(f"{n} = {v:.5g}" for n, v in res.design.items()) + f"; {res.timings['total_s']:.1f} s, "
        f"{counts['simulations_total']} simulations + {counts['nlp_evaluations']} NLP evaluations")
    return res
