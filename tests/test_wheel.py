"""Vehicle on soil (pipelines/wheel.py, sims/liggghts/in.soil_bed + in.wheel): a small end-to-end
run.  LIGGGHTS makes a ~550-sphere cohesive, frictional bed (pre-stressed to 100 kPa, then
unloaded), drives the lugged tyre over it under load control, and the pipeline coarse-grains
every frame on grids that follow the wheel.  Checks: the moving grids are centred under the
wheel (against the tyre mesh the engine dumped, an independent record of where the wheel was),
the time-averaged σ_zz under the wheel is compressive and decays with depth, the half-space
formula, and the outputs.  Runs in ~30 s on 2 cores."""
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from cg.vtk import read_npz, read_pvd

pytestmark = pytest.mark.skipif(shutil.which("liggghts") is None,
                                reason="liggghts not on PATH (Debian package 'liggghts', `make deb`): "
                                       "the wheel test runs the engine")


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    from pipelines import wheel

    base = tmp_path_factory.mktemp("wheel")
    data = wheel.run(size="small", np_=1, runs=base / "runs", results=base / "results", quiet=True)
    return base, data


def _tyre_centre(stl):
    v = [list(map(float, s.split()[1:4])) for s in Path(stl).read_text().splitlines()
         if s.strip().startswith("vertex")]
    return np.mean(v, axis=0)


def test_halfspace_formula():
    from pipelines.wheel import halfspace_sigma_zz

    p, A = 4e4, 0.23
    a = np.sqrt(A / np.pi)
    assert halfspace_sigma_zz(0.0, p, A) == pytest.approx(-p)
    # at z = a: 1 - 1/2^{3/2}
    assert halfspace_sigma_zz(a, p, A) == pytest.approx(-p * (1 - 2 ** -1.5))
    # far field = Boussinesq point load 3F/(2 pi z^2)
    z = 50 * a
    assert halfspace_sigma_zz(z, p, A) == pytest.approx(-3 * p * A / (2 * np.pi * z**2), rel=2e-3)


def test_halfspace_agreement_and_best_area_known_answers():
    """The wheel's half-space comparison on a profile that is the half-space itself: zero
    errors, a 5 % scaled profile gives 5 %, and the best-fitting area is the one used."""
    from pipelines.wheel import _agreement, _best_area, _checks, halfspace_sigma_zz
    Fz, A_true = 2000.0, 0.03
    depth = np.linspace(0.0, 0.5, 41)
    z = 0.3 - depth
    m = (depth > 0.05) & (depth < 0.4)
    prof = halfspace_sigma_zz(depth, Fz / A_true, A_true)
    ag = _agreement(prof, prof, m, Fz / A_true, A_true, 1.0)
    assert ag["mean_rel_error"] == 0 and ag["rms_error_over_p"] == 0
    ag5 = _agreement(1.05 * prof, prof, m, Fz / A_true, A_true, 1.0)
    assert ag5["mean_rel_error"] == pytest.approx(0.05) and ag5["max_rel_error"] == pytest.approx(0.05)
    assert ag5["mean_bias_over_p"] < 0                      # more compressive than the model
    # measured area 0.02: the fit finds the factor 1.5 (grid of factors 1.16 % apart)
    best = _best_area(prof, depth, m, Fz, 0.02)
    assert best["factor"] == pytest.approx(1.5, rel=0.006)
    assert best["rms_error_over_p"] < 2e-3
    ch = _checks(prof, z, m, depth)
    assert ch["compressive"] and ch["decays"] and ch["spearman_depth_vs_magnitude"] == pytest.approx(-1.0)
    assert not _checks(-prof, z, m, depth)["compressive"]


def test_contact_patch_steiner():
    from pipelines.wheel import contact_patch

    r = 0.01
    one = contact_patch(np.array([[0.0, 0.0, 0.1]]), np.array([[0.0, 0.0, -5.0]]), np.array([r]))
    assert one["area"] == pytest.approx(np.pi * r * r)
    sq = np.array([[0, 0, 0.1], [0.1, 0, 0.1], [0.1, 0.1, 0.1], [0, 0.1, 0.1]], float)
    f = np.tile([0.0, 0.0, -1.0], (4, 1))
    out = contact_patch(sq, f, np.full(4, r))
    assert out["area"] == pytest.approx(0.01 + 0.4 * r + np.pi * r * r)
    assert out["z_interface"] == pytest.approx(0.1)
    # a contact pulling the tyre down carries no load and is left out
    assert contact_patch(sq, -f, np.full(4, r))["n"] == 0


def test_moving_grid_centred_under_wheel(small):
    base, data = small
    post = base / "runs" / "wheel_small" / "post"
    for plane in ("xz", "yz"):
        entries = read_pvd(Path(data["vtk"][plane]))
        assert len(entries) == len(data["frames"]) > 10
    checked = 0
    for rec in data["frames"]:
        c = _tyre_centre(post / f"tyre_{rec['step']}.stl")
        for plane in ("xz", "yz"):
            g, _, meta = read_npz(Path(data["vtk"][plane]).parent / f"cg_{rec['index']:05d}.npz")
            # horizontally centred at the wheel centre (x); y centred on the bin axis
            assert g.center[0] == pytest.approx(c[0], abs=1e-6)
            assert g.center[1] == pytest.approx(0.0, abs=1e-9)
            assert meta["wheel_center"][0] == pytest.approx(c[0], abs=1e-6)
        checked += 1
    xs = [r["x_wheel"] for r in data["frames"]]
    assert xs[-1] - xs[0] > 0.15          # the wheel did travel
    assert checked == len(data["frames"])
    assert "centring" not in data["metrics"]      # 0 by construction: not a result


def test_sigma_zz_under_wheel_compressive_and_decaying(small):
    base, data = small
    g, f, meta = read_npz(Path(data["vtk"]["mean"]["yz"]).with_suffix(".npz"))
    assert meta["frames"] == data["metrics"]["wheel"]["frames_in_window"] >= 10
    s = f["stress"][1, :, :, 2, 2]                  # middle x layer, (y, z)
    ny = s.shape[0]
    prof = s[ny // 2 - 2: ny // 2 + 2].mean(axis=0)  # 4 voxels about y = 0 (thesis Fig. 53)
    z = g.axis(2)
    lo, hi = data["metrics"]["halfspace"]["interval_z_m"]
    m = (z >= lo) & (z <= hi)
    assert m.sum() >= 4
    sz = prof[m]
    assert np.all(sz < 0), sz                       # compressive (tension-positive convention)
    mag = -sz[::-1]                                 # from the top of the interval downwards
    assert mag[0] > 1.5 * mag[-1]                   # decays with depth ...
    assert np.all(np.diff(mag) < 0.05 * mag[0])     # ... (nearly) monotonically
    # the wheel adds to the bed's own stress: under the wheel more compressive than before it
    before = np.asarray(data["metrics"]["halfspace"]["profile"]["sigma_zz_bed_before_Pa"], float)[m]
    assert np.all(sz < before)
    assert data["metrics"]["checks"]["compressive"] and data["metrics"]["checks"]["decays"]


def test_wheel_run_outputs(small):
    base, data = small
    res = base / "results" / "wheel-small"
    m = json.loads((res / "metrics.json").read_text())
    w = m["metrics"]["wheel"]
    # load control: the mean vertical force in the window within 25 % of the target
    assert w["Fz_mean_N"] == pytest.approx(w["load_target_N"], rel=0.25)
    # driven only once loaded: at least TLOAD (0.08 s) at rest, and then either carrying the
    # load or at TLOADMAX (0.3 s); the window starts after the speed ramp from there
    assert 0.08 - 1e-9 <= w["drive_start_s"] <= 0.3 + 1e-3
    assert w["Fz_avg_at_drive_start_N"] >= w["load_target_N"] or w["drive_start_s"] >= 0.3
    assert w["window_time_s"][0] >= w["drive_start_s"] + 0.04 - 1e-9
    assert f"until t = {w['drive_start_s']:.3g} s" in (res / "report.md").read_text()
    assert w["Fx_mean_N"] > 0                       # driven with positive slip: traction forward
    assert m["metrics"]["patch"]["area_m2"] > 0
    assert set(m["metrics"]["halfspace"]["areas"]) == {"A", "B", "C", "D"}
    fr = m["metrics"]["frohlich"]["total"]
    assert 1.5 <= fr["nu_best"] <= 10 and set(fr["by_nu"]) == {"3", "4", "5", "6"}
    # the fit is the best of the searched ν: no listed factor fits better
    assert all(fr["best"]["rms_error_over_p"] <= c["rms_error_over_p"] + 1e-12
               for c in fr["by_nu"].values())
    text = (res / "report.md").read_text()
    assert "half-space" in text and "Checks" in text and "Fröhlich" in text
    for name in ("wheel_xz_fields.png", "wheel_yz_fields.png", "wheel_sigma_zz_halfspace.png",
                 "wheel_xz_rho_u.png", "wheel_yz_rho_u.png", "wheel_timeseries.png"):
        assert (res / name).stat().st_size > 10_000
    log = (base / "runs" / "wheel_small" / "post" / "wheel.txt").read_text().splitlines()[0]
    assert log.split()[1:] == ["time", "step", "x", "y", "z", "vx", "vz", "omega", "Fx", "Fy", "Fz",
                               "Tx", "Ty", "Tz", "Fz_avg", "sinkage"]


def test_frohlich_solution_and_fit():
    """Fröhlich's σ_z under a uniformly loaded circle: ν = 3 is the half-space, the far field
    is the point load ν F/(2π z²), and the fit recovers the ν a profile was made with."""
    from pipelines.wheel import frohlich_fit, frohlich_sigma_zz, halfspace_sigma_zz

    p, A = 4e4, 0.05
    a = np.sqrt(A / np.pi)
    depth = np.linspace(0.0, 0.6, 61)
    np.testing.assert_allclose(frohlich_sigma_zz(depth, p, A, 3.0), halfspace_sigma_zz(depth, p, A),
                               rtol=1e-12, atol=1e-9)
    assert frohlich_sigma_zz(a, p, A, 5.0) == pytest.approx(-p * (1 - 2 ** -2.5))
    z = 60 * a
    for nu in (4.0, 6.0):
        assert frohlich_sigma_zz(z, p, A, nu) == pytest.approx(-nu * p * A / (2 * np.pi * z**2), rel=3e-3)
    # a larger concentration factor keeps more stress on the axis at depth
    assert frohlich_sigma_zz(0.3, p, A, 6.0) < frohlich_sigma_zz(0.3, p, A, 3.0) < 0
    m = (depth > 0.05) & (depth < 0.5)
    prof = frohlich_sigma_zz(depth, p, A, 4.37)
    f = frohlich_fit(prof, depth, m, p * A, A)
    assert f["nu_best"] == pytest.approx(4.37, abs=1e-9) and f["best"]["rms_error_over_p"] < 1e-12
    assert f["nu_best_in_3_6"] and not f["at_search_bound"]
    # the profile (ν = 4.37) is more compressive than ν = 3 and less than ν = 6
    assert f["by_nu"]["3"]["mean_bias_over_p"] < 0 < f["by_nu"]["6"]["mean_bias_over_p"]
    far = frohlich_fit(frohlich_sigma_zz(depth, p, A, 20.0), depth, m, p * A, A)
    assert far["at_search_bound"] and not far["nu_best_in_3_6"]


def test_wheel_against_slip(small):
    """Three slips on the same bed: one run each (the size's own slip reuses the plain run),
    the table and figure against slip, each row with its wheel log; more slip, more traction (measured at small size: F_x/F_z 0.14
    at slip 0.05 and 0.47 at 0.3)."""
    from pipelines import wheel

    base, _ = small
    readme = base / "README.md"
    readme.write_text("<!-- wheel-slip-small:start -->\n<!-- wheel-slip-small:end -->\n")
    bed = base / "runs" / "samples" / "soil_bed_small" / "sample.restart"
    t_bed = bed.stat().st_mtime_ns
    d = wheel.run_slips([0.3, 0.1, 0.05], size="small", np_=1, runs=base / "runs",
                        results=base / "results", quiet=True, readme=readme)
    rows = d["rows"]
    assert [r["slip"] for r in rows] == [0.05, 0.1, 0.3]
    assert bed.stat().st_mtime_ns == t_bed                  # one bed: the slips did not remake it
    # the size's own slip (0.1) is the fixture's plain run, reused, not simulated again
    assert rows[1]["wheel_log"] == str(base / "runs" / "wheel_small" / "post" / "wheel.txt")
    assert rows[1]["Fz_mean_N"] == small[1]["metrics"]["wheel"]["Fz_mean_N"]
    for r in rows:
        assert Path(r["wheel_log"]).is_file() and Path(r["metrics"]).is_file()
        assert r["Fz_mean_N"] == pytest.approx(json.loads(Path(r["metrics"]).read_text())
                                               ["metrics"]["wheel"]["Fz_mean_N"])
        assert -1.0 < r["traction_ratio"] < 1.0 and r["frames_in_window"] >= 1
    assert rows[2]["traction_ratio"] > rows[0]["traction_ratio"]
    out = base / "results" / "wheel-small-slip"
    assert (out / "wheel_slip.png").stat().st_size > 10_000
    assert "| 0.3 |" in (out / "report.md").read_text()
    block = readme.read_text()                      # the README's table, written from slip.json
    assert "SLIPS=0.05,0.1,0.3" in block
    for r in rows:
        assert f"| {r['slip']:g} | {r['Fz_mean_N']:.4g} ± {r['Fz_sd_N']:.2g} | {r['traction_ratio']:.3f} |" in block
    with pytest.raises(wheel.PipelineError, match="distinct values"):
        wheel.run_slips([0.1, 0.1], size="small", runs=base / "runs", results=base / "results")


def test_wall_stress_known_answer():
    """The bin walls' normal stress in a window from wall contacts: the normal components of
    the contacts inside the window over its area, compression positive on every wall."""
    from types import SimpleNamespace

    from pipelines.wheel import BIN_WALLS, wall_stress

    fr = SimpleNamespace(
        wall_id=np.array([BIN_WALLS["floor"][0]] * 3 + [BIN_WALLS["side_ylo"][0], BIN_WALLS["side_yhi"][0], 5]),
        wall_point=np.array([[0.1, 0.0, 0.0], [0.3, 0.05, 0.0], [0.1, 0.5, 0.0],
                             [0.1, -0.4, 0.1], [0.1, 0.4, 0.1], [0.1, 0.0, 0.0]]),
        wall_force=np.array([[0, 0, 10.0], [0, 0, 20.0], [0, 0, 40.0],
                             [0, 5.0, 0], [0, -7.0, 0], [0, 0, -100.0]]))
    # floor window x 0–0.2, y ±0.1: the first contact only (the tyre's is another mesh)
    assert wall_stress(fr, "floor", (0.0, 0.2), (-0.1, 0.1)) == pytest.approx(10.0 / 0.04)
    assert wall_stress(fr, "floor", (0.0, 0.4), (-0.1, 0.1)) == pytest.approx(30.0 / 0.08)
    # side walls: x 0–0.2 by z 0–0.5; ylo pushes particles towards +y, yhi towards −y
    assert wall_stress(fr, "side_ylo", (0.0, 0.2), (0.0, 0.5)) == pytest.approx(5.0 / 0.1)
    assert wall_stress(fr, "side_yhi", (0.0, 0.2), (0.0, 0.5)) == pytest.approx(7.0 / 0.1)
    assert wall_stress(fr, "side_yhi", (0.0, 0.2), (0.2, 0.5)) == 0.0
    assert np.isnan(wall_stress(None, "floor", (0.0, 0.2), (-0.1, 0.1)))


def test_wheel_boundaries_measured(small):
    """metrics "boundaries": the wheel's increment of the floor's and the side walls' normal
    stress, window frames against step 0, and a verdict that follows from the threshold.
    Measured at small size: the side walls hold 12–15 kPa of locked-in pre-stress before the
    wheel; increments below 1 % of p (p = 174 kPa)."""
    _, data = small
    bd = data["metrics"]["boundaries"]
    n = data["metrics"]["wheel"]["frames_in_window"]
    incs = []
    for name in ("floor", "side_ylo", "side_yhi"):
        c = bd[name]
        assert c["frames"] == n
        assert c["increment_Pa"] == pytest.approx(c["stress_Pa"] - c["before_Pa"])
        assert c["increment_over_p"] == pytest.approx(c["increment_Pa"] / bd["p_Pa"])
        incs.append(abs(c["increment_over_p"]))
    for name in ("side_ylo", "side_yhi"):
        assert bd[name]["before_Pa"] > 1e3          # the bed presses on its side walls
    assert bd["walls_clear"] == all(v < bd["threshold_over_p"] for v in incs)
    fc = bd["floor_cg"]
    assert fc["height_above_floor_m"] > 0 and np.isfinite(fc["increment_over_p"])
    assert 0 < fc["halfspace_over_p"] < 1


def test_wheel_readme_block(small, tmp_path):
    """The README's wheel numbers are written by the pipeline: the block between the markers
    takes the run's numbers, the rest of the file stays; a README without the markers is one
    error naming the file."""
    from pipelines import wheel
    from pipelines.jsonio import clean

    _, data = small
    d = clean(data)
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- wheel-small:start -->\nold\n<!-- wheel-small:end -->\ntail\n")
    wheel._write_readme(readme, "wheel-small", wheel.readme_block(d))
    text = readme.read_text()
    assert text.startswith("intro\n<!-- wheel-small:start -->\n") and text.endswith("<!-- wheel-small:end -->\ntail\n")
    assert "old" not in text
    w = d["metrics"]["wheel"]
    assert f"Mean F_z {w['Fz_mean_N']:.4g} ± {w['Fz_sd_N']:.3g} N" in text
    assert f"F_x/F_z = {w['traction_ratio']:.3f}" in text
    b = d["metrics"]["halfspace"]["areas"]["B"]
    assert f"RMS error {100 * b['rms_error_over_p']:.1f} % of p" in text
    assert f"ν = {d['metrics']['frohlich']['total']['nu_best']:g}" in text
    # the run times say how loaded the machine was (a shared machine's times are upper bounds)
    la = d["run"]["load_average"]
    assert len(la) == 2 and all(v >= 0 for v in la) and d["run"]["cpus"] >= 1
    assert f"(load average {max(la):.1f} on {d['run']['cpus']} cores" in text
    bare = tmp_path / "bare.md"
    bare.write_text("no markers\n")
    with pytest.raises(wheel.PipelineError, match="bare.md: needs exactly one"):
        wheel._write_readme(bare, "wheel-small", "x")
    assert bare.read_text() == "no markers\n"


def _copy_sims(tmp_path):
    import shutil as sh

    from pipelines import wheel

    d = tmp_path / "sims"
    (d / "inc").mkdir(parents=True)
    for name in ("in.soil_bed", "in.wheel", "make_wheel.py"):
        sh.copy(wheel.SIMDIR / name, d / name)
    for name in ("common.in", "soil_materials.in", "contacts.in", "restart_t0.in", "params.in",
                 "wheel_size_small.in"):
        sh.copy(wheel.SIMDIR / "inc" / name, d / "inc" / name)
    return d


def test_sim_settings_follow_contents_not_times(tmp_path):
    """A simulation is reused when its engine inputs have the same contents (another checkout
    or worktree, a touched file), and redone when a byte changes."""
    import os

    from pipelines import wheel

    d = _copy_sims(tmp_path)
    a = wheel.sim_settings("small", 1, None, simdir=d)
    assert a == wheel.sim_settings("small", 1, None)             # same contents as the repo's
    os.utime(d / "in.wheel", (1e9, 1e9))
    assert wheel.sim_settings("small", 1, None, simdir=d) == a
    (d / "in.wheel").write_text((d / "in.wheel").read_text() + "\n")
    assert wheel.sim_settings("small", 1, None, simdir=d)["inputs"]["in.wheel"] != a["inputs"]["in.wheel"]
    assert wheel.sim_settings("small", 2, None, simdir=d)["np"] == 2
    # the size file counts by its definitions: a comment or spacing does not make a run stale
    size = d / "inc" / "wheel_size_small.in"
    text = size.read_text()
    key = "inc/wheel_size_small.in (definitions)"
    size.write_text("# a new comment\n" + text.replace("variable V ", "variable   V ") + "\n\n")
    assert wheel.sim_settings("small", 1, None, simdir=d)["inputs"][key] == a["inputs"][key]
    size.write_text(re.sub(r"variable V +index +\S+", "variable V index 0.25", text))
    assert wheel.sim_settings("small", 1, None, simdir=d)["inputs"][key] != a["inputs"][key]
    size.write_text(text)
    # an include both stages read (it was not hashed before)
    (d / "inc" / "common.in").write_text((d / "inc" / "common.in").read_text() + "\n")
    b = wheel.sim_settings("small", 1, None, simdir=d)
    assert b["inputs"]["inc/common.in"] != a["inputs"]["inc/common.in"]
    assert b["bed"]["inputs"]["inc/common.in"] != a["bed"]["inputs"]["inc/common.in"]


def test_bed_settings_take_the_bed_variables_only(tmp_path):
    """The bed is made again when what it reads changes (a bed variable in the size file or in
    --vars, in.soil_bed, the rank count), and kept when only the wheel's variables change
    (the slips share one bed)."""
    from pipelines import wheel

    d = _copy_sims(tmp_path)
    size = d / "inc" / "wheel_size_small.in"
    text = size.read_text()
    a = wheel.bed_settings("small", 1, None, simdir=d)
    assert {"LX", "LY", "HBED", "PBED", "TPRESS", "TEND", "RW"} <= set(a["vars"])
    assert not {"SLIP", "VZMAX", "V", "XEND"} & set(a["vars"])
    assert a["vars"]["TPRESS"] == float(wheel.read_size_vars("small", simdir=d)["TPRESS"])
    # wheel-only changes: a slip override, an edited wheel variable, a new one, a comment
    assert wheel.bed_settings("small", 1, "-var SLIP 0.2", simdir=d) == a
    size.write_text(re.sub(r"variable VZMAX +index +\S+", "variable VZMAX index 0.3", text)
                    + "variable KZ index 4.  # a new wheel variable\n")
    assert wheel.read_size_vars("small", simdir=d)["VZMAX"] == 0.3
    assert wheel.bed_settings("small", 1, None, simdir=d) == a
    assert wheel.sim_settings("small", 1, None, simdir=d)["bed"] == a
    # bed changes
    size.write_text(re.sub(r"variable TPRESS +index +\S+", "variable TPRESS index 9.9", text))
    assert wheel.bed_settings("small", 1, None, simdir=d)["vars"]["TPRESS"] == 9.9
    size.write_text(text)
    assert wheel.bed_settings("small", 1, "-var PBED 5e4", simdir=d)["vars"]["PBED"] == 5e4
    assert wheel.bed_settings("small", 2, None, simdir=d) != a
    (d / "in.soil_bed").write_text((d / "in.soil_bed").read_text() + "\n")
    assert wheel.bed_settings("small", 1, None, simdir=d)["inputs"] != a["inputs"]


def test_bed_marker_reuse_adopt_and_remake(small, tmp_path, monkeypatch):
    """The fixture's bed has a marker with today's settings; a bed whose marker records other
    settings is made again (here: the engine call is replaced, so that no bed is made and the
    call is seen), unless --reuse-bed adopts it, which the marker then says."""
    from pipelines import wheel

    base, data = small
    beddir = Path(data["run"]["beddir"])
    m = json.loads((beddir / wheel.BED_MARKER).read_text())
    assert m["settings"] == wheel.bed_settings("small", 1, None)
    assert data["run"]["bed_marker"]["settings"] == m["settings"] and "adopted" not in m
    assert m["wall_s"] > 0 and m["runtime"]
    assert wheel.ensure_bed("small", 1, beddir) == m                       # up to date: kept
    bed = tmp_path / "bed"
    import shutil as sh

    sh.copytree(beddir, bed)
    stale = dict(m, settings={**m["settings"], "vars": {**m["settings"]["vars"], "PBED": 1.0}})
    (bed / wheel.BED_MARKER).write_text(json.dumps(stale))
    calls = []

    def fake(cmd, quiet, where):
        calls.append(cmd)
        raise wheel.PipelineError("engine not run in this test")

    monkeypatch.setattr(wheel, "_run_engine", fake)
    got = wheel.ensure_bed("small", 1, bed, reuse=True)
    assert not calls and got["settings"] == m["settings"]
    assert got["adopted"]["recorded_settings"] == stale["settings"]
    assert got["runtime"] == (bed / "runtime.txt").read_text().strip() and "wall clock" in got["runtime"]
    assert json.loads((bed / wheel.BED_MARKER).read_text()) == json.loads(json.dumps(got))
    assert wheel.ensure_bed("small", 1, bed) == json.loads(json.dumps(got))  # adopted: kept
    (bed / wheel.BED_MARKER).write_text(json.dumps(stale))
    with pytest.raises(wheel.PipelineError, match="engine not run"):
        wheel.ensure_bed("small", 1, bed)
    assert calls and calls[0][2:4] == ["bed", "SIZE=small"] and f"OUT={bed}" in calls[0]
    assert not bed.exists()                                # the stale bed was removed first
    # the README block says when the run's bed was adopted
    assert "--reuse-bed" not in wheel.readme_block(data)
    assert "adopted with `--reuse-bed`" in wheel.readme_block({**data, "run": {**data["run"], "bed_marker": got}})


def test_load_law_integral_from_the_wheel_log(small):
    """in.wheel's load law with its integral term (TI > 0), checked against the engine's own
    log: logged every step, the speed it set is -VZMAX clip(KZ (e + I/TI)) with I the sum of
    e dt since driving started, e = (LOAD - <Fz>)/LOAD (up to the one step by which the log
    lags the running mean).  A run on the fixture's bed, with the gain and integral time of
    the thesis size's order."""
    from pipelines import simparams, wheel

    base, data = small
    rundir = base / "runs" / "wheel_small_pi"
    ti, kz = 0.05, 3.0
    wheel.simulate("small", 1, rundir, Path(data["run"]["beddir"]), quiet=True,
                   vars_=f"-var TI {ti:g} -var KZ {kz:g} -var WHEELEVERY 1 -var XEND 0.2")
    p = simparams.read(rundir, required=("dt", "load_target", "drive_start", "load_gain",
                                          "load_speed_limit", "load_integral_time"))
    assert (p["load_gain"], p["load_integral_time"]) == (kz, ti)
    d = np.loadtxt(rundir / "post" / "wheel.txt", ndmin=2)
    t, vz, fzavg = d[:, 0], d[:, 6], d[:, 14]
    load, dt, vmax = p["load_target"], p["dt"], p["load_speed_limit"]
    e = (load - fzavg) / load
    drive = t > p["drive_start"] + 0.5 * dt
    assert drive.sum() > 1000
    # I at each logged step: the log is written before the running mean takes that step's e
    integral = np.concatenate([[0.0], np.cumsum(np.where(drive, e, 0.0))[:-1]]) * dt
    u = -vz / vmax                                                # = clip(KZ (e + I/TI))
    free = drive & (np.abs(u) < 0.999)
    assert free.sum() > 0.5 * drive.sum()
    i_engine = ti * (u[free] / kz - e[free])
    # within one step's e dt (where the running mean starts), over the whole run
    assert np.abs(i_engine - integral[free]).max() <= 2 * np.abs(e[drive]).max() * dt
    assert np.abs(integral[free]).max() > 50 * np.abs(e[drive]).max() * dt   # and I is not ~0


def test_reuse_sim_analyses_a_run_whose_recorded_inputs_differ(small):
    """--reuse-sim: a finished run is analysed again although its marker records other inputs
    (e.g. a run made before an input was edited); the simulation is not redone."""
    from pipelines import wheel

    base, data = small
    rundir = base / "runs" / "wheel_small"
    marker = rundir / wheel.SIM_MARKER
    keep = marker.read_text()
    m = json.loads(keep)
    m["settings"]["inputs"]["in.wheel"] = "an older in.wheel"
    marker.write_text(json.dumps(m))
    log = rundir / "post" / "wheel.txt"
    t0 = log.stat().st_mtime_ns
    try:
        d = wheel.run(size="small", np_=1, runs=base / "runs", results=base / "results", quiet=True,
                      figures=False, reuse_sim=True)
        assert log.stat().st_mtime_ns == t0
        assert d["metrics"]["wheel"]["Fz_mean_N"] == data["metrics"]["wheel"]["Fz_mean_N"]
    finally:
        marker.write_text(keep)


def test_load_after_drive_start_from_the_wheel_log(small):
    """The lowest running-mean F_z once driving (from post/wheel.txt, independently read here)
    and the window's mean against the target, as the README block writes them."""
    from pipelines import wheel

    _, data = small
    w = data["metrics"]["wheel"]
    rows = np.loadtxt(Path(data["run"]["rundir"]) / "post" / "wheel.txt", ndmin=2)
    t, fzavg = rows[:, 0], rows[:, 14]                  # time ... Fz_avg sinkage
    after = t > w["drive_start_s"]
    k = np.flatnonzero(after)[np.argmin(fzavg[after])]
    assert w["Fz_avg_min_after_drive_N"] == pytest.approx(fzavg[k], rel=1e-9)
    assert w["t_Fz_avg_min_s"] == pytest.approx(t[k])
    assert w["Fz_window_vs_target"] == pytest.approx(w["Fz_mean_N"] / w["load_target_N"] - 1)
    block = wheel.readme_block(data)
    assert f"it fell to {w['Fz_avg_min_after_drive_N']:.4g} N at t = {w['t_Fz_avg_min_s']:.3g} s" in block
    side = "below" if w["Fz_window_vs_target"] < 0 else "above"
    assert f"{100 * abs(w['Fz_window_vs_target']):.1f} % {side} it)" in block


def test_small_bed_prestress_measured(small):
    """The small bed's plate held the 100 kPa pre-stress within 5 % and was clear at the end
    (measured: see the report's row), and the report and README block say so."""
    from pipelines import wheel

    _, data = small
    b = data["run"]["bed_prestress"]
    assert b["target_Pa"] == 1e5 and b["reached"] and b["plate_clear_at_end"], b
    assert "pre-stress (measured)" in (Path(data["run"]["resdir"]) / "report.md").read_text()
    assert f"Bed pre-stress held {b['held_Pa'] / 1e3:.4g} kPa" in wheel.readme_block(data)


def test_cg_time_is_the_pass_that_computed_the_frames(small):
    """A rerun that only reads the written frames reports the CG time of the pass that computed
    them (vtk/cg_time.json), not its own; without that record it says the time is unknown."""
    from pipelines import wheel

    base, data = small
    r0 = data["run"]
    assert r0["cg_reused"] is False and r0["cg_planes_computed"] == r0["cg_planes"] > 0
    kw = dict(size="small", np_=1, runs=base / "runs", results=base / "results", quiet=True,
              figures=False)
    r = wheel.run(**kw)["run"]
    report = Path(r["resdir"]) / "report.md"
    assert r["cg_reused"] is True and r["cg_seconds"] == r0["cg_seconds"]
    assert f"CG {r0['cg_seconds']:.1f} s (the pass that computed the frames" in report.read_text()
    marker = Path(r["resdir"]) / "vtk" / wheel.CG_MARKER
    keep = marker.read_text()
    marker.unlink()
    try:
        d = wheel.run(**kw)
        assert d["run"]["cg_seconds"] is None
        assert "CG time not recorded" in report.read_text()
        assert "run times in `report.md`" in wheel.readme_block(d)
    finally:
        marker.write_text(keep)


def test_bed_prestress_known_answer(tmp_path):
    """The measured pre-stress from a bed log: the mean plate pressure over the last 0.05 s
    before TPRESS, the maximum, the plate at the end; short of the target by more than 5 %, or
    a plate still on the bed, is said so; a log without its columns is one clear error."""
    from pipelines import wheel

    post = tmp_path / "post"
    post.mkdir()
    t = np.round(np.arange(1, 1201) * 1e-3, 6)                   # 1 ms rows to 1.2 s
    p = np.where(t <= 1.0, 1e5 * np.minimum(1.0, t / 0.8), 0.0)  # ramp, hold 1e5 to 1.0 s, off
    p[t > 1.15] = 1400.0                                          # the bed springs back onto it
    ke = np.full_like(t, 0.5)
    rows = np.column_stack([t, np.arange(len(t)) * 20, np.zeros((len(t), 3)), p,
                            np.full_like(t, 1e5), ke, np.full_like(t, 100)])
    np.savetxt(post / "bed.txt", rows, header="time step plate_z plate_vz plate_force p_plate p_target ke n")
    b = wheel.bed_prestress(tmp_path, {"TPRESS": 1.0, "PBED": 1e5})
    assert b["held_Pa"] == pytest.approx(1e5) and b["reached"]
    assert b["max_Pa"] == pytest.approx(1e5) and b["t_end_s"] == pytest.approx(1.2)
    assert b["end_Pa"] == 1400.0 and not b["plate_clear_at_end"]
    b = wheel.bed_prestress(tmp_path, {"TPRESS": 0.7, "PBED": 1e5})  # still on the ramp
    assert b["held_Pa"] == pytest.approx(1e5 * np.mean(t[(t > 0.7 - wheel.PRESTRESS_HOLD_S) & (t <= 0.7)]) / 0.8)
    assert not b["reached"]
    assert "NOT reached" in wheel._prestress(b) and "still touching the bed" in wheel._prestress(b)
    np.savetxt(post / "bed.txt", rows[:, :5])
    with pytest.raises(wheel.PipelineError, match="bed.txt: expected rows"):
        wheel.bed_prestress(tmp_path, {"TPRESS": 1.0, "PBED": 1e5})


def test_boundaries_verdict_known_answer():
    """The walls count as clear only while every wall's increment stays below the threshold:
    a floor loaded by 12 % of p is not clear, by 3 % it is; the increment is now − before."""
    from types import SimpleNamespace

    from pipelines.wheel import WALL_CLEAR_OVER_P, _boundaries

    p = 1e5

    def recs(floor_inc):
        return [{"wall_floor_Pa": 5e3 + floor_inc * p, "wall_floor_before_Pa": 5e3,
                 "wall_side_ylo_Pa": 1.1e4, "wall_side_ylo_before_Pa": 1.1e4,
                 "wall_side_yhi_Pa": 1.2e4, "wall_side_yhi_before_Pa": 1.2e4} for _ in range(4)]

    setup = SimpleNamespace(z_floor=0.0)
    hi = _boundaries(setup, recs(WALL_CLEAR_OVER_P + 0.02), p, 0.8, 0.09)
    assert hi["floor"]["increment_over_p"] == pytest.approx(WALL_CLEAR_OVER_P + 0.02)
    assert hi["side_ylo"]["increment_Pa"] == 0.0 and not hi["walls_clear"]
    lo = _boundaries(setup, recs(0.03), p, 0.8, 0.09)
    assert lo["walls_clear"] and lo["floor"]["frames"] == 4
    # the floor's half-space share at 0.8 m under a 0.09 m² circle
    assert lo["floor"]["halfspace_over_p"] == pytest.approx(1 - 0.8**3 / (0.09 / np.pi + 0.64) ** 1.5)
