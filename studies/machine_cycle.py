"""The Table 4-2 machine cycle with each pallet motion law: the toe force over the cycle.

F-1, then SF-2a's 45 deg swing and SF-2b's tip to vertical, each from rest to rest in the
constant rate's motion time (Table 4-2's omega) and held for the dwell after its stop
(``studies/scenarios/cycle_table4-2_<bird>_<law>.toml``). ``prepare(output_dt)`` returns
the scenarios; ``main(out)`` runs them (the compiled engine when a C compiler is there,
else the DAE) and writes ``toe_force_cycle.png`` (medium bird: the shackle's force on the
toe over the whole cycle, constant rate against the smooth laws), ``peaks.csv`` (every
bird and law: the cycle's peak toe force, its time and phase, the per-phase peaks and the
window-edge flags) and ``README.md``.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import replace
from pathlib import Path

import numpy as np

from bxopt import Scenario, load_scenario, simulate
from bxopt.backends import compiled as engine

HERE = Path(__file__).resolve().parent
BIRDS = ("small", "medium", "large")
LAWS = ("constant-rate", "cycloidal", "modified-trapezoid", "modified-sine", "3-4-5")
COLORS = {"constant-rate": "k", "cycloidal": "tab:blue", "modified-trapezoid": "tab:orange",
          "modified-sine": "tab:green", "3-4-5": "tab:red"}


def scenario_path(bird: str, law: str) -> Path:
    return HERE / "scenarios" / f"cycle_table4-2_{bird}_{law}.toml"


def prepare(output_dt: float | None = None, birds=BIRDS, laws=LAWS) -> dict[tuple[str, str], Scenario]:
    """The cycle scenarios by (bird, law), optionally on a coarser output grid, on the
    compiled engine when it can be built here."""
    form = "compiled" if engine.compiler() is not None else "dae"
    out = {}
    for b in birds:
        for law in laws:
            s = load_scenario(scenario_path(b, law))
            sol = replace(s.solver, formulation=form, **({"output_dt": output_dt} if output_dt else {}))
            out[(b, law)] = replace(s, solver=sol)
    return out


def _plot(runs: dict, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 4.2))
    ax = fig.add_subplot()
    first = next(iter(runs.values()))
    for law, tr in runs.items():
        ax.plot(tr.t, np.hypot(tr["F_toe_x"], tr["F_toe_y"]), color=COLORS.get(law), lw=1.0 if law != "constant-rate"
                else 1.6, label=law)
    for info in first.phases:
        ax.axvline(info.t_start, color="0.7", lw=0.8)
        ax.text(info.t_start + 0.005, 0.97, info.name, transform=ax.get_xaxis_transform(), va="top", fontsize=8)
    for e in first.events:
        if e["kind"] == "motion_stop":
            ax.axvline(e["t"], color="0.7", lw=0.8, ls="--")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("shackle force on the toe |F_toe| [N]")
    ax.set_title("Table 4-2 cycle, medium bird: pallet motion laws at the same motion time "
                 "(dashed: stops)", fontsize=9)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, 0.9))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(out: str | Path = "results/machine_cycle", output_dt: float | None = None, plots: bool = True,
         birds=BIRDS, laws=LAWS) -> Path:
    """Run every bird and law; a failing run is recorded and the others go on."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows, medium = [], {}
    for (bird, law), s in prepare(output_dt, birds, laws).items():
        try:
            tr = simulate(s)
        except Exception as e:  # noqa: BLE001 - record and carry on
            rows.append({"bird": bird, "law": law, "status": f"failed: {e}"})
            print(f"{bird} {law}: failed: {e}")
            continue
        rep = tr.peak_report()
        pk = rep["cycle"]["F_toe"]
        row = {"bird": bird, "law": law, "status": "ok", "peak_F_toe_N": pk["value"], "t_s": pk["t"],
               "phase": pk["phase"], "at_window_edge": pk["at_window_edge"],
               "t_after_phase_start_s": pk["t"] - next(p.t_start for p in tr.phases if p.name == pk["phase"])}
        for ph, d in rep["phases"].items():
            row[f"{ph}_peak_N"] = d["F_toe"]["value"]
            row[f"{ph}_peak_t_s"] = d["F_toe"]["t"]
        row["window_edge_flags"] = len(rep["flags"])
        imp = max(rep["impacts"], key=lambda i: i["impulse_toe_Ns"], default=None)
        if imp is not None:
            row.update(max_impulse_toe_Ns=imp["impulse_toe_Ns"], max_impulse_kind=imp["kind"],
                       max_impulse_phase=imp["phase"], max_impulse_t_s=imp["t"], max_impulse_avg_N=imp["toe_N"])
        row["cycle_duration_s"] = float(tr.t[-1] - tr.t[0])
        rows.append(row)
        if bird == "medium":
            medium[law] = tr
        print(f"{bird} {law}: peak toe force {pk['value']:.2f} N at t = {pk['t']:.4f} s in {pk['phase']}")
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with (out / "peaks.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    if plots and medium:
        _plot(medium, out / "toe_force_cycle.png")
    md = ["# The Table 4-2 machine cycle with each pallet motion law", "",
          "Command: `python -m studies.machine_cycle`. Scenarios: "
          "`studies/scenarios/cycle_table4-2_<bird>_<law>.toml` (F-1; SF-2a 45 deg and SF-2b 30 -> 90 deg "
          "in Table 4-2's motion times 0.174 s and 0.120 s, rest to rest, each stop followed by its dwell).", "",
          "Sampled peaks of |F_toe| (the DAE/engine's continuous force), and the largest impulse the "
          "toe takes at an event (a touch-down, a phase's start or a motion's stop: the constant rate's "
          "velocity steps are plastic impacts), with its average force over the stated impact duration "
          "(6.8 ms, the thesis's F-1 value: the rigid model has no duration of its own).", "",
          "| bird | law | peak toe force | at t | in phase | after the phase's start | SF-2a peak | SF-2b peak "
          "| largest toe impulse (avg over 6.8 ms) |",
          "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        if r["status"] != "ok":
            md.append(f"| {r['bird']} | {r['law']} | {r['status']} | | | | | | |")
            continue
        md.append(f"| {r['bird']} | {r['law']} | {r['peak_F_toe_N']:.2f} N | {r['t_s']:.4f} s | {r['phase']}"
                  f"{' (window edge)' if r['at_window_edge'] else ''} | {r['t_after_phase_start_s'] * 1e3:.1f} ms | "
                  f"{r.get('SF2a_peak_N', float('nan')):.2f} N | {r.get('SF2b_peak_N', float('nan')):.2f} N | "
                  f"{r.get('max_impulse_toe_Ns', 0.0):.3g} N s ({r.get('max_impulse_avg_N', 0.0):.0f} N), "
                  f"{r.get('max_impulse_kind', '-')} of {r.get('max_impulse_phase', '-')} at "
                  f"{r.get('max_impulse_t_s', float('nan')):.4f} s |")
    md += ["", "![toe force](toe_force_cycle.png)" if plots and medium else "", ""]
    (out / "README.md").write_text("\n".join(md))
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/machine_cycle")
    ap.add_argument("--output-dt", type=float, default=None)
    a = ap.parse_args()
    main(a.out, a.output_dt)
