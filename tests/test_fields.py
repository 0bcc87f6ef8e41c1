"""Physics and exact identities of the coarse-grained fields."""
import math

import numpy as np
import pytest
from scipy.integrate import quad

import cg
import cg.fields
from cg.fields import coarse_grain
from cg.kernel import Gaussian, Heaviside, Lucy


def random_frame(n=60, seed=0, box=4.0, contacts=True):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, box, (n, 3))
    V = rng.normal(0, 1, (n, 3))
    m = rng.uniform(1, 2, n)
    kw = {}
    if contacts:
        i = np.arange(n - 1)
        kw = dict(pair_i=i, pair_j=i + 1, pair_force=rng.normal(0, 1, (n - 1, 3)))
    return cg.Frame(positions=X, velocities=V, radii=np.full(n, 0.3), masses=m, **kw)


def enclosing_grid(frame, kernel, L):
    return cg.Grid.box(frame.bounds(), L, pad=kernel.cutoff + L)


# --- kernels -----------------------------------------------------------------------
@pytest.mark.parametrize("kernel", [Gaussian(0.7), Lucy(0.7), Heaviside(0.7), Gaussian(0.5, cutoff=2.0)])
def test_truncated_kernel_integrates_to_one(kernel):
    total = quad(lambda r: 4 * math.pi * r * r * float(kernel.value(r)), 0, kernel.cutoff,
                 epsabs=1e-14, epsrel=1e-13)[0]
    assert abs(total - 1.0) < 1e-12


def test_gaussian_erf_line_integral_equals_quadrature():
    k = Gaussian(0.8)
    rng = np.random.default_rng(3)
    p = rng.normal(0, 0.5, (40, 3))
    l = rng.normal(0, 0.8, (40, 3))
    x = p + rng.uniform(-0.5, 1.5, (40, 1)) * l + rng.normal(0, 0.9, (40, 3))
    exact = k.line_integral(x, p, l)
    ref = k.line_integral_quad(x, p, l)
    assert np.count_nonzero(ref) > 30              # most points see the segment
    assert np.abs(exact - ref).max() < 1e-10 * k.norm


def test_line_kernel_integrates_to_one():
    """∫ψ dV = 1 for the exact truncated line kernel (cylindrical coordinates about the segment).
    Gauss-Legendre on pieces where ψ is smooth: ρ = c sin θ (no square-root end at ρ = c),
    split where s = √(c² − ρ²) = L/2; in z between the kinks −s, s, L − s, L + s, where the
    cutoff sphere about (ρ, z) meets an end of the branch."""
    k = Gaussian(0.6)
    L = 1.1                                          # branch along z
    c = k.cutoff
    x, w = np.polynomial.legendre.leggauss(48)

    def nodes(a, b):
        return 0.5 * (b - a) * x + 0.5 * (a + b), 0.5 * (b - a) * w

    th_star = math.acos(L / 2 / c)
    pts, wts = [], []
    for th, wt in (nodes(0.0, th_star), nodes(th_star, math.pi / 2)):
        for t, wth in zip(th, wt):
            rho, s = c * math.sin(t), c * math.cos(t)
            cuts = sorted({-s, s, L - s, L + s})
            for a, b in zip(cuts[:-1], cuts[1:]):
                z, wz = nodes(a, b)
                pts.append(np.column_stack([np.full_like(z, rho), np.zeros_like(z), z]))
                wts.append(wz * wth * c * math.cos(t) * 2 * math.pi * rho)
    pts, wts = np.concatenate(pts), np.concatenate(wts)
    n = len(pts)
    psi = k.line_integral(pts, np.zeros((n, 3)), np.broadcast_to([0.0, 0.0, L], (n, 3)))
    total = float(np.dot(psi, wts))
    assert abs(total - 1.0) < 1e-12                 # measured: 6e-15


def test_core_line_integral_matches_reference():
    """The compiled contact loop gives the same ψ as the numpy closed form, per kernel."""
    for k in (Gaussian(0.5), Lucy(0.5), Heaviside(0.5)):
        fr = cg.Frame(positions=[[0.2, 0.1, 0.3], [0.9, 0.4, 0.8]], velocities=np.zeros((2, 3)),
                      radii=[0.4, 0.4], masses=[1, 1], pair_i=[1], pair_j=[0], pair_force=[[0, 0, 1.0]])
        g = cg.Grid([-1.5, -1.5, -1.5], 0.2, (18, 14, 17))
        s = coarse_grain(fr, g, k, fields=["contact_stress"])["contact_stress"]
        pts = g.points().reshape(-1, 3)
        br = fr.branches()[0]
        sel = np.arange(0, len(pts), 7 if k.name == "lucy" else 1)   # Lucy's reference is slow quadrature
        ref = k.line_integral(pts[sel], np.broadcast_to(fr.positions[0], pts[sel].shape),
                              np.broadcast_to(br, pts[sel].shape))
        tol = 1e-12 if k.name != "lucy" else 1e-9       # Lucy: Gauss-Legendre in the core
        szz, szx = s[..., 2, 2].ravel()[sel], s[..., 2, 0].ravel()[sel]
        assert np.count_nonzero(ref) > 50
        assert np.abs(szz + br[2] * ref).max() < tol * k.norm
        assert np.abs(szx + br[0] * ref).max() < tol * k.norm
        assert np.all(s[..., 0, :] == 0.0)


# --- conservation -----------------------------------------------------------------------
def quadrature_errors(L_over_R, R=0.5):
    fr = random_frame()
    k = Gaussian(R)
    g = enclosing_grid(fr, k, L_over_R * R)
    f = coarse_grain(fr, g, k, fields=["density", "momentum", "contact_stress"])
    dV = g.voxel_volume
    mass = f["density"].sum() * dV / fr.masses.sum() - 1
    mom = f["momentum"].sum(axis=(0, 1, 2)) * dV
    mref = (fr.masses[:, None] * fr.velocities).sum(0)
    lw = -np.einsum("ni,nj->ij", fr.pair_force, fr.branches())
    lwg = f["contact_stress"].sum(axis=(0, 1, 2)) * dV
    return (abs(mass), np.abs(mom - mref).max() / np.abs(mref).max(),
            np.abs(lwg - lw).max() / np.abs(lw).max())


def test_mass_momentum_and_love_weber_converge_with_voxel_size():
    """Grid sums equal Σm, Σmv and −Σf⊗l up to the grid's quadrature error, which shrinks with L.

    Measured (60 random particles, R = 0.5): mass 8e-5 / 2e-6 / 4e-7 at L = R/2, R/4, R/8.
    """
    e2, e4, e8 = (quadrature_errors(q) for q in (0.5, 0.25, 0.125))
    print("quadrature errors (mass, momentum, Love-Weber) at L=R/2, R/4, R/8:", e2, e4, e8)
    for a, b, c in zip(e2, e4, e8):
        assert a < 1e-3
        assert c < a
    assert e8[0] < 1e-5


# --- bulk values --------------------------------------------------------------------------
def lattice(n=12, a=1.0, m=1.0):
    g = np.arange(n) * a
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return X, cg.Frame(positions=X, velocities=np.zeros_like(X), radii=np.full(len(X), 0.5 * a),
                       masses=np.full(len(X), m))


def test_bulk_density_of_lattice():
    """ρ = m / a³ in the bulk of a cubic lattice.

    Without truncation the Gaussian lattice sum equals 1/a³ up to exp(−2π²R²/a²) (Poisson
    summation: ~1e-19 here); a cutoff at 3R cuts a ~3 % tail whose lattice sum fluctuates
    with the position of the sphere among the lattice points (measured 0.3 %); at 6R the
    tail is 1e-7."""
    X, fr = lattice(n=16, a=0.9, m=2.0)
    c = X.mean(0)
    g = cg.Grid(c - 0.45, 0.3, (3, 3, 3))
    exact = 2.0 / 0.9 ** 3
    wide = coarse_grain(fr, g, Gaussian(1.35, cutoff=5.0), fields=["density", "volume_fraction"])
    assert np.allclose(wide["density"], exact, rtol=1e-5)
    assert np.allclose(wide["volume_fraction"], 4 / 3 * np.pi * 0.45 ** 3 / 0.9 ** 3, rtol=1e-5)
    k = Gaussian(1.35)
    rho = coarse_grain(fr, g, k, fields=["density"])["density"]
    assert np.allclose(rho, exact, rtol=5e-3)
    # the compiled loop is the literal kernel sum
    pts = g.points().reshape(-1, 3)
    brute = k.value(np.linalg.norm(pts[:, None] - X[None], axis=-1)).sum(1) * 2.0
    assert np.allclose(rho.ravel(), brute, rtol=1e-12)


def test_affine_deformation_gives_eulerian_gradient():
    """X = (I + A) X₀ ⇒ F = A (I + A)⁻¹ in the bulk.

    Measured on a unit lattice, R = 1.5: averaged over one lattice cell the error is 2e-4
    (relative to max |A|); voxel by voxel the 3R truncation leaves a lattice-sum ripple of
    0.9 %, which falls to 4e-4 with a 4R cutoff and 1e-5 with 5R."""
    X0, ref = lattice(n=16)
    A = np.array([[0.010, 0.004, -0.002], [0.001, -0.006, 0.003], [0.002, 0.000, 0.008]])
    X = X0 @ (np.eye(3) + A).T
    fr = cg.Frame(positions=X, velocities=X @ A.T, radii=ref.radii, masses=ref.masses)
    expect = A @ np.linalg.inv(np.eye(3) + A)
    g = cg.Grid(X.mean(0) - 0.5, 0.25, (4, 4, 4))           # one lattice cell
    f = coarse_grain(fr, g, Gaussian(1.5), reference=ref)
    F = f["deformation_gradient"].reshape(-1, 3, 3)
    scale = np.abs(expect).max()
    assert np.abs(F.mean(0) - expect).max() < 1e-3 * scale
    assert np.abs(F - expect).max() < 1e-2 * scale
    assert np.allclose(f["strain"], 0.5 * (f["deformation_gradient"]
                                           + np.swapaxes(f["deformation_gradient"], -1, -2)))
    # velocity V = A X → ∇v = A
    Lv = f["velocity_gradient"].reshape(-1, 3, 3)
    assert np.abs(Lv.mean(0) - A).max() < 1e-3 * scale
    wide = coarse_grain(fr, g, Gaussian(1.5, cutoff=4.0), reference=ref, fields=["deformation_gradient"])
    assert np.abs(wide["deformation_gradient"].reshape(-1, 3, 3) - expect).max() < 1e-3 * scale


def test_rigid_translation_and_uniform_velocity_have_no_strain():
    fr0 = random_frame(n=80, contacts=False)
    shift = np.array([0.3, -0.2, 0.1])
    fr = cg.Frame(positions=fr0.positions + shift, velocities=np.tile([1.0, 2.0, -0.5], (80, 1)),
                  radii=fr0.radii, masses=fr0.masses)
    k = Gaussian(0.6)
    g = enclosing_grid(fr, k, 0.3)
    f = coarse_grain(fr, g, k, reference=fr0)
    ok = np.isfinite(f["strain"][..., 0, 0])
    assert ok.sum() > 1000
    assert np.abs(f["strain"][ok]).max() < 1e-9
    assert np.abs(f["strain_rate"][ok]).max() < 1e-9
    assert np.allclose(f["displacement"][ok], shift, atol=1e-12)
    assert np.allclose(f["velocity"][ok], [1.0, 2.0, -0.5], atol=1e-12)
    # kinetic stress vanishes without fluctuations
    assert np.abs(f["kinetic_stress"]).max() < 1e-9 * np.nanmax(f["density"])


def test_gaussian_gradient_first_moment():
    """∫ y_α ∂_β φ(y) dy = −δ_αβ with the moment-corrected gradient (the uncorrected smooth
    part of a 3R-truncated Gaussian gives only 0.918)."""
    for k in (Gaussian(0.7), Lucy(0.7)):
        g = k.gradient(np.array([[1.0, 0.0, 0.0]]))[0, 0]      # g(r)·r at r = 1 along x
        m = quad(lambda r: -4 * math.pi * r ** 4 / 3 * float(k.gradient(np.array([r, 0, 0]))[0]) / r,
                 0, k.cutoff, epsabs=1e-14, epsrel=1e-13)[0]
        assert g < 0 and abs(m - 1.0) < 1e-10


def test_double_sum_equals_O_N_gradient():
    fr0 = random_frame(n=12, seed=5, box=1.5, contacts=False)
    rng = np.random.default_rng(7)
    U = rng.normal(0, 0.05, (12, 3))
    fr = cg.Frame(positions=fr0.positions + U, velocities=fr0.velocities, radii=fr0.radii,
                  masses=fr0.masses)
    k = Gaussian(0.5)
    g = cg.Grid(fr.positions.mean(0) - 0.6, 0.3, (4, 4, 4))
    f = coarse_grain(fr, g, k, reference=fr0)
    x = g.points().reshape(-1, 3)
    d = x[:, None, :] - fr.positions[None]                      # (P, N, 3)
    phi = k.value(np.linalg.norm(d, axis=-1))                   # (P, N)
    dphi = k.gradient(d)                                        # ∂_β φ_a
    m = fr.masses
    rho = phi @ m
    for name, W in (("deformation_gradient", U), ("velocity_gradient", fr.velocities)):
        diff = W[:, None, :] - W[None, :, :]                    # (a, b, α)
        lit = np.einsum("a,b,abi,paj,pb->pij", m, m, diff, dphi, phi) / rho[:, None, None] ** 2
        assert np.allclose(f[name].reshape(-1, 3, 3), lit, rtol=1e-10, atol=1e-12)


# --- walls and equilibrium -----------------------------------------------------------------
def test_single_particle_on_wall_weinhart():
    """Particle at X pressed on a floor at c: σ = −f⊗(X−c)ψ along c→X, t_b = f φ(x−c)."""
    X = np.array([[0.0, 0.0, 0.5]])
    c = np.array([[0.0, 0.0, 0.0]])
    fw = np.array([[0.0, 0.0, 9.81]])                      # wall pushes the particle up
    fr = cg.Frame(positions=X, velocities=np.zeros((1, 3)), radii=[0.5], masses=[1.0],
                  wall_particle=[0], wall_point=c, wall_force=fw)
    k = Gaussian(0.4)
    g = cg.Grid([-1.3, -1.3, -1.3], 0.1, (26, 26, 32))
    f = coarse_grain(fr, g, k, fields=["contact_stress", "boundary_force", "density"])
    pts = g.points().reshape(-1, 3)
    psi = k.line_integral(pts, np.broadcast_to(c[0], pts.shape), np.broadcast_to(X[0] - c[0], pts.shape))
    assert np.allclose(f["contact_stress"][..., 2, 2].ravel(), -9.81 * 0.5 * psi, atol=1e-13)
    assert np.abs(f["contact_stress"][..., :2, :]).max() == 0
    assert f["contact_stress"][..., 2, 2].min() < 0        # compressive
    phic = k.value(np.linalg.norm(pts - c[0], axis=1))
    assert np.allclose(f["boundary_force"][..., 2].ravel(), 9.81 * phic, atol=1e-13)
    # ∫ t_b dV = total wall force
    assert abs(f["boundary_force"][..., 2].sum() * g.voxel_volume - 9.81) < 1e-3 * 9.81


def divergence(sigma, h):
    """∂_β σ_αβ by fourth-order central differences (valid 2 voxels in from each face)."""
    out = np.zeros(sigma.shape[:-1])
    for b in range(3):
        s = np.moveaxis(sigma[..., b], b, 0)
        d = np.zeros_like(s)
        d[2:-2] = (-s[4:] + 8 * s[3:-1] - 8 * s[1:-3] + s[:-4]) / (12 * h[b])
        out += np.moveaxis(d, 0, b)
    return out


def test_static_column_momentum_balance_near_wall():
    """∇·σ + t_b + ρg = 0 pointwise, the wall region included.

    Finite differences of fields of a 3R-truncated kernel carry O(φ(c)/φ(0)) = 1 % spikes
    where voxels straddle a cutoff sphere; a 5R cutoff (jump 4e-6) tests the identity
    itself."""
    n, r, m, gz = 6, 0.5, 1.0, -9.81
    z = r + 2 * r * np.arange(n)
    X = np.stack([np.zeros(n), np.zeros(n), z], 1)
    i = np.arange(1, n)                        # upper particle of each pair
    # force on the upper particle i from the lower one supports the weight above it
    fpair = np.stack([np.zeros(n - 1), np.zeros(n - 1), -(n - i) * m * gz], 1)
    fr = cg.Frame(positions=X, velocities=np.zeros((n, 3)), radii=np.full(n, r), masses=np.full(n, m),
                  pair_i=i, pair_j=i - 1, pair_force=fpair,
                  wall_particle=[0], wall_point=[[0, 0, 0.0]], wall_force=[[0, 0, -n * m * gz]])
    k = Gaussian(0.3, cutoff=5.0)
    h = 0.05
    g = cg.Grid([-1.6, -1.6, -1.6], h, (64, 64, 184))
    f = coarse_grain(fr, g, k, fields=["contact_stress", "boundary_force", "density"])
    res = divergence(f["contact_stress"], g.spacing) + f["boundary_force"] + f["density"][..., None] * [0, 0, gz]
    scale = np.abs(f["density"] * gz).max()
    inner = (slice(2, -2),) * 3
    assert np.abs(res[inner]).max() < 1e-3 * scale
    # near the wall (z < R) too
    zc = g.axis(2)
    near = (zc > 0.0) & (zc < 0.6)
    assert np.abs(f["boundary_force"][:, :, near]).max() > 0.1 * scale    # the wall term matters here
    assert np.abs(res[2:-2, 2:-2, near]).max() < 1e-3 * scale


def test_compressed_packing_is_compressive():
    X, fr0 = lattice(n=6)
    i, j = [], []
    for a in range(len(X)):
        for b in range(len(X)):
            if np.isclose(np.linalg.norm(X[a] - X[b]), 1.0):
                i.append(a); j.append(b)
    i, j = np.array(i), np.array(j)
    br = X[i] - X[j]
    fr = cg.Frame(positions=X, velocities=np.zeros_like(X), radii=fr0.radii, masses=fr0.masses,
                  pair_i=i, pair_j=j, pair_force=0.5 * br)      # repulsive: along X_i − X_j
    g = cg.Grid(X.mean(0) - 0.25, 0.5, (1, 1, 1))
    f = coarse_grain(fr, g, Gaussian(1.0), fields=["stress", "pressure"])
    assert f["pressure"].item() > 0
    assert np.all(np.diag(f["stress"][0, 0, 0]) < 0)


def test_field_selection_and_errors():
    fr = random_frame(n=10)
    g = cg.Grid([0, 0, 0], 1.0, (2, 2, 2))
    f = coarse_grain(fr, g, Gaussian(1.0), fields="mass")
    assert set(f) == {"density", "momentum", "velocity", "volume_fraction"}
    assert f.meta["kernel"] == "gaussian" and f.meta["cutoff"] == 3.0
    with pytest.raises(ValueError, match="reference"):
        coarse_grain(fr, g, Gaussian(1.0), fields=["strain"])
    with pytest.raises(ValueError, match="unknown field"):
        coarse_grain(fr, g, Gaussian(1.0), fields=["densty"])
    with pytest.raises(ValueError, match="gradient"):
        coarse_grain(fr, g, Heaviside(1.0), fields=["strain_rate"])
    # empty voxels far from all particles: NaN velocity, zero density
    far = cg.Grid([100, 100, 100], 1.0, (1, 1, 1))
    e = coarse_grain(fr, far, Gaussian(1.0), fields=["density", "velocity"])
    assert e["density"].item() == 0 and np.isnan(e["velocity"]).all()


def test_frame_validation():
    with pytest.raises(cg.FrameError, match="non-finite"):
        cg.Frame(positions=[[0, 0, np.nan]], velocities=[[0, 0, 0]], radii=[1], masses=[1])
    with pytest.raises(cg.FrameError, match="outside"):
        cg.Frame(positions=np.zeros((2, 3)), velocities=np.zeros((2, 3)), radii=[1, 1], masses=[1, 1],
                 pair_i=[0], pair_j=[2], pair_force=[[1, 0, 0]])
    with pytest.raises(cg.FrameError, match="shape"):
        cg.Frame(positions=np.zeros((2, 2)), velocities=np.zeros((2, 3)), radii=[1, 1], masses=[1, 1])
    ref = cg.Frame(positions=np.zeros((1, 3)), velocities=np.zeros((1, 3)), radii=[1], masses=[1], ids=[7])
    fr = cg.Frame(positions=np.zeros((1, 3)), velocities=np.zeros((1, 3)), radii=[1], masses=[1], ids=[8])
    with pytest.raises(cg.FrameError, match="id 8"):
        fr.displacements(ref)


@pytest.mark.parametrize("name", cg.fields.ALL_FIELDS)
def test_each_field_alone_equals_full_computation(name):
    fr0 = random_frame(n=30, seed=4)
    fr = cg.Frame(positions=fr0.positions + 0.01, velocities=fr0.velocities, radii=fr0.radii,
                  masses=fr0.masses, pair_i=fr0.pair_i, pair_j=fr0.pair_j, pair_force=fr0.pair_force,
                  wall_particle=[0, 1], wall_point=fr0.positions[:2] - 0.3, wall_force=np.ones((2, 3)))
    g = cg.Grid([0, 0, 0], 0.4, (10, 9, 8))
    full = coarse_grain(fr, g, Gaussian(0.5), reference=fr0)
    one = coarse_grain(fr, g, Gaussian(0.5), reference=fr0, fields=[name])
    assert list(one) == [name]
    assert np.array_equal(one[name], full[name], equal_nan=True)
