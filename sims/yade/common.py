"""common.py -- shared model, walls, controller loop and exports of the YADE scripts.

Imported by the scripts in this folder (run as ``yade -n -x SCRIPT.py``; ``run.sh`` does that).
It mirrors ``sims/liggghts/inc/*.in``: the same material, contact model, time step, six wall
plates, output intervals and output meaning.  See README.md for the model and the file formats.

Parameters are environment variables (``run.sh ... VARS="NAME=value ..."`` sets them); every
script declares its own with :func:`par` and writes them all to ``run.json``.
"""
import json
import math
import os
import sys
import time

import numpy as np
from yade import *          # noqa: F401,F403  (O, FrictMat, Sphere, engines, Vector3, ...)
from yade import utils, pack
from yade.minieigenHP import Matrix3, Vector3, Quaternion  # noqa: F401

FORMAT = "cg-yade-frame/1"
WALL_NAMES = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")
WALL_AXIS = (0, 0, 1, 1, 2, 2)
WALL_INWARD = (1, -1, 1, -1, 1, -1)          # sign of the inward normal along the axis

# ---- material (sims/liggghts/inc/materials.in; thesis Table 2 + our choices) -----------------
E_PART, E_WALL, NU, RHO, E_REST = 1.0e8, 1.0e11, 0.3, 2000.0, 0.5
RADII = (0.020, 0.017, 0.012)                 # sample_random radii (m)
MASS_FRACTIONS = (0.5, 0.3, 0.2)              # ... and their mass fractions
PLATE_FACTOR = 1.3                            # plate half-size = 1.3 x largest box half-extent

SIZE_DEFAULTS = {   # inc/size_small.in, inc/size_full.in
    "small": dict(NPART=300, PHI0=0.30, NCUBE=5, DUMPEVERY=80, WALLEVERY=8, TGRAV=0.8, TPROBE=0.6),
    "full": dict(NPART=24764, PHI0=0.30, NCUBE=25, DUMPEVERY=800, WALLEVERY=8, TGRAV=2.4, TPROBE=2.0),
}

PARAMS = {}


def par(name, default):
    """Parameter ``name``: the environment variable of that name if set, else ``default``
    (converted to the type of ``default``).  Recorded in run.json."""
    raw = os.environ.get(name)
    if raw is None or raw == "":
        val = default
    else:
        try:
            val = type(default)(float(raw)) if isinstance(default, int) and not isinstance(default, bool) \
                else type(default)(raw)
        except ValueError:
            raise SystemExit(f"ERROR: parameter {name}={raw!r} is not a {type(default).__name__}")
    PARAMS[name] = val
    return val


def size_par(name):
    size = par("SIZE", "small")
    if size not in SIZE_DEFAULTS:
        raise SystemExit(f"ERROR: SIZE must be small or full, not {size!r}")
    return par(name, SIZE_DEFAULTS[size][name])


def log(msg):
    print(msg, flush=True)


# ---- contact model ------------------------------------------------------------------------
def estar(e1, e2, nu1=NU, nu2=NU):
    return 1.0 / ((1 - nu1 ** 2) / e1 + (1 - nu2 ** 2) / e2)


def beta_n(e=E_REST):
    """YADE MindlinPhys.betan that gives LIGGGHTS' Hertz damping for restitution e.

    LIGGGHTS (normal_model_hertz): F_damp = 2 sqrt(5/6) |b| sqrt(S_n m*) v_n with
    b = ln e / sqrt(ln^2 e + pi^2), S_n = 2 E* sqrt(R* delta).  YADE (Law2_..._Mindlin with
    betan): F_damp = 2 betan sqrt(m* k_n) v_n with k_n = 3/2 kno sqrt(delta) = S_n.
    Hence betan = sqrt(5/6) |b| (0.19668 for e = 0.5)."""
    le = math.log(e)
    return math.sqrt(5.0 / 6.0) * abs(le) / math.sqrt(le * le + math.pi ** 2)


ESTAR_WALL = estar(E_PART, E_WALL)     # LIGGGHTS' sphere-wall effective modulus (1.0978e8 Pa)


def wall_kno(r):
    """Hertz coefficient of a sphere-plane contact as in LIGGGHTS (R* = r): 4/3 E* sqrt(r)."""
    return 4.0 / 3.0 * ESTAR_WALL * math.sqrt(r)


def wall_poisson_equivalent():
    """Wall Poisson ratio that makes YADE's sphere-Box contact exactly LIGGGHTS' sphere-plane one.

    YADE's Ig2_Box_Sphere_ScGeom gives refR1 = refR2 = r, so Ip2_FrictMat_FrictMat_MindlinPhys
    uses R* = r/2 and kno = 4/3 E_Y sqrt(r/2): a factor sqrt(2) softer than the Hertz
    sphere-plane contact 4/3 E* sqrt(r) of LIGGGHTS (R* = r).  Its effective modulus is
    E_Y = 1 / ((1 - nu^2)/E_part + (1 - nu_w^2)/E_wall); choosing nu_w so that
    E_Y = sqrt(2) E* gives kno = 4/3 E* sqrt(r) for every radius, and with it the same damping
    (YADE's cn = 2 betan sqrt(m k_n) with k_n = 3/2 kno sqrt(delta)).  E_wall = 1e11 is kept;
    nu_w = 16.3 is only an effective number: the wall Poisson ratio enters nothing else
    (walls are rigid and the contacts frictionless; it would distort the shear stiffness kso
    of a frictional wall contact)."""
    c = 1.0 / (math.sqrt(2.0) * ESTAR_WALL) - (1 - NU ** 2) / E_PART     # (1 - nu_w^2)/E_wall
    return math.sqrt(1.0 - E_WALL * c)


WALLMODE = par("WALLMODE", "material")
if WALLMODE not in ("material", "python", "yade"):
    raise SystemExit(f"ERROR: WALLMODE must be material, python or yade, not {WALLMODE!r}")


def materials():
    """Particles: E 1e8, nu 0.3, density 2000, frictionless.  Walls: E 1e11, frictionless, and
    nu = wall_poisson_equivalent() (WALLMODE=material, default: the LIGGGHTS sphere-plane Hertz
    stiffness at no cost) or 0.3 (WALLMODE=python: the same stiffness by resetting kno of every
    sphere-wall contact each step in Python, 1.5x slower, for checking; WALLMODE=yade: 0.3
    and YADE's own R* = r/2, sqrt 2 softer wall contacts)."""
    nu_w = wall_poisson_equivalent() if WALLMODE == "material" else NU
    O.materials.append(FrictMat(young=E_PART, poisson=NU, frictionAngle=0.0, density=RHO,
                                label="grains"))
    O.materials.append(FrictMat(young=E_WALL, poisson=nu_w, frictionAngle=0.0, density=RHO,
                                label="walls"))


def mean_sphere_volume():
    nf = [w / r ** 3 for w, r in zip(MASS_FRACTIONS, RADII)]
    s = sum(nf)
    return sum(n / s * 4.0 / 3.0 * math.pi * r ** 3 for n, r in zip(nf, RADII))


def number_counts(n):
    """Exact counts per radius class for n spheres (number fractions ~ w_i / r_i^3, largest
    remainder rounding).  LIGGGHTS draws the class of each sphere at random instead."""
    nf = np.array([w / r ** 3 for w, r in zip(MASS_FRACTIONS, RADII)])
    nf /= nf.sum()
    raw = n * nf
    cnt = np.floor(raw).astype(int)
    for k in np.argsort(-(raw - cnt))[: n - cnt.sum()]:
        cnt[k] += 1
    return [int(c) for c in cnt]


# ---- walls --------------------------------------------------------------------------------
def add_walls(planes):
    """Six zero-thickness Box plates at ``planes`` = (xlo, xhi, ylo, yhi, zlo, zhi); body ids
    0..5 in that order (= LIGGGHTS mesh index).  Plates are squares of half-size
    1.3 x the largest box half-extent centred on the face (they overlap at the edges)."""
    planes = [float(p) for p in planes]
    lo, hi = np.array(planes[0::2]), np.array(planes[1::2])
    c = 0.5 * (lo + hi)
    S = PLATE_FACTOR * 0.5 * float(np.max(hi - lo))
    ids = []
    for k, name in enumerate(WALL_NAMES):
        a = WALL_AXIS[k]
        cen = c.copy()
        cen[a] = planes[k]
        ext = [S, S, S]
        ext[a] = 0.0
        b = utils.box(center=tuple(cen), extents=tuple(ext), fixed=True, material="walls",
                      wire=True)
        ids.append(O.bodies.append(b))
    assert ids == list(range(6)), "walls must be the first six bodies"
    return ids


def wall_planes():
    """Current planes (xlo, xhi, ylo, yhi, zlo, zhi) from the wall centres."""
    return [O.bodies[k].state.pos[WALL_AXIS[k]] for k in range(6)]


def box_lengths():
    p = wall_planes()
    return p[1] - p[0], p[3] - p[2], p[5] - p[4]


def wall_pressures():
    """Compression-positive wall pressures |F.n| / face area (same as inc/wallvars.in)."""
    Lx, Ly, Lz = box_lengths()
    A = (Ly * Lz, Ly * Lz, Lx * Lz, Lx * Lz, Lx * Ly, Lx * Ly)
    return [-WALL_INWARD[k] * O.forces.f(k)[WALL_AXIS[k]] / A[k] for k in range(6)]


# ---- samples ------------------------------------------------------------------------------
def load_sample(sampledir):
    """Walls at the sample's final planes, spheres at its positions with its velocities.
    Body ids equal the sample's ids (walls 0..5 first)."""
    path = os.path.join(sampledir, "sample.npz")
    if not os.path.isfile(path):
        raise SystemExit(f"ERROR: {path} missing (run sims/yade/run.sh sample_random first)")
    s = np.load(path)
    materials()
    add_walls(s["planes"])
    # the integrator's velocity is the leapfrog one (t - dt/2): restart from it if present
    vel = s["vel_leapfrog"] if "vel_leapfrog" in s.files else s["vel"]
    for i, x, v, r in zip(s["ids"], s["pos"], vel, s["radius"]):
        b = utils.sphere(tuple(x), float(r), material="grains")
        bid = O.bodies.append(b)
        if bid != int(i):
            raise SystemExit(f"ERROR: {path}: particle id {i} became body {bid}")
        O.bodies[bid].state.vel = tuple(v)
    return s


def save_sample(outdir, extra=None):
    """sample.npz (a frame file plus ``planes``) and sample.walls (one line of planes)."""
    arrays = frame_arrays()
    arrays["planes"] = np.array(wall_planes())
    if extra:
        arrays.update(extra)
    np.savez_compressed(os.path.join(outdir, "sample.npz"), **arrays)
    with open(os.path.join(outdir, "sample.walls"), "w") as f:
        f.write(" ".join("%.17g" % p for p in wall_planes()) + "\n")


# ---- engines ------------------------------------------------------------------------------
def engines(gravity=0.0):
    """ForceResetter, collider, Hertz-Mindlin loop, the per-step controller (PyRunner, before
    the integrator: it sees the forces of the current positions), NewtonIntegrator without
    numerical damping."""
    import builtins
    builtins._cg_yade_step = _step
    O.engines = [
        ForceResetter(),
        # verletDist -0.1 (bounds grown by 0.1 of the smallest radius) instead of YADE's -0.5:
        # same contacts (the collider reruns before any pair can touch unseen), about half the
        # candidate pairs the interaction loop visits (sims/yade/README.md)
        InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Box_Aabb()], verletDist=par("VERLET", -0.1)),
        InteractionLoop([Ig2_Sphere_Sphere_ScGeom(), Ig2_Box_Sphere_ScGeom()],
                        [Ip2_FrictMat_FrictMat_MindlinPhys(betan=beta_n(), betas=0.0)],
                        [Law2_ScGeom_MindlinPhys_Mindlin()]),
        PyRunner(command="_cg_yade_step()", iterPeriod=1, initRun=True, label="cgstep"),
        NewtonIntegrator(damping=0.0, gravity=(0, 0, -gravity), label="newton"),
    ]


_RUN = None


def _step():
    _RUN.step()


class Run:
    """The per-step loop of a test.  Each iteration n (time t = n dt, before the integrator):

    1. (WALLMODE=python only) sphere-wall contacts get the LIGGGHTS Hertz coefficient
       (:func:`wall_kno`),
    2. ``control(run)`` sets the wall velocities for the move n -> n+1 (from the forces at t),
    3. every WALLEVERY steps (n > 0) a row of post/walls.txt, every DUMPEVERY steps (n >= 0)
       post/frame_<n>.npz,
    4. ``extra(run)`` (optional) e.g. for post/shear.txt.
    """

    def __init__(self, outdir, dumpevery, wallevery, control=None, extra=None, dumps=True,
                 walllog=True, wallfix=None):
        global _RUN
        _RUN = self
        self.out = outdir
        self.post = os.path.join(outdir, "post")
        os.makedirs(self.post, exist_ok=True)
        self.dumpevery, self.wallevery = int(dumpevery), int(wallevery)
        # window of the time-averaged velocity of each dump (as LIGGGHTS' fix ave/atom in
        # sims/liggghts/inc/dumps.in): the displacement over the VWIN steps before the dump
        self.vwin = max(1, min(par("VWIN", 400), self.dumpevery))
        self.xwin = None
        self.control, self.extra = control, extra
        self.dumps = dumps
        self.wallfix = (WALLMODE == "python") if wallfix is None else wallfix
        self.t0_wall = time.time()
        self.nframes = 0
        self.wlog = None
        self.kno_cache = {}
        if walllog:
            self.wlog = open(os.path.join(self.post, "walls.txt"), "w")
            head = "# time step"
            for w in WALL_NAMES:
                names = [f"{w}_{c}" for c in ("x", "y", "z", "vx", "vy", "vz", "fx", "fy", "fz")]
                head += "  " + " ".join(names)
            self.wlog.write(head + "\n")
            write_sim_params(self.post)
        self.n = 0

    def fix_wall_contacts(self):
        for w in range(6):
            for I in O.interactions.withBody(w):       # real interactions only
                pid = I.id2 if I.id1 == w else I.id1
                k = self.kno_cache.get(pid)
                if k is None:
                    k = self.kno_cache[pid] = wall_kno(O.bodies[pid].shape.radius)
                if I.phys.kno != k:
                    I.phys.kno = k

    def step(self):
        n = O.iter
        self.n = n
        if self.wallfix:
            self.fix_wall_contacts()
        if self.control is not None:
            self.control(self)
        if self.wlog is not None and n > 0 and n % self.wallevery == 0:
            row = ["%.17g" % (n * O.dt), "%d" % n]
            for k in range(6):
                st = O.bodies[k].state
                f = O.forces.f(k)
                row += ["%.17g" % v for v in (*st.pos, *st.vel, *f)]
            self.wlog.write(" ".join(row) + "\n")
        if self.dumps and n % self.dumpevery == 0:
            extra = {"velocity_window_s": np.array(0.0)}
            if self.xwin is not None and self.xwin[0] == n - self.vwin:
                ids, x0 = self.xwin[1], self.xwin[2]
                x1 = np.array([_v(O.bodies[int(i)].state.pos) for i in ids], dtype=float).reshape(-1, 3)
                extra = {"vel_window_ids": ids, "vel_window": (x1 - x0) / (self.vwin * O.dt),
                         "velocity_window_s": np.array(self.vwin * O.dt)}
            export_frame(os.path.join(self.post, f"frame_{n}.npz"), extra)
            self.nframes += 1
            self.xwin = None
        if self.dumps and (n + self.vwin) % self.dumpevery == 0:
            sph = [b for b in O.bodies if b is not None and isinstance(b.shape, Sphere)]
            self.xwin = (n, np.array([b.id for b in sph], dtype=np.int64),
                         np.array([_v(b.state.pos) for b in sph], dtype=float).reshape(-1, 3))
        if self.extra is not None:
            self.extra(self)

    def close(self):
        if self.wlog is not None:
            self.wlog.close()
            self.wlog = None


# ---- exports ------------------------------------------------------------------------------
def _v(x):
    return (x[0], x[1], x[2])


def frame_arrays():
    """Everything of one frame as numpy arrays (see README.md, 'Frame files').

    Call it from inside the step (the controller does, before the integrator) so that
    positions, contacts and forces belong to the same instant."""
    bodies = [b for b in O.bodies if b is not None]
    nb = max(b.id for b in bodies) + 1
    pos_all = np.zeros((nb, 3))
    for b in bodies:
        pos_all[b.id] = _v(b.state.pos)
    sph = [b for b in bodies if isinstance(b.shape, Sphere)]
    is_wall = np.zeros(nb, bool)
    for b in bodies:
        if isinstance(b.shape, (Box, Facet, Wall)):     # walls: every body that is not a sphere
            is_wall[b.id] = True
        elif not isinstance(b.shape, Sphere):
            raise RuntimeError(f"body {b.id}: a {type(b.shape).__name__}; the exporter knows "
                               "spheres and walls (Box, Facet, Wall) only")
    ids = np.array([b.id for b in sph], dtype=np.int64)
    pos = pos_all[ids].reshape(-1, 3)
    vhalf = np.array([_v(b.state.vel) for b in sph], dtype=float).reshape(-1, 3)
    rad = np.array([b.shape.radius for b in sph], dtype=float)
    mass = np.array([b.state.mass for b in sph], dtype=float)
    types = np.array([b.material.id for b in sph], dtype=np.int64)      # species: material id
    force = np.array([_v(O.forces.f(b.id)) for b in sph], dtype=float).reshape(-1, 3)
    # YADE's leapfrog velocity is that of the last move (t - dt/2); synchronise it with the
    # positions and forces of this instant: v(t) = v(t - dt/2) + (F/m + g) dt/2
    grav = np.zeros(3)
    for e in O.engines:
        if isinstance(e, NewtonIntegrator):
            grav = np.array(_v(e.gravity))
    dyn = np.array([b.dynamic for b in sph], dtype=bool)
    vel = vhalf + dyn[:, None] * (force / mass[:, None] + grav) * (0.5 * O.dt)
    periodic = bool(O.periodic)
    walls6 = nb >= 6 and bool(is_wall[:6].all())
    if walls6:
        planes = wall_planes()
        V = (planes[1] - planes[0]) * (planes[3] - planes[2]) * (planes[5] - planes[4])
        box = np.array(planes, dtype=float).reshape(3, 2)
    elif periodic:
        V = O.cell.volume
        box = np.array([[0.0, O.cell.hSize[a, a]] for a in range(3)])
    else:
        V = 0.0
        box = np.full((3, 2), np.nan)
    rows, cdist = [], []
    for I in O.interactions:
        if not I.isReal:
            continue
        F2 = I.phys.normalForce + I.phys.shearForce          # force on id2
        g = I.geom
        rows.append((I.id1, I.id2, *_v(F2), *_v(g.contactPoint), *_v(g.normal),
                     g.penetrationDepth))
        if periodic:
            cdist.append(_v(I.cellDist))
    T = np.array(rows, dtype=float).reshape(-1, 12)
    id1, id2 = T[:, 0].astype(np.int64), T[:, 1].astype(np.int64)
    F2, cp, nrm, pen = T[:, 2:5], T[:, 5:8], T[:, 8:11], T[:, 11]
    w1, w2 = is_wall[id1], is_wall[id2]
    pair = ~(w1 | w2)
    # pair contacts: force on id1 = -F2, branch X1 - X2 - hSize.cellDist (image of id2)
    br = pos_all[id1[pair]] - pos_all[id2[pair]]
    if periodic:
        H = np.array([[O.cell.hSize[i, j] for j in range(3)] for i in range(3)])
        br = br - np.array(cdist, dtype=float).reshape(-1, 3)[pair] @ H.T
    # wall contacts: the particle and the force on it
    wl = ~pair
    wb = np.where(w1[wl], id1[wl], id2[wl])
    wp = np.where(w1[wl], id2[wl], id1[wl])
    sgn = np.where(w1[wl], 1.0, -1.0)[:, None]      # geom.normal points from id1 to id2
    wf = sgn * F2[wl]
    # YADE's contactPoint is the middle of the overlap, delta/2 behind the wall surface; the
    # wall force acts on the surface (as in LIGGGHTS, whose wall contact point is on the
    # plate): move it there along the wall -> sphere normal
    wn = sgn * nrm[wl]
    wc = cp[wl] + 0.5 * pen[wl][:, None] * wn
    mat = lambda m: np.array([[m[i, j] for j in range(3)] for i in range(3)], dtype=float)  # noqa
    gs = mat(utils.getStress(V)) if V > 0 else np.zeros((3, 3))
    if V > 0:
        # corrected Love-Weber sum (YADE sign: compression negative) with the contact point on
        # the wall surface as the wall end of wall-contact branches, and the term getStress
        # adds on top of it (its wall branch ends at the wall centre):  getStress = lw + wterm
        lw = (np.einsum("ki,kj->ij", F2[pair], br)
              + np.einsum("ki,kj->ij", wf, wc - pos_all[wp])) / V
        wterm = np.einsum("ki,kj->ij", wf, pos_all[wb] - wc) / V
    else:
        lw = wterm = np.zeros((3, 3))
    out = dict(
        format=np.array(FORMAT), time=np.array(O.iter * O.dt), step=np.array(int(O.iter)),
        dt=np.array(float(O.dt)),
        ids=ids, pos=pos, vel=vel, vel_leapfrog=vhalf, radius=rad, mass=mass, force=force, types=types,
        box=box, periodic=np.array([periodic] * 3), volume=np.array(float(V)),
        inter_id1=id1[pair], inter_id2=id2[pair],
        inter_force_on_id1=np.ascontiguousarray(-F2[pair]),
        inter_point=np.ascontiguousarray(cp[pair]),
        inter_branch=np.ascontiguousarray(br),
        wall_body=wb, wall_particle=wp,
        wall_force_on_particle=np.ascontiguousarray(wf), wall_point=np.ascontiguousarray(wc),
        wall_overlap=np.ascontiguousarray(pen[wl]), wall_normal=np.ascontiguousarray(wn),
        yade_getstress=gs, yade_lw_contact_point=lw, yade_lw_wall_term=wterm,
    )
    if periodic:
        out["cell"] = mat(O.cell.hSize)
    if walls6:
        out["wall_names"] = np.array(WALL_NAMES)
        out["walls_pos"] = pos_all[:6].copy()
        out["walls_vel"] = np.array([_v(O.bodies[k].state.vel) for k in range(6)])
        out["walls_force"] = np.array([_v(O.forces.f(k)) for k in range(6)])
    return out


def export_frame(path, extra=None):
    arrays = frame_arrays()
    if extra and "vel_window" in extra:
        # in the frame's particle order (bodies created or erased during the window: refused)
        wid = extra.pop("vel_window_ids")
        if not np.array_equal(wid, arrays["ids"]):
            raise RuntimeError(f"{path}: the spheres changed during the velocity window")
    arrays.update(extra or {})
    if "velocity_window_s" in arrays and "vel_window" not in arrays:   # not filled: length 0
        arrays["vel_window"] = np.zeros_like(arrays["vel"])
    np.savez_compressed(path, **arrays)


def kinetic_energy():
    return sum(0.5 * b.state.mass * b.state.vel.squaredNorm() for b in O.bodies
               if b is not None and isinstance(b.shape, Sphere))


def write_sim_params(post):
    """post/sim_params.txt: "name value" lines of what this run used (the LIGGGHTS tests write
    the same file, inc/params.in); pipelines/ reads dt, gravity and the materials from it."""
    rows = [("engine", "yade"), ("dt", "%.17g" % O.dt), ("gravity", "%.17g" % PARAMS.get("G", 0.0)),
            ("youngs_modulus_particle", E_PART), ("youngs_modulus_wall", E_WALL),
            ("poisson_ratio", NU), ("restitution", E_REST), ("friction", 0.0)]
    if _RUN is not None and _RUN.dumps:
        rows.append(("velocity_window_steps", _RUN.vwin))
    if "TPROBE" in PARAMS:
        rows += [("probe_start", PARAMS["TPROBE"]), ("probe_force", PARAMS.get("FTOUCH", 0.1))]
    with open(os.path.join(post, "sim_params.txt"), "w") as f:
        f.writelines(f"{k} {v}\n" for k, v in rows)


def write_run_json(outdir, **extra):
    from yade import config
    info = dict(engine="yade", version=getattr(config, "version", None),
                script=os.path.basename(sys.argv[0]), params=PARAMS, dt=O.dt,
                pwave_timestep=utils.PWaveTimeStep() if len(O.bodies) > 6 else None)
    info.update(extra)
    with open(os.path.join(outdir, "run.json"), "w") as f:
        json.dump(info, f, indent=1, default=str)


def run_steps(nsteps, report_every, report):
    """O.run in chunks (blocking), calling report() after each chunk."""
    done = 0
    while done < nsteps:
        k = min(report_every, nsteps - done)
        O.run(k, True)
        done += k
        report()


# ---- prescribed wall motion (in.iso / in.triax / in.shear profiles) --------------------------
def ramp_integral(t, t_hold, t_ramp, v_max, t_stop):
    """Distance travelled by t with the LIGGGHTS speed profile
    v(t) = v_max * clip((t - t_hold)/t_ramp, 0, 1) * (t < t_stop)."""
    t = min(t, t_stop)
    tau = t - t_hold
    if tau <= 0:
        return 0.0
    if tau < t_ramp:
        return v_max * tau * tau / (2.0 * t_ramp)
    return v_max * (tau - 0.5 * t_ramp)


def move_wall_to(k, target):
    """Velocity along the wall's axis that brings wall k to ``target`` (its plane coordinate)
    in this step; returns it (the commanded speed logged in walls.txt)."""
    a = WALL_AXIS[k]
    st = O.bodies[k].state
    v = Vector3(0, 0, 0)
    v[a] = (target - st.pos[a]) / O.dt
    st.vel = v
    return v[a]


def load_test(test):
    """Common start of a test script: parameters, sample, engines.  Returns (OUT, SAMPLEDIR)."""
    out = par("OUT", ".")
    sampledir = par("SAMPLEDIR", ".")
    O.dt = par("DT", 5.0e-5)
    s = load_sample(sampledir)
    log(f"TEST {test}: sample {os.path.join(sampledir, 'sample.npz')} ({len(s['ids'])} spheres, "
        f"planes {' '.join('%.6f' % p for p in s['planes'])}), dt {O.dt:g} "
        f"(PWaveTimeStep {utils.PWaveTimeStep():.3e})")
    return out, sampledir


def report_line(tag):
    p = wall_pressures()
    L = box_lengths()
    log(f"{tag} step {O.iter} t {O.time:.4f} L {L[0]:.6f} {L[1]:.6f} {L[2]:.6f} p "
        + " ".join(f"{v:.1f}" for v in p) + f" ke {utils.kineticEnergy():.4e}")
