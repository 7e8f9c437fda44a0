"""The compiled backend: each mode's reduced ODE (``bxopt.model.joint_ode``) as C code, with our
Dormand-Prince 5(4) driver (``bxopt/backends/csrc/dopri5.c``), compiled once and cached on disk.

``compiled(spec)`` returns a ``CModel``: the mode's integrator with event location
(``run``), its channels (``chan``), the map to the DAE's state (``full``), the touch-down
map (``touchdown``, ``csrc/transition.c``) and the DAE model's ``mech`` and ``init``, all C
functions called through ctypes. It quacks like ``bxopt.model.lagrange.Model`` where
the phase loop needs it (names, spec, nq, events, mech, init). ``run_phase`` runs a
whole phase over its modes in one C call (``csrc/hybrid.c``, in the small ``util()``
library with the head recurrence of ``csrc/util.c``), calling the modes' functions by
pointer. The right-hand side, the indicators and the channels are generated with their
parameter-only parts taken out (``casadi.extract_parametric``: the finger direction's
sin and cos, products of masses and lengths ...), which the driver computes once a call
instead of every evaluation; the same operations in the same order, so the results are
bit-identical (measured on every shipped scenario).

Cache (stated): one shared library per ModelSpec under ``$BXOPT_CACHE_DIR`` (default
``~/.cache/bxopt``), named by a SHA-256 of the spec, the source of every module that
defines the equations or the driver, the CasADi version and the compiler flags; a JSON
sidecar holds the sizes and names, so a cached load builds no CasADi expression. A
library is written to a temporary name and renamed, so concurrent workers can share the
directory. Without a C compiler ``compiled`` raises ``EngineUnavailable``.

What is loaded is verified first (``check_entry``): the sidecar must be valid JSON of
this spec and cache key with the SHA-256 of its own content and of the library, and the
library must match that checksum (so a truncated, empty or replaced file is never
dlopen'ed: a truncated library would crash the process with SIGBUS); after loading, the
library's own identity (``bx_identity()``, the key compiled into it) must be the key. A
mismatch rebuilds the entry, saying so in one line on stderr.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import COMPILED_EVENT_LIMIT, InputError, Status, TransitionError, compiled_reason
from ..hybrid.phases import model_spec, output_grid, pack_params, phase_modes
from ..hybrid.rules import (
    EVENT_T_TOL,
    PROJECTION_MAXIT,
    PROJECTION_TOL,
    REARM_GAP,
    release_record,
    touchdown_record,
    zeno_record,
)
from ..model.side import ModelSpec
from ..results import Rows
from .base import PhaseFailure, Segment

if TYPE_CHECKING:
    from ..params import Phase, Scenario

#: Compiler flags (stated, measured): -O1 for both units; -O2 ran the F1 case's
#: integration in the same 0.334 ms and compiled ~10 % longer, -O0 halves the compile time
#: but slows the channels ~3x. -fno-math-errno lets gcc inline sqrt.
#: -fno-semantic-interposition lets it inline CasADi's casadi_sq (x*x, a global function:
#: otherwise ~20 calls a right-hand side through the PLT, each spilling the live registers);
#: gcc and clang both take it.
HOT_FLAGS = ("-O1", "-fno-math-errno", "-fno-semantic-interposition")
COLD_FLAGS = ("-O1", "-fno-math-errno", "-fno-semantic-interposition")
#: Modules whose source defines the equations or the driver (the cache key hashes them).
#: Paths relative to the package (bxopt/).
_SOURCES = ("model/side.py", "model/plan_view.py", "model/lagrange.py", "model/contact.py", "model/kinematics.py",
            "model/laws.py", "model/joint_ode.py", "model/channels.py", "hybrid/transitions.py",
            "backends/compiled.py", "backends/csrc/dopri5.c", "backends/csrc/transition.c", "backends/csrc/util.c",
            "backends/csrc/hybrid.c")

_D = _I = _L = ctypes.c_void_p      # arrays are passed as their data addresses

#: The compiled phase loop's fixed buffer sizes (the one source: csrc/hybrid.c is compiled
#: with them as -D flags): the largest full or reduced state, number of constraints, of a
#: mode's indicators and of reduced coordinates. ``check_sizes`` turns a model past them
#: into an InputError instead of an overflow.
_MAXX, _MAXC, _MAXI, _MAXIDX = 32, 16, 4, 8
_EVD = 1 + 3 * _MAXX + _MAXC + 4
_SIZE_FLAGS = (f"-DBX_MAXX={_MAXX}", f"-DBX_MAXC={_MAXC}", f"-DBX_MAXI={_MAXI}", f"-DBX_MAXIDX={_MAXIDX}")


class EngineUnavailable(RuntimeError):
    """The compiled engine cannot be built here (no C compiler, its C sources missing)."""


def cache_dir() -> Path:
    """Where compiled libraries are kept ($BXOPT_CACHE_DIR, default ~/.cache/bxopt)."""
    return _cache_dir(os.environ.get("BXOPT_CACHE_DIR"), os.environ.get("HOME"))


@lru_cache(maxsize=8)
def _cache_dir(env: str | None, home: str | None) -> Path:
    """``cache_dir`` of the variables it reads (HOME: ``expanduser``'s); a run asks per case."""
    return Path(env or os.path.join(os.path.expanduser("~"), ".cache", "bxopt"))


def compiler() -> str | None:
    """The C compiler used ($CC, else cc or gcc on PATH), or None."""
    for c in (os.environ.get("CC"), "cc", "gcc"):
        if c and shutil.which(c):
            return c
    return None


@lru_cache(maxsize=1)
def _source_digest() -> str:
    import casadi

    h = hashlib.sha256()
    here = Path(__file__).parents[1]
    for n in _SOURCES:
        try:
            h.update((here / n).read_bytes())
        except OSError as e:
            raise EngineUnavailable(f"the compiled engine's source {here / n} cannot be read ({e.strerror or e}): "
                                    "the installed package is incomplete; reinstall bxopt, or use formulation "
                                    "\"dae\"") from None
    h.update(casadi.__version__.encode())
    h.update(" ".join(HOT_FLAGS + COLD_FLAGS + _SIZE_FLAGS).encode())
    return h.hexdigest()


def spec_key(spec: ModelSpec) -> str:
    """The cache key of a spec's library."""
    return hashlib.sha256((repr(spec) + _source_digest()).encode()).hexdigest()[:24]


def _wrapper(fname: str, f, args: list[str], outs: list[str], static: bool = True) -> str:
    """C wrapper calling a CasADi-generated function with stack work arrays."""
    decl = ", ".join([f"const double* {a}" for a in args] + [f"double* {o}" for o in outs])
    body = [f"{'static ' if static else ''}void {fname}({decl}) {{",
            f"    const double* arg[{max(f.sz_arg(), 1)}]; double* res[{max(f.sz_res(), 1)}];",
            f"    long long int iw[{f.sz_iw() + 1}]; double w[{f.sz_w() + 1}];"]
    body += [f"    arg[{i}] = {a};" for i, a in enumerate(args)]
    body += [f"    res[{i}] = {o};" for i, o in enumerate(outs)]
    body += [f"    {f.name()}(arg, res, iw, w, 0);", "}"]
    return "\n".join(body)


#: CasADi guards every input read and output write of its generated code with a null test
#: (``arg[i]? arg[i][j] : 0``, ``if (res[i]!=0) res[i][j]=...``). Our wrappers always pass
#: real arrays, so ``_unguard`` drops those tests: they cut the straight-line code into
#: blocks, which kept gcc from pairing the sin and cos of an angle into one sincos (measured
#: on the side-plane modes: 15 sin and 6 cos calls left unpaired, 0 cos after) and made the
#: code a sixth longer. A format CasADi changes is left as it is (correct, only slower).
_GUARDS = ((re.compile(r"(arg\[\d+\])\? \1(\[\d+\]) : 0"), r"\1\2"),
           (re.compile(r"if \((res\[\d+\])!=0\) \1"), r"\1"))


def _unguard(path: Path) -> None:
    """Drop the null tests of the generated C in ``path`` (see ``_GUARDS``)."""
    text = path.read_text()
    for pattern, repl in _GUARDS:
        text = pattern.sub(repl, text)
    path.write_text(text)


def _hoisted(fs: list, name: str):
    """The functions ``fs`` of (x, p, s) (one dense output each) rewritten with their
    parameter-only parts taken out (``casadi.extract_parametric``): (a Function p -> q
    that computes those parts, and the functions of (x, p, q, s)). The same operations in
    the same order, only the parametric ones done once per call of the driver instead of
    every right-hand side: results are bit-identical."""
    import casadi as ca

    x, p, s = (ca.SX.sym(fs[0].name_in(i), fs[0].sparsity_in(i)) for i in range(3))
    outs = [ca.densify(f(x, p, s)) for f in fs]
    ret, syms, par = ca.extract_parametric(ca.vertcat(*outs), p)
    q = ca.vertcat(*syms) if syms else ca.SX(0, 1)
    prep = ca.Function(f"{name}_par", [p], [ca.densify(ca.vertcat(*par)) if par else ca.SX(0, 1)])
    cuts = np.cumsum([0] + [o.numel() for o in outs]).tolist()
    return prep, [ca.Function(f"{f.name()}_q", [x, p, q, s], [ret[a:b]]) for f, a, b in zip(fs, cuts[:-1], cuts[1:])]


def _generate(spec: ModelSpec, work: Path, key: str = "") -> dict:
    """Write the C sources of ``spec`` into ``work``: hot.c (the right-hand side and the
    indicators, with the driver: the integration loop) and cold.c (channels, the map to
    the DAE state, mech, init: called per output sample or per event); return the meta.
    The hot functions and the channels read their parameter-only parts from a vector that
    the driver (bx_run) or bx_chan computes once a call (``_hoisted``)."""
    import casadi as ca

    from ..hybrid.transitions import flatten_system
    from ..model.joint_ode import build_reduced

    red = build_reduced(spec)
    m = red.model
    x = ca.SX.sym("x", m.nx)
    p = ca.SX.sym("p", len(m.names))
    s = ca.SX.sym("s")
    mech = ca.Function("mech_d", [x, p, s], [ca.densify(o) for o in m.mech(x, p, s)])
    phi, dphi = ca.SX.sym("phi", 4), ca.SX.sym("dphi", 4)
    init = ca.Function("init_d", [phi, dphi, p], [ca.densify(m.init(phi, dphi, p))])
    ind = red.ind
    nind = ind.size1_out(0)
    nxr, nch, nq = red.nxr, red.chan.size1_out(0), m.nq
    npar = len(m.names)
    opts = {"with_header": False, "casadi_real": "double"}
    # ---- hot: rhs, indicators, the driver; the driver computes their parameter-only parts
    #      once a call (f_prep: pq = [p, q]), the right-hand side and indicators read them
    hot_par, hot_q = _hoisted([red.rhs, ind] if nind else [red.rhs], "hot")
    npq = npar + hot_par.size1_out(0)
    cg = ca.CodeGenerator("hot_gen.c", opts)
    for f in (hot_par, *hot_q, ind):
        cg.add(f)
    cg.generate(str(work) + os.sep)
    _unguard(work / "hot_gen.c")
    hot = ["#include <string.h>", '#include "hot_gen.c"', f"#define NX {nxr}", f"#define NIND {nind}",
           f"#define NP {npar}",
           f"#define NPQ {max(npq, 1)}",
           _wrapper("prep_w", hot_par, ["p"], ["q"]),
           "static void f_prep(const double* p, double* pq) { memcpy(pq, p, sizeof(double) * NP); "
           "prep_w(p, pq + NP); }",
           _wrapper("rhs_w", hot_q[0], ["x", "p", "q", "s"], ["dx"]),
           "static void f_rhs(const double* x, const double* pq, double s, double* dx) "
           "{ rhs_w(x, pq, pq + NP, &s, dx); }"]
    if nind:
        hot += [_wrapper("ind_w", hot_q[1], ["x", "p", "q", "s"], ["e"]),
                "static void f_ind(const double* x, const double* pq, double s, double* e) "
                "{ ind_w(x, pq, pq + NP, &s, e); }",
                _wrapper("bx_ind", ind, ["xr", "p", "s"], ["e"], static=False)]
    else:
        hot += ["static void f_ind(const double* x, const double* p, double s, double* e) "
                "{ (void)x; (void)p; (void)s; (void)e; }",
                "void bx_ind(const double* xr, const double* p, const double* s, double* e) "
                "{ (void)xr; (void)p; (void)s; (void)e; }"]
    hot.append('#include "dopri5.c"')
    (work / "hot.c").write_text("\n\n".join(hot) + "\n")
    # ---- cold: per-sample and per-event functions
    xr = ca.SX.sym("xr", nxr)
    to_full = ca.Function("to_full", [xr, p, s], [red.full(xr, p, s)[0]])     # x only: z is not needed
    cg = ca.CodeGenerator("cold_gen.c", opts)
    flatsys = flatten_system(m)
    chan_par, (chan_q,) = _hoisted([red.chan], "chan")
    for f in (chan_par, chan_q, to_full, mech, init, flatsys):
        cg.add(f)
    cg.generate(str(work) + os.sep)
    _unguard(work / "cold_gen.c")
    cold = ['#include "cold_gen.c"', _wrapper("chan_par_w", chan_par, ["p"], ["q"]),
            _wrapper("chan_w", chan_q, ["x", "p", "q", "s"], ["y"]),
            f"void bx_chan(int n, const double* X, const double* p, const double* S, double* Y) {{\n"
            f"    double q[{max(chan_par.size1_out(0), 1)}];\n    int i;\n    chan_par_w(p, q);\n"
            f"    for (i = 0; i < n; ++i) chan_w(X + (long)i * {nxr}, p, q, S + i, Y + (long)i * {nch});\n}}",
            _wrapper("bx_full", to_full, ["xr", "p", "s"], ["x"], static=False),
            _wrapper("bx_mech", mech, ["x", "p", "s"], ["M", "G", "C", "Ct", "T", "V", "gap"], static=False),
            _wrapper("bx_init", init, ["phi", "dphi", "p"], ["x0"], static=False),
            _wrapper("bx_flatsys", flatsys, ["wk", "x", "p", "s"], ["r", "J"]),
            f"#define NQ {nq}\n#define NC {m.nz - m.nq}", '#include "transition.c"',
            f'const char* bx_identity(void) {{ return "{key}"; }}']
    (work / "cold.c").write_text("\n\n".join(cold) + "\n")
    return {"spec": repr(spec), "key": key, "nxr": nxr, "nind": nind, "np": len(m.names), "nch": nch, "nq": nq,
            "nc": m.nz - m.nq, "nz": m.nz, "names": list(m.names), "channel_names": list(m.channel_names),
            "events": [list(e) for e in m.events], "normal_index": m.normal_index,
            "moment_index": m.moment_index, "idx": list(red.idx)}


def _build_all(specs: list[ModelSpec]) -> None:
    """Generate and compile the libraries of ``specs``: each spec's compiler jobs start as
    soon as its sources are written (so gcc runs while the next spec is generated), one
    job per CPU at a time; then link each and move it into the cache."""
    try:
        _build_all_in(specs)
    except OSError as e:
        raise EngineUnavailable(f"cannot write the engine's cache in {cache_dir()} ({e.strerror or e}); "
                                "set BXOPT_CACHE_DIR to a writable directory") from None


def _build_all_in(specs: list[ModelSpec]) -> None:
    cc = compiler()
    if cc is None:
        raise EngineUnavailable("'compiled' needs a C compiler (cc or gcc on PATH, or $CC); use formulation 'dae'")
    cache_dir().mkdir(parents=True, exist_ok=True)      # before any work: an unwritable cache fails fast
    csrc = str(Path(__file__).parent / "csrc")
    with tempfile.TemporaryDirectory(prefix="bxopt-build-") as tmp:
        jobs = _Jobs(max(1, os.cpu_count() or 1))
        units = []
        for k, spec in enumerate(specs):
            work = Path(tmp) / str(k)
            work.mkdir()
            meta = _generate(spec, work, spec_key(spec))
            units.append((spec, work, meta))
            for name, flags in (("cold", COLD_FLAGS), ("hot", HOT_FLAGS)):
                jobs.submit([cc, *flags, "-fPIC", "-c", "-I", csrc, "-o", str(work / f"{name}.o"),
                             str(work / f"{name}.c")])
        jobs.wait()
        for _, work, _ in units:
            jobs.submit([cc, "-shared", "-o", str(work / "lib.so"), str(work / "hot.o"), str(work / "cold.o"), "-lm"])
        jobs.wait()
        for spec, work, meta in units:
            lib = (work / "lib.so").read_bytes()
            _install(_path(spec), lib, _sidecar(meta, lib))


def _install(path: Path, lib: bytes, sidecar: str) -> None:
    """Put a library and its sidecar into the cache under ``path``: each written to a
    temporary name and renamed (the sidecar first), so a concurrent reader sees either the
    old entry, none, or the whole new one (``check_entry`` refuses a mixed pair)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tag = f".{os.getpid()}.tmp"
    tmp_so, tmp_meta = path.with_suffix(tag + ".so"), path.with_suffix(tag + ".json")
    tmp_so.write_bytes(lib)
    tmp_meta.write_text(sidecar)
    os.replace(tmp_meta, path.with_suffix(".json"))
    os.replace(tmp_so, path)


def build_libraries(units: list[tuple[Path, Path, dict]]) -> None:
    """Compile C sources to shared libraries in the cache: per unit (C file, library path,
    meta), one compiler job per CPU at a time (``HOT_FLAGS``), each library installed with
    its sidecar (the meta and the checksums ``check_entry`` verifies). Raises
    EngineUnavailable without a compiler, when one fails, or when the cache is unwritable."""
    cc = compiler()
    if cc is None:
        raise EngineUnavailable("compiling needs a C compiler (cc or gcc on PATH, or $CC)")
    try:
        cache_dir().mkdir(parents=True, exist_ok=True)
        jobs = _Jobs(max(1, os.cpu_count() or 1))
        for src, _, _ in units:
            jobs.submit([cc, *HOT_FLAGS, "-fPIC", "-shared", "-o", str(src.with_suffix(".so")), str(src), "-lm"])
        jobs.wait()
        for src, path, meta in units:
            lib = src.with_suffix(".so").read_bytes()
            _install(path, lib, _sidecar(meta, lib))
    except OSError as e:
        raise EngineUnavailable(f"cannot write the compiled cache in {cache_dir()} ({e.strerror or e}); "
                                "set BXOPT_CACHE_DIR to a writable directory") from None


class _Jobs:
    """Compiler processes, at most n at a time; a failure raises EngineUnavailable."""

    def __init__(self, n: int) -> None:
        self.n, self.queue, self.running = n, [], []

    def submit(self, cmd: list[str]) -> None:
        self.queue.append(cmd)
        self._pump()

    def _pump(self) -> None:
        for c, pr in list(self.running):
            if pr.poll() is not None:
                self.running.remove((c, pr))
                self._check(c, pr)
        while self.queue and len(self.running) < self.n:
            c = self.queue.pop(0)
            self.running.append((c, subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))

    def wait(self) -> None:
        while self.queue or self.running:
            if self.running:
                c, pr = self.running.pop(0)
                pr.wait()
                self._check(c, pr)
            self._pump()

    @staticmethod
    def _check(c: list[str], pr: subprocess.Popen) -> None:
        _, err = pr.communicate()
        if pr.returncode != 0:
            raise EngineUnavailable(_compile_failure(c, pr.returncode, err))


def _compile_failure(cmd: list[str], rc: int, err: str) -> str:
    """One line on a failed compiler run: its message, or what it did when it said nothing."""
    err = " ".join(err.split())[:400]
    what = err if err else f"{cmd[0]!r} exited with status {rc} and printed nothing (is it a C compiler? check $CC)"
    src = next((a for a in reversed(cmd) if a.endswith((".c", ".o"))), cmd[-1])
    return f"compiling failed ({Path(src).name}): {what}"


def _sidecar(meta: dict, lib: bytes) -> str:
    """The sidecar's JSON: the meta with its own checksum and the library's."""
    return json.dumps({"meta": meta, "meta_sha256": _meta_sha(meta), "lib_sha256": hashlib.sha256(lib).hexdigest(),
                       "lib_size": len(lib)})


def _meta_sha(meta: dict) -> str:
    return hashlib.sha256(json.dumps(meta, sort_keys=True).encode()).hexdigest()


def check_entry(path: Path, spec: ModelSpec | None = None, key: str | None = None) -> tuple[dict | None, str]:
    """(the meta, "") of a valid cache entry (library ``path`` and its sidecar), else (None,
    why not): missing, an unreadable or edited sidecar, another spec's, or a library that
    does not match the sidecar's checksum (truncated, empty, replaced)."""
    side = path.with_suffix(".json")
    if not path.exists() or not side.exists():
        return None, "missing"
    try:
        d = json.loads(side.read_text())
        meta = d["meta"]
        ok = isinstance(meta, dict) and d["meta_sha256"] == _meta_sha(meta)
    except (OSError, ValueError, KeyError, TypeError) as e:
        return None, f"has an unreadable sidecar ({type(e).__name__})"
    if not ok:
        return None, "has a sidecar edited since it was written (checksum mismatch)"
    if spec is not None and (meta.get("spec") != repr(spec) or meta.get("key") != key):
        return None, "holds another model's library"
    try:
        lib = path.read_bytes()
    except OSError as e:
        return None, f"cannot be read ({e.strerror})"
    if len(lib) != d.get("lib_size") or hashlib.sha256(lib).hexdigest() != d.get("lib_sha256"):
        return None, (f"has a library of {len(lib)} bytes that does not match its checksum (truncated, empty or "
                      "replaced)")
    return meta, ""


def _note(msg: str) -> None:
    print(f"bxopt: {msg}", file=sys.stderr)


class CModel:
    """One mode's compiled engine (see the module docstring). Pickles by its spec: a worker
    process loads the same cached library (or builds it)."""

    def __init__(self, spec: ModelSpec, path: Path, meta: dict) -> None:
        self.spec = spec
        self.path = path
        self.meta = meta
        self._key = (spec, str(path))        # identity: the mode table's cache looks models up per phase
        self._hash = hash(self._key)
        self.names = tuple(meta["names"])
        self.channel_names = tuple(meta["channel_names"])
        self.nxr, self.nind, self.nch = meta["nxr"], meta["nind"], meta["nch"]
        self.nq, self.nc, self.nz = meta["nq"], meta["nc"], meta["nz"]
        self.events = tuple(tuple(e) for e in meta["events"])
        self.normal_index, self.moment_index = meta["normal_index"], meta["moment_index"]
        self.idx = tuple(meta["idx"])
        sizes = [self.nq * self.nq, self.nc * self.nq, self.nc, self.nc, 1, 1, 1, 1]
        self._mech_size = sum(sizes)
        self._mech_off = [8 * sum(sizes[:k]) for k in range(8)]     # byte offsets of the outputs
        self._lib = lib = ctypes.CDLL(str(path))
        lib.bx_identity.restype = ctypes.c_char_p
        self.identity = lib.bx_identity().decode()
        lib.bx_run.restype = ctypes.c_int
        lib.bx_run.argtypes = [_D, _D, ctypes.c_double, ctypes.c_double, ctypes.c_int, _D, _D, _I, _D, _D,
                               ctypes.c_double, ctypes.c_double, ctypes.c_long, ctypes.c_double, ctypes.c_double,
                               ctypes.c_double, _D, _D, _I, _L, _D]
        lib.bx_chan.argtypes = [ctypes.c_int, _D, _D, _D, _D]
        lib.bx_full.argtypes = [_D, _D, _D, _D]
        lib.bx_ind.argtypes = [_D, _D, _D, _D]
        lib.bx_mech.argtypes = [_D] * 10
        lib.bx_init.argtypes = [_D] * 4
        lib.bx_touchdown.restype = ctypes.c_int
        lib.bx_touchdown.argtypes = [_D, _D, _D, ctypes.c_double, ctypes.c_int, _D, _D, _D, _D, _I]
        lib.bx_project.restype = ctypes.c_int
        lib.bx_project.argtypes = [_D, _D, _D, ctypes.c_double, ctypes.c_int, _D, _I]
        lib.bx_impact.restype = ctypes.c_int
        lib.bx_impact.argtypes = [_D] * 5

    def __eq__(self, other) -> bool:
        return isinstance(other, CModel) and self._key == other._key

    def __hash__(self) -> int:
        return self._hash

    def __reduce__(self):
        # the library travels with the object: a worker without it (another machine, an
        # empty cache) writes it to its cache under the same name instead of compiling
        return (_shipped, (self.spec, self.path.name, self.path.read_bytes(),
                           self.path.with_suffix(".json").read_text()))

    @property
    def nx(self) -> int:
        return 2 * self.nq

    def _fn(self, name: str) -> int:
        """Address of one of the library's C functions (for the compiled phase loop)."""
        return ctypes.cast(getattr(self._lib, name), ctypes.c_void_p).value

    def index(self, name: str) -> int:
        """Position of parameter ``name`` in p."""
        return self.names.index(name)

    # ---- the DAE model's functions (impact maps, initial states)
    def mech(self, x, p, s) -> tuple:
        """(M, G, C, Ct, T, V, gap) of the DAE model at the full state x (as ``Model.mech``)."""
        nq, nc = self.nq, self.nc
        buf = np.empty(self._mech_size)
        buf[-1] = s
        a = _p(buf)
        o = self._mech_off
        self._lib.bx_mech(_p(_arr(x)), _p(_arr(p)), a + o[7], a, a + o[1], a + o[2], a + o[3], a + o[4], a + o[5],
                          a + o[6])
        i1, i2 = nq * nq, nq * nq + nc * nq
        return (buf[:i1].reshape(nq, nq).T, buf[i1:i2].reshape(nq, nc).T, buf[i2:i2 + nc, None],
                buf[i2 + nc:i2 + 2 * nc, None], buf[-4], buf[-3], buf[-2])

    def touchdown(self, x, p, s: float, tol: float = PROJECTION_TOL, maxit: int = PROJECTION_MAXIT):
        """The flattening projection and plastic impact onto this mode's constraints at the
        full state x (``bxopt.hybrid.transitions.touchdown``, in C). Returns (x flattened, x after
        the impact, impulses Lam, (T, V) before, (T, V) after); TransitionError if the
        flattening does not converge or a KKT matrix is singular."""
        x, p = _arr(x), _arr(p)
        xf, xp, lam, tv = np.empty(self.nx), np.empty(self.nx), np.empty(self.nc), np.empty(4)
        it = ctypes.c_int(0)
        sv = np.array([float(s)])
        rc = self._lib.bx_touchdown(_p(x), _p(p), _p(sv), tol, maxit, _p(xf), _p(xp), _p(lam), _p(tv),
                                    ctypes.addressof(it))
        _transition_rc(rc, maxit)
        return xf, xp, lam, (tv[0], tv[1]), (tv[2], tv[3])

    def project(self, x, p, s: float, tol: float = PROJECTION_TOL, maxit: int = PROJECTION_MAXIT) -> np.ndarray:
        """``bxopt.hybrid.transitions.flatten`` in C: x with its configuration flattened."""
        x, p = _arr(x), _arr(p)
        xf = np.empty(self.nx)
        it = ctypes.c_int(0)
        sv = np.array([float(s)])
        _transition_rc(self._lib.bx_project(_p(x), _p(p), _p(sv), tol, maxit, _p(xf), ctypes.addressof(it)), maxit)
        return xf

    def impact(self, x, p, s: float) -> tuple[np.ndarray, np.ndarray]:
        """``bxopt.hybrid.transitions.impact`` in C: (x after the plastic impact, impulses)."""
        x, p = _arr(x), _arr(p)
        xp, lam = np.empty(self.nx), np.empty(self.nc)
        sv = np.array([float(s)])
        _transition_rc(self._lib.bx_impact(_p(x), _p(p), _p(sv), _p(xp), _p(lam)), 0)
        return xp, lam

    def init(self, phi, dphi, p) -> np.ndarray:
        """The DAE state at s = 0 from joint angles and rates (as ``Model.init``)."""
        phi, dphi, p = _arr(phi), _arr(dphi), _arr(p)
        x0 = np.empty(self.nx)
        self._lib.bx_init(_p(phi), _p(dphi), _p(p), _p(x0))
        return x0

    # ---- the reduced ODE
    def from_full(self, x, W=None) -> np.ndarray:
        """xr = [phi, dphi, W] of a DAE state x = [q, v]."""
        x = np.asarray(x, dtype=float).ravel()
        nq = x.size // 2
        idx = list(self.idx)
        w = np.zeros(2) if W is None else np.asarray(W, dtype=float).ravel()
        return np.concatenate([x[idx], x[nq:][idx], w])

    def full(self, xr, p, s) -> np.ndarray:
        """The DAE model's state x = [q, v] at the reduced state xr (on its manifold)."""
        xr, p = _arr(xr), _arr(p)
        x = np.empty(self.nx)
        self._lib.bx_full(_p(xr), _p(p), _p(np.array([float(s)])), _p(x))
        return x

    def indicators(self, xr, p, s) -> np.ndarray:
        """The mode's event indicators at xr."""
        xr, p = _arr(xr), _arr(p)
        e = np.empty(max(self.nind, 1))
        self._lib.bx_ind(_p(xr), _p(p), _p(np.array([float(s)])), _p(e))
        return e[:self.nind]

    def chan(self, Xr: np.ndarray, p, S: np.ndarray) -> np.ndarray:
        """Channels (n, nch) at the reduced states Xr (n, nxr) and times S (n,)."""
        Xr = np.ascontiguousarray(Xr, dtype=float)
        S = np.ascontiguousarray(S, dtype=float)
        n = Xr.shape[0]
        Y = np.empty((n, self.nch))
        self._lib.bx_chan(n, _p(Xr), _p(_arr(p)), _p(S), _p(Y))
        return Y

    def run(self, xr0, p, s0: float, s1: float, s_out: np.ndarray, active_from: np.ndarray, rtol: float,
            atol: float, max_steps: int, h_max: float, h_init: float = 0.0, s_tol: float = 1e-12,
            open_gap: np.ndarray | None = None) -> dict:
        """Integrate from s0 to s1 or the first event (see ``dopri5.c``; ``open_gap``: per
        indicator, 0 armed or the value it must reach before it counts, default all armed).
        Returns rc (0 end, 1 event, < 0 failure), the states at the s_out points reached
        (n, nxr), the event's s, state and indicator index, the statistics and the
        proposed next step."""
        xr0, p = _arr(xr0), _arr(p)
        s_out = np.ascontiguousarray(s_out, dtype=float)
        n = s_out.size
        X = np.empty((n, self.nxr))
        nw = ctypes.c_int(0)
        iev = ctypes.c_int(-1)
        sev = ctypes.c_double(0.0)
        hn = ctypes.c_double(0.0)
        xev = np.empty(self.nxr)
        st = (ctypes.c_long * 4)()
        fr = np.ascontiguousarray(active_from, dtype=float)
        if fr.size == 0:
            fr = np.zeros(1)
        og = np.zeros(fr.size) if open_gap is None else np.ascontiguousarray(open_gap, dtype=float)
        rc = self._lib.bx_run(_p(xr0), _p(p), s0, s1, n, _p(s_out), _p(X), ctypes.addressof(nw), _p(fr), _p(og),
                              rtol, atol, int(max_steps), h_init, h_max, s_tol, ctypes.addressof(sev), _p(xev),
                              ctypes.addressof(iev), ctypes.addressof(st), ctypes.addressof(hn))
        return {"rc": rc, "message": compiled_reason(rc), "x": X[:nw.value], "s_event": sev.value,
                "x_event": xev, "i_event": iev.value, "h_next": hn.value,
                "stats": {"nsteps": st[0], "nreject": st[1], "nfevals": st[2], "nind": st[3]}}


def _transition_rc(rc: int, maxit: int) -> None:
    if rc == -1:
        raise TransitionError(f"the flattening projection did not converge in {maxit} Newton iterations")
    if rc != 0:
        raise TransitionError("the impact's KKT matrix is singular")


def _arr(a) -> np.ndarray:
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous:
        return a if a.ndim == 1 else a.reshape(-1)
    return np.ascontiguousarray(np.asarray(a, dtype=float).ravel())


def _p(a: np.ndarray) -> int:
    """The address of a contiguous array's data: a writable one's through the buffer
    protocol (a third of ``a.ctypes.data``'s cost), a read-only one (the cached parameter
    vectors and grids) remembered with the array itself, which keeps its address."""
    hit = _RO_ADDRESS.get(id(a))
    if hit is not None and hit[0] is a:
        return hit[1]
    try:
        return ctypes.addressof(ctypes.c_char.from_buffer(a))
    except (TypeError, ValueError):         # read-only (or empty)
        pass
    addr = a.ctypes.data
    if not a.flags.writeable:
        _remember(a, addr)
    return addr


def _remember(a: np.ndarray, addr: int) -> None:
    if len(_RO_ADDRESS) >= 1024:
        _RO_ADDRESS.clear()
    _RO_ADDRESS[id(a)] = (a, addr)


#: id -> (read-only array, its data's address); the array is kept, so its id stays its own.
_RO_ADDRESS: dict[int, tuple[np.ndarray, int]] = {}


def _read_only(a: np.ndarray) -> np.ndarray:
    """``a`` (contiguous, writable) made read-only, its address remembered on the way
    (taken while it is writable: ``_p``'s cheap path, not the failing one)."""
    addr = ctypes.addressof(ctypes.c_char.from_buffer(a)) if a.size else a.ctypes.data
    a.flags.writeable = False
    _remember(a, addr)
    return a


def _path(spec: ModelSpec) -> Path:
    return cache_dir() / f"bx-{spec_key(spec)}.so"


def _cached(spec: ModelSpec) -> bool:
    """Whether the spec's cache entry is valid (``check_entry``); a damaged one is reported
    in one line (it is then rebuilt)."""
    path = _path(spec)
    meta, why = check_entry(path, spec, spec_key(spec))
    if meta is None and why != "missing":
        _note(f"the compiled engine's cache entry {path} {why}; rebuilding it")
    return meta is not None


def prepare(specs) -> None:
    """Build (in parallel) the libraries of every spec in ``specs`` not cached yet (those
    this process has loaded count as cached: no file system check)."""
    here = str(cache_dir())
    loaded = {sp for sp, d in _LOADED if d == here}
    missing = list(dict.fromkeys(sp for sp in specs if sp not in loaded and not _cached(sp)))
    if missing:
        _build_all(missing)
        util()                       # the small utilities (the head recurrence) too


#: (spec, cache directory) of the libraries this process has loaded.
_LOADED: set = set()


def _shipped(spec: ModelSpec, name: str, lib: bytes, meta: str) -> CModel:
    """Unpickle a CModel: its library from the local cache, else from the shipped bytes
    (written to the cache under the sender's name: the sender's sources built it)."""
    path = cache_dir() / name
    if check_entry(path)[0] is None:
        _install(path, lib, meta)
    return compiled(spec) if name == _path(spec).name else _loaded(spec, path)


@lru_cache(maxsize=64)
def _loaded(spec: ModelSpec, path: Path) -> CModel:
    meta, why = check_entry(path)
    if meta is None:
        raise EngineUnavailable(f"the shipped engine library {path} {why}")
    return CModel(spec, path, meta)


@lru_cache(maxsize=64)
def compiled(spec: ModelSpec) -> CModel:
    """The compiled engine of one mode (built and cached on disk on first use; a damaged
    or foreign cache entry is rebuilt, see ``check_entry``)."""
    path, key = _path(spec), spec_key(spec)
    for _ in (0, 1):
        if not _cached(spec):
            _build_all([spec])
        meta, why = check_entry(path, spec, key)
        if meta is None:
            raise EngineUnavailable(f"the engine library {path} {why} right after it was built")
        cm = CModel(spec, path, meta)
        if cm.identity == key:
            break
        _note(f"the compiled engine's library {path} identifies itself as {cm.identity[:24]!r}, not {key!r}; "
              "rebuilding it")
        path.unlink()
    else:
        raise EngineUnavailable(f"the engine library {path} does not identify itself as {key!r} after a rebuild")
    _LOADED.add((spec, str(cache_dir())))
    return cm


class _PhaseJob(ctypes.Structure):
    """``bx_phase_job`` of csrc/hybrid.c, field for field: a phase's inputs, its output
    buffers with their sizes, and its results (counts, mode_end, s_fail)."""

    _fields_ = ([(n, _D) for n in ("modes", "x0", "s_grid")]
                + [(n, ctypes.c_double) for n in ("s_tol", "rtol", "atol", "T", "min_dwell", "rearm_gap", "proj_tol")]
                + [("max_steps", ctypes.c_long)]
                + [(n, ctypes.c_int) for n in ("mode0", "n_grid", "max_contacts", "proj_maxit", "max_rows", "max_seg",
                                               "max_ev", "ystride")]
                + [(n, _D) for n in ("work", "S", "Y", "seg_start", "seg_mode", "seg_loss", "seg_stats", "ev_kind",
                                     "ev_from", "ev_to", "ev_s", "ev_data", "x_end")]
                + [("counts", ctypes.c_int * 3), ("mode_end", ctypes.c_int), ("s_fail", ctypes.c_double)])


class _Util:
    """The compiled utilities of ``csrc/util.c`` (loaded through ctypes)."""

    def __init__(self, path: Path) -> None:
        self._lib = lib = ctypes.CDLL(str(path))
        lib.bx_linrec2.restype = None
        lib.bx_linrec2.argtypes = [ctypes.c_int] + [_D] * 6 + [ctypes.c_double, ctypes.c_double, _D, _D]
        lib.bx_phase.restype = ctypes.c_int
        lib.bx_phase.argtypes = [ctypes.POINTER(_PhaseJob)]

    def linrec2(self, a11, a12, a21, a22, u0, u1, g0: float, v0: float) -> tuple[np.ndarray, np.ndarray]:
        """x_{i+1} = A_i x_i + u_i for the 2-state x = (g, v); returns g, v at i = 0..n."""
        arrs = [_arr(a) for a in (a11, a12, a21, a22, u0, u1)]
        n = arrs[0].size
        g, v = np.empty(n + 1), np.empty(n + 1)
        self._lib.bx_linrec2(n, *[_p(a) for a in arrs], float(g0), float(v0), _p(g), _p(v))
        return g, v


@lru_cache(maxsize=1)
def util() -> _Util | None:
    """The compiled utilities and the phase loop (``csrc/util.c``, ``csrc/hybrid.c``;
    built once into the cache), or None without a C compiler (callers then use their
    Python loops)."""
    key = f"util-{_source_digest()[:24]}"
    path = cache_dir() / f"bx-{key}.so"
    meta, why = check_entry(path)
    if meta is not None and meta.get("key") != key:
        meta, why = None, "holds another library"
    if meta is None:
        if why != "missing":
            _note(f"the compiled engine's cache entry {path} {why}; rebuilding it")
        cc = compiler()
        if cc is None:
            UTIL_FAILURE[:] = ["no C compiler (cc or gcc on PATH, or $CC)"]
            return None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            UTIL_FAILURE[:] = [f"cannot write the cache {path.parent}: {e.strerror}"]
            return None
        tmp = path.with_suffix(f".{os.getpid()}.tmp.so")
        csrc = Path(__file__).parent / "csrc"
        cmd = [cc, *HOT_FLAGS, *_SIZE_FLAGS, "-fPIC", "-shared", "-o", str(tmp), str(csrc / "util.c"),
               str(csrc / "hybrid.c"), "-lm"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            UTIL_FAILURE[:] = [_compile_failure(cmd[:-1], r.returncode, r.stderr)]
            return None
        tmp_meta = path.with_suffix(f".{os.getpid()}.tmp.json")
        tmp_meta.write_text(_sidecar({"key": key}, tmp.read_bytes()))
        os.replace(tmp_meta, path.with_suffix(".json"))
        os.replace(tmp, path)
    return _Util(path)


#: Why ``util()`` could not build its library (empty if it could).
UTIL_FAILURE: list[str] = []


class _Mode(ctypes.Structure):
    _fields_ = [("run", ctypes.c_void_p), ("chan", ctypes.c_void_p), ("full", ctypes.c_void_p),
                ("touchdown", ctypes.c_void_p), ("p", ctypes.c_void_p),
                ("nxr", ctypes.c_int), ("nch", ctypes.c_int), ("nq", ctypes.c_int), ("nc", ctypes.c_int),
                ("nind", ctypes.c_int), ("nidx", ctypes.c_int), ("i_gap", ctypes.c_int),
                ("idx", ctypes.c_int * _MAXIDX), ("ev_kind", ctypes.c_int * _MAXI), ("ev_target", ctypes.c_int * _MAXI),
                ("ind", ctypes.c_void_p)]





def check_sizes(models) -> None:
    """InputError if a mode's sizes exceed the compiled phase loop's buffers (``_MAXX`` ...)."""
    for cm in models:
        for what, n, lim in (("full state 2 nq", cm.nx, _MAXX), ("reduced state", cm.nxr, _MAXX),
                             ("constraints", cm.nc, _MAXC), ("event indicators", cm.nind, _MAXI),
                             ("reduced coordinates", len(cm.idx), _MAXIDX)):
            if n > lim:
                raise InputError("solver.formulation", f"the {cm.spec.plane} {cm.spec.mode} model has {n} {what}, "
                                                       f"more than the compiled engine's {lim}; use \"dae\"")


@lru_cache(maxsize=64)
def _mode_table(models: tuple) -> ctypes.Array:
    """The C table of a phase's modes (function addresses, sizes, events), built once per
    tuple of models (keyed by value: spec and library; the cache keeps the models' libraries
    loaded while their addresses are in use)."""
    check_sizes(models)
    arr = (_Mode * len(models))()
    names = [m.spec.mode for m in models]
    for md, cm in zip(arr, models):
        md.run, md.chan = cm._fn("bx_run"), cm._fn("bx_chan")
        md.full, md.touchdown, md.ind = cm._fn("bx_full"), cm._fn("bx_touchdown"), cm._fn("bx_ind")
        md.nxr, md.nch, md.nq, md.nc, md.nind, md.nidx = cm.nxr, cm.nch, cm.nq, cm.nc, cm.nind, len(cm.idx)
        md.i_gap = cm.channel_names.index("gap")
        for i, q in enumerate(cm.idx):
            md.idx[i] = q
        for i, (kind, target) in enumerate(cm.events):
            md.ev_kind[i] = 0 if kind == "touchdown" else 1
            md.ev_target[i] = names.index(target) if target in names else -1
    return arr


def run_phase(models: list[CModel], ps: list[np.ndarray], mode0: int, x0, T: float, s_grid: np.ndarray, rtol: float,
              atol: float, max_steps: int, s_tol: float, max_contacts: int, min_dwell: float, rearm_gap: float,
              proj_tol: float, proj_maxit: int) -> dict:
    """One phase of a hybrid run on the compiled phase loop (``csrc/hybrid.c``): the modes'
    integrators, channels and touch-down maps called from C, no Python per segment.
    ``models`` are the phase's modes in ``phase_modes`` order, ``ps`` their parameter
    vectors (t_off = 0, T = the phase's duration), s_grid the normalized output grid;
    ``rearm_gap`` (m): after a release, the gap the touch-down back must see first.
    Returns the samples (S; Y, channels x samples, the first rows of M, which has two
    more for ``simulate``'s join of the phase), the segments (starts in the samples,
    modes, energy losses; statistics flat, 4 a segment), the events and the end state (the
    small tables as lists)."""
    lib = util()
    if lib is None:
        raise EngineUnavailable(f"the compiled phase loop cannot be built: {UTIL_FAILURE[0] if UTIL_FAILURE else '?'}")
    arr = _mode_table(tuple(models))
    keep = [_arr(p) for p in ps]
    for md, pa in zip(arr, keep):
        md.p = _p(pa)
    s_grid = _arr(s_grid)
    x0 = _arr(x0)
    b = _buffers(arr, models[0].nch, s_grid.size, int(max_contacts))
    job = b.job
    job.x0, job.s_grid, job.s_tol, job.rtol, job.atol, job.T = _p(x0), _p(s_grid), s_tol, rtol, atol, T
    job.min_dwell, job.rearm_gap, job.proj_tol, job.max_steps, job.mode0 = (min_dwell, rearm_gap, proj_tol,
                                                                             int(max_steps), mode0)
    job.proj_maxit = int(proj_maxit)
    rc = lib._lib.bx_phase(b.job_ref)
    nr, ns, ne = job.counts[0], job.counts[1], job.counts[2]
    m_end = models[job.mode_end]
    ev_kind, ev_to = b.ev_kind[:ne].tolist(), b.ev_to[:ne].tolist()
    ev_data = b.ev_data
    M = np.empty((models[0].nch + 2, nr))          # the channels, and two rows for the phase's join
    M[:-2] = b.Y[:nr].T
    return {"rc": rc, "message": compiled_reason(rc), "S": b.S[:nr].copy(), "M": M, "Y": M[:-2],
            "seg_start": b.seg_start[:ns + 1].tolist(), "seg_mode": b.seg_mode[:ns].tolist(),
            "seg_loss": b.seg_loss[:ns].tolist(), "seg_stats": b.seg_stats[:4 * ns].tolist(),
            "ev_kind": ev_kind, "ev_from": b.ev_from[:ne].tolist(), "ev_to": ev_to, "ev_s": b.ev_s[:ne].tolist(),
            "ev_records": [_event_record(models[to], ev_data[k]) if kind == 0 else None
                           for k, (kind, to) in enumerate(zip(ev_kind, ev_to))],
            "x_end": b.x_end[:m_end.nx].copy(), "mode_end": job.mode_end, "s_fail": job.s_fail}


class _PhaseBuffers:
    """A phase loop's output buffers and its job with their addresses set (one set per
    thread, mode table, channel count, grid size and contact limit: a sweep's cases reuse
    them; ``run_phase`` copies what it returns out of them)."""

    def __init__(self, arr: ctypes.Array, nch: int, n_grid: int, max_contacts: int) -> None:
        max_seg = max_ev = 2 * max_contacts + 4
        max_rows = n_grid + 2 * max_seg + 2
        self.arr = arr                                  # kept alive with the addresses below
        self.work = np.empty(max_rows * _MAXX)
        self.S, self.Y = np.empty(max_rows), np.empty((max_rows, nch))
        self.seg_start = np.empty(max_seg + 1, dtype=np.intc)
        self.seg_mode = np.empty(max_seg, dtype=np.intc)
        self.seg_loss = np.empty(max_seg)
        self.seg_stats = np.empty(4 * max_seg, dtype=np.int_)
        self.ev_kind, self.ev_from, self.ev_to = (np.empty(max_ev, dtype=np.intc) for _ in range(3))
        self.ev_s, self.ev_data = np.empty(max_ev), np.empty((max_ev, _EVD))
        self.x_end = np.empty(_MAXX)
        self.job = _PhaseJob(modes=ctypes.addressof(arr), n_grid=n_grid, max_contacts=max_contacts, max_rows=max_rows,
                             max_seg=max_seg, max_ev=max_ev, ystride=nch,
                             **{n: _p(getattr(self, n)) for n in
                                ("work", "S", "Y", "seg_start", "seg_mode", "seg_loss", "seg_stats", "ev_kind",
                                 "ev_from", "ev_to", "ev_s", "ev_data", "x_end")})
        self.job_ref = ctypes.byref(self.job)


_BUFFERS = threading.local()


def _buffers(arr: ctypes.Array, nch: int, n_grid: int, max_contacts: int) -> _PhaseBuffers:
    cache = getattr(_BUFFERS, "cache", None)
    if cache is None:
        cache = _BUFFERS.cache = {}
    key = (id(arr), nch, n_grid, max_contacts)
    b = cache.get(key)
    if b is None or b.arr is not arr:
        if len(cache) >= 32:
            cache.clear()
        b = cache[key] = _PhaseBuffers(arr, nch, n_grid, max_contacts)
    return b


def _event_record(new: CModel, d: np.ndarray) -> dict:
    """A touch-down's data in csrc/hybrid.c's layout [gap, x_ev, x_flat, x_after, Lam,
    T-, V-, T+, V+] (full DAE states of the new mode)."""
    nx, mx = new.nx, _MAXX
    tv = d[1 + 3 * mx + _MAXC:1 + 3 * mx + _MAXC + 4]
    return {"gap": float(d[0]), "x_ev": d[1:1 + nx].copy(), "x_flat": d[1 + mx:1 + mx + nx].copy(),
            "x_after": d[1 + 2 * mx:1 + 2 * mx + nx].copy(), "lam": d[1 + 3 * mx:1 + 3 * mx + new.nc].copy(),
            "pre": (float(tv[0]), float(tv[1])), "post": (float(tv[2]), float(tv[3]))}


# --------------------------------------------------------------------------- the backend


@lru_cache(maxsize=256)
def phase_setup(scenario: Scenario, phase: Phase, theta0: float, T_end: float, yaw: float, slope, plan):
    """The compiled models of a phase's modes, their parameter vectors and the output
    grid (cached: a batch or an optimizer repeats them; the arrays are read-only)."""
    cms = [compiled_model(model_spec(scenario, phase, m)) for m in phase_modes(phase)]
    packed: dict = {}
    for cm in cms:              # the modes of a plane share their parameter names
        if cm.names not in packed:
            packed[cm.names] = _read_only(pack_params(cm, scenario, phase, theta0, T_end, yaw=yaw, slope=slope,
                                                      plan=plan))
    return cms, [packed[cm.names] for cm in cms], _grid(T_end, scenario.solver.output_dt)


@lru_cache(maxsize=256)
def _grid(T: float, dt: float) -> np.ndarray:
    """``output_grid``, read-only and cached (a sweep's phases repeat their durations)."""
    return _read_only(output_grid(T, dt))


def run_phase_compiled(scenario: Scenario, phase: Phase, theta0: float, T_end: float, x0: np.ndarray, mode: str,
                        events: list, t_global0: float, yaw: float = 0.0, slope: float | None = None,
                        plan: tuple[float, float] | None = None) -> tuple[list[Segment], str]:
    """A phase on the compiled engine (``solver.formulation = "compiled"``).

    One parameter vector per mode covers the whole phase (t_off = 0, T = the phase's
    duration). The whole loop over segments runs in C (``bxopt/backends/csrc/hybrid.c``): each
    segment is one call of the mode's compiled integrator from the segment's start to the
    phase's end, which returns at the first event located on its dense output (the same
    indicators, dwell and Zeno rules as the DAE path), then its channels and the event's
    transition (flattening and plastic impact on the DAE model's mech, compiled). Python
    only unpacks the samples and writes the event records."""
    sol = scenario.solver
    modes = phase_modes(phase)
    cms, ps, grid = phase_setup(scenario, phase, theta0, T_end, yaw, slope, plan)
    try:
        r = run_phase(cms, ps, modes.index(mode), x0, T_end, grid, sol.reltol, sol.abstol,
                      sol.max_steps, EVENT_T_TOL / T_end, phase.contact.max_contacts, phase.contact.min_dwell,
                      REARM_GAP, PROJECTION_TOL, PROJECTION_MAXIT)
    except EngineUnavailable as e:
        raise InputError("solver.formulation", str(e)) from None
    names = cms[0].channel_names
    S, Y = r["S"], r["Y"]
    segs: list[Segment] = []
    ns = len(r["seg_mode"])
    st, starts, seg_mode, seg_loss = r["seg_stats"], r["seg_start"], r["seg_mode"], r["seg_loss"]
    for k in range(ns):
        a, b = starts[k], starts[k + 1]
        Yk = Y[:, a:b]                                          # channels x samples (rows contiguous)
        stats = {"nsteps": st[4 * k], "netfails": st[4 * k + 1], "nfevals": st[4 * k + 2], "nind": st[4 * k + 3],
                 "formulation": "compiled"}
        if k == ns - 1 and r["rc"] < 0:
            stats["error"] = r["message"]
        segs.append(Segment(modes[seg_mode[k]], T_end * S[a:b], Rows(names, Yk), r["x_end"], stats, seg_loss[k], Yk,
                            (r["M"], a, b)))
    for kind, to, s_ev, rec in zip(r["ev_kind"], r["ev_to"], r["ev_s"], r["ev_records"]):
        tg = t_global0 + T_end * s_ev
        if kind == 2:
            events.append(zeno_record(phase, tg, phase.contact.max_contacts))
        elif kind == 1:
            events.append(release_record(phase, modes[to], tg))
        else:
            events.append(touchdown_record(cms[to], rec["x_ev"], rec["x_flat"], rec["x_after"], rec["lam"],
                                            rec["pre"], rec["post"], phase, modes[to], tg, rec["gap"]))
    if r["rc"] < 0:
        t_fail = t_global0 + T_end * r["s_fail"]
        raise PhaseFailure(segs, t_fail, t_fail, "compiled Dormand-Prince: " + r["message"],
                            modes[r["seg_mode"][-1]],
                            Status.EVENT_LIMIT if r["rc"] == COMPILED_EVENT_LIMIT else Status.SOLVER_FAILURE)
    return segs, modes[r["mode_end"]]


def compiled_specs(scenario: Scenario) -> list[ModelSpec]:
    """The specs whose compiled engines a scenario uses (every mode of every phase with
    rigid or no contact)."""
    return list(dict.fromkeys(model_spec(scenario, ph, m) for ph in scenario.phases
                              if ph.contact.model != "compliant" for m in phase_modes(ph)))


def prepare_compiled(scenario: Scenario) -> None:
    """Build the scenario's missing engine libraries up front, in parallel (once per
    scenario structure and cache directory in a process)."""
    specs = _specs_of(scenario)
    key = (specs, cache_dir())
    if key in _PREPARED:
        return
    try:
        prepare(specs)
    except EngineUnavailable as e:
        raise InputError("solver.formulation", str(e)) from None
    _PREPARED.add(key)


#: (specs, cache directory) already prepared in this process.
_PREPARED: set = set()


@lru_cache(maxsize=256)
def _specs_of(scenario: Scenario) -> tuple[ModelSpec, ...]:
    return tuple(compiled_specs(scenario))


def compiled_model(spec: ModelSpec):
    """The compiled engine of a spec; no compiler is an input error of the formulation."""
    try:
        return compiled(spec)
    except EngineUnavailable as e:
        raise InputError("solver.formulation", str(e)) from None


@dataclass(frozen=True)
class CompiledBackend:
    """The compiled engine (rigid or no contact; a compliant phase runs on the DAE)."""

    name: str = "compiled"

    def supports(self, phase) -> bool:
        return phase.contact.model != "compliant"

    def prepare(self, scenario, phases) -> None:
        prepare_compiled(scenario)

    def model_and_params(self, scenario, phase, mode: str, theta0: float, T: float, yaw: float, slope: float,
                         plan) -> tuple:
        """The phase's compiled model in a mode and its p (from the phase's cached set-up,
        which the phase's run uses too)."""
        cms, ps, _ = phase_setup(scenario, phase, theta0, T, yaw, slope, plan)
        k = phase_modes(phase).index(mode)
        return cms[k], ps[k].copy()

    def run_phase(self, scenario, phase, theta0: float, T_end: float, x0: np.ndarray, mode: str, events: list,
                  t_global0: float, yaw: float = 0.0, slope: float | None = None,
                  plan: tuple[float, float] | None = None) -> tuple[list[Segment], str]:
        return run_phase_compiled(scenario, phase, theta0, T_end, x0, mode, events, t_global0, yaw, slope, plan)
