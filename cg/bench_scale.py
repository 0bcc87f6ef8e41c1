"""Scaling benchmark (``make bench-scale``).

1. Frames/s of ``run_series`` on a synthetic 50-frame LIGGGHTS-format series (16³ lattice,
   written to a temporary folder), serially and on a 2-worker loopback Dask cluster.
2. Time and peak memory of one frame: the 103 823-particle lattice of ``make bench`` and
   8× and 27× larger ones (grid edge scaled with the lattice, so voxels per particle stay
   fixed), each in a fresh process; the larger ones in grid blocks of 50³.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from . import bench_readme


def write_series(folder, n=16, frames=50, seed=0):
    """A synthetic series in LIGGGHTS dump format: lattice breathing in time, with contacts."""
    from .bench import lattice_frame

    fr0, _ = lattice_frame(n=n, seed=seed)
    os.makedirs(folder, exist_ok=True)
    rng = np.random.default_rng(seed)
    for k in range(frames):
        step = 100 * k
        X = fr0.positions * (1 - 1e-4 * k) + rng.normal(0, 1e-4, fr0.positions.shape)
        V = fr0.velocities
        lo, hi = X.min(0) - 1, X.max(0) + 1
        box = "".join(f"{a} {b}\n" for a, b in zip(lo, hi))
        head = f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF {{what}}\n{{n}}\nITEM: BOX BOUNDS ff ff ff\n{box}"
        P = np.column_stack([fr0.ids + 1, np.ones(len(X)), X, V, fr0.radii, fr0.masses])
        with open(f"{folder}/part.{step}.dump", "w") as f:
            f.write(head.format(what="ATOMS", n=len(X)) + "ITEM: ATOMS id type x y z vx vy vz radius mass\n")
            np.savetxt(f, P, fmt="%.10g")
        i, j = fr0.pair_i, fr0.pair_j
        C = np.column_stack([X[i], X[j], fr0.ids[i] + 1, fr0.ids[j] + 1, np.zeros(len(i)),
                             fr0.pair_force * (1 + 0.01 * k), 0.5 * (X[i] + X[j])])
        cols = " ".join(f"c_cpl[{c}]" for c in range(1, 16))
        with open(f"{folder}/contacts.{step}.dump", "w") as f:
            f.write(head.format(what="ENTRIES", n=len(i)) + f"ITEM: ENTRIES {cols}\n")
            np.savetxt(f, C, fmt="%.10g")
    return [100 * k for k in range(frames)]


def series_rate(workers, folder, steps, out):
    from .grid import Grid
    from .io import iter_frames
    from .kernel import Gaussian
    from .series import SeriesSpec, run_series

    fr = next(iter_frames(f"{folder}/part.*.dump"))
    k = Gaussian(1.0)
    g = Grid.box(fr.bounds(), 0.5)
    spec = SeriesSpec(particles=f"{folder}/part.*.dump", contacts=f"{folder}/contacts.*.dump",
                      reference_step=steps[0], kernel=k.as_dict(), grid=g.as_dict(), out=out)
    t0 = time.perf_counter()
    run_series(spec, steps, workers=workers, progress=False)
    return len(steps) / (time.perf_counter() - t0), g.shape


def one_frame(n, shape, block):
    from .bench import lattice_frame
    from .blocks import coarse_grain_blocks
    from .fields import coarse_grain
    from .grid import Grid
    from .kernel import Gaussian

    warm, wref = lattice_frame(n=6)
    coarse_grain(warm, Grid(warm.positions.min(0), 0.5, (8, 8, 8)), Gaussian(1.0), reference=wref)
    fr, ref = lattice_frame(n=n)
    lo, hi = fr.positions.min(axis=0), fr.positions.max(axis=0)
    grid = Grid(lo, (hi - lo) / shape, (shape,) * 3)
    t0 = time.perf_counter()
    if block:
        f = coarse_grain_blocks(fr, grid, Gaussian(1.0), reference=ref, block=block)
    else:
        f = coarse_grain(fr, grid, Gaussian(1.0), reference=ref)
    dt = time.perf_counter() - t0
    return {"n": n, "particles": fr.n_particles, "contacts": fr.n_contacts, "grid": shape,
            "block": block, "seconds": dt, "fields": len(f),
            "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--one", nargs=3, type=int, metavar=("N", "GRID", "BLOCK"), help=argparse.SUPPRESS)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--sizes", default="47,94,141", help="lattice edges (47 = make bench)")
    ap.add_argument("--json", help="write the figures here too")
    ap.add_argument("--readme", help="also write what it prints into this README's bench-scale "
                                     "block (run from the repository: uses pipelines.readme)")
    a = ap.parse_args(argv)
    if a.one:
        print("RESULT " + json.dumps(one_frame(a.one[0], a.one[1], a.one[2] or None)))
        return 0
    code = None
    if a.readme and (code := bench_readme.prepare(a.readme, "bench-scale", "bench-scale")) is None:
        return 2                      # a README without the block fails before the bench runs
    with bench_readme.tee() as buf:
        _report(a)
    if a.readme:
        block = (f"{bench_readme.stamp('bench-scale', code)}:\n\n```\n"
                 f"{buf.getvalue().rstrip()}\n```\n")
        return bench_readme.write(a.readme, "bench-scale", block, "bench-scale")
    return 0


def _report(a):
    res = {"series": {}, "frames": []}
    with tempfile.TemporaryDirectory() as tmp:
        steps = write_series(f"{tmp}/dumps", frames=a.frames)
        for w in (1, 2):
            # each run's output (~2 GB of .vti and .npz) is removed before the next: left in
            # place, its write-back to disk slowed the next run by half (measured)
            rate, shape = series_rate(w, f"{tmp}/dumps", steps, f"{tmp}/out{w}")
            shutil.rmtree(f"{tmp}/out{w}", ignore_errors=True)
            res["series"][w] = rate
            print(f"{a.frames}-frame series (16^3 lattice, grid {shape}): {w} worker(s): "
                  f"{rate:.2f} frames/s", flush=True)
    base = None
    for n in map(int, a.sizes.split(",")):
        shape = round(50 * n / 47)
        block = 0 if n <= 47 else 50
        p = subprocess.run([sys.executable, "-m", "cg.bench_scale", "--one", str(n), str(shape), str(block)],
                           capture_output=True, text=True)
        line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
        if p.returncode or not line:
            print(f"n = {n}: failed\n{p.stderr[-2000:]}")
            continue
        r = json.loads(line[0][7:])
        items = r["particles"] + r["contacts"]
        base = base or (items, r["seconds"])
        res["frames"].append(r)
        print(f"frame n = {n:3d}: {r['particles']:8d} particles {r['contacts']:8d} contacts, grid {shape}^3"
              f"{' blocks 50^3' if block else ''}: {r['seconds']:7.2f} s ({items / base[0]:5.1f}x items, "
              f"{r['seconds'] / base[1]:5.1f}x time), peak {r['peak_rss_MB']:.0f} MB", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    sys.exit(main())
