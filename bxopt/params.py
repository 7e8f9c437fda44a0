"""Parameters: frozen, validated dataclasses in SI units (angles in rad).

Every value has a provenance: a thesis table (see ``bxopt.presets``), a stated
interpretation (docstrings here and ``docs/model.md``), or the user's scenario.
Invalid values raise :class:`bxopt.errors.InputError` naming the field when built.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from functools import lru_cache
from typing import TYPE_CHECKING

from .checks import check_int, check_range, check_vec
from .errors import InputError
from .readings import BIRD_REST, rest_angles

if TYPE_CHECKING:
    from .model.head import Neck

#: Standard gravity, m/s^2 (the thesis uses g without printing its value).
G_STANDARD = 9.81


@dataclass(frozen=True)
class Bird:
    """Lumped bird: foot, leg (shank), thigh as rods; body as a solid ellipsoid.

    m: masses (m1 foot, m2 leg, m3 thigh, m4 body), kg.
    L: lengths (L1 foot, L2 leg, L3 thigh, L4 hip-to-centre), m.
    a, b, c: ellipsoid semi-axes, m (a major in the side view, b minor in the side
        view, c minor in the plan view). Read as semi-axes: Table 4-1's medium bird
        then has volume 4/3 pi a b c = 1.56e-3 m^3, a density of 1.03 t/m^3 for 1.6 kg.
    phi5: fixed angle between L4 and the body's major axis, rad (never printed in the
        thesis; presets derive it from Table 4-2, see ``bxopt.presets``).
    I: centroidal moments of inertia about the axis normal to the XY plane, kg m^2
        (I1..I3 of the rods, I4 of the body). Defaults: slender rods m L^2/12 and a
        solid ellipsoid m4 (a^2 + b^2)/5.
    """

    m: tuple[float, float, float, float]
    L: tuple[float, float, float, float]
    a: float
    b: float
    c: float
    phi5: float
    I: tuple[float, float, float, float] = ()  # type: ignore[assignment]
    name: str = "custom"
    source: str = "user"

    def __post_init__(self) -> None:
        object.__setattr__(self, "m", check_vec("bird.m", self.m, 4, 0.0, lo_open=True))
        object.__setattr__(self, "L", check_vec("bird.L", self.L, 4, 0.0, lo_open=True))
        for k in ("a", "b", "c"):
            object.__setattr__(self, k, check_range(f"bird.{k}", getattr(self, k), 0.0, lo_open=True))
        if self.b > self.a:
            raise InputError("bird.b",
                             f"the side-view minor semi-axis must not exceed a = {self.a:g} m, got {self.b:g}")
        object.__setattr__(self, "phi5", check_range("bird.phi5", self.phi5, -math.pi, math.pi))
        if not self.I:
            object.__setattr__(self, "I", default_inertia(self.m, self.L, self.a, self.b))
        else:
            object.__setattr__(self, "I", check_vec("bird.I", self.I, 4, 0.0, lo_open=True))

    @property
    def mass(self) -> float:
        """Total bird mass, kg."""
        return sum(self.m)


def default_inertia(m: Sequence[float], L: Sequence[float], a: float, b: float) -> tuple[float, ...]:
    """Slender rods (m L^2 / 12) and a solid ellipsoid about its c axis (m (a^2+b^2)/5), kg m^2."""
    return (m[0] * L[0] ** 2 / 12, m[1] * L[1] ** 2 / 12, m[2] * L[2] ** 2 / 12,
            m[3] * (a ** 2 + b ** 2) / 5)


#: The bird's own rest angles, rad (``bxopt.readings.BIRD_REST``: Table 4-2's F-1 start).
DEFAULT_REST = BIRD_REST


@dataclass(frozen=True)
class Joints:
    """Joint springs and dampers at toe (1), hock (2), knee (3), hip (4).

    law: a name in ``bxopt.model.laws.JOINT_LAWS`` ("linear", "thesis", "thesis-stiffness").
    k: linear stiffness, N m/rad (the "thesis" laws use only k1 and k4).
    damping: viscous damping, N m s/rad (the thesis prints N-s/m, an erratum).
    rest: rest angles phi_i0, rad: the bird's (not the first phase's start); None means the
        named reading ``rest_reading`` of ``bxopt.readings.REST_READINGS`` (default: hock
        and knee at (3-22)'s equilibria 80 and 120 deg, toe and hip at ``DEFAULT_REST``),
        resolved by the scenario.
    blend: width of the smooth joining of the "thesis" law's branches, rad.
    """

    law: str = "linear"
    k: tuple[float, float, float, float] = (1.0, 0.8, 0.8, 0.1)
    damping: tuple[float, float, float, float] = (0.05, 0.05, 0.05, 0.005)
    rest: tuple[float, float, float, float] | None = None
    blend: float = 0.02
    rest_reading: str = "thesis-equilibria"

    def __post_init__(self) -> None:
        from .model.laws import JOINT_LAWS

        if self.law not in JOINT_LAWS:
            raise InputError("joints.law", f"must be one of {sorted(JOINT_LAWS)}, got {self.law!r}")
        object.__setattr__(self, "k", check_vec("joints.k", self.k, 4, 0.0))
        object.__setattr__(self, "damping", check_vec("joints.damping", self.damping, 4, 0.0))
        if self.rest is not None:
            object.__setattr__(self, "rest", check_vec("joints.rest", self.rest, 4, -2 * math.pi, 2 * math.pi))
        object.__setattr__(self, "blend", check_range("joints.blend", self.blend, 0.0, 1.0, lo_open=True))


@dataclass(frozen=True)
class Shackle:
    """Shackle (pallet) geometry.

    D: pivot-to-toe distance (gripping point), m.
    theta: initial slope of the shackle plane against the X axis, rad.
    R: rotation radius of the SF-2a turn (axis to pivot), m (used from SF-2a on).
    """

    D: float = 0.178
    theta: float = math.radians(30.0)
    R: float = 0.305

    def __post_init__(self) -> None:
        object.__setattr__(self, "D", check_range("shackle.D", self.D, 0.0, 2.0, lo_open=True))
        object.__setattr__(self, "theta", check_range("shackle.theta", self.theta, -math.pi / 2, math.pi / 2))
        object.__setattr__(self, "R", check_range("shackle.R", self.R, 0.0, 5.0))


@dataclass(frozen=True)
class Finger:
    """Finger load on the body centre (eq 4-1): |F|(t) along direction, moment from levers.

    profile: a name in ``bxopt.model.laws.FINGER_PROFILES`` ("none", "half-sine", "raised-cosine",
        "table"); the raised cosine (sin^2) is smooth at its edges, the half-sine is the
        thesis's reading.
    peak, start, duration: the pulse, N, s, s (start relative to the phase start).
    times, values: table profile, s and N, linear in between, zero outside.
    direction: theta_c, rad from the X axis (4-1a); default the reading "toward-pivot"
        (210 deg) of ``bxopt.readings.FINGER_DIRECTIONS``, not the printed 30 deg.
    lever: (dXc, dYc), m; M = Fx dYc - Fy dXc (4-1b), levers fixed in the global frame
        as printed.
    """

    profile: str = "none"
    peak: float = 0.0
    start: float = 0.0
    duration: float = 0.06
    times: tuple[float, ...] = ()
    values: tuple[float, ...] = ()
    direction: float = math.radians(210.0)
    lever: tuple[float, float] = (0.011, 0.03)

    def __post_init__(self) -> None:
        from .model.laws import FINGER_PROFILES

        if self.profile not in FINGER_PROFILES:
            raise InputError("finger.profile", f"must be one of {sorted(FINGER_PROFILES)}, got {self.profile!r}")
        object.__setattr__(self, "peak", check_range("finger.peak", self.peak, 0.0, 1e4))
        object.__setattr__(self, "start", check_range("finger.start", self.start, 0.0))
        object.__setattr__(self, "duration", check_range("finger.duration", self.duration, 0.0, lo_open=True))
        object.__setattr__(self, "direction",
                           check_range("finger.direction", self.direction, -2 * math.pi, 2 * math.pi))
        object.__setattr__(self, "lever", check_vec("finger.lever", self.lever, 2))
        if self.profile == "table":
            n = len(self.times)
            if n < 2:
                raise InputError("finger.times", "a table profile needs at least 2 points")
            ts = check_vec("finger.times", self.times, n, 0.0)
            vs = check_vec("finger.values", self.values, n, -1e4, 1e4)
            if any(t1 <= t0 for t0, t1 in zip(ts, ts[1:])):
                raise InputError("finger.times", "must be strictly increasing")
            object.__setattr__(self, "times", ts)
            object.__setattr__(self, "values", vs)


@dataclass(frozen=True)
class Initial:
    """Initial joint state of a phase: angles phi1..phi4 (rad) and rates (rad/s).

    Optional checks: ``phi_e`` (rad) and ``J5`` (m) given by a table are compared
    with the forward kinematics and refused if they disagree. ``dq``: the nine
    generalized velocities as a table prints them (side plane, m/s and rad/s), used as
    given even where they break the velocity constraints (Table 3-5's SF-2b start; the
    DAE path only, kept as printed with ``solver.baumgarte = 0``).
    """

    phi: tuple[float, float, float, float]
    dphi: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    phi_e: float | None = None
    J5: tuple[float, float] | None = None
    dq: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "phi", check_vec("phase.initial.phi", self.phi, 4, -2 * math.pi, 2 * math.pi))
        object.__setattr__(self, "dphi", check_vec("phase.initial.dphi", self.dphi, 4, -1e3, 1e3))
        if self.phi_e is not None:
            object.__setattr__(self, "phi_e", check_range("phase.initial.phi_e", self.phi_e, -2 * math.pi, 2 * math.pi))
        if self.J5 is not None:
            object.__setattr__(self, "J5", check_vec("phase.initial.J5", self.J5, 2, -2.0, 2.0))
        if self.dq is not None:
            object.__setattr__(self, "dq", check_vec("phase.initial.dq", self.dq, 9, -1e3, 1e3))


@dataclass(frozen=True)
class Contact:
    """Body-shackle contact of a phase.

    model: "none", "rigid" (touch-down event, plastic impact, flattened sliding with
        Coulomb friction, release when N < 0) or "compliant" (soft-tissue patch force).
    mu: Coulomb friction coefficient (not given in the thesis; 0.3 assumed).
    eps_v: regularization velocity of the friction sign, m/s.
    k_n, c_n: compliant normal stiffness (N/m) and damping (N s/m) of the soft tissue.
        Defaults (stated assumptions; the thesis gives none): k_n = 2e4 N/m compresses
        the medium bird ~0.8 mm under its weight; c_n = 360 N s/m is critical damping
        2 sqrt(k_n m4) of the medium body on it.
    k_rot, c_rot: flattening stiffness (N m/rad) and damping (N m s/rad) of the patch's
        restoring moment, which saturates at the patch's capacity N a. Defaults (stated
        assumptions): k_rot = 20 N m/rad, a time constant 1/sqrt(k_rot / I4) = 15 ms for
        the medium body; c_rot = 0.6 N m s/rad is about critical (in Table 4-2's F-1 the
        body is within 1 deg of flat ~65 ms after touch-down).
    cap_moment: cap the patch moment at N a (physical: the pressure cannot pull); False
        leaves the spring-damper moment uncapped (a penalty form of the rigid model's
        orientation constraint, which then is its limit for stiff contact).
    w_c: rounding length of the compliant force law, m.
    impact_duration: duration used to turn the rigid impact's impulse into the thesis's
        average force (eq 3-18a), s; default the thesis's F-1 value 6.8 ms (§4.4).
    min_dwell: after a touch-down, release is not checked for this long, s. Default 0:
        with the release re-arm rule (``bxopt.hybrid.rules.REARM_GAP``) a touch-down whose
        normal force pulls at once releases at once and the body separates; a dwell
        would hold it with a pulling force (issue 12).
    max_contacts: after this many touch-downs in a phase the body is held in contact
        (release disabled) and the summary says so (Zeno guard).
    """

    model: str = "none"
    mu: float = 0.3
    eps_v: float = 1e-3
    k_n: float = 2e4
    c_n: float = 360.0
    k_rot: float = 20.0
    c_rot: float = 0.6
    cap_moment: bool = True
    w_c: float = 1e-5
    impact_duration: float = 6.8e-3
    min_dwell: float = 0.0
    max_contacts: int = 20

    def __post_init__(self) -> None:
        from .model.contact import CONTACT_MODELS

        if self.model not in CONTACT_MODELS:
            raise InputError("phase.contact", f"must be one of {list(CONTACT_MODELS)}, got {self.model!r}")
        object.__setattr__(self, "mu", check_range("phase.mu", self.mu, 0.0, 2.0))
        object.__setattr__(self, "eps_v", check_range("phase.contact_params.eps_v", self.eps_v, 0.0, 1.0,
                                                      lo_open=True))
        object.__setattr__(self, "k_n", check_range("phase.contact_params.k_n", self.k_n, 0.0, 1e10,
                                                    lo_open=True))
        object.__setattr__(self, "c_n", check_range("phase.contact_params.c_n", self.c_n, 0.0, 1e8))
        object.__setattr__(self, "k_rot", check_range("phase.contact_params.k_rot", self.k_rot, 0.0, 1e8))
        object.__setattr__(self, "c_rot", check_range("phase.contact_params.c_rot", self.c_rot, 0.0, 1e6))
        object.__setattr__(self, "w_c", check_range("phase.contact_params.w_c", self.w_c, 0.0, 1e-2,
                                                    lo_open=True))
        object.__setattr__(self, "impact_duration", check_range("phase.contact_params.impact_duration",
                                                                self.impact_duration, 0.0, 1.0, lo_open=True))
        object.__setattr__(self, "min_dwell", check_range("phase.contact_params.min_dwell", self.min_dwell,
                                                          0.0, 1.0))
        object.__setattr__(self, "max_contacts", check_int("phase.contact_params.max_contacts",
                                                           self.max_contacts, 1, 1000))


@dataclass(frozen=True)
class Pallet:
    """SF-2a settings of the pallet (plan view, ``bxopt.model.plan_view``).

    gravity: include m g sin(theta_p) along the incline towards the pivot (the thesis's
        Chapter 4 runs neglect it; §4.6.2 includes it).
    walls: lateral offsets (w_left, w_right) of the sidewalls from the pallet centreline,
        m; None means no walls. Contact with them follows the phase's ``contact`` model.
    L_t, L_b: projected toe-to-hip and hip-to-centre lengths in plan, m; None means
        "from the previous phase's end state" (its horizontal projection), or for a first
        phase (L1 + L2 + L3) cos(theta_p) and L4 cos(theta_p) (Table 2-1).
    rest: rest angles of beta1, beta4, rad (the thesis gives none; 0 = the SF-2a start).
    """

    gravity: bool = False
    walls: tuple[float, float] | None = None
    L_t: float | None = None
    L_b: float | None = None
    rest: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.walls is not None:
            object.__setattr__(self, "walls", check_vec("phase.walls", self.walls, 2, 0.0, 1.0, lo_open=True))
        for k in ("L_t", "L_b"):
            if getattr(self, k) is not None:
                object.__setattr__(self, k, check_range(f"phase.{k}", getattr(self, k), -1.0, 1.0))
        if self.L_t is not None and abs(self.L_t) < MIN_PLAN_LEG:
            raise InputError("phase.L_t", f"a plan-view leg shorter than {MIN_PLAN_LEG:g} m is degenerate (the "
                                          f"plan model has no toe-to-hip link), got {self.L_t:g}")
        object.__setattr__(self, "rest", check_vec("phase.rest_deg", self.rest, 2, -math.pi, math.pi))


@dataclass(frozen=True)
class Motion:
    """The pallet's motion law of a turning phase (SF2a: the swing about the vertical
    axis; SF2b: the tip towards vertical), ``bxopt.model.laws.MOTION_LAWS``.

    law: "constant-rate" (a velocity step at each end), "cycloidal", "modified-trapezoid",
        "modified-sine", "3-4-5" or "servo".
    time: motion time, s; None means travel / the phase's omega (resolved by the scenario).
    travel: the pallet's turn, rad; None means SF2b: from its start slope to vertical
        (resolved by the scenario); an SF2a phase needs it.
    coeffs: the servo's Bezier control points c_1..c_m (dimensionless, travel fractions).
    stage: "motion" or "dwell" (set by the simulator for the hold after the stop).
    """

    law: str = "cycloidal"
    time: float | None = None
    travel: float | None = None
    coeffs: tuple[float, ...] = ()
    stage: str = "motion"

    def __post_init__(self) -> None:
        from .model.laws import MOTION_LAWS

        if self.law not in MOTION_LAWS:
            raise InputError("phase.motion.law", f"must be one of {list(MOTION_LAWS)}, got {self.law!r}")
        if self.time is not None:
            object.__setattr__(self, "time", check_range("phase.motion.time", self.time, 0.0, 100.0, lo_open=True))
        if self.travel is not None:
            object.__setattr__(self, "travel", check_range("phase.motion.travel_deg", self.travel, 0.0, math.pi,
                                                           lo_open=True))
        if self.coeffs and MOTION_LAWS[self.law].n_coeffs is not None:
            raise InputError("phase.motion.coeffs", f"only the servo law takes coefficients, not {self.law!r}")
        object.__setattr__(self, "coeffs", check_vec("phase.motion.coeffs", self.coeffs, len(self.coeffs),
                                                     -10.0, 10.0))
        if self.stage not in ("motion", "dwell"):
            raise InputError("phase.motion.stage", f"must be 'motion' or 'dwell', got {self.stage!r}")


@dataclass(frozen=True)
class Line:
    """The processing line: ``birds_per_minute`` (the thesis's 120-180) sets the cycle
    time 60 / birds_per_minute, s, that the summary compares the run's duration with."""

    birds_per_minute: float | None = None

    def __post_init__(self) -> None:
        if self.birds_per_minute is not None:
            object.__setattr__(self, "birds_per_minute", check_range("line.birds_per_minute",
                                                                     self.birds_per_minute, 1.0, 1000.0))

    @property
    def cycle_time(self) -> float | None:
        """60 / birds_per_minute, s (None without a line rate)."""
        return None if self.birds_per_minute is None else 60.0 / self.birds_per_minute


#: Shortest plan-view leg |L_t| of SF-2a, m (L_t = 0 makes the plan model singular).
MIN_PLAN_LEG = 1e-6
#: Shortest phase, s (a shorter one has no output interval to integrate over).
MIN_DURATION = 1e-6


def _shared(cls):
    """A ``default_factory`` giving one instance of the frozen dataclass ``cls`` (its
    defaults validated once, not per scenario; frozen, so the instance can be shared)."""
    box: list = []

    def default():
        if not box:
            box.append(cls())
        return box[0]

    return default


#: The default pallet (a phase's default, and what a non-SF2a phase's pallet must equal).
_DEFAULT_PALLET = _shared(Pallet)


def _kept_hash(obj) -> int:
    """The hash of a frozen dataclass's fields (as the dataclass's own), computed once and
    kept on the object; ``_state`` leaves it out of pickles (other processes hash strings
    with another seed)."""
    h = obj.__dict__.get("_hash")
    if h is None:
        h = hash(tuple(getattr(obj, f.name) for f in fields(obj)))
        object.__setattr__(obj, "_hash", h)
    return h


def _state(obj) -> dict:
    """A pickle's state of a ``_kept_hash`` object: its fields without the kept hash."""
    return {k: v for k, v in obj.__dict__.items() if k != "_hash"}


@dataclass(frozen=True)
class Phase:
    """One function of the machine.

    kind: "F1" (fixed shackle at its slope, finger load), "SF2a" (the pallet turning at
        ``omega`` = omega_y about the vertical axis, plan view) or "SF2b" (shackle turning
        at ``omega`` about Z from the slope it has, up to vertical).
    duration: s; an SF2b phase ends at vertical or after ``duration``, whichever first.
    omega: shackle rate for SF2b, rad/s (> 0).
    initial: the phase's initial joint state; None continues from the previous phase;
        "rest" is the bird's resting posture on the pallet at the start (``bxopt.hybrid.posture``).
    finger: the finger load (F1 only; SF2b has none, as in the thesis).
    contact: the body-shackle contact model and its parameters.
    motion: the pallet's motion law (SF2a, SF2b; ``Motion``); None: the constant rate
        omega from the phase's start on, carried rigidly (the thesis's runs). With a
        motion the pallet starts at rest, runs the law, stops and holds for ``dwell`` s;
        duration is then motion.time + dwell (the scenario resolves it).
    dwell: the hold after the motion's stop, s (with ``motion`` only); None: the default
        ``bxopt.hybrid.cycle.DEFAULT_DWELL`` with a motion, 0 without.
    """

    kind: str
    duration: float
    omega: float = 0.0
    initial: Initial | str | None = None
    finger: Finger = field(default_factory=_shared(Finger))
    name: str = ""
    contact: Contact = field(default_factory=_shared(Contact))
    pallet: Pallet = field(default_factory=_DEFAULT_PALLET)
    motion: Motion | None = None
    dwell: float | None = None

    def __hash__(self) -> int:
        return _kept_hash(self)             # the phase keys several caches a run looks up

    def __getstate__(self) -> dict:
        return _state(self)

    def __post_init__(self) -> None:
        if self.dwell is not None:
            object.__setattr__(self, "dwell", check_range("phase.dwell", self.dwell, 0.0, 100.0))
        elif self.motion is None:
            object.__setattr__(self, "dwell", 0.0)
        if self.motion is not None and self.kind == "F1":
            raise InputError("phase.motion", "an F1 phase has a fixed shackle: no motion law")
        if self.motion is None and self.dwell:
            raise InputError("phase.dwell", "a dwell needs a motion law ([phase.motion])")
        if self.motion is not None and self.motion.time is None and self.omega <= 0:
            raise InputError("phase.motion.time", "give the motion time, or omega > 0 (time = travel / omega)")
        if self.motion is not None and self.motion.time is not None and self.omega:
            raise InputError("phase.omega", "give motion.time or omega (time = travel / omega), not both")
        if self.motion is not None and self.kind == "SF2a" and self.motion.travel is None:
            raise InputError("phase.motion.travel_deg", "an SF2a motion needs its swing angle (> 0 deg)")
        from .hybrid.phases import PHASE_KINDS  # the registry (phase kinds are entries there)

        if self.kind not in PHASE_KINDS:
            raise InputError("phase.kind", f"must be one of {list(PHASE_KINDS)}, got {self.kind!r}")
        object.__setattr__(self, "duration", check_range("phase.duration", self.duration, MIN_DURATION, 100.0))
        object.__setattr__(self, "omega", check_range("phase.omega", self.omega, -100.0, 100.0))
        if self.kind in ("SF2a", "SF2b") and self.omega <= 0 and self.motion is None:
            raise InputError("phase.omega", f"an {self.kind} phase needs omega > 0 rad/s, got {self.omega:g}")
        if self.kind == "SF2a" and self.contact.model == "compliant":
            raise InputError("phase.contact", "SF2a sidewalls take contact = \"rigid\" or \"none\"")
        if self.kind == "SF2a" and self.finger.profile != "none":
            raise InputError("phase.finger", "an SF2a phase has no finger load")
        if isinstance(self.initial, str) and self.initial != "rest":
            raise InputError("phase.initial", f'must be a table or "rest", got {self.initial!r}')
        if self.kind == "SF2a" and isinstance(self.initial, Initial) and (self.initial.phi[1] or self.initial.phi[2]):
            raise InputError("phase.initial.phi_deg", "SF2a takes [beta1, 0, 0, beta4]: it has no hock or knee")
        if self.kind == "F1" and self.omega != 0:
            raise InputError("phase.omega", "an F1 phase has a fixed shackle; omega must be 0")
        if self.kind == "SF2b" and self.finger.profile != "none":
            raise InputError("phase.finger", "an SF2b phase has no finger load (the thesis's SF-2b)")
        if self.kind != "SF2a" and self.pallet is not _DEFAULT_PALLET() and self.pallet != _DEFAULT_PALLET():
            raise InputError("phase.walls", "gravity, walls, L_t, L_b and rest_deg are SF2a settings")
        if not self.name:
            object.__setattr__(self, "name", self.kind)


@dataclass(frozen=True)
class Solver:
    """IDAS settings.

    reltol, abstol: IDAS tolerances (abstol on positions m / angles rad and rates).
    output_dt: largest spacing of the output grid, s (the grid ends exactly at the
        phase's end).
    baumgarte: alpha of the constraint stabilization C'' + 2 alpha C' + alpha^2 C = 0, 1/s.
    max_steps: IDAS step limit per output interval.
    jit: compile the main integrators with the C compiler (~1.3 s each, ~4x faster runs).
    compiled_dae: the DAE backend's integrators call each mode's DAE compiled to C
        (``bxopt.backends.dae_library``: built once per model, 3-6 s, and cached on disk for
        every grid and process; the same numbers, ~1.5x faster DAE runs, ~5x faster forward
        sensitivities; needs a C compiler).
    formulation: "dae" (the constrained Lagrange DAE, IDAS; every phase) or "joint-ode"
        (``bxopt.model.joint_ode``: the free chain as an ODE in the four joint angles, CVODES; used
        for F1/SF2b phases with contact "none", every other phase keeps the DAE) or
        "compiled" (``bxopt.backends.compiled``: every rigid-contact mode as an ODE in the joint angles,
        ``bxopt.model.joint_ode``, integrated by our compiled Dormand-Prince 5(4) with error control
        and event location; the compliant contact keeps the DAE; needs a C compiler).
        With "compiled", max_steps limits the steps of each segment between events.
    max_samples: most output samples of a run (checked up front; memory grows ~1 kB each).
    max_run_steps: most integrator steps of a phase, as estimated up front from the stiffest
        joint's natural frequency (``bxopt.plausibility.estimated_steps``).
    max_wall_s: wall-clock limit of a run, s, checked between phases and between the
        chunks of a long phase; beyond it the run stops with its partial trajectory.
    """

    reltol: float = 1e-8
    abstol: float = 1e-10
    output_dt: float = 1e-3
    baumgarte: float = 20.0
    max_steps: int = 20000
    jit: bool = False
    compiled_dae: bool = False
    formulation: str = "dae"
    max_samples: int = 200_000
    max_run_steps: int = 200_000
    max_wall_s: float = 1800.0

    def __post_init__(self) -> None:
        from .backends import BACKENDS  # the registry (formulations are its entries)

        if self.formulation not in BACKENDS:
            raise InputError("solver.formulation", f"must be one of {list(BACKENDS)}, got {self.formulation!r}")
        if not isinstance(self.jit, bool):
            raise InputError("solver.jit", f"must be true or false, got {self.jit!r}")
        if not isinstance(self.compiled_dae, bool):
            raise InputError("solver.compiled_dae", f"must be true or false, got {self.compiled_dae!r}")
        object.__setattr__(self, "reltol", check_range("solver.reltol", self.reltol, 1e-14, 1e-2))
        object.__setattr__(self, "abstol", check_range("solver.abstol", self.abstol, 1e-16, 1e-2))
        object.__setattr__(self, "output_dt", check_range("solver.output_dt", self.output_dt, 1e-6, 0.1))
        object.__setattr__(self, "baumgarte", check_range("solver.baumgarte", self.baumgarte, 0.0, 1e4))
        object.__setattr__(self, "max_steps", check_int("solver.max_steps", self.max_steps, 10, 10 ** 8))
        object.__setattr__(self, "max_samples", check_int("solver.max_samples", self.max_samples, 2, 10 ** 9))
        object.__setattr__(self, "max_run_steps", check_int("solver.max_run_steps", self.max_run_steps, 1, 10 ** 12))
        object.__setattr__(self, "max_wall_s", check_range("solver.max_wall_s", self.max_wall_s, 0.0, None,
                                                           lo_open=True))


@dataclass(frozen=True)
class Scenario:
    """A whole run: bird, joints, shackle, phases in order, solver, gravity (m/s^2), and
    the neck of the head-swing model (``bxopt.model.head.Neck``; default: Table A-1's rubber
    finger as a 3-inch neck with an assumed 0.05 kg head)."""

    bird: Bird
    joints: Joints
    shackle: Shackle
    phases: tuple[Phase, ...]
    solver: Solver = field(default_factory=_shared(Solver))
    g: float = G_STANDARD
    title: str = ""
    head: Neck = None  # type: ignore[assignment]
    line: Line = field(default_factory=_shared(Line))

    def __hash__(self) -> int:
        return _kept_hash(self)             # a run looks its scenario up in several caches

    def __getstate__(self) -> dict:
        return _state(self)

    def __post_init__(self) -> None:
        if self.head is None:
            object.__setattr__(self, "head", _default_neck())
        if not self.phases:
            raise InputError("phase", "a scenario needs at least one [[phase]]")
        if self.phases[0].initial is None:
            raise InputError("phase[0].initial", "the first phase needs an initial state")
        object.__setattr__(self, "phases", tuple(self.phases))
        object.__setattr__(self, "g", check_range("g", self.g, 0.0, 100.0))
        if self.joints.rest is None:
            ini = self.phases[0].initial
            start = ini.phi if ini is not None and ini != "rest" else None
            rest = rest_angles(self.joints.rest_reading, start, DEFAULT_REST)
            object.__setattr__(self, "joints", _with_rest(self.joints, rest))
        from .hybrid.cycle import resolve_motions

        object.__setattr__(self, "phases", resolve_motions(self.phases, self.shackle.theta))



@lru_cache(maxsize=1)
def _default_neck():
    from .model.head import Neck

    return Neck()


@lru_cache(maxsize=64)
def _with_rest(joints: Joints, rest: tuple) -> Joints:
    """``joints`` with its resolved rest angles (one object per joints and rest: a
    sweep's scenarios share them)."""
    return replace(joints, rest=rest)
