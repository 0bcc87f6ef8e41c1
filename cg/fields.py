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

from . import _core, derived as _derived, field_registry as _reg, periodic
from .domain import Domain
from .frame import Frame
from .grid import Grid
from .kernel import AveragedGaussian, Gaussian, Kernel

# the field table (names, groups, what each needs) lives in cg.field_registry; the names below
# are its entries at import time (the functions here ask the registry itself)
ALL_FIELDS = _reg.names("core")
#: fields derived from those (cg.derived); computed only when asked for
DERIVED_FIELDS = _reg.names("derived")
#: fields with loops of their own (extensions of the registry, e.g. cg.rotation)
EXTENSION_FIELDS = _reg.names("extension")
GROUPS = _reg.groups()
_NEEDS_REFERENCE = _reg.requiring("reference")
_NEEDS_GRADIENT = _reg.requiring("gradient")
RHO_FLOOR = 1e-12
# fields that are kernel sums (0 outside the domain); the others are ratios (NaN outside)
SUM_FIELDS = frozenset(n for n, f in _reg.FIELDS.items() if f.kind == "sum")
BOUNDARY_MODES = ("none", "renormalise", "linear")
STDERR_FIELDS = tuple(n for n, f in _reg.FIELDS.items() if f.stderr)
# the linear fit is refused (NaN) where det C < FIT_DET_FLOOR · R⁶ (C: the kernel-weighted
# covariance of the particle offsets; a full kernel has det C = (R²/g_s)³ = 0.77 R⁶)
FIT_DET_FLOOR = 1e-8


class FieldSet(dict):
    """Named field arrays (indexed [i, j, k, ...] over ``grid.shape``) with their grid and metadata."""

    def __init__(self, grid, meta, *args, **kw):
        super().__init__(*args, **kw)
        self.grid = grid
        self.meta = meta

    def to_xarray(self):
        """The fields as an xarray Dataset (dims x, y, z and component/row/column; units and
        the metadata as attributes; see :mod:`cg.netcdf`)."""
        from .netcdf import to_xarray

        return to_xarray(self.grid, dict(self), self.meta)


def default_kernel(frame: Frame, factor: float = 1.5) -> Gaussian:
    """Gaussian of width R = factor · d, d the mass-weighted mean diameter (thesis: R = 1.5 d)."""
    return Gaussian(factor * frame.mean_diameter())


def resolve_fields(fields, have_reference: bool, kernel: Kernel):
    """Expand group names and check what can be computed."""
    if fields is None:
        out = [f for f in _reg.names("core") if have_reference or f not in _reg.requiring("reference")]
        if not kernel.has_gradient:
            out = [f for f in out if f not in _reg.requiring("gradient")]
        return out
    if isinstance(fields, str):
        fields = [s.strip() for s in fields.split(",") if s.strip()]
    out = []
    known, groups = _reg.names(), _reg.groups()
    for f in fields:
        for g in ((f,) if f in known else groups.get(f, (f,))):
            if g not in known:
                raise ValueError(f"unknown field {g!r}; known: {', '.join(known)} "
                                 f"or groups {', '.join(groups)}")
            if g in _reg.requiring("reference") and not have_reference:
                raise ValueError(f"field {g!r} needs a reference frame (displacement from X(0))")
            if g in _reg.requiring("gradient") and not kernel.has_gradient:
                raise ValueError(f"field {g!r} needs kernel gradients; the {kernel.name} kernel has none")
            if g not in out:
                out.append(g)
    return out


def _sym(t):
    return 0.5 * (t + np.swapaxes(t, -1, -2))


def power_density(stress, strain_rate):
    """S = σ : ε̇ voxel by voxel (the ``power_density`` field; σ = σᶜ + σᵏ)."""
    return np.einsum("...ij,...ij->...", stress, strain_rate)


def _ratio_grad(grad_q, q, rho, grad_rho):
    """∇(q/ρ) = ∇q/ρ − q ⊗ ∇ρ / ρ² (vector q: [..., α, β] = ∂_β (q_α/ρ))."""
    r = rho[..., None, None]
    return grad_q / r - q[..., :, None] * grad_rho[..., None, :] / (r * r)


def coarse_grain(frame: Frame, grid: Grid, kernel: Kernel | float | None = None,
                 reference: Frame | None = None, fields=None, timings: dict | None = None,
                 domain=None, boundary: str = "none", stderr: bool = False,
                 coordinates: str = "xyz", description: str = "eulerian",
                 _mass_max: float | None = None) -> FieldSet:
    """Coarse-grained fields of ``frame`` at the voxel centres of ``grid``.

    ``kernel``: a :class:`~cg.kernel.Kernel`, a Gaussian width (float) or None
    (Gaussian, R = 1.5 d).  ``reference``: the frame displacements are measured
    from (needed for displacement and strain).  ``fields``: names or groups
    (``mass``, ``deformation``, ``stresses``, ``rates``); None means every field the
    inputs allow.  ``timings``, if a dict, receives wall seconds per loop.

    ``domain``: the material domain (:class:`cg.domain.Domain`, a box
    ``(xlo, xhi, ylo, yhi, zlo, zhi)``, ``"xlo,…,zhi"`` or ``"walls"`` for the planes of
    ``frame.walls``).  Voxels outside it are 0 in the sum fields (density, momentum, volume
    fraction, stresses, pressure, boundary force) and NaN in the ratio fields; the FieldSet
    gains ``mask`` (uint8: 1 inside, 0 outside).  ``boundary``: ``"none"`` (default),
    ``"renormalise"`` or ``"linear"`` (Gaussian kernel and a domain needed; see
    :func:`_boundary_corrections`).  ``stderr``: also return ``<field>_stderr`` for density,
    velocity, displacement, contact stress, stress, strain and strain rate (see
    :func:`_fits_and_errors`); the fields themselves do not change.  With the defaults the
    result is bit for bit that of a call without these arguments.

    ``coordinates``: the axes the fields depend on, ``"xyz"`` (default) or fewer, e.g.
    ``"z"`` or ``"xz"`` (MercuryCG's averaged coordinates): the kernel is integrated
    analytically over the other axes (:class:`cg.kernel.AveragedGaussian`) and the sums are
    divided by the sample's extent along them, which is the grid's single cell along each
    averaged axis (:meth:`cg.grid.Grid.averaged`).  Particles count when their centre lies in
    that extent, contacts when their branch midpoint does; each field is then the mean over
    the extent of the 3-D field of those particles.  Gaussian kernel; ``boundary='linear'``
    is not available (the fit would be along the kept axes only).

    ``description``: ``"eulerian"`` (default: kernels at the current positions, gradients
    ∂/∂x; ``deformation_gradient`` holds the displacement gradient ∂u/∂x) or
    ``"lagrangian"`` (kernels at the reference positions X_a of ``reference``, grid in the
    reference configuration, gradients ∂/∂X: ``deformation_gradient`` is F = ∂x/∂X =
    I + ∂u/∂X and ``strain`` = sym(∂u/∂X), so a homogeneous stretch gives ε_ii =
    (L − L0)/L0 and det F − 1 = ΔV/V0).  The Lagrangian description gives the mass,
    displacement and rate fields (density is then the reference density); stresses,
    pressure, boundary force and power are Eulerian only.

    Returns a :class:`FieldSet` (a dict of arrays; scalars (nx, ny, nz),
    vectors (..., 3), tensors (..., 3, 3) with [..., α, β]).
    """
    if kernel is None:
        kernel = default_kernel(frame)
    elif not isinstance(kernel, Kernel):
        kernel = Gaussian(float(kernel))
    want = resolve_fields(fields, reference is not None, kernel)
    dwant = [f for f in want if _reg.get(f).compute == "derived"]
    xwant = [f for f in want if _reg.get(f).compute not in ("core", "derived")]
    need_fabric = "fabric" in _reg.sums_of(dwant)
    want_set = {f for f in want if _reg.get(f).compute == "core"}
    for f in dwant:
        want_set.update(_reg.get(f).from_fields)
    kept, averaged = parse_coordinates(coordinates)
    description = _check_description(description)
    if description == "lagrangian":
        if reference is None:
            raise ValueError("description='lagrangian' needs a reference frame (the kernels sit "
                             "at the reference positions)")
        bad = [f for f in want if f in _reg.requiring("eulerian")]
        if bad:
            raise ValueError(f"{', '.join(bad)}: Eulerian fields only (the current "
                             "configuration); ask for them with description='eulerian'")
        frame, reference = _lagrangian_frames(frame, reference)
    tm = timings if timings is not None else {}
    boundary = _check_boundary(boundary)
    dom = Domain.resolve(domain, frame)
    if boundary != "none":
        if dom is None:
            raise ValueError(f"boundary={boundary!r} needs a domain (domain=(xlo, xhi, ylo, yhi, "
                             "zlo, zhi) or 'walls')")
        if not isinstance(kernel, Gaussian):
            raise ValueError(f"boundary={boundary!r} is implemented for the Gaussian kernel only, "
                             f"not {kernel.name}")
    ck = kernel                   # the kernel of the compiled loops
    if averaged:
        if not isinstance(kernel, Gaussian):
            raise ValueError(f"coordinates={coordinates!r}: averaged coordinates need the "
                             f"Gaussian kernel, not {kernel.name}")
        flat = [a for a in averaged if grid.shape[a] != 1]
        if flat:
            raise ValueError(f"coordinates={coordinates!r}: the grid must have one cell along "
                             f"each averaged axis (the sample's extent), not {grid.shape} "
                             "(see Grid.averaged)")
        span = grid.bounds[averaged]
        ck = AveragedGaussian(kernel, len(kept), float(np.prod(span[:, 1] - span[:, 0])))
        if dom is not None:       # the kernel is integrated across the whole extent there
            b = dom.bounds.copy()
            b[averaged] = [-np.inf, np.inf]
            dom = Domain(b, source=dom.source)
    stderr = bool(stderr)
    meta = _meta(frame, grid, kernel, reference, want)
    if dom is not None or boundary != "none" or stderr:
        meta.update(_option_meta(dom, boundary, stderr, frame))
    if averaged:
        meta.update(coordinates="".join("xyz"[a] for a in kept),
                    averaged_extent=[[float(v) for v in row] for row in span],
                    averaged_note=("kernel integrated analytically over the averaged axes and "
                                   "divided by the extent; particles with centres, contacts "
                                   "with branch midpoints inside it"))
    if description == "lagrangian":
        meta.update(description="lagrangian", description_note=(
            "kernels at the reference positions X; gradients d/dX; deformation_gradient "
            "F = I + du/dX, strain = sym(du/dX)"))
    frame_in = frame          # extensions unfold periodic frames themselves (their own columns)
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

    sums = _reg.sums_of(want_set)           # the kernel sums the registry says they need
    need_rho, need_p, need_u = "m" in sums, "mV" in sums, "mU" in sums
    need_grad, need_vf, need_kin = "grad" in sums, "vol" in sums, "mVV" in sums
    need_contacts, need_walls = "contacts" in sums, "walls" in sums
    corr = boundary != "none"
    lin = boundary == "linear"
    se = _stderr_wanted(set(want)) if stderr else set()
    fit_v = lin and bool(want_set & {"velocity", "velocity_gradient", "strain_rate", "power_density"})
    fit_u = lin and bool(want_set & {"displacement", "deformation_gradient", "strain"})
    afit = {}                      # averaged coordinates: the fit of cg.averaged instead
    if averaged and lin:
        afit = {c: on for c, on in (("mV", fit_v), ("mU", fit_u)) if on}
        fit_v = fit_u = False
    tb_corr = corr and "boundary_force" in want_set
    if tb_corr:               # t̃_b needs σ̃ᶜ and Σ m V⊗V φ (see _boundary_corrections)
        need_rho = need_p = True
        need_contacts = True
    se_v = bool(se & {"velocity_stderr", "strain_rate_stderr"})
    se_u = bool(se & {"displacement_stderr", "strain_stderr"})
    need_grad_loop = need_grad or fit_v or fit_u or bool(se & {"strain_stderr", "strain_rate_stderr"})
    if se_v or se_u or "density_stderr" in se:
        need_rho = True
    need_vv = need_kin or tb_corr
    need_mom = fit_v or fit_u
    need_sq = bool(se - {"stress_stderr", "contact_stress_stderr"})
    need_cse = bool(se & {"stress_stderr", "contact_stress_stderr"})
    if need_cse:
        need_contacts = True

    m = frame.masses
    V = frame.velocities
    out = FieldSet(grid, meta)

    # ---- contact loop: pair branches and wall segments in one pass -------------------
    # (before the particle loop: its transient arrays then meet only the frame in memory,
    # not the particle sums and the fields derived from them)
    fabric_sums = None
    if need_fabric:
        t0 = _time.perf_counter()
        fabric_sums = _fabric_sums(frame, grid, ck, averaged, span if averaged else None)
        tm["fabric"] = _time.perf_counter() - t0
    if need_contacts or need_walls:
        t0 = _time.perf_counter()
        p0, lp, fp = frame.contact_segments()
        wp, wf = frame.wall_point, frame.wall_force
        if averaged:
            sel = _in_extent(p0 + 0.5 * lp, averaged, span)
            p0, lp, fp = p0[sel], lp[sel], fp[sel]
            wsel = _in_extent(wp, averaged, span)
            wp, wf = _project(wp[wsel], averaged, grid), wf[wsel]
        if need_contacts:
            wt = -np.einsum("ni,nj->nij", fp, lp).reshape(-1, 9)
            if averaged:      # the weights keep the whole branch; the kernel sees its kept part
                p0, lp = _project(p0, averaged, grid), _project(lp, averaged, None)
            if need_cse:
                cs = _core.segment_sums(p0, lp, np.concatenate([wt, wt * wt], axis=1), grid, ck,
                                        sq=True)
                sc = np.ascontiguousarray(cs[..., :9]).reshape(*grid.shape, 3, 3)
                cse = (cs[..., 9:18], cs[..., 18], cs[..., 19])
            else:
                sc = _core.segment_sums(p0, lp, wt, grid, ck).reshape(*grid.shape, 3, 3)
            if "contact_stress" in want_set:
                out["contact_stress"] = sc
        tm["contacts"] = _time.perf_counter() - t0
        if need_walls:
            t0 = _time.perf_counter()
            out["boundary_force"] = _core.point_sums(wp, wf, 0, grid, ck)
            tm["boundary"] = _time.perf_counter() - t0
        p0 = lp = fp = wp = wf = wt = None      # not kept through the particle loop

    # ---- particle loop: weights needing gradients first --------------------------
    cols, names = [], []
    if need_rho or need_p or need_u:
        cols.append(m[:, None]); names.append("m")
    if need_p:
        cols.append(m[:, None] * V); names.append("mV")
    if need_u:
        U = frame.displacements(reference)
        cols.append(m[:, None] * U); names.append("mU")
    ngrad = sum(c.shape[1] for c in cols) if need_grad_loop else 0
    if need_vf:
        cols.append((4.0 / 3.0 * np.pi * frame.radii ** 3)[:, None]); names.append("vol")
    if need_vv:
        vv = np.einsum("ni,nj->nij", V, V)
        cols.append(m[:, None] * vv[:, [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]); names.append("mVV")
    shifts = {}
    for flag, key, Y in ((se_v, "mV2", V), (se_u, "mU2", U if need_u else None)):
        if flag:
            # Σ m (Y − Y₀)² φ about the frame's mass-weighted mean Y₀ (no cancellation for a
            # uniform motion); only the standard errors use these columns
            y0 = (m @ Y) / max(m.sum(), 1e-300)
            shifts[key] = y0
            cols.append(m[:, None] * (Y - y0) ** 2); names.append(key)
    slots, k = {}, 0
    for name, c in zip(names, cols):
        slots[name] = slice(k, k + c.shape[1]); k += c.shape[1]
    nq = k
    t0 = _time.perf_counter()
    A = None
    if cols:
        W = np.ascontiguousarray(np.concatenate(cols, axis=1))
        pos = frame.positions
        if averaged:
            sel = _in_extent(pos, averaged, span)
            pos, W = _project(pos[sel], averaged, grid), np.ascontiguousarray(W[sel])
            meta["n_particles_in_extent"] = int(sel.sum())
        if need_mom or need_sq:
            A = _core.point_sums_ext(pos, W, ngrad, grid, ck, mom=need_mom, sq=need_sq)
        else:
            A = _core.point_sums(pos, W, ngrad, grid, ck)
        if any(afit.values()):
            from . import averaged as _avg

            ser = {c: (U if c == "mU" else V)[sel] for c, on in afit.items() if on}
            afit = _avg.linear_fit(frame.positions[sel], pos, m[sel], ser, grid, ck, kept,
                                   stderr=bool(se), shifts={c: shifts.get(c + "2", np.zeros(3))
                                                            for c in ser})
    tm["particles"] = _time.perf_counter() - t0
    nb = nq + 3 * ngrad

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
            floor = RHO_FLOOR * mmax * float(ck.value(0.0))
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
            out["power_density"] = power_density(sigma, rate)
    tm["derived"] += _time.perf_counter() - t0
    if xwant:
        t0 = _time.perf_counter()
        out.update(_extensions(frame_in, grid, ck, reference, xwant, averaged, corr))
        tm["extensions"] = _time.perf_counter() - t0
    if dom is None and not corr and not se:
        return _finish(FieldSet(grid, out.meta, _assemble(out, want, dwant, fabric_sums)), description)

    # ---- domain, boundary corrections, standard errors --------------------------------
    t0 = _time.perf_counter()
    inside = dom.grid_mask(grid) if dom is not None else None
    sums = dict(A=A, slots=slots, nq=nq, nb=nb, ngrad=ngrad, mom=need_mom, sq=need_sq,
                rho=rho if "m" in slots else None, empty=empty if "m" in slots else None,
                sc=sc if need_contacts else None, kin=kin if need_kin else None,
                tb=out.get("boundary_force"), cse=cse if need_cse else None, shifts=shifts)
    grad_m = grad("m")[..., 0, :] if ngrad else None
    extra = {}
    if corr:
        extra.update(_boundary_corrections(out, want_set, sums, val, grid, kernel, dom, meta))
    extra.update(_fits_and_errors(out, want_set, se, sums, grad_m, grad, val, ck, fit_u, fit_v,
                                  extra.get("M"), inside, meta))
    if afit:
        _apply_averaged_fit(out, extra, afit, want_set, se, extra.get("M"))
    res = _assemble(out, want, dwant, fabric_sums)
    res.update({k: extra[k] for k in sorted(extra) if k.endswith("_stderr")})
    if inside is not None:
        for name, arr in res.items():
            base = name[:-len("_stderr")] if name.endswith("_stderr") else name
            arr[~inside] = 0.0 if _reg.kind(base) == "sum" else np.nan
        res["mask"] = inside.astype(np.uint8)
        meta["domain_voxels_inside"] = int(inside.sum())
    tm["domain"] = _time.perf_counter() - t0
    return _finish(FieldSet(grid, out.meta, res), description)


def _extensions(frame, grid, kernel, reference, names, averaged, corr):
    """The extension fields ``names`` from their own modules (cg.field_registry), grouped by
    compute function; each is refused where coarse_grain's options would not reach it."""
    if averaged:
        raise ValueError(f"{', '.join(names)}: not with averaged coordinates")
    if corr:
        raise ValueError(f"{', '.join(names)}: no near-wall correction for these fields; ask for "
                         "boundary='none' (cg fields --boundary none)")
    out, by_fn = {}, {}
    for n in names:
        by_fn.setdefault(_reg.get(n).compute, []).append(n)
    for key, group in by_fn.items():
        res = _reg.extension(group[0])(frame, grid, kernel, reference, tuple(group))
        out.update({n: res[n] for n in group})
    return out


def _assemble(out, want, dwant, fabric_sums):
    """The fields asked for, in their order: the base ones and those derived from them."""
    d = _derived.compute(dwant, out, fabric_sums) if dwant else {}
    return {f: (d[f] if f in d else out[f]) for f in want}


def _fabric_sums(frame, grid, kernel, averaged, span):
    """(Σ ψ n⊗n, Σ ψ, Σ φ) over the pair contacts and particles (cg.derived)."""
    X = frame.positions
    lp = frame.branches()
    p0 = X[frame.pair_i] - lp
    pos = X
    if averaged:
        sel = _in_extent(p0 + 0.5 * lp, averaged, span)
        p0, lp = p0[sel], lp[sel]
        psel = _in_extent(X, averaged, span)
        pos = _project(X[psel], averaged, grid)
    w = _derived.fabric_weights(lp)
    if averaged:
        p0, lp = _project(p0, averaged, grid), _project(lp, averaged, None)
    cs = _core.segment_sums(p0, lp, w, grid, kernel)
    n = _core.point_sums(np.ascontiguousarray(pos), np.ones((len(pos), 1)), 0, grid, kernel)[..., 0]
    return cs[..., :9].reshape(*grid.shape, 3, 3), cs[..., 9], n


def _apply_averaged_fit(out, extra, afit, want_set, se, M):
    """The fitted u, v and gradients of cg.averaged in place of the weighted means."""
    for col, field, gfield, sfield in (("mU", "displacement", "deformation_gradient", "strain"),
                                       ("mV", "velocity", "velocity_gradient", "strain_rate")):
        if col not in afit:
            continue
        y, G, yse, gse = afit[col]
        for name, val in ((field, y), (gfield, G), (sfield, _sym(G))):
            if name in want_set:
                out[name] = val
        if field + "_stderr" in se:
            extra[field + "_stderr"] = yse
        if sfield + "_stderr" in se:
            var = gse ** 2
            extra[sfield + "_stderr"] = np.sqrt(0.25 * (var + np.swapaxes(var, -1, -2))
                                                + 0.5 * np.eye(3) * var)
        if col == "mV" and "power_density" in want_set and "stress" in out:
            out["power_density"] = power_density(out["stress"], _sym(G))


def _finish(fs, description):
    if description == "lagrangian" and "deformation_gradient" in fs:
        fs["deformation_gradient"] = fs["deformation_gradient"] + np.eye(3)   # F = I + ∂u/∂X
    return fs


COORDINATES = ("xyz", "xy", "xz", "yz", "x", "y", "z")
DESCRIPTIONS = ("eulerian", "lagrangian")
EULERIAN_ONLY = _reg.requiring("eulerian")


def parse_coordinates(coordinates):
    """``"xz"`` → ((0, 2), [1]): the kept axes and the averaged ones (any order of letters)."""
    text = "xyz" if coordinates is None else str(coordinates).strip().lower()
    if not text or any(c not in "xyz" for c in text) or len(set(text)) != len(text):
        raise ValueError(f"coordinates must name distinct axes among x, y, z (e.g. xyz, xz, z), "
                         f"got {coordinates!r}")
    kept = tuple(a for a in range(3) if "xyz"[a] in text)
    return kept, [a for a in range(3) if a not in kept]


def _check_description(description):
    d = "eulerian" if description is None else str(description).strip().lower()
    if d not in DESCRIPTIONS:
        raise ValueError(f"description must be eulerian or lagrangian, got {description!r}")
    return d


def _in_extent(points, axes, span):
    p = points[:, axes]
    return np.all((p >= span[:, 0]) & (p <= span[:, 1]), axis=1)


def _project(points, axes, grid):
    """Points moved onto the grid's cell centre along the averaged axes (vectors: zeroed)."""
    out = np.array(points, dtype=float, copy=True)
    out[:, axes] = 0.0 if grid is None else grid.center[axes]
    return np.ascontiguousarray(out)


def _lagrangian_frames(frame, reference):
    """A frame at the reference positions X = x − U (with the current velocities and masses)
    and a reference whose displacement from it is U, so that the Eulerian machinery computes
    the Lagrangian fields."""
    import dataclasses

    if frame.lees_edwards is not None or reference.lees_edwards is not None:
        raise ValueError("description='lagrangian' is not implemented for Lees-Edwards boxes")
    U = frame.displacements(reference)
    X0 = frame.positions - U
    common = dict(velocities=frame.velocities, radii=frame.radii, masses=frame.masses,
                  ids=frame.ids, box=reference.box, periodic=reference.periodic)
    lag = Frame(positions=X0, time=frame.time, step=frame.step, walls=reference.walls,
                source=frame.source, meta=dict(frame.meta), **common)
    ref = Frame(positions=X0 - U, time=reference.time, step=reference.step,
                source=reference.source, **common)
    return lag, ref


def _check_boundary(boundary):
    b = "none" if boundary is None else str(boundary).strip().lower()
    b = {"renormalize": "renormalise"}.get(b, b)
    if b not in BOUNDARY_MODES:
        raise ValueError(f"boundary must be one of {', '.join(BOUNDARY_MODES)}, got {boundary!r}")
    return b


def _stderr_wanted(want_set):
    return {f + "_stderr" for f in STDERR_FIELDS if f in want_set}


def _sym6(a):
    """(..., 6) xx yy zz xy xz yz → (..., 3, 3)."""
    return a[..., [0, 3, 4, 3, 1, 5, 4, 5, 2]].reshape(*a.shape[:-1], 3, 3)


def _boundary_corrections(out, want_set, sums, val, grid, kernel, dom, meta):
    r"""Near-wall corrections of the sums, in place on ``out``; returns {"M": M} (1 outside the
    domain).  The linear fit is done with the standard errors (:func:`_fits_and_errors`, compiled
    in ``cg._core._voxel_fit``).

    M(x) = ∫_D φ(x − y) dy is the kernel's mass inside the domain (:mod:`cg.domain`: exact for
    the 3R-truncated Gaussian; 1 where the cutoff ball lies inside D).

    ``renormalise``: every kernel sum is divided by M: ρ̃ = ρ/M, p̃ = p/M, the volume fraction,
    σ̃ᶜ = σᶜ/M and σ̃ᵏ = σᵏ/M (so σ̃, P̃ and S̃ = σ̃ : ε̇ too).  A uniform density, momentum or
    stress filling D is then uniform up to the walls; the ratio fields (v = p/ρ, u, F, ∇v) do
    not change.  The boundary force density becomes

        t̃_b = [t_b + (σ̃ᶜ − K̃) ∇M] / M,   K̃ = Σ m V⊗V φ / M = ρ̃ v⊗v − σ̃ᵏ,

    which keeps the momentum balance of the corrected fields exact for a fixed domain:
    dividing ∂_t p + ∇·K = ∇·σᶜ + t_b + ρg by M gives ∂_t p̃ + ∇·(ρ̃ v⊗v) = ∇·σ̃ + t̃_b + ρ̃g
    (v = p/ρ).  For a packing uniformly stressed up to its walls t_b ≈ −σ₀∇M, so t̃_b ≈ 0:
    the wall traction is no longer smeared over the kernel width.  Integrated, ∫ M σ̃ dV =
    ∫ σ dV is still the Love–Weber sum.  ∂_t M (moving walls) is not included.

    ``linear``: the sums as in ``renormalise``; u and v (and F, ε, ∇v, ε̇, S) from the
    kernel-weighted least-squares fit of U_a ≈ u + G (X_a − x) with weights m_a φ_a about each
    voxel (a first-order consistent estimate, exact for affine U).  With d_a = X_a − x,
    S₀ = ρ, d̄ = Σ m φ d / ρ and the weighted covariance C = Σ m φ d⊗d / ρ − d̄⊗d̄, the fit is

        G = cov(U, d) C⁻¹ = F₀ (R²/g_s) C⁻¹,   u = ū − G d̄,

    where ū = Σ m U φ/ρ and F₀ = ∇(ρu)/ρ − ρu⊗∇ρ/ρ² are the plain fields (for the Gaussian
    Σ w ∇φ = (g_s/R²) Σ w φ d, g_s the gradient scale of cg.kernel, so cov(U, d) = (R²/g_s) F₀).
    In the bulk of a full kernel C = (R²/g_s) I and the fit is the plain field; near a wall C
    and d̄ carry the cut.  Velocities likewise.  The particle loop adds only Σ m φ d⊗d (6
    channels).  Where det C < 1e-8 R⁶ (too few particles to span 3-D) the fitted fields are NaN.
    The momentum field stays p̃ = p/M and the kinetic stress the renormalised fluctuation about
    v₀ = p/ρ, so the balance above holds unchanged with v₀; the fitted v differs from v₀ by
    ∇v d̄ (d̄ ≈ 0 in the bulk).
    """
    need_dM = "boundary_force" in want_set
    if need_dM:
        M, dM = dom.grid_kernel_mass(grid, kernel, gradient=True)
    else:
        M, dM = dom.grid_kernel_mass(grid, kernel), None
    inside = np.isfinite(M)
    Ms = np.where(inside, M, 1.0)
    meta["kernel_mass_min"] = float(M[inside].min()) if inside.any() else None
    Mt = Ms[..., None, None]
    for name in ("density", "volume_fraction", "pressure", "power_density"):
        if name in out:
            out[name] = out[name] / Ms
    for name in ("contact_stress", "kinetic_stress", "stress"):
        if name in out:
            out[name] = out[name] / Mt
    if "momentum" in out:
        out["momentum"] = out["momentum"] / Ms[..., None]
    if need_dM:
        K = _sym6(val("mVV")) / Mt
        sct = sums["sc"] / Mt
        dMs = np.where(inside[..., None], dM, 0.0)
        out["boundary_force"] = (sums["tb"] + np.einsum("...ab,...b->...a", sct - K, dMs)) / Ms[..., None]
    return {"M": Ms}


def _fits_and_errors(out, want_set, se, sums, grad_m, grad, val, kernel, fit_u, fit_v, M, inside,
                     meta):
    r"""The linear fit (see :func:`_boundary_corrections`) of U and V where ``fit_u``/``fit_v``,
    in place on ``out``, and the ``<field>_stderr`` arrays: the standard deviation of each
    field's sampling noise, returned as a dict.

    What is assumed: about the field, the particle values (V_a, U_a per component) are
    independent, with one variance s² per voxel and component, the components independent of
    one another; the particle positions are fixed.  With weights w_a = m_a φ_a, S₀ = Σ w = ρ and
    the effective count N_eff = (Σ w)² / Σ w²:

    * velocity, displacement (``none``, ``renormalise``): the field is the weighted mean
      ȳ = Σ w y / Σ w, so Var ȳ = s² Σ w² / (Σ w)² = s² / N_eff, with s² the kernel-weighted
      variance of the particle values about the field, Σ w (y − ȳ)² / Σ w, times
      N_eff / (N_eff − 1) (unbiased for independent values).  The variance about the field
      includes the field's own variation across the kernel ((∇y R)² at most), so it errs high
      where the gradient is strong.
    * the gradients ∂_β y_α = Σ_a c_aβ y_aα with c_aβ = (m_a ∂_βφ_a − w_a ∂_βρ/ρ)/ρ:
      Var = s_α² Σ_a c_aβ²; ε and ε̇ = sym: Var ε_αβ = (Var ∂_β y_α + Var ∂_α y_β)/4 off the
      diagonal, Var ∂_α y_α on it.
    * ``linear``: the field is the weighted least-squares fit (see _boundary_corrections); in
      the centred basis (1, d − d̄) with A = diag(S₀, S₀C) and T = Σ w² (1, d − d̄)⊗(1, d − d̄),
      the coefficients have covariance s² A⁻¹TA⁻¹ (the sandwich for weights that are not the
      inverse variances), s² = Σ w r² / (S₀ − tr A⁻¹T) from the residuals r about the fitted
      linear field (unbiased), and u = ū − G d̄ combines intercept and slope.
    * density: the particle positions are taken as independent (Poisson) points, so
      Var ρ = Σ m² φ² and the standard error is ρ / √N_eff.  A dense packing fluctuates far
      less (a lattice not at all): for ρ this is an upper bound.
    * contact stress (``stress_stderr``, ``contact_stress_stderr``): σ = Σ_c ψ_c s_c with the
      contact values s_c = −f_c ⊗ l_c independent about their ψ-weighted mean, per component:
      Var σ = Σ ψ² · var_ψ(s) · N_eff/(N_eff − 1), N_eff = (Σ ψ)²/Σ ψ².  The kinetic stress's
      own scatter is not included.
    In the corrected modes the sums' standard errors are divided by M like the sums.  Where
    N_eff ≤ 1 (or the fit has no degrees of freedom left) the standard error is NaN; where a
    sum has no contributor it is 0.
    """
    res = {}
    A, nb = sums["A"], sums["nb"]
    k2 = kernel.width ** 2 / kernel.gradient_scale
    Q = None
    if sums["sq"]:
        q0 = nb + 6 * int(sums["mom"])
        Q = A[..., q0:q0 + 10]
    S2 = A[..., nb:nb + 6] if sums["mom"] else None
    if "density_stderr" in se:
        d = np.sqrt(Q[..., 0])
        res["density_stderr"] = d if M is None else d / M
    rate = None
    for col, fit, field, gfield, sfield, efield in (
            ("mU", fit_u, "displacement", "deformation_gradient", "strain", "strain"),
            ("mV", fit_v, "velocity", "velocity_gradient", "strain_rate", "strain_rate")):
        want_y, want_g = field + "_stderr" in se, efield + "_stderr" in se
        if not (fit or want_y or want_g):
            continue
        if sums["ngrad"]:
            gm, gq = grad_m, grad(col)
        else:                  # no gradient sums (Heaviside): only ȳ and its standard error
            gm, gq = np.zeros(sums["rho"].shape + (3,)), np.zeros(sums["rho"].shape + (3, 3))
        y, G, yse, gse = _core.voxel_fit(
            sums["rho"], sums["empty"], gm, val(col), gq,
            val(col + "2") if (want_y or want_g) else None, sums["shifts"].get(col + "2"),
            S2 if fit else None, Q if (want_y or want_g) else None, k2,
            FIT_DET_FLOOR * kernel.width ** 6, fit, want_y or want_g)
        if fit:
            if field in out:
                out[field] = y
            if gfield in out:
                out[gfield] = G
            if sfield in out:
                out[sfield] = _sym(G)
            if col == "mV":
                rate = _sym(G)
            if "linear_fit_refused_voxels" not in meta:
                refused = np.isnan(y[..., 0]) & ~sums["empty"]
                meta["linear_fit_refused_voxels"] = int((refused if inside is None else refused & inside).sum())
        if want_y:
            res[field + "_stderr"] = yse
        if want_g:
            res[efield + "_stderr"] = gse
    if rate is not None and "power_density" in out:
        sigma = sums["sc"] + sums["kin"]
        if M is not None:
            sigma = sigma / M[..., None, None]
        out["power_density"] = power_density(sigma, rate)
    if sums["cse"] is not None and (se & {"stress_stderr", "contact_stress_stderr"}):
        sq_s, Psi, Psi2 = sums["cse"]
        sse = _core.contact_stderr(sums["sc"].reshape(*Psi.shape, 9), sq_s, Psi, Psi2)
        if M is not None:
            sse = sse / M[..., None, None]
        for name in ("contact_stress_stderr", "stress_stderr"):
            if name in se:
                res[name] = sse.copy()
    return res


def _option_meta(dom, boundary, stderr, frame):
    meta = {"domain": None if dom is None else dom.as_dict(), "boundary": boundary}
    if dom is not None:
        meta["outside_domain"] = ("0 in sums (density, momentum, volume_fraction, stresses, "
                                  "pressure, boundary_force), NaN in ratio fields; mask = 1 inside, "
                                  "0 outside")
        meta["n_particles_outside_domain"] = int((~dom.contains(frame.positions)).sum())
    if boundary == "renormalise":
        meta["boundary_note"] = ("kernel sums divided by the kernel mass M inside the domain; "
                                 "t_b -> [t_b + (sigma_c - K) grad M] / M")
    elif boundary == "linear":
        meta["boundary_note"] = ("sums divided by M (as renormalise); u, v and gradients from the "
                                 "m phi weighted linear fit about each voxel")
    if stderr:
        meta["stderr"] = ("<field>_stderr: independent particle values about the field (var x "
                          "N_eff/(N_eff-1), N_eff = (sum w)^2/sum w^2); density: Poisson "
                          "positions; stress: contact values only")
    return meta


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
