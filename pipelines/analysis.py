"""From the written CG series + the engine logs to time series, profiles and metrics.

``load_series`` reads every frame's ``.vti`` back (so a resumed run analyses the whole series)
and keeps, per frame, the central-region averages (thesis: the "black square" of Fig. 24, here
the middle ``REGION_FRAC`` of the box in x and z, in the middle y-layer of the {N, 3, N} slab)
plus the full xz-plane slices of a few selected frames for the maps and profiles.
``analyse`` then computes the references (:mod:`pipelines.references`) at the frame times and
the error statistics (:mod:`pipelines.metrics`) for one test.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from cg.vtk import read_vti

from . import metrics as M
from . import references as ref
from .config import MARGIN_R, PROFILE_THRESHOLD, REGION_FRAC

log = logging.getLogger("pipelines")

SLICE_FIELDS = ("density", "displacement", "velocity", "stress", "pressure", "strain",
                "strain_rate", "power_density")


@dataclass
class Context:
    """What the analysis needs besides the CG series."""
    spec: object
    size: str
    wall_log: dict
    total_mass: float
    mean_diameter: float
    mean_radius: float          # mass-weighted mean radius r̄ = d/2
    width: float                # kernel width R
    grid: object
    gravity: float = 0.0
    dt: float = None            # the run's time step (post/sim_params.txt)
    shear_log: dict | None = None
    first_particles: dict | None = None    # positions, radii, ids of the reference frame
    last_particles: dict | None = None     # same, last frame
    # for the near-wall and Lagrangian extras (pipelines.nearwall); None: not computed
    read_frames: object = None             # callable(steps) -> frames with their walls
    read_frames_contacts: object = None    # the same with contacts (for stresses)
    kernel: object = None
    reference: object = None               # the reference frame (X(0))


@dataclass
class Series:
    index: np.ndarray
    time: np.ndarray
    step: np.ndarray
    avg: dict                      # name -> (n, ...) central-region averages
    slices: dict = field(default_factory=dict)   # frame position -> {field: (nx, nz, ...)}
    x: np.ndarray = None
    z: np.ndarray = None
    # step -> the central layer (nx, nz, 3, 3) of the series' contact stress, where written
    contact_stress: dict = field(default_factory=dict)


def _slice(fields, name, j):
    a = fields[name]
    return np.asarray(a[:, j, :], float)


def load_series(writer, ctx: Context, select_times=()):
    """Central averages of every frame on disk, and slices at the frames nearest ``select_times``.

    Returns :class:`Series`.  ``writer`` is the :class:`cg.vtk.SeriesWriter` of the run."""
    frames = writer.frames()
    if not frames:
        raise RuntimeError(f"no CG frames in {writer.outdir}")
    idx = np.array([i for i, _ in frames])
    times = np.array([t for _, t in frames])
    keep = set()
    for ts in select_times:
        if ts is None:
            continue
        keep.add(int(np.argmin(np.abs(times - ts))))
    grid = ctx.grid
    j = grid.shape[1] // 2
    x, z = grid.axis(0), grid.axis(2)
    wl = ctx.wall_log
    avg = {k: [] for k in ("rho", "P", "sigma", "eps", "eps_rate", "S", "u", "v", "_Pz")}
    steps, slices, sc = [], {}, {}
    for pos, (k, t) in enumerate(frames):
        g, f, meta = read_vti(writer.path(k, "vti"))
        if "step" not in meta and not ctx.dt:
            raise RuntimeError(f"{writer.path(k, 'vti')}: no step in the frame's metadata")
        steps.append(int(meta["step"]) if "step" in meta else int(round(t / ctx.dt)))
        row = ref.rows_at_steps(wl, [steps[-1]])[0]
        c = ref.box_center(wl)[row]
        L = ref.box_lengths(wl)[row]
        mask = M.central_mask(x, z, c[[0, 2]], L[[0, 2]], REGION_FRAC)
        avg["rho"].append(M.region_mean(_slice(f, "density", j), mask))
        avg["P"].append(M.region_mean(_slice(f, "pressure", j), mask))
        avg["sigma"].append(M.region_mean(_slice(f, "stress", j), mask))
        avg["eps"].append(M.region_mean(_slice(f, "strain", j), mask))
        avg["eps_rate"].append(M.region_mean(_slice(f, "strain_rate", j), mask))
        avg["S"].append(M.region_mean(_slice(f, "power_density", j), mask))
        avg["u"].append(M.region_mean(_slice(f, "displacement", j), mask))
        avg["v"].append(M.region_mean(_slice(f, "velocity", j), mask))
        # P(z) over the central x band, every frame (gravity: P_t at the probe height)
        avg["_Pz"].append(band_profile(_slice(f, "pressure", j), 2, c, L, x=x, z=z))
        if pos in keep:
            slices[pos] = {n: _slice(f, n, j) for n in SLICE_FIELDS if n in f}
        if "contact_stress" in f:
            sc[steps[-1]] = _slice(f, "contact_stress", j)
    return Series(idx, times, np.array(steps), {k: np.array(v) for k, v in avg.items()},
                  slices, x, z, sc)


def nearest(series: Series, t):
    return int(np.argmin(np.abs(series.time - t)))


def first_at_or_after(times, t):
    """Index of the first frame at or after time t (the last frame if none)."""
    times = np.asarray(times, float)
    k = np.nonzero(times >= t - 1e-9)[0]
    return int(k[0]) if k.size else len(times) - 1


# ---------------------------------------------------------------------------------------------
def frame_refs(ctx: Context, steps):
    """Engine references at the given dump steps (dict of arrays)."""
    wl = ctx.wall_log
    rows = ref.rows_at_steps(wl, steps)
    L = ref.box_lengths(wl)
    V0 = ref.box_volume(wl)[0]
    out = {
        "rho": ref.density(wl, ctx.total_mass)[rows],
        "P": ref.pressure(wl)[rows],
        "P_mean_stress": ref.mean_stress(wl)[rows],
        "p_axis": ref.axis_pressures(wl)[rows],
        "tr_eps": ref.volume_strain(wl, V0=V0)[rows],
        "tr_eps_eulerian": ref.volume_strain(wl, L0=L[0], definition="eulerian")[rows],
        "eps_ii": ref.normal_strains(wl, L[0], "thesis")[rows],
        "eps_ii_eulerian": ref.normal_strains(wl, L[0], "eulerian")[rows],
        "tr_eps_rate": ref.volume_strain_rate(wl)[rows],
        "eps_rate_ii": ref.normal_strain_rates(wl)[rows],
        "S": ref.power_density(wl)[rows],
        "L": L[rows], "c": ref.box_center(wl)[rows],
        "L_dot": ref.box_rates(wl)[rows], "v_c": ref.center_velocity(wl)[rows],
    }
    return out


def _trace(a):
    return np.trace(a, axis1=-2, axis2=-1)


def _offdiag_ratio(tensors, m):
    """mean over the window of max |T_ij| (i ≠ j) / mean |T_ii|."""
    T = tensors[m]
    if T.size == 0:
        return None
    off = np.max(np.abs(T[:, [0, 0, 1], [1, 2, 2]]), axis=-1)
    dia = np.mean(np.abs(T[:, [0, 1, 2], [0, 1, 2]]), axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = off / dia
    r = r[np.isfinite(r)]
    return float(r.mean()) if r.size else None


def _nanmean_quiet(a, axis):
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(a, axis=axis)


def band_profile(sl, along, center, lengths, frac=REGION_FRAC, x=None, z=None):
    """Profile of a slice along x (``along=0``) or z (``along=2``), averaged over the central
    band of the other axis (width = the black square's)."""
    if along == 0:
        band = np.abs(z - center[2]) <= 0.5 * frac * lengths[2]
        return _nanmean_quiet(sl[:, band], axis=1)
    band = np.abs(x - center[0]) <= 0.5 * frac * lengths[0]
    return _nanmean_quiet(sl[band, :], axis=0)


# ---------------------------------------------------------------------------------------------
def analyse(ctx: Context, series: Series):
    """Metrics, run info and plot data of one test: ``(metrics, info, plot)``."""
    kind = ctx.spec.kind
    fn = {"iso": _iso, "gravity": _gravity, "triax": _triax, "shear": _shear}[kind]
    return fn(ctx, series)


def _common(ctx, s):
    R = frame_refs(ctx, s.step)
    a = s.avg
    cg = {
        "rho": a["rho"], "P": a["P"],
        "sigma_ii": -np.stack([a["sigma"][:, i, i] for i in range(3)], -1),
        "tr_eps": _trace(a["eps"]), "eps_ii": np.stack([a["eps"][:, i, i] for i in range(3)], -1),
        "eps_xz": a["eps"][:, 0, 2], "tr_eps_rate": _trace(a["eps_rate"]), "S": a["S"],
    }
    return R, cg


def _log_series(ctx):
    wl = ctx.wall_log
    L = ref.box_lengths(wl)
    return {
        "t": np.asarray(wl["time"], float),
        "rho": ref.density(wl, ctx.total_mass), "P": ref.pressure(wl),
        "tr_eps": ref.volume_strain(wl), "tr_eps_eulerian": ref.volume_strain(wl, definition="eulerian"),
        "tr_eps_rate": ref.volume_strain_rate(wl), "S": ref.power_density(wl),
        "eps_ii": ref.normal_strains(wl, L[0], "thesis"),
        "eps_ii_eulerian": ref.normal_strains(wl, L[0], "eulerian"),
        "p_axis": ref.axis_pressures(wl),
    }


def _windows(ctx):
    ph = ref.motion_phases(ctx.wall_log, ctx.spec.moving_walls)
    return ph


#: a lattice that held: its six wall pressures at the end within this fraction of their mean
LATTICE_SPREAD = 0.03


def lattice_check(wl, t_from):
    """Whether the cubic lattice held (issue 11): the spread (max − min)/mean of the six wall
    pressures at the end of the run, and the largest spread after ``t_from`` (once the walls
    press on it); a lattice that buckles unloads its walls unevenly."""
    p = ref.wall_pressures(wl)
    tl = np.asarray(wl["time"], float)
    mean = p.mean(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = (p.max(1) - p.min(1)) / mean
    late = (tl >= t_from) & (mean > 0)
    end = float(spread[-1])
    return {"wall_pressure_spread": end,
            "wall_pressure_spread_max": float(np.nanmax(spread[late])) if late.any() else None,
            "wall_pressures_end": p[-1].tolist(), "limit": LATTICE_SPREAD,
            "held": bool(np.isfinite(end) and end <= LATTICE_SPREAD),
            "note": "(max − min)/mean of the six wall pressures at the end; the max after the "
                    "walls start pressing"}


def _iso(ctx, s):
    spec = ctx.spec
    ph = _windows(ctx)
    if ph["t_full"] is None:
        raise RuntimeError("iso: no wall motion found in the wall log")
    t_from = ph["t_full"] + spec.window_offset
    t_to = ph["t_stop"]
    R, cg = _common(ctx, s)
    t = s.time
    m = {}
    m["rho"] = M.series_error(t, cg["rho"], R["rho"], t_from, t_to)
    # P_CG = −tr σ/3 against −tr σ of the walls /3 (A.4.1's ΣF/ΣA is the same for a cube)
    m["P"] = M.series_error(t, cg["P"], R["P_mean_stress"], t_from, t_to)
    for i, c in enumerate("xyz"):
        m[f"sigma_{c}{c}"] = M.series_error(t, cg["sigma_ii"][:, i], R["p_axis"][:, i], t_from, t_to)
    m["tr_eps"] = M.series_error(t, cg["tr_eps"], R["tr_eps"], t_from, t_to)
    m["tr_eps_eulerian"] = M.series_error(t, cg["tr_eps"], R["tr_eps_eulerian"], t_from, t_to)
    # rates: only while every wall still moves at full speed (the reference is 0 afterwards)
    m["tr_eps_rate"] = M.series_error(t, cg["tr_eps_rate"], R["tr_eps_rate"], t_from,
                                      ph["t_first_stop"], include_to=False)
    thold, tramp = ph["t_start"], ph["t_full"] - ph["t_start"]
    a42 = ref.volume_strain_rate_a42(t, thold, tramp, t_to, R["tr_eps"][np.argmin(np.abs(t - t_to))])
    m["tr_eps_rate_a42"] = M.series_error(t, cg["tr_eps_rate"], a42, t_from,
                                          ph["t_first_stop"], include_to=False)
    m["S"] = M.series_error(t, cg["S"], R["S"], t_from, ph["t_first_stop"], include_to=False)
    win = M.window(t, t_from, t_to)
    m["sigma_offdiag_ratio"] = _offdiag_ratio(s.avg["sigma"], win)
    m["eps_offdiag_ratio"] = _offdiag_ratio(s.avg["eps"], win)
    if spec.sample == "cubic":
        m["lattice"] = lattice_check(ctx.wall_log, t_from)

    # profiles (Figs. 30-32): u_x at compression complete, v_x at the last frame at full speed
    k_u = first_at_or_after(t, t_to)
    moving = np.nonzero(M.window(t, ph["t_full"], ph["t_first_stop"], include_to=False))[0]
    k_v = int(moving[-1]) if moving.size else k_u
    margin = MARGIN_R["iso"] * ctx.width
    prof = {}
    for key, k, comp in (("u_x", k_u, "displacement"), ("v_x", k_v, "velocity")):
        sl = s.slices.get(k)
        if sl is None:
            continue
        c, L = R["c"][k], R["L"][k]
        c0, L0 = ref.box_center(ctx.wall_log)[0], ref.box_lengths(ctx.wall_log)[0]
        cgp = band_profile(sl[comp][..., 0], 0, c, L, x=s.x, z=s.z)
        if key == "u_x":
            ana = ref.affine_displacement(s.x, c0[0], L0[0], c[0], L[0])
        else:
            ana = ref.affine_velocity(s.x, c[0], L[0], R["v_c"][k][0], R["L_dot"][k][0])
        lo, hi = c[0] - L[0] / 2, c[0] + L[0] / 2
        st, err = M.profile_error(s.x, cgp, ana, lo, hi, margin, "max", PROFILE_THRESHOLD)
        st.update(t=float(t[k]), boundary_distance_r=st["boundary_distance"] / ctx.mean_radius)
        m[key] = st
        prof[key] = {"x": s.x, "cg": cgp, "ana": ana, "err": err, "t": float(t[k]),
                     "lo": lo, "hi": hi, "interval": st["interval"]}
    if ctx.read_frames is not None and prof:
        _iso_extras(ctx, s, R, m, prof, k_u, k_v, margin, t_from, t_to)
        promote(m)
    if "u_x" in m:
        # on the row's profile: with the extras, u_x(x) in averaged coordinates with the linear
        # fit in the walls' domain (the slab's, plain and corrected, are kept beside it)
        src = m["u_x"]
        m["boundary_distance_r"] = {
            "value": src["boundary_distance_r"], "value_m": src["boundary_distance"],
            "v_x_value": m.get("v_x", {}).get("boundary_distance_r"),
            "plain_value": m.get("u_x_slab", m["u_x"])["boundary_distance_r"],
            "slab_corrected_value": m.get("u_x_corrected", {}).get("boundary_distance_r"),
            "from": src.get("label", "u_x profile (slab)"),
            "threshold": PROFILE_THRESHOLD}
    info = {"phases": ph, "window": [t_from, t_to], "rate_window": [t_from, ph["t_first_stop"]],
            "t_end_frame": float(t[k_u]), "t_v_frame": float(t[k_v])}
    plot = {"t": t, "cg": cg, "ref": R, "log": _log_series(ctx), "a42": a42, "profiles": prof,
            "window": (t_from, t_to), "rate_window": (t_from, ph["t_first_stop"]),
            "sigma": s.avg["sigma"], "eps": s.avg["eps"]}
    return m, info, plot


#: (row, what the row becomes, where the thesis-style value goes, the row's label): Table 1 and
#: the report take profiles in averaged coordinates and rates from displacement velocities
#: (issue 11) when the extras are there, and keep the thesis-style values beside them
PROMOTIONS = (
    ("u_x", "u_x_averaged", "u_x_slab",
     "u_x(x), averaged coordinates (kernel across y, z between the walls; linear fit), vs affine Eq. (11a)"),
    ("v_x", "v_x_window", "v_x_slab",
     "v_x(x), averaged coordinates, the engine's window-averaged velocities, vs the walls' window speeds"),
    ("tr_eps_rate", "tr_eps_rate_window", "tr_eps_rate_instantaneous",
     "tr ε̇_CG from the engine's window-averaged velocities vs the walls' over the same window"),
    ("S", "S_window", "S_instantaneous",
     "S_CG from the engine's window-averaged velocities vs the walls' power over the same window"),
    ("v_x", "v_x_displacement", "v_x_slab",
     "v_x(x), averaged coordinates, displacement velocities over 2 dumps, vs the walls' window speeds"),
    ("tr_eps_rate", "tr_eps_rate_displacement", "tr_eps_rate_instantaneous",
     "tr ε̇_CG from displacement velocities over 2 dumps vs the walls' over the same window"),
    ("S", "S_displacement", "S_instantaneous",
     "S_CG from displacement velocities over 2 dumps vs the walls' power over the same window"),
    # the thesis' strain definitions against the Lagrangian description (issue 11 item 5)
    ("u_z_top", "u_z_top_averaged", "u_z_top_slab",
     "u_z,CG at the top layer, averaged coordinates (kernel across x, y between the walls; "
     "linear fit), vs the top wall's travel (probe, A.4.6)"),
    ("P_z", "P_z_corrected", "P_z_slab",
     "P_CG(z), walls' domain and renormalised sums, vs p_top + ρ g (z_top − z) (Eq. 15)"),
    ("P_t", "P_t_corrected", "P_t_slab",
     "P_CG(z_probe), walls' domain and renormalised sums, vs Eq. (15) at the end"),
    ("rho", "rho_region", "rho_as_thesis",
     "ρ_CG vs the exact density of the bulk (sphere material in the middle of the box / its volume): like with like in region"),
    ("tr_eps", "tr_eps_region", "tr_eps_as_thesis",
     "det F − 1 (Lagrangian) vs the bulk's volume strain from exact densities, ρ_ex(0)/ρ_ex(t) − 1: "
     "like with like in region"),
    ("tr_eps", "tr_eps_lagrangian", "tr_eps_as_thesis",
     "det F − 1 (Lagrangian, F = ∂x/∂X) vs ΔV/V0 (Eq. 7): like with like"),
    ("eps_xx", "eps_xx_sample", "eps_xx_as_thesis",
     "ε_xx (Lagrangian) averaged over the whole sample vs (L−L0)/L0: like with like in region too"),
    ("eps_yy", "eps_yy_sample", "eps_yy_as_thesis",
     "ε_yy (Lagrangian) averaged over the whole sample vs (L−L0)/L0: like with like in region too"),
    ("eps_zz", "eps_zz_sample", "eps_zz_as_thesis",
     "ε_zz (Lagrangian) averaged over the whole sample vs (L−L0)/L0: like with like in region too"),
    ("eps_xx", "eps_xx_lagrangian", "eps_xx_as_thesis",
     "ε_xx (Lagrangian, sym ∂u/∂X) vs (L−L0)/L0: like with like"),
    ("eps_yy", "eps_yy_lagrangian", "eps_yy_as_thesis",
     "ε_yy (Lagrangian, sym ∂u/∂X) vs (L−L0)/L0: like with like"),
    ("eps_zz", "eps_zz_lagrangian", "eps_zz_as_thesis",
     "ε_zz (Lagrangian, sym ∂u/∂X) vs (L−L0)/L0: like with like"),
)


def promote(m):
    """Swap in the like-with-like values (see PROMOTIONS), in place.  The rate rows take the
    velocities ``m["velocity_window"]["mode"]`` names where it names one and has the row."""
    done = set()
    vmode = (m.get("velocity_window") or {}).get("mode")
    for row, new, old, label in PROMOTIONS:
        if (vmode and new.endswith(("_window", "_displacement"))
                and not new.endswith(f"_{vmode}") and f"{row}_{vmode}" in m):
            continue
        if new in m and row in m and row not in done:     # the first listed variant wins
            m[old] = m[row]
            e = m.pop(new)
            if e.get("window_s"):
                label = f"{label} (window {1e3 * float(e['window_s']):.0f} ms)"
            m[row] = {**e, "label": label, "promoted_from": new}
            done.add(row)


def _iso_extras(ctx, s, R, m, prof, k_u, k_v, margin, t_from, t_to):
    """u_x and v_x corrected and in averaged coordinates, and ΔV/V0 = det F − 1 (Lagrangian)."""
    from . import nearwall

    t = s.time
    c0, L0 = ref.box_center(ctx.wall_log)[0], ref.box_lengths(ctx.wall_log)[0]
    want = {key: k for key, k in (("u_x", k_u), ("v_x", k_v)) if key in prof}
    frames = {int(fr.step): fr for fr in ctx.read_frames(sorted({int(s.step[k]) for k in want.values()}))}
    for key, k in want.items():
        c, L = R["c"][k], R["L"][k]
        field = "displacement" if key == "u_x" else "velocity"
        var = nearwall.profile_variants(frames[int(s.step[k])], ctx.reference, ctx.kernel, ctx.grid,
                                        field, 0, 0, c, L, REGION_FRAC)
        if key == "u_x":
            ana = lambda x: ref.affine_displacement(x, c0[0], L0[0], c[0], L[0])   # noqa: E731
        else:
            ana = lambda x: ref.affine_velocity(x, c[0], L[0], R["v_c"][k][0], R["L_dot"][k][0])  # noqa: E731
        lo, hi = c[0] - L[0] / 2, c[0] + L[0] / 2
        st, pl = nearwall.variant_errors(var, ana, lo, hi, margin, "max", PROFILE_THRESHOLD,
                                         ctx.mean_radius, t[k])
        for name in ("corrected", "averaged"):
            m[f"{key}_{name}"] = st[name]
        prof[key]["variants"] = pl
    region = {}
    frames_all = _tap_region_density(ctx, s, R, region, ctx.read_frames(list(map(int, s.step))))
    steps, times, F, E = nearwall.lagrangian_series(frames_all, ctx.reference, ctx.kernel, ctx.grid,
                                                    c0, L0, REGION_FRAC)
    ser = _region_series(s, region)
    _rho_region(s, R, m, ser, t_from, t_to)
    dV = np.linalg.det(F) - 1.0
    m["tr_eps_lagrangian"] = M.series_error(t, dV, R["tr_eps"], t_from, t_to)
    m["tr_eps_lagrangian"]["note"] = "det F − 1 (F = ∂x/∂X, kernels at X) vs ΔV/V0"
    _tr_eps_region(m, s, ser, region.get("reference"), dV, t_from, t_to)
    s.avg["F_lagrangian"], s.avg["eps_lagrangian"] = F, E
    if ctx.read_frames_contacts is not None:
        _iso_windowed(ctx, s, m, prof, k_v, margin, t_from)


def _slab_region(ctx, c, L):
    """The slab's central region for walls' box centre ``c`` and lengths ``L``: the middle
    REGION_FRAC in x and z, the slab's voxel layers in y."""
    h = 0.5 * REGION_FRAC * np.asarray(L, float)
    y0, y1 = float(ctx.grid.bounds[1, 0]), float(ctx.grid.bounds[1, 1])
    return (np.array([c[0] - h[0], y0, c[2] - h[2]]), np.array([c[0] + h[0], y1, c[2] + h[2]]))


def _bulk_region(c, L):
    """The bulk box: the middle REGION_FRAC of the walls' box along all three axes (it moves
    with the walls' affine motion)."""
    h = 0.5 * REGION_FRAC * np.asarray(L, float)
    return np.asarray(c, float) - h, np.asarray(c, float) + h


def _exact_density(fr, box):
    lo, hi = box
    return ref.mass_in_box(fr.positions, fr.radii, fr.masses, lo, hi) / float(np.prod(hi - lo))


def _tap_region_density(ctx, s, R, out, frames):
    """Pass ``frames`` through, recording in ``out`` each one's exact densities (sphere
    material inside over the volume, :func:`references.mass_in_box`) of the bulk box and of
    the slab's central region; ``out["reference"]``: the same of the reference frame."""
    pos = {int(st): k for k, st in enumerate(s.step)}
    wl = ctx.wall_log
    row = ref.rows_at_steps(wl, [int(ctx.reference.step)])[0]
    c0, L0 = ref.box_center(wl)[row], ref.box_lengths(wl)[row]
    out["reference"] = (_exact_density(ctx.reference, _bulk_region(c0, L0)),
                        _exact_density(ctx.reference, _slab_region(ctx, c0, L0)))
    for fr in frames:
        k = pos.get(int(fr.step))
        if k is not None:
            c, L = R["c"][k], R["L"][k]
            out[k] = (_exact_density(fr, _bulk_region(c, L)), _exact_density(fr, _slab_region(ctx, c, L)))
        yield fr


#: the region behind the like-with-like ρ and tr ε rows, and the other one reported beside it
REGION_NOTE = ("exact densities (sphere material inside over the volume; caps exact, spheres at an "
               "edge on a lattice) of the bulk box, the middle REGION_FRAC of the walls' box along "
               "all three axes; 'slab': the same of the slab's central region (its voxel layers in "
               "y), a few hundred spheres thick of 2.25 d, whose exact density is the noisier "
               "reference")


def _region_series(s, region):
    t = s.time
    if "reference" not in region or any(k not in region for k in range(len(t))):
        return None
    return (np.array([region[k][0] for k in range(len(t))]),
            np.array([region[k][1] for k in range(len(t))]))


def _brief(e):
    return {k: e[k] for k in ("mean_abs", "std_abs", "bias", "max_abs")}


def _rho_region(s, R, m, ser, t_from, t_to):
    """ρ_CG of the central region against the exact density of the bulk box (like with like
    in region: M/V of the walls' box counts the looser wall layers); ``bulk_over_box``, the
    exact bulk density over M/V − 1, is what the thesis-style comparison measures besides the
    CG."""
    if ser is None:
        return
    bulk, slab = ser
    t = s.time
    e = M.series_error(t, s.avg["rho"], bulk, t_from, t_to)
    sl = M.series_error(t, s.avg["rho"], slab, t_from, t_to)
    w = M.window(t, t_from, t_to)
    e["bulk_over_box"] = float(np.mean(bulk[w] / R["rho"][w] - 1.0)) if w.any() else None
    e["slab"] = _brief(sl)
    e["note"] = REGION_NOTE
    m["rho_region"] = e


def _tr_eps_region(m, s, ser, reference, dV, t_from, t_to):
    """det F − 1 of the Lagrangian central average against the volume strain of the bulk's
    material from exact densities, ρ_ex(0)/ρ_ex(t) − 1 (the bulk box moves with the walls'
    affine motion, and carries the same material but for what the non-affine motion moves
    across its faces): like with like in region, where ΔV/V0 of the walls' box counts the
    looser wall layers."""
    if ser is None:
        return
    bulk, slab = ser
    b0, s0 = reference
    e = M.series_error(s.time, dV, b0 / bulk - 1.0, t_from, t_to)
    sl = M.series_error(s.time, dV, s0 / slab - 1.0, t_from, t_to)
    e["slab"] = _brief(sl)
    e["note"] = "det F − 1 (F = ∂x/∂X, kernels at X) vs ρ_ex(0)/ρ_ex(t) − 1; " + REGION_NOTE
    m["tr_eps_region"] = e


def _iso_windowed(ctx, s, m, prof, k_v, margin, t_from):
    """tr ε̇, S and v_x from time-averaged velocities against the walls' window averages: the
    engine's window average where the dumps carry it (sims/liggghts/inc/dumps.in,
    sims/yade/common.py) and the displacement over the neighbouring dumps, from one pass over
    the frames."""
    from . import windowed

    ph = _windows(ctx)
    # only the frames the rate metrics and the v_x profile use (their neighbours' particles
    # are read for the displacement velocities)
    t = s.time
    use = M.window(t, t_from, ph["t_first_stop"], include_to=False)
    use[k_v] = True
    steps = [int(v) for v in s.step[use]]
    # v_x profiles at the last two frames at full speed: each mode takes the last one whose
    # window lies in the full-speed phase (a central window reaches past its frame)
    pro = [int(s.step[k]) for k in (k_v - 1, k_v) if k >= 0 and use[k]]
    # the series' own contact stress where it was written (the same loop on the same frames:
    # the same bits), so the frames are read without their contacts
    have = all(st in s.contact_stress for st in steps)
    res = windowed.rate_series_modes(ctx.read_frames if have else ctx.read_frames_contacts,
                                     ctx.read_frames, steps, ctx.reference, ctx.kernel,
                                     ctx.grid, ctx.wall_log, REGION_FRAC,
                                     profile_steps=pro,
                                     all_steps=list(map(int, s.step)),
                                     contact_stress=s.contact_stress.get if have else None)
    for mode, (rs, vprof) in res.items():
        _iso_rates(ctx, s, m, prof, k_v, margin, t_from, ph, mode, rs, vprof)
    # which velocities the rows take: the shortest window that covers the packing's rigid
    # oscillation between the walls (its period from the wall log alone)
    periods = windowed.oscillation_periods(ctx.wall_log, t_from, ph["t_first_stop"])
    wins = {mode: float(np.median(rs["t_plus"] - rs["t_minus"])) for mode, (rs, _) in res.items()
            if len(rs["t"])}
    mode, T = windowed.choose_velocity(wins, periods)
    m["velocity_window"] = {
        "mode": mode, "period_s": T, "windows_s": wins,
        "periods": {a: p["period_s"] for a, p in periods.items()},
        "autocorrelation_peak": {a: p["peak"] for a, p in periods.items()},
        "net_force_rms_N": {a: p["rms_N"] for a, p in periods.items()},
        "wall_force_N": {a: p["mean_force_N"] for a, p in periods.items()},
        "rule": "the shortest velocity window that covers the longest period of the packing's "
                "rigid oscillation between the walls (net wall force autocorrelation, wall log); "
                "none rings: the engine's window"}


_RATE_NOTES = {
    "displacement": "displacement velocities over the neighbouring dumps against the walls' "
                    "motion over the same window",
    "window": "the engine's mean particle velocity over the steps before each dump (LIGGGHTS "
              "fix ave/atom, YADE the displacement over them) against the walls' motion over "
              "the same window",
}


def _iso_rates(ctx, s, m, prof, k_v, margin, t_from, ph, mode, rs, vprof):
    from . import nearwall, windowed

    W = windowed.window_references(ctx.wall_log, rs["t"], rs["t_minus"], rs["t_plus"])
    # frames whose whole window lies in the full-speed phase
    t_end = ph["t_first_stop"]
    inwin = (rs["t_minus"] >= ph["t_full"] - 1e-9) & (rs["t_plus"] <= t_end + 1e-9)
    tt = np.where(inwin, rs["t"], -np.inf)
    for key, ours, theirs in (("tr_eps_rate", rs["tr_eps_rate"], W["tr_eps_rate"]),
                              ("S", rs["S"], W["S"])):
        e = M.series_error(tt, ours, theirs, t_from, t_end)
        e["note"] = _RATE_NOTES[mode]
        e["window_s"] = float(np.median(rs["t_plus"] - rs["t_minus"]))
        m[f"{key}_{mode}"] = e
    s.avg["windowed" if mode == "displacement" else f"windowed_{mode}"] = {
        **rs, "ref_tr_eps_rate": W["tr_eps_rate"], "ref_S": W["S"]}
    # the profile frame: the last one whose window lies in the full-speed phase (else k_v)
    k = k_v
    for st_ in sorted(vprof, reverse=True):
        w0, w1 = vprof[st_]["window"]
        if w0 >= ph["t_full"] - 1e-9 and w1 <= t_end + 1e-9:
            k = int(np.flatnonzero(np.asarray(s.step) == st_)[0])
            break
    step = int(s.step[k])
    if step in vprof and "v_x" in prof:
        i = int(np.argmin(np.abs(rs["t"] - s.time[k])))
        c, L, vc, Ld = W["c"][i], W["L"][i], W["v_c"][i], W["L_dot"][i]
        lo, hi = c[0] - L[0] / 2, c[0] + L[0] / 2
        ana = lambda x: ref.affine_velocity(x, c[0], L[0], vc[0], Ld[0])      # noqa: E731
        st, pl = nearwall.variant_errors({mode: vprof[step]}, ana, lo, hi, margin, "max",
                                         PROFILE_THRESHOLD, ctx.mean_radius, s.time[k])
        st[mode]["window"] = vprof[step]["window"]
        st[mode]["window_s"] = float(vprof[step]["window"][1] - vprof[step]["window"][0])
        # the packing's own mean v_x over the window (relative to the box centre's), against the
        # profile's norm: a rigid motion of the sample the walls' affine field does not have
        # (a diagnostic of the particles, not a reference)
        vm = vprof[step].get("mean_velocity")
        if vm is not None:
            iv = st[mode]["interval"]
            vnorm = float(np.max(np.abs(ana(np.asarray(iv, float)))))
            st[mode]["sample_mean_v_x"] = float(vm[0] - vc[0])
            st[mode]["sample_mean_v_x_rel"] = (float((vm[0] - vc[0]) / vnorm) if vnorm > 0
                                               else None)
        m[f"v_x_{mode}"] = st[mode]
        prof["v_x"].setdefault("variants", {})[mode] = pl[mode]


def _gravity(ctx, s):
    wl = ctx.wall_log
    t = s.time
    R, cg = _common(ctx, s)
    k = len(t) - 1
    sl = s.slices.get(k)
    if sl is None:
        raise RuntimeError("gravity: the last frame's slice was not loaded")
    c, L = R["c"][k], R["L"][k]
    zlo, zhi = c[2] - L[2] / 2, c[2] + L[2] / 2
    p_w = ref.wall_pressures(wl)[ref.rows_at_steps(wl, [s.step[k]])[0]]
    p_top = float(p_w[5])
    g = ctx.gravity
    # the free surface: the top wall while the packing still presses on it, else the top of the
    # highest particle
    lp = ctx.last_particles
    z_surf = float(np.max(lp["positions"][:, 2] + lp["radii"])) if lp is not None else zhi
    weight_p = ctx.total_mass * g / (L[0] * L[1])
    in_contact = p_top > 1e-3 * weight_p
    z_top = zhi if in_contact else min(zhi, z_surf)
    rho = ctx.total_mass / (L[0] * L[1] * (z_top - zlo))
    P_cg = band_profile(sl["pressure"], 2, c, L, x=s.x, z=s.z)
    szz_cg = -band_profile(sl["stress"][..., 2, 2], 2, c, L, x=s.x, z=s.z)
    P_ana = ref.hydrostatic_pressure(s.z, rho, g, z_top, p_top)
    margin = MARGIN_R["gravity"] * ctx.width
    m = {}
    st, err = M.profile_error(s.z, P_cg, P_ana, zlo, z_top, margin, "local", PROFILE_THRESHOLD)
    st.update(t=float(t[k]), boundary_distance_r=st["boundary_distance"] / ctx.mean_radius,
              rho=rho, z_top=z_top, p_top=p_top, top_in_contact=bool(in_contact),
              side_pressure_ratio=float(np.mean(p_w[:4]) / p_w[4]) if p_w[4] > 0 else None)
    m["P_z"] = st
    st2, err2 = M.profile_error(s.z, szz_cg, P_ana, zlo, z_top, margin, "local", PROFILE_THRESHOLD)
    m["sigma_zz_z"] = st2
    # monotone: P_CG non-increasing with z over the interval (2 % of max tolerance)
    zi = (s.z >= zlo + margin) & (s.z <= z_top - margin)
    Pi = P_cg[zi]
    d = np.diff(Pi)
    tol = 0.02 * np.nanmax(np.abs(Pi)) if Pi.size else 0.0
    m["P_z_monotone"] = {"monotone": bool(np.all(d <= tol)) if d.size else False,
                         "n_increasing_steps": int(np.sum(d > tol)), "n": int(d.size),
                         "tolerance_Pa": float(tol)}
    # P_t at the probe height (thesis: z = −0.34 m, 9 cm above the bottom wall)
    z_p = zlo + margin
    P_t_cg = np.array([_probe(s, ctx, kk, z_p) for kk in range(len(t))])
    P_t_ana = float(ref.hydrostatic_pressure(z_p, rho, g, z_top, p_top))
    e_end = M.rel_error(P_t_cg[-1], P_t_ana)
    late = M.window(t, t[-1] - 0.25 * (t[-1] - t[0]), None)
    m["P_t"] = {"mean_abs": float(abs(e_end)), "std_abs": None, "bias": float(e_end), "n": 1,
                "z_probe": z_p, "t": float(t[-1]), "P_cg": float(P_t_cg[-1]), "P_ana": P_t_ana,
                "last_quarter": M.stats(M.rel_error(P_t_cg[late], P_t_ana))}
    P_corr = None
    if ctx.read_frames_contacts is not None:
        # the same profile with the walls' domain and renormalised sums: the kernel cut by the
        # bottom wall no longer lowers P there (cg.fields, boundary corrections)
        from cg.fields import coarse_grain

        fr = next(iter(ctx.read_frames_contacts([int(s.step[k])])))
        fc = coarse_grain(fr, ctx.grid, ctx.kernel, fields=["pressure"], domain="walls",
                          boundary="renormalise")
        j = ctx.grid.shape[1] // 2
        P_corr = band_profile(np.asarray(fc["pressure"][:, j, :], float), 2, c, L, x=s.x, z=s.z)
        stc, errc = M.profile_error(s.z, P_corr, P_ana, zlo, z_top, margin, "local", PROFILE_THRESHOLD)
        P_corr = {"corrected": {"coord": s.z, "cg": P_corr, "stderr": None, "ana": P_ana, "err": errc}}
        stc.update(t=float(t[k]), boundary_distance_r=stc["boundary_distance"] / ctx.mean_radius,
                   **{key: st[key] for key in ("rho", "z_top", "p_top", "top_in_contact",
                                               "side_pressure_ratio")})
        m["P_z_corrected"] = stc
        pc = P_corr["corrected"]["cg"]
        okc = np.isfinite(pc)
        Pt_c = float(np.interp(z_p, s.z[okc], pc[okc]))
        ec = M.rel_error(Pt_c, P_t_ana)
        m["P_t_corrected"] = {"mean_abs": float(abs(ec)), "std_abs": None, "bias": float(ec), "n": 1,
                              "z_probe": z_p, "t": float(t[-1]), "P_cg": Pt_c, "P_ana": P_t_ana}
    # u_z of the top layer against the top wall's travel (thesis A.4.6: the probe wall comes
    # down after the relaxation, stops on the top layer and follows it; its travel is the
    # engine's measure of the layer's settlement, independent of the CG input)
    prof_u = None
    uz = band_profile(sl["displacement"][..., 2], 2, c, L, x=s.x, z=s.z)
    ok = np.isfinite(uz)
    probe = probe_travel(wl, s.step[k])
    if probe is not None and ok.any():
        z_layer = probe["z_wall"] - ctx.mean_radius        # centres of the top layer
        u_cg = float(np.interp(z_layer, s.z[ok], uz[ok]))
        e = M.rel_error(u_cg, probe["travel"])
        m["u_z_top"] = {"mean_abs": float(abs(e)), "std_abs": None, "bias": float(e), "n": 1,
                        "u_ref": probe["travel"], "u_cg": u_cg, "abs_error": u_cg - probe["travel"],
                        "z_layer": z_layer, "reference": "top wall travel (probe)", **probe}
        prof_u = {"z": s.z, "cg": uz, "z_layer": z_layer, "u_ref": probe["travel"]}
        if ctx.read_frames is not None:
            _u_z_top_variants(ctx, s, m, prof_u, k, c, L, z_layer, probe)
    # consistency check, not a result: the row's field against the mean displacement of the
    # top-layer particles it was built from (after promote: the profile the row reads)
    fp = ctx.first_particles
    top_particles = None
    if fp is not None and lp is not None and ok.any():
        z0 = fp["positions"][:, 2]
        top = z0 > z0.max() - ctx.mean_radius
        o = np.argsort(lp["ids"])
        kk = o[np.searchsorted(lp["ids"][o], fp["ids"][top])]
        top_particles = (float(np.mean(lp["positions"][kk, 2] - z0[top])),
                         float(np.mean(lp["positions"][kk, 2])), int(top.sum()))
    promote(m)              # P_z, P_t and u_z_top take their like-with-like variants
    if top_particles is not None:
        u_z_top_consistency(m, {"z": s.z, "cg": uz, **(prof_u or {})}, *top_particles)
    info = {"z_top": z_top, "p_top": p_top, "rho": rho, "z_probe": z_p, "t_end": float(t[-1])}
    plot = {"t": t, "cg": cg, "ref": R, "log": _log_series(ctx),
            "Pz": {"z": s.z, "cg": P_cg, "szz": szz_cg, "ana": P_ana, "err": err, "lo": zlo,
                   "variants": P_corr,
                   "hi": z_top, "interval": st["interval"], "t": float(t[-1])},
            "Pt": {"t": t, "cg": P_t_cg, "ana": P_t_ana, "z": z_p}, "uz": prof_u,
            "sigma": s.avg["sigma"], "eps": s.avg["eps"], "window": (None, None)}
    return m, info, plot


def _u_z_top_variants(ctx, s, m, prof_u, k, c, L, z_layer, probe):
    """u_z at the top layer from the near-wall corrected slab and from u_z(z) in averaged
    coordinates (kernel across x, y between the walls; the walls' domain with the linear fit).

    The plain kernel at the top layer also weighs the layers below it, which settled less, and
    nothing above it (the wall): u_z there is biased towards the lower layers' settlement.  The
    linear fit in the walls' domain is the boundary treatment of the iso u_x row."""
    from . import nearwall

    fr = next(iter(ctx.read_frames([int(s.step[k])])))
    var = nearwall.profile_variants(fr, ctx.reference, ctx.kernel, ctx.grid, "displacement", 2, 2,
                                    c, L, REGION_FRAC)
    prof_u["variants"] = {}
    for name in ("corrected", "averaged"):
        v = var[name]
        ok = np.isfinite(v["cg"])
        if not ok.any():
            continue
        u_cg = float(np.interp(z_layer, v["coord"][ok], v["cg"][ok]))
        e = M.rel_error(u_cg, probe["travel"])
        se = v["stderr"]
        m[f"u_z_top_{name}"] = {
            "mean_abs": float(abs(e)), "std_abs": None, "bias": float(e), "n": 1,
            "u_ref": probe["travel"], "u_cg": u_cg, "abs_error": u_cg - probe["travel"],
            "stderr": (float(np.interp(z_layer, v["coord"][ok], np.asarray(se)[ok]))
                       if se is not None else None),
            "z_layer": z_layer, "reference": "top wall travel (probe)", **probe}
        prof_u["variants"][name] = {"z": v["coord"], "cg": v["cg"]}


def u_z_top_consistency(m, prof_u, u_particles, z_particles, n_top):
    """``u_z_top_particles``: CG u_z at the top-layer particles' mean height against their mean
    displacement, on the profile the ``u_z_top`` row reads (its ``promoted_from`` variant, else
    the slab's plain kernel), with the plain slab's value beside it.  Call after promote()."""
    def at(p):
        z, u = np.asarray(p["z"], float), np.asarray(p["cg"], float)
        ok = np.isfinite(u)
        return float(np.interp(z_particles, z[ok], u[ok])) if ok.any() else float("nan")

    src = (m.get("u_z_top") or {}).get("promoted_from") or ""
    name = src.removeprefix("u_z_top_")
    prof = (prof_u.get("variants") or {}).get(name)
    u_cg = at(prof) if prof is not None else at(prof_u)
    u_slab = at(prof_u)
    m["u_z_top_particles"] = {"u_particles": u_particles, "u_cg": u_cg, "z_layer": z_particles,
                              "rel_diff": float(M.rel_error(u_cg, u_particles)),
                              "profile": name if prof is not None else "slab",
                              "u_cg_slab": u_slab,
                              "rel_diff_slab": float(M.rel_error(u_slab, u_particles)),
                              "n_top_particles": n_top,
                              "note": "consistency check: the row's CG u_z vs the mean displacement "
                                      "of the particles it averages"}


def probe_travel(wl, step, rtol=1e-9):
    """Travel of the top wall (zhi) from the start to the log row of ``step``, when it acted as
    the probe: it came down and rests on the packing (at rest in that row, pushed by the
    packing).  None when it never moved (the packing still pressed it) or is still moving."""
    rows = ref.rows_at_steps(wl, [step])[0]
    z = np.asarray(wl["zhi_z"], float)
    v = np.asarray(wl["zhi_vz"], float)
    f = np.asarray(wl["zhi_fz"], float)
    travel = float(z[rows] - z[0])
    if not travel < -rtol * abs(z[0] - np.asarray(wl["zlo_z"], float)[0]):
        return None
    if v[rows] != 0.0 or not f[rows] > 0.0:
        return None
    moving = np.nonzero(v[: rows + 1] != 0.0)[0]
    return {"travel": travel, "z_wall": float(z[rows]), "force_N": float(f[rows]),
            "t_probe_start": float(np.asarray(wl["time"], float)[moving[0]])}


def _probe(s, ctx, k, z_p):
    """P_CG at height z_p (linear interpolation in z), averaged over the central x band, frame k."""
    prof = s.avg.get("_Pz")
    if prof is None:
        return np.nan
    ok = np.isfinite(prof[k])
    return float(np.interp(z_p, s.z[ok], prof[k][ok])) if ok.any() else np.nan


def _triax(ctx, s):
    spec = ctx.spec
    ph = _windows(ctx)
    t_from = ph["t_full"] + spec.window_offset
    t_to = ph["t_stop"]
    R, cg = _common(ctx, s)
    t = s.time
    m = {}
    for i, c in enumerate("xyz"):
        m[f"eps_{c}{c}"] = M.series_error(t, cg["eps_ii"][:, i], R["eps_ii"][:, i], t_from, t_to)
        m[f"eps_{c}{c}_eulerian"] = M.series_error(t, cg["eps_ii"][:, i], R["eps_ii_eulerian"][:, i],
                                                 t_from, t_to)
    m["tr_eps"] = M.series_error(t, cg["tr_eps"], R["tr_eps"], t_from, t_to)
    m["tr_eps_eulerian"] = M.series_error(t, cg["tr_eps"], R["tr_eps_eulerian"], t_from, t_to)
    m["P"] = M.series_error(t, cg["P"], R["P_mean_stress"], t_from, t_to)
    for i, c in enumerate("xyz"):
        m[f"sigma_{c}{c}"] = M.series_error(t, cg["sigma_ii"][:, i], R["p_axis"][:, i], t_from, t_to)
    if ctx.read_frames is not None:
        from . import nearwall

        c0, L0 = ref.box_center(ctx.wall_log)[0], ref.box_lengths(ctx.wall_log)[0]
        frames = list(ctx.read_frames(list(map(int, s.step))))
        _, _, F, E = nearwall.lagrangian_series(frames, ctx.reference, ctx.kernel, ctx.grid, c0, L0,
                                                REGION_FRAC)
        for i, c in enumerate("xyz"):
            m[f"eps_{c}{c}_lagrangian"] = M.series_error(t, E[:, i, i], R["eps_ii"][:, i], t_from, t_to)
        m["tr_eps_lagrangian"] = M.series_error(t, np.linalg.det(F) - 1.0, R["tr_eps"], t_from, t_to)
        s.avg["F_lagrangian"], s.avg["eps_lagrangian"] = F, E
        _triax_sample(ctx, s, m, frames, R, t_from, t_to, c0, L0)
        promote(m)
    info = {"phases": ph, "window": [t_from, t_to]}
    plot = {"t": t, "cg": cg, "ref": R, "log": _log_series(ctx), "window": (t_from, t_to),
            "sigma": s.avg["sigma"], "eps": s.avg["eps"]}
    return m, info, plot


def _triax_sample(ctx, s, m, frames, R, t_from, t_to, c0, L0):
    """ε_ii averaged over the whole sample (Lagrangian) against (L − L0)/L0, and the run's own
    non-uniformity: the particles' best affine strain in the central region against the walls'."""
    from . import nearwall

    t = s.time
    _, _, Es = nearwall.sample_strain_series(frames, ctx.reference, ctx.kernel, ctx.grid.spacing[0],
                                             ref.wall_planes(ctx.wall_log)[0])
    s.avg["eps_sample"] = Es
    for i, c in enumerate("xyz"):
        e = M.series_error(t, Es[:, i, i], R["eps_ii"][:, i], t_from, t_to)
        e["note"] = ("sym(∂u/∂X) averaged over the whole sample (walls' domain, linear fit up to "
                     "the walls) vs (L−L0)/L0: the same region as the walls' strain")
        m[f"eps_{c}{c}_sample"] = e
    # the run, not the CG: how far the central region's own deformation is from the walls'
    win = np.flatnonzero(M.window(t, t_from, t_to))
    if win.size:
        k = int(win[-1])
        h = 0.5 * REGION_FRAC * L0
        y_half = 0.5 * ctx.grid.shape[1] * ctx.grid.spacing[1] + ctx.kernel.width
        slab = np.array([[c0[0] - h[0], c0[0] + h[0]], [c0[1] - y_half, c0[1] + y_half],
                         [c0[2] - h[2], c0[2] + h[2]]])
        ew = R["eps_ii"][k]
        rel = {}
        for name, region in (("central_slab", slab), ("whole_sample", None)):
            e, n = nearwall.particle_affine_strain(frames[k], ctx.reference, region)
            rel[name] = {"eps_ii": e.tolist(), "relative_to_walls": (e / ew - 1.0).tolist(), "n": n}
        m["heterogeneity"] = {
            "t": float(t[k]), "walls_eps_ii": ew.tolist(), **rel,
            "note": ("the particles' own best affine fit of U (least squares, no kernel) where the "
                     "slab grid's central region sees them, and over every particle, against the "
                     "walls' (L−L0)/L0: a central region that deforms unlike the whole sample "
                     "makes the central-region rows differ from the walls whatever the CG")}


def shear_phases(shear_log, rtol=1e-6):
    t = np.asarray(shear_log["time"], float)
    om = np.abs(np.asarray(shear_log["omega"], float))
    omax = float(om.max())
    if omax <= 0:
        raise RuntimeError("shear: omega is zero throughout the shear log")
    moving = om > rtol * omax
    k_full = int(np.argmax(om >= (1 - rtol) * omax))
    k_stop = min(int(np.nonzero(moving)[0][-1]) + 1, t.size - 1)
    return {"t_start": float(t[int(np.argmax(moving))]), "t_full": float(t[k_full]),
            "t_first_stop": float(t[k_stop]), "t_stop": float(t[k_stop]), "omega_max": omax,
            "theta_end": float(np.asarray(shear_log["theta"])[-1])}


def _shear(ctx, s):
    spec = ctx.spec
    sh = ctx.shear_log
    if sh is None:
        raise RuntimeError("shear: post/shear.txt (rotation angle log) is missing")
    ph = shear_phases(sh)
    t_from = ph["t_full"] + spec.window_offset
    t_to = ph["t_stop"]
    R, cg = _common(ctx, s)
    t = s.time
    rows = ref.rows_at_steps(sh, s.step)
    theta = np.asarray(sh["theta"], float)[rows]
    omega = np.asarray(sh["omega"], float)[rows]
    exz_ref = ref.shear_strain_xz(theta)
    m = {"eps_xz": M.series_error(t, cg["eps_xz"], exz_ref, t_from, t_to)}
    win = M.window(t, t_from, t_to)
    m["tr_eps_abs_mean"] = {"value": float(np.nanmean(np.abs(cg["tr_eps"][win]))) if win.any() else None,
                            "ref": 0.0, "note": "Eq. (14c): 0"}
    V = ref.box_volume(ctx.wall_log)[ref.rows_at_steps(ctx.wall_log, s.step)]
    torques = np.stack([np.asarray(sh["T_xlo_y"], float)[rows], np.asarray(sh["T_xhi_y"], float)[rows]], -1)
    S_ref = ref.rotation_power_density(torques, omega, V)
    m["S"] = M.series_error(t, cg["S"], S_ref, t_from, ph["t_first_stop"], include_to=False)
    # u_x(z) at the end vs tan θ (z − z_c)
    k = first_at_or_after(t, t_to)
    prof = None
    sl = s.slices.get(k)
    if sl is not None:
        c, L = R["c"][k], R["L"][k]
        c0 = ref.box_center(ctx.wall_log)[0]
        uxz = band_profile(sl["displacement"][..., 0], 2, c, L, x=s.x, z=s.z)
        ana = ref.shear_displacement_x(s.z, c[2], theta[k]) + (c[0] - c0[0])
        margin = MARGIN_R["shear"] * ctx.width
        lo, hi = c[2] - L[2] / 2, c[2] + L[2] / 2
        st, err = M.profile_error(s.z, uxz, ana, lo, hi, margin, "max", PROFILE_THRESHOLD)
        st.update(t=float(t[k]), boundary_distance_r=st["boundary_distance"] / ctx.mean_radius)
        m["u_x_z"] = st
        prof = {"z": s.z, "cg": uxz, "ana": ana, "err": err, "lo": lo, "hi": hi,
                "interval": st["interval"], "t": float(t[k])}
    if ctx.read_frames is not None:
        from . import nearwall

        _, _, Es = nearwall.sample_strain_series(ctx.read_frames(list(map(int, s.step))),
                                                 ctx.reference, ctx.kernel, ctx.grid.spacing[0],
                                                 ref.wall_planes(ctx.wall_log)[0])
        e = M.series_error(t, Es[:, 0, 2], exz_ref, t_from, t_to)
        # not promoted: the frictionless rotating walls slip, so the whole sample shears less
        # than ½ tan θ (full size: −25 %) while the central region shears more (+16 %)
        e["note"] = ("sym(∂u/∂X)_xz averaged over the whole sample (walls' domain at the start, "
                     "linear fit up to the walls) vs ½ tan θ: how much the sample as a whole "
                     "follows the walls' rotation (the frictionless walls slip)")
        m["eps_xz_sample"] = e
        s.avg["eps_sample"] = Es
    sh_t = np.asarray(sh["time"], float)
    info = {"phases": ph, "window": [t_from, t_to]}
    plot = {"t": t, "cg": cg, "ref": R, "log": _log_series(ctx), "window": (t_from, t_to),
            "exz_ref": exz_ref, "exz_log": (sh_t, ref.shear_strain_xz(np.asarray(sh["theta"], float))),
            "S_ref": S_ref, "profile": prof, "sigma": s.avg["sigma"], "eps": s.avg["eps"]}
    return m, info, plot
