# sample_cubic.py -- sample (b): simple cubic lattice (mirrors sims/liggghts/in.sample_cubic).
#
#   sims/yade/run.sh sample_cubic SIZE=small|full
#
# NCUBE^3 spheres of R = 2 cm on a simple cubic lattice with 4 cm spacing centred on the
# origin (neighbours just touch); walls at +-NCUBE*0.02 m graze the outer layers (zero overlap,
# 0 Pa).  Full: 25^3 = 15625 spheres in a 1 m cube; small: 5^3 = 125 in a 0.2 m cube.
# Outputs: sample.npz, sample.walls, run.json (as sample_random.py).
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))
from common import *  # noqa: F401,F403,E402
import common as C    # noqa: E402

OUT = par("OUT", ".")
NCUBE = size_par("NCUBE")
R0 = par("RCUBE", 0.02)
O.dt = par("DT", 5.0e-5)
C.materials()
h = NCUBE * R0
C.add_walls((-h, h, -h, h, -h, h))
for i in range(NCUBE):
    for j in range(NCUBE):
        for k in range(NCUBE):
            x = [(q - (NCUBE - 1) / 2.0) * 2 * R0 for q in (i, j, k)]
            O.bodies.append(utils.sphere(tuple(x), R0, material="grains"))
C.engines()
done = []


def control(run):
    C.save_sample(OUT)
    done.append(O.iter)


run = C.Run(OUT, 10 ** 12, 10 ** 12, control=control, dumps=False, walllog=False)
O.run(1, True)
run.close()
log(f"SAMPLE done: {NCUBE ** 3} spheres, walls at +-{h:.6f} m, p = "
    + " ".join(f"{v:.3g}" for v in C.wall_pressures()) + " Pa")
C.write_run_json(OUT, steps=0)
