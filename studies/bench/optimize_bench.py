"""Benchmark (not a test): the gradient-based optimizer against CMA-ES on the same problem.

For the medium bird and for the three Table 4-1 birds together (one design, the worst
peak), on studies/problems/table4-2_three_birds.toml: the Table 4-2 three-function run
(F-1 -> SF-2a -> SF-2b, rigid contact) over (D, omega_y, omega_z, finger start, finger
duration): the thesis design's peak (Table
4-2's D, omega_y, omega_z and the base finger pulse), the optimizer's (a short CMA-ES
global stage on the compiled engine, then IPOPT with IDAS sensitivities, re-simulated)
and a CMA-ES run alone on the compiled engine to its own stopping rule or budget; the
simulations and wall time each used. Peaks are the re-simulated (DAE) peaks of
|F_toe| including the impacts' average forces.

    .venv/bin/python -m studies.bench.optimize_bench [--cma-evals 1500] [--birds medium,all] [--starts 2]
    .venv/bin/python -m studies.bench.optimize_bench --problem studies/problems/table4-2_population.toml --birds file

``--problem`` takes any problem file; ``--birds file`` keeps its own birds or population
(and objective), ``medium`` and ``all`` set the Table 4-1 presets.

Counts: "simulations" are simulate() calls (either engine); the optimizer's NLP also
evaluates the run's integrations inside IPOPT ("NLP evaluations", each one run, and
"Jacobians", each one run with forward sensitivities): both are printed, and the ratio
against CMA-ES is stated with them counted as simulations. Wall times are this machine's
at the time (2 cores shared with other jobs: expect +-30 %).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from bxopt.optimize import Problem, evaluate_design, load_problem, optimize
from bxopt.optimize.solve import bird_runs

PROBLEM = "studies/problems/table4-2_three_birds.toml"


def problem(birds, global_evals: int, seed: int, starts: int = 2, max_iter: int = 30,
            path: str = PROBLEM) -> Problem:
    """The problem file's problem for ``birds`` (None: the file's own), with the bench's
    solver settings."""
    pr = load_problem(path)
    if birds is not None:
        pr.birds, pr.population, pr.percentile = tuple(birds), None, None
    # the bench's settings; the file's NLP solver and trust box stay (they are the problem's)
    pr.solver = replace(pr.solver, global_stage="cma", global_evals=global_evals, max_iter=max_iter, seed=seed,
                        starts=starts, outer_rounds=3)
    return pr


def cma_alone(pr: Problem, evals: int, seed: int) -> dict:
    import cma

    bases = bird_runs(pr, "compiled")
    lo = np.array([v.lower for v in pr.variables])
    hi = np.array([v.upper for v in pr.variables])
    n = [0]

    def f(u):
        n[0] += len(bases)
        d = lo + (hi - lo) * np.clip(u, 0, 1)
        try:
            return evaluate_design(pr, bases, d)["penalized"]
        except Exception:
            return 1e6

    t0 = time.perf_counter()
    u0 = np.clip((np.array([v for v in _base_design(pr)]) - lo) / (hi - lo), 0, 1)
    es = cma.CMAEvolutionStrategy(u0.tolist(), 0.3, {"bounds": [0, 1], "maxfevals": evals, "seed": seed,
                                                     "verbose": -9, "tolfun": 1e-6})
    while not es.stop():
        X = es.ask()
        es.tell(X, [f(x) for x in X])
    wall = time.perf_counter() - t0
    d = lo + (hi - lo) * np.clip(np.asarray(es.result.xbest), 0, 1)
    peak = evaluate_design(pr, bird_runs(pr, "dae"), d)["peak"]
    return {"peak": peak, "simulations": n[0], "wall_s": wall, "design": d, "stop": dict(es.stop())}


def _base_design(pr):
    from bxopt.gradients import design_value

    return [design_value(pr.base, v.name) for v in pr.variables]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cma-evals", type=int, default=1500)
    ap.add_argument("--global-evals", type=int, default=24)
    ap.add_argument("--birds", default="medium,all")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--starts", type=int, default=2)
    ap.add_argument("--max-iter", type=int, default=30)
    ap.add_argument("--problem", default=PROBLEM, help=f"problem file (default {PROBLEM})")
    a = ap.parse_args()
    rows = []
    for which in a.birds.split(","):
        birds = {"medium": ("medium",), "all": ("small", "medium", "large"), "file": None}[which]
        pr = problem(birds, a.global_evals, a.seed, a.starts, a.max_iter, a.problem)
        print(f"== {which}: {', '.join(b for b, _ in pr.bird_bases())}")
        t0 = time.perf_counter()
        r = optimize(pr, progress=print)
        t_opt = time.perf_counter() - t0
        c = cma_alone(pr, a.cma_evals, a.seed)
        print(f"   CMA-ES alone: peak {c['peak']:.5g} N, {c['simulations']} simulations, {c['wall_s']:.1f} s "
              f"(stop: {', '.join(c['stop'])})")
        n_opt = r.counts["simulations_total"]
        n_all = n_opt + r.counts["nlp_evaluations"] + r.counts["nlp_jacobians"]
        rows.append((which, r.peak_base, r.peak_sim, n_opt, r.counts["nlp_evaluations"], r.counts["nlp_jacobians"],
                     t_opt, c["peak"], c["simulations"], c["wall_s"], c["simulations"] / n_all))
    print()
    print(f"problem {a.problem}; objective: the worst peak over the birds, or their tail mean where the file "
          "gives a percentile")
    print("| birds | thesis design peak (N) | optimizer peak (N) | optimizer simulations + NLP evals + Jacobians "
          "| optimizer wall (s) | CMA-ES peak (N) | CMA-ES simulations | CMA-ES wall (s) | CMA-ES / optimizer runs |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for w, pb, po, ns, ne, nj, to, pc, nc, tc, ratio in rows:
        print(f"| {w} | {pb:.4f} | {po:.4f} | {ns} + {ne} + {nj} | {to:.1f} | {pc:.4f} | {nc} | {tc:.1f} | "
              f"{ratio:.1f}x |")
    print("(wall times on this machine's 2 cores, shared with other jobs at the time)")


if __name__ == "__main__":
    main()
