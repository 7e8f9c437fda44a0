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
    f = pk["F_toe"]
    edge = f" (at the phase's {f['edge']} sample: the window may cut the peak)" if f["at_window_edge"] else ""
    print(f"peak shackle force {f['value']:.3f} N at t = {f['t']:.4f} s in phase {f['phase']}{edge}; "
          f"max |C| {res['C_max_m']:.2e} m, energy residual {res['energy_max_J']:.2e} J")
    rep = traj.peak_report()
    for line in rep["flags"] + [w["message"] for w in rep["warnings"]]:
        print(f"warning: {line}", file=sys.stderr)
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


def cmd_sweep(args: argparse.Namespace) -> int:
    from .sweep import sweep

    r = sweep(args.sweep, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
              force=args.force, progress=not args.quiet)
    counts = ", ".join(f"{v} {k}" for k, v in sorted(r.counts.items()))
    print(f"{r.ran} of {r.n} cases run in {r.wall_s:.2f} s ({r.cases_per_s:.1f} cases/s); rows: {counts}")
    print(f"wrote {r.path}")
    return 0


def cmd_sensitivity(args: argparse.Namespace) -> int:
    from .sensitivity import run

    res = run(args.file, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
              force=args.force, progress=not args.quiet, do_global=not args.no_global, do_local=not args.no_local)
    if "local" in res:
        loc = res["local"]
        print(f"local sensitivities ({loc['method']}) of {len(loc['outputs'])} outputs to {len(loc['names'])} "
              "design values")
    if "global" in res:
        print(f"global {res['global']['method']} indices over {res['global']['n_cases']} cases")
    print(f"wrote {Path(args.out) / 'report.md'}")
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
    w = sub.add_parser("sweep", help="run a parameter sweep file: one row per case in DIR/rows.csv")
    w.add_argument("sweep", help="sweep TOML file (base scenario, parameters, method, outputs)")
    w.add_argument("--out", required=True, help="output directory (rows.csv, sweep.json)")
    w.add_argument("--workers", type=int, default=None, help="local processes (default: the file's, else all cores)")
    w.add_argument("--scheduler", default=None, help="address of a Dask distributed scheduler (tcp://host:port)")
    w.add_argument("--resume", action="store_true", help="run only the cases missing from DIR/rows.csv")
    w.add_argument("--force", action="store_true", help="overwrite an existing DIR/rows.csv")
    w.add_argument("--quiet", action="store_true", help="no progress")
    w.set_defaults(func=cmd_sweep)
    g = sub.add_parser("sensitivity", help="local (exact or FD) and global (Sobol/Morris) sensitivities, a report")
    g.add_argument("file", help="sweep TOML with method sobol/morris and ranges, or a scenario TOML (local only)")
    g.add_argument("--out", required=True, help="output directory (report.md, figures, sensitivity.json)")
    g.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    g.add_argument("--scheduler", default=None, help="address of a Dask distributed scheduler")
    g.add_argument("--resume", action="store_true", help="finish the global sweep in DIR/global")
    g.add_argument("--force", action="store_true", help="overwrite earlier results in DIR")
    g.add_argument("--no-global", action="store_true", help="skip the global indices")
    g.add_argument("--no-local", action="store_true", help="skip the local sensitivities")
    g.add_argument("--quiet", action="store_true", help="no progress")
    g.set_defaults(func=cmd_sensitivity)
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
