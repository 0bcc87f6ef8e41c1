"""The material domain (cg/domain.py): constructors, masks, and the mass of the 3R-truncated
Gaussian inside a box against independent quadrature and exact identities."""
import math

import numpy as np
import pytest
from scipy import integrate
from scipy.special import erf

import cg
from cg.domain import Domain, corner_tail, edge_tail, slab_tail
from cg.kernel import Gaussian, Lucy

Q = 3.0
Z = Gaussian(1.0).mass_inside


def ball_box_mass(lo, hi, q=Q):
    """∫ over ([lo, hi] ∩ B_q) of the standard 3-D Gaussian density: adaptive quadrature
    (scipy quad, kinks passed as break points) over y₁ and y₂, the y₃ integral in closed form
    (Φ differences) — independent of the inclusion–exclusion and the mapped Gauss–Legendre
    panels of cg.domain."""
    def pdf(y):
        return math.exp(-0.5 * y * y) / math.sqrt(2 * math.pi)

    def cdf(y):
        return 0.5 * (1 + math.erf(y / math.sqrt(2)))

    def inner(y1):
        s2 = q * q - y1 * y1
        if s2 <= 0:
            return 0.0
        s = math.sqrt(s2)
        a, b = max(lo[1], -s), min(hi[1], s)
        if b <= a:
            return 0.0

        def f(y2):
            t = math.sqrt(max(s2 - y2 * y2, 0.0))
            return pdf(y2) * max(cdf(min(hi[2], t)) - cdf(max(lo[2], -t)), 0.0)

        kinks = [v for h in (lo[2], hi[2]) if abs(h) < s
                 for v in (-math.sqrt(s2 - h * h), math.sqrt(s2 - h * h)) if a < v < b]
        return integrate.quad(f, a, b, points=kinks or None, epsabs=1e-14, epsrel=1e-13, limit=200)[0]

    a, b = max(lo[0], -q), min(hi[0], q)
    kinks = sorted({v for h in list(lo[1:]) + list(hi[1:]) if abs(h) < q
                    for v in (-math.sqrt(q * q - h * h), math.sqrt(q * q - h * h)) if a < v < b}
                   | {v for h2 in (lo[1], hi[1]) for h3 in (lo[2], hi[2]) if h2 * h2 + h3 * h3 < q * q
                      for v in (-math.sqrt(q * q - h2 * h2 - h3 * h3), math.sqrt(q * q - h2 * h2 - h3 * h3))
                      if a < v < b})
    return integrate.quad(lambda y1: pdf(y1) * inner(y1), a, b, points=kinks or None,
                          epsabs=1e-14, epsrel=1e-13, limit=200)[0]


def test_exact_identities():
    assert slab_tail(0.0, Q) == pytest.approx(Z / 2, abs=1e-16)
    assert edge_tail(0.0, 0.0, Q)[0] == pytest.approx(Z / 4, abs=1e-13)
    assert corner_tail(0.0, 0.0, 0.0, Q)[0] == pytest.approx(Z / 8, abs=1e-13)
    for h in (0.3, 1.0, 2.2, 2.99):
        # a wedge with one face through the centre is half the half-space beyond the other
        assert abs(edge_tail(h, 0.0, Q)[0] - slab_tail(h, Q) / 2) < 1e-13
        assert abs(corner_tail(h, 0.7, 0.0, Q)[0] - edge_tail(h, 0.7, Q)[0] / 2) < 1e-13
    assert slab_tail(3.0, Q) == 0 and edge_tail(2.2, 2.2, Q)[0] == 0 and corner_tail(2, 1.8, 1.8, Q)[0] == 0


@pytest.mark.parametrize("lo,hi", [
    ((-0.4, -1.3, -9), (9, 9, 9)),               # edge
    ((-9, -1.7, -9), (9, 9, 2.1)),               # edge, other axes
    ((-0.4, -1.3, -0.8), (9, 9, 9)),             # corner
    ((-1.1, -1.2, -1.3), (0.9, 2.0, 9)),         # five faces cut the ball
    ((-0.6, -2.5, -0.2), (0.5, 0.4, 2.8)),       # a box thinner than the ball: all six
])
def test_kernel_mass_against_nquad(lo, hi):
    """M(x) for x at the origin of a box [lo, hi] (units of R) against adaptive quadrature of
    the truncated kernel over the box ∩ ball: agreement to 1e-13."""
    k = Gaussian(0.37)
    dom = Domain(np.stack([lo, hi], axis=1) * k.width)
    M = dom.kernel_mass(np.zeros(3), k)
    ref = ball_box_mass(lo, hi) / Z
    assert abs(M - ref) < 1e-13


def test_kernel_mass_bulk_faces_corners():
    k = Gaussian(0.5)
    dom = Domain.box(0, 4, 0, 4, 0, 4)
    pts = np.array([[2, 2, 2], [0, 2, 2], [2, 4, 2], [0, 0, 2], [4, 0, 4], [1.5, 1.5, 1.5]])
    M = dom.kernel_mass(pts, k)
    assert M[0] == 1.0 and M[5] == 1.0                 # whole ball inside: exactly 1
    assert abs(M[1] - 0.5) < 1e-15 and abs(M[2] - 0.5) < 1e-15
    assert abs(M[3] - 0.25) < 3e-13 and abs(M[4] - 0.125) < 3e-13
    assert np.isnan(dom.kernel_mass([[-0.1, 2, 2]], k)).all()
    # grid evaluation (product structure) equals point evaluation
    g = cg.Grid([-0.3, -0.2, 3.1], 0.11, (30, 20, 14))
    Mg, dMg = dom.grid_kernel_mass(g, k, gradient=True)
    Mp, dMp = dom.kernel_mass(g.points(), k, gradient=True)
    assert np.array_equal(np.isnan(Mg), ~dom.grid_mask(g))
    assert np.nanmax(np.abs(Mg - Mp)) < 1e-15 and np.nanmax(np.abs(dMg - dMp)) < 1e-14


def test_kernel_mass_gradient():
    """∇M from the face, edge and corner pieces against central differences of M."""
    k = Gaussian(0.7)
    dom = Domain.box(0, 5, -1, 3.5, 0.2, np.inf)
    rng = np.random.default_rng(2)
    pts = np.column_stack([rng.uniform(0.05, 4.95, 400), rng.uniform(-0.95, 3.45, 400),
                           rng.uniform(0.25, 3.0, 400)])
    M, dM = dom.kernel_mass(pts, k, gradient=True)
    e = 1e-5
    for a in range(3):
        s = np.zeros(3)
        s[a] = e
        fd = (dom.kernel_mass(pts + s, k) - dom.kernel_mass(pts - s, k)) / (2 * e)
        assert np.abs(fd - dM[:, a]).max() < 2e-8
    assert np.abs(dM).max() > 0.3


def test_closed_form_products_are_not_exact_near_edges():
    """The closed forms measured in cg/domain.py's notes: the product of per-axis slab masses
    is exact in front of one face and off by 9.6e-4 near an edge, 2.5e-3 near a corner; the
    untruncated erf product is off by 6.6e-3 in front of a face and 1.5e-2 near a corner."""
    k = Gaussian(1.0)
    dom = Domain.box(0, 20, 0, 20, 0, 20)
    g = cg.Grid([0, 0, 0], 0.05, (80, 80, 80))        # the corner region x, y, z ∈ [0, 4]
    M = dom.grid_kernel_mass(g, k)
    x = g.axis(0)
    slab = 1 - (slab_tail(x, Q) + slab_tail(20 - x, Q)) / Z
    P = slab[:, None, None] * slab[None, :, None] * slab[None, None, :]
    e1 = 0.5 * (erf(x / math.sqrt(2)) + erf((20 - x) / math.sqrt(2)))
    E = e1[:, None, None] * e1[None, :, None] * e1[None, None, :]
    face, edge = (slice(None), slice(70, None), slice(70, None)), (slice(None), slice(None), slice(70, None))
    err = {"slab face": np.abs(P - M)[face].max(), "slab edge": np.abs(P - M)[edge].max(),
           "slab corner": np.abs(P - M).max(), "erf face": np.abs(E - M)[face].max(),
           "erf corner": np.abs(E - M).max()}
    print("closed-form errors:", err)
    assert err["slab face"] < 1e-15
    assert 9e-4 < err["slab edge"] < 1e-3 and 2.4e-3 < err["slab corner"] < 2.6e-3
    assert 6e-3 < err["erf face"] < 7e-3 and 1.4e-2 < err["erf corner"] < 1.5e-2


def test_domain_constructors():
    a = Domain.box(0, 1, 2, 3, 4, 5)
    assert a == Domain.box((0, 1, 2, 3, 4, 5)) == Domain.box([[0, 1], [2, 3], [4, 5]])
    assert a == Domain.resolve("0,1,2,3,4,5") == Domain.resolve((0, 1, 2, 3, 4, 5))
    assert Domain.resolve(a) is a and Domain.resolve(None) is None
    open_top = Domain.box(0, 1, 0, 1, 0, None)
    assert open_top.bounds[2, 1] == np.inf
    assert open_top.as_dict()["bounds"][2] == [0.0, None]
    assert a.contains([[0.5, 2.5, 4.5], [1.1, 2.5, 4.5]]).tolist() == [True, False]
    row = {"time": 0.1, "step": 8.0, "xlo_x": -0.4, "xlo_y": 0.0, "xhi_x": 0.45, "ylo_y": -0.5,
           "yhi_y": 0.5, "zlo_z": 0.0, "zhi_z": 0.8, "zhi_x": 0.02}
    w = Domain.from_walls(row)
    assert w.bounds.tolist() == [[-0.4, 0.45], [-0.5, 0.5], [0.0, 0.8]] and w.source == "walls"
    assert Domain.from_walls(row, periodic=(True, False, False)).bounds[0].tolist() == [-np.inf, np.inf]
    del row["zhi_z"]
    assert Domain.from_walls(row).bounds[2, 1] == np.inf
    fr = cg.Frame(positions=np.zeros((1, 3)), velocities=np.zeros((1, 3)), radii=[0.1], masses=[1.0],
                  walls=row)
    assert Domain.resolve("walls", fr) == Domain.from_walls(row)
    for bad in ((1, 0, 0, 1, 0, 1), (0, 1, 0, 1)):
        with pytest.raises(ValueError):
            Domain.box(bad)
    with pytest.raises(ValueError, match="walls"):
        Domain.resolve("walls", cg.Frame(positions=np.zeros((1, 3)), velocities=np.zeros((1, 3)),
                                         radii=[0.1], masses=[1.0]))
    with pytest.raises(ValueError, match="xlo"):
        Domain.resolve("0,1,nope")
    with pytest.raises(ValueError, match="Gaussian"):
        a.kernel_mass([[0.5, 2.5, 4.5]], Lucy(0.1))
    g = cg.Grid([0, 2, 4], 0.25, (5, 4, 4))
    m = a.grid_mask(g)
    assert m.shape == (5, 4, 4) and m[:4].all() and not m[4].any()
