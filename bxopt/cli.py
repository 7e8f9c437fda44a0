"""Command line: thin layer from TOML to parameters to a job to files.

Exit status: 0 ok, 2 bad input (one line on stderr, no traceback), 3 solver failure
(the partial trajectory is still written).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .errors import InputError, SolverError


def _err(msg: str, code: int) -> int:
    print(f"bxopt: error: {msg}", file=sys.stderr)
    return code


def _write(traj, scenario, out: Path, plots: bool, animation: bool = False) -> list[Path]:
    files = list(traj.write(out).values())
    if plots and len(traj) > 1:
        import matplotlib

        matplotlib.use("Agg")
        from .plotting import write_figures

        files += write_figures(traj, scenario.bird, out, animation=animation)
    return files


def cmd_simulate(args: argparse.Namespace) -> int:
    from .config import load_scenario
    from .simulate import simulate

    scenario = load_scenario(args.scenario)
    if args.formulation is not None:
        from dataclasses import replace

        from .params import Solver

        scenario = replace(scenario, solver=Solver(**{**scenario.solver.__dict__, "formulation": args.formulation}))
    out = Path(args.out)
    log = (lambda s: print(s, file=sys.stderr)) if not args.quiet else None
    try:
        traj = simulate(scenario, progress=log)
    except SolverError as e:  # keep what was computed
        if e.partial is not None:
            _write(e.partial, scenario, out, plots=not args.no_plots)
            print(f"bxopt: partial trajectory (to t = {e.partial.t[-1]:.6g} s) written to {out}", file=sys.stderr)
        return _err(str(e), 3)
    files = _write(traj, scenario, out, plots=not args.no_plots, animation=args.animate)
    pk = traj.peaks()
    res = traj.residuals()
    print(f"peak shackle force {pk['F_toe']['value']:.3f} N at t = {pk['F_toe']['t']:.4f} s; "
          f"max |C| {res['C_max_m']:.2e} m, energy residual {res['energy_max_J']:.2e} J")
    for f in files:
        print(f"wrote {f}")
    return 0


def cmd_presets(args: argparse.Namespace) -> int:
    from .presets import PRESETS

    for name, b in PRESETS.items():
        m = ", ".join(f"{x:g}" for x in b.m)
        L = ", ".join(f"{x * 1e3:g}" for x in b.L)
        print(f"{name}: m = ({m}) kg; L = ({L}) mm; a, b, c = {b.a * 1e3:g}, {b.b * 1e3:g}, "
              f"{b.c * 1e3:g} mm; phi5 = {math.degrees(b.phi5):.2f} deg; mass {b.mass:.3f} kg")
        print(f"    source: {b.source}")
    return 0


def cmd_damping(args: argparse.Namespace) -> int:
    from .damping import damping_ratio, log_decrement

    delta = log_decrement(args.x1, args.xn, args.n)
    zeta = damping_ratio(delta)
    print(f"delta = ln(x1/xn)/(n-1) = {delta:.4f}; zeta = delta/sqrt(4 pi^2 + delta^2) = {zeta:.4f}")
    return 0


def cmd_optimize(args: argparse.Namespace) -> int:
    from .optimize import OptimizeError, load_problem, optimize
    from .optimize.report import write_outputs

    problem = load_problem(args.problem)
    log = (lambda s: print(s, file=sys.stderr)) if not args.quiet else None
    try:
        result = optimize(problem, progress=log)
    except OptimizeError as e:
        return _err(str(e), 3)
    files = write_outputs(result, problem, Path(args.out), map_n=0 if args.no_map else None, progress=log)
    print(f"optimum peak {result.peak_sim:.4f} {result.unit} (base design {result.peak_base:.4f}); NLP/re-simulation "
          f"agreement {result.agreement_rel:.1e}; " + ", ".join(f"{k} = {v:.6g}" for k, v in result.design.items()))
    print(f"time {result.timings['total_s']:.1f} s (global {result.timings['global_s']:.1f} s, polish "
          f"{result.timings['polish_s']:.1f} s); {result.counts['simulations_total']} simulations, "
          f"{result.counts['nlp_evaluations']} NLP evaluations")
    for f in files:
        print(f"wrote {f}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="bxopt", description="Shackle-force simulation of live-broiler transfer.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("simulate", help="simulate a scenario file, write trajectory.csv, summary.json, plots")
    s.add_argument("scenario", help="scenario TOML file")
    s.add_argument("--out", default="out", help="output directory (default: out)")
    s.add_argument("--no-plots", action="store_true", help="skip the figures")
    s.add_argument("--animate", action="store_true", help="also write motion.gif, an animation of the 3D motion")
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    s.add_argument("--formulation", default=None, help="override solver.formulation: dae, compiled, joint-ode")
    s.set_defaults(func=cmd_simulate)
    p = sub.add_parser("presets", help="list the bird presets with their sources")
    p.set_defaults(func=cmd_presets)
    d = sub.add_parser("damping", help="log decrement and damping ratio from two peaks (Appendix A, eq. A-1)")
    d.add_argument("x1", type=float, help="first peak amplitude (> 0, any unit)")
    d.add_argument("xn", type=float, help="n-th peak amplitude (0 < xn < x1)")
    d.add_argument("--n", type=int, default=2, help="peak index of xn, x1 being 1 (integer >= 2; default 2)")
    d.set_defaults(func=cmd_damping)
    o = sub.add_parser("optimize", help="optimize machine settings for the lowest peak force (problem TOML)")
    o.add_argument("problem", help="problem TOML file (see bxopt.optimize.problem)")
    o.add_argument("--out", default="out/optimize", help="output directory (default: out/optimize)")
    o.add_argument("--no-map", action="store_true", help="skip the peak map (its simulations)")
    o.add_argument("--quiet", action="store_true", help="no progress lines")
    o.set_defaults(func=cmd_optimize)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as e:
        return _err(str(e), 2)


if __name__ == "__main__":
    sys.exit(main())
