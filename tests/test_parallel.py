"""Dask frames, time averaging and block decomposition give the serial results."""
from pathlib import Path

import numpy as np
import pytest

import cg
from cg.bench import lattice_frame
from cg.blocks import coarse_grain_blocks, split_grid
from cg.fields import coarse_grain
from cg.kernel import Gaussian
from cg.series import SeriesSpec, run_series
from cg.vtk import read_npz, read_pvd

DATA = Path(__file__).parent / "data" / "liggghts" / "iso_random_small" / "post"


def test_split_grid_covers_grid():
    g = cg.Grid([0, 0, 0], 0.5, (7, 4, 9))
    blocks = split_grid(g, (3, 4, 4))
    assert len(blocks) == 3 * 1 * 3
    seen = np.zeros(g.shape, int)
    for sl, sub in blocks:
        seen[sl] += 1
        assert np.allclose(sub.axis(0), g.axis(0)[sl[0]])
        assert np.allclose(sub.axis(2), g.axis(2)[sl[2]])
    assert np.all(seen == 1)


def test_blocks_equal_single_grid():
    fr, ref = lattice_frame(n=10)
    # a few wall contacts on the lower z face
    low = np.flatnonzero(fr.positions[:, 2] < 0.1)[:20]
    pts = fr.positions[low] * [1, 1, 0] + [0, 0, -0.5]
    fr = cg.Frame(positions=fr.positions, velocities=fr.velocities, radii=fr.radii, masses=fr.masses,
                  pair_i=fr.pair_i, pair_j=fr.pair_j, pair_force=fr.pair_force,
                  wall_particle=low, wall_point=pts, wall_force=np.tile([0, 0, 1.0], (20, 1)))
    lo, hi = fr.positions.min(0) - 2, fr.positions.max(0) + 2
    g = cg.Grid(lo, (hi - lo) / 16, (16, 16, 16))
    k = Gaussian(0.9)
    a = coarse_grain(fr, g, k, reference=ref)
    # blocks wider and narrower than the halo (contributors looked up in halo-sized cells)
    for block, n in (((5, 7, 4), 4 * 3 * 4), ((2, 3, 2), 8 * 6 * 8)):
        b = coarse_grain_blocks(fr, g, k, reference=ref, block=block)
        assert b.meta["blocks"] == n
        assert b.meta["reference_step"] == a.meta["reference_step"]
        assert set(a) == set(b)
        for name in a:
            assert np.array_equal(np.isnan(a[name]), np.isnan(b[name])), name
            scale = np.nanmax(np.abs(a[name])) or 1.0
            assert np.nanmax(np.abs(a[name] - b[name])) <= 1e-13 * scale, (block, name)


def _spec(out, **kw):
    fr = next(cg.io.iter_frames(str(DATA / "part.*.dump"), dt=5e-5))
    k = Gaussian(1.5 * fr.mean_diameter())
    g = cg.Grid.slab(fr.bounds().mean(axis=1), k.width / 2, n=20)
    return SeriesSpec(particles=str(DATA / "part.*.dump"), contacts=str(DATA / "contacts.*.dump"),
                      walls=str(DATA / "wallcontacts.*.dump"), dt=5e-5, reference_step=12000,
                      kernel=k.as_dict(), grid=g.as_dict(), out=str(out), **kw)


@pytest.mark.skipif(not DATA.exists(), reason="tests/data/liggghts not present")
def test_dask_two_workers_equal_serial_and_average(tmp_path):
    steps = [12000, 12080]
    serial = run_series(_spec(tmp_path / "serial"), steps, progress=False, average=True)
    par = run_series(_spec(tmp_path / "dask"), steps, workers=2, progress=False, average=True)
    assert serial["written"] == par["written"] == [0, 1]
    for k in (0, 1):
        _, a, _ = read_npz(tmp_path / "serial" / f"cg_{k:05d}.npz")
        _, b, _ = read_npz(tmp_path / "dask" / f"cg_{k:05d}.npz")
        for name in a:
            assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert len(read_pvd(tmp_path / "dask" / "cg.pvd")) == 2
    # the average is TimeAveragedCG's: sums averaged, ratios after, fluctuations about the
    # time mean; other fields the mean of the frames; <field>_std their scatter over the frames
    _, f0, _ = read_npz(tmp_path / "serial" / "cg_00000.npz")
    _, f1, _ = read_npz(tmp_path / "serial" / "cg_00001.npz")
    _, m, meta = read_npz(tmp_path / "dask" / "cg_mean.npz")
    assert meta["frames"] == 2 and "TimeAveragedCG" in meta["rules"]["velocity"]
    rho = 0.5 * (f0["density"] + f1["density"])
    assert np.allclose(m["density"], rho, rtol=1e-14)
    ok = rho > 0
    mom = (np.nan_to_num(f0["density"][..., None] * f0["velocity"])
           + np.nan_to_num(f1["density"][..., None] * f1["velocity"]))
    v = np.divide(mom, 2 * rho[..., None], out=np.zeros_like(mom), where=ok[..., None])
    assert np.allclose(m["velocity"][ok], v[ok], rtol=1e-12)
    rvv = 0.5 * sum(np.nan_to_num(f["density"][..., None] * (f["velocity"] ** 2).sum(-1)[..., None])
                    for f in (f0, f1))[..., 0]
    extra = (rvv - rho * (v ** 2).sum(-1)) / 3          # tr(⟨ρvv⟩ − ρ̄ v̄v̄)/3 ≥ 0
    P = 0.5 * (f0["pressure"] + f1["pressure"]) + extra
    assert np.allclose(m["pressure"][ok], P[ok], rtol=1e-10, atol=1e-9 * np.abs(P[ok]).max())
    assert np.all(extra[ok] >= -1e-12 * np.abs(rvv).max()) and extra[ok].max() > 0
    assert np.allclose(m["strain"], 0.5 * (f0["strain"] + f1["strain"]), rtol=1e-14, equal_nan=True)
    assert np.allclose(m["pressure_std"], 0.5 * np.abs(f0["pressure"] - f1["pressure"]), rtol=1e-6,
                       atol=1e-9 * np.abs(f0["pressure"]).max())
    # resume skips both frames and still averages them
    again = run_series(_spec(tmp_path / "dask"), steps, resume=True, progress=False, average=True)
    assert again["written"] == [] and again["skipped"] == 2
    assert np.allclose(again["mean"]["pressure"], m["pressure"], rtol=1e-14)


@pytest.mark.skipif(not DATA.exists(), reason="tests/data/liggghts not present")
def test_series_with_blocks_equals_plain(tmp_path):
    steps = [12080]
    run_series(_spec(tmp_path / "a"), steps, progress=False)
    run_series(_spec(tmp_path / "b", block=[7, 3, 6]), steps, progress=False)
    _, a, _ = read_npz(tmp_path / "a" / "cg_00000.npz")
    _, b, _ = read_npz(tmp_path / "b" / "cg_00000.npz")
    for name in a:
        scale = np.nanmax(np.abs(a[name])) or 1.0
        assert np.nanmax(np.abs(a[name] - b[name])) <= 1e-12 * scale, name
