"""Compiled loops: one over points (particles), one over segments (contacts).

Each loop touches only the voxels inside the cutoff of its point or segment and
accumulates into a private grid per thread chunk (no atomics); the chunks are
summed afterwards.  Kernel codes are those of :mod:`cg.kernel`.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit, prange

GAUSSIAN, LUCY, HEAVISIDE, GAUSS_MARGINAL1, GAUSS_MARGINAL2 = 0, 1, 2, 3, 4
# the squares of the two marginals (values only; cg.averaged's standard errors)
GAUSS_MARGINAL1_SQ, GAUSS_MARGINAL2_SQ = 5, 6

# Only fused multiply-add contraction of the fast-math flags: ~12 % faster contact loop, results
# change at the 1e-14 level, and NaN/inf semantics and the order of sums stay as written.
_FM = {"contract"}

# 16-point Gauss–Legendre on [-1, 1] for the Lucy line integral
_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)

# erfcx(x) = exp(x²) erfc(x) on [0, 8] as piecewise degree-8 polynomials (8 pieces per unit),
# fitted at Chebyshev nodes to scipy's erfcx: max relative error 2.2e-15 (tests/test_core.py).
ERFCX_PER_UNIT = 8


def _erfcx_table(xmax=8.0, per_unit=ERFCX_PER_UNIT, deg=8):
    from numpy.polynomial import chebyshev as C
    from scipy.special import erfcx

    nodes = np.cos(np.pi * (np.arange(deg + 1) + 0.5) / (deg + 1))
    n = int(np.ceil(xmax * per_unit))
    coef = np.zeros((n, deg + 1))
    for i in range(n):
        x = (i + 0.5 * (nodes + 1)) / per_unit
        coef[i] = C.cheb2poly(C.chebfit(nodes, erfcx(x), deg))
    return coef


_ERFCX_CACHE: list = []
# The fit stored with the package: the same coefficients on every platform (a refit may differ in
# the last bits with another LAPACK), and no scipy.special import and refit in each process
# (0.15 s of a `cg fields` call).  tests/test_core.py checks it against a fresh fit.
ERFCX_TABLE_FILE = Path(__file__).with_name("data") / "erfcx_table.npy"


def erfcx_table():
    """The erfcx coefficient table: the stored fit (``cg/data/erfcx_table.npy``), or fitted now
    if that file is missing or of another layout (``write_erfcx_table`` writes it)."""
    if not _ERFCX_CACHE:
        try:
            tab = np.load(ERFCX_TABLE_FILE, allow_pickle=False)
            ok = tab.dtype == np.float64 and tab.shape == (int(np.ceil(8.0 * ERFCX_PER_UNIT)), 9)
        except (OSError, ValueError):
            ok = False
        _ERFCX_CACHE.append(np.ascontiguousarray(tab) if ok else _erfcx_table())
    return _ERFCX_CACHE[0]


def write_erfcx_table(path=ERFCX_TABLE_FILE):
    """Fit the erfcx table and store it (``python -c "import cg._core as c; c.write_erfcx_table()"``)."""
    tab = _erfcx_table()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.save(path, tab, allow_pickle=False)
    return tab


def __getattr__(name):              # ``from cg._core import _ERFCX``: the table, made lazily
    if name == "_ERFCX":
        return erfcx_table()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@njit(cache=True, inline="always", fastmath=_FM)
def _erfcx(x, tab):
    """exp(x²) erfc(x) for x ≥ 0 (no exp: the Gaussian factors are separable and precomputed)."""
    u = x * ERFCX_PER_UNIT
    i = int(u)
    if i >= tab.shape[0]:
        return math.erfc(x) * math.exp(x * x)
    t = 2.0 * (u - i) - 1.0
    v = tab[i, 8]
    for d in range(7, -1, -1):
        v = v * t + tab[i, d]
    return v


@njit(cache=True, inline="always", fastmath=_FM)
def _gauss_span(a, b, Glo, Ghi, e, tab):
    """erf(b) − erf(a) times exp(−e), for a ≤ b, from the separable Gaussian factors at the
    span's ends Glo = exp(−e − a²), Ghi = exp(−e − b²) without cancellation (erfcx on the
    side away from the foot point)."""
    if a >= 0.0:
        return Glo * _erfcx(a, tab) - Ghi * _erfcx(b, tab)
    if b <= 0.0:
        return Ghi * _erfcx(-b, tab) - Glo * _erfcx(-a, tab)
    return 2.0 * math.exp(-e) - Ghi * _erfcx(b, tab) - Glo * _erfcx(-a, tab)


def erfcx(x):
    """Vectorised access to the compiled erfcx (for tests)."""
    x = np.asarray(x, float)
    tab = erfcx_table()
    return np.vectorize(lambda v: _erfcx(v, tab))(x)


@njit(cache=True, inline="always", fastmath=_FM)
def _index_range(lo, hi, o, h, n):
    """Voxel indices whose centres o + (i + ½) h lie in [lo, hi]."""
    i0 = int(math.ceil((lo - o) / h - 0.5))
    i1 = int(math.floor((hi - o) / h - 0.5))
    if i0 < 0:
        i0 = 0
    if i1 > n - 1:
        i1 = n - 1
    return i0, i1


@njit(cache=True, inline="always", fastmath=_FM)
def _phi_grad(code, r2, norm, R, c):
    """φ(r) and g with ∇φ(x − X) = g · (x − X)."""
    if code == GAUSSIAN:
        phi = norm * math.exp(-0.5 * r2 / (R * R))
        return phi, -phi / (R * R)
    elif code == LUCY:
        q = math.sqrt(r2) / c
        om = 1.0 - q
        return norm * (1.0 + 3.0 * q) * om * om * om, -12.0 * norm * om * om / (c * c)
    elif code == GAUSS_MARGINAL1:
        # the 3-D truncated Gaussian integrated over two axes (cg.kernel.AveragedGaussian)
        e = math.exp(-0.5 * r2 / (R * R))
        return norm * (e - math.exp(-0.5 * c * c / (R * R))), -norm * e / (R * R)
    elif code == GAUSS_MARGINAL2:
        # ... over one axis: φ = A e^{-r²/2R²} erf(s/√2R), s = √(c² − r²)
        e = math.exp(-0.5 * r2 / (R * R))
        s = math.sqrt(max(c * c - r2, 0.0))
        er = math.erf(s / (math.sqrt(2.0) * R))
        g = -norm * e * er / (R * R)
        if s > 0.0:
            g -= norm * math.sqrt(2.0 / math.pi) * math.exp(-0.5 * c * c / (R * R)) / (R * s)
        return norm * e * er, g
    elif code == GAUSS_MARGINAL1_SQ:
        v = math.exp(-0.5 * r2 / (R * R)) - math.exp(-0.5 * c * c / (R * R))
        return norm * v * v, 0.0
    elif code == GAUSS_MARGINAL2_SQ:
        s = math.sqrt(max(c * c - r2, 0.0))
        v = math.exp(-0.5 * r2 / (R * R)) * math.erf(s / (math.sqrt(2.0) * R))
        return norm * v * v, 0.0
    else:
        return norm, 0.0


def _chunks(n, nchunk):
    b = np.linspace(0, n, nchunk + 1).astype(np.int64)
    return b[:-1].copy(), b[1:].copy()


@njit(cache=True)
def _chunk_windows(xa, xb, c, o, h, n, starts, ends):
    """The x-window of each chunk's private grid: the voxel columns its items can reach, with
    the loops' own index ranges (item s spans min(xa, xb) − c … max(xa, xb) + c).  Returns the
    first column ``xl[t]`` and the offsets ``xoff`` of the windows laid end to end (a chunk
    that reaches no voxel has an empty window)."""
    nchunk = starts.shape[0]
    xl = np.zeros(nchunk, np.int64)
    xoff = np.zeros(nchunk + 1, np.int64)
    for t in range(nchunk):
        a, b = n, -1
        for s in range(starts[t], ends[t]):
            i0, i1 = _index_range(min(xa[s], xb[s]) - c, max(xa[s], xb[s]) + c, o, h, n)
            if i0 <= i1:
                a = min(a, i0)
                b = max(b, i1)
        if b >= a:
            xl[t] = a
            xoff[t + 1] = xoff[t] + b - a + 1
        else:
            xoff[t + 1] = xoff[t]
    return xl, xoff


def _windows(xa, xb, kernel, grid, starts, ends):
    return _chunk_windows(np.ascontiguousarray(xa), np.ascontiguousarray(xb), float(kernel.cutoff),
                          float(grid.origin[0]), float(grid.spacing[0]), int(grid.shape[0]),
                          starts, ends)


def _gather(acc, xl, xoff, shape):
    """The chunks' windows added into the whole grid in chunk order: the order of the sum over
    a stack of whole private grids (a voxel outside a window had 0 there), so the same bits."""
    if len(xl) == 1 and xl[0] == 0 and xoff[1] == shape[0]:
        return acc
    out = np.zeros((*shape, acc.shape[-1]))
    for t in range(len(xl)):
        if xoff[t + 1] > xoff[t]:
            out[xl[t]:xl[t] + xoff[t + 1] - xoff[t]] += acc[xoff[t]:xoff[t + 1]]
    return out


@njit(parallel=True, cache=True, fastmath=_FM)
def _point_sums(pos, w, ngrad, origin, h, shape, code, R, c, norm, gscale, starts, ends, xl, xoff):
    nq = w.shape[1]
    nch = nq + 3 * ngrad
    nchunk = starts.shape[0]
    nx, ny, nz = shape[0], shape[1], shape[2]
    acc = np.zeros((xoff[nchunk], ny, nz, nch))       # the chunks' x-windows, end to end
    c2 = c * c
    m = int(2.0 * c / min(h[0], min(h[1], h[2]))) + 3
    for t in prange(nchunk):
        a = acc[xoff[t]:xoff[t + 1]]
        x0 = xl[t]
        dx = np.empty(m)
        dy = np.empty(m)
        dz = np.empty(m)
        ex = np.empty(m)
        ey = np.empty(m)
        ez = np.empty(m)
        for p in range(starts[t], ends[t]):
            X0, X1, X2 = pos[p, 0], pos[p, 1], pos[p, 2]
            i0, i1 = _index_range(X0 - c, X0 + c, origin[0], h[0], nx)
            j0, j1 = _index_range(X1 - c, X1 + c, origin[1], h[1], ny)
            k0, k1 = _index_range(X2 - c, X2 + c, origin[2], h[2], nz)
            if i0 > i1 or j0 > j1 or k0 > k1:
                continue
            for i in range(i0, i1 + 1):
                d = origin[0] + (i + 0.5) * h[0] - X0
                dx[i - i0] = d
                ex[i - i0] = math.exp(-0.5 * d * d / (R * R))
            for j in range(j0, j1 + 1):
                d = origin[1] + (j + 0.5) * h[1] - X1
                dy[j - j0] = d
                ey[j - j0] = math.exp(-0.5 * d * d / (R * R))
            for k in range(k0, k1 + 1):
                d = origin[2] + (k + 0.5) * h[2] - X2
                dz[k - k0] = d
                ez[k - k0] = math.exp(-0.5 * d * d / (R * R))
            for i in range(i0, i1 + 1):
                xi = dx[i - i0]
                for j in range(j0, j1 + 1):
                    yj = dy[j - j0]
                    rxy = xi * xi + yj * yj
                    if rxy >= c2:
                        continue
                    for k in range(k0, k1 + 1):
                        zk = dz[k - k0]
                        r2 = rxy + zk * zk
                        if r2 >= c2:
                            continue
                        if code == GAUSSIAN:
                            # separable exponentials: one exp per axis, not per voxel
                            phi = norm * ex[i - i0] * ey[j - j0] * ez[k - k0]
                            g = -phi / (R * R)
                        else:
                            phi, g = _phi_grad(code, r2, norm, R, c)
                        v = a[i - x0, j, k]
                        for q in range(nq):
                            v[q] += w[p, q] * phi
                        if ngrad > 0:
                            g *= gscale
                            gx, gy, gz = g * xi, g * yj, g * zk
                            for q in range(ngrad):
                                wq = w[p, q]
                                v[nq + 3 * q] += wq * gx
                                v[nq + 3 * q + 1] += wq * gy
                                v[nq + 3 * q + 2] += wq * gz
    return acc


# Kept apart from _point_sums on purpose: routing point_sums through this loop with
# mom = sq = 0 gives the same bits but was measured slower on the `make bench` lattice
# (particle loop 0.76 s against 0.42-0.72 s, same machine, interleaved runs).
@njit(parallel=True, cache=True, fastmath=_FM)
def _point_sums_ext(pos, w, ngrad, mom, sq, origin, h, shape, code, R, c, norm, gscale, starts, ends,
                    xl, xoff):
    """:func:`_point_sums` plus, for the first weight w₀ (the mass), the channels of the
    boundary corrections and standard errors, in the same pass over the particles:

    * ``mom``: Σ w₀ φ d⊗d (6: xx yy zz xy xz yz), d = X − x (second moments of the kernel
      weights, for the linear fit);
    * ``sq``: Σ (w₀ φ)², Σ w₀² φ ∂φ (3) and Σ w₀² ∂φ⊗∂φ (6: xx yy zz xy xz yz), ∂φ the kernel
      gradient used by the gradient fields (for N_eff and the gradient fields' variances).
    """
    nq = w.shape[1]
    nb = nq + 3 * ngrad
    nm = nb + 6 * mom
    nch = nm + 10 * sq
    nchunk = starts.shape[0]
    nx, ny, nz = shape[0], shape[1], shape[2]
    acc = np.zeros((xoff[nchunk], ny, nz, nch))       # the chunks' x-windows, end to end
    c2 = c * c
    m = int(2.0 * c / min(h[0], min(h[1], h[2]))) + 3
    for t in prange(nchunk):
        a = acc[xoff[t]:xoff[t + 1]]
        x0 = xl[t]
        dx = np.empty(m)
        dy = np.empty(m)
        dz = np.empty(m)
        ex = np.empty(m)
        ey = np.empty(m)
        ez = np.empty(m)
        for p in range(starts[t], ends[t]):
            X0, X1, X2 = pos[p, 0], pos[p, 1], pos[p, 2]
            i0, i1 = _index_range(X0 - c, X0 + c, origin[0], h[0], nx)
            j0, j1 = _index_range(X1 - c, X1 + c, origin[1], h[1], ny)
            k0, k1 = _index_range(X2 - c, X2 + c, origin[2], h[2], nz)
            if i0 > i1 or j0 > j1 or k0 > k1:
                continue
            for i in range(i0, i1 + 1):
                d = origin[0] + (i + 0.5) * h[0] - X0
                dx[i - i0] = d
                ex[i - i0] = math.exp(-0.5 * d * d / (R * R))
            for j in range(j0, j1 + 1):
                d = origin[1] + (j + 0.5) * h[1] - X1
                dy[j - j0] = d
                ey[j - j0] = math.exp(-0.5 * d * d / (R * R))
            for k in range(k0, k1 + 1):
                d = origin[2] + (k + 0.5) * h[2] - X2
                dz[k - k0] = d
                ez[k - k0] = math.exp(-0.5 * d * d / (R * R))
            w0 = w[p, 0]
            for i in range(i0, i1 + 1):
                xi = dx[i - i0]
                for j in range(j0, j1 + 1):
                    yj = dy[j - j0]
                    rxy = xi * xi + yj * yj
                    if rxy >= c2:
                        continue
                    for k in range(k0, k1 + 1):
                        zk = dz[k - k0]
                        r2 = rxy + zk * zk
                        if r2 >= c2:
                            continue
                        if code == GAUSSIAN:
                            phi = norm * ex[i - i0] * ey[j - j0] * ez[k - k0]
                            g = -phi / (R * R)
                        else:
                            phi, g = _phi_grad(code, r2, norm, R, c)
                        v = a[i - x0, j, k]
                        for q in range(nq):
                            v[q] += w[p, q] * phi
                        g *= gscale
                        gx, gy, gz = g * xi, g * yj, g * zk
                        if ngrad > 0:
                            for q in range(ngrad):
                                wq = w[p, q]
                                v[nq + 3 * q] += wq * gx
                                v[nq + 3 * q + 1] += wq * gy
                                v[nq + 3 * q + 2] += wq * gz
                        if mom:
                            wp = w0 * phi
                            v[nb] += wp * xi * xi
                            v[nb + 1] += wp * yj * yj
                            v[nb + 2] += wp * zk * zk
                            v[nb + 3] += wp * xi * yj
                            v[nb + 4] += wp * xi * zk
                            v[nb + 5] += wp * yj * zk
                        if sq:
                            w2 = w0 * w0
                            wp = w2 * phi
                            v[nm] += wp * phi
                            v[nm + 1] += wp * gx
                            v[nm + 2] += wp * gy
                            v[nm + 3] += wp * gz
                            v[nm + 4] += w2 * gx * gx
                            v[nm + 5] += w2 * gy * gy
                            v[nm + 6] += w2 * gz * gz
                            v[nm + 7] += w2 * gx * gy
                            v[nm + 8] += w2 * gx * gz
                            v[nm + 9] += w2 * gy * gz
    return acc


@njit(cache=True, inline="always", fastmath=_FM)
def _segment_weight(code, d0, d1, d2, l0, l1, l2, ll, ln, R, c, norm, glx, glw):
    """ψ = ∫₀¹ φ(d − s l) ds of the truncated kernel, exact for Gaussian and Heaviside."""
    c2 = c * c
    dd = d0 * d0 + d1 * d1 + d2 * d2
    if ln <= 1e-12 * c:
        if dd >= c2:
            return 0.0
        phi, g = _phi_grad(code, dd, norm, R, c)
        return phi
    s0 = (d0 * l0 + d1 * l1 + d2 * l2) / ll
    h2 = dd - s0 * s0 * ll
    if h2 < 0.0:
        h2 = 0.0
    if h2 >= c2:
        return 0.0
    w = math.sqrt(c2 - h2) / ln
    lo = s0 - w
    hi = s0 + w
    if lo < 0.0:
        lo = 0.0
    if hi > 1.0:
        hi = 1.0
    if hi <= lo:
        return 0.0
    if code == GAUSSIAN:
        k = ln / (math.sqrt(2.0) * R)
        return (norm * math.sqrt(0.5 * math.pi) * R / ln * math.exp(-0.5 * h2 / (R * R))
                * (math.erf((hi - s0) * k) - math.erf((lo - s0) * k)))
    elif code == HEAVISIDE:
        return norm * (hi - lo)
    else:
        # r(s) has a kink at the foot point s0: integrate each side separately
        acc = 0.0
        a0 = lo
        for part in range(2):
            b0 = s0 if part == 0 else hi
            if b0 > hi:
                b0 = hi
            if b0 <= a0:
                continue
            half = 0.5 * (b0 - a0)
            mid = 0.5 * (b0 + a0)
            for n in range(glx.shape[0]):
                s = mid + half * glx[n]
                r2 = h2 + (s - s0) * (s - s0) * ll
                if r2 < c2:
                    phi, g = _phi_grad(code, r2, norm, R, c)
                    acc += glw[n] * phi * half
            a0 = b0
        return acc


@njit(parallel=True, cache=True, fastmath=_FM)
def _segment_sums(p0, l, wt, origin, h, shape, code, R, c, norm, starts, ends, glx, glw, sq, xl, xoff):
    """Σ_c wt_c ψ_c(x) for segments from p0 along l; wt (M, nq) (e.g. the 9 products −f⊗l).
    With ``sq`` two more channels: Σ_c ψ_c and Σ_c ψ_c² (for standard errors)."""
    nq = wt.shape[1]
    nchunk = starts.shape[0]
    nx, ny, nz = shape[0], shape[1], shape[2]
    acc = np.zeros((xoff[nchunk], ny, nz, nq + 2 * sq))
    for t in prange(nchunk):
        a = acc[xoff[t]:xoff[t + 1]]
        x0 = xl[t]
        for s in range(starts[t], ends[t]):
            P0, P1, P2 = p0[s, 0], p0[s, 1], p0[s, 2]
            l0, l1, l2 = l[s, 0], l[s, 1], l[s, 2]
            ll = l0 * l0 + l1 * l1 + l2 * l2
            ln = math.sqrt(ll)
            i0, i1 = _index_range(min(P0, P0 + l0) - c, max(P0, P0 + l0) + c, origin[0], h[0], nx)
            j0, j1 = _index_range(min(P1, P1 + l1) - c, max(P1, P1 + l1) + c, origin[1], h[1], ny)
            k0, k1 = _index_range(min(P2, P2 + l2) - c, max(P2, P2 + l2) + c, origin[2], h[2], nz)
            for i in range(i0, i1 + 1):
                d0 = origin[0] + (i + 0.5) * h[0] - P0
                for j in range(j0, j1 + 1):
                    d1 = origin[1] + (j + 0.5) * h[1] - P1
                    for k in range(k0, k1 + 1):
                        d2 = origin[2] + (k + 0.5) * h[2] - P2
                        psi = _segment_weight(code, d0, d1, d2, l0, l1, l2, ll, ln, R, c, norm, glx, glw)
                        if psi == 0.0:
                            continue
                        v = a[i - x0, j, k]
                        for q in range(nq):
                            v[q] += wt[s, q] * psi
                        if sq:
                            v[nq] += psi
                            v[nq + 1] += psi * psi
    return acc


@njit(parallel=True, cache=True, fastmath=_FM)
def _segment_sums_gauss(p0, l, wt, origin, h, shape, R, c, norm, starts, ends, tab, sq, xl, xoff):
    """Gaussian ψ in closed form without per-voxel erf.

    With a = (lo − s0)k, b = (hi − s0)k (k = |l|/√2R) and G_s = exp(−|x − p0 − s l|²/2R²),
    e^{−h²/2R²}[erf b − erf a] = G_lo erfcx(a) − G_hi erfcx(b) for 0 ≤ a, the mirror for b ≤ 0,
    and 2 e^{−h²/2R²} − G_hi erfcx(b) − G_lo erfcx(−a) otherwise.  G_0 and G_1 (the endpoints)
    are products of per-axis exponentials; a clipped end lies on the cutoff sphere, G = e^{−c²/2R²}.
    With ``sq`` two more channels: Σ_c ψ_c and Σ_c ψ_c² (for standard errors).
    """
    nq = wt.shape[1]
    nchunk = starts.shape[0]
    nx, ny, nz = shape[0], shape[1], shape[2]
    acc = np.zeros((xoff[nchunk], ny, nz, nq + 2 * sq))
    c2 = c * c
    i2R2 = 0.5 / (R * R)
    Gc = math.exp(-c2 * i2R2)
    c2w = c2 * (1.0 + 1e-9)          # the column ranges below keep a margin over the cutoff
    pref = norm * math.sqrt(0.5 * math.pi) * R
    m = int((2.0 * c) / min(h[0], min(h[1], h[2]))) + 3
    for t in prange(nchunk):
        a_ = acc[xoff[t]:xoff[t + 1]]
        x0 = xl[t]
        mx = m + int(np.max(np.abs(l[starts[t]:ends[t]]) / h.min())) + 2 if ends[t] > starts[t] else m
        d0x = np.empty(mx); d0y = np.empty(mx); d0z = np.empty(mx)
        q0x = np.empty(mx); q0y = np.empty(mx); q0z = np.empty(mx)
        q1x = np.empty(mx); q1y = np.empty(mx); q1z = np.empty(mx)
        g0x = np.empty(mx); g0y = np.empty(mx); g0z = np.empty(mx)
        g1x = np.empty(mx); g1y = np.empty(mx); g1z = np.empty(mx)
        for s in range(starts[t], ends[t]):
            P0, P1, P2 = p0[s, 0], p0[s, 1], p0[s, 2]
            l0, l1, l2 = l[s, 0], l[s, 1], l[s, 2]
            ll = l0 * l0 + l1 * l1 + l2 * l2
            ln = math.sqrt(ll)
            if ln <= 1e-12 * c:
                continue                      # handled by the caller as point contacts
            ill = 1.0 / ll
            kk = ln / (math.sqrt(2.0) * R)
            scale = pref / ln
            i0, i1 = _index_range(min(P0, P0 + l0) - c, max(P0, P0 + l0) + c, origin[0], h[0], nx)
            j0, j1 = _index_range(min(P1, P1 + l1) - c, max(P1, P1 + l1) + c, origin[1], h[1], ny)
            k0, k1 = _index_range(min(P2, P2 + l2) - c, max(P2, P2 + l2) + c, origin[2], h[2], nz)
            if i0 > i1 or j0 > j1 or k0 > k1:
                continue
            for i in range(i0, i1 + 1):
                d = origin[0] + (i + 0.5) * h[0] - P0
                e = d - l0
                d0x[i - i0] = d; q0x[i - i0] = d * d; q1x[i - i0] = e * e
                g0x[i - i0] = math.exp(-d * d * i2R2); g1x[i - i0] = math.exp(-e * e * i2R2)
            for j in range(j0, j1 + 1):
                d = origin[1] + (j + 0.5) * h[1] - P1
                e = d - l1
                d0y[j - j0] = d; q0y[j - j0] = d * d; q1y[j - j0] = e * e
                g0y[j - j0] = math.exp(-d * d * i2R2); g1y[j - j0] = math.exp(-e * e * i2R2)
            for k in range(k0, k1 + 1):
                d = origin[2] + (k + 0.5) * h[2] - P2
                e = d - l2
                d0z[k - k0] = d; q0z[k - k0] = d * d; q1z[k - k0] = e * e
                g0z[k - k0] = math.exp(-d * d * i2R2); g1z[k - k0] = math.exp(-e * e * i2R2)
            lxy = l0 * l0 + l1 * l1
            ilxy = 1.0 / lxy if lxy > 0.0 else 0.0
            zlo = P2 + min(0.0, l2)
            zhi = P2 + max(0.0, l2)
            for i in range(i0, i1 + 1):
                ii = i - i0
                for j in range(j0, j1 + 1):
                    jj = j - j0
                    dlxy = d0x[ii] * l0 + d0y[jj] * l1
                    # the capsule's z-range over this (x, y) column: ρ is the distance to the
                    # segment's projection, every point within c has |z − z(s)| < √(c² − ρ²)
                    tp = min(1.0, max(0.0, dlxy * ilxy))
                    ex_ = d0x[ii] - tp * l0
                    ey_ = d0y[jj] - tp * l1
                    r2 = ex_ * ex_ + ey_ * ey_
                    if r2 >= c2w:
                        continue
                    wz = math.sqrt(c2w - r2)
                    kk0, kk1 = _index_range(zlo - wz, zhi + wz, origin[2], h[2], nz)
                    if kk0 < k0:
                        kk0 = k0
                    if kk1 > k1:
                        kk1 = k1
                    q0xy = q0x[ii] + q0y[jj]
                    q1xy = q1x[ii] + q1y[jj]
                    g0xy = g0x[ii] * g0y[jj]
                    g1xy = g1x[ii] * g1y[jj]
                    for k in range(kk0, kk1 + 1):
                        kq = k - k0
                        dd0 = q0xy + q0z[kq]
                        dd1 = q1xy + q1z[kq]
                        dl = dlxy + d0z[kq] * l2
                        s0 = dl * ill
                        h2 = dd0 - s0 * dl
                        if h2 >= c2:
                            continue
                        if h2 < 0.0:
                            h2 = 0.0
                        if dd0 < c2 and dd1 < c2:
                            lo, hi = 0.0, 1.0
                            Glo = g0xy * g0z[kq]
                            Ghi = g1xy * g1z[kq]
                        else:
                            w = math.sqrt((c2 - h2) * ill)
                            lo = s0 - w
                            hi = s0 + w
                            if lo <= 0.0:
                                lo = 0.0
                                Glo = g0xy * g0z[kq]
                            else:
                                Glo = Gc
                            if hi >= 1.0:
                                hi = 1.0
                                Ghi = g1xy * g1z[kq]
                            else:
                                Ghi = Gc
                            if hi <= lo:
                                continue
                        psi = scale * _gauss_span((lo - s0) * kk, (hi - s0) * kk, Glo, Ghi,
                                                  h2 * i2R2, tab)
                        ix = i - x0
                        for q in range(nq):
                            a_[ix, j, k, q] += wt[s, q] * psi
                        if sq:
                            a_[ix, j, k, nq] += psi
                            a_[ix, j, k, nq + 1] += psi * psi
    return acc


def _order(points, origin, h):
    """Sort by voxel column so each chunk writes a compact region of its private grid."""
    if points.shape[0] == 0:
        return np.arange(0)
    idx = np.floor((points - origin) / h).astype(np.int64)
    idx -= idx.min(axis=0)
    n = idx.max(axis=0) + 1
    if float(n[0]) * float(n[1]) * float(n[2]) >= 2.0 ** 62:
        return np.lexsort((idx[:, 2], idx[:, 1], idx[:, 0]))
    # one integer key and a stable sort: the lexsort permutation, 3x faster
    return np.argsort((idx[:, 0] * n[1] + idx[:, 1]) * n[2] + idx[:, 2], kind="stable")


# The work is cut into a fixed number of chunks, each with a private grid, summed in a fixed
# order: results do not depend on the thread count (a Dask worker with 1 thread gives the same
# bits as a 2-thread serial run).  Fewer chunks when the private grids would be large.  The
# items are sorted by voxel (x first), so a chunk's private grid is only the x-window its items
# reach (_chunk_windows): on the 50³ bench grid ~1.6 grids for the four chunks instead of 4.
NCHUNK = 4
CHUNK_BUDGET_BYTES = 1 << 30


def _nchunk(n, grid_bytes):
    k = min(NCHUNK, max(1, CHUNK_BUDGET_BYTES // max(grid_bytes, 1)))
    return int(max(1, min(k, n)))


def point_sums(pos, w, ngrad, grid, kernel):
    """Σ_a w_a φ(x − X_a) and (first ``ngrad`` weights) Σ_a w_a ∇φ(x − X_a) on ``grid``.

    Returns an array of shape (*grid.shape, nq + 3·ngrad)."""
    origin = np.asarray(grid.origin, float)
    h = np.asarray(grid.spacing, float)
    shape = np.asarray(grid.shape, np.int64)
    nq = w.shape[1]
    if pos.shape[0] == 0:
        return np.zeros((*grid.shape, nq + 3 * ngrad))
    order = _order(pos, origin, h)
    pos = np.ascontiguousarray(pos[order])
    w = np.ascontiguousarray(w[order])
    starts, ends = _chunks(pos.shape[0], _nchunk(pos.shape[0], 8 * grid.n_voxels * (nq + 3 * ngrad)))
    xl, xoff = _windows(pos[:, 0], pos[:, 0], kernel, grid, starts, ends)
    acc = _point_sums(pos, w, int(ngrad), origin, h, shape, kernel.code, kernel.width,
                      kernel.cutoff, kernel.norm, kernel.gradient_scale, starts, ends, xl, xoff)
    return _gather(acc, xl, xoff, grid.shape)


def point_sums_ext(pos, w, ngrad, grid, kernel, mom=False, sq=False):
    """:func:`point_sums` with the extra channels of :func:`_point_sums_ext` appended
    (6 if ``mom``, then 10 if ``sq``; both refer to the first weight column)."""
    origin = np.asarray(grid.origin, float)
    h = np.asarray(grid.spacing, float)
    shape = np.asarray(grid.shape, np.int64)
    nq = w.shape[1]
    nch = nq + 3 * ngrad + 6 * bool(mom) + 10 * bool(sq)
    if pos.shape[0] == 0:
        return np.zeros((*grid.shape, nch))
    order = _order(pos, origin, h)
    pos = np.ascontiguousarray(pos[order])
    w = np.ascontiguousarray(w[order])
    starts, ends = _chunks(pos.shape[0], _nchunk(pos.shape[0], 8 * grid.n_voxels * nch))
    xl, xoff = _windows(pos[:, 0], pos[:, 0], kernel, grid, starts, ends)
    acc = _point_sums_ext(pos, w, int(ngrad), int(bool(mom)), int(bool(sq)), origin, h, shape,
                          kernel.code, kernel.width, kernel.cutoff, kernel.norm,
                          kernel.gradient_scale, starts, ends, xl, xoff)
    return _gather(acc, xl, xoff, grid.shape)


def segment_sums(p0, l, wt, grid, kernel, sq=False):
    """Σ_c wt_c ψ_c(x) with ψ_c the kernel integrated along the segment p0_c → p0_c + l_c;
    with ``sq`` two more channels, Σ_c ψ_c and Σ_c ψ_c²."""
    origin = np.asarray(grid.origin, float)
    h = np.asarray(grid.spacing, float)
    shape = np.asarray(grid.shape, np.int64)
    nq = wt.shape[1]
    sq = int(bool(sq))
    nch = nq + 2 * sq
    if p0.shape[0] == 0:
        return np.zeros((*grid.shape, nch))
    order = _order(p0 + 0.5 * l, origin, h)
    p0 = np.ascontiguousarray(p0[order])
    l = np.ascontiguousarray(l[order])
    wt = np.ascontiguousarray(wt[order])
    if kernel.code == GAUSSIAN:
        short = np.einsum("ij,ij->i", l, l) <= (1e-12 * kernel.cutoff) ** 2
        if short.any():                  # zero-length branches act as points
            if sq:
                ws = np.concatenate([np.ones((int(short.sum()), 1)), wt[short]], axis=1)
                e = point_sums_ext(p0[short], ws, 0, grid, kernel, sq=True)
                out = np.concatenate([e[..., 1:nq + 1], e[..., :1], e[..., nq + 1:nq + 2]], axis=-1)
            else:
                out = point_sums(p0[short], wt[short], 0, grid, kernel)
            keep = ~short
            p0, l, wt = p0[keep], l[keep], wt[keep]
            if p0.shape[0] == 0:
                return out
        else:
            out = None
        starts, ends = _chunks(p0.shape[0], _nchunk(p0.shape[0], 8 * grid.n_voxels * nch))
        xl, xoff = _windows(p0[:, 0], p0[:, 0] + l[:, 0], kernel, grid, starts, ends)
        acc = _segment_sums_gauss(p0, l, wt, origin, h, shape, kernel.width, kernel.cutoff,
                                  kernel.norm, starts, ends, erfcx_table(), sq, xl, xoff)
    else:
        out = None
        starts, ends = _chunks(p0.shape[0], _nchunk(p0.shape[0], 8 * grid.n_voxels * nch))
        xl, xoff = _windows(p0[:, 0], p0[:, 0] + l[:, 0], kernel, grid, starts, ends)
        acc = _segment_sums(p0, l, wt, origin, h, shape, kernel.code, kernel.width, kernel.cutoff,
                            kernel.norm, starts, ends, _GL_X, _GL_W, sq, xl, xoff)
    res = _gather(acc, xl, xoff, grid.shape)
    return res if out is None else res + out


# ---- per-voxel algebra of the boundary corrections and standard errors ------------------------
@njit(parallel=True, cache=True)
def _voxel_fit(rho, empty, gm, q, gq, y2, y0, S2, Q, k2, det_floor, lin, se):
    """The linear fit and the standard errors of one particle value Y (U or V), voxel by voxel
    (formulas in cg.fields._boundary_corrections and _standard_errors).

    rho (n,) = Σ m φ, gm (n, 3) = Σ m ∇φ, q (n, 3) = Σ m Y φ, gq (n, 3, 3) = Σ m Y_α ∂_β φ,
    y2 (n, 3) = Σ m (Y − y0)² φ, S2 (n, 6) = Σ m φ d⊗d (lin), Q (n, 10) = Σ m²φ², Σ m²φ∇φ,
    Σ m²∇φ⊗∇φ (se); k2 = R²/g_s.  Returns the field y (n, 3) and its gradient G (n, 3, 3)
    (the fit if ``lin``, else ū and F₀), and with ``se`` their standard errors (n, 3) and that
    of sym G (n, 3, 3).  NaN where empty, where det C ≤ det_floor (lin) or N_eff ≤ 1."""
    n = rho.shape[0]
    yo = np.full((n, 3), np.nan)
    Go = np.full((n, 3, 3), np.nan)
    yse = np.full((n, 3), np.nan)
    gse = np.full((n, 3, 3), np.nan)
    for v in prange(n):
        if empty[v]:
            continue
        r = rho[v]
        ybar = np.empty(3)
        for a in range(3):
            ybar[a] = q[v, a] / r
        F0 = np.empty((3, 3))
        for a in range(3):
            for b in range(3):
                F0[a, b] = gq[v, a, b] / r - ybar[a] * gm[v, b] / r
        dbar = np.zeros(3)
        C = np.zeros((3, 3))
        Ci = np.zeros((3, 3))
        G = np.empty((3, 3))
        y = np.empty(3)
        if lin:
            for a in range(3):
                dbar[a] = k2 * gm[v, a] / r
            s = S2[v]
            C[0, 0] = s[0] / r - dbar[0] * dbar[0]
            C[1, 1] = s[1] / r - dbar[1] * dbar[1]
            C[2, 2] = s[2] / r - dbar[2] * dbar[2]
            C[0, 1] = C[1, 0] = s[3] / r - dbar[0] * dbar[1]
            C[0, 2] = C[2, 0] = s[4] / r - dbar[0] * dbar[2]
            C[1, 2] = C[2, 1] = s[5] / r - dbar[1] * dbar[2]
            A00 = C[1, 1] * C[2, 2] - C[1, 2] * C[1, 2]
            A01 = C[0, 2] * C[1, 2] - C[0, 1] * C[2, 2]
            A02 = C[0, 1] * C[1, 2] - C[0, 2] * C[1, 1]
            A11 = C[0, 0] * C[2, 2] - C[0, 2] * C[0, 2]
            A12 = C[0, 1] * C[0, 2] - C[0, 0] * C[1, 2]
            A22 = C[0, 0] * C[1, 1] - C[0, 1] * C[0, 1]
            det = C[0, 0] * A00 + C[0, 1] * A01 + C[0, 2] * A02
            if not det > det_floor:
                continue
            Ci[0, 0] = A00 / det
            Ci[1, 1] = A11 / det
            Ci[2, 2] = A22 / det
            Ci[0, 1] = Ci[1, 0] = A01 / det
            Ci[0, 2] = Ci[2, 0] = A02 / det
            Ci[1, 2] = Ci[2, 1] = A12 / det
            for a in range(3):
                for b in range(3):
                    acc = 0.0
                    for c in range(3):
                        acc += F0[a, c] * Ci[c, b]
                    G[a, b] = k2 * acc
            for a in range(3):
                y[a] = ybar[a] - (G[a, 0] * dbar[0] + G[a, 1] * dbar[1] + G[a, 2] * dbar[2])
        else:
            for a in range(3):
                y[a] = ybar[a]
                for b in range(3):
                    G[a, b] = F0[a, b]
        for a in range(3):
            yo[v, a] = y[a]
            for b in range(3):
                Go[v, a, b] = G[a, b]
        if not se:
            continue
        Q0 = Q[v, 0]
        Q1 = Q[v, 1:4]
        Q2 = np.empty((3, 3))
        Q2[0, 0], Q2[1, 1], Q2[2, 2] = Q[v, 4], Q[v, 5], Q[v, 6]
        Q2[0, 1] = Q2[1, 0] = Q[v, 7]
        Q2[0, 2] = Q2[2, 0] = Q[v, 8]
        Q2[1, 2] = Q2[2, 1] = Q[v, 9]
        var0 = np.empty(3)
        for a in range(3):
            dv = ybar[a] - y0[a]
            var0[a] = max(y2[v, a] / r - dv * dv, 0.0)
        s2 = np.empty(3)
        varG = np.empty((3, 3))
        if lin:
            T1 = np.empty(3)
            for a in range(3):
                T1[a] = k2 * Q1[a]
            Tdd = np.empty((3, 3))
            for a in range(3):
                for b in range(3):
                    Tdd[a, b] = (k2 * k2 * Q2[a, b] - T1[a] * dbar[b] - dbar[a] * T1[b]
                                 + Q0 * dbar[a] * dbar[b])
            tr = 0.0
            for a in range(3):
                for b in range(3):
                    tr += Ci[a, b] * Tdd[b, a]
            dof = r - Q0 / r - tr / r
            if not dof > 0.0:
                continue
            CT = np.zeros((3, 3))
            for a in range(3):
                for b in range(3):
                    acc = 0.0
                    for c in range(3):
                        for e in range(3):
                            acc += Ci[a, c] * Tdd[c, e] * Ci[e, b]
                    CT[a, b] = acc
            fac = Q0
            for a in range(3):
                Cd = Ci[a, 0] * dbar[0] + Ci[a, 1] * dbar[1] + Ci[a, 2] * dbar[2]
                fac -= 2.0 * (T1[a] - Q0 * dbar[a]) * Cd
                for b in range(3):
                    fac += dbar[a] * CT[a, b] * dbar[b]
            fac /= r * r
            for a in range(3):
                gcg = 0.0
                for b in range(3):
                    for c in range(3):
                        gcg += G[a, b] * C[b, c] * G[a, c]
                s2[a] = max(r * (var0[a] - gcg), 0.0) / dof
                yse[v, a] = math.sqrt(s2[a] * fac)
                for b in range(3):
                    varG[a, b] = s2[a] * CT[b, b] / (r * r)
        else:
            N = r * r / Q0
            if not N > 1.0:
                continue
            for a in range(3):
                s2[a] = var0[a] * N / (N - 1.0)
                yse[v, a] = math.sqrt(s2[a] * Q0 / (r * r))
            for b in range(3):
                gb = gm[v, b] / r
                c2 = max((Q2[b, b] - 2.0 * gb * Q1[b] + gb * gb * Q0) / (r * r), 0.0)
                for a in range(3):
                    varG[a, b] = s2[a] * c2
        for a in range(3):
            for b in range(3):
                if a == b:
                    gse[v, a, b] = math.sqrt(varG[a, a])
                else:
                    gse[v, a, b] = math.sqrt(0.25 * (varG[a, b] + varG[b, a]))
    return yo, Go, yse, gse


@njit(parallel=True, cache=True)
def _contact_stderr(sig, sq, psi, psi2):
    """Standard error of σ = Σ ψ s per component: Σψ² var_ψ(s) N/(N − 1), N = (Σψ)²/Σψ²
    (0 without contacts, NaN where N ≤ 1).  sig, sq (n, 9) = Σ ψ s, Σ ψ s²; psi, psi2 (n,)."""
    n = sig.shape[0]
    out = np.zeros((n, 9))
    for v in prange(n):
        P = psi[v]
        if P <= 0.0:
            continue
        N = P * P / psi2[v]
        if not N > 1.0:
            for c in range(9):
                out[v, c] = np.nan
            continue
        for c in range(9):
            mu = sig[v, c] / P
            var = max(sq[v, c] / P - mu * mu, 0.0)
            out[v, c] = math.sqrt(psi2[v] * var * N / (N - 1.0))
    return out


def voxel_fit(rho, empty, gm, q, gq, y2, y0, S2, Q, k2, det_floor, lin, se):
    """:func:`_voxel_fit` on (*grid, ...) arrays; returns arrays of the grid's shape."""
    shape = rho.shape
    n = rho.size
    f = lambda a, *tail: np.ascontiguousarray(np.asarray(a, float).reshape(n, *tail))
    z = np.zeros((n, 6)) if S2 is None else f(S2, 6)
    zq = np.zeros((n, 10)) if Q is None else f(Q, 10)
    zy2 = np.zeros((n, 3)) if y2 is None else f(y2, 3)
    y0 = np.zeros(3) if y0 is None else np.asarray(y0, float)
    yo, Go, yse, gse = _voxel_fit(f(rho), np.ascontiguousarray(empty.reshape(n)), f(gm, 3), f(q, 3),
                                  f(gq, 3, 3), zy2, y0, z, zq, float(k2), float(det_floor),
                                  bool(lin), bool(se))
    return (yo.reshape(*shape, 3), Go.reshape(*shape, 3, 3), yse.reshape(*shape, 3),
            gse.reshape(*shape, 3, 3))


def contact_stderr(sig, sq, psi, psi2):
    shape = psi.shape
    n = psi.size
    out = _contact_stderr(np.ascontiguousarray(sig.reshape(n, 9)), np.ascontiguousarray(sq.reshape(n, 9)),
                          np.ascontiguousarray(psi.reshape(n)), np.ascontiguousarray(psi2.reshape(n)))
    return out.reshape(*shape, 3, 3)
