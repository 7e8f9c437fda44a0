"""Design optimization: the lowest peak shackle force over the machine settings.

``Problem`` / ``load_problem`` (problem.py), the objective registry (objectives.py), the
NLP along a simulation's mode sequences (transcription.py) and ``optimize`` (solve.py):
a global stage on the compiled engine seeding IPOPT with exact IDAS sensitivities, the
optimum verified by re-simulation. ``write_outputs`` (report.py) writes optimum.json and
the figures.
"""

from .objectives import OBJECTIVES, objective, trajectory_peak
from .problem import Problem, SolverOptions, Variable, load_problem
from .solve import InfeasibleError, OptimizeError, OptResult, evaluate_design, optimize

__all__ = ["OBJECTIVES", "InfeasibleError", "OptResult", "OptimizeError", "Problem", "SolverOptions", "Variable",
           "evaluate_design", "load_problem", "objective", "optimize", "trajectory_peak"]
