"""Safety: the compiled engine's fixed buffers guarded, caches keyed by value, the installed
package free of scipy and test code, and its import graph."""

from __future__ import annotations

import ast
import subprocess
import sys
from types import SimpleNamespace

import pytest
from problems import ROOT

from bxopt import engine
from bxopt.dynamics import ModelSpec
from bxopt.errors import InputError

PKG = ROOT / "bxopt"


def _fake(**kw):
    base = dict(spec=ModelSpec(), nx=18, nxr=10, nc=7, nind=2, idx=(4, 5, 6, 8))
    base.update(kw)
    return SimpleNamespace(**base)


@pytest.mark.parametrize("kw", [dict(nx=34), dict(nxr=33), dict(nc=17), dict(nind=5), dict(idx=tuple(range(9)))])
def test_model_past_the_compiled_buffers_is_an_input_error(kw):
    engine.check_sizes([_fake()])                          # the real sizes fit
    with pytest.raises(InputError) as e:
        engine.check_sizes([_fake(**kw)])
    assert e.value.field == "solver.formulation" and "\n" not in str(e.value)


@pytest.mark.skipif(engine.compiler() is None, reason="no C compiler")
def test_mode_table_cache_is_keyed_by_value():
    cm = engine.compiled(ModelSpec(mode="slide"))
    twin = engine.CModel(cm.spec, cm.path, cm.meta)        # another object for the same library
    assert twin == cm and hash(twin) == hash(cm)
    assert engine._mode_table((cm,)) is engine._mode_table((twin,))
    assert engine._mode_table.cache_info().maxsize is not None


def test_package_imports_without_scipy_or_test_code():
    """Every module of bxopt imports with scipy made unimportable; no peer or test module
    ships in the package."""
    code = ("import sys, pkgutil, importlib; sys.modules['scipy'] = None\n"
            "import bxopt\n"
            "for m in pkgutil.iter_modules(bxopt.__path__):\n"
            "    if m.name != '__main__':\n"
            "        importlib.import_module('bxopt.' + m.name)\n"
            "print('ok')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    assert not (PKG / "reference.py").exists()
    for p in PKG.glob("*.py"):
        assert "import scipy" not in p.read_text() and "from scipy" not in p.read_text(), p


def _import_graph() -> dict[str, set[str]]:
    mods = {p.stem for p in PKG.glob("*.py")}
    g = {}
    for p in PKG.glob("*.py"):
        deps = set()
        for n in ast.walk(ast.parse(p.read_text())):
            if isinstance(n, ast.ImportFrom) and n.level == 1:
                deps |= {n.module.split(".")[0]} if n.module else {a.name for a in n.names}
        g[p.stem] = deps & mods
    return g


def _cycles(g: dict[str, set[str]]) -> list[set[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(comp)

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_import_cycles():
    """Module-level and function-level imports inside bxopt: the one cycle left is
    params -> head (Scenario's default neck) -> damping -> params (the input checks),
    which moving the checks out of params would break; every other cycle is gone."""
    assert _cycles(_import_graph()) == [{"params", "head", "damping"}]
    g = _import_graph()
    assert "dynamics" not in g["lagrange"] and "dynamics" not in g["plan"]
