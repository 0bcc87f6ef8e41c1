"""End-to-end benchmark (``make bench-e2e``, issue 14): the ``make bench`` lattice (103 823
spheres, 304 842 contacts) written as LIGGGHTS text dumps, then ``cg fields`` from the shell
on a 50³ grid with MercuryCG's set of fields (density, velocity, volume fraction, contact and
kinetic stress; Gaussian w = 1), best of ``--repeat``.  The split is measured in this process
on the same files: start-up (a fresh interpreter importing the CLI, loading the compiled
loops from the numba cache and making numba's first call, one of the text parser), reading,
the loops, writing (.vti and .npz).

Targets of issue 14 on the 2-core machine: end to end ≤ 0.6 s; reading ≤ 0.2 s; start-up
≤ 0.3 s; loops ≤ 0.3 s.  The figures printed are this machine's, now.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import bench_readme

FIELDS = "density,velocity,volume_fraction,contact_stress,kinetic_stress"
TARGETS = {"end_to_end": 0.6, "read": 0.2, "startup": 0.3, "compute": 0.3}


def write_dumps(folder: Path, n=47):
    """part.0.dump and contacts.0.dump (the 15-column layout of sims/liggghts) of the lattice."""
    from .bench import lattice_frame

    fr, _ = lattice_frame(n=n)
    X, V = fr.positions, fr.velocities
    ids = np.arange(1, fr.n_particles + 1)
    lo, hi = X.min(0) - 1, X.max(0) + 1
    box = "".join(f"{a:.6g} {b:.6g}\n" for a, b in zip(lo, hi))
    part = np.column_stack([ids, np.ones_like(ids), X, V, fr.radii, fr.masses])
    with open(folder / "part.0.dump", "w") as f:
        f.write(f"ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n{fr.n_particles}\n"
                f"ITEM: BOX BOUNDS ff ff ff\n{box}ITEM: ATOMS id type x y z vx vy vz radius mass\n")
        np.savetxt(f, part, fmt=["%d", "%d"] + ["%.10g"] * 8)
    i, j = fr.pair_i, fr.pair_j
    cp = 0.5 * (X[i] + X[j])
    cont = np.column_stack([X[i], X[j], ids[i], ids[j], np.zeros(len(i)), fr.pair_force, cp])
    cols = " ".join(f"c_cpl[{k}]" for k in range(1, 16))
    with open(folder / "contacts.0.dump", "w") as f:
        f.write(f"ITEM: TIMESTEP\n0\nITEM: NUMBER OF CONTACTS\n{len(i)}\n"
                f"ITEM: BOX BOUNDS ff ff ff\n{box}ITEM: CONTACTS {cols}\n")
        np.savetxt(f, cont, fmt=["%.10g"] * 6 + ["%d", "%d", "%d"] + ["%.10g"] * 6)
    return fr


def _grid_args(fr, shape):
    lo, hi = fr.positions.min(0), fr.positions.max(0)
    b = ",".join(f"{v:.10g}" for pair in zip(lo, hi) for v in pair)
    return [f"--bounds={b}", "--shape", ",".join([str(shape)] * 3)]


def _cg_command(folder, out, fr, shape):
    exe = Path(sys.executable).with_name("cg")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "cg.cli"]
    return cmd + ["fields", "--particles", str(folder / "part.0.dump"), "--contacts",
                  str(folder / "contacts.0.dump"), "--reference-step", "none", "--width", "1",
                  "--fields", FIELDS, "-q", "--overwrite", "-o", str(out), *_grid_args(fr, shape)]


def run(repeat=3, shape=50, n=47):
    from . import io
    from .fields import coarse_grain
    from .grid import Grid
    from .kernel import Gaussian
    from .vtk import write_npz, write_vti

    with tempfile.TemporaryDirectory(prefix="cg-bench-e2e-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        fr = write_dumps(tmp, n=n)
        t_write_dumps = time.perf_counter() - t0
        sizes = {p.name: p.stat().st_size for p in tmp.glob("*.dump")}
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="0")
        cmd = _cg_command(tmp, tmp / "out", fr, shape)
        subprocess.run(cmd, check=True, env=env, capture_output=True)        # warms the caches
        e2e = []
        for _ in range(repeat):
            t = time.perf_counter()
            subprocess.run(cmd, check=True, env=env, capture_output=True)
            e2e.append(time.perf_counter() - t)
        startup = []
        warm = ("import cg.cli, cg.fields, cg._core as c, numpy as np; "
                "c._phi_grad if hasattr(c, '_phi_grad') else None; "
                "from cg.io import fastparse as fp; fp.parse_rows(b'1 2\\n', 0, 4, 1, 2)")
        for _ in range(repeat):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", warm], check=True, env=env)
            startup.append(time.perf_counter() - t)
        lo, hi = fr.positions.min(0), fr.positions.max(0)
        grid = Grid(lo, (hi - lo) / shape, (shape,) * 3)
        kernel = Gaussian(1.0)
        names = FIELDS.split(",")
        read, comp, wr = [], [], []
        for _ in range(repeat):
            t = time.perf_counter()
            f = next(io.iter_frames(str(tmp / "part.0.dump"), str(tmp / "contacts.0.dump")))
            read.append(time.perf_counter() - t)
            t = time.perf_counter()
            res = coarse_grain(f, grid, kernel, fields=names)
            comp.append(time.perf_counter() - t)
            t = time.perf_counter()
            write_vti(tmp / "w.vti", grid, res, res.meta)
            write_npz(tmp / "w.npz", grid, res, res.meta)
            wr.append(time.perf_counter() - t)
    best = {"end_to_end": min(e2e), "startup": min(startup), "read": min(read),
            "compute": min(comp), "write": min(wr)}
    return {"particles": fr.n_particles, "contacts": fr.n_contacts, "grid": [shape] * 3,
            "fields": names, "dump_bytes": sizes, "write_dumps_s": t_write_dumps, "best": best,
            "all": {"end_to_end": e2e, "startup": startup, "read": read, "compute": comp,
                    "write": wr}, "load": os.getloadavg()[0], "cpus": os.cpu_count()}


def block(r, code="`unknown`") -> str:
    """The README's ``bench-e2e`` block: the figures of one run, against the targets; ``code``
    says which code ran (pipelines.jsonio.commit_label)."""
    mb = sum(r["dump_bytes"].values()) / 2 ** 20
    lines = [f"{bench_readme.stamp('bench-e2e', code)}: {r['particles']} "
             f"particles, {r['contacts']} contacts, {mb:.0f} MB of text dumps, "
             f"{'×'.join(map(str, r['grid']))} grid, best of {len(r['all']['end_to_end'])}.",
             "", "| stage | best (s) | all runs (s) | target (s) |", "|---|---|---|---|"]
    for k in ("end_to_end", "startup", "read", "compute", "write"):
        tgt = TARGETS.get(k)
        verdict = "—" if tgt is None else f"≤ {tgt:g}: {'met' if r['best'][k] <= tgt else 'missed'}"
        lines.append(f"| {k.replace('_', ' ')} | {r['best'][k]:.3f} | "
                     f"{', '.join(f'{x:.3f}' for x in r['all'][k])} | {verdict} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--shape", type=int, default=50)
    ap.add_argument("--n", type=int, default=47, help="lattice of n^3 spheres (47: the bench case)")
    ap.add_argument("--readme", help="also write the figures into this README's bench-e2e block "
                                     "(run from the repository: uses pipelines.readme)")
    a = ap.parse_args(argv)
    code = None
    if a.readme and (code := bench_readme.prepare(a.readme, "bench-e2e", "bench-e2e")) is None:
        return 2                      # a README without the block fails before the bench runs
    r = run(repeat=a.repeat, shape=a.shape, n=a.n)
    mb = sum(r["dump_bytes"].values()) / 2 ** 20
    print(f"bench-e2e: {r['particles']} particles, {r['contacts']} contacts ({mb:.0f} MB of text "
          f"dumps), {a.shape}^3 grid, fields {','.join(r['fields'])}; {r['cpus']} CPUs, "
          f"load {r['load']:.2f}; best of {a.repeat}")
    for k in ("end_to_end", "startup", "read", "compute", "write"):
        v = r["best"][k]
        tgt = TARGETS.get(k)
        mark = "" if tgt is None else f"   target <= {tgt:g} s: {'met' if v <= tgt else 'MISSED'}"
        print(f"  {k:<11s} {v:7.3f} s   (all: {', '.join(f'{x:.3f}' for x in r['all'][k])}){mark}")
    if a.readme:
        return bench_readme.write(a.readme, "bench-e2e", block(r, code), "bench-e2e")
    return 0


if __name__ == "__main__":
    sys.exit(main())
