"""A population of birds through the thesis's machine: the distribution of peak shackle force.

The machine: Table 4-2's three functions (``three_functions_table4-2.toml``: F-1 with the
finger pulse and rigid contact, SF-2a at 4.51 rad/s, SF-2b at 8.73 rad/s to vertical) with
SF-2a and SF-2b continuing from the previous phase's end (Table 4-2's initial states
after F-1 are the medium bird's; SF-2a keeps the table's plan-view lengths L_t, L_b),
on the compiled engine.

The birds: ``bxopt.sweep``'s population method, size s between Table 4-1's small (s = 0)
and large (s = 1) birds, every mass, length and semi-axis interpolated piecewise-linearly
through the three Table 4-1 birds (``bxopt.sweep.BIRD_SIZE``); s ~ normal(0.5, 0.18)
truncated to [0, 1] (a stated assumption: the thesis gives no size distribution). Start
posture: each bird at rest on the pallet at F-1's start (``initial = "rest"``,
``bxopt.hybrid.posture``: static equilibrium under its joint springs, gravity, the pinned toe and
the surface), the joints' rest angles those of the file (Table 4-2's F-1 angles). SF-2a's
plan-view lengths (Table 4-2's L_t, L_b for the medium bird) are scaled with each bird's
legs ((L1 + L2 + L3) and L4 against the medium bird's); without that the SF-2a peak would
follow the mass alone. ``--posture explicit`` starts every bird at Table 4-2's F-1 angles
instead.

The optimized design: ``--design FILE`` (the ``optimum.json`` that ``bxopt optimize``
writes, whose "design" maps design names to values, or a TOML table of design names and
values) runs the same birds through it and overlays its distribution;
``OPTIMIZED_DESIGN`` is the hook to fix one in the study; without either, the main job's
optimum (``results/design_optimization/optimum.json``, when it exists) is used. The
population-tail design (``results/population_optimization/optimum.json``: the lowest mean
peak of the worst quarter of 8 birds of this size distribution) is overlaid too when it
exists.

Writes ``results/bird_population/``: rows.csv per design (one row per bird), peaks.png
(histogram of the peak toe force and its scatter against the body mass) and README.md
with quantiles read from the rows. Command: ``python -m studies.bird_population``.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from pathlib import Path

import numpy as np

from bxopt.sweep import parse_spec, read_rows, sweep

HERE = Path(__file__).resolve().parent
BASE = HERE / "scenarios" / "three_functions_table4-2.toml"
N_BIRDS = 200
SEED = 20090601
SIZE = {"dist": "normal", "mean": 0.5, "sd": 0.18}
#: The explicit start posture (``posture = "explicit"``), deg: Table 4-2's F-1 angles.
POSTURE = [15.0, 58.38, 55.27, 4.89]
#: Design values of the optimized machine (design names -> values), or None until the
#: optimizer's result is given (``--design``).
OPTIMIZED_DESIGN: dict | None = None
#: What the overlaid designs are (README).
DESIGN_NOTES = {"optimized design": "optimized design: results/design_optimization's, the lowest worst peak of the "
                                    "three Table 4-1 birds",
                "population-tail design": "population-tail design: results/population_optimization's, the lowest "
                                          "mean peak of the worst quarter of 8 birds of this size distribution"}
OUTPUTS = ["peak.F_toe", "peak.F_toe_n", "touchdown.count", "touchdown[0].avg_force_toe_N",
           "summary.residuals.C_max_m"]


def base_dict(design: dict | None = None) -> dict:
    """The machine as a scenario dict: phases after F-1 continue, compiled engine, and a
    design's values set by their names."""
    from bxopt.config import scenario_from_dict
    from bxopt.sweep import set_value

    d = tomllib.loads(BASE.read_text())
    for ph in d["phase"][1:]:
        ph.pop("initial", None)
    d = set_value(d, "solver.formulation", "compiled")
    base = scenario_from_dict(d)
    for name, v in (design or {}).items():
        d = set_value(d, name, v, base)
    return d


def prepare(n: int = N_BIRDS, design: dict | None = None, posture: str = "rest") -> dict:
    """The sweep file (as a dict) of the population through a design."""
    pop = {"size": SIZE, "posture": posture, "posture_phase": 0, "scale_plan": True}
    if posture == "explicit":
        pop.update(phi_deg_small=POSTURE, phi_deg_large=POSTURE)
    return {"title": "bird population through the Table 4-2 machine", "base": base_dict(design),
            "method": "population", "n": n, "seed": SEED, "outputs": OUTPUTS, "population": pop}


def _optimum_beside(out: Path, study: str = "design_optimization") -> dict | None:
    """The design of one of the main job's optimizations (``<study>/optimum.json`` beside
    ``out``), if it has run: the population then goes through that machine too."""
    import json

    p = out.parent / study / "optimum.json"
    return json.loads(p.read_text())["design"] if p.is_file() else None


def main(out: str | Path = "results/bird_population", n: int = N_BIRDS, design: dict | None = None,
         workers: int | None = None, plots: bool = True, posture: str = "rest", population_design: bool = True) -> Path:
    out = Path(out)
    given = design is not None or OPTIMIZED_DESIGN is not None
    design = design if design is not None else (OPTIMIZED_DESIGN or _optimum_beside(out))
    notes = dict(DESIGN_NOTES)
    if given:
        notes["optimized design"] = "optimized design: the one given (--design or OPTIMIZED_DESIGN)"
    runs = {"thesis machine": ("thesis", prepare(n, posture=posture))}
    if design:
        runs["optimized design"] = ("optimized", prepare(n, design, posture))
    tail = _optimum_beside(out, "population_optimization") if population_design else None
    if tail:
        runs["population-tail design"] = ("population_optimized", prepare(n, tail, posture))
    rows = {}
    for label, (sub, spec) in runs.items():
        d = out / sub
        sweep(parse_spec(spec), d, workers=workers, force=True, progress=False)
        rows[label] = read_rows(d / "rows.csv")
    lines = ["# Bird population through the Table 4-2 machine", "",
             f"{n} birds, size s ~ normal({SIZE['mean']}, {SIZE['sd']}) truncated to [0, 1] between Table 4-1's "
             "small (s = 0) and large (s = 1) birds (masses, lengths, semi-axes interpolated piecewise-linearly "
             "through the three Table 4-1 birds); start posture: "
             + ("each bird at rest on the pallet (initial = \"rest\")" if posture == "rest" else
                "Table 4-2's F-1 angles for every bird")
             + "; SF-2a's L_t, L_b scaled with the bird's legs. Machine: three_functions_table4-2.toml with SF-2a "
             "and SF-2b continuing from the previous phase, compiled engine. Peak toe force = max |F_toe| over the "
             "run." + ("" if len(runs) == 1 else
                       " Designs: the thesis machine (Table 4-2); " + "; ".join(notes[k] for k in runs if k in notes)
                       + ". The main job's optimized designs were optimized on the run of table4-2_three_birds.toml "
                       "(every bird from Table 4-2's F-1 angles, SF-2a from Table 4-2's plan-view start) and are run "
                       "here from rest with SF-2a continuing, as the thesis machine is."), "",
             "| design | birds ok | not ok | peak F_toe median (N) | 5 % | 95 % | max | phase of the peak (most) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for label, rs in rows.items():
        ok = [r for r in rs if r["status"] == "ok"]
        f = np.array([r["peak.F_toe"] for r in ok])
        phases = [r["peak.F_toe.phase"] for r in ok]
        common = max(set(phases), key=phases.count) if phases else "-"
        q = np.percentile(f, [50, 5, 95]) if f.size else [math.nan] * 3
        lines.append(f"| {label} | {len(ok)} | {len(rs) - len(ok)} | {q[0]:.2f} | {q[1]:.2f} | {q[2]:.2f} | "
                     f"{f.max() if f.size else math.nan:.2f} | {common} |")
    bad = [r for rs in rows.values() for r in rs if r["status"] != "ok"]
    if bad:
        lines += ["", "Cases that did not run (status: message):", ""]
        lines += [f"- case {r['case']} (s = {r['bird.size']:.3f}): {r['status']}: {r['error']}" for r in bad[:10]]
    if plots:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from bxopt.sweep import bird_of_size

        fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
        allf = [r["peak.F_toe"] for rs in rows.values() for r in rs if r["status"] == "ok"]
        bins = np.linspace(min(allf), max(allf), 31) if allf else 30
        for label, rs in rows.items():
            ok = [r for r in rs if r["status"] == "ok"]
            f = [r["peak.F_toe"] for r in ok]
            m = [sum(bird_of_size(r["bird.size"])["m"]) for r in ok]
            a1.hist(f, bins=bins, alpha=0.6, label=label)
            a2.plot(m, f, ".", ms=3, label=label)
        a1.set_xlabel("peak toe (shackle) force, N")
        a1.set_ylabel("birds")
        a1.legend()
        a2.set_xlabel("bird mass, kg")
        a2.set_ylabel("peak toe force, N")
        fig.tight_layout()
        fig.savefig(out / "peaks.png", dpi=110)
        plt.close(fig)
        lines += ["", "![peak toe force](peaks.png)"]
    (out / "README.md").write_text("\n".join(lines) + "\n")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/bird_population")
    ap.add_argument("--n", type=int, default=N_BIRDS)
    ap.add_argument("--design", default=None, help="optimum.json of bxopt optimize, or TOML: design name = value")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--posture", choices=("rest", "explicit"), default="rest")
    a = ap.parse_args()
    des = None
    if a.design:
        import json

        text = Path(a.design).read_text()
        des = json.loads(text)["design"] if a.design.endswith(".json") else tomllib.loads(text)
    print(f"wrote {main(a.out, a.n, des, a.workers, posture=a.posture)}")
