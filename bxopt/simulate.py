"""IDAS set-up, consistent initialization and the phase loop -> Trajectory.

``simulate(scenario)`` is a pure function from parameters to results: it builds (or
takes from the cache) one model per structural spec, packs every number into the
integrator's parameter vector p, and runs the phases in order.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from .dynamics import CHANNELS, Model, ModelSpec, build_model
from .errors import InputError, SolverError
from .params import Phase, Scenario
from .results import PhaseInfo, Trajectory, concat

#: Tolerances of the check of a given J5 / phi_e against the forward kinematics:
#: tables print J5 to 1 mm and angles to 0.01 deg, so 2 mm and 0.5 deg are generous.
J5_CHECK_TOL = 2e-3
PHIE_CHECK_TOL = math.radians(0.5)


def model_spec(scenario: Scenario, phase: Phase) -> ModelSpec:
    """The structural spec a phase needs."""
    f = phase.finger
    if f.profile == "table":
        return ModelSpec(joint_law=scenario.joints.law, finger="table", n_table=len(f.times))
    return ModelSpec(joint_law=scenario.joints.law)


def phase_duration(phase: Phase, theta0: float) -> float:
    """Simulated duration, s: SF2b stops at vertical (theta = 90 deg) if that comes first."""
    if phase.kind == "SF2b":
        if theta0 >= math.pi / 2:
            raise InputError("phase.kind", f"SF2b needs the shackle below vertical at its start, it is at "
                                           f"{math.degrees(theta0):.3g} deg")
        return min(phase.duration, (math.pi / 2 - theta0) / phase.omega)
    return phase.duration


def pack_params(model: Model, scenario: Scenario, phase: Phase, theta0: float, T: float,
                ) -> np.ndarray:
    """The parameter vector p of ``model`` for one phase (SI units)."""
    b, j, f = scenario.bird, scenario.joints, phase.finger
    vals = {"T": T, "D": scenario.shackle.D, "theta0": theta0, "omega": phase.omega,
            "g": scenario.g, "alpha": scenario.solver.baumgarte, "phi5": b.phi5, "blend": j.blend,
            "F_dir": f.direction, "F_dX": f.lever[0], "F_dY": f.lever[1]}
    for i in range(4):
        vals[f"m{i + 1}"] = b.m[i]
        vals[f"L{i + 1}"] = b.L[i]
        vals[f"I{i + 1}"] = b.I[i]
        vals[f"k{i + 1}"] = j.k[i]
        vals[f"c{i + 1}"] = j.damping[i]
        vals[f"rest{i + 1}"] = j.rest[i]
    if model.spec.finger == "table":
        for n, (tt, vv) in enumerate(zip(f.times, f.values)):
            vals[f"F_t{n}"] = tt
            vals[f"F_v{n}"] = vv
    else:
        peak = f.peak if f.profile == "half-sine" else 0.0
        vals.update(F_peak=peak, F_start=f.start, F_dur=f.duration)
    return np.array([vals[n] for n in model.names], dtype=float)


def output_grid(T: float, dt: float) -> np.ndarray:
    """Normalized grid s in [0, 1] with spacing <= dt / T, ending exactly at 1."""
    n = max(1, int(math.ceil(T / dt - 1e-9)))
    return np.linspace(0.0, 1.0, n + 1)


def _check_initial(phase: Phase, idx: int, x0: np.ndarray) -> None:
    ini = phase.initial
    if ini.J5 is not None:
        d = float(np.hypot(*(x0[2:4] - np.asarray(ini.J5))))
        if d > J5_CHECK_TOL:
            raise InputError(
                f"phase[{idx}].initial.J5",
                f"({ini.J5[0]:.4g}, {ini.J5[1]:.4g}) m is {d * 1e3:.1f} mm from the forward kinematics "
                f"of the given angles ({x0[2]:.4g}, {x0[3]:.4g}) m; allowed {J5_CHECK_TOL * 1e3:.0f} mm "
                "(drop J5 or correct phi)")
    if ini.phi_e is not None:
        d = abs(float(x0[7]) - ini.phi_e)
        if d > PHIE_CHECK_TOL:
            raise InputError(
                f"phase[{idx}].initial.phi_e",
                f"{math.degrees(ini.phi_e):.4g} deg disagrees with (2-16b) of the given angles "
                f"({math.degrees(float(x0[7])):.4g} deg) by more than "
                f"{math.degrees(PHIE_CHECK_TOL):.1f} deg (drop phi_e, or correct phi or bird.phi5)")


def integrate(model: Model, p: np.ndarray, x0: np.ndarray, grid: np.ndarray, reltol: float,
              abstol: float, max_steps: int = 20000) -> dict:
    """One IDAS run over the normalized grid. Returns x, z, W (quadratures) at every grid
    point (shape (n, .)) and the solver statistics. Raises RuntimeError on IDAS failure."""
    F = model.integrator(tuple(grid), reltol, abstol, max_steps)
    z0 = np.asarray(model.z_init(x0, p, grid[0])).ravel()
    t0 = time.perf_counter()
    r = F(x0=x0, z0=z0, p=p)
    wall = time.perf_counter() - t0
    X = np.hstack([x0[:, None], np.asarray(r["xf"])])
    Z = np.hstack([z0[:, None], np.asarray(r["zf"])])
    W = np.hstack([np.zeros((2, 1)), np.asarray(r["qf"])])
    st = F.stats()
    stats = {"wall_s": wall, "nsteps": int(st.get("nsteps", 0)), "nfevals": int(st.get("nfevals", 0)),
             "nlinsetups": int(st.get("nlinsetups", 0)), "netfails": int(st.get("netfails", 0))}
    return {"x": X.T, "z": Z.T, "W": W.T, "stats": stats}


def _integrate_partial(model, p, x0, grid, reltol, abstol, max_steps, n_seg=16):
    """After a failure: integrate segment by segment to keep what succeeds.

    Returns (result up to the last good grid point, time fraction where it failed).
    """
    edges = np.unique(np.linspace(0, len(grid) - 1, n_seg + 1).astype(int))
    xs, zs, ws = [x0[None, :]], [np.asarray(model.z_init(x0, p, grid[0])).ravel()[None, :]], [np.zeros((1, 2))]
    x = x0
    wacc = np.zeros(2)
    for a, b in zip(edges[:-1], edges[1:]):
        try:
            r = integrate(model, p, x, grid[a:b + 1], reltol, abstol, max_steps)
        except RuntimeError:
            return {"x": np.vstack(xs), "z": np.vstack(zs), "W": np.vstack(ws)}, grid[a], grid[b]
        xs.append(r["x"][1:])
        zs.append(r["z"][1:])
        ws.append(r["W"][1:] + wacc)
        wacc = wacc + r["W"][-1]
        x = r["x"][-1]
    return {"x": np.vstack(xs), "z": np.vstack(zs), "W": np.vstack(ws)}, grid[-1], grid[-1]


def _channels(model: Model, p, grid, res) -> dict[str, np.ndarray]:
    """Channels at the output points. z (accelerations, multipliers) is recomputed from x
    by the exact KKT solve rather than taken from IDAS's interpolant, so the reported
    forces satisfy the equations of motion of the reported state to round-off."""
    n = res["x"].shape[0]
    P = np.tile(p[:, None], (1, n))
    S = grid[None, :n]
    Zx = model.z_init.map(n)(res["x"].T, P, S)
    Y = np.asarray(model.out.map(n)(res["x"].T, Zx, P, S, res["W"].T))
    return {name: Y[j] for j, name in enumerate(CHANNELS)}


def _phase_trajectory(model, p, grid, res, phase, t_start, T, w_offset, stats, scenario_dict):
    ch = _channels(model, p, grid, res)
    E = ch["T"] + ch["V"]
    ch["E_res"] = E - E[0] + ch["W_diss"] - ch["W_in"]
    ch["W_diss"] = ch["W_diss"] + w_offset[0]
    ch["W_in"] = ch["W_in"] + w_offset[1]
    n = len(ch["T"])
    t = t_start + T * grid[:n]
    info = PhaseInfo(phase.name, phase.kind, float(t[0]), float(t[-1]), stats)
    units = dict(CHANNELS, E_res="J")
    return Trajectory(t, np.array([phase.name] * n), ch, units, [info], scenario=scenario_dict)


def simulate(scenario: Scenario, *, progress: Callable[[str], None] | None = None) -> Trajectory:
    """Simulate all phases of ``scenario`` in order.

    Each phase starts from its ``initial`` state, or else from the previous phase's end
    (joint angles and joint rates kept; the shackle slope continues). Raises
    InputError for inconsistent initial data and SolverError (with ``partial``) when
    IDAS fails.
    """
    from .config import scenario_to_dict

    sdict = scenario_to_dict(scenario)
    sol = scenario.solver
    parts: list[Trajectory] = []
    theta0 = scenario.shackle.theta
    t_start = 0.0
    w_off = np.zeros(2)
    prev = None
    for idx, phase in enumerate(scenario.phases):
        model = build_model(model_spec(scenario, phase))
        T = phase_duration(phase, theta0)
        p = pack_params(model, scenario, phase, theta0, T)
        if phase.initial is not None:
            phi, dphi = phase.initial.phi, phase.initial.dphi
        else:
            ch = prev.channels
            phi = [ch[f"phi{i}"][-1] for i in range(1, 5)]
            dphi = [ch[f"dphi{i}"][-1] for i in range(1, 5)]
        x0 = np.asarray(model.init(phi, dphi, p)).ravel()
        if phase.initial is not None:
            _check_initial(phase, idx, x0)
        grid = output_grid(T, sol.output_dt)
        model.integrator(tuple(grid), sol.reltol, sol.abstol, sol.max_steps)  # build errors are not IDAS failures
        try:
            res = integrate(model, p, x0, grid, sol.reltol, sol.abstol, sol.max_steps)
        except RuntimeError as e:
            res, s_fail_a, s_fail_b = _integrate_partial(model, p, x0, grid, sol.reltol, sol.abstol,
                                                         sol.max_steps)
            n_ok = res["x"].shape[0]
            part = _phase_trajectory(model, p, grid[:n_ok], res, phase, t_start, T, w_off,
                                     {"error": str(e).splitlines()[-1]}, sdict)
            part.status = "failed"
            reason = _idas_reason(str(e))
            part.message = (f"IDAS failed in phase {phase.name} between t = {t_start + T * s_fail_a:.6g} s and "
                            f"{t_start + T * s_fail_b:.6g} s: {reason}")
            partial = concat(parts + [part])
            raise SolverError(phase.name, t_start + T * s_fail_a, reason,
                              "loosen solver.reltol/abstol, raise solver.max_steps, or check the "
                              "initial state and the joint stiffness", partial) from None
        part = _phase_trajectory(model, p, grid, res, phase, t_start, T, w_off, res["stats"], sdict)
        parts.append(part)
        if progress:
            st = res["stats"]
            progress(f"phase {phase.name}: t = {part.t[0]:.4g}..{part.t[-1]:.4g} s, {st['nsteps']} steps, "
                     f"{st['wall_s'] * 1e3:.1f} ms")
        w_off = np.array([part["W_diss"][-1], part["W_in"][-1]])
        theta0 = float(part["theta"][-1])
        t_start = float(part.t[-1])
        prev = part
    return concat(parts)


def _idas_reason(msg: str) -> str:
    for key, text in (("IDA_TOO_MUCH_WORK", "too many steps (IDA_TOO_MUCH_WORK)"),
                      ("IDA_CONV_FAIL", "Newton iterations did not converge (IDA_CONV_FAIL)"),
                      ("IDA_ERR_FAIL", "error test failed repeatedly (IDA_ERR_FAIL)"),
                      ("IDA_LSETUP_FAIL", "linear solver set-up failed, the KKT matrix may be singular")):
        if key in msg:
            return text
    return msg.strip().splitlines()[-1][:200] if msg.strip() else "unknown IDAS failure"
