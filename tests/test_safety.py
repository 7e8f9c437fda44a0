"""Safety: the compiled engine's fixed buffers guarded, caches keyed by value, the installed
package free of scipy and test code (its import graph: test_architecture.py)."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import pytest
from problems import ROOT

from bxopt.backends import compiled as engine
from bxopt.errors import InputError
from bxopt.model.side import ModelSpec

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
            "for m in pkgutil.walk_packages(bxopt.__path__, 'bxopt.'):\n"
            "    if m.name != 'bxopt.__main__':\n"
            "        importlib.import_module(m.name)\n"
            "print('ok')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
    assert not (PKG / "reference.py").exists()
    for p in PKG.rglob("*.py"):
        assert "import scipy" not in p.read_text() and "from scipy" not in p.read_text(), p


