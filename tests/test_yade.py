"""YADE side: the frame reader (cg.io.yade), the cross-check with YADE's own stress, the
cross-engine comparison with LIGGGHTS on the same sample, and live YADE runs (skipped when
``yade`` is not installed).  Data: tests/data/yade/README.md.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import cg
from cg.io import DumpError, read_frame, read_wall_log
from cg.io import yade as Y
from cg.kernel import Gaussian, Lucy

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "yade"
ISO = DATA / "iso_liggghts_small" / "post"
FRAME = ISO / "frame_12000.npz"
LIG = DATA / "liggghts_iso_random_small" / "post"
LIG_TITLE = ROOT / "tests" / "data" / "liggghts" / "iso_random_small" / "post" / "walls.txt"
WALLS = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")
HAVE_YADE = shutil.which(os.environ.get("YADE", "yade")) is not None


def enclosing_grid(frame, kernel, factor=2):
    """A box grid (voxel = width/factor) that holds every kernel support of every segment."""
    b = frame.bounds()
    if frame.n_contacts:
        p0 = frame.positions[frame.pair_i] - frame.branches()
        b[:, 0] = np.minimum(b[:, 0], p0.min(axis=0))
        b[:, 1] = np.maximum(b[:, 1], p0.max(axis=0))
    return cg.Grid.box(b, kernel.width / factor, pad=1.01 * kernel.cutoff)


def integrated_contact_stress(frame, kernel, factor=2):
    g = enclosing_grid(frame, kernel, factor)
    s = cg.coarse_grain(frame, g, kernel, fields=["contact_stress"])["contact_stress"]
    return s.sum(axis=(0, 1, 2)) * g.voxel_volume


def love_weber(frame):
    """-Σ f ⊗ l over pairs (f on i, l = X_i - X_j) and wall contacts (l = X_p - c): cg's sign."""
    s = -np.einsum("ki,kj->ij", frame.pair_force, frame.branches())
    lw = frame.positions[frame.wall_particle] - frame.wall_point
    return s - np.einsum("ki,kj->ij", frame.wall_force, lw)


def rel(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


# ----------------------------------------------------------------------------------------
# reader on the committed frame
# ----------------------------------------------------------------------------------------

def test_read_committed_frame():
    f = Y.read_frame(FRAME)
    assert (f.n_particles, f.n_contacts, f.n_wall_contacts) == (300, 733, 217)
    assert f.step == 12000 and f.time == pytest.approx(0.6, abs=1e-12)
    assert f.source == str(FRAME) and f.meta["engine"] == "yade"
    a = np.load(FRAME)
    # indices map back to the YADE body ids
    assert np.array_equal(f.ids[f.pair_i], a["inter_id1"])
    assert np.array_equal(f.ids[f.pair_j], a["inter_id2"])
    assert np.array_equal(f.ids[f.wall_particle], a["wall_particle"])
    assert set(f.wall_id.tolist()) == set(range(6))
    # pair_force is the force on i from j: repulsive contacts have f.(X_i - X_j) > 0
    assert np.mean(np.einsum("ki,ki->k", f.pair_force, f.branches()) > 0) > 0.99
    # wall forces push the particle into the box
    for w in range(6):
        k = f.wall_id == w
        axis, sign = w // 2, (1 if w % 2 == 0 else -1)
        assert np.all(sign * f.wall_force[k, axis] > 0)
    # per-particle contact-force sums equal YADE's force on the body (no gravity here)
    tot = np.zeros((f.n_particles, 3))
    np.add.at(tot, f.pair_i, f.pair_force)
    np.add.at(tot, f.pair_j, -f.pair_force)
    np.add.at(tot, f.wall_particle, f.wall_force)
    assert np.abs(tot - f.meta["force"]).max() < 1e-9 * np.abs(f.pair_force).max()
    # the box is the wall box; the frame's own wall table has the log's column names
    assert f.box[0, 0] == pytest.approx(f.walls["xlo_x"]) and f.box[2, 1] == pytest.approx(f.walls["zhi_z"])
    assert f.meta["volume"] == pytest.approx(np.prod(f.box[:, 1] - f.box[:, 0]), rel=1e-14)


def test_wall_log_same_columns_and_meaning_as_liggghts():
    ylog = read_wall_log(ISO / "walls.txt")
    llog = read_wall_log(LIG_TITLE)
    assert list(ylog) == list(llog)
    assert len(ylog) == 56
    # the wall-log row of a frame step equals the frame's own wall table
    f = Y.read_frame(FRAME, wall_log=ISO / "walls.txt")
    g = Y.read_frame(FRAME)
    assert f.meta["wall_log_step"] == 12000
    for k in f.walls:
        assert f.walls[k] == pytest.approx(g.walls[k], rel=1e-15, abs=1e-300), k
    # logged force = force ON the wall = minus the sum of the wall-contact forces on the particles
    for w, name in enumerate(WALLS):
        fw = -f.wall_force[f.wall_id == w].sum(axis=0)
        logged = np.array([f.walls[f"{name}_f{c}"] for c in "xyz"])
        assert np.abs(fw - logged).max() < 1e-10 * np.abs(logged).max(), name
        # compression: the force on xlo points to -x, on xhi to +x, ...
        assert (-1 if w % 2 == 0 else 1) * logged[w // 2] > 0
    # moving walls: the logged velocity is the commanded one, inward at 2.5 cm/s
    assert f.walls["xlo_vx"] == pytest.approx(0.025, rel=1e-6)
    assert f.walls["zhi_vz"] == pytest.approx(-0.025, rel=1e-6)
    assert f.walls["time"] == pytest.approx(0.6) and f.walls["step"] == 12000


def test_cross_check_with_yade_getstress():
    """Σ_grid σ_cg dV / V = YADE's Love-Weber sum once getStress' wall branch (to the wall
    centre) is replaced by the contact point; YADE and cg are both compression-negative."""
    f = Y.read_frame(FRAME)
    V = f.meta["volume"]
    gs = f.meta["yade_getstress"]                  # utils.getStress(V), in YADE
    lw = f.meta["yade_lw_contact_point"]           # the same sum with contact points, in YADE
    wt = f.meta["yade_lw_wall_term"]               # Σ_walls F ⊗ (X_wall - c) / V, in YADE
    assert np.abs(gs - (lw + wt)).max() < 1e-12 * np.abs(gs).max()
    # cg's Love-Weber sum from the read frame is YADE's corrected sum (same sign convention)
    assert rel(love_weber(f) / V, lw) < 1e-13
    # the kernel-integrated cg stress field equals it to quadrature error
    s_lucy = integrated_contact_stress(f, Lucy(1.5 * f.mean_diameter()), factor=2) / V
    assert rel(s_lucy, lw) < 1e-6
    s_gauss = integrated_contact_stress(f, Gaussian(1.5 * f.mean_diameter()), factor=4) / V
    assert rel(s_gauss, lw) < 2e-5
    # getStress differs from cg only by its wall-branch term: the wall centre and the contact
    # point both lie on the wall plane and the (frictionless) force is normal to it, so the
    # term is pure shear, here ~3 % of the pressure
    assert rel(s_lucy + wt, gs) < 1e-6
    assert rel(s_lucy, gs) > 1e-2
    assert np.abs(np.diag(wt)).max() < 1e-12 * np.abs(np.diag(gs)).max()
    assert np.abs(np.diag(gs) - np.diag(lw)).max() < 1e-12 * np.abs(np.diag(gs)).max()
    # a compressed packing: negative normal stresses in both (cg tension-positive = YADE's
    # compression-negative, no sign change), matching the wall pressures
    assert np.all(np.diag(gs) < 0) and np.all(np.diag(s_lucy) < 0)
    p_walls = [-f.walls["xlo_fx"] / (V / (f.box[0, 1] - f.box[0, 0])),
               -f.walls["ylo_fy"] / (V / (f.box[1, 1] - f.box[1, 0])),
               -f.walls["zlo_fz"] / (V / (f.box[2, 1] - f.box[2, 0]))]
    assert np.allclose(-np.diag(s_lucy), p_walls, rtol=0.05)


def test_cross_engine_same_sample_same_fields():
    """YADE and LIGGGHTS, from the identical 300-sphere sample, 0.6 s into the isotropic test:
    the same pipeline call gives the same fields (the engines diverge slowly: they are
    integrated differently and YADE clips attractive damping forces)."""
    fy = Y.read_frame(FRAME, dt=5e-5)
    fl = read_frame(LIG / "part.12000.dump.gz", LIG / "contacts.12000.dump.gz",
                    LIG / "wallcontacts.12000.dump.gz", dt=5e-5)
    assert fy.time == fl.time == pytest.approx(0.6)
    # YADE body id = LIGGGHTS id + 5 (six walls first)
    oy, ol = np.argsort(fy.ids), np.argsort(fl.ids)
    assert np.array_equal(fy.ids[oy], fl.ids[ol] + 5)
    assert np.array_equal(fy.radii[oy], fl.radii[ol])
    assert np.abs(fy.positions[oy] - fl.positions[ol]).max() < 1e-3        # radii 1.2-2 cm
    assert abs(fy.n_contacts - fl.n_contacts) <= 0.01 * fl.n_contacts
    k = Gaussian(1.5 * fl.mean_diameter())
    grid = cg.Grid.slab(fl.bounds().mean(axis=1), k.width / 2, n=30)
    ay = cg.coarse_grain(fy, grid, k, fields=["density", "contact_stress"])
    al = cg.coarse_grain(fl, grid, k, fields=["density", "contact_stress"])
    assert rel(ay["density"], al["density"]) < 2e-3
    assert rel(ay["contact_stress"], al["contact_stress"]) < 1e-2
    # the box-integrated stresses (≈ wall pressures, 35-38 kPa here) agree to 0.5 %
    V = fy.meta["volume"]
    assert rel(np.diag(love_weber(fy)), np.diag(love_weber(fl))) < 5e-3
    assert np.diag(love_weber(fy)).mean() / V == pytest.approx(-36800, rel=0.05)


# ----------------------------------------------------------------------------------------
# iter_frames, list_steps
# ----------------------------------------------------------------------------------------

def _copy_frame(tmp_path, at_step, name=None, **changes):
    a = dict(np.load(FRAME))
    a["step"] = np.array(at_step)
    a["time"] = np.array(at_step * 5e-5)
    for k, v in changes.items():
        if v is None:
            a.pop(k)
        else:
            a[k] = v
    p = tmp_path / (name or f"frame_{at_step}.npz")
    np.savez(p, **a)
    return p


def test_iter_frames_numeric_order_steps_every(tmp_path):
    for s in (80, 800, 8, 160):
        _copy_frame(tmp_path, s)
    pat = str(tmp_path / "frame_*.npz")
    assert Y.list_steps(pat) == [8, 80, 160, 800]
    assert [f.step for f in Y.iter_frames(pat)] == [8, 80, 160, 800]
    assert [f.step for f in Y.iter_frames(pat, every=2)] == [8, 160]
    assert [f.step for f in Y.iter_frames(pat, steps=[80, 800])] == [80, 800]
    fr = list(Y.iter_frames(pat, dt=1e-3, steps=[160]))
    assert fr[0].time == pytest.approx(0.16)
    with pytest.raises(DumpError, match=r"no YADE frame at step 5"):
        list(Y.iter_frames(pat, steps=[5, 8]))
    with pytest.raises(DumpError, match=r"^.*nothing_\*\.npz: no YADE frame files match"):
        Y.iter_frames(str(tmp_path / "nothing_*.npz"))
    # lazy: a broken file after the first frame raises only when reached
    (tmp_path / "frame_900.npz").write_text("garbage")
    it = Y.iter_frames(pat)
    assert next(it).step == 8
    with pytest.raises(DumpError, match=r"frame_900\.npz: not a YADE frame"):
        list(it)


def test_iter_frames_steps_must_increase(tmp_path):
    _copy_frame(tmp_path, 80, name="frame_1.npz")
    _copy_frame(tmp_path, 40, name="frame_2.npz")
    with pytest.raises(DumpError, match=r"frame_2\.npz: step 40 does not increase"):
        list(Y.iter_frames(str(tmp_path / "frame_*.npz")))


def test_cg_package_exports():
    import cg.io
    assert cg.io.read_yade_frame is Y.read_frame and cg.io.iter_yade_frames is Y.iter_frames
    assert "yade" in cg.io.__all__


# ----------------------------------------------------------------------------------------
# bad exports: DumpError, message starting with the file path
# ----------------------------------------------------------------------------------------

def _bad(tmp_path, **changes):
    return _copy_frame(tmp_path, 12000, name="bad.npz", **changes)


def _raises(path, pattern):
    with pytest.raises(DumpError) as e:
        Y.read_frame(path)
    msg = str(e.value)
    assert msg.startswith(str(path) + ": "), msg
    assert __import__("re").search(pattern, msg), msg
    return msg


@pytest.mark.parametrize("name", ["ids", "pos", "vel", "radius", "mass", "step", "box",
                                  "inter_id1", "inter_force_on_id1", "inter_branch",
                                  "wall_particle", "wall_point"])
def test_error_missing_array(tmp_path, name):
    _raises(_bad(tmp_path, **{name: None}), rf"missing array '{name}'")


def test_error_unknown_ids(tmp_path):
    a = np.load(FRAME)
    i1 = a["inter_id1"].copy()
    i1[5] = 999999
    _raises(_bad(tmp_path, inter_id1=i1), r"inter_id1 row 5 names particle id 999999, which is not in 'ids'")
    wp = a["wall_particle"].copy()
    wp[3] = 2                                    # a wall body id, not a sphere
    _raises(_bad(tmp_path, wall_particle=wp), r"wall_particle row 3 names particle id 2")


def test_error_mismatched_ids_and_branches(tmp_path):
    a = np.load(FRAME)
    ids = a["ids"].copy()
    ids[[0, 1]] = ids[[1, 0]]                    # ids no longer match the positions
    _raises(_bad(tmp_path, ids=ids), r"inter_branch row \d+ differs from pos\[id1\] - pos\[id2\]")
    ids = a["ids"].copy()
    ids[7] = ids[8]
    _raises(_bad(tmp_path, ids=ids), rf"duplicate particle id {ids[8]}")


def test_error_nan_shape_dtype_values(tmp_path):
    a = np.load(FRAME)
    pos = a["pos"].copy()
    pos[17, 1] = np.nan
    _raises(_bad(tmp_path, pos=pos), r"array 'pos' holds a non-finite value \(row 17\)")
    f = a["inter_force_on_id1"].copy()
    f[4, 0] = np.inf
    _raises(_bad(tmp_path, inter_force_on_id1=f), r"'inter_force_on_id1' holds a non-finite value \(row 4\)")
    _raises(_bad(tmp_path, vel=a["vel"][:-1]),
            r"array 'vel' has shape \(299, 3\), expected \(n, 3\); n = 300 from 'ids'")
    _raises(_bad(tmp_path, inter_point=a["inter_point"][:, :2]), r"'inter_point' has shape")
    _raises(_bad(tmp_path, ids=a["ids"].astype(str)), r"'ids' has dtype <U\d+, expected numbers")
    _raises(_bad(tmp_path, ids=a["ids"] + 0.5), r"'ids' holds a non-integer value")
    r = a["radius"].copy()
    r[9] = 0.0
    _raises(_bad(tmp_path, radius=r), r"radius row 9 is 0\.0, not positive")
    _raises(_bad(tmp_path, format=np.array("something/2")), r"format 'something/2' is not")


def test_error_not_an_archive(tmp_path):
    _raises(tmp_path / "missing.npz", r"no such file")
    p = tmp_path / "text.npz"
    p.write_text("ITEM: TIMESTEP\n0\n")
    _raises(p, r"not a YADE frame \(\.npz\) archive")
    q = tmp_path / "single.npy"
    np.save(q, np.zeros(3))
    _raises(q, r"not an \.npz archive")
    _raises(tmp_path, r"is a directory")


# ----------------------------------------------------------------------------------------
# live YADE runs (skipped without yade)
# ----------------------------------------------------------------------------------------

def hertz_cubic_pressure(n, R=0.02, eps=0.03, E=1e8, Ew=1e11, nu=0.3):
    """Wall pressure of an n^3 simple cubic packing of touching spheres compressed by eps
    between rigid walls: per row n-1 sphere-sphere + 2 sphere-wall Hertz contacts in series,
    F = kno δ^1.5 (R* = R/2 and R), pressure on the current face area."""
    kss = 4 / 3 * (E / (2 * (1 - nu ** 2))) * math.sqrt(R / 2)
    ksw = 4 / 3 / ((1 - nu ** 2) / E + (1 - nu ** 2) / Ew) * math.sqrt(R)
    L0 = 2 * n * R
    lo, hi = 0.0, 1e6
    for _ in range(200):
        F = 0.5 * (lo + hi)
        d = (n - 1) * (F / kss) ** (2 / 3) + 2 * (F / ksw) ** (2 / 3)
        lo, hi = (F, hi) if d < eps * L0 else (lo, F)
    return n * n * F / ((1 - eps) * L0) ** 2


@pytest.mark.skipif(not HAVE_YADE, reason="yade is not installed")
def test_live_periodic_branches_equal_getstress(tmp_path):
    t0 = time.time()
    r = subprocess.run(["yade", "-n", "-x", str(DATA / "periodic_tiny.py")], cwd=tmp_path,
                       env={**os.environ, "OUT": str(tmp_path)}, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    f = Y.read_frame(tmp_path / "post" / "frame_0.npz")
    assert f.periodic == (True, True, True) and f.pair_branch is not None
    shifted = np.abs(f.branches() - (f.positions[f.pair_i] - f.positions[f.pair_j])).max(axis=1) > 1e-9
    assert shifted.sum() >= 3 and f.n_wall_contacts == 0
    V = f.meta["volume"]
    gs = f.meta["yade_getstress"]
    assert rel(love_weber(f) / V, gs) < 1e-12          # no walls: getStress is exact
    # the fields of a periodic frame are periodic (images included): integrate over one cell
    k = Lucy(1.5 * f.mean_diameter())
    span = f.box[:, 1] - f.box[:, 0]
    nv = np.ceil(span / (k.width / 3)).astype(int)
    g = cg.Grid(f.box[:, 0], span / nv, nv)
    s = cg.coarse_grain(f, g, k, fields=["contact_stress"])["contact_stress"]
    s = s.sum(axis=(0, 1, 2)) * g.voxel_volume / V
    assert rel(s, gs) < 1e-6
    assert np.all(np.diag(gs) < 0)
    assert time.time() - t0 < 30


@pytest.mark.skipif(not HAVE_YADE, reason="yade is not installed")
def test_live_cubic_iso_run(tmp_path):
    """run.sh sample_cubic + a short iso on 3^3 spheres: walls.txt columns, frames, the Hertz
    analytic wall pressure, and the getStress cross-check on a real YADE run."""
    t0 = time.time()
    run_sh = str(ROOT / "sims" / "yade" / "run.sh")
    samples = f"SAMPLES={tmp_path / 'samples'}"
    for args in (["sample_cubic", "VARS=NCUBE=3"],
                 ["iso", "SAMPLE=cubic", f"OUT={tmp_path / 'iso'}",
                  "VARS=THOLD=0.0 TRAMP=0.02 VW=0.05 EPS=0.03 TPOST=0.06 DUMPEVERY=200"]):
        r = subprocess.run([run_sh, *args, samples], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert (tmp_path / "samples" / "cubic_small" / "sample.npz").is_file()
    post = tmp_path / "iso" / "post"
    log = read_wall_log(post / "walls.txt")
    assert list(log) == list(read_wall_log(LIG_TITLE))
    assert log["step"][0] == 8 and np.all(np.diff(log["step"]) == 8)
    frames = sorted(post.glob("frame_*.npz"), key=lambda p: int(p.stem.split("_")[1]))
    assert int(frames[0].stem.split("_")[1]) == 0
    last = list(Y.iter_frames(str(post / "frame_*.npz"), wall_log=post / "walls.txt"))[-1]
    assert last.n_particles == 27
    # final static state: every wall at the analytic Hertz pressure
    V = last.meta["volume"]
    L = last.box[:, 1] - last.box[:, 0]
    assert np.allclose(L, 0.12 * 0.97, rtol=1e-9)
    p = [-last.walls["xlo_fx"] / (L[1] * L[2]), last.walls["xhi_fx"] / (L[1] * L[2]),
         -last.walls["zlo_fz"] / (L[0] * L[1])]
    p_hertz = hertz_cubic_pressure(3)
    assert np.allclose(p, p_hertz, rtol=2e-3), (p, p_hertz)
    # cross-check on this run: cg integrated stress = corrected Love-Weber; getStress differs
    # by the wall-branch term only
    s = integrated_contact_stress(last, Lucy(1.5 * last.mean_diameter()), factor=2) / V
    assert rel(s, last.meta["yade_lw_contact_point"]) < 1e-6
    assert rel(s + last.meta["yade_lw_wall_term"], last.meta["yade_getstress"]) < 1e-6
    assert np.allclose(-np.diag(s), p_hertz, rtol=2e-3)
    assert time.time() - t0 < 30


@pytest.mark.skipif(not HAVE_YADE, reason="yade is not installed")
def test_collider_verlet_distance_changes_no_force(tmp_path):
    """The collider's Verlet distance (VERLET, default -0.1; YADE's own is -0.5) sets how many
    candidate pairs the interaction loop visits, never which spheres touch: the same iso run
    with either gives the same wall forces, and run.json records the value used."""
    run_sh = str(ROOT / "sims" / "yade" / "run.sh")
    samples = f"SAMPLES={tmp_path / 'samples'}"
    iso = "THOLD=0.0 TRAMP=0.02 VW=0.05 EPS=0.03 TPOST=0.02 DUMPEVERY=200"
    runs = {"default": "", "yade": " VERLET=-0.5"}
    r = subprocess.run([run_sh, "sample_cubic", "VARS=NCUBE=3", samples], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    logs = {}
    for name, extra in runs.items():
        out = tmp_path / name
        r = subprocess.run([run_sh, "iso", "SAMPLE=cubic", f"OUT={out}", f"VARS={iso}{extra}",
                            samples], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        logs[name] = read_wall_log(out / "post" / "walls.txt")
        verlet = json.loads((out / "run.json").read_text())["params"]["VERLET"]
        assert verlet == (-0.1 if name == "default" else -0.5)
    forces = [c for c in logs["default"] if c.endswith(("_fx", "_fy", "_fz"))]
    a = np.array([logs["default"][c] for c in forces])
    b = np.array([logs["yade"][c] for c in forces])
    assert a.shape == b.shape and np.abs(a).max() > 0
    assert np.allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(a).max())


@pytest.mark.skipif(not HAVE_YADE, reason="yade is not installed")
def test_gravity_probe_follows_the_highest_sphere_top(tmp_path):
    """gravity.py's top wall as the thesis' probe: from TPROBE on it comes down at
    clip(gap / TAUPROBE, VMIN, VPROBE), the gap measured to the highest sphere top (centre +
    radius), until the packing pushes it with FTOUCH; then it rests on the top layer."""
    run_sh = str(ROOT / "sims" / "yade" / "run.sh")
    samples = f"SAMPLES={tmp_path / 'samples'}"
    out = tmp_path / "grav"
    for args in (["sample_cubic", "VARS=NCUBE=3"],
                 ["gravity", "SAMPLE=cubic", f"OUT={out}",
                  "VARS=TGRAV=0.25 TPROBE=0.1 DUMPEVERY=40"]):
        r = subprocess.run([run_sh, *args, samples], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    prm = json.loads((out / "run.json").read_text())["params"]
    tprobe, tau, vmin, vmax, ftouch = (prm[k] for k in ("TPROBE", "TAUPROBE", "VMIN", "VPROBE",
                                                        "FTOUCH"))
    moving, resting = [], []
    for f in sorted((out / "post").glob("frame_*.npz"), key=lambda p: int(p.stem.split("_")[1])):
        a = np.load(f)
        gap = a["walls_pos"][5, 2] - (a["pos"][:, 2] + a["radius"]).max()
        v, F, t = a["walls_vel"][5, 2], a["walls_force"][5, 2], float(a["time"])
        if t > tprobe + 1e-9 and F < ftouch and not resting:
            moving.append((v, -min(max(gap / tau, vmin), vmax)))
        elif resting or F >= ftouch:
            resting.append((v, gap))
        else:
            assert v == 0, (t, v)                # before TPROBE the wall stands still
    assert len(moving) >= 3 and len(resting) >= 3, (len(moving), len(resting))
    v, want = np.array(moving).T
    assert np.all(v < 0) and np.allclose(v, want, rtol=1e-9, atol=0)
    v, gap = np.array(resting).T
    r = float(np.load(out / "post" / "frame_0.npz")["radius"].min())
    assert np.all(v == 0) and np.all(np.abs(gap) < 1e-4 * r), gap


def test_window_velocities_in_a_frame(tmp_path):
    """vel_window + velocity_window_s (sims/yade/common.py) reach the frame's meta; one without
    the other, or a negative length, is refused naming the file."""
    n = len(np.load(FRAME)["ids"])
    V = np.random.default_rng(1).normal(size=(n, 3))
    fr = Y.read_frame(_copy_frame(tmp_path, 800, vel_window=V, velocity_window_s=np.array(0.02)))
    np.testing.assert_array_equal(fr.meta["window_velocities"], V)
    assert fr.meta["velocity_window_s"] == 0.02
    _raises(_bad(tmp_path, vel_window=V), r"has 'vel_window' but not 'velocity_window_s'")
    _raises(_bad(tmp_path, velocity_window_s=np.array(0.02)), r"has 'velocity_window_s' but not 'vel_window'")
    _raises(_bad(tmp_path, vel_window=V, velocity_window_s=np.array(-1.0)), r"velocity_window_s is -1")
    _raises(_bad(tmp_path, vel_window=V[:5], velocity_window_s=np.array(0.02)), r"'vel_window' has shape")


def test_types_in_a_frame(tmp_path):
    """The sphere material ids of an export ('types') are the frame's species (--types)."""
    from cg.species import select_types

    n = len(np.load(FRAME)["ids"])
    t = np.arange(n) % 2
    fr = Y.read_frame(_copy_frame(tmp_path, 800, types=t))
    np.testing.assert_array_equal(fr.meta["atom_types"], t)
    assert select_types(fr, [1]).n_particles == n // 2
    _raises(_bad(tmp_path, types=t + 0.5), r"'types' holds a non-integer value")


@pytest.mark.skipif(not HAVE_YADE, reason="yade is not installed")
def test_users_scene_through_the_exporter(tmp_path):
    """sims/yade/cg_export.py on a scene of a user's own (facet floor, box wall, its own
    material): the archives hold every sphere–sphere and sphere–wall contact, their forces sum
    to YADE's own force on each sphere, facet contacts sit on the facet plane, and cg fields
    reads them (the density integrates to the spheres' mass)."""
    r = subprocess.run(["yade", "-n", "-x", str(DATA / "user_scene.py")], cwd=tmp_path,
                       env={**os.environ, "OUT": str(tmp_path)}, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    frames = sorted((tmp_path / "post").glob("frame_*.npz"), key=lambda p: int(p.stem[6:]))
    assert [int(p.stem[6:]) for p in frames] == [0, 200, 400, 600, 800, 1000, 1200]
    last = Y.read_frame(frames[-1])
    assert last.n_wall_contacts >= 4 and {27, 28} & set(last.wall_id.tolist())
    floor = np.isin(last.wall_id, (27, 28))
    assert np.abs(last.wall_point[floor, 2]).max() < 1e-12
    for p in frames:
        f = Y.read_frame(p)
        F = np.zeros((f.n_particles, 3))
        np.add.at(F, f.pair_i, f.pair_force)
        np.add.at(F, f.pair_j, -f.pair_force)
        np.add.at(F, f.wall_particle, f.wall_force)
        assert np.abs(F - f.meta["force"]).max() <= 1e-12 * max(1.0, np.abs(f.meta["force"]).max())
    from cg.cli import main

    out = tmp_path / "cg"
    assert main(["fields", "--particles", str(tmp_path / "post" / "frame_*.npz"), "--grid", "box",
                 "--pad", "3R", "--fields", "density", "--steps", "1200", "--reference-step", "none",
                 "--format", "npz", "-q",
                 "-o", str(out)]) == 0
    from cg.vtk import read_npz

    g, fs, _ = read_npz(next(out.glob("cg_*.npz")))
    mass = fs["density"].sum() * g.voxel_volume
    assert abs(mass / last.masses.sum() - 1) < 1e-3
