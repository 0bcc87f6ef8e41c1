"""Coarse-graining a series of frames, serially or on Dask.

A :class:`SeriesSpec` holds only plain values (file patterns, kernel and grid parameters),
so tasks carry paths, not arrays: every worker reads its own frame (and, once, the
reference frame), writes ``basename_{index:05d}.vti/.npz`` itself and returns its index and
time.  Frames already on disk are skipped with ``resume``; the ``.pvd`` is rebuilt from
what is on disk at the end.  Time averaging is a streaming reduction of per-frame sums.
"""
from __future__ import annotations

import logging
import os
from dataclasses import asdict, dataclass, field
from typing import Optional

import numpy as np

log = logging.getLogger("cg.series")


@dataclass
class SeriesSpec:
    particles: str
    contacts: Optional[str] = None
    walls: Optional[str] = None
    wall_log: Optional[str] = None
    dt: Optional[float] = None
    pair_keywords: Optional[list] = None
    wall_keywords: Optional[list] = None
    reference_step: Optional[int] = None
    kernel: dict = field(default_factory=dict)        # Kernel.as_dict()
    grid: dict = field(default_factory=dict)          # Grid.as_dict()
    fields: Optional[list] = None
    out: str = "out"
    basename: str = "cg"
    engine: str = "liggghts"                          # liggghts dumps or yade frame archives
    block: Optional[list] = None                      # block decomposition inside each frame
    threads: Optional[int] = None                     # numba threads per task
    formats: list = field(default_factory=lambda: ["vti", "npz"])   # files written per frame

    def read_kwargs(self):
        return dict(dt=self.dt, pair_keywords=self.pair_keywords, wall_keywords=self.wall_keywords,
                    wall_log=self.wall_log)


def iter_spec_frames(spec: SeriesSpec, steps=None, contacts: bool = True):
    """Frames of the series (lazily), from the engine's own files."""
    from . import io

    if spec.engine == "yade":
        return io.yade.iter_frames(spec.particles, dt=spec.dt, steps=steps, wall_log=spec.wall_log)
    if spec.engine != "liggghts":
        raise ValueError(f"unknown engine {spec.engine!r} (liggghts or yade)")
    if not contacts:
        return io.iter_frames(spec.particles, steps=steps, dt=spec.dt)
    return io.iter_frames(spec.particles, spec.contacts, spec.walls, steps=steps, **spec.read_kwargs())


def list_spec_steps(spec: SeriesSpec):
    from . import io

    return io.yade.list_steps(spec.particles) if spec.engine == "yade" else io.list_steps(spec.particles)


def kernel_from_dict(d):
    from .kernel import Gaussian, make_kernel

    if d["kernel"] == "gaussian":
        return Gaussian(d["width"], cutoff=d["cutoff"] / d["width"])
    return make_kernel(d["kernel"], d["width"])


_REFERENCE_CACHE: dict = {}


def _reference(spec: SeriesSpec):
    if spec.reference_step is None:
        return None
    key = (os.path.abspath(spec.particles) if os.path.exists(spec.particles) else spec.particles,
           spec.reference_step, spec.dt)
    if key not in _REFERENCE_CACHE:
        _REFERENCE_CACHE.clear()
        _REFERENCE_CACHE[key] = next(iter_spec_frames(spec, [spec.reference_step], contacts=False))
    return _REFERENCE_CACHE[key]


def compute_frame(spec: SeriesSpec, step: int, frame=None):
    """Fields of one frame (read here unless given)."""
    from .blocks import coarse_grain_blocks
    from .fields import coarse_grain
    from .grid import Grid

    if spec.threads:
        import numba

        numba.set_num_threads(max(1, min(int(spec.threads), numba.config.NUMBA_NUM_THREADS)))
    if frame is None:
        frame = next(iter_spec_frames(spec, [step]))
    g = spec.grid
    grid = Grid(g["origin"], g["spacing"], g["shape"])
    kernel = kernel_from_dict(spec.kernel)
    ref = _reference(spec)
    if spec.block:
        f = coarse_grain_blocks(frame, grid, kernel, reference=ref, fields=spec.fields, block=spec.block)
    else:
        f = coarse_grain(frame, grid, kernel, reference=ref, fields=spec.fields)
    return frame, f


def process_frame(spec: SeriesSpec, index: int, step: int, average: bool = False):
    """Read, coarse-grain and write frame ``index`` (TIMESTEP ``step``); returns
    (index, time) or, with ``average``, (index, time, fields) for the reduction."""
    from .vtk import SeriesWriter

    frame, f = compute_frame(spec, step)
    w = SeriesWriter(spec.out, spec.basename, formats=tuple(spec.formats), pvd_each_frame=False)
    w.write(index, frame.time, f.grid, f, f.meta)
    if average:
        return index, frame.time, dict(f)
    return index, frame.time


class Mean:
    """Running mean over frames of each field, voxel by voxel over the frames where it is finite."""

    def __init__(self):
        self.sum, self.count, self.n = {}, {}, 0

    def add(self, fields):
        self.n += 1
        for k, a in fields.items():
            ok = np.isfinite(a)
            if k not in self.sum:
                self.sum[k] = np.zeros(a.shape)
                self.count[k] = np.zeros(a.shape, np.int64)
            self.sum[k] += np.where(ok, a, 0.0)
            self.count[k] += ok

    def result(self):
        with np.errstate(invalid="ignore", divide="ignore"):
            return {k: np.where(self.count[k] > 0, self.sum[k] / np.maximum(self.count[k], 1), np.nan)
                    for k in self.sum}


def make_client(workers: int = 0, scheduler: Optional[str] = None, dashboard: bool = False):
    """A Dask client: an existing scheduler, or a loopback LocalCluster of ``workers`` processes."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address="127.0.0.1:0" if dashboard else None)
    return Client(cluster), cluster


def run_series(spec: SeriesSpec, steps, workers: int = 1, scheduler: Optional[str] = None,
               resume: bool = False, average: bool = False, progress: bool = True,
               dashboard: bool = False):
    """Coarse-grain ``steps`` (frame index = position in ``steps``) into ``spec.out``.

    ``workers`` > 1 or ``scheduler`` runs the frames on Dask.  Returns a dict with the
    frames written and skipped, the .pvd path and, with ``average``, the mean fields
    (also written as ``{basename}_mean.vti/.npz``)."""
    from tqdm import tqdm

    from .grid import Grid
    from .vtk import SeriesWriter, write_npz, write_vti

    writer = SeriesWriter(spec.out, spec.basename, formats=tuple(spec.formats), pvd_each_frame=False)
    todo = [(k, s) for k, s in enumerate(steps) if not (resume and writer.done(k))]
    skipped = len(steps) - len(todo)
    if skipped:
        log.info("resume: %d of %d frames already written", skipped, len(steps))
    mean = Mean() if average else None
    if average and skipped:
        from .vtk import read_npz

        for k, _ in enumerate(steps):
            if writer.done(k):
                mean.add(read_npz(writer.path(k, "npz"))[1])
    bar = tqdm(total=len(todo), unit="frame", disable=not progress)
    done = []
    if todo and (workers > 1 or scheduler):
        from dask.distributed import as_completed

        client, cluster = make_client(workers, scheduler, dashboard)
        nw = len(client.scheduler_info()["workers"]) or 1
        spec_d = SeriesSpec(**{**asdict(spec), "threads": spec.threads or max(1, (os.cpu_count() or 1) // nw)})
        log.info("dask: %d workers at %s", nw, client.scheduler.address)
        try:
            futs = [client.submit(process_frame, spec_d, k, s, average, pure=False) for k, s in todo]
            for fut in as_completed(futs):
                res = fut.result()
                if average:
                    mean.add(res[2])
                done.append(res[0])
                bar.update()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        for k, s in todo:
            res = process_frame(spec, k, s, average)
            if average:
                mean.add(res[2])
            done.append(res[0])
            bar.update()
    bar.close()
    pvd = writer.close()
    out = {"written": sorted(done), "skipped": skipped, "pvd": str(pvd) if pvd else None}
    if average and mean.n:
        g = spec.grid
        grid = Grid(g["origin"], g["spacing"], g["shape"])
        res = mean.result()
        meta = {"kind": "time average", "frames": mean.n, **spec.kernel, "grid": g,
                "source": spec.particles, "steps": [int(s) for s in steps]}
        write_vti(os.path.join(spec.out, f"{spec.basename}_mean.vti"), grid, res, meta)
        write_npz(os.path.join(spec.out, f"{spec.basename}_mean.npz"), grid, res, meta)
        out["mean"] = res
    return out
