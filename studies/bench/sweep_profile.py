"""Benchmark (not a test): where a sweep case's time goes, stage by stage.

Command (from the repository root)::

    python -m studies.bench.sweep_profile [--n 400] [--rounds 3] [--tol bench|file]

The cases are ``sweep_bench``'s (the Table 4-2 three-function run on the compiled engine, a
Latin hypercube over shackle.D, phase[2].omega and bird.m[3], at its tolerance: the
benchmark's accuracy pick by default, ``--tol file`` the base file's), each run in this process by
``bxopt.sweep.evaluate`` as a sweep's worker runs it. The stages are timed by wrapping the
functions that do them (in this process only; each stage's time is its own, without the
stages it calls), the compiled phase loop's C call (``bx_phase``) among them, so the table
splits a case into the C engine and the Python around it:

* scenario: the case's dict (``case_dict``) and its validation (``scenario_from_dict``);
* start maps, phase set-up (the modes' parameter vectors and grid), the phase loop's
  wrapper (``compiled.run_phase`` less its C call), the segments' and events' records
  (``run_phase_compiled``), the phases' trajectories and their join (``concat``);
* outputs: the row's values (``extract``);
* the rest of ``simulate`` and ``evaluate`` (the loop itself, the stderr guard, the row).

Medians over rounds of ms per case; the wrappers add ~1 us a call. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import bxopt.backends.compiled as compiled
import bxopt.config as config
import bxopt.sweep as sweep_mod
from bxopt.sweep import cases, evaluate, parse_spec

from .sweep_bench import bench_reltol, spec_dict

SIM = sys.modules["bxopt.simulate"]     # the module (``bxopt.simulate`` the name is the function)

#: (label, module, function name) of each timed stage.
STAGES = [
    ("scenario: case dict", sweep_mod, "case_dict"),
    ("scenario: validation", config, "scenario_from_dict"),
    ("start maps", SIM, "start_state"),
    ("phase set-up", compiled, "phase_setup"),
    ("phase loop wrapper", compiled, "run_phase"),
    ("segments and event records", compiled, "run_phase_compiled"),
    ("phase trajectories", SIM, "_segments_to_trajectory"),
    ("join of the phases", SIM, "concat"),
    ("outputs (extract)", sweep_mod, "extract"),
    ("simulate's own loop", SIM, "simulate"),
]


class _Clock:
    """Exclusive times: a stage's time less the timed stages it called."""

    def __init__(self) -> None:
        self.total: dict[str, float] = {}
        self.stack: list[float] = []

    def wrap(self, label: str, f):
        def timed(*a, **k):
            self.stack.append(0.0)
            t0 = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                dt = time.perf_counter() - t0
                inner = self.stack.pop()
                self.total[label] = self.total.get(label, 0.0) + dt - inner
                if self.stack:
                    self.stack[-1] += dt
        timed.__wrapped__ = f
        return timed


class _TimedLib:
    """The phase loop's library with its C call timed as a stage."""

    def __init__(self, lib, clock: _Clock) -> None:
        self._lib, self.bx_phase = lib, clock.wrap("C engine (bx_phase)", lib.bx_phase)

    def __getattr__(self, name):
        return getattr(self._lib, name)


def main() -> None:
    ap = argparse.ArgumentParser(description="where a sweep case's time goes")
    ap.add_argument("--n", type=int, default=400, help="cases per round (default 400)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--tol", choices=("bench", "file"), default="bench")
    a = ap.parse_args()
    reltol = bench_reltol()[0] if a.tol == "bench" else None
    raw = spec_dict(a.n, reltol)
    cs = cases(parse_spec(raw))
    ctx = {"key": "profile", "raw": raw, "root": "."}
    for i, c in enumerate(cs[:50]):                      # engines loaded, caches warm
        evaluate(ctx, (i, c))
    clock = _Clock()
    util = compiled.util()
    plain_lib = util._lib
    swaps = [(mod, name, getattr(mod, name), clock.wrap(label, getattr(mod, name))) for label, mod, name in STAGES]
    swaps.append((util, "_lib", plain_lib, _TimedLib(plain_lib, clock)))
    plain, walls, per = [], [], {}
    for _ in range(a.rounds):                           # unwrapped and wrapped rounds alternate
        t0 = time.perf_counter()
        for i, c in enumerate(cs):
            evaluate(ctx, (i, c))
        plain.append(1e3 * (time.perf_counter() - t0) / len(cs))
        for obj, name, _, timed in swaps:
            setattr(obj, name, timed)
        clock.total.clear()
        t0 = time.perf_counter()
        try:
            for i, c in enumerate(cs):
                evaluate(ctx, (i, c))
        finally:
            for obj, name, orig, _ in swaps:
                setattr(obj, name, orig)
        wall = time.perf_counter() - t0
        walls.append(1e3 * wall / len(cs))
        rest = wall - sum(clock.total.values())
        for k, v in list(clock.total.items()) + [("evaluate's own (stderr guard, row)", rest)]:
            per.setdefault(k, []).append(1e3 * v / len(cs))
    tol = f"reltol {reltol:g}" if reltol is not None else "the file's reltol 1e-8"
    print(f"sweep case profile: {a.n} cases of the Table 4-2 cycle (compiled engine, {tol}), {a.rounds} rounds")
    print(f"evaluate: {statistics.median(plain):.3f} ms a case unwrapped, {statistics.median(walls):.3f} ms wrapped\n")
    print("| stage | ms per case | share |")
    print("| --- | --- | --- |")
    tot = statistics.median(walls)
    for k, v in sorted(per.items(), key=lambda kv: -statistics.median(kv[1])):
        m = statistics.median(v)
        print(f"| {k} | {m:.3f} | {100 * m / tot:.0f} % |")
    c = statistics.median(per.get("C engine (bx_phase)", [0.0]))
    print(f"\nC engine {c:.3f} ms, Python {tot - c:.3f} ms a case (wrapped)")


if __name__ == "__main__":
    main()
