"""Scenario files (TOML) -> Scenario, and back. Degrees live only here (``*_deg`` keys).

Every unknown key, missing field or bad value raises InputError naming the field.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import asdict, fields, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

from .checks import check_vec, short_repr
from .errors import InputError
from .params import (
    Bird,
    Contact,
    Finger,
    Initial,
    Joints,
    Line,
    Motion,
    Pallet,
    Phase,
    Scenario,
    Shackle,
    Solver,
)
from .presets import preset

_BIRD_KEYS = {"preset", "m", "L", "a", "b", "c", "phi5_deg", "I"}
_JOINT_KEYS = {"law", "k", "damping", "rest_deg", "rest", "blend_deg"}
_SHACKLE_KEYS = {"D", "theta_deg", "R"}
_PHASE_KEYS = {"kind", "duration", "omega", "initial", "finger", "name", "contact", "mu", "contact_params",
               "gravity", "walls", "L_t", "L_b", "rest_deg", "motion", "dwell"}
_MOTION_KEYS = {"law", "time", "travel_deg", "coeffs"}
_LINE_KEYS = {"birds_per_minute"}
_CONTACT_KEYS = {"eps_v", "k_n", "c_n", "k_rot", "c_rot", "cap_moment", "w_c", "impact_duration", "min_dwell",
                 "max_contacts"}
_INITIAL_KEYS = {"phi_deg", "dphi", "phi_e_deg", "J5", "dq"}
_FINGER_KEYS = {"profile", "peak", "start", "duration", "direction_deg", "direction", "lever", "times", "values"}
_SOLVER_KEYS = {"reltol", "abstol", "output_dt", "baumgarte", "max_steps", "jit", "compiled_dae", "formulation",
                "max_samples", "max_run_steps", "max_wall_s"}
_TOP_KEYS = {"title", "g", "bird", "joints", "shackle", "phase", "solver", "head", "line"}
_HEAD_KEYS = {"m_head", "l", "k", "b"}


#: Largest scenario file read, bytes (a scenario is a few kB; this refuses a wrong file early).
MAX_FILE_BYTES = 4_000_000
#: Deepest nesting of arrays and tables accepted (a scenario needs 3).
MAX_NESTING = 16
#: Dataclass field names (last path component) whose file key is ``<name>_deg``: their
#: errors are re-stated in the file's key and in degrees.
_DEG_FIELDS = {"phi5", "rest", "blend", "theta", "direction", "phi", "phi_e"}


def user_error(e: InputError) -> InputError:
    """``e`` re-stated in the scenario file's words: the file's key (``shackle.theta`` ->
    ``shackle.theta_deg``, ``neck.k`` -> ``head.k``) and, for a ``_deg`` key, the range and
    the value in degrees."""
    m = re.fullmatch(r"(.*?)(\[\d+\])?", e.field)
    base, index = m.group(1), m.group(2) or ""
    if base.startswith("neck."):
        base = "head." + base[5:]
    head, _, last = base.rpartition(".")
    if last in _DEG_FIELDS:
        base = f"{head}.{last}_deg" if head else f"{last}_deg"
    message = e.message
    if base.endswith("_deg") and e.bounds is not None:
        x, lo, hi, lo_open, hi_open = e.bounds
        lo_s = "-inf" if lo is None else f"{math.degrees(lo):.6g}"
        hi_s = "inf" if hi is None else f"{math.degrees(hi):.6g}"
        message = (f"must be in {'(' if lo_open else '['}{lo_s}, {hi_s}{')' if hi_open else ']'} deg, "
                   f"got {math.degrees(x):.6g}")
    if base + index == e.field and message == e.message:
        return e
    out = InputError(base + index, message)
    out.bounds = e.bounds
    return out


def _str(x: Any, name: str) -> str:
    """A string value (names, choices, titles): anything else is an error naming the field."""
    if not isinstance(x, str):
        raise InputError(name, f"must be a string, got {short_repr(x)}")
    return x


def _list(x: Any, name: str) -> tuple:
    """A list value (as a tuple): a table, string or number is an error naming the field."""
    if not isinstance(x, list):
        raise InputError(name, f"must be a list, got {short_repr(x)}")
    return tuple(x)


def _table(d: Any, where: str) -> dict:
    if not isinstance(d, dict):
        raise InputError(where, f"must be a table, got {type(d).__name__}")
    return d


def _check_keys(d: dict, allowed: set[str], where: str) -> None:
    for k in d:
        if k not in allowed:
            raise InputError(f"{where}.{k}" if where else k,
                             f"unknown key; allowed: {', '.join(sorted(allowed))}")


def check_table(d: Any, allowed: set[str], where: str) -> dict:
    """``d`` if it is a table whose keys are all in ``allowed``, else a one-line InputError
    naming ``where`` (the file's path to it): the check every input file's tables share."""
    _check_keys(_table(d, where), allowed, where)
    return d


def _require(d: dict, key: str, where: str):
    if key not in d:
        raise InputError(f"{where}.{key}" if where else key, "missing (required)")
    return d[key]


def _deg(xs, name: str, n: int | None = None):
    if n is None:
        return math.radians(_num(xs, name))
    return tuple(math.radians(x) for x in check_vec(name, _list(xs, name), n))


def _num(x, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise InputError(name, f"must be a number, got {short_repr(x)}")
    try:
        return float(x)
    except OverflowError:
        raise InputError(name, f"must be a finite number, got an integer of {len(str(x))} digits") from None


def _bird(d: dict) -> Bird:
    d = _table(d, "bird")
    _check_keys(d, _BIRD_KEYS, "bird")
    if "preset" in d:
        base = preset(_str(d["preset"], "bird.preset"))
        kw = {f.name: getattr(base, f.name) for f in fields(base)}     # immutable values: no deep copy
    else:
        for k in ("m", "L", "a", "b", "c", "phi5_deg"):
            _require(d, k, "bird")
        kw = {"name": "custom", "source": "user", "I": ()}
    overridden = []
    for k in ("m", "L", "I"):
        if k in d:
            kw[k] = _list(d[k], f"bird.{k}")
            if not kw[k]:
                raise InputError(f"bird.{k}", "must have 4 entries, got an empty list (drop the key for the defaults)")
            overridden.append(k)
    for k in ("a", "b", "c"):
        if k in d:
            kw[k] = _num(d[k], f"bird.{k}")
            overridden.append(k)
    if "phi5_deg" in d:
        kw["phi5"] = _deg(d["phi5_deg"], "bird.phi5_deg")
        overridden.append("phi5")
    if overridden and "preset" in d:
        kw["source"] += f"; user overrides: {', '.join(overridden)}"
        if "I" not in d and any(k in overridden for k in ("m", "L", "a", "b")):
            kw["I"] = ()  # recompute default inertias from the new dimensions
    return Bird(**kw)


def _joints(d: dict) -> Joints:
    d = _table(d, "joints")
    _check_keys(d, _JOINT_KEYS, "joints")
    kw: dict[str, Any] = {}
    if "law" in d:
        kw["law"] = _str(d["law"], "joints.law")
    for k in ("k", "damping"):
        if k in d:
            kw[k] = check_vec(f"joints.{k}", _list(d[k], f"joints.{k}"), 4)
    if "rest_deg" in d:
        kw["rest"] = _deg(d["rest_deg"], "joints.rest_deg", 4)
    if "rest" in d:             # a named reading (bxopt.readings.REST_READINGS)
        from .readings import REST_READINGS

        if d["rest"] not in REST_READINGS:
            raise InputError("joints.rest", f"must be one of {sorted(REST_READINGS)}, got {d['rest']!r}")
        kw["rest_reading"] = d["rest"]
    if "blend_deg" in d:
        kw["blend"] = _deg(d["blend_deg"], "joints.blend_deg")
    return Joints(**kw)


def _shackle(d: dict) -> Shackle:
    d = _table(d, "shackle")
    _check_keys(d, _SHACKLE_KEYS, "shackle")
    kw: dict[str, Any] = {}
    if "D" in d:
        kw["D"] = _num(d["D"], "shackle.D")
    if "theta_deg" in d:
        kw["theta"] = _deg(d["theta_deg"], "shackle.theta_deg")
    if "R" in d:
        kw["R"] = _num(d["R"], "shackle.R")
    return Shackle(**kw)


def _finger(d: dict, where: str) -> Finger:
    d = _table(d, where)
    _check_keys(d, _FINGER_KEYS, where)
    kw: dict[str, Any] = {"profile": _str(d.get("profile", "half-sine"), f"{where}.profile")}
    for k in ("peak", "start", "duration"):
        if k in d:
            kw[k] = _num(d[k], f"{where}.{k}")
    if "direction_deg" in d:
        kw["direction"] = _deg(d["direction_deg"], f"{where}.direction_deg")
    if "direction" in d:        # a named reading (bxopt.readings.FINGER_DIRECTIONS)
        from .readings import finger_direction

        if "direction_deg" in d:
            raise InputError(f"{where}.direction", "give direction (a reading) or direction_deg, not both")
        kw["direction"] = finger_direction(d["direction"], f"{where}.direction")
    if "lever" in d:
        kw["lever"] = check_vec(f"{where}.lever", _list(d["lever"], f"{where}.lever"), 2)
    for k in ("times", "values"):
        if k in d:
            if not isinstance(d[k], list):
                raise InputError(f"{where}.{k}", "must be a list of numbers")
            kw[k] = tuple(_num(x, f"{where}.{k}") for x in d[k])
    unused = {"none": ("peak", "start", "duration", "times", "values"), "half-sine": ("times", "values"),
              "table": ("peak", "start", "duration")}.get(kw["profile"], ())
    for k in unused:
        if k in d:
            raise InputError(f"{where}.{k}", f"has no effect with profile = {kw['profile']!r}; drop it or choose "
                                             "another profile")
    if kw["profile"] == "table" and len(kw.get("times", ())) != len(kw.get("values", ())):
        raise InputError(f"{where}.values", "must have as many entries as times")
    try:
        return Finger(**kw)
    except InputError as e:
        raise _relabel(e, "finger", where) from None


def _initial(d: dict, where: str) -> Initial:
    d = _table(d, where)
    _check_keys(d, _INITIAL_KEYS, where)
    kw: dict[str, Any] = {"phi": _deg(_require(d, "phi_deg", where), f"{where}.phi_deg", 4)}
    if "dphi" in d:
        kw["dphi"] = check_vec(f"{where}.dphi", _list(d["dphi"], f"{where}.dphi"), 4)
    if "phi_e_deg" in d:
        kw["phi_e"] = _deg(d["phi_e_deg"], f"{where}.phi_e_deg")
    if "J5" in d:
        kw["J5"] = check_vec(f"{where}.J5", _list(d["J5"], f"{where}.J5"), 2)
    if "dq" in d:
        kw["dq"] = check_vec(f"{where}.dq", _list(d["dq"], f"{where}.dq"), 9)
    try:
        return Initial(**kw)
    except InputError as e:
        raise _relabel(e, "phase.initial", where) from None


def _relabel(e: InputError, internal: str, where: str) -> InputError:
    """``e`` with its field's ``internal`` prefix (a dataclass's name for it) replaced by
    ``where`` (the file's path, e.g. ``phase[1].initial``); the range is kept."""
    if not e.field.startswith(internal):
        return e
    out = InputError(where + e.field[len(internal):], e.message)
    out.bounds = e.bounds
    return out


def _motion(d: dict, where: str) -> Motion:
    d = check_table(d, _MOTION_KEYS, where)
    kw: dict[str, Any] = {}
    if "law" in d:
        kw["law"] = _str(d["law"], f"{where}.law")
    if "time" in d:
        kw["time"] = _num(d["time"], f"{where}.time")
    if "travel_deg" in d:
        kw["travel"] = _deg(d["travel_deg"], f"{where}.travel_deg")
    if "coeffs" in d:
        kw["coeffs"] = tuple(_num(x, f"{where}.coeffs") for x in _list(d["coeffs"], f"{where}.coeffs"))
    try:
        return Motion(**kw)
    except InputError as e:
        raise _relabel(e, "phase.motion", where) from None


@lru_cache(maxsize=256)
def _contact(items: tuple) -> Contact:
    """A phase's Contact from its (name, value) pairs (one object per setting: a sweep's
    phases share it)."""
    return Contact(**dict(items))


def _phase(d: dict, i: int, reuse: TableMemo | None = None) -> Phase:
    where = f"phase[{i}]"
    d = _table(d, where)
    _check_keys(d, _PHASE_KEYS, where)
    if "motion" in d and "duration" in d:
        raise InputError(f"{where}.duration", "a phase with [phase.motion] lasts motion.time + dwell; drop duration")
    kw: dict[str, Any] = {"kind": _str(_require(d, "kind", where), f"{where}.kind"),
                          "duration": 1.0 if "motion" in d else _num(_require(d, "duration", where),
                                                                      f"{where}.duration")}
    if "motion" in d:                 # duration = motion.time + dwell, resolved by the Scenario
        kw["motion"] = _memo_get(reuse, ("phase", i, "motion"), d["motion"],
                                 lambda: _motion(d["motion"], f"{where}.motion"))
    if "dwell" in d:
        kw["dwell"] = _num(d["dwell"], f"{where}.dwell")
    if "omega" in d:
        kw["omega"] = _num(d["omega"], f"{where}.omega")
    if "name" in d:
        kw["name"] = _str(d["name"], f"{where}.name")
    if "initial" in d:
        kw["initial"] = d["initial"] if d["initial"] == "rest" else _memo_get(
            reuse, ("phase", i, "initial"), d["initial"], lambda: _initial(d["initial"], f"{where}.initial"))
    if "finger" in d:
        kw["finger"] = _memo_get(reuse, ("phase", i, "finger"), d["finger"],
                                 lambda: _finger(d["finger"], f"{where}.finger"))
    pkw: dict[str, Any] = {}
    if "gravity" in d:
        if not isinstance(d["gravity"], bool):
            raise InputError(f"{where}.gravity", f"must be true or false, got {d['gravity']!r}")
        pkw["gravity"] = d["gravity"]
    if "walls" in d:
        pkw["walls"] = check_vec(f"{where}.walls", _list(d["walls"], f"{where}.walls"), 2)
    for k in ("L_t", "L_b"):
        if k in d:
            pkw[k] = _num(d[k], f"{where}.{k}")
    if "rest_deg" in d:
        pkw["rest"] = _deg(d["rest_deg"], f"{where}.rest_deg", 2)
    if pkw:
        try:
            kw["pallet"] = Pallet(**pkw)
        except InputError as e:
            raise _relabel(e, "phase", where) from None
    ckw: dict[str, Any] = {}
    if "contact" in d:
        ckw["model"] = _str(d["contact"], f"{where}.contact")
    if "mu" in d:
        ckw["mu"] = _num(d["mu"], f"{where}.mu")
    if "contact_params" in d:
        cp = _table(d["contact_params"], f"{where}.contact_params")
        _check_keys(cp, _CONTACT_KEYS, f"{where}.contact_params")
        for k, v in cp.items():
            if k == "cap_moment":
                if not isinstance(v, bool):
                    raise InputError(f"{where}.contact_params.cap_moment", f"must be true or false, got {v!r}")
                ckw[k] = v
            else:
                ckw[k] = _num(v, f"{where}.contact_params.{k}")
    if ckw:
        try:
            kw["contact"] = _contact(tuple(ckw.items()))
        except InputError as e:
            raise _relabel(e, "phase", where) from None
    try:
        return Phase(**kw)
    except InputError as e:
        raise _relabel(e, "phase", where) from None


def _solver(d: dict) -> Solver:
    d = _table(d, "solver")
    _check_keys(d, _SOLVER_KEYS, "solver")
    kw = {k: (v if k in ("jit", "compiled_dae") else _str(v, "solver.formulation") if k == "formulation"
              else _num(v, f"solver.{k}"))
          for k, v in d.items()}
    return Solver(**kw)


def scenario_from_dict(d: dict, reuse: TableMemo | None = None) -> Scenario:
    """Build a Scenario from the parsed TOML tables. Every error is an InputError in the
    file's words (``user_error``). ``reuse``: the parsed tables of a base dict that ``d``
    shares by identity (``TableMemo``; a sweep's cases are copies of its base along the
    changed paths only, ``names.set_value``), taken as they are instead of re-validated."""
    try:
        return _scenario_from_dict(_table(d, "scenario"), reuse)
    except InputError as e:
        raise user_error(e) from None


class TableMemo:
    """The validated tables (bird, joints, shackle, solver, each phase) of one scenario
    dict, keyed by the tables' identity: ``scenario_from_dict(case, reuse=memo)`` re-validates
    only the tables a case replaced. The dict must not be changed in place afterwards (a
    sweep's base is its own copy)."""

    def __init__(self, d: dict) -> None:
        self._memo: dict = {}
        self._frozen = False
        self._keep = d                      # the tables stay alive: their ids stay theirs
        self.scenario = scenario_from_dict(d, self)
        self._frozen = True                 # a case's own tables are not kept

    def get(self, key: tuple, table: Any, parse):
        """The parsed ``table`` (under ``key``: its kind and place), parsed now if new."""
        hit = self._memo.get((key, id(table)))
        if hit is not None and hit[0] is table:
            return hit[1]
        v = parse()
        if not self._frozen:
            self._memo[(key, id(table))] = (table, v)
        return v


def _memo_get(reuse: TableMemo | None, key: tuple, table: Any, parse):
    if reuse is None:
        return parse()
    return reuse.get(key, table, parse)


def _scenario_from_dict(d: dict, reuse: TableMemo | None = None) -> Scenario:
    for k, v in d.items():                  # the nesting of the tables not taken from reuse
        if isinstance(v, list) and reuse is not None:      # [[phase]]: a case replaces one phase, not all
            for i, x in enumerate(v):
                _memo_get(reuse, ("nesting", k, i), x, lambda x=x: _check_nesting(x, 2) or True)
        else:
            _memo_get(reuse, ("nesting", k), v, lambda v=v: _check_nesting(v, 1) or True)
    _check_keys(d, _TOP_KEYS, "")
    phases = d.get("phase", [])
    if not isinstance(phases, list) or not phases:
        raise InputError("phase", "missing: give at least one [[phase]] table")
    ph = tuple(_memo_get(reuse, ("phase", i), p, lambda p=p, i=i: _phase(p, i, reuse)) for i, p in enumerate(phases))
    names = [p.name for p in ph]
    if len(set(names)) != len(names):
        # keep names unique so phase columns are unambiguous
        ph = tuple(replace(p, name=f"{p.name}#{i}") if names.count(p.name) > 1 else p
                   for i, p in enumerate(ph))
    bird = _require(d, "bird", "")
    joints, shackle, solver = d.get("joints", {}), d.get("shackle", {}), d.get("solver", {})
    kw: dict[str, Any] = {
        "bird": _memo_get(reuse, ("bird",), bird, lambda: _bird(bird)),
        "joints": _memo_get(reuse, ("joints",), joints, lambda: _joints(joints)),
        "shackle": _memo_get(reuse, ("shackle",), shackle, lambda: _shackle(shackle)),
        "phases": ph,
        "solver": _memo_get(reuse, ("solver",), solver, lambda: _solver(solver)),
        "title": _str(d.get("title", ""), "title"),
    }
    if "g" in d:
        kw["g"] = _num(d["g"], "g")
    if "line" in d:
        ln = _table(d["line"], "line")
        _check_keys(ln, _LINE_KEYS, "line")
        kw["line"] = Line(**{k: _num(v, f"line.{k}") for k, v in ln.items()})
    if "head" in d:
        from .model.head import Neck

        h = _table(d["head"], "head")
        _check_keys(h, _HEAD_KEYS, "head")
        kw["head"] = Neck(**{k: _num(v, f"head.{k}") for k, v in h.items()})
    return Scenario(**kw)


def _check_nesting(d: Any, depth0: int = 0) -> None:
    """Refuse values nested deeper than MAX_NESTING (without recursion; ``d`` at depth0)."""
    stack = [(d, depth0)]
    while stack:
        v, depth = stack.pop()
        if depth > MAX_NESTING:
            raise InputError("scenario", f"arrays or tables nested more than {MAX_NESTING} deep")
        if isinstance(v, dict):
            v = v.values()
        elif not isinstance(v, list):
            continue
        for x in v:                         # containers go on the stack, a value's depth is checked here
            if isinstance(x, (dict, list)):
                stack.append((x, depth + 1))
            elif depth + 1 > MAX_NESTING:
                raise InputError("scenario", f"arrays or tables nested more than {MAX_NESTING} deep")


def read_toml(path: str | Path) -> dict:
    """The tables of a TOML file, or an InputError of one line naming the file: unreadable,
    too large, not UTF-8 text (Latin-1, UTF-16, binary), not TOML, or nested too deeply.
    A UTF-8 byte-order mark is accepted (and skipped)."""
    path = Path(path)
    try:
        if path.is_file() and path.stat().st_size > MAX_FILE_BYTES:
            raise InputError(str(path), f"is {path.stat().st_size / 1e6:.1f} MB; a scenario file is at most "
                                        f"{MAX_FILE_BYTES / 1e6:g} MB of TOML text")
        raw = path.read_bytes()
    except OSError as e:
        raise InputError(str(path), f"cannot read: {e.strerror or e}") from None
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise InputError(str(path), "is UTF-16 text; save it as UTF-8 (TOML files are UTF-8)")
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        kind = "binary data" if b"\x00" in raw[:4096] else "not UTF-8 text (Latin-1 or another encoding?)"
        raise InputError(str(path), f"{kind}: byte 0x{raw[e.start]:02x} at line {line} cannot be read as UTF-8; "
                                    "save the file as UTF-8") from None
    if "\x00" in text:
        raise InputError(str(path), "contains NUL characters: not a TOML text file")
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(str(path), f"not valid TOML: {e}") from None
    except RecursionError:
        raise InputError(str(path), f"arrays or tables nested too deeply (at most {MAX_NESTING} levels)") from None
    return d


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a TOML scenario file (``read_toml``, then ``scenario_from_dict``)."""
    return scenario_from_dict(read_toml(path))


def scenario_to_dict(s: Scenario) -> dict:
    """The resolved scenario in SI units (angles in rad), for summary.json (a fresh top
    level; the nested values are shared between calls and must not be mutated)."""
    try:
        return dict(_scenario_dict(s))
    except TypeError:            # an unhashable field value: convert without the cache
        return asdict(s)


@lru_cache(maxsize=128)
def _scenario_dict(s: Scenario) -> dict:
    return asdict(s)


class ScenarioRecord(Mapping):
    """A scenario's dict form (``scenario_to_dict``), computed on first use: every run
    carries it (``Trajectory.scenario``), few read it (measured: 0.28 ms of a sweep's case,
    each a new scenario, went to building it for nobody)."""

    def __init__(self, scenario: Scenario) -> None:
        self._scenario = scenario
        self._dict: dict | None = None

    def _resolved(self) -> dict:
        if self._dict is None:
            self._dict = scenario_to_dict(self._scenario)
        return self._dict

    def __getitem__(self, key: str) -> Any:
        return self._resolved()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._resolved())

    def __len__(self) -> int:
        return len(self._resolved())

    def __repr__(self) -> str:
        return f"ScenarioRecord({self._resolved()!r})"
