"""The studies of the main job and how a worker process runs one (``studies.__main__``)."""

from __future__ import annotations

import sys
import time

from . import (
    appendix_a,
    bird_population,
    calibration,
    contact_cases,
    core_cases,
    cycle_optimization,
    design_optimization,
    machine_cycle,
    population_optimization,
    thesis_ch3,
    thesis_ch4,
    thesis_prelim,
)

STUDIES = {"core_cases": core_cases, "contact_cases": contact_cases, "thesis_ch3": thesis_ch3,
           "thesis_ch4": thesis_ch4, "thesis_prelim": thesis_prelim, "appendix_a": appendix_a,
           "machine_cycle": machine_cycle, "calibration": calibration, "design_optimization": design_optimization,
           "bird_population": bird_population, "cycle_optimization": cycle_optimization,
           "population_optimization": population_optimization}
#: Order of submission to the workers: the longest studies first (measured cost order).
LONGEST_FIRST = ("cycle_optimization", "population_optimization", "design_optimization", "thesis_ch3",
                 "contact_cases", "thesis_ch4", "calibration", "core_cases",
                 "bird_population", "thesis_prelim", "machine_cycle", "appendix_a")


class _Prefixed:
    """A text stream that starts every line with ``[name] ``."""

    def __init__(self, stream, name: str) -> None:
        self.stream, self.prefix, self.at_start = stream, f"[{name}] ", True

    def write(self, s: str) -> int:
        for part in s.splitlines(keepends=True):
            if self.at_start:
                self.stream.write(self.prefix)
            self.stream.write(part)
            self.at_start = part.endswith("\n")
        self.stream.flush()
        return len(s)

    def flush(self) -> None:
        self.stream.flush()


def run_study(name: str, results: str) -> tuple[str, float]:
    """Run one study (in a worker process), its output prefixed with its name."""
    sys.stdout = _Prefixed(sys.__stdout__, name)
    t0 = time.perf_counter()
    STUDIES[name].main(f"{results}/{name}")
    return name, time.perf_counter() - t0
