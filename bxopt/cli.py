"""Command line: thin layer from TOML to parameters to a job to files.

Exit status: 0 ok, 2 bad input (one line on stderr, no traceback; also an output
directory that cannot be written, checked before any simulation), 3 solver failure or
a run past solver.max_wall_s (the partial trajectory is still written), 130 stopped by
Ctrl-C or SIGTERM (the partial trajectory is written, summary.json says "incomplete").
The C libraries' own messages (SUNDIALS) go to ``<out>/solver.log``, not the terminal.
"""

from __future__ import annotations

import argparse
import gc
import io
import math
import os
import signal
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError, RunInterrupted, SolverError

#: Exit status of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130


def _err(msg: str, code: int) -> int:
    print(f"bxopt: error: {msg}", file=sys.stderr)
    return code


def write_run(traj, scenario, out: Path, plots: bool, animation: bool = False, extra: dict | None = None,
              solver_log: str = "", manifest: bool = False) -> list[Path]:
    """The run's files into ``out`` (created if needed), each written atomically,
    summary.json last (its status marks the set complete); with ``manifest`` the list of
    what was written first (for the next run's removal of stale files)."""
    from .output import atomic_write, publish, staging, write_manifest

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = [traj.to_csv(out / "trajectory.csv")]
    if plots and len(traj) > 1:
        import matplotlib

        matplotlib.use("Agg")
        from .plotting import write_figures

        with staging(out) as st:
            files += publish(write_figures(traj, scenario.bird, st, animation=animation), out)
    if solver_log.strip():
        files.append(atomic_write(out / "solver.log", lambda t: t.write_text(solver_log)))
    if manifest:
        write_manifest(out, [f.name for f in files] + ["summary.json"])
    files.append(traj.write_summary(out / "summary.json", extra))
    return files


class _SplitStderr(io.TextIOBase):
    """``sys.stderr`` during a run: bxopt's own lines (starting with "bxopt:") go to the
    terminal, everything else (the SUNDIALS messages CasADi prints) to the solver log."""

    def __init__(self, real) -> None:
        self.real, self.log, self._buf = real, [], ""

    def write(self, s: str) -> int:
        self._buf += s
        while "\n" in self._buf:
            line, self._buf = self._buf.split("\n", 1)
            if line.startswith("bxopt:"):
                self.real.write(line + "\n")
                self.real.flush()
            else:
                self.log.append(line + "\n")
        return len(s)

    def flush(self) -> None:
        self.real.flush()


@contextmanager
def _solver_output() -> Iterator[tuple[object, list[str]]]:
    """Keep the solver libraries' messages off the terminal during a run: CasADi's (through
    ``sys.stderr``) and C code's writes to file descriptor 2 go to a log; yields (the
    terminal's stream for bxopt's own lines, a list that receives the log's text at exit)."""
    got: list[str] = []
    real = sys.stderr
    split = _SplitStderr(real)
    try:
        fd = real.fileno()
    except (AttributeError, OSError, ValueError):
        fd = None
    if fd is None:                            # no real stderr (captured): only the Python level
        sys.stderr = split
        try:
            yield real, got
        finally:
            sys.stderr = real
            got.append("".join(split.log) + split._buf)
        return
    real.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile() as cap:
        os.dup2(cap.fileno(), fd)
        term = os.fdopen(os.dup(saved), "w", buffering=1)
        split.real = term
        sys.stderr = split
        try:
            yield term, got
        finally:
            sys.stderr = real
            term.flush()
            term.close()
            os.dup2(saved, fd)
            os.close(saved)
            cap.seek(0)
            got.append("".join(split.log) + split._buf + cap.read().decode("utf-8", errors="replace"))


def _sigterm(signum, frame) -> None:
    """SIGTERM: the run stops at its next check with its partial trajectory (as Ctrl-C)."""
    from .backends.base import request_stop

    request_stop("terminated (SIGTERM)")


def _sigint(signum, frame) -> None:
    """Ctrl-C: the run stops at its next check (between phases, chunks and channel blocks)
    with its partial trajectory; a KeyboardInterrupt raised in the middle of a CasADi call
    could be swallowed there. A second Ctrl-C interrupts at once."""
    from .backends.base import STOP_REQUESTS, request_stop

    if any(r.startswith("interrupted") for r in STOP_REQUESTS):
        raise KeyboardInterrupt
    request_stop("interrupted (Ctrl-C)")


def cmd_simulate(args: argparse.Namespace) -> int:
    from .config import load_scenario
    from .output import begin_run, prepare_out
    from .plausibility import warnings
    from .simulate import simulate

    scenario = load_scenario(args.scenario)
    if args.formulation is not None:
        from dataclasses import replace

        from .params import Solver

        scenario = replace(scenario, solver=Solver(**{**scenario.solver.__dict__, "formulation": args.formulation}))
    out = prepare_out(args.out)               # before any simulation: a bad --out loses nothing
    warns = warnings(scenario)
    for w in warns:
        print(f"bxopt: warning: {w}", file=sys.stderr)
    begin_run(out)
    extra = {"warnings": warns}
    try:
        prev = signal.signal(signal.SIGTERM, _sigterm), signal.signal(signal.SIGINT, _sigint)
    except ValueError:                        # not the main thread
        prev = None
    try:
        with _solver_output() as (term, clog):
            log = (lambda s: print(s, file=term, flush=True)) if not args.quiet else None
            try:
                traj = simulate(scenario, progress=log)
                failure = None
            except (SolverError, RunInterrupted) as e:    # keep what was computed
                traj, failure = e.partial, e
    finally:
        if prev is not None:
            signal.signal(signal.SIGTERM, prev[0])
            signal.signal(signal.SIGINT, prev[1])
    solver_log = "".join(clog)
    if failure is not None:
        code = EXIT_INTERRUPTED if isinstance(failure, RunInterrupted) else 3
        if traj is not None and len(traj):
            try:
                write_run(traj, scenario, out, plots=not args.no_plots, extra=extra, solver_log=solver_log,
                       manifest=True)
                print(f"bxopt: partial trajectory (to t = {traj.t[-1]:.6g} s, status {traj.status}) written to "
                      f"{out}", file=sys.stderr)
            except Exception as w:          # noqa: BLE001 - the solver's message must still show
                print(f"bxopt: the partial trajectory could not be written to {out}: {w}", file=sys.stderr)
        return _err(str(failure), code)
    files = write_run(traj, scenario, out, plots=not args.no_plots, animation=args.animate, extra=extra,
                   solver_log=solver_log, manifest=True)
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
    from .sweep import interrupted_message, sweep

    try:
        r = sweep(args.sweep, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                  force=args.force, progress=not args.quiet)
    except KeyboardInterrupt:
        return _err(interrupted_message(args.out), EXIT_INTERRUPTED)
    counts = ", ".join(f"{v} {k}" for k, v in sorted(r.counts.items()))
    if r.ran == 0:
        print(f"nothing to run: all {r.n} cases are in {r.path} (rows: {counts})")
        return 0
    print(f"{r.ran} of {r.n} cases run in {r.wall_s:.2f} s ({r.cases_per_s:.1f} cases/s); rows: {counts}")
    print(f"wrote {r.path}")
    return 0


def cmd_sensitivity(args: argparse.Namespace) -> int:
    from .sensitivity import run

    res = run(args.file, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
              force=args.force, progress=not args.quiet, do_global=not args.no_global, do_local=not args.no_local,
              log=lambda line: print(f"bxopt: {line}", file=sys.stderr, flush=True))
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
    what = "peak" if result.tail is None else f"tail mean above p{result.tail['percentile']:g}"
    print(f"optimum {what} {result.peak_sim:.4f} {result.unit} (base design {result.peak_base:.4f}); NLP/re-simulation "
          f"agreement {result.agreement_rel:.1e}; " + ", ".join(f"{k} = {v:.6g}" for k, v in result.design.items()))
    if result.tail is not None:
        t0, t1 = result.tail["base"], result.tail["opt"]
        print(f"{len(result.birds)} birds: p{result.tail['percentile']:g} {t0['percentile_value']:.4f} -> "
              f"{t1['percentile_value']:.4f}, worst {t0['worst']:.4f} -> {t1['worst']:.4f} {result.unit}")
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
    """The command line (``argv`` None: the process's own arguments, and the process ends
    after it); returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as e:
        return _err(str(e), 2)
    except KeyboardInterrupt:
        return _err("interrupted", EXIT_INTERRUPTED)
    except OSError as e:                      # e.g. the disk filled while writing the results
        return _err(f"{getattr(e, 'filename', None) or 'output'}: {e.strerror or e}", 2)
    finally:
        if argv is None:
            _before_exit()


def _before_exit() -> None:
    """The command is done (its files written and closed) and the process ends next: the
    objects move to the collector's permanent generation (``gc.freeze``), so the
    interpreter's exit does not run its full collections over them (measured: 50-60 ms of
    a ``bxopt sweep`` call's exit, ~2 % of a 2000-case call). Reference counting frees
    what it freed before. Not in a caller's process (``main(argv)``, the tests)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):          # a closed pipe (``bxopt ... | head``): nothing to flush to
            pass
    gc.freeze()


if __name__ == "__main__":
    sys.exit(main())
