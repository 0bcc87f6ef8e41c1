"""Output layer: .vti / .npz / .pvd, series resume, atomic writes, ParaView read-back."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time as _time
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from cg.grid import Grid
from cg import vtk as cgvtk
from cg.vtk import (
    SeriesWriter,
    atomic_path,
    read_npz,
    read_pvd,
    read_vti,
    write_npz,
    write_pvd,
    write_vti,
)

# non-cubic grid, anisotropic spacing, origin off zero (lower corner of the box)
ORIGIN = (-1.0, 2.0, 0.5)
SPACING = (0.1, 0.25, 0.4)
SHAPE = (4, 3, 5)


def make_grid(shape=SHAPE):
    return Grid(ORIGIN, SPACING, shape)


def rho(x, y, z):
    return 1.0 + x + 10.0 * y + 100.0 * z


def vel(x, y, z):
    return np.stack([x, -2.0 * y, 3.0 * z + 0.5], axis=-1)


def sig(x, y, z):
    """Non-symmetric on purpose (σ_xy ≠ σ_yx) so that row-major order is tested."""
    x, y, z = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(z, float))
    a = np.arange(3)[:, None]
    b = np.arange(3)[None, :]
    comp = 1000.0 * (10 * a + b + 1)  # xx=1000, xy=2000, xz=3000, yx=11000 …
    return comp + (x + 2.0 * y + 4.0 * z)[..., None, None]


def make_fields(grid, nan=True):
    p = grid.points()
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    f = {"density": rho(x, y, z), "velocity": vel(x, y, z), "stress": sig(x, y, z)}
    if nan:
        f["velocity"][1, 2, 3] = np.nan  # e.g. velocity where density is zero
    return f


META = {
    "kernel": "gaussian",
    "width": 0.0025,
    "cutoff": 3.0,
    "time": 0.125,
    "step": 25000,
    "source_files": ["dump.0.liggghts", "contacts.0.liggghts"],
    "units": {"stress": "Pa", "density": "kg/m³", "length": "m"},
    "conventions": "tension positive",
}


def centre(i, j, k):
    """Voxel centre written out by hand (not via Grid) for the coordinate checks."""
    return (
        ORIGIN[0] + (i + 0.5) * SPACING[0],
        ORIGIN[1] + (j + 0.5) * SPACING[1],
        ORIGIN[2] + (k + 0.5) * SPACING[2],
    )


PROBES = [(0, 0, 0), (3, 0, 2), (1, 2, 4), (2, 1, 0), (3, 2, 4)]


# ----------------------------------------------------------------------------
# .vti
# ----------------------------------------------------------------------------
def test_vti_values_land_at_their_coordinates(tmp_path):
    """Read the file with plain pyvista (not read_vti): point coordinates and values agree."""
    import pyvista as pv

    g = make_grid()
    meta = dict(META, grid=g.as_dict())
    write_vti(tmp_path / "f.vti", g, make_fields(g), meta)
    mesh = pv.read(tmp_path / "f.vti")

    assert tuple(mesh.dimensions) == SHAPE
    np.testing.assert_allclose(mesh.spacing, SPACING)
    np.testing.assert_allclose(mesh.origin, centre(0, 0, 0))  # image origin = first voxel centre
    assert mesh.n_points == 4 * 3 * 5
    assert set(mesh.point_data.keys()) == {"density", "velocity", "stress"}
    assert mesh.point_data["density"].ndim == 1
    assert mesh.point_data["velocity"].shape == (60, 3)
    assert mesh.point_data["stress"].shape == (60, 9)

    for i, j, k in PROBES:
        c = centre(i, j, k)
        pid = mesh.find_closest_point(c)
        assert pid == i + 4 * (j + 3 * k)  # VTK order: x fastest
        np.testing.assert_allclose(mesh.points[pid], c, atol=1e-12)
        np.testing.assert_allclose(mesh.point_data["density"][pid], rho(*c), rtol=1e-12)
        v = mesh.point_data["velocity"][pid]
        np.testing.assert_allclose(v, vel(*c), rtol=1e-12)
        s = mesh.point_data["stress"][pid]
        np.testing.assert_allclose(s, sig(*c).reshape(9), rtol=1e-12)
        # explicit component names: xy is index 1, yx index 3
        assert s[1] == pytest.approx(2000.0 + c[0] + 2 * c[1] + 4 * c[2])
        assert s[3] == pytest.approx(11000.0 + c[0] + 2 * c[1] + 4 * c[2])

    # the NaN voxel
    pid = mesh.find_closest_point(centre(1, 2, 3))
    assert np.isnan(mesh.point_data["velocity"][pid]).all()
    assert np.isfinite(mesh.point_data["density"]).all()


@pytest.mark.parametrize("shape", [SHAPE, (6, 1, 2), (1, 1, 1)])
def test_vti_round_trip(tmp_path, shape):
    g = make_grid(shape)
    f = make_fields(g, nan=shape == SHAPE)
    f["mask"] = (f["density"] > f["density"].mean()).astype(np.int32)
    f["phi32"] = f["density"].astype(np.float32)
    write_vti(tmp_path / "f.vti", g, f, META)
    g2, f2, m2 = read_vti(tmp_path / "f.vti")
    assert g2.shape == g.shape
    np.testing.assert_allclose(g2.origin, g.origin, atol=1e-12)
    np.testing.assert_allclose(g2.spacing, g.spacing, atol=1e-12)
    assert set(f2) == set(f)
    for name, a in f.items():
        assert f2[name].shape == a.shape, name
        assert f2[name].dtype == a.dtype, name
        np.testing.assert_array_equal(f2[name], a)  # bit-exact, NaN == NaN
    assert m2 == META


def test_vti_field_data_metadata(tmp_path):
    import pyvista as pv

    g = make_grid()
    meta = dict(META, grid=g, flag=True, matrix=np.eye(3), nothing=None)
    write_vti(tmp_path / "f.vti", g, make_fields(g), meta)
    fd = pv.read(tmp_path / "f.vti").field_data
    # strings → string arrays, numbers → numeric arrays, nested dicts flattened
    assert list(fd["kernel"]) == ["gaussian"]
    assert fd["kernel"].dtype.kind == "U"
    assert fd["width"].dtype.kind == "f" and fd["width"][0] == 0.0025
    assert fd["step"].dtype.kind == "i" and fd["step"][0] == 25000
    assert list(fd["source_files"]) == META["source_files"]
    assert list(fd["units.density"]) == ["kg/m³"]
    np.testing.assert_allclose(fd["grid.origin"], ORIGIN)
    np.testing.assert_allclose(fd["grid.spacing"], SPACING)
    assert list(fd["grid.shape"]) == list(SHAPE)
    assert fd["flag"][0] == 1
    np.testing.assert_array_equal(fd["matrix"], np.eye(3).ravel())
    # the JSON copy is complete
    cg_meta = json.loads(str(fd["cg_meta"][0]))
    assert cg_meta["grid"] == g.as_dict()
    assert cg_meta["units"] == META["units"]
    assert cg_meta["matrix"] == np.eye(3).tolist()
    assert cg_meta["nothing"] is None
    assert read_vti(tmp_path / "f.vti")[2] == cg_meta


def test_bad_fields_rejected(tmp_path):
    g = make_grid()
    with pytest.raises(ValueError, match="shape"):
        write_vti(tmp_path / "a.vti", g, {"density": np.zeros((3, 4, 5))}, {})
    with pytest.raises(ValueError, match="reserved"):
        write_npz(tmp_path / "a.npz", g, {"grid_shape": np.zeros(SHAPE)}, {})
    with pytest.raises(ValueError, match="reserved"):
        write_vti(tmp_path / "a.vti", g, {"cg_meta": np.zeros(SHAPE)}, {})
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------
# .npz
# ----------------------------------------------------------------------------
def test_npz_round_trip(tmp_path):
    g = make_grid()
    f = make_fields(g)
    write_npz(tmp_path / "f.npz", g, f, dict(META, grid=g))
    with np.load(tmp_path / "f.npz") as z:
        assert set(z.files) == {"density", "velocity", "stress", "grid_origin", "grid_spacing",
                                "grid_shape", "meta_json"}
        assert z["stress"].shape == SHAPE + (3, 3)
        np.testing.assert_allclose(z["grid_origin"], ORIGIN)
    g2, f2, m2 = read_npz(tmp_path / "f.npz")
    assert g2 == g
    for name, a in f.items():
        np.testing.assert_array_equal(f2[name], a)
    assert np.isnan(f2["velocity"][1, 2, 3]).all()
    assert m2 == dict(META, grid=g.as_dict())
    # values at a coordinate, through the grid read back
    i, j, k = 3, 0, 2
    c = (g2.axis(0)[i], g2.axis(1)[j], g2.axis(2)[k])
    np.testing.assert_allclose(c, centre(i, j, k))
    assert f2["density"][i, j, k] == pytest.approx(rho(*c))
    np.testing.assert_allclose(f2["stress"][i, j, k], sig(*c))


# ----------------------------------------------------------------------------
# .pvd
# ----------------------------------------------------------------------------
def test_write_pvd(tmp_path):
    entries = [(0.0, "cg_00000.vti"), (0.1, "cg_00001.vti"), (1.0 / 3.0, "sub/cg_00002.vti")]
    write_pvd(tmp_path / "s.pvd", entries)
    root = ET.parse(tmp_path / "s.pvd").getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    ds = root.findall("./Collection/DataSet")
    assert [d.get("file") for d in ds] == [e[1] for e in entries]
    assert [float(d.get("timestep")) for d in ds] == [e[0] for e in entries]  # exact repr
    assert read_pvd(tmp_path / "s.pvd") == entries
    # absolute names become relative to the pvd
    write_pvd(tmp_path / "t.pvd", [(2.0, tmp_path / "x" / "a.vti")])
    assert read_pvd(tmp_path / "t.pvd") == [(2.0, "x/a.vti")]


# ----------------------------------------------------------------------------
# series + resume
# ----------------------------------------------------------------------------
def _frame_fields(g, n):
    f = make_fields(g)
    f["density"] = f["density"] + n
    return f


def test_series_writer_and_resume(tmp_path):
    g = make_grid()
    times = {n: 0.5 * n + 0.01 for n in range(6)}
    # first run: frames 0..2, then "crash" (no close, no context exit)
    w = SeriesWriter(tmp_path, "cg", pvd_each_frame=False)
    for n in range(3):
        assert not w.done(n)
        paths = w.write(n, times[n], g, _frame_fields(g, n), META | {"time": times[n], "step": n})
        assert [p.name for p in paths] == [f"cg_{n:05d}.vti", f"cg_{n:05d}.npz"]
        assert w.done(n)
    assert not (tmp_path / "cg.pvd").exists()
    del w

    # resumed run: skips done frames, writes the rest, close() lists all
    with SeriesWriter(tmp_path, "cg") as w2:
        written = []
        for n in range(6):
            if w2.done(n):
                continue
            w2.write(n, times[n], g, _frame_fields(g, n), {"step": n})
            written.append(n)
    assert written == [3, 4, 5]
    entries = read_pvd(tmp_path / "cg.pvd")
    assert entries == [(times[n], f"cg_{n:05d}.vti") for n in range(6)]
    _, f4, m4 = read_vti(tmp_path / "cg_00004.vti")
    assert m4["time"] == times[4] and m4["step"] == 4
    np.testing.assert_array_equal(f4["density"], _frame_fields(g, 4)["density"])

    # index lost: times come back from the frames themselves
    os.remove(tmp_path / "cg.series.json")
    os.remove(tmp_path / "cg.pvd")
    SeriesWriter(tmp_path, "cg").close()
    assert read_pvd(tmp_path / "cg.pvd") == entries

    # a frame rewritten behind the index's back (crash before the index update): stale entry detected
    _time.sleep(0.01)
    write_npz(tmp_path / "cg_00002.npz", g, _frame_fields(g, 2), {"time": 99.0})
    write_vti(tmp_path / "cg_00002.vti", g, _frame_fields(g, 2), {"time": 99.0})
    SeriesWriter(tmp_path, "cg").close()
    assert read_pvd(tmp_path / "cg.pvd")[2] == (99.0, "cg_00002.vti")

    # a frame deleted: dropped from the series; a half-done frame (npz only) is not done()
    os.remove(tmp_path / "cg_00005.vti")
    w3 = SeriesWriter(tmp_path, "cg")
    assert not w3.done(5) and w3.done(4)
    w3.close()
    assert [e[1] for e in read_pvd(tmp_path / "cg.pvd")] == [f"cg_{n:05d}.vti" for n in range(5)]

    # no temp files anywhere
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]


def test_series_writer_options(tmp_path):
    g = make_grid()
    with pytest.raises(ValueError):
        SeriesWriter(tmp_path, formats=("vtu",))
    w = SeriesWriter(tmp_path / "npz_only", "s", formats=("npz",))
    w.write(0, 1.0, g, make_fields(g), {})
    assert w.done(0) and not (tmp_path / "npz_only" / "s_00000.vti").exists()
    assert w.close() is None
    assert w.frames() == [(0, 1.0)]
    with pytest.raises(ValueError, match="time"):
        w.write(1, 2.0, g, make_fields(g), {"time": 3.0})
    # pvd_each_frame: the pvd is usable after each frame, before close()
    w = SeriesWriter(tmp_path / "each", "cg")
    w.write(7, 0.7, g, make_fields(g), {})
    assert read_pvd(tmp_path / "each" / "cg.pvd") == [(0.7, "cg_00007.vti")]
    w.write(100000, 1.0, g, make_fields(g), {})  # more than 5 digits
    assert read_pvd(w.pvd_path)[-1] == (1.0, "cg_100000.vti")


# ----------------------------------------------------------------------------
# atomic writes
# ----------------------------------------------------------------------------
def test_atomic_path_basic(tmp_path):
    target = tmp_path / "new" / "x.json"
    with atomic_path(target) as tmp:
        assert tmp.parent == target.parent and tmp.suffix == ".json" and tmp.name.startswith(".")
        tmp.write_text("{}")
        assert not target.exists()
    assert target.read_text() == "{}"

    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert target.read_text() == "{}"  # old content kept
    assert os.listdir(target.parent) == ["x.json"]

    with pytest.raises(FileNotFoundError):
        with atomic_path(tmp_path / "new" / "y.txt"):
            pass  # nothing written
    assert os.listdir(target.parent) == ["x.json"]


def test_atomic_npz_on_crash(tmp_path, monkeypatch):
    g = make_grid()

    def broken_savez(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        write_npz(tmp_path / "f.npz", g, make_fields(g), META)
    assert os.listdir(tmp_path) == []


def test_atomic_vti_on_crash(tmp_path, monkeypatch):
    import vtkmodules.vtkIOXML as vio

    g = make_grid()
    write_vti(tmp_path / "f.vti", g, make_fields(g), {"time": 1.0})
    good = (tmp_path / "f.vti").read_bytes()

    class CrashingWriter(vio.vtkXMLImageDataWriter):
        def Write(self):
            with open(self.GetFileName(), "w") as fh:
                fh.write("<VTKFile half")
            raise KeyboardInterrupt  # even a Ctrl-C mid-write leaves no trace

    class FailingWriter(vio.vtkXMLImageDataWriter):
        def Write(self):
            with open(self.GetFileName(), "w") as fh:
                fh.write("<VTKFile half")
            return 0

    monkeypatch.setattr(vio, "vtkXMLImageDataWriter", CrashingWriter)
    with pytest.raises(KeyboardInterrupt):
        write_vti(tmp_path / "f.vti", g, make_fields(g), {"time": 2.0})
    with pytest.raises(KeyboardInterrupt):
        write_vti(tmp_path / "g.vti", g, make_fields(g), {"time": 2.0})
    monkeypatch.setattr(vio, "vtkXMLImageDataWriter", FailingWriter)
    with pytest.raises(OSError):
        write_vti(tmp_path / "g.vti", g, make_fields(g), {"time": 2.0})
    assert os.listdir(tmp_path) == ["f.vti"]
    assert (tmp_path / "f.vti").read_bytes() == good


def test_series_crash_mid_frame(tmp_path, monkeypatch):
    """A crash while writing frame 1's npz: frame 1 is not done(), the pvd lists frame 0 only."""
    g = make_grid()
    w = SeriesWriter(tmp_path, "cg")
    w.write(0, 0.0, g, make_fields(g), {})

    def broken(fh, **arrays):
        fh.write(b"junk")
        raise OSError("killed")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError):
        w.write(1, 0.1, g, make_fields(g), {})
    monkeypatch.undo()
    w = SeriesWriter(tmp_path, "cg")
    assert w.done(0) and not w.done(1)
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]
    w.write(1, 0.1, g, make_fields(g), {})
    w.close()
    assert read_pvd(w.pvd_path) == [(0.0, "cg_00000.vti"), (0.1, "cg_00001.vti")]


# ----------------------------------------------------------------------------
# ParaView
# ----------------------------------------------------------------------------
PV_SCRIPT = textwrap.dedent(
    """
    import json, math, sys
    from paraview.simple import PVDReader
    from paraview import servermanager

    pvd, probes = sys.argv[1], json.loads(sys.argv[2])
    reader = PVDReader(FileName=pvd)
    from paraview.simple import GetParaViewVersion
    out = {"version": str(GetParaViewVersion()),
           "times": list(reader.TimestepValues), "frames": []}
    for t in out["times"]:
        reader.UpdatePipeline(t)
        d = servermanager.Fetch(reader)
        if d.IsA("vtkMultiBlockDataSet"):
            d = d.GetBlock(0)
        pd, fd = d.GetPointData(), d.GetFieldData()
        fr = {"class": d.GetClassName(), "dims": list(d.GetDimensions()),
              "origin": list(d.GetOrigin()), "spacing": list(d.GetSpacing()),
              "arrays": {}, "field_data": [], "probes": []}
        for a in range(pd.GetNumberOfArrays()):
            arr = pd.GetArray(a)
            fr["arrays"][arr.GetName()] = arr.GetNumberOfComponents()
        for a in range(fd.GetNumberOfArrays()):
            fr["field_data"].append(fd.GetAbstractArray(a).GetName())
        fr["cg_meta"] = fd.GetAbstractArray("cg_meta").GetValue(0)
        fr["kernel"] = fd.GetAbstractArray("kernel").GetValue(0)
        fr["width"] = fd.GetArray("width").GetValue(0)
        for c in probes:
            pid = d.FindPoint(c)
            fr["probes"].append({"pid": pid, "xyz": list(d.GetPoint(pid)),
                                 **{n: list(pd.GetArray(n).GetTuple(pid)) for n in fr["arrays"]}})
        out["frames"].append(fr)
    print("CGJSON " + json.dumps(out))
    """
)


def test_paraview_reads_series(tmp_path):
    pvpython = shutil.which("pvpython")
    if pvpython is None:
        pytest.skip("pvpython (ParaView) is not installed: apt-get install paraview python3-paraview")
    g = make_grid()
    times = [0.0, 0.25, 1.0 / 3.0]
    with SeriesWriter(tmp_path / "out", "cg") as w:
        for n, t in enumerate(times):
            w.write(n, t, g, _frame_fields(g, n), dict(META, time=t, step=n, grid=g))
    script = tmp_path / "pv_read.py"
    script.write_text(PV_SCRIPT)
    probe_ijk = PROBES + [(1, 2, 3)]
    probes = [centre(*ijk) for ijk in probe_ijk]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    t0 = _time.perf_counter()
    res = subprocess.run(
        [pvpython, "--force-offscreen-rendering", str(script), str(w.pvd_path), json.dumps(probes)],
        capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path,
    )
    elapsed = _time.perf_counter() - t0
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("CGJSON ")]
    assert line, res.stdout[-3000:] + res.stderr[-3000:]
    out = json.loads(line[-1][len("CGJSON "):])
    print(f"pvpython {out['version']} read {len(times)} frames in {elapsed:.1f} s")

    assert out["times"] == pytest.approx(times, rel=1e-15)
    assert len(out["frames"]) == len(times)
    for n, fr in enumerate(out["frames"]):
        assert fr["class"] == "vtkImageData"
        assert fr["dims"] == list(SHAPE)
        assert fr["origin"] == pytest.approx(centre(0, 0, 0))
        assert fr["spacing"] == pytest.approx(SPACING)
        assert fr["arrays"] == {"density": 1, "velocity": 3, "stress": 9}
        assert {"cg_meta", "kernel", "width", "cutoff", "time", "step", "source_files",
                "units.stress", "grid.origin"} <= set(fr["field_data"])
        meta = json.loads(fr["cg_meta"])
        assert meta["time"] == times[n] and meta["step"] == n and meta["grid"] == g.as_dict()
        assert fr["kernel"] == "gaussian" and fr["width"] == META["width"]
        for ijk, pr in zip(probe_ijk, fr["probes"]):
            c = centre(*ijk)
            assert pr["pid"] == ijk[0] + 4 * (ijk[1] + 3 * ijk[2])
            assert pr["xyz"] == pytest.approx(c, abs=1e-12)
            assert pr["density"][0] == pytest.approx(rho(*c) + n, rel=1e-12)
            assert pr["stress"] == pytest.approx(sig(*c).reshape(9).tolist(), rel=1e-12)
            if ijk == (1, 2, 3):
                assert all(np.isnan(pr["velocity"]))
            else:
                assert pr["velocity"] == pytest.approx(vel(*c).tolist(), rel=1e-12)
