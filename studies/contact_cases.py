"""The thesis's contact cases, rigid and compliant contact side by side, against the thesis.

Cases (scenario files in ``studies/scenarios/``):

* ``f1_table4-2``: Table 4-2 F-1 (medium bird, finger load), the body rotating onto the
  fixed shackle (``f1_contact_table4-2.toml``);
* ``sf2b_table4-2``: Table 4-2 SF-2b on its own (``sf2b_contact_table4-2.toml``);
* ``sf2b_table3-5``: the SF-2b verification case of Table 3-5 (``sf2b_contact_table3-5.toml``).

Each case runs with the rigid contact model of its file and with the compliant model at
its default parameters (same mu). Variants (rigid) probe the interpretations: Table 3-5
with the body at rest at the start (its V5 = 0), with the "thesis" joint law (3-22), with
the table's 30 deg slope; F-1 with a, b read as full axes. The stiffness sweep runs F-1
with compliant contact, k_n = 2e4 f, c_n = 360 f, k_rot = 20 f, c_rot = 0.6 f, moment cap
off and on, and measures the body-centre path's distance to the rigid model's; check
sweeps (mu = 0; damping ~ sqrt(stiffness)) test the reading of that convergence.

``prepare(output_dt)`` returns the case scenarios; ``main(out)`` runs everything and writes
``results/contact_cases/<case>_<model>/`` (trajectory.csv, summary.json, figures), the
variants' runs, ``compare_<case>.png``, ``sweep.png``, ``sweep_checks.png``, ``sweep.csv``,
``comparison.csv`` and ``README.md``. Every number in the tables and text under "ours" is
read from the runs; only the thesis's values are literals (``THESIS``).

Command: ``python -m studies.contact_cases`` (or ``python -m studies --only contact_cases``).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from bxopt import Scenario, load_scenario, simulate
from bxopt.cli import write_run
from bxopt.readings import old_readings

HERE = Path(__file__).resolve().parent
CASES = {
    "f1_table4-2": HERE / "scenarios" / "f1_contact_table4-2.toml",
    "sf2b_table4-2": HERE / "scenarios" / "sf2b_contact_table4-2.toml",
    "sf2b_table3-5": HERE / "scenarios" / "sf2b_contact_table3-5.toml",
}
MODELS = ("rigid", "compliant")
#: Stiffness factors f of the sweep (k_n = 2e4 f, c_n = 360 f, k_rot = 20 f, c_rot = 0.6 f).
SWEEP_FACTORS = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
#: Factors of the check sweeps (mu = 0; damping ~ sqrt(stiffness)).
CHECK_FACTORS = (1.0, 10.0, 100.0, 1000.0)
#: Default compliant parameters at f = 1 (bxopt.params.Contact's defaults).
BASE = {"k_n": 2e4, "c_n": 360.0, "k_rot": 20.0, "c_rot": 0.6}
#: The distance of the paths is taken over t > rigid touch-down + this, s.
SETTLE = 0.02
#: Flattened: |phi_e - theta| below this for the rest of the run, rad.
FLAT_TOL = math.radians(1.0)
#: The thesis puts SF-2b's peak shackle forces at the deceleration at t = 0.09-0.1 s (§4.4);
#: the window in which we also report our peaks, s.
SF2B_WINDOW = (0.08, 0.12)

#: The thesis's numbers for these cases (the only literals of the comparison):
#: key -> (case, quantity, unit, value, where).
THESIS = {
    "xc_td": ("f1_table4-2", "body centre X at touch-down, Xc", "m", 0.0478, "§4.4"),
    "t_td_f1": ("f1_table4-2", "touch-down time", "s", None, "not quoted"),
    "dt_imp": ("f1_table4-2", "impact duration (rigid: input impact_duration; compliant: N > 10 % of its peak)",
               "ms", 6.8, "§4.4, from (3-18)"),
    "dt_half": ("f1_table4-2", "contact pulse, N > 50 % of its peak (rigid: an impulse)", "ms", None, "not quoted"),
    "vx_post": ("f1_table4-2", "centre velocity after impact, Vx", "m/s", -0.17, "§4.4"),
    "vy_post": ("f1_table4-2", "centre velocity after impact, Vy", "m/s", -0.2, "§4.4"),
    "ft_peak": ("f1_table4-2", "peak tangential shackle force on the toe", "N", 50.0, "§4.4, Fig 4-5"),
    "ft_body": ("f1_table4-2", "the same 50 N read as the body's F_T = mu F_N at impact (3-18)", "N", 50.0,
                "§4.4, (3-18)"),
    "t_td_35": ("sf2b_table3-5", "touch-down time", "s", 0.01, "§3.5"),
    "fn_peak": ("sf2b_table4-2", "peak normal shackle force on the toe", "N", 30.0, "§4.4"),
    "ft_peak2": ("sf2b_table4-2", "peak tangential shackle force on the toe", "N", 30.0, "§4.4"),
    "fn_win": ("sf2b_table4-2", f"peak normal shackle force, {SF2B_WINDOW[0]:g} s < t < {SF2B_WINDOW[1]:g} s",
               "N", 30.0, "§4.4 (at t = 0.09-0.1 s)"),
    "ft_win": ("sf2b_table4-2", f"peak tangential shackle force, {SF2B_WINDOW[0]:g} s < t < {SF2B_WINDOW[1]:g} s",
               "N", 30.0, "§4.4 (at t = 0.09-0.1 s)"),
}


# --------------------------------------------------------------------------- scenarios


def with_contact(s: Scenario, **kw) -> Scenario:
    """``s`` with every phase's contact parameters replaced by ``kw`` (``model=...``, ``mu=...``, ...)."""
    return replace(s, phases=tuple(replace(p, contact=replace(p.contact, **kw)) for p in s.phases))


def with_output_dt(s: Scenario, output_dt: float | None) -> Scenario:
    return s if output_dt is None else replace(s, solver=replace(s.solver, output_dt=output_dt))


def _load(path) -> Scenario:
    """A case file under the readings before issue 12 (``bxopt.readings.old_readings``: the
    finger along the printed 30 deg, rest angles at the start, a 1 ms dwell), which this
    study's analysis and prose were written for; the new defaults are compared in
    thesis_ch4 (old beside new) and studies/calibration.py."""
    return old_readings(load_scenario(path))


def prepare(output_dt: float | None = None) -> dict[str, Scenario]:
    """The case scenarios, ``<case>_<model>`` -> Scenario: the file's rigid contact, and the
    compliant model at its default parameters with the same mu."""
    out = {}
    for case, path in CASES.items():
        s = with_output_dt(_load(path), output_dt)
        for model in MODELS:
            out[f"{case}_{model}"] = with_contact(s, model=model)
    return out


def rest_start_rates(s: Scenario) -> tuple[float, float, float, float]:
    """Joint rates (rad/s) that put the body at rest at t = 0 (V5 = 0, phi_e' = 0, as Table 3-5
    prints) while the toe moves with the pallet: the minimum-norm solution of the three
    conditions, linear in the four rates (from bxopt's own initial-state map)."""
    from bxopt.hybrid.phases import model_spec, pack_params
    from bxopt.model.side import build_model

    ph = s.phases[0]
    m = build_model(model_spec(s, ph, "free"))
    p = pack_params(m, s, ph, s.shackle.theta, ph.duration)
    nq = m.nx // 2

    def body(d):
        x = np.asarray(m.init(ph.initial.phi, tuple(d), p)).ravel()
        return np.array([x[nq + 2], x[nq + 3], x[nq + 7]])

    b0 = body(np.zeros(4))
    A = np.column_stack([body(e) - b0 for e in np.eye(4)])
    return tuple(float(v) for v in np.linalg.lstsq(A, -b0, rcond=None)[0])


def prepare_variants(output_dt: float | None = None) -> dict[str, tuple[Scenario, str]]:
    """Rigid-contact variants probing the interpretations: name -> (scenario, what it changes)."""
    f1 = with_output_dt(_load(CASES["f1_table4-2"]), output_dt)
    t35 = with_output_dt(_load(CASES["sf2b_table3-5"]), output_dt)
    ph = t35.phases[0]
    rest = replace(t35, phases=(replace(ph, initial=replace(ph.initial, dphi=rest_start_rates(t35))),))
    b = f1.bird
    full = replace(f1, bird=replace(b, a=b.a / 2, b=b.b / 2, I=()))    # I=() recomputes the inertias
    # 30 deg slope: phi5 from (2-16b) with 30 deg (the preset's reading), duration to vertical
    th30 = replace(t35, shackle=replace(t35.shackle, theta=math.radians(30.0)),
                   bird=replace(t35.bird, phi5=math.radians(30 + 15 - 40 + 68.75 - 36.76)),
                   phases=(replace(ph, duration=math.radians(60.0) / ph.omega,
                                   initial=replace(ph.initial, phi_e=None)),))
    return {
        "sf2b_table3-5_body_at_rest": (rest, "Table 3-5 with the joint rates that put the body at rest at t = 0 "
                                             "(V5 = 0, phi_e' = 0, minimum-norm rates), as the table prints"),
        "sf2b_table3-5_thesis_law": (replace(t35, joints=replace(t35.joints, law="thesis")),
                                     "Table 3-5 with the (3-22) joint fits (law \"thesis\", k1 = 1, k4 = 0.1)"),
        "sf2b_table3-5_slope30": (th30, "Table 3-5 with the table's 30 deg slope (phi5 = 36.99 deg, "
                                        "to vertical at 0.120 s)"),
        "f1_table4-2_full_axes": (full, "F-1 with a, b read as full axes (semi-axes 49.5, 28.5 mm)"),
    }


def sweep_scenario(base: Scenario, f: float, damping: str, cap: bool, mu: float) -> Scenario:
    """F-1 with compliant contact at stiffness factor f; damping "k" (c ~ k) or "sqrt" (c ~ sqrt k)."""
    g = f if damping == "k" else math.sqrt(f)
    return with_contact(base, model="compliant", mu=mu, k_n=BASE["k_n"] * f, c_n=BASE["c_n"] * g,
                        k_rot=BASE["k_rot"] * f, c_rot=BASE["c_rot"] * g, cap_moment=cap)


#: Sweep families: key -> (label, damping scaling, cap_moment, mu, main sweep or check).
FAMILIES = {
    "ck_mu0.3_capoff": ("c ~ k, mu 0.3, cap off", "k", False, 0.3, "main"),
    "ck_mu0.3_capon": ("c ~ k, mu 0.3, cap on", "k", True, 0.3, "main"),
    "ck_mu0_capoff": ("c ~ k, mu 0, cap off", "k", False, 0.0, "check"),
    "csqrt_mu0_capoff": ("c ~ sqrt k, mu 0, cap off", "sqrt", False, 0.0, "check"),
    "csqrt_mu0_capon": ("c ~ sqrt k, mu 0, cap on", "sqrt", True, 0.0, "check"),
    "csqrt_mu0.3_capoff": ("c ~ sqrt k, mu 0.3, cap off", "sqrt", False, 0.3, "check"),
}


# --------------------------------------------------------------------------- runs


@dataclass
class Run:
    name: str
    scenario: Scenario
    traj: object = None
    status: str = "ok"
    note: str = ""
    wall: float = float("nan")
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.traj is not None and self.status == "ok"


def run(name: str, s: Scenario, retry: bool = True) -> Run:
    """Simulate; on a failure retry once at half the output spacing (recorded in ``note``)."""
    t0 = time.perf_counter()
    try:
        tr = simulate(s)
        return Run(name, s, tr, "ok", "", time.perf_counter() - t0)
    except Exception as e:  # noqa: BLE001 - record, maybe retry, carry on
        msg = _short(e)
        if not retry:
            return Run(name, s, getattr(e, "partial", None), "failed", msg, time.perf_counter() - t0)
        s2 = with_output_dt(s, s.solver.output_dt / 2)
        r = run(name, s2, retry=False)
        r.note = (f"failed at output_dt = {s.solver.output_dt:g} s ({msg}); "
                  + (f"rerun at output_dt = {s2.solver.output_dt:g} s" if r.ok else f"rerun failed too: {r.note}"))
        return r


def _short(e: Exception) -> str:
    """One short line for an exception: the IDAS return code if there is one."""
    text = str(e).strip()
    code = next((w.strip('".,') for w in text.split() if w.strip('".,').startswith("IDA_")), None)
    if code:
        where = "IDACalcIC" if "IDACalcIC" in text else "IDAS"
        return f"{type(e).__name__}: {where} returned {code}"
    return f"{type(e).__name__}: {text.splitlines()[-1][:160] if text else ''}"


def _dedup(tr) -> np.ndarray:
    """Mask keeping the last of samples that share a time (an event's post-event sample)."""
    t = tr.t
    return np.r_[t[1:] > t[:-1], True]


def at(tr, name: str, t: float) -> float:
    """Channel ``name`` at time t (linear interpolation; post-event value at an event time)."""
    k = _dedup(tr)
    return float(np.interp(t, tr.t[k], tr[name][k]))


def touchdown(r: Run) -> dict | None:
    """First touch-down: rigid from its event; compliant where the gap first crosses zero
    (linear interpolation between output samples). Returns t, centre (m), velocity after."""
    if not r.ok:
        return None
    tr = r.traj
    c = r.scenario.phases[0].contact
    if c.model == "rigid":
        ev = next((e for e in tr.events if e["kind"] == "touchdown"), None)
        if ev is None:
            return None
        return {"t": float(ev["t"]), "J5": ev["centre_before_m"], "V_after": ev["centre_velocity_after_m_per_s"],
                "event": ev}
    g = tr["gap"]
    k = np.nonzero(g[1:] < 0)[0]
    if not k.size:
        return None
    j = int(k[0]) + 1
    t = float(tr.t[j - 1] + (tr.t[j] - tr.t[j - 1]) * g[j - 1] / (g[j - 1] - g[j]))
    ta = t + c.impact_duration
    return {"t": t, "J5": [at(tr, "J5x", t), at(tr, "J5y", t)],
            "V_after": [at(tr, "V5x", ta), at(tr, "V5y", ta)], "event": None}


def n_touchdowns(r: Run) -> int:
    """Touch-downs: rigid events; compliant: gap crossings from >= 0 to < 0 on the output grid
    (a lower bound: a bounce shorter than the grid spacing is missed)."""
    tr = r.traj
    if r.scenario.phases[0].contact.model == "rigid":
        return sum(e["kind"] == "touchdown" for e in tr.events)
    g = tr["gap"]
    return int(np.count_nonzero((g[1:] < 0) & (g[:-1] >= 0)))


def pulse(r: Run, td: dict | None, window: float = 0.05) -> dict | None:
    """The compliant landing pulse: peak of N within ``window`` after touch-down and the
    widths (s) of the interval around the peak where N exceeds 50 % and 10 % of it."""
    if not r.ok or td is None or r.scenario.phases[0].contact.model != "compliant":
        return None
    tr = r.traj
    t, N = tr.t, tr["N"]
    k = np.nonzero((t >= td["t"]) & (t <= td["t"] + window))[0]
    if not k.size:
        return None
    j = int(k[np.argmax(N[k])])
    out = {"peak": float(N[j]), "t_peak": float(t[j])}
    for frac in (0.5, 0.1):
        lev = frac * N[j]
        a = j
        while a > 0 and N[a - 1] > lev:
            a -= 1
        b = j
        while b < len(t) - 1 and N[b + 1] > lev:
            b += 1
        ta = t[a] if a == 0 else t[a - 1] + (t[a] - t[a - 1]) * (lev - N[a - 1]) / (N[a] - N[a - 1])
        tb = t[b] if b == len(t) - 1 else t[b] + (t[b + 1] - t[b]) * (N[b] - lev) / (N[b] - N[b + 1])
        out[f"width_{int(frac * 100)}"] = float(tb - ta)
    return out


def impact_energy_split(r: Run, td: dict | None) -> dict | None:
    """Split a rigid touch-down's kinetic-energy change into the impact's dissipation
    1/2 dv^T M dv (>= 0, velocities relative to the constraints) and the work of the driven
    shackle (the rest): T+ - T- = -1/2 dv^T M dv + W_shackle. M at the post-impact state from
    bxopt's model; dv from the pre- and post-event samples (the toe's velocity is prescribed
    by the shackle and the same on both sides)."""
    if td is None or td["event"] is None:
        return None
    try:
        from bxopt.hybrid.phases import model_spec, pack_params
        from bxopt.model.side import build_model

        s, tr, ev = r.scenario, r.traj, td["event"]
        ph = s.phases[0]
        k = np.nonzero(np.abs(tr.t - ev["t"]) < 1e-12)[0]
        k0, k1 = int(k[0]), int(k[-1])
        qn = ("J1x", "J1y", "J5x", "J5y", "phi1", "phi2", "phi3", "phi_e", "phi4")
        vn = ("V5x", "V5y", "dphi1", "dphi2", "dphi3", "dphi_e", "dphi4")
        om = ph.omega

        def state(i):
            q = [tr[n][i] for n in qn]
            v = [-om * tr["J1y"][i], om * tr["J1x"][i]] + [tr[n][i] for n in vn]
            return np.array(q + v, dtype=float)

        x0, x1 = state(k0), state(k1)
        m = build_model(model_spec(s, ph, "slide"))
        p = pack_params(m, s, ph, s.shackle.theta, ph.duration - ev["t"], t_off=ev["t"])
        M = np.asarray(m.mech(x1, p, 0.0)[0])
        if M.shape[0] != len(qn):
            return None
        nq = M.shape[0]
        dv = x1[nq:] - x0[nq:]
        diss = 0.5 * float(dv @ M @ dv)
        dT = ev["T_after_J"] - ev["T_before_J"]
        return {"dissipated_J": diss, "shackle_work_J": dT + diss, "dT_J": dT}
    except Exception:  # noqa: BLE001 - a diagnostic only
        return None


def compare_paths(tr, ref, t_from: float) -> dict:
    """Body-centre distance (m) and orientation difference (rad) of ``tr`` to ``ref``:
    max over t > t_from and at the end (ref interpolated at tr's samples)."""
    k = _dedup(ref)
    xr = np.interp(tr.t, ref.t[k], ref["J5x"][k])
    yr = np.interp(tr.t, ref.t[k], ref["J5y"][k])
    er = np.interp(tr.t, ref.t[k], ref["phi_e"][k])
    d = np.hypot(tr["J5x"] - xr, tr["J5y"] - yr)
    de = np.abs(tr["phi_e"] - er)
    w = tr.t > t_from
    return {"d_max": float(d[w].max()), "d_end": float(d[-1]), "e_max": float(de[w].max()), "e_end": float(de[-1])}


def flattening_time(r: Run, td: dict | None) -> float:
    """Time from touch-down until |phi_e - theta| stays below FLAT_TOL to the end, s (nan if never)."""
    if not r.ok or td is None:
        return float("nan")
    tr = r.traj
    dev = np.abs(tr["phi_e"] - tr["theta"])
    bad = np.nonzero(dev >= FLAT_TOL)[0]
    if not bad.size:
        return 0.0
    j = int(bad[-1]) + 1
    return float(tr.t[j] - td["t"]) if j < len(tr.t) else float("nan")


def cap_share(r: Run) -> float:
    """Share of the contact samples (N > 0) with |M_c| >= 0.9 N a (the patch's moment near or,
    uncapped, beyond what a non-pulling pressure can carry)."""
    tr = r.traj
    a = r.scenario.bird.a
    k = tr["N"] > 0
    if not k.any():
        return float("nan")
    return float(np.mean(np.abs(tr["M_c"][k]) >= 0.9 * tr["N"][k] * a))


def peak_in(tr, name: str, lo: float = -np.inf, hi: float = np.inf) -> tuple[float, float]:
    """(max |channel| over lo < t < hi, its time)."""
    k = np.nonzero((tr.t > lo) & (tr.t < hi))[0]
    if not k.size:
        return float("nan"), float("nan")
    j = int(k[np.argmax(np.abs(tr[name][k]))])
    return float(abs(tr[name][j])), float(tr.t[j])


# --------------------------------------------------------------------------- the comparison


def _e_t(tr, i: int) -> np.ndarray:
    th = tr["theta"][i]
    return np.array([math.cos(th), math.sin(th)])


def ours(key: str, r: Run, td: dict | None, pu: dict | None) -> float | None:
    """Our value of comparison row ``key`` for one run (None if it has none)."""
    if not r.ok:
        return None
    tr = r.traj
    rigid = r.scenario.phases[0].contact.model == "rigid"
    c = r.scenario.phases[0].contact
    if key == "xc_td":
        return None if td is None else td["J5"][0]
    if key in ("t_td_f1", "t_td_35"):
        return None if td is None else td["t"]
    if key == "dt_imp":
        if rigid:
            return None if td is None else td["event"]["impact_duration_s"] * 1e3
        return None if pu is None else pu["width_10"] * 1e3
    if key == "dt_half":
        if rigid:
            return None if td is None else 0.0
        return None if pu is None else pu["width_50"] * 1e3
    if key == "vx_post":
        return None if td is None else td["V_after"][0]
    if key == "vy_post":
        return None if td is None else td["V_after"][1]
    if key in ("ft_peak", "ft_peak2"):
        return tr.peak("F_toe_t")[0]
    if key == "fn_peak":
        return tr.peak("F_toe_n")[0]
    if key == "fn_win":
        return peak_in(tr, "F_toe_n", *SF2B_WINDOW)[0]
    if key == "ft_win":
        return peak_in(tr, "F_toe_t", *SF2B_WINDOW)[0]
    if key == "ft_body":
        if td is None:
            return None
        if rigid:
            return c.mu * td["event"]["avg_force_normal_N"]
        return peak_in(tr, "F_fric", td["t"] - 1e-9, td["t"] + 0.05)[0]
    raise KeyError(key)


def reasons(res: dict) -> dict[str, str]:
    """The note of each comparison row: the reason for a difference, with the numbers it
    rests on read from the runs (``res``: case -> model -> metrics)."""
    f1r = res["f1_table4-2"]["rigid"]
    f1c = res["f1_table4-2"]["compliant"]
    var = res["variants"]
    nan = float("nan")
    x0 = f1r.get("J5_0", (nan, nan))
    th = math.radians(30.0)
    ang_thesis = math.degrees(math.atan2(-0.2, -0.17)) % 360     # direction of the thesis's vector
    full = var.get("f1_table4-2_full_axes", {})
    rest = var.get("sf2b_table3-5_body_at_rest", {})
    t35 = res["sf2b_table3-5"]["rigid"]
    s42 = res["sf2b_table4-2"]["rigid"]
    vt = f1r.get("v_t_after")
    return {
        "xc_td": (
            f"Not explained. Our start J5 = ({_f(x0[0])}, {_f(x0[1])}) m reproduces Table 4-2's (0.127, 0.177); the "
            "finger pushes along +30 deg, so Xc = 0.0478 would need the centre to move "
            f"{_f((x0[0] - 0.0478) * 1e3)} mm in -X against it. "
            "The finger profile (Fig 4-1) is lost (half-sine of the printed 25.35 N peak over an assumed 60 ms), "
            "phi5 is derived (37 deg) and the rest angles are assumed = initial: they set where the body lands. "
            "Reading a, b as full axes makes the initial gap larger "
            f"({_f(full.get('gap0', nan) * 1e3)} vs {_f(f1r.get('gap0', nan) * 1e3)} mm) and moves the landing to "
            f"Xc = {_f(full.get('xc', float('nan')))} m, further away."),
        "t_td_f1": "The thesis does not quote it.",
        "dt_imp": (
            "Rigid: an input (impact_duration = the thesis's 6.8 ms); the plastic impact gives the impulse and the "
            "duration only turns it into an average force. Compliant: the width of the landing pulse of N above "
            f"10 % of its peak ({_f(f1c.get('N_peak', nan))} N); the tail decays with c_n/k_n = "
            f"{_f(f1c.get('cn_over_kn', nan) * 1e3)} ms, so this width is set by the assumed damping, not by an "
            "impact."),
        "dt_half": "Not quoted; the sharp part of the compliant pulse.",
        "vx_post": (
            "The thesis's vector points along "
            f"{ang_thesis:.0f} deg, not along the shackle ({math.degrees(th) + 180:.0f} deg down-slope), so it is "
            "not a sliding velocity. Our frictionless plastic impact keeps the body's along-slope velocity "
            f"(rigid: {_f(vt)} m/s, + = up the slope): the body slides up a little, then down under gravity. "
            "Compliant: V5 at touch-down + 6.8 ms."),
        "vy_post": ("As Vx. The compliant value is V5 at touch-down + 6.8 ms, while N is still decaying; it "
                    "changes with that sampling time, so its closeness to -0.2 is no evidence of a match."),
        "ft_peak": (
            "Ours is the toe's force (Fig 4-5a). In the plastic impact the body-surface normal impulse takes the "
            f"landing; the toe's impulse is {_f(f1r.get('toe_impulse', float('nan')))} N s "
            f"({_f(f1r.get('toe_avg', float('nan')))} N over 6.8 ms): the leg (0.21 kg, sprung joints) passes "
            "almost nothing of the body's impulse to the toe. We find no reading of (3-18b,c) that puts 50 N on "
            "the toe; see the next row for the other reading."),
        "ft_body": (
            "Reading the 50 N as the body's tangential (friction) force at impact, F_T = mu F_N of (3-18): rigid "
            "mu x (normal impulse / 6.8 ms), compliant the peak friction force in the landing pulse. Both rest on "
            "the assumed mu = 0.3 (the thesis gives none), so the agreement is not evidence by itself."),
        "t_td_35": (
            "Table 3-5 starts the body at rest (V5 = 0) while the toe moves at omega D; bxopt starts from joint "
            f"rates (0 here), which carry the body with the pallet at |V5| = {_f(t35.get('V5_0', nan))} m/s, so the "
            "shackle catches up with the body only when it lags. With the body at rest at the start (variant) "
            f"touch-down comes at {_f(rest.get('t_td', float('nan')))} s. Slope 32 deg (see the scenario file)."),
        "fn_peak": (
            f"Our peak is at t = {_f(s42.get('fn_peak_t', nan))} s: the joint springs start deflected (rest "
            "angles = the F-1 start, as the three-function run has them; the thesis gives none) and load the "
            "toe at once. Initial rates 0 (the pallet carries the bird)."),
        "ft_peak2": f"As the normal force; our peak at t = {_f(s42.get('ft_peak_t', nan))} s.",
        "fn_win": (
            "The thesis's peak comes with the legs reaching their limits (t = 0.09-0.1 s); ours has no joint "
            "limits (assumed linear springs) and the body "
            + ("releases from the shackle at t = " + _f(s42["t_release"]) + " s." if s42.get("t_release")
               else "does not release.")),
        "ft_win": "As the normal force in this window.",
    }


def _f(x, digits: int = 3) -> str:
    """A number for the tables: 3 significant digits, 'n/a' for None or nan."""
    if x is None:
        return "n/a"
    x = float(x)
    if not math.isfinite(x):
        return "n/a"
    if x == 0:
        return "0"
    if x == int(x) and abs(x) < 1e7:
        return str(int(x))
    if abs(x) >= 1e4 or abs(x) < 1e-3:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}"


def _diff(o, t) -> str:
    if o is None or t is None or not math.isfinite(float(o)):
        return "—"
    d = float(o) - t
    return f"{d:+.3g} ({100 * d / abs(t):+.0f} %)"


# --------------------------------------------------------------------------- figures


def _figure_case(case: str, rr: Run, rc: Run, tdr, tdc, path: Path) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12.0, 8.0), layout="constrained")
    ax = fig.subplots(2, 2)
    runs = [(rr, tdr, "rigid", "-"), (rc, tdc, "compliant", "--")]
    for r, td, lab, ls in runs:
        if r.traj is None:
            continue
        tr = r.traj
        ax[0, 0].plot(tr["J5x"] * 1e3, tr["J5y"] * 1e3, ls, color="C0" if lab == "rigid" else "C3", label=lab)
        if td is not None:
            ax[0, 0].plot(td["J5"][0] * 1e3, td["J5"][1] * 1e3, "o", color="C0" if lab == "rigid" else "C3",
                          markerfacecolor="white", label=f"{lab} touch-down {td['t']:.4f} s")
        ax[0, 1].plot(tr.t, np.degrees(tr["phi_e"]), ls, color="C0" if lab == "rigid" else "C3",
                      label=rf"$\varphi_e$ {lab}")
        ax[1, 0].plot(tr.t, tr["F_toe_t"], ls, color="C0", label=f"$F_t$ {lab}")
        ax[1, 0].plot(tr.t, tr["F_toe_n"], ls, color="C1", label=f"$F_n$ {lab}")
        ax[1, 1].plot(tr.t, tr["N"], ls, color="C0" if lab == "rigid" else "C3", label=f"N {lab}")
    ref = rr if rr.traj is not None else rc
    if ref.traj is not None:
        tr = ref.traj
        ax[0, 1].plot(tr.t, np.degrees(tr["theta"]), ":", color="0.3", label=r"shackle $\theta$")
        x0, y0 = tr["J5x"][0], tr["J5y"][0]
        ax[0, 0].plot(x0 * 1e3, y0 * 1e3, "ks", markersize=5, label=f"start {tr.t[0]:.3f} s")
    if tdr is not None and tdr["event"] is not None:
        ev = tdr["event"]
        dt = ev["impact_duration_s"]
        ax[1, 1].bar(ev["t"], ev["avg_force_normal_N"], width=dt, align="edge", color="C0", alpha=0.25,
                     label=f"rigid impulse {ev['impulse_normal_Ns']:.3g} N s / {dt * 1e3:.3g} ms")
    for a in (ax[0, 1], ax[1, 0], ax[1, 1]):
        for _r, td, lab, _ in runs:
            if td is not None:
                a.axvline(td["t"], color="C0" if lab == "rigid" else "C3", linewidth=0.7, alpha=0.6)
        a.set_xlabel("t [s]")
        a.grid(True, color="0.88")
        a.legend(fontsize="small")
    ax[0, 0].set_aspect("equal", adjustable="datalim")
    ax[0, 0].set_xlabel("J5 X [mm]")
    ax[0, 0].set_ylabel("J5 Y [mm]")
    ax[0, 0].set_title("body centre path")
    ax[0, 0].grid(True, color="0.88")
    ax[0, 0].legend(fontsize="small")
    ax[0, 1].set_ylabel("angle [deg]")
    ax[0, 1].set_title("body orientation")
    ax[1, 0].set_ylabel("force on toe [N]")
    ax[1, 0].set_title("shackle force on the toe: along ($F_t$) and normal ($F_n$) to the shackle")
    ax[1, 1].set_ylabel("N [N]")
    ax[1, 1].set_title("contact normal force on the body")
    fig.suptitle(f"{case}: rigid (solid) vs compliant (dashed) contact; vertical lines: touch-down")
    fig.savefig(path, dpi=110)
    return path


def _figure_sweep(rows: list[dict], families: Sequence[str], path: Path, title: str) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14.0, 5.0), layout="constrained")
    ax = fig.subplots(1, 3)
    for i, fam in enumerate(families):
        rs = sorted((r for r in rows if r["family"] == fam and r["status"] == "ok"), key=lambda r: r["f"])
        if not rs:
            continue
        f = np.array([r["f"] for r in rs])
        c = f"C{i}"
        lab = FAMILIES[fam][0]
        ax[0].loglog(f, [r["d_max_mm"] for r in rs], "o-", color=c, label=lab)
        ax[0].loglog(f, [r["d_end_mm"] for r in rs], "s--", color=c, markerfacecolor="white")
        ax[1].loglog(f, [max(r["e_max_deg"], 1e-6) for r in rs], "o-", color=c)
        ax[1].loglog(f, [max(r["e_end_deg"], 1e-6) for r in rs], "s--", color=c, markerfacecolor="white")
        ax[2].loglog(f, [r.get("nsteps", np.nan) for r in rs], "o-", color=c)
    ax[0].set_ylabel("distance to the rigid model's centre path [mm]")
    ax[1].set_ylabel("orientation difference to rigid [deg]")
    ax[2].set_ylabel("IDAS steps of the compliant run")
    ax[0].set_title(f"centre distance: solid max over t > td + {SETTLE * 1e3:g} ms, dashed at the end",
                    fontsize="medium")
    ax[1].set_title("orientation: solid max, dashed at the end", fontsize="medium")
    ax[2].set_title("cost: integrator steps (simulate, one run)", fontsize="medium")
    for a in ax:
        a.set_xlabel("stiffness factor f (k_n = 2e4 f N/m, k_rot = 20 f N m/rad)")
        a.grid(True, which="both", color="0.9")
    fig.legend(*ax[0].get_legend_handles_labels(), loc="outside lower center", ncols=min(len(families), 5),
               fontsize="small", frameon=False)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    return path


# --------------------------------------------------------------------------- main


def _metrics(r: Run) -> dict:
    """What the README needs from one run (None/nan where it has none)."""
    m = {"status": r.status, "note": r.note, "wall": r.wall}
    td = touchdown(r)
    pu = pulse(r, td)
    m["td"], m["pulse"] = td, pu
    if not r.ok:
        return m
    tr = r.traj
    res = tr.residuals()
    m.update(res)
    m["t_td"] = None if td is None else td["t"]
    m["n_touch"] = n_touchdowns(r)
    rel = [e for e in tr.events if e["kind"] == "release"]
    m["t_release"] = rel[0]["t"] if rel else None
    m["J5_0"] = (float(tr["J5x"][0]), float(tr["J5y"][0]))
    m["V5_0"] = float(np.hypot(tr["V5x"][0], tr["V5y"][0]))
    m["gap0"] = float(tr["gap"][0])
    m["N_peak"] = float(np.max(tr["N"]))
    m["fn_peak"], m["fn_peak_t"] = tr.peak("F_toe_n")
    m["ft_peak"], m["ft_peak_t"] = tr.peak("F_toe_t")
    m["tau_peak"] = {f"tau{i}": tr.peak(f"tau{i}") for i in range(1, 5)}
    m["phi3_max_deg"] = float(np.degrees(np.max(tr["phi3"])))
    c = r.scenario.phases[0].contact
    m["cn_over_kn"] = c.c_n / c.k_n
    m["flat"] = flattening_time(r, td)
    if td is not None and td["event"] is not None:
        ev = td["event"]
        k = np.nonzero(np.abs(tr.t - ev["t"]) < 1e-12)[0]          # the pre- and post-event samples
        m["flattening_deg"] = math.degrees(tr["phi_e"][k[-1]] - tr["phi_e"][k[0]])
        m["flattening_shift_mm"] = 1e3 * math.hypot(tr["J5x"][k[-1]] - tr["J5x"][k[0]],
                                                    tr["J5y"][k[-1]] - tr["J5y"][k[0]])
        m["split"] = impact_energy_split(r, td)
        m["toe_impulse"] = float(np.hypot(*ev["impulse_toe_Ns"]))
        m["toe_avg"] = ev["avg_force_toe_N"]
        m["v_t_after"] = float(_e_t(tr, int(k[-1])) @ np.array(ev["centre_velocity_after_m_per_s"]))
    if td is not None:
        m["xc"] = td["J5"][0]
    return m


def run_sweep(base: Scenario, factors: Sequence[float], check_factors: Sequence[float],
              refs: dict[float, Run]) -> list[dict]:
    """The sweep rows (one per family and factor); ``refs``: mu -> the rigid reference run."""
    rows = []
    for fam, (_, damping, cap, mu, kind) in FAMILIES.items():
        ref = refs[mu]
        tdr = touchdown(ref)
        for f in (factors if kind == "main" else check_factors):
            s = sweep_scenario(base, f, damping, cap, mu)
            r = run(f"{fam}_f{f:g}", s)
            c = r.scenario.phases[0].contact
            row = {"family": fam, "f": float(f), "damping": damping, "cap_moment": cap, "mu": mu, "k_n": c.k_n,
                   "c_n": c.c_n, "k_rot": c.k_rot, "c_rot": c.c_rot, "status": r.status, "note": r.note}
            if r.ok and ref.ok and tdr is not None:
                cp = compare_paths(r.traj, ref.traj, tdr["t"] + SETTLE)
                td = touchdown(r)
                row.update(d_max_mm=cp["d_max"] * 1e3, d_end_mm=cp["d_end"] * 1e3,
                           e_max_deg=math.degrees(cp["e_max"]), e_end_deg=math.degrees(cp["e_end"]),
                           flat_ms=flattening_time(r, td) * 1e3, cap_share=cap_share(r),
                           N_peak=float(np.max(r.traj["N"])), E_rel=r.traj.residuals()["energy_max_relative"],
                           onsets=n_touchdowns(r),
                           nsteps=sum(p.stats.get("nsteps", 0) for p in r.traj.phases))
            else:
                row["status"] = "failed" if not r.ok else "no reference"
            rows.append(row)
            print(f"  sweep {fam} f = {f:g}: {row['status']} ({r.wall:.2f} s)"
                  + (f", end distance {row['d_end_mm']:.3g} mm" if "d_end_mm" in row else ""))
    return rows


SWEEP_COLS = ("family", "f", "k_n", "c_n", "k_rot", "c_rot", "cap_moment", "mu", "d_max_mm", "d_end_mm",
              "e_max_deg", "e_end_deg", "flat_ms", "cap_share", "onsets", "N_peak", "E_rel", "nsteps",
              "status", "note")


def main(out: str | Path = "results/contact_cases", output_dt: float | None = None, plots: bool = True,
         factors: Sequence[float] = SWEEP_FACTORS, check_factors: Sequence[float] = CHECK_FACTORS) -> Path:
    """Run the cases, variants and sweeps; write the runs, figures, tables and README.md."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    runs: dict[str, Run] = {}
    for name, s in prepare(output_dt).items():
        r = run(name, s)
        runs[name] = r
        print(f"{name}: {r.status}{' (' + r.note + ')' if r.note else ''}, {r.wall:.2f} s")
        if r.traj is not None and len(r.traj) > 1:
            write_run(r.traj, r.scenario, out / name, plots=plots)
    variants = prepare_variants(output_dt)
    vruns = {}
    for name, (s, _) in variants.items():
        r = run(name, s)
        vruns[name] = r
        print(f"{name}: {r.status}{' (' + r.note + ')' if r.note else ''}, {r.wall:.2f} s")
        if r.traj is not None and len(r.traj) > 1:
            write_run(r.traj, r.scenario, out / "variants" / name, plots=False)

    res: dict = {case: {m: _metrics(runs[f"{case}_{m}"]) for m in MODELS} for case in CASES}
    res["variants"] = {n: _metrics(r) for n, r in vruns.items()}

    # ---- comparison rows
    rows = []
    for key, (case, qty, unit, val, where) in THESIS.items():
        cells = []
        for m in MODELS:
            r = runs[f"{case}_{m}"]
            mm = res[case][m]
            v = ours(key, r, mm["td"], mm["pulse"])
            cells.append(v)
        rows.append({"key": key, "case": case, "quantity": qty, "unit": unit, "thesis": val, "where": where,
                     "rigid": cells[0], "compliant": cells[1]})
    why = reasons(res)
    with (out / "comparison.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["case", "quantity", "unit", "thesis", "where", "ours_rigid", "ours_compliant"])
        for r in rows:
            w.writerow([r["case"], r["quantity"], r["unit"], "" if r["thesis"] is None else r["thesis"], r["where"],
                        "" if r["rigid"] is None else f"{r['rigid']:.9g}",
                        "" if r["compliant"] is None else f"{r['compliant']:.9g}"])

    # ---- sweep
    base = with_output_dt(_load(CASES["f1_table4-2"]), output_dt)
    refs = {0.3: runs["f1_table4-2_rigid"]}
    for mu in {FAMILIES[f][3] for f in FAMILIES} - {0.3}:
        refs[mu] = run(f"f1_rigid_mu{mu:g}", with_contact(base, mu=mu))
    t_sw = time.perf_counter()
    sweep = run_sweep(base, factors, check_factors, refs)
    t_sw = time.perf_counter() - t_sw
    with (out / "sweep.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=SWEEP_COLS, extrasaction="ignore")
        w.writeheader()
        for r in sweep:
            w.writerow(r)

    # ---- figures
    figs = []
    if plots:
        import matplotlib

        matplotlib.use("Agg")
        for case in CASES:
            figs.append(_figure_case(case, runs[f"{case}_rigid"], runs[f"{case}_compliant"],
                                     res[case]["rigid"]["td"], res[case]["compliant"]["td"],
                                     out / f"compare_{case}.png"))
        figs.append(_figure_sweep(sweep, [f for f in FAMILIES if FAMILIES[f][4] == "main"], out / "sweep.png",
                                  "F-1, compliant vs rigid contact: k_n = 2e4 f, c_n = 360 f, k_rot = 20 f, "
                                  "c_rot = 0.6 f, mu = 0.3"))
        figs.append(_figure_sweep(sweep, [f for f in FAMILIES if FAMILIES[f][4] == "check"]
                                  + ["ck_mu0.3_capoff"], out / "sweep_checks.png",
                                  "F-1, check sweeps: friction off (mu 0), damping ~ sqrt(stiffness), cap on/off"))

    _readme(out, runs, vruns, variants, res, rows, why, sweep, refs, figs, factors, check_factors,
            time.perf_counter() - t_all, t_sw)
    return out


# --------------------------------------------------------------------------- README


def _git_describe() -> str:
    """The repository's commit (and whether bxopt/ has uncommitted changes), or 'no git'."""
    import subprocess

    root = HERE.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "bxopt"], cwd=root, capture_output=True,
                               text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "no git"
    return f"commit {head}" + (", bxopt/ with uncommitted changes" if dirty else "")


def _table(header: Sequence[str], body: list[Sequence[str]]) -> list[str]:
    def esc(c) -> str:
        return str(c).replace("|", "\\|")

    return ["| " + " | ".join(esc(h) for h in header) + " |", "| " + " | ".join("---" for _ in header) + " |",
            *("| " + " | ".join(esc(c) for c in row) + " |" for row in body)]


def _sweep_summary(sweep: list[dict], fam: str) -> dict:
    rs = sorted((r for r in sweep if r["family"] == fam and r["status"] == "ok"), key=lambda r: r["f"])
    return {"f": [r["f"] for r in rs], "d_end": [r["d_end_mm"] for r in rs], "d_max": [r["d_max_mm"] for r in rs],
            "e_max": [r["e_max_deg"] for r in rs], "flat": [r["flat_ms"] for r in rs],
            "cap": [r["cap_share"] for r in rs], "e_end": [r["e_end_deg"] for r in rs],
            "onsets": [r["onsets"] for r in rs]}


def _seq(xs: Sequence[float], fmt: Callable = _f) -> str:
    return " -> ".join(fmt(x) for x in xs) if xs else "n/a"


def _readme(out, runs, vruns, variants, res, rows, why, sweep, refs, figs, factors, check_factors, wall,
            wall_sweep) -> None:
    import casadi

    import bxopt

    dt_out = runs["f1_table4-2_rigid"].scenario.solver.output_dt
    cc = runs["f1_table4-2_compliant"].scenario.phases[0].contact
    L = ["# Contact cases: rigid and compliant body-shackle contact against the thesis", "",
         "Command (from the repository root): `python -m studies.contact_cases` "
         "(or `python -m studies --only contact_cases`).",
         f"bxopt {bxopt.__version__}, casadi {casadi.__version__}; output grid "
         f"{dt_out * 1e3:g} ms.", "",
         "Cases (scenario files in `studies/scenarios/`): `f1_table4-2` = `f1_contact_table4-2.toml` (Table 4-2 "
         "F-1), `sf2b_table4-2` = `sf2b_contact_table4-2.toml` (Table 4-2 SF-2b on its own), `sf2b_table3-5` = "
         "`sf2b_contact_table3-5.toml` (the SF-2b verification case of Table 3-5). Each runs with rigid contact "
         "(touch-down event, plastic impact onto the sliding constraints, flattening, Coulomb friction, release) "
         "and with the compliant soft-tissue patch at its default parameters (k_n = "
         f"{_f(cc.k_n)} N/m, c_n = {_f(cc.c_n)} N s/m, k_rot = {_f(cc.k_rot)} N m/rad, c_rot = {_f(cc.c_rot)} "
         f"N m s/rad, moment {'capped at N a' if cc.cap_moment else 'not capped'}), both with mu = {_f(cc.mu)} "
         "(assumed: the thesis gives no mu). Each run's trajectory.csv, summary.json and figures are in "
         "`<case>_<model>/`.", "",
         "Stated choices: `impact_duration` = 6.8 ms is an input (the thesis's value from (3-18)); the rigid "
         "impact's impulse comes from the plastic impact map, and the duration only turns it into an average force. "
         "Table 3-5: slope 32 deg (Fig 3-4's caption, the toe speed's 122 deg direction and t_max = 58 deg / "
         "8.727 rad/s all say 32; only the table's slope row says 30), phi5 = 38.99 deg from (2-16b) so that "
         "phi_e = 0 as printed, linear joints k = [1, 0.8, 0.8, 0.1] N m/rad, rest angles = initial angles. "
         "Table 3-5 prints V5 = 0 (the body at rest while the toe moves) with zero joint rates, which contradict "
         "each other; bxopt starts from joint rates (0), i.e. the whole bird turning with the pallet: our start "
         f"has |V5| = {_f(res['sf2b_table3-5']['rigid'].get('V5_0'))} m/s. The variant `sf2b_table3-5_body_at_rest` "
         "starts with the body at rest instead.", ""]

    L += ["## Comparison with the thesis's quoted figures", "",
          "Thesis values are the literals of `THESIS` in `studies/contact_cases.py`; every value under \"ours\" is "
          "read from the runs. Differences are ours minus the thesis's.", ""]
    body = []
    for r in rows:
        t = r["thesis"]
        body.append([r["case"], r["quantity"], r["unit"], "—" if t is None else f"{t:g}", r["where"],
                     _f(r["rigid"]), _f(r["compliant"]), _diff(r["rigid"], t), _diff(r["compliant"], t),
                     why[r["key"]]])
    L += _table(["case", "quantity", "unit", "thesis", "where", "ours rigid", "ours compliant", "Δ rigid",
                 "Δ compliant", "reason / note"], body)

    L += ["", "## Runs and their residuals", "",
          "Residuals over each run: max constraint residual |C| (m), energy balance residual relative to "
          "max T + max V, largest momentum residual (N); touch-down time, number of touch-downs, release.", ""]
    body = []
    for name, r in list(runs.items()) + list(vruns.items()):
        m = res["variants"][name] if name in vruns else res[name.rsplit("_", 1)[0]][name.rsplit("_", 1)[1]]
        body.append([name, r.status + (f" ({r.note})" if r.note else ""), _f(m.get("C_max_m")),
                     _f(m.get("energy_max_relative")), _f(m.get("momentum_max_N")), _f(m.get("t_td")),
                     _f(m.get("n_touch")), _f(m.get("t_release")), _f(m.get("ft_peak")), _f(m.get("fn_peak")),
                     _f(m.get("N_peak"))])
    L += _table(["run", "status", "max |C| [m]", "energy residual (rel.)", "momentum residual [N]",
                 "touch-down [s]", "touch-downs", "release [s]", "peak F_t toe [N]", "peak F_n toe [N]",
                 "peak N [N]"], body)

    # ---- variants
    L += ["", "## Variants (rigid contact)", ""]
    body = []
    for name, (_, what) in variants.items():
        m = res["variants"][name]
        tau3 = m.get("tau_peak", {}).get("tau3", (None, None))
        body.append([name, what, m["status"], _f(m.get("t_td")), _f(m.get("xc")), _f(m.get("gap0", float("nan"))
                                                                                    * 1e3),
                     _f(m.get("ft_peak")), _f(m.get("fn_peak")), _f(tau3[0]), _f(tau3[1]), _f(m.get("phi3_max_deg"))])
    L += _table(["variant", "what", "status", "touch-down [s]", "Xc at touch-down [m]", "initial gap [mm]",
                 "peak F_t toe [N]", "peak F_n toe [N]", "peak knee torque tau3 [N m]", "at t [s]",
                 "max knee angle phi3 [deg]"], body)
    th = res["variants"].get("sf2b_table3-5_thesis_law", {})
    lin = res["sf2b_table3-5"]["rigid"]
    if th.get("status") == "ok":
        L += ["", f"The \"thesis\" joint law in Table 3-5: the knee starts 0.89 rad below the fit's 2.094 rad "
              f"equilibrium, so (3-22b) puts {_f(th['tau_peak']['tau3'][0])} N m on the knee at "
              f"t = {_f(th['tau_peak']['tau3'][1])} s (linear law: {_f(lin['tau_peak']['tau3'][0])} N m); the knee "
              f"snaps open to {_f(th['phi3_max_deg'])} deg (from 68.75), the toe sees "
              f"{_f(th['ft_peak'])} N along and {_f(th['fn_peak'])} N normal to the shackle, and the body "
              + ("touches the shackle at " + _f(th["t_td"]) + " s." if th.get("t_td") is not None
                 else "never touches the shackle in the run.")
              + " This is why the scenario uses the linear law."]

    # ---- physics notes
    L += ["", "## What looks wrong or questionable physically", ""]
    for case in CASES:
        m = res[case]["rigid"]
        if m.get("flattening_deg") is not None:
            sp = m.get("split") or {}
            L.append(f"- `{case}` rigid touch-down: the flattening projection turns the body by "
                     f"{_f(m['flattening_deg'])} deg and moves its centre by {_f(m['flattening_shift_mm'])} mm in "
                     "one instant (assumption 2: the body lies flat at once); "
                     f"T changes by {_f(sp.get('dT_J'))} J, of which the impact dissipates "
                     f"{_f(sp.get('dissipated_J'))} J (1/2 dv^T M dv) and the driven shackle does "
                     f"{_f(sp.get('shackle_work_J'))} J of work"
                     + (" (about 0: the shackle is fixed; the rest is M's change in the flattening)"
                        if abs(sp.get("shackle_work_J", 1.0)) < 1e-3 * abs(sp.get("dT_J", 1.0)) else "")
                     + (". The summary's `kinetic_energy_lost_J` (T- - T+ = "
                        f"{_f(-sp['dT_J'])} J) is then negative: the turning shackle speeds the body up, "
                        "it is not a loss." if sp.get("dT_J", 0.0) > 0 else "."))
    L += ["- The rigid impact map is frictionless (a plastic impact onto the normal and flattening constraints): "
          "the body keeps its along-slope velocity through the impact, while the thesis's (3-18) has F_T = mu F_N "
          "during it and the compliant model applies mu N during its pulse. The compliant model therefore stops "
          "the body's slide at the landing and the rigid one does not; with mu = 0.3 this is part of the path "
          "difference in the sweep (compare the mu = 0 family).",
          "- The compliant landing peak of N is sampled on the output grid, so its value is resolved only to "
          f"the grid's spacing ({dt_out * 1e3:g} ms here); the rigid impulse is exact.",
          "- The Table 4-2 SF-2b peaks sit at t = 0: the springs start deflected from the assumed rest angles. "
          "Joint limits (the thesis's \"legs at their limits\") are not modelled.", ""]

    # ---- sweep
    main_fams = [f for f in FAMILIES if FAMILIES[f][4] == "main"]
    L += ["## Stiffness sweep (F-1, compliant vs rigid)", "",
          f"k_n = 2e4 f N/m, c_n = 360 f N s/m, k_rot = 20 f N m/rad, c_rot = 0.6 f N m s/rad, f in "
          f"{', '.join(f'{x:g}' for x in factors)}, cap_moment off and on, mu = 0.3. Distance of the body-centre "
          f"path to the rigid model's (max over t > rigid touch-down + {SETTLE * 1e3:g} ms, and at the end), "
          "orientation difference, the time after touch-down from which |phi_e - theta| stays below 1 deg "
          "(\"flat after\"), the share of contact time with |M_c| >= 0.9 N a, and IDAS steps. Check families "
          f"(f in {', '.join(f'{x:g}' for x in check_factors)}): mu = 0, and damping ~ sqrt(stiffness) "
          "(c_n = 360 sqrt f, c_rot = 0.6 sqrt f).", ""]
    print(f"contact_cases: the study ran in {wall:.1f} s, its sweep in {wall_sweep:.1f} s ({_git_describe()})")
    body = []
    for r in sweep:
        body.append([FAMILIES[r["family"]][0], f"{r['f']:g}", _f(r.get("d_max_mm")), _f(r.get("d_end_mm")),
                     _f(r.get("e_max_deg")), _f(r.get("e_end_deg")), _f(r.get("flat_ms")), _f(r.get("cap_share")),
                     _f(r.get("onsets")), _f(r.get("N_peak")), _f(r.get("E_rel")), _f(r.get("nsteps")),
                     r["status"]])
    L += _table(["family", "f", "max distance [mm]", "end distance [mm]", "max orientation diff [deg]",
                 "end orientation diff [deg]", "flat after [ms]", "|M_c| >= 0.9 N a share", "contact onsets",
                 "peak N [N]", "energy residual (rel.)", "IDAS steps", "status"], body)
    s_lin = _sweep_summary(sweep, "ck_mu0_capoff")
    s_main = _sweep_summary(sweep, main_fams[0])
    s_cap = _sweep_summary(sweep, main_fams[1])
    s_sq = _sweep_summary(sweep, "csqrt_mu0_capoff")
    s_sqc = _sweep_summary(sweep, "csqrt_mu0_capon")
    s_sqf = _sweep_summary(sweep, "csqrt_mu0.3_capoff")
    L += ["", "Reading (the numbers are the table's):", "",
          f"- c ~ k, mu = 0 (f = {_seq(s_lin['f'], lambda x: f'{x:g}')}): the end distance goes "
          f"{_seq(s_lin['d_end'])} mm and the max distance {_seq(s_lin['d_max'])} mm. The end state converges, but "
          "not to the rigid one: the rigid rule projects the flattening in the kinetic-energy metric and resolves "
          "the impact by a plastic map, a stiff heavily damped patch relaxes in its damping metric.",
          f"- With c ~ k the patch's time constants c/k (c_rot/k_rot = {BASE['c_rot'] / BASE['k_rot'] * 1e3:g} ms, "
          f"c_n/k_n = {BASE['c_n'] / BASE['k_n'] * 1e3:g} ms) do not shrink with f: the body creeps flat over "
          f"tens of ms however stiff the patch (flat after {_seq(s_lin['flat'])} ms, orientation difference "
          f"{_seq(s_lin['e_max'])} deg at 20 ms and later), whereas the rigid rule flattens it at once. This "
          "creep, not the stiffness, sets the max distance's plateau.",
          f"- mu = 0.3 (the task's sweep), cap off: end distance {_seq(s_main['d_end'])} mm, max "
          f"{_seq(s_main['d_max'])} mm: a plateau again, higher than with mu = 0 because the compliant pulse "
          "applies friction during the landing and the rigid impact does not. Cap on: "
          f"{_seq(s_cap['d_end'])} mm; the cap hardly binds (share {_seq(s_cap['cap'])}) because on the slow "
          "creep the spring and damper moments nearly cancel.",
          f"- c ~ sqrt k (fixed damping ratio), mu = 0, cap off: flat after {_seq(s_sq['flat'])} ms, max distance "
          f"{_seq(s_sq['d_max'])} mm, max orientation difference {_seq(s_sq['e_max'])} deg: faster, closer for "
          "moderate f, and then a fixed restitution remains: the patch bounces (contact onsets on the "
          f"{dt_out * 1e3:g} ms grid {_seq(s_sq['onsets'])}) and it stops converging. With "
          f"mu = 0.3: end distance {_seq(s_sqf['d_end'])} mm, growing with f.",
          f"- c ~ sqrt k with the moment capped at N a (mu = 0): the cap binds (share {_seq(s_sqc['cap'])}) and "
          f"the max orientation difference is {_seq(s_sqc['e_max'])} deg: a stiff patch whose moment cannot "
          "exceed N a cannot flatten the body as fast as the rigid rule does.", ""]

    if figs:
        L += ["## Figures", ""]
        for p in figs:
            L += [f"![{p.stem}]({p.name})", ""]
        pngs = sorted(p.name for p in (out / "f1_table4-2_rigid").glob("*.png"))
        L += ["Per run, in `<case>_<model>/`: " + ", ".join(f"`{n}`" for n in pngs) + ".", ""]
    (out / "README.md").write_text("\n".join(L))


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="results/contact_cases")
    ap.add_argument("--output-dt", type=float, default=None)
    ap.add_argument("--no-plots", action="store_true")
    a = ap.parse_args()
    main(a.out, a.output_dt, plots=not a.no_plots)
