"""One frame data model shared by every reader and every field.

Nothing engine-specific lives past ``cg.io``: a LIGGGHTS dump, a YADE export or
a synthetic test case all become a :class:`Frame` of plain numpy arrays.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np


class FrameError(ValueError):
    """Raised when a frame's arrays are inconsistent (shape, NaN, index range)."""


def _numeric(name, a, dtype, source):
    """``a`` as a contiguous ``dtype`` array; FrameError for strings, objects that are not
    numbers and complex values (numpy would parse '1.5', drop imaginary parts or fail with
    a bare ValueError)."""
    raw = np.asarray(a) if not isinstance(a, np.ndarray) else a
    if raw.dtype.kind in "USVc":
        what = {"U": "strings", "S": "bytes", "V": "records", "c": "complex numbers"}[raw.dtype.kind]
        raise FrameError(f"{source}: {name} holds {what}, expected real numbers")
    try:
        return np.ascontiguousarray(raw, dtype=dtype)
    except (TypeError, ValueError, OverflowError) as e:
        raise FrameError(f"{source}: {name} does not hold numbers ({e})") from None


def _arr(name, a, shape_tail, dtype, source, n=None):
    a = _numeric(name, a, dtype, source)
    if a.ndim != 1 + len(shape_tail) or tuple(a.shape[1:]) != tuple(shape_tail):
        want = "(n" + "".join(f", {s}" for s in shape_tail) + ")"
        raise FrameError(f"{source}: {name} has shape {a.shape}, expected {want}")
    if n is not None and a.shape[0] != n:
        raise FrameError(f"{source}: {name} has {a.shape[0]} rows, expected {n}")
    if a.dtype.kind == "f" and a.size and not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a.reshape(a.shape[0], -1)))[0, 0]
        raise FrameError(f"{source}: {name} has a non-finite value (row {bad})")
    return a


def _integers(name, a, source, what="particle indices"):
    """``a`` as contiguous int64; FrameError for non-integral, non-finite or non-numeric values."""
    a = np.asarray(a)
    if a.dtype.kind in "USVcO":
        if a.dtype.kind != "O":
            raise FrameError(f"{source}: {name} holds non-numeric values, expected {what}")
        a = _numeric(name, a, np.float64, source)
    if a.size and a.dtype.kind == "f":
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            raise FrameError(f"{source}: {name} holds non-integer {what}")
        if np.any(np.abs(a) >= 2.0 ** 63):
            raise FrameError(f"{source}: {name} holds {what} too large for 64-bit integers")
    return np.ascontiguousarray(a, dtype=np.int64)


def _index(name, a, n_particles, source):
    a = _integers(name, a, source)
    if a.ndim != 1:
        raise FrameError(f"{source}: {name} must be 1-D, has shape {a.shape}")
    if a.size and (a.min() < 0 or a.max() >= n_particles):
        bad = int(a[(a < 0) | (a >= n_particles)][0])
        raise FrameError(f"{source}: {name} holds index {bad} outside 0..{n_particles - 1}")
    return a


@dataclass
class Frame:
    """Particles and contacts at one instant (SI units).

    Pair contact ``k`` acts between particles ``i[k]`` and ``j[k]``;
    ``pair_force[k]`` is the force **on i from j**; the branch vector is
    ``l = X_i - X_j`` (``pair_branch`` overrides it, e.g. minimum-image
    branches of periodic pairs).  Wall contact ``k`` presses particle
    ``wall_particle[k]`` with ``wall_force[k]`` (force on the particle) at
    ``wall_point[k]``.

    ``box`` (3, 2) holds the lower/upper bounds, ``periodic`` the periodic axes.
    ``lees_edwards = (flow_axis, gradient_axis, offset, velocity)`` makes the box a
    sheared (Lees–Edwards) one: the image one box up the periodic ``gradient_axis``
    sits at X + L_g e_g + offset e_f and moves with V + velocity e_f (e_f along the
    periodic ``flow_axis``; axes 0, 1, 2 = x, y, z).  For simple shear v_f = γ̇ x_g,
    velocity = γ̇ L_g and offset = γ L_g (LAMMPS' tilt factor); write velocity 0 for a
    sheared box at rest.  The offset is the accumulated one (not wrapped into the box):
    an image's displacement is U + n_g (offset − reference offset) e_f.
    """

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    masses: np.ndarray
    ids: Optional[np.ndarray] = None
    time: float = 0.0
    step: int = 0
    pair_i: Optional[np.ndarray] = None
    pair_j: Optional[np.ndarray] = None
    pair_force: Optional[np.ndarray] = None
    pair_point: Optional[np.ndarray] = None
    pair_branch: Optional[np.ndarray] = None
    wall_particle: Optional[np.ndarray] = None
    wall_id: Optional[np.ndarray] = None
    wall_force: Optional[np.ndarray] = None
    wall_point: Optional[np.ndarray] = None
    box: Optional[np.ndarray] = None          # (3, 2) lower/upper bounds
    periodic: tuple = (False, False, False)
    walls: Optional[dict] = None              # engine wall table row(s) for this step
    source: str = "<memory>"                  # file(s) the frame was read from
    meta: dict = field(default_factory=dict)
    lees_edwards: Optional[tuple] = None      # (flow_axis, gradient_axis, offset, velocity)

    def __post_init__(self):
        src = self.source
        self.positions = _arr("positions", self.positions, (3,), np.float64, src)
        n = self.positions.shape[0]
        self.velocities = _arr("velocities", self.velocities, (3,), np.float64, src, n)
        self.radii = _arr("radii", self.radii, (), np.float64, src, n)
        self.masses = _arr("masses", self.masses, (), np.float64, src, n)
        if n and (self.masses.min() <= 0 or self.radii.min() <= 0):
            raise FrameError(f"{src}: masses and radii must be positive")
        if self.ids is None:
            self.ids = np.arange(n, dtype=np.int64)
        else:
            self.ids = _index("ids", self.ids, np.iinfo(np.int64).max, src)
            if self.ids.shape[0] != n:
                raise FrameError(f"{src}: ids has {self.ids.shape[0]} rows, expected {n}")
            srt = np.sort(self.ids)
            if n and (srt[1:] == srt[:-1]).any():
                raise FrameError(f"{src}: particle ids are not unique")
        # pair contacts: all or nothing
        pair = (self.pair_i, self.pair_j, self.pair_force)
        if any(p is not None for p in pair) and not all(p is not None for p in pair):
            raise FrameError(f"{src}: pair contacts need pair_i, pair_j and pair_force together")
        if self.pair_i is None:
            self.pair_i = np.zeros(0, np.int64)
            self.pair_j = np.zeros(0, np.int64)
            self.pair_force = np.zeros((0, 3))
        self.pair_i = _index("pair_i", self.pair_i, n, src)
        m = self.pair_i.shape[0]
        self.pair_j = _index("pair_j", self.pair_j, n, src)
        if self.pair_j.shape[0] != m:
            raise FrameError(f"{src}: pair_j has {self.pair_j.shape[0]} rows, expected {m}")
        self.pair_force = _arr("pair_force", self.pair_force, (3,), np.float64, src, m)
        if self.pair_point is not None:
            self.pair_point = _arr("pair_point", self.pair_point, (3,), np.float64, src, m)
        if self.pair_branch is not None:
            self.pair_branch = _arr("pair_branch", self.pair_branch, (3,), np.float64, src, m)
        wall = (self.wall_particle, self.wall_force, self.wall_point)
        if any(w is not None for w in wall) and not all(w is not None for w in wall):
            raise FrameError(f"{src}: wall contacts need wall_particle, wall_force and wall_point together")
        if self.wall_particle is None:
            self.wall_particle = np.zeros(0, np.int64)
            self.wall_force = np.zeros((0, 3))
            self.wall_point = np.zeros((0, 3))
        self.wall_particle = _index("wall_particle", self.wall_particle, n, src)
        mw = self.wall_particle.shape[0]
        self.wall_force = _arr("wall_force", self.wall_force, (3,), np.float64, src, mw)
        self.wall_point = _arr("wall_point", self.wall_point, (3,), np.float64, src, mw)
        if self.wall_id is None:
            self.wall_id = np.zeros(mw, np.int64)
        self.wall_id = _integers("wall_id", self.wall_id, src, "wall ids")
        if self.wall_id.shape != (mw,):
            raise FrameError(f"{src}: wall_id has shape {self.wall_id.shape}, expected ({mw},)")
        self.periodic = tuple(bool(p) for p in self.periodic)
        if len(self.periodic) != 3:
            raise FrameError(f"{src}: periodic must hold 3 flags, got {len(self.periodic)}")
        if self.box is not None:
            box = _numeric("box", self.box, np.float64, src)
            if box.size != 6 or box.ndim not in (1, 2) or (box.ndim == 2 and box.shape != (3, 2)):
                raise FrameError(f"{src}: box has shape {box.shape}, expected (3, 2) "
                                 "(lower and upper bound per axis)")
            self.box = box.reshape(3, 2)
            if np.isnan(self.box).any():
                raise FrameError(f"{src}: box has a NaN bound")
            for a in range(3):
                if self.periodic[a] and not np.isfinite(self.box[a]).all():
                    raise FrameError(f"{src}: periodic axis {'xyz'[a]} has a non-finite box "
                                     f"bound {self.box[a].tolist()}")
        try:
            t = float(self.time)
        except (TypeError, ValueError):
            raise FrameError(f"{src}: time must be a number, got {self.time!r}") from None
        if not np.isfinite(t):
            raise FrameError(f"{src}: time must be finite, got {t!r}")
        self.time = t
        try:
            step = int(self.step)
            ok = step == self.step
        except (TypeError, ValueError, OverflowError):
            ok = False
        if not ok:
            raise FrameError(f"{src}: step must be an integer, got {self.step!r}")
        self.step = step
        if self.lees_edwards is not None:
            self.lees_edwards = _lees_edwards(self.lees_edwards, self.box, self.periodic, src)

    # ------------------------------------------------------------------
    @property
    def n_particles(self) -> int:
        return self.positions.shape[0]

    @property
    def n_contacts(self) -> int:
        return self.pair_i.shape[0]

    @property
    def n_wall_contacts(self) -> int:
        return self.wall_particle.shape[0]

    def branches(self) -> np.ndarray:
        """Branch vectors l = X_i - X_j of the pair contacts (minimum image where given)."""
        if self.pair_branch is not None:
            return self.pair_branch
        return self.positions[self.pair_i] - self.positions[self.pair_j]

    def contact_segments(self):
        """(p0, l, f): the segments the contact stress runs along and their forces: each pair
        from X_j to X_i (p0 = X_i − l, l the branch) with the force on i, then each wall
        contact from its contact point to the particle centre with the force on the particle."""
        X = self.positions
        lp = self.branches()
        p0 = X[self.pair_i] - lp
        fp = self.pair_force
        if self.n_wall_contacts:
            lw = X[self.wall_particle] - self.wall_point
            p0 = np.concatenate([p0, self.wall_point])
            lp = np.concatenate([lp, lw])
            fp = np.concatenate([fp, self.wall_force])
        return p0, lp, fp

    def mean_diameter(self) -> float:
        """Mass-weighted mean particle diameter d = Σ m 2r / Σ m."""
        return float(2.0 * np.sum(self.masses * self.radii) / np.sum(self.masses))

    def bounds(self) -> np.ndarray:
        """(3, 2) bounds of the particle spheres (centres ± radii)."""
        lo = (self.positions - self.radii[:, None]).min(axis=0)
        hi = (self.positions + self.radii[:, None]).max(axis=0)
        return np.stack([lo, hi], axis=1)

    def displacements(self, reference: "Frame") -> np.ndarray:
        """U = X(t) - X(ref), particles matched by id (every id must be in ``reference``)."""
        order = np.argsort(reference.ids)
        sorted_ids = reference.ids[order]
        k = np.searchsorted(sorted_ids, self.ids)
        k = np.clip(k, 0, max(sorted_ids.size - 1, 0))
        if sorted_ids.size == 0 or np.any(sorted_ids[k] != self.ids):
            missing = self.ids[(sorted_ids.size == 0) | (sorted_ids[k] != self.ids)][0]
            raise FrameError(f"{self.source}: particle id {missing} is not in the reference frame "
                             f"({reference.source})")
        u = self.positions - reference.positions[order[k]]
        # minimum image across periodic directions (in a Lees–Edwards box a particle that
        # crossed the gradient face was shifted by the current offset, so the current
        # lattice undoes it)
        if self.box is not None and any(self.periodic):
            u = self.minimum_image(u)
        return u

    # ------------------------------------------------------------------
    def lattice(self) -> np.ndarray:
        """(3, 3) lattice vectors of the periodic box as rows a_0, a_1, a_2 (zero rows on
        non-periodic axes): a_k = L_k e_k with L the box span, and in a Lees–Edwards box
        a_g = L_g e_g + offset e_f.  A periodic frame is its particles and contacts repeated
        at X + n·A for every integer n (n_k = 0 on non-periodic axes)."""
        A = np.zeros((3, 3))
        if not any(self.periodic):
            return A
        if self.box is None:
            axes = "".join("xyz"[a] for a in range(3) if self.periodic[a])
            raise FrameError(f"{self.source}: the frame is periodic in {axes} but has no box")
        span = self.box[:, 1] - self.box[:, 0]
        for a in range(3):
            if self.periodic[a]:
                if not (span[a] > 0 and np.isfinite(span[a])):
                    raise FrameError(f"{self.source}: periodic axis {'xyz'[a]} has box span "
                                     f"{span[a]!r}; it must be positive")
                A[a, a] = span[a]
        if self.lees_edwards is not None:
            f, g, offset, _ = self.lees_edwards
            A[g, f] = offset
        return A

    def axis_order(self) -> tuple:
        """Periodic axes in the order lattice reductions take them: a Lees–Edwards gradient
        axis first, since its lattice vector moves points along the flow axis too."""
        order = (0, 1, 2)
        if self.lees_edwards is not None:
            g = self.lees_edwards[1]
            order = (g,) + tuple(a for a in order if a != g)
        return tuple(a for a in order if self.periodic[a])

    def lattice_round(self, d):
        """(d − n·A, n): the integer n that brings each periodic component of the vectors
        d (m, 3) into [−L/2, L/2], axis by axis in :meth:`axis_order`."""
        d = np.array(d, dtype=np.float64).reshape(-1, 3)
        n = np.zeros(d.shape, np.int64)
        if not any(self.periodic):
            return d, n
        A = self.lattice()
        for a in self.axis_order():
            k = np.round(d[:, a] / A[a, a])
            d[:, a] -= A[a, a] * k
            if self.lees_edwards is not None and a == self.lees_edwards[1]:
                d[:, self.lees_edwards[0]] -= A[a, self.lees_edwards[0]] * k
            n[:, a] = k
        return d, n

    def minimum_image(self, d) -> np.ndarray:
        """The minimum image of the vectors d (m, 3) (see :meth:`lattice_round`): correct for
        vectors shorter than half the box along every periodic axis."""
        return self.lattice_round(d)[0]


def _lees_edwards(le, box, periodic, src):
    """Validated (flow_axis, gradient_axis, offset, velocity)."""
    try:
        items = tuple(le)
    except TypeError:
        items = None
    if items is None or len(items) != 4:
        raise FrameError(f"{src}: lees_edwards must be (flow_axis, gradient_axis, offset, "
                         f"velocity), got {le!r}")
    f, g, offset, vel = items
    for name, a in (("flow_axis", f), ("gradient_axis", g)):
        is_int = isinstance(a, (int, np.integer)) and not isinstance(a, (bool, np.bool_))
        if not is_int or not 0 <= a <= 2:
            raise FrameError(f"{src}: lees_edwards {name} must be 0, 1 or 2 (x, y, z), got {a!r}")
    if f == g:
        raise FrameError(f"{src}: lees_edwards flow and gradient axes are both {'xyz'[f]}")
    try:
        offset, vel = float(offset), float(vel)
    except (TypeError, ValueError):
        raise FrameError(f"{src}: lees_edwards offset and velocity must be numbers, "
                         f"got {items[2]!r}, {items[3]!r}") from None
    if not (np.isfinite(offset) and np.isfinite(vel)):
        raise FrameError(f"{src}: lees_edwards offset and velocity must be finite")
    if box is None:
        raise FrameError(f"{src}: lees_edwards needs a box")
    if not (periodic[f] and periodic[g]):
        raise FrameError(f"{src}: lees_edwards needs periodic flow and gradient axes "
                         f"({'xyz'[f]}, {'xyz'[g]}); periodic is {periodic}")
    return int(f), int(g), offset, vel
