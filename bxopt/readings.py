"""Named readings of the thesis where its printed text admits more than one (issue 12).

Each reading is an entry of a registry with the sentence of the thesis it rests on; the
default of each is the one the thesis's own quoted numbers support (the evidence is in
``docs/model.md``, "Readings", and ``studies/calibration.py``). Scenario files select
them by name: ``[phase.finger] direction = "as-printed"``, ``[joints] rest = "initial"``;
the (3-22) stiffness readings are joint laws (``bxopt.model.laws.JOINT_LAWS``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import InputError

DEG = math.pi / 180


@dataclass(frozen=True)
class Reading:
    """One reading: its name, what it means, the thesis's sentence it rests on."""

    name: str
    meaning: str
    rests_on: str


# --------------------------------------------------------------------------- finger direction

#: F-1's finger direction theta_c, rad from the X axis.
FINGER_DIRECTIONS: dict[str, tuple[float, Reading]] = {
    "toward-pivot": (210.0 * DEG, Reading(
        "toward-pivot", "the finger pushes the body toward the pivot, along 30 + 180 = 210 deg",
        "section 4.4: the body centre falls from Xc = 0.127 m to 0.0478 m at touch-down, its velocity after "
        "the impact is (Vx, Vy) = (-0.17, -0.2) m/s; Table 4-2 starts SF-2a from F-1's end at X = -0.04 m; "
        "in 4.5.1 the large bird lands first and the small one travels farthest: all say toward the pivot")),
    "as-printed": (30.0 * DEG, Reading(
        "as-printed", "theta_c = 30 deg as (4-1a) prints it: the push drives the body away from the pivot",
        "(4-1a): F_x = F cos(theta_c), F_y = F sin(theta_c) with theta_c = 30 deg")),
}
DEFAULT_FINGER_DIRECTION = "toward-pivot"

# --------------------------------------------------------------------------- rest angles

#: (3-22)'s equilibria of the hock and knee, rad.
EQUILIBRIA = {1: 80.0 * DEG, 2: 120.0 * DEG}

REST_READINGS: dict[str, Reading] = {
    "thesis-equilibria": Reading(
        "thesis-equilibria", "hock and knee rest at (3-22)'s equilibria 80 and 120 deg; toe and hip at the "
        "bird's DEFAULT_REST, Table 4-2's F-1 start angles 15 and 4.89 deg (the thesis gives no rest angle for "
        "them, and that start is the only configuration it gives for the medium bird)",
        "(3-2b,c): 'phi_i,0 are the equilibrium angle of the i-th joint'; (3-22a,b): 'Equilibrium = 1.396 "
        "radians (80 deg)' (hock), '2.094 radians (120 deg)' (knee)"),
    "initial": Reading(
        "initial", "every joint rests at the first phase's initial angle (bxopt's reading before issue 12)",
        "none: the thesis never states the start is at rest; kept as the old reading"),
}
DEFAULT_REST = "thesis-equilibria"
#: The bird's own rest angles, rad: Table 4-2's F-1 start angles (15, 58.38, 55.27, 4.89)
#: deg (``bxopt.params.DEFAULT_REST``). The default reading takes the toe's and hip's from
#: here and puts the hock and knee at (3-22)'s equilibria.
BIRD_REST = tuple(x * DEG for x in (15.0, 58.38, 55.27, 4.89))


def finger_direction(name: str, where: str = "finger.direction") -> float:
    """theta_c (rad) of a named finger-direction reading."""
    if name not in FINGER_DIRECTIONS:
        raise InputError(where, f"must be one of {sorted(FINGER_DIRECTIONS)}, got {name!r}")
    return FINGER_DIRECTIONS[name][0]


def rest_angles(name: str, initial_phi: tuple[float, ...] | None, bird_rest: tuple[float, ...],
                where: str = "joints.rest") -> tuple[float, ...]:
    """Rest angles phi_i0 (rad) of a named reading: "initial" takes the first phase's given
    initial angles (None when it starts from its resting posture: an input error);
    "thesis-equilibria" puts hock and knee at (3-22)'s equilibria and the toe and hip at
    the bird's ``bird_rest`` (``BIRD_REST``: Table 4-2's F-1 start)."""
    if name not in REST_READINGS:
        raise InputError(where, f"must be one of {sorted(REST_READINGS)}, got {name!r}")
    if name == "initial":
        if initial_phi is None:
            raise InputError(where, "the reading 'initial' needs the first phase's initial angles "
                                    "(it starts from its resting posture): give joints.rest_deg")
        return tuple(initial_phi)
    return tuple(EQUILIBRIA.get(i, bird_rest[i]) for i in range(4))


def old_readings(s):
    """Scenario ``s`` under bxopt's readings before issue 12, for the comparison beside the
    new defaults: every finger pushing along the printed 30 deg, every joint resting at the
    first phase's initial angles, a 1 ms release dwell."""
    from dataclasses import replace

    phases = tuple(replace(p, finger=replace(p.finger, direction=FINGER_DIRECTIONS["as-printed"][0]),
                           contact=replace(p.contact, min_dwell=1e-3)) for p in s.phases)
    ini = s.phases[0].initial
    if isinstance(ini, str):                     # a resting-posture start: the bird's own rest angles
        rest = BIRD_REST
    else:
        rest = ini.phi
    return replace(s, joints=replace(s.joints, rest=rest, rest_reading="initial"), phases=phases)
