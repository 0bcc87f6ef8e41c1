# iso.py -- tests (i)/(ii): isotropic compression by six moving walls (mirrors
# sims/liggghts/in.iso; thesis 4.1.1, A.4.5).
#
#   sims/yade/run.sh iso SIZE=small|full SAMPLE=random|cubic
#
# 1) walls static for THOLD = 0.5 s
# 2) every wall moves towards the centre with a speed ramp linear in time from 0 to
#    VW = 2.5 cm/s over TRAMP = 0.1 s
# 3) each wall stops when its axis is compressed by EPS = 3 %, i.e. after moving EPS*L0/2, at
#    t_a = THOLD + TRAMP/2 + EPS*L0_a/(2 VW) (axes independently)
# 4) hold TPOST = 0.1 s
# The wall positions follow the integral of that speed profile exactly (the commanded velocity
# of each step is chosen so), so the final strain is exactly EPS.
# Outputs (post/): frame_<step>.npz every DUMPEVERY steps (step 0 included), walls.txt every
# WALLEVERY steps (from step WALLEVERY), as LIGGGHTS; step 0 = start of the test, t = step*DT.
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
EPS = par("EPS", 0.03)
TPOST = par("TPOST", 0.1)
DUMPEVERY = size_par("DUMPEVERY")
WALLEVERY = size_par("WALLEVERY")
OUT, SAMPLEDIR = C.load_test("iso")
C.engines()
x0 = C.wall_planes()
L0 = C.box_lengths()
ts = [THOLD + TRAMP / 2 + EPS * L / (2 * VW) for L in L0]
tend = max(ts) + TPOST
nsteps = int(math.ceil(tend / O.dt - 1e-9))


def control(run):
    t1 = (O.iter + 1) * O.dt
    for k in range(6):
        a = C.WALL_AXIS[k]
        s = C.ramp_integral(t1, THOLD, TRAMP, VW, ts[a])
        C.move_wall_to(k, x0[k] + C.WALL_INWARD[k] * s)


run = C.Run(OUT, DUMPEVERY, WALLEVERY, control=control)
log(f"TEST iso: L0 = {L0[0]:.6f} {L0[1]:.6f} {L0[2]:.6f}, stop times {ts[0]:.5f} {ts[1]:.5f} "
    f"{ts[2]:.5f} s, end {tend:.5f} s = {nsteps} steps")
t0 = time.time()
C.run_steps(nsteps + 1, 10 * DUMPEVERY, lambda: C.report_line("iso"))
el = time.time() - t0
run.close()
L = C.box_lengths()
p = C.wall_pressures()
log(f"TEST iso done: t {O.time:.5f} L = {L[0]:.6f} {L[1]:.6f} {L[2]:.6f} (strain "
    + " ".join(f"{1 - l / l0:.6f}" for l, l0 in zip(L, L0)) + "), p = "
    + " ".join(f"{v:.2f}" for v in p) + f" Pa, ke {utils.kineticEnergy():.4e}")
n = len(O.bodies) - 6
log(f"TIMING iso: {O.iter} steps, {el:.1f} s, {n * O.iter / el:.3e} particle-steps/s, "
    f"{run.nframes} frames")
C.write_run_json(OUT, steps=nsteps, wall_seconds=el, stop_times=ts, L0=L0)
