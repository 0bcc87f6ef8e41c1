"""pipelines.nearwall on an affinely compressed, walled lattice: exact answers known."""
import numpy as np
import pytest

import cg
from cg.kernel import Gaussian
from pipelines import nearwall

from test_boundary import walled_lattice

A = np.diag([-0.03, -0.02, -0.01])


def _setup(n=12):
    fr, ref, hi = walled_lattice(n=n, A=A, jitter=0.05)
    k = Gaussian(1.5)
    c0 = np.full(3, n / 2)
    grid = cg.Grid.slab(c0, 0.75, n=24, thickness=3)        # reference-configuration slab
    return fr, ref, hi, k, grid


def test_profile_variants_of_affine_displacement():
    fr, ref, hi, k, grid = _setup()
    c, L = 0.5 * hi, hi
    var = nearwall.profile_variants(fr, ref, k, grid, "displacement", 0, 0, c, L, 0.2)
    assert set(var) == set(nearwall.VARIANTS)
    ana = lambda x: A[0, 0] / (1 + A[0, 0]) * x                    # noqa: E731  u = A X0, X0 = x/(1+A)
    st, plot = nearwall.variant_errors(var, ana, 0.0, hi[0], 0.91 * k.width, "max", 0.05,
                                       0.5, t=1.0)
    # the linear fit is exact for affine motion up to the walls: no boundary distance at all
    inside = (var["corrected"]["coord"] > 0) & (var["corrected"]["coord"] < hi[0])
    corr = var["corrected"]["cg"][inside]
    assert np.abs(corr - ana(var["corrected"]["coord"][inside])).max() < 1e-12
    assert st["corrected"]["boundary_distance"] == 0.0 and st["corrected"]["mean_abs"] < 1e-12
    # the plain band profile is biased near the walls (the kernel's cut)
    assert st["plain"]["boundary_distance"] > 0.5
    # averaged coordinates with the linear fit of cg.averaged: exact up to the walls too
    x = var["averaged"]["coord"]
    inside = (x > 0) & (x < hi[0])
    assert np.abs(var["averaged"]["cg"][inside] - ana(x[inside])).max() < 1e-12
    assert np.all(np.isfinite(var["averaged"]["stderr"][inside]))
    assert st["averaged"]["boundary_distance"] == 0.0
    assert 0 <= st["averaged"]["within_noise"] <= 1 and st["plain"].get("within_noise") is None
    assert plot["averaged"]["ana"].shape == x.shape


def test_lagrangian_series_of_affine_compression():
    fr, ref, hi, k, grid = _setup()
    frames = [ref, fr]
    steps, times, F, E = nearwall.lagrangian_series(frames, ref, k, grid, np.full(3, 6.0),
                                                    np.full(3, 12.0), 0.4)
    assert np.abs(F[0] - np.eye(3)).max() < 1e-12
    assert np.abs(F[1] - (np.eye(3) + A)).max() < 1e-3
    assert np.abs(E[1] - A).max() < 1e-3
    dV = np.linalg.det(F[1]) - 1
    assert dV == pytest.approx(np.linalg.det(np.eye(3) + A) - 1, rel=2e-2)


def test_promote_swaps_in_the_like_with_like_rows():
    from pipelines.analysis import promote

    m = {"u_x": {"mean_abs": 0.1}, "u_x_averaged": {"mean_abs": 0.01}, "S": {"mean_abs": 0.2}}
    promote(m)
    assert m["u_x"]["mean_abs"] == 0.01 and m["u_x"]["promoted_from"] == "u_x_averaged"
    assert "averaged coordinates" in m["u_x"]["label"] and "u_x_averaged" not in m
    assert m["u_x_slab"] == {"mean_abs": 0.1}
    assert m["S"] == {"mean_abs": 0.2} and "S_instantaneous" not in m     # nothing to swap in


def test_promote_prefers_the_window_velocities_and_names_the_window():
    from pipelines.analysis import promote

    m = {"S": {"mean_abs": 0.2}, "S_window": {"mean_abs": 0.05, "window_s": 0.02},
         "S_displacement": {"mean_abs": 0.08, "window_s": 0.08}}
    promote(m)
    assert m["S"]["promoted_from"] == "S_window" and m["S"]["mean_abs"] == 0.05
    assert "window 20 ms" in m["S"]["label"]
    assert m["S_instantaneous"] == {"mean_abs": 0.2}
    assert m["S_displacement"] == {"mean_abs": 0.08, "window_s": 0.08}     # kept beside, as is


def _with_walls(frame, hi):
    import dataclasses

    w = {"time": 0.0, "step": 0.0}
    for a, ax in enumerate("xyz"):
        w[f"{ax}lo_{ax}"], w[f"{ax}hi_{ax}"] = 0.0, float(hi[a])
    return dataclasses.replace(frame, walls=w)


def test_sample_strain_series_is_the_affine_strain_up_to_the_walls():
    """Affine motion: the whole-sample mean of sym(∂u/∂X), walls' domain and linear fit, is A
    (every voxel up to the walls is exact; without the fit the voxels at the walls are not)."""
    fr, ref, hi, k, grid = _setup()
    ref = _with_walls(ref, np.full(3, 12.0))
    steps, times, E = nearwall.sample_strain_series([fr], ref, k, 0.75)
    np.testing.assert_allclose(E[0], A, atol=1e-10)
    g = cg.Grid.box(nearwall.wall_bounds(ref), 0.75)
    plain = cg.coarse_grain(fr, g, k, reference=ref, fields=["strain"], description="lagrangian")
    assert np.abs(np.nanmean(plain["strain"], axis=(0, 1, 2)) - A).max() > 1e-3


def test_particle_affine_strain_of_a_region():
    """U_y = a y for x < 6, b y beyond: a region's fit gives its own rate, the whole the mean."""
    fr, ref, hi, k, grid = _setup()
    X = ref.positions
    a, b = -0.01, -0.03
    U = np.zeros_like(X)
    U[:, 1] = np.where(X[:, 0] < 6, a, b) * X[:, 1]
    moved = cg.Frame(positions=X + U, velocities=ref.velocities, radii=ref.radii,
                     masses=ref.masses)
    e_left, n_left = nearwall.particle_affine_strain(moved, ref, [[0, 5.9], [0, 12], [0, 12]])
    assert e_left[1] == pytest.approx(a, abs=1e-12) and n_left == 12 ** 3 // 2
    e_all, n_all = nearwall.particle_affine_strain(moved, ref)
    assert e_all[1] == pytest.approx(0.5 * (a + b), abs=2e-4) and n_all == 12 ** 3


def test_promote_takes_the_region_rows_and_keeps_the_rest_beside():
    """ρ and tr ε take the like-with-like-in-region rows (exact bulk densities); the thesis'
    comparisons go to *_as_thesis and the Lagrangian det F − 1 vs ΔV/V0 stays as it is."""
    from pipelines.analysis import promote

    m = {"rho": {"mean_abs": 0.025}, "rho_region": {"mean_abs": 0.001},
         "tr_eps": {"mean_abs": 0.037}, "tr_eps_region": {"mean_abs": 0.017},
         "tr_eps_lagrangian": {"mean_abs": 0.03}}
    promote(m)
    assert m["rho"]["promoted_from"] == "rho_region" and m["rho_as_thesis"] == {"mean_abs": 0.025}
    assert m["tr_eps"]["promoted_from"] == "tr_eps_region" and m["tr_eps"]["mean_abs"] == 0.017
    assert m["tr_eps_as_thesis"] == {"mean_abs": 0.037}
    assert m["tr_eps_lagrangian"] == {"mean_abs": 0.03}
    assert "rho_region" not in m and "tr_eps_region" not in m


def test_u_z_top_from_averaged_coordinates_is_exact_where_the_slab_is_biased():
    """Grav C's row: u_z at the top layer of a settled (linearly compressed in z) lattice.  The
    plain slab kernel also weighs the layers below (they moved less) and nothing above the
    wall, so it under-reads the top layer; averaged coordinates with the walls' linear fit read
    the affine field exactly, and promote() puts that value in the row."""
    from types import SimpleNamespace

    from pipelines import analysis

    n, a = 12, -0.02
    fr, ref, hi = walled_lattice(n=n, A=np.diag([0.0, 0.0, a]), jitter=0.0)
    k = Gaussian(1.5)
    c0 = np.full(3, n / 2)
    grid = cg.Grid.slab(c0, 0.75, n=24, thickness=3)
    z_layer = hi[2] - 0.5 * (1 + a)                    # centres of the top layer
    u_top = a * (n - 0.5)                              # their displacement: u = a Z0
    ctx = SimpleNamespace(read_frames=lambda steps: iter([fr]), reference=ref, kernel=k, grid=grid)
    s = SimpleNamespace(step=[0])
    probe = {"travel": u_top, "z_wall": hi[2], "force_N": 1.0, "t_probe_start": 0.0}
    # the slab's plain band profile at the layer, as _gravity's u_z_top_slab row has it
    f = cg.coarse_grain(fr, grid, k, reference=ref, fields=["displacement"])
    uz = analysis.band_profile(np.asarray(f["displacement"][:, 1, :, 2], float), 2, 0.5 * hi, hi,
                               x=grid.axis(0), z=grid.axis(2))
    ok = np.isfinite(uz)
    plain = float(np.interp(z_layer, grid.axis(2)[ok], uz[ok]))
    m = {"u_z_top": {"mean_abs": abs(plain / u_top - 1), "u_cg": plain}}
    analysis._u_z_top_variants(ctx, s, m, {}, 0, 0.5 * hi, hi, z_layer, probe)
    assert m["u_z_top"]["mean_abs"] > 0.02             # the plain kernel's cut at the wall
    for name in ("averaged", "corrected"):
        assert m[f"u_z_top_{name}"]["u_cg"] == pytest.approx(u_top, rel=1e-9), name
        assert m[f"u_z_top_{name}"]["mean_abs"] < 1e-9
    analysis.promote(m)
    assert m["u_z_top"]["promoted_from"] == "u_z_top_averaged"
    assert m["u_z_top"]["mean_abs"] < 1e-9 and m["u_z_top_slab"]["u_cg"] == plain
    assert "averaged coordinates" in m["u_z_top"]["label"]
    # the consistency check reads the row's own profile, with the slab's value beside it
    prof = {"z": grid.axis(2), "cg": uz, "variants": {}}
    analysis._u_z_top_variants(ctx, s, {}, prof, 0, 0.5 * hi, hi, z_layer, probe)
    analysis.u_z_top_consistency(m, prof, u_top, z_layer, 7)
    up = m["u_z_top_particles"]
    assert up["profile"] == "averaged" and up["n_top_particles"] == 7
    assert abs(up["rel_diff"]) < 1e-9 and abs(up["rel_diff_slab"]) > 0.02
    assert up["u_cg_slab"] == pytest.approx(plain, rel=1e-12)
