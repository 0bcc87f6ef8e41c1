"""LIGGGHTS-PUBLIC 3.8 text dumps -> :class:`cg.Frame`.

Three kinds of file are read:

* ``dump custom`` particle files (``ITEM: NUMBER OF ATOMS`` ... ``ITEM: ATOMS id type x y z ...``),
  one or many frames per file, plain or gzip-compressed (detected from the content);
  columns are found by header name, in any order.
* ``dump local`` files of ``compute pair/gran/local`` (particle-particle contacts) and
  ``compute wall/gran/local`` (particle-mesh-wall contacts).  Their header only says
  ``c_cpl[1] c_cpl[2] ...``: what each column means follows from the keywords the compute
  was created with, in an order fixed by the compute (see below), not the order in which the
  keywords were written.
* ``fix print`` wall logs (a ``# name name ...`` title line, then rows of numbers).

Contact column layouts
----------------------
Verified (1) in ``src/compute_pair_gran_local.cpp`` of LIGGGHTS-PUBLIC (``init_cpgl``,
``post_force_pp``/``post_force_pw``; the older ``add_pair``/``add_wall_1/2`` versions write
the same order) and (2) on output of the installed LIGGGHTS 3.8.0 binary: keywords given as
``contactPoint delta force_tangential force id vel pos torque contactArea force_normal``
came out in the order below (32 columns), the wall compute with
``force delta id vel pos force_normal`` gave 22 columns in the order below, the compute
without keywords gave 25 columns (pair and wall, ``hertz tangential history``: history
width 3), and a wall ``contactPoint`` keyword adds 3 columns that stay zero.  Checks on that
output: ``pos_i``/``vel_i`` equal the particle dump, ``delta`` and ``contactPoint`` equal
the formulas below, per-particle sums of the dumped pair + wall forces plus gravity equal
the dumped ``fx fy fz`` (median error 7e-6 N at forces ~0.1 N, for particles touching no
primitive wall: primitive walls give no rows), and ``force`` is the force on ``i``
(``f.(x_i-x_j) > 0`` for 99 % of the contacts).  On the project's own runs
(tests/data/liggghts) the per-mesh sums of wall-contact forces equal minus the mesh
``stress`` forces of the wall log to 1e-4, with mesh index = position in ``meshes``.

``compute pair/gran/local`` (one row per pair ``i``-``j``; ``i`` is a local atom):

=================  =====  ================================================================
keyword            cols   content
=================  =====  ================================================================
pos                6      x_i (3), x_j (3), both remapped into the periodic box
vel                6      v_i (3), v_j (3)
id                 3      id_i, id_j, periodic flag (1: i or j is a periodic ghost)
force              3      force on i from j
force_normal       3      its component along x_j - x_i
force_tangential   3      force - force_normal
torque             3      torque on i
torque_normal      3
torque_tangential  3
history            dnum   contact history (3 for ``hertz tangential history``)
contactArea        1
delta              1      overlap r_i + r_j - |x_i - x_j|
contactPoint       3      (x_i r_j + x_j r_i) / (r_i + r_j) with the ghost image of j
ms_id              2      multisphere body ids
heatFlux           1      always the last column
=================  =====  ================================================================

``compute wall/gran/local`` (one row per particle-mesh-triangle contact):

=================  =====  ================================================================
pos                6      contact point (3), particle centre (3)
vel                6      wall velocity (3), particle velocity (3)
id                 3      mesh index (order of ``meshes`` in the ``wall/gran`` fix), triangle
                          index, particle id
force              3      force on the particle from the wall
force_normal ...   3 each as for pairs (normal = wall normal)
history            dnum
contactArea, delta 1 each
contactPoint       3      reserved but NOT written by LIGGGHTS 3.8 (zeros): the contact point
                          is the first ``pos`` triple
ms_id              2
heatFlux           1
=================  =====  ================================================================

Without ``pair_keywords`` / ``wall_keywords`` the layout is inferred from the number of
columns among :data:`KNOWN_PAIR_LAYOUTS` / :data:`KNOWN_WALL_LAYOUTS` (layouts of equal
width are told apart by the id columns, which must hold integers that are particle ids);
a width that fits none, or several, raises :class:`DumpError`.
"""
from __future__ import annotations

import glob as _glob
import gzip
import io
import mmap
import os
import re
import zlib
from dataclasses import dataclass
from typing import Iterable, Iterator, Optional, Sequence, Union

import numpy as np

from ..frame import Frame, FrameError
from . import fastparse
from .errors import DumpError

__all__ = [
    "DumpError", "Snapshot", "Layout", "WallLog",
    "PAIR_KEYWORDS", "WALL_KEYWORDS", "KNOWN_PAIR_LAYOUTS", "KNOWN_WALL_LAYOUTS",
    "contact_layout", "expand_paths",
    "iter_dump", "read_dump", "iter_dump_custom", "read_dump_custom",
    "iter_dump_local", "read_dump_local",
    "read_frame", "iter_frames", "list_steps", "read_wall_log", "info",
]

PathLike = Union[str, os.PathLike]
Files = Union[PathLike, Sequence[PathLike]]

# ----------------------------------------------------------------------------------------
# contact layouts
# ----------------------------------------------------------------------------------------
#: keyword -> sub-fields (name, width) in output order, ``None`` width = history (dnum)
_PAIR_FIELDS = {
    "pos": (("pos_i", 3), ("pos_j", 3)),
    "vel": (("vel_i", 3), ("vel_j", 3)),
    "id": (("id_i", 1), ("id_j", 1), ("periodic", 1)),
    "force": (("force", 3),),
    "force_normal": (("force_normal", 3),),
    "force_tangential": (("force_tangential", 3),),
    "torque": (("torque", 3),),
    "torque_normal": (("torque_normal", 3),),
    "torque_tangential": (("torque_tangential", 3),),
    "history": (("history", None),),
    "contactArea": (("contactArea", 1),),
    "delta": (("delta", 1),),
    "contactPoint": (("contactPoint", 3),),
    "ms_id": (("ms_id_i", 1), ("ms_id_j", 1)),
    "heatFlux": (("heatFlux", 1),),
}
_WALL_FIELDS = dict(_PAIR_FIELDS)
_WALL_FIELDS.update({
    "pos": (("point", 3), ("pos", 3)),
    "vel": (("wall_vel", 3), ("vel", 3)),
    "id": (("mesh", 1), ("triangle", 1), ("id", 1)),
    "contactPoint": (("unused_contactPoint", 3),),
    "ms_id": (("unused_ms_id", 1), ("ms_id", 1)),
})
_ORDER = tuple(_PAIR_FIELDS)
_DEFAULT_HISTORY = 3

#: keyword -> number of columns, in the compute's output order (history: 3 for hertz/history)
PAIR_KEYWORDS = {k: sum(w or _DEFAULT_HISTORY for _, w in v) for k, v in _PAIR_FIELDS.items()}
WALL_KEYWORDS = {k: sum(w or _DEFAULT_HISTORY for _, w in v) for k, v in _WALL_FIELDS.items()}

#: layouts tried when no keywords are given (width -> meaning); equal widths are resolved
#: from the data (the id columns must hold integer particle ids)
KNOWN_PAIR_LAYOUTS = (
    ("id", "force"),                                                            # 6
    ("id", "force", "contactPoint"),                                            # 9
    ("pos", "id", "force"),                                                     # 12
    ("pos", "id", "force", "contactPoint"),                                     # 15 (sims/)
    ("pos", "vel", "id", "force"),                                              # 18
    ("pos", "vel", "id", "force", "contactPoint"),                              # 21
    ("pos", "id", "force", "force_normal", "force_tangential", "contactPoint"),  # 21
    ("pos", "vel", "id", "force", "delta", "contactPoint"),                     # 22 (examples)
    ("pos", "vel", "id", "force", "force_normal", "force_tangential"),          # 24
    ("pos", "vel", "id", "force", "torque", "history", "contactArea"),          # 25 (default)
    ("pos", "vel", "id", "force", "force_normal", "force_tangential", "delta",
     "contactPoint"),                                                           # 28 (examples)
    ("pos", "vel", "id", "force", "force_normal", "force_tangential", "torque", "delta",
     "contactPoint"),                                                           # 31
    ("pos", "vel", "id", "force", "force_normal", "force_tangential", "torque",
     "torque_normal", "torque_tangential", "contactArea", "delta", "contactPoint"),  # 38
)
KNOWN_WALL_LAYOUTS = (
    ("pos", "id", "force"),                                                     # 12 (sims/)
    ("pos", "id", "force", "contactPoint"),                                     # 15
    ("pos", "vel", "id", "force"),                                              # 18 (examples)
    ("pos", "vel", "id", "force", "delta"),                                     # 19
    ("pos", "vel", "id", "force", "force_normal", "force_tangential"),          # 24
    ("pos", "vel", "id", "force", "torque", "history", "contactArea"),          # 25 (default)
)


@dataclass(frozen=True)
class Layout:
    """Column layout of one ``pair/gran/local`` or ``wall/gran/local`` compute."""

    kind: str                 # 'pair' | 'wall'
    keywords: tuple           # canonical output order
    width: int                # number of compute columns
    fields: dict              # field name -> (start, stop) compute column range

    def describe(self) -> str:
        return f"{self.width} = {' '.join(self.keywords)}"


def contact_layout(kind: str, keywords) -> Layout:
    """The :class:`Layout` of a ``pair`` or ``wall`` compute created with ``keywords``.

    ``keywords`` is a list (or a whitespace/comma separated string) of compute keywords
    in any order; ``history`` takes its width as ``history:N`` (default 3).
    Raises ``ValueError`` for an unknown keyword.
    """
    if kind not in ("pair", "wall"):
        raise ValueError(f"contact layout kind must be 'pair' or 'wall', not {kind!r}")
    table = _PAIR_FIELDS if kind == "pair" else _WALL_FIELDS
    if isinstance(keywords, str):
        keywords = re.split(r"[\s,]+", keywords.strip())
    wanted = {}
    for kw in keywords:
        if not kw:
            continue
        name, _, arg = str(kw).replace("=", ":").partition(":")
        if name not in table:
            raise ValueError(f"unknown {kind}/gran/local keyword {name!r} "
                             f"(known: {' '.join(_ORDER)})")
        if arg:
            if name != "history" or not arg.isdigit():
                raise ValueError(f"bad {kind}/gran/local keyword {kw!r}")
        wanted[name] = int(arg) if arg else (_DEFAULT_HISTORY if name == "history" else None)
    if not wanted:
        raise ValueError(f"no {kind}/gran/local keywords given")
    fields, n, canon = {}, 0, []
    for name in _ORDER:
        if name not in wanted:
            continue
        canon.append(name if name != "history" or wanted[name] == _DEFAULT_HISTORY
                     else f"history:{wanted[name]}")
        for fname, w in table[name]:
            w = wanted[name] if w is None else w
            fields[fname] = (n, n + w)
            n += w
    return Layout(kind, tuple(canon), n, fields)


_KNOWN = {
    "pair": tuple(contact_layout("pair", k) for k in KNOWN_PAIR_LAYOUTS),
    "wall": tuple(contact_layout("wall", k) for k in KNOWN_WALL_LAYOUTS),
}

# ----------------------------------------------------------------------------------------
# low-level block reader
# ----------------------------------------------------------------------------------------


@dataclass
class _Header:
    path: str
    line: int                 # line number of 'ITEM: TIMESTEP'
    step: int
    n: int
    count_label: str          # 'ATOMS', 'ENTRIES', 'CONTACTS', ...
    label: str                # label of the data item
    box: np.ndarray           # (3, 2)
    boundary: tuple           # ('pp', 'ff', 'fm')
    columns: list
    data_line: int            # line number of the first data row
    time: Optional[float] = None
    triclinic: bool = False

    @property
    def kind(self) -> str:
        return "custom" if self.count_label == "ATOMS" and self.label == "ATOMS" else "local"

    @property
    def periodic(self) -> tuple:
        return tuple(b == "pp" for b in self.boundary)


@dataclass
class Snapshot:
    """One frame of a dump file as read: header and the raw numeric table."""

    path: str
    step: int
    kind: str                 # 'custom' | 'local'
    label: str                # data item label (ATOMS, ENTRIES, CONTACTS, ...)
    box: np.ndarray           # (3, 2)
    boundary: tuple
    periodic: tuple
    columns: list
    data: np.ndarray          # (n, len(columns))
    line: int                 # line of 'ITEM: TIMESTEP'
    time: Optional[float] = None

    @property
    def n(self) -> int:
        return self.data.shape[0]

    def column(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise DumpError(f"{self.path}: step {self.step}: missing column {name!r} "
                            f"(columns: {' '.join(self.columns)})") from None


def _is_gzip(path: str) -> bool:
    with open(path, "rb") as fh:
        return fh.read(2) == b"\x1f\x8b"


class _RawError(Exception):
    """A read error of the underlying (gzip) stream, reported by _Reader with the line."""


class _ByteLines:
    """Lines of a binary stream through one buffer: ``readline`` for headers and ``take(n)``
    for the n rows of a table as one bytes block (the rows parsed by fastparse at once).
    ``\r\n`` ends a header line as ``\n`` does."""

    CHUNK = 1 << 22

    def __init__(self, raw):
        self._raw = raw
        self._buf = b""
        self._pos = 0
        self._eof = False
        self._map = None
        if isinstance(raw, io.BufferedReader):
            # a plain file is mapped: its rows are parsed where the page cache holds them
            try:
                self._map = mmap.mmap(raw.fileno(), 0, access=mmap.ACCESS_READ)
            except (OSError, ValueError):      # empty file, or one that cannot be mapped
                self._map = None
            if self._map is not None:
                self._buf, self._eof = self._map, True

    def _more(self, size=0) -> bool:
        """Append up to max(size, CHUNK) bytes, read straight into the new buffer."""
        if self._eof:
            return False
        rest = len(self._buf) - self._pos
        size = max(size, self.CHUNK)
        new = bytearray(rest + size)
        new[:rest] = memoryview(self._buf)[self._pos:]
        view, got = memoryview(new), rest
        try:
            while got < len(new):
                k = self._raw.readinto(view[got:])
                if not k:
                    self._eof = True
                    break
                got += k
        except (OSError, EOFError, zlib.error) as e:
            self._eof = True
            raise _RawError(e) from None
        finally:
            view.release()
        if got == rest:
            return False
        del new[got:]
        self._buf, self._pos = new, 0
        return True

    def readline(self) -> bytes:
        while True:
            i = self._buf.find(b"\n", self._pos)
            if i >= 0:
                line = self._buf[self._pos:i + 1]
                self._pos = i + 1
                return line[:-2] + b"\n" if line.endswith(b"\r\n") else line
            if not self._more():
                line = self._buf[self._pos:]
                self._pos = len(self._buf)
                return line

    def take(self, n: int):
        """(buf, start, end, complete): the next n lines are buf[start:end]; complete is how
        many of them end in a newline (fewer than n at the end of the file, where a last
        line without its newline may follow)."""
        if n <= 0:
            return b"", 0, 0, 0
        end, have = fastparse.nth_newline(self._buf, self._pos, n)
        while end < 0:
            per = (len(self._buf) - self._pos) / have if have else 128.0
            # what the rest of the rows should need, at most 64 MB a read: a wrong count
            # (a damaged header) must not allocate its promise
            if not self._more(min(int((n - have) * per * 1.05) + 65536, 1 << 26)):
                break
            end, have = fastparse.nth_newline(self._buf, self._pos, n)
        buf, start = self._buf, self._pos
        if end < 0:
            end = len(buf)
        self._pos = end
        return buf, start, end, have

    def close(self):
        if self._map is not None:
            self._buf = b""
            try:
                self._map.close()
            except BufferError:                # an array still views it: closed when freed
                pass
        self._raw.close()


def _lines_of(block: bytes) -> list:
    """The rows of a block as text lines ending in '\n' (the last one may not)."""
    text = block.decode("ascii", errors="replace").replace("\r\n", "\n")
    parts = text.split("\n")
    lines = [q + "\n" for q in parts[:-1]]
    if parts[-1]:
        lines.append(parts[-1])
    return lines


class _Reader:
    """Sequential frame reader of one file (header, then data parsed or skipped)."""

    def __init__(self, path: PathLike):
        self.path = str(path)
        try:
            gz = _is_gzip(self.path)
            raw = gzip.open(self.path, "rb") if gz else open(self.path, "rb")
        except FileNotFoundError:
            raise DumpError(f"{self.path}: no such file") from None
        except IsADirectoryError:
            raise DumpError(f"{self.path}: is a directory, not a dump file") from None
        except OSError as e:
            raise DumpError(f"{self.path}: cannot open ({e.strerror or e})") from None
        self._f = _ByteLines(raw)
        self.lineno = 0
        self.frames = 0

    def close(self):
        try:
            self._f.close()
        except Exception:  # pragma: no cover - closing a broken gzip stream
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _err(self, msg, line=None):
        where = f"line {line}: " if line else ""
        return DumpError(f"{self.path}: {where}{msg}")

    def _readline(self) -> str:
        try:
            s = self._f.readline()
        except _RawError as e:
            raise self._err(f"corrupt or truncated gzip data near line {self.lineno + 1} "
                            f"({e.args[0]})") from None
        if s:
            self.lineno += 1
        return s.decode("ascii", errors="replace")

    def _take(self, n: int):
        try:
            return self._f.take(n)
        except _RawError as e:
            raise self._err(f"corrupt or truncated gzip data after line {self.lineno} "
                            f"({e.args[0]})") from None

    def _readlines(self, n: int) -> list:
        if n <= 0:
            return []
        buf, start, end, _ = self._take(n)
        lines = _lines_of(buf[start:end])
        self.lineno += len(lines)
        return lines

    def _need(self, what, step):
        s = self._readline()
        if not s:
            raise self._err(f"truncated frame{_at(step)}: file ends while reading {what}")
        return s

    def next_header(self) -> Optional[_Header]:
        # skip blank lines between frames
        while True:
            s = self._readline()
            if not s:
                if self.frames == 0:
                    raise self._err("empty file (no 'ITEM: TIMESTEP')")
                return None
            if s.strip():
                break
        first = self.lineno
        step = n = count_label = box = boundary = tm = None
        triclinic = False
        while True:
            t = s.strip()
            if not t.startswith("ITEM:"):
                raise self._err(f"expected an 'ITEM:' line, found {t[:60]!r}"
                                + ("" if self.frames or step is not None else
                                   " (not a LIGGGHTS dump file?)"), self.lineno)
            item = t[5:].strip()
            if item == "TIMESTEP":
                v = self._need("TIMESTEP", step).split()
                step = _int64(v)
                if step is None:
                    raise self._err(f"TIMESTEP value {' '.join(v)[:60]!r} is not a 64-bit "
                                    "integer", self.lineno)
            elif item in ("TIME", "UNITS"):
                v = self._need(item, step).strip()
                if item == "TIME":
                    try:
                        tm = float(v)
                        if not np.isfinite(tm):
                            raise ValueError
                    except ValueError:
                        raise self._err(f"TIME value {v[:60]!r} is not a finite number",
                                        self.lineno) from None
            elif item.startswith("NUMBER OF"):
                count_label = item[len("NUMBER OF"):].strip() or "ENTRIES"
                v = self._need(item, step).split()
                n = _int64(v)
                if n is None or n < 0:
                    raise self._err(f"NUMBER OF {count_label} value {' '.join(v)[:60]!r} is not a "
                                    "non-negative 64-bit integer", self.lineno)
            elif item.startswith("BOX BOUNDS"):
                toks = item.split()[2:]
                triclinic = any(tk in ("xy", "xz", "yz") for tk in toks)
                flags = [tk for tk in toks if tk not in ("xy", "xz", "yz")]
                boundary = tuple(flags[:3]) if len(flags) >= 3 else ("ff", "ff", "ff")
                box = np.zeros((3, 2))
                for a in range(3):
                    v = self._need("BOX BOUNDS", step).split()
                    try:
                        box[a] = [float(v[0]), float(v[1])]
                    except (ValueError, IndexError):
                        raise self._err(f"bad BOX BOUNDS line {' '.join(v)[:60]!r}",
                                        self.lineno) from None
                    if not np.isfinite(box[a]).all():
                        raise self._err("non-finite BOX BOUNDS", self.lineno)
                    lo, hi = float(box[a, 0]), float(box[a, 1])
                    if lo > hi or hi - lo == float("inf") or (lo == hi and boundary[a] == "pp"):
                        raise self._err(f"bad BOX BOUNDS line {' '.join(v)[:60]!r} (need lo < hi)",
                                        self.lineno)
            else:
                # the data item: 'ATOMS id type x ...', 'ENTRIES c_1[1] ...', label of dump local
                parts = item.split()
                missing = [w for w, v in (("TIMESTEP", step), ("NUMBER OF", n), ("BOX BOUNDS", box))
                           if v is None]
                if missing:
                    raise self._err(f"frame header lacks ITEM: {', '.join(missing)} before "
                                    f"'ITEM: {item[:40]}'", self.lineno)
                label, columns = (parts[0] if parts else ""), parts[1:]
                if not columns:
                    raise self._err(f"'ITEM: {label}' names no columns", self.lineno)
                self.frames += 1
                return _Header(self.path, first, step, n, count_label, label, box, boundary,
                               columns, self.lineno + 1, tm, triclinic)
            s = self._readline()
            if not s:
                raise self._err(f"truncated frame{_at(step)}: file ends inside the header")

    def _rows(self, h: _Header, parse: bool):
        """The frame's n rows, checked as whole rows of this frame: not cut by the end of
        the file or by the next 'ITEM:' header, the last one ending its line; parsed when
        ``parse``.  The search for a header among the rows is made only where the parser
        found a row that is not numbers (a header line never is)."""
        if h.n == 0:
            return np.zeros((0, len(h.columns))) if parse else None
        buf, start, end, complete = self._take(h.n)
        tail = complete < h.n and end > start and buf[end - 1] != 10
        rows = complete + tail
        self.lineno += rows
        if rows < h.n:
            raise self._err(f"truncated frame at step {h.step}: NUMBER OF {h.count_label} is "
                            f"{h.n} but the file ends after {rows} rows")
        if parse and not tail:
            data, clean = _parse_rows(buf, start, end, h.n, len(h.columns))
            if clean:
                return data
        self._no_header_among(h, buf, start, end)
        if tail:
            raise self._err(f"truncated frame at step {h.step}: the last row has no end of line "
                            "(file cut short inside the row?)", h.data_line + rows - 1)
        if parse:
            return _parse_table(_lines_of(buf[start:end]), h.columns, self.path, h.data_line,
                                f"step {h.step}: ")
        return None

    def _no_header_among(self, h, buf, start, end):
        if buf[start:start + 4] == b"ITEM":
            k = 0
        else:
            at = buf.find(b"\nITEM", start, end)
            k = None if at < 0 else fastparse.count_newlines(buf, start, at) + 1
        if k is not None:
            raise self._err(f"truncated frame at step {h.step}: NUMBER OF {h.count_label} "
                            f"is {h.n} but only {k} rows come before the next 'ITEM:'",
                            h.data_line + k)

    def skip_data(self, h: _Header):
        self._rows(h, parse=False)

    def read_data(self, h: _Header) -> np.ndarray:
        return self._rows(h, parse=True)


_BOUNDARY_CODES = {0: "p", 1: "f", 2: "s", 3: "m"}


def _is_binary(path: str) -> bool:
    """A LAMMPS/LIGGGHTS binary dump (``dump custom`` to a ``.bin`` file): the file does not
    start with text ('ITEM:') nor with the gzip magic, and is named ``*.bin``."""
    if not str(path).endswith(".bin"):
        return False
    try:
        with open(path, "rb") as fh:
            head = fh.read(5)
    except OSError:
        return False                     # _Reader reports why
    return head != b"ITEM:" and head[:2] != b"\x1f\x8b" and len(head) > 0


def _columns_arg(columns) -> Optional[list]:
    if columns is None:
        return None
    if isinstance(columns, str):
        columns = columns.replace(",", " ").split()
    columns = [str(c) for c in columns]
    if not columns:
        raise ValueError("columns: no column names given")
    return columns


class _BinaryReader(_Reader):
    """Frames of a binary ``dump custom`` file as LIGGGHTS 3.8 (LAMMPS 2013 format) writes
    them (src/dump_custom.cpp ``header_binary``, ``write_binary``), native byte order, per
    frame: int64 step, int64 number of atoms, int32 triclinic flag, int32 boundary[3][2]
    (0 p, 1 f, 2 s, 3 m), float64 xlo xhi ylo yhi zlo zhi (then xy xz yz if triclinic),
    int32 size_one (values per atom), int32 number of chunks (one per writing process), then
    per chunk an int32 count of doubles and that many float64 values, atoms row by row.
    The format holds no column names, no TIME and no units: ``columns`` names the values
    (the keywords of the dump custom command, in order).  Error messages give the row of
    the frame as 'line' (rows counted from 1)."""

    def __init__(self, path: PathLike, columns=None):
        self.path = str(path)
        try:
            self._b = open(self.path, "rb")
        except FileNotFoundError:
            raise DumpError(f"{self.path}: no such file") from None
        except OSError as e:
            raise DumpError(f"{self.path}: cannot open ({e.strerror or e})") from None
        self.columns = columns
        self.lineno = 0
        self.frames = 0
        self._chunks = None

    def close(self):
        self._b.close()

    def _get(self, dtype, count, what, step=None):
        nbytes = np.dtype(dtype).itemsize * count
        raw = self._b.read(nbytes)
        if len(raw) < nbytes:
            raise self._err(f"truncated binary frame{_at(step)}: file ends while reading {what}")
        return np.frombuffer(raw, dtype=dtype, count=count)

    def next_header(self) -> Optional[_Header]:
        first = self._b.read(8)
        if not first:
            if self.frames == 0:
                raise self._err("empty file")
            return None
        if len(first) < 8:
            raise self._err("truncated binary frame: file ends inside the TIMESTEP")
        step = int(np.frombuffer(first, np.int64)[0])
        n = int(self._get(np.int64, 1, "the number of atoms", step)[0])
        tri = int(self._get(np.int32, 1, "the triclinic flag", step)[0])
        bnd = self._get(np.int32, 6, "the boundary flags", step)
        if n < 0 or tri not in (0, 1) or not np.isin(bnd, (0, 1, 2, 3)).all():
            raise self._err(f"frame {self.frames + 1}: not a binary dump custom frame "
                            f"(atoms {n}, triclinic flag {tri}, boundary codes {bnd.tolist()}); "
                            "LIGGGHTS writes binary files for dump custom only")
        box = self._get(np.float64, 6 + 3 * tri, "BOX BOUNDS", step)[:6].reshape(3, 2).copy()
        if not np.isfinite(box).all() or np.any(box[:, 0] > box[:, 1]):
            raise self._err(f"frame at step {step}: bad box bounds {box.tolist()}")
        size_one = int(self._get(np.int32, 1, "the number of columns", step)[0])
        nchunk = int(self._get(np.int32, 1, "the number of chunks", step)[0])
        if size_one < 1 or nchunk < 1:
            raise self._err(f"frame at step {step}: bad binary header ({size_one} values per "
                            f"atom, {nchunk} chunks)")
        if self.columns is None:
            columns = [f"col{k + 1}" for k in range(size_one)]
        else:
            columns = list(self.columns)
            if len(columns) != size_one:
                raise self._err(f"frame at step {step}: {size_one} values per atom, but "
                                f"columns names {len(columns)} ({' '.join(columns)})")
        boundary = tuple(_BOUNDARY_CODES[int(bnd[2 * a])] + _BOUNDARY_CODES[int(bnd[2 * a + 1])]
                         for a in range(3))
        if any(b[0] == "p" and b != "pp" for b in boundary):
            raise self._err(f"frame at step {step}: bad boundary flags {boundary}")
        self._chunks = (nchunk, size_one)
        self.frames += 1
        return _Header(self.path, 0, step, n, "ATOMS", "ATOMS", box, boundary, columns, 1,
                       None, bool(tri))

    def _values(self, h: _Header) -> np.ndarray:
        nchunk, size_one = self._chunks
        parts = []
        for _ in range(nchunk):
            cnt = int(self._get(np.int32, 1, "a chunk size", h.step)[0])
            if cnt < 0 or cnt % size_one:
                raise self._err(f"frame at step {h.step}: chunk of {cnt} values is not a whole "
                                f"number of {size_one}-value rows")
            parts.append(self._get(np.float64, cnt, "the atom values", h.step))
        data = np.concatenate(parts) if parts else np.zeros(0)
        if data.size != h.n * size_one:
            raise self._err(f"frame at step {h.step}: NUMBER OF ATOMS is {h.n} but the chunks "
                            f"hold {data.size // size_one} rows")
        return data.reshape(h.n, size_one)

    def skip_data(self, h: _Header):
        self._values(h)

    def read_data(self, h: _Header) -> np.ndarray:
        data = np.array(self._values(h), dtype=np.float64)   # native order, writable
        fin = np.isfinite(data)
        if not fin.all():
            r, c = np.argwhere(~fin)[0]
            raise self._err(f"frame at step {h.step}: row {r + 1}: column {h.columns[c]!r} "
                            f"holds non-finite value {data[r, c]!r}")
        return data


def _open(path, columns=None, role="dump"):
    if _is_binary(path):
        if columns is None and role == "particle":
            raise DumpError(f"{path}: a binary dump custom file (no column names inside); give "
                            "its columns as in the dump custom command: cg fields --columns "
                            "'id type x y z ...' (iter_frames: columns=...)")
        return _BinaryReader(path, columns)
    return _Reader(path)


def _at(step) -> str:
    return "" if step is None else f" at step {step}"


def _int64(tokens) -> Optional[int]:
    """The first token as a 64-bit integer (LIGGGHTS' bigint), or None."""
    if not tokens or not _INT_RE.fullmatch(tokens[0]):
        return None
    v = int(tokens[0])
    return v if -2 ** 63 <= v < 2 ** 63 else None


_INT_RE = re.compile(r"[+-]?[0-9]{1,19}")


_TOKEN_RE = re.compile(rb"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def _parse_rows(buf, start: int, end: int, n: int, ncol: int):
    """(data, clean): rows of numbers by the compiled parser (cg.io.fastparse), rows off its
    fast path through float(); clean is False where a row is not plain numbers, and the
    caller then goes through _parse_table, which names the first bad line.  The values are
    those of np.loadtxt, bit for bit, in every case."""
    data, flag, starts = fastparse.parse_rows(buf, start, end, n, ncol)
    if flag.any():
        for r in np.flatnonzero(flag):
            row = buf[starts[r]:buf.find(b"\n", starts[r], end)]
            toks = [t for t in bytes(row).replace(b"\t", b" ").split(b" ") if t]
            if (flag[r] == 2 or len(toks) != ncol
                    or not all(_TOKEN_RE.fullmatch(t) for t in toks)):
                return None, False
            data[r] = [float(t) for t in toks]
        if not np.isfinite(data).all():
            return None, False
    return data, True


def _parse_table(lines, columns, path, first_line, ctx=""):
    """Parse rows of numbers (numpy speed), naming the first bad line on error."""
    ncol = len(columns)
    if not lines:
        return np.zeros((0, ncol))
    try:
        data = np.loadtxt(lines, dtype=np.float64, comments=None, ndmin=2)
        ok = data.shape == (len(lines), ncol)
    except ValueError:
        ok = False
    if not ok:
        for k, s in enumerate(lines):
            toks = s.split()
            if len(toks) != ncol:
                raise DumpError(f"{path}: line {first_line + k}: {ctx}{len(toks)} values, but the "
                                f"header names {ncol} columns")
            for c, tk in enumerate(toks):
                try:
                    if "_" in tk:           # float() takes 1_0, numpy's parser does not
                        raise ValueError
                    float(tk)
                except ValueError:
                    raise DumpError(f"{path}: line {first_line + k}: {ctx}column {columns[c]!r} "
                                    f"holds non-numeric value {tk[:40]!r}") from None
        raise DumpError(f"{path}: line {first_line}: {ctx}cannot parse the table")  # pragma: no cover
    fin = np.isfinite(data)
    if not fin.all():
        r, c = np.argwhere(~fin)[0]
        raise DumpError(f"{path}: line {first_line + r}: {ctx}column {columns[c]!r} holds "
                        f"non-finite value {lines[r].split()[c][:40]!r}")
    return data


# ----------------------------------------------------------------------------------------
# file sets
# ----------------------------------------------------------------------------------------

def _natural_key(p: str):
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", p)]


def expand_paths(files: Files, what: str = "files") -> list:
    """Paths of a glob pattern, a single path or a list of paths/patterns, sorted by the
    numbers in their names (``part.1000.dump`` before ``part.10000.dump``)."""
    if isinstance(files, (str, os.PathLike)):
        items = [os.fspath(files)]
    else:
        items = [os.fspath(f) for f in files]
        if not items:
            raise DumpError(f"<no {what}>: empty list of {what}")
    out = []
    for it in items:
        if os.path.exists(it) or not any(ch in it for ch in "*?["):
            out.append(it)
            continue
        hits = _glob.glob(it)
        if not hits:
            raise DumpError(f"{it}: no {what} match this pattern")
        out.extend(hits)
    seen, uniq = set(), []
    for p in sorted(out, key=_natural_key):
        if p not in seen:
            seen.add(p)
            uniq.append(p)
    return uniq


_FIRST_STEPS: dict = {}


def _first_step(path, columns=None, role="dump"):
    """TIMESTEP of the first frame of ``path`` (None if it has none), cached by path, size and
    modification time."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    key = (path, st.st_size, st.st_mtime_ns)
    if key not in _FIRST_STEPS:
        try:
            r = _open(path, columns, role)
            try:
                h = r.next_header()
            finally:
                r.close()
        except DumpError:
            h = None                         # read in turn, it gives its own error
        if len(_FIRST_STEPS) > 100000:
            _FIRST_STEPS.clear()
        _FIRST_STEPS[key] = None if h is None else h.step
    return _FIRST_STEPS[key]


class _Stream:
    """Headers of a sorted file set, one open file at a time."""

    def __init__(self, paths, kind, role, check_order=True, columns=None):
        self.paths = list(paths)
        self.kind, self.role, self.check_order = kind, role, check_order
        self.columns = columns            # names of a binary dump custom's values
        self._i = 0
        self._r: Optional[_Reader] = None
        self.pending: Optional[_Header] = None
        self.last: Optional[_Header] = None

    def close(self):
        if self._r is not None:
            self._r.close()
            self._r = None

    def jump(self, target):
        """Go straight to the last file whose first frame is at or before TIMESTEP ``target``:
        the frames of the files before it all come earlier, so they are neither read nor
        checked (one header read per file, cached)."""
        if self.pending is not None or self._i >= len(self.paths):
            return
        j = self._i
        while j < len(self.paths):
            first = _first_step(self.paths[j], self.columns, self.role)
            if first is None or first > target:
                break
            j += 1
        if j - 1 >= self._i:
            self.close()
            self._i = j - 1
            self.last = None          # the order check restarts at the file jumped to

    def next_header(self) -> Optional[_Header]:
        if self.pending is not None:
            h, self.pending = self.pending, None
            return h
        while True:
            if self._r is None:
                if self._i >= len(self.paths):
                    return None
                self._r = _open(self.paths[self._i], self.columns, self.role)
                self._i += 1
            h = self._r.next_header()
            if h is None:
                self.close()
                continue
            _check_kind(h, self.kind, self.role)
            if self.check_order and self.last is not None and h.step <= self.last.step:
                hint = ""
                a, b = sorted((h.path, self.last.path))
                if a != b and b == a + ".gz":
                    hint = "; the pattern matches both a file and its .gz copy"
                raise DumpError(
                    f"{h.path}: line {h.line}: TIMESTEP {h.step} does not come after TIMESTEP "
                    f"{self.last.step} ({self.last.path}); frames must be in increasing step "
                    f"order (files are sorted by the numbers in their names){hint}")
            self.last = h
            return h

    def read(self, h):
        return self._r.read_data(h)

    def skip(self, h):
        self._r.skip_data(h)

    def find(self, step, ppath):
        """Data of the frame at ``step`` (skipping earlier ones)."""
        skipped = None
        self.jump(step)
        while True:
            h = self.next_header()
            if h is None:
                last = self.last
                where = last.path if last else self.paths[-1]
                raise DumpError(f"{where}: no {self.role} frame at TIMESTEP {step} of {ppath}"
                                + (f" (the {self.role} frames end at TIMESTEP {last.step})"
                                   if last else ""))
            if h.step < step:
                self.skip(h)
                skipped = h
                continue
            if h.step > step:
                self.pending = h
                raise DumpError(f"{h.path}: no {self.role} frame at TIMESTEP {step} of {ppath}: "
                                f"the next {self.role} frame is TIMESTEP {h.step}"
                                + (f" (the one before: TIMESTEP {skipped.step} of {skipped.path})"
                                   if skipped is not None and skipped.path != h.path else ""))
            return h, self.read(h)


def _check_kind(h: _Header, kind, role):
    if kind is None or h.kind == kind:
        if h.triclinic:
            raise DumpError(f"{h.path}: line {h.line}: triclinic boxes are not supported")
        return
    if kind == "custom":
        raise DumpError(f"{h.path}: line {h.line}: a dump local file (ITEM: NUMBER OF "
                        f"{h.count_label}), expected a dump custom {role} file (ITEM: ATOMS ...)")
    raise DumpError(f"{h.path}: line {h.line}: a dump custom file (ITEM: NUMBER OF ATOMS), "
                    f"expected a dump local {role} file")


# ----------------------------------------------------------------------------------------
# raw dump access
# ----------------------------------------------------------------------------------------

def _snapshot(h: _Header, data) -> Snapshot:
    return Snapshot(h.path, h.step, h.kind, h.label, h.box.copy(), h.boundary, h.periodic,
                    list(h.columns), data, h.line, h.time)


def iter_dump(files: Files, kind: Optional[str] = None, columns=None) -> Iterator[Snapshot]:
    """Frames (:class:`Snapshot`) of dump files (glob, path or list), lazily, file by file.
    ``columns``: names of the values of binary ``dump custom`` files (``*.bin``; default
    col1, col2, ...); text files name their own."""
    paths = expand_paths(files, "dump files")
    columns = _columns_arg(columns)

    def gen():
        s = _Stream(paths, kind, "dump", check_order=False, columns=columns)
        try:
            while True:
                h = s.next_header()
                if h is None:
                    return
                yield _snapshot(h, s.read(h))
        finally:
            s.close()
    return gen()


def read_dump(files: Files, kind: Optional[str] = None, columns=None) -> list:
    """All frames of dump files as a list of :class:`Snapshot` (small files only)."""
    return list(iter_dump(files, kind, columns))


def iter_dump_custom(files: Files) -> Iterator[Snapshot]:
    """Frames of ``dump custom`` files (DumpError on a dump local file)."""
    return iter_dump(files, "custom")


def read_dump_custom(files: Files) -> list:
    """All frames of ``dump custom`` files as :class:`Snapshot` objects."""
    return read_dump(files, "custom")


def iter_dump_local(files: Files) -> Iterator[Snapshot]:
    """Frames of ``dump local`` files (DumpError on a dump custom file)."""
    return iter_dump(files, "local")


def read_dump_local(files: Files) -> list:
    """All frames of ``dump local`` files as :class:`Snapshot` objects."""
    return read_dump(files, "local")


def list_steps(files: Files) -> list:
    """TIMESTEPs of all frames of dump files (glob, path or list) in file order; reads only
    the headers (data rows are skipped unparsed)."""
    return [step for step, _, _ in list_step_files(files)]


def list_step_files(files: Files) -> list:
    """``[(step, path, line), ...]`` of every frame of dump files in file order (``line``: the
    frame's first line), from the headers only, like :func:`list_steps`."""
    s = _Stream(expand_paths(files, "dump files"), None, "dump", check_order=False)
    out = []
    try:
        while True:
            h = s.next_header()
            if h is None:
                return out
            out.append((h.step, h.path, h.line))
            s.skip(h)
    finally:
        s.close()


# ----------------------------------------------------------------------------------------
# wall logs
# ----------------------------------------------------------------------------------------

class WallLog(dict):
    """``fix print`` table: column name -> numpy array; ``.path`` is the file."""

    path: str = "<memory>"

    def step_column(self) -> str:
        for k in self:
            if k.lower() == "step":
                return k
        raise DumpError(f"{self.path}: wall log has no 'step' column (columns: {' '.join(self)})")

    def row(self, step: int):
        """``(row dict, row step)`` of the last row with step <= ``step``; ``(None, None)``
        if every row is later."""
        steps = self[self.step_column()]
        ok = np.nonzero(steps <= step)[0]
        if ok.size == 0:
            return None, None
        best = steps[ok].max()
        k = ok[steps[ok] == best][-1]
        return {name: float(a[k]) for name, a in self.items()}, int(best)


def read_wall_log(path: PathLike) -> WallLog:
    """Read a ``fix print`` file with a ``# name name ...`` title line.

    Returns a :class:`WallLog` (dict column name -> float array).  Further ``#`` lines
    (a title repeated after a restart) and blank lines are skipped.  Raises DumpError on a
    missing title, ragged rows, non-numeric or non-finite values, no rows, or a last row
    without its newline (a file cut short).
    """
    path = os.fspath(path)
    r = _Reader(path)
    try:
        names, rows, first, lines_no = None, [], None, []
        while True:
            s = r._readline()
            if not s:
                break
            t = s.strip()
            if not t:
                continue
            if names is None:
                if not t.startswith("#"):
                    raise DumpError(f"{path}: line {r.lineno}: wall log must start with a "
                                    f"'# name name ...' title line, found {t[:60]!r}")
                names = t.lstrip("#").split()
                if not names:
                    raise DumpError(f"{path}: line {r.lineno}: the title line names no columns")
                dup = [n for n in names if names.count(n) > 1]
                if dup:
                    raise DumpError(f"{path}: line {r.lineno}: column {dup[0]!r} appears twice "
                                    "in the title")
                continue
            if t.startswith("#"):
                continue
            rows.append(s)
            lines_no.append(r.lineno)
    finally:
        r.close()
    if names is None:
        raise DumpError(f"{path}: empty file")
    if not rows:
        raise DumpError(f"{path}: wall log has a title but no data rows")
    if not rows[-1].endswith("\n"):
        raise DumpError(f"{path}: line {lines_no[-1]}: the last row has no end of line (file cut "
                        "short inside the row?)")
    # blank/comment lines were removed, so map row index -> file line for messages
    try:
        data = _parse_table(rows, names, path, 0)
    except DumpError as e:
        m = re.match(r".*?: line (\d+): (.*)", str(e), re.S)
        k = int(m.group(1)) if m else 0
        raise DumpError(f"{path}: line {lines_no[k]}: {m.group(2) if m else e}") from None
    log = WallLog({n: data[:, c].copy() for c, n in enumerate(names)})
    log.path = path
    return log


def _as_wall_log(wall_log):
    if wall_log is None or isinstance(wall_log, WallLog):
        return wall_log
    if isinstance(wall_log, dict):
        log = WallLog({k: np.asarray(v, dtype=float) for k, v in wall_log.items()})
        return log
    return read_wall_log(wall_log)


# ----------------------------------------------------------------------------------------
# frames
# ----------------------------------------------------------------------------------------

_POS_SETS = (("x", "y", "z"), ("xu", "yu", "zu"), ("xs", "ys", "zs"), ("xsu", "ysu", "zsu"))
_VEC_META = {"atom_forces": ("fx", "fy", "fz"), "atom_omegas": ("omegax", "omegay", "omegaz"),
             "atom_torques": ("tqx", "tqy", "tqz")}
#: window-averaged velocities (sims/liggghts/inc/dumps.in: fix vwin all ave/atom 1 W N vx vy vz)
#: and the window's length in seconds (atom-style variable vwin_t, 0 before the window filled)
_WINDOW_V = ("f_vwin[1]", "f_vwin[2]", "f_vwin[3]")
_WINDOW_T = "v_vwin_t"


def _colindex(h: _Header) -> dict:
    idx = {}
    for c, name in enumerate(h.columns):
        if name in idx:
            raise DumpError(f"{h.path}: line {h.data_line - 1}: column {name!r} appears twice")
        idx[name] = c
    return idx


#: ids, types and indices are read as float64, exact up to 2**53
_MAX_INTEGRAL = 2.0 ** 53


def _columns(data, cols):
    """data[:, cols] as a new C-contiguous (n, len(cols)) array: consecutive columns (the usual
    x y z, fx fy fz) are copied through one slice view, 3x faster than a fancy index or a
    column_stack of the columns, with the same values."""
    cols = [int(c) for c in cols]
    if cols and cols == list(range(cols[0], cols[0] + len(cols))):
        return data[:, cols[0]:cols[0] + len(cols)].copy()
    return np.ascontiguousarray(data[:, cols])


def _integral(a, path, what, line0, positive=True):
    k = int(fastparse.first_not_integral(a, 1.0 if positive else 0.0, _MAX_INTEGRAL))
    if k >= 0:
        big = " (too large)" if _MAX_INTEGRAL < a[k] and a[k] == np.round(a[k]) else ""
        raise DumpError(f"{path}: line {line0 + k}: {what} {float(a[k])!r} is not a "
                        f"{'positive' if positive else 'non-negative'} integer{big}")
    return a.astype(np.int64)


def _finite(a, path, line0, what):
    """DumpError on the first row of ``a`` (derived from finite data) that overflowed."""
    fin = np.isfinite(a)
    if not fin.all():
        r = int(np.argwhere(~fin.reshape(len(a), -1))[0, 0])
        raise DumpError(f"{path}: line {line0 + r}: {what} is not finite (values too large)")
    return a


def _particles(h: _Header, data: np.ndarray):
    idx = _colindex(h)
    p = h.path
    meta = {}

    def need(*names, why=""):
        miss = [n for n in names if n not in idx]
        if miss:
            raise DumpError(f"{p}: step {h.step}: missing column {miss[0]!r}{why} "
                            f"(columns: {' '.join(h.columns)})")
        return _columns(data, [idx[n] for n in names])

    if "id" not in idx:
        need("id")
    ids = _integral(data[:, idx["id"]], p, "particle id", h.data_line)
    if ids.size:
        order = np.argsort(ids, kind="stable")
        s = ids[order]
        d = np.nonzero(s[1:] == s[:-1])[0]
        if d.size:
            a, b = sorted((order[d[0]], order[d[0] + 1]))
            raise DumpError(f"{p}: line {h.data_line + b}: duplicate particle id {s[d[0]]} "
                            f"(also on line {h.data_line + a})")
    used = {"id"}
    for names in _POS_SETS:
        if all(n in idx for n in names):
            break
    else:
        partial = next((s for s in _POS_SETS if any(n in idx for n in s)), _POS_SETS[0])
        need(*partial, why=" (positions)")
    X = need(*names)
    used.update(names)
    meta["coordinates"] = names[0]
    if names[0].startswith("xs"):
        with np.errstate(over="ignore", invalid="ignore"):
            X = h.box[:, 0] + X * (h.box[:, 1] - h.box[:, 0])
        _finite(X, p, h.data_line, "the position from scaled coordinates")
    vnames = ("vx", "vy", "vz")
    if any(n in idx for n in vnames):
        V = need(*vnames)
        meta["velocities_missing"] = False
    else:
        V = np.zeros_like(X)
        meta["velocities_missing"] = True
    used.update(vnames)
    if "radius" in idx:
        R = data[:, idx["radius"]]
        used.add("radius")
    elif "diameter" in idx:
        R = 0.5 * data[:, idx["diameter"]]
        used.add("diameter")
    else:
        R = need("radius")[:, 0]
    bad = np.nonzero(R <= 0)[0]
    if bad.size:
        raise DumpError(f"{p}: line {h.data_line + bad[0]}: radius {float(R[bad[0]])!r} is not "
                        "positive")
    if "mass" in idx:
        M = data[:, idx["mass"]]
        used.add("mass")
        meta["mass_from_density"] = False
    elif "density" in idx:
        with np.errstate(over="ignore", under="ignore"):
            M = data[:, idx["density"]] * (4.0 / 3.0 * np.pi) * R ** 3
        _finite(M, p, h.data_line, "the mass from density and radius")
        meta["mass_from_density"] = True
    else:
        need("mass", why=" (and no 'density' column to compute it from)")
    bad = np.nonzero(M <= 0)[0]
    if bad.size:
        raise DumpError(f"{p}: line {h.data_line + bad[0]}: mass {float(M[bad[0]])!r} is not "
                        "positive")
    for key, names3 in _VEC_META.items():
        if all(n in idx for n in names3):
            meta[key] = _columns(data, [idx[n] for n in names3])
            used.update(names3)
    if any(n in idx for n in _WINDOW_V) or _WINDOW_T in idx:
        meta["window_velocities"] = need(*_WINDOW_V, why=" (window velocities)")
        wt = need(_WINDOW_T, why=" (the length of the velocity window)")[:, 0]
        if wt.size and np.ptp(wt) > 1e-9 * max(abs(float(wt.max())), 1e-300):
            raise DumpError(f"{p}: step {h.step}: column {_WINDOW_T!r} differs between particles "
                            f"({float(wt.min())!r} to {float(wt.max())!r} s): one window per dump")
        meta["velocity_window_s"] = float(wt[0]) if wt.size else 0.0
        if meta["velocity_window_s"] < 0:
            raise DumpError(f"{p}: step {h.step}: column {_WINDOW_T!r} holds a negative window "
                            f"({meta['velocity_window_s']!r} s)")
        used.update(_WINDOW_V + (_WINDOW_T,))
    if "type" in idx:
        meta["atom_types"] = _integral(data[:, idx["type"]], p, "atom type", h.data_line)
        used.add("type")
    extra = {n: data[:, c].copy() for n, c in idx.items() if n not in used}
    if extra:
        meta["atom_extra"] = extra
    return ids, np.ascontiguousarray(X), np.ascontiguousarray(V), R.copy(), np.ascontiguousarray(M), meta


class _IdMap:
    """Particle id -> row of the particle dump.  Dense ids (LIGGGHTS numbers atoms 1..N) go
    through a lookup table; others through a sorted copy."""

    def __init__(self, ids, path, step):
        self.path, self.step = path, step
        ids = np.asarray(ids, dtype=np.int64)
        self.lut = None
        if ids.size and ids.min() >= 0 and ids.max() < 4 * ids.size + 1024:
            self.lut = np.full(int(ids.max()) + 1, -1, dtype=np.int64)
            self.lut[ids[::-1]] = np.arange(ids.size - 1, -1, -1)
        else:
            self.order = np.argsort(ids, kind="stable")
            self.sorted = ids[self.order]

    def _lookup(self, q):
        """(rows, found) for ids q."""
        if self.lut is not None:
            inside = (q >= 0) & (q < self.lut.size)
            rows = np.where(inside, self.lut[np.where(inside, q, 0)], -1)
            return rows, rows >= 0
        if not self.sorted.size:
            return np.zeros(q.shape, np.int64), np.zeros(q.shape, bool)
        k = np.clip(np.searchsorted(self.sorted, q), 0, self.sorted.size - 1)
        return self.order[k], self.sorted[k] == q

    def contains(self, q):
        return self._lookup(np.asarray(q, dtype=np.int64))[1]

    def index(self, q, cpath, line0, what):
        q = np.asarray(q, dtype=np.int64)
        rows, ok = self._lookup(q)
        if not ok.all():
            k = int(np.argmin(ok))
            raise DumpError(f"{cpath}: line {line0 + k}: {what} {q[k]} is not in the particle "
                            f"dump {self.path} (step {self.step})")
        return rows


def _colmap(h: _Header) -> tuple:
    """compute column (0-based) -> dump column, and whether the header is indexed 1..n."""
    m = [re.fullmatch(r"[cf]_([\w-]+)\[(\d{1,9})\]", c) for c in h.columns]
    if all(m) and len({x.group(1) for x in m}) == 1:
        cm = {int(x.group(2)) - 1: j for j, x in enumerate(m)}
        if len(cm) != len(m):
            raise DumpError(f"{h.path}: line {h.data_line - 1}: a compute column appears twice")
        full = sorted(cm) == list(range(len(m)))
        return cm, full
    return {j: j for j in range(len(h.columns))}, True


class _Resolver:
    """Keeps the contact layout of one stream (explicit, or inferred once)."""

    def __init__(self, kind: str, keywords):
        self.kind = kind
        self.layout = None
        self.inferred = keywords is None
        self.error = None
        if keywords is not None:
            try:
                self.layout = contact_layout(kind, keywords)
            except ValueError as e:
                self.error = str(e)

    def _fields(self, layout, h, cm):
        out = {}
        for name, (a, b) in layout.fields.items():
            cols = [cm.get(c) for c in range(a, b)]
            out[name] = cols if all(c is not None for c in cols) else None
        return out

    def _implausible(self, layout, h, data, cm, idmap):
        f = self._fields(layout, h, cm)
        ids = ("id_i", "id_j") if self.kind == "pair" else ("id",)
        for name in ids + (("periodic",) if self.kind == "pair" else ("mesh", "triangle")):
            cols = f.get(name)
            if cols is None or not data.shape[0]:
                continue
            v = data[:, cols[0]]
            if name == "periodic":
                if not np.isin(v, (0.0, 1.0)).all():
                    return "the periodic-flag column holds values other than 0 and 1"
            elif fastparse.first_not_integral(v, 1.0 if name in ids else 0.0, np.inf) >= 0:
                return f"the {name} column holds values that are not integer ids"
            elif name in ids and idmap is not None and not idmap.contains(v.astype(np.int64)).all():
                return f"the {name} column holds values that are not particle ids"
        return None

    def resolve(self, h: _Header, data, idmap) -> tuple:
        what = f"{self.kind}/gran/local"
        if self.error:
            raise DumpError(f"{h.path}: {self.error}")
        cm, full = _colmap(h)
        ncol = len(h.columns)
        if self.layout is not None:
            lay = self.layout
            width = max(cm) + 1
            if (full and ncol != lay.width) or width > lay.width:
                raise DumpError(f"{h.path}: line {h.data_line - 1}: {ncol} columns, but the {what} "
                                f"keywords {' '.join(lay.keywords)} give {lay.width} "
                                "(wrong column count for this dump local layout)")
            why = self._implausible(lay, h, data, cm, None)     # every frame, inferred or not
            if why:
                raise DumpError(f"{h.path}: step {h.step}: the data do not fit the "
                                f"{'inferred ' if self.inferred else ''}{what} layout "
                                f"{lay.describe()}: {why}")
            return lay, self._fields(lay, h, cm)
        if not full:
            raise DumpError(f"{h.path}: line {h.data_line - 1}: the dump holds only some of the "
                            f"compute's columns; pass the {self.kind}_keywords the compute was "
                            "created with")
        cands = [L for L in _KNOWN[self.kind] if L.width == ncol]
        if not cands:
            known = "; ".join(L.describe() for L in _KNOWN[self.kind])
            raise DumpError(f"{h.path}: {ncol} columns fit no known {what} layout ({known}); "
                            f"pass {self.kind}_keywords (wrong column count for the dump local "
                            "layout?)")
        if len(cands) > 1 and data.shape[0]:
            ok = [L for L in cands if self._implausible(L, h, data, cm, idmap) is None]
            cands = ok or cands
        if len(cands) > 1:
            if not data.shape[0]:       # no rows: any layout of that width reads nothing
                return cands[0], self._fields(cands[0], h, cm)
            raise DumpError(f"{h.path}: {ncol} columns are ambiguous among the {what} layouts "
                            f"{' | '.join(L.describe() for L in cands)}; pass {self.kind}_keywords")
        lay = cands[0]
        why = self._implausible(lay, h, data, cm, None)
        if why and data.shape[0]:
            raise DumpError(f"{h.path}: step {h.step}: the data do not fit the inferred {what} "
                            f"layout {lay.describe()}: {why}; pass {self.kind}_keywords")
        if data.shape[0]:
            self.layout = lay
        return lay, self._fields(lay, h, cm)


def _wrap(P, box, periodic):
    if box is None:
        return P
    for a in range(3):
        if periodic[a]:
            lo, L = box[a, 0], box[a, 1] - box[a, 0]
            P[:, a] = lo + np.mod(P[:, a] - lo, L)
    return P


def _pairs(h, data, resolver, idmap, X, R, box, periodic, ppath):
    lay, f = resolver.resolve(h, data, idmap)
    need = [n for n in ("id_i", "id_j", "force") if f.get(n) is None]
    if need:
        raise DumpError(f"{h.path}: the pair/gran/local layout {lay.describe()} lacks "
                        f"{'id' if 'id_i' in need else 'force'} columns")
    line0 = h.data_line
    gi = _integral(data[:, f["id_i"][0]], h.path, "particle id", line0)
    gj = _integral(data[:, f["id_j"][0]], h.path, "particle id", line0)
    i = idmap.index(gi, h.path, line0, "particle id")
    j = idmap.index(gj, h.path, line0, "particle id")
    force = _columns(data, f["force"])
    flag = (data[:, f["periodic"][0]] != 0) if f.get("periodic") else np.zeros(len(i), bool)
    meta = {"pair_keywords": lay.keywords, "pair_keywords_inferred": resolver.inferred,
            "pair_periodic": flag}
    pbranch = None
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        branch = X[i] - X[j]
        if flag.any():
            sub = branch[flag]
            span = box[:, 1] - box[:, 0]
            for a in range(3):
                if periodic[a]:
                    sub[:, a] -= span[a] * np.round(sub[:, a] / span[a])
            branch[flag] = sub
            pbranch = branch
        if f.get("contactPoint"):
            point = _columns(data, f["contactPoint"])
            meta["pair_point_source"] = "dump"
        else:
            point = X[i] - (R[i] / (R[i] + R[j]))[:, None] * branch
            meta["pair_point_source"] = "radius-weighted (x_i r_j + x_j r_i)/(r_i + r_j)"
        point = _wrap(point, box, periodic)
    _finite(branch, h.path, line0, f"the branch vector between the particles of {ppath}")
    _finite(point, h.path, line0, "the contact point")
    skip = {"id_i", "id_j", "periodic", "force", "contactPoint"}
    meta["pair_extra"] = {n: _columns(data, c) if len(c) > 1 else data[:, c[0]].copy()
                          for n, c in f.items() if c is not None and n not in skip}
    return i, j, force, point, pbranch, meta


def _walls(h, data, resolver, idmap, box, periodic):
    lay, f = resolver.resolve(h, data, idmap)
    miss = [k for k, n in (("id", "id"), ("force", "force"), ("pos", "point")) if f.get(n) is None]
    if miss:
        raise DumpError(f"{h.path}: the wall/gran/local layout {lay.describe()} lacks the "
                        f"{miss[0]!r} keyword" + (" (contact points)" if miss[0] == "pos" else ""))
    line0 = h.data_line
    gid = _integral(data[:, f["id"][0]], h.path, "particle id", line0)
    k = idmap.index(gid, h.path, line0, "particle id")
    mesh = _integral(data[:, f["mesh"][0]], h.path, "mesh index", line0, positive=False)
    tri = _integral(data[:, f["triangle"][0]], h.path, "triangle index", line0, positive=False)
    force = _columns(data, f["force"])
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        point = _wrap(_columns(data, f["point"]), box, periodic)
    _finite(point, h.path, line0, "the contact point")
    skip = {"id", "mesh", "triangle", "force", "point"}
    meta = {"wall_keywords": lay.keywords, "wall_keywords_inferred": resolver.inferred,
            "wall_triangle": tri,
            "wall_extra": {n: _columns(data, c) if len(c) > 1 else data[:, c[0]].copy()
                           for n, c in f.items() if c is not None and n not in skip
                           and not n.startswith("unused")}}
    return k, mesh, force, point, meta


def _build(ph, pdata, ch, cdata, wh, wdata, dt, presolver, wresolver, log):
    ids, X, V, R, M, meta = _particles(ph, pdata)
    box, periodic = ph.box.copy(), ph.periodic
    idmap = _IdMap(ids, ph.path, ph.step)
    srcs = [ph.path] + [h.path for h in (ch, wh) if h is not None]
    meta["files"] = {"particles": ph.path, "contacts": ch.path if ch else None,
                     "walls": wh.path if wh else None}
    kw = {}
    if ch is not None:
        i, j, F, P, B, m = _pairs(ch, cdata, presolver, idmap, X, R, box, periodic, ph.path)
        kw.update(pair_i=i, pair_j=j, pair_force=F, pair_point=P, pair_branch=B)
        meta.update(m)
    if wh is not None:
        k, mesh, F, P, m = _walls(wh, wdata, wresolver, idmap, box, periodic)
        kw.update(wall_particle=k, wall_id=mesh, wall_force=F, wall_point=P)
        meta.update(m)
    if dt is not None:
        time = ph.step * float(dt)
        meta["time_is_step"] = False
        meta["dt"] = float(dt)
    elif ph.time is not None:
        time = ph.time
        meta["time_is_step"] = False
    else:
        time = float(ph.step)
        meta["time_is_step"] = True
    walls = None
    if log is not None:
        walls, wstep = log.row(ph.step)
        meta["wall_log"] = log.path
        meta["wall_log_step"] = wstep
    try:
        return Frame(positions=X, velocities=V, radii=R, masses=M, ids=ids, time=time,
                     step=ph.step, box=box, periodic=periodic, walls=walls,
                     source=", ".join(srcs), meta=meta, **kw)
    except FrameError as e:
        raise DumpError(str(e)) from None


def _single(path, what) -> str:
    if isinstance(path, (str, os.PathLike)):
        return os.fspath(path)
    raise DumpError(f"{path!r}: read_frame takes one {what} file; use iter_frames for several")


def _find(path, step, kind, role, other=None, columns=None):
    s = _Stream([path], kind, role, check_order=False, columns=columns)
    seen = []
    try:
        while True:
            h = s.next_header()
            if h is None:
                break
            if step is None or h.step == step:
                return h, s.read(h)
            seen.append(h.step)
            s.skip(h)
    finally:
        s.close()
    shown = ", ".join(map(str, seen[:5])) + (", ..." if len(seen) > 5 else "")
    if other is None:
        raise DumpError(f"{path}: no frame at TIMESTEP {step} (its steps: {shown})")
    if len(seen) == 1:
        raise DumpError(f"{path}: TIMESTEP {seen[0]} does not match TIMESTEP {step} of {other} "
                        "(particle and contact files must be written at the same step)")
    raise DumpError(f"{path}: no frame at TIMESTEP {step} of {other} (its steps: {shown})")


def read_frame(particles: PathLike, contacts: Optional[PathLike] = None,
               walls: Optional[PathLike] = None, *, dt: Optional[float] = None,
               pair_keywords=None, wall_keywords=None, wall_log=None,
               step: Optional[int] = None, columns=None) -> Frame:
    """One :class:`cg.Frame` from a particle dump and optional pair / wall contact dumps.

    ``step`` picks a frame of a multi-frame particle file (default: its first frame); the
    contact files must hold a frame at the same TIMESTEP.  ``wall_log`` (path or the result
    of :func:`read_wall_log`) attaches the wall-log row of the last step <= the frame's step
    as ``frame.walls``.  ``columns``: the names of the values of a binary particle dump
    (see :func:`iter_frames`).  Every bad input raises :class:`DumpError`.
    """
    ppath = _single(particles, "particle")
    ph, pdata = _find(ppath, step, "custom", "particle", columns=_columns_arg(columns))
    ch = cdata = wh = wdata = None
    if contacts is not None:
        ch, cdata = _find(_single(contacts, "contact"), ph.step, "local", "contact", ppath)
    if walls is not None:
        wh, wdata = _find(_single(walls, "wall-contact"), ph.step, "local", "wall-contact", ppath)
    return _build(ph, pdata, ch, cdata, wh, wdata, dt, _Resolver("pair", pair_keywords),
                  _Resolver("wall", wall_keywords), _as_wall_log(wall_log))


def iter_frames(particles: Files, contacts: Optional[Files] = None, walls: Optional[Files] = None,
                *, dt: Optional[float] = None, steps: Optional[Iterable[int]] = None,
                every: int = 1, pair_keywords=None, wall_keywords=None,
                wall_log=None, columns=None) -> Iterator[Frame]:
    """Lazily yield :class:`cg.Frame` objects, one at a time, from file sets.

    ``particles``, ``contacts``, ``walls``: glob patterns or lists of paths; each set is
    sorted by the numbers in the file names and read in that order (files may hold many
    frames each, steps must increase).  Contact frames are matched to particle frames by
    TIMESTEP (a particle frame without a contact frame raises DumpError; extra contact
    frames are skipped).  ``steps`` restricts to those TIMESTEPs (DumpError at the end if
    some were not found), ``every`` keeps every n-th of the remaining particle frames.
    Unwanted frames are skipped without parsing.  Paths are expanded (and missing files
    reported) when this function is called.

    Binary particle dumps: ``dump custom`` to a file named ``*.bin`` (LIGGGHTS 3.8 writes
    them; see :class:`_BinaryReader`) are read like text ones, but the format holds no
    column names: ``columns`` (a list or a whitespace/comma separated string) gives them,
    the keywords of the dump custom command in order (e.g. ``"id type x y z vx vy vz radius
    mass omegax omegay omegaz"``); a binary particle file without ``columns`` raises
    DumpError.  Nor does the format hold TIME: pass ``dt`` for times in seconds.  Text and
    binary files may be mixed.  Contact files stay text: LIGGGHTS 3.8's ``dump local`` has
    no binary writer (a ``.bin`` name gives a text header followed by a few raw bytes, or
    with ``dump_modify buffer no`` a plain text file, which is read as text).
    """
    columns = _columns_arg(columns)
    if int(every) < 1:
        raise ValueError(f"every must be >= 1, not {every}")
    every = int(every)
    ppaths = expand_paths(particles, "particle files")
    cpaths = expand_paths(contacts, "contact files") if contacts is not None else None
    wpaths = expand_paths(walls, "wall-contact files") if walls is not None else None
    log = _as_wall_log(wall_log)
    want = None if steps is None else {int(s) for s in steps}
    presolver, wresolver = _Resolver("pair", pair_keywords), _Resolver("wall", wall_keywords)

    def gen():
        ps = _Stream(ppaths, "custom", "particle", columns=columns)
        cs = _Stream(cpaths, "local", "contact") if cpaths else None
        ws = _Stream(wpaths, "local", "wall-contact") if wpaths else None
        found, count = set(), 0
        todo = sorted(want) if want is not None else None
        try:
            while True:
                if todo:
                    ps.jump(todo[0])
                h = ps.next_header()
                if h is None:
                    break
                if todo:
                    while todo and todo[0] <= h.step:
                        todo.pop(0)
                if want is not None and h.step not in want:
                    ps.skip(h)
                    continue
                found.add(h.step)
                count += 1
                if (count - 1) % every:
                    ps.skip(h)
                    continue
                pdata = ps.read(h)
                ch, cdata = cs.find(h.step, h.path) if cs else (None, None)
                wh, wdata = ws.find(h.step, h.path) if ws else (None, None)
                yield _build(h, pdata, ch, cdata, wh, wdata, dt, presolver, wresolver, log)
        finally:
            for s in (ps, cs, ws):
                if s is not None:
                    s.close()
        if want is not None and want - found:
            miss = sorted(want - found)
            where = os.fspath(particles) if isinstance(particles, (str, os.PathLike)) \
                else ppaths[0]
            raise DumpError(f"{where}: no particle frame at TIMESTEP "
                            f"{', '.join(map(str, miss[:10]))}{', ...' if len(miss) > 10 else ''}")
    return gen()


# ----------------------------------------------------------------------------------------
# info
# ----------------------------------------------------------------------------------------

def _head(path: str, n: int = 256) -> bytes:
    """The first ``n`` bytes of a plain or gzip-compressed file; b'' where they cannot be read
    (the dump reader then reports why)."""
    try:
        with (gzip.open(path, "rb") if _is_gzip(path) else open(path, "rb")) as fh:
            return fh.read(n)
    except (OSError, EOFError, zlib.error):
        return b""


def info(path: Files) -> dict:
    """Summary of a dump file (or file set) or wall log, for ``cg info FILE``.

    Dumps: ``kind`` ('custom' | 'local'), ``files``, ``frames``, ``steps``, ``first_step``,
    ``last_step``, ``rows`` (atoms or entries per frame; also under ``atoms`` or
    ``entries``), ``label``, ``columns``, ``box`` and ``boundary``/``periodic`` of the first
    frame, and for dump local files ``layouts``: the known pair/wall layouts of that width.
    Wall logs (first line '#', plain or gzip): ``kind`` 'wall_log', ``columns``, ``rows``,
    ``first_step``, ``last_step``.  Every data row is parsed, so a truncated, ragged,
    non-numeric or non-finite row raises :class:`DumpError` as the readers do.
    """
    paths = expand_paths(path, "files")
    first = paths[0]
    if _head(first).lstrip().startswith(b"#"):
        log = read_wall_log(first)
        out = {"kind": "wall_log", "path": first, "columns": list(log),
               "rows": int(len(next(iter(log.values()))))}
        try:
            st = log[log.step_column()]
            out.update(first_step=int(st[0]), last_step=int(st[-1]))
        except DumpError:
            pass
        return out
    s = _Stream(paths, None, "dump", check_order=False)
    steps, rows, h0 = [], [], None
    try:
        while True:
            h = s.next_header()
            if h is None:
                break
            if h0 is None:
                h0 = h
            elif h.kind != h0.kind:
                raise DumpError(f"{h.path}: line {h.line}: a dump {h.kind} frame among dump "
                                f"{h0.kind} frames")
            steps.append(h.step)
            rows.append(h.n)
            s.read(h)                   # validates every row (count, width, numbers)
    finally:
        s.close()
    out = {"kind": h0.kind, "path": ", ".join(paths) if len(paths) <= 3 else
           f"{paths[0]} ... {paths[-1]}", "files": len(paths), "frames": len(steps),
           "steps": steps, "first_step": steps[0], "last_step": steps[-1], "rows": rows,
           "label": h0.label, "columns": list(h0.columns), "box": h0.box.tolist(),
           "boundary": list(h0.boundary), "periodic": list(h0.periodic)}
    out["atoms" if h0.kind == "custom" else "entries"] = rows
    if h0.kind == "local":
        n = len(h0.columns)
        out["layouts"] = {k: [" ".join(L.keywords) for L in _KNOWN[k] if L.width == n]
                          for k in ("pair", "wall")}
    return out
