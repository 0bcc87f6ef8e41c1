"""Block decomposition of one big frame: the grid is cut into blocks, each block gets the
particles and contacts within the kernel cutoff of it (a halo), and the block results are
stitched.  Every field is a pointwise function of sums over contributors within the cutoff,
so the stitched result equals the single-grid one to round-off (only summation order differs).
A periodic frame is unfolded once into its images that reach the whole grid
(:func:`cg.periodic.unfold`), and the blocks are cut from that non-periodic frame.
"""
from __future__ import annotations

import itertools

import numpy as np

from .fields import FieldSet, coarse_grain
from .frame import Frame
from .grid import Grid
from .periodic import describe, unfold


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


def subframe(frame: Frame, bounds, halo: float, candidates=None, branches=None):
    """The part of ``frame`` that can contribute inside ``bounds`` (3, 2) widened by ``halo``:
    particles within it, pair and wall contacts whose segment box meets it (with their end
    particles, and their branches kept explicitly so periodic images survive).  Returns the
    sub-frame and the indices in ``frame`` of its particles.

    ``candidates`` = (particle, pair, wall) index arrays that hold every contributor (from a
    :class:`_Bins` look-up); None scans the whole frame.  ``branches``: ``frame.branches()``
    if already computed."""
    lo = np.asarray(bounds)[:, 0] - halo
    hi = np.asarray(bounds)[:, 1] + halo
    X = frame.positions
    if any(frame.periodic):
        raise ValueError(f"{frame.source}: subframe takes non-periodic frames; unfold a periodic "
                         "one first (cg.periodic.unfold)")
    if candidates is None:
        cp = np.arange(frame.n_particles)
        cc = np.arange(frame.n_contacts)
        cw = np.arange(frame.n_wall_contacts)
    else:
        cp, cc, cw = candidates
    Xc = X[cp]
    near_c = np.all((Xc >= lo) & (Xc <= hi), axis=1)
    if branches is None:
        branches = frame.branches() if frame.n_contacts else np.zeros((0, 3))
    br = branches[cc]
    pa = X[frame.pair_i[cc]]
    pb = pa - br
    cmin, cmax = np.minimum(pa, pb), np.maximum(pa, pb)
    ok = np.all((cmax >= lo) & (cmin <= hi), axis=1)
    csel, br = cc[ok], br[ok]
    wa = X[frame.wall_particle[cw]]
    wp = frame.wall_point[cw]
    wmin, wmax = np.minimum(wa, wp), np.maximum(wa, wp)
    wsel = cw[np.all((wmax >= lo) & (wmin <= hi), axis=1)]
    keep = np.zeros(frame.n_particles, bool)
    keep[cp[near_c]] = True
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
        pair_force=frame.pair_force[csel], pair_branch=br,
        pair_point=None if frame.pair_point is None else frame.pair_point[csel],
        wall_particle=new[frame.wall_particle[wsel]], wall_id=frame.wall_id[wsel],
        wall_force=frame.wall_force[wsel], wall_point=frame.wall_point[wsel],
        box=frame.box, periodic=frame.periodic, source=frame.source, meta=frame.meta,
    ), idx


class _Bins:
    """Particles, pair contacts and wall contacts binned once into cells of the halo's size
    (contacts by their segment midpoint, the halo widened by half the longest segment), so that
    a block's contributors are looked up among the cells that meet its halo box: the work over
    all blocks is O(N) times the halo's volume factor, instead of O(N × blocks)."""

    def __init__(self, frame: Frame, grid: Grid, halo: float):
        X = frame.positions
        self.branches = frame.branches() if frame.n_contacts else np.zeros((0, 3))
        mid_c = X[frame.pair_i] - 0.5 * self.branches
        wa = X[frame.wall_particle]
        mid_w = 0.5 * (wa + frame.wall_point)
        ext = max(float(np.abs(self.branches).max(initial=0.0)),
                  float(np.abs(wa - frame.wall_point).max(initial=0.0)))
        self.reach = float(halo) + 0.5 * ext + 1e-9 * max(float(halo), 1.0)
        self.origin = np.asarray(grid.origin, float)
        span = np.asarray(grid.shape) * np.asarray(grid.spacing, float)
        self.size = np.maximum(self.reach, np.asarray(grid.spacing, float))
        self.nc = np.maximum(np.ceil(span / self.size).astype(np.int64), 1) + 2   # + ring
        self.sets = [self._bin(P) for P in (X, mid_c, mid_w)]

    def _cells(self, P):
        c = np.floor((P - self.origin) / self.size).astype(np.int64) + 1
        return np.clip(c, 0, self.nc - 1)        # far outside: into the ring of cells

    def _bin(self, P):
        c = self._cells(P)
        key = (c[:, 0] * self.nc[1] + c[:, 1]) * self.nc[2] + c[:, 2]
        order = np.argsort(key, kind="stable")
        start = np.searchsorted(key[order], np.arange(int(np.prod(self.nc)) + 1))
        return order, start

    def lookup(self, bounds):
        """Candidate (particle, pair, wall) indices for a block with ``bounds`` (3, 2)."""
        b = np.asarray(bounds, float)
        lo = self._cells(b[:, 0][None] - self.reach)[0]
        hi = self._cells(b[:, 1][None] + self.reach)[0]
        out = []
        for order, start in self.sets:
            parts = []
            for i in range(lo[0], hi[0] + 1):
                for j in range(lo[1], hi[1] + 1):
                    c0 = (i * self.nc[1] + j) * self.nc[2]
                    parts.append(order[start[c0 + lo[2]]:start[c0 + hi[2] + 1]])
            out.append(np.concatenate(parts) if parts else np.zeros(0, np.int64))
        return tuple(out)


def _block_task(sub, grid, kernel, reference, fields, rho_floor_mass, options=None):
    return coarse_grain(sub, grid, kernel, reference=reference, fields=fields,
                        _mass_max=rho_floor_mass, **(options or {}))


def coarse_grain_blocks(frame: Frame, grid: Grid, kernel, reference=None, fields=None,
                        block=64, client=None, domain=None, boundary="none",
                        stderr=False) -> FieldSet:
    """:func:`cg.fields.coarse_grain` computed block by block (memory bounded by the block),
    or on a Dask ``client`` (each block's sub-frame travels to a worker).  ``domain``,
    ``boundary`` and ``stderr`` as in coarse_grain (the domain is resolved on the whole frame,
    so ``"walls"`` reads ``frame.walls`` once); every correction is pointwise in the block's
    sums, so the stitched result equals the single-grid one to round-off."""
    from .domain import Domain
    from .fields import default_kernel
    from .kernel import Kernel, Gaussian

    if kernel is None:
        kernel = default_kernel(frame)
    elif not isinstance(kernel, Kernel):
        kernel = Gaussian(float(kernel))
    mmax = float(frame.masses.max(initial=0.0))
    dom = Domain.resolve(domain, frame)
    options = {}
    if dom is not None or boundary not in (None, "none") or stderr:
        options = dict(domain=dom, boundary=boundary, stderr=stderr)
    whole, extra = frame, {}
    if any(frame.periodic):
        frame, reference = unfold(frame, grid.bounds, kernel.cutoff, reference)
        extra = describe(whole, frame)
    bins = _Bins(frame, grid, kernel.cutoff)
    # the reference positions of every particle, matched by id once (not once per block)
    X0 = None if reference is None else frame.positions - frame.displacements(reference)
    blocks = split_grid(grid, block)
    bsize = np.broadcast_to(np.asarray(block, int), (3,))

    def piece(sl, sub_grid):
        sub, idx = subframe(frame, sub_grid.bounds, kernel.cutoff, bins.lookup(sub_grid.bounds),
                            bins.branches)
        ref = None
        if X0 is not None:
            ref = Frame(positions=X0[idx], velocities=np.zeros((idx.size, 3)), radii=sub.radii,
                        masses=sub.masses, ids=sub.ids, box=frame.box, periodic=frame.periodic,
                        time=reference.time, step=reference.step, source=reference.source)
        return sub, ref

    out, meta, agg = {}, None, {}

    def stitch(sl, res):
        nonlocal meta
        for name, arr in res.items():
            if name not in out:
                out[name] = np.empty(grid.shape + arr.shape[3:], arr.dtype)
            out[name][sl] = arr
        meta = res.meta
        if meta.get("kernel_mass_min") is not None:
            agg["kernel_mass_min"] = min(agg.get("kernel_mass_min", np.inf), meta["kernel_mass_min"])
        if "linear_fit_refused_voxels" in meta:
            agg["linear_fit_refused_voxels"] = (agg.get("linear_fit_refused_voxels", 0)
                                                + meta["linear_fit_refused_voxels"])

    if client is None:
        for sl, g in blocks:          # one block in memory at a time
            sub, ref = piece(sl, g)
            stitch(sl, _block_task(sub, g, kernel, ref, fields, mmax, options))
    else:
        futs = []
        for sl, g in blocks:
            sub, ref = piece(sl, g)
            futs.append(client.submit(_block_task, sub, g, kernel, ref, fields, mmax, options,
                                      pure=False))
        for (sl, _), res in zip(blocks, client.gather(futs)):
            stitch(sl, res)
    if "domain_voxels_inside" in meta:
        meta["domain_voxels_inside"] = int(out["mask"].sum())
        meta["n_particles_outside_domain"] = int((~dom.contains(whole.positions)).sum())
    meta = dict(meta, **agg)         # over all blocks, not the last one's
    meta = dict(meta, grid=grid.as_dict(), n_particles=whole.n_particles,
                n_contacts=whole.n_contacts, n_wall_contacts=whole.n_wall_contacts,
                blocks=len(blocks), block=list(bsize), **extra)
    return FieldSet(grid, meta, out)

