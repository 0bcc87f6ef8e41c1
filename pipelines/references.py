r"""Engine references: what the coarse-grained fields are compared with (thesis §4.1.1, A.1, A.4).

Everything here is a pure function of the engine's wall log (``cg.io.read_wall_log``: columns
``time step`` and, per wall ``W`` in ``xlo xhi ylo yhi zlo zhi``, ``W_x W_y W_z`` (plate centre,
its normal coordinate is the wall plane), ``W_vx W_vy W_vz`` (wall velocity) and
``W_fx W_fy W_fz`` (force **on the wall from the particles**)) or of a few scalars, so they
can be unit-tested on synthetic logs.  Arrays run over the log rows.

Sign conventions are the ``cg`` ones: stress tension-positive, P = −tr σ / 3 > 0 in
compression, strain positive in extension, power density S = σ : ε̇ > 0 when the walls put
energy into the packing (compression: σ < 0, ε̇ < 0).

Strain definitions (both are returned where it matters, see :func:`normal_strains`):

* ``"thesis"``: ΔL/L with L the *initial* length, ΔV/V with V the *initial* volume (thesis
  Eq. (7) and A.1: "ΔL/L ≡ (L' − L)/L", L the undeformed edge; tr ε = ΔV/V).
* ``"eulerian"``: (L − L0)/L with L the *current* length.  This is what an Eulerian
  displacement gradient ∂u/∂x (u = x − X, differentiated in the current configuration, as
  ``cg`` does) gives exactly for an affine deformation of the box; it differs from the thesis
  definition at second order (3 % compression: 3.09 % vs 3.00 %).
"""
from __future__ import annotations

import numpy as np
from numba import njit

WALLS = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")
AXIS_OF_WALL = {"xlo": 0, "xhi": 0, "ylo": 1, "yhi": 1, "zlo": 2, "zhi": 2}
_C = "xyz"


def _col(log, name):
    try:
        return np.asarray(log[name], dtype=float)
    except KeyError:
        raise KeyError(f"wall log has no column {name!r} (columns: {' '.join(log)})") from None


# ---------------------------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------------------------
def wall_planes(log) -> np.ndarray:
    """(n, 3, 2) lower/upper wall plane per axis: [[xlo_x, xhi_x], [ylo_y, yhi_y], [zlo_z, zhi_z]]."""
    lo = np.stack([_col(log, f"{w}_{_C[a]}") for w, a in (("xlo", 0), ("ylo", 1), ("zlo", 2))], -1)
    hi = np.stack([_col(log, f"{w}_{_C[a]}") for w, a in (("xhi", 0), ("yhi", 1), ("zhi", 2))], -1)
    return np.stack([lo, hi], axis=-1)


def box_lengths(log) -> np.ndarray:
    """(n, 3) edge lengths L_x, L_y, L_z between the opposite wall planes."""
    p = wall_planes(log)
    return p[..., 1] - p[..., 0]


def box_center(log) -> np.ndarray:
    """(n, 3) centre of the wall box."""
    p = wall_planes(log)
    return 0.5 * (p[..., 0] + p[..., 1])


def box_volume(log) -> np.ndarray:
    """(n,) wall-bounded volume V = L_x L_y L_z.

    Also right for the shear test: two parallel x walls tilted by the same angle about axes
    through their centres cut every horizontal plane in a strip of the same width L_x."""
    return np.prod(box_lengths(log), axis=-1)


def face_areas(log) -> np.ndarray:
    """(n, 3) area of the faces normal to x, y, z: (L_y L_z, L_x L_z, L_x L_y)."""
    L = box_lengths(log)
    return np.stack([L[:, 1] * L[:, 2], L[:, 0] * L[:, 2], L[:, 0] * L[:, 1]], axis=-1)


def box_rates(log) -> np.ndarray:
    """(n, 3) dL/dt per axis from the logged wall velocities: xhi_vx − xlo_vx, …"""
    return np.stack([_col(log, f"{_C[a]}hi_v{_C[a]}") - _col(log, f"{_C[a]}lo_v{_C[a]}")
                     for a in range(3)], axis=-1)


def center_velocity(log) -> np.ndarray:
    """(n, 3) velocity of the box centre: (xlo_vx + xhi_vx)/2, …"""
    return np.stack([0.5 * (_col(log, f"{_C[a]}hi_v{_C[a]}") + _col(log, f"{_C[a]}lo_v{_C[a]}"))
                     for a in range(3)], axis=-1)


# ---------------------------------------------------------------------------------------------
# forces, pressure, density
# ---------------------------------------------------------------------------------------------
def wall_normal_forces(log) -> np.ndarray:
    """(n, 6) compressive normal force on each wall (N, positive when the packing pushes it
    outwards), order xlo xhi ylo yhi zlo zhi: −xlo_fx, +xhi_fx, −ylo_fy, …"""
    out = []
    for w in WALLS:
        a = AXIS_OF_WALL[w]
        f = _col(log, f"{w}_f{_C[a]}")
        out.append(-f if w.endswith("lo") else f)
    return np.stack(out, axis=-1)


def wall_pressures(log) -> np.ndarray:
    """(n, 6) wall pressures F_n / face area (Pa), order xlo xhi ylo yhi zlo zhi."""
    A = face_areas(log)
    return wall_normal_forces(log) / np.repeat(A, 2, axis=-1)


def axis_pressures(log) -> np.ndarray:
    """(n, 3) mean wall pressure per axis, (p_lo + p_hi)/2 = −σ_ii of the box (Love–Weber)."""
    p = wall_pressures(log)
    return 0.5 * (p[:, 0::2] + p[:, 1::2])


def pressure(log) -> np.ndarray:
    """P_ref (thesis A.4.1): the sum of the six wall normal forces over the total wall area."""
    A = face_areas(log)
    return wall_normal_forces(log).sum(-1) / (2.0 * A.sum(-1))


def mean_stress(log) -> np.ndarray:
    """(p_x + p_y + p_z)/3 = −tr σ_box / 3 (equals :func:`pressure` for a cube)."""
    return axis_pressures(log).mean(-1)


def density(log, total_mass) -> np.ndarray:
    """ρ_ref = M / V (total particle mass over the wall-bounded volume)."""
    return float(total_mass) / box_volume(log)


#: points per sphere diameter of the lattice that measures the part inside a box of the spheres
#: that cross two or more of its faces (midpoint rule, unbiased, error < 1.5 % of such a sphere)
BOX_LATTICE_N = 24


def _unit_ball_lattice(n=BOX_LATTICE_N):
    u = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    p = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
    return p[(p * p).sum(1) <= 1.0]


@njit(cache=True)
def _lattice_shares(x, r, pts, lo, hi):
    """Share of each sphere's lattice points x + r·p inside [lo, hi] (count / points, the
    numbers numpy's mean of the same comparisons gives)."""
    out = np.empty(x.shape[0])
    for s in range(x.shape[0]):
        k = 0
        for q in range(pts.shape[0]):
            inside = True
            for a in range(3):
                v = x[s, a] + r[s] * pts[q, a]
                if v < lo[a] or v > hi[a]:
                    inside = False
                    break
            if inside:
                k += 1
        out[s] = k / pts.shape[0]
    return out


def mass_in_box(positions, radii, masses, lo, hi, n=BOX_LATTICE_N, chunk=64):
    """Mass of the spheres' material inside the box [lo, hi]: each sphere's mass times the share
    of its volume inside.  Wholly inside: 1; wholly outside: 0; cut by one face: the cap,
    h² (3r − h) / (4 r³) for the height h inside (exact); cut by two or more faces (near an
    edge of the box): measured on a lattice of ``n`` points per diameter.  The exact density
    of a region, for comparing the CG density like with like in region."""
    x = np.asarray(positions, float).reshape(-1, 3)
    r = np.asarray(radii, float).reshape(-1)
    m = np.asarray(masses, float).reshape(-1)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    below, above = x - r[:, None] < lo, x + r[:, None] > hi          # crosses the lo / hi face
    outside = np.any((x + r[:, None] <= lo) | (x - r[:, None] >= hi), axis=1)
    ncut = below.sum(1) + above.sum(1)
    total = float(m[~outside & (ncut == 0)].sum())
    one = np.flatnonzero(~outside & (ncut == 1))
    if one.size:
        b, a = below[one], above[one]
        h = np.where(b, x[one] + r[one, None] - lo, 0.0).sum(1) + np.where(a, hi - (x[one] - r[one, None]), 0.0).sum(1)
        ro = r[one]
        total += float(np.dot(m[one], h * h * (3 * ro - h) / (4 * ro**3)))
    many = np.flatnonzero(~outside & (ncut >= 2))
    pts = _unit_ball_lattice(n)
    share = _lattice_shares(x[many], r[many], pts, lo, hi)
    for k in range(0, many.size, chunk):        # summed by chunks, as the numbers always were
        total += float(np.dot(m[many[k:k + chunk]], share[k:k + chunk]))
    return total


# ---------------------------------------------------------------------------------------------
# strain, strain rate, power
# ---------------------------------------------------------------------------------------------
def normal_strains(log, L0=None, definition="thesis") -> np.ndarray:
    """(n, 3) normal strains ε_ii of the box from the wall planes.

    ``thesis``: (L − L0)/L0 (Eq. 13b, L the undeformed length); ``eulerian``: (L − L0)/L.
    ``L0`` defaults to the first log row."""
    L = box_lengths(log)
    L0 = L[0] if L0 is None else np.asarray(L0, float)
    if definition == "thesis":
        return (L - L0) / L0
    if definition == "eulerian":
        return (L - L0) / L
    raise ValueError(f"definition must be 'thesis' or 'eulerian', not {definition!r}")


def volume_strain(log, V0=None, L0=None, definition="thesis") -> np.ndarray:
    """tr ε_ref of the box.

    ``thesis``: ΔV/V0 = (V − V0)/V0 (Eq. 7 with the undeformed volume, as in A.1 Eq. 14);
    ``eulerian``: Σ_i (L_i − L0_i)/L_i, the trace of the Eulerian gradient of the affine
    displacement field (what ``cg`` measures for an affine deformation).  V0, L0 default to the
    first log row."""
    if definition == "thesis":
        V = box_volume(log)
        V0 = V[0] if V0 is None else float(V0)
        return (V - V0) / V0
    return normal_strains(log, L0, "eulerian").sum(-1)


def volume_strain_rate(log) -> np.ndarray:
    """tr ε̇_ref = V̇ / V = Σ_i L̇_i / L_i from the logged wall velocities.

    For a box deforming affinely the velocity field is v_i = v_c,i + L̇_i/L_i (x_i − c_i), so
    this is exactly tr(sym ∇v).  (The thesis, A.4.2, reconstructs it from the final volume
    strain with an assumed speed profile: :func:`volume_strain_rate_a42`.)"""
    return (box_rates(log) / box_lengths(log)).sum(-1)


def normal_strain_rates(log) -> np.ndarray:
    """(n, 3) ε̇_ii = L̇_i / L_i."""
    return box_rates(log) / box_lengths(log)


def volume_strain_rate_a42(t, t_hold, t_ramp, t_end, tr_eps_end):
    """Thesis A.4.2: tr ε̇_est(t) = 0 (t < t_hold), K (t − t_hold) (ramp), K t_ramp (constant
    speed, until t_end), with K fixed by ∫_0^t_end tr ε̇_est dt = tr ε_AGX(t_end):
    K = tr_eps_end / (t_ramp²/2 + t_ramp (t_end − t_hold − t_ramp))."""
    t = np.asarray(t, float)
    K = tr_eps_end / (0.5 * t_ramp ** 2 + t_ramp * (t_end - t_hold - t_ramp))
    out = np.where(t < t_hold, 0.0, np.where(t < t_hold + t_ramp, K * (t - t_hold), K * t_ramp))
    return np.where(t > t_end, 0.0, out)


def wall_power(log) -> np.ndarray:
    """(n,) power the walls put into the packing, P_in = −Σ_walls F_on_wall · v_wall (W).

    The walls here move with prescribed velocities (no motor inertia), so the thesis' ΔE_kin
    term of A.4.3 is zero."""
    tot = 0.0
    for w in WALLS:
        for c in _C:
            tot = tot - _col(log, f"{w}_f{c}") * _col(log, f"{w}_v{c}")
    return tot


def power_density(log) -> np.ndarray:
    """S_ref = P_in / V (thesis A.4.3, in the cg sign convention: > 0 = energy into the sample)."""
    return wall_power(log) / box_volume(log)


def rotation_power_density(torque_y, omega, volume) -> np.ndarray:
    """S_ref for walls rotating about y: −Σ T_y ω / V (torques on the walls from the particles)."""
    return -np.sum(np.atleast_2d(torque_y) * np.atleast_1d(omega)[..., None], axis=-1) / volume


# ---------------------------------------------------------------------------------------------
# analytic fields (A.1, Eqs. 11, 12) and the hydrostatic pressure (Eq. 15)
# ---------------------------------------------------------------------------------------------
def affine_displacement(x, c0, L0, c, L):
    """Eulerian displacement u(x) = x − X(x) of a box deformed affinely from (centre c0, edge L0)
    to (c, L) along one axis: X = c0 + (x − c) L0/L, u = (x − c)(1 − L0/L) + (c − c0).

    To first order in the strain this is Eq. (11a/b): u_x = (ΔL/L) x."""
    x = np.asarray(x, float)
    return (x - c) * (1.0 - L0 / L) + (c - c0)


def affine_velocity(x, c, L, v_c, L_dot):
    """Velocity of the same affine motion (Eq. 12a/b with the walls' actual speed):
    v(x) = v_c + (x − c) L̇/L."""
    x = np.asarray(x, float)
    return v_c + (x - c) * L_dot / L


def eq11a_displacement(x, strain_end, t, t_end):
    """Eq. (11a) literally: u_x = (ΔL/L)(t/t_end) x (x from the sample centre)."""
    return strain_end * (t / t_end) * np.asarray(x, float)


def shear_strain_xz(theta):
    """ε_xz of simple shear by the angle θ: u_x = tan θ (z − z_c), ε_xz = ½ ∂u_x/∂z = ½ tan θ.

    (Eq. 13c prints a factor L/2 in front of tan θ; that is not dimensionless and is read here
    as the ½ of the symmetric part.)"""
    return 0.5 * np.tan(theta)


def shear_displacement_x(z, z_c, theta):
    """Eq. (11c) as the shear of the side walls: u_x = tan θ (z − z_c)."""
    return np.tan(theta) * (np.asarray(z, float) - z_c)


def hydrostatic_pressure(z, rho, g, z_top, p_top=0.0):
    """Eq. (15): P(z) = p_top + ρ g (z_top − z) below the surface z_top (p_top above it)."""
    z = np.asarray(z, float)
    return p_top + rho * g * np.clip(z_top - z, 0.0, None)


# ---------------------------------------------------------------------------------------------
# log helpers
# ---------------------------------------------------------------------------------------------
def rows_at_steps(log, steps) -> np.ndarray:
    """Index of the log row for each dump step: the row with that step, else the nearest one
    (the log starts at step WALLEVERY; the walls are static at step 0)."""
    s = np.asarray(log["step"], float)
    steps = np.atleast_1d(np.asarray(steps, float))
    k = np.searchsorted(s, steps)
    k = np.clip(k, 0, s.size - 1)
    km = np.clip(k - 1, 0, s.size - 1)
    better = np.abs(s[km] - steps) < np.abs(s[k] - steps)
    return np.where(better, km, k)


def motion_phases(log, walls=WALLS, rtol=1e-6):
    """Times of the wall-motion phases from the logged speeds of ``walls``.

    Returns dict: ``t_start`` (first row with a moving wall), ``t_full`` (first row where the
    speed reaches its maximum: end of the acceleration phase), ``t_first_stop`` (first row after
    ``t_full`` where some wall of the set is no longer at full speed), ``t_stop`` (first row at rest
    after the last moving one), ``v_max``.  Times are None when no wall moves."""
    t = _col(log, "time")
    sp = np.stack([np.abs(_col(log, f"{w}_v{_C[AXIS_OF_WALL[w]]}")) for w in walls], -1)
    vmax = float(sp.max()) if sp.size else 0.0
    if vmax <= 0:
        return {"t_start": None, "t_full": None, "t_first_stop": None, "t_stop": None, "v_max": 0.0}
    moving = sp.max(-1) > rtol * vmax
    full_each = sp >= (1 - rtol) * vmax
    k_full = int(np.argmax(full_each.all(-1))) if full_each.all(-1).any() else int(np.argmax(full_each.any(-1)))
    after = ~full_each.all(-1)
    after[: k_full + 1] = False
    k_first_stop = int(np.argmax(after)) if after.any() else t.size - 1
    k_stop = min(int(np.nonzero(moving)[0][-1]) + 1, t.size - 1)   # first row at rest
    return {"t_start": float(t[int(np.argmax(moving))]), "t_full": float(t[k_full]),
            "t_first_stop": float(t[k_first_stop]), "t_stop": float(t[k_stop]), "v_max": vmax}
