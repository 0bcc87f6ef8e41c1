"""Near-wall coarse graining: the material domain (mask, NaN/0 outside), the boundary
corrections (renormalise, linear) on analytic cases, and the standard errors against the
scatter of the fields over many realisations."""
import numpy as np
import pytest

import cg
from cg.blocks import coarse_grain_blocks
from cg.domain import Domain
from cg.fields import SUM_FIELDS, coarse_grain
from cg.kernel import Gaussian, Heaviside, Lucy
from cg.validation import near_wall_errors, walled_lattice  # noqa: F401  (other tests import them here)
from cg.vtk import read_npz, read_vti, write_npz, write_vti

from test_fields import divergence


def test_near_wall_targets():
    """Issue 10's targets on the affinely compressed, jittered lattice in its walled box.

    Measured (n = 12: 1728 spheres, 16³ voxels, 1744 of them within one diameter of a wall):
      none:        density 81.7 % low, displacement 9.4 % of max|u|, F 64 % of max|F|
      renormalise: density 2.1 %,      displacement 9.4 %,            F 64 %
      linear:      density 2.1 %,      displacement 3.9e-15,          F 2.7e-14
    (bulk density error 0.37 % in all three: the 3R-cutoff lattice ripple).
    """
    e = {b: near_wall_errors(b) for b in ("none", "renormalise", "linear")}
    for b, v in e.items():
        print(b, {k: f"{x:.3g}" for k, x in v.items()})
    none, ren, lin = e["none"], e["renormalise"], e["linear"]
    assert none["near_voxels"] > 1000
    # today's errors: what the issue measured (81 %, 9.6 %)
    assert none["density_near"] > 0.75 and none["displacement_near"] > 0.08
    assert none["density_bulk"] < 5e-3
    for v in (ren, lin):
        assert v["density_near"] < 0.03
        assert v["density_bulk"] == none["density_bulk"]          # M = 1 in the bulk: unchanged
    assert ren["displacement_near"] == none["displacement_near"]  # ratio fields unchanged
    assert lin["displacement_near"] < 1e-10 and lin["velocity_near"] < 1e-10   # target 1 %
    assert lin["F_domain"] < 1e-10                                               # target 1e-3


@pytest.mark.parametrize("seed", [1, 2])
def test_near_wall_density_other_jitters(seed):
    e = near_wall_errors("linear", n=10, seed=seed)
    assert e["density_near"] < 0.03 and e["displacement_near"] < 1e-10 and e["F_domain"] < 1e-10


def test_linear_fit_exact_for_general_affine_motion():
    """The linear fit needs no particular geometry: an affine U and V with shear, the domain
    a box inside the sample (particles outside it too), voxels at its corners included."""
    n, d = 10, 1.0
    A = np.array([[0.010, 0.004, -0.002], [0.001, -0.006, 0.003], [0.002, 0.000, 0.008]])
    fr, ref, hi = walled_lattice(n=n, d=d, A=A, Adot=2 * A, jitter=0.1, seed=3)
    k = Gaussian(1.5)
    grid = cg.Grid([1.0, 1.0, 1.0], 0.5, (14, 14, 14))
    dom = Domain.box(1.2, 7.5, 1.0, 8.0, 1.1, 6.9)
    f = coarse_grain(fr, grid, k, reference=ref, domain=dom, boundary="linear")
    inside = f["mask"].astype(bool)
    P = grid.points()
    Fx = A @ np.linalg.inv(np.eye(3) + A)
    Lx = 2 * A @ np.linalg.inv(np.eye(3) + A)                 # V = 2A X₀ = 2A (I + A)⁻¹ X
    assert np.abs(f["deformation_gradient"][inside] - Fx).max() < 1e-10 * np.abs(Fx).max()
    assert np.abs(f["velocity_gradient"][inside] - Lx).max() < 1e-10 * np.abs(Lx).max()
    assert np.abs(f["displacement"][inside] - P[inside] @ Fx.T).max() < 1e-12
    assert np.abs(f["velocity"][inside] - P[inside] @ Lx.T).max() < 1e-12
    assert np.allclose(f["strain_rate"], 0.5 * (f["velocity_gradient"]
                                                + np.swapaxes(f["velocity_gradient"], -1, -2)),
                       equal_nan=True)
    # the fluctuation about the mass-weighted mean velocity: renormalised, as in renormalise
    r = coarse_grain(fr, grid, k, reference=ref, domain=dom, boundary="renormalise",
                     fields=["kinetic_stress", "density", "momentum"])
    for name in r:
        assert np.array_equal(r[name], f[name], equal_nan=True)
    assert f.meta["linear_fit_refused_voxels"] == 0


def test_domain_mask_and_default_fields_unchanged():
    """With a domain and boundary='none' the fields inside are bit for bit those without a
    domain; outside, sums are 0 and ratio fields NaN; mask and metadata record the domain."""
    fr, ref, hi = walled_lattice(n=6, seed=4)
    k = Gaussian(1.0)
    grid = cg.Grid([-1.0, -1.0, -1.0], 0.5, (17, 16, 15))
    plain = coarse_grain(fr, grid, k, reference=ref)
    same = coarse_grain(fr, grid, k, reference=ref, domain=None, boundary="none", stderr=False)
    assert list(same) == list(plain) and "mask" not in same
    for name in plain:
        assert np.array_equal(same[name], plain[name], equal_nan=True)
    dom = Domain.box(0.0, hi[0], 0.0, hi[1], 0.0, hi[2])
    f = coarse_grain(fr, grid, k, reference=ref, domain=dom)
    inside = dom.grid_mask(grid)
    assert f["mask"].dtype == np.uint8 and np.array_equal(f["mask"], inside.astype(np.uint8))
    assert 0 < inside.sum() < inside.size
    for name in plain:
        assert np.array_equal(f[name][inside], plain[name][inside], equal_nan=True)
        out = f[name][~inside]
        assert (np.all(out == 0) if name in SUM_FIELDS else np.all(np.isnan(out))), name
    assert f.meta["domain"]["bounds"] == dom.as_dict()["bounds"]
    assert f.meta["boundary"] == "none" and f.meta["domain_voxels_inside"] == int(inside.sum())
    assert f.meta["n_particles_outside_domain"] == 0
    # the standard errors leave the fields as they are
    s = coarse_grain(fr, grid, k, reference=ref, stderr=True)
    for name in plain:
        assert np.array_equal(s[name], plain[name], equal_nan=True)


def test_options_checked():
    fr, ref, hi = walled_lattice(n=4)
    g = cg.Grid([0, 0, 0], 1.0, (4, 4, 4))
    with pytest.raises(ValueError, match="needs a domain"):
        coarse_grain(fr, g, Gaussian(1.0), boundary="linear")
    with pytest.raises(ValueError, match="boundary must be"):
        coarse_grain(fr, g, Gaussian(1.0), domain="walls", boundary="mirror")
    with pytest.raises(ValueError, match="Gaussian"):
        coarse_grain(fr, g, Lucy(1.0), domain="walls", boundary="renormalise")
    # masks and standard errors work with every kernel
    for k in (Lucy(1.0), Heaviside(1.0)):
        f = coarse_grain(fr, g, k, reference=ref, domain="walls", stderr=True)
        assert "mask" in f and "velocity_stderr" in f and "density_stderr" in f
    f = coarse_grain(fr, g, Gaussian(1.0), fields=["density"], stderr=True,
                     domain="walls", boundary="renormalize")
    assert sorted(f) == ["density", "density_stderr", "mask"] and f.meta["boundary"] == "renormalise"


def test_renormalised_density_with_periodic_axes():
    """A lattice periodic in x and y between walls in z: the domain from the walls is open
    along the periodic axes, and the renormalised density is uniform up to the walls and
    across the periodic faces (3R cutoff ripple and the near-wall midpoint error: 0.5 %)."""
    n, d = 6, 1.0
    g = (np.arange(n) + 0.5) * d
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    box = np.array([[0, n * d]] * 3, float)
    walls = {"zlo_z": 0.0, "zhi_z": n * d, "xlo_x": 0.0, "xhi_x": n * d}
    fr = cg.Frame(positions=X, velocities=np.zeros_like(X), radii=np.full(len(X), 0.5),
                  masses=np.ones(len(X)), box=box, periodic=(True, True, False), walls=walls)
    k = Gaussian(1.5)
    grid = cg.Grid([-1.0, -1.0, 0.0], 0.5, (16, 16, 12))
    f = coarse_grain(fr, grid, k, fields=["density"], domain="walls", boundary="renormalise")
    assert f.meta["domain"]["bounds"] == [[None, None], [None, None], [0.0, 6.0]]
    assert f["mask"].all()
    err = np.abs(f["density"] - 1.0).max()
    raw = coarse_grain(fr, grid, k, fields=["density"])["density"]
    print("periodic x, y; walls in z: renormalised density error", err, "plain", np.abs(raw - 1).max())
    assert err < 0.01 and np.abs(raw - 1).max() > 0.4


def compressed_lattice(n=8, d=1.0, F=1.0):
    """A cubic lattice filling [0, n d]³ in equilibrium under a uniform compressive stress
    σ₀ = −F/d² I: every neighbour pair pushes with F, every face particle is pushed by its
    wall with F at the contact point on the wall plane."""
    g = (np.arange(n) + 0.5) * d
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    idx = np.arange(n ** 3).reshape(n, n, n)
    pi, pj = [], []
    for ax in range(3):
        a, b = [slice(None)] * 3, [slice(None)] * 3
        a[ax], b[ax] = slice(1, None), slice(None, -1)
        pi.append(idx[tuple(a)].ravel())
        pj.append(idx[tuple(b)].ravel())
    pi, pj = np.concatenate(pi), np.concatenate(pj)
    br = X[pi] - X[pj]
    wp, wpt, wf = [], [], []
    for ax in range(3):
        for side, plane in ((0, 0.0), (1, n * d)):
            sel = idx.take(0 if side == 0 else n - 1, axis=ax).ravel()
            pt = X[sel].copy()
            pt[:, ax] = plane
            nrm = np.zeros(3)
            nrm[ax] = 1.0 if side == 0 else -1.0
            wp.append(sel); wpt.append(pt); wf.append(np.tile(F * nrm, (len(sel), 1)))
    return cg.Frame(positions=X, velocities=np.zeros_like(X), radii=np.full(len(X), 0.5 * d),
                    masses=np.ones(len(X)), pair_i=pi, pair_j=pj,
                    pair_force=F * br / np.linalg.norm(br, axis=1)[:, None],
                    wall_particle=np.concatenate(wp), wall_point=np.concatenate(wpt),
                    wall_force=np.concatenate(wf))


def test_contact_stress_uniform_to_the_walls_and_love_weber():
    """σ̃ᶜ = σᶜ/M is σ₀ up to the walls (edges and corners included); t̃_b = [t_b + σ̃ᶜ∇M]/M
    all but vanishes (the wall traction is no longer smeared); ∫_D σ̃ᶜ dV is the Love–Weber sum
    −Σ f⊗l (pairs and walls) up to quadrature, and ∫ M σ̃ᶜ dV = ∫ σᶜ dV exactly.

    Measured (n = 8, R = 1.5 d, L = d/2 with voxel faces on the walls): σ̃ᶜ within 1.2 % of σ₀
    in every voxel (plain: 82 % off), |t̃_b| ≤ 1.2e-3 σ₀/R (plain 0.40 σ₀/R), ∫_D σ̃ᶜ dV
    within 7.1e-3 of the Love–Weber sum (plain, masked to the domain: 37 % short)."""
    n, d, F = 8, 1.0, 1.0
    fr = compressed_lattice(n, d, F)
    lw = -(np.einsum("ni,nj->ij", fr.pair_force, fr.branches())
           + np.einsum("ni,nj->ij", fr.wall_force, fr.positions[fr.wall_particle] - fr.wall_point))
    s0 = F / d ** 2
    assert np.allclose(lw / (n * d) ** 3, -s0 * np.eye(3))
    k = Gaussian(1.5 * d)
    grid = cg.Grid([0, 0, 0], 0.5 * d, (16, 16, 16))
    dom = (0, n * d) * 3
    out = {}
    for b in ("none", "renormalise"):
        f = coarse_grain(fr, grid, k, fields=["contact_stress", "boundary_force"],
                         domain=(0, n * d, 0, n * d, 0, n * d), boundary=b)
        assert f["mask"].all()
        s = f["contact_stress"]
        out[b] = dict(dev=np.abs(s + s0 * np.eye(3)).max() / s0,
                      tb=np.abs(f["boundary_force"]).max() / (s0 / k.width),
                      lw=np.abs(s.sum((0, 1, 2)) * grid.voxel_volume - lw).max() / np.abs(lw).max())
    print(out)
    assert out["none"]["dev"] > 0.8 and out["none"]["tb"] > 0.3
    assert out["renormalise"]["dev"] < 0.015
    assert out["renormalise"]["tb"] < 2e-3
    assert out["renormalise"]["lw"] < 1e-2
    M = Domain.box(dom).grid_kernel_mass(grid, k)
    ren = coarse_grain(fr, grid, k, fields=["contact_stress"], domain=dom, boundary="renormalise")
    raw = coarse_grain(fr, grid, k, fields=["contact_stress"])
    assert np.abs(ren["contact_stress"] * M[..., None, None] - raw["contact_stress"]).max() < 1e-14 * s0


def test_corrected_momentum_balance_at_a_floor():
    """∇·σ̃ + t̃_b + ρ̃g = 0 pointwise for a static column on a floor (the domain z ≥ 0), the
    wall region included.  As in tests/test_fields.py a 5R cutoff keeps the finite-difference
    spikes at the cutoff sphere small.  Measured: 3.5e-4 of max|ρg| plain, 8.6e-5 corrected,
    with |t̃_b| ≤ 0.21 max|ρg| against 5.95 for the smeared t_b."""
    n, r, m, gz = 6, 0.5, 1.0, -9.81
    z = r + 2 * r * np.arange(n)
    X = np.stack([np.zeros(n), np.zeros(n), z], 1)
    i = np.arange(1, n)
    fpair = np.stack([np.zeros(n - 1), np.zeros(n - 1), -(n - i) * m * gz], 1)
    fr = cg.Frame(positions=X, velocities=np.zeros((n, 3)), radii=np.full(n, r), masses=np.full(n, m),
                  pair_i=i, pair_j=i - 1, pair_force=fpair,
                  wall_particle=[0], wall_point=[[0, 0, 0.0]], wall_force=[[0, 0, -n * m * gz]])
    k = Gaussian(0.3, cutoff=5.0)
    h = 0.05
    g = cg.Grid([-1.6, -1.6, -1.6], h, (64, 64, 184))
    zc = g.axis(2)
    inner = zc > 2 * h                     # the stencil stays inside the domain
    for b in ("renormalise", "linear"):
        f = coarse_grain(fr, g, k, fields=["contact_stress", "boundary_force", "density"],
                         domain=(None, None, None, None, 0.0, None), boundary=b)
        res = (divergence(f["contact_stress"], g.spacing) + f["boundary_force"]
               + f["density"][..., None] * [0, 0, gz])
        scale = np.abs(f["density"] * gz).max()
        near = inner & (zc < 0.6)
        assert np.abs(res[2:-2, 2:-2][:, :, inner][:, :, :-2]).max() < 2e-4 * scale
        assert np.abs(res[2:-2, 2:-2][:, :, near]).max() < 2e-4 * scale
        assert np.abs(f["boundary_force"]).max() < 0.3 * scale


def test_blocks_equal_single_grid_with_options():
    fr, ref, hi = walled_lattice(n=6, seed=5)
    rng = np.random.default_rng(6)
    fr.velocities += rng.normal(0, 0.01, fr.velocities.shape)        # something to scatter
    ref.positions += rng.normal(0, 0.01, ref.positions.shape)
    k = Gaussian(1.0)
    grid = cg.Grid([-0.5, -0.5, -0.5], 0.5, (14, 13, 12))
    opts = dict(domain="walls", boundary="linear", stderr=True)
    one = coarse_grain(fr, grid, k, reference=ref, **opts)
    blk = coarse_grain_blocks(fr, grid, k, reference=ref, block=(5, 7, 4), **opts)
    assert sorted(one) == sorted(blk)
    for name in one:
        a, b = one[name], blk[name]
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        scale = max(np.nanmax(np.abs(a)), 1e-300)
        assert np.nanmax(np.abs(a - b)) <= 1e-10 * scale, name
    assert blk.meta["kernel_mass_min"] == one.meta["kernel_mass_min"]
    assert blk.meta["domain_voxels_inside"] == one.meta["domain_voxels_inside"]


def test_mask_and_stderr_through_vti_and_npz(tmp_path):
    fr, ref, hi = walled_lattice(n=5)
    grid = cg.Grid([-0.5, -0.5, -0.5], 0.6, (10, 9, 8))
    f = coarse_grain(fr, grid, Gaussian(1.0), reference=ref, domain="walls", boundary="linear",
                     stderr=True)
    for write, read, name in ((write_vti, read_vti, "f.vti"), (write_npz, read_npz, "f.npz")):
        write(tmp_path / name, grid, f, f.meta)
        g2, back, meta = read(tmp_path / name)
        assert sorted(back) == sorted(f)
        for k in f:
            assert np.array_equal(np.asarray(back[k], float), np.asarray(f[k], float), equal_nan=True), k
        assert meta["boundary"] == "linear" and meta["domain"]["source"] == "walls"
    assert f["mask"].dtype == np.uint8


# --- standard errors ---------------------------------------------------------------------------
def _rms_z(samples, stderrs):
    """rms over realisations, voxels and components of (field − its mean) / stderr."""
    s = np.asarray(samples)
    e = np.asarray(stderrs)
    ok = np.broadcast_to(np.std(s, axis=0) > 0, s.shape)
    z = (s - s.mean(axis=0))[ok] / e[ok]
    return float(np.sqrt(np.mean(z * z) * s.shape[0] / (s.shape[0] - 1)))


def _ratio(samples, stderrs):
    """(estimated / empirical) standard deviation per voxel and component over realisations."""
    emp = np.std(np.asarray(samples), axis=0, ddof=1)
    est = np.sqrt(np.mean(np.asarray(stderrs) ** 2, axis=0))
    ok = emp > 0
    return est[ok] / emp[ok]


@pytest.mark.parametrize("boundary,gradient", [("none", False), ("linear", True)])
def test_stderr_matches_scatter_of_velocity_and_displacement(boundary, gradient):
    """Particles on a jittered lattice (masses 0.5–1.5) carry independent random velocities
    (s = 0.1, 0.2, 0.05 per component) and displacements (s = 0.01); over K realisations the
    scatter of v, u, ε and ε̇ at each voxel of a box corner (faces, edges, bulk) matches the
    standard errors.  linear: the velocities also carry an affine part, which the fit takes
    out of the variance.  Measured with K = 600: the ratio of the standard error to the
    empirical scatter, per voxel and component, has means 0.996–1.014 and extremes 0.93–1.11
    over the four fields and two modes, and the pooled rms of (field − mean)/stderr is
    0.991–1.012.  Here K = 200, where the empirical scatter itself scatters by 1/√(2K) = 5 %
    per voxel (neighbouring voxels are correlated): ratio means within 5 %, extremes within
    [0.7, 1.4], pooled rms z within 5 %."""
    rng = np.random.default_rng(11)
    n, d, K = 9, 1.0, 200
    g = (np.arange(n) + 0.5) * d
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    X = X + rng.uniform(-0.1, 0.1, X.shape)
    N = len(X)
    m = rng.uniform(0.5, 1.5, N)
    k = Gaussian(1.5 * d)
    grid = cg.Grid([0, 0, 0], 0.75 * d, (6, 6, 6))
    A = np.array([[0.01, 0.02, 0], [0, -0.01, 0.005], [0.003, 0, 0.02]]) if gradient else np.zeros((3, 3))
    names = ["velocity", "displacement", "strain", "strain_rate"]
    vals = {f: [] for f in names}
    ses = {f: [] for f in names}
    for _ in range(K):
        V = X @ A.T + rng.normal(0, 0.1, X.shape) * [1.0, 2.0, 0.5]
        U = rng.normal(0, 0.01, X.shape)
        fr = cg.Frame(positions=X, velocities=V, radii=np.full(N, 0.5), masses=m)
        ref = cg.Frame(positions=X - U, velocities=np.zeros_like(X), radii=np.full(N, 0.5), masses=m)
        f = coarse_grain(fr, grid, k, reference=ref, fields=names, domain=(0, n * d) * 3,
                         boundary=boundary, stderr=True)
        for name in names:
            vals[name].append(f[name])
            ses[name].append(f[name + "_stderr"])
    for name in names:
        r = _ratio(vals[name], ses[name])
        z = _rms_z(vals[name], ses[name])
        print(boundary, name, f"mean {r.mean():.3f} min {r.min():.3f} max {r.max():.3f} rms z {z:.3f}")
        assert abs(r.mean() - 1) < 0.05 and abs(z - 1) < 0.05, name
        assert 0.7 < r.min() and r.max() < 1.4, name


def test_stderr_of_contact_stress_and_density():
    """Contact stress: x-neighbour contacts of a lattice with independent random forces
    (mean (1, 0, 0), s = 0.3 per component), so the contact values −f⊗l are independent about
    their mean as the estimate assumes.  Density: Poisson points (independent positions).
    Both over K = 200 realisations, interior voxels, the same tolerances as above.  Measured:
    ratio means 1.013 (stress) and 1.037 (density), extremes 0.90–1.18; with K = 600 (two
    other seeds) the density ratio means are 0.991 and 1.006.  The pooled z is not checked for
    the density: its standard error grows with the local count, so (ρ − ρ̄)/stderr is wider
    than unit (rms 1.05–1.07 at K = 600) even where the variance is right."""
    rng = np.random.default_rng(5)
    n, K = 8, 200
    g = np.arange(n) * 1.0
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    idx = np.arange(n ** 3).reshape(n, n, n)
    pi, pj = idx[1:].ravel(), idx[:-1].ravel()
    k = Gaussian(1.0)
    grid = cg.Grid([2.0, 2.0, 2.0], 0.5, (6, 6, 6))
    sig, sse = [], []
    for _ in range(K):
        fp = rng.normal(0, 0.3, (len(pi), 3)) + [1.0, 0, 0]
        fr = cg.Frame(positions=X, velocities=np.zeros_like(X), radii=np.full(len(X), 0.5),
                      masses=np.ones(len(X)), pair_i=pi, pair_j=pj, pair_force=fp)
        f = coarse_grain(fr, grid, k, fields=["contact_stress", "stress"], stderr=True)
        sig.append(f["contact_stress"])
        sse.append(f["contact_stress_stderr"])
        assert np.array_equal(f["stress_stderr"], f["contact_stress_stderr"])
    sse0 = np.asarray(sse)
    assert np.all(sse0[..., :, 1:] == 0)          # l = (1, 0, 0): only [α, x] fluctuate
    r, z = _ratio(sig, sse), _rms_z(sig, sse)
    print("contact stress", f"mean {r.mean():.3f} min {r.min():.3f} max {r.max():.3f} rms z {z:.3f}")
    assert abs(r.mean() - 1) < 0.05 and abs(z - 1) < 0.05 and 0.7 < r.min() and r.max() < 1.4
    rho, rse = [], []
    box = 12.0
    for _ in range(K):
        N = rng.poisson(box ** 3)
        P = rng.uniform(0, box, (N, 3))
        fr = cg.Frame(positions=P, velocities=np.zeros_like(P), radii=np.full(N, 0.3), masses=np.full(N, 2.0))
        f = coarse_grain(fr, cg.Grid([4.0, 4.0, 4.0], 0.8, (5, 5, 5)), k, fields=["density"], stderr=True)
        rho.append(f["density"])
        rse.append(f["density_stderr"])
    r = _ratio(rho, rse)
    print("density (Poisson)", f"mean {r.mean():.3f} min {r.min():.3f} max {r.max():.3f}")
    assert abs(r.mean() - 1) < 0.05 and 0.7 < r.min() and r.max() < 1.4


def _numpy_fit(rho, gm, q, gq, y2, y0, S2, Q, k2, lin):
    """The formulas of cg.fields._fits_and_errors in vectorised numpy (a reference for the
    compiled per-voxel kernel cg._core._voxel_fit): field, gradient, their standard errors."""
    sym = lambda a: a[..., [0, 3, 4, 3, 1, 5, 4, 5, 2]].reshape(*a.shape[:-1], 3, 3)
    r = rho
    ybar = q / r[..., None]
    F0 = gq / r[..., None, None] - ybar[..., :, None] * gm[..., None, :] / r[..., None, None]
    Q0, Q1, Q2 = Q[..., 0], Q[..., 1:4], sym(Q[..., 4:10])
    var0 = np.maximum(y2 / r[..., None] - (ybar - y0) ** 2, 0.0)
    if lin:
        dbar = k2 * gm / r[..., None]
        C = sym(S2) / r[..., None, None] - dbar[..., :, None] * dbar[..., None, :]
        Ci = np.linalg.inv(C)
        G = k2 * F0 @ Ci
        y = ybar - np.einsum("...ab,...b->...a", G, dbar)
        T1, T2 = k2 * Q1, k2 * k2 * Q2
        o = T1[..., :, None] * dbar[..., None, :]
        Tdd = T2 - o - np.swapaxes(o, -1, -2) + Q0[..., None, None] * dbar[..., :, None] * dbar[..., None, :]
        T0d = T1 - Q0[..., None] * dbar
        dof = r - Q0 / r - np.einsum("...ij,...ji->...", Ci, Tdd) / r
        resid = np.maximum(r[..., None] * (var0 - np.einsum("...ab,...bc,...ac->...a", G, C, G)), 0.0)
        s2 = resid / dof[..., None]
        CT = Ci @ Tdd @ Ci
        fac = (Q0 - 2 * np.einsum("...i,...i->...", T0d, np.einsum("...ij,...j->...i", Ci, dbar))
               + np.einsum("...i,...ij,...j->...", dbar, CT, dbar)) / r ** 2
        yse = np.sqrt(s2 * fac[..., None])
        varG = s2[..., :, None] * (np.diagonal(CT, axis1=-2, axis2=-1) / r[..., None] ** 2)[..., None, :]
    else:
        G, y = F0, ybar
        N = r * r / Q0
        s2 = var0 * (N / (N - 1))[..., None]
        yse = np.sqrt(s2 * (Q0 / r ** 2)[..., None])
        gb = gm / r[..., None]
        c2 = (np.diagonal(Q2, axis1=-2, axis2=-1) - 2 * gb * Q1 + gb * gb * Q0[..., None]) / r[..., None] ** 2
        varG = s2[..., :, None] * c2[..., None, :]
    ve = 0.25 * (varG + np.swapaxes(varG, -1, -2))
    i = np.arange(3)
    ve[..., i, i] = varG[..., i, i]
    return y, G, yse, np.sqrt(ve)


@pytest.mark.parametrize("lin", [False, True])
def test_compiled_voxel_algebra_matches_numpy(lin):
    """cg._core._voxel_fit (one compiled pass over the voxels) equals the same formulas written
    as vectorised numpy, on the channels of a random frame, to 1e-10 relative."""
    from cg import _core

    rng = np.random.default_rng(8)
    n = 300
    X = rng.uniform(0, 5, (n, 3))
    m = rng.uniform(0.5, 1.5, n)
    Y = rng.normal(0, 1, (n, 3)) + X @ rng.normal(0, 0.2, (3, 3))
    y0 = (m @ Y) / m.sum()
    W = np.concatenate([m[:, None], m[:, None] * Y, m[:, None] * (Y - y0) ** 2], axis=1)
    k = Gaussian(0.8)
    grid = cg.Grid([0.5, 0.5, 0.5], 0.5, (8, 8, 8))
    S = _core.point_sums_ext(X, W, 4, grid, k, mom=True, sq=True)
    rho, q, y2 = S[..., 0], S[..., 1:4], S[..., 4:7]
    g = S[..., 7:19].reshape(*grid.shape, 4, 3)
    gm, gq = g[..., 0, :], g[..., 1:, :]
    S2, Q = S[..., 19:25], S[..., 25:35]
    k2 = k.width ** 2 / k.gradient_scale
    got = _core.voxel_fit(rho, np.zeros(grid.shape, bool), gm, q, gq, y2, y0, S2, Q, k2, 1e-8, lin, True)
    ref = _numpy_fit(rho, gm, q, gq, y2, y0, S2, Q, k2, lin)
    for a, b in zip(got, ref):
        assert np.isfinite(a).all()
        assert np.abs(a - b).max() < 1e-10 * np.abs(b).max()


@pytest.mark.parametrize("kernel", [Gaussian(0.7), Lucy(0.7)])
def test_extra_loop_channels_are_the_literal_sums(kernel):
    """The channels the corrections and standard errors add to the compiled loops, against
    the literal sums over particles and segments with the numpy kernels; the base channels
    are bit for bit those of the plain loops."""
    from cg import _core

    rng = np.random.default_rng(9)
    n = 40
    X = rng.uniform(0, 3, (n, 3))
    m = rng.uniform(0.5, 1.5, n)
    W = np.concatenate([m[:, None], m[:, None] * rng.normal(0, 1, (n, 3))], axis=1)
    grid = cg.Grid([0.2, 0.1, 0.3], 0.4, (7, 6, 8))
    S = _core.point_sums_ext(X, W, 2, grid, kernel, mom=True, sq=True)
    assert np.array_equal(S[..., :4 + 6], _core.point_sums(X, W, 2, grid, kernel))
    x = grid.points().reshape(-1, 3)
    d = X[None] - x[:, None]                                   # X_a − x
    phi = kernel.value(np.linalg.norm(d, axis=-1))
    dphi = kernel.gradient(-d)                                  # ∇φ(x − X_a)
    w0 = m[None] * phi
    iu = ([0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2])
    mom = np.einsum("pa,pai,paj->pij", w0, d, d)[:, iu[0], iu[1]]
    Q0 = (w0 * w0).sum(1)
    Q1 = np.einsum("pa,pai->pi", m[None] ** 2 * phi, dphi)
    Q2 = np.einsum("a,pai,paj->pij", m ** 2, dphi, dphi)[:, iu[0], iu[1]]
    lit = np.concatenate([mom, Q0[:, None], Q1, Q2], axis=1)
    got = S[..., 10:].reshape(-1, 16)
    assert np.abs(got - lit).max() < 1e-12 * np.abs(lit).max()
    # segments: Σ ψ and Σ ψ², the zero-length branches (points) included
    p0 = rng.uniform(0, 3, (25, 3))
    l = rng.normal(0, 0.5, (25, 3))
    l[:3] = 0.0
    wt = rng.normal(0, 1, (25, 2))
    C = _core.segment_sums(p0, l, np.concatenate([wt, wt * wt], 1), grid, kernel, sq=True)
    assert np.array_equal(C[..., :2], _core.segment_sums(p0, l, wt, grid, kernel))
    sel = np.arange(0, len(x), 1 if kernel.name == "gaussian" else 9)   # Lucy: slow quadrature
    xs = x[sel]
    psi = np.stack([kernel.line_integral(xs, np.broadcast_to(p, xs.shape), np.broadcast_to(v, xs.shape))
                    for p, v in zip(p0, l)], axis=1)
    tol = 1e-12 if kernel.name == "gaussian" else 1e-8
    for got, ref in ((C[..., 4], psi.sum(1)), (C[..., 5], (psi * psi).sum(1)),
                     (C[..., 2], (psi * wt[:, 0] ** 2).sum(1))):
        assert np.abs(got.reshape(-1)[sel] - ref).max() < tol * np.abs(ref).max()


def test_readme_nearwall_table_is_what_the_code_writes():
    """README's near-wall accuracy table is the output of `python -m cg.validation`."""
    from pathlib import Path

    from cg.validation import accuracy_block, read_block

    readme = (Path(__file__).parent.parent / "README.md").read_text()
    assert read_block(readme, "nearwall-accuracy") == accuracy_block()
