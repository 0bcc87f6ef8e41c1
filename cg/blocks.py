"""Block decomposition of one big frame: the grid is cut into blocks, each block gets the
particles and contacts within the kernel cutoff of it (a halo), and the block results are
stitched.  Every field is a pointwise function of sums over contributors within the cutoff,
so the stitched result equals the single-grid one to round-off (only summation order differs).
"""
from __future__ import annotations

import itertools

import numpy as np

from .fields import FieldSet, coarse_grain
from .frame import Frame
from .grid import Grid


def split_grid(grid: Grid, block) -> list:
    """[(index slices, sub-grid)] covering ``grid`` with blocks of at most ``block`` voxels per axis."""
    block = np.broadcast_to(np.asarray(block, int), (3,))
    if np.any(block < 1):
        raise ValueError(f"block shape must be positive, got {block}")
    starts = [range(0, n, b) for n, b in zip(grid.shape, block)]
    out = []
    for s in itertools.product(*starts):
        stop = [min(a + b, n) for a, b, n in zip(s, block, grid.shape)]
        sl = tuple(slice(a, e) for a, e in zip(s, stop))
        origin = np.asarray(grid.origin) + np.asarray(s) * np.asarray(grid.spacing)
        out.append((sl, Grid(origin, grid.spacing, [e - a for a, e in zip(s, stop)])))
    return out


def subframe(frame: Frame, bounds, halo: float) -> Frame:
    """The part of ``frame`` that can contribute inside ``bounds`` (3, 2) widened by ``halo``:
    particles within it, pair and wall contacts whose segment box meets it (with their end
    particles, and their branches kept explicitly so periodic images survive)."""
    lo = np.asarray(bounds)[:, 0] - halo
    hi = np.asarray(bounds)[:, 1] + halo
    X = frame.positions
    near = np.all((X >= lo) & (X <= hi), axis=1)
    br = frame.branches()
    pa = X[frame.pair_i]
    pb = pa - br
    cmin, cmax = np.minimum(pa, pb), np.maximum(pa, pb)
    csel = np.all((cmax >= lo) & (cmin <= hi), axis=1)
    wa = X[frame.wall_particle]
    wmin, wmax = np.minimum(wa, frame.wall_point), np.maximum(wa, frame.wall_point)
    wsel = np.all((wmax >= lo) & (wmin <= hi), axis=1)
    keep = near.copy()
    keep[frame.pair_i[csel]] = True
    keep[frame.pair_j[csel]] = True
    keep[frame.wall_particle[wsel]] = True
    # particles kept only as contact ends but outside the halo add nothing to point sums
    new = -np.ones(frame.n_particles, np.int64)
    idx = np.flatnonzero(keep)
    new[idx] = np.arange(idx.size)
    return Frame(
        positions=X[idx], velocities=frame.velocities[idx], radii=frame.radii[idx],
        masses=frame.masses[idx], ids=frame.ids[idx], time=frame.time, step=frame.step,
        pair_i=new[frame.pair_i[csel]], pair_j=new[frame.pair_j[csel]],
        pair_force=frame.pair_force[csel], pair_branch=br[csel],
        pair_point=None if frame.pair_point is None else frame.pair_point[csel],
        wall_particle=new[frame.wall_particle[wsel]], wall_id=frame.wall_id[wsel],
        wall_force=frame.wall_force[wsel], wall_point=frame.wall_point[wsel],
        box=frame.box, periodic=frame.periodic, source=frame.source, meta=frame.meta,
    ), near


def _block_task(sub, grid, kernel, reference, fields, rho_floor_mass):
    return coarse_grain(sub, grid, kernel, reference=reference, fields=fields,
                        _mass_max=rho_floor_mass)


def coarse_grain_blocks(frame: Frame, grid: Grid, kernel, reference=None, fields=None,
                        block=64, client=None) -> FieldSet:
    """:func:`cg.fields.coarse_grain` computed block by block (memory bounded by the block),
    or on a Dask ``client`` (each block's sub-frame travels to a worker)."""
    from .fields import default_kernel
    from .kernel import Kernel, Gaussian

    if kernel is None:
        kernel = default_kernel(frame)
    elif not isinstance(kernel, Kernel):
        kernel = Gaussian(float(kernel))
    mmax = float(frame.masses.max(initial=0.0))
    pieces = []
    for sl, sub_grid in split_grid(grid, block):
        sub, _ = subframe(frame, sub_grid.bounds, kernel.cutoff)
        pieces.append((sl, sub_grid, sub))
    if client is None:
        results = [_block_task(sub, g, kernel, reference, fields, mmax) for _, g, sub in pieces]
    else:
        futs = [client.submit(_block_task, sub, g, kernel, reference, fields, mmax, pure=False)
                for _, g, sub in pieces]
        results = client.gather(futs)
    out, meta = {}, None
    for (sl, _, _), res in zip(pieces, results):
        for name, arr in res.items():
            if name not in out:
                out[name] = np.empty(grid.shape + arr.shape[3:], arr.dtype)
            out[name][sl] = arr
        meta = res.meta
    meta = dict(meta, grid=grid.as_dict(), n_particles=frame.n_particles,
                n_contacts=frame.n_contacts, n_wall_contacts=frame.n_wall_contacts,
                blocks=len(pieces), block=list(np.broadcast_to(np.asarray(block, int), (3,))))
    return FieldSet(grid, meta, out)
