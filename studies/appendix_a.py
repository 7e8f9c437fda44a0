"""Thesis Appendix A: the rubber finger's damping ratio from its free decay, (A-1).

With the printed data x1 = 800, x3 = 154, n = 3, (A-1) gives delta = ln(x1 / x3) / (n - 1) =
0.824 and zeta = delta / sqrt(4 pi^2 + delta^2) = 0.130; the thesis prints 0.17 (erratum 7).
This study computes both with ``bxopt.damping``, tries the other readings of (A-1) that a
0.17 could come from, draws the decay those numbers describe (period T = 0.06 s, as printed)
and checks ``bxopt.damping.from_signal`` on it.

``main(out, quick)`` writes ``results/appendix_a/``: ``fig_a2_decay.png``, ``readings.csv``
and ``comparison.json``.

Command: ``python -m studies.appendix_a`` (or ``python -m studies --only appendix_a``).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np

from bxopt.damping import THESIS_N, THESIS_PERIOD, THESIS_X1, THESIS_XN, damping_ratio, from_signal, log_decrement

from .thesis_common import fmt, row, savefig, write_comparison

#: (A-1)'s printed results (the only literals of the comparison).
THESIS_DELTA, THESIS_ZETA = 0.82, 0.17


def readings() -> list[dict]:
    """zeta from the printed data under several readings of (A-1) (the first is the formula as printed)."""
    x1, x3, n = THESIS_X1, THESIS_XN, THESIS_N
    d = log_decrement(x1, x3, n)
    d1 = math.log(x1 / x3)
    out = [
        {"reading": "(A-1) as printed: delta = ln(x1/x3)/(n-1), zeta = delta/sqrt(4 pi^2 + delta^2)",
         "delta": d, "zeta": damping_ratio(d)},
        {"reading": "small-damping approximation zeta = delta/(2 pi)", "delta": d, "zeta": d / (2 * math.pi)},
        {"reading": "x3 taken as the next peak (n - 1 = 1)", "delta": d1, "zeta": damping_ratio(d1)},
        {"reading": "peaks half a period apart (alternating signs): zeta = delta/sqrt(pi^2 + delta^2)",
         "delta": d, "zeta": d / math.sqrt(math.pi ** 2 + d * d)},
        {"reading": "log10 instead of ln", "delta": math.log10(x1 / x3) / (n - 1),
         "zeta": damping_ratio(math.log10(x1 / x3) / (n - 1))},
        {"reading": "n counted as the number of periods (delta = ln(x1/x3)/n)", "delta": d1 / n,
         "zeta": damping_ratio(d1 / n)},
    ]
    return out


def decay(zeta: float, period: float, x1: float, t: np.ndarray) -> np.ndarray:
    """Free decay with damped period ``period`` (s), ratio ``zeta``, first peak x1 at t = 0."""
    wd = 2 * math.pi / period
    wn = wd / math.sqrt(1 - zeta * zeta)
    s = zeta * wn
    phi = math.atan2(-s, wd)                 # peak at t = 0: d/dt [e^(-s t) cos(wd t + phi)] = 0
    amp = x1 / math.cos(phi)
    return amp * np.exp(-s * t) * np.cos(wd * t + phi)


def figure_decay(z_ours: float, z_thesis: float, path: Path) -> tuple[Path, dict]:
    from matplotlib.figure import Figure

    T = THESIS_PERIOD
    t = np.linspace(0.0, 4 * T, 2001)
    x_o, x_t = decay(z_ours, T, THESIS_X1, t), decay(z_thesis, T, THESIS_X1, t)
    fit = from_signal(t, x_o, baseline=0.0)
    x3_t = float(np.interp(2 * T, t, x_t))
    fig = Figure(figsize=(10.0, 4.8), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(t * 1e3, x_o, color="tab:blue", linewidth=1.8, label=f"zeta = {z_ours:.3f} (from x1, x3 by (A-1))")
    ax.plot(t * 1e3, x_t, color="tab:red", linewidth=1.2, linestyle="--", label=f"zeta = {z_thesis:.2f} (printed)")
    ax.plot([0.0, 2 * T * 1e3], [THESIS_X1, THESIS_XN], "o", color="black", markersize=7,
            label=f"printed peaks x1 = {THESIS_X1:g}, x3 = {THESIS_XN:g}")
    ax.plot([2 * T * 1e3], [x3_t], "s", color="tab:red", markerfacecolor="white", markersize=7,
            label=f"x3 that zeta = {z_thesis:.2f} needs: {x3_t:.0f}")
    ax.axhline(0.0, color="0.6", linewidth=0.8)
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("sensor signal [counts]")
    ax.grid(True, color="0.9")
    ax.legend(fontsize="small")
    ax.set_title(f"Fig A-2 like: the free decay (A-1)'s numbers describe, damped period T = {T:g} s\n"
                 f"(bxopt.damping.from_signal on the blue curve: zeta = {fit.zeta:.4f}, T = {fit.period:.4f} s)",
                 fontsize="medium")
    return savefig(fig, path), {"fit_zeta": fit.zeta, "fit_period": fit.period, "x3_for_thesis_zeta": x3_t}


def main(out: str | Path = "results/appendix_a", quick: bool = False) -> Path:
    """Compute (A-1) and its readings; write the figure, readings.csv and comparison.json."""
    import matplotlib

    matplotlib.use("Agg")
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rd = readings()
    with (out / "readings.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["reading of (A-1)", "delta [-]", "zeta [-]"])
        for r in rd:
            w.writerow([r["reading"], f"{r['delta']:.6f}", f"{r['zeta']:.6f}"])
    d, z = rd[0]["delta"], rd[0]["zeta"]
    fig, chk = figure_decay(z, THESIS_ZETA, out / "fig_a2_decay.png")
    nearest = min(rd[1:], key=lambda r: abs(r["zeta"] - THESIS_ZETA))
    delta_17 = 2 * math.pi * THESIS_ZETA / math.sqrt(1 - THESIS_ZETA ** 2)
    rows = [
        row("app_a_delta", "finger: logarithmic decrement delta = ln(x1/x3)/(n-1), x1 = 800, x3 = 154, n = 3",
            THESIS_DELTA, d, "-", "Agrees to the printed two digits.", "App. A, (A-1)"),
        row("app_a_zeta", "finger damping ratio zeta = delta/sqrt(4 pi^2 + delta^2)", THESIS_ZETA, z, "-",
            f"Erratum 7: the printed 0.17 does not follow from the printed data and formula. zeta = 0.17 needs "
            f"delta = {fmt(delta_17)} (x3 = {fmt(chk['x3_for_thesis_zeta'])} instead of 154). Other readings of "
            f"(A-1) give {', '.join(fmt(r['zeta']) for r in rd[1:])}; the nearest, '{nearest['reading']}', "
            f"gives {fmt(nearest['zeta'])}: none gives 0.17, so the printed value is unexplained (perhaps read "
            "from other peaks of the lost Fig A-2). bxopt uses 0.130 (bxopt.model.head).", "App. A, (A-1)"),
        row("app_a_fit", "check: bxopt.damping.from_signal on the decay zeta = 0.130, T = 0.06 s", None,
            chk["fit_zeta"], "-", f"Recovers the damping ratio of the synthetic record (period "
            f"{fmt(chk['fit_period'])} s).", "bxopt.damping"),
    ]
    write_comparison(out, "appendix_a", "python -m studies.appendix_a", rows, [fig.name], [],
                     time.perf_counter() - t0, {"readings": rd, "quick": quick})
    print(f"appendix_a: wrote {out} in {time.perf_counter() - t0:.1f} s")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/appendix_a")
    ap.add_argument("--quick", action="store_true", help="(no effect: the study is instantaneous)")
    a = ap.parse_args()
    main(a.out, a.quick)
