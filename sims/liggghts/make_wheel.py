#!/usr/bin/env python3
"""Meshes and geometry include files of the vehicle-on-soil test (stdlib only; numpy optional).

    make_wheel.py bed   OUTDIR --lx LX --ly LY --hbed H --phibed PHI --phi0 PHI0 --rw RW
    make_wheel.py wheel OUTDIR --sample SAMPLEDIR --rw RW --ww WW --tread T --nlug N
                               [--x0 X0] [--gap G]
    make_wheel.py tyre  FILE.stl --rw RW --ww WW --tread T --nlug N

The soil bin is x in [0, LX], y in [-LY/2, LY/2], floor z = 0.  All plates are rectangles a
margin M = 2 cm larger than the face they close, split into ndiv x ndiv squares (2 triangles
each), normals into the bin.  The simulation box is the bin plus 2M in x and y, from -2M up to
ZMAX = max(press-plate start, 1.3 HBED + 2 RW) + 0.05 m, so the meshes and the wheel stay inside.

``bed`` writes OUTDIR/wall_{xlo,xhi,ylo,yhi,zlo}.stl (the bin), OUTDIR/wall_zhi.stl (the press
plate, at z = ZPLATE0 = H0 + 1 cm) and OUTDIR/bed.in (LIGGGHTS variables: wall planes, NPART,
H0, ZPLATE0, box).  NPART = floor(PHIBED LX LY HBED / v) with v the mean sphere volume of the
sample_random distribution (radii 2.0/1.7/1.2 cm, mass fractions 0.5/0.3/0.2); H0 is the
height that holds them at packing fraction PHI0 (insert/pack region).

``wheel`` writes the same bin plates at the planes in SAMPLEDIR/sample.walls, the tyre
OUTDIR/tyre.stl (centred at the origin, axis y) and OUTDIR/wheel.in (variables RIN, ZSURF,
ZSURFSD, X0, Z0 and the wall planes; RW, WW, TREAD, NLUG are the run's index variables).  ZSURF is the bed surface from
SAMPLEDIR/sample.dump: the mean over 8 cm x 8 cm columns (5 cm away from the walls) of the
highest sphere top max(z + r).  The wheel starts at x = X0 (default 1.2 RW from the xlo wall)
with its lug tips GAP (default 2 mm) above the highest sphere under it (ZTOPW), so the bed at
step 0 is untouched.

Tyre: a rigid lugged wheel of outer radius RW (lug tips) and width WW.  The carcass has radius
RIN = RW - TREAD; NLUG straight transverse lugs of height TREAD stand on it, trapezoidal in
side view (base 50 %, tip 34 % of the pitch 2 pi RW / NLUG, so the flanks have a draft and no
side-face triangle is degenerate).  Closed surface: mantle quads between consecutive profile
points and a triangle fan to the axis on each side face.
"""
import argparse
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from make_meshes import MASS_FRACTIONS, RADII, mean_sphere_volume, write_stl  # noqa: E402

MARGIN = 0.02
NAMES = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")


def rect_plate(axis, pos, lo, hi, ndiv, inward):
    """Rectangle in the plane x[axis] = pos spanning lo..hi in the two other axes (in cyclic
    order (axis+1, axis+2)), ndiv x ndiv squares; inward = +1/-1: normal along +/- axis."""
    o1, o2 = (axis + 1) % 3, (axis + 2) % 3

    def pt(i, j):
        p = [0.0, 0.0, 0.0]
        p[axis] = pos
        p[o1] = lo[0] + (hi[0] - lo[0]) * i / ndiv
        p[o2] = lo[1] + (hi[1] - lo[1]) * j / ndiv
        return p

    tris = []
    for i in range(ndiv):
        for j in range(ndiv):
            a, b, c, d = pt(i, j), pt(i + 1, j), pt(i + 1, j + 1), pt(i, j + 1)
            # (o1, o2, axis) is right-handed: a, b, c counter-clockwise in (o1, o2) -> normal +axis
            tris += [(a, b, c), (a, c, d)] if inward > 0 else [(a, c, b), (a, d, c)]
    return tris


def bin_plates(outdir, planes, zmax, ndiv=6, press_z=None):
    """Write the five bin plates (and the press plate at z = press_z) for the bin ``planes``
    (xlo xhi ylo yhi zlo); side plates reach from zlo - M to zmax - M."""
    xlo, xhi, ylo, yhi, zlo = planes[:5]
    m = MARGIN
    top = zmax - m
    # cyclic in-plane axes: x-plates (y, z), y-plates (z, x), z-plates (x, y)
    spec = {
        "xlo": (0, xlo, (ylo - m, zlo - m), (yhi + m, top), +1),
        "xhi": (0, xhi, (ylo - m, zlo - m), (yhi + m, top), -1),
        "ylo": (1, ylo, (zlo - m, xlo - m), (top, xhi + m), +1),
        "yhi": (1, yhi, (zlo - m, xlo - m), (top, xhi + m), -1),
        "zlo": (2, zlo, (xlo - m, ylo - m), (xhi + m, yhi + m), +1),
    }
    if press_z is not None:
        spec["zhi"] = (2, press_z, (xlo - m, ylo - m), (xhi + m, yhi + m), -1)
    os.makedirs(outdir, exist_ok=True)
    for nm, (ax, pos, lo, hi, inward) in spec.items():
        write_stl(os.path.join(outdir, f"wall_{nm}.stl"), rect_plate(ax, pos, lo, hi, ndiv, inward), nm)


def box_lines(planes, zmax):
    xlo, xhi, ylo, yhi, zlo = planes[:5]
    m2 = 2 * MARGIN
    lines = []
    for nm, v in zip(NAMES[:5], planes[:5]):
        lines.append(f"variable w{nm} equal {v:.10g}")
    lines += [f"variable cx equal {0.5 * (xlo + xhi):.10g}", f"variable cy equal {0.5 * (ylo + yhi):.10g}",
              f"variable bxlo equal {xlo - m2:.10g}", f"variable bxhi equal {xhi + m2:.10g}",
              f"variable bylo equal {ylo - m2:.10g}", f"variable byhi equal {yhi + m2:.10g}",
              f"variable bzlo equal {zlo - m2:.10g}", f"variable bzhi equal {zmax:.10g}"]
    return lines


def tyre_triangles(rw, ww, tread, nlug, tip_frac=0.34, base_frac=0.50, ntip=3, ngroove=4):
    """Closed lugged tyre, centred at the origin, axis y (see module docstring)."""
    rin = rw - tread
    pitch = 2 * math.pi / nlug
    at, ab = 0.5 * tip_frac * pitch, 0.5 * base_frac * pitch
    prof = []  # (angle, radius), counter-clockwise in the xz plane
    for k in range(nlug):
        th = k * pitch
        prof.append((th - ab, rin))
        for i in range(ntip + 1):
            prof.append((th - at + 2 * at * i / ntip, rw))
        prof.append((th + ab, rin))
        for i in range(1, ngroove):
            prof.append((th + ab + (pitch - 2 * ab) * i / ngroove, rin))
    pts = [(r * math.cos(a), r * math.sin(a)) for a, r in prof]
    lo, hi = -0.5 * ww, 0.5 * ww
    tris = []
    n = len(pts)
    for i in range(n):
        (x0, z0), (x1, z1) = pts[i], pts[(i + 1) % n]
        p0, p1 = [x0, lo, z0], [x1, lo, z1]
        q0, q1 = [x0, hi, z0], [x1, hi, z1]
        tris += [(p0, q1, p1), (p0, q0, q1)]                    # mantle (normal outward)
        tris += [([0.0, lo, 0.0], p0, p1), ([0.0, hi, 0.0], q1, q0)]   # side fans
    return tris, rin


def read_sample(sample_dir):
    """(x, y, z, r) rows of SAMPLEDIR/sample.dump."""
    path = os.path.join(sample_dir, "sample.dump")
    with open(path) as f:
        lines = f.read().splitlines()
    i = next(k for k, s in enumerate(lines) if s.startswith("ITEM: ATOMS"))
    cols = lines[i].split()[2:]
    ix, iy, iz, ir = (cols.index(c) for c in ("x", "y", "z", "radius"))
    rows = []
    for s in lines[i + 1:]:
        v = s.split()
        if len(v) >= len(cols):
            rows.append((float(v[ix]), float(v[iy]), float(v[iz]), float(v[ir])))
    if not rows:
        raise SystemExit(f"make_wheel.py: no particles found in {path}")
    return rows


def bed_surface(rows, planes, cell=0.08, wall_gap=0.05):
    """Mean over cell x cell columns of the highest sphere top; also the std and count."""
    xlo, xhi, ylo, yhi = planes[:4]
    tops = {}
    for x, y, z, r in rows:
        if not (xlo + wall_gap < x < xhi - wall_gap and ylo + wall_gap < y < yhi - wall_gap):
            continue
        key = (int((x - xlo) // cell), int((y - ylo) // cell))
        tops[key] = max(tops.get(key, -1e9), z + r)
    if not tops:
        raise SystemExit("make_wheel.py: no particles away from the walls")
    t = list(tops.values())
    mean = sum(t) / len(t)
    sd = math.sqrt(sum((a - mean) ** 2 for a in t) / len(t))
    return mean, sd, len(t)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=("bed", "wheel", "tyre"))
    ap.add_argument("out")
    ap.add_argument("--lx", type=float)
    ap.add_argument("--ly", type=float)
    ap.add_argument("--hbed", type=float)
    ap.add_argument("--phibed", type=float, default=0.6)
    ap.add_argument("--phi0", type=float, default=0.35)
    ap.add_argument("--rw", type=float)
    ap.add_argument("--ww", type=float)
    ap.add_argument("--tread", type=float)
    ap.add_argument("--nlug", type=int)
    ap.add_argument("--sample")
    ap.add_argument("--x0", type=float, default=None)
    ap.add_argument("--gap", type=float, default=0.002)
    a = ap.parse_args()

    if a.what == "tyre":
        tris, rin = tyre_triangles(a.rw, a.ww, a.tread, a.nlug)
        write_stl(a.out, tris, "tyre")
        print(f"tyre written to {a.out}: R {a.rw}, Rin {rin:.4g}, width {a.ww}, {a.nlug} lugs, {len(tris)} triangles")
        return

    if a.what == "bed":
        v = mean_sphere_volume()
        npart = int(math.floor(a.phibed * a.lx * a.ly * a.hbed / v))
        h0 = npart * v / (a.phi0 * a.lx * a.ly)
        zplate = h0 + 0.01
        zmax = max(zplate + 0.03, 1.3 * a.hbed + 2 * a.rw) + 0.05
        planes = [0.0, a.lx, -0.5 * a.ly, 0.5 * a.ly, 0.0]
        bin_plates(a.out, planes, zmax, press_z=zplate)
        lines = ["# written by make_wheel.py bed: soil bin, press plate and box (m)"] + box_lines(planes, zmax)
        lines += [f"variable NPART equal {npart}", f"variable H0 equal {h0:.10g}",
                  f"variable ZPLATE0 equal {zplate:.10g}",
                  f"# mean sphere volume {v:.6e} m3 (radii {RADII}, mass fractions {MASS_FRACTIONS})"]
        with open(os.path.join(a.out, "bed.in"), "w") as f:
            f.write("\n".join(lines) + "\n")
        print(f"bed meshes written to {a.out}: NPART {npart}, H0 {h0:.4g} m, press plate at {zplate:.4g} m, box top {zmax:.4g} m")
        return

    # wheel
    with open(os.path.join(a.sample, "sample.walls")) as f:
        w = [float(s) for s in f.read().split()]
    planes, zmax = w[:5], w[6]
    rows = read_sample(a.sample)
    zsurf, zsd, ncol = bed_surface(rows, planes)
    bin_plates(a.out, planes, zmax)
    tris, rin = tyre_triangles(a.rw, a.ww, a.tread, a.nlug)
    write_stl(os.path.join(a.out, "tyre.stl"), tris, "tyre")
    x0 = a.x0 if a.x0 is not None else planes[0] + 1.2 * a.rw
    # start with the lug tips GAP above the highest sphere under the tyre, so that step 0 is
    # the undisturbed bed (the reference frame of the CG displacement)
    ztop = max([z + r for x, y, z, r in rows
                if abs(x - x0) < a.rw + r and abs(y) < 0.5 * a.ww + r] or [zsurf])
    z0 = ztop + a.gap + a.rw
    lines = ["# written by make_wheel.py wheel: bin planes, tyre geometry and start (m)"] + box_lines(planes, zmax)
    lines += [f"# tyre.stl: RW {a.rw:.10g} WW {a.ww:.10g} TREAD {a.tread:.10g} NLUG {a.nlug} (index variables of the run)",
              f"variable RIN equal {rin:.10g}", f"variable ZSURF equal {zsurf:.10g}",
              f"variable ZSURFSD equal {zsd:.10g}", f"variable ZTOPW equal {ztop:.10g}",
              f"variable X0 equal {x0:.10g}",
              f"variable Z0 equal {z0:.10g}"]
    with open(os.path.join(a.out, "wheel.in"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wheel meshes written to {a.out}: surface {zsurf:.4g} +- {zsd:.2g} m ({ncol} columns), "
          f"tyre R {a.rw} Rin {rin:.4g} W {a.ww} {a.nlug} lugs, start ({x0:.4g}, 0, {z0:.4g})")


if __name__ == "__main__":
    main()
