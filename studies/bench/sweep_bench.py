"""Benchmark (not a test): sweep throughput of the Table 4-2 cycle through ``bxopt sweep``.

Command (from the repository root)::

    python -m studies.bench.sweep_bench [--n 2000] [--rounds 3] [--workers N] [--no-dask]

The case: ``three_functions_table4-2.toml`` (F-1 -> SF-2a -> SF-2b, rigid contact, two
touch-downs and a release) on the compiled engine, a Latin hypercube over shackle.D,
phase[2].omega and bird.m[3] in narrow ranges (every case runs; fixed seed), outputs
peak.F_toe (value, time, phase), touchdown.count and touchdown[0].avg_force_toe_N.

Tolerance (``--tol``): by default the benchmark's accuracy pick for this cycle on the compiled
engine, the loosest reltol whose trajectory stays within 1e-6 rad of the independent reference
(``results/bench/bench.json``, hybrid row ``cx_sim``: reltol 1e-6, abstol = reltol x 0.01; the
tolerance of the issue's measured 804 hybrid runs/s); ``--tol file`` keeps the file's
reltol 1e-8 / abstol 1e-10 (2.1x the right-hand sides). Either way the benchmark prints how far
the chosen tolerance's rows are from the file's on the first cases (peak toe force, its time,
the touch-down count).

Measured, in one process, interleaved over rounds (medians, and each row's best round:
what the code does when the shared host gives it its cores):

* single: one ``simulate`` of the base scenario (warm: engines loaded), ms of wall and of
  this process's CPU;
* ``bxopt.sweep.sweep`` with workers = 1 (this process), workers = all cores (the
  local fork pool, its start-up included) and on a Dask ``LocalCluster`` (processes,
  one thread each, as many workers as cores; the client's connection is included). The
  cluster stands for one a user already has (``--scheduler``): it is started and warmed by
  a 16-case sweep before its timed round, not timed, and closed after it, so its idle
  processes (their profilers tick 100 times a second) do not share the cores with the
  other rows' rounds (measured on 2026-12-23: with the cluster idle beside them the pool's
  CPU per case was 3.07-3.70 ms against one core's 2.83-3.0 in the same runs; without it
  2.61 against 2.57):
  cases/s of the whole call including writing the rows (rows.csv, flushed per chunk,
  the final sorted rewrite), the time per case against the single simulation and, in
  this process and the pool, the CPU time per case (this process's and its finished
  children's, the pool's workers: a shared machine's stolen time is not in it, so it
  varies less than the wall time; the cases/s 2 busy cores would give follow from it);
* the command line ``bxopt sweep FILE --out DIR`` as a subprocess on all cores (its
  interpreter start-up and imports included), in each round, and with 16 cases: the
  difference of the two calls is its rate after the fixed start-up (interpreter, imports,
  warm-up, the pool's fork). Beside it, the rate the command prints for its sweep (from the
  pool's start to the last row written: the issue's "through ``bxopt sweep`` including
  writing the rows", without the interpreter, the imports, the case planning and warm-up).
  Where this environment forbids bytecode files (``PYTHONDONTWRITEBYTECODE``, as this
  machine's sandbox sets; every call then compiles bxopt's sources again, ~0.2 s), it is
  timed both as it is and with a bytecode cache (``PYTHONPYCACHEPREFIX`` in the run's
  temporary directory, filled by an untimed call), as an installed package has one.

A last row (``--population N``, default 200; 0 leaves it out): a population sweep's
throughput, ``studies.bird_population``'s birds through the thesis machine, each from its
resting posture (``bxopt.hybrid.posture``) at the file's tolerance, on one core and the pool.

The targets of issue 14: >= 700 cases/s on 2 cores, Dask within 25 % of the local pool.
Nothing here asserts a timing; the numbers are what the machine gave (a shared machine
varies by 30 % and more between runs: run it when it is quiet).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from bxopt.batch import default_workers
from bxopt.config import scenario_from_dict
from bxopt.simulate import simulate
from bxopt.sweep import parse_spec, sweep

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "studies" / "scenarios" / "three_functions_table4-2.toml"
SEED = 20090601


BENCH_JSON = ROOT / "results" / "bench" / "bench.json"
N_SMALL = 16                         # cases of the command line's short call (its start-up)
ATOL_FACTOR = 1e-2                   # abstol = reltol x 0.01, as the benchmark's scans (studies/bench/bench.py)


def bench_reltol() -> tuple[float, str]:
    """(reltol, where it comes from): the benchmark's accuracy pick of the compiled hybrid run
    (results/bench/bench.json), 1e-6 if that file is missing."""
    try:
        rows = json.loads(BENCH_JSON.read_text())["hybrid"]["rows"]
        return float(next(r for r in rows if r["key"] == "cx_sim")["setting"]), "results/bench/bench.json"
    except (OSError, KeyError, StopIteration, ValueError):
        return 1e-6, "default (results/bench/bench.json not found)"


def spec_dict(n: int, reltol: float | None = None) -> dict:
    """The sweep's file as a dict; reltol None keeps the base file's tolerances."""
    fixed: dict = {"solver.formulation": "compiled"}
    if reltol is not None:
        fixed.update({"solver.reltol": reltol, "solver.abstol": reltol * ATOL_FACTOR})
    return {"base": str(BASE), "method": "lhs", "n": n, "seed": SEED,
            "outputs": ["peak.F_toe", "touchdown.count", "touchdown[0].avg_force_toe_N"],
            "fixed": fixed,
            "parameters": {"shackle.D": {"low": 0.17, "high": 0.186}, "phase[2].omega": {"low": 8.2, "high": 9.2},
                           "bird.m[3]": {"low": 1.5, "high": 1.7}}}


def spec_toml(d: dict) -> str:
    """``spec_dict``'s dict as a sweep file (for the command line run)."""
    def val(v):
        return f'"{v}"' if isinstance(v, str) else repr(v)

    lines = [f'base = "{d["base"]}"', f'method = "{d["method"]}"', f"n = {d['n']}", f"seed = {d['seed']}",
             "outputs = [" + ", ".join(f'"{o}"' for o in d["outputs"]) + "]", "[fixed]"]
    lines += [f'"{k}" = {val(v)}' for k, v in d["fixed"].items()]
    lines.append("[parameters]")
    lines += [f'"{k}" = {{low = {r["low"]!r}, high = {r["high"]!r}}}' for k, r in d["parameters"].items()]
    return "\n".join(lines) + "\n"


def accuracy(reltol: float, n: int, workers: int, tmp: Path) -> str:
    """How far the rows at ``reltol`` are from the file's tolerance on the first n cases."""
    got = {}
    for key, rt in (("bench", reltol), ("file", None)):
        got[key] = sweep(parse_spec(spec_dict(n, rt)), tmp / f"acc-{key}", force=True, progress=False,
                         workers=workers).rows()
    dv = max(abs(float(a["peak.F_toe"]) - float(b["peak.F_toe"])) for a, b in zip(got["bench"], got["file"]))
    vmax = max(abs(float(b["peak.F_toe"])) for b in got["file"])
    dt = max(abs(float(a["peak.F_toe.t"]) - float(b["peak.F_toe.t"])) for a, b in zip(got["bench"], got["file"]))
    same = sum(a["touchdown.count"] == b["touchdown.count"] for a, b in zip(got["bench"], got["file"]))
    file_rt = tomllib.loads(BASE.read_text())["solver"]["reltol"]
    return (f"rows at reltol {reltol:g} against the file's reltol {file_rt:g} on the first {n} cases: peak toe force "
            f"within {dv:.2e} N ({dv / vmax:.1e} of the largest), its time within {dt:.2e} s, the same touch-down "
            f"count in {same} of {n}")


def single_ms(reltol: float | None = None, reps: int = 200) -> float:
    """Wall ms of one warm ``simulate`` of the base scenario at the sweep's tolerance (median)."""
    d = tomllib.loads(BASE.read_text())
    d["solver"]["formulation"] = "compiled"
    if reltol is not None:
        d["solver"].update(reltol=reltol, abstol=reltol * ATOL_FACTOR)
    sc = scenario_from_dict(d)
    simulate(sc)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        simulate(sc)
        ts.append(time.perf_counter() - t0)
    c0 = time.process_time()
    for _ in range(reps):
        simulate(sc)
    SINGLE_CPU.append(1e3 * (time.process_time() - c0) / reps)
    return 1e3 * statistics.median(ts)


#: CPU ms of one simulate (the mean of each round's repetitions).
SINGLE_CPU: list[float] = []


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (a local pool's workers)."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


@contextmanager
def local_cluster(workers: int, raw: dict, tmp: Path) -> Iterator[str]:
    """A started Dask LocalCluster (processes, one thread each) whose workers have run a
    16-case sweep of ``raw`` (imports done, engines loaded); yields its scheduler's address."""
    import logging

    from distributed import LocalCluster

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.CRITICAL) as cluster:
        sweep(parse_spec(dict(raw, n=N_SMALL)), tmp / "dask-warm", force=True, progress=False,
              scheduler=cluster.scheduler_address)
        yield cluster.scheduler_address


def cli_envs(tmp: Path) -> dict[str, dict]:
    """The environments the command line is timed in (label -> environment): this one, and
    where it forbids bytecode files, one with a bytecode cache in ``tmp``."""
    here = dict(os.environ)
    if not here.get("PYTHONDONTWRITEBYTECODE"):
        return {"command line `bxopt sweep`": here}
    cached = {k: v for k, v in here.items() if k != "PYTHONDONTWRITEBYTECODE"}
    cached["PYTHONPYCACHEPREFIX"] = str(tmp / "pycache")
    return {"command line `bxopt sweep`, this environment (PYTHONDONTWRITEBYTECODE=1: each call compiles "
            "bxopt's sources)": here,
            "command line `bxopt sweep`, with a bytecode cache (as an installed package)": cached}


#: The command's own closing line: "N of N cases run in S s (R cases/s); rows: ..."
_REPORTED = re.compile(r"cases run in [0-9.]+ s \(([0-9.]+) cases/s\)")


def run_cli(path: Path, out: Path, workers: int, env: dict) -> tuple[float, float]:
    """(wall s of one ``python -m bxopt sweep`` call (a subprocess), the rate in cases/s
    that the command reports for its sweep, NaN if it printed none)."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "bxopt", "sweep", str(path), "--out", str(out), "--quiet", "--force",
                        "--workers", str(workers)], check=True, capture_output=True, env=env, text=True)
    wall = time.perf_counter() - t0
    m = _REPORTED.search(r.stdout)
    return wall, float(m.group(1)) if m else float("nan")


def run_sweep(spec, out: Path, **kw) -> tuple[float, dict, float]:
    """(wall s, row counts, CPU s of this process and the pool's workers) of one sweep."""
    t0, c0 = time.perf_counter(), _cpu()
    r = sweep(spec, out, force=True, progress=False, **kw)
    return time.perf_counter() - t0, r.counts, _cpu() - c0


def population_row(n: int, workers: int, tmp: Path) -> str:
    """A population sweep's throughput: ``studies.bird_population``'s birds through the thesis
    machine, each from its resting posture (the file's tolerance), on the pool and one core."""
    from studies.bird_population import prepare

    spec = parse_spec(prepare(n))
    sweep(parse_spec(prepare(4)), tmp / "pop-warm", force=True, progress=False, workers=1)   # posture solvers built
    parts = []
    for label, w in (("one core", 1), (f"{workers} cores", workers)):
        t, counts, _ = run_sweep(spec, tmp / f"pop{w}", workers=w)
        rows = ", ".join(f"{v} {k}" for k, v in counts.items())
        parts.append(f"{label} {n / t:.0f} cases/s ({1e3 * t * w / n:.1f} ms a case{' per core' if w > 1 else ''}; "
                     f"{rows})")
    return (f"population sweep (studies/bird_population.py: {n} birds from rest, the file's tolerance): "
            + ", ".join(parts))


def main() -> None:
    ap = argparse.ArgumentParser(description="sweep throughput of the Table 4-2 cycle")
    ap.add_argument("--n", type=int, default=2000, help="cases per sweep (default 2000)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--tol", choices=("bench", "file"), default="bench",
                    help="the benchmark's accuracy pick (default) or the base file's tolerances")
    ap.add_argument("--population", type=int, default=200,
                    help="birds of the population sweep's row (default 200; 0: no such row)")
    a = ap.parse_args()
    reltol, origin = bench_reltol() if a.tol == "bench" else (None, "the base file")
    raw = spec_dict(a.n, reltol)
    spec = parse_spec(raw)
    file_sol = tomllib.loads(BASE.read_text())["solver"]
    tol = (f"reltol {reltol:g}, abstol {reltol * ATOL_FACTOR:g} (the benchmark's accuracy pick, from {origin})"
           if reltol is not None else f"the base file's reltol {file_sol['reltol']:g}, abstol {file_sol['abstol']:g}")
    print(f"bxopt sweep benchmark: {a.n} cases of the Table 4-2 cycle (compiled engine, {tol}), {a.workers} "
          f"workers, {a.rounds} rounds; load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    res: dict[str, list[float]] = {"single_ms": [], "one core": [], f"{a.workers} cores (local pool)": []}
    if not a.no_dask:
        res[f"Dask LocalCluster, {a.workers} workers"] = []
    counts = {}
    cpu: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="bxopt-sweep-bench-") as tmp:
        tmp = Path(tmp)
        envs = cli_envs(tmp)
        files = {}
        for m in (a.n, N_SMALL):
            files[m] = tmp / f"s{m}.toml"
            files[m].write_text(spec_toml(dict(raw, n=m)))
        cli: dict[str, dict[int, list[float]]] = {label: {a.n: [], N_SMALL: []} for label in envs}
        reported: dict[str, list[float]] = {label: [] for label in envs}
        run_sweep(spec, tmp / "warm", workers=1)                 # engines built, caches warm
        for env in envs.values():                                # imports warm; the bytecode cache filled
            run_cli(files[N_SMALL], tmp / "cli-warm", a.workers, env)
        for k in range(a.rounds):
            res["single_ms"].append(single_ms(reltol))
            print(f"  round {k + 1}: single simulate {res['single_ms'][-1]:.2f} ms wall, {SINGLE_CPU[-1]:.2f} ms CPU "
                  "(the host's speed in this round)", flush=True)
            order = list(res)[1:] + list(envs)
            order = order[k % len(order):] + order[:k % len(order)]
            for key in order:
                if key in envs:
                    for m in (a.n, N_SMALL):
                        wall, rep = run_cli(files[m], tmp / f"cli{m}", a.workers, envs[key])
                        cli[key][m].append(wall)
                        if m == a.n:
                            reported[key].append(rep)
                    print(f"  round {k + 1}: {key}: {a.n / cli[key][a.n][-1]:.0f} cases/s (its sweep, as it reports "
                          f"it: {reported[key][-1]:.0f})", flush=True)
                    continue
                if key == "one core":
                    w, c, u = run_sweep(spec, tmp / "one", workers=1)
                elif key.startswith("Dask"):
                    with local_cluster(a.workers, raw, tmp) as address:
                        w, c, u = run_sweep(spec, tmp / "dask", scheduler=address)
                    u = float("nan")                    # the cluster's workers are not our children
                else:
                    w, c, u = run_sweep(spec, tmp / "pool", workers=a.workers)
                res[key].append(w)
                cpu.setdefault(key, []).append(u)
                counts[key] = c
                print(f"  round {k + 1}: {key}: {a.n / w:.0f} cases/s", flush=True)
        acc = accuracy(reltol, min(a.n, 200), a.workers, tmp) if reltol is not None else None
        pop = population_row(a.population, a.workers, tmp) if a.population > 0 else None
    single = statistics.median(res.pop("single_ms"))
    single_cpu = statistics.median(SINGLE_CPU)
    print(f"\nsingle simulate() of the cycle (warm): {single:.2f} ms wall, {single_cpu:.2f} ms CPU  (median of "
          f"{a.rounds} x 200)")
    print("| where | cases/s (incl. writing rows; median of rounds) | best round | time per case / single simulate | "
          "CPU ms per case | rows |")
    print("| --- | --- | --- | --- | --- | --- |")
    rate = {}
    for key, ws in res.items():
        w = statistics.median(ws)
        rate[key] = a.n / w
        per = 1e3 * w / a.n
        u = statistics.median(cpu[key])
        u_ms = "-" if u != u else f"{1e3 * u / a.n:.3f}"
        print(f"| {key} | {rate[key]:.0f} | {a.n / min(ws):.0f} | {per / single:.2f} (wall per case {per:.3f} ms) | "
              f"{u_ms} | "
              f"{', '.join(f'{v} {s}' for s, v in counts[key].items())} |")
    for label, ts in cli.items():
        whole, small = statistics.median(ts[a.n]), statistics.median(ts[N_SMALL])
        print(f"| {label}, {a.workers} cores, start-up and imports included | {a.n / whole:.0f} | "
              f"{a.n / min(ts[a.n]):.0f} | {1e3 * whole / a.n / single:.2f} | - | - |")
        rep = reported[label]
        print(f"| ... its sweep as the command reports it (the pool's start, the cases, the rows written; not the "
              f"interpreter, imports, case planning and warm-up) | {statistics.median(rep):.0f} | {max(rep):.0f} | "
              f"{1e3 / statistics.median(rep) / single:.2f} | - | - |")
        if whole > small:
            marg = (a.n - N_SMALL) / (whole - small)
            print(f"| ... after its start-up ({small:.2f} s for {N_SMALL} cases) | {marg:.0f} | - | "
                  f"{1e3 / marg / single:.2f} | - | - |")
    pool = rate[f"{a.workers} cores (local pool)"]
    print(f"\nlocal pool / one core: {pool / rate['one core']:.2f}x")
    for key in rate:
        if key.startswith("Dask"):
            print(f"Dask / local pool: {rate[key] / pool:.2f} (target >= 0.75)")
    u_pool = statistics.median(cpu[f"{a.workers} cores (local pool)"]) / a.n
    print(f"CPU per case on the pool (its workers and this process): {1e3 * u_pool:.3f} ms, so {a.workers} cores "
          f"kept busy would give {a.workers / u_pool:.0f} cases/s (a shared machine's stolen time is not CPU time)")
    if acc:
        print(acc)
    if pop:
        print(pop)
    print(f"load average at the end: {os.getloadavg()[0]:.2f} (the machine is shared: timings vary)")


if __name__ == "__main__":
    main()
