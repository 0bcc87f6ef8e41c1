"""Command line: ``cg fields`` (coarse-grain a dump series to VTK/NPZ) and ``cg info FILE``."""
from __future__ import annotations

import argparse
import json
import logging
import re
import sys
import time
from pathlib import Path

import numpy as np

log = logging.getLogger("cg")


def parse_length(text: str, unit_value: float | None, unit: str) -> tuple:
    """'1.5d' → (1.5·d, '1.5d'); '0.05' → (0.05, '0.05 m').  ``unit`` is 'd' or 'R'."""
    m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*(\w*)\s*", text)
    if not m:
        raise ValueError(f"cannot read length {text!r} (use a number in metres or e.g. 1.5{unit})")
    val, suffix = float(m.group(1)), m.group(2)
    if suffix == "":
        return val, f"{val:g} m"
    if suffix not in (unit, "m"):
        raise ValueError(f"length {text!r}: unit must be {unit!r} or 'm'")
    if suffix == "m":
        return val, f"{val:g} m"
    return val * unit_value, f"{val:g}{unit}"


def parse_vector(text):
    v = [float(s) for s in text.split(",")]
    if len(v) != 3:
        raise ValueError(f"need three comma-separated numbers, got {text!r}")
    return np.array(v)


def build_grid(kind, frame, spacing, n=50, center=None, plane="xz", thickness=3, pad=0.0):
    from .grid import Grid

    b = frame.bounds()
    c = 0.5 * (b[:, 0] + b[:, 1]) if center is None else np.asarray(center, float)
    if kind == "slab":
        return Grid.slab(c, spacing, n=n, thickness=thickness, plane=plane)
    if kind == "box":
        return Grid.box(b, spacing, pad=pad)
    raise ValueError(f"--grid must be slab or box, not {kind!r}")


def cmd_fields(a) -> int:
    from . import io
    from .fields import resolve_fields
    from .kernel import make_kernel
    from .series import SeriesSpec, iter_spec_frames, list_spec_steps, run_series
    from .vtk import atomic_path

    out = Path(a.output)
    out.mkdir(parents=True, exist_ok=True)
    engine = a.engine or ("yade" if a.particles.endswith(".npz") else "liggghts")
    probe = SeriesSpec(particles=a.particles, engine=engine, dt=a.dt)
    steps = list_spec_steps(probe)
    if not steps:
        raise io.DumpError(f"{a.particles}: no particle frames")
    sel = steps[:: a.every]
    if a.steps:
        wanted = {int(s) for s in a.steps.split(",")}
        sel = [s for s in sel if s in wanted]
    rkw = dict(dt=a.dt, pair_keywords=a.pair_keywords.split() if a.pair_keywords else None,
               wall_keywords=a.wall_keywords.split() if a.wall_keywords else None,
               wall_log=a.wall_log)
    # reference (X(0)) and geometry from the reference frame
    ref_step = steps[0] if a.reference_step in (None, "first") else (
        None if a.reference_step == "none" else int(a.reference_step))
    first = next(iter_spec_frames(probe, [ref_step if ref_step is not None else sel[0]], contacts=False))
    reference = first if ref_step is not None else None
    d = first.mean_diameter()
    width, width_txt = parse_length(a.width, d, "d")
    kernel = make_kernel(a.kernel, width)
    spacing, voxel_txt = parse_length(a.voxel, kernel.width, "R")
    pad, _ = parse_length(a.pad, kernel.width, "R")
    grid = build_grid(a.grid, first, spacing, n=a.n, center=parse_vector(a.center) if a.center else None,
                      plane=a.plane, pad=pad)
    fields = resolve_fields(a.fields, reference is not None, kernel)
    run = {
        "command": " ".join(sys.argv), "engine": engine, "particles": a.particles, "contacts": a.contacts,
        "walls": a.walls, "wall_log": a.wall_log, "reference_step": ref_step,
        "mean_diameter": d, "width": kernel.width, "width_spec": width_txt, "voxel_spec": voxel_txt,
        "grid_kind": a.grid, "frames": len(sel), "steps": sel, **kernel.as_dict(),
        "grid": grid.as_dict(), "fields": fields,
    }
    with atomic_path(out / "run.json") as tmp:
        Path(tmp).write_text(json.dumps(run, indent=2))
    log.info("cg fields: %d frames, %s kernel R = %.4g m (%s, d = %.4g m), cutoff %.4g m, "
             "%s grid %s, voxel %.4g m, %d fields -> %s", len(sel), kernel.name, kernel.width,
             width_txt, d, kernel.cutoff, a.grid, "x".join(map(str, grid.shape)), spacing,
             len(fields), out)
    spec = SeriesSpec(particles=a.particles, contacts=a.contacts, walls=a.walls, wall_log=a.wall_log,
                      dt=a.dt, pair_keywords=rkw["pair_keywords"], wall_keywords=rkw["wall_keywords"],
                      reference_step=ref_step, kernel=kernel.as_dict(), grid=grid.as_dict(),
                      fields=fields, out=str(out), basename=a.basename, engine=engine,
                      block=[int(v) for v in a.block.split(",")] if a.block else None)
    t0 = time.perf_counter()
    res = run_series(spec, sel, workers=a.workers, scheduler=a.scheduler, resume=a.resume,
                     average=a.average, progress=not a.quiet, dashboard=a.dashboard)
    log.info("wrote %d frames (%d skipped) in %.1f s: %s", len(res["written"]), res["skipped"],
             time.perf_counter() - t0, res["pvd"])
    return 0


def cmd_info(a) -> int:
    from . import io

    res = io.info(a.file)
    print(json.dumps(res, indent=2, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))
    return 0


def make_parser():
    ap = argparse.ArgumentParser(prog="cg", description="Coarse-grained continuum fields from DEM dumps")
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fields", help="coarse-grain a dump series into VTK (.vti + .pvd) and .npz")
    f.add_argument("--particles", required=True, help="LIGGGHTS dump custom files (glob), e.g. "
                   "'post/part.*.dump', or YADE frame archives 'post/frame_*.npz'")
    f.add_argument("--engine", choices=["liggghts", "yade"],
                   help="file format (default: yade for .npz, else liggghts)")
    f.add_argument("--contacts", help="dump local of compute pair/gran/local (glob)")
    f.add_argument("--walls", help="dump local of compute wall/gran/local (glob)")
    f.add_argument("--wall-log", help="fix print wall log (attached to frame metadata)")
    f.add_argument("--reference-step", default="first",
                   help="step of X(0) for displacement/strain: a step, 'first' (default) or 'none'")
    f.add_argument("--width", default="1.5d", help="kernel width R: e.g. 1.5d (d = mass-weighted mean "
                   "diameter, default) or metres")
    f.add_argument("--kernel", default="gaussian", help="gaussian (default), lucy or heaviside")
    f.add_argument("--grid", default="slab", choices=["slab", "box"],
                   help="slab: N x 3 x N in the xz-plane through the sample centre; box: full 3-D")
    f.add_argument("--voxel", default="0.5R", help="voxel edge L: e.g. 0.5R (default) or metres")
    f.add_argument("--pad", default="0", help="box grid: margin around the particles, e.g. 3R "
                   "(the cutoff: then the grid holds all the mass) or metres")
    f.add_argument("--n", type=int, default=50, help="slab voxels along each in-plane axis (50)")
    f.add_argument("--plane", default="xz", choices=["xz", "xy", "yz"])
    f.add_argument("--center", help="slab centre x,y,z (default: centre of the particles)")
    f.add_argument("--fields", help="comma-separated fields or groups (mass, deformation, stresses, rates)")
    f.add_argument("--dt", type=float, help="timestep, to turn steps into times")
    f.add_argument("--every", type=int, default=1, help="use every n-th frame")
    f.add_argument("--steps", help="comma-separated steps to process")
    f.add_argument("--pair-keywords", help="keywords of compute pair/gran/local, e.g. 'pos id force contactPoint'")
    f.add_argument("--wall-keywords", help="keywords of compute wall/gran/local, e.g. 'pos id force'")
    f.add_argument("--resume", action="store_true", help="skip frames already written")
    f.add_argument("--workers", type=int, default=1,
                   help="frames in parallel on a loopback Dask LocalCluster of N processes")
    f.add_argument("--scheduler", help="address of an existing Dask scheduler (instead of --workers)")
    f.add_argument("--dashboard", action="store_true", help="Dask dashboard on 127.0.0.1 (free port)")
    f.add_argument("--block", help="split each frame's grid into blocks of at most I,J,K voxels "
                   "(bounded memory for very large frames)")
    f.add_argument("--average", action="store_true",
                   help="also write the time average over the frames (basename_mean.vti/.npz)")
    f.add_argument("--basename", default="cg")
    f.add_argument("-q", "--quiet", action="store_true")
    f.add_argument("-o", "--output", required=True, help="output folder")
    f.set_defaults(func=cmd_fields)
    i = sub.add_parser("info", help="what a dump file holds (frames, particles, columns)")
    i.add_argument("file")
    i.set_defaults(func=cmd_info)
    return ap


def main(argv=None) -> int:
    a = make_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING if getattr(a, "quiet", False) else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from .frame import FrameError
    from .io import DumpError

    try:
        return a.func(a)
    except (DumpError, FrameError, ValueError) as e:
        print(f"cg: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
