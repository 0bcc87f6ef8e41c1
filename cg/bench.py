"""Benchmark of the field loops on the synthetic lattice of issue #2 (``make bench``).

47³ = 103 823 spheres (r = 0.5) on a cubic lattice of spacing 0.99 jittered by
0.002, velocities N(0, 0.01), the 304 842 nearest-neighbour contacts with force
magnitude U(0.5, 1.5) along the branch plus N(0, 0.1) noise; every field on a 50³
grid spanning the lattice, R = 1.0, reference = the unjittered lattice.
``--boundary renormalise|linear`` and ``--stderr`` time the near-wall corrections and the
standard errors on the same case, the domain being the lattice's cells (lattice ± a/2), so
that the grid's outer shell of voxels is within the cutoff of a face.
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import time

import numba
import numpy as np

from . import bench_readme
from .fields import coarse_grain
from .frame import Frame
from .grid import Grid
from .kernel import Gaussian


def lattice_frame(n=47, a=0.99, jitter=0.002, seed=1):
    rng = np.random.default_rng(seed)
    g = np.arange(n) * a
    X0 = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    X = X0 + rng.uniform(-jitter, jitter, X0.shape)
    V = rng.normal(0.0, 0.01, X0.shape)
    idx = np.arange(n ** 3).reshape(n, n, n)
    pi, pj = [], []
    for ax in range(3):
        sl_a = [slice(None)] * 3
        sl_b = [slice(None)] * 3
        sl_a[ax], sl_b[ax] = slice(1, None), slice(None, -1)
        pi.append(idx[tuple(sl_a)].ravel())
        pj.append(idx[tuple(sl_b)].ravel())
    pi, pj = np.concatenate(pi), np.concatenate(pj)
    br = X[pi] - X[pj]
    nrm = br / np.linalg.norm(br, axis=1)[:, None]
    f = rng.uniform(0.5, 1.5, len(pi))[:, None] * nrm + rng.normal(0.0, 0.1, br.shape)
    m = np.full(len(X), 1.0)
    r = np.full(len(X), 0.5)
    frame = Frame(positions=X, velocities=V, radii=r, masses=m, pair_i=pi, pair_j=pj,
                  pair_force=f, source="synthetic lattice")
    ref = Frame(positions=X0, velocities=np.zeros_like(X0), radii=r, masses=m, source="lattice")
    return frame, ref


def run(repeat=3, shape=50, width=1.0, n=47, boundary="none", stderr=False, a=0.99):
    frame, ref = lattice_frame(n=n, a=a)
    lo, hi = frame.positions.min(axis=0), frame.positions.max(axis=0)
    grid = Grid(lo, (hi - lo) / shape, (shape,) * 3)
    kernel = Gaussian(width)
    opts = {}
    if boundary != "none" or stderr:
        opts = dict(boundary=boundary, stderr=stderr)
        if boundary != "none":
            opts["domain"] = (-0.5 * a, (n - 0.5) * a) * 3
    t0 = time.perf_counter()
    coarse_grain(frame, grid, kernel, reference=ref, **opts)  # JIT warm-up (or cache load)
    warm = time.perf_counter() - t0
    best, best_tm = np.inf, None
    for _ in range(repeat):
        tm = {}
        fields = None          # the peak is one call's: the last result is not kept through it
        t0 = time.perf_counter()
        fields = coarse_grain(frame, grid, kernel, reference=ref, timings=tm, **opts)
        dt = time.perf_counter() - t0
        if dt < best:
            best, best_tm = dt, tm
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    n_items = frame.n_particles + frame.n_contacts
    res = {
        "particles": frame.n_particles, "contacts": frame.n_contacts, "grid": list(grid.shape),
        "threads": numba.get_num_threads(), "first_call_s": warm,
        "time_per_group_s": best_tm, "total_s": best,
        "items_per_s": n_items / best, "peak_rss_MB": peak, "fields": len(fields),
        "boundary": boundary, "stderr": bool(stderr),
    }
    return res


# issue 14's targets for `make bench` (every field, the 50³ grid, 2 cores)
TARGETS = {"total_s": 0.6, "peak_rss_MB": 400.0}


def block(res, text, code="`unknown`") -> str:
    """The README's ``bench`` block: what ``make bench`` printed (``text``), stamped, and the
    issue's targets met or missed; ``code`` says which code ran (pipelines.jsonio.commit_label)."""
    verdict = "; ".join(
        f"{label} {res[k]:.{nd}f} {unit} against ≤ {TARGETS[k]:g} {unit}: "
        f"{'met' if res[k] <= TARGETS[k] else 'missed'}"
        for k, label, unit, nd in (("total_s", "best total", "s", 3),
                                   ("peak_rss_MB", "peak memory", "MB", 0)))
    return f"{bench_readme.stamp('bench', code)}: {verdict}.\n\n```\n{text.rstrip()}\n```\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ap.add_argument("--no-scaling", action="store_true", help="skip the size-scaling table")
    ap.add_argument("--boundary", default="none", choices=("none", "renormalise", "linear"),
                    help="near-wall correction (domain: the lattice's cells)")
    ap.add_argument("--stderr", action="store_true", help="also the <field>_stderr arrays")
    ap.add_argument("--n", type=int, default=47, help="lattice of n^3 spheres (47: the bench case)")
    ap.add_argument("--shape", type=int, default=50, help="grid edge in voxels (50: the bench case)")
    ap.add_argument("--readme", help="also write what it prints into this README's bench block "
                                     "(run from the repository: uses pipelines.readme)")
    a = ap.parse_args(argv)
    code = None
    if a.readme and (code := bench_readme.prepare(a.readme, "bench", "bench")) is None:
        return 2                      # a README without the block fails before the bench runs
    with bench_readme.tee() as buf:
        res = _report(a)
    if a.readme:
        return bench_readme.write(a.readme, "bench", block(res, buf.getvalue(), code), "bench")
    return 0


def _report(a):
    res = run(a.repeat, shape=a.shape, n=a.n, boundary=a.boundary, stderr=a.stderr)
    print(f"synthetic lattice: {res['particles']} particles, {res['contacts']} contacts, "
          f"grid {res['grid']}, {res['threads']} threads, boundary {res['boundary']}, "
          f"stderr {'on' if res['stderr'] else 'off'}, {res['fields']} arrays")
    print(f"first call (JIT compile or cache load): {res['first_call_s']:.2f} s")
    for k, v in res["time_per_group_s"].items():
        print(f"  {k:10s} {v:7.3f} s")
    print(f"total (best of {a.repeat}): {res['total_s']:.3f} s   "
          f"{res['items_per_s'] / 1e6:.2f} M (particles+contacts)/s")
    print(f"peak memory (max RSS): {res['peak_rss_MB']:.0f} MB")
    if not a.no_scaling:
        # same voxels per particle at every size: linear cost means constant items/s
        print("scaling (grid edge = 50 n / 47 voxels):")
        res["scaling"] = []
        for n in (24, 33, 41, 47):
            r = run(2, shape=round(50 * n / 47), n=n, boundary=a.boundary, stderr=a.stderr)
            items = r["particles"] + r["contacts"]
            res["scaling"].append({"n": n, "items": items, "total_s": r["total_s"]})
            print(f"  n = {n:2d}: {items:7d} particles+contacts  {r['total_s']:6.3f} s  "
                  f"{r['items_per_s'] / 1e6:5.2f} M/s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    sys.exit(main())
