"""Averaged coordinates (coordinates='z', 'xz', ...) and the Lagrangian description."""
import math

import numpy as np
import pytest
from scipy.integrate import quad

import cg
from cg.fields import coarse_grain, parse_coordinates
from cg.kernel import AveragedGaussian, Gaussian, Lucy

from test_boundary import walled_lattice


def contact_frame(n=400, seed=1, box=4.0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, box, (n, 3))
    i = np.arange(n - 1)
    wp = np.clip(X[:20] + rng.normal(0, 0.2, (20, 3)), 0.05, box - 0.05)   # inside the extent
    return cg.Frame(positions=X, velocities=rng.normal(0, 1, (n, 3)), radii=np.full(n, 0.3),
                    masses=rng.uniform(1, 2, n), pair_i=i, pair_j=i + 1,
                    pair_force=rng.normal(0, 1, (n - 1, 3)), wall_particle=np.arange(20),
                    wall_force=rng.normal(0, 1, (20, 3)), wall_point=wp)


# --- the kernels ---------------------------------------------------------------------
@pytest.mark.parametrize("kept", [1, 2])
def test_marginal_kernel_is_the_3d_kernel_integrated(kept):
    g = Gaussian(0.8)
    a = AveragedGaussian(g, kept)
    c = g.cutoff
    for r in (0.0, 0.3, 1.1, 2.0, 2.35):
        if kept == 1:   # ∫∫ φ(√(ρ² + r²)) dx dy over the disc, in polar form
            ref = quad(lambda p: 2 * math.pi * p * float(g.value(math.hypot(p, r))),
                       0, math.sqrt(max(c * c - r * r, 0)), epsabs=1e-15, epsrel=1e-12)[0]
        else:
            s = math.sqrt(max(c * c - r * r, 0))
            ref = quad(lambda y: float(g.value(math.hypot(y, r))), -s, s, epsabs=1e-15, epsrel=1e-12)[0]
        assert float(a.value(r)) == pytest.approx(ref, rel=1e-10, abs=1e-15)
    assert float(a.value(c * 1.0001)) == 0.0
    total = (quad(lambda z: float(a.value(abs(z))), -c, c, points=[0])[0] if kept == 1
             else quad(lambda r: 2 * math.pi * r * float(a.value(r)), 0, c)[0])
    assert total == pytest.approx(1.0, abs=1e-10)
    for r in (0.5, 1.6, 2.3):
        e = 1e-6
        num = (float(a.value(r + e)) - float(a.value(r - e))) / (2 * e)
        assert a.gradient(np.array([r, 0.0, 0.0]))[0] == pytest.approx(num, rel=1e-6)


def test_marginal_kernel_extent_and_errors():
    g = Gaussian(0.5)
    assert AveragedGaussian(g, 1, 4.0).value(0.2) == pytest.approx(AveragedGaussian(g, 1).value(0.2) / 4)
    with pytest.raises(ValueError, match="Gaussian"):
        AveragedGaussian(Lucy(0.5), 1)
    with pytest.raises(ValueError, match="1 or 2"):
        AveragedGaussian(g, 3)
    assert parse_coordinates("zx") == ((0, 2), [1])
    for bad in ("", "xxz", "w"):
        with pytest.raises(ValueError, match="coordinates"):
            parse_coordinates(bad)


# --- averaged fields -------------------------------------------------------------------
@pytest.mark.parametrize("coords,avg", [("z", (0, 1)), ("xz", (1,)), ("y", (0, 2))])
def test_averaged_field_is_the_mean_of_the_3d_field(coords, avg):
    """∫ f₃ over the averaged axes / extent = the averaged-coordinates field (midpoint rule over
    a fine grid; its error, set by the kernel's jump at the cutoff, is O(h): 3e-4 at h = R/8)."""
    fr = contact_frame()
    k = Gaussian(0.4)
    bounds = np.array([[0.0, 4.0]] * 3)
    ga = cg.Grid.averaged(bounds, 0.1, coords)
    names = ["density", "momentum", "contact_stress", "boundary_force"]
    fa = coarse_grain(fr, ga, k, fields=names + ["velocity"], coordinates=coords)
    assert fa.meta["coordinates"] == coords and fa.meta["n_particles_in_extent"] == fr.n_particles
    hf = 0.05
    o, sp, sh = list(ga.origin), list(ga.spacing), list(ga.shape)
    for a in avg:
        o[a], sp[a], sh[a] = -1.25, hf, 130
    f3 = coarse_grain(fr, cg.Grid(o, sp, sh), k, fields=names)
    for name in names:
        mean = f3[name].sum(axis=avg, keepdims=True) * hf ** len(avg) / 4.0 ** len(avg)
        assert np.abs(mean - fa[name]).max() < 2e-3 * np.abs(fa[name]).max(), name
    v = fa["momentum"] / fa["density"][..., None]
    np.testing.assert_allclose(fa["velocity"], v, rtol=1e-12)


def test_averaged_sums_equal_the_direct_sum():
    """At a few voxels: Σ m φ̄(z − z_a)/A and −Σ f⊗l ∫ψ̄ over the particles and contacts inside
    the extent (the ones outside it are left out), with the kernel's numpy reference."""
    fr = contact_frame(n=200)
    k = Gaussian(0.4)
    bounds = np.array([[0.5, 3.5], [0.0, 4.0], [0.0, 4.0]])
    ga = cg.Grid.averaged(bounds, 0.2, "z")
    fa = coarse_grain(fr, ga, k, fields=["density", "contact_stress"], coordinates="z")
    ker = AveragedGaussian(k, 1, 3.0 * 4.0)
    X = fr.positions
    inside = (X[:, 0] >= 0.5) & (X[:, 0] <= 3.5)
    # pair branches (from X_b to X_a) and wall segments (from the contact point to the centre)
    l = np.concatenate([fr.branches(), X[fr.wall_particle] - fr.wall_point])
    start = np.concatenate([X[fr.pair_j], fr.wall_point])
    force = np.concatenate([fr.pair_force, fr.wall_force])
    mid = start + 0.5 * l
    cin = (mid[:, 0] >= 0.5) & (mid[:, 0] <= 3.5)
    assert 0 < cin.sum() < len(cin)
    for kz in (0, 5, 11, 19):
        z = ga.axis(2)[kz]
        rho = np.sum(fr.masses[inside] * ker.value(np.abs(z - X[inside, 2])))
        assert fa["density"][0, 0, kz] == pytest.approx(rho, rel=1e-12)
        p0 = start[cin]
        lz = np.zeros_like(l[cin]); lz[:, 2] = l[cin, 2]
        pz = np.zeros_like(p0); pz[:, 2] = p0[:, 2]
        x = np.tile([0.0, 0.0, z], (len(pz), 1))
        psi = ker.line_integral(x, pz, lz)
        sig = -np.einsum("n,ni,nj->ij", psi, force[cin], l[cin])
        np.testing.assert_allclose(fa["contact_stress"][0, 0, kz], sig, rtol=2e-6,
                                   atol=2e-6 * np.abs(sig).max())


def test_averaged_profile_of_an_affine_lattice():
    """u_x(x) and ρ(x) across a walled, affinely compressed lattice: in the bulk u_x = A_xx x₀
    and ρ the lattice density; renormalised in the domain, ρ holds up to the walls."""
    A = np.diag([-0.03, -0.02, -0.01])
    fr, ref, hi = walled_lattice(n=12, A=A, jitter=0.05)
    k = Gaussian(1.5)
    bounds = np.stack([np.zeros(3), hi], axis=1)
    g = cg.Grid.averaged(bounds, 0.375, "x")
    rho0 = fr.n_particles / np.prod(hi)
    f = coarse_grain(fr, g, k, reference=ref, fields=["density", "displacement"], coordinates="x")
    x = g.axis(0)
    bulk = (x > k.cutoff) & (x < hi[0] - k.cutoff)
    X0 = x / (1 + A[0, 0])
    ux = f["displacement"][:, 0, 0, 0]
    assert np.abs(ux[bulk] - A[0, 0] * X0[bulk]).max() < 1e-3 * abs(A[0, 0]) * hi[0]
    assert np.abs(f["density"][bulk, 0, 0] / rho0 - 1).max() < 5e-3
    fr_ = coarse_grain(fr, g, k, reference=ref, fields=["density"], coordinates="x",
                       domain="walls", boundary="renormalise")
    assert np.abs(f["density"][:, 0, 0] / rho0 - 1).max() > 0.3           # plain: halved at the walls
    assert np.abs(fr_["density"][:, 0, 0] / rho0 - 1).max() < 0.03
    assert fr_.meta["domain"]["bounds"][1] == [None, None]                  # averaged axes open


@pytest.mark.parametrize("coords", ["x", "xz"])
def test_averaged_linear_fit_exact_to_the_walls(coords):
    """boundary='linear' in averaged coordinates (cg.averaged): u, v and their gradients exact
    for motion affine in the kept axes, in every voxel of the domain, with zero standard error
    for the exactly fitted component."""
    A = np.diag([-0.03, -0.02, -0.01])
    if coords == "xz":
        A[0, 2], A[2, 0] = 0.005, 0.004
    fr, ref, hi = walled_lattice(n=12, A=A, jitter=0.05)
    g = cg.Grid.averaged(np.stack([np.zeros(3), hi], 1), 0.375, coords)
    f = coarse_grain(fr, g, Gaussian(1.5), reference=ref, coordinates=coords, domain="walls",
                     boundary="linear", stderr=True,
                     fields=["displacement", "deformation_gradient", "velocity", "strain_rate"])
    F = np.eye(3) + A
    X0 = np.linalg.solve(F, g.points().reshape(-1, 3).T).T.reshape(g.points().shape)
    grad = A @ np.linalg.inv(F)                     # ∂u/∂x of u = A X0
    kept = [0] if coords == "x" else [0, 2]
    comps = kept                                    # components affine in the kept axes alone
    u = f["displacement"]
    assert not np.isnan(u).any()
    assert np.abs(u[..., comps] - (X0 @ A.T)[..., comps]).max() < 1e-12
    assert np.abs(f["deformation_gradient"][..., comps, :][..., kept]
                  - grad[np.ix_(comps, kept)]).max() < 1e-12
    assert np.abs(f["velocity"][..., comps] - (X0 @ A.T)[..., comps]).max() < 1e-12
    assert np.abs(f["displacement_stderr"][..., comps]).max() < 1e-8
    plain = coarse_grain(fr, g, Gaussian(1.5), reference=ref, coordinates=coords, domain="walls",
                         boundary="renormalise", fields=["displacement"])
    assert np.nanmax(np.abs(plain["displacement"][..., 0] - (X0 @ A.T)[..., 0])) > 1e-3


def test_averaged_linear_fit_stderr_matches_scatter():
    """iid velocity noise (σ = 1) on an affine field: the fit's standard error against the
    scatter of the fitted profile over K realisations, per voxel, at the walls too."""
    fr, ref, hi = walled_lattice(n=8, A=np.diag([-0.02, 0.0, 0.0]), jitter=0.05)
    g = cg.Grid.averaged(np.stack([np.zeros(3), hi], 1), 0.5, "x")
    rng = np.random.default_rng(3)
    K, vals, ses = 200, [], []
    V0 = fr.velocities.copy()
    for _ in range(K):
        fr.velocities = V0 + rng.normal(0, 1, V0.shape)
        f = coarse_grain(fr, g, Gaussian(1.5), coordinates="x", domain="walls", boundary="linear",
                         stderr=True, fields=["velocity", "strain_rate"])
        vals.append(f["velocity"][:, 0, 0, 0])
        ses.append(f["velocity_stderr"][:, 0, 0, 0])
    ratio = np.mean(ses, axis=0) / np.std(vals, axis=0, ddof=1)
    assert 0.85 < ratio.min() and ratio.max() < 1.15, ratio
    assert abs(ratio.mean() - 1) < 0.05


def test_averaged_coordinates_refused_cleanly():
    fr = contact_frame(n=50)
    bounds = np.array([[0.0, 4.0]] * 3)
    g3 = cg.Grid.box(bounds, 0.5)
    with pytest.raises(ValueError, match="one cell along"):
        coarse_grain(fr, g3, Gaussian(0.4), fields=["density"], coordinates="z")
    g = cg.Grid.averaged(bounds, 0.5, "z")
    with pytest.raises(ValueError, match="Gaussian"):
        coarse_grain(fr, g, Lucy(0.4), fields=["density"], coordinates="z")
    assert g.shape[:2] == (1, 1) and g.spacing[0] == 4.0


# --- Lagrangian description ---------------------------------------------------------------
def _lattice():
    A = np.diag([-0.03, 0.02, -0.05])
    A[0, 2] = 0.01
    fr, ref, hi = walled_lattice(n=14, A=A, jitter=0.05)
    return fr, ref, A


def test_lagrangian_deformation_gradient_of_affine_motion():
    """Kernels at X: F = I + A and ε = sym A (so ε_ii = (L − L0)/L0) in the bulk, while the
    Eulerian displacement gradient is I − F⁻¹ (the two differ at second order)."""
    fr, ref, A = _lattice()
    k = Gaussian(1.5)
    gL = cg.Grid.slab(ref.positions.mean(0), 0.75, n=8)
    gE = cg.Grid.slab(fr.positions.mean(0), 0.75, n=8)
    fL = coarse_grain(fr, gL, k, reference=ref, description="lagrangian",
                      fields=["deformation_gradient", "strain", "density", "strain_rate"])
    fE = coarse_grain(fr, gE, k, reference=ref, fields=["deformation_gradient"])
    F = np.eye(3) + A
    assert np.abs(fL["deformation_gradient"] - F).max() < 1e-3
    assert np.abs(fL["strain"] - 0.5 * (A + A.T)).max() < 1e-3
    assert np.abs(fL["strain_rate"] - 0.5 * (A + A.T)).max() < 1e-3        # V = A X₀
    assert np.abs(fL["density"] - 1.0).max() < 1e-2                       # reference density
    assert np.abs(fE["deformation_gradient"] - (np.eye(3) - np.linalg.inv(F))).max() < 1e-3
    assert np.abs(fE["deformation_gradient"] - A).max() > 2e-3
    assert fL.meta["description"] == "lagrangian"
    dV = np.linalg.det(fL["deformation_gradient"]) - 1
    assert np.abs(dV - (np.linalg.det(F) - 1)).max() < 2e-3


def test_lagrangian_linear_fit_is_exact_to_the_walls():
    fr, ref, A = _lattice()
    g = cg.Grid.box([[0, 14]] * 3, 0.75)
    f = coarse_grain(fr, g, Gaussian(1.5), reference=ref, description="lagrangian",
                     fields=["deformation_gradient", "displacement"], domain=(0, 14, 0, 14, 0, 14),
                     boundary="linear")
    assert np.nanmax(np.abs(f["deformation_gradient"] - (np.eye(3) + A))) < 1e-12
    assert np.nanmax(np.abs(f["displacement"] - g.points() @ A.T)) < 1e-12


def test_lagrangian_refusals():
    fr, ref, A = _lattice()
    g = cg.Grid.slab(ref.positions.mean(0), 0.75, n=4)
    with pytest.raises(ValueError, match="Eulerian fields only"):
        coarse_grain(fr, g, Gaussian(1.5), reference=ref, fields=["stress"], description="lagrangian")
    with pytest.raises(ValueError, match="reference"):
        coarse_grain(fr, g, Gaussian(1.5), fields=["density"], description="lagrangian")
    with pytest.raises(ValueError, match="eulerian or lagrangian"):
        coarse_grain(fr, g, Gaussian(1.5), reference=ref, fields=["density"], description="material")
