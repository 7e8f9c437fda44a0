"""Parameter sweeps: a base scenario, design values by name, one row per case on disk.

A sweep file (TOML)::

    base = "three_functions_table4-2.toml"   # a scenario file (relative to this file), or a [base] table
    method = "lhs"                           # grid | list | lhs | mc | population | sobol | morris
    n = 64                                   # cases (lhs, mc, population); sobol: base samples
                                             # (n (d + 2) cases), morris: trajectories (n (d + 1))
    seed = 1
    outputs = ["peak.F_toe", "touchdown[0].t", "touchdown.count", "summary.residuals.C_max_m"]
    format = "csv"                           # or "parquet" (pyarrow; the CSV is kept too)
    # workers = 2, scheduler = "tcp://host:8786", chunksize = 16   (optional; chunksize: cases
    #                                        # a task, default ~0.08 s of work, ~0.3 s on Dask)

    [fixed]                                  # set on the base for every case (any value)
    "solver.formulation" = "compiled"

    [parameters]                             # design names (docs: /NAMES): values, or a range
    "shackle.D" = { low = 0.16, high = 0.20 }            # lhs/mc/population: uniform (scale = "log")
    "phase[2].omega" = { values = [6.0, 8.73, 10.0] }    # grid: values, or low/high/num

    [population]                             # method = "population": birds between Table 4-1's small and large
    size = { dist = "uniform", low = 0.0, high = 1.0 }   # or { dist = "normal", mean = 0.5, sd = 0.15 }
    posture = "rest"                         # each bird starts at rest on the pallet (bxopt.hybrid.posture),
    posture_phase = 0                        #   in this phase; or posture = "explicit" with
    # phi_deg_small = [...]                  # start angles of the small (s = 0) and large (s = 1)
    # phi_deg_large = [...]                  # birds, interpolated in s (see BIRD_SIZE)
    scale_plan = true                        # SF-2a's given L_t, L_b scaled with the bird's legs

Design names are the scenario file's own keys as paths (``shackle.D``, ``phase[0].omega``,
``bird.L[2]``, ``joints.k[1]``, ``phase[0].finger.peak``; coordination note NAMES.md): a value
is applied by setting that key in the scenario's dict form and re-validating it with
``bxopt.config.scenario_from_dict``, so every check of a scenario file applies to a case.
A list entry the file leaves to a preset (``bird.L[2]`` under ``preset = "medium"``) starts
from the resolved value. Two derived names: ``bird.m`` (a number) is the total mass, the
four segment masses scaled in proportion; ``bird.size`` is the population's size (below).

Outputs: ``peak.<channel>`` (max |channel| over the run, with ``.t`` and ``.phase``
columns; ``peak.F_toe`` is the toe force magnitude), ``end.<channel>`` (value at the end),
``<event>.count`` and ``<event>[k].<field>`` for event kinds touchdown, release,
phase_start, zeno_guard (``touchdown[0].avg_force_toe_N``, ``touchdown[0].t``), and
``summary.<path>``: any scalar of ``summary.json`` by its key path
(``summary.residuals.C_max_m``, ``summary.phases[0].stats.nsteps``).

Files in the output directory: ``rows.csv`` (one row per case: ``case``, the inputs, the
outputs, ``status`` and ``error``), ``sweep.json`` (the sweep echoed, columns, counts) and
``rows.parquet`` with ``format = "parquet"``. While running, rows.csv is a journal: each
finished case is appended as a whole line and flushed before it is reported; at the end it
is rewritten sorted by case (atomically). ``resume`` runs only the cases missing from it.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import re
import time
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np

from .config import check_table, read_toml
from .errors import InputError
from .names import parse_name, set_value
from .presets import BIRD_SIZE, bird_of_size

METHODS = ("grid", "list", "lhs", "mc", "population", "sobol", "morris")
FORMATS = ("csv", "parquet")
EVENT_KINDS = ("touchdown", "release", "phase_start", "zeno_guard")
DEFAULT_OUTPUTS = ("peak.F_toe", "peak.F_toe_n", "touchdown.count", "touchdown[0].t",
                   "touchdown[0].avg_force_toe_N", "summary.residuals.C_max_m")
_TOP_KEYS = {"title", "base", "method", "n", "seed", "outputs", "format", "workers", "scheduler", "chunksize",
             "fixed", "parameters", "population", "sensitivity"}
_PARAM_KEYS = {"values", "low", "high", "num", "scale"}
_POP_KEYS = {"size", "posture", "posture_phase", "phi_deg_small", "phi_deg_large", "rest_follows", "scale_plan"}

# ---------------------------------------------------------------------------- the sweep file
@dataclass(frozen=True)
class Param:
    """A varied design name: explicit ``values`` (grid) or a range [low, high] (linear or log)."""

    name: str
    values: tuple[float, ...] = ()
    low: float | None = None
    high: float | None = None
    num: int | None = None
    scale: str = "linear"

    def grid(self) -> tuple[float, ...]:
        if self.values:
            return self.values
        if self.num is None:
            raise InputError(f"parameters.{self.name}.num", "a grid over a range needs num (>= 1)")
        u = np.linspace(0.0, 1.0, self.num) if self.num > 1 else np.array([0.5])
        return tuple(float(x) for x in self.at(u))

    def at(self, u: np.ndarray) -> np.ndarray:
        """Values at unit-interval points u."""
        if self.low is None or self.high is None:
            raise InputError(f"parameters.{self.name}", "this method needs a range: give low and high")
        if self.scale == "log":
            return self.low * (self.high / self.low) ** u
        return self.low + (self.high - self.low) * u


@dataclass(frozen=True)
class Population:
    """Birds between Table 4-1's small and large (``BIRD_SIZE``), with their start postures."""

    dist: str = "uniform"
    low: float = 0.0
    high: float = 1.0
    mean: float = 0.5
    sd: float = 0.15
    posture: str = "rest"
    posture_phase: int = 0
    phi_deg_small: tuple[float, ...] | None = None
    phi_deg_large: tuple[float, ...] | None = None
    rest_follows: bool = True
    scale_plan: bool = True

    def sizes(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self.dist == "uniform":
            return self.low + (self.high - self.low) * rng.random(n)
        out = np.empty(0)
        while out.size < n:                        # truncated to [0, 1] by rejection
            x = rng.normal(self.mean, self.sd, 2 * n)
            out = np.concatenate([out, x[(x >= 0) & (x <= 1)]])
        return out[:n]

    def quantile_sizes(self, n: int) -> np.ndarray:
        """n sizes at the distribution's (i + 1/2) / n quantiles, i = 0..n-1: a
        deterministic, evenly spread sample (the normal truncated to [0, 1])."""
        from statistics import NormalDist

        u = (np.arange(n) + 0.5) / n
        if self.dist == "uniform":
            return self.low + (self.high - self.low) * u
        nd = NormalDist(self.mean, self.sd)
        a, b = nd.cdf(0.0), nd.cdf(1.0)
        return np.array([nd.inv_cdf(a + (b - a) * x) for x in u])

    def angles(self, s: float) -> list[float] | None:
        """Explicit start angles (deg) of the bird of size s: linear in s between the two
        given (``posture = "explicit"``)."""
        if self.posture != "explicit" or self.phi_deg_small is None:
            return None
        return [(1 - s) * a + s * b for a, b in zip(self.phi_deg_small, self.phi_deg_large)]


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep file (see the module docstring)."""

    base: dict
    params: tuple[Param, ...]
    method: str = "grid"
    n: int = 0
    seed: int = 0
    outputs: tuple[str, ...] = DEFAULT_OUTPUTS
    format: str = "csv"
    workers: int | None = None
    scheduler: str | None = None
    chunksize: int | None = None
    fixed: tuple[tuple[str, Any], ...] = ()
    population: Population | None = None
    title: str = ""
    raw: dict = field(default_factory=dict, compare=False)

    @property
    def names(self) -> tuple[str, ...]:
        pop = ("bird.size",) if self.method == "population" else ()
        return pop + tuple(p.name for p in self.params)

    def base_dict(self) -> dict:
        d = self.base
        base = None
        for name, v in self.fixed:
            if base is None:
                base = _validate(d, "base")
            d = set_value(d, name, v, base)
        return d


def parse_population(table: dict, where: str = "population", extra: tuple[str, ...] = ()) -> Population:
    """A ``[population]`` table (module doc) -> Population; ``extra``: further keys the
    caller reads itself (an optimization problem's ``n``, ``percentile``)."""
    pt = check_table(table, _POP_KEYS | set(extra), where)
    kw: dict[str, Any] = {}
    size = pt.get("size", {"dist": "uniform"})
    if not isinstance(size, dict) or size.get("dist", "uniform") not in ("uniform", "normal"):
        raise InputError(f"{where}.size", "must be {dist = \"uniform\", low, high} or "
                                            "{dist = \"normal\", mean, sd}")
    kw["dist"] = size.get("dist", "uniform")
    for k in ("low", "high", "mean", "sd"):
        if k in size:
            kw[k] = _num(size[k], f"{where}.size.{k}")
    if not (0 <= kw.get("low", 0.0) < kw.get("high", 1.0) <= 1):
        raise InputError(f"{where}.size", "needs 0 <= low < high <= 1")
    if "posture_phase" in pt:
        kw["posture_phase"] = _int(pt["posture_phase"], f"{where}.posture_phase")
    if ("phi_deg_small" in pt) != ("phi_deg_large" in pt):
        raise InputError(f"{where}.phi_deg_large", "give both phi_deg_small and phi_deg_large")
    posture = pt.get("posture", "explicit" if "phi_deg_small" in pt else "rest")
    if posture not in ("rest", "explicit"):
        raise InputError(f"{where}.posture", f"must be \"rest\" or \"explicit\", got {posture!r}")
    if posture == "explicit" and "phi_deg_small" not in pt:
        raise InputError(f"{where}.phi_deg_small", "posture = \"explicit\" needs phi_deg_small and "
                                                     "phi_deg_large")
    kw["posture"] = posture
    for k in ("phi_deg_small", "phi_deg_large"):
        if k in pt:
            v = pt[k]
            if not isinstance(v, list) or len(v) != 4:
                raise InputError(f"{where}.{k}", "must be a list of 4 angles in deg")
            kw[k] = tuple(_num(x, f"{where}.{k}") for x in v)
    for k in ("rest_follows", "scale_plan"):
        if k in pt:
            if not isinstance(pt[k], bool):
                raise InputError(f"{where}.{k}", "must be true or false")
            kw[k] = pt[k]
    return Population(**kw)


def _validate(d: dict, where: str, build: Callable | None = None):
    """``build(d)`` (default ``scenario_from_dict``: the validated Scenario), its InputError
    naming ``where``."""
    from .config import scenario_from_dict

    try:
        return (build or scenario_from_dict)(d)
    except InputError as e:
        raise InputError(f"{where}: {e.field}", e.message) from None


def _num(x, where: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise InputError(where, f"must be a finite number, got {x!r}")
    return float(x)


def _int(x, where: str, lo: int = 0) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or x < lo:
        raise InputError(where, f"must be an integer >= {lo}, got {x!r}")
    return x


def parse_spec(d: dict, root: str | Path = ".") -> SweepSpec:
    """A SweepSpec from the parsed sweep file ``d`` (paths relative to ``root``)."""
    if not isinstance(d, dict):
        raise InputError("sweep", "must be a table")
    for k in d:
        if k not in _TOP_KEYS:
            raise InputError(k, f"unknown key; allowed: {', '.join(sorted(_TOP_KEYS))}")
    if "base" not in d:
        raise InputError("base", "missing: a scenario file name, or a [base] table with the scenario")
    base = d["base"]
    if isinstance(base, str):
        p = Path(root) / base
        try:
            base = tomllib.loads(p.read_text())
        except OSError as e:
            raise InputError("base", f"cannot read {p}: {e.strerror}") from None
        except tomllib.TOMLDecodeError as e:
            raise InputError("base", f"{p} is not valid TOML: {e}") from None
    elif not isinstance(base, dict):
        raise InputError("base", "must be a scenario file name or a table")
    method = d.get("method", "grid")
    if method not in METHODS:
        raise InputError("method", f"must be one of {list(METHODS)}, got {method!r}")
    params = []
    ptab = d.get("parameters", {})
    if not isinstance(ptab, dict):
        raise InputError("parameters", "must be a table of design name = {values = [...]} or {low, high}")
    for name, v in ptab.items():
        where = f"parameters.{name}"
        parse_name(name)
        if isinstance(v, list):
            v = {"values": v}
        if not isinstance(v, dict):
            raise InputError(where, "must be a list of values or a table {values}, {low, high[, num]}")
        for k in v:
            if k not in _PARAM_KEYS:
                raise InputError(f"{where}.{k}", f"unknown key; allowed: {', '.join(sorted(_PARAM_KEYS))}")
        vals = tuple(_num(x, f"{where}.values") for x in v.get("values", ()))
        lo = _num(v["low"], f"{where}.low") if "low" in v else None
        hi = _num(v["high"], f"{where}.high") if "high" in v else None
        if (lo is None) != (hi is None):
            raise InputError(where, "give both low and high")
        if lo is not None and not lo < hi:
            raise InputError(f"{where}.high", f"must exceed low = {lo:g}, got {hi:g}")
        scale = v.get("scale", "linear")
        if scale not in ("linear", "log"):
            raise InputError(f"{where}.scale", f"must be linear or log, got {scale!r}")
        if scale == "log" and lo is not None and lo <= 0:
            raise InputError(f"{where}.low", "a log scale needs low > 0")
        num = _int(v["num"], f"{where}.num", 1) if "num" in v else None
        if not vals and lo is None:
            raise InputError(where, "give values = [...] or low and high")
        if method not in ("grid", "list") and lo is None:
            raise InputError(where, f"method {method!r} samples a range: give low and high")
        params.append(Param(name, vals, lo, hi, num, scale))
    pop = None
    if method == "population":
        pop = parse_population(d.get("population", {}))
    n = _int(d.get("n", 0), "n")
    if method not in ("grid", "list") and n < 1:
        raise InputError("n", f"method {method!r} needs n >= 1 (cases; base samples for sobol, "
                              "trajectories for morris)")
    if method in ("grid", "list", "sobol", "morris") and not params:
        raise InputError("parameters", f"method {method!r} needs at least one parameter")
    if method == "list":
        lens = {len(p.values) for p in params}
        if len(lens) != 1 or 0 in lens:
            raise InputError("parameters", "method \"list\" takes values = [...] of one length for every "
                                           "parameter (case k takes the k-th of each)")
    outputs = d.get("outputs", list(DEFAULT_OUTPUTS))
    if not isinstance(outputs, list) or not outputs or not all(isinstance(o, str) for o in outputs):
        raise InputError("outputs", "must be a non-empty list of output names")
    for i, o in enumerate(outputs):
        output_columns(o, f"outputs[{i}]")
    fmt = d.get("format", "csv")
    if fmt not in FORMATS:
        raise InputError("format", f"must be one of {list(FORMATS)}, got {fmt!r}")
    fixed = d.get("fixed", {})
    if not isinstance(fixed, dict):
        raise InputError("fixed", "must be a table of design name = value")
    for name in fixed:
        parse_name(name, "fixed")
    sched = d.get("scheduler")
    if sched is not None and not isinstance(sched, str):
        raise InputError("scheduler", "must be an address string, e.g. \"tcp://127.0.0.1:8786\"")
    spec = SweepSpec(base=base, params=tuple(params), method=method, n=n, seed=_int(d.get("seed", 0), "seed"),
                     outputs=tuple(outputs), format=fmt,
                     workers=_int(d["workers"], "workers", 1) if "workers" in d else None,
                     scheduler=sched, chunksize=_int(d["chunksize"], "chunksize", 1) if "chunksize" in d else None,
                     fixed=tuple(fixed.items()), population=pop, title=str(d.get("title", "")), raw=d)
    _validate(spec.base_dict(), "base")
    return spec


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep file."""
    path = Path(path)
    d = read_toml(path)
    return parse_spec(d, path.parent)


# ---------------------------------------------------------------------------- cases
def cases(spec: SweepSpec) -> list[tuple[float, ...]]:
    """The case values, in the order of ``spec.names``; the same spec and seed give the same cases."""
    rng = np.random.default_rng(spec.seed)
    if spec.method == "grid":
        return [tuple(c) for c in product(*(p.grid() for p in spec.params))]
    if spec.method == "list":
        return list(zip(*(p.values for p in spec.params)))
    d = len(spec.params)
    if spec.method in ("sobol", "morris"):
        from .sampling import sample

        u = sample(spec.method, spec.params, spec.n, spec.seed)
        return [tuple(float(p.at(u[i:i + 1, j])[0]) for j, p in enumerate(spec.params)) for i in range(len(u))]
    if spec.method == "lhs":
        u = (np.array([rng.permutation(spec.n) for _ in range(d)]).T + rng.random((spec.n, d))) / spec.n
    else:
        u = rng.random((spec.n, d))
    cols = [p.at(u[:, j]) for j, p in enumerate(spec.params)]
    if spec.method == "population":
        cols = [spec.population.sizes(spec.n, rng)] + cols
    return [tuple(float(c[i]) for c in cols) for i in range(spec.n)]


def case_dict(spec: SweepSpec, values: tuple[float, ...], base_d: dict | None = None, base=None) -> dict:
    """The scenario dict of one case."""
    d = spec.base_dict() if base_d is None else base_d
    if base is None:
        base = _validate(d, "base")
    for name, v in zip(spec.names, values):
        d = set_value(d, name, v, base)
        if name == "bird.size" and spec.population is not None:
            d = population_bird(spec.population, d, v, base)
    return d


def population_bird(pop: Population, d: dict, s: float, base) -> dict:
    """The settings that follow a population's bird: its start posture (at rest by
    ``bxopt.hybrid.posture``, or explicit angles) and SF-2a's given plan lengths L_t, L_b scaled
    by the bird's (L1 + L2 + L3) and L4 against the base bird's."""
    k = pop.posture_phase
    if pop.posture == "rest":
        d = set_value(d, f"phase[{k}].initial", "rest", base)
    else:
        phi = pop.angles(s)
        d = set_value(d, f"phase[{k}].initial.phi_deg", phi, base)
        if pop.rest_follows:
            d = set_value(d, "joints.rest_deg", phi, base)
    if pop.scale_plan:
        b = bird_of_size(s)
        leg = sum(b["L"][:3]) / sum(base.bird.L[:3])
        hip = b["L"][3] / base.bird.L[3]
        for j, ph in enumerate(d.get("phase", [])):
            if ph.get("kind") == "SF2a":
                for key, f in (("L_t", leg), ("L_b", hip)):
                    if key in ph:
                        d = set_value(d, f"phase[{j}].{key}", ph[key] * f, base)
    return d


# ---------------------------------------------------------------------------- outputs
#: An event output: kind[.count] or kind[i].field.
_EVENT_OUTPUT = re.compile(r"^([a-z_]+)(?:\[(\d+)\])?\.(.+)$")


def output_columns(name: str, where: str = "outputs") -> list[str]:
    """The row columns of an output name (checks its form)."""
    head, _, rest = name.partition(".")
    if head == "peak" and rest:
        return [name, f"{name}.t", f"{name}.phase"]
    if head in ("end", "summary") and rest:
        if head == "summary":
            parse_name(rest, where)
        return [name]
    m = _EVENT_OUTPUT.match(name)
    if m and m.group(1) in EVENT_KINDS and (m.group(2) is not None or m.group(3) == "count"):
        return [name]
    raise InputError(where, f"unknown output {name!r}: peak.<channel>, end.<channel>, "
                            f"<event>.count or <event>[k].<field> ({', '.join(EVENT_KINDS)}), "
                            "summary.<key path>")


def lookup(obj, path: list[tuple[str, int | None]]):
    for key, idx in path:
        obj = obj[key]
        if idx is not None:
            obj = obj[idx]
    return obj


def _scalar(v):
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (int, float, np.floating, np.integer)):
        return float(v)
    if v is None:
        return None
    if isinstance(v, str):
        return v
    return json.dumps(v, default=str)


def extract(tr, outputs: tuple[str, ...]) -> dict:
    """The output columns of one trajectory."""
    row: dict[str, Any] = {}
    summary = None
    peaks = None
    for name in outputs:
        head, _, rest = name.partition(".")
        if head == "peak":
            if peaks is None:
                peaks = tr.peaks(o.partition(".")[2] for o in outputs if o.startswith("peak."))
            v, t = (peaks[rest]["value"], peaks[rest]["t"]) if rest in peaks else tr.peak(rest)
            row[name], row[f"{name}.t"] = v, t
            if rest in peaks and "phase" in peaks[rest]:
                row[f"{name}.phase"] = peaks[rest]["phase"]
            else:
                y = np.hypot(tr["F_toe_x"], tr["F_toe_y"]) if rest == "F_toe" else np.abs(tr[rest])
                j = np.flatnonzero((tr.t == t) & (y == v))
                row[f"{name}.phase"] = str(tr.phase[j[0]]) if j.size else ""
        elif head == "end":
            row[name] = float(tr[rest][-1])
        elif head == "summary":
            path = parse_name(rest, "outputs")
            if summary is None:             # only the sections the outputs name
                summary = tr.summary(parse_name(o.partition(".")[2], "outputs")[0][0] for o in outputs
                                     if o.startswith("summary."))
            try:
                row[name] = _scalar(lookup(summary, path))
            except (KeyError, IndexError, TypeError):
                row[name] = None
        else:
            m = _EVENT_OUTPUT.match(name)
            evs = [e for e in tr.events if e.get("kind") == m.group(1)]
            if m.group(2) is None:
                row[name] = float(len(evs))
            else:
                k = int(m.group(2))
                row[name] = _scalar(evs[k].get(m.group(3))) if k < len(evs) else None
    return row


# ---------------------------------------------------------------------------- one case (in a worker)
_CTX: dict[str, tuple] = {}


def _context(ctx: dict) -> tuple:
    """(spec, base dict, base Scenario, the base's TableMemo) of a sweep, built once per
    process (the cases share the base's unchanged tables: only theirs are re-validated)."""
    from .config import TableMemo

    key = ctx["key"]
    if key not in _CTX:
        spec = parse_spec(ctx["raw"], ctx["root"])
        d = spec.base_dict()
        _CTX.clear()
        memo = _validate(d, "base", TableMemo)
        _CTX[key] = (spec, d, memo.scenario, memo)
    return _CTX[key]


def evaluate(ctx: dict, task: tuple[int, tuple[float, ...]]) -> dict:
    """One case -> its row; never raises (any exception becomes the status and error)."""
    from .backends.idas import quiet_stderr
    from .batch import SIMULATE_LOCK, error_record
    from .config import scenario_from_dict
    from .simulate import simulate

    i, values = task
    row: dict[str, Any] = {"case": i}
    try:
        spec, d, base, memo = _context(ctx)
        row.update(zip(spec.names, values))
        sc = scenario_from_dict(case_dict(spec, values, d, base), memo)
        with SIMULATE_LOCK, quiet_stderr():
            tr = simulate(sc)
            row.update(extract(tr, spec.outputs))
        row["status"], row["error"] = "ok", ""
    except Exception as e:  # noqa: BLE001 - a sweep records every failure and goes on
        rec = error_record(e)
        row["status"], row["error"] = rec["status"], rec["message"]
    return row


# ---------------------------------------------------------------------------- rows on disk
ROWS = "rows.csv"
MANIFEST = "sweep.json"


def columns(spec: SweepSpec) -> list[str]:
    """The row's columns: case, inputs, outputs, status, error."""
    return ["case", *spec.names, *[c for o in spec.outputs for c in output_columns(o)], "status", "error"]


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    return str(v)


def _line(cols: list[str], row: dict) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_fmt(row.get(c)) for c in cols])
    return buf.getvalue()


def read_rows(path: str | Path) -> list[dict]:
    """The rows of a rows.csv (complete lines only), sorted by case; numbers as floats,
    empty cells as None."""
    path = Path(path)
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    rows = list(csv.DictReader(io.StringIO(text)))
    out = []
    for r in rows:
        o: dict[str, Any] = {}
        for k, v in r.items():
            if k in ("status", "error") or k.endswith(".phase"):
                o[k] = v
            elif v == "":
                o[k] = None
            else:
                try:
                    o[k] = float(v)
                except ValueError:
                    o[k] = v
        o["case"] = int(o["case"])
        out.append(o)
    return sorted(out, key=lambda r: r["case"])


def _cases_sha(cols: list[str], cs: list[tuple[float, ...]], spec: SweepSpec) -> str:
    """A digest of what makes the rows: the columns, the cases, the base scenario and the
    fixed values (a resume with any of them changed is refused)."""
    h = hashlib.sha256(json.dumps(cols).encode())
    h.update(json.dumps([spec.base, spec.fixed, spec.population.__dict__ if spec.population else None],
                        sort_keys=True, default=str).encode())
    for c in cs:
        h.update(repr(c).encode())
    return h.hexdigest()[:16]


@dataclass
class SweepResult:
    """A finished sweep: where its rows are, counts by status, wall time (s)."""

    out: Path
    n: int
    ran: int
    counts: dict
    wall_s: float

    @property
    def path(self) -> Path:
        return self.out / ROWS

    @property
    def n_ok(self) -> int:
        return self.counts.get("ok", 0)

    @property
    def cases_per_s(self) -> float:
        return self.ran / self.wall_s if self.wall_s > 0 else float("inf")

    def rows(self) -> list[dict]:
        return read_rows(self.path)


@contextmanager
def dask_executor(address: str | None = None, cluster=None) -> Iterator:
    """A ``concurrent.futures`` executor on a Dask distributed cluster: an existing
    scheduler ``address`` or a ``cluster`` object (e.g. ``LocalCluster``)."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError("scheduler", "needs dask.distributed: pip install 'bxopt[sweep]'") from None
    try:
        client = Client(cluster if cluster is not None else address, timeout=30)
    except (OSError, TimeoutError) as e:
        raise InputError("scheduler", f"cannot connect to {address!r}: {e}") from None
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()


def sweep(spec: SweepSpec | str | Path, out: str | Path, *, workers: int | None = None, executor=None,
          scheduler: str | None = None, resume: bool = False, force: bool = False, progress: bool = True,
          chunksize: int | None = None, stream=None) -> SweepResult:
    """Run a sweep into directory ``out`` (see the module docstring); returns counts and time.

    workers: local processes (default: the file's, else all cores; 1 = this process).
    executor / scheduler: a ready executor, or a Dask scheduler address (default: the file's).
    resume: run only the cases missing from ``out``'s rows.csv. force: start over.
    """
    from .batch import Progress, default_workers, map_tasks, refuse_spawned_rerun

    refuse_spawned_rerun()
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec)
    if spec.format == "parquet" and not have_pyarrow():      # before any case runs, not after them all
        raise InputError("format", "parquet needs pyarrow: pip install 'bxopt[sweep]', or format = \"csv\"")
    out = Path(out)
    cols = columns(spec)
    cs = cases(spec)
    sha = _cases_sha(cols, cs, spec)
    rows_path, man_path = out / ROWS, out / MANIFEST
    done: set[int] = set()
    if rows_path.exists() and not (resume or force):
        raise InputError("--out", f"{rows_path} exists: --resume to finish that sweep, --force to start over")
    if resume and rows_path.exists():
        try:
            man = json.loads(man_path.read_text())
        except (OSError, ValueError):
            raise InputError("--resume", f"{man_path} is missing or unreadable: cannot check it is the same "
                                         "sweep; use --force to start over") from None
        if man.get("cases_sha") != sha:
            raise InputError("--resume", f"{out} holds a different sweep (other cases or columns); "
                                         "use --force to start over or another --out")
        text = rows_path.read_text()
        keep = text[:text.rfind("\n") + 1] if not text.endswith("\n") else text
        if keep != text:                             # a line cut by a kill: drop it
            with rows_path.open("r+") as f:
                f.truncate(len(keep.encode()))
        head = keep.splitlines()[0] if keep else ""
        if head and next(csv.reader([head])) != cols:
            raise InputError("--resume", f"{rows_path} has other columns than this sweep")
        done = {r["case"] for r in read_rows(rows_path)} if head else set()
    out.mkdir(parents=True, exist_ok=True)
    man = {"title": spec.title, "method": spec.method, "n_cases": len(cs), "seed": spec.seed,
           "names": list(spec.names), "outputs": list(spec.outputs), "columns": cols, "cases_sha": sha,
           "sweep": spec.raw}
    man_path.write_text(json.dumps(man, indent=2, default=str))
    fresh = not (resume and rows_path.exists() and rows_path.stat().st_size > 0)
    ctx = {"key": sha, "raw": dict(spec.raw, base=spec.base), "root": "."}   # the base inline: workers read no files
    todo = [(i, c) for i, c in enumerate(cs) if i not in done]
    case_s = _warm_up(ctx, todo, timed=chunksize is None and not spec.chunksize)
    scheduler = scheduler if scheduler is not None else spec.scheduler
    if workers is None:
        workers = spec.workers if spec.workers is not None else default_workers()
    remote = executor is not None or scheduler is not None
    if chunksize is None:
        chunksize = spec.chunksize or default_chunksize(len(todo), workers if not remote else 4, case_s, remote)
    prog = Progress(len(todo), "cases", enabled=progress, stream=stream)
    counts: dict[str, int] = {}
    for r in read_rows(rows_path) if not fresh else []:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    t0 = time.perf_counter()
    died = partial(_died_row, spec.names)
    with open(rows_path, "w" if fresh else "a", newline="") as fh:
        if fresh:
            fh.write(_line(cols, {c: c for c in cols}))
            fh.flush()
        with _executor(executor, scheduler) as ex:
            for rows in map_tasks(partial(evaluate, ctx), todo, workers=workers, executor=ex,
                                  chunksize=chunksize, died=died):
                fh.write("".join(_line(cols, r) for r in rows))
                fh.flush()
                bad = 0
                for r in rows:
                    counts[r["status"]] = counts.get(r["status"], 0) + 1
                    bad += r["status"] != "ok"
                prog.update(len(rows), bad)
    wall = time.perf_counter() - t0
    prog.close()
    _finish(out, spec, cols, man, counts, wall, len(todo))
    return SweepResult(out=out, n=len(cs), ran=len(todo), counts=counts, wall_s=wall)


@contextmanager
def _executor(executor, scheduler):
    if executor is not None or scheduler is None:
        yield executor
        return
    with dask_executor(scheduler) as ex:
        yield ex


def _died_row(names, task, msg: str) -> dict:
    i, values = task
    return {"case": i, **dict(zip(names, values)), "status": "died", "error": msg}


#: Work per chunk of cases the default chunk size aims at, s: on the local pool (a chunk
#: costs its worker ~0.1 ms) and on an executor (a Dask task costs a few ms of scheduling
#: and transfer; measured: 2000 Table 4-2 cases on a 2-worker LocalCluster ran ~15 % faster
#: in chunks of 125 than of 32).
CHUNK_S = {"local": 0.08, "remote": 0.3}


def default_chunksize(n: int, workers: int, case_s: float | None, remote: bool) -> int:
    """Cases per chunk: about ``CHUNK_S`` of work at ``case_s`` seconds a case (the first
    case's second run; None: 32), at least 4 chunks per worker (the load stays balanced),
    within 1..256."""
    per = CHUNK_S["remote" if remote else "local"] / case_s if case_s else 32
    return max(1, min(256, round(per), n // (4 * max(1, workers))))


def _warm_up(ctx: dict, todo: list, timed: bool = True) -> float | None:
    """Build the models (and load the compiled engines) of the first case in this process,
    so forked workers inherit them, and check that the outputs name channels that exist.
    Returns the seconds of a second run of that case if ``timed`` (what a warm worker
    spends on one: the default chunk size), else None; None too if it fails."""
    if not todo:
        return None
    spec, d, base, _ = _context(ctx)
    from .backends.idas import quiet_stderr
    from .config import scenario_from_dict
    from .simulate import simulate

    try:
        sc = scenario_from_dict(case_dict(spec, todo[0][1], d, base))
        with quiet_stderr():
            tr = simulate(sc)
            case_s = None
            if timed:
                t0 = time.perf_counter()
                simulate(sc)
                case_s = time.perf_counter() - t0
    except Exception:  # noqa: BLE001 - the case itself records what is wrong with it
        return None
    for i, o in enumerate(spec.outputs):
        head, _, rest = o.partition(".")
        if head in ("peak", "end") and rest not in tr.channels and not (head == "peak" and rest == "F_toe"):
            raise InputError(f"outputs[{i}]", f"no channel {rest!r}; channels: {', '.join(tr.channels)}")
    return case_s


def _finish(out: Path, spec: SweepSpec, cols: list[str], man: dict, counts: dict, wall: float, ran: int) -> None:
    """Rows sorted by case (atomic rewrite), the Parquet copy, counts in the manifest."""
    rows_path = out / ROWS
    text = rows_path.read_text()
    lines = text.splitlines(keepends=True)
    head, body = lines[0], lines[1:]
    ids = [int(next(csv.reader([ln]))[0]) for ln in body]
    order = sorted(range(len(body)), key=ids.__getitem__)
    tmp = rows_path.with_suffix(".csv.tmp")
    tmp.write_text(head + "".join(body[k] for k in order))
    os.replace(tmp, rows_path)
    if spec.format == "parquet":
        write_parquet(rows_path, out / "rows.parquet")
    # the wall time is the SweepResult's and the console's, not the file's: results stay deterministic
    man = dict(man, counts=counts, complete=len(body) == man["n_cases"], last_run={"cases": ran})
    (out / MANIFEST).write_text(json.dumps(man, indent=2, default=str))


def interrupted_message(out: str | Path) -> str:
    """What an interrupted sweep left in ``out``: its finished rows and how to finish it."""
    out = Path(out)
    try:
        n = max(0, (out / ROWS).read_text().count("\n") - 1)      # whole lines after the header
        total = json.loads((out / MANIFEST).read_text()).get("n_cases", "?")
    except (OSError, ValueError):
        return "interrupted before any case was written"
    return (f"interrupted: {n} of {total} cases are in {out / ROWS}; run the same command with --resume to "
            "finish the others")


def have_pyarrow() -> bool:
    """Whether pyarrow can be imported (found, not imported: it takes ~0.1 s)."""
    import importlib.util

    try:
        return importlib.util.find_spec("pyarrow") is not None
    except (ImportError, ValueError):
        return False


def write_parquet(csv_path: Path, pq_path: Path) -> Path:
    """The rows as Parquet (needs pyarrow: ``pip install 'bxopt[sweep]'``)."""
    try:
        import pyarrow.csv as pcsv
        import pyarrow.parquet as pq
    except ImportError:
        raise InputError("format", "parquet needs pyarrow: pip install 'bxopt[sweep]' (rows.csv is written)") from None
    names = next(csv.reader([Path(csv_path).read_text().split("\n", 1)[0]]))
    import pyarrow as pa

    types = {c: pa.string() for c in names if c in ("status", "error") or c.endswith(".phase")}
    types["case"] = pa.int64()
    conv = pcsv.ConvertOptions(column_types=types, strings_can_be_null=False)
    pq.write_table(pcsv.read_csv(csv_path, convert_options=conv), pq_path)
    return pq_path


__all__ = ["SweepSpec", "Param", "Population", "SweepResult", "parse_spec", "load_spec", "cases", "case_dict",
           "set_value", "bird_of_size", "extract", "evaluate", "columns", "read_rows", "sweep", "dask_executor",
           "write_parquet", "parse_population", "population_bird", "BIRD_SIZE", "METHODS", "DEFAULT_OUTPUTS"]

