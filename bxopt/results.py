"""Result types: a Trajectory with named channels and units, written as CSV and JSON."""

from __future__ import annotations

import csv
import platform
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from .errors import Status

#: The channels ``Trajectory.peaks`` reports (F_toe: the resultant of F_toe_x, F_toe_y).
PEAK_CHANNELS = ["F_toe", "F_toe_t", "F_toe_n", "F_body_x", "F_body_y", "M_body", "tau1", "tau2", "tau3", "tau4"]


@dataclass
class PhaseInfo:
    """One simulated phase: name, kind, global start/end time (s) and solver statistics."""

    name: str
    kind: str
    t_start: float
    t_end: float
    stats: dict = field(default_factory=dict)


class Rows(Mapping):
    """Channels that are the rows of one matrix (channels x samples): ``names`` -> row
    (a view), built without a dict of views (a phase's and a run's trajectory)."""

    __slots__ = ("_names", "_index", "_m")

    def __init__(self, names: Sequence[str], m: np.ndarray) -> None:
        self._names = tuple(names)
        self._index = _row_index(self._names)
        self._m = m

    def __getitem__(self, name: str) -> np.ndarray:
        return self._m[self._index[name]]

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)

    def __reduce__(self):
        return (dict, (dict(self.items()),))


@lru_cache(maxsize=64)
def _row_index(names: tuple[str, ...]) -> dict[str, int]:
    return {n: i for i, n in enumerate(names)}


class Channels(Mapping):
    """A run's channels: the integrated ones (``base``) and groups derived from them,
    each computed on the first read of any of its names (``groups``: (names, a function
    returning name -> array)), so a caller that never reads the head swing or the Fc1
    readings does not pay for them. Iterates the base names, then each group's; pickles
    and copies as a plain dict of every channel."""

    __slots__ = ("_base", "_groups", "_owner", "_done")

    def __init__(self, base: Mapping[str, np.ndarray],
                 groups: Sequence[tuple[Sequence[str], Callable[[], Mapping[str, np.ndarray]]]] = ()) -> None:
        self._base = base                   # kept as given (a run's Rows), not copied
        self._groups = [(tuple(n), f) for n, f in groups]
        self._owner = {n: k for k, (names, _) in enumerate(self._groups) for n in names if n not in self._base}
        self._done: dict[str, np.ndarray] = {}

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._base[name]
        except KeyError:
            pass
        if name not in self._done:
            names, f = self._groups[self._owner[name]]         # KeyError: no such channel
            vals = f()
            self._done.update((n, vals[n]) for n in names)
        return self._done[name]

    def __contains__(self, name: object) -> bool:
        return name in self._base or name in self._owner

    def __iter__(self) -> Iterator[str]:
        yield from self._base
        yield from self._owner

    def __len__(self) -> int:
        return len(self._base) + len(self._owner)

    def __reduce__(self):
        return (dict, (dict(self.items()),))


@dataclass(frozen=True)
class Trajectory:
    """Samples of a run on the output grid, built once (frozen: ``dataclasses.replace``
    makes a changed copy).

    t: global time, s, shape (n,). phase: phase name per sample, shape (n,); at a
    phase boundary the end of one phase and the start of the next share a time.
    channels: name -> array (n,), SI units in ``units``. ``status`` a ``Status`` ("ok",
    "failed", ...; both backends), with a human ``message``; a failed run keeps what it
    computed. ``stacked``: (names, matrix) when the channels are the rows of one matrix
    (``concat`` then stacks phases in one copy).
    """

    t: np.ndarray
    phase: np.ndarray
    channels: Mapping[str, np.ndarray]
    units: dict[str, str]
    phases: list[PhaseInfo]
    status: Status = Status.OK
    message: str = "ok"
    scenario: Mapping = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
    stacked: tuple | None = field(default=None, repr=False, compare=False)

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "t":
            return self.t
        try:
            return self.channels[name]
        except KeyError:
            raise KeyError(f"no channel {name!r}; channels: {', '.join(self.channels)}") from None

    def __len__(self) -> int:
        return len(self.t)

    @property
    def ok(self) -> bool:
        return self.status == Status.OK

    def select(self, phase: str) -> Trajectory:
        """The samples of one phase (by name)."""
        k = self.phase == phase
        return Trajectory(self.t[k], self.phase[k], {n: c[k] for n, c in self.channels.items()},
                          self.units, [p for p in self.phases if p.name == phase],
                          self.status, self.message, self.scenario,
                          [e for e in self.events if e.get("phase") == phase])

    def peak(self, name: str) -> tuple[float, float]:
        """(max |channel|, time of it), in the channel's unit and s."""
        y = np.abs(self[name])
        j = int(np.argmax(y))
        if y[j] != y[j]:                    # argmax stops at a NaN: take the largest number
            j = int(np.nanargmax(y))
        return float(y[j]), float(self.t[j])

    def peaks(self, names: Iterable[str] | None = None) -> dict:
        """Peak magnitudes of the force channels (``PEAK_CHANNELS``, or those of ``names``
        among them) with their times, the phase of each and whether it lies at that
        phase's first or last sample (``at_window_edge``)."""
        out = {}
        asked = None if names is None else set(names)
        for n in PEAK_CHANNELS if asked is None else [n for n in PEAK_CHANNELS if n in asked]:
            y = np.hypot(self["F_toe_x"], self["F_toe_y"]) if n == "F_toe" else np.abs(self[n])
            j = int(np.argmax(y))
            if y[j] != y[j]:
                j = int(np.nanargmax(y))
            out[n] = {"value": float(y[j]), "t": float(self.t[j]), "unit": "N" if n == "F_toe" else self.units[n],
                      **self._where(j)}
        return out

    def _where(self, j: int) -> dict:
        """The phase of sample j and whether it is at that phase's first or last sample
        (by time: a phase's boundary samples may repeat the same time)."""
        name = self.phase[j]
        k = np.flatnonzero(self.phase == name)
        t0, t1, tj = self.t[k[0]], self.t[k[-1]], self.t[j]
        edge = "first" if abs(tj - t0) <= 1e-12 else ("last" if abs(tj - t1) <= 1e-12 else None)
        return {"phase": str(name), "at_window_edge": edge is not None, "edge": edge}

    def peak_report(self) -> dict:
        """Honest peaks: per phase and over the run, the toe force (resultant F_toe,
        tangential F_toe_t, normal F_toe_n) and the body's contact force (F_contact, the
        resultant of N and friction), each with its time, phase and window-edge flag; the
        impacts' average forces (touch-downs: impulse / impact_duration at the toe and
        normal to the surface; a phase's start and a motion's stop: the toe's impulse over
        the phase's impact_duration); one line per peak at a phase's first or last sample
        (``flags``) and per requested contact that never happened (``warnings``, with the
        minimum gap)."""
        y = {"F_toe": np.hypot(self["F_toe_x"], self["F_toe_y"]), "F_toe_t": np.abs(self["F_toe_t"]),
             "F_toe_n": np.abs(self["F_toe_n"]), "F_contact": np.hypot(self["N"], self["F_fric"])}
        names = list(dict.fromkeys(self.phase.tolist()))

        def best(v, k):
            i = k[int(np.nanargmax(v[k]))] if np.any(np.isfinite(v[k])) else k[0]
            return {"value": float(v[i]), "t": float(self.t[i]), "unit": "N", **self._where(int(i))}

        allk = np.arange(len(self))
        cycle = {n: best(v, allk) for n, v in y.items()}
        phases = {ph: {n: best(v, np.flatnonzero(self.phase == ph)) for n, v in y.items()} for ph in names}
        sph = {p.get("name"): p for p in (self.scenario or {}).get("phases", [])}
        impacts = []
        for e in self.events:
            if e.get("kind") == "touchdown":
                impacts.append({"kind": "touchdown", "phase": e["phase"], "t": e["t"],
                                "impulse_toe_Ns": float(np.hypot(*e["impulse_toe_Ns"])),
                                "toe_N": e["avg_force_toe_N"], "normal_N": e["avg_force_normal_N"],
                                "duration_s": e["impact_duration_s"]})
            elif e.get("kind") in ("phase_start", "motion_stop") and "impulse_toe_Ns" in e:
                dur = (sph.get(e["phase"], {}).get("contact") or {}).get("impact_duration", 6.8e-3)
                imp = float(np.hypot(*e["impulse_toe_Ns"]))
                impacts.append({"kind": e["kind"], "phase": e["phase"], "t": e["t"], "impulse_toe_Ns": imp,
                                "toe_N": imp / dur, "normal_N": None, "duration_s": dur})
        flags = [f"{n} peak {pk['value']:.4g} N of phase {ph} at its {pk['edge']} sample (t = {pk['t']:.6g} s): "
                 "the window may cut the peak" for ph, d in phases.items() for n, pk in d.items()
                 if pk["at_window_edge"] and pk["value"] > 0]
        warnings = []
        for ph in names:
            spec = sph.get(ph, {})
            model = (spec.get("contact") or {}).get("model", "none")
            walls = (spec.get("pallet") or {}).get("walls")
            if model == "none" or (spec.get("kind") == "SF2a" and walls is None):
                continue
            k = np.flatnonzero(self.phase == ph)
            touched = np.any(self["contact"][k] > 0.5) or any(e.get("kind") == "touchdown" and e.get("phase") == ph
                                                              for e in self.events)
            if not touched:
                i = k[int(np.nanargmin(self["gap"][k]))]
                warnings.append({"phase": ph, "contact": model, "min_gap_m": float(self["gap"][i]),
                                 "t": float(self.t[i]),
                                 "message": f"phase {ph}: contact = {model!r} was requested but the body never "
                                            f"touched (minimum gap {self['gap'][i] * 1e3:.3g} mm at t = "
                                            f"{self.t[i]:.4g} s)"})
        return {"cycle": cycle, "phases": phases, "impacts": impacts, "flags": flags, "warnings": warnings}

    def residuals(self) -> dict:
        """Largest constraint, energy and momentum residuals over the run."""
        return {
            "C_max_m": float(np.nanmax(self["C_res"])),
            "Cd_max_m_per_s": float(np.nanmax(self["Cd_res"])),
            "energy_max_J": float(np.nanmax(np.abs(self["E_res"]))),
            "energy_max_relative": float(np.nanmax(np.abs(self["E_res"])) / max(
                np.nanmax(np.abs(self["T"])) + np.nanmax(np.abs(self["V"])), 1e-300)),
            "momentum_max_N": float(np.nanmax(np.hypot(self["mom_res_x"], self["mom_res_y"]))),
        }

    def contact_summary(self) -> dict:
        """Contact diagnostics: time in contact, peak normal force, and the patch moment
        ratio |M_c| / (N a) (above 1 the flattened patch could not carry the moment; the
        rigid model reports it, the compliant one caps it)."""
        k = (self["contact"] > 0.5) & (self["N"] > 1e-9)
        if not np.any(k):
            return {"samples_in_contact": 0}
        a = float(self.scenario.get("bird", {}).get("a", np.nan))
        ratio = np.abs(self["M_c"][k]) / (self["N"][k] * a)
        j = int(np.nanargmax(ratio))
        over = np.nonzero(ratio > 1.0)[0]
        return {"samples_in_contact": int(k.sum()), "N_max_N": float(np.max(self["N"][k])),
                "patch_moment_ratio_max": float(ratio[j]), "patch_moment_ratio_max_t": float(self.t[k][j]),
                "patch_moment_exceeded_first_t": float(self.t[k][over[0]]) if over.size else None}

    def summary(self, only: Iterable[str] | None = None) -> dict:
        """Peaks, residuals, per-phase solver statistics, versions and the scenario; with
        ``only``, just those top-level keys (each section computed only if asked: a sweep
        that keeps one residual does not build the peak report)."""
        import casadi

        from .hybrid.cycle import cycle_summary
        from .version import VERSION

        n = len(self)
        sections = {
            "status": lambda: self.status,
            "message": lambda: self.message,
            "samples": lambda: n,
            "t_end": lambda: float(self.t[-1]) if n else 0.0,
            "peaks": lambda: self.peaks() if n else {},
            "peak_report": lambda: self.peak_report() if n and "N" in self.channels else {},
            "residuals": lambda: self.residuals() if n else {},
            "contact": lambda: self.contact_summary() if n else {},
            # wall times are left out (they go to the console): a summary is deterministic
            "phases": lambda: [{**p.__dict__, "stats": {k: v for k, v in p.stats.items() if k != "wall_s"}}
                               for p in self.phases],
            "cycle": lambda: cycle_summary(self) if n else {},
            "events": lambda: self.events,
            "versions": lambda: {"bxopt": VERSION, "casadi": casadi.__version__, "numpy": np.__version__,
                                 "python": platform.python_version()},
            "scenario": lambda: dict(self.scenario),
        }
        keep = None if only is None else set(only)
        return {k: f() for k, f in sections.items() if keep is None or k in keep}

    def to_csv(self, path: str | Path) -> Path:
        """Write t, phase and every channel; the header names carry units, e.g. ``F_toe_x [N]``
        (to a temporary file renamed at the end: never a truncated file under ``path``)."""
        from .output import atomic_write

        return atomic_write(path, self._csv)

    def _csv(self, path: Path) -> None:
        names = list(self.channels)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["t [s]", "phase"] + [f"{n} [{self.units[n]}]" for n in names])
            cols = np.column_stack([self.channels[n] for n in names]) if names else np.zeros((len(self), 0))
            for i in range(len(self)):
                w.writerow([f"{self.t[i]:.9g}", self.phase[i]] + [f"{x:.9g}" for x in cols[i]])

    def write_summary(self, path: str | Path, extra: dict | None = None) -> Path:
        """``summary()`` (updated by ``extra``) as JSON, written atomically."""
        from .output import write_json

        return write_json(path, {**self.summary(), **(extra or {})}, default=jsonable)

    def write(self, out_dir: str | Path) -> dict[str, Path]:
        """Write ``trajectory.csv`` and ``summary.json`` into ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        csv_path = self.to_csv(out / "trajectory.csv")
        js = self.write_summary(out / "summary.json")        # last: its status marks the pair complete
        return {"trajectory": csv_path, "summary": js}


def jsonable(o):
    """``json.dumps`` default for numpy arrays and scalars, tuples and anything else (as str)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, tuple):
        return list(o)
    return str(o)


def concat(parts: list[Trajectory], events: list[dict] | None = None) -> Trajectory:
    """Join phase trajectories in order (status and message of the last; ``events`` the
    run's event records, default: the parts' own)."""
    if not parts:
        raise ValueError("nothing to join")
    if events is None:
        events = [e for p in parts for e in p.events]
    first = parts[0]
    names = list(first.channels)
    rows = [p.stacked for p in parts]                        # (names, matrix) kept by simulate
    stacked = None
    if len(parts) == 1:
        channels = dict(first.channels)
        stacked = first.stacked
    elif all(r is not None and r[0] == names for r in rows):
        M = np.concatenate([r[1] for r in rows], axis=1)
        channels = Rows(names, M)
        stacked = (names, M)
    elif all(list(p.channels) == names for p in parts):      # one stacked copy, channels as its rows
        M = np.hstack([np.array([p.channels[n] for n in names], dtype=float) for p in parts])
        channels = dict(zip(names, M))
        stacked = (names, M)
    else:
        channels = {n: np.concatenate([p.channels[n] for p in parts]) for n in names}
    return Trajectory(
        t=np.concatenate([p.t for p in parts]) if len(parts) > 1 else first.t,
        phase=np.concatenate([p.phase for p in parts]) if len(parts) > 1 else first.phase,
        channels=channels,
        units=dict(first.units),
        phases=[ph for p in parts for ph in p.phases],
        status=parts[-1].status, message=parts[-1].message, scenario=first.scenario, events=list(events),
        stacked=stacked,
    )
