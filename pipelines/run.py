"""Run one thesis test end to end: simulate, coarse-grain every frame, compare, report.

    python -m pipelines.run TEST [--size small|full] [--engine liggghts|yade] [--np N]
                            [--runs runs] [--results results] [--vars "-var NAME value ..."]
                            [--width-d 1.5] [--force-sim] [--force-cg] [-q]

TEST is one of iso, iso-cubic, gravity, gravity-cubic, triax, shear (thesis §3.1.3, tests
(i)–(vi)).  Steps, each skipped when its outputs are complete:

1. simulation: ``sims/liggghts/run.sh`` into ``<runs>/<test>_<size>/`` (it creates the sample
   under ``<runs>/samples/`` first if missing); with ``--engine yade`` ``sims/yade/run.sh`` into
   ``<runs>/yade/<test>_<size>/`` (samples under ``<runs>/yade/samples/``); a marker
   ``pipeline_sim.json`` is written at the end and the step is skipped while the marker matches
   the settings;
2. coarse graining of every dump frame on the thesis' slab grid ({N, 3, N}, N = 50, xz-plane
   through the sample centre, Gaussian R = 2L, R = 1.5 d at full size) into the VTK series
   ``<results>/<test>[-yade][-small]/vtk/cg.pvd`` (+ ``.vti`` per frame); frames already
   written are skipped;
3. analysis against the engine references, figures (PNG), ``metrics.json`` and ``report.md``
   in ``<results>/<test>[-yade][-small]/`` (always redone: cheap).  When the other engine's
   results of the same test and size exist, the report shows both engines side by side.

Both engines write the same wall log (``post/walls.txt``, same columns) and their frames are
read into the same :class:`cg.Frame`, so everything after step 1 is engine-independent.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import re
import shlex
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cg.driver import FrameAnalysis

from . import inputs, simparams
from .config import DUMPEVERY_FULL, N_VOXELS, TESTS, THICKNESS, WIDTH_D
from .jsonio import code_version, read_text as _read, write_json as _write_json

log = logging.getLogger("pipelines")
ROOT = Path(__file__).resolve().parent.parent
RUN_SH = ROOT / "sims" / "liggghts" / "run.sh"


@dataclass(frozen=True)
class Engine:
    name: str
    label: str                 # for reports
    run_sh: Path
    exe_env: str               # environment variable naming the executable
    exe: str
    sample_file: str           # marker of a finished sample
    subdir: str                # runs/<subdir>: run directories and samples
    suffix: str                # results/<test><suffix>[-small]


ENGINES = {
    "liggghts": Engine("liggghts", "LIGGGHTS-PUBLIC 3.8.0", RUN_SH, "LIGGGHTS", "liggghts",
                       "sample.restart", "", ""),
    "yade": Engine("yade", "YADE 2023.02a", ROOT / "sims" / "yade" / "run.sh", "YADE", "yade",
                   "sample.npz", "yade", "-yade"),
}


def get_engine(name) -> "Engine":
    try:
        return ENGINES[name]
    except KeyError:
        raise PipelineError(f"unknown engine {name!r}; known: {', '.join(ENGINES)}") from None


def result_dir(results: Path, name, size, engine="liggghts") -> Path:
    e = get_engine(engine)
    return Path(results) / (name + e.suffix + ("" if size == "full" else "-small"))


def run_dir(runs: Path, name, size, engine="liggghts") -> Path:
    e = get_engine(engine)
    return Path(runs) / e.subdir / f"{name}_{size}"


def samples_dir(runs: Path, engine="liggghts") -> Path:
    return Path(runs) / get_engine(engine).subdir / "samples"


# contact_stress is written too: the windowed rates (pipelines/windowed.py) take it from the
# series instead of reading every frame's contacts and running the contact loop again
WRITE_FIELDS = ("density", "velocity", "volume_fraction", "displacement", "stress",
                "contact_stress", "kinetic_stress", "pressure", "strain", "strain_rate",
                "power_density")
SIM_MARKER = "pipeline_sim.json"
CG_CONFIG = "cg_config.json"


class PipelineError(RuntimeError):
    pass


# ---------------------------------------------------------------------------------------------
# 1. simulation
# ---------------------------------------------------------------------------------------------
def sim_settings(spec, size, np_, vars_, engine="liggghts"):
    v = vars_ or ""
    if engine == "liggghts" and spec.liggghts_vars:
        v = (spec.liggghts_vars + " " + v).strip()      # the command line's come later and win
    if size == "full" and spec.sim in DUMPEVERY_FULL and "DUMPEVERY" not in v:
        v = (v + f" -var DUMPEVERY {DUMPEVERY_FULL[spec.sim]}").strip()
    if engine == "yade":
        np_ = 1                 # YADE runs one thread (sims/yade/run.sh)
    return {"engine": engine, "sim": spec.sim, "sample": spec.sample, "size": size,
            "np": int(np_), "vars": v}


def _without_inputs(settings):
    return {k: v for k, v in (settings or {}).items() if k != "inputs"}


def simulate(spec, size, np_, rundir: Path, samples: Path, vars_=None, force=False, timeout=None,
             engine="liggghts", same_sample=None, adopt=False):
    """Run the engine's test unless ``rundir`` holds a finished run with the same settings
    (engine, sizes, ranks, variables and the SHA-256 of the engine inputs, pipelines.inputs).

    ``adopt``: a finished run whose settings differ only in its inputs' hashes (a run made
    before they were recorded, or with inputs known to be equivalent) is taken as it is; its
    marker records the adoption and the hashes it held before, and the report says so.

    ``same_sample`` (YADE, random-sample tests): the LIGGGHTS sample directory whose packing
    YADE starts from (converted by sims/yade/sample_liggghts.py), for a like-for-like
    comparison of the two engines."""
    eng = get_engine(engine)
    settings = sim_settings(spec, size, np_, vars_, engine)
    sample_name = spec.sample
    if same_sample is not None:
        if engine != "yade":
            raise PipelineError("--same-sample is for YADE runs (it starts YADE from the LIGGGHTS "
                                "sample)")
        if not (Path(same_sample) / "sample.dump").is_file():
            raise PipelineError(f"--same-sample: {same_sample}/sample.dump is missing: run the "
                                f"LIGGGHTS test first (make {spec.name}-test SIZE={size})")
        sample_name = "liggghts"
        settings["sample"] = "liggghts"
        settings["sample_source"] = str(same_sample)
    marker = rundir / SIM_MARKER
    settings["inputs"] = inputs.test_inputs(spec.sim, size, engine, same_sample is not None)
    sample_dir = samples / f"{sample_name}_{size}"
    sample_file = sample_dir / eng.sample_file
    if same_sample is not None and sample_file.is_file() and \
            sample_file.stat().st_mtime < (Path(same_sample) / "sample.dump").stat().st_mtime:
        log.info("the LIGGGHTS sample %s is newer than its YADE conversion: converting again",
                 same_sample)
        sample_file.unlink()
    # a packing asked for by its seed must be the one the sample folder holds: run.sh makes a
    # missing sample with that seed, but keeps one that is there, whatever it was made with
    want = re.search(r"-var\s+SEED\s+(\d+)", settings.get("vars") or "")
    if want and engine == "liggghts" and sample_file.is_file():
        from .sample import insertion_seed

        have = insertion_seed(sample_dir)
        if have is not None and have != int(want.group(1)):
            raise PipelineError(f"{sample_dir}: its packing was inserted with seed {have}, not the "
                                f"SEED {want.group(1)} the variables ask for: use another --runs "
                                "folder for that packing, or remove this sample")
    if marker.is_file() and not force:
        try:
            done = json.loads(marker.read_text())
        except ValueError:
            done = {}
        unchanged = done.get("sample_stamp") == _stamp(sample_file)
        complete = unchanged and (rundir / "post" / "walls.txt").is_file()
        if done.get("settings") == settings and complete:
            log.info("simulation: %s is complete (%s), skipping", rundir, marker.name)
            return {**done, "reused": True}
        before = (done.get("settings") or {}).get("inputs") or {}
        only_inputs = complete and _without_inputs(done.get("settings")) == _without_inputs(settings)
        if only_inputs and adopt:
            log.warning("simulation: %s adopted (--adopt-sim): its engine inputs were %s; "
                        "recorded as today's", rundir,
                        "not recorded" if not before else "others")
            done = {**done, "settings": settings,
                    "adopted": {"at": time.strftime("%Y-%m-%dT%H:%M:%S"),
                                "inputs_before": before or None,
                                "code": code_version()}}
            _write_json(marker, done)
            return {**done, "reused": True}
        if only_inputs:
            changed = sorted(k for k in settings["inputs"] if before.get(k) != settings["inputs"][k])
            log.info("simulation: %s was made from other engine inputs (%s), rerunning (a run "
                     "known to be the same: --adopt-sim)", rundir,
                     ", ".join(changed) if before else "not recorded")
        else:
            log.info("simulation: %s has a different or broken run%s, rerunning", rundir,
                     "" if unchanged else " (the sample changed)")
    if shutil.which(os.environ.get(eng.exe_env, eng.exe)) is None:
        raise PipelineError(f"{eng.label} ('{eng.exe}') is not on PATH: run 'make deb' (Debian "
                            f"package {eng.exe}) or set {eng.exe_env}=/path/to/{eng.exe}")
    if not eng.run_sh.is_file():
        raise PipelineError(f"{eng.run_sh} is missing")
    rundir.mkdir(parents=True, exist_ok=True)
    marker.unlink(missing_ok=True)
    cmd = ["bash", str(eng.run_sh), spec.sim, f"SIZE={size}", f"SAMPLE={sample_name}",
           f"OUT={rundir}", f"NP={settings['np']}"]
    if same_sample is not None:
        cmd.append(f"SRC={same_sample}")
    if timeout:
        cmd.append(f"TIMEOUT={int(timeout)}")
    if settings["vars"]:
        cmd.append(f"VARS={settings['vars']}")
    env = dict(os.environ, SAMPLES=str(samples))
    sample_created = not sample_file.is_file()
    if sample_created:
        log.info("sample %s is missing: run.sh creates it first", sample_dir)
    load0 = os.getloadavg()[0]
    log.info("simulation: %s", " ".join(shlex.quote(c) for c in cmd))
    t0 = time.time()
    logf = rundir / "pipeline_sim.log"
    with open(logf, "w") as fh:
        # errors="replace": an engine's error text can hold bytes that are not UTF-8 (LIGGGHTS
        # cuts its messages mid-character), and the run's own error must still reach the user
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             errors="replace", env=env, cwd=str(ROOT))
        stop = threading.Event()
        beat = threading.Thread(target=_heartbeat, args=(stop, [sample_dir / "screen.txt",
                                                                rundir / "screen.txt"], t0), daemon=True)
        beat.start()
        try:
            for line in p.stdout:
                fh.write(line)
                fh.flush()
                log.info("  run.sh: %s", line.rstrip())
            rc = p.wait()
        finally:
            stop.set()
    wall = time.time() - t0
    if rc != 0:
        raise PipelineError(f"simulation failed (rc {rc}), see {logf} and {rundir}/screen.txt")
    if not (rundir / "post" / "walls.txt").is_file():
        raise PipelineError(f"simulation finished but {rundir}/post/walls.txt is missing")
    done = {"settings": settings, "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "wall_clock_s": round(wall, 1), "runtime_txt": _read(rundir / "runtime.txt"),
            "command": cmd, "sample": str(sample_dir),
            "sample_stamp": _stamp(sample_file), "code": code_version(),
            "sample_created": sample_created, "cpus": os.cpu_count(),
            "load_average": [load0, os.getloadavg()[0]]}
    _write_json(marker, done)
    log.info("simulation: done in %.1f s (%s)", wall, done["runtime_txt"])
    return done


_YADE_LINE = re.compile(r"\bstep (\d+) t ([0-9.eE+-]+)")


def _heartbeat(stop, screens, t0, every=60.0):
    """Log the latest LIGGGHTS thermo line (step, time) of the newest screen.txt every minute."""
    while not stop.wait(every):
        live = [p for p in screens if p.is_file() and p.stat().st_mtime >= t0]
        if not live:
            continue
        path = max(live, key=lambda p: p.stat().st_mtime)
        try:
            with open(path, "rb") as fh:
                fh.seek(0, 2)
                fh.seek(max(0, fh.tell() - 4000))
                tail = fh.read().decode("ascii", "replace").splitlines()
        except OSError:
            continue
        rows = [r.split() for r in tail if r.split() and r.split()[0].isdigit() and len(r.split()) > 3]
        # YADE scripts report "<test> step N t T ..." lines (sims/yade/common.py)
        rows += [m.groups() for m in (_YADE_LINE.search(r) for r in tail) if m]
        if rows:
            log.info("simulation running (%s): step %s, t = %s s, %.0f s elapsed", path.parent.name,
                     rows[-1][0], rows[-1][1], time.time() - t0)


def _stamp(p):
    """(size, mtime) of a file, None if missing: tells whether a sample was remade."""
    try:
        st = Path(p).stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns]


# ---------------------------------------------------------------------------------------------
# 2. coarse graining
# ---------------------------------------------------------------------------------------------
def _globs(rundir, engine="liggghts"):
    """(particles, contacts, wall contacts, wall log) of a run directory: the files the
    engine's scripts in sims/ write (YADE archives hold the contacts themselves)."""
    post = rundir / "post"
    if engine == "yade":
        return str(post / "frame_*.npz"), None, None, str(post / "walls.txt")
    return (str(post / "part.*.dump"), str(post / "contacts.*.dump"),
            str(post / "wallcontacts.*.dump"), str(post / "walls.txt"))


def list_run_steps(rundir: Path, engine="liggghts"):
    """Dump steps of a run, in order."""
    from cg import io

    return io.registry.get(engine).list_steps(_globs(rundir, engine)[0])


def run_params(rundir: Path) -> dict:
    """The run's own parameters (post/sim_params.txt: dt, gravity, materials)."""
    try:
        return simparams.read(rundir)
    except simparams.SimParamsError as e:
        raise PipelineError(str(e)) from None


def iter_run_frames(rundir: Path, steps, engine="liggghts", wall_log=None, contacts=True, dt=None):
    """Frames of a run (lazily) as :class:`cg.Frame`, whichever engine wrote them; ``dt``
    defaults to the run's own time step."""
    from cg import io

    dt = run_params(rundir)["dt"] if dt is None else dt
    parts, cont, walls, _ = _globs(rundir, engine)
    return io.registry.get(engine).frames(parts, cont if contacts else None,
                                          walls if contacts else None, dt=dt, steps=steps,
                                          wall_log=wall_log)


def cg_setup(rundir: Path, size, width_d=None, engine="liggghts"):
    """Reference frame, kernel and slab grid of a run (thesis Fig. 19: {N, 3, N}, xz-plane
    through the centre of the wall box at t = 0, R = 2L)."""
    from cg import io
    from cg.grid import Grid
    from cg.kernel import Gaussian

    from . import references as ref

    wlog = _globs(rundir)[3]
    try:
        steps = list_run_steps(rundir, engine)
    except io.DumpError:
        steps = []
    if not steps:
        raise PipelineError(f"{rundir}/post: no particle dumps")
    wall_log = io.read_wall_log(wlog)
    params = run_params(rundir)
    first = next(iter_run_frames(rundir, [steps[0]], engine, wall_log, dt=params["dt"]))
    d = first.mean_diameter()
    wd = WIDTH_D[size] if width_d is None else float(width_d)
    R = wd * d
    center = ref.box_center(wall_log)[0]
    grid = Grid.slab(center, R / 2, n=N_VOXELS, thickness=THICKNESS, plane="xz")
    return {"steps": steps, "wall_log": wall_log, "first": first, "d": d, "width_d": wd,
            "kernel": Gaussian(R), "grid": grid, "engine": engine, "params": params,
            "dt": params["dt"]}


def series_spec(rundir: Path, vtkdir: Path, setup):
    """The run's frames as a :class:`cg.series.SeriesSpec` (paths and parameters only), for
    coarse graining on Dask workers."""
    from cg.series import SeriesSpec

    engine = setup.get("engine", "liggghts")
    parts, cont, walls, wlog = _globs(rundir, engine)
    return SeriesSpec(particles=parts, contacts=cont, walls=walls, wall_log=wlog, dt=setup["dt"],
                      reference_step=int(setup["first"].step), kernel=setup["kernel"].as_dict(),
                      grid=setup["grid"].as_dict(), fields=list(WRITE_FIELDS), out=str(vtkdir),
                      basename="cg", engine=engine, formats=["vti"])


class _RunFrames(FrameAnalysis):
    """The run's frames, read one after the other, coarse-grained and written (the serial
    path; the Dask one is cg.series' driver)."""

    desc = "coarse graining"

    def __init__(self, frames, index, writer, grid, kernel, first, quiet):
        super().__init__(quiet=quiet)
        self.frames, self.index, self.writer = frames, index, writer
        self.grid, self.kernel, self.first = grid, kernel, first
        self.total = len(index)

    def _items(self):
        return ((self.index[fr.step], fr) for fr in self.frames)

    def _single_frame(self, k, frame):
        from cg.fields import coarse_grain

        f = coarse_grain(frame, self.grid, self.kernel, reference=self.first,
                         fields=list(WRITE_FIELDS))
        self.writer.write(k, frame.time, self.grid, f, f.meta)


def coarse_grain_series(rundir: Path, vtkdir: Path, setup, sim_id, force=False, quiet=False,
                        workers=1, scheduler=None):
    """Coarse-grain every dump frame into ``vtkdir`` (skips frames already written); with
    ``workers`` > 1 or a ``scheduler`` address the frames run on Dask (cg.series)."""
    from cg.vtk import SeriesWriter, atomic_path

    grid, kernel, first = setup["grid"], setup["kernel"], setup["first"]
    config = {"sim": sim_id, "engine": setup.get("engine", "liggghts"), "kernel": kernel.as_dict(), "width_d": setup["width_d"],
              "mean_diameter": setup["d"], "grid": grid.as_dict(), "reference_step": first.step,
              "fields": list(WRITE_FIELDS), "steps": [int(s) for s in setup["steps"]]}
    cfg_path = vtkdir / CG_CONFIG
    if vtkdir.exists():
        try:
            old = json.loads(cfg_path.read_text())
        except (OSError, ValueError):
            old = None
        if force or old != config:
            n_old = len(list(vtkdir.glob("cg_*")))
            if n_old:
                log.info("coarse graining: settings or simulation changed, removing %d old files in %s",
                         n_old, vtkdir)
            for p in vtkdir.glob("cg_*"):
                p.unlink()
            for p in vtkdir.glob("cg.*"):
                p.unlink()
    vtkdir.mkdir(parents=True, exist_ok=True)
    with atomic_path(cfg_path) as tmp:
        Path(tmp).write_text(json.dumps(config, indent=2))
    steps = setup["steps"]
    writer = SeriesWriter(vtkdir, "cg", formats=("vti",), pvd_each_frame=False)
    todo = [(k, s) for k, s in enumerate(steps) if not writer.done(k)]
    log.info("coarse graining: %d frames, Gaussian R = %.4g m (%.2f d, d = %.4g m), L = %.4g m, "
             "grid %s, %d already written -> %s", len(steps), kernel.width, setup["width_d"],
             setup["d"], grid.spacing[0], "x".join(map(str, grid.shape)), len(steps) - len(todo),
             vtkdir)
    t0 = time.perf_counter()
    if todo and (int(workers) > 1 or scheduler):
        from cg.series import run_series

        log.info("coarse graining on Dask: %s", scheduler or f"{int(workers)} local workers")
        run_series(series_spec(rundir, vtkdir, setup), steps, workers=int(workers),
                   scheduler=scheduler, resume=True, progress=not quiet)
    elif todo:
        index = {s: k for k, s in todo}
        frames = iter_run_frames(rundir, list(index), setup.get("engine", "liggghts"),
                                 setup["wall_log"], dt=setup["dt"])
        with writer:
            _RunFrames(frames, index, writer, grid, kernel, first, quiet).run()
    else:
        writer.close()
    dt = time.perf_counter() - t0
    log.info("coarse graining: %d frames in %.1f s; series %s", len(todo), dt, writer.pvd_path)
    return writer, dt


# ---------------------------------------------------------------------------------------------
# 3. analysis
# ---------------------------------------------------------------------------------------------
def _particles(frame):
    return {"positions": frame.positions.copy(), "radii": frame.radii.copy(), "ids": frame.ids.copy()}


def analyse_run(spec, size, rundir, resdir, setup, writer, timings, sim_info, quiet=False,
                figures=True, other=None):
    from cg import io

    from . import analysis, plots, report
    from . import references as ref

    wl = setup["wall_log"]
    first = setup["first"]
    d = setup["d"]
    params = setup["params"]
    if spec.kind == "gravity" and not params["gravity"] > 0:
        raise PipelineError(f"{simparams.path(rundir)}: gravity test run with gravity "
                            f"{params['gravity']:g}")
    ctx = analysis.Context(spec=spec, size=size, wall_log=wl, total_mass=float(first.masses.sum()),
                           mean_diameter=d, mean_radius=d / 2, width=setup["kernel"].width,
                           grid=setup["grid"], gravity=params["gravity"], dt=params["dt"])
    shear_txt = rundir / "post" / "shear.txt"
    if spec.kind == "shear":
        if not shear_txt.is_file():
            raise PipelineError(f"{shear_txt} is missing (rotation angle log of in.shear)")
        ctx.shear_log = io.read_wall_log(shear_txt)
    ctx.first_particles = _particles(first)
    if spec.kind == "gravity":
        ctx.kernel, ctx.reference = setup["kernel"], first
        ctx.read_frames_contacts = lambda steps: iter_run_frames(
            rundir, steps, setup.get("engine", "liggghts"), wl, dt=params["dt"])
        ctx.read_frames = lambda steps: iter_run_frames(
            rundir, steps, setup.get("engine", "liggghts"), wl, contacts=False, dt=params["dt"])
    if spec.kind in ("iso", "triax", "shear"):
        engine_ = setup.get("engine", "liggghts")
        ctx.read_frames = lambda steps: iter_run_frames(rundir, steps, engine_, wl, contacts=False,
                                                        dt=params["dt"])
        ctx.kernel, ctx.reference = setup["kernel"], first
        if spec.kind == "iso":
            ctx.read_frames_contacts = lambda steps: iter_run_frames(rundir, steps, engine_, wl,
                                                                     dt=params["dt"])
    engine = setup.get("engine", "liggghts")
    last = next(iter_run_frames(rundir, [setup["steps"][-1]], engine, contacts=False,
                                dt=params["dt"]))
    ctx.last_particles = _particles(last)

    ke = thermo_kinetic_energy(rundir / "screen.txt")
    times = np.array([t for _, t in writer.frames()])
    sel = _select_times(spec, ctx, times)
    t0 = time.perf_counter()
    series = analysis.load_series(writer, ctx, sel["all"])
    metrics, info, plot = analysis.analyse(ctx, series)
    timings["analysis_s"] = round(time.perf_counter() - t0, 2)
    t0 = time.perf_counter()
    figs = plots.make_figures(spec, ctx, series, plot, info, sel, resdir / "figures") if figures else {}
    timings["plots_s"] = round(time.perf_counter() - t0, 2)
    run_info = {
        "test": spec.name, "title": spec.title, "size": size, "engine": engine,
        "engine_label": get_engine(engine).label,
        "rundir": str(rundir), "resultsdir": str(resdir), "vtk_series": str(writer.pvd_path),
        "n_frames": int(len(times)), "n_particles": int(first.n_particles),
        "total_mass_kg": ctx.total_mass, "mean_diameter_m": d, "mean_radius_m": d / 2,
        "kernel_width_m": ctx.width, "kernel_width_d": setup["width_d"],
        "voxel_m": setup["grid"].spacing[0], "grid_shape": list(setup["grid"].shape),
        "box_initial_m": ref.box_lengths(wl)[0].tolist(), "box_final_m": ref.box_lengths(wl)[-1].tolist(),
        "t_end_s": float(np.asarray(wl["time"])[-1]), "simulation": sim_info, "timings": timings,
        "sim_params": params, "code": code_version(),
        "analysed": time.strftime("%Y-%m-%dT%H:%M:%S"),
        **info,
    }
    if ke is not None:
        w = info.get("window") or [None, None]
        m = np.ones(ke[0].shape, bool)
        if w[0] is not None:
            m = (ke[0] > w[0]) & (ke[0] <= w[1] + 1e-9)
        if m.any():
            kmax = float(ke[1][m].max())
            run_info["kinetic_energy"] = {
                "max_J": kmax, "mean_J": float(ke[1][m].mean()),
                "v_rms_max_m_s": float(np.sqrt(2 * kmax / ctx.total_mass)),
                "v_rms_mean_m_s": float(np.sqrt(2 * ke[1][m].mean() / ctx.total_mass)),
                "window": w, "source": "LIGGGHTS thermo KinEng (screen.txt)"}
    # how quasi-static the run is: from the dumped particles and the logs, either engine
    from . import quasistatic

    ke_t, ke_v, zc = quasistatic.kinetic_energy(
        iter_run_frames(rundir, [int(v) for v in series.step], engine, contacts=False, dt=params["dt"]))
    r0 = first.radii
    rho_s = float(first.masses.sum() / np.sum(4.0 / 3.0 * np.pi * r0 ** 3))
    metrics["quasi_static"] = quasistatic.measures(
        spec.kind, wl, ke_t, ke_v, d, rho_s, info.get("window"), shear_log=ctx.shear_log,
        total_mass=ctx.total_mass, gravity=params["gravity"], zc=zc)
    from . import sample as sample_stats

    try:
        metrics["sample"] = sample_stats.statistics(r0, ref.box_lengths(wl)[0], sim_info.get("sample"))
        metrics["sample"]["fingerprint"] = {**sample_stats.fingerprint(first.positions, r0),
                                            "step": int(first.step)}
    except ValueError as e:
        raise PipelineError(str(e)) from None
    return report.write_outputs(spec, resdir, metrics, run_info, figs, other=other)


def thermo_kinetic_energy(screen):
    """(time, KinEng) arrays from the LIGGGHTS thermo output in screen.txt, or None."""
    try:
        lines = Path(screen).read_text(errors="replace").splitlines()
    except OSError:
        return None
    t, ke, cols = [], [], None
    for line in lines:
        parts = line.split()
        if parts[:2] == ["Step", "Time"]:
            cols = parts
            continue
        if cols and parts and parts[0].isdigit() and len(parts) == len(cols):
            try:
                t.append(float(parts[cols.index("Time")]))
                ke.append(float(parts[cols.index("KinEng")]))
            except (ValueError, IndexError):
                continue
        elif cols and parts and not parts[0].isdigit():
            cols = None if parts[0] not in ("Step",) else cols
    if not t:
        return None
    return np.array(t), np.array(ke)


def _select_times(spec, ctx, times):
    """Frames whose xz slices are kept: maps (thesis Figs. 24, 28, 29, 33, 38, 43, 47, ...) and
    profiles."""
    from . import analysis
    from . import references as ref

    t1 = times[1] if len(times) > 1 else times[0]
    t_end = times[-1]
    if spec.kind in ("iso", "triax"):
        ph = ref.motion_phases(ctx.wall_log, spec.moving_walls)
        t_end = ph["t_stop"]
        t_v = times[(times > ph["t_full"]) & (times < ph["t_first_stop"] - 1e-9)]
        t_v = t_v[-1] if t_v.size else t_end
        t_start = ph["t_start"]
    elif spec.kind == "shear":
        ph = analysis.shear_phases(ctx.shear_log)
        t_end, t_v, t_start = ph["t_stop"], ph["t_stop"], ph["t_start"]
    else:
        t_v, t_start = t_end, times[0]
    t_end = float(times[analysis.first_at_or_after(times, t_end)])
    regular = list(np.linspace(t_start, t_end, 9)) if spec.kind != "gravity" else \
        list(np.linspace(times[0], times[-1], 9))
    out = {"t1": t1, "t_end": t_end, "t_v": t_v, "regular": regular}
    out["all"] = [t1, t_end, t_v, *regular]
    return out


# ---------------------------------------------------------------------------------------------
def run(name, size="full", engine="liggghts", np_=2, runs="runs", results="results", vars_=None,
        width_d=None, force_sim=False, force_cg=False, quiet=False, timeout=None, figures=True,
        workers=1, scheduler=None, same_sample=False, readme=None, adopt_sim=False):
    """One thesis test end to end.  With ``readme`` (the main job, ``make iso-test``), a run
    that made its sample and simulation afresh rewrites the README's ``<test>-time`` block
    with its measured times (:func:`time_block`)."""
    get_engine(engine)
    if name not in TESTS:
        raise PipelineError(f"unknown test {name!r}; known: {', '.join(TESTS)}")
    if size not in ("small", "full"):
        raise PipelineError("--size must be small or full")
    spec = TESTS[name]
    runs, results = Path(runs).resolve(), Path(results).resolve()
    rundir = run_dir(runs, name, size, engine)
    src = None
    if same_sample and TESTS[name].sample != "random":
        log.info("--same-sample: the %s sample is a lattice, identical in both engines already",
                 TESTS[name].sample)
    elif same_sample:
        src = samples_dir(runs, "liggghts") / f"{TESTS[name].sample}_{size}"
        rundir = rundir.with_name(rundir.name + "_liggghts-sample")
    resdir = result_dir(results, name, size, engine)
    samples = samples_dir(runs, engine)
    if engine == "liggghts" and size == "small" and int(np_) > 1:
        log.info("size small: running LIGGGHTS on 1 rank (a few hundred particles: MPI only adds "
                 "overhead)")
        np_ = 1
    if readme is not None:
        from .readme import ReadmeError, check

        try:
            check(readme, f"{name}-time")
        except ReadmeError as e:
            raise PipelineError(str(e)) from None
    t_all = time.perf_counter()
    timings = {}
    t0 = time.perf_counter()
    sim_info = simulate(spec, size, np_, rundir, samples, vars_, force_sim, timeout, engine, src,
                        adopt=adopt_sim)
    timings["simulation_s"] = round(time.perf_counter() - t0, 1)
    timings["simulation_wall_clock_s"] = sim_info.get("wall_clock_s")
    setup = cg_setup(rundir, size, width_d, engine)
    writer, dt_cg = coarse_grain_series(rundir, resdir / "vtk", setup, sim_info.get("finished"),
                                        force_cg, quiet, workers, scheduler)
    timings["coarse_graining_s"] = round(dt_cg, 1)
    others = {e: result_dir(results, name, size, e) for e in ENGINES if e != engine}
    other = {e: _load_metrics(d) for e, d in others.items()}
    other = {e: v for e, v in other.items() if v is not None}
    out = analyse_run(spec, size, rundir, resdir, setup, writer, timings, sim_info, quiet, figures,
                      other)
    timings["total_s"] = round(time.perf_counter() - t_all, 1)
    # rewrite with the final timings
    out = analyse_total(resdir, timings)
    log.info("done: %s (%.1f s); report %s", spec.title, timings["total_s"], resdir / "report.md")
    if readme is not None:
        if sim_info.get("sample_created") and not sim_info.get("reused"):
            from .readme import ReadmeError, replace_block

            try:
                replace_block(readme, f"{name}-time", time_block(out))
            except ReadmeError as e:
                raise PipelineError(f"{e} (results are written)") from None
            log.info("%s: block %s-time rewritten", readme, name)
        else:
            log.info("%s: block %s-time left as it is (this run reused its sample or simulation; "
                     "remove %s and its sample for a fresh timing)", readme, name, rundir)
    return out


def time_block(data):
    """The README's sentence of run times for a run that made its sample (``metrics.json``)."""
    from .jsonio import commit_label, runtime_seconds

    r, m = data["run"], data["metrics"]
    tm, sim, smp = r["timings"], r["simulation"], m.get("sample") or {}
    la = [v for v in (sim.get("load_average") or []) if v is not None]
    ncpu = sim.get("cpus")
    load = (f"load average {max(la):.1f} on {ncpu} cores at the simulation's start or end"
            + (": a shared machine, the times are upper bounds" if max(la) > ncpu + 0.5 else "")
            if la and ncpu else "the machine's load was not recorded")
    made = smp.get("creation_wall_clock_s")
    test_s = runtime_seconds(sim.get("runtime_txt"))
    parts = []
    if made is not None:
        parts.append(f"sample creation {made:.0f} s"
                     + (f" ({smp['steps']} steps"
                        + (f" of {smp['time_step_s']:g} s" if smp.get("time_step_s") else "")
                        + f"; {smp['n_particles']} spheres, packing fraction "
                        f"{smp['packing_fraction']:.4f}, wall pressures {min(smp['wall_pressures_Pa']):.0f}–"
                        f"{max(smp['wall_pressures_Pa']):.0f} Pa when accepted)"
                        if smp.get("steps") and smp.get("wall_pressures_Pa") else ""))
    if test_s is not None:
        parts.append(f"test {test_s:.0f} s")
    parts += [f"coarse graining of {r['n_frames']} frames {tm['coarse_graining_s']:.0f} s",
              f"analysis {tm['analysis_s']:.0f} s", f"figures {tm['plots_s']:.0f} s"]
    return (f"`make {r['test']}-test` took **{tm['total_s'] / 60:.1f} min** here "
            f"({r['engine_label']}, {sim['settings']['np']} ranks; {load}): " + ", ".join(parts)
            + f" (code {commit_label(r['code'])}, run {r['analysed'][:10]}; written by the run).\n")



def _load_metrics(resdir):
    """metrics.json of another engine's run of the same test, or None."""
    try:
        return json.loads((Path(resdir) / "metrics.json").read_text())
    except (OSError, ValueError):
        return None


def analyse_total(resdir, timings):
    p = resdir / "metrics.json"
    data = json.loads(p.read_text())
    data["run"]["timings"] = timings
    _write_json(p, data)
    return data


def make_parser():
    ap = argparse.ArgumentParser(prog="python -m pipelines.run", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("test", choices=list(TESTS))
    ap.add_argument("--size", default="full", choices=["small", "full"])
    ap.add_argument("--engine", default="liggghts", choices=list(ENGINES),
                    help="DEM engine: liggghts (sims/liggghts) or yade (sims/yade, serial)")
    ap.add_argument("--np", type=int, default=2, help="MPI ranks for the simulation (full size)")
    ap.add_argument("--runs", default="runs", help="simulation folder (runs/<test>_<size>)")
    ap.add_argument("--results", default="results", help="results folder")
    ap.add_argument("--vars", default=None,
                    help='extra LIGGGHTS variables for run.sh, e.g. "-var DUMPEVERY 160"')
    ap.add_argument("--width-d", type=float, default=None,
                    help=f"kernel width R in mean diameters (default {WIDTH_D})")
    ap.add_argument("--timeout", type=int, default=None, help="simulation time limit (s)")
    ap.add_argument("--workers", type=int, default=1,
                    help="coarse-grain frames on N local Dask workers (loopback LocalCluster)")
    ap.add_argument("--scheduler", default=None,
                    help="coarse-grain frames on an existing Dask cluster (scheduler address)")
    ap.add_argument("--same-sample", action="store_true",
                    help="YADE: start from the LIGGGHTS sample's packing (converted), not a YADE sample")
    ap.add_argument("--force-sim", action="store_true", help="rerun the simulation")
    ap.add_argument("--adopt-sim", action="store_true",
                    help="take a finished simulation whose settings differ only in the engine "
                         "inputs' hashes (made before they were recorded); the report says so")
    ap.add_argument("--force-cg", action="store_true", help="redo every CG frame")
    ap.add_argument("--no-figures", action="store_true", help="metrics and report only")
    ap.add_argument("-q", "--quiet", action="store_true", help="warnings only, no progress bars")
    ap.add_argument("--readme", default=None,
                    help="rewrite this README's '<test>-time' block when the run made its sample "
                         "and simulation afresh (make iso-test at full size)")
    return ap


def main(argv=None):
    a = make_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING if a.quiet else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        run(a.test, a.size, a.engine, a.np, a.runs, a.results, a.vars, a.width_d, a.force_sim,
            a.force_cg, a.quiet, a.timeout, not a.no_figures, a.workers, a.scheduler,
            a.same_sample, a.readme, a.adopt_sim)
    except PipelineError as e:
        print(f"pipelines.run: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
