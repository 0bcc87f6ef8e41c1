"""Rates from time-averaged particle velocities (issue 11): v, ε̇ and S coarse-grained from
each particle's displacement over the neighbouring dumps, (X(t₊) − X(t₋))/(t₊ − t₋), or from the
engine's window average over the steps before each dump, [t − W, t] (cg.velocity), against
the walls' motion over the same window.

The dumped velocity carries the packing's non-affine motion on ~10 ms scales; its average over
the window [t₋, t₊] (two dump intervals, central difference) keeps the continuum rate.  Like with
like, the references are the walls' window averages too: L̇_i = [L_i(t₊) − L_i(t₋)]/(t₊ − t₋),
tr ε̇ = Σ_i L̇_i/L_i(t), v_c likewise, and the wall power averaged over the window.
"""
from __future__ import annotations

import numpy as np

from cg.fields import coarse_grain, power_density
from cg.grid import Grid
from cg.velocity import averaged, has_window, neighbours

from . import metrics as M
from . import references as ref
from .nearwall import wall_bounds

MODES = ("window", "displacement")


def _window_mean(t_log, y, t0, t1):
    """Mean of the logged y(t) over [t0, t1] (trapezoid over the log rows)."""
    m = (t_log >= t0 - 1e-12) & (t_log <= t1 + 1e-12)
    if m.sum() < 2:
        return np.interp(0.5 * (t0 + t1), t_log, y)
    return np.trapezoid(y[m], t_log[m]) / (t_log[m][-1] - t_log[m][0])


def oscillation_periods(wl, t_from, t_to, min_peak=0.2):
    """The packing's rigid oscillation between each pair of walls, from the wall log alone.

    The net force on the two walls of axis i, f_i = F_ilo + F_ihi (zero for a packing at rest
    or deforming affinely between them), rings at the period T_i of the packing's mass on the
    walls' contact springs.  T_i is the lag of the peak of the first positive lobe of f_i's
    autocorrelation over [t_from, t_to] (linear trend removed) after it first turns negative;
    None where that peak is below ``min_peak`` (no oscillation to speak of) or the lobe does
    not close within half the window.
    A velocity window shorter than T_i keeps up to half the oscillation's velocity; one of T_i
    or more averages it out.

    Returns {axis: {"period_s", "peak", "rms_N", "mean_force_N"}}."""
    tl = np.asarray(wl["time"], float)
    sel = (tl >= t_from) & (tl <= t_to)
    out = {}
    for ax in "xyz":
        klo, khi = f"{ax}lo_f{ax}", f"{ax}hi_f{ax}"
        if klo not in wl or khi not in wl or sel.sum() < 16:
            out[ax] = {"period_s": None, "peak": None, "rms_N": None, "mean_force_N": None}
            continue
        lo, hi = np.asarray(wl[klo], float)[sel], np.asarray(wl[khi], float)[sel]
        t = tl[sel]
        f = lo + hi
        f = f - np.polyval(np.polyfit(t, f, 1), t)
        rms = float(f.std())
        period, peak = None, None
        if rms > 0:
            ac = np.correlate(f, f, "full")[f.size - 1:]
            ac = ac / ac[0]
            half = ac[: f.size // 2]
            neg = np.flatnonzero(half < 0)
            if neg.size:
                # the first positive lobe after the first dip: its peak is one period
                back = neg[0] + np.flatnonzero(half[neg[0]:] > 0)
                if back.size:
                    i1 = int(back[0])
                    again = i1 + np.flatnonzero(half[i1:] < 0)
                    i2 = int(again[0]) if again.size else half.size
                    i = i1 + int(np.argmax(half[i1:i2]))
                    if i2 < half.size and half[i] >= min_peak:
                        period, peak = float(np.mean(np.diff(t)) * i), float(half[i])
        out[ax] = {"period_s": period, "peak": peak, "rms_N": rms,
                   "mean_force_N": float(np.mean(0.5 * (hi - lo)))}
    return out


def choose_velocity(windows_s, periods):
    """The velocity mode for the rows: the one whose window is the shortest that covers the
    longest oscillation period (:func:`oscillation_periods`; the engine's own window first
    among equals), or the longest window when none covers it.  Without a period (nothing
    rings) there is nothing to choose by: (None, None), and the rows keep the engine's
    window.  ``windows_s``: {mode: window length (s)}.  Returns (mode, period)."""
    ok = {m: float(w) for m, w in windows_s.items() if w is not None and np.isfinite(w)}
    T = [p["period_s"] for p in periods.values() if p.get("period_s")]
    if not ok or not T:
        return None, None
    T = max(T)
    order = lambda m: (ok[m], m != "window")                   # noqa: E731
    cover = [m for m in ok if ok[m] >= T * (1 - 1e-9)]
    if cover:
        return min(cover, key=order), T
    return max(ok, key=lambda m: (ok[m], m == "window")), T


def window_references(wl, t, t_minus, t_plus):
    """Wall references averaged over [t₋, t₊] at the frame times t (arrays)."""
    tl = np.asarray(wl["time"], float)
    L = ref.box_lengths(wl)
    c = ref.box_center(wl)
    S = ref.power_density(wl)

    def at(a, tt):
        return np.stack([np.interp(tt, tl, a[:, i]) for i in range(a.shape[1])], -1)

    dt = (t_plus - t_minus)[:, None]
    Ldot = (at(L, t_plus) - at(L, t_minus)) / dt
    vc = (at(c, t_plus) - at(c, t_minus)) / dt
    Lt = at(L, t)
    return {"tr_eps_rate": (Ldot / Lt).sum(-1), "L_dot": Ldot, "v_c": vc, "L": Lt, "c": at(c, t),
            "S": np.array([_window_mean(tl, S, a, b) for a, b in zip(t_minus, t_plus)])}


def rate_series(read_frames, read_particles, steps, reference, kernel, grid, wl, frac,
                profile_steps=(), all_steps=None, velocity="displacement"):
    """Central-region tr ε̇ and S of every frame with time-averaged velocities, and averaged
    v_x(x) profiles (averaged coordinates, linear fit, stderr) at ``profile_steps``.

    ``velocity``: ``"displacement"`` (over the neighbouring dumps) or ``"window"`` (the
    frames' own window averages, cg.velocity.window_velocities).
    ``read_frames(steps)``: frames with contacts; ``read_particles(steps)``: particles only;
    ``all_steps``: the series' steps, whose neighbours give the windows (default ``steps``).
    Returns a dict of arrays (t, t_minus, t_plus, tr_eps_rate, S) and {step: profile}."""
    out = rate_series_modes(read_frames, read_particles, steps, reference, kernel, grid, wl, frac,
                            profile_steps, all_steps, (velocity,), strict=True)
    return out[velocity]


def rate_series_modes(read_frames, read_particles, steps, reference, kernel, grid, wl, frac,
                      profile_steps=(), all_steps=None, velocities=MODES, strict=False,
                      contact_stress=None):
    """:func:`rate_series` for several velocity modes in one pass over the frames (each frame
    with contacts is read once): {mode: (series, profiles)}.  Without ``strict`` a
    ``"window"`` mode is left out when the frames carry no window velocities (older dumps).

    ``contact_stress(step)``: the frame's contact stress on the grid's central layer j = ny // 2,
    (nx, nz, 3, 3), e.g. from the CG series written with it; then ``read_frames`` need not
    carry contacts.  Without it the contact loop runs here, on the frames' contacts."""
    velocities = tuple(velocities)
    bad = [v for v in velocities if v not in MODES]
    if bad or not velocities:
        raise ValueError(f"velocity must be 'displacement' or 'window', got {bad or velocities!r}")
    steps = [int(s) for s in steps]
    series = sorted(int(s) for s in (all_steps if all_steps is not None else steps))
    need = (sorted({n for st in steps for n in neighbours(series, st)})
            if "displacement" in velocities else [])
    pos = {int(fr.step): fr for fr in read_particles(need)} if need else {}
    j = grid.shape[1] // 2
    x, z = grid.axis(0), grid.axis(2)
    pset = {int(s) for s in profile_steps}
    res, modes = {}, None
    for fr in read_frames(steps):
        if modes is None:               # the first frame says whether the dumps have windows
            modes = [v for v in velocities if strict or v != "window" or has_window(fr)]
            res = {v: ({k: [] for k in ("t", "t_minus", "t_plus", "tr_eps_rate", "S")}, {})
                   for v in modes}
        rows = ref.rows_at_steps(wl, [fr.step])[0]
        c, L = ref.box_center(wl)[rows], ref.box_lengths(wl)[rows]
        mask = M.central_mask(x, z, c[[0, 2]], L[[0, 2]], frac)
        # the contact stress does not depend on the velocities: one contact loop per frame,
        # shared by the modes (S = (σᶜ + σᵏ) : ε̇ as coarse_grain forms it, the same bits)
        if contact_stress is None:
            sc = coarse_grain(fr, grid, kernel, fields=["contact_stress"])["contact_stress"][:, j]
        else:
            sc = contact_stress(int(fr.step))
            if sc is None or np.shape(sc) != (grid.shape[0], grid.shape[2], 3, 3):
                raise ValueError(f"step {fr.step}: no contact stress of shape "
                                 f"{(grid.shape[0], grid.shape[2], 3, 3)} for the windowed rates")
        for mode in modes:
            out, prof = res[mode]
            nb = [pos[n] for n in neighbours(series, fr.step)] if mode == "displacement" else [None, None]
            fv, (t_minus, t_plus) = averaged(fr, mode, *nb)
            f = coarse_grain(fv, grid, kernel, reference=reference,
                             fields=["strain_rate", "kinetic_stress"])
            # the central layer only (power_density is voxel by voxel: the same bits)
            er = np.asarray(f["strain_rate"][:, j], float)
            S = power_density(sc + f["kinetic_stress"][:, j], er)
            out["t"].append(float(fr.time))
            out["t_minus"].append(t_minus)
            out["t_plus"].append(t_plus)
            out["tr_eps_rate"].append(float(np.trace(M.region_mean(er, mask))))
            out["S"].append(float(M.region_mean(np.asarray(S, float), mask)))
            if int(fr.step) in pset:
                g = Grid.averaged(wall_bounds(fv), grid.spacing[0], "x")
                fa_ = coarse_grain(fv, g, kernel, fields=["velocity"], coordinates="x", domain="walls",
                                   boundary="linear", stderr=True)
                prof[int(fr.step)] = {"coord": g.axis(0), "cg": fa_["velocity"][:, 0, 0, 0],
                                      "stderr": fa_["velocity_stderr"][:, 0, 0, 0],
                                      "window": [t_minus, t_plus],
                                      "mean_velocity": fv.masses @ fv.velocities / fv.masses.sum()}
    if modes is None:                   # no frame: empty series of every requested mode
        res = {v: ({k: [] for k in ("t", "t_minus", "t_plus", "tr_eps_rate", "S")}, {})
               for v in velocities}
    return {v: ({k: np.array(a) for k, a in out.items()}, prof) for v, (out, prof) in res.items()}
