"""Vehicle on soil (thesis §3.2, §4.3, A.3; Figs. 20–21, 51–53, 95–96), end to end.

    python -m pipelines.wheel [--size small|full|thesis] [--np N] [--runs runs] [--results results]
                              [--vars "-var NAME value ..."] [--width-d D] [--end-margin M]
                              [--force-sim] [--reuse-sim] [--force-bed] [--reuse-bed] [--force-cg]
                              [--no-figures] [-q]

Steps (each skipped when its outputs are complete):

1. simulation: the soil bed (``run_wheel.sh bed``, in.soil_bed) under
   ``<runs>/samples/soil_bed_<size>/``, then ``run_wheel.sh wheel`` into ``<runs>/wheel_<size>/``.
   Markers ``pipeline_bed.json`` and ``pipeline_sim.json`` hold what each was made from
   (``bed_settings``, ``sim_settings``); a step is skipped while its marker matches, so runs
   that differ only in wheel variables (the slips) share one bed.
2. coarse graining of every dump frame on two grids that follow the wheel (thesis Figs. 20–21):
   an xz slab {nx, 3, nz} through y = 0 and a yz slab {3, ny, nz} through x = wheel centre,
   both horizontally centred at the wheel centre of that frame (from ``post/wheel.txt``),
   vertically fixed from the floor to the bed surface.  Gaussian kernel R = WIDTH_D · d
   (d: mass-weighted mean diameter; the thesis' 1.5 d at full size), voxel R/2.  The
   displacement (and strain) reference is step 0: the settled bed with the wheel at rest on
   it, just before it is loaded.  VTK series ``<results>/wheel[-small]/vtk/{xz,yz}/cg.pvd``.
3. time average over the frames where the wheel drives at full speed and its centre is at
   least END_MARGIN from both bin ends (thesis §3.2: the beginning and end of the run are left
   out), in the wheel's frame of reference (x' = x − x_wheel): ``vtk/{xz,yz}/cg_mean.vti``.
4. analysis: σ_zz on the vertical under the wheel (yz plane, mean of the 4 voxels about y = 0,
   as the thesis' Fig. 53) against the elastic half-space under a uniformly loaded circle,
   σ_z = −p [1 − z³/(a² + z²)^{3/2}], p = F̄_z/A, a = √(A/π), z below the tyre–soil interface,
   for A = {1.26, 1, 0.70, 0.43} × the measured contact area (the thesis' {0.29, 0.23, 0.16,
   0.10} m² around its estimate 0.23 m²), in the interval from 4.8 r̄ below the interface to
   3.7 r̄ above the floor (the thesis' boundary-free interval, r̄ the mean particle radius);
   figures, ``metrics.json`` and ``report.md`` in ``<results>/wheel[-small]/``.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from cg.driver import FrameAnalysis

from . import simparams
from .jsonio import clean as _clean, code_version, commit_label, read_text as _read, write_json as _write_json
from .jsonio import runtime_seconds as _seconds
from .inputs import definitions_hash, hashes
from .run import PipelineError

log = logging.getLogger("pipelines.wheel")
ROOT = Path(__file__).resolve().parent.parent
SIMDIR = ROOT / "sims" / "liggghts"
RUN_WHEEL = SIMDIR / "run_wheel.sh"
TYRE_MESH = 5                              # wall-contact mesh index of the tyre (in.wheel)
# bin walls in the wall-contact dumps (in.wheel): mesh index, normal axis, direction of the
# push on the particles (+1: the wall pushes them towards +axis)
BIN_WALLS = {"floor": (4, 2, +1), "side_ylo": (2, 1, +1), "side_yhi": (3, 1, -1)}
# the bed's walls count as out of the fields when the wheel changes their normal stress by
# less than this share of the mean contact pressure p (metrics "boundaries"): the 10 % of the
# applied pressure that foundation engineering takes as the edge of a load's zone of influence
WALL_CLEAR_OVER_P = 0.10
SIM_MARKER = "pipeline_sim.json"
BED_MARKER = "pipeline_bed.json"
WRITE_FIELDS = ("density", "velocity", "volume_fraction", "displacement", "stress", "pressure",
                "strain", "strain_rate", "power_density")
CG_FIELDS = ("density", "velocity", "volume_fraction", "displacement", "stress", "pressure",
             "strain", "strain_rate", "power_density")
# thesis Fig. 53: contact areas {A, B, C, D} = {0.29, 0.23, 0.16, 0.10} m2, estimate B
THESIS_AREAS = {"A": 0.29, "B": 0.23, "C": 0.16, "D": 0.10}
THESIS_B = 0.23
# thesis §4.3: boundary-free interval from 4.8 r below the interface to 3.7 r above the floor
MARGIN_TOP_R, MARGIN_BOTTOM_R = 4.8, 3.7
# per size: kernel width in d; grid half-length in x (in tyre radii); end margin (m)
SIZES = {
    "full": {"width_d": 1.5, "xhalf_rw": 1.6, "end_margin": 0.75},
    "small": {"width_d": 1.0, "xhalf_rw": 1.6, "end_margin": 0.12},
    "thesis": {"width_d": 1.5, "xhalf_rw": 1.6, "end_margin": 1.2},
}


# ------------------------------------------------------------------------------------------
# small helpers
# ------------------------------------------------------------------------------------------
def read_size_vars(size, vars_=None, simdir=None):
    """index variables of sims/liggghts/inc/wheel_size_<size>.in, overridden by ``vars_``."""
    out = {}
    for line in (Path(simdir or SIMDIR) / "inc" / f"wheel_size_{size}.in").read_text().splitlines():
        t = line.split("#")[0].split()
        if len(t) >= 4 and t[0] == "variable" and t[2] == "index":
            out[t[1]] = t[3]
    toks = shlex.split(vars_ or "")
    for k in range(len(toks) - 2):
        if toks[k] == "-var":
            out[toks[k + 1]] = toks[k + 2]
    return {k: (float(v) if _isnum(v) else v) for k, v in out.items()}


def _isnum(v):
    try:
        float(v)
        return True
    except ValueError:
        return False


def read_include_vars(path):
    """``variable NAME equal VALUE`` lines of a make_wheel.py include file."""
    out = {}
    for line in Path(path).read_text().splitlines():
        t = line.split("#")[0].split()
        if len(t) >= 4 and t[0] == "variable" and t[2] == "equal":
            out[t[1]] = float(t[3])
    return out


def read_wheel_log(path):
    from cg.io import read_wall_log
    return read_wall_log(path)


def tyre_centre_from_stl(path):
    """Mean of the vertices of a tyre STL (= the axis point: the mesh has NLUG-fold symmetry
    and both fan centres lie on the axis)."""
    v = [list(map(float, s.split()[1:4])) for s in Path(path).read_text().splitlines()
         if s.strip().startswith("vertex")]
    return np.asarray(v).mean(axis=0)


# ------------------------------------------------------------------------------------------
# 1. simulation
# ------------------------------------------------------------------------------------------
# what run_wheel.sh passes to `make_wheel.py bed` besides what in.soil_bed reads
BED_GEOMETRY_VARS = ("LX", "LY", "HBED", "PHIBED", "PHI0", "RW")
BED_INPUTS = ("in.soil_bed", "make_wheel.py", "inc/common.in", "inc/soil_materials.in")
WHEEL_INPUTS = ("in.wheel", "make_wheel.py", "inc/common.in", "inc/soil_materials.in",
                "inc/contacts.in", "inc/restart_t0.in", "inc/params.in")
_VAR_REF = re.compile(r"\$\{(\w+)\}|\bv_(\w+)")


def bed_settings(size, np_, vars_, simdir=None):
    """What a soil bed is made from: the SHA-256 of the bed's engine inputs (contents, not
    times) and the values, after the ``vars_`` overrides, of the size file's variables that
    the bed reads (named in in.soil_bed or soil_materials.in, or passed to ``make_wheel.py
    bed``).  A wheel-only variable (slip, load gain, speed) leaves the bed as it is; a bed
    variable, an edit of the bed's inputs or another rank count makes it again."""
    d = Path(simdir or SIMDIR)
    refs = set(BED_GEOMETRY_VARS)
    for n in ("in.soil_bed", "inc/soil_materials.in"):
        refs |= {a or b for a, b in _VAR_REF.findall((d / n).read_text())}
    vals = read_size_vars(size, vars_, simdir=d)
    return {"size": size, "np": int(np_), "vars": {k: vals[k] for k in sorted(refs) if k in vals},
            "inputs": hashes(d, BED_INPUTS)}


def sim_settings(size, np_, vars_, simdir=None):
    """What a wheel simulation was made from: size, ranks, overrides, the SHA-256 of each of
    its engine inputs (contents, not times: a fresh checkout or another worktree of the same
    code reuses the run) and of the size file's definitions, and the settings of the bed it
    runs on."""
    d = Path(simdir or SIMDIR)
    name = f"inc/wheel_size_{size}.in"
    return {"size": size, "np": int(np_), "vars": vars_ or "",
            "inputs": {**hashes(d, WHEEL_INPUTS), name + " (definitions)": definitions_hash(d / name)},
            "bed": bed_settings(size, np_, vars_, simdir=d)}


def _read_marker(path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


def ensure_bed(size, np_, beddir: Path, vars_=None, force=False, reuse=False, timeout=None,
               quiet=False):
    """The soil bed in ``beddir``, made by ``run_wheel.sh bed`` unless its marker
    (``pipeline_bed.json``) records today's bed settings.  ``reuse`` (--reuse-bed) keeps a
    finished bed whose marker is missing or records other settings, and marks it as adopted
    (the marker keeps what it recorded before), so that the run's metrics say so."""
    beddir = Path(beddir)
    marker = beddir / BED_MARKER
    want = bed_settings(size, np_, vars_)
    have = _read_marker(marker)
    done = (beddir / "sample.restart").is_file() and (beddir / "post" / "bed.txt").is_file()
    if done and not force:
        if have.get("settings") == want:
            log.info("bed up to date in %s (delete %s to remake it)", beddir, marker)
            return have
        if reuse:
            log.warning("bed in %s reused as asked (--reuse-bed): its marker %s", beddir,
                        "records other settings" if have else "is missing")
            info = {**have, "settings": want, "runtime": _read(beddir / "runtime.txt"), "adopted": {
                "at": time.strftime("%Y-%m-%dT%H:%M:%S"), "recorded_settings": have.get("settings")}}
            _write_json(marker, info)
            return info
    if beddir.exists():
        log.info("bed in %s %s: making it again", beddir,
                 "forced" if force else "unfinished" if not done else
                 "made from other settings" if have else "has no marker")
        shutil.rmtree(beddir)
    cmd = ["bash", str(RUN_WHEEL), "bed", f"SIZE={size}", f"NP={np_}", f"OUT={beddir}"]
    if vars_:
        cmd.append(f"VARS={vars_}")
    if timeout:
        cmd.append(f"TIMEOUT={int(timeout)}")
    info = _run_engine(cmd, quiet, beddir)
    info["runtime"] = _read(beddir / "runtime.txt")
    _write_json(marker, {"settings": want, **info})
    return {"settings": want, **info}


def _run_engine(cmd, quiet, where):
    env = dict(os.environ)
    env.setdefault("PYTHON", sys.executable)
    log.info("simulating: %s", " ".join(shlex.quote(c) for c in cmd))
    t0 = time.time()
    load0 = os.getloadavg()[0]
    res = subprocess.run(cmd, env=env, capture_output=quiet, text=True)
    if res.returncode != 0:
        msg = (res.stderr or "")[-2000:] if quiet else ""
        raise PipelineError(f"run_wheel.sh failed (rc {res.returncode}); see {where}/screen.txt\n{msg}")
    # the machine's load around the run: wall-clock times on a shared machine are upper bounds
    return {"wall_s": time.time() - t0, "cpus": os.cpu_count(), "load_average_start": load0,
            "load_average_end": os.getloadavg()[0]}


def simulate(size, np_, rundir: Path, beddir: Path, vars_=None, force=False, force_bed=False,
             timeout=None, quiet=False, reuse=False, reuse_bed=False):
    marker = rundir / SIM_MARKER
    want = sim_settings(size, np_, vars_)
    if not force and not force_bed and marker.is_file():
        have = _read_marker(marker)
        done = (rundir / "post" / "wheel.txt").is_file()
        if done and (reuse or have.get("settings") == want):
            log.info("simulation %s in %s (delete %s to rerun)",
                     "reused as asked (--reuse-sim)" if reuse and have.get("settings") != want
                     else "up to date", rundir, marker)
            return have
    if shutil.which(os.environ.get("LIGGGHTS", "liggghts")) is None:
        raise PipelineError("liggghts not found on PATH (Debian package 'liggghts'; `make deb`)")
    bed = ensure_bed(size, np_, beddir, vars_, force=force_bed, reuse=reuse_bed, timeout=timeout,
                     quiet=quiet)
    if marker.exists():
        marker.unlink()
    cmd = ["bash", str(RUN_WHEEL), "wheel", f"SIZE={size}", f"NP={np_}", f"OUT={rundir}",
           f"BED={beddir}"]
    if vars_:
        cmd.append(f"VARS={vars_}")
    if timeout:
        cmd.append(f"TIMEOUT={int(timeout)}")
    info = _run_engine(cmd, quiet, rundir)
    info = {"settings": want, **info, "bed_runtime": bed.get("runtime"),
            "wheel_runtime": _read(rundir / "runtime.txt"), "bed_dir": str(beddir),
            "bed_adopted": bed.get("adopted")}
    _write_json(marker, info)
    return info


# the bed's pre-stress counts as reached when the plate held it within this share (the
# thesis' sample tolerance, "within 5 %"); held = the mean over the last PRESTRESS_HOLD_S
# before the unloading starts (TPRESS)
PRESTRESS_TOL = 0.05
PRESTRESS_HOLD_S = 0.05


def bed_prestress(beddir: Path, v):
    """The bed's pre-stress as the engine measured it (``post/bed.txt`` of in.soil_bed: the
    press plate's force over the bin's area): the pressure held over the last
    PRESTRESS_HOLD_S before TPRESS, its maximum, and the plate's pressure at the end of the bed
    stage (0 once the lifted plate is clear of the bed that springs back)."""
    path = Path(beddir) / "post" / "bed.txt"
    try:
        d = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as e:
        raise PipelineError(f"{path}: cannot read the bed log ({e})") from None
    if d.shape[0] == 0 or d.shape[1] < 8 or not np.isfinite(d[:, [0, 5, 7]]).all():
        raise PipelineError(f"{path}: expected rows of 'time step plate_z plate_vz plate_force "
                            f"p_plate p_target ke n' with finite values")
    t, p, ke = d[:, 0], d[:, 5], d[:, 7]
    tp, pbed = float(v["TPRESS"]), float(v["PBED"])
    hold = (t > tp - PRESTRESS_HOLD_S) & (t <= tp)
    if not hold.any():
        raise PipelineError(f"{path}: no row in the {PRESTRESS_HOLD_S} s before TPRESS = {tp:g} s")
    held = float(p[hold].mean())
    return {"log": str(path), "target_Pa": pbed, "held_Pa": held,
            "held_window_s": [tp - PRESTRESS_HOLD_S, tp], "max_Pa": float(p.max()),
            "t_max_s": float(t[int(p.argmax())]), "end_Pa": float(p[-1]), "t_end_s": float(t[-1]),
            "ke_end_J": float(ke[-1]), "tolerance": PRESTRESS_TOL,
            "reached": bool(abs(held - pbed) <= PRESTRESS_TOL * pbed),
            "plate_clear_at_end": bool(p[-1] == 0.0)}


# ------------------------------------------------------------------------------------------
# 2.–3. coarse graining on the moving grids, time average
# ------------------------------------------------------------------------------------------
class Setup:
    """Grids, kernel and the wheel track of one run."""

    def __init__(self, rundir: Path, size, width_d=None, end_margin=None, vars_=None):
        from cg.io import iter_frames, list_steps
        from cg.kernel import Gaussian

        self.rundir = Path(rundir)
        post = self.rundir / "post"
        self.globs = (str(post / "part.*.dump"), str(post / "contacts.*.dump"),
                      str(post / "wallcontacts.*.dump"))
        self.steps = sorted(list_steps(self.globs[0]))
        if not self.steps or self.steps[0] != 0:
            raise PipelineError(f"{post}: no particle dump at step 0 (the reference frame)")
        self.v = read_size_vars(size, vars_)
        try:
            self.params = simparams.read(self.rundir, required=("dt", "gravity", "load_target", "scale",
                                                               "friction_tyre"))
        except simparams.SimParamsError as e:
            raise PipelineError(str(e)) from None
        self.dt = self.params["dt"]
        # driving starts once the tyre carries its load (in.wheel); a run from before that
        # recorded nothing and started at TLOAD
        self.drive_start = float(self.params.get("drive_start", self.v["TLOAD"]))
        self.geo = read_include_vars(self.rundir / "meshes" / "wheel.in")
        self.size = size
        cfg = SIZES[size]
        self.width_d = float(width_d or cfg["width_d"])
        self.end_margin = float(cfg["end_margin"] if end_margin is None else end_margin)
        self.ref = next(iter_frames(self.globs[0], steps=[0], dt=self.dt))
        self.d = float(self.ref.mean_diameter())
        self.kernel = Gaussian(self.width_d * self.d)
        R = self.kernel.width
        self.L = R / 2
        self.r_mean = float(self.ref.radii.mean())
        g = self.geo
        self.RW, self.WW, self.TREAD = float(self.v["RW"]), float(self.v["WW"]), float(self.v["TREAD"])
        self.RIN = g["RIN"]
        self.zsurf = g["ZSURF"]
        self.x_lo, self.x_hi = g["wxlo"], g["wxhi"]
        self.y_lo, self.y_hi = g["wylo"], g["wyhi"]
        self.z_floor = g["wzlo"]
        # wheel track: the log (every WHEELEVERY steps) plus the start at step 0
        wl = read_wheel_log(post / "wheel.txt")
        self.wlog = wl
        st = np.concatenate([[0], wl["step"]]).astype(np.int64)
        self.track = {"step": st,
                      "x": np.concatenate([[g["X0"]], wl["x"]]),
                      "z": np.concatenate([[g["Z0"]], wl["z"]])}
        # grids: x half-length xhalf_rw * RW; y: the bin + R/2; z: floor - R/2 .. surface + R
        L = self.L
        nx = 2 * int(np.ceil(cfg["xhalf_rw"] * self.RW / L)) + 1            # odd: a column at x_w
        ny = 2 * int(np.ceil((0.5 * (self.y_hi - self.y_lo) + 0.5 * R) / L))  # even: 4 about y = 0
        z0, z1 = self.z_floor - 0.5 * R, self.zsurf + R
        nz = int(np.ceil((z1 - z0) / L))
        self.zc = z0 + 0.5 * nz * L
        self.yc = 0.5 * (self.y_lo + self.y_hi)
        from cg.grid import Grid
        self.grid_xz0 = Grid((-0.5 * nx * L, self.yc - 1.5 * L, z0), L, (nx, 3, nz))
        self.grid_yz0 = Grid((-1.5 * L, self.yc - 0.5 * ny * L, z0), L, (3, ny, nz))

    def wheel_at(self, step):
        k = np.searchsorted(self.track["step"], step)
        if k >= len(self.track["step"]) or self.track["step"][k] != step:
            raise PipelineError(f"post/wheel.txt has no row at step {step} (DUMPEVERY must be a "
                                f"multiple of WHEELEVERY)")
        return float(self.track["x"][k]), float(self.track["z"][k])

    def grids(self, step):
        xw, _ = self.wheel_at(step)
        return (self.grid_xz0.moved(center=(xw, self.yc, self.zc)),
                self.grid_yz0.moved(center=(xw, self.yc, self.zc)))

    def in_window(self, step):
        t = step * self.dt
        xw, _ = self.wheel_at(step)
        steady = t >= self.drive_start + float(self.v["TRAMP"])
        return bool(steady and xw >= self.x_lo + self.end_margin and xw <= self.x_hi - self.end_margin)

    def as_dict(self):
        return {"kernel": self.kernel.as_dict(), "width_d": self.width_d, "mean_diameter_m": self.d,
                "mean_radius_m": self.r_mean, "voxel_m": self.L, "end_margin_m": self.end_margin,
                "grid_xz": {"shape": list(self.grid_xz0.shape), "x_rel_origin": self.grid_xz0.origin[0]},
                "grid_yz": {"shape": list(self.grid_yz0.shape), "y_origin": self.grid_yz0.origin[1]},
                "z_range_m": [self.grid_xz0.origin[2], self.grid_xz0.bounds[2, 1]],
                "reference_step": 0}


def tyre_contacts(frame):
    """Contact points, forces (on the particles) and particle radii of the tyre contacts."""
    if frame.wall_id is None:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    m = frame.wall_id == TYRE_MESH
    return frame.wall_point[m], frame.wall_force[m], frame.radii[frame.wall_particle[m]]


def contact_patch(points, forces, radii):
    """Projected (x, y) contact patch of the tyre and the interface height.

    The patch is the convex hull of the contact points that carry vertical load, grown by the
    mean radius r of the touching spheres (each contact loads a whole sphere): Steiner's
    formula A = A_hull + perimeter · r + π r² (one contact: π r²; a row of contacts along a
    lug: its length × 2r).  Length and width are the x and y extents + 2r.  The interface
    height is the contact height weighted by the vertical load each contact carries."""
    from scipy.spatial import ConvexHull, QhullError

    w = np.clip(-forces[:, 2], 0, None)           # the tyre is pushed up: particle pushed down
    keep = w > 0
    out = {"n": int(keep.sum()), "area": np.nan, "length": np.nan, "width": np.nan,
           "z_interface": np.nan, "hull_area": np.nan}
    if keep.sum() == 0:
        return out
    p = points[keep]
    r = float(np.mean(radii[keep]))
    a_h, per = 0.0, 0.0
    if keep.sum() >= 3:
        try:
            h = ConvexHull(p[:, :2])
            a_h, per = float(h.volume), float(h.area)
        except QhullError:                        # collinear: a segment
            per = 2.0 * float(np.max(np.ptp(p[:, :2], axis=0)))
    elif keep.sum() == 2:
        per = 2.0 * float(np.linalg.norm(p[1, :2] - p[0, :2]))
    out.update(area=a_h + per * r + np.pi * r * r, hull_area=a_h,
               length=float(np.ptp(p[:, 0])) + 2 * r, width=float(np.ptp(p[:, 1])) + 2 * r,
               z_interface=float(np.sum(w[keep] * p[:, 2]) / np.sum(w[keep])))
    return out


def wall_stress(frame, wall, x_range, other_range):
    """Normal stress (compression positive, Pa) that the particles put on a window of one bin
    wall, from the engine's wall contacts: the normal force components of the contacts whose
    point lies in the window, summed, over the window's area.  ``wall`` is a key of
    :data:`BIN_WALLS`; the window is ``x_range`` × ``other_range`` (y on the floor, z on a
    side wall)."""
    if frame is None or frame.wall_id is None:
        return np.nan
    mesh, axis, push = BIN_WALLS[wall]
    j = 1 if axis == 2 else 2
    m = frame.wall_id == mesh
    pt, f = frame.wall_point[m], frame.wall_force[m]
    k = ((pt[:, 0] >= x_range[0]) & (pt[:, 0] <= x_range[1])
         & (pt[:, j] >= other_range[0]) & (pt[:, j] <= other_range[1]))
    area = (x_range[1] - x_range[0]) * (other_range[1] - other_range[0])
    return float(push * f[k, axis].sum() / area)


def wall_windows(setup, xw, patch):
    """The windows of the bin walls that the wheel at x = ``xw`` loads most: the floor under
    the contact patch (its length × width about the wheel centre), and each side wall over
    the patch length, from the floor to the bed surface."""
    half_l = 0.5 * patch["length"] if np.isfinite(patch["length"]) else setup.RW
    half_w = 0.5 * patch["width"] if np.isfinite(patch["width"]) else 0.5 * setup.WW
    xr = (xw - half_l, xw + half_l)
    return {"floor": (xr, (setup.yc - half_w, setup.yc + half_w)),
            "side_ylo": (xr, (setup.z_floor, setup.zsurf)),
            "side_yhi": (xr, (setup.z_floor, setup.zsurf))}


class _WheelFrames(FrameAnalysis):
    """Every frame on both moving grids (written, or read back where already written), the
    window means and the per-frame records, on the per-frame driver of cg.driver."""

    desc = "CG wheel"

    def __init__(self, setup: Setup, vtkdir: Path, force=False, quiet=False):
        super().__init__(quiet=quiet)
        self.setup, self.vtkdir, self.force = setup, vtkdir, force
        self.total = len(setup.steps)

    def _prepare(self):
        from cg.series import Mean
        from cg.vtk import SeriesWriter

        vtkdir = self.vtkdir
        if self.force:
            for pl in ("xz", "yz"):
                for f in (vtkdir / pl).glob("cg_*"):
                    f.unlink()
        self.writers = {pl: SeriesWriter(vtkdir / pl, "cg", pvd_each_frame=False)
                        for pl in ("xz", "yz")}
        self.means = {"xz": Mean(), "yz": Mean()}
        self.records, self.prof_frames, self.n_new = [], [], 0
        self.frame0 = None

    def _items(self):
        from cg.io import iter_frames

        return enumerate(iter_frames(*self.setup.globs, dt=self.setup.dt))

    def _single_frame(self, k, fr):
        from cg.fields import coarse_grain
        from cg.vtk import read_npz

        setup = self.setup
        step = int(fr.step)
        gxz, gyz = setup.grids(step)
        xw, zw = setup.wheel_at(step)
        patch = contact_patch(*tyre_contacts(fr))
        win = setup.in_window(step)
        if step == 0:
            self.frame0 = fr
        walls = {}
        if win:
            for name, (xr, other) in wall_windows(setup, xw, patch).items():
                walls[f"wall_{name}_Pa"] = wall_stress(fr, name, xr, other)
                walls[f"wall_{name}_before_Pa"] = wall_stress(self.frame0, name, xr, other)
        fs = {}
        for pl, g in (("xz", gxz), ("yz", gyz)):
            w = self.writers[pl]
            if self.force or not w.done(k):
                f = coarse_grain(fr, g, setup.kernel, reference=setup.ref, fields=list(CG_FIELDS))
                sub = {n: f[n] for n in WRITE_FIELDS if n in f}
                meta = dict(f.meta)
                meta.update(wheel_center=[xw, 0.0, zw], plane=pl,
                            moving_grid="centred at the wheel centre")
                w.write(k, fr.time, g, sub, meta)
                self.n_new += 1
            else:
                sub = read_npz(w.path(k, "npz"))[1]
            fs[pl] = sub
            if win:
                self.means[pl].add(sub)
        self.records.append({
            "index": k, "step": step, "time": float(fr.time), "x_wheel": xw, "z_wheel": zw,
            "grid_xz_center_x": float(gxz.center[0]), "grid_yz_center_x": float(gyz.center[0]),
            "in_window": win, **{f"patch_{a}": b for a, b in patch.items()}, **walls})
        if win:
            self.prof_frames.append(_profiles(setup, fs))

    def _conclude(self):
        for w in self.writers.values():
            w.close()
        if not self.means["xz"].n:
            raise PipelineError("no frame in the averaging window (wheel never steady and away "
                                "from the ends)")
        self.results = {"records": self.records,
                        "mean": {pl: m.result() for pl, m in self.means.items()},
                        "frames_in_window": self.means["xz"].n,
                        "profile_frames": self.prof_frames, "new_frames": self.n_new}


CG_MARKER = "cg_time.json"


def coarse_grain_run(setup: Setup, vtkdir: Path, force=False, quiet=False):
    """Every frame on both moving grids -> VTK series; window mean; per-frame records.

    ``cg_seconds`` is the wall-clock time of the pass that coarse-grained the frames
    (``vtk/cg_time.json``): a rerun that only reads the written frames reports that pass's time,
    not its own (``cg_reused``), or None where no pass recorded one."""
    t0 = time.time()
    res = _WheelFrames(setup, vtkdir, force=force, quiet=quiet).run().results
    dt = time.time() - t0
    marker = vtkdir / CG_MARKER
    res["cg_planes"] = 2 * len(res["records"])
    if res["new_frames"] == 0 and not force:
        prev = _read_marker(marker)
        return {**res, "cg_seconds": prev.get("seconds"), "cg_reused": True,
                "cg_planes_computed": prev.get("planes_computed")}
    _write_json(marker, {"seconds": dt, "planes_computed": res["new_frames"]})
    return {**res, "cg_seconds": dt, "cg_reused": False, "cg_planes_computed": res["new_frames"]}


def _profiles(setup: Setup, fs):
    """σ_zz under the wheel: yz plane, 4 voxels about y = 0 (thesis Fig. 53), middle x layer;
    xz plane, the column at the wheel centre, middle y layer."""
    syz = fs["yz"]["stress"][1, :, :, 2, 2]
    ny = syz.shape[0]
    yz = np.nanmean(syz[ny // 2 - 2: ny // 2 + 2], axis=0)
    sxz = fs["xz"]["stress"][:, 1, :, 2, 2]
    xz = sxz[sxz.shape[0] // 2]
    return {"yz": yz, "xz": xz}


def write_means(setup: Setup, vtkdir: Path, mean, n):
    """Window means on the wheel-relative grids (x' = x − x_wheel)."""
    from cg.vtk import write_npz, write_vti

    out = {}
    for pl, g in (("xz", setup.grid_xz0), ("yz", setup.grid_yz0)):
        meta = {"kind": "time average in the wheel frame (x' = x - x_wheel)", "frames": n,
                **setup.kernel.as_dict(), "grid": g.as_dict(), "reference_step": 0}
        write_vti(vtkdir / pl / "cg_mean.vti", g, mean[pl], meta)
        write_npz(vtkdir / pl / "cg_mean.npz", g, mean[pl], meta)
        out[pl] = str(vtkdir / pl / "cg_mean.vti")
    return out


# ------------------------------------------------------------------------------------------
# 4. analysis
# ------------------------------------------------------------------------------------------
def halfspace_sigma_zz(depth, p, area):
    """Elastic half-space, uniformly loaded circle of area A, on its axis, tension positive:
    σ_z = −p [1 − z³/(a² + z²)^{3/2}], a = √(A/π), depth z ≥ 0."""
    a2 = area / np.pi
    z = np.asarray(depth, float)
    return -p * (1.0 - z**3 / (a2 + z**2) ** 1.5)


def frohlich_sigma_zz(depth, p, area, nu):
    """Fröhlich's concentrated stress (Söhne's model of the stress under a tyre, the
    continuum model De Pue & Cornelis 2019 compare DEM with): a uniformly loaded circle of
    area A on its axis, tension positive, σ_z = −p [1 − (z/√(a² + z²))^ν], a = √(A/π): the
    point-load solution σ_z = −ν F cos^ν θ / (2π R²) integrated over the circle.  ν is the
    concentration factor (3: the elastic half-space, :func:`halfspace_sigma_zz`; Söhne:
    4 hard, 5 medium, 6 soft soil)."""
    a2 = area / np.pi
    z = np.asarray(depth, float)
    c = z / np.sqrt(a2 + z**2)
    with np.errstate(invalid="ignore"):             # above the interface (z < 0): NaN
        return np.where(z >= 0, -p * (1.0 - np.abs(c) ** nu), np.nan)


FROHLICH_NU = (3.0, 4.0, 5.0, 6.0)


def frohlich_fit(cg_prof, depth, m, Fz, A, nus=np.round(np.arange(1.5, 10.0001, 0.01), 2)):
    """The concentration factor ν whose Fröhlich profile (measured load and patch area) fits
    the CG σ_zz best in the interval ``m`` (least RMS), its errors, and the errors of ν = 3–6."""
    if not m.any():
        return {}
    p = Fz / A
    err = np.array([np.sqrt(np.mean((cg_prof[m] - frohlich_sigma_zz(depth[m], p, A, nu)) ** 2))
                    for nu in nus])
    k = int(np.argmin(err))
    nu = float(nus[k])
    by = {f"{v:g}": _agreement(cg_prof, frohlich_sigma_zz(depth, p, A, v), m, p, A, 1.0)
          for v in FROHLICH_NU}
    best = _agreement(cg_prof, frohlich_sigma_zz(depth, p, A, nu), m, p, A, 1.0)
    return {"nu_best": nu, "nu_searched": [float(nus[0]), float(nus[-1])],
            "nu_best_in_3_6": bool(3.0 <= nu <= 6.0), "at_search_bound": k in (0, len(nus) - 1),
            "best": best, "by_nu": by}


def _lowest_load(wl, t0):
    """The lowest running mean F_z (the controller's Fz_avg) once driving has started at t0."""
    m = wl["time"] > t0
    if not m.any():
        return {"Fz_avg_min_after_drive_N": None, "t_Fz_avg_min_s": None}
    k = int(np.argmin(np.where(m, wl["Fz_avg"], np.inf)))
    return {"Fz_avg_min_after_drive_N": float(wl["Fz_avg"][k]), "t_Fz_avg_min_s": float(wl["time"][k])}


def analyse(setup: Setup, cg):
    rec = cg["records"]
    win = [r for r in rec if r["in_window"]]
    wl = setup.wlog
    steps_w = np.array([r["step"] for r in win])
    t_lo, t_hi = steps_w.min() * setup.dt, steps_w.max() * setup.dt
    m_log = (wl["time"] >= t_lo) & (wl["time"] <= t_hi)
    load_target = setup.params["load_target"]       # what in.wheel controlled on
    Fz = float(np.mean(wl["Fz"][m_log]))
    wheel = {
        "load_target_N": load_target, "scale": setup.params["scale"],
        "vehicle_mass_kg": setup.params.get("vehicle_mass"), "n_wheels": setup.params.get("n_wheels"),
        "Fz_mean_N": Fz, "Fz_sd_N": float(np.std(wl["Fz"][m_log])),
        "Fx_mean_N": float(np.mean(wl["Fx"][m_log])), "Ty_mean_Nm": float(np.mean(wl["Ty"][m_log])),
        "sinkage_mean_m": float(np.mean(wl["sinkage"][m_log])),
        "sinkage_end_m": float(wl["sinkage"][-1]),
        "speed_m_s": float(setup.v["V"]), "slip": float(setup.v["SLIP"]),
        "drive_start_s": setup.drive_start,
        "Fz_avg_at_drive_start_N": float(np.interp(setup.drive_start, wl["time"], wl["Fz_avg"])),
        **_lowest_load(wl, setup.drive_start),
        "window_time_s": [t_lo, t_hi], "window_x_m": [win[0]["x_wheel"], win[-1]["x_wheel"]],
        "frames_in_window": len(win),
    }
    wheel["traction_ratio"] = wheel["Fx_mean_N"] / Fz
    wheel["Fz_window_vs_target"] = Fz / load_target - 1.0
    areas = np.array([r["patch_area"] for r in win], float)
    zint = np.array([r["patch_z_interface"] for r in win], float)
    A = float(np.nanmean(areas))
    z_int = float(np.nanmean(zint))
    patch = {"area_m2": A, "area_sd_m2": float(np.nanstd(areas)),
             "length_m": float(np.nanmean([r["patch_length"] for r in win])),
             "width_m": float(np.nanmean([r["patch_width"] for r in win])),
             "n_contacts": float(np.mean([r["patch_n"] for r in win])),
             "z_interface_m": z_int,
             "z_tips_m": float(np.mean([r["z_wheel"] for r in win])) - setup.RW,
             "area_at_thesis_scale_m2": A / (setup.RW / 0.75) ** 2, "thesis_estimate_B_m2": THESIS_B}
    # σ_zz profile under the wheel
    z = setup.grid_xz0.axis(2)
    prof_yz = np.nanmean([p["yz"] for p in cg["profile_frames"]], axis=0)
    prof_yz_sd = np.nanstd([p["yz"] for p in cg["profile_frames"]], axis=0)
    prof_xz = np.nanmean([p["xz"] for p in cg["profile_frames"]], axis=0)
    # bed stress before the wheel (reference frame 0, same grid columns, far from the wheel):
    # the stress increment of the wheel is sigma - sigma_0
    prof0 = cg.get("profile_ref")
    depth = z_int - z
    lo = setup.z_floor + MARGIN_BOTTOM_R * setup.r_mean
    hi = z_int - MARGIN_TOP_R * setup.r_mean
    inter = (z >= lo) & (z <= hi) & np.isfinite(prof_yz)
    p_mean = Fz / A
    factors = {k: v / THESIS_B for k, v in THESIS_AREAS.items()}
    comps = {}
    for lab, f in factors.items():
        Ak = f * A
        ana = halfspace_sigma_zz(depth, Fz / Ak, Ak)
        comps[lab] = _agreement(prof_yz, ana, inter, Fz / Ak, Ak, f)
        if prof0 is not None:
            comps[lab]["increment"] = _agreement(prof_yz - prof0, ana, inter, Fz / Ak, Ak, f)
    best = _best_area(prof_yz, depth, inter, Fz, A)
    frohlich = {"p_Pa": p_mean, "area_m2": A, "total": frohlich_fit(prof_yz, depth, inter, Fz, A)}
    if prof0 is not None:
        frohlich["increment"] = frohlich_fit(prof_yz - prof0, depth, inter, Fz, A)
    checks = _checks(prof_yz, z, inter, depth)
    boundaries = _boundaries(setup, win, p_mean, z_int, A)
    if prof0 is not None and inter.any():
        k = int(np.flatnonzero(inter)[0])           # the interval's lowest voxel, 3.7 r above the floor
        boundaries["floor_cg"] = {"z_m": float(z[k]), "height_above_floor_m": float(z[k] - setup.z_floor),
                                  "increment_Pa": float(-(prof_yz[k] - prof0[k])),
                                  "increment_over_p": float(-(prof_yz[k] - prof0[k]) / p_mean),
                                  "halfspace_over_p": float(-halfspace_sigma_zz(depth[k], p_mean, A) / p_mean)}
    halfspace = {
        "p_Pa": p_mean, "a_m": float(np.sqrt(A / np.pi)), "interval_z_m": [lo, hi],
        "interval_depth_m": [z_int - hi, z_int - lo],
        "interval_depth_over_a": [(z_int - hi) / np.sqrt(A / np.pi), (z_int - lo) / np.sqrt(A / np.pi)],
        "n_points": int(inter.sum()), "areas": comps, "best_fit": best,
        "profile": {"z_m": z, "depth_m": depth, "sigma_zz_yz_Pa": prof_yz, "sigma_zz_yz_sd_Pa": prof_yz_sd,
                    "sigma_zz_xz_Pa": prof_xz, "sigma_zz_bed_before_Pa": prof0,
                    "in_interval": inter},
    }
    return {"wheel": wheel, "patch": patch, "halfspace": halfspace, "frohlich": frohlich,
            "checks": checks, "boundaries": boundaries}


def _boundaries(setup, win, p, z_int, area):
    """Do the bin's walls touch the fields?  The wheel's increment of the normal stress on the
    floor under the contact patch and on each side wall beside it (window frames, against the
    same wall windows in the bed before the wheel, step 0), over the mean contact pressure
    p; the walls count as clear when every increment is below WALL_CLEAR_OVER_P · p.  The
    floor's half-space value (an infinitely deep elastic bed at the floor's depth) is given
    beside it."""
    out = {"threshold_over_p": WALL_CLEAR_OVER_P, "p_Pa": p,
           "definition": "normal stress on the wall (compression positive) from the engine's wall "
                         "contacts in the window the wheel loads most (floor: under the contact "
                         "patch; sides: over the patch length, floor to surface), window mean "
                         "minus the same windows at step 0, over p"}
    clear = True
    for name in BIN_WALLS:
        now = np.array([r.get(f"wall_{name}_Pa", np.nan) for r in win], float)
        before = np.array([r.get(f"wall_{name}_before_Pa", np.nan) for r in win], float)
        inc = now - before
        if not np.isfinite(inc).any():
            out[name] = None
            clear = False
            continue
        n = int(np.isfinite(inc).sum())
        d = {"stress_Pa": float(np.nanmean(now)), "before_Pa": float(np.nanmean(before)),
             "increment_Pa": float(np.nanmean(inc)),
             "increment_stderr_Pa": float(np.nanstd(inc) / np.sqrt(n)), "frames": n}
        d["increment_over_p"] = d["increment_Pa"] / p
        clear &= abs(d["increment_over_p"]) < WALL_CLEAR_OVER_P
        out[name] = d
    if out.get("floor"):
        out["floor"]["halfspace_over_p"] = float(
            -halfspace_sigma_zz(z_int - setup.z_floor, p, area) / p)
    out["walls_clear"] = bool(clear)
    return out


def _agreement(cg_prof, ana, m, p, area, factor):
    d = cg_prof[m] - ana[m]
    rel = np.abs(d) / np.abs(ana[m])
    return {"area_m2": area, "factor": factor, "p_Pa": p,
            "mean_rel_error": float(np.mean(rel)) if m.any() else np.nan,
            "max_rel_error": float(np.max(rel)) if m.any() else np.nan,
            "rms_error_over_p": float(np.sqrt(np.mean(d**2)) / p) if m.any() else np.nan,
            "mean_bias_over_p": float(np.mean(d) / p) if m.any() else np.nan}


def _best_area(cg_prof, depth, m, Fz, A):
    if not m.any():
        return {}
    fs = np.geomspace(0.1, 10.0, 401)
    err = [np.sqrt(np.mean((cg_prof[m] - halfspace_sigma_zz(depth[m], Fz / (f * A), f * A)) ** 2)) for f in fs]
    k = int(np.argmin(err))
    f = fs[k]
    ana = halfspace_sigma_zz(depth, Fz / (f * A), f * A)
    return {"factor": float(f), **_agreement(cg_prof, ana, m, Fz / (f * A), f * A, f)}


def _checks(prof, z, inter, depth):
    """σ_zz under the wheel compressive and decaying with depth in the interval."""
    s = prof[inter]
    dep = depth[inter]
    out = {"compressive": bool(s.size > 0 and np.all(s < 0))}
    if s.size >= 2:
        order = np.argsort(dep)
        mag = -s[order]
        # rank correlation of |σ_zz| with depth (negative = decays), and top vs bottom
        rd = np.argsort(np.argsort(dep[order]))
        rm = np.argsort(np.argsort(mag))
        rho = float(np.corrcoef(rd, rm)[0, 1]) if mag.size > 2 else float(np.sign(mag[-1] - mag[0]))
        out.update(spearman_depth_vs_magnitude=rho, top_Pa=float(-mag[0]), bottom_Pa=float(-mag[-1]),
                   decays=bool(mag[0] > mag[-1] and rho < 0))
    else:
        out.update(decays=False)
    return out


def reference_profile(setup: Setup, cg):
    """σ_zz of the bed before the wheel (step 0) on the same yz grid columns, averaged over the
    window's wheel positions (the bed's own, mostly gravitational, stress at that depth)."""
    from cg.fields import coarse_grain
    from cg.io import iter_frames

    fr0 = next(iter_frames(*setup.globs, steps=[0], dt=setup.dt))
    profs = []
    xs = [r["x_wheel"] for r in cg["records"] if r["in_window"]]
    for xw in np.linspace(min(xs), max(xs), 5):
        g = setup.grid_yz0.moved(center=(xw, setup.yc, setup.zc))
        f = coarse_grain(fr0, g, setup.kernel, fields=["stress"])
        s = f["stress"][1, :, :, 2, 2]
        ny = s.shape[0]
        profs.append(np.nanmean(s[ny // 2 - 2: ny // 2 + 2], axis=0))
    return np.mean(profs, axis=0)


# ------------------------------------------------------------------------------------------
# figures
# ------------------------------------------------------------------------------------------
def make_figures(setup: Setup, cg, res, figdir: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle, Wedge

    from cg.vtk import atomic_path

    figdir.mkdir(parents=True, exist_ok=True)
    mean = cg["mean"]
    win = [r for r in cg["records"] if r["in_window"]]
    zc_w = float(np.mean([r["z_wheel"] for r in win]))
    figs = []

    def save(fig, name):
        p = figdir / name
        with atomic_path(p) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
        plt.close(fig)
        figs.append(str(p))

    def tyre_overlay(ax, plane):
        if plane == "xz":
            ax.add_patch(Wedge((0, zc_w), setup.RW, 0, 360, width=setup.TREAD, color="tab:green", alpha=0.3, lw=0))
            ax.add_patch(Wedge((0, zc_w), setup.RIN, 0, 360, width=0.25 * setup.RIN, color="gold", alpha=0.3, lw=0))
        else:
            h = setup.WW / 2
            ax.add_patch(Rectangle((-h, zc_w - setup.RW), setup.WW, setup.TREAD, color="tab:green", alpha=0.3, lw=0))
            ax.add_patch(Rectangle((-h, zc_w - setup.RIN), setup.WW, 0.25 * setup.RIN, color="gold", alpha=0.3, lw=0))

    def coords(plane):
        g = setup.grid_xz0 if plane == "xz" else setup.grid_yz0
        h = g.axis(0) if plane == "xz" else g.axis(1)
        return g, h, g.axis(2)

    def mid(plane, a):
        return a[:, 1] if plane == "xz" else a[1]

    def panel(ax, plane, a, title, unit, signed=False, rho=None, vec=None):
        g, h, z = coords(plane)
        a = np.array(a, float)
        if rho is not None:
            a[~(rho > 0.3 * np.nanmax(rho))] = np.nan
        fin = a[np.isfinite(a)]
        if fin.size == 0:
            ax.set_title(title + " (no data)", fontsize=8)
            return
        if signed:
            v = np.percentile(np.abs(fin), 98) or 1.0
            vmin, vmax = -v, v
        else:
            vmin, vmax = np.percentile(fin, 2), np.percentile(fin, 98)
            if vmin == vmax:
                vmin, vmax = vmin - 1, vmax + 1
        cmap = plt.get_cmap("RdBu_r" if signed else "viridis").with_extremes(bad="white")
        H, Z = np.meshgrid(h, z, indexing="ij")
        im = ax.pcolormesh(H, Z, np.ma.masked_invalid(a), cmap=cmap, vmin=vmin, vmax=vmax, shading="gouraud")
        try:
            levels = np.linspace(vmin, vmax, 9)[1:-1]
            cs = ax.contour(H, Z, np.ma.masked_invalid(a), levels=levels, colors="k", linewidths=0.5)
            ax.clabel(cs, fontsize=5, fmt="%.3g")
        except (ValueError, TypeError):
            pass
        if vec is not None:
            u, w = vec
            s = max(1, len(h) // 25)
            ok = np.isfinite(a)
            ax.quiver(H[::s, ::s][ok[::s, ::s]], Z[::s, ::s][ok[::s, ::s]], u[::s, ::s][ok[::s, ::s]],
                      w[::s, ::s][ok[::s, ::s]], color="k", width=0.004)
        tyre_overlay(ax, plane)
        ax.axhline(setup.zsurf, color="0.5", lw=0.5, ls=":")
        ax.set_xlim(h[0], h[-1])
        ax.set_ylim(z[0], z[-1])
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=8)
        ax.set_xlabel(("x − x_wheel" if plane == "xz" else "y") + " (m)", fontsize=7)
        ax.set_ylabel("z (m)", fontsize=7)
        ax.tick_params(labelsize=6)
        cb = ax.figure.colorbar(im, ax=ax, shrink=0.8)
        cb.ax.tick_params(labelsize=6)
        cb.set_label(unit, fontsize=6)

    for plane in ("xz", "yz"):
        M = mean[plane]
        rho = mid(plane, M["density"])
        S = mid(plane, M["stress"])
        E = mid(plane, M["strain"])
        U = mid(plane, M["displacement"])
        h_i = 0 if plane == "xz" else 1
        hc = "x" if plane == "xz" else "y"
        panels = [
            ("ρ", rho, "kg/m³", False, None),
            (f"u (|u|, vectors u_{hc}, u_z)", np.linalg.norm(U, axis=-1), "m", False, (U[..., h_i], U[..., 2])),
            (f"σ_{hc}{hc}", S[..., h_i, h_i], "Pa", True, None),
            ("σ_zz", S[..., 2, 2], "Pa", True, None),
            (f"σ_{hc}z", S[..., h_i, 2], "Pa", True, None),
            ("P", mid(plane, M["pressure"]), "Pa", True, None),
            ("tr ε", np.trace(E, axis1=-2, axis2=-1), "–", True, None),
            ("ε_zz", E[..., 2, 2], "–", True, None),
            (f"ε_{hc}z", E[..., h_i, 2], "–", True, None),
            ("S = σ:ε̇", mid(plane, M["power_density"]), "W/m³", True, None),
        ]
        fig, axs = plt.subplots(4, 3, figsize=(12, 11) if plane == "xz" else (12, 10), layout="constrained")
        for ax in axs.flat[len(panels):]:
            ax.axis("off")
        for ax, (t, a, u, sg, vec) in zip(axs.flat, panels):
            panel(ax, plane, a, t, u, signed=sg, rho=rho, vec=vec)
        fig.suptitle(f"Vehicle on soil, time average over {cg['frames_in_window']} frames, {plane}-plane "
                     f"({'y = 0' if plane == 'xz' else 'x = wheel centre'}); cf. thesis Fig. "
                     f"{'51' if plane == 'xz' else '52'}", fontsize=9)
        save(fig, f"wheel_{plane}_fields.png")
        # Figs. 95-96: density with displacement vectors, magnified
        fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
        panel(ax, plane, rho, f"ρ and displacement u ({plane}-plane); cf. thesis Fig. {'95' if plane == 'xz' else '96'}",
              "kg/m³", rho=rho, vec=(U[..., h_i], U[..., 2]))
        save(fig, f"wheel_{plane}_rho_u.png")

    # Fig. 53: σ_zz under the wheel vs the half-space solution
    hs = res["halfspace"]
    pr = hs["profile"]
    z, depth, inter = np.asarray(pr["z_m"]), np.asarray(pr["depth_m"]), np.asarray(pr["in_interval"])
    fig, ax = plt.subplots(figsize=(6.5, 5), layout="constrained")
    sy, sd = np.asarray(pr["sigma_zz_yz_Pa"]), np.asarray(pr["sigma_zz_yz_sd_Pa"])
    ax.errorbar(sy / 1e3, z, xerr=sd / 1e3, fmt="o", ms=3, color="k", label="σ_zz,CG (yz plane, 4 voxels about y = 0)")
    ax.plot(np.asarray(pr["sigma_zz_xz_Pa"]) / 1e3, z, "s", ms=3, mfc="none", color="0.4", label="σ_zz,CG (xz plane, x = x_wheel)")
    if pr.get("sigma_zz_bed_before_Pa") is not None:
        ax.plot(np.asarray(pr["sigma_zz_bed_before_Pa"]) / 1e3, z, ":", color="0.5", label="bed before the wheel (step 0)")
    zz = np.linspace(0, depth.max(), 200)
    for (lab, c), col in zip(hs["areas"].items(), ("tab:red", "tab:blue", "tab:green", "tab:purple")):
        ax.plot(halfspace_sigma_zz(zz, c["p_Pa"], c["area_m2"]) / 1e3, res["patch"]["z_interface_m"] - zz,
                color=col, label=f"σ_zz,ana {lab}: A = {c['area_m2']:.3g} m² ({c['factor']:.2f} A_meas)")
    fr = res.get("frohlich")
    if fr:
        for nu, ls in zip(FROHLICH_NU, ("-", "--", "-.", ":")):
            ax.plot(frohlich_sigma_zz(zz, fr["p_Pa"], fr["area_m2"], nu) / 1e3,
                    res["patch"]["z_interface_m"] - zz, color="0.35", lw=0.8, ls=ls,
                    label=f"Fröhlich ν = {nu:g}, A_meas")
    lo, hi = hs["interval_z_m"]
    ax.axhline(lo, color="tab:blue", lw=0.8, ls="--")
    ax.axhline(hi, color="tab:blue", lw=0.8, ls="--")
    ax.plot([0], [hi], "o", color="tab:blue", mfc="none")
    ax.plot([0], [lo], "s", color="tab:blue", mfc="none")
    ax.axhline(res["patch"]["z_interface_m"], color="tab:green", lw=0.8, label="tyre–soil interface")
    ax.axhline(setup.z_floor, color="k", lw=0.8)
    ax.set_xlabel("σ_zz (kPa, tension positive)")
    ax.set_ylabel("z (m)")
    ax.set_ylim(setup.z_floor - 0.02, res["patch"]["z_interface_m"] + 0.05)
    smax = np.nanmax(np.abs(sy))
    ana_top = max(abs(halfspace_sigma_zz(res["patch"]["z_interface_m"] - hi, c["p_Pa"], c["area_m2"]))
                  for c in hs["areas"].values())
    ax.set_xlim(-1.3 * max(smax, ana_top) / 1e3, 0.1 * smax / 1e3)
    ax.legend(fontsize=6, loc="lower left")
    ax.set_title("σ_zz under the wheel vs elastic half-space (cf. thesis Fig. 53); "
                 "dashed: boundary-free interval", fontsize=8)
    save(fig, "wheel_sigma_zz_halfspace.png")

    # wheel time series
    wl = setup.wlog
    t = wl["time"]
    fig, axs = plt.subplots(5, 1, figsize=(7, 9), sharex=True, layout="constrained")
    tw = res["wheel"]["window_time_s"]
    for ax, (name, lab) in zip(axs, (("x", "x (m)"), ("sinkage", "sinkage (m)"), ("Fz", "F_z (N)"),
                                     ("Fx", "F_x (N)"), ("Ty", "T_y (N m)"))):
        ax.plot(t, wl[name], lw=0.6)
        if name == "Fz":
            ax.plot(t, wl["Fz_avg"], lw=0.8, color="k", label=f"average over FZWIN steps")
            ax.axhline(res["wheel"]["load_target_N"], color="tab:red", ls="--", label="target load")
            ax.legend(fontsize=6)
        ax.axvspan(tw[0], tw[1], color="0.9")
        ax.set_ylabel(lab, fontsize=8)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle("Wheel: position, sinkage, force and torque from the soil (shaded: averaging window)", fontsize=9)
    save(fig, "wheel_timeseries.png")
    return figs


# ------------------------------------------------------------------------------------------
# report
# ------------------------------------------------------------------------------------------
def render_report(data):
    r, m = data["run"], data["metrics"]
    w, pa, hs, ch = m["wheel"], m["patch"], m["halfspace"], m["checks"]
    cgs = data["cg"]
    L = [f"# Vehicle on soil (thesis §3.2, §4.3) — {r['size']} size", "",
         "Engine: LIGGGHTS-PUBLIC 3.8.0 (the thesis used AGX Dynamics). Scripts: "
         "`sims/liggghts/in.soil_bed`, `in.wheel`, `make_wheel.py`, `run_wheel.sh` "
         "(Table 3 mapping in the header of `in.soil_bed`).", "", "## Setup", "", "| | |", "|---|---|"]
    L.append(f"| soil bed | {r['n_particles']} spheres, {r['bed_mass_kg']:.4g} kg; bin {r['bin_m'][0]:.3g} × "
             f"{r['bin_m'][1]:.3g} m, surface at z = {r['z_surface_m']:.4g} m (packing fraction {r['packing_fraction']:.3f}); "
             f"pre-stressed to {r['pbed_Pa']:.3g} Pa, unloaded, settled under gravity |")
    if r.get("bed_prestress"):
        L.append(f"| pre-stress (measured) | {_prestress(r['bed_prestress'])} |")
    L.append(f"| tyre | R = {r['RW']:.4g} m (scale {w['scale']:.3g} of the thesis' 0.75 m), width {r['WW']:.4g} m, "
             f"{r['NLUG']} lugs of {r['TREAD']:.3g} m, friction {r['sim_params']['friction_tyre']:g} |")
    L.append(f"| load | target {w['load_target_N']:.4g} N ({w['vehicle_mass_kg']:g} kg / {w['n_wheels']:g} wheels "
             f"× scale²); pressed in at rest until t = {w['drive_start_s']:.3g} s, when the mean F_z "
             f"was {w['Fz_avg_at_drive_start_N']:.4g} N; mean F_z in window "
             f"{w['Fz_mean_N']:.4g} ± {w['Fz_sd_N']:.3g} N |")
    L.append(f"| drive | V = {w['speed_m_s']} m/s, slip {w['slip']}; mean traction F_x = {w['Fx_mean_N']:.4g} N "
             f"(F_x/F_z = {w['traction_ratio']:.3f}), torque T_y = {w['Ty_mean_Nm']:.4g} N m |")
    L.append(f"| sinkage (lug tips below the initial surface) | {w['sinkage_mean_m'] * 1e3:.3g} mm in the window, "
             f"{w['sinkage_end_m'] * 1e3:.3g} mm at the end |")
    L.append(f"| contact patch | {pa['area_m2']:.4g} ± {pa['area_sd_m2']:.2g} m² (convex hull of the tyre contacts, "
             f"{pa['n_contacts']:.0f} contacts, {pa['length_m']:.3g} × {pa['width_m']:.3g} m); "
             f"at thesis scale {pa['area_at_thesis_scale_m2']:.3g} m² (thesis estimate B = 0.23 m²) |")
    L.append(f"| CG | Gaussian R = {cgs['width_d']} d = {cgs['kernel']['width']:.4g} m (d = {cgs['mean_diameter_m']:.4g} m), "
             f"voxel {cgs['voxel_m']:.4g} m; xz grid {cgs['grid_xz']['shape']}, yz grid {cgs['grid_yz']['shape']}, "
             f"horizontally centred on the wheel every frame; "
             f"displacement reference = step 0 (settled bed, wheel at rest) |")
    L.append(f"| averaging | {w['frames_in_window']} frames, t = {w['window_time_s'][0]:.3f}–{w['window_time_s'][1]:.3f} s, "
             f"wheel at x = {w['window_x_m'][0]:.3f}–{w['window_x_m'][1]:.3f} m (≥ {cgs['end_margin_m']} m from the bin ends, at full speed) |")
    L.append(f"| run time | bed {r['bed_runtime']}; wheel {r['wheel_runtime']}; {_cg_time(r)} |")
    L += ["", "## σ_zz under the wheel vs the elastic half-space (Fig. 53)", "",
          f"p = F̄_z / A, depth from the tyre–soil interface z = {pa['z_interface_m']:.4g} m (load-weighted mean "
          f"contact height); boundary-free interval z = {hs['interval_z_m'][0]:.3g}–{hs['interval_z_m'][1]:.3g} m "
          f"(depth {hs['interval_depth_m'][0]:.3g}–{hs['interval_depth_m'][1]:.3g} m = "
          f"{hs['interval_depth_over_a'][0]:.2f}–{hs['interval_depth_over_a'][1]:.2f} a), {hs['n_points']} voxels.", "",
          "| area | A (m²) | p (kPa) | mean rel. error | max rel. error | RMS error / p | mean bias / p |",
          "|---|---|---|---|---|---|---|"]
    for lab, c in hs["areas"].items():
        L.append(f"| {lab} ({c['factor']:.2f} A_meas) | {c['area_m2']:.4g} | {c['p_Pa'] / 1e3:.3g} | "
                 f"{_pct(c['mean_rel_error'])} | {_pct(c['max_rel_error'])} | {_pct(c['rms_error_over_p'])} | "
                 f"{_pct(c['mean_bias_over_p'])} |")
    b = hs["best_fit"]
    if b:
        L.append(f"| best fit ({b['factor']:.2f} A_meas) | {b['area_m2']:.4g} | {b['p_Pa'] / 1e3:.3g} | "
                 f"{_pct(b['mean_rel_error'])} | {_pct(b['max_rel_error'])} | {_pct(b['rms_error_over_p'])} | "
                 f"{_pct(b['mean_bias_over_p'])} |")
    inc = hs["areas"].get("B", {}).get("increment")
    if inc:
        L += ["", f"With the bed's own stress before the wheel (step 0, mostly gravity) subtracted, area B: mean "
                  f"relative error {_pct(inc['mean_rel_error'])}, RMS / p {_pct(inc['rms_error_over_p'])}."]
    fr = m.get("frohlich") or {}
    if fr.get("total"):
        L += ["", "## σ_zz under the wheel vs Fröhlich/Söhne (concentration factor ν)", "",
              f"The measured load and patch area (p = {fr['p_Pa'] / 1e3:.3g} kPa, A = "
              f"{fr['area_m2']:.4g} m²), σ_z = −p [1 − (z/√(a² + z²))^ν] on the axis; ν = 3 is the "
              "half-space above.", "",
              "| ν | profile | mean rel. error | RMS error / p | mean bias / p |", "|---|---|---|---|---|"]
        for part in ("total", "increment"):
            f = fr.get(part)
            if not f:
                continue
            for lab, c in [*f["by_nu"].items(), (f"best {f['nu_best']:g}", f["best"])]:
                L.append(f"| {lab} | {part} | {_pct(c['mean_rel_error'])} | "
                         f"{_pct(c['rms_error_over_p'])} | {_pct(c['mean_bias_over_p'])} |")
        L += ["", f"Best-fitting ν (searched {fr['total']['nu_searched'][0]:g}–"
                  f"{fr['total']['nu_searched'][1]:g}): {fr['total']['nu_best']:g} for the total σ_zz"
                  + (f", {fr['increment']['nu_best']:g} for the wheel's increment" if fr.get("increment") else "")
                  + "."]
    bd = m.get("boundaries") or {}
    if bd:
        L += ["", "## Do the bin's walls touch the fields?", "",
              f"The wheel's increment of the normal stress on the bin walls (compression positive) from the "
              f"engine's wall contacts: the floor under the contact patch, each side wall over the patch "
              f"length from floor to surface; window mean minus the same windows at step 0, over "
              f"p = {bd['p_Pa'] / 1e3:.3g} kPa.", "",
              "| wall | before (kPa) | in window (kPa) | increment (kPa) | increment / p |", "|---|---|---|---|---|"]
        for name in BIN_WALLS:
            c = bd.get(name)
            if not c:
                L.append(f"| {name} | — | — | — | — |")
                continue
            L.append(f"| {name} | {c['before_Pa'] / 1e3:.3g} | {c['stress_Pa'] / 1e3:.3g} | "
                     f"{c['increment_Pa'] / 1e3:.3g} ± {c['increment_stderr_Pa'] / 1e3:.2g} | "
                     f"{_pct(c['increment_over_p'])} |")
        fl = bd.get("floor") or {}
        L += ["", (f"Walls clear of the fields (every |increment| < {100 * bd['threshold_over_p']:g} % of p): "
                   f"**{'yes' if bd['walls_clear'] else 'no'}**.")
              + (f" An infinitely deep elastic bed would carry {_pct(fl['halfspace_over_p'])} of p at the "
                 f"floor's depth." if fl.get("halfspace_over_p") is not None else "")]
        fc = bd.get("floor_cg")
        if fc:
            L += ["", f"CG: the wheel's σ_zz increment under it at {fc['height_above_floor_m'] * 1e3:.3g} mm above the "
                      f"floor (the interval's lowest voxel) is {_pct(fc['increment_over_p'])} of p (half-space: "
                      f"{_pct(fc['halfspace_over_p'])})."]
    L += ["", "## Checks", "",
          f"- σ_zz under the wheel compressive in the interval: {ch['compressive']}; decays with depth: "
          f"{ch.get('decays')} (from {ch.get('top_Pa', float('nan')) / 1e3:.3g} kPa to "
          f"{ch.get('bottom_Pa', float('nan')) / 1e3:.3g} kPa, rank correlation of |σ_zz| with depth "
          f"{ch.get('spearman_depth_vs_magnitude', float('nan')):.2f})", "",
          "## Figures", ""]
    for f in data["figures"]:
        L.append(f"- `{Path(f).name}`")
    L += ["", "VTK: `vtk/xz/cg.pvd`, `vtk/yz/cg.pvd` (every frame, moving grids; field data `wheel_center`), "
              "`vtk/{xz,yz}/cg_mean.vti` (window mean in wheel coordinates x' = x − x_wheel).", "",
          "## Caveats", "",
          ("- The thesis' tyre and load (s = 1); the width 0.6 R is ours (the thesis gives none)."
           if abs(w["scale"] - 1.0) < 1e-9 else
           "- The tyre is scaled (particles are not): R, width and load scale with s, s² keeps the thesis' mean "
           "contact pressure; the tread keeps its 5 cm at full size (1.4 mean particle diameters)."),
          "- AGX's cohesion (an adhesive force with an adhesive overlap) has no LIGGGHTS equivalent: sjkr is "
          "matched on the 20 N pull-off force, so the cohesive overlap is 0.76 mm, not 0.01 mm (in.soil_bed).",
          "- The load is controlled at script level (no free-body mesh in LIGGGHTS 3.8): F_z fluctuates about "
          "the target; the analytic p uses the measured mean F_z.",
          "- The half-space solution is for a static uniformly loaded circle on an infinitely deep elastic "
          "solid; the bed is elasto-plastic, finite (rigid floor), and the patch is a moving, lugged rectangle."]
    if r["size"] == "small":
        L.append("- Small size: a smoke test (a few hundred spheres, bed ~4 d deep, R = 1 d); its numbers are "
                 "not meaningful.")
    return "\n".join(L) + "\n"


def _prestress(b):
    """The bed's measured pre-stress in words (report and README)."""
    ok = "reached" if b["reached"] else "NOT reached"
    return (f"the plate held {b['held_Pa'] / 1e3:.4g} kPa over t = {b['held_window_s'][0]:.3g}–"
            f"{b['held_window_s'][1]:.3g} s (target {b['target_Pa'] / 1e3:.3g} kPa ± "
            f"{100 * b['tolerance']:g} %: {ok}; max {b['max_Pa'] / 1e3:.4g} kPa at {b['t_max_s']:.3g} s); "
            f"at the end of the bed stage ({b['t_end_s']:.3g} s) {b['end_Pa']:.3g} Pa on the plate "
            f"({'clear of the bed' if b['plate_clear_at_end'] else 'still touching the bed'}), "
            f"kinetic energy {b['ke_end_J']:.2g} J (`{Path(b['log']).name}`)")


def _cg_time(r):
    """The CG's run time for the report: the pass that computed the frames (a rerun that only
    read them says so)."""
    s = r.get("cg_seconds")
    if s is None:
        return "CG time not recorded (frames reused from a run before it was)"
    t = f"CG {s:.1f} s"
    done, n = r.get("cg_planes_computed"), r.get("cg_planes")
    if done is not None and n and done < n:
        t += f" ({done} of {n} frame grids computed in that pass, the rest reused)"
    return t + (" (the pass that computed the frames; this analysis reused them)"
                if r.get("cg_reused") else "")


def _pct(v):
    return "—" if v is None or not np.isfinite(v) else f"{100 * v:.1f} %"


def _stamp(code, analysed):
    return f"code {commit_label(code)}, analysed {analysed[:10]}"


def readme_block(data):
    """The README's paragraph of measured numbers for one wheel run (``metrics.json``'s
    contents), written by :func:`run` between the ``wheel-<size>`` markers."""
    r, m = data["run"], data["metrics"]
    w, pa, hs, fr, bd = m["wheel"], m["patch"], m["halfspace"], m.get("frohlich") or {}, m.get("boundaries") or {}
    b = hs["areas"]["B"]
    secs = [r.get("bed_seconds"), r.get("wheel_seconds"), r.get("cg_seconds")]
    total = sum(v for v in secs if v is not None)
    t = (f"bed {secs[0]:.0f} s, wheel {secs[1]:.0f} s, CG {secs[2]:.0f} s, {total / 60:.1f} min in all"
         if None not in secs else "run times in `report.md`")
    la, ncpu = [v for v in (r.get("load_average") or []) if v is not None], r.get("cpus")
    if la and ncpu:
        t += (f" (load average {max(la):.1f} on {ncpu} cores at the run's start or end"
              + (": a shared machine, the times are upper bounds)" if max(la) > ncpu + 0.5 else ")"))
    else:
        t += " (the machine's load was not recorded)"
    if (r.get("bed_marker") or {}).get("adopted"):
        t += (" (the bed from an earlier pass, adopted with `--reuse-bed`: its marker did not "
              "record today's bed settings)")
    bp = r.get("bed_prestress")
    pre = (f"Bed pre-stress held {bp['held_Pa'] / 1e3:.4g} kPa (target {bp['target_Pa'] / 1e3:.3g} "
           f"kPa), plate {'clear' if bp['plate_clear_at_end'] else 'still on the bed'} at the end. "
           if bp else "")
    load = (f"Pressed in at rest until t = {w['drive_start_s']:.3g} s, when the mean F_z was "
            f"{w['Fz_avg_at_drive_start_N']:.4g} N"
            + (f"; once driving, it fell to {w['Fz_avg_min_after_drive_N']:.4g} N at t = "
               f"{w['t_Fz_avg_min_s']:.3g} s" if w.get("Fz_avg_min_after_drive_N") is not None else "")
            + ". ")
    short = (f", {_pct(abs(w['Fz_window_vs_target']))} {'below' if w['Fz_window_vs_target'] < 0 else 'above'} it"
             if w.get("Fz_window_vs_target") is not None else "")
    L = [f"Measured by `make wheel-test SIZE={r['size']}` ({r['n_particles']} spheres, "
         f"{r['bin_m'][0]:.3g} × {r['bin_m'][1]:.3g} m bin, bed {r['z_surface_m']:.3g} m deep, tyre R = "
         f"{r['RW']:.3g} m, {r['np']} ranks): {t}. " + pre + load +
         f"Mean F_z {w['Fz_mean_N']:.4g} ± {w['Fz_sd_N']:.3g} N (target {w['load_target_N']:.4g} N{short}), "
         f"traction F_x/F_z = {w['traction_ratio']:.3f}, torque T_y = {w['Ty_mean_Nm']:.4g} N m, "
         f"sinkage {w['sinkage_mean_m'] * 1e3:.3g} mm, contact patch {pa['area_m2']:.3g} m² "
         f"({pa['length_m']:.3g} × {pa['width_m']:.3g} m). "
         f"Time-averaged over {w['frames_in_window']} frames in the wheel's frame, σ_zz under the wheel "
         f"against the elastic half-space under a uniformly loaded circle of the measured area "
         f"(p = {hs['p_Pa'] / 1e3:.3g} kPa): RMS error {_pct(b['rms_error_over_p'])} of p over depths "
         f"{hs['interval_depth_over_a'][0]:.2f}–{hs['interval_depth_over_a'][1]:.2f} a (mean relative error "
         f"{_pct(b['mean_rel_error'])}"
         + (f"; {_pct(b['increment']['mean_rel_error'])} with the bed's own stress before the wheel "
            f"subtracted" if b.get("increment") else "") + ")."]
    tot = fr.get("total") or {}
    if tot:
        rng = [tot["by_nu"][k]["rms_error_over_p"] for k in tot["by_nu"]]
        L.append(f" Fröhlich's concentrated stress (Söhne's tyre model) fits best at ν = {tot['nu_best']:g} "
                 f"(RMS {_pct(tot['best']['rms_error_over_p'])} of p; ν = 3–6: "
                 f"{_pct(min(rng))}–{_pct(max(rng))})"
                 + (f", the wheel's increment at ν = {fr['increment']['nu_best']:g}" if fr.get("increment") else "")
                 + ".")
    if bd:
        parts = [f"{n.replace('_', ' ')} {_pct(bd[n]['increment_over_p'])}" for n in BIN_WALLS if bd.get(n)]
        L.append(f" The wheel's increment of the bin walls' normal stress, over p: {', '.join(parts)} "
                 f"(walls clear, below {100 * bd['threshold_over_p']:g} %: {'yes' if bd['walls_clear'] else 'no'})"
                 + (f"; of the CG σ_zz just above the floor {_pct(bd['floor_cg']['increment_over_p'])} "
                    f"(half-space {_pct(bd['floor_cg']['halfspace_over_p'])})" if bd.get("floor_cg") else "")
                 + ".")
    L.append(f" ({_stamp(r['code'], r['analysed'])}; `results/{Path(r['resdir']).name}/report.md`.)")
    return "".join(L) + "\n"


def readme_slip_block(data):
    """The README's table of the slip series (``slip.json``'s contents)."""
    slips = ",".join(f"{r['slip']:g}" for r in data["rows"])
    L = [f"Measured by `make wheel-slip SIZE={data['size']} SLIPS={slips}`:", "",
         "| slip | F_z (N) | F_x/F_z | T_y (N m) | sinkage (mm) | frames |", "|---|---|---|---|---|---|"]
    for r in data["rows"]:
        L.append(f"| {r['slip']:g} | {r['Fz_mean_N']:.4g} ± {r['Fz_sd_N']:.2g} | {r['traction_ratio']:.3f} | "
                 f"{r['Ty_mean_Nm']:.4g} | {r['sinkage_mean_m'] * 1e3:.3g} | {r['frames_in_window']} |")
    L += ["", f"({_stamp(data['code'], data['analysed'])}; each row's wheel log and metrics in `slip.json`.)"]
    return "\n".join(L) + "\n"


# ------------------------------------------------------------------------------------------
# driver
# ------------------------------------------------------------------------------------------
def run(size="full", np_=2, runs="runs", results="results", vars_=None, width_d=None,
        end_margin=None, force_sim=False, force_bed=False, force_cg=False, figures=True,
        quiet=False, timeout=None, tag="", readme=None, reuse_sim=False, reuse_bed=False):
    """One wheel run end to end; with ``readme``, its numbers also replace the README's
    ``wheel-<size>`` block."""
    runs, results = Path(runs).resolve(), Path(results).resolve()
    rundir = runs / f"wheel_{size}{tag}"
    beddir = runs / "samples" / f"soil_bed_{size}"
    resdir = results / (("wheel" if size == "full" else f"wheel-{size}") + tag.replace("_", "-"))
    sim = simulate(size, np_, rundir, beddir, vars_=vars_, force=force_sim, force_bed=force_bed,
                   timeout=timeout, quiet=quiet, reuse=reuse_sim, reuse_bed=reuse_bed)
    setup = Setup(rundir, size, width_d=width_d, end_margin=end_margin, vars_=vars_)
    vtkdir = resdir / "vtk"
    cg = coarse_grain_run(setup, vtkdir, force=force_cg, quiet=quiet)
    cg["profile_ref"] = reference_profile(setup, cg)
    means = write_means(setup, vtkdir, cg["mean"], cg["frames_in_window"])
    res = analyse(setup, cg)
    figs = make_figures(setup, cg, res, resdir) if figures else []
    ref = setup.ref
    bed_runtime = _read(beddir / "runtime.txt")           # the bed's own record of its run
    area = (setup.x_hi - setup.x_lo) * (setup.y_hi - setup.y_lo)
    vol_p = float(np.sum(4.0 / 3.0 * np.pi * ref.radii**3))
    run_info = {
        "size": size, "np": np_, "rundir": str(rundir), "beddir": str(beddir), "resdir": str(resdir),
        "n_particles": int(len(ref.radii)), "bed_mass_kg": float(ref.masses.sum()),
        "bin_m": [setup.x_hi - setup.x_lo, setup.y_hi - setup.y_lo], "z_surface_m": setup.zsurf,
        "packing_fraction": vol_p / (area * (setup.zsurf - setup.z_floor)),
        "pbed_Pa": float(setup.v["PBED"]), "bed_prestress": bed_prestress(beddir, setup.v),
        "bed_marker": _read_marker(beddir / BED_MARKER) or None,
        "RW": setup.RW, "WW": setup.WW, "TREAD": setup.TREAD,
        "NLUG": int(setup.v["NLUG"]), "bed_runtime": bed_runtime,
        "wheel_runtime": sim.get("wheel_runtime"), "bed_seconds": _seconds(bed_runtime),
        "wheel_seconds": _seconds(sim.get("wheel_runtime")), "cg_seconds": cg["cg_seconds"],
        "cg_reused": cg["cg_reused"], "cg_planes_computed": cg["cg_planes_computed"],
        "cg_planes": cg["cg_planes"],
        "cpus": sim.get("cpus"), "load_average": [sim.get("load_average_start"), sim.get("load_average_end")],
        "frames": len(cg["records"]), "vars": vars_ or "", "sim_params": setup.params,
        "code": code_version(), "analysed": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    data = {"test": "wheel", "run": run_info, "cg": setup.as_dict(), "metrics": res,
            "frames": cg["records"], "figures": figs, "vtk": {"xz": str(vtkdir / "xz" / "cg.pvd"),
                                                               "yz": str(vtkdir / "yz" / "cg.pvd"), "mean": means}}
    resdir.mkdir(parents=True, exist_ok=True)
    _write_json(resdir / "metrics.json", data)
    from cg.vtk import atomic_path
    with atomic_path(resdir / "report.md") as tmp:
        Path(tmp).write_text(render_report(_clean(data)))
    if readme is not None:
        _write_readme(readme, f"wheel-{size}", readme_block(_clean(data)))
    if not quiet:
        b = res["halfspace"]["areas"]["B"]
        print(f"wheel ({size}): {run_info['n_particles']} spheres, {cg['frames_in_window']} frames averaged; "
              f"sigma_zz vs half-space (A_meas = {res['patch']['area_m2']:.4g} m2): mean rel. error "
              f"{_pct(b['mean_rel_error'])}; best-fit area {res['halfspace']['best_fit'].get('factor', float('nan')):.2f} "
              f"A_meas; results in {resdir}")
    return data


SLIP_KEYS = ("Fz_mean_N", "Fz_sd_N", "Fx_mean_N", "Ty_mean_Nm", "traction_ratio",
             "sinkage_mean_m", "sinkage_end_m")


def _write_readme(readme, name, block):
    from .readme import ReadmeError, replace_block
    try:
        replace_block(readme, name, block)
    except ReadmeError as e:
        raise PipelineError(f"{e} (results are written; --no-readme skips the README)") from None
    log.info("%s: block %s rewritten", readme, name)


def run_slips(slips, size="full", np_=2, runs="runs", results="results", vars_=None,
              quiet=False, timeout=None, figures=True, readme=None):
    """The wheel at each slip (one bed, one run and result folder per slip: ``_slip<s>``; the
    size's own slip is the plain wheel run, reused when up to date), and sinkage, traction F_x/F_z and torque against slip: ``results/wheel[-small]-slip/``
    ``slip.json``, ``report.md`` and ``wheel_slip.png``, each number with the wheel log
    (``post/wheel.txt``) it comes from."""
    slips = [float(v) for v in slips]
    if len(slips) < 1 or len(set(slips)) != len(slips) or not all(-1 < v < 1 for v in slips):
        raise PipelineError(f"--slips: distinct values in (-1, 1), got {slips}")
    rows = []
    default = float(read_size_vars(size, vars_)["SLIP"])
    for sl in sorted(slips):
        if sl == default:               # the size's own slip: the plain `make wheel-test` run
            d = run(size, np_, runs, results, vars_=vars_, quiet=quiet, timeout=timeout,
                    figures=figures)
        else:
            d = run(size, np_, runs, results, vars_=f"{vars_ or ''} -var SLIP {sl:g}".strip(),
                    quiet=quiet, timeout=timeout, tag=f"_slip{sl:g}", figures=figures)
        w = d["metrics"]["wheel"]
        if abs(w["slip"] - sl) > 1e-12:
            raise PipelineError(f"slip {sl:g}: the run reports slip {w['slip']!r}")
        rows.append({"slip": sl, **{k: w[k] for k in SLIP_KEYS},
                     "frames_in_window": w["frames_in_window"],
                     "wheel_log": str(Path(d["run"]["rundir"]) / "post" / "wheel.txt"),
                     "metrics": str(Path(d["run"]["resdir"]) / "metrics.json")})
    out = Path(results).resolve() / (("wheel" if size == "full" else f"wheel-{size}") + "-slip")
    out.mkdir(parents=True, exist_ok=True)
    data = {"test": "wheel-slip", "size": size, "np": np_, "vars": vars_ or "", "rows": rows,
            "code": code_version(), "analysed": time.strftime("%Y-%m-%dT%H:%M:%S")}
    _write_json(out / "slip.json", data)
    L = [f"# Wheel against slip — {size} size", "",
         "Each row is one run of `make wheel-test` at that slip (same bed); means over its averaging "
         "window from the wheel log.", "",
         "| slip | F_z (N) | F_x (N) | F_x/F_z | T_y (N m) | sinkage (mm) | frames | wheel log |",
         "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['slip']:g} | {r['Fz_mean_N']:.4g} ± {r['Fz_sd_N']:.2g} | {r['Fx_mean_N']:.4g} | "
                 f"{r['traction_ratio']:.3f} | {r['Ty_mean_Nm']:.4g} | {r['sinkage_mean_m'] * 1e3:.3g} | "
                 f"{r['frames_in_window']} | `{r['wheel_log']}` |")
    from cg.vtk import atomic_path

    with atomic_path(out / "report.md") as tmp:
        Path(tmp).write_text("\n".join(L) + "\n")
    if figures:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        sl = [r["slip"] for r in rows]
        fig, axs = plt.subplots(1, 3, figsize=(10, 3.2), layout="constrained")
        for ax, (k, lab, f) in zip(axs, (("traction_ratio", "F_x / F_z", 1.0),
                                         ("Ty_mean_Nm", "T_y (N m)", 1.0),
                                         ("sinkage_mean_m", "sinkage (mm)", 1e3))):
            ax.plot(sl, [r[k] * f for r in rows], "o-")
            ax.set_xlabel("slip")
            ax.set_ylabel(lab)
        fig.suptitle(f"Wheel against slip ({size}): window means from the wheel log", fontsize=9)
        with atomic_path(out / "wheel_slip.png") as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)
    if readme is not None:
        _write_readme(readme, f"wheel-slip-{size}", readme_slip_block(_clean(data)))
    return data


def make_parser():
    ap = argparse.ArgumentParser(prog="python -m pipelines.wheel", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", choices=tuple(SIZES), default="full",
                    help="small (smoke test), full (tyre scaled by 0.5) or thesis (the thesis' tyre and load)")
    ap.add_argument("--np", type=int, default=2, dest="np_")
    ap.add_argument("--runs", default="runs")
    ap.add_argument("--results", default="results")
    ap.add_argument("--vars", default=None, help='LIGGGHTS overrides, e.g. "-var V 0.5"')
    ap.add_argument("--width-d", type=float, default=None)
    ap.add_argument("--end-margin", type=float, default=None)
    ap.add_argument("--timeout", type=float, default=None, help="LIGGGHTS wall-clock limit (s)")
    ap.add_argument("--force-sim", action="store_true")
    ap.add_argument("--reuse-sim", action="store_true",
                    help="analyse the finished simulation in the run folder even if its recorded "
                    "inputs differ from today's (its marker still has to be there)")
    ap.add_argument("--force-bed", action="store_true")
    ap.add_argument("--reuse-bed", action="store_true",
                    help="run the wheel on the finished bed in the bed folder even if its marker is "
                    "missing or records other bed settings; the marker then records it as adopted")
    ap.add_argument("--force-cg", action="store_true")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--slips", default=None,
                    help="comma-separated slips, e.g. 0.05,0.1,0.2: one run each and the "
                    "sinkage, traction and torque against slip (results/wheel-slip)")
    ap.add_argument("--readme", default=str(ROOT / "README.md"),
                    help="README whose wheel-<size> (or wheel-slip-<size>) block gets this run's "
                    "numbers (not at small size)")
    ap.add_argument("--no-readme", action="store_true", help="leave the README alone")
    ap.add_argument("-q", "--quiet", action="store_true")
    return ap


def main(argv=None):
    a = make_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING if a.quiet else logging.INFO, format="%(message)s")
    readme = None if (a.no_readme or a.size == "small") else a.readme
    try:
        if a.slips:
            try:
                slips = [float(v) for v in a.slips.split(",") if v.strip()]
            except ValueError:
                raise PipelineError(f"--slips: numbers separated by commas, got {a.slips!r}") from None
            run_slips(slips, a.size, a.np_, a.runs, a.results, a.vars, a.quiet, a.timeout,
                      not a.no_figures, readme=readme)
            return 0
        run(a.size, a.np_, a.runs, a.results, a.vars, a.width_d, a.end_margin, a.force_sim,
            a.force_bed, a.force_cg, not a.no_figures, a.quiet, a.timeout, readme=readme,
            reuse_sim=a.reuse_sim, reuse_bed=a.reuse_bed)
    except PipelineError as e:
        print(f"pipelines.wheel: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
