"""The public phase API and the design-variable table.

Phase API (what an optimizer or a sensitivity report needs, no private code):

    setups = phase_setups(scenario)          # every phase, from one simulation
    su = phase_setup(scenario, k)            # phase k (simulates phases 0..k-1 only)
    su.modes, su.mode, su.x0, su.T           # the phase's modes, start mode and state, duration
    su.model(m), su.p(m)                     # the built DAE model of mode m and its p
    su.grid, su.times                        # the output grid (normalized, phase-local s)
    su.entries(m)                            # the named entries of p with units and sources

p is for the whole phase (t_off = 0, T = the phase's duration), as the compiled engine
uses it; phases k > 0 start from simulate's own start maps (``simulate.PhaseStart``), so
integrating su.model(su.mode) from su.x0 with su.p() reproduces simulate's trajectory.

Design variables (/work/coord/NAMES.md): the scenario file's keys as paths, e.g.
``shackle.D``, ``phase[2].omega``, ``phase[0].finger.start``, ``bird.L[1]``,
``joints.rest_deg[0]``. ``apply_design(raw, values)`` sets them in a copy of the dict form
and re-validates (``scenario_from_dict``); ``design_table(raw)`` maps each name to the p
entries of every phase and mode that use it with d p / d value, generated from the p
declaration (``bxopt.hybrid.param_vector.PARAMS``: the value functions that pack p): each name is
perturbed in the dict form, the scenario rebuilt and p re-packed, with the start values
of phases k > 0 held (they come from the previous phase's end: their dependence on a
design runs through the simulation, ``DesignUse`` says so with ``carried``). Central
differences with a relative step of 1e-5 (one-sided at a bound of the allowed range):
exact to round-off for the affine entries (nearly all), truncation ~1e-10 relative (central)
for the few smooth nonlinear ones (inertias, projected lengths, SF-2b's duration to vertical).
Names that enter no p (``head.*``) map to an empty list.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .config import scenario_from_dict
from .errors import InputError
from .hybrid.param_vector import declared
from .hybrid.phases import model_spec, output_grid, pack_params, phase_duration, phase_modes
from .model.lagrange import Model
from .model.side import build_model
from .names import name_path, set_value
from .params import Phase, Scenario
from .simulate import PhaseStart, simulate

__all__ = ["PhaseSetup", "ParamInfo", "DesignUse", "phase_setup", "phase_setups", "design_names", "design_value",
           "apply_design", "design_table"]

#: Relative step of the table's central differences (see the module docstring).
TABLE_STEP = 1e-5


@dataclass(frozen=True)
class ParamInfo:
    """One named entry of a phase's p: name, unit, source, value (SI) and what it is."""

    name: str
    unit: str
    source: str
    value: float
    doc: str


@dataclass(frozen=True)
class PhaseSetup:
    """Phase k of a scenario, ready to integrate in any of its modes (module docstring)."""

    scenario: Scenario
    start: PhaseStart

    @property
    def index(self) -> int:
        return self.start.index

    @property
    def phase(self) -> Phase:
        return self.start.phase

    @property
    def modes(self) -> tuple[str, ...]:
        return phase_modes(self.phase)

    @property
    def mode(self) -> str:
        """The mode the phase starts in."""
        return self.start.mode

    @property
    def x0(self) -> np.ndarray:
        """The full DAE state at the phase's start (in ``mode``), SI."""
        return self.start.x0.copy()

    @property
    def T(self) -> float:
        """The simulated duration, s."""
        return self.start.T

    @property
    def grid(self) -> np.ndarray:
        """The output grid in normalized time s in [0, 1]."""
        return output_grid(self.T, self.scenario.solver.output_dt)

    @property
    def times(self) -> np.ndarray:
        """The output grid in phase-local time, s."""
        return self.T * self.grid

    def model(self, mode: str | None = None) -> Model:
        """The built DAE model of a mode (default: the start mode)."""
        return build_model(model_spec(self.scenario, self.phase, self._mode(mode)))

    def p(self, mode: str | None = None) -> np.ndarray:
        """The parameter vector of a mode for the whole phase (t_off = 0, T), SI."""
        st = self.start
        return pack_params(self.model(mode), self.scenario, self.phase, st.theta0, st.T, yaw=st.yaw,
                           slope=st.slope, plan=st.plan)

    def entries(self, mode: str | None = None) -> list[ParamInfo]:
        """The entries of p in order, with units, sources and values."""
        m = self.model(mode)
        decl = declared(m.spec)
        out = []
        for n, v in zip(m.names, self.p(mode)):
            e = decl.get(n)
            out.append(ParamInfo(n, e.unit, e.source, float(v), e.doc) if e is not None else
                       ParamInfo(n, "", "undeclared", float(v), "not declared in bxopt.hybrid.param_vector.PARAMS"))
        return out

    def _mode(self, mode: str | None) -> str:
        mode = self.mode if mode is None else mode
        if mode not in self.modes:
            raise InputError("mode", f"phase {self.phase.name} has the modes {list(self.modes)}, got {mode!r}")
        return mode


class _Stop(Exception):
    pass


def phase_setup(scenario: Scenario, k: int) -> PhaseSetup:
    """Phase k (0-based) of ``scenario``; phases k > 0 from a simulation of phases 0..k-1."""
    n = len(scenario.phases)
    if not (isinstance(k, int) and 0 <= k < n):
        raise InputError("phase", f"index must be an integer in [0, {n - 1}], got {k!r}")
    got: list[PhaseStart] = []

    def grab(st: PhaseStart) -> None:
        if st.index == k:
            got.append(st)
            raise _Stop

    try:
        simulate(scenario, on_phase_start=grab)
    except _Stop:
        pass
    return PhaseSetup(scenario, got[0])


def phase_setups(scenario: Scenario) -> list[PhaseSetup]:
    """Every phase of ``scenario`` (one simulation)."""
    got: list[PhaseStart] = []
    simulate(scenario, on_phase_start=got.append)
    return [PhaseSetup(scenario, st) for st in got]


# --------------------------------------------------------------------------- design names

def _resolved(scenario: Scenario, parts: list) -> float | None:
    """The value a name has in the validated scenario (the file's unit: SI or degrees)."""
    s = scenario
    if parts[0] == "shackle" and len(parts) == 2:
        return {"D": s.shackle.D, "R": s.shackle.R, "theta_deg": math.degrees(s.shackle.theta)}.get(parts[1])
    if parts[0] == "bird":
        if len(parts) == 3 and parts[1] in ("m", "L") and parts[2] < 4:
            return getattr(s.bird, parts[1])[parts[2]]
        if len(parts) == 2 and parts[1] in ("a", "b", "c"):
            return getattr(s.bird, parts[1])
    if parts[0] == "joints" and len(parts) == 3 and parts[2] < 4:
        if parts[1] == "rest_deg":
            return math.degrees(s.joints.rest[parts[2]])
        if parts[1] in ("k", "damping"):
            return getattr(s.joints, parts[1])[parts[2]]
    if parts[0] == "phase" and len(parts) >= 3 and isinstance(parts[1], int) and parts[1] < len(s.phases):
        ph = s.phases[parts[1]]
        rest = parts[2:]
        if rest in (["omega"], ["duration"]):
            return getattr(ph, rest[0])
        if rest == ["mu"]:
            return ph.contact.mu
        if len(rest) == 2 and rest[0] == "finger" and rest[1] in ("start", "duration", "peak"):
            return getattr(ph.finger, rest[1])
        if ph.motion is not None:                   # the motion law (resolved: bxopt.hybrid.cycle)
            if rest == ["dwell"]:
                return ph.dwell
            if rest == ["motion", "time"]:
                return ph.motion.time
            if rest == ["motion", "travel_deg"]:
                return math.degrees(ph.motion.travel)
            if len(rest) == 3 and rest[:2] == ["motion", "coeffs"] and isinstance(rest[2], int) \
                    and rest[2] < len(ph.motion.coeffs):
                return ph.motion.coeffs[rest[2]]
    if parts[0] == "head" and len(parts) == 2 and s.head is not None:
        return getattr(s.head, parts[1], None)
    if parts == ["g"]:
        return s.g
    return None


def design_value(raw: dict, name: str, scenario: Scenario | None = None) -> float:
    """The current value of a design variable (the file's unit): the dict form's, or the
    validated scenario's where the file leaves the key to a default or a preset."""
    parts = name_path(name)
    node = raw
    try:
        for k in parts:
            node = node[k]
        return float(node)
    except (KeyError, IndexError, TypeError):
        pass
    sc = scenario if scenario is not None else scenario_from_dict(raw)
    v = _resolved(sc, parts)
    if v is None:
        raise InputError(name, "not a design variable of this scenario (see design_names)")
    return float(v)


def apply_design(raw: dict, values: dict[str, float]) -> Scenario:
    """The scenario with ``values`` (design name -> value, the file's unit) set in its dict
    form (``bxopt.names.set_value``: a copy, preset lists written out from the validated
    base when a name indexes one), re-validated: every check of the file applies to a
    design too."""
    d = raw
    base: list = []

    def resolved():                 # the validated base, built only if a name needs it
        if not base:
            base.append(scenario_from_dict(raw))
        return base[0]

    for name, v in values.items():
        d = set_value(d, name, float(v), resolved)
    return scenario_from_dict(d)


def design_names(raw: dict) -> list[str]:
    """The design-variable names a scenario has (NAMES.md's list, for its phases)."""
    sc = scenario_from_dict(raw)
    names = ["shackle.D", "shackle.theta_deg", "shackle.R", "g"]
    names += [f"bird.m[{i}]" for i in range(4)] + [f"bird.L[{i}]" for i in range(4)] + ["bird.a", "bird.b", "bird.c"]
    for key in ("k", "damping", "rest_deg"):
        names += [f"joints.{key}[{i}]" for i in range(4)]
    for k, ph in enumerate(sc.phases):
        names += ([] if ph.kind == "F1" else [f"phase[{k}].omega"]) + [f"phase[{k}].duration", f"phase[{k}].mu"]
        if ph.kind == "F1":
            names += [f"phase[{k}].finger.{n}" for n in ("start", "duration", "peak")]
        if ph.motion is not None:
            names += [f"phase[{k}].motion.time", f"phase[{k}].motion.travel_deg", f"phase[{k}].dwell"]
            names += [f"phase[{k}].motion.coeffs[{i}]" for i in range(len(ph.motion.coeffs))]
    if sc.head is not None:
        names += [f"head.{n}" for n in ("m_head", "l", "k", "b")]
    return names


@dataclass(frozen=True)
class DesignUse:
    """One p entry a design name acts on: phase index, mode, entry name, its position in
    that mode's p, d p / d value (p's unit per the name's unit), and ``carried``: the names
    of entries of this phase whose values come from the previous phase's end (their
    dependence on the design runs through the simulation and is not in the table)."""

    phase: int
    mode: str
    entry: str
    index: int
    dp_dvalue: float
    carried: tuple[str, ...] = field(default=())


def _packs(sc: Scenario, starts: list[PhaseStart]) -> dict[tuple[int, str], tuple[tuple[str, ...], np.ndarray]]:
    """p of every phase and mode of ``sc``: phase 0 from its own start (simulate's start
    map, no integration), phases k > 0 with the start values of ``starts`` held."""
    out = {}
    for st in starts:
        k = st.index
        ph = sc.phases[k]
        if k == 0:
            st = phase_setup(sc, 0).start
            T = st.T
        else:
            T = phase_duration(ph, st.slope)
        for m in phase_modes(ph):
            model = build_model(model_spec(sc, ph, m))
            out[(k, m)] = (model.names, pack_params(model, sc, ph, st.theta0, T, yaw=st.yaw, slope=st.slope,
                                                    plan=st.plan))
    return out


def design_table(raw: dict, names: list[str] | None = None,
                 setups: list[PhaseSetup] | None = None) -> dict[str, list[DesignUse]]:
    """name -> the p entries (every phase and mode) it acts on, with d p / d value (see the
    module docstring); ``setups`` (``phase_setups`` of the scenario) saves the simulation."""
    sc0 = scenario_from_dict(raw)
    setups = setups if setups is not None else phase_setups(sc0)
    starts = [su.start for su in setups]
    carried = {}
    for st in starts:
        decl = declared(build_model(model_spec(sc0, st.phase, st.mode)).spec)
        carried[st.index] = tuple(n for n, e in decl.items() if e.source == "start") if st.index > 0 else ()
    names = design_names(raw) if names is None else names
    table: dict[str, list[DesignUse]] = {}
    for name in names:
        v0 = design_value(raw, name, sc0)
        h = TABLE_STEP * max(abs(v0), 1e-3)
        sides = []
        for v in (v0 + h, v0 - h):
            try:
                sides.append(_packs(apply_design(raw, {name: v}), starts))
            except InputError:          # at a bound of the allowed range: one-sided there
                sides.append(None)
        if sides[0] is None and sides[1] is None:
            raise InputError(name, "cannot be varied about its value (both sides leave the allowed range)")
        width = 2 * h if None not in sides else h
        base = _packs(apply_design(raw, {name: v0}), starts) if None in sides else None
        up, dn = (sides[0] or base), (sides[1] or base)
        uses = []
        for (k, m), (pn, pu) in up.items():
            pd = dn[(k, m)][1]
            for j in np.flatnonzero(pu != pd):
                uses.append(DesignUse(k, m, pn[j], int(j), float((pu[j] - pd[j]) / width), carried[k]))
        table[name] = uses
    return table
