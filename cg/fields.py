r"""Coarse-grained fields of one frame on one grid (thesis §2.4.2, Weinhart et al. 2012).

With φ_a = φ(x − X_a) and ψ_c the kernel integrated along contact c's segment:

* density ρ = Σ m φ_a, momentum p = Σ m V φ_a, velocity v = p/ρ,
  volume fraction Σ (4/3 π r³) φ_a;
* displacement u = Σ m U φ_a / ρ with U = X(t) − X(ref) (Eulerian, particles by id);
* contact stress σᶜ = −Σ_c f_c ⊗ l_c ψ_c (f on a from b, l = X_a − X_b, tension positive);
  a wall contact contributes along particle centre → contact point only and adds the
  boundary force density t_b = Σ f φ(x − c) (Weinhart 2012), so ∇·σ + t_b + ρg = 0
  in static equilibrium;
* kinetic stress σᵏ = −Σ m v′⊗v′ φ_a with v′ = V_a − v(x) (fluctuation about the field
  at the evaluation point, Goldhirsch 2010), i.e. −(Σ m V⊗V φ_a − ρ v⊗v);
* σ = σᶜ + σᵏ, P = −tr σ / 3;
* deformation gradient F_αβ = ∂u_α/∂x_β; the Zhang–Behringer–Goldhirsch double sum
  Σ_a Σ_b m_a m_b (U_a − U_b)_α ∂_β φ_a φ_b / ρ² equals ∂_β(ρu_α)/ρ − ρu_α ∂_β ρ / ρ²,
  which is evaluated in O(N) with analytic kernel gradients; ε = sym F;
* velocity gradient ∇v likewise from p and ρ; strain rate ε̇ = sym ∇v; power density
  S = σ : ε̇.

Where ρ ≤ 1e-12 · max(m) φ(0) (outside every particle's cutoff) the ratio fields
(velocity, displacement, gradients, kinetic stress, power) are NaN.

A periodic frame (any ``frame.periodic``, Lees–Edwards boxes included) is first unfolded
into the images of its particles and contact segments that reach the grid
(:mod:`cg.periodic`); the sums above then run over those images.
"""
from __future__ import annotations

import time as _time

import numpy as np

from . import _core, periodic
from .frame import Frame
from .grid import Grid
from .kernel import Gaussian, Kernel

# field name -> what it needs
ALL_FIELDS = (
    "density", "momentum", "velocity", "volume_fraction", "displacement",
    "contact_stress", "kinetic_stress", "stress", "pressure", "boundary_force",
    "deformation_gradient", "strain", "velocity_gradient", "strain_rate", "power_density",
)
GROUPS = {
    "mass": ("density", "momentum", "velocity", "volume_fraction"),
    "deformation": ("displacement", "deformation_gradient", "strain"),
    "stresses": ("contact_stress", "kinetic_stress", "stress", "pressure", "boundary_force"),
    "rates": ("velocity_gradient", "strain_rate", "power_density"),
}
_NEEDS_REFERENCE = {"displacement", "deformation_gradient", "strain"}
_NEEDS_GRADIENT = {"deformation_gradient", "strain", "velocity_gradient", "strain_rate", "power_density"}
RHO_FLOOR = 1e-12


class FieldSet(dict):
    """Named field arrays (indexed [i, j, k, ...] over ``grid.shape``) with their grid and metadata."""

    def __init__(self, grid, meta, *args, **kw):
        super().__init__(*args, **kw)
        self.grid = grid
        self.meta = meta


def default_kernel(frame: Frame, factor: float = 1.5) -> Gaussian:
    """Gaussian of width R = factor · d, d the mass-weighted mean diameter (thesis: R = 1.5 d)."""
    return Gaussian(factor * frame.mean_diameter())


def resolve_fields(fields, have_reference: bool, kernel: Kernel):
    """Expand group names and check what can be computed."""
    if fields is None:
        out = [f for f in ALL_FIELDS if have_reference or f not in _NEEDS_REFERENCE]
        if not kernel.has_gradient:
            out = [f for f in out if f not in _NEEDS_GRADIENT]
        return out
    if isinstance(fields, str):
        fields = [s.strip() for s in fields.split(",") if s.strip()]
    out = []
    for f in fields:
        for g in ((f,) if f in ALL_FIELDS else GROUPS.get(f, (f,))):
            if g not in ALL_FIELDS:
                raise ValueError(f"unknown field {g!r}; known: {', '.join(ALL_FIELDS)} "
                                 f"or groups {', '.join(GROUPS)}")
            if g in _NEEDS_REFERENCE and not have_reference:
                raise ValueError(f"field {g!r} needs a reference frame (displacement from X(0))")
            if g in _NEEDS_GRADIENT and not kernel.has_gradient:
                raise ValueError(f"field {g!r} needs kernel gradients; the {kernel.name} kernel has none")
            if g not in out:
                out.append(g)
    return out


def _sym(t):
    return 0.5 * (t + np.swapaxes(t, -1, -2))


def _ratio_grad(grad_q, q, rho, grad_rho):
    """∇(q/ρ) = ∇q/ρ − q ⊗ ∇ρ / ρ² (vector q: [..., α, β] = ∂_β (q_α/ρ))."""
    r = rho[..., None, None]
    return grad_q / r - q[..., :, None] * grad_rho[..., None, :] / (r * r)


def coarse_grain(frame: Frame, grid: Grid, kernel: Kernel | float | None = None,
                 reference: Frame | None = None, fields=None, timings: dict | None = None,
                 _mass_max: float | None = None) -> FieldSet:
    """Coarse-grained fields of ``frame`` at the voxel centres of ``grid``.

    ``kernel``: a :class:`~cg.kernel.Kernel`, a Gaussian width (float) or None
    (Gaussian, R = 1.5 d).  ``reference``: the frame displacements are measured
    from (needed for displacement and strain).  ``fields``: names or groups
    (``mass``, ``deformation``, ``stresses``, ``rates``); None means every field the
    inputs allow.  ``timings``, if a dict, receives wall seconds per loop.

    Returns a :class:`FieldSet` (a dict of arrays; scalars (nx, ny, nz),
    vectors (..., 3), tensors (..., 3, 3) with [..., α, β]).
    """
    if kernel is None:
        kernel = default_kernel(frame)
    elif not isinstance(kernel, Kernel):
        kernel = Gaussian(float(kernel))
    want = resolve_fields(fields, reference is not None, kernel)
    want_set = set(want)
    tm = timings if timings is not None else {}
    meta = _meta(frame, grid, kernel, reference, want)
    if any(frame.periodic):
        # the images within the cutoff of the grid, as a non-periodic frame; the density floor
        # stays the whole frame's
        t0 = _time.perf_counter()
        if _mass_max is None:
            _mass_max = float(frame.masses.max(initial=0.0))
        images, reference = periodic.unfold(frame, grid.bounds, kernel.cutoff, reference)
        meta.update(periodic.describe(frame, images))
        frame = images
        tm["periodic"] = _time.perf_counter() - t0

    need_rho = bool(want_set - {"contact_stress", "boundary_force"}) or "pressure" in want_set
    need_p = bool(want_set & {"momentum", "velocity", "kinetic_stress", "stress", "pressure",
                              "velocity_gradient", "strain_rate", "power_density"})
    need_u = bool(want_set & _NEEDS_REFERENCE)
    need_grad = bool(want_set & _NEEDS_GRADIENT)
    need_vf = "volume_fraction" in want_set
    need_kin = bool(want_set & {"kinetic_stress", "stress", "pressure", "power_density"})
    need_contacts = bool(want_set & {"contact_stress", "stress", "pressure", "power_density"})

    m = frame.masses
    V = frame.velocities
    out = FieldSet(grid, meta)

    # ---- particle loop: weights needing gradients first --------------------------
    cols, names = [], []
    if need_rho or need_p or need_u:
        cols.append(m[:, None]); names.append("m")
    if need_p:
        cols.append(m[:, None] * V); names.append("mV")
    if need_u:
        U = frame.displacements(reference)
        cols.append(m[:, None] * U); names.append("mU")
    ngrad = sum(c.shape[1] for c in cols) if need_grad else 0
    if need_vf:
        cols.append((4.0 / 3.0 * np.pi * frame.radii ** 3)[:, None]); names.append("vol")
    if need_kin:
        vv = np.einsum("ni,nj->nij", V, V)
        cols.append(m[:, None] * vv[:, [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]); names.append("mVV")
    slots, k = {}, 0
    for name, c in zip(names, cols):
        slots[name] = slice(k, k + c.shape[1]); k += c.shape[1]
    nq = k
    t0 = _time.perf_counter()
    if cols:
        W = np.ascontiguousarray(np.concatenate(cols, axis=1))
        A = _core.point_sums(frame.positions, W, ngrad, grid, kernel)
    tm["particles"] = _time.perf_counter() - t0

    def val(name):
        return A[..., slots[name]]

    def grad(name):  # [..., α, β] = ∂_β Σ w_α φ
        s = slots[name]
        g = A[..., nq + 3 * s.start: nq + 3 * s.stop]
        return g.reshape(*grid.shape, s.stop - s.start, 3)

    t0 = _time.perf_counter()
    rho = val("m")[..., 0].copy() if "m" in slots else None
    with np.errstate(invalid="ignore", divide="ignore"):
        if rho is not None:
            # a frame-level floor (not the grid's max), so that any block of a grid gives the
            # same answer as the whole grid
            mmax = float(frame.masses.max(initial=0.0)) if _mass_max is None else _mass_max
            floor = RHO_FLOOR * mmax * float(kernel.value(0.0))
            empty = rho <= floor
            rho_safe = np.where(empty, np.nan, rho)
        if "density" in want_set:
            out["density"] = rho
        if need_vf:
            out["volume_fraction"] = val("vol")[..., 0].copy()
        if need_p:
            p = val("mV")
            v = p / rho_safe[..., None]
            if "momentum" in want_set:
                out["momentum"] = p.copy()
            if "velocity" in want_set:
                out["velocity"] = v
        if need_u:
            rhou = val("mU")
            if "displacement" in want_set:
                out["displacement"] = rhou / rho_safe[..., None]
            if want_set & {"deformation_gradient", "strain"}:
                F = _ratio_grad(grad("mU"), rhou, rho_safe, grad("m")[..., 0, :])
                if "deformation_gradient" in want_set:
                    out["deformation_gradient"] = F
                if "strain" in want_set:
                    out["strain"] = _sym(F)
        if want_set & {"velocity_gradient", "strain_rate", "power_density"}:
            Lv = _ratio_grad(grad("mV"), p, rho_safe, grad("m")[..., 0, :])
            if "velocity_gradient" in want_set:
                out["velocity_gradient"] = Lv
            rate = _sym(Lv)
            if "strain_rate" in want_set:
                out["strain_rate"] = rate
        if need_kin:
            mvv6 = val("mVV")
            mvv = mvv6[..., [0, 3, 4, 3, 1, 5, 4, 5, 2]].reshape(*grid.shape, 3, 3)
            kin = -(mvv - rho_safe[..., None, None] * v[..., :, None] * v[..., None, :])
            # the fluctuation sum is zero where the field is empty, not undefined
            kin = np.where(empty[..., None, None], 0.0, kin)
    tm["derived"] = _time.perf_counter() - t0

    # ---- contact loop: pair branches and wall segments in one pass -------------------
    if need_contacts or "boundary_force" in want_set:
        t0 = _time.perf_counter()
        X = frame.positions
        lp = frame.branches()
        p0 = X[frame.pair_i] - lp
        fp = frame.pair_force
        if frame.n_wall_contacts:
            lw = X[frame.wall_particle] - frame.wall_point
            p0 = np.concatenate([p0, frame.wall_point])
            lp = np.concatenate([lp, lw])
            fp = np.concatenate([fp, frame.wall_force])
        if need_contacts:
            wt = -np.einsum("ni,nj->nij", fp, lp).reshape(-1, 9)
            sc = _core.segment_sums(p0, lp, wt, grid, kernel).reshape(*grid.shape, 3, 3)
            if "contact_stress" in want_set:
                out["contact_stress"] = sc
        tm["contacts"] = _time.perf_counter() - t0
        if "boundary_force" in want_set:
            t0 = _time.perf_counter()
            out["boundary_force"] = _core.point_sums(frame.wall_point, frame.wall_force, 0, grid, kernel)
            tm["boundary"] = _time.perf_counter() - t0

    t0 = _time.perf_counter()
    if need_kin and "kinetic_stress" in want_set:
        out["kinetic_stress"] = kin
    if want_set & {"stress", "pressure", "power_density"}:
        sigma = sc + kin
        if "stress" in want_set:
            out["stress"] = sigma
        if "pressure" in want_set:
            out["pressure"] = -np.trace(sigma, axis1=-2, axis2=-1) / 3.0
        if "power_density" in want_set:
            out["power_density"] = np.einsum("...ij,...ij->...", sigma, rate)
    tm["derived"] += _time.perf_counter() - t0
    return FieldSet(grid, out.meta, {f: out[f] for f in want})


def _meta(frame, grid, kernel, reference, fields):
    meta = dict(kernel.as_dict())
    meta.update(
        cutoff_over_width=kernel.cutoff / kernel.width,
        normalisation="truncated kernel normalised to integrate to 1",
        grid=grid.as_dict(),
        time=float(frame.time),
        step=int(frame.step),
        source=frame.source,
        reference_source=None if reference is None else reference.source,
        reference_step=None if reference is None else int(reference.step),
        n_particles=frame.n_particles,
        n_contacts=frame.n_contacts,
        n_wall_contacts=frame.n_wall_contacts,
        fields=list(fields),
        units="SI",
        stress_sign="tension positive: sigma = -sum f (x) l psi, P = -tr(sigma)/3",
        kinetic_stress="-sum m v' (x) v' phi, v' = V - v(x)",
        empty_voxels="NaN in ratio fields where density <= 1e-12 max(m) phi(0)",
    )
    return meta
