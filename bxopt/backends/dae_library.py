"""A mode's DAE Function as compiled C, cached on disk, for IDAS's forward sensitivities.

IDAS evaluates the DAE (``bxopt.model.lagrange.Model.dae``, an SX Function) in CasADi's
virtual machine; with forward sensitivities it also evaluates the DAE's forward
derivative and that derivative's own forward derivative (the sensitivity integrator's
Jacobian-times-vector), all in the virtual machine. ``library(f)`` returns an ``external``
Function equal to ``f`` whose library holds f, its Jacobian, its forward derivative
``fwd1`` and fwd1's forward derivative compiled with the engine's flags; CasADi maps fwd1
over any number of directions. A solver.jit integrator compiles the same functions again
for every sample grid (~285 s for the cycle's NLP, whose grids move with the design); this
library is built once per model and serves every grid, design, bird and process.

Cache (stated): one library per Function under the engine's cache directory
(``bxopt.backends.compiled.cache_dir``), named by a SHA-256 of the Function's
serialization, the CasADi version and the compiler flags; installed with a sidecar and
verified before it is loaded (``bxopt.backends.compiled.check_entry``): a damaged entry
is rebuilt. Without a C compiler ``library`` raises ``EngineUnavailable``.

Measured (the Table 4-2 cycle's NLP graph for the large bird, 7 sensitivity directions;
2 cores, 2026-12-23): forward sensitivities 3.83 s in the virtual machine, 0.75 s with the
libraries, the plain evaluation 0.118 s -> 0.064 s, the Jacobians bit-identical; a model's
library compiles in 3-6 s at -O1 (-O0 compiles in half the time but runs slower than the
virtual machine; the Jacobian of fwd1 as well made no difference, so it is left out).
"""

from __future__ import annotations

import hashlib
import sys
import tempfile
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

import casadi as ca

from .compiled import HOT_FLAGS, build_libraries, cache_dir, check_entry

#: The loaded libraries' Functions, by (cache directory, key).
_LOADED: dict[tuple[str, str], ca.Function] = {}
#: Keys already computed, by the Function's identity (the Function kept alive with it).
_KEYS: dict[int, tuple[ca.Function, str]] = {}


def key(f: ca.Function) -> str:
    """The cache key of ``f``'s library (SHA-256 of its serialization, CasADi's version
    and the flags), 24 hex digits."""
    hit = _KEYS.get(id(f))
    if hit is not None and hit[0] is f:
        return hit[1]
    h = hashlib.sha256(f.serialize().encode())
    h.update(ca.__version__.encode())
    h.update(" ".join(HOT_FLAGS).encode())
    _KEYS[id(f)] = (f, h.hexdigest()[:24])
    return _KEYS[id(f)][1]


def _name(k: str) -> str:
    return f"bxdae_{k}"


def _path(k: str) -> Path:
    return cache_dir() / f"{_name(k)}.so"


def _valid(k: str) -> bool:
    """Whether k's cache entry is valid (``check_entry``); a damaged one is reported in one
    line (it is then rebuilt), as the engine's are."""
    meta, why = check_entry(_path(k))
    if meta is not None and meta.get("key") != k:
        meta, why = None, "holds another Function's library"
    if meta is None and why != "missing":
        print(f"bxopt: the compiled DAE's cache entry {_path(k)} {why}; rebuilding it", file=sys.stderr)
    return meta is not None


def _generate(f: ca.Function, k: str, work: Path) -> Path:
    """Write f, its Jacobian, fwd1 and fwd1's forward derivative to one C file."""
    name = _name(k)
    g = ca.Function(name, f.sx_in(), f.call(f.sx_in()), f.name_in(), f.name_out())
    f1 = g.forward(1)
    cg = ca.CodeGenerator(f"{name}.c")
    for h in (g, g.jacobian(), f1, f1.forward(1)):
        cg.add(h)
    cg.generate(str(work) + "/")
    return work / f"{name}.c"


def prepare(functions) -> None:
    """Build the libraries of every Function in ``functions`` not cached yet, in parallel
    (one compiler job per CPU)."""
    here = str(cache_dir())
    todo: dict[str, ca.Function] = {}
    for f in functions:
        k = key(f)
        if (here, k) not in _LOADED and k not in todo and not _valid(k):
            todo[k] = f
    if not todo:
        return
    with tempfile.TemporaryDirectory(prefix="bxopt-dae-") as tmp:
        units = [(_generate(f, k, Path(tmp)), _path(k), {"kind": "dae", "key": k, "casadi": ca.__version__})
                 for k, f in todo.items()]
        build_libraries(units)


def library(f: ca.Function) -> ca.Function:
    """``f`` (an SX Function) as an external Function from its compiled library (built and
    cached on first use; a damaged entry is rebuilt)."""
    k = key(f)
    slot = (str(cache_dir()), k)
    if slot not in _LOADED:
        prepare([f])                     # checks the entry once, builds it if it is not valid
        _LOADED[slot] = ca.external(_name(k), str(_path(k)))
    return _LOADED[slot]


@lru_cache(maxsize=64)
def with_library(model):
    """``model`` (a ``bxopt.model.lagrange.Model``) with its ``dae`` from the compiled
    library: the one way the DAE backend and the differentiable run integrate with it."""
    return replace(model, dae=library(model.dae))
