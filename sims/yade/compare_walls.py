#!/usr/bin/env python3
"""Compare two wall logs (walls.txt of LIGGGHTS or YADE runs: same 56 columns) step by step.

    compare_walls.py A/post/walls.txt B/post/walls.txt [--every 800] [--from 0]

Prints, at common steps, the six wall pressures of A and B (|F.n| / current face area,
compression positive), the relative difference of their means and the largest difference of
the wall planes.  Needs only numpy (Debian's /usr/bin/python3 has it).  Typical use: the same
test on the same sample in both engines (sims/yade/run.sh sample_liggghts, then
run.sh iso SAMPLE=liggghts, against sims/liggghts/run.sh iso).
"""
import argparse

import numpy as np

WALLS = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")


def read(path):
    with open(path) as f:
        names = f.readline().lstrip("#").split()
    data = np.loadtxt(path, comments="#", ndmin=2)
    if data.shape[1] != len(names):
        raise SystemExit(f"{path}: {data.shape[1]} columns but {len(names)} names")
    return {n: data[:, k] for k, n in enumerate(names)}


def pressures(log):
    L = [log[f"{h}_{a}"] - log[f"{l}_{a}"] for l, h, a in (("xlo", "xhi", "x"), ("ylo", "yhi", "y"),
                                                          ("zlo", "zhi", "z"))]
    A = (L[1] * L[2], L[0] * L[2], L[0] * L[1])
    p = []
    for k, w in enumerate(WALLS):
        a = k // 2
        sign = -1.0 if k % 2 == 0 else 1.0
        p.append(sign * log[f"{w}_f{'xyz'[a]}"] / A[a])
    return np.stack(p, axis=1), np.stack(L, axis=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--every", type=int, default=800, help="print every N steps (default 800)")
    ap.add_argument("--from", dest="start", type=int, default=0)
    o = ap.parse_args()
    A, B = read(o.a), read(o.b)
    if list(A) != list(B):
        print("WARNING: the two logs have different columns")
    pa, La = pressures(A)
    pb, Lb = pressures(B)
    sa, sb = A["step"].astype(int), B["step"].astype(int)
    common = np.intersect1d(sa, sb)
    common = common[(common >= o.start) & (common % o.every == 0)]
    ia, ib = np.searchsorted(sa, common), np.searchsorted(sb, common)
    print("step      time   p_A (xlo xhi ylo yhi zlo zhi, Pa)              p_B (Pa)"
          "                                     mean A/B-1   max|dL| (m)")
    for s, i, j in zip(common, ia, ib):
        print(f"{s:6d} {A['time'][i]:8.4f}  " + " ".join(f"{v:8.0f}" for v in pa[i]) + "   "
              + " ".join(f"{v:8.0f}" for v in pb[j])
              + f"   {pa[i].mean() / pb[j].mean() - 1:+.4f}   {np.abs(La[i] - Lb[j]).max():.2e}")


if __name__ == "__main__":
    main()
