"""Bad input: one-line errors naming the field, exit status 2, no traceback."""

import subprocess
import sys
from dataclasses import replace

import pytest
from problems import F1_TOML, PHI_F1, f1

import bxopt
from bxopt import Bird, Initial, InputError, Phase
from bxopt.cli import main

BASE = F1_TOML.read_text()


def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda s: s.replace('law = "linear"', 'law = "linear"\nstiff = 3'), "joints.stiff"),
        (lambda s: s.replace("duration = 0.22    # s\n", ""), "phase[0].duration"),
        (lambda s: s.replace('preset = "medium"', 'preset = "medium"\nm = [0.03, -0.08, 0.1, 1.6]'), "bird.m[1]"),
        (lambda s: s.replace("D = 0.178", "D = nan"), "shackle.D"),
        (lambda s: s.replace("D = 0.178", "D = -0.1"), "shackle.D"),
        (lambda s: s.replace('preset = "medium"', 'preset = "huge"'), "bird.preset"),
        (lambda s: s.replace('kind = "F1"', 'kind = "F3"'), "phase[0].kind"),
        (lambda s: s.replace("reltol = 1e-8", "reltol = 2.0"), "solver.reltol"),
        (lambda s: s.replace("phi_deg = [15.0, 58.38, 55.27, 4.89]", "phi_deg = [15.0, 58.38]"),
         "phase[0].initial.phi_deg"),
        (lambda s: s.replace("dphi = [0.0, 0.0, 0.0, 0.0]", "dphi = [0.0, 0.0, 0.0, 0.0]\nJ5 = [-0.07, 0.046]"),
         "phase[0].initial.J5"),
        (lambda s: s.replace("[solver]", "[solver]\nwhat = 1"), "solver.what"),
        (lambda s: s + "\n[extra]\nx = 1\n", "extra"),
        (lambda s: s.replace("peak = 25.35", 'peak = "high"'), "phase[0].finger.peak"),
    ],
)
def test_bad_input_names_the_field(tmp_path, edit, field, capsys):
    p = _write(tmp_path, edit(BASE))
    with pytest.raises(InputError) as ei:
        bxopt.load_scenario(p) if field != "phase[0].initial.J5" else bxopt.simulate(bxopt.load_scenario(p))
    assert ei.value.field == field
    assert "\n" not in str(ei.value)
    # the CLI: exit status 2, one line on stderr, no traceback
    code = main(["simulate", str(p), "--out", str(tmp_path / "o"), "--no-plots", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and field in err and "Traceback" not in err


def test_cli_bad_input_in_a_subprocess(tmp_path):
    p = _write(tmp_path, BASE.replace("D = 0.178", "D = -1"))
    r = subprocess.run([sys.executable, "-m", "bxopt", "simulate", str(p), "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("bxopt: error: shackle.D: must be in (0, 2]")
    assert "Traceback" not in r.stderr


def test_not_toml(tmp_path):
    p = _write(tmp_path, "this is [not toml")
    with pytest.raises(InputError, match="not valid TOML"):
        bxopt.load_scenario(p)


def test_dataclass_validation():
    with pytest.raises(InputError, match="bird.b"):
        Bird(m=(0.03, 0.08, 0.1, 1.6), L=(0.07, 0.09, 0.08, 0.06), a=0.05, b=0.06, c=0.06, phi5=0.6)
    with pytest.raises(InputError, match="omega > 0"):
        Phase(kind="SF2b", duration=0.1, omega=0.0, initial=Initial(phi=PHI_F1))


def test_inconsistent_orientation_is_refused():
    s = f1()
    ph = replace(s.phases[0], initial=replace(s.phases[0].initial, phi_e=0.5))
    with pytest.raises(InputError, match=r"phase\[0\]\.initial\.phi_e"):
        bxopt.simulate(replace(s, phases=(ph,)))


def test_sf2b_at_vertical_is_refused():
    s = f1()
    s = replace(s, shackle=replace(s.shackle, theta=1.5707963267948966),
                phases=(Phase(kind="SF2b", duration=0.1, omega=8.0, initial=Initial(phi=PHI_F1)),))
    with pytest.raises(InputError, match="below vertical"):
        bxopt.simulate(s)


def test_cli_formulation_override(tmp_path, capsys):
    """--formulation overrides the scenario's solver.formulation; a bad value is one line
    naming the field, exit 2."""
    from bxopt.backends import compiled as engine
    from bxopt.cli import main

    if engine.compiler() is not None:
        assert main(["simulate", str(F1_TOML), "--out", str(tmp_path), "--no-plots", "--quiet",
                     "--formulation", "compiled"]) == 0
        assert "peak shackle force" in capsys.readouterr().out
    assert main(["simulate", str(F1_TOML), "--out", str(tmp_path), "--formulation", "fast"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "solver.formulation" in err[0]


def test_a_vectors_check_is_its_entries_checks():
    """``check_vec`` (with its fast path for finite floats in range) returns what checking each
    entry returns, and raises the same one-line error for the first bad entry."""
    import math

    import numpy as np

    from bxopt.checks import check_range, check_vec

    cases = [([0.1, 0.2], 0.0, None, True), ([0.0, 0.2], 0.0, None, True), ([0.0, 0.2], 0.0, None, False),
             ([1, 2.5], 0.0, 3.0, False), ([np.float64(0.5), 0.1], 0.0, 1.0, False), ([0.5, 3.5], 0.0, 3.0, False),
             ([0.5, math.nan], None, None, False), ([math.inf, 0.5], None, None, False), ([True, 0.5], 0.0, 1.0, False),
             ([-0.0, 1e-300], 0.0, None, False), (["0.5", 0.5], None, None, False)]
    for xs, lo, hi, lo_open in cases:
        try:
            want = tuple(check_range(f"v[{i}]", x, lo, hi, lo_open=lo_open) for i, x in enumerate(xs))
        except InputError as e:
            with pytest.raises(InputError) as got:
                check_vec("v", xs, len(xs), lo, hi, lo_open=lo_open)
            assert (got.value.field, got.value.message) == (e.field, e.message), xs
            continue
        got = check_vec("v", xs, len(xs), lo, hi, lo_open=lo_open)
        assert got == want and all(type(a) is type(b) for a, b in zip(got, want)), xs


def _nesting_reference(d, depth0=0):
    """The nesting check's definition: every value, container or not, at most MAX_NESTING deep."""
    from bxopt.config import MAX_NESTING

    stack = [(d, depth0)]
    while stack:
        v, depth = stack.pop()
        if depth > MAX_NESTING:
            raise InputError("scenario", "too deep")
        if isinstance(v, dict):
            stack.extend((x, depth + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, depth + 1) for x in v)


def test_the_nesting_check_refuses_exactly_what_its_definition_refuses():
    """Values (numbers, empty and full lists and tables) at every depth around the limit, in
    lists and tables, at start depths 0-2: refused exactly where the definition refuses."""
    from bxopt import config

    leaves = [1.0, [], {}, [1.0], {"k": 1.0}, "s"]
    for depth0 in (0, 1, 2):
        for n in range(config.MAX_NESTING - 3, config.MAX_NESTING + 3):
            for leaf in leaves:
                for wrap in (lambda x: [x], lambda x: {"a": x, "b": 2.0}):
                    v = leaf
                    for _ in range(n):
                        v = wrap(v)
                    try:
                        _nesting_reference(v, depth0)
                        want = None
                    except InputError:
                        want = "refused"
                    try:
                        config._check_nesting(v, depth0)
                        got = None
                    except InputError as e:
                        got = "refused"
                        assert "nested more than" in str(e) and e.field == "scenario"
                    assert got == want, (depth0, n, leaf)
