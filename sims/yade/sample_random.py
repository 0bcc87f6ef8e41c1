# sample_random.py -- sample (a): random polydisperse packing at 1 kPa (mirrors
# sims/liggghts/in.sample_random; thesis Fig. 18, App. A.2).
#
#   sims/yade/run.sh sample_random SIZE=small|full        (or: cd RUNDIR && yade -n -x sample_random.py)
#
# Spheres: radii 2.0 / 1.7 / 1.2 cm with MASS fractions 0.5 / 0.3 / 0.2 (number fractions
# 0.261 / 0.255 / 0.484; exact counts by largest-remainder rounding, where LIGGGHTS draws the
# class of each sphere at random), density 2000, E = 1e8, nu = 0.3, e = 0.5, frictionless,
# no gravity (model and time step: common.py / README.md).
# Stages:  1) NPART spheres without overlap, v = 0, in the loose cube of edge 2*L0,
#             L0 = 0.5 (NPART <v> / PHI0)^(1/3) (as make_meshes.py --loose-half-box)
#          2) relax TRELAX s with static walls (rounded up to whole NWIN windows)
#          3) servo: each wall moves along its axis with inward speed
#             VMAX * clip(kp (1 - p/P0), -1, 1)  (the P-only servo of LIGGGHTS
#             mesh/surface/stress/servo, target force = P0 x current face area);
#             kp = KP until the mean wall pressure exceeds PFINE*P0 (or NFINE_AT windows), then KPFINE
#          4) every NWIN steps: if every step of the window had all six pressures within TOL of P0:
#          5) static check: walls stopped NSETTLE steps; accepted if the last NWIN of them still
#             had all six within TOL, else back to 3)
# Outputs (run directory): sample.npz (a frame file, see README.md, plus 'planes'),
#   sample.walls (one line: xlo xhi ylo yhi zlo zhi), post/servo.txt every WALLEVERY steps
#   (# step time_since_servo_start Lx Ly Lz p_xlo p_xhi p_ylo p_yhi p_zlo p_zhi ke),
#   post/walls.txt (wall log, same columns as LIGGGHTS), run.json.
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from common import *  # noqa: F401,F403,E402
import common as C    # noqa: E402

OUT = par("OUT", ".")
NPART = size_par("NPART")
PHI0 = size_par("PHI0")
WALLEVERY = size_par("WALLEVERY")
P0 = par("P0", 1000.0)
VMAX = par("VMAX", 0.1)
KP = par("KP", 1.0)
KPFINE = par("KPFINE", 0.05)
PFINE = par("PFINE", 0.5)
NFINE_AT = par("NFINE_AT", 400)
TOL = par("TOL", 0.05)
NWIN = par("NWIN", 250)
NLOOPMAX = par("NLOOPMAX", 2000)
NSETTLE = par("NSETTLE", 2000)
NCYCLEMAX = par("NCYCLEMAX", 30)
TRELAX = par("TRELAX", 0.05)
SEED = par("SEED", 86028121)
DT = par("DT", 5.0e-5)
if NSETTLE % NWIN:
    raise SystemExit("ERROR: NSETTLE must be a multiple of NWIN")

# ---- 1) insertion ---------------------------------------------------------------------------
C.materials()
L0 = 0.5 * (NPART * C.mean_sphere_volume() / PHI0) ** (1.0 / 3.0)
C.add_walls((-L0, L0, -L0, L0, -L0, L0))
counts = C.number_counts(NPART)
sp = pack.SpherePack()
for k, (r, n) in enumerate(zip(C.RADII, counts)):      # largest first; exact radii
    if n:
        sp.makeCloud((-L0, -L0, -L0), (L0, L0, L0), rMean=r, rRelFuzz=0, num=n, seed=SEED + k)
got = [sum(1 for c, rr in sp if abs(rr - r) < 1e-12) for r in C.RADII]
if got != counts:
    raise SystemExit(f"ERROR: makeCloud placed {got} spheres of radii {C.RADII}, wanted {counts} "
                     f"(loose cube half-size {L0:.4f} m too small: lower PHI0)")
sp.toSimulation(material="grains")
X = np.array([tuple(b.state.pos) for b in O.bodies if isinstance(b.shape, Sphere)])
R = np.array([b.shape.radius for b in O.bodies if isinstance(b.shape, Sphere)])
assert np.all(np.abs(X) + R[:, None] <= L0 + 1e-12), "sphere outside the loose cube"
m = np.array([b.state.mass for b in O.bodies if isinstance(b.shape, Sphere)])
log(f"SAMPLE inserted {len(R)} of {NPART} particles in the cube [-{L0:.6f}, {L0:.6f}]^3: counts "
    f"{counts} (radii {C.RADII}), mass fractions "
    f"{[round(float(m[np.isclose(R, r)].sum() / m.sum()), 3) for r in C.RADII]}")
O.dt = DT
C.engines()

nrel = NWIN * math.ceil(TRELAX / DT / NWIN - 1e-9)
st = dict(stage="relax", kp=KP, fine=False, win_ok=True, iloop=0, icyc=0, n_servo0=nrel,
          settle_end=None, done=False, nwin_total=0)


def set_walls(vin):
    for k in range(6):
        v = Vector3(0, 0, 0)
        v[C.WALL_AXIS[k]] = C.WALL_INWARD[k] * vin[k]
        O.bodies[k].state.vel = v


def control(run):
    n = O.iter
    if st["stage"] == "relax":
        if n + 1 < nrel:
            return
        st["stage"] = "servo"          # servo moves start with iteration nrel
        return
    p = C.wall_pressures()
    ok = all(abs(pk / P0 - 1.0) < TOL for pk in p)
    st["win_ok"] = st["win_ok"] and ok
    if st["stage"] == "servo":
        set_walls([VMAX * max(-1.0, min(1.0, st["kp"] * (1.0 - pk / P0))) for pk in p])
    else:
        set_walls([0.0] * 6)
    if (n + 1 - nrel) % NWIN:
        return
    # ---- end of a window (its last iteration) ----
    window_ok, st["win_ok"] = st["win_ok"], True
    pm = sum(p) / 6
    Ls = C.box_lengths()
    if st["stage"] == "servo":
        st["iloop"] += 1
        st["nwin_total"] += 1
        if not st["fine"] and (pm > PFINE * P0 or st["iloop"] >= NFINE_AT):
            st["fine"], st["kp"] = True, KPFINE
            log(f"SERVO switching to kp {KPFINE} at step {n}")
        log(f"SERVO loop {st['iloop']} step {n} ok {int(window_ok)} p " + " ".join(f"{v:.1f}" for v in p)
            + f" L {Ls[0]:.5f} {Ls[1]:.5f} {Ls[2]:.5f} ke {utils.kineticEnergy():.3e}")
        if window_ok:
            st["stage"], st["settle_end"] = "settle", n + NSETTLE + 1
            set_walls([0.0] * 6)
        elif st["nwin_total"] >= NLOOPMAX:
            log("SAMPLE WARNING: NLOOPMAX servo windows reached, writing the sample anyway")
            finish(run, p)
    elif n + 1 >= st["settle_end"]:
        log(f"SETTLE check {st['icyc']} step {n} ok {int(window_ok)} p " + " ".join(f"{v:.1f}" for v in p)
            + f" ke {utils.kineticEnergy():.3e}")
        if window_ok:
            finish(run, p)
        else:
            st["icyc"] += 1
            if st["icyc"] >= NCYCLEMAX:
                log("SAMPLE WARNING: NCYCLEMAX static checks failed, writing the sample anyway")
                finish(run, p)
            else:
                st["stage"] = "servo"


def finish(run, p):
    # the state at this iteration is consistent (positions, contacts, forces): save it now
    set_walls([0.0] * 6)
    C.save_sample(OUT)
    Ls = C.box_lengths()
    log(f"SAMPLE done at step {O.iter} t {O.time:.4f}: p = " + " ".join(f"{v:.2f}" for v in p)
        + f" Pa, mean {sum(p) / 6:.2f}; L = {Ls[0]:.6f} {Ls[1]:.6f} {Ls[2]:.6f}; "
        f"N {len(R)}; ke {utils.kineticEnergy():.4e}")
    st["done"] = True


def extra(run):
    n = O.iter
    if st["stage"] != "relax" and n % WALLEVERY == 0 and n > 0:
        Ls = C.box_lengths()
        p = C.wall_pressures()
        servo.write(" ".join([f"{n}", f"{(n - nrel) * DT:.10g}"] + [f"{v:.10g}" for v in (*Ls, *p)]
                             + [f"{utils.kineticEnergy():.10g}"]) + "\n")


os.makedirs(os.path.join(OUT, "post"), exist_ok=True)
servo = open(os.path.join(OUT, "post", "servo.txt"), "w")
servo.write("# step time_since_servo_start Lx Ly Lz p_xlo p_xhi p_ylo p_yhi p_zlo p_zhi ke\n")
run = C.Run(OUT, dumpevery=10 ** 12, wallevery=WALLEVERY, control=control, extra=extra, dumps=False)
t0 = time.time()
while not st["done"]:
    O.run(NWIN, True)
    if O.iter > nrel + NWIN * (NLOOPMAX + NCYCLEMAX * (NSETTLE // NWIN + 1)) + 10:
        raise SystemExit("ERROR: sample loop did not terminate")
el = time.time() - t0
run.close()
servo.close()
log(f"TIMING sample_random: {O.iter} steps, {el:.1f} s, {len(R) * O.iter / el:.3e} particle-steps/s")
C.write_run_json(OUT, steps=O.iter, wall_seconds=el, L0=L0, counts=counts)
