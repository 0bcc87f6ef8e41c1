"""How quasi-static a run is (issue 11): the inertial number of the imposed deformation and the
particles' kinetic energy against the work the walls have done.

* inertial number I(t) = γ̇ d / √(P/ρ_s) (GDR MiDi 2004): γ̇ the largest imposed strain rate
  |L̇_i/L_i| of the wall box (shear: the rotation rate of the walls), d the mass-weighted mean
  diameter, P the mean wall pressure, ρ_s the particles' material density.  I ≲ 1e-3 is the
  quasi-static regime.
* kinetic_to_wall_work: the largest kinetic energy ½ Σ m V² of the dumped frames in the window
  over the work the walls did up to the window's end, ∫ P_in dt (wall log; shear: the
  torques' work).  For the gravity tests (static walls) it is the kinetic energy against the
  potential energy released by the settling, M g Δz_c (Δz_c the drop of the mass centre).

Everything comes from the engine's own logs and the dumped particles, for either engine.
"""
from __future__ import annotations

import numpy as np

from . import references as ref


def kinetic_energy(frames):
    """(times, ½ Σ m |V|², mass-centre height) of the frames."""
    t, ke, zc = [], [], []
    for fr in frames:
        t.append(float(fr.time))
        ke.append(0.5 * float(np.sum(fr.masses * np.einsum("ij,ij->i", fr.velocities, fr.velocities))))
        zc.append(float(fr.masses @ fr.positions[:, 2] / fr.masses.sum()))
    return np.array(t), np.array(ke), np.array(zc)


def _in(t, w):
    if w is None or w[0] is None:
        return np.ones(np.shape(t), bool)
    return (np.asarray(t) > w[0] - 1e-9) & (np.asarray(t) <= w[1] + 1e-9)


def measures(kind, wl, ke_t, ke, d, rho_s, window, shear_log=None, total_mass=None,
             gravity=0.0, zc=None):
    """The ``quasi_static`` entry of metrics.json."""
    tl = np.asarray(wl["time"], float)
    P = ref.pressure(wl)
    out = {"window": list(window) if window is not None else None,
           "ke_max_J": float(ke[_in(ke_t, window)].max()) if np.any(_in(ke_t, window)) else None,
           "definition": "I = gamma_dot d / sqrt(P / rho_s); KE_max / work done on the sample",
           "d_m": float(d), "rho_s_kg_m3": float(rho_s)}
    if kind == "shear" and shear_log is not None:
        st = np.asarray(shear_log["time"], float)
        omega = np.asarray(shear_log["omega"], float)
        rate = np.interp(tl, st, np.abs(omega))
        torques = np.stack([np.asarray(shear_log["T_xlo_y"], float),
                            np.asarray(shear_log["T_xhi_y"], float)], -1)
        power = np.interp(tl, st, -np.sum(torques * omega[:, None], axis=-1))
    elif kind == "gravity":
        rate = np.zeros_like(tl)
        power = None
    else:
        rate = np.abs(ref.box_rates(wl) / ref.box_lengths(wl)).max(axis=-1)
        power = ref.wall_power(wl)
    with np.errstate(divide="ignore", invalid="ignore"):
        I = np.where(P > 0, rate * d / np.sqrt(np.abs(P) / rho_s), np.nan)
    w = _in(tl, window) & (rate > 0)
    out["inertial_number_max"] = float(np.nanmax(I[w])) if w.any() and np.isfinite(I[w]).any() else None
    out["inertial_number_median"] = float(np.nanmedian(I[w])) if w.any() and np.isfinite(I[w]).any() else None
    out["inertial_number"] = out["inertial_number_max"]
    if power is not None:
        end = window[1] if window is not None and window[1] is not None else tl[-1]
        m = tl <= end + 1e-9
        work = float(np.trapezoid(power[m], tl[m])) if m.sum() > 1 else 0.0
        out["wall_work_J"] = work
        out["kinetic_to_wall_work"] = (out["ke_max_J"] / work
                                       if out["ke_max_J"] is not None and work > 0 else None)
    elif zc is not None and total_mass is not None and gravity > 0:
        drop = float(zc[0] - np.min(zc))
        out["potential_released_J"] = total_mass * gravity * drop
        out["kinetic_to_potential"] = (float(ke[-1]) / out["potential_released_J"]
                                       if out["potential_released_J"] > 0 else None)
        out["ke_end_J"] = float(ke[-1])
        out["kinetic_to_wall_work"] = None
    return out
