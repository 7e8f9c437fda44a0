"""Shared problem factory for the tests: the thesis scenarios and reduced variants."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import bxopt
from bxopt import Finger, Initial, Joints, Phase, Scenario, Solver

ROOT = Path(__file__).resolve().parents[1]
F1_TOML = ROOT / "studies" / "scenarios" / "f1_table4-2.toml"

DEG = math.pi / 180
#: Table 4-2's F-1 initial joint angles, rad.
PHI_F1 = tuple(x * DEG for x in (15.0, 58.38, 55.27, 4.89))


def f1(**solver) -> Scenario:
    """Table 4-2 F-1 as the issue's scenario file gives it (medium bird, linear joints)."""
    s = bxopt.load_scenario(F1_TOML)
    return replace(s, solver=replace(s.solver, **solver)) if solver else s


def sf2b(omega: float = 8.73, duration: float = 0.2, phi=PHI_F1, dphi=(0.0, 0.0, 0.0, 0.0), **solver) -> Scenario:
    """SF-2b from the F-1 start angles: shackle turning at omega from 30 deg to vertical."""
    s = f1(**solver)
    ph = Phase(kind="SF2b", duration=duration, omega=omega, initial=Initial(phi=phi, dphi=dphi))
    return replace(s, phases=(ph,))


def conservative(duration: float = 0.3, **solver) -> Scenario:
    """No damping, no finger, fixed shackle: T + V must be conserved."""
    s = f1(**solver)
    ph = Phase(kind="F1", duration=duration, initial=Initial(phi=PHI_F1, dphi=(2.0, -1.0, 0.5, 3.0)),
               finger=Finger())
    return replace(s, joints=replace(s.joints, damping=(0.0, 0.0, 0.0, 0.0)), phases=(ph,))


def f1_then_sf2b(**solver) -> Scenario:
    """F-1 followed by SF-2b continuing from F-1's end state (no contact yet)."""
    s = f1(**solver)
    return replace(s, phases=(s.phases[0], Phase(kind="SF2b", duration=0.12, omega=8.73)))


__all__ = ["F1_TOML", "PHI_F1", "DEG", "f1", "sf2b", "conservative", "f1_then_sf2b", "Joints", "Solver"]
