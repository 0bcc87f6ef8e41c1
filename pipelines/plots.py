"""The thesis' figures as PNG (matplotlib, Agg backend).

Maps: xz-plane (the middle y-layer of the slab), ``imshow(..., interpolation='bicubic')`` as in
§2.4.3, cropped to the wall box ± R, the wall box drawn dashed and the central averaging region
("black square", Fig. 24) drawn black.  Voxels with a density below 2 % of the maximum (outside
the packing) are left blank.  Time plots: CG average (markers) against the engine reference
(line), with relative and absolute errors; the averaging window is shaded.
"""
from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from cg.vtk import atomic_path  # noqa: E402

from .config import REGION_FRAC  # noqa: E402

log = logging.getLogger("pipelines")
_TENS = [("xx", 0, 0), ("yy", 1, 1), ("zz", 2, 2), ("xy", 0, 1), ("xz", 0, 2), ("yz", 1, 2)]


def _save(fig, path):
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return path


class MapMaker:
    def __init__(self, ctx, series, plot):
        self.ctx, self.s, self.plot = ctx, series, plot
        self.x, self.z = series.x, series.z
        self.R = plot["ref"]

    def box(self, k):
        return self.R["c"][k], self.R["L"][k]

    def panel(self, ax, a, k, title, signed=False, unit="", rho=None, vlim=None):
        x, z = self.x, self.z
        dx, dz = x[1] - x[0], z[1] - z[0]
        a = np.array(a, float)
        if rho is not None:
            a[~(rho > 0.02 * np.nanmax(rho))] = np.nan
        am = np.ma.masked_invalid(a.T)
        if vlim is None:
            fin = a[np.isfinite(a)]
            if fin.size == 0:
                vlim = (0, 1)
            elif signed:
                v = np.percentile(np.abs(fin), 99) or 1.0
                vlim = (-v, v)
            else:
                vlim = (np.percentile(fin, 1), np.percentile(fin, 99))
                if vlim[0] == vlim[1]:
                    vlim = (vlim[0] - 1, vlim[1] + 1)
        cmap = plt.get_cmap("RdBu_r" if signed else "viridis").with_extremes(bad="white")
        im = ax.imshow(am, origin="lower", interpolation="bicubic", cmap=cmap, vmin=vlim[0],
                       vmax=vlim[1], extent=[x[0] - dx / 2, x[-1] + dx / 2, z[0] - dz / 2, z[-1] + dz / 2])
        c, L = self.box(k)
        ax.add_patch(Rectangle((c[0] - L[0] / 2, c[2] - L[2] / 2), L[0], L[2], fill=False, ls="--",
                               lw=0.8, color="0.3"))
        f = REGION_FRAC
        ax.add_patch(Rectangle((c[0] - f * L[0] / 2, c[2] - f * L[2] / 2), f * L[0], f * L[2],
                               fill=False, lw=1.0, color="k"))
        m = self.ctx.width
        ax.set_xlim(c[0] - L[0] / 2 - m, c[0] + L[0] / 2 + m)
        ax.set_ylim(c[2] - L[2] / 2 - m, c[2] + L[2] / 2 + m)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("z (m)", fontsize=8)
        ax.tick_params(labelsize=7)
        cb = ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
        cb.ax.tick_params(labelsize=7)
        if unit:
            cb.set_label(unit, fontsize=8)
        return im

    def grid_figure(self, panels, ncols=4, suptitle=""):
        n = len(panels)
        nrows = int(np.ceil(n / ncols))
        # (no constrained layout here: it costs ~40 % of the time of these many-panel figures)
        fig, axs = plt.subplots(nrows, min(ncols, n), figsize=(3.6 * min(ncols, n), 3.2 * nrows),
                                squeeze=False)
        fig.subplots_adjust(left=0.06, right=0.97, bottom=0.08, top=0.92, wspace=0.55, hspace=0.45)
        for ax in axs.flat[n:]:
            ax.axis("off")
        for ax, p in zip(axs.flat, panels):
            self.panel(ax, **p)
        if suptitle:
            fig.suptitle(suptitle, fontsize=10)
        return fig

    # -- standard maps -------------------------------------------------------
    def sl(self, k):
        return self.s.slices[k]

    def density(self, ks, labels):
        return [dict(a=self.sl(k)["density"], k=k, title=f"ρ, {lab} (t = {self.s.time[k]:.3f} s)",
                     unit="kg/m³", rho=self.sl(k)["density"]) for k, lab in zip(ks, labels)]

    def vector(self, k, name, sym, unit):
        sl = self.sl(k)
        u = sl[name]
        rho = sl["density"]
        t = self.s.time[k]
        out = [dict(a=np.linalg.norm(u, axis=-1), k=k, title=f"|{sym}| (t = {t:.3f} s)", unit=unit, rho=rho)]
        for i, c in enumerate("xyz"):
            out.append(dict(a=u[..., i], k=k, title=f"{sym}_{c}", unit=unit, rho=rho, signed=True))
        return out

    def tensor(self, k, name, sym, unit, extra=None):
        sl = self.sl(k)
        T = sl[name]
        rho = sl["density"]
        t = self.s.time[k]
        out = [dict(a=T[..., i, j], k=k, title=f"{sym}_{c} (t = {t:.3f} s)" if c == "xx" else f"{sym}_{c}",
                    unit=unit, rho=rho, signed=True) for c, i, j in _TENS]
        if extra is not None:
            out.append(dict(rho=rho, k=k, **extra))
        return out

    def scalar_times(self, ks, fn, title, unit, signed=True):
        out = []
        for k in ks:
            sl = self.sl(k)
            out.append(dict(a=fn(sl), k=k, title=f"{title}, t = {self.s.time[k]:.3f} s", unit=unit,
                            rho=sl["density"], signed=signed))
        # common colour limits
        fin = np.concatenate([np.ravel(p["a"][p["rho"] > 0.02 * np.nanmax(p["rho"])]) for p in out])
        fin = fin[np.isfinite(fin)]
        if fin.size:
            v = np.percentile(np.abs(fin), 99) or 1.0
            for p in out:
                p["vlim"] = (-v, v) if signed else (np.percentile(fin, 1), np.percentile(fin, 99))
        return out


def _shade(ax, window):
    if window is None:
        return
    a, b = window
    if a is None and b is None:
        return
    lo, hi = ax.get_xlim()
    ax.axvspan(a if a is not None else lo, b if b is not None else hi, color="0.9", zorder=0)


def time_triplet(path, t, cg, t_ref, ref_line, ref_at_t, window, name, unit, title, cg_label="CG",
                 ref_label="engine (walls)", extra_lines=()):
    """Figs. 25–27 style: values, relative error, absolute error."""
    fig, axs = plt.subplots(1, 3, figsize=(14, 3.6), layout="constrained")
    ax = axs[0]
    ax.plot(t_ref, ref_line, "-", color="C0", lw=1.2, label=f"{name} {ref_label}")
    for (tl, yl, lab, sty) in extra_lines:
        ax.plot(tl, yl, sty, lw=1.0, label=lab)
    ax.plot(t, cg, "o", ms=3, color="C3", label=f"{name} {cg_label}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"{name} ({unit})" if unit else name)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = (np.asarray(cg) - ref_at_t) / ref_at_t
    absr = np.asarray(cg) - ref_at_t
    axs[1].plot(t, rel, "o-", ms=3, color="C3", lw=0.8)
    axs[1].axhline(0, color="k", lw=0.6)
    axs[1].set_ylabel(f"ε_rel({name})")
    axs[1].set_xlabel("t (s)")
    if window is not None and window[0] is not None:
        m = (t > window[0]) & (t <= (window[1] if window[1] is not None else np.inf) + 1e-9)
        if m.any() and np.isfinite(rel[m]).any():
            v = np.nanmax(np.abs(rel[m]))
            axs[1].set_ylim(-1.5 * v - 0.01, 1.5 * v + 0.01)
    axs[2].plot(t, absr, "o-", ms=3, color="C3", lw=0.8)
    axs[2].axhline(0, color="k", lw=0.6)
    axs[2].set_ylabel(f"ε_abs({name}) ({unit})" if unit else f"ε_abs({name})")
    axs[2].set_xlabel("t (s)")
    for ax in axs:
        ax.set_xlim(t[0], t[-1])
        _shade(ax, window)
        ax.grid(alpha=0.3)
    return _save(fig, path)


def offdiag_plot(path, t, T, name, unit, window):
    fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
    for c, i, j in _TENS[3:]:
        ax.plot(t, T[:, i, j], "o-", ms=2, lw=0.8, label=f"{name}_{c}")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"{name}_ij, CG ({unit})" if unit else f"{name}_ij, CG")
    ax.legend(fontsize=8)
    ax.set_xlim(t[0], t[-1])
    _shade(ax, window)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def profile_plot(path, items, coord):
    """Figs. 30–32: CG vs analytic profiles and their relative errors (interval marked)."""
    fig, axs = plt.subplots(1, len(items) + 1, figsize=(5 * (len(items) + 1), 3.6), layout="constrained")
    for ax, (name, unit, p) in zip(axs, items):
        c = p[coord]
        inside = (c > p["lo"] - 1e-12) & (c < p["hi"] + 1e-12)
        ax.plot(c[inside], p["ana"][inside], "-", color="C0", label=f"{name}, ana")
        ax.plot(c, p["cg"], "o", ms=3, color="C3", label=f"{name}, CG")
        for vname, col in (("corrected", "C2"), ("averaged", "C4"), ("displacement", "C5")):
            v = (p.get("variants") or {}).get(vname)
            if v is None:
                continue
            vc, vy = v["coord"], np.asarray(v["cg"], float)
            win = v.get("window")            # a time-averaged profile: its own window
            ax.plot(vc, vy, "-", lw=1, color=col, label=f"{name}, CG {vname}" + (
                f" [{win[0]:.3f}, {win[1]:.3f}] s" if win is not None else ""))
            if v.get("stderr") is not None:
                se = np.asarray(v["stderr"], float)
                ax.fill_between(vc, vy - 2 * se, vy + 2 * se, color=col, alpha=0.2, lw=0,
                                label=f"±2 stderr ({vname}" + (", per voxel)" if vname == "corrected" else ")"))
        for v, mk in zip(p["interval"], ("o", "s")):
            ax.plot([v], [np.interp(v, c[inside], p["ana"][inside])], mk, mfc="none", mec="b", ms=9)
        ax.axvline(p["lo"], color="0.5", ls="--", lw=0.8)
        ax.axvline(p["hi"], color="0.5", ls="--", lw=0.8)
        ax.set_xlabel(f"{coord} (m)")
        ax.set_ylabel(f"{name} ({unit})")
        ax.set_title(f"t = {p['t']:.3f} s", fontsize=9)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_xlim(p["lo"] - 0.1 * (p["hi"] - p["lo"]), p["hi"] + 0.1 * (p["hi"] - p["lo"]))
    ax = axs[-1]
    for name, _, p in items:
        c = p[coord]
        inside = (c > p["lo"]) & (c < p["hi"])
        ax.plot(c[inside], p["err"][inside], "o-", ms=3, lw=0.8, label=f"ε_rel({name})")
        for vname in ("corrected", "averaged", "displacement"):
            v = (p.get("variants") or {}).get(vname)
            if v is not None:
                vc = v["coord"]
                ins = (vc > p["lo"]) & (vc < p["hi"])
                ax.plot(vc[ins], np.asarray(v["err"])[ins], "-", lw=0.8, label=f"ε_rel({name}, {vname})")
    ax.axhspan(-0.05, 0.05, color="0.9", zorder=0)
    p = items[0][2]
    for v in p["interval"]:
        ax.axvline(v, color="b", lw=0.8, ls=":")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel(f"{coord} (m)")
    ax.set_ylabel("relative error")
    ax.set_ylim(-0.5, 0.5)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------
def make_figures(spec, ctx, series, plot, info, sel, outdir):
    """All figures of one test; returns {file name: description}."""
    figs = {}
    mm = MapMaker(ctx, series, plot)
    s = series
    near = lambda t: int(np.argmin(np.abs(s.time - t)))  # noqa: E731
    k1, ke, kv = near(sel["t1"]), near(sel["t_end"]), near(sel["t_v"])
    kreg = sorted(set(near(t) for t in sel["regular"]))
    P_extra = dict(a=mm.sl(ke)["pressure"], title="P", unit="Pa") if "pressure" in mm.sl(ke) else None
    tr3 = lambda sl: np.trace(sl["strain"], axis1=-2, axis2=-1) / 3  # noqa: E731
    trr3 = lambda sl: np.trace(sl["strain_rate"], axis1=-2, axis2=-1) / 3  # noqa: E731

    def add(name, desc, fig_or_path):
        if not isinstance(fig_or_path, Path):
            _save(fig_or_path, outdir / name)
        figs[name] = desc

    kind = spec.kind
    num = _FIGNUM[spec.name]
    add(f"{num['density']}_density_map.png", "density at the start and at the end",
        mm.grid_figure(mm.density([k1, ke], ["t1", "t_end"]), ncols=2))
    add(f"{num['u']}_displacement_map.png", "displacement u and its components",
        mm.grid_figure(mm.vector(ke, "displacement", "u", "m")))
    add(f"{num['v']}_velocity_map.png", "velocity v and its components",
        mm.grid_figure(mm.vector(kv, "velocity", "v", "m/s")))
    add(f"{num['stress']}_stress_map.png", "stress components σ_ij and P",
        mm.grid_figure(mm.tensor(ke, "stress", "σ", "Pa", extra=P_extra), ncols=4))
    add(f"{num['strain']}_strain_map.png", "strain components ε_ij and tr ε / 3",
        mm.grid_figure(mm.tensor(ke, "strain", "ε", "", extra=dict(a=tr3(mm.sl(ke)), title="tr ε / 3",
                                                                    unit="", signed=True)), ncols=4))
    add(f"{num['rate']}_strain_rate_maps.png", "tr ε̇ / 3 at regular times",
        mm.grid_figure(mm.scalar_times(kreg, trr3, "tr ε̇/3", "1/s"), ncols=3))
    add(f"{num['power']}_power_maps.png", "power density S at regular times",
        mm.grid_figure(mm.scalar_times(kreg, lambda sl: sl["power_density"], "S", "W/m³"), ncols=3))

    t = plot["t"]
    cg, R, lg = plot["cg"], plot["ref"], plot["log"]
    w = plot.get("window")
    if kind == "iso":
        rw = plot["rate_window"]
        add(f"{num['rho_t']}_density_t.png", "ρ_CG vs M/V", time_triplet(
            outdir / f"{num['rho_t']}_density_t.png", t, cg["rho"], lg["t"], lg["rho"], R["rho"], w,
            "ρ", "kg/m³", "density"))
        add(f"{num['P_t']}_pressure_t.png", "P_CG vs wall pressure", time_triplet(
            outdir / f"{num['P_t']}_pressure_t.png", t, cg["P"], lg["t"], lg["P"], R["P"], w, "P", "Pa",
            "pressure (A.4.1)"))
        add(f"{num['sig_off']}_stress_offdiag_t.png", "σ_ij (i ≠ j) averages",
            offdiag_plot(outdir / f"{num['sig_off']}_stress_offdiag_t.png", t, plot["sigma"], "σ", "Pa", w))
        add(f"{num['tre_t']}_volume_strain_t.png", "tr ε_CG vs ΔV/V0", time_triplet(
            outdir / f"{num['tre_t']}_volume_strain_t.png", t, cg["tr_eps"], lg["t"], lg["tr_eps"],
            R["tr_eps"], w, "tr ε", "", "volume strain (Eq. 7, ΔV/V0)",
            extra_lines=[(lg["t"], lg["tr_eps_eulerian"], "Σ(L−L0)/L (Eulerian)", "--")]))
        add(f"{num['eps_off']}_strain_offdiag_t.png", "ε_ij (i ≠ j) averages",
            offdiag_plot(outdir / f"{num['eps_off']}_strain_offdiag_t.png", t, plot["eps"], "ε", "", w))
        add(f"{num['rate_t']}_strain_rate_t.png", "tr ε̇_CG vs V̇/V", time_triplet(
            outdir / f"{num['rate_t']}_strain_rate_t.png", t, cg["tr_eps_rate"], lg["t"], lg["tr_eps_rate"],
            R["tr_eps_rate"], rw, "tr ε̇", "1/s", "volume strain rate (A.4.2; walls' speeds)",
            extra_lines=[(t, plot["a42"], "A.4.2 estimate", ":")]))
        add(f"{num['S_t']}_power_t.png", "S_CG vs wall power / V", time_triplet(
            outdir / f"{num['S_t']}_power_t.png", t, cg["S"], lg["t"], lg["S"], R["S"], rw, "S", "W/m³",
            "power density (A.4.3)"))
        items = [(k, u, plot["profiles"][k]) for k, u in (("u_x", "m"), ("v_x", "m/s"))
                 if k in plot["profiles"]]
        if items:
            add(f"{num['prof']}_profiles.png", "u_x(x), v_x(x) vs Eqs. (11a), (12a) and errors",
                profile_plot(outdir / f"{num['prof']}_profiles.png", items, "x"))
    elif kind == "gravity":
        pz = plot["Pz"]
        items = [("P", "Pa", pz)]
        add(f"{num['Pz']}_pressure_z.png", "P_CG(z) vs ρ g h (Eq. 15) and its error",
            profile_plot(outdir / f"{num['Pz']}_pressure_z.png", items, "z"))
        pt = plot["Pt"]
        fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
        ax.plot(pt["t"], pt["cg"], "o-", ms=3, color="C3", label=f"P_t,CG (z = {pt['z']:.3f} m)")
        ax.axhline(pt["ana"], color="C0", label="P_t,ana (Eq. 15)")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("P (Pa)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        add(f"{num['Pt']}_pressure_probe_t.png", "P_CG(t) at the probe height vs Eq. (15)", fig)
        fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
        ax.plot(t, cg["S"], "o-", ms=3, color="C3", label="S_CG")
        ax.axhline(0, color="k", lw=0.8)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("S (W/m³)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        add(f"{num['S_t']}_power_t.png", "S_CG(t)", fig)
        if plot.get("uz") is not None:
            u = plot["uz"]
            fig, ax = plt.subplots(figsize=(6, 3.6), layout="constrained")
            ax.plot(u["z"], u["cg"], "o-", ms=3, color="C3", label="u_z,CG(z) (slab, plain)")
            for (vname, v), col in zip((u.get("variants") or {}).items(), ("C2", "C4")):
                ax.plot(v["z"], v["cg"], "-", lw=1, color=col, label=f"u_z,CG(z) {vname}")
            ax.axvline(u["z_layer"], color="0.5", ls="--", label="top layer")
            ax.axhline(u["u_ref"], color="C0", label="top wall travel (probe)")
            ax.set_xlabel("z (m)")
            ax.set_ylabel("u_z (m)")
            ax.set_xlim(pz["lo"] - 0.1 * (pz["hi"] - pz["lo"]), pz["hi"] + 0.1 * (pz["hi"] - pz["lo"]))
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3)
            add(f"{num['uz']}_displacement_z.png", "u_z,CG(z) and the top wall's travel", fig)
    elif kind == "triax":
        fig, axs = plt.subplots(1, 3, figsize=(14, 3.6), layout="constrained")
        for i, c in enumerate("xyz"):
            ax = axs[0] if c in "xy" else axs[1]
            ax.plot(lg["t"], lg["eps_ii"][:, i], "-", color=f"C{i}", label=f"ε_{c}{c}, walls (L−L0)/L0")
            ax.plot(lg["t"], lg["eps_ii_eulerian"][:, i], ":", color=f"C{i}", label=f"ε_{c}{c}, (L−L0)/L")
            ax.plot(t, cg["eps_ii"][:, i], "o", ms=3, color=f"C{i}", mfc="none", label=f"ε_{c}{c}, CG")
            with np.errstate(divide="ignore", invalid="ignore"):
                axs[2].plot(t, (cg["eps_ii"][:, i] - R["eps_ii"][:, i]) / R["eps_ii"][:, i], "o-", ms=3,
                            lw=0.8, color=f"C{i}", label=f"ε_rel(ε_{c}{c})")
        axs[2].axhline(0, color="k", lw=0.6)
        axs[2].set_ylim(-1, 1)
        for ax in axs:
            ax.set_xlabel("t (s)")
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
            ax.set_xlim(t[0], t[-1])
            _shade(ax, w)
            add(f"{num['eps_t']}_normal_strains_t.png", "ε_ii,CG vs walls (Figs. 85–87)", fig)
    elif kind == "shear":
        tl, el = plot["exz_log"]
        add(f"{num['exz_t']}_shear_strain_t.png", "ε_xz,CG vs ½ tan θ", time_triplet(
            outdir / f"{num['exz_t']}_shear_strain_t.png", t, cg["eps_xz"], tl, el, plot["exz_ref"], w,
            "ε_xz", "", "shear strain (Figs. 92–94)", ref_label="½ tan θ (walls)"))
        if plot.get("profile") is not None:
            add(f"{num['prof']}_displacement_z.png", "u_x(z) vs tan θ (z − z_c)",
                profile_plot(outdir / f"{num['prof']}_displacement_z.png", [("u_x", "m", plot["profile"])], "z"))
    log.info("figures: %d PNG in %s", len(figs), outdir)
    return figs


# thesis figure numbers per test (files are prefixed with them)
_FIGNUM = {
    "iso": dict(density="fig24", u="fig28", v="fig29", stress="fig33", strain="fig38", rate="fig43",
                power="fig47", rho_t="fig25-27", P_t="fig34-36", sig_off="fig37", tre_t="fig39-41",
                eps_off="fig42", rate_t="fig44-46", S_t="fig48-50", prof="fig30-32"),
    "iso-cubic": dict(density="fig55", u="fig57", v="fig58", stress="fig62", strain="fig63",
                      rate="rate", power="power", rho_t="density_t", P_t="pressure_t",
                      sig_off="stress_offdiag", tre_t="volstrain_t", eps_off="strain_offdiag",
                      rate_t="rate_t", S_t="power_t", prof="fig59-61"),
    "gravity": dict(density="fig70", u="fig71", v="fig78v", stress="fig72", strain="fig76",
                    rate="fig77", power="fig78", Pz="fig73-75", Pt="fig74", S_t="fig79", uz="uz"),
    "gravity-cubic": dict(density="fig65", u="fig66", v="velocity", stress="fig67", strain="fig68",
                          rate="rate", power="power", Pz="pressure_z", Pt="pressure_probe",
                          S_t="power_t", uz="fig66uz"),
    "triax": dict(density="fig82", u="fig83", v="velocity", stress="stress", strain="fig84",
                  rate="rate", power="power", eps_t="fig85-87"),
    "shear": dict(density="fig89", u="fig90", v="velocity", stress="stress", strain="fig91",
                  rate="rate", power="power", exz_t="fig92-94", prof="u_x_z"),
}
