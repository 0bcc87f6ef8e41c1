"""`cg fields` and `cg info` end to end on the real LIGGGHTS dumps in tests/data."""
import json
from pathlib import Path

import numpy as np
import pytest

from cg.cli import main, parse_length
from cg.vtk import read_npz, read_pvd, read_vti

DATA = Path(__file__).parent / "data" / "liggghts" / "iso_random_small" / "post"
pytestmark = pytest.mark.skipif(not DATA.exists(), reason="tests/data/liggghts not present")


def run_fields(out, *extra):
    return main(["fields", "--particles", str(DATA / "part.*.dump"),
                 "--contacts", str(DATA / "contacts.*.dump"),
                 "--walls", str(DATA / "wallcontacts.*.dump"), "--dt", "5e-5", "-q",
                 "-o", str(out), *extra])


def test_fields_on_liggghts_dumps(tmp_path):
    assert run_fields(tmp_path) == 0
    series = read_pvd(tmp_path / "cg.pvd")
    assert [round(t, 6) for t, _ in series] == [0.6, 0.604]
    grid, f, meta = read_vti(tmp_path / "cg_00000.vti")
    assert grid.shape == (50, 3, 50)
    assert meta["kernel"] == "gaussian" and np.isclose(meta["cutoff"], 3 * meta["width"])
    assert "contacts.12000.dump" in meta["source"]
    for name in ("density", "velocity", "displacement", "stress", "contact_stress", "pressure",
                 "strain", "strain_rate", "power_density", "volume_fraction", "boundary_force"):
        assert name in f
    # mass-weighted mean diameter 0.035 m -> R = 1.5 d, L = R / 2
    assert np.isclose(meta["width"], 1.5 * 0.03502, rtol=1e-3)
    assert np.isclose(grid.spacing[0], meta["width"] / 2)
    # centre of a compressed packing: compressive, P of the order of the wall pressure (39.4 kPa)
    P = f["pressure"][25, 1, 25]
    assert 0.8 * 39.4e3 < P < 1.1 * 39.4e3
    assert np.all(np.diag(f["stress"][25, 1, 25]) < 0)
    # the reference frame is the first one: zero displacement there
    assert np.nanmax(np.abs(f["displacement"])) < 1e-12
    g2, f2, _ = read_npz(tmp_path / "cg_00001.npz")
    assert np.nanmax(np.abs(f2["displacement"])) > 0
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["frames"] == 2 and run["width_spec"] == "1.5d"


def test_resume_skips_done_frames(tmp_path):
    assert run_fields(tmp_path, "--fields", "density") == 0
    (tmp_path / "cg_00001.vti").unlink()
    (tmp_path / "cg_00001.npz").unlink()
    before = (tmp_path / "cg_00000.vti").stat().st_mtime_ns
    assert run_fields(tmp_path, "--fields", "density", "--resume") == 0
    assert (tmp_path / "cg_00000.vti").stat().st_mtime_ns == before
    assert (tmp_path / "cg_00001.vti").exists()
    assert len(read_pvd(tmp_path / "cg.pvd")) == 2


def test_box_grid_width_in_metres(tmp_path):
    assert run_fields(tmp_path, "--grid", "box", "--width", "0.04", "--voxel", "0.02",
                      "--pad", "0.12", "--fields", "density,stress") == 0
    grid, f, meta = read_npz(tmp_path / "cg_00000.npz")
    assert meta["width"] == 0.04 and grid.spacing == (0.02, 0.02, 0.02)
    # a full box grid holds all the mass up to the grid's quadrature error
    assert f["density"].sum() * grid.voxel_volume == pytest.approx(10.5218, rel=1e-3)


def test_bad_input_is_one_clear_error(tmp_path, capsys):
    bad = tmp_path / "part.1.dump"
    bad.write_text("ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS ff ff ff\n"
                   "0 1\n0 1\n0 1\nITEM: ATOMS id x y z radius mass\n1 0.5 0.5 0.5 0.1 1\n")
    assert main(["fields", "--particles", str(bad), "-q", "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and err.count("error") == 1
    assert not list((tmp_path / "o").glob("*.vti")) if (tmp_path / "o").exists() else True


def test_info(capsys):
    assert main(["info", str(DATA / "part.12000.dump")]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["kind"] == "custom" and res["frames"] == 1 and "radius" in res["columns"]


def test_parse_length():
    assert parse_length("1.5d", 0.02, "d")[0] == pytest.approx(0.03)
    assert parse_length("0.05", 0.02, "d")[0] == 0.05
    assert parse_length("0.5R", 0.04, "R")[0] == pytest.approx(0.02)
    with pytest.raises(ValueError):
        parse_length("1.5x", 0.02, "d")


def test_paraview_opens_cli_output(tmp_path):
    """`cg fields` on real LIGGGHTS dumps gives a series that ParaView reads, with the values of the npz."""
    import os
    import shutil
    import subprocess

    from test_vtk import PV_SCRIPT

    pvpython = shutil.which("pvpython")
    if pvpython is None:
        pytest.skip("pvpython (ParaView) is not installed: apt-get install paraview python3-paraview")
    assert run_fields(tmp_path) == 0
    grid, f, _ = read_npz(tmp_path / "cg_00001.npz")
    ijk = (25, 1, 25)
    xyz = [grid.axis(a)[ijk[a]] for a in range(3)]
    script = tmp_path / "pv.py"
    script.write_text(PV_SCRIPT)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    res = subprocess.run([pvpython, "--force-offscreen-rendering", str(script), str(tmp_path / "cg.pvd"),
                          json.dumps([xyz])], capture_output=True, text=True, timeout=120, env=env)
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("CGJSON ")]
    assert res.returncode == 0 and line, res.stdout[-2000:] + res.stderr[-2000:]
    out = json.loads(line[-1][len("CGJSON "):])
    assert out["times"] == pytest.approx([0.6, 0.604])
    fr = out["frames"][1]
    for name, ncomp in (("density", 1), ("velocity", 3), ("displacement", 3), ("stress", 9),
                        ("pressure", 1), ("strain", 9), ("strain_rate", 9), ("power_density", 1),
                        ("boundary_force", 3), ("volume_fraction", 1)):
        assert fr["arrays"][name] == ncomp
    pr = fr["probes"][0]
    assert pr["pressure"][0] == pytest.approx(f["pressure"][ijk], rel=1e-12)
    assert pr["stress"] == pytest.approx(f["stress"][ijk].reshape(9).tolist(), rel=1e-12)


def test_yade_frames_through_the_same_cli(tmp_path):
    """The YADE export of the same packing gives the same fields as the LIGGGHTS dumps."""
    ydir = Path(__file__).parent / "data" / "yade" / "iso_liggghts_small" / "post"
    if not ydir.exists():
        pytest.skip("tests/data/yade not present")
    assert main(["fields", "--particles", str(ydir / "frame_*.npz"), "--dt", "5e-5", "-q",
                 "--fields", "density,pressure", "-o", str(tmp_path / "y")]) == 0
    ldir = ydir.parent.parent / "liggghts_iso_random_small" / "post"     # same packing, LIGGGHTS
    assert main(["fields", "--particles", str(ldir / "part.12000.dump.gz"), "--contacts",
                 str(ldir / "contacts.12000.dump.gz"), "--walls", str(ldir / "wallcontacts.12000.dump.gz"),
                 "--dt", "5e-5", "-q", "--fields", "density,pressure", "-o", str(tmp_path / "l")]) == 0
    _, fy, my = read_npz(tmp_path / "y" / "cg_00000.npz")
    _, fl, _ = read_npz(tmp_path / "l" / "cg_00000.npz")
    assert json.loads((tmp_path / "y" / "run.json").read_text())["engine"] == "yade"
    c = (25, 1, 25)
    assert fy["density"][c] == pytest.approx(fl["density"][c], rel=1e-3)
    assert fy["pressure"][c] == pytest.approx(fl["pressure"][c], rel=1e-2)


# --- near-wall options, averaged coordinates, Lagrangian description -------------------
def run_walls(out, *extra):
    return run_fields(out, "--wall-log", str(DATA / "walls.txt"), *extra)


def test_domain_walls_boundary_and_stderr(tmp_path):
    """--domain walls (boundary linear by default) writes the mask and the standard errors,
    records the options, and raises the near-wall density the plain kernel halves."""
    assert run_walls(tmp_path / "c", "--domain", "walls", "--stderr", "--fields",
                     "density,velocity,stress") == 0
    assert run_walls(tmp_path / "p", "--fields", "density") == 0
    grid, f, meta = read_npz(tmp_path / "c" / "cg_00001.npz")
    _, fp, _ = read_npz(tmp_path / "p" / "cg_00001.npz")
    assert meta["options"] == {"domain": "walls", "boundary": "linear", "stderr": True}
    assert meta["boundary"] == "linear" and meta["domain"]["source"] == "walls"
    for name in ("mask", "density_stderr", "velocity_stderr", "stress_stderr"):
        assert name in f
    inside = f["mask"].astype(bool)
    assert 0 < inside.sum() < inside.size
    assert np.all(f["density"][~inside] == 0) and np.isnan(f["velocity"][~inside]).all()
    # the sample's x walls at ±0.103 m: the voxel next to a wall holds about half the kernel
    x = grid.axis(0)
    i = int(np.flatnonzero(inside[:, 1, 25])[0])
    assert fp["density"][i, 1, 25] < 0.7 * fp["density"][25, 1, 25]
    assert f["density"][i, 1, 25] > 0.85 * f["density"][25, 1, 25]
    assert x[i] > meta["domain"]["bounds"][0][0]
    run = json.loads((tmp_path / "c" / "run.json").read_text())
    assert run["options"]["boundary"] == "linear"
    # other options on --resume are refused (the folder holds another series)
    assert run_walls(tmp_path / "c", "--domain", "walls", "--boundary", "renormalise",
                     "--fields", "density,velocity,stress", "--resume") == 2


def test_averaged_coordinates_follow_the_walls(tmp_path):
    """--coordinates z with a wall log: one cell spanning the walls in x and y, each frame's
    own; ∫ρ dz · A holds the mass of the particles (with --pad 3R the profile holds it all)."""
    from cg import io

    assert run_walls(tmp_path, "--coordinates", "z", "--pad", "3R", "--fields",
                     "density,velocity,stress") == 0
    frames = list(io.iter_frames(str(DATA / "part.*.dump"), dt=5e-5,
                                 wall_log=str(DATA / "walls.txt")))
    exts = []
    for k, fr in enumerate(frames):
        grid, f, meta = read_npz(tmp_path / f"cg_{k:05d}.npz")
        assert grid.shape[:2] == (1, 1) and meta["coordinates"] == "z"
        w = fr.walls
        assert grid.origin[0] == pytest.approx(w["xlo_x"]) and grid.spacing[1] == pytest.approx(
            w["yhi_y"] - w["ylo_y"])
        A = grid.spacing[0] * grid.spacing[1]
        assert f["density"].sum() * grid.spacing[2] * A == pytest.approx(fr.masses.sum(), rel=2e-3)
        exts.append(grid.spacing[0])
        assert meta["series_grid"]["shape"] == list(grid.shape)
    assert exts[0] != exts[1]                                   # the walls moved
    # in the domain between the walls, renormalised: outside it 0, inside ρ̃ = ρ/M ≥ ρ
    assert run_walls(tmp_path / "d", "--coordinates", "z", "--pad", "3R", "--fields", "density",
                     "--domain", "walls") == 0
    grid, fd, meta = read_npz(tmp_path / "d" / "cg_00001.npz")
    _, f1, _ = read_npz(tmp_path / "cg_00001.npz")
    assert meta["boundary"] == "linear"
    inside = fd["mask"].astype(bool)
    assert np.all(fd["density"][~inside] == 0) and np.all(fd["density"][inside] >= f1["density"][inside])
    assert run_walls(tmp_path / "g", "--coordinates", "z", "--grid", "slab") == 2


def test_lagrangian_description_cli(tmp_path, capsys):
    assert run_fields(tmp_path / "l", "--description", "lagrangian", "--fields",
                      "density,deformation") == 0
    grid, f, meta = read_npz(tmp_path / "l" / "cg_00001.npz")
    assert meta["description"] == "lagrangian"
    F = f["deformation_gradient"][25, 1, 25]
    assert np.abs(F - np.eye(3)).max() < 0.05 and np.abs(F - np.eye(3)).max() > 0
    assert np.allclose(f["strain"], 0.5 * (f["deformation_gradient"]
                       + np.swapaxes(f["deformation_gradient"], -1, -2)) - np.eye(3), equal_nan=True)
    capsys.readouterr()
    assert run_fields(tmp_path / "s", "--description", "lagrangian") == 2
    assert "Eulerian only" in capsys.readouterr().err


@pytest.mark.parametrize("args,msg", [
    (["--boundary", "linear"], "--boundary linear: needs --domain"),
    (["--domain", "walls"], "--domain walls:"),
    (["--domain", "0,1,0,1,0"], "--domain:"),
    (["--domain", "1,0,0,1,0,1"], "--domain:"),
    (["--coordinates", "q"], "--coordinates:"),
    (["--coordinates", "z", "--kernel", "lucy"], "--coordinates z: averaged coordinates need"),
    (["--coordinates", "z", "--block", "4"], "--coordinates z: not with --block"),
    (["--boundary", "renormalise", "--domain", "0,1,0,1,0,1", "--kernel", "lucy"], "--boundary"),
    (["--description", "lagrangian", "--reference-step", "none", "--fields", "density"],
     "--description lagrangian: needs a reference"),
])
def test_option_errors_are_one_line(tmp_path, capsys, args, msg):
    assert run_fields(tmp_path / "o", *args) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("error") == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").glob("*.vti"))


def test_displacement_velocity(tmp_path):
    """--velocity displacement: v from (X(t+) − X(t−))/(t+ − t−) of the neighbouring dumps
    (here the two frames: a one-sided difference for both), recorded in the metadata."""
    from cg import io

    assert run_fields(tmp_path, "--velocity", "displacement", "--fields", "density,velocity",
                      "--grid", "box", "--pad", "3R") == 0
    f0, f1 = io.iter_frames(str(DATA / "part.*.dump"), dt=5e-5)
    grid, f, meta = read_npz(tmp_path / "cg_00000.npz")
    assert meta["velocity"] == "displacement" and meta["velocity_window"] == pytest.approx([0.6, 0.604])
    assert meta["options"] == {"velocity": "displacement"}
    # the mass-weighted mean of the field is the mean displacement velocity of the particles
    V = (f1.positions - f0.positions[np.argsort(f0.ids)][np.searchsorted(np.sort(f0.ids), f1.ids)]) / 0.004
    p = (f["density"][..., None] * np.nan_to_num(f["velocity"])).sum((0, 1, 2))
    assert p / f["density"].sum() == pytest.approx((f1.masses[:, None] * V).sum(0) / f1.masses.sum(),
                                                   rel=2e-3)
    _, g1, m1 = read_npz(tmp_path / "cg_00001.npz")                          # the same window
    p1 = (g1["density"][..., None] * np.nan_to_num(g1["velocity"])).sum((0, 1, 2))
    assert m1["velocity_window"] == meta["velocity_window"]
    assert p1 / g1["density"].sum() == pytest.approx(p / f["density"].sum(), rel=3e-3)
    assert run_fields(tmp_path / "x", "--velocity", "window") == 2      # no window columns


def test_derived_fields_through_the_cli(tmp_path):
    assert run_fields(tmp_path, "--fields", "pressure,structure,invariants") == 0
    grid, f, meta = read_vti(tmp_path / "cg_00001.vti")
    for name, shape in (("fabric", (3, 3)), ("coordination", ()), ("granular_temperature", ()),
                        ("principal_stress", (3,)), ("deviatoric_stress", ()),
                        ("volumetric_strain", ())):
        assert f[name].shape == grid.shape + shape, name
    c = (25, 1, 25)
    assert 3.5 < f["coordination"][c] < 7.0                   # a dense random packing
    assert np.trace(f["fabric"][c]) == pytest.approx(1.0)
    assert f["principal_stress"][c].max() < 0                 # compressed everywhere inside
    assert f["principal_stress"][c].mean() == pytest.approx(-f["pressure"][c], rel=1e-9)
    assert meta["fields"][:2] == ["pressure", "fabric"]


def test_explicit_grid_bounds_and_shape(tmp_path, capsys):
    """--bounds/--shape: MercuryCG-style explicit grids (voxel centres at lo + (i + ½) h)."""
    assert run_fields(tmp_path / "e", "--bounds=-0.1,0.1,-0.02,0.02,-0.1,0.1", "--shape", "8,1,4",
                      "--fields", "density") == 0
    grid, f, meta = read_npz(tmp_path / "e" / "cg_00000.npz")
    assert grid.shape == (8, 1, 4) and grid.origin == pytest.approx((-0.1, -0.02, -0.1))
    assert grid.spacing == pytest.approx((0.025, 0.04, 0.05))
    assert json.loads((tmp_path / "e" / "run.json").read_text())["grid_kind"] == "explicit"
    # averaged coordinates on an explicit grid: its averaged axes are one cell
    assert run_fields(tmp_path / "z", "--bounds=-0.1,0.1,-0.1,0.1,-0.15,0.15", "--shape", "1,1,12",
                      "--coordinates", "z", "--fields", "density") == 0
    grid, f, meta = read_npz(tmp_path / "z" / "cg_00000.npz")
    assert meta["coordinates"] == "z" and meta["averaged_extent"][0] == pytest.approx([-0.1, 0.1])
    capsys.readouterr()
    for args, msg in ((["--bounds", "0,1,0,1,0,1"], "--bounds: needs --shape"),
                      (["--shape", "2,2,2"], "--shape: needs --bounds"),
                      (["--bounds", "0,1,0,1,0,1", "--shape", "2,2,2", "--grid", "box"],
                       "--grid: not with --bounds"),
                      (["--bounds", "0,1,0,1,0,1", "--shape", "2,0,2"], "--shape:"),
                      (["--bounds", "0,1,0,1,0,1", "--shape", "2,2,2", "--coordinates", "z"],
                       "--shape: with --coordinates z")):
        assert run_fields(tmp_path / "x", *args) == 2
        err = capsys.readouterr().err
        assert msg in err and err.count("error") == 1, (args, err)


def test_netcdf_output_and_xarray(tmp_path):
    """--format netcdf: one .nc per frame that xarray opens with dims, units and the metadata,
    holding the .npz's values; FieldSet.to_xarray gives the same Dataset in memory."""
    xr = pytest.importorskip("xarray")
    from cg.netcdf import read_netcdf

    assert run_fields(tmp_path, "--format", "npz,netcdf", "--fields", "density,velocity,stress",
                      "--domain", "walls", "--wall-log", str(DATA / "walls.txt"), "--stderr") == 0
    assert (tmp_path / "cg_00001.nc").is_file() and not (tmp_path / "cg_00001.vti").exists()
    ds = xr.open_dataset(tmp_path / "cg_00001.nc")
    assert ds["stress"].dims == ("x", "y", "z", "row", "column") and ds["stress"].attrs["units"] == "Pa"
    assert ds["velocity"].dims == ("x", "y", "z", "component") and ds["density"].attrs["units"] == "kg m-3"
    assert ds["velocity_stderr"].attrs["long_name"] == "standard error of velocity"
    assert json.loads(ds.attrs["cg_meta"])["kernel"] == "gaussian" and ds.attrs["width"] > 0
    g, f, meta = read_npz(tmp_path / "cg_00001.npz")
    np.testing.assert_array_equal(ds["stress"].values, f["stress"])
    np.testing.assert_array_equal(ds["x"].values, g.axis(0))
    g2, f2, m2 = read_netcdf(tmp_path / "cg_00001.nc")
    assert g2 == g and m2["step"] == meta["step"] and f2["mask"].dtype == np.uint8
    np.testing.assert_array_equal(f2["mask"], f["mask"])
    ds.close()
    # --resume reads the .nc back and keeps it
    before = (tmp_path / "cg_00000.nc").stat().st_mtime_ns
    assert run_fields(tmp_path, "--format", "npz,netcdf", "--fields", "density,velocity,stress",
                      "--domain", "walls", "--wall-log", str(DATA / "walls.txt"), "--stderr",
                      "--resume") == 0
    assert (tmp_path / "cg_00000.nc").stat().st_mtime_ns == before
    assert run_fields(tmp_path / "bad", "--format", "vtk") == 2


def test_tmin_tmax_select_frames_and_time_average(tmp_path, capsys):
    assert run_fields(tmp_path, "--tmin", "0.602", "--fields", "density,velocity", "--average") == 0
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["steps"] == [12080]
    grid, m, meta = read_npz(tmp_path / "cg_mean.npz")
    _, f, _ = read_npz(tmp_path / "cg_00000.npz")
    np.testing.assert_allclose(m["density"], f["density"], rtol=1e-14)
    assert np.nanmax(m["density_std"]) == 0.0 and meta["frames"] == 1
    capsys.readouterr()
    assert run_fields(tmp_path / "n", "--tmin", "0.7") == 2
    assert "--tmin: no frame between t = 0.7" in capsys.readouterr().err
    assert main(["fields", "--particles", str(DATA / "part.*.dump"), "--tmax", "1", "-q",
                 "-o", str(tmp_path / "d")]) == 2
    assert "--tmax: needs --dt" in capsys.readouterr().err


def test_from_run_json_repeats_a_run(tmp_path, monkeypatch, capsys):
    """--from OUT/run.json: the same series again (input paths made absolute), options given
    now override; the repeat's own run.json records the expanded command."""
    assert run_fields(tmp_path / "a", "--fields", "density,pressure", "--n", "20") == 0
    monkeypatch.chdir(tmp_path)                       # relative paths of the record do not matter
    assert main(["fields", "--from", str(tmp_path / "a" / "run.json"), "-o", "b", "-q"]) == 0
    _, fa, _ = read_npz(tmp_path / "a" / "cg_00001.npz")
    _, fb, mb = read_npz(tmp_path / "b" / "cg_00001.npz")
    assert set(fb) == {"density", "pressure"}
    np.testing.assert_array_equal(fa["pressure"], fb["pressure"])
    assert main(["fields", "--from", str(tmp_path / "a"), "--n", "10", "-o", "c", "-q"]) == 0
    grid, fc, _ = read_npz(tmp_path / "c" / "cg_00000.npz")
    assert grid.shape == (10, 3, 10)
    assert "--n 10" in json.loads((tmp_path / "c" / "run.json").read_text())["command"]
    capsys.readouterr()
    assert main(["fields", "--from", str(tmp_path / "a")]) == 2
    assert "give the new output folder with -o" in capsys.readouterr().err
    assert main(["fields", "--from", str(tmp_path / "nowhere.json"), "-o", "d"]) == 2
    assert "--from:" in capsys.readouterr().err


def test_from_run_json_of_a_shell_run(tmp_path):
    """A run started from the shell records a command that --from reads back."""
    import subprocess
    import sys

    base = [sys.executable, "-m", "cg.cli", "fields", "--particles", str(DATA / "part.*.dump"),
            "--fields", "density", "--n", "12", "-q"]
    r = subprocess.run(base + ["-o", str(tmp_path / "a")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "a" / "run.json").read_text())["command"].startswith("cg fields ")
    r = subprocess.run([sys.executable, "-m", "cg.cli", "fields", "--from", str(tmp_path / "a"),
                        "-o", str(tmp_path / "b"), "-q"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert read_npz(tmp_path / "b" / "cg_00000.npz")[0].shape == (12, 3, 12)
