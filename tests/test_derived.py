"""Derived fields (cg.derived): invariants, granular temperature, fabric and coordination."""
import numpy as np
import pytest

import cg
from cg.fields import ALL_FIELDS, coarse_grain, resolve_fields
from cg.kernel import Gaussian

from test_boundary import compressed_lattice, walled_lattice
from test_fields import random_frame


def _bulk(grid, lo, hi, margin):
    P = grid.points()
    return np.all((P > lo + margin) & (P < hi - margin), axis=-1)


def test_isotropic_lattice_fabric_coordination_and_invariants():
    """A cubic lattice under σ₀ = −F/d² I: in the bulk Φ = I/3, Z = 6, q = 0 and the three
    principal stresses σ₀."""
    n = 14
    fr = compressed_lattice(n=n)
    k = Gaussian(1.5)
    g = cg.Grid.box([[0, n]] * 3, 0.5)
    f = coarse_grain(fr, g, k, fields=["fabric", "coordination", "deviatoric_stress",
                                       "principal_stress", "principal_directions", "stress"])
    assert list(f) == ["fabric", "coordination", "deviatoric_stress", "principal_stress",
                       "principal_directions", "stress"]
    bulk = _bulk(g, 0.0, float(n), k.cutoff)
    assert bulk.sum() > 100
    assert np.abs(f["fabric"][bulk] - np.eye(3) / 3).max() < 1e-3
    assert np.allclose(np.trace(f["fabric"], axis1=-2, axis2=-1)[np.isfinite(f["coordination"])], 1.0)
    assert np.abs(f["coordination"][bulk] - 6.0).max() < 0.02
    edge = (g.points()[..., 0] < 0.5) & np.isfinite(f["coordination"])
    assert f["coordination"][edge].max() < 5.6                         # fewer neighbours at a face
    s0 = -1.0
    assert np.abs(f["principal_stress"][bulk] - s0).max() < 0.01
    assert np.abs(f["deviatoric_stress"][bulk]).max() < 0.01
    # eigen-decomposition reconstructs σ everywhere
    w, V = f["principal_stress"], f["principal_directions"]
    rec = np.einsum("...ik,...k,...jk->...ij", V, w, V)
    ok = np.isfinite(w).all(-1)
    assert np.abs(rec[ok] - f["stress"][ok]).max() < 1e-10 * np.abs(f["stress"]).max()
    assert np.all(np.diff(w[ok], axis=-1) >= 0)                           # ascending


def test_invariants_are_those_of_the_base_fields():
    fr = random_frame(n=80, seed=3)
    ref = random_frame(n=80, seed=4)
    ref.positions[:] = fr.positions - 0.05 * np.random.default_rng(0).normal(size=fr.positions.shape)
    k = Gaussian(0.7)
    g = cg.Grid.box(fr.bounds(), 0.35)
    base = coarse_grain(fr, g, k, reference=ref, fields=["stress", "strain", "kinetic_stress", "density"])
    d = coarse_grain(fr, g, k, reference=ref, fields=["deviatoric_stress", "volumetric_strain",
                                                        "deviatoric_strain", "granular_temperature"])
    assert set(d) == {"deviatoric_stress", "volumetric_strain", "deviatoric_strain", "granular_temperature"}
    s = base["stress"] - np.trace(base["stress"], axis1=-2, axis2=-1)[..., None, None] / 3 * np.eye(3)
    np.testing.assert_allclose(d["deviatoric_stress"], np.sqrt(1.5 * (s * s).sum((-2, -1))), rtol=1e-12)
    e = base["strain"] - np.trace(base["strain"], axis1=-2, axis2=-1)[..., None, None] / 3 * np.eye(3)
    np.testing.assert_allclose(d["deviatoric_strain"], np.sqrt(2 / 3 * (e * e).sum((-2, -1))),
                               rtol=1e-12, equal_nan=True)
    np.testing.assert_allclose(d["volumetric_strain"], np.trace(base["strain"], axis1=-2, axis2=-1),
                               rtol=1e-12, equal_nan=True)
    T = -np.trace(base["kinetic_stress"], axis1=-2, axis2=-1) / (3 * base["density"])
    np.testing.assert_allclose(d["granular_temperature"], T, rtol=1e-12, equal_nan=True)
    assert np.nanmin(d["granular_temperature"]) >= -1e-12 * np.nanmax(d["granular_temperature"])


def test_granular_temperature_of_alternating_velocities():
    """Neighbours moving at ±v along x about a uniform drift: T = v²/3 in the bulk."""
    fr, ref, hi = walled_lattice(n=12, A=np.zeros((3, 3)), jitter=0.0)
    idx = np.round(fr.positions - 0.5).astype(int)
    sign = np.where(idx.sum(axis=1) % 2 == 0, 1.0, -1.0)
    v = 0.3
    fr.velocities = np.zeros_like(fr.positions)
    fr.velocities[:, 0] = 2.0 + v * sign
    k = Gaussian(1.5)
    g = cg.Grid.box([[0, 12]] * 3, 0.75)
    f = coarse_grain(fr, g, k, fields=["granular_temperature", "velocity"])
    bulk = _bulk(g, 0.0, 12.0, k.cutoff)
    assert np.abs(f["granular_temperature"][bulk] / (v * v / 3) - 1).max() < 0.02
    assert np.abs(f["velocity"][bulk][:, 0] - 2.0).max() < 0.02 * v


def test_derived_fields_only_on_request():
    k = Gaussian(1.0)
    assert not set(resolve_fields(None, True, k)) - set(ALL_FIELDS)
    assert set(resolve_fields("invariants", True, k)) == {
        "deviatoric_stress", "principal_stress", "principal_directions", "volumetric_strain",
        "deviatoric_strain"}
    with pytest.raises(ValueError, match="reference"):
        resolve_fields("volumetric_strain", False, k)
    fr, ref, hi = walled_lattice(n=6)
    g = cg.Grid.slab(fr.positions.mean(0), 0.75, n=6)
    with pytest.raises(ValueError, match="Eulerian fields only"):
        coarse_grain(fr, g, k, reference=ref, fields=["fabric"], description="lagrangian")
    f = coarse_grain(fr, g, k, reference=ref, fields=["volumetric_strain"], description="lagrangian")
    A = np.diag([-0.02, -0.03, -0.01])
    c = (g.shape[0] // 2, 1, g.shape[2] // 2)
    assert f["volumetric_strain"][c] == pytest.approx(np.trace(A), rel=0.05)


def test_to_xarray_dims_of_every_kind_of_field():
    pytest.importorskip("xarray")
    fr = compressed_lattice(n=6)
    g = cg.Grid.box([[0, 6]] * 3, 0.75)
    f = coarse_grain(fr, g, Gaussian(1.5), fields=["density", "stress", "boundary_force",
                                                    "principal_stress", "principal_directions"])
    ds = f.to_xarray()
    assert ds["density"].dims == ("x", "y", "z")
    assert ds["boundary_force"].dims == ("x", "y", "z", "component")
    assert ds["stress"].dims == ("x", "y", "z", "row", "column")
    assert ds["principal_stress"].dims == ("x", "y", "z", "eigen")
    assert ds["principal_directions"].dims == ("x", "y", "z", "component", "eigen")
    assert list(ds["eigen"].values) == [1, 2, 3] and ds["x"].attrs["units"] == "m"
    sel = ds["stress"].sel(row="x", column="x").values
    np.testing.assert_array_equal(sel, f["stress"][..., 0, 0])
    assert ds.attrs["kernel"] == "gaussian" and ds.attrs["grid_shape"] == [8, 8, 8]
