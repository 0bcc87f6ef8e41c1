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
