# sample_liggghts.py -- a YADE sample from a LIGGGHTS sample (sims/liggghts/run.sh sample_*):
# the same spheres (positions, velocities, radii) and wall planes, so that a YADE test and a
# LIGGGHTS test start from the identical packing (the cross-engine comparison).
#
#   sims/yade/run.sh sample_liggghts [SIZE=small|full] [SRC=<liggghts sample dir>]
#       (default SRC: <repo>/runs/samples/random_<SIZE>; output <repo>/runs/yade/samples/liggghts_<SIZE>;
#        then e.g. sims/yade/run.sh iso SAMPLE=liggghts)
#
# Reads SRC/sample.dump (dump custom: id type x y z vx vy vz radius mass ...) and SRC/sample.walls
# (xlo xhi ylo yhi zlo zhi).  YADE body id = LIGGGHTS id + 5 (spheres in LIGGGHTS id order after
# the six walls); the LIGGGHTS ids are kept in sample.npz as 'liggghts_ids'.
# Outputs: sample.npz, sample.walls, run.json (as sample_random.py).
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from common import *  # noqa: F401,F403,E402
import common as C    # noqa: E402

OUT = par("OUT", ".")
SRC = par("SRC", ".")
O.dt = par("DT", 5.0e-5)
dump = os.path.join(SRC, "sample.dump")
with open(dump) as f:
    lines = f.read().splitlines()
try:
    k = next(n for n, s in enumerate(lines) if s.startswith("ITEM: ATOMS"))
except StopIteration:
    raise SystemExit(f"ERROR: {dump}: no 'ITEM: ATOMS' line")
cols = lines[k].split()[2:]
natoms = int(lines[lines.index("ITEM: NUMBER OF ATOMS") + 1])
T = np.array([[float(v) for v in s.split()] for s in lines[k + 1:k + 1 + natoms]])
c = {n: T[:, cols.index(n)] for n in ("id", "x", "y", "z", "vx", "vy", "vz", "radius", "mass")}
order = np.argsort(c["id"])
with open(os.path.join(SRC, "sample.walls")) as f:
    planes = [float(v) for v in f.read().split()]
C.materials()
C.add_walls(planes)
for n in order:
    b = utils.sphere((c["x"][n], c["y"][n], c["z"][n]), float(c["radius"][n]), material="grains")
    bid = O.bodies.append(b)
    O.bodies[bid].state.vel = Vector3(c["vx"][n], c["vy"][n], c["vz"][n])
    if abs(O.bodies[bid].state.mass / c["mass"][n] - 1) > 1e-8:
        raise SystemExit(f"ERROR: mass of LIGGGHTS id {int(c['id'][n])} differs: "
                         f"{c['mass'][n]} vs {O.bodies[bid].state.mass}")
C.engines()


def control(run):
    C.save_sample(OUT, extra=dict(liggghts_ids=c["id"][order].astype(np.int64),
                                  liggghts_source=np.array(os.path.abspath(dump))))


run = C.Run(OUT, 10 ** 12, 10 ** 12, control=control, dumps=False, walllog=False)
O.run(1, True)
run.close()
log(f"SAMPLE done: {natoms} spheres from {dump}, walls {' '.join('%.6f' % p for p in planes)}, "
    "p = " + " ".join(f"{v:.1f}" for v in C.wall_pressures()) + " Pa")
C.write_run_json(OUT, steps=0, source=os.path.abspath(dump))
