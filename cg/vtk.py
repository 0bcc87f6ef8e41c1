"""Writing coarse-grained fields: VTK ImageData (``.vti``), ``.npz``, ParaView ``.pvd`` series.

Layout of a *fields* dict: name → numpy array indexed ``[i, j, k, ...]`` over
``grid.shape`` (``i`` along x, ``j`` along y, ``k`` along z):

* scalar ``(nx, ny, nz)``
* vector ``(nx, ny, nz, 3)``
* tensor ``(nx, ny, nz, 3, 3)`` with ``[..., a, b] = σ_ab``

NaN values (e.g. velocity where the density is zero) are written as NaN.

``.vti``: POINT data located at the voxel centres, i.e. the VTK image origin is
the first voxel centre ``grid.origin + spacing/2``, its spacing the voxel
spacing and its dimensions ``grid.shape``.  VTK orders points x fastest; vectors
are 3-component arrays, tensors 9-component arrays in row-major order
``xx xy xz yx yy yz zx zy zz`` (ParaView's tensor convention).  The metadata dict
goes to VTK field data twice: one array per entry (strings as string arrays,
numbers as numeric arrays, nested dicts flattened with ``.``) and the whole dict
as one JSON string array ``cg_meta`` (the authoritative copy, used by
:func:`read_vti`).

``.npz``: the arrays in their original shapes plus ``grid_origin``,
``grid_spacing``, ``grid_shape`` and ``meta_json``.

Every file is written under a temporary name in the destination folder and then
renamed over the final name (:func:`atomic_path`), so a crash never leaves a
half-written output.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import re
import uuid
import warnings
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .grid import Grid

__all__ = [
    "atomic_path",
    "write_vti",
    "read_vti",
    "check_vti",
    "write_npz",
    "check_npz",
    "read_npz",
    "write_pvd",
    "read_pvd",
    "SeriesWriter",
    "META_KEY",
]

META_KEY = "cg_meta"
_NPZ_RESERVED = ("grid_origin", "grid_spacing", "grid_shape", "meta_json")


# ----------------------------------------------------------------------------
# atomic writes
# ----------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_path(path, fsync=True):
    """Context manager yielding a temporary path next to ``path``.

    Write the file to the yielded path; on a normal exit it is renamed onto
    ``path`` with :func:`os.replace` (atomic on POSIX), on an exception it is
    deleted and the exception propagates, leaving any previous ``path``
    untouched.  The temporary name is hidden (leading dot) and keeps the
    suffix of ``path`` so that writers choosing the format by extension (VTK,
    ``numpy.savez``, matplotlib) work::

        with atomic_path("out/fig.png") as tmp:
            fig.savefig(tmp)

    The folder of ``path`` is created if missing.  Yields a :class:`pathlib.Path`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}{path.suffix}")
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"atomic write of {path}: nothing was written to {tmp}")
        if fsync:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(e, OSError) and e.filename is not None and os.fspath(e.filename) == str(tmp):
            e.filename = str(path)      # name the file being written, not its temporary name
        raise


def _write_text_atomic(path, text):
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)


# ----------------------------------------------------------------------------
# metadata helpers
# ----------------------------------------------------------------------------
def _json_default(o):
    if isinstance(o, Grid):
        return o.as_dict()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (Path, os.PathLike)):
        return os.fspath(o)
    if isinstance(o, (set, frozenset)):
        return sorted(o)
    raise TypeError(f"metadata value of type {type(o).__name__} is not JSON serialisable: {o!r}")


def meta_to_json(meta) -> str:
    """The JSON text stored as ``cg_meta`` / ``meta_json`` (numpy values, Grids and paths allowed)."""
    return json.dumps(meta or {}, default=_json_default, sort_keys=True, ensure_ascii=True)


def _flatten(meta, prefix=""):
    for k, v in meta.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flatten(v, name + ".")
        else:
            yield name, v


def _field_array(value):
    """A numpy array for one metadata entry in VTK field data (None: store as JSON text)."""
    v = json.loads(json.dumps(value, default=_json_default))  # normalise numpy/tuple/Grid…
    if isinstance(v, bool):
        return np.array([int(v)], dtype=np.int8)
    if isinstance(v, int):
        return np.array([v], dtype=np.int64)
    if isinstance(v, float):
        return np.array([v], dtype=np.float64)
    if isinstance(v, str):
        return np.array([v])
    if isinstance(v, list) and v:
        if all(isinstance(x, str) for x in v):
            return np.array(v)
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            if all(isinstance(x, int) for x in v):
                return np.array(v, dtype=np.int64)
            return np.array(v, dtype=np.float64)
        # e.g. a 3x3 matrix: keep as a flat numeric array if rectangular
        try:
            a = np.array(v, dtype=np.float64)
            return a.reshape(-1)
        except (TypeError, ValueError):
            pass
    return np.array([json.dumps(v)])  # None, empty or mixed lists: JSON text


def _check_fields(grid, fields):
    out = {}
    for name, a in fields.items():
        if not isinstance(name, str) or not name:
            raise ValueError(f"field names must be non-empty strings, got {name!r}")
        if name == META_KEY:
            raise ValueError(f"field name {META_KEY!r} is reserved")
        a = np.asarray(a)
        if a.dtype == bool:
            a = a.astype(np.uint8)
        if a.dtype.kind not in "fiu":
            raise TypeError(f"field {name!r} has non-numeric dtype {a.dtype}")
        if a.ndim < 3 or tuple(a.shape[:3]) != tuple(grid.shape) or a.ndim > 5:
            raise ValueError(
                f"field {name!r} has shape {a.shape}; expected {tuple(grid.shape)} + () / (3,) / (3, 3)"
            )
        out[name] = a
    return out


def _to_vtk_order(a):
    """``[i, j, k, ...]`` array → ``(n_points, n_components)`` in VTK point order (x fastest)."""
    nx, ny, nz = a.shape[:3]
    ncomp = int(np.prod(a.shape[3:], dtype=int))
    # C-order flattening of [k, j, i, comp...] gives point id = i + nx*(j + ny*k) and the
    # trailing tensor axes row-major (xx xy xz yx ...).
    t = np.transpose(a, (2, 1, 0) + tuple(range(3, a.ndim)))
    return np.ascontiguousarray(t.reshape(nx * ny * nz, ncomp))


def _from_vtk_order(flat, shape):
    """Inverse of :func:`_to_vtk_order`: ``(n_points[, ncomp])`` → ``[i, j, k, ...]``."""
    nx, ny, nz = shape
    flat = np.asarray(flat)
    ncomp = 1 if flat.ndim == 1 else flat.shape[1]
    tail = () if ncomp == 1 else (3, 3) if ncomp == 9 else (ncomp,)
    a = flat.reshape((nz, ny, nx) + tail)
    return np.ascontiguousarray(np.transpose(a, (2, 1, 0) + tuple(range(3, a.ndim))))


# ----------------------------------------------------------------------------
# .vti
# ----------------------------------------------------------------------------
def _image_data(grid, fields, meta):
    from vtkmodules.util import numpy_support
    from vtkmodules.vtkCommonCore import vtkStringArray
    from vtkmodules.vtkCommonDataModel import vtkImageData

    img = vtkImageData()
    img.SetDimensions(*grid.shape)
    img.SetSpacing(*grid.spacing)
    img.SetOrigin(*(np.asarray(grid.origin) + 0.5 * np.asarray(grid.spacing)))

    pd = img.GetPointData()
    for name, a in _check_fields(grid, fields).items():
        flat = _to_vtk_order(a)
        if flat.shape[1] == 1:
            flat = flat[:, 0]
        arr = numpy_support.numpy_to_vtk(flat, deep=True)
        arr.SetName(name)
        pd.AddArray(arr)

    fd = img.GetFieldData()

    def add_field(name, values):
        values = np.asarray(values)
        if values.dtype.kind == "U":
            sa = vtkStringArray()
            sa.SetName(name)
            for s in values.reshape(-1):
                sa.InsertNextValue(str(s))
            fd.AddArray(sa)
        else:
            arr = numpy_support.numpy_to_vtk(np.ascontiguousarray(values.reshape(-1)), deep=True)
            arr.SetName(name)
            fd.AddArray(arr)

    meta = json.loads(meta_to_json(meta))  # plain JSON types (Grid → dict, numpy → lists)
    for name, value in _flatten(meta):
        if name == META_KEY:
            continue
        add_field(name, _field_array(value))
    add_field(META_KEY, np.array([meta_to_json(meta)]))
    return img


def write_vti(path, grid: Grid, fields: dict, meta: dict | None = None, compress=True):
    """Write one VTK ImageData file (binary appended data, LZ4-compressed: zlib costs ~10×
    more time for little gain on float64 fields).

    Point data at the voxel centres; see the module docstring for the layout.
    The file is written atomically.  Returns the path.
    """
    from vtkmodules.vtkIOXML import vtkXMLImageDataWriter

    img = _image_data(grid, fields, meta)
    path = Path(path)
    with atomic_path(path) as tmp:
        w = vtkXMLImageDataWriter()
        w.SetFileName(str(tmp))
        w.SetInputData(img)
        w.SetDataModeToAppended()
        w.EncodeAppendedDataOff()
        w.SetHeaderTypeToUInt64()
        if compress:
            w.SetCompressorTypeToLZ4()
        else:
            w.SetCompressorTypeToNone()
        if w.Write() != 1:
            raise OSError(f"{path}: VTK could not write the file (disk full or not writable?)")
    return path


def _field_data_to_meta(field_data):
    meta = {}
    for name in field_data.keys():
        v = np.asarray(field_data[name])
        if v.dtype.kind == "U":
            val = [str(s) for s in v.reshape(-1)]
        else:
            val = v.reshape(-1).tolist()
        meta[name] = val[0] if len(val) == 1 else val
    return meta


def read_vti(path):
    """Read a file written by :func:`write_vti` → ``(grid, fields, meta)`` (via pyvista)."""
    import pyvista as pv

    mesh = pv.read(os.fspath(path))
    spacing = np.asarray(mesh.spacing, float)
    shape = tuple(int(d) for d in mesh.dimensions)
    grid = Grid(np.asarray(mesh.origin, float) - 0.5 * spacing, spacing, shape)
    fields = {name: _from_vtk_order(np.asarray(mesh.point_data[name]), shape) for name in mesh.point_data.keys()}
    fd = mesh.field_data
    if META_KEY in fd.keys():
        meta = json.loads(str(np.asarray(fd[META_KEY]).reshape(-1)[0]))
    else:
        meta = _field_data_to_meta(fd)
    return grid, fields, meta


def check_vti(path) -> dict:
    """Read a ``.vti`` written by :func:`write_vti` back in full with VTK's reader (its
    messages silenced) and return its metadata; ValueError saying what is wrong when the
    file is cut short, damaged or lacks a field its metadata lists."""
    from vtkmodules.vtkCommonCore import vtkLogger, vtkObject
    from vtkmodules.vtkIOXML import vtkXMLImageDataReader

    path = os.fspath(path)
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        fh.seek(max(0, fh.tell() - 64))
        if not fh.read().rstrip().endswith(b"</VTKFile>"):
            raise ValueError(f"{path}: cut short (no closing </VTKFile>)")
    shown = vtkObject.GetGlobalWarningDisplay()
    cutoff = vtkLogger.GetCurrentVerbosityCutoff()
    vtkObject.GlobalWarningDisplayOff()
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    try:
        r = vtkXMLImageDataReader()
        r.SetFileName(path)
        r.Update()
        err = r.GetErrorCode()
        img = r.GetOutput()
    finally:
        vtkObject.SetGlobalWarningDisplay(shown)
        vtkLogger.SetStderrVerbosity(cutoff)
    if err:
        raise ValueError(f"{path}: VTK cannot read it (error code {err})")
    fd = img.GetFieldData().GetAbstractArray(META_KEY)
    if fd is None or fd.GetNumberOfValues() < 1:
        raise ValueError(f"{path}: no {META_KEY} metadata")
    meta = json.loads(str(fd.GetValue(0)))
    shape = tuple(int(v) for v in (meta.get("grid") or {}).get("shape", ()))
    n = int(np.prod(shape)) if shape else -1
    if img.GetNumberOfPoints() != n:
        raise ValueError(f"{path}: {img.GetNumberOfPoints()} points, its grid {shape} has {n}")
    pd = img.GetPointData()
    for name in meta.get("fields") or ():
        arr = pd.GetArray(name)
        if arr is None or arr.GetNumberOfTuples() != n:
            raise ValueError(f"{path}: field {name!r} missing or short")
    return meta


# ----------------------------------------------------------------------------
# .npz
# ----------------------------------------------------------------------------
def write_npz(path, grid: Grid, fields: dict, meta: dict | None = None, compress=False):
    """Write the fields (original shapes) + grid + ``meta_json`` to ``.npz`` atomically
    (uncompressed by default: zlib on float64 fields is slow and saves little)."""
    fields = _check_fields(grid, fields)
    clash = set(fields) & set(_NPZ_RESERVED)
    if clash:
        raise ValueError(f"field names {sorted(clash)} are reserved in .npz output")
    arrays = dict(fields)
    arrays["grid_origin"] = np.asarray(grid.origin, float)
    arrays["grid_spacing"] = np.asarray(grid.spacing, float)
    arrays["grid_shape"] = np.asarray(grid.shape, np.int64)
    arrays["meta_json"] = np.array(meta_to_json(meta))
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:  # a file object: numpy never appends ".npz" to the name
            (np.savez_compressed if compress else np.savez)(fh, **arrays)
    return path


def read_npz(path):
    """Read a file written by :func:`write_npz` → ``(grid, fields, meta)``."""
    with np.load(os.fspath(path), allow_pickle=False) as z:
        grid = Grid(z["grid_origin"], z["grid_spacing"], z["grid_shape"])
        meta = json.loads(str(z["meta_json"][()]))
        fields = {k: z[k] for k in z.files if k not in _NPZ_RESERVED}
    return grid, fields, meta


def check_npz(path) -> dict:
    """Read every array of an ``.npz`` written by :func:`write_npz` back (the zip CRCs are
    checked) and return its metadata; ValueError saying what is wrong otherwise."""
    import zipfile
    import zlib

    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta_json"][()]))
            shape = tuple(int(v) for v in z["grid_shape"])
            for k in z.files:
                a = z[k]
                if k not in _NPZ_RESERVED and tuple(a.shape[:3]) != shape:
                    raise ValueError(f"field {k!r} has shape {a.shape}, the grid {shape}")
            missing = [f for f in meta.get("fields") or () if f not in z.files]
    except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile, zlib.error) as e:
        raise ValueError(f"{path}: cannot read it back ({e})") from None
    if missing:
        raise ValueError(f"{path}: field {missing[0]!r} missing")
    return meta


def _read_npz_meta(path):
    with np.load(os.fspath(path), allow_pickle=False) as z:
        return json.loads(str(z["meta_json"][()]))


# ----------------------------------------------------------------------------
# .pvd
# ----------------------------------------------------------------------------
def write_pvd(path, entries):
    """Write a ParaView Collection file (atomically).

    ``entries``: iterable of ``(time, filename)`` (or ``(time, filename, part)``);
    ``filename`` is written as given when relative (relative to the .pvd's
    folder, as ParaView reads it), absolute names are made relative to it.
    """
    path = Path(path)
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "  <Collection>",
    ]
    for e in entries:
        time, fname = e[0], e[1]
        part = int(e[2]) if len(e) > 2 else 0
        time = float(time)
        if not math.isfinite(time):
            raise ValueError(f"pvd time must be finite, got {time} for {fname}")
        fname = os.fspath(fname)
        if os.path.isabs(fname):
            fname = os.path.relpath(fname, path.parent.resolve())
        fname = fname.replace(os.sep, "/")
        lines.append(
            f'    <DataSet timestep={quoteattr(repr(time))} group="" part="{part}" file={quoteattr(fname)}/>'
        )
    lines += ["  </Collection>", "</VTKFile>", ""]
    _write_text_atomic(path, "\n".join(lines))
    return path


def read_pvd(path):
    """``[(time, filename), ...]`` from a .pvd file (filenames as written, relative to it)."""
    import xml.etree.ElementTree as ET

    root = ET.parse(os.fspath(path)).getroot()
    return [(float(d.get("timestep")), d.get("file")) for d in root.iter("DataSet")]


# ----------------------------------------------------------------------------
# series
# ----------------------------------------------------------------------------
class SeriesWriter:
    """Writes a time series ``basename_00000.vti/.npz …`` plus ``basename.pvd``.

    ``write(index, time, grid, fields, meta)`` writes one frame (atomically, one
    file per format); ``done(index)`` tells whether that frame's files all exist
    (to skip it on a resumed run); ``close()`` (re)builds ``basename.pvd`` from
    every frame present on disk, so a resumed run gets the full series.  Frame
    times are kept in ``basename.series.json`` (written atomically, validated
    against each file's size and mtime) and otherwise read back from the
    frame's npz/vti metadata.  ``meta['time']`` is set to ``time`` (a different
    value already in ``meta`` is an error).

    ``pvd_each_frame=True`` also refreshes the ``.pvd`` after every frame so
    that an interrupted run still leaves a readable series.  Usable as a
    context manager (``close()`` on exit, also after an exception).
    """

    FORMATS = ("vti", "npz", "nc")

    def __init__(self, outdir, basename="cg", formats=("vti", "npz"), pvd_each_frame=True):
        if isinstance(formats, str):
            formats = (formats,)
        formats = tuple(dict.fromkeys(f.lower().lstrip(".") for f in formats))
        bad = [f for f in formats if f not in self.FORMATS]
        if bad or not formats:
            raise ValueError(f"formats must be a non-empty subset of {self.FORMATS}, got {formats}")
        if not basename or os.sep in basename:
            raise ValueError(f"invalid basename {basename!r}")
        self.outdir = Path(outdir)
        self.outdir.mkdir(parents=True, exist_ok=True)
        self.basename = basename
        self.formats = formats
        self.pvd_each_frame = bool(pvd_each_frame) and "vti" in formats
        self._pattern = re.compile(rf"^{re.escape(basename)}_(\d{{5,}})\.(vti|npz|nc)$")
        self._index = self._load_index()

    # -- paths ----------------------------------------------------------
    @property
    def pvd_path(self) -> Path:
        return self.outdir / f"{self.basename}.pvd"

    @property
    def index_path(self) -> Path:
        return self.outdir / f"{self.basename}.series.json"

    def path(self, index, fmt="vti") -> Path:
        return self.outdir / f"{self.basename}_{int(index):05d}.{fmt}"

    # -- public API -----------------------------------------------------
    def done(self, index) -> bool:
        """True if every configured format of frame ``index`` exists on disk."""
        return all(self.path(index, f).is_file() for f in self.formats)

    def write(self, index, time, grid, fields, meta=None):
        index = int(index)
        if index < 0:
            raise ValueError(f"frame index must be >= 0, got {index}")
        time = float(time)
        meta = dict(meta or {})
        if "time" in meta and meta["time"] is not None:
            mt = float(meta["time"])
            if not math.isclose(mt, time, rel_tol=1e-9, abs_tol=1e-300):
                raise ValueError(f"frame {index}: meta['time']={mt} differs from time={time}")
        meta["time"] = time
        written = []
        for fmt in self.formats:
            p = self.path(index, fmt)
            if fmt == "nc":
                from .netcdf import write_netcdf

                write_netcdf(p, grid, fields, meta)
            else:
                (write_vti if fmt == "vti" else write_npz)(p, grid, fields, meta)
            written.append(p)
        self._index[str(index)] = {"time": time, "files": {p.name: self._stamp(p) for p in written}}
        self._save_index()
        if self.pvd_each_frame:
            self._write_pvd()
        return written

    def frames(self):
        """``[(index, time), ...]`` for the frames present on disk, sorted by index."""
        found = {}
        for entry in os.scandir(self.outdir):
            m = self._pattern.match(entry.name)
            if m and entry.is_file():
                found.setdefault(int(m.group(1)), set()).add(m.group(2))
        out = []
        changed = False
        for idx in sorted(found):
            t, miss = self._time_of(idx, found[idx])
            changed |= miss
            if t is not None:
                out.append((idx, t))
        # drop index entries for frames that are gone
        for key in list(self._index):
            if int(key) not in found:
                del self._index[key]
                changed = True
        if changed:
            self._save_index()
        return out

    def close(self):
        """Rebuild ``basename.pvd`` from all ``.vti`` frames on disk; returns its path (or None)."""
        if "vti" not in self.formats and not any(
            self._pattern.match(n) and n.endswith(".vti") for n in os.listdir(self.outdir)
        ):
            self.frames()  # still tidy the index
            return None
        return self._write_pvd()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False

    # -- internals ------------------------------------------------------
    @staticmethod
    def _stamp(p):
        st = os.stat(p)
        return [st.st_size, st.st_mtime_ns]

    def _write_pvd(self):
        entries = [
            (t, self.path(i, "vti").name) for i, t in self.frames() if self.path(i, "vti").is_file()
        ]
        return write_pvd(self.pvd_path, entries)

    def _time_of(self, idx, fmts):
        rec = self._index.get(str(idx))
        if rec is not None:
            ok = True
            for fmt in fmts:
                p = self.path(idx, fmt)
                if rec.get("files", {}).get(p.name) != self._stamp(p):
                    ok = False
                    break
            if ok:
                return float(rec["time"]), False
        # cache miss or stale: read the time back from the frame itself (npz is cheap)
        t = None
        for fmt in ("npz", "vti", "nc"):
            if fmt not in fmts:
                continue
            p = self.path(idx, fmt)
            try:
                if fmt == "nc":
                    from .netcdf import read_netcdf

                    meta = read_netcdf(p)[2]
                else:
                    meta = _read_npz_meta(p) if fmt == "npz" else read_vti(p)[2]
                t = float(meta["time"])
                break
            except Exception as err:  # unreadable / foreign file
                warnings.warn(f"cannot read the time of {p}: {err}")
        if t is None:
            return None, False
        self._index[str(idx)] = {
            "time": t,
            "files": {self.path(idx, f).name: self._stamp(self.path(idx, f)) for f in fmts},
        }
        return t, True

    def _load_index(self):
        try:
            with open(self.index_path, encoding="utf-8") as fh:
                data = json.load(fh)
            frames = data.get("frames", {})
            return {str(int(k)): v for k, v in frames.items()}
        except FileNotFoundError:
            return {}
        except (ValueError, OSError, AttributeError) as err:
            warnings.warn(f"ignoring unreadable series index {self.index_path}: {err}")
            return {}

    def _save_index(self):
        data = {"basename": self.basename, "formats": list(self.formats), "frames": self._index}
        _write_text_atomic(self.index_path, json.dumps(data, indent=1, sort_keys=True))
