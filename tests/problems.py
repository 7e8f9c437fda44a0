"""Shared problem factory for the tests: the thesis scenarios and reduced variants.

Pinned to bxopt's readings before issue 12 (``bxopt.readings.old_readings``: the finger
along the printed 30 deg, every rest angle at the F-1 start, a 1 ms release dwell), which
the tests' assertions were written for; the new defaults are tested in test_readings.py and
test_rearm.py (and on the shipped scenario files)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import bxopt
from bxopt import Finger, Initial, Joints, Phase, Scenario, Solver
from bxopt.readings import old_readings

ROOT = Path(__file__).resolve().parents[1]
F1_TOML = ROOT / "studies" / "scenarios" / "f1_table4-2.toml"

DEG = math.pi / 180
#: The release dwell before issue 12 (the default is 0 since), s.
OLD_DWELL = 1e-3
#: Table 4-2's F-1 initial joint angles, rad.
PHI_F1 = tuple(x * DEG for x in (15.0, 58.38, 55.27, 4.89))


def f1(**solver) -> Scenario:
    """Table 4-2 F-1 as the issue's scenario file gives it (medium bird, linear joints),
    under the old readings (see the module docstring)."""
    s = old_readings(bxopt.load_scenario(F1_TOML))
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


__all__ = ["F1_TOML", "PHI_F1", "DEG", "f1", "sf2b", "conservative", "f1_then_sf2b", "Joints", "Solver",
           "with_contact", "f1_rigid", "lift_and_land", "slide_conservative"]


def with_contact(s: Scenario, model: str = "rigid", **kw) -> Scenario:
    """Every phase of ``s`` with the given contact model and parameters."""
    from bxopt.params import Contact

    c = Contact(model=model, **{"min_dwell": OLD_DWELL, **kw})
    return replace(s, phases=tuple(replace(p, contact=c) for p in s.phases))


def f1_rigid(mu: float = 0.3, **solver) -> Scenario:
    """Table 4-2 F-1 with the rigid contact: touch-down, impact, sliding."""
    return with_contact(f1(**solver), "rigid", mu=mu)


def lift_and_land(**solver) -> Scenario:
    """F-1 with rigid contact and a second finger pulse at 0.12 s along the surface normal
    (120 deg) that lifts the sliding body off; it lands again under gravity."""
    s = f1(**solver)
    fing = Finger(profile="half-sine", peak=20.0, start=0.12, duration=0.02, direction=120 * DEG, lever=(0.0, 0.0))
    s = replace(s, phases=(replace(s.phases[0], duration=0.3, finger=fing),))
    return with_contact(s, "rigid", mu=0.3)


def slide_conservative(**solver) -> Scenario:
    """No damping, no finger, fixed shackle, frictionless rigid contact."""
    s = conservative(duration=0.25, **solver)
    s = replace(s, phases=(replace(s.phases[0], initial=Initial(phi=PHI_F1)),))
    return with_contact(s, "rigid", mu=0.0)


def sf2a(gravity: bool = False, walls=None, contact: str = "none", dphi=(1.0, 0.0, 0.0, 0.0), duration=0.174,
         **solver) -> Scenario:
    """Table 4-2 SF-2a on its own: omega_y = 4.51 rad/s, R = 0.305 m, L_t + L_b = 0.194 m."""
    from bxopt.params import Contact, Pallet

    s = f1(**solver)
    ph = Phase(kind="SF2a", duration=duration, omega=4.51, initial=Initial(phi=(0.0, 0.0, 0.0, 0.0), dphi=dphi),
               pallet=Pallet(gravity=gravity, walls=walls, L_t=0.1725, L_b=0.0215),
               contact=Contact(model=contact, mu=0.3, min_dwell=OLD_DWELL))
    return replace(s, shackle=replace(s.shackle, R=0.305), phases=(ph,))


def chain_mapped(**solver) -> Scenario:
    """F-1 (rigid contact) -> SF-2a -> SF-2b, each continuing from the previous end."""
    from bxopt.params import Contact

    s = f1_rigid(**solver)
    c = Contact(model="rigid", mu=0.3, min_dwell=OLD_DWELL)
    return replace(s, phases=(s.phases[0],
                              Phase(kind="SF2a", duration=0.1, omega=4.51),
                              Phase(kind="SF2b", duration=0.116, omega=8.73, contact=c)))
