"""Bird presets with their provenance (thesis tables and the errata we corrected).

All lengths in m, masses in kg, angles in rad. ``phi5`` is never printed in the
thesis: (2-16b) with Table 4-2's F-1 state (theta_p = 30 deg, phi = 15, 58.38, 55.27,
4.89 deg, phi_e = 0) gives phi5 = 30 + 15 - 58.38 + 55.27 - 4.89 = 37.0 deg. The same
equation with Table 3-5's SF-2b state (phi = 15, 40, 68.75, 36.76 deg, phi_e = 0,
theta_p = 30 deg as the table prints) gives 36.99 deg, so all presets use 37.0 deg.
"""

from __future__ import annotations

import math

from .errors import InputError
from .params import Bird

PHI5_DEFAULT = math.radians(37.0)

_MM = 1e-3

PRESETS: dict[str, Bird] = {
    "large": Bird(
        m=(0.035, 0.091, 0.116, 2.43),
        L=(82.7 * _MM, 102.7 * _MM, 92.7 * _MM, 72.7 * _MM),
        a=115.8 * _MM, b=64.5 * _MM, c=76.2 * _MM, phi5=PHI5_DEFAULT,
        name="large", source="Table 4-1 (large); phi5 from (2-16b) with Table 4-2 F-1 state",
    ),
    "medium": Bird(
        m=(0.03, 0.08, 0.1, 1.6),
        L=(70 * _MM, 90 * _MM, 80 * _MM, 60 * _MM),
        a=99 * _MM, b=57 * _MM, c=66 * _MM, phi5=PHI5_DEFAULT,
        name="medium", source="Table 4-1 (medium); phi5 from (2-16b) with Table 4-2 F-1 state",
    ),
    "small": Bird(
        m=(0.025, 0.069, 0.0841, 1.0),
        L=(57.3 * _MM, 77.3 * _MM, 67.3 * _MM, 47 * _MM),
        a=81.8 * _MM, b=51 * _MM, c=55.9 * _MM, phi5=PHI5_DEFAULT,
        name="small",
        source="Table 4-1 (small) with erratum 1: m3 = 0.0841 kg (printed 0.841, ten times "
               "the large bird's); phi5 from (2-16b) with Table 4-2 F-1 state",
    ),
    "table3-5": Bird(
        m=(0.03, 0.08, 0.1, 1.6),
        L=(0.07, 0.09, 0.10, 0.06),
        a=97 * _MM, b=57 * _MM, c=66 * _MM, phi5=PHI5_DEFAULT,
        name="table3-5",
        source="Table 3-5 (verification bird): L from its SF-2b (XY) column, L4 = 0.06 m; "
               "semi-axes with erratum 3 (crossed column heads): the XY column's second "
               "axis (57 mm) is b, the XZ column's (66 mm) is c, as in Table 4-1",
    ),
}


def preset(name: str) -> Bird:
    """The named bird preset; InputError lists the names on a miss."""
    try:
        return PRESETS[name]
    except KeyError:
        raise InputError("bird.preset", f"must be one of {sorted(PRESETS)}, got {name!r}") from None


#: The population's size parameter s: every mass, length and semi-axis of the bird is
#: interpolated piecewise-linearly between Table 4-1's three birds, s = 0 small,
#: s = 0.5 medium, s = 1 large (the thesis's own three sizes lie on the path; phi5 is
#: 37 deg for all of them; rod and body inertias follow from m, L, a, b by the defaults
#: of ``bxopt.params.default_inertia``).
BIRD_SIZE = {"knots": (0.0, 0.5, 1.0), "presets": ("small", "medium", "large")}


def bird_of_size(s: float) -> dict:
    """The bird table (TOML form) of population size ``s`` in [0, 1] (see ``BIRD_SIZE``)."""
    if isinstance(s, bool) or not isinstance(s, (int, float)) or not 0.0 <= s <= 1.0:
        raise InputError("bird.size", f"must be in [0, 1] (0 small, 0.5 medium, 1 large), got {s!r}")
    knots = BIRD_SIZE["knots"]
    birds = [preset(n) for n in BIRD_SIZE["presets"]]
    k = 0 if s <= knots[1] else 1
    w = (s - knots[k]) / (knots[k + 1] - knots[k])
    lo, hi = birds[k], birds[k + 1]

    def mix(a, b):
        return (1 - w) * a + w * b

    return {"m": [mix(a, b) for a, b in zip(lo.m, hi.m)], "L": [mix(a, b) for a, b in zip(lo.L, hi.L)],
            "a": mix(lo.a, hi.a), "b": mix(lo.b, hi.b), "c": mix(lo.c, hi.c),
            "phi5_deg": math.degrees(mix(lo.phi5, hi.phi5))}
