#!/usr/bin/env python3
"""Write the six square wall plates of the test box as ASCII STL files (stdlib only).

    make_meshes.py OUTDIR [--box XLO XHI YLO YHI ZLO ZHI | --half-box L]
                          [--plate-factor F] [--ndiv N]

Writes OUTDIR/wall_{xlo,xhi,ylo,yhi,zlo,zhi}.stl and OUTDIR/walls.in (a LIGGGHTS include file
with the wall positions and the box/plate geometry as equal-style variables).

* Wall `xlo` is the plane x = XLO, and so on.  Each plate is a square centred on the centre of
  the box face, with half-size  S = F * (largest half-extent of the box)  (default F = 1.3), so
  the plates are larger than the box and overlap at the edges (the plates do not interact with
  each other; they only touch particles).  S stays large enough for the 3 % iso compression,
  the triaxial test and the 3 degree shear rotation.
* Each plate is split into N x N squares, two triangles each (default N = 4 -> 32 triangles);
  normals point into the box.  Triangle index k in wall-contact dumps refers to this order.
"""
import argparse
import math
import os

NAMES = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")


# sample_random size distribution: radii (m) and MASS fractions (thesis Table 2)
RADII = (0.020, 0.017, 0.012)
MASS_FRACTIONS = (0.5, 0.3, 0.2)


def mean_sphere_volume():
    """mean volume per sphere for the mass-based distribution (number fraction ~ w_i / r_i^3)"""
    nf = [w / r**3 for w, r in zip(MASS_FRACTIONS, RADII)]
    s = sum(nf)
    return sum(n / s * 4.0 / 3.0 * math.pi * r**3 for n, r in zip(nf, RADII))


def write_stl(fname, tris, name):
    with open(fname, "w") as f:
        f.write(f"solid {name}\n")
        for a, b, c in tris:
            u = [b[i] - a[i] for i in range(3)]
            v = [c[i] - a[i] for i in range(3)]
            n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
            ln = math.sqrt(sum(x * x for x in n)) or 1.0
            f.write("  facet normal %.9e %.9e %.9e\n    outer loop\n" % tuple(x / ln for x in n))
            for p in (a, b, c):
                f.write("      vertex %.9e %.9e %.9e\n" % tuple(p))
            f.write("    endloop\n  endfacet\n")
        f.write(f"endsolid {name}\n")


def plate(axis, pos, centre, S, ndiv, inward, offset=(0.0, 0.0)):
    """Square plate in the plane x[axis] = pos, centred at centre (other two coordinates)
    shifted in-plane by ``offset``, half-size S, ndiv x ndiv squares; inward = +1/-1 gives the
    normal direction along axis."""
    o1, o2 = [i for i in range(3) if i != axis]
    h = 2.0 * S / ndiv

    def pt(i, j):
        p = [0.0, 0.0, 0.0]
        p[axis] = pos
        p[o1] = centre[o1] + offset[0] - S + i * h
        p[o2] = centre[o2] + offset[1] - S + j * h
        return p

    tris = []
    for i in range(ndiv):
        for j in range(ndiv):
            a, b, c, d = pt(i, j), pt(i + 1, j), pt(i + 1, j + 1), pt(i, j + 1)
            # (o1, o2, axis) is a right-handed cyclic triple -> a,b,c counter-clockwise in (o1,o2)
            # gives normal +axis; reverse for -axis
            if inward > 0:
                tris += [(a, b, c), (a, c, d)]
            else:
                tris += [(a, c, b), (a, d, c)]
    return tris


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("outdir")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--box", type=float, nargs=6, metavar=("XLO", "XHI", "YLO", "YHI", "ZLO", "ZHI"))
    g.add_argument("--half-box", type=float, metavar="L", help="cube [-L, L]^3")
    g.add_argument("--loose-half-box", type=float, nargs=2, metavar=("NPART", "PHI"),
                   help="only print the half-size L of the cube that holds NPART spheres of the "
                        "sample_random size distribution at packing fraction PHI, and exit")
    ap.add_argument("--plate-factor", type=float, default=1.3)
    ap.add_argument("--ndiv", type=int, default=4)
    ap.add_argument("--offset", type=float, nargs=2, default=(0.0, 0.0), metavar=("A", "B"),
                    help="shift every plate in its plane by (A, B) m along its two in-plane axes "
                    "(keeps triangle edges and vertices off the lattice columns)")
    a = ap.parse_args()
    if a.loose_half_box:
        n, phi = a.loose_half_box
        print("%.6f" % (0.5 * (n * mean_sphere_volume() / phi) ** (1.0 / 3.0)))
        return
    box = a.box if a.box else [-a.half_box, a.half_box] * 3
    lo, hi = box[0::2], box[1::2]
    if any(h <= l for l, h in zip(lo, hi)):
        raise SystemExit("bad box: need lo < hi on every axis")
    centre = [(l + h) / 2 for l, h in zip(lo, hi)]
    half = [(h - l) / 2 for l, h in zip(lo, hi)]
    S = a.plate_factor * max(half)
    os.makedirs(a.outdir, exist_ok=True)
    for ax in range(3):
        write_stl(os.path.join(a.outdir, f"wall_{'xyz'[ax]}lo.stl"),
                  plate(ax, lo[ax], centre, S, a.ndiv, +1, a.offset), NAMES[2 * ax])
        write_stl(os.path.join(a.outdir, f"wall_{'xyz'[ax]}hi.stl"),
                  plate(ax, hi[ax], centre, S, a.ndiv, -1, a.offset), NAMES[2 * ax + 1])
    with open(os.path.join(a.outdir, "walls.in"), "w") as f:
        f.write("# written by make_meshes.py: initial wall planes (m), box centre, plate half-size\n")
        for nm, v in zip(NAMES, box):
            f.write(f"variable w{nm} equal {v:.10g}\n")
        for ax in range(3):
            f.write(f"variable c{'xyz'[ax]} equal {centre[ax]:.10g}\n")
            f.write(f"variable L0{'xyz'[ax]} equal {hi[ax] - lo[ax]:.10g}\n")
        f.write(f"variable plateS equal {S:.10g}\n")
        f.write(f"variable dom equal {S + max(abs(c) for c in centre) + 0.05 * S:.10g}\n")
    print(f"meshes written to {a.outdir}: box {box}, plate half-size {S:.4g}, {2 * a.ndiv**2} triangles/plate")


if __name__ == "__main__":
    main()
