"""Core cases of Table 4-2 without body contact: F-1, SF-2b, and F-1 -> SF-2b.

``prepare(output_dt)`` returns the scenarios (tests call it at a coarse grid);
``main(out)`` simulates them and writes trajectory.csv, summary.json and figures to
``results/core_cases/<case>/`` plus an index ``results/core_cases/summary.md``.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

from bxopt import Scenario, load_scenario, simulate
from bxopt.cli import write_run

HERE = Path(__file__).resolve().parent
CASES = {
    "f1": HERE / "scenarios" / "f1_table4-2.toml",
    "sf2b": HERE / "scenarios" / "sf2b_table4-2.toml",
    "f1_sf2b": HERE / "scenarios" / "f1_sf2b_table4-2.toml",
}


def prepare(output_dt: float | None = None) -> dict[str, Scenario]:
    """The scenarios of this study, optionally on a coarser output grid."""
    out = {}
    for name, path in CASES.items():
        s = load_scenario(path)
        if output_dt is not None:
            s = replace(s, solver=replace(s.solver, output_dt=output_dt))
        out[name] = s
    return out


def main(out: str | Path = "results/core_cases", output_dt: float | None = None, plots: bool = True) -> Path:
    """Run every case; a failing case is recorded and the others go on."""
    out = Path(out)
    rows = []
    for name, s in prepare(output_dt).items():
        t0 = time.perf_counter()
        try:
            tr = simulate(s)
        except Exception as e:  # noqa: BLE001 - record and carry on
            rows.append(f"| {name} | failed: {e} | | | |")
            print(f"{name}: failed: {e}")
            continue
        wall = time.perf_counter() - t0
        write_run(tr, s, out / name, plots=plots)
        pk, res = tr.peaks(), tr.residuals()
        rows.append(f"| {name} | {pk['F_toe']['value']:.2f} N at {pk['F_toe']['t']:.3f} s | "
                    f"{pk['F_toe_t']['value']:.2f} / {pk['F_toe_n']['value']:.2f} N | {res['C_max_m']:.1e} m | "
                    f"{res['energy_max_J']:.1e} J |")
        print(f"{name}: peak shackle force {pk['F_toe']['value']:.2f} N, wrote {out / name} ({wall * 1e3:.0f} ms)")
    md = ["# Core cases (Table 4-2, no body contact yet)", "",
          "Command: `python -m studies.core_cases`. Without the contact model the body passes "
          "through the shackle plane, so these are not yet the thesis's F-1/SF-2b results.", "",
          "| case | peak shackle force | peak tangential / normal | max constraint residual "
          "| max energy residual |", "| --- | --- | --- | --- | --- |", *rows, ""]
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.md").write_text("\n".join(md))
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/core_cases")
    ap.add_argument("--output-dt", type=float, default=None)
    a = ap.parse_args()
    main(a.out, a.output_dt)
