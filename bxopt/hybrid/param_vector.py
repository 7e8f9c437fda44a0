"""The parameter vector p declared once: every entry's name, unit, where its value comes
from and how it is computed from a scenario, a phase and the phase's start.

``PARAMS`` is the declaration; ``param_values`` evaluates every entry of a plane by name,
``param_vector`` a model's own entries in its order, ``Model.names`` (what
``bxopt.hybrid.phases.pack_params`` packs: the order itself is the model builders'
(``dynamics.param_names``, ``plan.plan_param_names``), and tests/test_design.py checks that
every name of every model is declared here). ``bxopt.design`` builds the
design-variable table and the public phase API on it.

Sources (``Entry.source``):
  "scenario"  the scenario's tables (bird, joints, shackle, g, solver);
  "phase"     the phase's own table (omega, finger, contact, pallet);
  "start"     the phase's start: for the first phase the scenario's shackle (theta0 =
              shackle.theta_deg, yaw = 0, plan lengths from the bird), for a later phase
              the previous phase's end (its last theta, the pallet's turn, the projected
              lengths), unless the phase's table gives them (L_t, L_b);
  "interval"  the integration window inside the phase (t_off, T: s).

An entry's value is an expression in ``sc, ph, st`` (scenario, phase, ``StartValues``) and
``n`` (a template's index), or a function of them; ``param_vector`` packs a model's p with
one function generated from its entries (the expressions inlined, the functions called).

Other modules add entries with ``register`` (one call per entry family; e.g. the motion
laws' coefficients), so this list is the one place p is described.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Entry", "PARAMS", "StartValues", "param_values", "param_vector", "declared", "register"]


@dataclass(frozen=True)
class StartValues:
    """What a phase's p takes from its start and its integration window (SI, rad)."""

    theta0: float                                # initial shackle slope (XY) or pallet turn (SF-2a), rad
    T: float                                     # integration length, s
    t_off: float = 0.0                           # phase-local start of the window, s
    yaw: float = 0.0                             # the pallet's turn about the vertical, rad
    slope: float | None = None                   # shackle slope theta_p (SF-2a), rad; None: shackle.theta
    plan: tuple[float, float] | None = None      # SF-2a's (L_t, L_b), m; None: from the bird


@dataclass(frozen=True)
class Entry:
    """One entry family of p: ``name`` (or a template with ``{n}``, expanded by ``count``),
    its unit, source, the planes that have it, and its value (a function of the scenario,
    the phase, the start values and n, or that function's Python expression in
    ``sc, ph, st, n`` and this module's names: ``param_vector`` inlines it)."""

    name: str
    unit: str
    source: str
    planes: tuple[str, ...]
    value: Callable | str
    doc: str = ""
    count: Callable | None = None               # spec -> how many (templates only)
    when: Callable | None = None                # spec -> whether a model of spec has it (default: yes)

    def names(self, spec) -> list[str]:
        if self.when is not None and not self.when(spec):
            return []
        if self.count is None:
            return [self.name]
        return [self.name.format(n=n) for n in range(self.count(spec))]

    def function(self) -> Callable:
        """The value as a function (sc, ph, st, n)."""
        return _function(self.value) if isinstance(self.value, str) else self.value


@lru_cache(maxsize=256)
def _function(expr: str) -> Callable:
    return eval(f"lambda sc, ph, st, n: {expr}", globals())


def _plan_lengths(sc, ph, st: StartValues) -> tuple[float, float]:
    if st.plan is not None:
        return st.plan
    cp = math.cos(_slope(sc, st))
    return ((sc.bird.L[0] + sc.bird.L[1] + sc.bird.L[2]) * cp, sc.bird.L[3] * cp)


def _slope(sc, st: StartValues) -> float:
    return sc.shackle.theta if st.slope is None else st.slope


def _walls(sc, ph) -> tuple[float, float]:
    pal = ph.pallet
    return pal.walls if (pal.walls is not None and ph.contact.model != "none") else (1e3, 1e3)


XY, XZ, BOTH = ("XY",), ("XZ",), ("XY", "XZ")


def _e(name, unit, source, planes, value, doc="", count=None, when=None) -> Entry:
    return Entry(name, unit, source, planes, value, doc, count, when)


def _pulse(spec) -> bool:
    return spec.finger != "table"


def _motion(ph, st: StartValues) -> dict:
    """The p entries of the phase's motion law in its stage (``bxopt.hybrid.cycle.motion_params``)."""
    f = _MOTION_PARAMS
    if not f:                                # cycle imports this module: imported at the first use
        from .cycle import motion_params

        f.append(motion_params)
    return f[0](ph, st.theta0)


_MOTION_PARAMS: list = []


def _law(spec) -> bool:
    return spec.shackle_law != "constant-rate"


def _i(attr: str, i: int):
    return f"sc.bird.{attr}[{i}]"


def _j(attr: str, i: int):
    return f"sc.joints.{attr}[{i}]"


#: The declaration (side plane XY: F1, SF2b; plan view XZ: SF2a).
PARAMS: list[Entry] = [
    _e("T", "s", "interval", BOTH, "st.T", "integration length"),
    _e("t_off", "s", "interval", BOTH, "st.t_off", "phase-local start of the window"),
    _e("D", "m", "scenario", BOTH, "sc.shackle.D", "shackle.D"),
    _e("theta0", "rad", "start", BOTH, '_motion(ph, st).get("theta0", st.theta0)',
       "initial shackle slope (XY) or pallet turn (SF-2a); a constant-rate law's dwell: its end angle"),
    _e("omega", "rad/s", "phase", BOTH, '_motion(ph, st).get("omega", ph.omega)',
       "phase.omega; a constant-rate motion law's travel / time (0 in its dwell)"),
    _e("g", "m/s^2", "scenario", BOTH, "sc.g", "g"),
    _e("alpha", "1/s", "scenario", BOTH, "sc.solver.baumgarte", "solver.baumgarte"),
    _e("R", "m", "scenario", BOTH, "sc.shackle.R", "shackle.R"),
    _e("yaw", "rad", "start", XY, "st.yaw", "the pallet's turn during an XY phase"),
    *[_e(f"m{i + 1}", "kg", "scenario", BOTH, _i("m", i), f"bird.m[{i}]") for i in range(4)],
    *[_e(f"L{i + 1}", "m", "scenario", XY if i == 3 else BOTH, _i("L", i), f"bird.L[{i}]") for i in range(4)],
    _e("phi5", "rad", "scenario", XY, "sc.bird.phi5", "bird.phi5_deg"),
    _e("a", "m", "scenario", BOTH, "sc.bird.a", "bird.a"),
    _e("b", "m", "scenario", BOTH, "sc.bird.b", "bird.b"),
    _e("c", "m", "scenario", XZ, "sc.bird.c", "bird.c"),
    *[_e(f"I{i + 1}", "kg m^2", "scenario", XY, _i("I", i), f"bird.I[{i}] (default from m, L, a, b)")
      for i in range(4)],
    _e("I4p", "kg m^2", "scenario", XZ, "sc.bird.m[3] * (sc.bird.a ** 2 + sc.bird.c ** 2) / 5",
       "the body's plan-view inertia m4 (a^2 + c^2)/5"),
    *[_e(f"k{i + 1}", "N m/rad", "scenario", XY if i in (1, 2) else BOTH,
         _j("k", i), f"joints.k[{i}]") for i in range(4)],
    *[_e(f"c{i + 1}", "N m s/rad", "scenario", XY if i in (1, 2) else BOTH,
         _j("damping", i), f"joints.damping[{i}]") for i in range(4)],
    *[_e(f"rest{i + 1}", "rad", "scenario", XY, _j("rest", i),
         f"joints.rest_deg[{i}] (default: the first phase's initial angles)") for i in range(4)],
    _e("rest1", "rad", "phase", XZ, "ph.pallet.rest[0]", "phase.rest_deg[0] (beta1)"),
    _e("rest4", "rad", "phase", XZ, "ph.pallet.rest[1]", "phase.rest_deg[1] (beta4)"),
    _e("blend", "rad", "scenario", XY, "sc.joints.blend", "joints.blend_deg"),
    _e("mu", "1", "phase", BOTH, "ph.contact.mu", "phase.mu"),
    _e("eps_v", "m/s", "phase", BOTH, "ph.contact.eps_v", "phase.contact_params.eps_v"),
    _e("k_n", "N/m", "phase", XY, "ph.contact.k_n", "phase.contact_params.k_n"),
    _e("c_n", "N s/m", "phase", XY, "ph.contact.c_n", "phase.contact_params.c_n"),
    _e("k_rot", "N m/rad", "phase", XY, "ph.contact.k_rot", "phase.contact_params.k_rot"),
    _e("c_rot", "N m s/rad", "phase", XY, "ph.contact.c_rot", "phase.contact_params.c_rot"),
    _e("cap_moment", "1", "phase", XY, "float(ph.contact.cap_moment)",
       "phase.contact_params.cap_moment (0 or 1)"),
    _e("w_c", "m", "phase", XY, "ph.contact.w_c", "phase.contact_params.w_c"),
    _e("F_dir", "rad", "phase", XY, "ph.finger.direction", "phase.finger.direction_deg"),
    _e("F_dX", "m", "phase", XY, "ph.finger.lever[0]", "phase.finger.lever[0]"),
    _e("F_dY", "m", "phase", XY, "ph.finger.lever[1]", "phase.finger.lever[1]"),
    _e("F_t{n}", "s", "phase", XY, "ph.finger.times[n]", "phase.finger.times[n]",
       count=lambda spec: spec.n_table if spec.finger == "table" else 0),
    _e("F_v{n}", "N", "phase", XY, "ph.finger.values[n]", "phase.finger.values[n]",
       count=lambda spec: spec.n_table if spec.finger == "table" else 0),
    _e("F_peak", "N", "phase", XY,
       'ph.finger.peak if ph.finger.profile in ("half-sine", "raised-cosine") else 0.0',
       "phase.finger.peak (0 unless the profile is a pulse)", when=_pulse),
    _e("F_start", "s", "phase", XY, "ph.finger.start", "phase.finger.start", when=_pulse),
    _e("F_dur", "s", "phase", XY, "ph.finger.duration", "phase.finger.duration",
       when=_pulse),
    _e("theta_p", "rad", "start", XZ, "_slope(sc, st)",
       "the shackle's slope during SF-2a: shackle.theta_deg, or the previous XY phase's end"),
    _e("L_t", "m", "start", XZ, "_plan_lengths(sc, ph, st)[0]",
       "plan-view leg: phase.L_t, else projected at the previous XY end, else (L1+L2+L3) cos theta_p"),
    _e("L_b", "m", "start", XZ, "_plan_lengths(sc, ph, st)[1]",
       "plan-view hip-to-centre: phase.L_b, else projected at the previous XY end, else L4 cos theta_p"),
    _e("g_incline", "1", "phase", XZ, "float(ph.pallet.gravity)", "phase.gravity (0 or 1)"),
    _e("w_l", "m", "phase", XZ, "_walls(sc, ph)[0]", "phase.walls[0] (1e3: no wall)"),
    _e("w_r", "m", "phase", XZ, "_walls(sc, ph)[1]", "phase.walls[1] (1e3: no wall)"),
    _e("travel", "rad", "phase", BOTH, '_motion(ph, st)["travel"]',
       "phase.motion.travel_deg (the pallet's travel)", when=_law),
    _e("t_motion", "s", "phase", BOTH, '_motion(ph, st)["t_motion"]',
       "phase.motion.time (or travel / phase.omega)", when=_law),
    _e("hold", "1", "phase", BOTH, '_motion(ph, st)["hold"]',
       "0 while the pallet moves, 1 in the dwell", when=_law),
    _e("mc{n}", "1", "phase", BOTH, '_motion(ph, st)[f"mc{n}"]',
       "phase.motion.coeffs[n] (the servo profile's)", count=lambda spec: spec.n_motion, when=_law),
]


def register(*entries: Entry) -> None:
    """Declare more entries (another module's families of p, e.g. a motion law's)."""
    have = {(e.name, pl) for e in PARAMS for pl in e.planes}
    for e in entries:
        for pl in e.planes:
            if (e.name, pl) in have:
                raise ValueError(f"p entry {e.name!r} ({pl}) is declared twice")
        PARAMS.append(e)


def declared(spec) -> dict[str, Entry]:
    """name -> its declaration, for every entry a model of ``spec``'s plane can have."""
    return {name: e for name, e, _ in _expanded(spec)}


def _expanded(spec) -> tuple[tuple[str, Entry, int], ...]:
    """(name, declaration, index within its family) of every entry of ``spec``'s plane, in
    PARAMS order (cached per spec and the declaration's length: ``register`` adds entries)."""
    return _expanded_of(spec, len(PARAMS))


@lru_cache(maxsize=256)
def _expanded_of(spec, _n_declared: int) -> tuple[tuple[str, Entry, int], ...]:
    return tuple((name, e, n) for e in PARAMS if spec.plane in e.planes for n, name in enumerate(e.names(spec)))


def param_values(spec, scenario, phase, theta0: float, T: float, t_off: float = 0.0, yaw: float = 0.0,
                 slope: float | None = None, plan: tuple[float, float] | None = None) -> dict[str, float]:
    """The value of every declared entry of ``spec``'s plane (SI) for a phase and its start."""
    names = tuple(name for name, _, _ in _expanded(spec))
    vals = param_vector(spec, names, scenario, phase, theta0, T, t_off=t_off, yaw=yaw, slope=slope, plan=plan)
    return dict(zip(names, vals.tolist()))


def param_vector(spec, names: tuple[str, ...], scenario, phase, theta0: float, T: float, t_off: float = 0.0,
                 yaw: float = 0.0, slope: float | None = None,
                 plan: tuple[float, float] | None = None) -> np.ndarray:
    """``param_values`` of the entries ``names``, in that order, as an array (SI): one call
    of the model's packing function (KeyError: a name that is not declared)."""
    st = StartValues(theta0=theta0, T=T, t_off=t_off, yaw=yaw, slope=slope, plan=plan)
    return np.array(_packer(spec, tuple(names), len(PARAMS))(scenario, phase, st), dtype=float)


@lru_cache(maxsize=256)
def _packer(spec, names: tuple[str, ...], _n_declared: int) -> Callable:
    """The function (sc, ph, st) -> the tuple of ``names``' values, generated once per spec,
    names and the declaration's length: each entry declared by an expression is inlined
    (its ``n`` the entry's index), any other is called (a sweep case packs ~130 values)."""
    by_name = {name: (e, n) for name, e, n in _expanded_of(spec, _n_declared)}
    env: dict = dict(globals())
    items = []
    for k, name in enumerate(names):
        e, n = by_name[name]
        if isinstance(e.value, str):
            items.append(f"({_bind_n(e.value, n) if e.count is not None else e.value})")
        else:
            env[f"_f{k}"] = e.value
            items.append(f"_f{k}(sc, ph, st, {n})")
    src = "def _pack(sc, ph, st):\n    return (" + ", ".join(items) + ",)\n"
    exec(compile(src, f"<p of {spec.plane} {spec.mode}>", "exec"), env)
    return env["_pack"]


def _bind_n(expr: str, n: int) -> str:
    """``expr`` with its name ``n`` (a template entry's index) replaced by the number."""
    return re.sub(r"(?<![\w.])n(?!\w)", str(n), expr)
