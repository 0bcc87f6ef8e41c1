r"""Periodic frames: the images of particles and contact segments that can reach a grid.

A periodic frame stands for its particles and contacts repeated at X + n·A for every
integer n (n_k = 0 on non-periodic axes), A the lattice of :meth:`cg.Frame.lattice`:
a_k = L_k e_k, and in a Lees–Edwards box (flow axis f, gradient axis g, offset δ,
velocity Δv) a_g = L_g e_g + δ e_f.  Image n of particle a has

* position X_a + n·A, velocity V_a + n_g Δv e_f, the same mass and radius;
* displacement U_a + n_g (δ − δ_ref) e_f, with U_a = X_a − X_a(ref) reduced to its minimum
  image and δ_ref the reference frame's offset (0 if its box is not sheared): the image
  cell has moved by that much along f since the reference.

A pair contact is the segment X_i − l → X_i, l the minimum image of X_i − X_j (or
``pair_branch`` as given), so a pair across a face is integrated along the short branch.
A wall contact is the segment c → X_p with X_p − c reduced to its minimum image.  Their
images are shifted by n·A and carry the same force.

:func:`unfold` writes every image that can reach a region (the grid's bounds widened by the
kernel cutoff) as a non-periodic frame, so the compiled loops see the images as real
particles and segments: each voxel centre gets every image within its cutoff, however far
the grid extends beyond the box.
"""
from __future__ import annotations

import numpy as np

from .frame import Frame, FrameError

# more image rows than this (~3.6 GB of bookkeeping) means a box far smaller than the grid:
# refuse rather than swap
MAX_IMAGES = 50_000_000


def image_shifts(lo, hi, region, frame: Frame):
    """Images of the axis-aligned boxes [lo_k, hi_k] ((m, 3) each) that overlap ``region``
    (3, 2): the parent index k (r,) and the lattice shift n (r, 3) of each, in parent order.

    Along periodic axis a, the shifts n_a with [lo + n_a L_a, hi + n_a L_a] meeting
    [r_lo, r_hi] are ceil((r_lo − hi)/L_a) ≤ n_a ≤ floor((r_hi − lo)/L_a).  The axes go in
    :meth:`cg.Frame.axis_order`, since a gradient-axis shift also moves the box along the
    flow axis by n_g δ."""
    region = np.asarray(region, np.float64)
    A = frame.lattice()
    lo = np.array(lo, np.float64).reshape(-1, 3)
    hi = np.array(hi, np.float64).reshape(-1, 3)
    parent = np.arange(lo.shape[0])
    n = np.zeros((lo.shape[0], 3), np.int64)
    for a in frame.axis_order():
        L = A[a, a]
        k0 = np.ceil((region[a, 0] - hi[:, a]) / L).astype(np.int64)
        k1 = np.floor((region[a, 1] - lo[:, a]) / L).astype(np.int64)
        cnt = np.maximum(k1 - k0 + 1, 0)
        total = int(cnt.sum())
        if total > MAX_IMAGES:
            raise FrameError(f"{frame.source}: {total} periodic images along {'xyz'[a]} reach the "
                             f"grid (box span {L:g}); use a grid closer to the box")
        rep = np.repeat(np.arange(parent.size), cnt)
        first = np.repeat(np.cumsum(cnt) - cnt, cnt)
        k = k0[rep] + (np.arange(total) - first)
        parent, n, lo, hi = parent[rep], n[rep], lo[rep], hi[rep]
        n[:, a] = k
        shift = k[:, None] * A[a]
        lo += shift
        hi += shift
    keep = np.all((hi >= region[:, 0]) & (lo <= region[:, 1]), axis=1)
    return parent[keep], n[keep]


def _unique_rows(keys):
    """Unique rows of the int64 array keys (r, 4) in lexicographic order, and the inverse."""
    if keys.shape[0] == 0:
        return keys, np.zeros(0, np.int64)
    lo = keys.min(axis=0)
    size = keys.max(axis=0) - lo + 1
    if float(np.prod(size.astype(float))) < 2.0 ** 62:
        k = keys - lo
        code = ((k[:, 0] * size[1] + k[:, 1]) * size[2] + k[:, 2]) * size[3] + k[:, 3]
        _, first, inv = np.unique(code, return_index=True, return_inverse=True)
        return keys[first], inv.ravel()
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    return uniq, inv.ravel()


def _displacement_shift(frame: Frame, reference: Frame):
    """(flow axis, gradient axis, δ − δ_ref) for the image displacements, or None."""
    les = [le for le in (frame.lees_edwards, reference.lees_edwards) if le is not None]
    if not les:
        return None
    if len(les) == 2 and les[0][:2] != les[1][:2]:
        raise FrameError(f"{frame.source}: Lees–Edwards axes {les[0][:2]} differ from those of "
                         f"the reference frame {les[1][:2]} ({reference.source})")
    f, g = les[0][:2]
    d = (frame.lees_edwards[2] if frame.lees_edwards else 0.0) - \
        (reference.lees_edwards[2] if reference.lees_edwards else 0.0)
    return f, g, d


def unfold(frame: Frame, bounds, halo: float, reference: Frame | None = None):
    """``frame`` as a non-periodic frame of its images within ``halo`` of ``bounds`` (3, 2),
    and the matching reference frame (None without ``reference``).

    Its particles are the particle images that reach the region and the end particles of the
    contact images that do (an end outside the region adds nothing within ``halo`` of
    ``bounds``).  Contacts carry their branches explicitly.  Particle ids are 0 … n−1 in
    both frames, and the reference positions are X − U with U the image displacements."""
    b = np.asarray(bounds, np.float64).reshape(3, 2)
    region = np.stack([b[:, 0] - halo, b[:, 1] + halo], axis=1)
    A = frame.lattice()
    X = frame.positions
    pi, pj, wp = frame.pair_i, frame.pair_j, frame.wall_particle
    Xi = X[pi]
    li = frame.minimum_image(Xi - X[pj]) if frame.pair_branch is None else frame.pair_branch
    # X_i − l = X_j + m·A: the j end of contact image n is image n + m of j
    _, m = frame.lattice_round(Xi - li - X[pj])
    Xp = X[wp]
    lw = frame.minimum_image(Xp - frame.wall_point)
    ppar, pn = image_shifts(X, X, region, frame)
    cpar, cn = image_shifts(np.minimum(Xi - li, Xi), np.maximum(Xi - li, Xi), region, frame)
    wpar, wn = image_shifts(np.minimum(Xp - lw, Xp), np.maximum(Xp - lw, Xp), region, frame)
    keys = np.concatenate([
        np.column_stack([ppar, pn]),
        np.column_stack([pi[cpar], cn]),
        np.column_stack([pj[cpar], cn + m[cpar]]),
        np.column_stack([wp[wpar], wn]),
    ]).astype(np.int64)
    uniq, inv = _unique_rows(keys)
    par, nn = uniq[:, 0], uniq[:, 1:]
    cuts = np.cumsum([ppar.size, cpar.size, cpar.size])
    new_i, new_j, new_w = inv[cuts[0]:cuts[1]], inv[cuts[1]:cuts[2]], inv[cuts[2]:]
    Xu = X[par] + nn.astype(np.float64) @ A
    Vu = frame.velocities[par].copy()
    if frame.lees_edwards is not None:
        f, g, _, dv = frame.lees_edwards
        Vu[:, f] += nn[:, g] * dv
    pair_point = None
    if frame.pair_point is not None:
        pair_point = Xu[new_i] - frame.minimum_image(Xi - frame.pair_point)[cpar]
    ids = np.arange(par.size)
    out = Frame(
        positions=Xu, velocities=Vu, radii=frame.radii[par], masses=frame.masses[par], ids=ids,
        time=frame.time, step=frame.step, pair_i=new_i, pair_j=new_j,
        pair_force=frame.pair_force[cpar], pair_point=pair_point, pair_branch=li[cpar],
        wall_particle=new_w, wall_id=frame.wall_id[wpar], wall_force=frame.wall_force[wpar],
        wall_point=Xu[new_w] - lw[wpar], box=frame.box, walls=frame.walls,
        source=frame.source, meta=frame.meta,
    )
    if reference is None:
        return out, None
    U = frame.displacements(reference)[par]
    shift = _displacement_shift(frame, reference)
    if shift is not None:
        f, g, d = shift
        U[:, f] += nn[:, g] * d
    ref = Frame(positions=Xu - U, velocities=np.zeros_like(Xu), radii=out.radii, masses=out.masses,
                ids=ids, time=reference.time, step=reference.step, box=reference.box,
                source=reference.source)
    return out, ref


def describe(frame: Frame, unfolded: Frame) -> dict:
    """Metadata of a periodic frame's coarse graining: its periodic axes, Lees–Edwards box
    and how many images reached the grid."""
    return {
        "periodic": list(frame.periodic),
        "box": frame.box.tolist(),
        "lees_edwards": None if frame.lees_edwards is None else list(frame.lees_edwards),
        "periodic_images": {"particles": unfolded.n_particles, "contacts": unfolded.n_contacts,
                            "wall_contacts": unfolded.n_wall_contacts},
    }
