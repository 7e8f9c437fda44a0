"""What "shackle force" means, side by side (issue 12): three labelled readings.

* ``toe``: the physical force of the shackle on the toe (the toe constraint's multiplier,
  bxopt's ``F_toe_*``), tangential ``_t`` along the shackle and normal ``_n``.
* ``Fc1``: the thesis's Table 3-4 "constraint force" Fc1, which equals bxopt's
  ``F_toe - F_body`` (the toe force less the leg's force on the body at the hip cut): at
  rest it is the legs' weight only, not the load on the shackle.
* ``body``: the shackle surface's force on the body, normal ``N`` and friction
  ``F_T = F_fric`` (the thesis's 50 N in F-1 fits mu N at the impact).

``channels(tr)`` gives ``Fc1_x, Fc1_y, Fc1_t, Fc1_n, F_toe_mag, Fc1_mag, F_body_contact_mag``
of a Trajectory (N); ``summary(tr, phase, window)`` gives each reading's peaks over a
phase-local time window (s), e.g. SF-2b's 0.08-0.12 s where the thesis reads its 30 N.
"""

from __future__ import annotations

import numpy as np

#: reading -> (label, channels (tangential, normal))
READINGS = {
    "toe": ("physical shackle force on the toe (F_toe)", ("F_toe_t", "F_toe_n")),
    "Fc1": ("thesis Table 3-4 Fc1 = F_toe - F_body", ("Fc1_t", "Fc1_n")),
    "body": ("shackle surface on the body (friction F_T, normal N)", ("F_fric", "N")),
}


#: The channels ``channels`` gives, all in N.
NAMES = ("Fc1_x", "Fc1_y", "Fc1_t", "Fc1_n", "F_toe_mag", "Fc1_mag", "F_body_contact_mag")
UNITS = dict.fromkeys(NAMES, "N")


def channels(tr) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The Fc1 components and the magnitudes of the three readings (N) of ``tr``, with
    their units (the caller builds the Trajectory that holds them)."""
    th = tr["theta"]
    fx, fy = tr["F_toe_x"] - tr["F_body_x"], tr["F_toe_y"] - tr["F_body_y"]
    ct, st = np.cos(th), np.sin(th)
    ch = dict(Fc1_x=fx, Fc1_y=fy, Fc1_t=fx * ct + fy * st, Fc1_n=-fx * st + fy * ct,
              F_toe_mag=np.hypot(tr["F_toe_x"], tr["F_toe_y"]), Fc1_mag=np.hypot(fx, fy),
              F_body_contact_mag=np.hypot(tr["N"], tr["F_fric"]))
    return ch, dict(UNITS)


def summary(tr, phase: str | None = None, window: tuple[float, float] | None = None) -> dict:
    """Peaks |.| of each reading's tangential and normal force (N) and their times (s,
    phase-local when ``phase`` is given) over ``window`` (phase-local, s); the impact's
    body forces (impulse / the impact duration, and mu times it) per touch-down."""
    q = tr.select(phase) if phase else tr
    t = q.t - (q.t[0] if phase else 0.0)
    k = np.ones(t.size, bool) if window is None else (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)
    out: dict = {"window_s": list(window) if window else None}
    for key, (label, (ct, cn)) in READINGS.items():
        ent = {"label": label}
        for comp, name in (("tangential", ct), ("normal", cn)):
            y = np.abs(q[name][k]) if k.any() else np.array([np.nan])
            i = int(np.argmax(np.nan_to_num(y, nan=-1.0)))
            ent[f"{comp}_max_N"] = float(y[i])
            ent[f"{comp}_t_s"] = float(t[k][i]) if k.any() else None
        out[key] = ent
    mu = {p["name"]: p["contact"]["mu"] for p in tr.scenario.get("phases", [])} if tr.scenario else {}
    out["impacts"] = [{"t": e["t"], "phase": e["phase"], "body_normal_avg_N": e["avg_force_normal_N"],
                       "body_friction_mu_N": (mu.get(e["phase"]) or 0.0) * e["avg_force_normal_N"],
                       "toe_avg_N": e["avg_force_toe_N"]}
                      for e in tr.events if e.get("kind") == "touchdown" and (phase is None or e["phase"] == phase)]
    return out
