"""A built model is one set of CasADi Functions with every number in p: it pickles,
runs in another process, and one integrator serves different birds and designs."""

import pickle
import subprocess
import sys

import numpy as np
from problems import f1

from bxopt.backends.idas import integrate
from bxopt.hybrid.phases import model_spec, output_grid, pack_params
from bxopt.model.side import build_model


def _setup(scenario):
    ph = scenario.phases[0]
    model = build_model(model_spec(scenario, ph))
    p = pack_params(model, scenario, ph, scenario.shackle.theta, ph.duration)
    x0 = np.asarray(model.init(ph.initial.phi, ph.initial.dphi, p)).ravel()
    return model, p, x0, output_grid(ph.duration, 0.01)


def test_model_pickles_and_runs_in_another_process(tmp_path):
    s = f1()
    model, p, x0, grid = _setup(s)
    here = integrate(model, p, x0, grid, 1e-8, 1e-10)["x"]
    blob = tmp_path / "job.pkl"
    blob.write_bytes(pickle.dumps((model, p, x0, grid)))
    code = (
        "import pickle, sys, numpy as np\n"
        "from bxopt.backends.idas import integrate\n"
        f"model, p, x0, grid = pickle.loads(open({str(blob)!r}, 'rb').read())\n"
        "np.save(sys.argv[1], integrate(model, p, x0, grid, 1e-8, 1e-10)['x'])\n"
    )
    out = tmp_path / "x.npy"
    subprocess.run([sys.executable, "-c", code, str(out)], check=True)
    assert np.array_equal(np.load(out), here)  # same binary functions, same numbers


def test_integrator_serializes():
    import casadi as ca

    s = f1()
    model, p, x0, grid = _setup(s)
    F = model.integrator(tuple(grid), 1e-8, 1e-10)
    G = ca.Function.deserialize(F.serialize())
    z0 = model.z_init(x0, p, 0.0)
    assert np.allclose(np.asarray(G(x0=x0, z0=z0, p=p)["xf"]), np.asarray(F(x0=x0, z0=z0, p=p)["xf"]))


def test_one_integrator_for_other_birds_and_designs():
    """Mass, lengths, D and the finger peak are parameters: no rebuild, different answers."""
    s = f1()
    model, p, x0, grid = _setup(s)
    F = model.integrator(tuple(grid), 1e-8, 1e-10)
    p2 = p.copy()
    p2[model.index("m4")] = 2.43
    p2[model.index("D")] = 0.2
    p2[model.index("F_peak")] = 30.0
    x02 = np.asarray(model.init(s.phases[0].initial.phi, s.phases[0].initial.dphi, p2)).ravel()
    a = integrate(model, p, x0, grid, 1e-8, 1e-10)["x"]
    b = integrate(model, p2, x02, grid, 1e-8, 1e-10)["x"]
    assert model.integrator(tuple(grid), 1e-8, 1e-10) is F  # cached, not rebuilt
    assert np.max(np.abs(a[-1, 4:9] - b[-1, 4:9])) > 1e-2
