"""Outputs of an optimization: optimum.json and the figures.

- optimum.json: ``OptResult.to_json()`` (design, objective, constraint values and
  multipliers, IPOPT status and iterations, outer rounds, global stage, counts; no
  timings: those go to the console);
- requirement.png: the objective's per-sample value (e.g. |F_toe|) at the base design and
  at the optimum, each bird, against the bound s* the optimum holds;
- convergence.png: IPOPT's objective and primal infeasibility per iteration (all rounds);
- peak_map.png: the re-simulated peak over two variables (the others at the optimum),
  the optimum marked (a line over one variable for one-variable problems);
- birds.png (with ``objective.percentile``): every bird's peak at the base design and at
  the optimum against its size or order, with the tail mean, the percentile and the
  worst bird of each.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .objectives import objective
from .problem import Problem
from .solve import OptResult, evaluate_design


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


def write_outputs(result: OptResult, problem: Problem, out: str | Path, map_n: int | None = None,
                  progress=None) -> list[Path]:
    """Write optimum.json and the figures to ``out``; returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    p = out / "optimum.json"
    p.write_text(json.dumps(_jsonable(result.to_json()), indent=1))
    files.append(p)
    obj = objective(problem.objective)

    def per_sample(tr):
        ch = {c: np.asarray(tr[c]) for c in obj.channels}
        return np.max(np.vstack(obj.terms(ch, np)), axis=0)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    many = len(result.birds) > 6                 # a population: no legend entry per bird
    for i, (tb, to) in enumerate(zip(result.trajectories["base"], result.trajectories["opt"])):
        lab = result.birds[i]["bird"]
        c = plt.cm.viridis(i / max(1, len(result.birds) - 1)) if many else f"C{i}"
        ax.plot(tb.t, per_sample(tb), color=c, lw=0.6 if many else 0.8, ls="--",
                label=None if many else f"{lab}: base design")
        ax.plot(to.t, per_sample(to), color=c, lw=0.9 if many else 1.2, label=None if many else f"{lab}: optimum")
    if many:
        ax.plot([], [], "k--", lw=0.6, label="base design (each bird)")
        ax.plot([], [], "k-", lw=0.9, label="optimum (each bird, colour by order)")
    if result.tail is None:
        ax.axhline(result.peak_nlp, color="k", lw=0.8, ls=":", label=f"bound s* = {result.peak_nlp:.4g} {obj.unit}")
    else:
        ax.axhline(result.tail["opt"]["level"], color="k", lw=0.8, ls=":",
                   label=f"optimum's tail level t = {result.tail['opt']['level']:.4g} {obj.unit}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"{obj.name} per sample ({obj.unit})")
    ax.set_title(obj.doc)
    ax.legend(fontsize=7)
    files.append(_save(fig, out / "requirement.png", plt))

    if result.history:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        k = np.arange(len(result.history))
        a1.plot(k, [h["objective"] for h in result.history], "o-", ms=3)
        a1.set_ylabel(f"objective ({obj.unit})")
        a2.semilogy(k, [max(h["inf_pr"], 1e-16) for h in result.history], "o-", ms=3)
        a2.set_ylabel("primal infeasibility")
        a2.set_xlabel("IPOPT iteration (all rounds and starts)")
        for j in range(1, len(result.history)):
            if result.history[j]["iter"] == 0:
                a1.axvline(j - 0.5, color="0.7", lw=0.8)
                a2.axvline(j - 0.5, color="0.7", lw=0.8)
        files.append(_save(fig, out / "convergence.png", plt))

    if result.tail is not None:
        files.append(_birds_plot(result, out, plt))
    n = map_n or problem.solver.map_n
    if n and n >= 2:
        files.append(_peak_map(result, problem, out, n, plt, progress))
    return files


def _save(fig, path: Path, plt) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _birds_plot(result: OptResult, out: Path, plt) -> Path:
    """Every bird's peak, base design and optimum, with each design's tail mean,
    percentile and worst bird."""
    q = result.tail["percentile"]
    x = np.arange(len(result.birds))
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for key, lab, c, m in (("base", "base design", "C0", "o"), ("opt", "optimum", "C1", "s")):
        pk = [b[f"peak_{key}"] for b in result.birds]
        t = result.tail[key]
        ax.plot(x, pk, m, color=c, label=f"{lab}: each bird")
        ax.axhline(t["tail_mean"], color=c, lw=1.2, label=f"{lab}: tail mean above p{q:g} = {t['tail_mean']:.4g}")
        ax.axhline(t["percentile_value"], color=c, lw=0.8, ls="--",
                   label=f"{lab}: p{q:g} = {t['percentile_value']:.4g}")
    ax.set_xticks(x, [b["bird"] for b in result.birds], rotation=45, fontsize=7)
    ax.set_xlabel("bird")
    ax.set_ylabel(f"peak ({result.unit})")
    ax.legend(fontsize=7)
    ax.set_title("the birds' peaks (the objective: the mean of the tail above the percentile)", fontsize=9)
    return _save(fig, out / "birds.png", plt)


def _peak_map(result: OptResult, problem: Problem, out: Path, n: int, plt, progress) -> Path:
    from .solve import bird_runs

    try:
        bases = bird_runs(problem, "compiled")
        evaluate_design(problem, bases, np.array([result.design[k] for k in problem.names]))
    except Exception:                                  # no C compiler: the DAE
        bases = bird_runs(problem, "dae")
    names = problem.names
    pair = problem.solver.map or tuple(names[:2])
    var = {v.name: v for v in problem.variables}
    d_opt = np.array([result.design[k] for k in names])

    def peak(vals: dict) -> float:
        d = d_opt.copy()
        for k, v in vals.items():
            d[names.index(k)] = v
        try:
            return evaluate_design(problem, bases, d)["peak"]
        except Exception:
            return np.nan

    fig, ax = plt.subplots(figsize=(6, 4.8))
    if len(pair) == 1 or len(names) == 1:
        a = var[names[0]]
        xs = np.linspace(a.lower, a.upper, max(n, 3) * 4)
        ax.plot(xs, [peak({a.name: x}) for x in xs], "-", lw=1)
        ax.plot([result.design[a.name]], [result.peak_sim], "r*", ms=12, label="optimum")
        ax.set_xlabel(a.name)
        ax.set_ylabel(f"peak ({result.unit})")
    else:
        a, b = var[pair[0]], var[pair[1]]
        xs, ys = np.linspace(a.lower, a.upper, n), np.linspace(b.lower, b.upper, n)
        Z = np.array([[peak({a.name: x, b.name: y}) for x in xs] for y in ys])
        cs = ax.contourf(xs, ys, Z, levels=20, cmap="viridis")
        fig.colorbar(cs, ax=ax, label=f"peak ({result.unit})")
        ax.plot([result.design[a.name]], [result.design[b.name]], "r*", ms=14, label="optimum")
        ax.plot([result.base_design[a.name]], [result.base_design[b.name]], "wo", ms=6, label="base design")
        ax.set_xlabel(a.name)
        ax.set_ylabel(b.name)
    ax.legend(fontsize=8)
    ax.set_title("re-simulated peak (other variables at the optimum)", fontsize=9)
    p = _save(fig, out / "peak_map.png", plt)
    if progress:
        progress(f"peak map: {p}")
    return p
