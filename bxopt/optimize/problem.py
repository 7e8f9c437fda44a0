"""An optimization problem: base scenario, decision variables, objective, constraints,
birds and solver options; from a TOML file (``load_problem``) or built in Python.

Problem file (paths relative to the file)::

    base = "../scenarios/sf2b_contact_table4-2.toml"
    birds = ["small", "medium", "large"]        # optional: one design for these presets

    [population]                                # optional, instead of birds: n birds between
    n = 12                                      #   Table 4-1's small and large (bxopt.sweep's
    sampling = "quantiles"                      #   population: size, posture, scale_plan; sizes
    size = { dist = "uniform", low = 0.0, high = 1.0 }   # at the (i + 1/2) / n quantiles, or
    posture = "rest"                            #   sampling = "random" with seed)

    [set]                                       # optional: values set in the base scenario
    "solver.output_dt" = 0.004                  #   (same names as the variables)

    [[variable]]
    name = "shackle.D"                          # design-variable names (coord/NAMES.md)
    lower = 0.15
    upper = 0.20
    reason = "the body's contact point stays on the 50 mm pallet face"   # required for D

    [objective]
    kind = "peak_toe_resultant"                 # bxopt.optimize.objectives.OBJECTIVES
    percentile = 90                             # optional, several birds: the mean of the birds'
                                                #   peaks above this percentile (CVaR), not the worst
    phases = ["SF2b"]                           # optional: only these phases' samples
    smooth = "none"                             # or "lse": log-sum-exp with ``beta`` (1/N)
    beta = 20.0

    [constraints]
    birds_per_minute = 30.0                     # the simulated phases + other_time fit 60 / bpm
    other_time = 0.0                            # s of the cycle outside the simulated phases
    max_joint_torque = 2.0                      # optional welfare limit, N m
    end_theta_min_deg = 90.0                    # optional: the bird ends inverted
    guards = true                               # gap >= 0 in free, N >= 0 in contact samples

    [solver]
    nlp = "ipopt"                               # the polish's NLP solver: "ipopt" (interior
                                                #   point) or "sqp" (CasADi's SQP, qpOASES QPs)
    max_iter = 40                               # NLP iterations per round
    tol = 1e-6
    outer_rounds = 3                            # re-seeds when the re-simulated sequence differs
    global = "cma"                              # "cma", "scan" or "none"
    global_evals = 40                           # simulations of the global stage
    starts = 1                                  # polished starts (multi-start)
    seed = 1
    peak_rtol = 1e-3                            # accepted NLP / re-simulation peak disagreement
    map = ["shackle.D", "phase[0].omega"]       # optional: the peak map's two variables
    map_n = 9
    trust = 1.0                                 # each round's box: this fraction of every
                                                #   variable's range around its start (1: all)
    compiled_dae = true                         # the DAE runs (the NLP's integrators, the
                                                #   re-simulations) call each mode's DAE compiled
                                                #   to C (built once, cached on disk; false:
                                                #   CasADi's virtual machine)
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import check_table, read_toml, scenario_from_dict
from ..errors import InputError
from ..gradients import design_value, load_raw
from ..names import set_value
from ..presets import PRESETS
from ..sweep import Population, parse_population, population_bird
from .objectives import objective

_TOP = {"base", "set", "birds", "population", "variable", "objective", "constraints", "solver", "title"}
_VAR = {"name", "lower", "upper", "reason"}
_OBJ = {"kind", "phases", "smooth", "beta", "percentile"}
_POP = ("n", "sampling", "seed")
SAMPLINGS = ("quantiles", "random")
_CON = {"birds_per_minute", "other_time", "max_joint_torque", "end_theta_min_deg", "guards"}
_SOL = {"max_iter", "tol", "outer_rounds", "global", "global_evals", "starts", "seed", "peak_rtol", "map", "map_n",
        "trust", "nlp", "compiled_dae"}
GLOBAL_STAGES = ("cma", "scan", "none")
NLP_SOLVERS = ("ipopt", "sqp")


@dataclass(frozen=True)
class Variable:
    name: str
    lower: float
    upper: float
    reason: str = ""


@dataclass
class SolverOptions:
    max_iter: int = 40
    tol: float = 1e-6
    outer_rounds: int = 3
    global_stage: str = "cma"
    global_evals: int = 40
    starts: int = 1
    seed: int = 1
    peak_rtol: float = 1e-3
    map: tuple[str, str] | None = None
    map_n: int = 9
    trust: float = 1.0
    nlp: str = "ipopt"
    compiled_dae: bool = True


@dataclass
class Problem:
    """See the module doc; ``base`` is the scenario's dict form (``gradients.load_raw``)."""

    base: dict
    variables: list[Variable]
    objective: str = "peak_toe_resultant"
    phases: tuple[str, ...] | None = None
    smooth: str = "none"
    beta: float = 20.0
    birds: tuple[str, ...] | None = None
    population: Population | None = None
    population_n: int = 0
    population_sampling: str = "quantiles"
    population_seed: int = 1
    percentile: float | None = None
    birds_per_minute: float | None = None
    other_time: float = 0.0
    max_joint_torque: float | None = None
    end_theta_min_deg: float | None = None
    guards: bool = True
    solver: SolverOptions = field(default_factory=SolverOptions)
    title: str = ""

    def __post_init__(self) -> None:
        objective(self.objective)
        if self.smooth not in ("none", "lse"):
            raise InputError("objective.smooth", f"must be 'none' or 'lse', got {self.smooth!r}")
        if not self.variables:
            raise InputError("variable", "give at least one [[variable]]")
        names = [v.name for v in self.variables]
        if len(set(names)) != len(names):
            raise InputError("variable", "a variable is listed twice")
        for v in self.variables:
            design_value(self.base, v.name)
            if not (math.isfinite(v.lower) and math.isfinite(v.upper) and v.lower < v.upper):
                raise InputError(f"variable {v.name}", f"needs finite lower < upper, got [{v.lower}, {v.upper}]")
            if v.name == "shackle.D" and not v.reason.strip():
                raise InputError("variable shackle.D.reason", "state what physically bounds D (e.g. the body's "
                                                              "contact point stays on the pallet face)")
        if self.birds:
            for b in self.birds:
                if b not in PRESETS:
                    raise InputError("birds", f"unknown preset {b!r}; allowed: {', '.join(PRESETS)}")
        if self.population is not None:
            if self.birds:
                raise InputError("population", "give either birds or [population], not both")
            if self.population_n < 2:
                raise InputError("population.n", f"must be >= 2 birds, got {self.population_n}")
            if self.population_sampling not in SAMPLINGS:
                raise InputError("population.sampling", f"must be one of {', '.join(SAMPLINGS)}, got "
                                                        f"{self.population_sampling!r}")
        if self.percentile is not None:
            if not (isinstance(self.percentile, (int, float)) and 0.0 < self.percentile < 100.0):
                raise InputError("objective.percentile", f"must be in (0, 100), got {self.percentile!r}")
            if len(self.bird_sizes() if self.population is not None else (self.birds or ())) < 2:
                raise InputError("objective.percentile", "needs several birds (birds = [...] or [population])")
            if self.smooth != "none":
                raise InputError("objective.smooth", "must be 'none' with a percentile (the tail mean is an "
                                                     "epigraph already)")
        if self.birds_per_minute is not None and not self.birds_per_minute > 0:
            raise InputError("constraints.birds_per_minute", f"must be > 0, got {self.birds_per_minute}")
        if self.solver.global_stage not in GLOBAL_STAGES:
            raise InputError("solver.global", f"must be one of {', '.join(GLOBAL_STAGES)}")
        for k in ("max_iter", "outer_rounds", "starts"):
            if getattr(self.solver, k) < 1:
                raise InputError(f"solver.{k}", "must be >= 1")
        if self.solver.nlp not in NLP_SOLVERS:
            raise InputError("solver.nlp", f"must be one of {', '.join(NLP_SOLVERS)}, got {self.solver.nlp!r}")
        if not isinstance(self.solver.compiled_dae, bool):
            raise InputError("solver.compiled_dae", f"must be true or false, got {self.solver.compiled_dae!r}")
        if not 0.0 < self.solver.trust <= 1.0:
            raise InputError("solver.trust", f"must be in (0, 1], got {self.solver.trust}")
        if self.solver.map is not None:
            if len(self.solver.map) != 2 or any(m not in names for m in self.solver.map):
                raise InputError("solver.map", "must name two of the variables")

    @property
    def names(self) -> list[str]:
        return [v.name for v in self.variables]

    @property
    def cycle_time(self) -> float | None:
        """The time the simulated phases may take, s (60 / birds per minute - other_time)."""
        if self.birds_per_minute is None:
            return None
        return 60.0 / self.birds_per_minute - self.other_time

    def bird_sizes(self) -> list[float]:
        """The population's bird sizes in [0, 1] (``bxopt.sweep.BIRD_SIZE``); [] without one."""
        if self.population is None:
            return []
        if self.population_sampling == "random":
            return [float(x) for x in self.population.sizes(self.population_n,
                                                             np.random.default_rng(self.population_seed))]
        return [float(x) for x in self.population.quantile_sizes(self.population_n)]

    def bird_bases(self) -> list[tuple[str, dict]]:
        """(label, scenario dict) per bird: the base with [bird] set to each preset, or
        to each population bird (size s, with its posture and plan lengths as in a sweep)."""
        if self.population is not None:
            base = scenario_from_dict(self.base)
            out = []
            for sz in self.bird_sizes():
                raw = set_value(self.base, "bird.size", sz, base)
                out.append((f"s={sz:.3f}", copy.deepcopy(population_bird(self.population, raw, sz, base))))
            return out
        if not self.birds:
            return [(str(self.base.get("bird", {}).get("preset", "base")), self.base)]
        out = []
        for b in self.birds:
            raw = copy.deepcopy(self.base)
            raw["bird"] = {"preset": b}
            out.append((b, raw))
        return out


def load_problem(path: str | Path) -> Problem:
    """Read and validate a problem file (module doc)."""
    path = Path(path)
    d = read_toml(path)
    check_table(d, _TOP, "")
    if "base" not in d:
        raise InputError("base", "missing: the scenario file to optimize")
    base = load_raw(path.parent / d["base"])
    sets = check_table(d.get("set", {}), set(d.get("set", {})), "set")
    if sets:
        sc = scenario_from_dict(base)
        for k, v in sets.items():
            base = set_value(base, k, v, sc)
        scenario_from_dict(base)
    variables = []
    for i, v in enumerate(d.get("variable", [])):
        check_table(v, _VAR, f"variable[{i}]")
        for k in ("name", "lower", "upper"):
            if k not in v:
                raise InputError(f"variable[{i}].{k}", "missing (required)")
        variables.append(Variable(str(v["name"]), float(v["lower"]), float(v["upper"]), str(v.get("reason", ""))))
    o = check_table(d.get("objective", {}), _OBJ, "objective")
    pop, pkw = None, {}
    if "population" in d:
        pt = d["population"]
        pop = parse_population(pt, "population", _POP) if isinstance(pt, dict) else None
        if pop is None:
            raise InputError("population", "must be a table")
        for k, kind in (("n", int), ("seed", int), ("sampling", str)):
            if k in pt:
                if not isinstance(pt[k], kind) or isinstance(pt[k], bool):
                    raise InputError(f"population.{k}", f"must be {'an integer' if kind is int else 'a string'}, "
                                                        f"got {pt[k]!r}")
                pkw[f"population_{k}"] = pt[k]
    c = check_table(d.get("constraints", {}), _CON, "constraints")
    s = check_table(d.get("solver", {}), _SOL, "solver")
    so = SolverOptions(**{("global_stage" if k == "global" else k): (tuple(v) if k == "map" else v)
                          for k, v in s.items()})
    return Problem(base=base, variables=variables, objective=o.get("kind", "peak_toe_resultant"),
                   phases=tuple(o["phases"]) if "phases" in o else None, smooth=o.get("smooth", "none"),
                   beta=float(o.get("beta", 20.0)), birds=tuple(d["birds"]) if "birds" in d else None,
                   population=pop, **pkw, percentile=o.get("percentile"),
                   birds_per_minute=c.get("birds_per_minute"), other_time=float(c.get("other_time", 0.0)),
                   max_joint_torque=c.get("max_joint_torque"), end_theta_min_deg=c.get("end_theta_min_deg"),
                   guards=bool(c.get("guards", True)), solver=so, title=str(d.get("title", "")))
