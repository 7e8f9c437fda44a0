"""Benchmark (not a test): sweep throughput of the Table 4-2 cycle through ``bxopt sweep``.

Command (from the repository root)::

    python -m studies.bench.sweep_bench [--n 2000] [--rounds 3] [--workers N] [--no-dask]

The case: ``three_functions_table4-2.toml`` (F-1 -> SF-2a -> SF-2b, rigid contact, two
touch-downs and a release) on the compiled engine, a Latin hypercube over shackle.D,
phase[2].omega and bird.m[3] in narrow ranges (every case runs; fixed seed), outputs
peak.F_toe (value, time, phase), touchdown.count and touchdown[0].avg_force_toe_N.

Measured, in one process, interleaved over rounds (medians):

* single: one ``simulate`` of the base scenario (warm: engines loaded), ms of wall and of
  this process's CPU (all its threads: with the Dask LocalCluster up, its scheduler's too);
* ``bxopt.sweep.sweep`` with workers = 1 (this process), workers = all cores (the
  local fork pool, its start-up included) and on a Dask ``LocalCluster`` (processes,
  one thread each, as many workers as cores; the cluster is started once before the
  rounds, as ``--scheduler`` uses an existing one; the client's connection is included):
  cases/s of the whole call including writing the rows (rows.csv, flushed per chunk,
  the final sorted rewrite), the time per case against the single simulation and, in
  this process and the pool, the CPU time per case (this process's and its finished
  children's, the pool's workers: a shared machine's stolen time is not in it, so it
  varies less than the wall time; the cases/s 2 busy cores would give follow from it);
* the command line ``bxopt sweep FILE --out DIR`` as a subprocess on all cores (its
  interpreter start-up and imports included), once.

The targets of issue 14: >= 700 cases/s on 2 cores, Dask within 25 % of the local pool.
Nothing here asserts a timing; the numbers are what the machine gave (a shared machine
varies by 30 % and more between runs: run it when it is quiet).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

from bxopt.batch import default_workers
from bxopt.config import scenario_from_dict
from bxopt.simulate import simulate
from bxopt.sweep import parse_spec, sweep

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "studies" / "scenarios" / "three_functions_table4-2.toml"
SEED = 20090601


def spec_dict(n: int) -> dict:
    return {"base": str(BASE), "method": "lhs", "n": n, "seed": SEED,
            "outputs": ["peak.F_toe", "touchdown.count", "touchdown[0].avg_force_toe_N"],
            "fixed": {"solver.formulation": "compiled"},
            "parameters": {"shackle.D": {"low": 0.17, "high": 0.186}, "phase[2].omega": {"low": 8.2, "high": 9.2},
                           "bird.m[3]": {"low": 1.5, "high": 1.7}}}


def single_ms(reps: int = 200) -> float:
    d = tomllib.loads(BASE.read_text())
    d["solver"]["formulation"] = "compiled"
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


def run_sweep(spec, out: Path, **kw) -> tuple[float, dict, float]:
    """(wall s, row counts, CPU s of this process and the pool's workers) of one sweep."""
    t0, c0 = time.perf_counter(), _cpu()
    r = sweep(spec, out, force=True, progress=False, **kw)
    return time.perf_counter() - t0, r.counts, _cpu() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description="sweep throughput of the Table 4-2 cycle")
    ap.add_argument("--n", type=int, default=2000, help="cases per sweep (default 2000)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=default_workers())
    ap.add_argument("--no-dask", action="store_true")
    a = ap.parse_args()
    spec = parse_spec(spec_dict(a.n))
    cluster = None
    if not a.no_dask:
        import logging

        from distributed import LocalCluster

        cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.CRITICAL)
    print(f"bxopt sweep benchmark: {a.n} cases of the Table 4-2 cycle (compiled engine), {a.workers} workers, "
          f"{a.rounds} rounds; load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    res: dict[str, list[float]] = {"single_ms": [], "one core": [], f"{a.workers} cores (local pool)": []}
    if cluster is not None:
        res[f"Dask LocalCluster, {a.workers} workers"] = []
    counts = {}
    cpu: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory(prefix="bxopt-sweep-bench-") as tmp:
        tmp = Path(tmp)
        run_sweep(spec, tmp / "warm", workers=1)                 # engines built, caches warm
        for k in range(a.rounds):
            res["single_ms"].append(single_ms())
            order = list(res)[1:]
            order = order[k % len(order):] + order[:k % len(order)]
            for key in order:
                if key == "one core":
                    w, c, u = run_sweep(spec, tmp / "one", workers=1)
                elif key.startswith("Dask"):
                    w, c, u = run_sweep(spec, tmp / "dask", scheduler=cluster.scheduler_address)
                    u = float("nan")                    # the cluster's workers are not our children
                else:
                    w, c, u = run_sweep(spec, tmp / "pool", workers=a.workers)
                res[key].append(w)
                cpu.setdefault(key, []).append(u)
                counts[key] = c
                print(f"  round {k + 1}: {key}: {a.n / w:.0f} cases/s", flush=True)
        p = tmp / "s.toml"
        p.write_text(f'base = "{BASE}"\nmethod = "lhs"\nn = {a.n}\nseed = {SEED}\n'
                     'outputs = ["peak.F_toe", "touchdown.count", "touchdown[0].avg_force_toe_N"]\n'
                     '[fixed]\n"solver.formulation" = "compiled"\n[parameters]\n'
                     '"shackle.D" = {low = 0.17, high = 0.186}\n"phase[2].omega" = {low = 8.2, high = 9.2}\n'
                     '"bird.m[3]" = {low = 1.5, high = 1.7}\n')
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "bxopt", "sweep", str(p), "--out", str(tmp / "cli"), "--quiet",
                        "--workers", str(a.workers)], check=True, capture_output=True)
        cli = time.perf_counter() - t0
    if cluster is not None:
        cluster.close()
    single = statistics.median(res.pop("single_ms"))
    single_cpu = statistics.median(SINGLE_CPU)
    print(f"\nsingle simulate() of the cycle (warm): {single:.2f} ms wall, {single_cpu:.2f} ms CPU  (median of "
          f"{a.rounds} x 200)")
    print("| where | cases/s (incl. writing rows) | time per case / single simulate | CPU ms per case | rows |")
    print("| --- | --- | --- | --- | --- |")
    rate = {}
    for key, ws in res.items():
        w = statistics.median(ws)
        rate[key] = a.n / w
        per = 1e3 * w / a.n
        u = statistics.median(cpu[key])
        u_ms = "-" if u != u else f"{1e3 * u / a.n:.3f}"
        print(f"| {key} | {rate[key]:.0f} | {per / single:.2f} (wall per case {per:.3f} ms) | {u_ms} | "
              f"{', '.join(f'{v} {s}' for s, v in counts[key].items())} |")
    print(f"| command line `bxopt sweep`, {a.workers} cores, start-up and imports included | {a.n / cli:.0f} | "
          f"{1e3 * cli / a.n / single:.2f} | - | - |")
    pool = rate[f"{a.workers} cores (local pool)"]
    print(f"\nlocal pool / one core: {pool / rate['one core']:.2f}x")
    for key in rate:
        if key.startswith("Dask"):
            print(f"Dask / local pool: {rate[key] / pool:.2f} (target >= 0.75)")
    u_pool = statistics.median(cpu[f"{a.workers} cores (local pool)"]) / a.n
    print(f"CPU per case on the pool (its workers and this process): {1e3 * u_pool:.3f} ms, so {a.workers} cores "
          f"kept busy would give {a.workers / u_pool:.0f} cases/s (a shared machine's stolen time is not CPU time)")
    print(f"load average at the end: {os.getloadavg()[0]:.2f} (the machine is shared: timings vary)")


if __name__ == "__main__":
    main()
