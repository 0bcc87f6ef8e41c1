"""YADE frame files (written by ``sims/yade``) -> :class:`cg.Frame`.

``sims/yade`` exports one ``.npz`` archive per frame (``post/frame_<step>.npz``) and a wall log
``post/walls.txt`` with the same columns and meaning as the LIGGGHTS one (``time step`` and,
per wall ``xlo xhi ylo yhi zlo zhi``, ``W_x W_y W_z W_vx W_vy W_vz W_fx W_fy W_fz``: plate
centre, commanded velocity, force **on the wall from the particles**), so
:func:`read_wall_log` here is the LIGGGHTS reader.

Frame archive (format ``cg-yade-frame/1``; n particles, m pair contacts, k wall contacts;
SI units; YADE body ids; see ``sims/yade/README.md``):

========================  =========  ============================================================
array                     shape      content
========================  =========  ============================================================
ids                       (n,)       YADE body ids of the spheres (walls are bodies 0..5)
pos, vel                  (n, 3)     centre (m) and velocity (m/s; YADE's leapfrog velocity of the
                                     last move, i.e. at t - dt/2)
radius, mass              (n,)
time, step                ()         t = step * dt; step 0 = start of the test
box                       (3, 2)     wall planes [[xlo, xhi], [ylo, yhi], [zlo, zhi]] (the sample
                                     box, not a domain); the cell [0, hSize_aa] if periodic;
                                     NaN if neither (then Frame.box is None)
inter_id1, inter_id2      (m,)       sphere-sphere contacts
inter_force_on_id1        (m, 3)     force on id1 from id2 (= -(normalForce + shearForce): YADE's
                                     phys forces act on id2)
inter_point               (m, 3)     YADE contact point (middle of the overlap)
inter_branch              (m, 3)     X_id1 - X_id2 - hSize . cellDist (the periodic image of id2)
wall_body                 (k,)       wall body id 0..5 = xlo xhi ylo yhi zlo zhi (LIGGGHTS' mesh
                                     index)
wall_particle             (k,)       sphere id
wall_force_on_particle    (k, 3)
wall_point                (k, 3)     the contact point (middle of the overlap), not the wall centre
========================  =========  ============================================================

Optional: ``periodic`` (3,) bool, ``cell`` (3, 3) hSize, ``volume`` (box volume used for the
stresses below), ``force`` (n, 3) contact-force sum per sphere (no gravity), ``dt``, ``format``,
``yade_getstress`` (``utils.getStress(volume)``), ``yade_lw_contact_point`` (the same sum with
the contact point instead of the wall centre as the wall end of sphere-wall branches) and
``yade_lw_wall_term`` (their difference), all (3, 3) and compression-negative like cg;
``wall_names`` (6,), ``walls_pos``, ``walls_vel``, ``walls_force`` (6, 3): the wall-log row of
this step.

Mapping to :class:`cg.Frame`: ``pair_i``/``pair_j`` = indices of ``inter_id1``/``inter_id2``,
``pair_force`` = ``inter_force_on_id1`` (force on i from j), ``pair_branch`` = ``inter_branch``
(= X_i - X_j, the cg convention; passed on for periodic frames and checked against the
positions otherwise), ``wall_id`` = ``wall_body``, ``wall_force`` = ``wall_force_on_particle``.

Every bad input raises :class:`DumpError` with a message starting with the file path: missing
file, not an npz archive, a damaged archive member, a missing array (named), a wrong shape or
dtype, a non-finite value (array and row), a non-integer or out-of-range id or step, negative or
duplicate ids, a contact naming an id that is not in ``ids`` (array, row, id), non-positive
radius or mass, a box with lower bound above upper bound, branches that do not match the
positions (tests/test_fuzz.py feeds it arbitrary and damaged archives).
"""
from __future__ import annotations

import os
import tokenize
import warnings
import zipfile
import zlib
from typing import Iterable, Iterator, Optional, Sequence, Union

import numpy as np

from ..frame import Frame, FrameError
from .errors import DumpError
from .liggghts import WallLog, expand_paths, read_wall_log

__all__ = ["FORMAT", "WALL_NAMES", "REQUIRED", "read_frame", "iter_frames", "list_steps",
           "read_wall_log", "WallLog", "load_arrays"]

PathLike = Union[str, os.PathLike]
Files = Union[PathLike, Sequence[PathLike]]

FORMAT = "cg-yade-frame/1"
WALL_NAMES = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")
#: required arrays: name -> (shape with 'n' / 'm' / 'k' row counts, kind 'f' float or 'i' integer)
REQUIRED = {
    "ids": (("n",), "i"), "pos": (("n", 3), "f"), "vel": (("n", 3), "f"),
    "radius": (("n",), "f"), "mass": (("n",), "f"),
    "time": ((), "f"), "step": ((), "i"), "box": ((3, 2), "b"),
    "inter_id1": (("m",), "i"), "inter_id2": (("m",), "i"),
    "inter_force_on_id1": (("m", 3), "f"), "inter_point": (("m", 3), "f"),
    "inter_branch": (("m", 3), "f"),
    "wall_body": (("k",), "i"), "wall_particle": (("k",), "i"),
    "wall_force_on_particle": (("k", 3), "f"), "wall_point": (("k", 3), "f"),
}
_OPTIONAL = {
    "force": (("n", 3), "f"), "volume": ((), "f"), "dt": ((), "f"), "cell": ((3, 3), "f"),
    "periodic": ((3,), "?"), "yade_getstress": ((3, 3), "f"),
    "yade_lw_contact_point": ((3, 3), "f"), "yade_lw_wall_term": ((3, 3), "f"),
    "walls_pos": ((6, 3), "f"), "walls_vel": ((6, 3), "f"), "walls_force": ((6, 3), "f"),
    # mean velocity over the window [t - velocity_window_s, t] (cg fields --velocity window)
    "vel_window": (("n", 3), "f"), "velocity_window_s": ((), "f"),
    # species (cg fields --types): the sphere's material id
    "types": (("n",), "i"),
}
_BRANCH_RTOL = 1e-9
#: what reading a damaged archive member can raise (zipfile, zlib, numpy's .npy header parser)
_READ_ERRORS = (ValueError, TypeError, OSError, EOFError, zipfile.BadZipFile, KeyError,
                zlib.error, NotImplementedError, RuntimeError, MemoryError, OverflowError,
                SyntaxError, tokenize.TokenError)


def _load(what):
    """``what()`` (a numpy read) with numpy's notices about odd headers silenced: the arrays
    are checked afterwards, and a warning must not stand in for the DumpError."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return what()


def _as_wall_log(wall_log):
    """None, a :class:`WallLog`, a dict of columns or a path -> None or a WallLog."""
    if wall_log is None or isinstance(wall_log, WallLog):
        return wall_log
    if isinstance(wall_log, dict):
        return WallLog({k: np.asarray(v, dtype=float) for k, v in wall_log.items()})
    return read_wall_log(wall_log)


class _Archive:
    """An opened frame archive: lazy member access with DumpError messages."""

    def __init__(self, path: PathLike):
        self.path = os.fspath(path)
        try:
            fh = open(self.path, "rb")
        except FileNotFoundError:
            raise DumpError(f"{self.path}: no such file") from None
        except IsADirectoryError:
            raise DumpError(f"{self.path}: is a directory, not a frame file") from None
        except OSError as e:
            raise DumpError(f"{self.path}: cannot open ({e.strerror or e})") from None
        try:                        # our own handle, so that a broken archive leaks none
            z = _load(lambda: np.load(fh, allow_pickle=False))
        except _READ_ERRORS as e:
            fh.close()
            raise DumpError(f"{self.path}: not a YADE frame (.npz) archive ({_why(e)})") from None
        if not isinstance(z, np.lib.npyio.NpzFile):
            fh.close()
            raise DumpError(f"{self.path}: not a YADE frame archive (a single .npy array, "
                            "not an .npz archive)")
        self._fh = fh
        self.z = z
        self.names = set(z.files)
        self.sizes = {}

    def close(self):
        self.z.close()
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def has(self, name):
        return name in self.names

    def read(self, name):
        try:
            return _load(lambda: self.z[name])
        except _READ_ERRORS as e:
            raise DumpError(f"{self.path}: array {name!r} cannot be read ({_why(e)})") from None

    def get(self, name, shape, kind, required=True):
        if name not in self.names:
            if not required:
                return None
            raise DumpError(f"{self.path}: missing array {name!r} (the archive holds: "
                            f"{' '.join(sorted(self.names))})")
        a = self.read(name)
        if kind == "?":
            if a.dtype.kind not in "biuf":
                raise DumpError(f"{self.path}: array {name!r} has dtype {a.dtype}, expected bool")
        elif a.dtype.kind not in "biuf":
            raise DumpError(f"{self.path}: array {name!r} has dtype {a.dtype}, expected numbers")
        want = []
        for d, s in enumerate(shape):
            if isinstance(s, str):
                if a.ndim > d:
                    self.sizes.setdefault(s, (a.shape[d], name))
                    s = self.sizes[s][0]
                else:
                    s = -1
            want.append(s)
        if a.ndim != len(shape) or any(w != g for w, g in zip(want, a.shape)):
            exp = "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
            why = ""
            for s in shape:
                if isinstance(s, str) and s in self.sizes and self.sizes[s][1] != name:
                    why = f"; {s} = {self.sizes[s][0]} from {self.sizes[s][1]!r}"
                    break
            raise DumpError(f"{self.path}: array {name!r} has shape {a.shape}, expected {exp}{why}")
        if kind in "fb":
            with np.errstate(over="ignore"):        # float128 beyond float64: inf, caught below
                a = a.astype(np.float64)
        if kind != "b" and a.dtype.kind == "f" and a.size and not np.isfinite(a).all():
            flat = a.reshape(a.shape[0], -1) if a.ndim else a.reshape(1, 1)
            row = int(np.argwhere(~np.isfinite(flat))[0, 0])
            where = f" (row {row})" if a.ndim else ""
            raise DumpError(f"{self.path}: array {name!r} holds a non-finite value{where}")
        if kind == "i":
            frac = (a != np.round(a)) if a.dtype.kind == "f" else np.zeros(a.shape, bool)
            big = (np.abs(a) > 2.0 ** 53) if a.dtype.kind == "f" else (
                a > np.iinfo(np.int64).max if a.dtype.kind == "u" else np.zeros(a.shape, bool))
            for bad, what in ((frac, "a non-integer value"),
                              (big, "a value too large to be an integer id or step")):
                if np.any(bad):
                    row = int(np.argwhere(bad.reshape(max(a.size, 1), -1))[0, 0])
                    where = f" (row {row})" if a.ndim else ""
                    raise DumpError(f"{self.path}: array {name!r} holds {what}{where}")
            a = a.astype(np.int64)
        elif kind == "?":
            a = a.astype(bool)
        return a


def load_arrays(path: PathLike) -> dict:
    """All arrays of a frame archive as a dict (checked like :func:`read_frame`)."""
    with _Archive(path) as ar:
        out = {n: ar.get(n, *REQUIRED[n]) for n in REQUIRED}
        for n, spec in _OPTIONAL.items():
            v = ar.get(n, *spec, required=False)
            if v is not None:
                out[n] = v
        for n in ar.names - set(out):
            out[n] = ar.read(n)
    return out


def _why(e: BaseException) -> str:
    return str(e) or type(e).__name__


def _index(path, ids_sorted, order, q, name):
    k = np.searchsorted(ids_sorted, q)
    k = np.clip(k, 0, max(ids_sorted.size - 1, 0))
    if not ids_sorted.size:
        bad = np.ones(q.shape, bool)
    else:
        bad = ids_sorted[k] != q
    if np.any(bad):
        r = int(np.argmax(bad))
        raise DumpError(f"{path}: {name} row {r} names particle id {int(q[r])}, which is not in "
                        f"'ids'")
    return order[k]


def read_frame(path: PathLike, dt: Optional[float] = None, wall_log=None) -> Frame:
    """One :class:`cg.Frame` from a YADE frame archive.

    ``dt``: if given, time = step * dt (else the archive's ``time``).  ``wall_log`` (path or
    :func:`read_wall_log` result) attaches the wall-log row of the last step <= the frame's step
    as ``frame.walls``; without it ``frame.walls`` is the archive's own wall table (same column
    names) when present.  Every bad input raises :class:`DumpError`.
    """
    return _read(os.fspath(path), dt, _as_wall_log(wall_log))


def _read(path, dt, log) -> Frame:
    a = load_arrays(path)
    fmt = a.get("format")
    if fmt is not None and str(fmt) != FORMAT:
        raise DumpError(f"{path}: format {str(fmt)!r} is not {FORMAT!r}")
    ids = a["ids"]
    for name in ("ids", "wall_body"):
        bad = np.nonzero(a[name] < 0)[0]
        if bad.size:
            raise DumpError(f"{path}: {name} row {int(bad[0])} is {int(a[name][bad[0]])}, not a "
                            "non-negative body id")
    order = np.argsort(ids, kind="stable")
    ids_sorted = ids[order]
    if ids.size > 1 and np.any(ids_sorted[1:] == ids_sorted[:-1]):
        d = int(ids_sorted[1:][ids_sorted[1:] == ids_sorted[:-1]][0])
        raise DumpError(f"{path}: duplicate particle id {d} in 'ids'")
    for name in ("radius", "mass"):
        bad = np.nonzero(a[name] <= 0)[0]
        if bad.size:
            raise DumpError(f"{path}: {name} row {int(bad[0])} is {float(a[name][bad[0]])!r}, "
                            "not positive")
    i = _index(path, ids_sorted, order, a["inter_id1"], "inter_id1")
    j = _index(path, ids_sorted, order, a["inter_id2"], "inter_id2")
    w = _index(path, ids_sorted, order, a["wall_particle"], "wall_particle")
    periodic = tuple(bool(p) for p in a.get("periodic", np.zeros(3, bool)))
    X = a["pos"]
    branch = a["inter_branch"]
    pbranch = None
    if any(periodic):
        pbranch = branch
    elif branch.size:
        with np.errstate(over="ignore", invalid="ignore"):
            d = branch - (X[i] - X[j])
            scale = max(float(np.abs(X).max()), float(np.abs(branch).max()), 1e-300)
            err = np.abs(d).max(axis=1)
            err[~np.isfinite(err)] = np.inf
        if err.max() > _BRANCH_RTOL * scale:
            r = int(np.argmax(err))
            raise DumpError(f"{path}: inter_branch row {r} differs from pos[id1] - pos[id2] by "
                            f"{err[r]:.3g} m (ids {int(a['inter_id1'][r])}, "
                            f"{int(a['inter_id2'][r])}; the frame is not periodic)")
    box = a["box"]
    if not np.all(np.isfinite(box)):
        box = None
    elif np.any(box[:, 0] > box[:, 1]):
        r = int(np.argmax(box[:, 0] > box[:, 1]))
        raise DumpError(f"{path}: box row {r} is [{float(box[r, 0])!r}, {float(box[r, 1])!r}], "
                        "lower bound above upper bound")
    step = int(a["step"])
    meta = {"engine": "yade", "format": FORMAT, "files": {"frame": path},
            "wall_names": WALL_NAMES}
    for k in ("volume", "dt"):
        if k in a:
            meta[k if k != "dt" else "dt_file"] = float(a[k])
    for k in ("yade_getstress", "yade_lw_contact_point", "yade_lw_wall_term", "force", "cell"):
        if k in a:
            meta[k] = a[k]
    if "types" in a:
        meta["atom_types"] = a["types"]
    if ("vel_window" in a) != ("velocity_window_s" in a):
        have, miss = ("vel_window", "velocity_window_s")[::1 if "vel_window" in a else -1]
        raise DumpError(f"{path}: has {have!r} but not {miss!r} (window velocities need both)")
    if "vel_window" in a:
        W = float(a["velocity_window_s"])
        if not (np.isfinite(W) and W >= 0):
            raise DumpError(f"{path}: velocity_window_s is {W!r}, expected a length >= 0 s")
        meta["window_velocities"] = a["vel_window"]
        meta["velocity_window_s"] = W
    if dt is not None:
        time = step * float(dt)
        meta["dt"] = float(dt)
    else:
        time = float(a["time"])
    meta["time_is_step"] = False
    walls = None
    if log is not None:
        walls, wstep = log.row(step)
        meta["wall_log"] = log.path
        meta["wall_log_step"] = wstep
    elif all(k in a for k in ("walls_pos", "walls_vel", "walls_force")):
        walls = {"time": time, "step": float(step)}
        for n, name in enumerate(WALL_NAMES):
            for c, v in zip(("x", "y", "z"), a["walls_pos"][n]):
                walls[f"{name}_{c}"] = float(v)
            for c, v in zip(("vx", "vy", "vz"), a["walls_vel"][n]):
                walls[f"{name}_{c}"] = float(v)
            for c, v in zip(("fx", "fy", "fz"), a["walls_force"][n]):
                walls[f"{name}_{c}"] = float(v)
        meta["wall_log"] = None
        meta["wall_log_step"] = step
    try:
        return Frame(positions=X, velocities=a["vel"], radii=a["radius"], masses=a["mass"],
                     ids=ids, time=time, step=step, pair_i=i, pair_j=j,
                     pair_force=a["inter_force_on_id1"], pair_point=a["inter_point"],
                     pair_branch=pbranch, wall_particle=w, wall_id=a["wall_body"],
                     wall_force=a["wall_force_on_particle"], wall_point=a["wall_point"],
                     box=box, periodic=periodic, walls=walls, source=path, meta=meta)
    except FrameError as e:
        raise DumpError(str(e)) from None


def _step_of(path) -> int:
    with _Archive(path) as ar:
        return int(ar.get("step", *REQUIRED["step"]))


def list_steps(files: Files) -> list:
    """The ``step`` of every frame archive, in numeric file-name order."""
    return [_step_of(p) for p in expand_paths(files, "YADE frame files")]


def iter_frames(files: Files, *, dt: Optional[float] = None, steps: Optional[Iterable[int]] = None,
                every: int = 1, wall_log=None) -> Iterator[Frame]:
    """Lazily yield :class:`cg.Frame` objects from YADE frame archives.

    ``files``: a glob pattern (``post/frame_*.npz``), a path or a list of them, read in
    numeric file-name order (frame_80 before frame_800); steps must increase.  ``steps``
    restricts to those steps (DumpError at the end for steps not found), ``every`` keeps every
    n-th of the remaining frames.  Unwanted frames are not parsed (only their ``step``).
    Paths are expanded, and missing files reported, when this function is called.
    """
    if int(every) < 1:
        raise ValueError(f"every must be >= 1, not {every}")
    every = int(every)
    paths = expand_paths(files, "YADE frame files")
    log = _as_wall_log(wall_log)
    want = None if steps is None else {int(s) for s in steps}

    def gen():
        found, count, prev = set(), 0, None
        for p in paths:
            s = _step_of(p)
            if prev is not None and s <= prev[0]:
                raise DumpError(f"{p}: step {s} does not increase after step {prev[0]} of "
                                f"{prev[1]}")
            prev = (s, p)
            if want is not None and s not in want:
                continue
            found.add(s)
            count += 1
            if (count - 1) % every:
                continue
            yield _read(p, dt, log)
        if want is not None and want - found:
            miss = sorted(want - found)
            where = os.fspath(files) if isinstance(files, (str, os.PathLike)) else paths[0]
            raise DumpError(f"{where}: no YADE frame at step "
                            f"{', '.join(map(str, miss[:10]))}{', ...' if len(miss) > 10 else ''}")
    return gen()
