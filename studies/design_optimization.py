"""Design optimization of the thesis's machine for the three Table 4-1 birds (issue 13).

One design (D, omega_y, omega_z, the finger pulse's start and duration) for the small,
medium and large birds, minimizing the worst peak shackle force over the Table 4-2
three-function run: ``studies/problems/table4-2_three_birds.toml`` (bounds and their
reasons are in that file), solved by ``bxopt.optimize`` (a CMA-ES stage on the compiled
engine seeding the NLP polish, IPOPT or the SQP the file names, with exact IDAS
sensitivities, verified by re-simulation).

The main job runs it with short settings (``SHORT``: a small global stage and few NLP
iterations, a coarse peak map); ``--full`` uses the problem file's own settings, as the
benchmark ``studies/bench/optimize_bench.py`` does. Writes ``optimum.json`` (no timings),
the toe-force histories before and after against the bound, the convergence history and
the peak map, plus ``README.md`` with the thesis design's peak beside the optimum's.

Run: ``python -m studies.design_optimization [--full] [--out results/design_optimization]``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from bxopt.optimize import load_problem, optimize
from bxopt.optimize.report import write_outputs

HERE = Path(__file__).resolve().parent
PROBLEM = HERE / "problems" / "table4-2_three_birds.toml"
#: The main job's settings: the file's global stage (24 CMA-ES evaluations; with 8 the polish
#: started where the switching conditions could not hold), a short polish, one outer round.
SHORT = {"global_evals": 24, "max_iter": 10, "starts": 1, "outer_rounds": 1, "map_n": 5}


def prepare(short: bool = True, problem_path: Path = PROBLEM, settings: dict | None = None):
    """The problem, with the short settings (``settings``, default ``SHORT``) unless
    ``short`` is False."""
    pr = load_problem(problem_path)
    if short:
        pr.solver = replace(pr.solver, **(SHORT if settings is None else settings))
    return pr


def main(out: str | Path = "results/design_optimization", short: bool = True, problem_path: Path = PROBLEM,
         settings: dict | None = None) -> Path:
    out = Path(out)
    settings = SHORT if settings is None else settings
    pr = prepare(short, problem_path, settings)
    res = optimize(pr, progress=print)
    write_outputs(res, pr, out, progress=print)
    rows = "\n".join(f"| `{k}` | {res.base_design[k]:.6g} | {v:.6g} |" for k, v in res.design.items())
    def seq(b: dict) -> str:
        return ", ".join(f"{ph} {k}" for ph, k in b["sequence_opt"]) or "-"

    kept = [r for r in res.rounds if r.get("kept") == "start"]
    why = [r["sequence_note"] for r in res.rounds if r.get("sequence_note")]
    seq_why = f" ({why[-1]}: the re-simulated peak is the result)" if why and not res.sequence_agrees else ""
    nlp = {"ipopt": "IPOPT", "sqp": "SQP (CasADi's sqpmethod, qpOASES)"}[res.ipopt.get("nlp", "ipopt")]
    polish_note = (f"; it stopped short ({kept[0]['reason']}), so its start, the global stage's best, stands "
                   "(re-simulated)" if res.ipopt.get("kept_start") and kept else "")
    per_bird = "\n".join(f"| {b['bird']} | {b['peak_base']:.4f} at {b['t_peak_base']:.4f} s | {b['peak_opt']:.4f} at "
                         f"{b['t_peak_opt']:.4f} s | {seq(b)} |" for b in res.birds)
    if res.tail is None:
        birds = ", ".join(pr.birds or ("the base bird",))
        what, over, tail = "peak", "the worst over the birds", ""
    else:
        q = res.tail["percentile"]
        birds = (f"{len(res.birds)} of a population, sizes " + ", ".join(f"{x:.3f}" for x in pr.bird_sizes())
                 + " (`bxopt.sweep.BIRD_SIZE`: 0 small, 0.5 medium, 1 large)")
        what, over = f"tail mean above p{q:g}", f"the mean of the birds' peaks above their {q:g}th percentile, CVaR"
        rowt = "\n".join(f"| {lab} | {res.tail[k]['tail_mean']:.4f} | {res.tail[k]['percentile_value']:.4f} | "
                         f"{res.tail[k]['median']:.4f} | {res.tail[k]['worst']:.4f} | "
                         f"{', '.join(res.tail[k]['tail_birds'])} |"
                         for k, lab in (("base", "thesis design"), ("opt", "optimum")))
        tail = f"""
The birds' peaks ({res.unit}; the percentile by linear interpolation between the birds; the tail's
birds are those at or above the tail mean's level t):

| design | tail mean above p{q:g} (the objective) | p{q:g} | median | worst | the tail's birds |
| --- | --- | --- | --- | --- | --- |
{rowt}

![birds](birds.png)

"""
    text = f"""# Design optimization: {pr.title}

Problem: `{problem_path.relative_to(HERE.parent)}` ({'short settings of the main job' if short else 'its own settings'}:
{', '.join(f'{k} = {v}' for k, v in (settings if short else {}).items()) or 'as in the file'}).
Birds: {birds}. Objective: `{pr.objective}` ({over}).

| | {what} ({res.unit}) |
| --- | --- |
| thesis design (Table 4-2) | {res.peak_base:.4f} |
| optimum, re-simulated by the event-driven simulator | {res.peak_sim:.4f} |
| optimum, as the NLP saw it (agreement {res.agreement_rel:.1e} relative) | {res.peak_nlp:.4f} |

| variable | thesis design | optimum |
| --- | --- | --- |
{rows}

Per bird (re-simulated; peak and its time on the run's clock):

| bird | thesis design | optimum | events at the optimum |
| --- | --- | --- | --- |
{per_bird}

{tail}Polish: {nlp} {res.ipopt['status']} in {res.ipopt['iterations']} iterations{polish_note}.
Sequence of events of the re-simulation agrees with the NLP's: {res.sequence_agrees}{seq_why}.
The NLP solver's status and iterations, the outer rounds (each with the point it took: its last,
or its best iterate that meets every constraint), the constraint values and multipliers:
`optimum.json`. Figures: ![requirement](requirement.png) ![convergence](convergence.png)
"""
    (out / "README.md").write_text(text)
    return out


def command(doc: str, default_out: str, run) -> None:
    """The command line of an optimization study: ``--out`` and ``--full``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--out", default=default_out)
    ap.add_argument("--full", action="store_true", help="the problem file's own settings (slow)")
    a = ap.parse_args()
    print(run(a.out, short=not a.full))


if __name__ == "__main__":
    command(__doc__, "results/design_optimization", main)
