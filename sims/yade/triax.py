# triax.py -- test (v): triaxial compression (mirrors sims/liggghts/in.triax; thesis A.4.8).
#
#   sims/yade/run.sh triax SIZE=small|full
#
# 1) THOLD = 0.5 s hold (the four side walls already pressure-controlled, see 3)
# 2) top and bottom walls (zlo, zhi) move in as in iso.py (ramp to VW = 2.5 cm/s over
#    TRAMP = 0.1 s) and stop when Lz has decreased by EPSZ = 10 %; the run ends TPOST later
# 3) side walls (xlo xhi ylo yhi) hold the wall pressure at P0 = 1 kPa with the PI controller of
#    in.triax: inward speed v = VSMAX * clip(KPS*e + KIS*int(e dt), -1, 1), e = (P0 - p)/P0
#    (the integral is the sum of e*DT over the steps so far, as LIGGGHTS' running average
#    times (step+1)*DT)
# Outputs as iso.py; walls.txt side-wall velocities are the commanded speeds.
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from common import *  # noqa: F401,F403,E402
import common as C    # noqa: E402

THOLD = par("THOLD", 0.5)
TRAMP = par("TRAMP", 0.1)
VW = par("VW", 0.025)
EPSZ = par("EPSZ", 0.10)
TPOST = par("TPOST", 0.0)
P0 = par("P0", 1000.0)
VSMAX = par("VSMAX", 0.05)
KPS = par("KPS", 0.5)
KIS = par("KIS", 15.0)
DUMPEVERY = size_par("DUMPEVERY")
WALLEVERY = size_par("WALLEVERY")
OUT, SAMPLEDIR = C.load_test("triax")
C.engines()
x0 = C.wall_planes()
L0 = C.box_lengths()
tsz = THOLD + TRAMP / 2 + EPSZ * L0[2] / (2 * VW)
tend = tsz + TPOST
nsteps = int(math.ceil(tend / O.dt - 1e-9))
eint = [0.0] * 4


def control(run):
    t1 = (O.iter + 1) * O.dt
    s = C.ramp_integral(t1, THOLD, TRAMP, VW, tsz)
    for k in (4, 5):
        C.move_wall_to(k, x0[k] + C.WALL_INWARD[k] * s)
    p = C.wall_pressures()
    for k in range(4):
        e = (P0 - p[k]) / P0
        eint[k] += e * O.dt
        u = KPS * e + KIS * eint[k]
        v = VSMAX * max(-1.0, min(1.0, u))
        vv = Vector3(0, 0, 0)
        vv[C.WALL_AXIS[k]] = C.WALL_INWARD[k] * v
        O.bodies[k].state.vel = vv


run = C.Run(OUT, DUMPEVERY, WALLEVERY, control=control)
log(f"TEST triax: L0 = {L0[0]:.6f} {L0[1]:.6f} {L0[2]:.6f}, z walls stop at {tsz:.5f} s, "
    f"end {tend:.5f} s = {nsteps} steps")
t0 = time.time()
C.run_steps(nsteps + 1, 10 * DUMPEVERY, lambda: C.report_line("triax"))
el = time.time() - t0
run.close()
L = C.box_lengths()
p = C.wall_pressures()
log(f"TEST triax done: t {O.time:.5f} L = {L[0]:.6f} {L[1]:.6f} {L[2]:.6f} (strain "
    + " ".join(f"{1 - l / l0:.6f}" for l, l0 in zip(L, L0)) + "), p = "
    + " ".join(f"{v:.2f}" for v in p) + f" Pa, ke {utils.kineticEnergy():.4e}")
n = len(O.bodies) - 6
log(f"TIMING triax: {O.iter} steps, {el:.1f} s, {n * O.iter / el:.3e} particle-steps/s, "
    f"{run.nframes} frames")
C.write_run_json(OUT, steps=nsteps, wall_seconds=el, stop_time_z=tsz, L0=L0)
