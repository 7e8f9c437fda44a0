"""Plausibility of a valid scenario: warnings for legal but implausible inputs, and the
up-front limits of a run's size (samples, integrator steps a stiff joint would take).

The ranges (``RANGES``) are stated in docs/model.md ("Plausibility and run limits"):
they bound a broiler on a processing line generously; a value outside gets one warning
line (the run goes ahead), never an error. ``check_run_size`` raises InputError before
any integration when a run would need more output samples than ``solver.max_samples``
or (by the estimate below) more integrator steps than ``solver.max_run_steps``.
"""

from __future__ import annotations

import math

from .errors import InputError
from .params import Scenario, default_inertia

#: (lo, hi, unit, what): the plausible range of each checked quantity.
RANGES: dict[str, tuple[float, float, str, str]] = {
    "bird mass": (0.2, 10.0, "kg", "total of bird.m (broilers: about 1-5 kg)"),
    "bird.m": (1e-3, 8.0, "kg", "each segment"),
    "bird.L": (5e-3, 0.4, "m", "each segment length"),
    "bird.abc": (0.01, 0.4, "m", "body semi-axes a, b, c"),
    "body density": (200.0, 3000.0, "kg/m^3", "m4 / (4/3 pi a b c) (water: 1000)"),
    "bird.I": (0.01, 100.0, "", "ratio of a given inertia to the default (rod / ellipsoid) one"),
    "joints.k": (0.0, 100.0, "N m/rad", "joint stiffness"),
    "joints.damping": (0.0, 10.0, "N m s/rad", "joint damping"),
    "initial.dphi": (-100.0, 100.0, "rad/s", "joint rates"),
    "shackle.D": (0.02, 0.6, "m", "pivot-to-toe distance"),
    "shackle.R": (0.0, 2.0, "m", "SF-2a rotation radius"),
    "phase.omega": (-40.0, 40.0, "rad/s", "shackle or pallet rate"),
    "finger.peak": (0.0, 500.0, "N", "finger force"),
    "g": (9.0, 10.5, "m/s^2", "gravity"),
}
#: Integrator steps per period of the stiffest joint's oscillation (measured: joints.k =
#: 1e9 N m/rad on the medium bird took 1.3 M IDAS steps over 0.22 s, ~8 per period of
#: the estimate below).
STEPS_PER_PERIOD = 8.0


def _out(key: str, x: float, label: str | None = None) -> str | None:
    lo, hi, unit, what = RANGES[key]
    if lo <= x <= hi:
        return None
    u = f" {unit}" if unit else ""
    return (f"{label or key} = {x:.4g}{u} is outside the plausible range [{lo:g}, {hi:g}]{u} ({what}); "
            "the run goes ahead")


def joint_frequencies(s: Scenario) -> list[float]:
    """A rough estimate of each joint spring's natural frequency, rad/s: sqrt(k_i / J_i)
    with J_i the inertia of segment i about its proximal joint (I_i + m_i (L_i/2)^2 for the
    rods, I4 + m4 L4^2 for the body), a lower bound of what the spring moves."""
    b, k = s.bird, s.joints.k
    J = [b.I[i] + b.m[i] * (b.L[i] / 2) ** 2 for i in range(3)] + [b.I[3] + b.m[3] * b.L[3] ** 2]
    return [math.sqrt(k[i] / J[i]) if J[i] > 0 else math.inf for i in range(4)]


def estimated_steps(s: Scenario) -> tuple[float, int]:
    """(estimated integrator steps of the longest phase, the stiffest joint's index)."""
    w = joint_frequencies(s)
    i = max(range(4), key=lambda j: w[j])
    T = max(p.duration for p in s.phases)
    return STEPS_PER_PERIOD * T * w[i] / (2 * math.pi), i


def samples(s: Scenario) -> int:
    """Output samples the run will hold (upper bound: phase durations over output_dt)."""
    dt = s.solver.output_dt
    return sum(int(math.ceil(p.duration / dt - 1e-9)) + 1 for p in s.phases)


def check_run_size(s: Scenario) -> None:
    """InputError if the run would exceed ``solver.max_samples`` output samples or, by
    ``estimated_steps``, ``solver.max_run_steps`` integrator steps in a phase."""
    sol = s.solver
    n = samples(s)
    if n > sol.max_samples:
        T = sum(p.duration for p in s.phases)
        raise InputError("solver.output_dt", f"{T:g} s of phases at output_dt = {sol.output_dt:g} s is {n} samples, "
                                             f"above solver.max_samples = {sol.max_samples} (memory); raise "
                                             "output_dt or solver.max_samples")
    est, i = estimated_steps(s)
    if est > sol.max_run_steps:
        hz = joint_frequencies(s)[i] / (2 * math.pi)
        raise InputError(f"joints.k[{i}]", f"{s.joints.k[i]:g} N m/rad makes this joint ring at ~{hz:.3g} Hz: "
                                           f"about {est:.2g} integrator steps, above solver.max_run_steps = "
                                           f"{sol.max_run_steps} (minutes of computing); plausible joint stiffness "
                                           "is 0..100 N m/rad (raise solver.max_run_steps to run it anyway)")


def warnings(s: Scenario) -> list[str]:
    """One line for each legal but implausible input of ``s`` (see ``RANGES``)."""
    b, w = s.bird, []
    w.append(_out("bird mass", b.mass))
    w += [_out("bird.m", x, f"bird.m[{i}]") for i, x in enumerate(b.m)]
    w += [_out("bird.L", x, f"bird.L[{i}]") for i, x in enumerate(b.L)]
    w += [_out("bird.abc", getattr(b, k), f"bird.{k}") for k in ("a", "b", "c")]
    w.append(_out("body density", b.m[3] / (4 / 3 * math.pi * b.a * b.b * b.c)))
    I0 = default_inertia(b.m, b.L, b.a, b.b)
    w += [_out("bird.I", b.I[i] / I0[i], f"bird.I[{i}] / default") for i in range(4)]
    w += [_out("joints.k", x, f"joints.k[{i}]") for i, x in enumerate(s.joints.k)]
    w += [_out("joints.damping", x, f"joints.damping[{i}]") for i, x in enumerate(s.joints.damping)]
    w.append(_out("shackle.D", s.shackle.D))
    w.append(_out("shackle.R", s.shackle.R))
    w.append(_out("g", s.g))
    kinds = [p.kind for p in s.phases]
    for k, p in enumerate(s.phases):
        where = f"phase[{k}]"
        w.append(_out("phase.omega", p.omega, f"{where}.omega"))
        if p.initial is not None:
            w += [_out("initial.dphi", x, f"{where}.initial.dphi[{i}]") for i, x in enumerate(p.initial.dphi)]
        f = p.finger
        if f.profile == "half-sine":
            w.append(_out("finger.peak", f.peak, f"{where}.finger.peak"))
            if f.start >= p.duration:
                w.append(f"{where}.finger: the pulse starts at {f.start:g} s, after the phase ends at "
                         f"{p.duration:g} s: no finger load is applied")
            elif f.start + f.duration > p.duration:
                w.append(f"{where}.finger: the pulse ({f.start:g} s + {f.duration:g} s) is cut off by the phase's "
                         f"end at {p.duration:g} s")
        elif f.profile == "table" and f.times[0] >= p.duration:
            w.append(f"{where}.finger: the table starts at {f.times[0]:g} s, after the phase ends at "
                     f"{p.duration:g} s: no finger load is applied")
        for key in ("L_t", "L_b"):
            v = getattr(p.pallet, key)
            if v is not None and v < 0:
                w.append(f"{where}.{key} = {v:g} m is negative (the leg or body projected behind the hip in plan); "
                         "legal, but check the sign; the run goes ahead")
        if p.kind == "F1" and "SF2b" in kinds[:k]:
            w.append(f"{where}: an F1 phase after an SF2b phase is not a machine sequence (the bird is already "
                     "inverted); the run goes ahead")
    return [x for x in w if x]
