"""Exact derivatives of a run's sampled outputs with respect to design variables.

``DifferentiableRun(base, names)`` simulates the scenario ``base`` at its design (the
event-driven DAE simulator, ``bxopt.simulate``), takes the sequence of mode segments it
went through and builds, along that sequence, one CasADi graph

    graph: (d, tau) -> (y, r, imp, t, T, pull)

d: the design values (``names``, /work/coord/NAMES.md; SI or ``_deg`` as in the TOML),
tau: the event times (phase-local, s), y: the requested channels at every sample,
r: the event residuals (the gap at a touch-down, m; the normal force at a release, N;
or the dwell's end), imp: the average toe forces of the touch-downs' impacts, N, t: the
sample times, T: the phase durations, pull: per touch-down released at once, the contact's
normal force right after its impact (N; < 0 is why simulate releases it).
Each mode segment is one call of the mode's IDAS integrator (the cached one of
``Model.integrator``: calc_ic, suppress_algebraic, ad_weight 0, so its derivatives are
forward sensitivities) on MX symbols, from the segment's start to its event; the
transition between segments is ``bxopt.hybrid.transitions``' touch-down map (the flattening
projection, a Newton rootfinder on the nearest-point KKT system, then the plastic
impact) or its release (the identity). A touch-down whose contact pulls at once (release
dwell 0: simulate releases it at the same instant, a zero-length contact segment) is one
event: its time defined by gap = 0, the touch-down map onto the contact mode, and the
mode the release leads to continues from the post-impact state. The samples are fixed
in normalized time per segment: at the base design they are exactly simulate's samples,
and they move with the event times.

``function`` is the same map with the event times implicit (r(d, tau) = 0 solved by
Newton, derivatives by the implicit-function theorem): a CasADi Function d -> y with a
Jacobian. The optimizer uses ``graph`` with tau as NLP variables; the sensitivity report
uses ``jacobian``. Both are valid near the base design, as long as the sequence of modes
does not change (``same_sequence`` checks a design).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .backends import dae_library
from .config import read_toml, scenario_from_dict
from .design import apply_design, design_value
from .errors import InputError
from .hybrid import transitions
from .hybrid.cycle import stages
from .hybrid.phases import model_spec, pack_params, phase_modes
from .hybrid.posture import rest_coordinates, rest_rootfinder
from .hybrid.rules import REARM_GAP
from .model.side import build_model
from .simulate import simulate

__all__ = ["DifferentiableRun", "apply_design", "design_value", "load_raw", "DEFAULT_CHANNELS"]

#: The channels a run samples unless told otherwise.
DEFAULT_CHANNELS = ("F_toe_x", "F_toe_y", "F_toe_t", "F_toe_n", "gap", "N", "theta")
#: Channels that need the integrated work (not offered: the graph does not carry W).
_W_CHANNELS = {"W_diss", "W_in", "E_res", "W_events"}
#: Added under the impulse's norm, (N s)^2: a derivative where a grazing touch-down's
#: impulse vanishes (0, not NaN); it moves an average impact force by < 1e-10 N.
IMPULSE_FLOOR = 1e-24
#: Shortest mode segment the run differentiates through, s: shorter ones are chatter (a
#: release followed at once by a touch-down), whose sensitivities IDAS cannot start.
MIN_SEGMENT = 1e-6
#: Relative step of the finite-difference check that a design variable enters p affinely,
#: and the tolerance of that check (relative to the entry's scale).
_AFFINE_STEP = 1e-3
_AFFINE_TOL = 1e-7
#: Newton tolerance on the event residuals (m or N), on the step of the event times (s,
#: as simulate's EVENT_T_TOL) and iteration limit of ``evaluate``.
EVENT_NEWTON_TOL = 1e-12
EVENT_STEP_TOL = 1e-10
EVENT_NEWTON_MAXIT = 30



def load_raw(path: str | Path) -> dict:
    """A scenario file's TOML tables (the dict form designs are applied to)."""
    d = read_toml(path)
    scenario_from_dict(d)
    return d


@dataclass
class _Seg:
    phase: int
    mode: str
    t_start: float        # phase-local, at the base design
    t_end: float
    s_grid: np.ndarray    # normalized sample points in [0, 1]
    stage: int = 0        # the motion law's stage (0 the motion, 1 the dwell; 0 without a law)
    after_stop: bool = False   # the segment starts at the motion's stop


class DifferentiableRun:
    """The sampled outputs of a run as CasADi Functions of design values (module doc).

    base: the scenario's dict form (``load_raw``) or a file path; names: design
    variables; channels: the channels to sample (``bxopt.model.side.CHANNELS``, those of
    the work integrals excluded); values: the design to build at (default: the base's);
    compiled_dae: sets the scenario's solver.compiled_dae (None: the scenario's own): the
    simulation and the graph's integrators call each mode's DAE compiled to C
    (``bxopt.backends.dae_library``: built once per model and cached on disk, ~5x faster
    sensitivities, the same numbers; without a C compiler an InputError says so).

    Attributes: ``names``, ``channels``, ``d0`` (design), ``tau0`` (event times at d0,
    phase-local s), ``events`` (per event: phase index, kind, time), ``t0`` (global
    sample times at d0, s), ``sequence`` (every touch-down and release, as (phase index,
    kind), those at once after a touch-down included: ``events`` has one entry per event
    time, i.e. per tau), ``released_at_once`` (per event), ``mode_of_sample``, ``phase_of_sample``, ``impacts``
    (per touch-down: phase index), ``durations`` (d -> phase durations, s, a CasADi
    Function free of integrations), ``residual_kinds`` (per event: "gap" in m, "N" in N,
    "dwell" in s), ``segs`` (the mode segments), ``graph``, ``function``, ``trajectory`` (the
    simulation at d0).
    """

    def __init__(self, base: dict | str | Path, names: list[str] | tuple[str, ...],
                 channels: tuple[str, ...] = DEFAULT_CHANNELS, values: dict[str, float] | None = None,
                 compiled_dae: bool | None = None) -> None:
        raw = load_raw(base) if isinstance(base, (str, Path)) else copy.deepcopy(base)
        raw.setdefault("solver", {})["formulation"] = "dae"     # the DAE is the reference
        if compiled_dae is not None:
            raw["solver"]["compiled_dae"] = compiled_dae
        self.raw = raw
        self.names = tuple(names)
        bad = [c for c in channels if c in _W_CHANNELS]
        if bad:
            raise InputError("channels", f"{', '.join(bad)} need the work integrals, which the graph does not carry")
        self.channels = tuple(channels)
        s0 = scenario_from_dict(raw)
        d0 = {n: design_value(raw, n, s0) for n in self.names}
        if values:
            unknown = set(values) - set(self.names)
            if unknown:
                raise InputError("values", f"{', '.join(sorted(unknown))} not among the design names")
            d0.update(values)
        self.d0 = np.array([d0[n] for n in self.names], dtype=float)
        self.scenario = apply_design(raw, dict(zip(self.names, self.d0)))
        self.compiled_dae = self.scenario.solver.compiled_dae
        starts: list = []
        self.trajectory = simulate(self.scenario, on_phase_start=starts.append)
        self._starts = starts
        self._segments()
        self._build()
        self._cache: tuple | None = None
        self.function = _ImplicitFunction(self)

    # ------------------------------------------------------------------ structure
    def _segments(self) -> None:
        sc, tr = self.scenario, self.trajectory
        segs: list[_Seg] = []
        events: list[tuple[int, str, float]] = []
        sequence: list[tuple[int, str]] = []
        self.contact_mode: list[str] = []
        self.released_at_once: list[bool] = []
        self.residual_shift: list[float] = []
        for k, ph in enumerate(sc.phases):
            sel = np.flatnonzero(tr.phase == ph.name)
            tg = tr.t[sel]
            t_loc = tg - tg[0]
            evs = [e for e in tr.events if e["phase"] == ph.name and e["kind"] in ("touchdown", "release")]
            if evs and evs[0]["kind"] == "release" and evs[0]["t"] == float(tg[0]):
                raise InputError("scenario", f"phase {ph.name}: the phase starts in contact with a normal force "
                                             "that pulls (released at its start); such a start is not in the "
                                             "differentiable run yet")
            # located events: a touch-down whose contact pulls at once is released at the same
            # instant (release dwell 0, bxopt.hybrid.rules.Book.transition): one event, the touch-down's
            # map onto the contact mode, then the mode the release leads to; no segment between
            located: list[tuple[dict, dict | None]] = []
            i = 0
            while i < len(evs):
                e = evs[i]
                nxt = evs[i + 1] if i + 1 < len(evs) else None
                if e["kind"] == "touchdown" and nxt is not None and nxt["kind"] == "release" and nxt["t"] == e["t"]:
                    located.append((e, nxt))
                    i += 2
                else:
                    located.append((e, None))
                    i += 1
            # the motion law's stop (bxopt.hybrid.cycle: motion, stop, dwell) is a boundary
            # too, at the motion time (a design value, not an event time)
            stops = [e for e in tr.events if e["phase"] == ph.name and e["kind"] == "motion_stop"]
            marks = sorted([(e["t"], 0, e, rel) for e, rel in located] + [(e["t"], 1, e, None) for e in stops],
                           key=lambda m: (m[0], m[1]))
            cuts = np.flatnonzero(np.diff(tg) == 0.0) + 1       # a located event duplicates its time
            if len(cuts) != len(marks):
                raise InputError("scenario", f"phase {ph.name}: {len(marks)} located events and stops but "
                                             f"{len(cuts)} segment boundaries in the trajectory")
            mode = self._starts[k].mode
            stage, after_stop = 0, False
            bounds = np.r_[0, cuts, len(tg)]
            for j in range(len(bounds) - 1):
                tt = t_loc[bounds[j]:bounds[j + 1]]
                ta, tb = float(tt[0]), float(tt[-1])
                segs.append(_Seg(k, mode, ta, tb, (tt - ta) / (tb - ta), stage, after_stop))
                after_stop = False
                if j >= len(marks):
                    continue
                _, is_stop, e, rel = marks[j]
                if is_stop:
                    stage, after_stop = stage + 1, True
                    mode = phase_modes(ph)[0] if e.get("released") else mode
                    continue
                events.append((k, e["kind"], e["t"] - float(tg[0])))
                # a touch-down back into the mode a release just left, before the re-arm gap
                # was reached, fires on a penetration of REARM_GAP (bxopt.hybrid.rules)
                self.residual_shift.append(REARM_GAP if e["kind"] == "touchdown"
                                           and e.get("gap_at_event_m", 0.0) < -0.5 * REARM_GAP else 0.0)
                self.contact_mode.append(e["mode"])
                self.released_at_once.append(rel is not None)
                sequence.append((k, e["kind"]))
                if rel is not None:
                    sequence.append((k, "release"))
                mode = e["mode"] if rel is None else rel["mode"]
        short = [sg for sg in segs if sg.t_end - sg.t_start < MIN_SEGMENT]
        if short:
            sg = short[0]
            raise InputError("scenario", f"phase {sc.phases[sg.phase].name}: a {sg.mode} segment of "
                                         f"{sg.t_end - sg.t_start:.2g} s at t = {sg.t_start:.6g} s (events chatter: "
                                         f"{len(events)} events); such a sequence is not differentiable")
        self.segs = segs
        self.events = events
        self.sequence = sequence
        self.tau0 = np.array([e[2] for e in events], dtype=float)

    def _affine(self, k: int):
        """p of phase k's models (per stage of a motion law), its duration, omega and stage
        durations as affine maps of d (checked)."""
        sc = self.scenario
        ph0 = sc.phases[k]
        models = {m: build_model(model_spec(sc, ph0, m)) for m in phase_modes(ph0)}

        if ph0.kind == "SF2a" and (ph0.pallet.L_t is None or ph0.pallet.L_b is None):
            raise InputError(f"phase[{k}].L_t", "the differentiable run needs L_t and L_b given for an SF2a phase")

        def vec(d):
            s = apply_design(self.raw, dict(zip(self.names, d)))
            ph = s.phases[k]
            plan = (ph.pallet.L_t, ph.pallet.L_b) if ph.kind == "SF2a" else None
            sts = stages(ph) if ph.motion is not None else [(ph, ph.duration)]
            out = [np.array([ph.duration, ph.omega, ph.contact.impact_duration, ph.contact.min_dwell]),
                   np.array([T for _, T in sts])]
            for i, (st, _) in enumerate(sts):   # theta0 = 0: the entry then holds the stage's offset
                for m in models.values():
                    pk = pack_params(m, s, st, 0.0, 1.0, slope=s.shackle.theta, plan=plan)
                    if i == 0 and ph.motion is not None and ph.motion.law == "constant-rate":
                        pk[m.index("omega")] = 0.0      # travel / time: set in the graph (not affine)
                    out.append(pk)
            return np.concatenate(out)

        v0 = vec(self.d0)
        J = np.zeros((v0.size, self.d0.size))
        for j, n in enumerate(self.names):
            h = _AFFINE_STEP * max(1.0, abs(self.d0[j]))
            e = np.zeros_like(self.d0)
            e[j] = h
            try:                     # one-sided (a value at its range's end, e.g. a start at 0)
                v1, v2 = vec(self.d0 + e), vec(self.d0 + 2 * e)
            except InputError:
                v1, v2 = vec(self.d0 - e), vec(self.d0 - 2 * e)
                h = -h
            fwd, bwd = (v2 - v1) / h, (v1 - v0) / h
            scale = np.maximum(np.abs(v0), 1.0)
            if np.any(np.abs(fwd - bwd) * abs(h) > _AFFINE_TOL * scale):
                raise InputError(n, "enters the model nonlinearly; the differentiable run supports design "
                                    "variables that enter the parameters affinely (D, omega, durations, finger, "
                                    "mu, joint constants)")
            J[:, j] = 0.5 * (fwd + bwd)
        return models, v0, J

    # ------------------------------------------------------------------ graph
    def _build(self) -> None:
        sc, sol = self.scenario, self.scenario.solver
        nd, ne = self.d0.size, self.tau0.size
        d = ca.MX.sym("d", nd)
        tau = ca.MX.sym("tau", ne)
        dd = d - ca.DM(self.d0)
        ys: list[list] = [[] for _ in self.channels]
        tglob: list = []
        resid: list = []
        imps: list = []
        pulls: list = []                   # the contact's normal force after an at-once release's impact
        self.mode_of_sample: list[str] = []
        self.phase_of_sample: list[int] = []
        self.impacts: list[int] = []
        self.residual_kinds: list[str] = []
        self.phase_T: list = []
        slope = ca.MX(sc.shackle.theta) + self._shift(dd, "shackle.theta_deg", math.pi / 180)
        yaw = ca.MX(0.0)
        t_glob0 = ca.MX(0.0)
        ie = 0
        prev = None                        # (end state, was SF-2a, pallet rate) of the previous phase
        x_side = None                      # the last side-plane (XY) phase's end state
        for k, ph in enumerate(sc.phases):
            models, v0, J = self._affine(k)
            vk = ca.DM(v0) + ca.mtimes(ca.DM(J), dd)
            dur, omg, imp_dur, dwell = vk[0], vk[1], vk[2], vk[3]
            n_st = len(stages(ph)) if ph.motion is not None else 1
            T_st = [vk[4 + i] for i in range(n_st)]
            xz = ph.kind == "SF2a"
            theta0 = yaw if xz else slope
            if ph.kind == "SF2b" and ph.motion is None:   # phase_duration: at vertical if that comes first
                T = ca.fmin(dur, (math.pi / 2 - theta0) / omg)
                T_st = [T]
            else:
                T = dur
            self.phase_T.append(T)
            off = 4 + n_st
            pvec: list[dict[str, ca.MX]] = []          # per stage: mode -> p (theta0 = 0)
            for _ in range(n_st):
                pv: dict[str, ca.MX] = {}
                for m, model in models.items():
                    n = len(model.names)
                    pv[m] = vk[off:off + n]
                    off += n
                pvec.append(pv)
            st_off = [ca.MX(0.0)]                       # the stages' phase-local starts
            for i in range(1, n_st):
                st_off.append(st_off[-1] + T_st[i - 1])

            rate = None                                 # the constant-rate law's omega = travel / time
            if ph.motion is not None and ph.motion.law == "constant-rate":
                rate = self._travel(k, dd) / T_st[0]

            def pstage(i, m, t_a, t_b, models=models, pvec=pvec, theta0=theta0, yaw=yaw, slope=slope, rate=rate):
                """p of stage i in mode m over its stage-local [t_a, t_b]."""
                model = models[m]
                pv = pvec[i][m]
                th0 = theta0 + pv[model.index("theta0")]
                over = {"omega": rate} if (i == 0 and rate is not None) else {}
                return self._with(model, pv, T=t_b - t_a, t_off=t_a, theta0=th0, yaw=yaw, theta_p=slope, **over)

            segs = [sg for sg in self.segs if sg.phase == k]
            t_a = ca.MX(0.0)                            # stage-local
            x = None
            t_touch = None
            theta_end = None
            for j, sg in enumerate(segs):
                model = models[sg.mode]
                i_st = sg.stage
                last_in_stage = j == len(segs) - 1 or segs[j + 1].stage != i_st
                t_b = T_st[i_st] if last_in_stage else tau[ie] - st_off[i_st]
                if sg.after_stop:
                    t_a = ca.MX(0.0)
                p = pstage(i_st, sg.mode, t_a, t_b)
                if x is None:
                    x = self._start(k, model, p, sg.mode, prev, x_side, omg, yaw, pvec[0]["free"], theta0, slope)
                elif sg.after_stop:
                    # the motion's stop: the plastic map onto the dwell's constraints (simulate's
                    # motion_stop; a stop that would pull the lying body released it: free mode)
                    x = transitions.impact(model)(x, p, 0.0)[0]
                z0 = model.z_init(x, p, 0.0)
                Fi = self._integrator(model, sg, sol, ca.Function("start", [d, tau], [x, z0, p]))
                r = Fi(x0=x, z0=z0, p=p)
                X = ca.horzcat(x, r["xf"])
                n = len(sg.s_grid)
                S = ca.DM(sg.s_grid).T
                Z = model.z_init.map(n)(X, ca.repmat(p, 1, n), S)
                Y = model.out.map(n)(X, Z, ca.repmat(p, 1, n), S, ca.DM.zeros(2, n))
                for c, name in enumerate(self.channels):
                    ys[c].append(Y[model.channel_names.index(name), :].T)
                tglob.append(t_glob0 + st_off[i_st] + t_a + (t_b - t_a) * ca.DM(sg.s_grid))
                self.mode_of_sample += [sg.mode] * n
                self.phase_of_sample += [k] * n
                if "theta" in model.channel_names:
                    # the shackle's (pallet's) angle at the phase's end: a function of p and
                    # time only (its motion law), evaluated without the state and with the
                    # whole (last) stage as the interval, so that the phase durations below
                    # depend on neither the integrations nor the switching times
                    pw = pstage(n_st - 1, sg.mode, ca.MX(0.0), T_st[n_st - 1])
                    theta_end = model.out(ca.DM.zeros(model.nx), ca.DM.zeros(model.nz), pw, 1.0,
                                          ca.DM.zeros(2))[model.channel_names.index("theta")]
                x_end = X[:, n - 1]
                if j == len(segs) - 1:
                    break
                if last_in_stage:                   # the next segment starts at the stop
                    x = x_end
                    continue
                kind = self.events[ie][1]
                target = self.contact_mode[ie]           # the touch-down's mode (the next segment's,
                if kind == "touchdown":                   # unless the contact is released at once)
                    i_ind = [e[0] for e in model.events].index("touchdown")
                    resid.append(model.indicator(x_end, p, 1.0)[i_ind] + self.residual_shift[ie])
                    self.residual_kinds.append("gap")
                    new = models[target]
                    pn = pstage(i_st, target, t_b, T_st[i_st])
                    x, lam = self._touchdown(new, x_end, pn)
                    imps.append(ca.sqrt(ca.sumsqr(lam[0:2]) + IMPULSE_FLOOR) / imp_dur)
                    self.impacts.append(k)
                    t_touch = t_b
                    if self.released_at_once[ie]:
                        # simulate releases the contact at once because its normal force pulls
                        # right after the impact (bxopt.hybrid.rules.Book): that force, N
                        i_rel = [e[0] for e in new.events].index("release")
                        pulls.append(new.indicator(x, pn, 0.0)[i_rel])
                else:
                    i_ind = [e[0] for e in model.events].index("release")
                    t_rel = self.events[ie][2]
                    t_dw = (self._event_time(ie - 1) + ph.contact.min_dwell) if ie > 0 else None
                    if t_touch is not None and t_dw is not None and abs(t_rel - t_dw) < 1e-9:
                        resid.append(t_b - t_touch - dwell)        # released when the dwell ends
                        self.residual_kinds.append("dwell")
                    else:
                        resid.append(model.indicator(x_end, p, 1.0)[i_ind])
                        self.residual_kinds.append("N")
                    x = x_end
                t_a = t_b
                ie += 1
            if theta_end is not None:
                if xz:
                    yaw = theta_end
                else:
                    slope = theta_end
            prev = (x_end, xz, self._end_rate(ph, omg, rate))
            if not xz:
                x_side = x_end
            t_glob0 = t_glob0 + T
        y = ca.vertcat(*[ca.vertcat(*c) for c in ys])
        self.n_samples = int(sum(len(sg.s_grid) for sg in self.segs))
        self.t0 = np.asarray(self.trajectory.t, dtype=float).copy()
        self.graph = ca.Function("run_graph", [d, tau], [y, ca.vertcat(*resid) if resid else ca.MX(0, 1),
                                                          ca.vertcat(*imps) if imps else ca.MX(0, 1),
                                                          ca.vertcat(*tglob), ca.vertcat(*self.phase_T),
                                                          ca.vertcat(*pulls) if pulls else ca.MX(0, 1)],
                                 ["d", "tau"], ["y", "r", "imp", "t", "T", "pull"])
        #: d -> the phases' durations, s (no integration: the cycle-time check uses it)
        self.durations = ca.Function("durations", [d], [ca.vertcat(*self.phase_T)], ["d"], ["T"])
        self.mode_of_sample = np.array(self.mode_of_sample)
        self.phase_of_sample = np.array(self.phase_of_sample)
        self._fwd = self.graph.forward(nd + ne)

    def _start(self, k: int, model, p, mode: str, prev, x_side, omg, yaw, p_free, theta0, slope):
        """A phase's start state, as ``simulate``'s start maps (``bxopt.hybrid.start``,
        ``bxopt.hybrid.transitions``): its ``initial`` state or its resting posture (the
        root of the reduced equations at rest, a Newton rootfinder of p: differentiable by
        the implicit-function theorem); or the previous phase's end (XY -> XY: the change of
        the pallet's rate superposed as a rigid rotation; XY -> SF-2a: the chain projected
        on the horizontal; SF-2a -> XY: the last side-plane configuration at rest, carried
        by the pallet), flattened onto a contact mode's constraints and mapped by the
        plastic impact. A phase with a motion law starts with the pallet at rest."""
        ph = self.scenario.phases[k]
        moving = ph.motion is not None
        nq = model.nq
        if ph.initial == "rest":
            x0 = self._rest_start(k, model, p, mode, p_free, theta0, slope)
            if not moving:
                return x0
        elif ph.initial is not None:
            x0 = model.init(ca.DM(ph.initial.phi), ca.DM(ph.initial.dphi), self._at_rest(model, p, ph))
            if not moving:
                return x0
        else:
            x_prev, prev_xz, omg_prev = prev
            if ph.kind == "SF2a" and not prev_xz:
                xi = model.init(ca.DM.zeros(4), ca.DM.zeros(4), self._at_rest(model, p, ph))
                x0 = transitions.plan_start(nq, x_prev.shape[0] // 2)(xi, x_prev, yaw)
            elif ph.kind != "SF2a" and prev_xz:
                x0 = transitions.corotation(nq)(ca.vertcat(x_side[:nq], ca.MX.zeros(nq)), 0.0 if moving else omg)
            elif ph.kind != "SF2a" and not moving:
                x0 = transitions.corotation(nq)(x_prev, omg - omg_prev)
            else:
                x0 = x_prev
        if mode in ("slide", "wall_left", "wall_right"):
            x0 = transitions.flatten(model)(x0, p, 0.0)
        return transitions.impact(model)(x0, p, 0.0)[0]

    def _rest_start(self, k: int, model, p, mode: str, p_free, theta0, slope):
        """The resting posture's start state: the posture's reduced coordinates as the root
        of the mode's equations at rest (``bxopt.hybrid.posture``'s Newton rootfinder, p with
        the pallet held still), from simulate's posture at the base design."""
        st = self._starts[k]
        ph = self.scenario.phases[k]
        spec = model_spec(self.scenario, ph, mode)
        rf = rest_rootfinder(spec)
        idx = list(rest_coordinates(spec))
        phi0 = ca.DM(np.asarray(st.x0, dtype=float)[idx])
        free = build_model(model_spec(self.scenario, ph, "free"))
        pr = self._with(free, p_free, T=self.phase_T[k], t_off=0.0,
                        theta0=theta0 + p_free[free.index("theta0")], yaw=0.0, theta_p=slope)
        pr = self._with(free, pr, omega=0.0)            # the pallet held still
        phi = rf(phi0, pr)
        ang = ca.vertcat(phi[0], 0.0, 0.0, phi[1]) if len(idx) == 2 else phi
        return model.init(ang, ca.DM.zeros(4), self._at_rest(model, p, ph))

    @staticmethod
    def _at_rest(model, p, ph):
        """p with the pallet at rest at the phase's start (``bxopt.hybrid.start.at_rest``:
        the constant-rate law's omega = 0; the other laws start at rest by themselves)."""
        if ph.motion is None or ph.motion.law != "constant-rate":
            return p
        return DifferentiableRun._with(model, p, omega=0.0)

    @staticmethod
    def _end_rate(ph, omg, rate):
        """The pallet's rate at the phase's end (``bxopt.hybrid.start.end_rate``), rad/s."""
        m = ph.motion
        if m is None:
            return omg
        return rate if (m.law == "constant-rate" and not ph.dwell) else 0.0

    def _travel(self, k: int, dd):
        """Phase k's motion travel, rad, as a function of the design's change dd."""
        name = f"phase[{k}].motion.travel_deg"
        return ca.MX(self.scenario.phases[k].motion.travel) + self._shift(dd, name, math.pi / 180)

    def _integrator(self, model, sg: _Seg, sol, start: ca.Function):
        """The segment's IDAS integrator: with IDACalcIC, or without it where IDACalcIC
        fails at the base design (``bxopt.backends.idas.integrate`` retries the same way)."""
        x0, z0, p0 = start(self.d0, self.tau0)
        integ = dae_library.with_library(model) if self.compiled_dae else model
        for calc_ic in (True, False):
            F = integ.integrator(tuple(sg.s_grid), sol.reltol, sol.abstol, sol.max_steps, sol.jit, calc_ic=calc_ic)
            try:
                F(x0=x0, z0=z0, p=p0)
                return F
            except RuntimeError:
                continue
        raise InputError("scenario", f"phase {self.scenario.phases[sg.phase].name}: IDAS fails on the {sg.mode} "
                                     f"segment from t = {sg.t_start:.6g} s at the base design")

    def _event_time(self, i: int) -> float:
        return self.events[i][2]

    def _shift(self, dd, name: str, scale: float):
        if name in self.names:
            return scale * dd[self.names.index(name)]
        return ca.MX(0.0)

    @staticmethod
    def _with(model, pv, **over):
        parts = [pv[i] for i in range(len(model.names))]
        for n, v in over.items():
            if n in model.names:
                parts[model.index(n)] = v
        return ca.vertcat(*parts)

    @staticmethod
    def _touchdown(new, x_ev, pn):
        """The touch-down map onto ``new``'s constraints (``bxopt.hybrid.transitions.touchdown``:
        flattening by Newton on the nearest-point KKT system, then the plastic impact), at
        normalized time 0 of ``pn``: (state after, impulses)."""
        _, xp, lam, _ = transitions.touchdown(new)(x_ev, pn, 0.0)
        return xp, lam

    # ------------------------------------------------------------------ evaluation
    def split(self, y: np.ndarray) -> dict[str, np.ndarray]:
        """The flat output vector as channel -> samples."""
        y = np.asarray(y, dtype=float).ravel()
        n = self.n_samples
        return {c: y[i * n:(i + 1) * n] for i, c in enumerate(self.channels)}

    def _solve_tau(self, d: np.ndarray) -> np.ndarray:
        tau = self.tau0.copy()
        ne = tau.size
        if ne == 0:
            return tau
        fw = self.graph.forward(ne)
        for _ in range(EVENT_NEWTON_MAXIT):
            out = self.graph(d, tau)
            r = np.asarray(out[1]).ravel()
            if np.max(np.abs(r)) < EVENT_NEWTON_TOL:
                return tau
            seeds = fw(d, tau, *out, ca.DM.zeros(d.size, ne), ca.DM.eye(ne))
            Rt = np.asarray(seeds[1]).reshape(ne, ne, order="F") if ne > 1 else np.asarray(seeds[1]).reshape(1, 1)
            step = np.linalg.solve(Rt, -r)
            tau = tau + step
            if np.max(np.abs(step)) < EVENT_STEP_TOL:
                return tau
        raise RuntimeError(f"event times did not converge (|r| = {np.max(np.abs(r)):.2e})")

    def evaluate(self, values: np.ndarray | None = None, jacobian: bool = False) -> dict:
        """At design ``values`` (default d0): y (flat), tau, imp, t (global sample times),
        T (phase durations); with ``jacobian`` also dy, dtau, dimp, dt, dT (d/d values,
        columns in ``names`` order), by forward sensitivities and the implicit-function
        theorem on the event residuals."""
        d = self.d0.copy() if values is None else np.asarray(values, dtype=float).ravel()
        key = (d.tobytes(), jacobian)
        if self._cache is not None and self._cache[0] in (key, (d.tobytes(), True)):
            return self._cache[1]
        tau = self._solve_tau(d)
        out = self.graph(d, tau)
        res = {n: np.asarray(v).ravel() for n, v in zip(("y", "r", "imp", "t", "T", "pull"), out)}
        res["tau"] = tau
        if jacobian:
            nd, ne = d.size, tau.size
            seeds = self._fwd(d, tau, *out, ca.horzcat(ca.DM.eye(nd), ca.DM.zeros(nd, ne)),
                              ca.horzcat(ca.DM.zeros(ne, nd), ca.DM.eye(ne)))
            Jf = [np.asarray(s).reshape(-1, nd + ne) for s in seeds]
            Rd, Rt = Jf[1][:, :nd], Jf[1][:, nd:]
            dtau = -np.linalg.solve(Rt, Rd) if ne else np.zeros((0, nd))
            res["dtau"] = dtau
            for n, Jo in zip(("y", "imp", "t", "T", "pull"), (Jf[0], Jf[2], Jf[3], Jf[4], Jf[5])):
                res["d" + n] = Jo[:, :nd] + Jo[:, nd:] @ dtau
        self._cache = (key, res)
        return res

    def graph_jacobian(self, d: np.ndarray, tau: np.ndarray) -> list[np.ndarray]:
        """The graph's outputs' Jacobians w.r.t. [d, tau] at (d, tau), tau held explicit (one
        forward pass with nd + ne seeds): per output (y, r, imp, t, T), rows x (nd + ne)."""
        d, tau = np.asarray(d, dtype=float).ravel(), np.asarray(tau, dtype=float).ravel()
        nd, ne = d.size, tau.size
        out = self.graph(d, tau)
        seeds = self._fwd(d, tau, *out, ca.horzcat(ca.DM.eye(nd), ca.DM.zeros(nd, ne)),
                          ca.horzcat(ca.DM.zeros(ne, nd), ca.DM.eye(ne)))
        return [np.asarray(sd).reshape(-1, nd + ne) for sd in seeds]

    def jacobian(self, values: np.ndarray | None = None) -> np.ndarray:
        """d y / d values (samples x design), at ``values`` (default d0)."""
        return self.evaluate(values, jacobian=True)["dy"]

    def same_sequence(self, values: np.ndarray) -> bool:
        """Whether a simulation at ``values`` goes through the same events as at d0."""
        tr = simulate(apply_design(self.raw, dict(zip(self.names, values))))
        seq = [(e["phase"], e["kind"]) for e in tr.events if e["kind"] in ("touchdown", "release")]
        return seq == [(self.scenario.phases[k].name, kind) for k, kind in self.sequence]


class DenseCallback(ca.Callback):
    """A CasADi Function of one dense column x (``n_in``) to one dense column (``n_out``)
    computed in Python: ``value(x)`` and its Jacobian ``jacobian_at(x)`` (n_out x n_in),
    which CasADi's derivatives (IPOPT's, ``ca.jacobian``) use. Subclasses set the sizes
    before ``construct``."""

    n_in: int
    n_out: int

    def value(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def jacobian_at(self, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.n_in, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.n_out, 1)

    def eval(self, arg):
        return [ca.DM(self.value(np.asarray(arg[0], dtype=float).ravel()))]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _DenseJacobian(self, name, opts)
        return self._jac


class _DenseJacobian(ca.Callback):
    """(x, out) -> the owner's ``jacobian_at(x)``."""

    def __init__(self, owner: DenseCallback, name: str, opts: dict) -> None:
        ca.Callback.__init__(self)
        self.owner = owner
        self.construct(name, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.owner.n_in, 1) if i == 0 else ca.Sparsity.dense(self.owner.n_out, 1)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self.owner.n_out, self.owner.n_in)

    def eval(self, arg):
        return [ca.DM(self.owner.jacobian_at(np.asarray(arg[0], dtype=float).ravel()))]


class _ImplicitFunction(DenseCallback):
    """d -> y with the event times solved implicitly; Jacobian by ``evaluate``."""

    def __init__(self, run: DifferentiableRun, name: str = "run") -> None:
        DenseCallback.__init__(self)
        self.run = run
        self.n_in = run.d0.size
        self.n_out = run.n_samples * len(run.channels)
        self._jac = None
        self.construct(name, {})

    def value(self, x: np.ndarray) -> np.ndarray:
        return self.run.evaluate(x)["y"]

    def jacobian_at(self, x: np.ndarray) -> np.ndarray:
        return self.run.jacobian(x)
