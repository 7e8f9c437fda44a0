"""Sensitivities: global (Sobol, Morris; SALib) over a sweep, local (exact, IDAS) at a design.

Global: ``sample`` draws SALib's Sobol (Saltelli) or Morris design over the sweep file's
ranges (``bxopt.sweep`` methods "sobol" and "morris" use it, so a global study is a
resumable sweep); ``analyze`` turns the rows into first-order and total Sobol indices
(or Morris mu*, sigma) with bootstrap confidence intervals (95 %).

Local: ``local_sensitivities`` gives d(output)/d(design value) for every design and bird
parameter (``design_names``) and the elasticities (d y / d v) v / y, ranked. For a run of
one event-free phase (contact "none") they are exact: IDAS forward sensitivities of
bxopt's own integrator called on MX symbols (``exact_jacobian``), the sampled outputs
taken at the nominal run's sample of each peak (a peak's derivative is that sample's
while the argmax stays put). The map from design values to the integrator's parameter
vector p and initial angles is affine or quadratic in each value for every name except
through SF-2b's duration (pi/2 - theta)/omega; it is differentiated by central
differences of ``pack_params`` (exact up to rounding for affine and quadratic entries),
``param_jacobian`` (the api branch's design table can replace it). Runs with contact
events or several phases need exact derivatives through the hybrid sequence (the
optimize branch's ``bxopt/gradients.py``, not merged yet): for them ``method = "fd"``,
central differences of ``simulate`` run as a sweep, is used and labelled so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError

GLOBAL_METHODS = ("sobol", "morris")
#: Outputs of the local sensitivities (peaks of the model's channels; ``peak.F_toe`` is
#: the toe force magnitude).
LOCAL_OUTPUTS = ("peak.F_toe", "peak.F_toe_n", "peak.F_toe_t", "peak.M_body", "peak.tau1", "peak.tau4")
CONF_LEVEL = 0.95


def _salib():
    try:
        import SALib  # noqa: F401
    except ImportError:
        raise InputError("method", "global sensitivity needs SALib: pip install 'bxopt[sensitivity]'") from None


def problem(params) -> dict:
    """SALib's problem dict of sweep parameters (``bxopt.sweep.Param`` with low/high)."""
    return {"num_vars": len(params), "names": [p.name for p in params],
            "bounds": [[p.low, p.high] for p in params]}


def sample(method: str, params, n: int, seed: int) -> np.ndarray:
    """The global design in the unit cube, shape (cases, d): Sobol's (Saltelli's scheme,
    n base samples, n (d + 2) cases, first-order and total indices) or Morris's (n
    trajectories, n (d + 1) cases, 4 levels)."""
    _salib()
    unit = {"num_vars": len(params), "names": [p.name for p in params], "bounds": [[0.0, 1.0]] * len(params)}
    if method == "sobol":
        from SALib.sample import sobol

        if n & (n - 1):
            raise InputError("n", f"Sobol sampling needs a power of 2 base samples, got {n}")
        return sobol.sample(unit, n, calc_second_order=False, seed=seed)
    if method == "morris":
        from SALib.sample import morris

        return morris.sample(unit, n, num_levels=4, seed=seed)
    raise InputError("method", f"must be one of {list(GLOBAL_METHODS)}, got {method!r}")


def analyze(method: str, prob: dict, X: np.ndarray, Y: np.ndarray, seed: int = 0) -> dict:
    """Indices of one output: Sobol S1, ST with confidence half-widths (``*_conf``), or
    Morris mu, mu_star, sigma, mu_star_conf; lists in ``prob["names"]`` order."""
    _salib()
    Y = np.asarray(Y, dtype=float)
    if not np.all(np.isfinite(Y)):
        raise InputError("outputs", f"{int(np.sum(~np.isfinite(Y)))} of {Y.size} cases have no value "
                                    "(failed or missing): the indices need every case")
    if method == "sobol":
        from SALib.analyze import sobol

        r = sobol.analyze(prob, Y, calc_second_order=False, conf_level=CONF_LEVEL, seed=seed)
        return {k: [float(x) for x in r[k]] for k in ("S1", "S1_conf", "ST", "ST_conf")}
    from SALib.analyze import morris

    r = morris.analyze(prob, np.asarray(X, dtype=float), Y, conf_level=CONF_LEVEL, num_levels=4, seed=seed)
    return {k: [float(x) for x in r[k]] for k in ("mu", "mu_star", "sigma", "mu_star_conf")}


def global_indices(spec, rows: list[dict]) -> dict:
    """Indices of every numeric output of a finished "sobol"/"morris" sweep's rows."""
    from .sweep import output_columns

    prob = problem(spec.params)
    X = np.array([[r[n] for n in prob["names"]] for r in rows], dtype=float)
    out: dict = {}
    for o in spec.outputs:
        for c in output_columns(o):
            if c.endswith(".phase"):
                continue
            Y = np.array([np.nan if r.get(c) is None or isinstance(r.get(c), str) else r[c] for r in rows])
            try:
                out[c] = analyze(spec.method, prob, X, Y, seed=spec.seed)
            except InputError as e:
                out[c] = {"error": e.message}
    return out


# ---------------------------------------------------------------------------- local
def design_names(d: dict, base) -> list[str]:
    """Every design and bird parameter of a scenario that exists in it (design names)."""
    names = ["shackle.D", "shackle.theta_deg"]
    if any(p.kind == "SF2a" for p in base.phases):
        names.append("shackle.R")
    for k, ph in enumerate(base.phases):
        names.append(f"phase[{k}].duration")
        if ph.kind != "F1":
            names.append(f"phase[{k}].omega")
        if ph.finger.profile == "half-sine":
            names += [f"phase[{k}].finger.{x}" for x in ("peak", "start", "duration")]
        if ph.contact.model != "none":
            names.append(f"phase[{k}].mu")
    names += [f"bird.m[{i}]" for i in range(4)] + [f"bird.L[{i}]" for i in range(4)]
    names += ["bird.a", "bird.b", "bird.c"]
    names += [f"joints.k[{i}]" for i in range(4)] + [f"joints.damping[{i}]" for i in range(4)]
    names += [f"joints.rest_deg[{i}]" for i in range(4)]
    return names


def values_of(d: dict, base, names: list[str]) -> list[float]:
    """The nominal value of each design name in the scenario (file units)."""
    from .sweep import _lookup, _resolved_list, parse_name

    out = []
    for n in names:
        path = parse_name(n)
        try:
            v = _lookup(d, path)
        except (KeyError, IndexError, TypeError):
            lst = _resolved_list(base, path)
            v = lst[path[-1][1]] if lst is not None and path[-1][1] is not None else _default(base, n)
        out.append(float(v))
    return out


def _default(base, name: str) -> float:
    """A value the file leaves to a default, read from the validated scenario."""
    m = {"shackle.D": base.shackle.D, "shackle.theta_deg": math.degrees(base.shackle.theta),
         "shackle.R": base.shackle.R, "bird.a": base.bird.a, "bird.b": base.bird.b, "bird.c": base.bird.c}
    if name in m:
        return m[name]
    import re

    g = re.match(r"^phase\[(\d+)\]\.(.+)$", name)
    if g:
        ph = base.phases[int(g.group(1))]
        key = g.group(2)
        table = {"duration": ph.duration, "omega": ph.omega, "mu": ph.contact.mu, "finger.peak": ph.finger.peak,
                 "finger.start": ph.finger.start, "finger.duration": ph.finger.duration}
        if key in table:
            return table[key]
    raise InputError(name, "no nominal value in the scenario")


def _apply(d: dict, base, names, vals) -> dict:
    from .sweep import set_value

    for n, v in zip(names, vals):
        d = set_value(d, n, float(v), base)
    return d


def _steps(names, v0, h: float) -> np.ndarray:
    return np.array([h * max(abs(v), 1e-3 if not n.endswith("_deg]") and not n.endswith("_deg") else 1.0)
                     for n, v in zip(names, v0)])


def param_jacobian(d: dict, base, names: list[str], v0, h: float = 1e-4):
    """(the parameter vector and initial angles/rates at v0, their Jacobian w.r.t. the
    design values) for a run of one phase; central differences of the algebraic map
    (forward where the backward point is refused, e.g. finger.start = 0)."""
    from .config import scenario_from_dict
    from .simulate import build_model, model_spec, pack_params, phase_duration

    def vec(vals):
        sc = scenario_from_dict(_apply(d, base, names, vals))
        ph = sc.phases[0]
        model = build_model(model_spec(sc, ph, "free"))
        T = phase_duration(ph, sc.shackle.theta)
        p = pack_params(model, sc, ph, sc.shackle.theta, T)
        return np.concatenate([p, ph.initial.phi, ph.initial.dphi]), model, T

    y0, model, T = vec(v0)
    J = np.zeros((y0.size, len(names)))
    hs = _steps(names, v0, h)
    for i in range(len(names)):
        up = np.array(v0, dtype=float)
        up[i] += hs[i]
        dn = np.array(v0, dtype=float)
        dn[i] -= hs[i]
        yu = vec(up)[0]
        try:
            yd = vec(dn)[0]
            J[:, i] = (yu - yd) / (2 * hs[i])
        except InputError:
            J[:, i] = (yu - y0) / hs[i]
    return y0, J, model, T


def _sampled(y_all: np.ndarray, channel_names, out: str):
    """Index of the nominal sample of a peak output and a function of the channel vector
    at one sample giving the output (|channel| or the toe force magnitude)."""
    import casadi as ca

    ch = out.partition(".")[2]
    if ch == "F_toe":
        ix, iy = channel_names.index("F_toe_x"), channel_names.index("F_toe_y")
        mag = np.hypot(y_all[ix], y_all[iy])
        return int(np.argmax(mag)), (lambda y: ca.sqrt(y[ix] ** 2 + y[iy] ** 2))
    if ch not in channel_names:
        raise InputError("outputs", f"no channel {ch!r} for a local sensitivity")
    k = channel_names.index(ch)
    j = int(np.argmax(np.abs(y_all[k])))
    sgn = 1.0 if y_all[k, j] >= 0 else -1.0
    return j, (lambda y: sgn * y[k])


def exact_jacobian(d: dict, base, names: list[str], outputs=LOCAL_OUTPUTS, h: float = 1e-4):
    """(output values, their Jacobian w.r.t. the design values, the sample index of each)
    by IDAS forward sensitivities, for a scenario of one phase with contact "none" (DAE
    formulation; ``bxopt.simulate.integrate``'s integrator on MX symbols)."""
    import casadi as ca

    from .simulate import output_grid

    if len(base.phases) != 1 or base.phases[0].contact.model != "none" or base.phases[0].kind == "SF2a":
        raise InputError("sensitivity.method", "exact local sensitivities cover runs of one F1 or SF2b phase "
                                               "with contact \"none\"; use method = \"fd\" for this scenario")
    v0 = values_of(d, base, names)
    y0, Jp, model, T = param_jacobian(d, base, names, v0, h)
    sol = base.solver
    grid = output_grid(T, sol.output_dt)
    npar = len(model.names)
    dv = ca.MX.sym("dv", len(names))
    full = ca.DM(y0) + ca.mtimes(ca.DM(Jp), dv)
    pv, phi, dphi = full[:npar], full[npar:npar + 4], full[npar + 4:npar + 8]
    x0 = model.init(phi, dphi, pv)
    z0 = model.z_init(x0, pv, grid[0])
    F = model.integrator(tuple(grid), sol.reltol, sol.abstol, sol.max_steps, False)
    r = F(x0=x0, z0=z0, p=pv)
    X = ca.horzcat(x0, r["xf"])
    W = ca.horzcat(ca.DM.zeros(2, 1), r["qf"])
    # nominal run: every sample's channels, to find each peak's sample
    fn_all = ca.Function("all", [dv], [X, W])
    Xn, Wn = (np.asarray(a) for a in fn_all(np.zeros(len(names))))
    n = Xn.shape[1]
    P = np.tile(y0[:npar, None], (1, n))
    Zn = model.z_init.map(n)(Xn, P, grid[None, :n])
    Yn = np.asarray(model.out.map(n)(Xn, Zn, P, grid[None, :n], Wn))
    exprs, idx = [], []
    for o in outputs:
        j, f = _sampled(Yn, model.channel_names, o)
        xj = X[:, j]
        yj = model.out(xj, model.z_init(xj, pv, grid[j]), pv, grid[j], W[:, j])
        exprs.append(f(yj))
        idx.append(j)
    fy = ca.Function("fy", [dv], [ca.vertcat(*exprs)])
    zero = np.zeros(len(names))
    val = np.asarray(fy(zero)).ravel()
    fwd = fy.forward(len(names))
    Jy = np.asarray(fwd(zero, val, np.eye(len(names))))
    return val, Jy, idx, v0, T * grid


def fd_jacobian(d: dict, base, names: list[str], outputs=LOCAL_OUTPUTS, h: float = 1e-4, out: Path | None = None,
                workers: int = 1, **kw):
    """(output values, Jacobian) by central differences of ``simulate``, the 2 n runs as a
    sweep (method "list"; forward differences where the backward point is refused)."""
    from .sweep import parse_spec, read_rows, sweep

    v0 = values_of(d, base, names)
    hs = _steps(names, v0, h)
    cols = {n: [] for n in names}
    pts = [np.array(v0)]
    for i in range(len(names)):
        for s in (1.0, -1.0):
            v = np.array(v0, dtype=float)
            v[i] += s * hs[i]
            pts.append(v)
    for v in pts:
        for n, x in zip(names, v):
            cols[n].append(float(x))
    raw = {"base": d, "method": "list", "outputs": list(outputs),
           "parameters": {n: {"values": cols[n]} for n in names}}
    import tempfile

    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="bxopt-fd-")
        out = Path(tmp.name)
    try:
        sweep(parse_spec(raw), out, workers=workers, force=True, progress=False, **kw)
        rows = read_rows(Path(out) / "rows.csv")
    finally:
        if tmp is not None:
            tmp.cleanup()
    if rows[0]["status"] != "ok":
        raise InputError("base", f"the nominal run failed: {rows[0]['error']}")
    val = np.array([rows[0][o] for o in outputs], dtype=float)
    J = np.full((len(outputs), len(names)), np.nan)
    for i in range(len(names)):
        up, dn = rows[1 + 2 * i], rows[2 + 2 * i]
        for k, o in enumerate(outputs):
            if up["status"] != "ok":
                continue
            if dn["status"] == "ok":
                J[k, i] = (up[o] - dn[o]) / (2 * hs[i])
            else:
                J[k, i] = (up[o] - val[k]) / hs[i]
    return val, J, v0


@dataclass
class LocalResult:
    """Local sensitivities at a design: d y_k / d v_i, elasticities (d y / d v) v / y
    (NaN where v or y is 0) and how they were computed ("idas" exact, "fd")."""

    names: list[str]
    values: list[float]
    outputs: list[str]
    y: np.ndarray
    J: np.ndarray
    method: str
    note: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def elasticity(self) -> np.ndarray:
        v = np.asarray(self.values)[None, :]
        y = self.y[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            e = self.J * v / y
        return np.where((v == 0) | (y == 0), np.nan, e)

    def ranked(self, output: str) -> list[tuple[str, float, float]]:
        """(name, elasticity, derivative) of one output, largest |elasticity| first."""
        k = self.outputs.index(output)
        e = self.elasticity[k]
        order = sorted(range(len(self.names)), key=lambda i: -abs(e[i]) if e[i] == e[i] else 1.0)
        return [(self.names[i], float(e[i]), float(self.J[k, i])) for i in order]

    def to_dict(self) -> dict:
        return {"method": self.method, "note": self.note, "names": self.names, "values": self.values,
                "outputs": self.outputs, "y": self.y.tolist(), "jacobian": self.J.tolist(),
                "elasticity": [[None if x != x else float(x) for x in row] for row in self.elasticity],
                **self.extra}


def local_sensitivities(d: dict, names: list[str] | None = None, outputs=LOCAL_OUTPUTS, method: str = "auto",
                        h: float = 1e-4, workers: int = 1, out: Path | None = None) -> LocalResult:
    """Local sensitivities of ``outputs`` to design ``names`` (default: ``design_names``) at
    the scenario dict ``d``: "idas" (exact, one event-free phase), "fd" (central
    differences of simulate) or "auto" (idas where it applies, else fd)."""
    from .config import scenario_from_dict

    base = scenario_from_dict(d)
    names = list(names) if names is not None else design_names(d, base)
    outputs = list(outputs)
    exact_ok = len(base.phases) == 1 and base.phases[0].contact.model == "none" and base.phases[0].kind != "SF2a"
    if method == "auto":
        method = "idas" if exact_ok else "fd"
    if method == "idas":
        val, J, idx, v0, t = exact_jacobian(d, base, names, outputs, h)
        return LocalResult(names, v0, outputs, val, J, "idas",
                           "exact: IDAS forward sensitivities at the nominal sample of each peak",
                           {"sample_t": [float(t[j]) for j in idx]})
    if method == "fd":
        val, J, v0 = fd_jacobian(d, base, names, outputs, h, out=out, workers=workers)
        note = (f"central differences of simulate (relative step {h:g}): exact derivatives through contact events "
                "and phase changes need the optimize branch's bxopt/gradients.py")
        return LocalResult(names, v0, outputs, val, J, "fd", note)
    raise InputError("sensitivity.method", f"must be auto, idas or fd, got {method!r}")
