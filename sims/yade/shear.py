# shear.py -- test (vi): simple shear by rotating the left/right walls (mirrors
# sims/liggghts/in.shear; thesis A.4.9).
#
#   sims/yade/run.sh shear SIZE=small|full
#
# Walls xlo and xhi rotate about axes parallel to y through their centres; the other four walls
# stay static.
# 1) hold THOLD = 0.5 s
# 2) the angular speed ramps linearly in time to OMEGA = 0.05 rad/s over TRAMP = 0.25 s, both
#    walls with the same omega
# 3) each wall stops at THETADEG = 3 deg: t = THOLD + TRAMP/2 + THETA/OMEGA; then TPOST
# omega > 0 about +y: a wall point at height z - zc moves by dx = (z - zc) sin(theta) (the top of
# the side walls leans to +x).  The angle follows the integral of the omega profile exactly.
# Outputs as iso.py, plus post/shear.txt every WALLEVERY steps: time step theta omega T_xlo_y
# T_xhi_y (torque on the wall about its centre, O.forces.t).  walls.txt: the wall centres do not
# move, their velocity is 0.
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from common import *  # noqa: F401,F403,E402
import common as C    # noqa: E402

THOLD = par("THOLD", 0.5)
TRAMP = par("TRAMP", 0.25)
OMEGA = par("OMEGA", 0.05)
THETADEG = par("THETADEG", 3.0)
TPOST = par("TPOST", 0.0)
DUMPEVERY = size_par("DUMPEVERY")
WALLEVERY = size_par("WALLEVERY")
OUT, SAMPLEDIR = C.load_test("shear")
C.engines()
L0 = C.box_lengths()
thmax = THETADEG * math.pi / 180.0
ts = THOLD + TRAMP / 2 + thmax / OMEGA
tend = ts + TPOST
nsteps = int(math.ceil(tend / O.dt - 1e-9))
state = dict(theta=0.0, omega=0.0)


def control(run):
    # angle at the end of this step from the analytic profile; omega moves the walls there
    th1 = C.ramp_integral((O.iter + 1) * O.dt, THOLD, TRAMP, OMEGA, ts)
    om = (th1 - state["theta"]) / O.dt
    state["omega"] = om
    for k in (0, 1):
        O.bodies[k].state.angVel = Vector3(0, om, 0)


shear = open(os.path.join(OUT, "post", "shear.txt"), "w")
shear.write("# time step theta omega T_xlo_y T_xhi_y\n")


def extra(run):
    n = O.iter
    if n > 0 and n % WALLEVERY == 0:
        shear.write(f"{n * O.dt:.17g} {n} {state['theta']:.17g} {state['omega']:.17g} "
                    f"{O.forces.t(0)[1]:.17g} {O.forces.t(1)[1]:.17g}\n")
    state["theta"] += state["omega"] * O.dt       # what the integrator does with angVel


run = C.Run(OUT, DUMPEVERY, WALLEVERY, control=control, extra=extra)
log(f"TEST shear: L0 = {L0[0]:.6f} {L0[1]:.6f} {L0[2]:.6f}, walls stop at {ts:.5f} s "
    f"(theta {thmax:.6f} rad), end {tend:.5f} s = {nsteps} steps")
t0 = time.time()
C.run_steps(nsteps + 1, 10 * DUMPEVERY, lambda: C.report_line("shear"))
el = time.time() - t0
run.close()
shear.close()
ang = O.bodies[1].state.ori.toAxisAngle()
log(f"TEST shear done: t {O.time:.5f} theta {state['theta']:.6f} (xhi orientation {ang[0]} "
    f"{ang[1]:.6f}), p = " + " ".join(f"{v:.2f}" for v in C.wall_pressures())
    + f" Pa, torques {O.forces.t(0)[1]:.4f} {O.forces.t(1)[1]:.4f}, ke {utils.kineticEnergy():.4e}")
n = len(O.bodies) - 6
log(f"TIMING shear: {O.iter} steps, {el:.1f} s, {n * O.iter / el:.3e} particle-steps/s, "
    f"{run.nframes} frames")
C.write_run_json(OUT, steps=nsteps, wall_seconds=el, stop_time=ts, L0=L0)
