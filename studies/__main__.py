"""``python -m studies``: the main job, every study writing into results/.

The studies are independent: they run in ``--jobs`` worker processes (default: the CPU
count, at most 2), the longest first, each printing its own lines prefixed by its name;
while any runs, a line every ``--heartbeat`` seconds says which are still running. The
report (results/README.md) is written last. Wall times go to the console only: what the
studies write is deterministic (no timings).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing import get_context

from . import report
from .runner import LONGEST_FIRST, STUDIES, run_study


def main() -> None:
    ap = argparse.ArgumentParser(description="Run the bxopt studies and write results/.")
    ap.add_argument("--only", nargs="*", choices=sorted(STUDIES), help="run only these studies")
    ap.add_argument("--results", default="results", help="results directory (default: results)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="worker processes (default: the CPU count, at most 2; 1 runs in this process)")
    ap.add_argument("--heartbeat", type=float, default=15.0, help="seconds between 'still running' lines")
    a = ap.parse_args()
    names = [n for n in LONGEST_FIRST if n in (a.only or STUDIES)]
    t_all = time.perf_counter()
    if a.jobs <= 1:
        for name in names:
            print(f"== {name}", flush=True)
            _, wall = run_study(name, a.results)
            sys.stdout = sys.__stdout__
            print(f"== {name} done in {wall:.1f} s", flush=True)
    else:
        with ProcessPoolExecutor(max_workers=a.jobs, mp_context=get_context("spawn")) as pool:
            running = {pool.submit(run_study, n, a.results): n for n in names}
            print(f"== running {', '.join(names)} on {a.jobs} workers", flush=True)
            while running:
                done, _ = wait(running, timeout=a.heartbeat, return_when=FIRST_COMPLETED)
                for f in done:
                    name, wall = f.result()
                    del running[f]
                    print(f"== {name} done in {wall:.1f} s", flush=True)
                if not done:
                    print(f"== still running ({time.perf_counter() - t_all:.0f} s): "
                          f"{', '.join(sorted(running.values()))}", flush=True)
    print(f"== report: {report.main(a.results)}")
    print(f"== all done in {time.perf_counter() - t_all:.1f} s")


if __name__ == "__main__":
    main()
