# periodic_tiny.py -- tiny periodic YADE case for tests/test_yade.py (runs in ~2 s):
#   OUT=dir yade -n -x tests/data/yade/periodic_tiny.py
# 40 frictionless Hertz spheres (materials of sims/yade/common.py) placed without overlap in a
# periodic cube, then the cell and the positions are shrunk by 8 % so that many contacts overlap,
# several of them across the periodic boundary.  One step is run with the sims/yade controller,
# which exports post/frame_0.npz (branches include hSize . cellDist) with utils.getStress().
import os
import sys

HERE = os.path.dirname(os.path.abspath(sys.argv[0]))
sys.path.insert(0, os.path.join(HERE, "..", "..", "..", "sims", "yade"))
from common import *  # noqa: F401,F403,E402
import common as C    # noqa: E402

OUT = par("OUT", ".")
O.periodic = True
L = 0.12
O.cell.hSize = Matrix3(L, 0, 0, 0, L, 0, 0, 0, L)
C.materials()
sp = pack.SpherePack()
for k, (r, n) in enumerate(zip(C.RADII, (10, 10, 20))):
    sp.makeCloud((0, 0, 0), (L, L, L), rMean=r, rRelFuzz=0, num=n, periodic=True, seed=7 + k)
sp.toSimulation(material="grains")
s = 0.92
for b in O.bodies:
    b.state.pos = b.state.pos * s
    b.state.vel = Vector3(0.01 * (b.id % 3 - 1), 0.0, 0.02 * (b.id % 2))
O.cell.hSize = O.cell.hSize * s
O.dt = 5e-5
C.engines()
run = C.Run(OUT, 1, 10 ** 9, walllog=False)
O.run(1, True)
run.close()
a = np.load(os.path.join(OUT, "post", "frame_0.npz"))
print("PERIODIC frame: %d spheres, %d contacts, %d with a periodic shift" % (
    len(a["ids"]), len(a["inter_id1"]),
    int(np.sum(np.abs(a["inter_branch"] - (a["pos"][np.searchsorted(a["ids"], a["inter_id1"])]
                                           - a["pos"][np.searchsorted(a["ids"], a["inter_id2"])])).max(1) > 1e-9))))
