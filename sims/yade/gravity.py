# gravity.py -- tests (iii)/(iv): gravitational compression (mirrors sims/liggghts/in.gravity;
# thesis A.4.6, A.4.7).
#
#   sims/yade/run.sh gravity SIZE=small|full SAMPLE=random|cubic
#
# g = G = 9.81 m/s2 in -z acts on the particles only (NewtonIntegrator.gravity); the walls
# are static.  The packing settles until it comes to rest; the run lasts TGRAV (full 2.4 s,
# small 0.8 s).  From TPROBE on the top wall is the thesis' probe (A.4.6), as in in.gravity:
# it comes down at the gap to the highest sphere top over TAUPROBE, clipped to [VMIN, VPROBE],
# while the packing pushes it with less than FTOUCH = 0.1 N.  Outputs as iso.py.  NOTE: the exported per-particle 'force' is the contact
# force sum only (YADE adds gravity in the integrator), unlike LIGGGHTS' dumped f which
# includes m g.
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from common import *  # noqa: F401,F403,E402
import common as C    # noqa: E402

G = par("G", 9.81)
TGRAV = size_par("TGRAV")
DUMPEVERY = size_par("DUMPEVERY")
WALLEVERY = size_par("WALLEVERY")
OUT, SAMPLEDIR = C.load_test("gravity")
C.engines(gravity=G)
L0 = C.box_lengths()
nsteps = int(math.ceil(TGRAV / O.dt - 1e-9))
TPROBE = size_par("TPROBE")
VPROBE, VMIN, TAUPROBE, FTOUCH = par("VPROBE", 0.1), par("VMIN", 0.002), par("TAUPROBE", 0.02), \
    par("FTOUCH", 0.1)


def control(run):
    """Top wall (body 5) as the probe: stops while the packing pushes it with FTOUCH or more."""
    st = O.bodies[5].state
    v = 0.0
    if O.time >= TPROBE and O.forces.f(5)[2] < FTOUCH:
        # the highest sphere top, in C++ (a Python loop over the spheres cost ~37 ms a step at
        # full size); with cutoff 0 aabbExtrema's maximum is max(pos + r) exactly
        ztop = utils.aabbExtrema()[1][2]
        v = min(max((st.pos[2] - ztop) / TAUPROBE, VMIN), VPROBE)
    st.vel = Vector3(0, 0, -v)


run = C.Run(OUT, DUMPEVERY, WALLEVERY, control=control)
log(f"TEST gravity: g = {G}, {TGRAV} s = {nsteps} steps, L0 = {L0[0]:.6f} {L0[1]:.6f} {L0[2]:.6f}")
t0 = time.time()
C.run_steps(nsteps + 1, 10 * DUMPEVERY, lambda: C.report_line("gravity"))
el = time.time() - t0
run.close()
mg = sum(b.state.mass for b in O.bodies if isinstance(b.shape, Sphere)) * G
p = C.wall_pressures()
log(f"TEST gravity done: t {O.time:.5f}, ke {utils.kineticEnergy():.4e}, total weight {mg:.4f} N, "
    f"bottom wall force {O.forces.f(4)[2]:.4f} N, top {O.forces.f(5)[2]:.4f} N, p = "
    + " ".join(f"{v:.2f}" for v in p) + " Pa")
n = len(O.bodies) - 6
log(f"TIMING gravity: {O.iter} steps, {el:.1f} s, {n * O.iter / el:.3e} particle-steps/s, "
    f"{run.nframes} frames")
C.write_run_json(OUT, steps=nsteps, wall_seconds=el, weight=mg)
