"""``python -m studies``: the main job, every study writing into results/."""

from __future__ import annotations

import argparse
import time

from . import appendix_a, contact_cases, core_cases, machine_cycle, report, thesis_ch3, thesis_ch4, thesis_prelim

STUDIES = {"core_cases": core_cases, "contact_cases": contact_cases, "thesis_ch3": thesis_ch3,
           "thesis_ch4": thesis_ch4, "thesis_prelim": thesis_prelim, "appendix_a": appendix_a,
           "machine_cycle": machine_cycle}


def main() -> None:
    ap = argparse.ArgumentParser(description="Run the bxopt studies and write results/.")
    ap.add_argument("--only", nargs="*", choices=sorted(STUDIES), help="run only these studies")
    ap.add_argument("--results", default="results", help="results directory (default: results)")
    a = ap.parse_args()
    for name in a.only or STUDIES:
        t0 = time.perf_counter()
        print(f"== {name}")
        STUDIES[name].main(f"{a.results}/{name}")
        print(f"== {name} done in {time.perf_counter() - t0:.1f} s")
    print(f"== report: {report.main(a.results)}")


if __name__ == "__main__":
    main()
