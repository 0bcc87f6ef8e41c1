"""What the plain slab series cannot say: profiles corrected near the walls and in averaged
coordinates (each with its standard error), and the strains in the Lagrangian description.

* :func:`profile_variants`: a profile (e.g. u_x(x) of the iso test) of one frame three ways,
  ``plain`` (the thesis': the slab grid, band-averaged), ``corrected`` (the same slab with the
  domain from the wall log and ``boundary='linear'``) and ``averaged`` (MercuryCG's averaged
  coordinates: the kernel integrated across the whole sample between the walls, domain and
  ``boundary='linear'``, the fit of :mod:`cg.averaged`).  The two corrected ones carry
  ``stderr``.
* :func:`lagrangian_series`: the central-region mean of F = ∂x/∂X and ε = sym(∂u/∂X) of every
  frame, kernels at the reference positions, so that ΔV/V0 = det F − 1 and (L − L0)/L0 = ε_ii
  are compared like with like.

Both read the frames' particles again (contacts are not needed) and are computed at analysis
time; nothing is written besides the metrics and figures.
"""
from __future__ import annotations

import logging

import numpy as np

from cg.fields import coarse_grain
from cg.grid import Grid

from . import metrics as M

log = logging.getLogger("pipelines")

VARIANTS = ("plain", "corrected", "averaged")
#: how many standard errors a "within the noise" error may reach
NOISE_SIGMAS = 2.0


def _band(sl, along, c, L, frac, x, z):
    from .analysis import band_profile

    return band_profile(sl, along, c, L, frac=frac, x=x, z=z)


def wall_bounds(frame):
    """(3, 2) planes of the frame's six walls (its wall-log row)."""
    w = frame.walls
    return np.array([[w[f"{a}lo_{a}"], w[f"{a}hi_{a}"]] for a in "xyz"], float)


def profile_variants(frame, reference, kernel, grid, field, comp, along, c, L, frac):
    """{variant: {"coord", "cg", "stderr"}} of component ``comp`` of ``field`` (a vector field)
    along axis ``along`` (0 or 2) of the slab ``grid``; the slab ones are averaged over the
    central band (``c``, ``L``: the box centre and lengths, ``frac``: the band's fraction).

    The slab's ``stderr`` is the band mean of the voxels' standard errors (what one voxel's
    noise is; the band mean is less noisy by an unknown factor, the voxels being correlated
    over R); the averaged profile's is its own."""
    j = grid.shape[1] // 2
    x, z = grid.axis(0), grid.axis(2)
    out = {}
    f = coarse_grain(frame, grid, kernel, reference=reference, fields=[field])
    out["plain"] = {"coord": grid.axis(along),
                    "cg": _band(f[field][:, j, :, comp], along, c, L, frac, x, z), "stderr": None}
    f = coarse_grain(frame, grid, kernel, reference=reference, fields=[field], domain="walls",
                     boundary="linear", stderr=True)
    out["corrected"] = {"coord": grid.axis(along),
                        "cg": _band(f[field][:, j, :, comp], along, c, L, frac, x, z),
                        "stderr": _band(f[field + "_stderr"][:, j, :, comp], along, c, L, frac, x, z)}
    coords = "xyz"[along]
    g = Grid.averaged(wall_bounds(frame), grid.spacing[along], coords)
    f = coarse_grain(frame, g, kernel, reference=reference, fields=[field], domain="walls",
                     boundary="linear", stderr=True, coordinates=coords)
    sq = [0, 0, 0]
    sq[along] = slice(None)
    out["averaged"] = {"coord": g.axis(along), "cg": f[field][tuple(sq) + (comp,)],
                       "stderr": f[field + "_stderr"][tuple(sq) + (comp,)]}
    return out


def variant_errors(variants, ana_fn, lo, hi, margin, norm, threshold, mean_radius, t):
    """profile_error of each variant against ``ana_fn(coord)``, with the share of the interval
    where the error lies within NOISE_SIGMAS standard errors."""
    res, plot = {}, {}
    for name, v in variants.items():
        ana = ana_fn(v["coord"])
        st, err = M.profile_error(v["coord"], v["cg"], ana, lo, hi, margin, norm, threshold)
        st.update(t=float(t), boundary_distance_r=st["boundary_distance"] / mean_radius)
        if v["stderr"] is not None:
            inside = (v["coord"] >= lo + margin) & (v["coord"] <= hi - margin)
            dev = np.abs(v["cg"] - ana)[inside]
            se = np.asarray(v["stderr"])[inside]
            ok = np.isfinite(dev) & np.isfinite(se)
            st["within_noise"] = float(np.mean(dev[ok] <= NOISE_SIGMAS * se[ok])) if ok.any() else None
            st["stderr_median"] = float(np.median(se[ok])) if ok.any() else None
            st["noise_sigmas"] = NOISE_SIGMAS
        res[name] = st
        plot[name] = {**v, "ana": ana, "err": err}
    return res, plot


def lagrangian_series(frames, reference, kernel, grid, c0, L0, frac):
    """(steps, times, F (n, 3, 3), eps (n, 3, 3)): central-region means (the region of the
    reference configuration, centre ``c0`` and lengths ``L0``) of the Lagrangian deformation
    gradient and strain of ``frames``, in the slab ``grid`` placed in the reference
    configuration."""
    j = grid.shape[1] // 2
    x, z = grid.axis(0), grid.axis(2)
    mask = M.central_mask(x, z, np.asarray(c0)[[0, 2]], np.asarray(L0)[[0, 2]], frac)
    steps, times, F, E = [], [], [], []
    for fr in frames:
        f = coarse_grain(fr, grid, kernel, reference=reference,
                         fields=["deformation_gradient", "strain"], description="lagrangian")
        steps.append(int(fr.step))
        times.append(float(fr.time))
        F.append(M.region_mean(np.asarray(f["deformation_gradient"][:, j, :], float), mask))
        E.append(M.region_mean(np.asarray(f["strain"][:, j, :], float), mask))
    return np.array(steps), np.array(times), np.array(F), np.array(E)


def sample_strain_series(frames, reference, kernel, spacing, bounds=None):
    """(steps, times, eps (n, 3, 3)): the Lagrangian strain sym(∂u/∂X) averaged over the
    whole sample (a 3-D grid over the reference walls' box, voxel ``spacing``; the walls'
    domain with ``boundary='linear'``, so voxels up to the walls carry the field), the like
    of (L − L0)/L0 in region as well as in description: a central region of a sample that
    deforms non-uniformly is not what the walls measure.  ``bounds``: the reference walls'
    planes ((3, 2); default: the reference frame's wall-log row)."""
    b = wall_bounds(reference) if bounds is None else np.asarray(bounds, float).reshape(3, 2)
    grid = Grid.box(b, spacing)
    dom = tuple(float(v) for v in b.reshape(-1))
    steps, times, E = [], [], []
    for fr in frames:
        f = coarse_grain(fr, grid, kernel, reference=reference, fields=["strain"],
                         description="lagrangian", domain=dom, boundary="linear")
        inside = np.asarray(f["mask"], bool)
        steps.append(int(fr.step))
        times.append(float(fr.time))
        E.append(np.asarray(f["strain"], float)[inside].mean(0))
    return np.array(steps), np.array(times), np.array(E)


def particle_affine_strain(frame, reference, region=None):
    """ε_ii of the best affine fit U ≈ E X + c of the particles' own displacements (least
    squares, no kernel), over the particles whose reference positions X lie in ``region``
    ((3, 2) bounds; all particles without it): a measure of the run, not of the CG — how
    much a region's deformation differs from the walls'."""
    U = frame.displacements(reference)
    X = frame.positions - U
    m = np.ones(len(X), bool) if region is None else np.all(
        (X >= np.asarray(region)[:, 0]) & (X <= np.asarray(region)[:, 1]), axis=1)
    A = np.c_[X[m] - X[m].mean(0), np.ones(int(m.sum()))]
    G = np.linalg.lstsq(A, U[m], rcond=None)[0][:3].T        # G_ij = ∂U_i/∂X_j
    return np.diag(0.5 * (G + G.T)), int(m.sum())
