r"""The near-wall linear fit in averaged coordinates (``coordinates='x'``, ``'xz'``, … with
``boundary='linear'``).

In 3-D the fit of :func:`cg.fields._boundary_corrections` gets cov(U, d) from the gradient sums,
which holds because the Gaussian's gradient is −φ d/R².  The averaged kernel φ̄ (the Gaussian
integrated over the averaged axes, :class:`cg.kernel.AveragedGaussian`) has no such identity,
so here the moments are summed explicitly.  With w_a = m_a φ̄(x − X_a) over the particles in
the extent, the kept coordinates X (k = 1 or 2 of them, taken about the grid centre) and
Y = U or V:

    S₀ = Σ w,  X̄ = Σ w X / S₀,  C = Σ w X⊗X / S₀ − X̄⊗X̄,
    Ȳ = Σ w Y / S₀,  cov(Y, X) = Σ w Y⊗X / S₀ − Ȳ⊗X̄,
    G = cov(Y, X) C⁻¹,   y(x) = Ȳ + G (x − X̄),

the weighted least-squares line (plane) through the particle values: exact for Y affine in X
up to the walls.  G fills the kept columns of the gradient; the averaged columns are 0.

Standard errors (``stderr``), as in 3-D: independent particle values with one variance per
voxel and component, fixed positions.  In the centred basis b_a = (1, X_a − X̄), the weighted
normal matrix is A = diag(S₀, S₀C) and T = Σ w² b⊗b (from a sum with the kernel φ̄²); the
coefficients have covariance s² A⁻¹TA⁻¹ (the sandwich) with the unbiased residual variance
s² = Σ w r² / (S₀ − tr A⁻¹T), Σ w r² = Σ w (Y − Ȳ)² − S₀ g C gᵀ per component (g its row of G).
y(x) combines intercept and slope: Var y = cᵀ A⁻¹TA⁻¹ c s², c = (1, x − X̄).
Where det C < 1e-8 R^{2k} the fit is refused (NaN), as in 3-D.
"""
from __future__ import annotations

import numpy as np

from . import _core

DET_FLOOR = 1e-8


class _Squared:
    """φ̄² as a kernel of the compiled loops (values only)."""

    has_gradient = False
    gradient_scale = 1.0

    def __init__(self, k):
        self.code = k.code + 2          # GAUSS_MARGINAL{1,2}_SQ
        self.width, self.cutoff, self.norm = k.width, k.cutoff, k.norm * k.norm


def linear_fit(pos, proj, m, series, grid, kernel, kept, stderr=False, shifts=None):
    """{name: (y (nv, 3), G (nv, 3, 3), y_se or None, G_se or None)} for each ``name: Y``
    (n, 3) of ``series``.  ``pos``: the particles' positions (in the extent), ``proj`` the
    same projected onto the grid's cell centre along the averaged axes (what the loops see),
    ``m`` their masses; ``kernel`` the :class:`cg.kernel.AveragedGaussian`; ``kept`` the kept
    axes; ``shifts``: per series, values subtracted before squaring (precision)."""
    kept = list(kept)
    k = len(kept)
    c0 = grid.center[kept]
    X = pos[:, kept] - c0
    iu = np.triu_indices(k)
    cols = [m[:, None], m[:, None] * X, m[:, None] * (X[:, iu[0]] * X[:, iu[1]])]
    names = list(series)
    for name in names:
        Y = series[name]
        y0 = (shifts or {}).get(name, np.zeros(3))
        cols += [m[:, None] * Y, (m[:, None, None] * Y[:, :, None] * X[:, None, :]).reshape(-1, 3 * k)]
        if stderr:
            cols.append(m[:, None] * (Y - y0) ** 2)
    W = np.ascontiguousarray(np.concatenate(cols, axis=1))
    A = _core.point_sums(proj, W, 0, grid, kernel).reshape(-1, W.shape[1])
    nv = A.shape[0]
    S0 = A[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        Xb = A[:, 1:1 + k] / S0[:, None]
        XX = np.zeros((nv, k, k))
        for n, (i, j) in enumerate(zip(*iu)):
            XX[:, i, j] = XX[:, j, i] = A[:, 1 + k + n]
        C = XX / S0[:, None, None] - Xb[:, :, None] * Xb[:, None, :]
    det = np.linalg.det(C) if nv else np.zeros(0)
    ok = np.isfinite(det) & (det > DET_FLOOR * kernel.width ** (2 * k)) & (S0 > 0)
    Ci = np.full_like(C, np.nan)
    if ok.any():
        Ci[ok] = np.linalg.inv(C[ok])
    x = grid.points().reshape(-1, 3)[:, kept] - c0
    dx = x - Xb                                            # (nv, k)
    if stderr:
        Q = _core.point_sums(proj, np.ascontiguousarray(np.concatenate(
            [m[:, None] ** 2, (m ** 2)[:, None] * X, (m ** 2)[:, None] * (X[:, iu[0]] * X[:, iu[1]])],
            axis=1)), 0, grid, _Squared(kernel)).reshape(nv, -1)
        T = _sandwich_T(Q, Xb, k, iu)
        Ainv = np.zeros((nv, k + 1, k + 1))
        Ainv[:, 0, 0] = 1.0 / S0
        Ainv[:, 1:, 1:] = Ci / S0[:, None, None]
        V = Ainv @ T @ Ainv                                 # covariance / s²
        dof = S0 - np.einsum("nij,nji->n", Ainv, T)
        cvec = np.concatenate([np.ones((nv, 1)), dx], axis=1)
        var_y = np.einsum("ni,nij,nj->n", cvec, V, cvec)
    out = {}
    off = 1 + k + len(iu[0])
    for name in names:
        TY = A[:, off:off + 3]
        TYX = A[:, off + 3:off + 3 + 3 * k].reshape(nv, 3, k)
        off += 3 + 3 * k
        with np.errstate(invalid="ignore", divide="ignore"):
            Yb = TY / S0[:, None]
            cov = TYX / S0[:, None, None] - Yb[:, :, None] * Xb[:, None, :]
            Gk = cov @ Ci
            y = Yb + np.einsum("nak,nk->na", Gk, dx)
        G = np.zeros((nv, 3, 3))
        G[:, :, kept] = Gk
        y[~ok] = np.nan
        G[~ok] = np.nan
        y_se = G_se = None
        if stderr:
            y0 = (shifts or {}).get(name, np.zeros(3))
            QY = A[:, off:off + 3]
            off += 3
            with np.errstate(invalid="ignore", divide="ignore"):
                ss = QY - S0[:, None] * (Yb - y0) ** 2 - S0[:, None] * np.einsum(
                    "nak,nkl,nal->na", Gk, C, Gk)
                s2 = np.maximum(ss, 0.0) / dof[:, None]
                y_se = np.sqrt(s2 * var_y[:, None])
                G_se = np.zeros((nv, 3, 3))
                G_se[:, :, kept] = np.sqrt(s2[:, :, None] * np.diagonal(V, axis1=1, axis2=2)[:, None, 1:])
            bad = ~ok | ~(dof > 0)
            y_se[bad] = np.nan
            G_se[bad] = np.nan
        shape = tuple(grid.shape)
        out[name] = (y.reshape(*shape, 3), G.reshape(*shape, 3, 3),
                     None if y_se is None else y_se.reshape(*shape, 3),
                     None if G_se is None else G_se.reshape(*shape, 3, 3))
    return out


def _sandwich_T(Q, Xb, k, iu):
    """T = Σ w² b⊗b in the centred basis b = (1, X − X̄), from Σ w² (1, X, X⊗X)."""
    nv = Q.shape[0]
    q0 = Q[:, 0]
    q1 = Q[:, 1:1 + k]
    q2 = np.zeros((nv, k, k))
    for n, (i, j) in enumerate(zip(*iu)):
        q2[:, i, j] = q2[:, j, i] = Q[:, 1 + k + n]
    T = np.zeros((nv, k + 1, k + 1))
    T[:, 0, 0] = q0
    c1 = q1 - q0[:, None] * Xb
    T[:, 0, 1:] = T[:, 1:, 0] = c1
    T[:, 1:, 1:] = (q2 - q1[:, :, None] * Xb[:, None, :] - Xb[:, :, None] * q1[:, None, :]
                    + q0[:, None, None] * Xb[:, :, None] * Xb[:, None, :])
    return T
