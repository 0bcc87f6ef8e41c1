"""``metrics.json`` and ``report.md`` of one test: every number beside the thesis' (Table 1 and
the text of §4.1.1 / A.4), with a plain better/worse column."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from cg.vtk import atomic_path

from . import simparams
from .config import QUANTITY_LABELS, REGION_FRAC, TABLE1_GRADES, VARIANT_OF
from .jsonio import clean as _clean, jdefault as _jdefault

# metric keys reported per kind, in order (headline first); all have mean_abs ± std_abs
ROWS = {
    "iso": ["rho", "P", "tr_eps", "tr_eps_rate", "S", "u_x", "v_x", "boundary_distance_r",
            "rho_as_thesis", "tr_eps_lagrangian", "tr_eps_as_thesis", "tr_eps_rate_instantaneous",
            "S_instantaneous", "u_x_slab",
            "u_x_corrected", "u_x_averaged", "v_x_slab", "v_x_corrected", "v_x_averaged",
            "tr_eps_rate_window", "S_window", "v_x_window",
            "tr_eps_rate_displacement", "S_displacement", "v_x_displacement",
            "tr_eps_eulerian", "tr_eps_rate_a42", "sigma_xx", "sigma_yy", "sigma_zz"],
    "gravity": ["P_z", "P_t", "u_z_top", "sigma_zz_z", "P_z_slab", "P_t_slab", "u_z_top_slab",
                "u_z_top_corrected"],
    # (triax tr ε crosses zero, so its relative error is meaningless: metrics.json only;
    #  shear S: the wall power is tiny and S_CG is noise, metrics.json only)
    "triax": ["eps_xx", "eps_yy", "eps_zz", "eps_xx_sample", "eps_yy_sample", "eps_zz_sample",
              "eps_xx_lagrangian", "eps_yy_lagrangian",
              "eps_zz_lagrangian", "eps_xx_as_thesis", "eps_yy_as_thesis", "eps_zz_as_thesis",
              "eps_xx_eulerian", "eps_yy_eulerian",
              "eps_zz_eulerian", "P", "sigma_xx", "sigma_yy", "sigma_zz"],
    "shear": ["eps_xz", "eps_xz_sample", "u_x_z"],
}


def headline(m):
    """(mean, std) of a metric entry (boundary distance: value in r̄)."""
    if m is None:
        return None, None
    if "mean_abs" in m:
        return m.get("mean_abs"), m.get("std_abs")
    if "value" in m:
        return m.get("value"), None
    return None, None


VERDICTS = ("better", "within spread", "worse")


def verdict(ours, thesis, ours_sd=None, thesis_sd=None):
    """Our mean error against the thesis': "within spread" when they differ by less than the
    larger of the two standard deviations (neither is distinguishable from the other), else
    "better" or "worse"; "—" without a thesis number."""
    if ours is None or thesis is None:
        return "—"
    spread = max([sd for sd in (ours_sd, thesis_sd) if sd is not None], default=0.0)
    if abs(ours - thesis) <= spread or math.isclose(ours, thesis, rel_tol=1e-9):
        return "within spread"
    return "better" if ours < thesis else "worse"


def thesis_entry(spec, key):
    """The thesis' number for a metric: its own, or that of the quantity it is a variant of."""
    return spec.thesis.get(key) or spec.thesis.get(VARIANT_OF.get(key))


def count_verdicts(rows, key="verdict"):
    """{"better": n, "within spread": n, "worse": n} over rows with a thesis number (variants
    of a quantity, see config.VARIANT_OF, are not counted: the quantity's own row is)."""
    out = dict.fromkeys(VERDICTS, 0)
    for r in rows:
        if r.get("quantity") in VARIANT_OF:
            continue
        if r.get(key) in out:
            out[r[key]] += 1
    return out


def comparison(spec, metrics):
    rows = []
    for key in ROWS[spec.kind]:
        if key not in metrics:
            continue
        ours, ours_sd = headline(metrics[key])
        th = thesis_entry(spec, key)
        th_mean = th["mean_abs"] if th else None
        rows.append({"quantity": key, "label": metrics[key].get("label") or QUANTITY_LABELS.get(key, key),
                     "ours_mean": ours,
                     "ours_std": ours_sd, "n": metrics[key].get("n"),
                     "thesis_mean": th_mean, "thesis_std": th["std_abs"] if th else None,
                     "thesis_window": th["window"] if th else None,
                     "verdict": verdict(ours, th_mean, ours_sd, th["std_abs"] if th else None)})
    return rows


def _fmt(v, pct=True, digits=3):
    if v is None:
        return "—"
    if pct:
        return f"{100 * v:.{max(digits - 2, 1)}f} %"
    return f"{v:.{digits}g}"


def _pm(mean, sd, pct=True):
    if mean is None:
        return "—"
    if sd is None:
        return _fmt(mean, pct)
    return f"{_fmt(mean, pct)} ± {_fmt(sd, pct)}"


ENGINE_LABELS = {"liggghts": "LIGGGHTS", "yade": "YADE"}


def cross_engine(spec, size, comp, other):
    """Per report row, the other engines' headline numbers (from their metrics.json of the
    same test and size)."""
    out = {}
    for eng, data in (other or {}).items():
        if data.get("test") != spec.name or data.get("size") != size:
            continue
        m = data.get("metrics", {})
        out[eng] = {"resultsdir": data.get("run", {}).get("resultsdir"),
                    "n_particles": data.get("run", {}).get("n_particles"),
                    "rows": {c["quantity"]: dict(zip(("mean", "std"), headline(m.get(c["quantity"]))))
                             for c in comp}}
    return out


def write_outputs(spec, resdir: Path, metrics, run_info, figs, other=None):
    resdir = Path(resdir)
    resdir.mkdir(parents=True, exist_ok=True)
    comp = comparison(spec, metrics)
    data = _clean({"test": spec.name, "title": spec.title, "size": run_info["size"],
                   "thesis_column": spec.thesis_column, "thesis_section": spec.thesis_section,
                   "metrics": metrics, "thesis": spec.thesis, "comparison": comp,
                   "thesis_table1_grades": TABLE1_GRADES.get(spec.thesis_column, {}),
                   "figures": figs, "run": run_info,
                   "other_engines": cross_engine(spec, run_info["size"], comp, other)})
    with atomic_path(resdir / "metrics.json") as tmp:
        Path(tmp).write_text(json.dumps(data, indent=2, default=_jdefault) + "\n")
    with atomic_path(resdir / "report.md") as tmp:
        Path(tmp).write_text(render(spec, data))
    return data


def render(spec, data):
    r = data["run"]
    m = data["metrics"]
    size = data["size"]
    L = []
    L.append(f"# {spec.title} — {size} size")
    L.append("")
    L.append(f"Thesis: Ahlman (2020) {spec.thesis_section}, Table 1 column \"{spec.thesis_column}\". "
             f"Engine: {r.get('engine_label', 'LIGGGHTS-PUBLIC 3.8.0')} (the thesis used AGX Dynamics).")
    L.append("")
    L.append("## Setup")
    L.append("")
    L.append("| | |")
    L.append("|---|---|")
    L.append(f"| particles | {r['n_particles']} (total mass {r['total_mass_kg']:.4g} kg) |")
    st = (r.get("simulation") or {}).get("settings") or {}
    if st.get("sample") == "liggghts":
        L.append(f"| sample | the LIGGGHTS sample's packing, converted (`{st.get('sample_source')}`) |")
    L.append(f"| box at t = 0 / end (m) | {' × '.join(f'{v:.4f}' for v in r['box_initial_m'])} / "
             f"{' × '.join(f'{v:.4f}' for v in r['box_final_m'])} |")
    L.append(f"| mean diameter d (mass-weighted) | {r['mean_diameter_m']:.4g} m (r̄ = {r['mean_radius_m']:.4g} m) |")
    L.append(f"| kernel | Gaussian, R = {r['kernel_width_d']:g} d = {r['kernel_width_m']:.4g} m, cutoff 3R |")
    L.append(f"| grid | {' × '.join(map(str, r['grid_shape']))} voxels, L = R/2 = {r['voxel_m']:.4g} m, "
             f"xz-plane through the box centre |")
    L.append(f"| frames | {r['n_frames']} (every dump), t_end = {r['t_end_s']:.4g} s |")
    L.append(f"| central region | middle {100 * REGION_FRAC:g} % of the box in x and z, middle y-layer "
             "(the thesis' black square) |")
    if "window" in r and r["window"]:
        w = r["window"]
        L.append(f"| averaging window | {w[0]:.4g} s < t ≤ {w[1]:.4g} s (after the acceleration phase until "
                 f"the walls stop) |")
    if "rate_window" in r:
        w = r["rate_window"]
        L.append(f"| rate window (tr ε̇, S) | {w[0]:.4g} s < t < {w[1]:.4g} s (walls at full speed) |")
    ke = r.get("kinetic_energy")
    if ke:
        L.append(f"| kinetic energy (window) | max {ke['max_J']:.3g} J, mean {ke['mean_J']:.3g} J: rms particle "
                 f"speed up to {ke['v_rms_max_m_s']:.3g} m/s (mean {ke['v_rms_mean_m_s']:.3g} m/s)"
                 + (f"; wall speed {r['phases']['v_max']:.3g} m/s" if r.get("phases", {}).get("v_max") else "")
                 + " |")
    L.append(f"| VTK series | `{Path(r['vtk_series']).name}` in `{Path(r['vtk_series']).parent}` |")
    tm = r.get("timings", {})
    if tm:
        L.append("| run times | " + ", ".join(f"{k.replace('_s', '')} {v} s" for k, v in tm.items()
                                             if v is not None) + " |")
    L.append("")
    L.append("## Errors against the engine references")
    L.append("")
    L.append("Mean |relative error| ± standard deviation over the window (profiles: over the central "
             "interval, normalised by max |analytic| for u_x, v_x as in the thesis; P(z) locally).")
    L.append("")
    eng = r.get("engine", "liggghts")
    others = data.get("other_engines") or {}
    ocols = "".join(f" {ENGINE_LABELS.get(e, e)} (same test) |" for e in others)
    L.append(f"| quantity | compared | ours ({ENGINE_LABELS.get(eng, eng)}) |{ocols} thesis (Table 1 / text) "
             "| thesis window | ours vs thesis |")
    L.append("|---|---|---|" + "---|" * len(others) + "---|---|---|")

    def cell(mean, sd, pct):
        if pct:
            return _pm(mean, sd, pct)
        return f"{mean:.2f} r̄" if mean is not None else "—"

    for c in data["comparison"]:
        pct = c["quantity"] != "boundary_distance_r"
        ours = cell(c["ours_mean"], c["ours_std"], pct)
        th = cell(c["thesis_mean"], c["thesis_std"], pct)
        oc = "".join(f" {cell(o['rows'].get(c['quantity'], {}).get('mean'), o['rows'].get(c['quantity'], {}).get('std'), pct)} |"
                     for o in others.values())
        L.append(f"| `{c['quantity']}` | {c['label']} | {ours} |{oc} {th} | {c['thesis_window'] or ''} | "
                 f"**{c['verdict']}** |")
    if others:
        L.append("")
        L.append("Other engines' columns: " + "; ".join(
            f"{ENGINE_LABELS.get(e, e)} from `{o['resultsdir']}` ({o['n_particles']} particles)"
            for e, o in others.items()) + ". The two engines run the same protocol, materials and "
            "time step; see the README (\"LIGGGHTS and YADE\") for why they differ.")
    L.append("")
    worse = [c for c in data["comparison"] if c["verdict"] == "worse"]
    better = [c for c in data["comparison"] if c["verdict"] == "better"]
    n = count_verdicts(data["comparison"])
    L.append(f"Against the thesis: {n['better']} better, {n['within spread']} within spread "
             f"(|ours − thesis| ≤ the larger standard deviation), {n['worse']} worse.")
    L.append("")
    if worse:
        L.append("**Worse than the thesis:** " + "; ".join(
            f"`{c['quantity']}` ({_fmt(c['ours_mean'], c['quantity'] != 'boundary_distance_r')} vs "
            f"{_fmt(c['thesis_mean'], c['quantity'] != 'boundary_distance_r')})" for c in worse) + ".")
        L.extend(_why_worse(worse, m))
    else:
        L.append("**Worse than the thesis:** none of the quantities with a thesis number.")
    if better:
        L.append("")
        L.append("Better than the thesis: " + ", ".join(f"`{c['quantity']}`" for c in better) + ".")
    L.append("")
    L.extend(_details(spec, m, r))
    L.append("")
    L.append("## Figures")
    L.append("")
    for name, desc in data["figures"].items():
        L.append(f"- `figures/{name}`: {desc}")
    L.append("")
    grades = data.get("thesis_table1_grades") or {}
    if grades:
        L.append("## Thesis Table 1 grades for this test (qualitative)")
        L.append("")
        L.append(", ".join(f"{k}: {v}" for k, v in grades.items()))
        L.append("")
    L.extend(_caveats(spec, size, r, eng))
    return "\n".join(L) + "\n"


def _why_worse(worse, m):
    """For the losing rows that measure a quantity another way (config.VARIANT_OF): the
    quantity's own row beside it, and where the variant is a slab profile of the dumped
    velocities, the same velocities in averaged coordinates, so that the run itself shows
    which of the two (the velocities or the slab) makes the loss."""
    L = []
    for c in worse:
        q = c["quantity"]
        base = VARIANT_OF.get(q)
        own = m.get(base) if base else None
        if not isinstance(own, dict) or own.get("mean_abs") is None:
            continue
        txt = (f"- `{q}` measures `{base}` another way ({QUANTITY_LABELS.get(q, q)}); the row "
               f"`{base}` itself ({own.get('label') or QUANTITY_LABELS.get(base, base)}) is "
               f"{_fmt(own['mean_abs'])}")
        alt = m.get(f"{base}_averaged")
        if q.endswith(("_slab", "_corrected")) and isinstance(alt, dict) and alt.get("mean_abs") is not None:
            slab = alt["mean_abs"] < 0.5 * c["ours_mean"]
            txt += (f"; the same dumped velocities in averaged coordinates (`{base}_averaged`) give "
                    f"{_fmt(alt['mean_abs'])}, so "
                    + ("the slab's thin central band, more than the velocities, makes the loss"
                       if slab else "the dumped velocities, more than the slab, make the loss"))
        L.append(txt + ".")
    return ([""] + L) if L else []


def lattice_line(lat):
    """The report's line on whether the cubic lattice held (``lattice`` of metrics.json)."""
    mx = lat.get("wall_pressure_spread_max")
    peak = (f"largest after the walls start pressing {100 * mx:.2g} %" if mx is not None
            else "the walls never pressed on it")
    return (f"- Did the lattice hold: the six wall pressures at the end spread by "
            f"{100 * lat['wall_pressure_spread']:.2g} % of their mean ({peak}; "
            f"limit {100 * lat['limit']:g} %): {'held' if lat['held'] else 'buckled'} "
            "(`lattice` in metrics.json).")


def _details(spec, m, r):
    L = ["## Details", ""]
    q = m.get("quasi_static")
    if q:
        parts = []
        if q.get("inertial_number_max") is not None:
            parts.append(f"inertial number I = γ̇ d/√(P/ρ_s) up to {q['inertial_number_max']:.2g} "
                         f"(median {q['inertial_number_median']:.2g}) over the window")
        if q.get("kinetic_to_wall_work") is not None:
            parts.append(f"largest kinetic energy of the dumps {q['ke_max_J']:.3g} J = "
                         f"{100 * q['kinetic_to_wall_work']:.2g} % of the walls' work "
                         f"({q['wall_work_J']:.4g} J)")
        if q.get("kinetic_to_potential") is not None:
            parts.append(f"kinetic energy at the end {q['ke_end_J']:.3g} J = "
                         f"{100 * q['kinetic_to_potential']:.2g} % of the potential energy the "
                         f"settling released ({q['potential_released_J']:.4g} J)")
        if parts:
            L.append("- How quasi-static: " + "; ".join(parts) + " (`quasi_static` in metrics.json).")
    vw = m.get("velocity_window")
    if vw:
        per = ", ".join(f"{a} {1e3 * v:.1f} ms" for a, v in vw["periods"].items() if v)
        wins = ", ".join(f"{k} {1e3 * v:.0f} ms" for k, v in vw["windows_s"].items())
        if vw.get("mode"):
            L.append(f"- Which velocities the rate rows take: the packing rings between the walls "
                     f"(net wall force autocorrelation, wall log: period {per}); a window shorter "
                     f"than a period keeps part of that rigid motion in v. Windows: {wins}; the "
                     f"rows take `{vw['mode']}` velocities, the shortest window covering "
                     f"{1e3 * vw['period_s']:.1f} ms (`velocity_window` in metrics.json).")
        else:
            L.append(f"- Which velocities the rate rows take: no oscillation between the walls in "
                     f"the wall log; windows {wins}; the rows take the engine's window.")
        drift = [(k, m[k]) for k in ("v_x_window", "v_x_displacement", "v_x")
                 if m.get(k, {}).get("sample_mean_v_x_rel") is not None]
        if drift:
            L.append("- The packing's own mean v_x over each window at its profile frame (relative "
                     "to the box centre's, over the profile's norm; from the particles, a "
                     "diagnostic): " + "; ".join(
                         f"`{m[k].get('promoted_from', k)}` window [{e['window'][0]:.4g}, "
                         f"{e['window'][1]:.4g}] s: {100 * e['sample_mean_v_x_rel']:+.1f} % "
                         f"(profile signed error {100 * e['bias']:+.1f} %)"
                         for k, e in drift) + ".")
    if m.get("sample"):
        from .sample import describe

        L.append(describe(m["sample"]))
    if m.get("lattice"):
        L.append(lattice_line(m["lattice"]))
    h = m.get("heterogeneity")
    if h:
        pct = lambda v: ", ".join(f"{100 * x:+.1f} %" for x in v)          # noqa: E731
        L.append(f"- How uniform the run is (the particles' own best affine strain, no kernel, at "
                 f"t = {h['t']:.4g} s, against the walls' ε_xx, ε_yy, ε_zz): the central region "
                 f"the slab grid sees ({h['central_slab']['n']} particles) "
                 f"{pct(h['central_slab']['relative_to_walls'])}; the whole sample "
                 f"{pct(h['whole_sample']['relative_to_walls'])}. The central-region rows "
                 "(`eps_ii_lagrangian`, `eps_ii_as_thesis`) inherit the first, whatever the CG; "
                 "`eps_ii_sample` compares the same region as the walls (`heterogeneity` in "
                 "metrics.json).")
    if spec.kind == "iso":
        for k in ("u_x", "v_x"):
            if k in m:
                e = m[k]
                what = f" ({e['label']})" if e.get("label") else ""
                L.append(f"- `{k}` profile{what} at t = {e['t']:.4g} s over {e['interval'][0]:.4f} < x < "
                         f"{e['interval'][1]:.4f} m: error > 5 % within {e['boundary_distance']:.4f} m of the "
                         f"walls ({e['boundary_distance_r']:.2f} r̄; lo {e['boundary_distance_lo']:.4f} m, "
                         f"hi {e['boundary_distance_hi']:.4f} m). Thesis: 4.8 cm = 2.7 r̄.")
            for v in ("", "slab", "corrected", "averaged"):
                e = m.get(f"{k}_{v}") if v else m.get(k)
                if not e or (not v and e.get("within_noise") is None):
                    continue
                v = v or "this row"
                noise = ("" if e.get("within_noise") is None else
                         f"; the error is within {e['noise_sigmas']:g} standard errors at "
                         f"{100 * e['within_noise']:.0f} % of the interval's points (median "
                         f"stderr {e['stderr_median']:.3g}"
                         + (", per voxel: the band mean is less noisy)" if v == "corrected" else ")"))
                L.append(f"  - {v}: mean error {100 * e['mean_abs']:.2f} % ± {100 * e['std_abs']:.2f} %, "
                         f"error > 5 % within {e['boundary_distance_r']:.2f} r̄ of the walls{noise}.")
        e = m.get("tr_eps_lagrangian")
        if e and e.get("mean_abs") is not None:
            eul = m.get("tr_eps_as_thesis") or m.get("tr_eps")
            L.append(f"- Lagrangian description (kernels at the reference positions): det F − 1 against "
                     f"ΔV/V0 {100 * e['mean_abs']:.2f} % ± {100 * e['std_abs']:.2f} % (tr ε, Eulerian, "
                     f"against the same: {100 * eul['mean_abs']:.2f} %).")
            reg = m.get("tr_eps") if (m.get("tr_eps") or {}).get("promoted_from") == "tr_eps_region" else None
            if reg and reg.get("mean_abs") is not None:
                L.append(f"- Like with like in region: det F − 1 against the bulk's volume strain from exact "
                         f"densities, ρ_ex(0)/ρ_ex(t) − 1 of the middle of the box (it moves with the walls) "
                         f"{100 * reg['mean_abs']:.2f} % ± {100 * reg['std_abs']:.2f} % (signed "
                         f"{100 * reg['bias']:+.2f} %); against the same of the slab's central region "
                         f"{100 * reg['slab']['mean_abs']:.2f} % (signed {100 * reg['slab']['bias']:+.2f} %). "
                         f"ΔV/V0 of the wall box counts the looser wall layers too.")
        for k, lab in (("sigma_offdiag_ratio", "σ_ij (i≠j) / mean |σ_ii|"),
                       ("eps_offdiag_ratio", "ε_ij (i≠j) / mean |ε_ii|")):
            if m.get(k) is not None:
                L.append(f"- {lab} over the window: {100 * m[k]:.2f} % (analytically 0; thesis: "
                         f"\"a few percent\" for σ).")
        e = m.get("rho")
        if e and e.get("bulk_over_box") is not None:
            th = m.get("rho_as_thesis") or {}
            L.append(f"- Density, like with like in region: ρ_CG of the central region against the exact density "
                     f"of the middle of the box {100 * e['mean_abs']:.2f} % ± {100 * e['std_abs']:.2f} % (against "
                     f"that of the slab's central region {100 * e['slab']['mean_abs']:.2f} %); against M/V of the "
                     f"wall box (the thesis' reference) {100 * th.get('mean_abs', float('nan')):.2f} %. The exact "
                     f"density of the middle of the box is {100 * e['bulk_over_box']:+.2f} % above M/V: the "
                     f"packing is looser at the walls, and that, not the CG, is the error against M/V.")
        for k in ("rho", "P", "tr_eps", "tr_eps_rate", "S"):
            if k in m and m[k].get("bias") is not None:
                L.append(f"- `{k}`: signed mean error {100 * m[k]['bias']:+.2f} %, max {100 * m[k]['max_abs']:.2f} %, "
                         f"{m[k]['n']} frames.")
    elif spec.kind == "gravity":
        e = m.get("P_z", {})
        if e:
            L.append(f"- Eq. (15) with ρ = M/V = {e['rho']:.5g} kg/m³, z_top = {e['z_top']:.4f} m "
                     f"({'top wall, still pressed' if e['top_in_contact'] else 'free surface'}), "
                     f"p_top = {e['p_top']:.4g} Pa (top wall pressure), "
                     f"g = {r['sim_params']['gravity']:g} m/s² (the run's).")
            L.append(f"- P(z) interval {e['interval'][0]:.4f} < z < {e['interval'][1]:.4f} m, error > 5 % within "
                     f"{e['boundary_distance']:.4f} m of a wall ({e['boundary_distance_r']:.2f} r̄).")
        mono = m.get("P_z_monotone")
        if mono:
            L.append(f"- P_CG(z) monotone (non-increasing upwards, tolerance {mono['tolerance_Pa']:.3g} Pa): "
                     f"{mono['monotone']} ({mono['n_increasing_steps']} of {mono['n']} steps increase).")
        pt = m.get("P_t")
        if pt:
            L.append(f"- P_t at z = {pt['z_probe']:.4f} m: CG {pt['P_cg']:.5g} Pa vs {pt['P_ana']:.5g} Pa at "
                     f"t = {pt['t']:.4g} s (signed {100 * pt['bias']:+.2f} %).")
        u = m.get("u_z_top")
        if u:
            L.append(f"- top wall as the probe (from t = {u['t_probe_start']:.3g} s; rests on the packing "
                     f"with {u['force_N']:.3g} N): travel {u['u_ref']:.4g} m; CG u_z at the top layer "
                     f"(z = {u['z_layer']:.4f} m, one r̄ below the wall) {u['u_cg']:.4g} m (abs error "
                     f"{u['abs_error']:.3g} m, signed {100 * u['bias']:+.2f} %). Thesis (cubic): −5.5e-4 m, −2.1 %.")
            us = m.get("u_z_top_slab")
            if us and u.get("promoted_from"):
                L.append(f"- that u_z is `{u['promoted_from']}` (averaged coordinates, the walls' "
                         f"linear fit); the slab's plain kernel reads {us['u_cg']:.4g} m there "
                         f"(signed {100 * us['bias']:+.2f} %): it also weighs the layers below, "
                         "which settled less, and nothing above the wall (`u_z_top_slab`).")
        elif spec.thesis.get("u_z_top"):
            L.append("- the top wall did not act as a probe (it never moved, or is still moving at the "
                     "end): no `u_z_top`.")
        up = m.get("u_z_top_particles")
        if up:
            slab = (f"; the slab's plain kernel {up['u_cg_slab']:.4g} m "
                    f"({100 * up['rel_diff_slab']:+.2f} %)" if up.get("profile", "slab") != "slab"
                    and up.get("u_cg_slab") is not None else "")
            L.append(f"- consistency check (not a result): CG u_z ({up.get('profile', 'slab')} profile, "
                     f"as the row) at the mean height of the {up['n_top_particles']} top-layer "
                     f"particles {up['u_cg']:.4g} m vs their mean displacement {up['u_particles']:.4g} m "
                     f"({100 * up['rel_diff']:+.2f} %){slab}.")
        if e and e.get("side_pressure_ratio") is not None and e["side_pressure_ratio"] < 0.05:
            L.append(f"- The side walls carry {100 * e['side_pressure_ratio']:.2g} % of the bottom pressure: "
                     "the lattice transmits no lateral stress, so P = −σ_zz/3 and cannot follow the "
                     "liquid model ρ g h; compare `sigma_zz_z`.")
        if "sigma_zz_z" in m:
            s = m["sigma_zz_z"]
            L.append(f"- −σ_zz,CG(z) against the same line: {_pm(s['mean_abs'], s['std_abs'])} "
                     "(the vertical force balance; P also contains the lateral stresses, which a "
                     "granular packing does not carry like a liquid).")
    elif spec.kind == "triax":
        L.append("- ε_ii from the wall planes: thesis definition (L − L0)/L0 (Eq. 13b) and the Eulerian "
                 "(L − L0)/L (what ∂u/∂x in the current configuration gives for affine motion).")
    elif spec.kind == "shear":
        te = m.get("tr_eps_abs_mean", {})
        if te.get("value") is not None:
            L.append(f"- mean |tr ε_CG| over the window: {te['value']:.3g} (Eq. 14c: 0).")
        ph = r.get("phases", {})
        if ph:
            L.append(f"- ω reaches {ph['omega_max']:.3g} rad/s at t = {ph['t_full']:.4g} s; walls stop at "
                     f"t = {ph['t_stop']:.4g} s, θ = {np.degrees(ph['theta_end']):.3g}°.")
    return L


def _caveats(spec, size, r, engine="liggghts"):
    L = ["## Differences from the thesis", ""]
    L.append(f"- Engine: {ENGINE_LABELS.get(engine, engine)} Hertz contacts, "
             f"{simparams.describe(r['sim_params'])} (AGX NDEM in the thesis; the run's "
             f"post/{simparams.FILE}); walls move with prescribed velocities (no motor inertia).")
    L.append("- References are computed from the wall log (positions, velocities, forces on the walls) "
             "at every dump: ρ = M/V, P = Σ|F_n|/ΣA, tr ε = ΔV/V0, tr ε̇ = V̇/V = Σ L̇/L, S = −ΣF·v/V. "
             "The thesis' tr ε̇ (A.4.2) was a piecewise fit; it is reported too (`tr_eps_rate_a42`).")
    L.append("- Stress kernel: the exact Gaussian line integral of Eq. (9) for every contact (the thesis "
             "used a Heaviside cube of side 2L for the stress); the kinetic stress is included in σ.")
    ad = (r.get("simulation") or {}).get("adopted")
    if ad:
        L.append(f"- **Adopted simulation**: the run was taken as it is on {ad['at'][:10]} "
                 "(`--adopt-sim`): its engine inputs were "
                 + ("not recorded when it ran" if not ad.get("inputs_before") else
                    "recorded with other hashes") + "; the hashes of today's inputs stand in "
                 "its marker (`run.simulation.adopted` in metrics.json).")
    if size == "small":
        L.append(f"- **Small size**: the sample is only ≈ 6 mean diameters wide, so R = {r['kernel_width_d']:g} d "
                 "(not 1.5 d) and every quantity is closer to the walls (in units of R) than in the "
                 "thesis; the numbers are a smoke test, not a reproduction.")
    if spec.kind == "shear":
        L.append("- ε_xz reference = ½ tan θ (Eq. 13c prints (L/2) tan θ, which is not dimensionless). "
                 "Our ω ramp lasts TRAMP = 0.25 s (sims/liggghts/in.shear), the thesis' 0.1 s, so the "
                 "window starts when ω reaches its maximum.")
    if spec.kind == "gravity":
        L.append("- The top wall stays fixed (the thesis lowered a light top wall after 2 s to find the "
                 "top); P_ana includes the remaining top-wall pressure p_top.")
    return L
