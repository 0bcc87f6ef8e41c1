"""Error statistics of the thesis (§2.5, §4.1.1): window selection, the central averaging region
("black square" of Fig. 24), mean |relative error| ± standard deviation, profile errors and the
distance from the walls within which a profile's error exceeds a threshold (5 %).

Relative error (Eq. 10b): ε_rel = (x_CG − x_ref) / x_ref.  The thesis quotes
"mean of |ε_rel| ± standard deviation"; here the standard deviation is that of |ε_rel|
(sample standard deviation, N − 1, §2.5), and the signed mean (bias) is kept as well.
For profiles that cross zero (u_x, v_x) the thesis divides by max |x_ana| over the interval
(footnote to §4.1.1); that is ``norm="max"``.
"""
from __future__ import annotations

import numpy as np


def central_mask(x, z, center, lengths, frac=0.5):
    """Boolean (nx, nz) mask of the voxel centres (x, z axes) inside the central region: the
    middle ``frac`` of the box along x and along z (|x − c_x| ≤ frac L_x / 2, same for z)."""
    cx, cz = float(center[0]), float(center[-1])
    Lx, Lz = float(lengths[0]), float(lengths[-1])
    mx = np.abs(np.asarray(x) - cx) <= 0.5 * frac * Lx
    mz = np.abs(np.asarray(z) - cz) <= 0.5 * frac * Lz
    return mx[:, None] & mz[None, :]


def region_mean(a, mask):
    """nanmean of ``a`` ((nx, nz, ...)) over the voxels where ``mask`` ((nx, nz)) is True."""
    a = np.asarray(a, float)
    sel = a[mask]
    if sel.size == 0:
        return np.full(a.shape[2:], np.nan)
    with np.errstate(invalid="ignore"):
        return np.nanmean(sel, axis=0) if np.isfinite(sel).any() else np.full(a.shape[2:], np.nan)


def window(t, t_from=None, t_to=None, include_to=True):
    """Boolean mask of times t_from < t (≤ or <) t_to (None: open)."""
    t = np.asarray(t, float)
    m = np.ones(t.shape, bool)
    eps = 1e-9
    if t_from is not None:
        m &= t > t_from + eps
    if t_to is not None:
        m &= (t <= t_to + eps) if include_to else (t < t_to - eps)
    return m


def rel_error(cg, ref, norm=None):
    """(cg − ref)/ref, or (cg − ref)/norm when a normalisation is given."""
    cg = np.asarray(cg, float)
    ref = np.asarray(ref, float)
    den = ref if norm is None else norm
    with np.errstate(divide="ignore", invalid="ignore"):
        return (cg - ref) / den


def stats(err):
    """Mean |err| ± std(|err|) (N − 1), signed mean, N, ignoring NaN."""
    e = np.asarray(err, float)
    e = e[np.isfinite(e)]
    n = int(e.size)
    if n == 0:
        return {"mean_abs": None, "std_abs": None, "bias": None, "max_abs": None, "n": 0}
    a = np.abs(e)
    return {"mean_abs": float(a.mean()), "std_abs": float(a.std(ddof=1)) if n > 1 else 0.0,
            "bias": float(e.mean()), "max_abs": float(a.max()), "n": n}


def series_error(t, cg, ref, t_from=None, t_to=None, include_to=True):
    """Relative-error statistics of a CG time series against its reference over a window."""
    m = window(t, t_from, t_to, include_to)
    e = rel_error(np.asarray(cg)[m], np.asarray(ref)[m])
    out = stats(e)
    tt = np.asarray(t, float)[m]
    out.update(t_from=None if t_from is None else float(t_from),
               t_to=None if t_to is None else float(t_to),
               t_first=float(tt[0]) if tt.size else None, t_last=float(tt[-1]) if tt.size else None)
    return out


def boundary_distance(x, err, lo, hi, threshold=0.05):
    """Distance from the walls within which a profile's |error| exceeds ``threshold``.

    Starting from the voxel nearest the box centre, walk outwards towards each wall and stop at
    the first voxel (inside the box lo < x < hi) whose |err| > threshold (or is NaN); the
    distance of that voxel centre from the wall is the boundary-affected distance on that side.
    0 means every voxel up to the wall is within the threshold; the whole half-length means
    even the centre fails.  Returns (d_lo, d_hi)."""
    x = np.asarray(x, float)
    e = np.abs(np.asarray(err, float))
    inside = np.nonzero((x > lo) & (x < hi))[0]
    if inside.size == 0:
        return float("nan"), float("nan")
    c = 0.5 * (lo + hi)
    k0 = inside[np.argmin(np.abs(x[inside] - c))]
    out = []
    for step, wall in ((-1, lo), (+1, hi)):
        d = 0.0
        k = k0
        while inside[0] <= k <= inside[-1]:
            if not np.isfinite(e[k]) or e[k] > threshold:
                d = abs(x[k] - wall)
                break
            k += step
        out.append(float(d))
    return out[0], out[1]


def profile_error(x, cg, ana, lo, hi, margin, norm="max", threshold=0.05):
    """Errors of a profile cg(x) against ana(x) for a box [lo, hi].

    The statistics use the interval lo + margin ≤ x ≤ hi − margin (the thesis' "between the
    blue circle and square"); ``norm="max"`` divides by max |ana| over that interval,
    ``"local"`` by ana(x).  The boundary distance (:func:`boundary_distance`) uses the same
    normalisation over the whole box."""
    x = np.asarray(x, float)
    cg = np.asarray(cg, float)
    ana = np.asarray(ana, float)
    m = (x >= lo + margin) & (x <= hi - margin)
    if norm == "max":
        den = np.nanmax(np.abs(ana[m])) if m.any() else np.nan
        err = rel_error(cg, ana, den)
    elif norm == "local":
        err = rel_error(cg, ana)
    else:
        raise ValueError(f"norm must be 'max' or 'local', not {norm!r}")
    out = stats(err[m])
    d_lo, d_hi = boundary_distance(x, err, lo, hi, threshold)
    out.update(interval=[float(lo + margin), float(hi - margin)], norm=norm,
               boundary_distance_lo=d_lo, boundary_distance_hi=d_hi,
               boundary_distance=float(np.nanmax([d_lo, d_hi])), threshold=threshold)
    return out, err
