"""Design names in a scenario's dict form: parse, fill from the validated scenario, set.

A design name is the scenario file's own keys as a path (``shackle.D``, ``phase[0].omega``,
``bird.L[2]``, ``joints.k[1]``, ``phase[0].finger.peak``; coordination note NAMES.md). One
setter serves every user (``bxopt.design.apply_design``, sweeps, sensitivities, problem files'
``[set]``): ``set_value`` returns a copy of the dict with the containers along the path
copied, a list the file leaves to a preset or default written out first from the validated
scenario, so every check of a scenario file applies once the dict is re-validated
(``bxopt.config.scenario_from_dict``).
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from typing import Any

from .errors import InputError
from .presets import bird_of_size

__all__ = ["parse_name", "name_path", "resolved_list", "set_value"]

_TOKEN = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def parse_name(name: str, where: str = "parameters") -> list[tuple[str, int | None]]:
    """``"phase[0].finger.peak"`` -> [("phase", 0), ("finger", None), ("peak", None)]."""
    if not isinstance(name, str) or not name:
        raise InputError(where, f"a design name must be a non-empty string, got {name!r}")
    return list(_parsed(name, where))


@lru_cache(maxsize=1024)
def _parsed(name: str, where: str) -> tuple[tuple[str, int | None], ...]:
    out = []
    for part in name.split("."):
        m = _TOKEN.match(part)
        if not m:
            raise InputError(f"{where}.{name}" if where else name,
                             "not a design name: keys separated by '.', list entries as key[i] (e.g. "
                             "phase[0].omega, bird.L[2])")
        out.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return tuple(out)


def name_path(name: str) -> list:
    """The path as one flat list: ``phase[1].finger.start`` -> ``['phase', 1, 'finger', 'start']``."""
    out: list = []
    for key, idx in parse_name(name, ""):
        out += [key] if idx is None else [key, idx]
    return out


def resolved_list(base, path: list[tuple[str, int | None]]) -> list | None:
    """The value a scenario file left out (a preset's list, a default) from the validated
    base scenario, in the file's units (degrees for ``_deg`` keys)."""
    keys = [k for k, _ in path]
    deg = [math.degrees(x) for x in (base.joints.rest or ())]
    top = {("bird", "m"): base.bird.m, ("bird", "L"): base.bird.L, ("bird", "I"): base.bird.I,
           ("joints", "k"): base.joints.k, ("joints", "damping"): base.joints.damping,
           ("joints", "rest_deg"): deg}
    if tuple(keys) in top:
        return list(top[tuple(keys)])
    if keys[0] == "phase" and path[0][1] is not None and path[0][1] < len(base.phases):
        ph = base.phases[path[0][1]]
        rest = tuple(keys[1:])
        if rest == ("initial", "phi_deg") and ph.initial is not None:
            return [math.degrees(x) for x in ph.initial.phi]
        if rest == ("initial", "dphi") and ph.initial is not None:
            return list(ph.initial.dphi)
        if rest == ("finger", "lever"):
            return list(ph.finger.lever)
        if rest == ("rest_deg",):
            return [math.degrees(x) for x in ph.pallet.rest]
        if rest == ("walls",) and ph.pallet.walls is not None:
            return list(ph.pallet.walls)
    return None


def set_value(d: dict, name: str, value: Any, base=None) -> dict:
    """A copy of the scenario dict ``d`` with design ``name`` set to ``value`` (the containers
    along the path are copied, the rest shared). ``base``: the validated base Scenario, or
    a function returning it (called only when needed), which fills list entries the file
    leaves to a preset or default. Derived names: ``bird.m`` as a number is the total mass
    (the segment masses scaled in proportion), ``bird.size`` a bird between Table 4-1's
    (``bxopt.presets.bird_of_size``); ``phase[k].motion.time`` replaces the phase's omega
    shorthand."""
    if name == "bird.m" and not isinstance(value, list):
        return _set_total_mass(d, value, _base(base))
    if name == "bird.size":
        return _set_size(d, value)
    path = parse_name(name)
    if len(path) == 3 and path[0][0] == "phase" and [k for k, _ in path[1:]] == ["motion", "time"] \
            and path[0][1] is not None and path[0][1] < len(d.get("phase", [])) \
            and "omega" in d["phase"][path[0][1]]:
        phases = list(d["phase"])
        phases[path[0][1]] = {k: v for k, v in phases[path[0][1]].items() if k != "omega"}
        d = {**d, "phase": phases}
    root = dict(d)
    node: Any = root
    for depth, (key, idx) in enumerate(path):
        last = depth == len(path) - 1
        if not isinstance(node, dict):
            raise InputError(name, f"{'.'.join(k for k, _ in path[:depth])} is not a table")
        if idx is None:
            if last:
                node[key] = value
            else:
                child = node.get(key, {})
                if not isinstance(child, dict):
                    raise InputError(name, f"{key} is not a table")
                node[key] = dict(child)
                node = node[key]
            continue
        lst = node.get(key)
        if lst is None and base is not None:
            lst = resolved_list(_base(base), path[:depth + 1])
        if not isinstance(lst, list):
            raise InputError(name, f"{key} is not a list in the base scenario (give it there, or drop [{idx}])")
        if idx >= len(lst):
            raise InputError(name, f"index {idx} out of range: {key} has {len(lst)} entries")
        lst = list(lst)
        node[key] = lst
        if last:
            lst[idx] = value
        else:
            if not isinstance(lst[idx], dict):
                raise InputError(name, f"{key}[{idx}] is not a table")
            lst[idx] = dict(lst[idx])
            node = lst[idx]
    return root


def _base(base):
    """The validated base Scenario (``base`` itself, or what the function ``base`` returns)."""
    return base() if callable(base) else base


def _set_total_mass(d: dict, total, base) -> dict:
    if base is None:
        raise InputError("bird.m", "the total mass needs the base scenario's segment masses")
    if isinstance(total, bool) or not isinstance(total, (int, float)) or not total > 0:
        raise InputError("bird.m", f"a total mass must be a number > 0 kg, got {total!r}")
    m = base.bird.m
    return set_value(d, "bird", {**d.get("bird", {}), "m": [x * total / sum(m) for x in m]})


def _set_size(d: dict, s) -> dict:
    out = dict(d)
    out["bird"] = bird_of_size(s)
    return out
