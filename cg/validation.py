"""Known-answer cases of the near-wall corrections and the README tables written from them.

    python -m cg.validation [--readme README.md] [--cost] [--repeat 5]

* :func:`walled_lattice`: a jittered simple cubic lattice filling its walled box, deformed
  affinely (the exact fields are known everywhere, up to the walls).
* :func:`near_wall_errors`: the density, displacement, velocity and F errors of one boundary
  mode on it (issue 10's targets), and :func:`averaged_errors` the same for the u_x(x) profile
  in averaged coordinates.
* :func:`accuracy_block` renders them as the README's ``nearwall-accuracy`` block (a test
  checks that the README holds exactly this text); :func:`cost_block` times the modes on the
  ``make bench`` lattice (best of ``repeat``, interleaved) for the ``nearwall-cost`` block,
  stamped with the machine's load and the date.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from .fields import coarse_grain
from .frame import Frame
from .grid import Grid
from .kernel import Gaussian

MODES = ("none", "renormalise", "linear")
A_LATTICE = np.diag([-0.02, -0.03, -0.01])


def walled_lattice(n=12, d=1.0, A=A_LATTICE, Adot=None, jitter=0.05, seed=0):
    """A jittered simple cubic lattice filling the walled box [0, n d]³ (cell centres jittered
    by ±jitter·d), deformed affinely: X = (I + A) X₀, V = Ȧ X₀ (Ȧ = A unless given); the
    walls follow, and their planes are the frame's wall-log row.  Returns (frame, reference,
    upper corner of the box)."""
    rng = np.random.default_rng(seed)
    g = (np.arange(n) + 0.5) * d
    X0 = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    X0 = X0 + rng.uniform(-jitter, jitter, X0.shape) * d
    A = np.asarray(A, float)
    Adot = A if Adot is None else Adot
    X = X0 @ (np.eye(3) + A).T
    hi = (np.eye(3) + A) @ np.full(3, n * d)
    walls = {"time": 0.0, "step": 0.0}
    for a, ax in enumerate("xyz"):
        walls[f"{ax}lo_{ax}"], walls[f"{ax}hi_{ax}"] = 0.0, float(hi[a])
    r = np.full(len(X), 0.5 * d)
    fr = Frame(positions=X, velocities=X0 @ Adot.T, radii=r, masses=np.ones(len(X)), walls=walls)
    ref = Frame(positions=X0, velocities=np.zeros_like(X0), radii=r, masses=np.ones(len(X)))
    return fr, ref, hi


def near_wall_errors(boundary, n=12, seed=0):
    """Errors on the walled lattice with R = 1.5 d, L = R/2, a box grid over the walls:
    density in voxels within one diameter of a wall (relative to the bulk value M/V),
    displacement and velocity there (relative to max |u|), F in every voxel of the domain
    (relative to max |F|), and the bulk density (more than 3R from every wall)."""
    d = 1.0
    A = A_LATTICE
    fr, ref, hi = walled_lattice(n=n, d=d, A=A, seed=seed)
    k = Gaussian(1.5 * d)
    grid = Grid.box(np.stack([np.zeros(3), hi], 1), k.width / 2)
    f = coarse_grain(fr, grid, k, reference=ref, fields=["density", "displacement", "velocity",
                                                          "deformation_gradient"],
                     domain="walls", boundary=boundary)
    inside = f["mask"].astype(bool)
    P = grid.points()
    dist = np.minimum(P, hi - P).min(axis=-1)
    near = inside & (dist < d)
    Fx = A @ np.linalg.inv(np.eye(3) + A)                       # U = A (I + A)⁻¹ X exactly
    ux = P @ Fx.T
    umax = np.abs(ux[inside]).max()
    rho0 = fr.n_particles / np.prod(hi)
    bulk = inside & (dist > 3 * k.width)
    return {
        "density_near": float(np.abs(f["density"][near] / rho0 - 1).max()),
        "density_bulk": float(np.abs(f["density"][bulk] / rho0 - 1).max()),
        "displacement_near": float(np.abs(f["displacement"][near] - ux[near]).max() / umax),
        "velocity_near": float(np.abs(f["velocity"][near] - ux[near]).max() / umax),  # V = A X₀ = U
        "F_domain": float(np.abs(f["deformation_gradient"][inside] - Fx).max() / np.abs(Fx).max()),
        "near_voxels": int(near.sum()), "voxels": int(grid.n_voxels), "particles": fr.n_particles,
    }


def averaged_errors(boundary, n=12, seed=0):
    """u_x(x) in averaged coordinates (kernel across y and z between the walls) on the same
    lattice: the largest error within one diameter of a wall and anywhere, of max |u_x|."""
    d = 1.0
    fr, ref, hi = walled_lattice(n=n, d=d, seed=seed)
    k = Gaussian(1.5 * d)
    g = Grid.averaged(np.stack([np.zeros(3), hi], 1), k.width / 2, "x")
    opts = dict(domain="walls", boundary=boundary) if boundary != "none" else {}
    f = coarse_grain(fr, g, k, reference=ref, fields=["displacement"], coordinates="x", **opts)
    x = g.axis(0)
    ux = A_LATTICE[0, 0] / (1 + A_LATTICE[0, 0]) * x
    inside = (x >= 0) & (x <= hi[0])
    err = np.abs(f["displacement"][:, 0, 0, 0] - ux)[inside] / np.abs(ux[inside]).max()
    near = np.minimum(x, hi[0] - x)[inside] < d
    return {"near": float(err[near].max()), "all": float(err.max())}


def _pct(v):
    return f"{100 * v:.1f} %" if v >= 1e-3 else f"{v:.1e}"


def accuracy_block():
    """The README's near-wall accuracy table, from the computations above."""
    e = {b: near_wall_errors(b) for b in MODES}
    av = {b: averaged_errors(b) for b in MODES}
    n = e["none"]
    L = [f"Measured by `python -m cg.validation` on an affinely compressed (−2 %, −3 %, −1 %), "
         f"jittered (±0.05 d) simple cubic lattice of {n['particles']} spheres filling its walled "
         f"box, R = 1.5 d, L = R/2, a box grid of {n['voxels']} voxels, of which "
         f"{n['near_voxels']} lie within one diameter of a wall:", "",
         "| | density, ≤ 1 d from a wall | displacement, ≤ 1 d (of max\\|u\\|) | "
         "F, every voxel (of max\\|F\\|) | u_x(x) averaged coordinates, ≤ 1 d |",
         "|---|---|---|---|---|"]
    for b in MODES:
        L.append(f"| `{b}` | {_pct(e[b]['density_near'])} | {_pct(e[b]['displacement_near'])} | "
                 f"{_pct(e[b]['F_domain'])} | {_pct(av[b]['near'])} |")
    L += ["", f"Targets: 3 %, 1 %, 1e-3. In the bulk (more than 3R from every wall) the density "
          f"error is {_pct(n['density_bulk'])} in all three modes, the lattice's ripple under a "
          f"3R cutoff."]
    return "\n".join(L) + "\n"


def cost_block(repeat=5):
    """Time of the ``make bench`` lattice per mode (best of ``repeat``, interleaved)."""
    from . import bench

    cases = [("plain", dict()), ("renormalise", dict(boundary="renormalise")),
             ("stderr", dict(stderr=True)), ("linear + stderr", dict(boundary="linear", stderr=True))]
    best = {name: np.inf for name, _ in cases}
    parts = {}
    for _ in range(repeat):
        for name, kw in cases:
            r = bench.run(1, **kw)
            if r["total_s"] < best[name]:
                best[name], parts[name] = r["total_s"], r["time_per_group_s"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    L = [f"Written by `python -m cg.validation --cost` on {time.strftime('%Y-%m-%d')}, "
         f"{os.cpu_count()} cores, load {load:.1f}: the `make bench` lattice, best of {repeat} "
         "runs each, interleaved (the domain is the lattice's cells).", "",
         "| options | time | vs plain |", "|---|---|---|"]
    for name, _ in cases:
        rel = "—" if name == "plain" else f"{100 * (best[name] / best['plain'] - 1):+.0f} %"
        L.append(f"| {name} | {best[name]:.2f} s | {rel} |")
    groups = sorted({g for p in parts.values() for g in p}, key=lambda g: -parts["linear + stderr"].get(g, 0))
    L += ["", "Where the time goes (seconds per part of `coarse_grain`, the best run of each):", "",
          "| part | " + " | ".join(name for name, _ in cases) + " |",
          "|---|" + "---|" * len(cases)]
    for g in groups:
        L.append(f"| {g} | " + " | ".join(f"{parts[name].get(g, 0.0):.2f}" for name, _ in cases) + " |")
    return "\n".join(L) + "\n"


def replace_block(text, name, block):
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i or text.count(start) != 1 or text.count(end) != 1:
        raise ValueError(f"needs exactly one '{start}' followed by one '{end}'")
    return text[: i + len(start)] + "\n" + block.rstrip("\n") + "\n" + text[j:]


def read_block(text, name):
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        raise ValueError(f"no '{start}' … '{end}' block")
    return text[i + len(start):j].strip("\n") + "\n"


def main(argv=None):
    from .vtk import atomic_path

    ap = argparse.ArgumentParser(prog="python -m cg.validation", description=__doc__.split("\n\n")[0])
    ap.add_argument("--readme", help="write the blocks into this README (between their markers)")
    ap.add_argument("--cost", action="store_true", help="also time the modes (a minute or two)")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args(argv)
    blocks = {"nearwall-accuracy": accuracy_block()}
    if a.cost:
        blocks["nearwall-cost"] = cost_block(a.repeat)
    for name, b in blocks.items():
        print(f"--- {name}\n{b}")
    if a.readme:
        path = Path(a.readme)
        try:
            text = path.read_text()
            for name, b in blocks.items():
                text = replace_block(text, name, b)
        except (OSError, ValueError) as e:
            print(f"cg.validation: error: {path}: {e}", file=sys.stderr)
            return 2
        with atomic_path(path) as tmp:
            Path(tmp).write_text(text)
        print(f"{path}: {', '.join(blocks)} rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
