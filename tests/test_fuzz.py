"""Fuzz: seeded mutations of the shipped scenarios (types, lengths, NaN/inf, extremes,
structure, encodings, nesting) through the CLI. Every case must end with exit 0, 2 or 3
and no traceback; an exit 2 says exactly one line ``bxopt: error: <field>: ...``.

The cases run in-process through ``bxopt.cli.main`` (a few hundred) and a handful through
a subprocess (``python -m bxopt``, the real process boundary). To stay quick the base
scenarios get a coarse output grid, phases of at most 0.1 s and solver.max_steps = 2000
before the mutation (a mutation may override any of these).
"""

from __future__ import annotations

import json
import math
import random
import re
import subprocess
import sys
import tomllib
from collections import Counter
from pathlib import Path

import pytest

from bxopt.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "studies" / "scenarios").glob("*.toml"))
SEED = 15
N_VALUE_CASES = 300

BARE = re.compile(r"^[A-Za-z0-9_-]+$")


# ----------------------------------------------------------------------- a small TOML writer


def _key(k: str) -> str:
    return k if BARE.match(k) else json.dumps(k)


def _val(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_val(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_val(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dumps(d: dict) -> str:
    """TOML text of ``d``: top-level values, then [tables] and [[arrays of tables]] with
    their values inline."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict) or (isinstance(v, list) and v and all(isinstance(x, dict) for x in v)):
            tables.append((k, v))
        else:
            lines.append(f"{_key(k)} = {_val(v)}")
    for k, v in tables:
        for t in ([v] if isinstance(v, dict) else v):
            lines.append(f"\n[{_key(k)}]" if isinstance(v, dict) else f"\n[[{_key(k)}]]")
            lines += [f"{_key(a)} = {_val(b)}" for a, b in t.items()]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------- mutations


def _base(path: Path) -> dict:
    d = tomllib.loads(path.read_text())
    sol = d.setdefault("solver", {})
    sol["output_dt"] = 0.01
    sol["max_steps"] = 2000
    for ph in d.get("phase", []):
        if "duration" in ph:            # a phase with a motion law lasts motion.time + dwell
            ph["duration"] = min(ph["duration"], 0.1)
        if isinstance(ph.get("motion"), dict) and "time" in ph["motion"]:
            ph["motion"]["time"] = min(ph["motion"]["time"], 0.1)
            ph["dwell"] = min(ph.get("dwell", 0.0), 0.05)
    return d


def _paths(v, prefix=()):
    """Every (path) to a value inside v (dict keys and list indices)."""
    out = []
    items = v.items() if isinstance(v, dict) else enumerate(v) if isinstance(v, list) else ()
    for k, x in items:
        out.append(prefix + (k,))
        out += _paths(x, prefix + (k,))
    return out


def _replacements(rng: random.Random) -> list:
    return [
        "x", "", "medium", "linear", "none", "rigid", "F1", "SF2b", [], [1], [[1.0]], ["linear"], [1.0] * 7,
        list(range(100)), {}, {"a": 1}, True, False, 0, -1, 1, 2, 0.5, 2.5, 1e-300, 1e300, -1e300,
        float("nan"), float("inf"), float("-inf"), 10 ** 18, -(10 ** 18), 1e9, -1e9, 1e-12, 1e-6, 100.0,
        rng.uniform(-10, 10), rng.uniform(0, 1e-3), "\u00e9\u4e2d", "a\nb",
    ]


def mutate(d: dict, rng: random.Random) -> tuple[dict, str]:
    """One seeded mutation of a scenario dict; returns (new dict, description)."""
    d = json.loads(json.dumps(d))           # deep copy (the bases hold no NaN)
    paths = _paths(d)
    kind = rng.random()
    path = rng.choice(paths)
    parent = d
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    if kind < 0.65:
        v = rng.choice(_replacements(rng))
        parent[last] = v
        return d, f"{path} = {v!r}"[:120]
    if kind < 0.75:
        if isinstance(parent, dict):
            del parent[last]
        else:
            parent.pop(last)
        return d, f"del {path}"
    if kind < 0.85:
        v = parent[last]
        if isinstance(v, list) and v:
            parent[last] = v + v[:1] if rng.random() < 0.5 else v[:-1]
            return d, f"resize {path}"
        if isinstance(v, dict):
            v["zz_unknown"] = 1
            return d, f"unknown key in {path}"
        parent[last] = [v]
        return d, f"{path} wrapped in a list"
    if kind < 0.92 and "phase" in d and isinstance(d["phase"], list):
        ph = d["phase"]
        choice = rng.randrange(3)
        if choice == 0:
            d["phase"] = ph[::-1]
        elif choice == 1:
            d["phase"] = ph + ph[:1]
        else:
            d["phase"] = []
        return d, f"phases restructured ({choice})"
    # extremes of a numeric leaf
    parent[last] = rng.choice([1e9, -1e9, 1e-9, 0.0, 1e4, -1e4])
    return d, f"{path} extreme"


def file_cases(base_text: str, rng: random.Random) -> list[tuple[bytes, str]]:
    """Whole-file faults: encodings, BOM, bytes, truncation, nesting, NUL."""
    latin = (base_text + 'title = "caf\u00e9"\n').encode("latin-1", errors="replace")
    cases = [
        (base_text.encode("utf-16"), "utf-16"),
        (base_text.encode("utf-16-le"), "utf-16-le without BOM"),
        (latin, "latin-1"),
        (b"\xef\xbb\xbf" + base_text.encode(), "utf-8 BOM"),
        (bytes(rng.randrange(256) for _ in range(3000)), "random bytes"),
        (b"", "empty file"),
        (base_text.encode().replace(b"\n", b"\r\n"), "CRLF"),
        (base_text.encode()[: len(base_text) // 2], "truncated"),
        (b"x = " + b"[" * 100_000 + b"]" * 100_000 + b"\n", "arrays nested 100000 deep"),
        (b"x = " + b"{a = " * 2000 + b"1" + b"}" * 2000 + b"\n", "inline tables nested 2000 deep"),
        (base_text.encode().replace(b"\n", b"\x00\n", 1), "NUL byte"),
        (b"[bird]\npreset = \"medium\"\n" + b"[[phase]]\nkind = \"F1\"\nduration = 0.01\n" * 3, "no initial"),
    ]
    return cases


# ----------------------------------------------------------------------- the checks


def _run_inprocess(path: Path, out: Path, capsys) -> tuple[str, str]:
    try:
        code = main(["simulate", str(path), "--out", str(out), "--no-plots", "--quiet"])
    except BaseException as e:  # noqa: BLE001 - the outcome being counted
        capsys.readouterr()
        return "traceback", f"{type(e).__name__}: {e}"[:300]
    err = capsys.readouterr().err
    if "Traceback" in err:
        return "traceback", err[-300:]
    if code == 2:
        errs = [ln for ln in err.splitlines() if ln.startswith("bxopt: error:")]
        if len(errs) != 1 or not re.match(r"bxopt: error: \S+", errs[0]):
            return "bad message", err[-300:]
    if code not in (0, 2, 3):
        return f"exit {code}", err[-300:]
    return f"exit {code}", ""


def test_fuzz_scenarios(tmp_path, capsys):
    rng = random.Random(SEED)
    bases = [(p.name, _base(p)) for p in SCENARIOS]
    counts: Counter = Counter()
    bad = []
    out = tmp_path / "out"
    for i in range(N_VALUE_CASES):
        name, base = bases[i % len(bases)]
        d, what = mutate(base, rng)
        f = tmp_path / f"case{i}.toml"
        f.write_text(dumps(d), encoding="utf-8")
        outcome, detail = _run_inprocess(f, out, capsys)
        counts[outcome] += 1
        if outcome not in ("exit 0", "exit 2", "exit 3"):
            bad.append((name, what, outcome, detail))
    base_text = dumps(bases[0][1])
    for j, (data, what) in enumerate(file_cases(base_text, rng)):
        f = tmp_path / f"file{j}.toml"
        f.write_bytes(data)
        outcome, detail = _run_inprocess(f, out, capsys)
        counts[outcome] += 1
        if outcome not in ("exit 0", "exit 2", "exit 3"):
            bad.append(("file", what, outcome, detail))
    with capsys.disabled():
        print(f"\nfuzz outcomes ({sum(counts.values())} cases, seed {SEED}): {dict(sorted(counts.items()))}")
    assert not bad, bad[:5]
    assert counts["exit 2"] > 50 and counts["exit 0"] > 20     # both paths were exercised


@pytest.mark.parametrize("case", range(5))
def test_fuzz_subprocess(tmp_path, case):
    rng = random.Random(SEED + 100 + case)
    base = _base(SCENARIOS[case * 2 % len(SCENARIOS)])
    if case == 0:
        data = b"x = " + b"[" * 100_000 + b"]" * 100_000 + b"\n"
    elif case == 1:
        data = dumps(base).encode("utf-16")
    else:
        d, _ = mutate(base, rng)
        data = dumps(d).encode()
    f = tmp_path / "s.toml"
    f.write_bytes(data)
    r = subprocess.run([sys.executable, "-m", "bxopt", "simulate", str(f), "--out", str(tmp_path / "o"),
                        "--no-plots", "--quiet"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode in (0, 2, 3), r.stderr
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    if r.returncode == 2:
        assert len([ln for ln in r.stderr.splitlines() if ln.startswith("bxopt: error:")]) == 1, r.stderr
