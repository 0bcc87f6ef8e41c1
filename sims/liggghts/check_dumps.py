#!/usr/bin/python3
"""Consistency checks of the LIGGGHTS outputs of one run (needs numpy; Debian's /usr/bin/python3 has it).

    check_dumps.py RUNDIR [--steps S1 S2 ... | --every K] [--gravity G]

For each checked dump step it reads RUNDIR/post/part.S.dump, contacts.S.dump, wallcontacts.S.dump
and the matching line of RUNDIR/post/walls.txt, and prints
  1) max |sum of pair + wall contact forces on a particle - dumped f| (f includes gravity: pass
     --gravity 9.81 for the gravity test, m*g is then removed in -z),
  2) the sum of the wall-contact forces per mesh vs the wall force logged in walls.txt,
  3) the Love-Weber stress of the box (compression positive)
        sigma = (1/V) [ sum_pairs f_i (x) (x_i - x_j) + sum_wallcontacts f_p (x) (x_p - x_c) ]
     (static part only) vs the six wall pressures |F_wall . n| / face area (V, areas from walls.txt).
"""
import argparse
import glob
import os
import re
import sys

import numpy as np

WALLS = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")


def read_dump(fname):
    """LAMMPS/LIGGGHTS text dump (custom or local): returns step, box (3x2), column names, data."""
    with open(fname) as f:
        lines = f.readlines()
    assert lines[0].startswith("ITEM: TIMESTEP")
    step = int(lines[1])
    assert lines[2].startswith("ITEM: NUMBER OF")
    n = int(lines[3])
    assert lines[4].startswith("ITEM: BOX BOUNDS")
    box = np.array([[float(v) for v in lines[5 + i].split()[:2]] for i in range(3)])
    assert lines[8].startswith("ITEM: ")
    cols = lines[8].split()[2:]
    data = np.loadtxt(lines[9:9 + n], ndmin=2) if n else np.zeros((0, len(cols)))
    return step, box, cols, data


def read_walls(fname):
    with open(fname) as f:
        title = f.readline().lstrip("#").split()
    w = np.loadtxt(fname, comments="#", ndmin=2)
    return title, w


def check_step(run, step, g, title, W):
    post = os.path.join(run, "post")
    _, _, pc, P = read_dump(f"{post}/part.{step}.dump")
    _, _, _, C = read_dump(f"{post}/contacts.{step}.dump")
    _, _, _, WC = read_dump(f"{post}/wallcontacts.{step}.dump")
    col = {c: k for k, c in enumerate(pc)}
    ids = P[:, col["id"]].astype(int)
    idx = np.full(ids.max() + 1, -1)
    idx[ids] = np.arange(len(ids))
    F = np.zeros((len(ids), 3))
    # pair: 0-2 x_i 3-5 x_j 6 id_i 7 id_j 8 periodic 9-11 force on i 12-14 contact point
    ii, jj = idx[C[:, 6].astype(int)], idx[C[:, 7].astype(int)]
    fc = C[:, 9:12]
    np.add.at(F, ii, fc)
    np.add.at(F, jj, -fc)
    # wall: 0-2 contact point 3-5 particle centre 6 mesh 7 triangle 8 particle id 9-11 force on particle
    kw = idx[WC[:, 8].astype(int)]
    np.add.at(F, kw, WC[:, 9:12])
    fd = P[:, [col["fx"], col["fy"], col["fz"]]].copy()
    if g:
        fd[:, 2] += P[:, col["mass"]] * g
    err = np.abs(F - fd).max(axis=1)
    fmag = np.linalg.norm(fd, axis=1)
    ftyp = np.median(np.abs(fc).sum(axis=1)) if len(fc) else 1.0
    print(f"step {step}: {len(ids)} particles, {len(C)} pair contacts, {len(WC)} wall contacts")
    print(f"  1) max |sum contact forces - f| = {err.max():.3e} N   (median |f_contact| = {ftyp:.3e} N,"
          f" max |f| = {fmag.max():.3e} N; 99th pct of error = {np.percentile(err, 99):.3e} N)")
    # walls.txt line of this step
    row = np.nonzero(W[:, 1].astype(int) == step)[0]
    if not len(row):
        print("  (no walls.txt line for this step)")
        return None
    r = W[row[0]]
    c = {n: k for k, n in enumerate(title)}
    pos = {w: np.array([r[c[f"{w}_x"]], r[c[f"{w}_y"]], r[c[f"{w}_z"]]]) for w in WALLS}
    fw = {w: np.array([r[c[f"{w}_fx"]], r[c[f"{w}_fy"]], r[c[f"{w}_fz"]]]) for w in WALLS}
    L = np.array([pos["xhi"][0] - pos["xlo"][0], pos["yhi"][1] - pos["ylo"][1], pos["zhi"][2] - pos["zlo"][2]])
    V = L.prod()
    print("  2) wall force from wall contacts vs walls.txt (N):",
          "  ".join(f"{w} {-WC[WC[:, 6] == m, 9 + m // 2].sum():.4g}/{fw[w][m // 2]:.4g}" for m, w in enumerate(WALLS)))
    br = C[:, 0:3] - C[:, 3:6]
    sig = np.einsum("ki,kj->ij", fc, br) / V
    bw = WC[:, 3:6] - WC[:, 0:3]
    sig += np.einsum("ki,kj->ij", WC[:, 9:12], bw) / V
    pw = []
    for m, w in enumerate(WALLS):
        ax = m // 2
        area = V / L[ax]
        pw.append(abs(fw[w][ax]) / area)
    pw = np.array(pw)
    print(f"  3) box L = {L[0]:.5f} {L[1]:.5f} {L[2]:.5f} m, V = {V:.5e} m3")
    print("     Love-Weber sigma (Pa, compression +):\n" +
          "\n".join("       " + " ".join(f"{v:11.2f}" for v in rw) for rw in sig))
    print("     wall pressures (Pa): " + " ".join(f"{w} {p:.2f}" for w, p in zip(WALLS, pw)))
    axp = pw.reshape(3, 2).mean(axis=1)
    np.seterr(divide="ignore", invalid="ignore")      # zero wall pressure (cubic sample) -> nan
    rel = np.diag(sig) / axp - 1
    print(f"     sigma_xx/yy/zz vs mean wall pressure per axis: {np.diag(sig).round(2)} vs {axp.round(2)}"
          f" -> rel. diff {rel.round(4)};  p_LW = {np.trace(sig) / 3:.2f} vs p_walls = {pw.mean():.2f}"
          f" ({np.trace(sig) / 3 / pw.mean() - 1:+.4f})")
    return np.trace(sig) / 3, pw.mean()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run")
    ap.add_argument("--steps", type=int, nargs="*")
    ap.add_argument("--every", type=int, default=0, help="check every K-th dump frame")
    ap.add_argument("--gravity", type=float, default=0.0)
    a = ap.parse_args()
    steps = sorted(int(re.search(r"part\.(\d+)\.dump", f).group(1))
                   for f in glob.glob(os.path.join(a.run, "post", "part.*.dump")))
    if a.steps:
        steps = a.steps
    elif a.every:
        steps = steps[::a.every] + ([steps[-1]] if (len(steps) - 1) % a.every else [])
    else:
        steps = [steps[len(steps) // 2], steps[-1]]
    title, W = read_walls(os.path.join(a.run, "post", "walls.txt"))
    for s in steps:
        check_step(a.run, s, a.gravity, title, W)


if __name__ == "__main__":
    sys.exit(main())
