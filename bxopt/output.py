"""An output directory that never holds a half-written or mixed result.

``prepare_out`` checks ``--out`` before any simulation (a file in the way, a parent that
is a file, no write permission: one-line ``InputError``). ``begin_run`` removes the files
an earlier bxopt run left there (those its manifest lists, and bxopt's own file names)
and writes ``summary.json`` with status "incomplete"; every result file is then written
to a temporary name and renamed (``atomic_write``), and ``summary.json`` is rewritten
last with the run's final status ("ok", "failed" or "incomplete"). A run killed at any
moment thus leaves either a complete result or one whose summary says "incomplete";
other files in the directory are left alone.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError

#: The manifest of what the last run wrote into a directory (one name a line).
MANIFEST = ".bxopt-files"
#: File names bxopt writes into an output directory (removed as stale before a new run
#: even without a manifest). Figures: ``bxopt.plotting.write_figures``.
OWN_FILES = ("trajectory.csv", "summary.json", "solver.log", "motion.gif", "snapshots.png", "centre.png",
             "shackle_forces.png", "body_load.png", "joint_torques.png", "energy.png", "motion3d.png", "head.png")


def prepare_out(path: str | Path, field: str = "--out") -> Path:
    """The output directory ``path``, created if needed and checked writable; InputError
    (naming ``field``) if a file is in the way or it cannot be written."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(field, f"{p} exists and is not a directory; give a directory")
    anc = p
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if anc.exists() and not anc.is_dir():
        raise InputError(field, f"{anc} is a file, so the directory {p} cannot be created")
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=p, prefix=".bxopt-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise InputError(field, f"cannot write into {p}: {e.strerror or e}") from None
    return p


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it to ``path``
    (a reader never sees a partial file; a failure leaves the old file and no temporary)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_json(path: str | Path, obj, default=None) -> Path:
    """``obj`` as indented JSON, atomically."""
    text = json.dumps(obj, indent=2, default=default)
    return atomic_write(path, lambda t: t.write_text(text))


@contextmanager
def staging(out: Path) -> Iterator[Path]:
    """A temporary directory inside ``out`` for writers that make several files (figures):
    move them into ``out`` with ``publish``; the directory is removed afterwards."""
    d = Path(tempfile.mkdtemp(dir=out, prefix=".bxopt-stage-"))
    try:
        yield d
    finally:
        for f in d.iterdir():
            f.unlink()
        d.rmdir()


def publish(files: list[Path], out: Path) -> list[Path]:
    """Rename staged ``files`` into ``out`` (same file system: each rename is atomic)."""
    done = []
    for f in files:
        target = out / f.name
        os.replace(f, target)
        done.append(target)
    return done


def stale_files(out: Path) -> list[Path]:
    """Files of an earlier bxopt run in ``out``: its manifest's and bxopt's own names."""
    names = set(OWN_FILES)
    man = out / MANIFEST
    if man.is_file():
        try:
            names |= {n.strip() for n in man.read_text(errors="replace").splitlines() if n.strip()}
        except OSError:
            pass
    own = [out / n for n in names if "/" not in n and n not in (".", "..") and (out / n).is_file()]
    # temporary files of a run killed while writing (atomic_write's names)
    tmps = [f for f in out.glob(".*.tmp") if f.is_file() and f.name[1:].split(".")[0] in {n.split(".")[0]
                                                                                           for n in names}]
    return sorted(set(own + tmps))


def begin_run(out: Path, note: dict | None = None) -> list[Path]:
    """Remove an earlier run's files from ``out`` and mark the directory's result
    incomplete (``summary.json`` status "incomplete") until ``finish_run``. Returns the
    removed files."""
    removed = stale_files(out)
    try:
        for f in removed:
            f.unlink()
        for d in out.glob(".bxopt-stage-*"):        # figures of a run killed while writing them
            if d.is_dir():
                shutil.rmtree(d, ignore_errors=True)
        write_manifest(out, ["summary.json"])
        write_json(out / "summary.json", {"status": "incomplete", "message": "the run has not finished (it is "
                                          "running, or was stopped before writing its results)", **(note or {})})
    except OSError as e:
        raise InputError("--out", f"cannot prepare {out}: {e.strerror or e}") from None
    return removed


def write_manifest(out: Path, names: list[str]) -> Path:
    """The manifest of the files this run wrote (so the next run can remove them)."""
    text = "".join(f"{n}\n" for n in dict.fromkeys(names))
    return atomic_write(out / MANIFEST, lambda t: t.write_text(text))
