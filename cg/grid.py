"""Voxel grids: field values live at voxel centres."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Grid:
    """A regular voxel grid.

    ``origin`` is the lower corner of the gridded box, ``spacing`` the voxel
    edge (scalar or per axis) and ``shape`` the number of voxels per axis.
    Voxel ``(i, j, k)`` has its centre at ``origin + (i + ½, j + ½, k + ½) · spacing``
    and that is where fields are evaluated.  A moving grid is simply a new
    ``Grid`` per frame (see :meth:`moved`).
    """

    origin: tuple
    spacing: tuple
    shape: tuple

    def __init__(self, origin, spacing, shape):
        origin = np.broadcast_to(np.asarray(origin, dtype=float), (3,))
        spacing = np.broadcast_to(np.asarray(spacing, dtype=float), (3,))
        shape = np.broadcast_to(np.asarray(shape, dtype=int), (3,))
        if not np.all(np.isfinite(origin)) or not np.all(spacing > 0) or not np.all(shape > 0):
            raise ValueError(f"invalid grid: origin {origin}, spacing {spacing}, shape {shape}")
        object.__setattr__(self, "origin", tuple(float(v) for v in origin))
        object.__setattr__(self, "spacing", tuple(float(v) for v in spacing))
        object.__setattr__(self, "shape", tuple(int(v) for v in shape))

    # ------------------------------------------------------------------
    @classmethod
    def slab(cls, center, spacing, n=50, thickness=3, plane="xz"):
        """The thesis's slab grid: ``n × thickness × n`` voxels (for ``plane='xz'``)
        centred at ``center``; the thin axis is the one not named in ``plane``."""
        axes = {"xz": 1, "xy": 2, "yz": 0}
        if plane not in axes:
            raise ValueError(f"plane must be one of {sorted(axes)}, got {plane!r}")
        shape = [n, n, n]
        shape[axes[plane]] = thickness
        spacing = np.broadcast_to(np.asarray(spacing, float), (3,))
        origin = np.asarray(center, float) - 0.5 * np.asarray(shape) * spacing
        return cls(origin, spacing, shape)

    @classmethod
    def box(cls, bounds, spacing, pad=0.0):
        """A full 3-D grid covering ``bounds`` ((3, 2) lower/upper) plus ``pad`` on every side,
        with voxels of edge ``spacing`` (the box is grown to a whole number of voxels, centred)."""
        b = np.asarray(bounds, float).reshape(3, 2)
        spacing = np.broadcast_to(np.asarray(spacing, float), (3,))
        lo, hi = b[:, 0] - pad, b[:, 1] + pad
        shape = np.maximum(1, np.ceil((hi - lo) / spacing - 1e-9)).astype(int)
        centre = 0.5 * (lo + hi)
        return cls(centre - 0.5 * shape * spacing, spacing, shape)

    @classmethod
    def averaged(cls, bounds, spacing, coordinates="xyz", pad=0.0):
        """A grid for averaged coordinates (``coarse_grain(coordinates=...)``): as :meth:`box`
        along the kept axes (``coordinates``, e.g. ``"z"`` or ``"xz"``), and one cell spanning
        ``bounds`` exactly along each averaged axis (the extent the fields are averaged over)."""
        from .fields import parse_coordinates

        kept, averaged = parse_coordinates(coordinates)
        b = np.asarray(bounds, float).reshape(3, 2)
        if not np.all(np.isfinite(b)) or not np.all(b[:, 1] > b[:, 0]):
            raise ValueError(f"averaged grid: bounds must be finite with lower < upper, got {b.tolist()}")
        g = cls.box(b, spacing, pad=pad)
        origin, sp, shape = list(g.origin), list(g.spacing), list(g.shape)
        for a in averaged:
            origin[a], sp[a], shape[a] = b[a, 0], b[a, 1] - b[a, 0], 1
        return cls(origin, sp, shape)

    def moved(self, origin=None, center=None):
        """The same grid with a new origin (or re-centred), e.g. following a wheel."""
        if center is not None:
            origin = np.asarray(center, float) - 0.5 * np.asarray(self.shape) * np.asarray(self.spacing)
        return Grid(origin, self.spacing, self.shape)

    # ------------------------------------------------------------------
    @property
    def n_voxels(self) -> int:
        return int(np.prod(self.shape))

    @property
    def voxel_volume(self) -> float:
        return float(np.prod(self.spacing))

    @property
    def center(self) -> np.ndarray:
        return np.asarray(self.origin) + 0.5 * np.asarray(self.shape) * np.asarray(self.spacing)

    @property
    def bounds(self) -> np.ndarray:
        o = np.asarray(self.origin)
        return np.stack([o, o + np.asarray(self.shape) * np.asarray(self.spacing)], axis=1)

    def axis(self, a: int) -> np.ndarray:
        """Voxel-centre coordinates along axis ``a``."""
        return self.origin[a] + (np.arange(self.shape[a]) + 0.5) * self.spacing[a]

    def points(self) -> np.ndarray:
        """All voxel centres, shape ``(*shape, 3)`` (index order i, j, k = x, y, z)."""
        return np.stack(np.meshgrid(self.axis(0), self.axis(1), self.axis(2), indexing="ij"), axis=-1)

    def as_dict(self) -> dict:
        return {"origin": list(self.origin), "spacing": list(self.spacing), "shape": list(self.shape)}
