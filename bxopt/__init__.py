"""bxopt: dynamics and design optimization of live-broiler shackling and inversion.

Walk the package from parameters to model to simulation to results:
``params`` / ``presets`` -> ``model/`` (kinematics, laws, the Lagrange DAE of the side and
plan views, contact, the joint-angle ODEs) -> ``hybrid/`` (phase kinds, the p declaration,
the hybrid rules, the transition maps, phase starts, the machine cycle) -> ``backends/``
(IDAS, the compiled engine) -> ``simulate`` -> ``results`` -> ``design`` / ``gradients`` /
``optimize`` / ``sweep`` / ``sensitivity`` -> ``plotting``; ``config`` and ``cli`` are the
edges.
"""

from .config import load_scenario, scenario_from_dict  # noqa: E402
from .design import (  # noqa: E402
    DesignUse,
    ParamInfo,
    PhaseSetup,
    apply_design,
    design_names,
    design_table,
    design_value,
    phase_setup,
    phase_setups,
)
from .errors import InputError, SolverError  # noqa: E402
from .hybrid import transitions  # noqa: E402
from .model.side import ModelSpec, build_model  # noqa: E402
from .params import Bird, Finger, Initial, Joints, Phase, Scenario, Shackle, Solver  # noqa: E402
from .presets import PRESETS, preset  # noqa: E402
from .results import Trajectory  # noqa: E402
from .simulate import PhaseStart, simulate  # noqa: E402
from .version import VERSION as __version__  # noqa: E402

__all__ = [
    "Bird", "Finger", "Initial", "InputError", "Joints", "ModelSpec", "PRESETS", "Phase",
    "Scenario", "Shackle", "Solver", "SolverError", "Trajectory", "build_model", "load_scenario",
    "preset", "scenario_from_dict", "simulate", "__version__",
    "PhaseStart", "PhaseSetup", "ParamInfo", "DesignUse", "phase_setup", "phase_setups", "design_names",
    "design_value", "apply_design", "design_table", "transitions",
]
