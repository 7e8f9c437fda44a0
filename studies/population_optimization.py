"""Design optimization of the thesis's machine for a bird population's tail (issue 13).

One design (D, omega_y, omega_z, the finger pulse's start and duration, as
``design_optimization.py``) minimizing the mean peak shackle force of the worst quarter of
a population of birds (the tail mean above their 75th percentile) instead of the worst of
the three Table 4-1 birds: ``studies/problems/table4-2_population.toml`` (8 birds at the
quantiles of ``bird_population.py``'s size distribution), solved and reported as
``design_optimization.py`` does (the same short settings in the main job, the same
outputs, plus ``birds.png``). ``bird_population.py`` then runs its 200 birds through this
design beside the thesis machine and the three-bird optimum.

Run: ``python -m studies.population_optimization [--full] [--out results/population_optimization]``.
"""

from __future__ import annotations

from pathlib import Path

from studies import design_optimization

PROBLEM = design_optimization.HERE / "problems" / "table4-2_population.toml"
#: The main job's settings: as design_optimization's, with 15 IPOPT iterations (measured:
#: the polish converges in 12 from the global stage's best).
SHORT = {**design_optimization.SHORT, "max_iter": 15}


def main(out: str | Path = "results/population_optimization", short: bool = True) -> Path:
    return design_optimization.main(out, short=short, problem_path=PROBLEM, settings=SHORT)


if __name__ == "__main__":
    design_optimization.command(__doc__, "results/population_optimization", main)
