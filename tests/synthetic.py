"""Synthetic thesis tests with exact fields, for the analysis tests (tests/test_analysis.py).

Each builder returns the wall log (the columns of sims/liggghts/inc/dumps.in: plate centres,
wall velocities, forces ON the walls), the CG series written as .vti frames on the thesis'
slab grid (exactly what ``pipelines.run`` writes) and the analysis context.  The fields are
the exact continuum fields of the box as the walls define it — affine motion for the
compression tests, hydrostatic pressure for gravity, simple shear — so every metric has a
known answer, and a perturbation of one component has a known effect.
"""
from __future__ import annotations

import numpy as np

from cg.grid import Grid
from cg.vtk import SeriesWriter
from pipelines import analysis
from pipelines.config import TESTS

DT = 5e-5
WALLEVERY = 8
DUMPEVERY = 800
WALLS = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")


def ramp_distance(t, t_hold, t_ramp, v, t_stop):
    """Distance travelled with v(t) = v clip((t − t_hold)/t_ramp, 0, 1) (t < t_stop)."""
    t = np.minimum(np.asarray(t, float), t_stop)
    tau = t - t_hold
    return np.where(tau <= 0, 0.0, np.where(tau < t_ramp, v * tau**2 / (2 * t_ramp),
                                             v * (tau - 0.5 * t_ramp)))


def ramp_speed(t, t_hold, t_ramp, v, t_stop):
    t = np.asarray(t, float)
    return v * np.clip((t - t_hold) / t_ramp, 0.0, 1.0) * (t < t_stop)


def wall_log(t, lo, hi, vlo, vhi, p):
    """Wall log rows: lower/upper planes ``lo``, ``hi`` (n, 3), their velocities along their
    axis ``vlo``, ``vhi`` (n, 3) and the axis pressures ``p`` (n, 3) pushing them outwards."""
    t = np.asarray(t, float)
    L = hi - lo
    c = 0.5 * (lo + hi)
    A = np.stack([L[:, 1] * L[:, 2], L[:, 0] * L[:, 2], L[:, 0] * L[:, 1]], -1)
    log = {"time": t, "step": np.round(t / DT)}
    for w in WALLS:
        a = "xyz".index(w[0])
        up = w.endswith("hi")
        pos = c.copy()
        pos[:, a] = (hi if up else lo)[:, a]
        vel = np.zeros_like(c)
        vel[:, a] = (vhi if up else vlo)[:, a]
        force = np.zeros_like(c)
        force[:, a] = (1.0 if up else -1.0) * p[:, a] * A[:, a]
        for k, comp in enumerate("xyz"):
            log[f"{w}_{comp}"] = pos[:, k]
            log[f"{w}_v{comp}"] = vel[:, k]
            log[f"{w}_f{comp}"] = force[:, k]
    return log


def slab(center, L0, n=50):
    """The pipelines' slab grid ({n, 3, n}, xz-plane through the centre), here with a voxel
    that makes it 10 % wider than the box."""
    return Grid.slab(center, 1.1 * max(L0[0], L0[2]) / n, n=n, thickness=3, plane="xz")


def write_series(outdir, grid, times, steps, fields_at):
    """Frames ``fields_at(k, t, X) -> dict`` at voxel centres X (nx, ny, nz, 3) → .vti."""
    X = np.stack(np.meshgrid(*(grid.axis(a) for a in range(3)), indexing="ij"), -1)
    w = SeriesWriter(outdir, "cg", formats=("vti",), pvd_each_frame=False)
    for k, (t, s) in enumerate(zip(times, steps)):
        w.write(k, t, grid, fields_at(k, t, X), {"step": int(s)})
    w.close()
    return w


def _diag(d):
    """(..., 3) → (..., 3, 3) diagonal tensors."""
    out = np.zeros(d.shape + (3,))
    for i in range(3):
        out[..., i, i] = d[..., i]
    return out


def affine_fields(X, row, log, L0, c0, M, perturb=None):
    """Exact fields of a box deformed affinely from (c0, L0) to the log row's box, walls moving
    with the logged velocities and pushed by the logged pressures."""
    lo = np.array([log[f"{a}lo_{a}"][row] for a in "xyz"])
    hi = np.array([log[f"{a}hi_{a}"][row] for a in "xyz"])
    vlo = np.array([log[f"{a}lo_v{a}"][row] for a in "xyz"])
    vhi = np.array([log[f"{a}hi_v{a}"][row] for a in "xyz"])
    L, c = hi - lo, 0.5 * (lo + hi)
    Ldot, vc = vhi - vlo, 0.5 * (vhi + vlo)
    A = np.array([L[1] * L[2], L[0] * L[2], L[0] * L[1]])
    p = np.array([log[f"{a}hi_f{a}"][row] for a in "xyz"]) / A
    shp = X.shape[:-1]
    ones = np.ones(shp)
    f = {
        "density": M / np.prod(L) * ones,
        "displacement": (X - c) * (1.0 - L0 / L) + (c - c0),
        "velocity": vc + (X - c) * Ldot / L,
        "stress": _diag(np.broadcast_to(-p, shp + (3,)).copy()),
        "strain": _diag(np.broadcast_to(1.0 - L0 / L, shp + (3,)).copy()),
        "strain_rate": _diag(np.broadcast_to(Ldot / L, shp + (3,)).copy()),
    }
    if perturb:
        perturb(f)
    f["pressure"] = -np.trace(f["stress"], axis1=-2, axis2=-1) / 3.0
    f["power_density"] = np.einsum("...ij,...ij->...", f["stress"], f["strain_rate"])
    return f


def _context(name, log, grid, M, d, **kw):
    return analysis.Context(spec=TESTS[name], size="full", wall_log=log, total_mass=M,
                            mean_diameter=d, mean_radius=d / 2, width=0.75 * d * 2, grid=grid,
                            dt=DT, **kw)


# ---------------------------------------------------------------------------------------------
def iso(outdir, perturb=None, L0=(0.88, 0.9, 0.86), c0=(0.01, -0.02, 0.03), t_hold=0.5,
        t_ramp=0.1, vw=0.025, eps=0.03, t_post=0.1, M=1400.0, d=0.035):
    """Test (i): the six walls ramp to ``vw`` and stop at 3 % compression per axis."""
    L0, c0 = np.array(L0), np.array(c0)
    ts = t_hold + t_ramp / 2 + eps * L0 / (2 * vw)
    t_end = ts.max() + t_post
    t = np.arange(WALLEVERY, int(np.ceil(t_end / DT)) + 1, WALLEVERY) * DT
    s = np.stack([ramp_distance(t, t_hold, t_ramp, vw, ts[a]) for a in range(3)], -1)
    v = np.stack([ramp_speed(t, t_hold, t_ramp, vw, ts[a]) for a in range(3)], -1)
    lo, hi = c0 - L0 / 2 + s, c0 + L0 / 2 - s
    V0 = np.prod(L0)
    p = (1e3 + 2e6 * (1 - np.prod(hi - lo, -1) / V0))[:, None] * np.array([1.0, 1.02, 0.98])
    log = wall_log(t, lo, hi, v, -v, p)
    return _series("iso", outdir, log, L0, c0, M, d, perturb)


def triax(outdir, perturb=None, L0=(0.88, 0.9, 0.86), c0=(0.0, 0.0, 0.0), t_hold=0.5,
          t_ramp=0.1, vw=0.025, eps=0.1, t_post=0.1, v_side=0.002, M=1400.0, d=0.035):
    """Test (v): the z walls ramp to ``vw`` until 10 % axial strain; the side walls give way
    outwards at ``v_side`` from the start of the ramp (a servo's average)."""
    L0, c0 = np.array(L0), np.array(c0)
    tz = t_hold + t_ramp / 2 + eps * L0[2] / (2 * vw)
    t_end = tz + t_post
    t = np.arange(WALLEVERY, int(np.ceil(t_end / DT)) + 1, WALLEVERY) * DT
    sz = ramp_distance(t, t_hold, t_ramp, vw, tz)
    side = v_side * np.clip(np.minimum(t, tz) - t_hold, 0.0, None)
    s = np.stack([-side, -side, sz], -1)
    v = np.stack([-v_side * ((t >= t_hold) & (t < tz)), -v_side * ((t >= t_hold) & (t < tz)),
                  ramp_speed(t, t_hold, t_ramp, vw, tz)], -1)
    lo, hi = c0 - L0 / 2 + s, c0 + L0 / 2 - s
    q = 1e5 * (1 - (hi[:, 2] - lo[:, 2]) / L0[2])
    p = np.stack([np.full(t.size, 1e5), np.full(t.size, 1.01e5), 1e5 + 10 * q], -1)
    log = wall_log(t, lo, hi, v, -v, p)
    return _series("triax", outdir, log, L0, c0, M, d, perturb)


def _series(name, outdir, log, L0, c0, M, d, perturb):
    grid = slab(c0, L0)
    steps = np.arange(0, int(log["step"][-1]) + 1, DUMPEVERY)
    times = steps * DT
    from pipelines import references as ref
    rows = ref.rows_at_steps(log, steps)
    writer = write_series(outdir, grid, times, steps,
                          lambda k, t, X: affine_fields(X, rows[k], log, L0, c0, M, perturb))
    return _context(name, log, grid, M, d), writer


# ---------------------------------------------------------------------------------------------
def gravity(outdir, perturb=None, L0=(0.88, 0.88, 0.86), c0=(0.0, 0.0, 0.0), g=9.81,
            t_end=2.4, t_probe=2.0, settle=-0.012, M=1400.0, d=0.035, f_probe=0.05):
    """Tests (iii)/(iv): static side and bottom walls, the settled packing's hydrostatic
    pressure; the top wall, the probe, comes down from ``t_probe`` to the top of the packing,
    which has settled by ``settle`` (m) with u_z linear in height."""
    L0, c0 = np.array(L0), np.array(c0)
    t = np.arange(WALLEVERY, int(np.ceil(t_end / DT)) + 1, WALLEVERY) * DT
    z0_top = c0[2] + L0[2] / 2
    z_wall_end = z0_top + settle
    t_touch = t_probe + 0.5 * (t_end - t_probe)
    zhi = np.where(t < t_probe, z0_top, np.where(t < t_touch, z0_top + settle * (t - t_probe) /
                                                 (t_touch - t_probe), z_wall_end))
    vz = np.where((t >= t_probe) & (t < t_touch), settle / (t_touch - t_probe), 0.0)
    lo = np.tile(c0 - L0 / 2, (t.size, 1))
    hi = np.tile(c0 + L0 / 2, (t.size, 1))
    hi[:, 2] = zhi
    zlo = lo[0, 2]
    rho = M / (L0[0] * L0[1] * (z_wall_end - zlo))
    P_bot = rho * g * (z_wall_end - zlo)
    p = np.tile([0.4 * P_bot / 2, 0.4 * P_bot / 2, 0.0], (t.size, 1))
    vlo, vhi = np.zeros_like(lo), np.zeros_like(hi)
    vhi[:, 2] = vz
    log = wall_log(t, lo, hi, vlo, vhi, p)
    A_z = L0[0] * L0[1]
    log["zlo_fz"] = np.full(t.size, -P_bot * A_z)
    log["zhi_fz"] = np.where(t >= t_touch, f_probe, 0.0)
    grid = slab(c0, L0)
    steps = np.arange(0, int(log["step"][-1]) + 1, DUMPEVERY)
    r_mean = d / 2
    z_layer = z_wall_end - r_mean
    a = settle / (z_layer - zlo)          # u_z = a (z − zlo): the top layer moved by ``settle``
    p_top = f_probe / A_z

    def fields_at(k, tk, X):
        z = X[..., 2]
        P = p_top + rho * g * np.clip(z_wall_end - z, 0.0, None)
        f = {"density": np.full(z.shape, rho), "stress": _diag(np.stack([-P] * 3, -1)),
             "displacement": np.stack([0 * z, 0 * z, a * (z - zlo)], -1),
             "velocity": np.zeros(z.shape + (3,)), "strain": np.zeros(z.shape + (3, 3)),
             "strain_rate": np.zeros(z.shape + (3, 3))}
        f["strain"][..., 2, 2] = a
        if perturb:
            perturb(f)
        f["pressure"] = -np.trace(f["stress"], axis1=-2, axis2=-1) / 3.0
        f["power_density"] = np.zeros(z.shape)
        return f

    writer = write_series(outdir, grid, steps * DT, steps, fields_at)
    # particles: a column whose top sphere touches the probe at the end
    n = 20
    z_first = np.linspace(zlo + r_mean, z0_top - r_mean, n)
    first = {"positions": np.stack([np.zeros(n), np.zeros(n), z_first], -1),
             "radii": np.full(n, r_mean), "ids": np.arange(n)}
    # Lagrangian u_z = a_l (Z − zlo) with a_l/(1 + a_l) = a: the Eulerian field above
    a_l = a / (1.0 - a)
    last = {"positions": first["positions"] + np.stack([0 * z_first, 0 * z_first,
                                                        a_l * (z_first - zlo)], -1),
            "radii": first["radii"], "ids": first["ids"]}
    name = "gravity-cubic"
    ctx = _context(name, log, grid, M, d, gravity=g, first_particles=first, last_particles=last)
    return ctx, writer, {"rho": rho, "settle": settle, "z_layer": z_layer, "p_top": p_top,
                         "z_wall_end": z_wall_end}


# ---------------------------------------------------------------------------------------------
def shear(outdir, perturb=None, L0=(0.88, 0.9, 0.86), c0=(0.0, 0.0, 0.0), t_hold=0.5,
          t_ramp=0.25, omega=0.05, theta_max=np.radians(3.0), t_post=0.1, tau=2e3, p=1e5,
          M=1400.0, d=0.035):
    """Test (vi): the x walls rotate about y by θ(t) (ω ramps to ``omega``, stops at
    ``theta_max``); the box is simple-sheared, u_x = tan θ (z − z_c), with a shear stress τ."""
    L0, c0 = np.array(L0), np.array(c0)
    t_stop = t_hold + t_ramp / 2 + theta_max / omega
    t_end = t_stop + t_post
    t = np.arange(WALLEVERY, int(np.ceil(t_end / DT)) + 1, WALLEVERY) * DT
    theta = ramp_distance(t, t_hold, t_ramp, omega, t_stop)
    om = ramp_speed(t, t_hold, t_ramp, omega, t_stop)
    lo = np.tile(c0 - L0 / 2, (t.size, 1))
    hi = np.tile(c0 + L0 / 2, (t.size, 1))
    z0 = np.zeros_like(lo)
    log = wall_log(t, lo, hi, z0, z0, np.full((t.size, 3), p))
    V = np.prod(L0)
    erate_xz = 0.5 * om / np.cos(theta) ** 2
    S = 2 * tau * erate_xz - 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        T = np.where(om > 0, -S * V / (2 * om), 0.0)
    shear_log = {"time": t, "step": np.round(t / DT), "theta": theta, "omega": om,
                 "T_xlo_y": T, "T_xhi_y": T}
    grid = slab(c0, L0)
    steps = np.arange(0, int(log["step"][-1]) + 1, DUMPEVERY)
    from pipelines import references as ref
    rows = ref.rows_at_steps(shear_log, steps)

    def fields_at(k, tk, X):
        r = rows[k]
        th, w = theta[r], om[r]
        shp = X.shape[:-1]
        f = {"density": np.full(shp, M / V), "displacement": np.zeros(shp + (3,)),
             "velocity": np.zeros(shp + (3,)), "stress": _diag(np.full(shp + (3,), -p)),
             "strain": np.zeros(shp + (3, 3)), "strain_rate": np.zeros(shp + (3, 3))}
        f["displacement"][..., 0] = np.tan(th) * (X[..., 2] - c0[2])
        f["velocity"][..., 0] = w / np.cos(th) ** 2 * (X[..., 2] - c0[2])
        f["stress"][..., 0, 2] = f["stress"][..., 2, 0] = tau
        f["strain"][..., 0, 2] = f["strain"][..., 2, 0] = 0.5 * np.tan(th)
        f["strain_rate"][..., 0, 2] = f["strain_rate"][..., 2, 0] = 0.5 * w / np.cos(th) ** 2
        if perturb:
            perturb(f)
        f["pressure"] = -np.trace(f["stress"], axis1=-2, axis2=-1) / 3.0
        f["power_density"] = np.einsum("...ij,...ij->...", f["stress"], f["strain_rate"])
        return f

    writer = write_series(outdir, grid, steps * DT, steps, fields_at)
    ctx = _context("shear", log, grid, M, d, shear_log=shear_log)
    return ctx, writer
