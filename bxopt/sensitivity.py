"""Sensitivities: global (Sobol, Morris; SALib) over a sweep, local (exact, IDAS) at a design.

Global: ``bxopt.sampling.sample`` draws SALib's Sobol (Saltelli) or Morris design over the sweep file's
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
``param_jacobian``. Runs with contact events or several phases take exact derivatives
through the hybrid sequence from ``bxopt.gradients`` (``method = "gradients"``, the
default for them: forward sensitivities with the event times implicit) for the names it
takes, and central differences of ``simulate`` run as a sweep for the others
(``method = "fd"`` for all); each name's method is reported.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError
from .sampling import GLOBAL_METHODS, require_salib, sample  # noqa: F401 (sample is part of the API)

#: Outputs of the local sensitivities (peaks of the model's channels; ``peak.F_toe`` is
#: the toe force magnitude).
LOCAL_OUTPUTS = ("peak.F_toe", "peak.F_toe_n", "peak.F_toe_t", "peak.M_body", "peak.tau1", "peak.tau4")
CONF_LEVEL = 0.95


def problem(params) -> dict:
    """SALib's problem dict of sweep parameters (``bxopt.sweep.Param`` with low/high)."""
    return {"num_vars": len(params), "names": [p.name for p in params],
            "bounds": [[p.low, p.high] for p in params]}


def analyze(method: str, prob: dict, X: np.ndarray, Y: np.ndarray, seed: int = 0) -> dict:
    """Indices of one output: Sobol S1, ST with confidence half-widths (``*_conf``), or
    Morris mu, mu_star, sigma, mu_star_conf; lists in ``prob["names"]`` order."""
    require_salib()
    Y = np.asarray(Y, dtype=float)
    if not np.all(np.isfinite(Y)):
        raise InputError("outputs", f"{int(np.sum(~np.isfinite(Y)))} of {Y.size} cases have no value "
                                    "(failed or missing): the indices need every case")
    import warnings

    note = {"note": "the output is the same in every case"} if np.ptp(Y) == 0 else {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)         # SALib's "constant values" (said in note)
        if method == "sobol":
            from SALib.analyze import sobol

            r = sobol.analyze(prob, Y, calc_second_order=False, conf_level=CONF_LEVEL, seed=seed)
            return {**{k: [float(x) for x in r[k]] for k in ("S1", "S1_conf", "ST", "ST_conf")}, **note}
        from SALib.analyze import morris

        r = morris.analyze(prob, np.asarray(X, dtype=float), Y, conf_level=CONF_LEVEL, num_levels=4, seed=seed)
        return {**{k: [float(x) for x in r[k]] for k in ("mu", "mu_star", "sigma", "mu_star_conf")}, **note}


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
    """The nominal value of each design name in the scenario (file units; ``base`` the
    validated scenario): ``bxopt.design.design_value``."""
    from .design import design_value

    return [design_value(d, n, base) for n in names]


def _apply(d: dict, base, names, vals) -> dict:
    from .names import set_value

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
    from .hybrid.phases import model_spec, pack_params, phase_duration
    from .model.side import build_model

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
    formulation; ``bxopt.backends.idas.integrate``'s integrator on MX symbols)."""
    import casadi as ca

    from .hybrid.phases import output_grid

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


def _peak_rows(outputs, channels: tuple[str, ...], n: int, Y: dict, y: np.ndarray, dy: np.ndarray):
    """Values and derivative rows of peak outputs from sampled channels: ``Y`` channel ->
    samples (nominal), ``y``/``dy`` the flat samples (channel-major, n each) and their
    Jacobian. A peak is differentiated at its nominal sample."""
    vals, rows = [], []
    for o in outputs:
        ch = o.partition(".")[2]
        if ch == "F_toe":
            ix, iy = channels.index("F_toe_x") * n, channels.index("F_toe_y") * n
            mag = np.hypot(Y["F_toe_x"], Y["F_toe_y"])
            j = int(np.argmax(mag))
            fx, fy = y[ix + j], y[iy + j]
            f = math.hypot(fx, fy)
            vals.append(f)
            rows.append((fx * dy[ix + j] + fy * dy[iy + j]) / f)
        else:
            k = channels.index(ch) * n
            j = int(np.argmax(np.abs(Y[ch])))
            sg = 1.0 if y[k + j] >= 0 else -1.0
            vals.append(sg * y[k + j])
            rows.append(sg * dy[k + j])
    return np.array(vals), np.array(rows)


def gradient_jacobian(d: dict, names: list[str], outputs=LOCAL_OUTPUTS):
    """(values, Jacobian rows, the names it covers, {refused name: reason}) of peak
    outputs through the hybrid sequence by ``bxopt.gradients``
    (exact: forward sensitivities, event times implicit). Names it refuses (entering the
    model nonlinearly, e.g. bird lengths) are returned for another method."""
    from .gradients import DifferentiableRun

    for o in outputs:
        if not o.startswith("peak."):
            raise InputError("outputs", f"{o}: local sensitivities through gradients cover peak.<channel> outputs")
    chans = []
    for o in outputs:
        ch = o.partition(".")[2]
        chans += ["F_toe_x", "F_toe_y"] if ch == "F_toe" else [ch]
    chans = tuple(dict.fromkeys(chans))
    from .backends.idas import quiet_stderr
    from .config import scenario_from_dict
    from .names import set_value

    base = scenario_from_dict(d)
    for n, v in zip(names, values_of(d, base, names)):      # lists a preset fills, written out
        if n.endswith("]"):
            d = set_value(d, n, v, base)
    from .batch import one_line

    def one_run(ns):
        """(values, Jacobian rows) for names ns; InputError names a refused one."""
        with quiet_stderr():            # IDACalcIC's own lines (tight tolerances)
            run = DifferentiableRun(d, ns, channels=chans)
            r = run.evaluate(jacobian=True)
        Y = {c: np.asarray(run.trajectory[c]) for c in chans}
        return _peak_rows(outputs, chans, run.n_samples, Y, r["y"], r["dy"])

    todo, refused = list(names), {}
    val, J = np.zeros(len(outputs)), np.zeros((len(outputs), 0))
    while todo:
        try:
            val, J = one_run(todo)
            return val, J, todo, refused
        except InputError as e:
            if e.field not in todo:         # the run itself is refused: every name to another method
                refused["(run)"] = one_line(str(e), 200)
                return val, J, [], refused
            refused[e.field] = e.message
            todo.remove(e.field)
        except RuntimeError as e:       # e.g. IDACalcIC failing in the sensitivities: name by name
            first = one_line(str(e), 160)
            cols, kept = [], []
            for n in todo:
                try:
                    v1, J1 = one_run([n])
                except (InputError, RuntimeError) as e1:
                    refused[n] = one_line(f"{type(e1).__name__}: {e1}", 160)
                    continue
                val = v1
                cols.append(J1[:, 0])
                kept.append(n)
            refused["(all together)"] = first
            J = np.column_stack(cols) if cols else np.zeros((len(outputs), 0))
            return val, J, kept, refused
    return val, J, todo, refused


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
                        h: float = 1e-4, workers: int = 1, out: Path | None = None,
                        log: Callable[[str], None] | None = None) -> LocalResult:
    """Local sensitivities of ``outputs`` to design ``names`` (default: ``design_names``) at
    the scenario dict ``d``: "idas" (exact, one event-free phase, every name), "gradients"
    (exact through events by ``bxopt.gradients`` for the names it takes, central
    differences for the rest), "fd" (central differences of simulate) or "auto" (idas
    where it applies, else gradients). ``log`` gets a line as each stage starts and ends."""
    from .config import scenario_from_dict

    say = log or (lambda line: None)
    base = scenario_from_dict(d)
    names = list(names) if names is not None else design_names(d, base)
    outputs = list(outputs)
    exact_ok = len(base.phases) == 1 and base.phases[0].contact.model == "none" and base.phases[0].kind != "SF2a"
    if method == "auto":
        method = "idas" if exact_ok else "gradients"
    t0 = time.perf_counter()
    if method == "gradients":
        say(f"local sensitivities of {len(outputs)} outputs to {len(names)} design values: exact derivatives "
            "through the hybrid sequence (bxopt.gradients, forward sensitivities) ...")
        val, Jg, covered, refused = gradient_jacobian(d, names, outputs)
        say(f"exact derivatives of {len(covered)} names in {time.perf_counter() - t0:.1f} s"
            + (f"; central differences of the other {len(names) - len(covered)} ({2 * (len(names) - len(covered))} "
               "runs) ..." if len(covered) < len(names) else ""))
        v0 = values_of(d, base, names)
        J = np.full((len(outputs), len(names)), np.nan)
        how = ["fd"] * len(names)
        for j, n in enumerate(covered):
            J[:, names.index(n)] = Jg[:, j]
            how[names.index(n)] = "gradients"
        rest = [n for n in names if n not in covered]
        if rest:
            vf, Jf, _ = fd_jacobian(d, base, rest, outputs, h, out=out, workers=workers)
            for j, n in enumerate(rest):
                J[:, names.index(n)] = Jf[:, j]
            if not covered:
                val = vf
        note = ("exact through the hybrid sequence (bxopt.gradients: forward sensitivities, event times implicit) "
                f"for {len(covered)} names; central differences of simulate (relative step {h:g}) for "
                f"{len(rest)} it refused or failed on (reasons in 'refused')")
        return LocalResult(names, v0, outputs, val, J, "gradients" if not rest else "gradients+fd", note,
                           {"per_name": dict(zip(names, how)), "refused": refused})
    if method == "idas":
        from .backends.idas import quiet_stderr

        say(f"local sensitivities of {len(outputs)} outputs to {len(names)} design values: IDAS forward "
            "sensitivities ...")
        with quiet_stderr():
            val, J, idx, v0, t = exact_jacobian(d, base, names, outputs, h)
        say(f"done in {time.perf_counter() - t0:.1f} s")
        return LocalResult(names, v0, outputs, val, J, "idas",
                           "exact: IDAS forward sensitivities at the nominal sample of each peak",
                           {"sample_t": [float(t[j]) for j in idx]})
    if method == "fd":
        say(f"local sensitivities of {len(outputs)} outputs to {len(names)} design values: central differences "
            f"({2 * len(names)} runs) ...")
        val, J, v0 = fd_jacobian(d, base, names, outputs, h, out=out, workers=workers)
        say(f"done in {time.perf_counter() - t0:.1f} s")
        note = (f"central differences of simulate (relative step {h:g}); method 'gradients' takes exact "
                "derivatives through contact events and phase changes (bxopt.gradients)")
        return LocalResult(names, v0, outputs, val, J, "fd", note)
    raise InputError("sensitivity.method", f"must be auto, idas, gradients or fd, got {method!r}")


# ---------------------------------------------------------------------------- command and report
_SENS_KEYS = {"local", "local_method", "names", "output", "h"}


def run(path: str | Path, out: str | Path, *, workers: int | None = None, scheduler: str | None = None,
        resume: bool = False, force: bool = False, progress: bool = True, do_global: bool = True,
        do_local: bool = True, log: Callable[[str], None] | None = None) -> dict:
    """``bxopt sensitivity FILE --out DIR``: FILE is a sweep file (``bxopt.sweep``; method
    "sobol" or "morris" for the global indices over its ranges, with an optional
    ``[sensitivity]`` table: local, local_method, names, output, h) or a plain scenario
    file (local sensitivities only). Writes sensitivity.json, report.md and its figures."""
    import json

    from .config import check_table, read_toml, scenario_from_dict
    from .sweep import parse_spec, read_rows, sweep

    path, out = Path(path), Path(out)
    raw = read_toml(path)                      # checked: encodings, size, nesting
    text = path.read_text(encoding="utf-8-sig")   # echoed in the report
    if "base" not in raw:                      # a scenario file: local sensitivities at it
        raw = {"base": raw, "method": "list", "parameters": {}}
        spec = None
    else:
        spec = parse_spec(raw, path.parent)
    st = check_table(raw.get("sensitivity", {}), _SENS_KEYS, "sensitivity")
    d = spec.base_dict() if spec is not None else raw["base"]
    base = scenario_from_dict(d)
    main = st.get("output", (spec.outputs[0] if spec is not None else "peak.F_toe"))
    res: dict = {"file": str(path), "output": main}
    gl = None
    if do_global and spec is not None and spec.method in GLOBAL_METHODS:
        r = sweep(spec, out / "global", workers=workers, scheduler=scheduler, resume=resume, force=force,
                  progress=progress)
        rows = read_rows(r.path)
        gl = {"method": spec.method, "n_cases": r.n, "counts": r.counts, "names": list(spec.names),
              "bounds": [[p.low, p.high] for p in spec.params], "indices": global_indices(spec, rows)}
        res["global"] = gl
    elif do_global and spec is not None:
        raise InputError("method", f"a global sensitivity needs method = \"sobol\" or \"morris\", got {spec.method!r}")
    loc = None
    if do_local and st.get("local", True):
        outputs = list(dict.fromkeys([main, *LOCAL_OUTPUTS])) if main.startswith("peak.") else list(LOCAL_OUTPUTS)
        if (out / "local").exists() and not force and not resume:
            raise InputError("--out", f"{out / 'local'} exists: --force to start over")
        loc = local_sensitivities(d, st.get("names"), outputs, method=st.get("local_method", "auto"),
                                  h=float(st.get("h", 1e-4)), workers=workers or 1, out=out / "local",
                                  log=log if progress else None)
        res["local"] = loc.to_dict()
    out.mkdir(parents=True, exist_ok=True)
    (out / "sensitivity.json").write_text(json.dumps(res, indent=2, default=float))
    rows = read_rows(out / "global" / "rows.csv") if gl is not None else []
    write_report(out, text, path, base, main, loc, gl, rows)
    return res


def write_report(out: Path, text: str, path: Path, base, main: str, loc: LocalResult | None, gl: dict | None,
                 rows: list[dict]) -> Path:
    """report.md with tornado.png (local elasticities), indices.png (Sobol S1/ST or Morris
    mu*/sigma with 95 % intervals), scatter.png (the global sweep) and the inputs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [f"# Sensitivity report: {base.title or path.name}", "",
             f"Main output: `{main}`. Input file `{path}` (echoed at the end).", ""]
    if loc is not None:
        rk = loc.ranked(main) if main in loc.outputs else loc.ranked(loc.outputs[0])
        top = [r for r in rk if r[1] == r[1]][:20]
        fig, ax = plt.subplots(figsize=(7, 0.35 * len(top) + 1.2))
        ax.barh(range(len(top))[::-1], [r[1] for r in top], color=["C3" if r[1] > 0 else "C0" for r in top])
        ax.set_yticks(range(len(top))[::-1], [r[0] for r in top], fontsize=8)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel(f"elasticity of {main}: (d y / d v) v / y")
        ax.set_title(f"local sensitivities ({loc.method})", fontsize=10)
        fig.tight_layout()
        fig.savefig(out / "tornado.png", dpi=110)
        plt.close(fig)
        k = loc.outputs.index(main) if main in loc.outputs else 0
        lines += ["## Local sensitivities", "", f"Method: {loc.method} ({loc.note}). At {loc.outputs[k]} = "
                  f"{loc.y[k]:.6g}.", "", "![tornado](tornado.png)", "",
                  "| rank | design name | value | d y / d v | elasticity |", "| --- | --- | --- | --- | --- |"]
        for j, (n, e, g) in enumerate(rk, 1):
            v = loc.values[loc.names.index(n)]
            lines.append(f"| {j} | `{n}` | {v:.6g} | {g:.4g} | {'n/a (v = 0)' if e != e else f'{e:.4g}'} |")
        lines.append("")
        others = [o for o in loc.outputs if o != loc.outputs[k]]
        if others:
            lines += ["Largest elasticities of the other outputs:", ""]
            for o in others:
                r3 = [r for r in loc.ranked(o) if r[1] == r[1]][:3]
                lines.append(f"- `{o}` = {loc.y[loc.outputs.index(o)]:.6g}: " +
                             ", ".join(f"`{n}` {e:+.3g}" for n, e, _ in r3))
            lines.append("")
    if gl is not None:
        names = gl["names"]
        ind = gl["indices"].get(main, {})
        lines += [f"## Global sensitivity ({gl['method']})", "",
                  f"{gl['n_cases']} cases over the ranges below; rows by status: "
                  f"{', '.join(f'{v} {k}' for k, v in sorted(gl['counts'].items()))}. "
                  f"Intervals: {CONF_LEVEL:.0%} bootstrap (SALib).", ""]
        if "error" in ind:
            lines += [f"Indices of `{main}` not computed: {ind['error']}.", ""]
        elif ind:
            fig, ax = plt.subplots(figsize=(7, 3.5))
            x = np.arange(len(names))
            if gl["method"] == "sobol":
                ax.bar(x - 0.2, ind["S1"], 0.4, yerr=ind["S1_conf"], capsize=3, label="first order S1")
                ax.bar(x + 0.2, ind["ST"], 0.4, yerr=ind["ST_conf"], capsize=3, label="total ST")
                ax.set_ylabel(f"Sobol index of {main}")
                hdr = "| name | range | S1 | +- | ST | +- |"
                body = [f"| `{n}` | {lo:g} .. {hi:g} | {a:.3f} | {ca_:.3f} | {t:.3f} | {ct:.3f} |"
                        for n, (lo, hi), a, ca_, t, ct in zip(names, gl["bounds"], ind["S1"], ind["S1_conf"],
                                                              ind["ST"], ind["ST_conf"])]
            else:
                ax.bar(x - 0.2, ind["mu_star"], 0.4, yerr=ind["mu_star_conf"], capsize=3, label="mu*")
                ax.bar(x + 0.2, ind["sigma"], 0.4, label="sigma")
                ax.set_ylabel(f"Morris measures of {main}")
                hdr = "| name | range | mu* | +- | mu | sigma |"
                body = [f"| `{n}` | {lo:g} .. {hi:g} | {a:.4g} | {c:.3g} | {m:.4g} | {s:.4g} |"
                        for n, (lo, hi), a, c, m, s in zip(names, gl["bounds"], ind["mu_star"],
                                                           ind["mu_star_conf"], ind["mu"], ind["sigma"])]
            ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
            ax.legend(fontsize=8)
            fig.tight_layout()
            fig.savefig(out / "indices.png", dpi=110)
            plt.close(fig)
            lines += ["![indices](indices.png)", "", hdr, "| " + " | ".join(["---"] * 6) + " |", *body, ""]
        ok = [r for r in rows if r["status"] == "ok" and r.get(main) is not None]
        if ok and names:
            nc = min(3, len(names))
            nr = math.ceil(len(names) / nc)
            fig, axs = plt.subplots(nr, nc, figsize=(3.2 * nc, 2.6 * nr), squeeze=False)
            for j, n in enumerate(names):
                a = axs[j // nc][j % nc]
                a.plot([r[n] for r in ok], [r[main] for r in ok], ".", ms=2, alpha=0.5)
                a.set_xlabel(n, fontsize=8)
                a.set_ylabel(main, fontsize=8)
            for j in range(len(names), nr * nc):
                axs[j // nc][j % nc].axis("off")
            fig.tight_layout()
            fig.savefig(out / "scatter.png", dpi=100)
            plt.close(fig)
            lines += ["Scatter of the sweep (the cases that ran):", "", "![scatter](scatter.png)", ""]
    lines += ["## Inputs", "", f"`{path}`:", "", "```toml", text.rstrip(), "```", ""]
    p = out / "report.md"
    p.write_text("\n".join(lines))
    return p
