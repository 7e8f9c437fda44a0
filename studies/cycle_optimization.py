"""Design optimization over the whole machine cycle for the three Table 4-1 birds (issue 13).

One design (D, the SF-2a and SF-2b motion times, the finger pulse's start and duration) for
the small, medium and large birds over the Table 4-2 machine cycle with its stops and
dwells (``studies/problems/cycle_three_birds.toml``: F-1 from each bird's resting posture,
modified-sine pallet motions, 0.2 s dwells; the cycle fits the line rate, a stated carousel
of 3 pallets at 150 birds/min), by ``bxopt.optimize`` as ``studies/design_optimization.py``
does (the same short settings in the main job, the same outputs).

Run: ``python -m studies.cycle_optimization [--full] [--out results/cycle_optimization]``.
"""

from __future__ import annotations

from pathlib import Path

from studies import design_optimization

PROBLEM = design_optimization.HERE / "problems" / "cycle_three_birds.toml"


def main(out: str | Path = "results/cycle_optimization", short: bool = True) -> Path:
    return design_optimization.main(out, short=short, problem_path=PROBLEM)


if __name__ == "__main__":
    design_optimization.command(__doc__, "results/cycle_optimization", main)
