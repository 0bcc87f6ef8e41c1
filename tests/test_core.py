"""The compiled loops against the numpy reference implementations."""
import numpy as np
from scipy.special import erfcx as sp_erfcx

import cg
from cg import _core
from cg.kernel import Gaussian, Lucy


def test_erfcx_table_accuracy():
    x = np.linspace(0.0, 12.0, 20001)
    rel = np.abs(_core.erfcx(x) / sp_erfcx(x) - 1)
    assert rel[x < 8].max() < 5e-15          # the table (measured 2.0e-15)
    assert rel.max() < 5e-14                 # erfc·exp fallback beyond it (measured 1.4e-14)


def test_erfcx_table_is_the_stored_fit():
    """The loops use the fit stored with the package (no refit, no scipy.special in a run),
    and it is the fit of today's code (a changed degree or spacing fails here)."""
    stored = np.load(_core.ERFCX_TABLE_FILE, allow_pickle=False)
    assert np.array_equal(_core.erfcx_table(), stored)
    fresh = _core._erfcx_table()
    assert fresh.shape == stored.shape
    np.testing.assert_allclose(stored, fresh, rtol=1e-12, atol=1e-15 * np.abs(fresh).max())


def test_gaussian_segments_match_closed_form_with_scipy_erf():
    """Random segments: short, long (clipped by the cutoff on both ends), zero-length, and
    partly outside the grid; the compiled erfcx path equals the numpy erf formula."""
    rng = np.random.default_rng(11)
    k = Gaussian(0.3)
    n = 40
    p0 = rng.uniform(-0.5, 1.5, (n, 3))
    l = rng.normal(0, 1, (n, 3)) * rng.choice([0.05, 0.3, 2.0], n)[:, None]
    l[3] = 0.0
    wt = rng.normal(0, 1, (n, 2))
    g = cg.Grid([-0.4, -0.3, -0.2], 0.11, (14, 13, 12))
    got = _core.segment_sums(p0, l, wt, g, k)
    pts = g.points().reshape(-1, 3)
    ref = np.zeros((len(pts), 2))
    for s in range(n):
        psi = k.line_integral(pts, np.broadcast_to(p0[s], pts.shape), np.broadcast_to(l[s], pts.shape))
        ref += psi[:, None] * wt[s]
    assert np.abs(got.reshape(-1, 2) - ref).max() < 1e-12 * k.norm


def test_point_sums_gradient_matches_numpy():
    rng = np.random.default_rng(2)
    X = rng.uniform(0, 1, (30, 3))
    w = rng.normal(0, 1, (30, 2))
    g = cg.Grid([-0.2, -0.2, -0.2], 0.1, (14, 14, 14))
    pts = g.points().reshape(-1, 3)
    for k in (Gaussian(0.2), Lucy(0.2)):
        got = _core.point_sums(X, w, 1, g, k).reshape(-1, 2 + 3)
        d = pts[:, None, :] - X[None]
        phi = k.value(np.linalg.norm(d, axis=-1))
        assert np.allclose(got[:, :2], phi @ w, rtol=1e-12, atol=1e-12 * k.norm)
        grad = np.einsum("pnb,n->pb", k.gradient(d), w[:, 0])
        assert np.allclose(got[:, 2:], grad, rtol=1e-11, atol=1e-11 * k.norm / k.width)


def test_results_do_not_depend_on_thread_count():
    import numba

    from cg.bench import lattice_frame
    from cg.fields import coarse_grain

    fr, ref = lattice_frame(n=8)
    g = cg.Grid(fr.positions.min(0), 0.7, (10, 10, 10))
    n0 = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = coarse_grain(fr, g, Gaussian(1.0), reference=ref)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        b = coarse_grain(fr, g, Gaussian(1.0), reference=ref)
    finally:
        numba.set_num_threads(n0)
    for name in a:
        assert np.array_equal(a[name], b[name], equal_nan=True), name


def test_chunk_windows_cover_each_item_and_are_narrow():
    """Each chunk's private grid is the x-window its items reach: it holds every item's index
    range, and on a sorted 3-D lattice the four windows together are far less than four grids
    (the point of the windows: memory)."""
    rng = np.random.default_rng(5)
    X = rng.uniform(-0.3, 2.3, (4000, 3))
    g = cg.Grid([0.0, 0.0, 0.0], 0.05, (40, 40, 40))
    k = Gaussian(0.1)
    X = X[_core._order(X, np.asarray(g.origin, float), np.asarray(g.spacing, float))]
    starts, ends = _core._chunks(len(X), 4)
    xl, xoff = _core._windows(X[:, 0], X[:, 0], k, g, starts, ends)
    for t in range(4):
        for s in range(starts[t], ends[t]):
            i0 = int(np.ceil((X[s, 0] - k.cutoff) / 0.05 - 0.5))
            i1 = int(np.floor((X[s, 0] + k.cutoff) / 0.05 - 0.5))
            i0, i1 = max(i0, 0), min(i1, 39)
            if i0 <= i1:
                assert xl[t] <= i0 and i1 < xl[t] + xoff[t + 1] - xoff[t]
    assert xoff[-1] < 2 * 40
    # items that reach no voxel leave an empty window
    far = np.full((10, 3), 50.0)
    xl, xoff = _core._windows(far[:, 0], far[:, 0], k, g, *_core._chunks(10, 2))
    assert xoff.tolist() == [0, 0, 0]
    assert np.array_equal(_core.point_sums(far, np.ones((10, 1)), 0, g, k), np.zeros((40, 40, 40, 1)))
