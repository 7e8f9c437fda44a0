"""The package's shape (issue 10): no import cycle, no private name imported across
modules, the model below the layers that use it (scipy and test code: test_safety.py).

Every ``import`` of a bxopt module counts, function-level ones included (a lazy import
hides a cycle, it does not remove it); imports under ``if TYPE_CHECKING:`` are type
annotations only and do not count."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "bxopt"


def _modules() -> dict[str, Path]:
    mods = {}
    for f in PKG.rglob("*.py"):
        parts = f.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        mods[name] = f
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]):
    """(imported bxopt module, imported names) of every import statement of a module."""
    tree = ast.parse(path.read_text())
    skip = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test):
            skip |= {id(x) for b in n.body for x in ast.walk(b)}
    pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    for n in ast.walk(tree):
        if id(n) in skip:
            continue
        if isinstance(n, ast.ImportFrom):
            if n.level:
                base = pkg[:len(pkg) - n.level + 1]
                mod = ".".join(base + ([n.module] if n.module else []))
            else:
                mod = n.module or ""
            if not mod.startswith("bxopt"):
                continue
            for a in n.names:
                full = f"{mod}.{a.name}"
                yield (full if full in mods else mod), a.name, full in mods
        elif isinstance(n, ast.Import):
            for a in n.names:
                if a.name in mods:
                    yield a.name, None, True


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: {t for t, _, _ in _imports(m, f, mods) if t in mods and t != m} for m, f in mods.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state:
                found = visit(t)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_no_import_cycle():
    cyc = _cycle(_graph())
    assert cyc is None, "import cycle: " + " -> ".join(cyc)


def test_cycle_finder_finds_a_cycle():
    """The check itself can fail: a planted cycle is found."""
    g = _graph()
    g["bxopt.params"] = g["bxopt.params"] | {"bxopt.simulate"}
    assert _cycle(g) is not None


def test_no_private_name_imported_across_modules():
    mods = _modules()
    bad = [f"{m} imports {n} from {t}" for m, f in mods.items() for t, n, is_mod in _imports(m, f, mods)
           if n and n.startswith("_") and not n.startswith("__") and not is_mod]
    assert not bad, bad


def test_layers():
    """model/ is the pure model: it imports nothing of hybrid/, backends/ or the phase loop."""
    g = _graph()
    for m, targets in g.items():
        if m.startswith("bxopt.model"):
            up = [t for t in targets if t.startswith(("bxopt.hybrid", "bxopt.backends", "bxopt.simulate",
                                                       "bxopt.params", "bxopt.config"))]
            assert not up, f"{m} imports {up}"


def test_the_lagrange_assembly_is_generic():
    """lagrange.assemble serves both planes: it imports neither plane's model."""
    g = _graph()
    assert "bxopt.model.side" not in g["bxopt.model.lagrange"]
    assert "bxopt.model.side" not in g["bxopt.model.plan_view"]


def test_studies_import_only_public_names_and_import():
    """studies/ (the main job, the benchmarks) imports no private bxopt name, and every
    studies module imports (a renamed name breaks a benchmark that no test runs)."""
    import importlib

    root = PKG.parent / "studies"
    bad = []
    for f in root.rglob("*.py"):
        for n in ast.walk(ast.parse(f.read_text())):
            if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("bxopt"):
                bad += [f"{f.name}: {a.name}" for a in n.names if a.name.startswith("_")]
        parts = f.relative_to(PKG.parent).with_suffix("").parts
        if parts[-1] != "__main__":
            importlib.import_module(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    assert not bad, bad
