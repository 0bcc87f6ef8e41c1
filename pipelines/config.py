"""The six thesis tests (§3.1.3) and what each pipeline compares, plus the thesis' numbers
(Table 1 and the text of §4.1.1, A.4.5–A.4.9) typed in for the report."""
from __future__ import annotations

from dataclasses import dataclass, field

# Coarse-graining setup, thesis §2.4.3 / §4.1 / Fig. 19: R = 2L = 1.5 d, {N, 3, N}, xz-plane.
N_VOXELS = 50
THICKNESS = 3
# kernel width R in units of the mass-weighted mean diameter d, per size.  The thesis' 1.5 d is
# used at full size.  The small samples are only ~6 d wide (0.21 m, d = 3.5 cm): with R = 1.5 d
# the kernel cutoff 3R = 4.5 d reaches every wall from every voxel and no voxel is free of the
# boundary (centre density −14 %, pressure −17 %), so small runs use R = 1.0 d (same rule
# R = 2L).  Override with --width-d.
WIDTH_D = {"full": 1.5, "small": 1.0}
REGION_FRAC = 0.5       # central ("black square") region: the middle 50 % of the box in x and z
PROFILE_THRESHOLD = 0.05
# LIGGGHTS dump interval per size (None: the sims' default, 800 steps at full size, 80 small)
DUMPEVERY_FULL = {"iso": 400}

# Margins of the profile intervals, in units of the kernel width R (boundary effects scale with R).
# Thesis: u_x, v_x on −0.37 < x < 0.37 m in a 0.834 m box, i.e. 4.8 cm = 0.91 R from the walls
# (R = 5.25 cm); P(z) on −0.34 < z < 0.34 m in the 0.86 m box: 9 cm = 1.7 R.
MARGIN_R = {"iso": 0.91, "gravity": 1.7, "shear": 0.91}


@dataclass(frozen=True)
class TestSpec:
    name: str
    sim: str                 # run.sh TEST
    sample: str              # random | cubic
    kind: str                # iso | gravity | triax | shear
    title: str
    thesis_column: str       # Table 1 column
    thesis_section: str
    window_offset: float = 0.0   # window starts this long after the acceleration phase
    moving_walls: tuple = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")
    thesis: dict = field(default_factory=dict)
    liggghts_vars: str = ""      # -var overrides this test always passes to LIGGGHTS (run.sh)


def _t(mean, std=None, where="", note=""):
    return {"mean_abs": mean, "std_abs": std, "window": where, "note": note}


TESTS = {
    "iso": TestSpec(
        "iso", "iso", "random", "iso", "(i) isotropic compression, random configuration",
        "Iso, R", "§4.1.1",
        thesis={
            "rho": _t(0.049, 0.001, "t > 0.6 s"),
            "P": _t(0.085, 0.025, "t > 0.6 s"),
            "tr_eps": _t(0.036, 0.026, "t > 0.6 s"),
            "tr_eps_rate": _t(0.062, 0.074, "t > 0.6 s"),
            "S": _t(0.090, 0.075, "t > 0.6 s"),
            "u_x": _t(0.025, 0.030, "−0.37 < x < 0.37 m, t = 1.076 s"),
            "v_x": _t(0.12, 0.08, "−0.37 < x < 0.37 m, t = 1.076 s"),
            "boundary_distance_r": _t(2.7, None, "4.8 cm", "from the u_x, v_x profiles"),
        }),
    "iso-cubic": TestSpec(
        "iso-cubic", "iso", "cubic", "iso", "(ii) isotropic compression, simple cubic formation",
        "Iso, C", "A.4.5",
        thesis={
            "u_x": _t(0.029, 0.033, "−0.42 < x < 0.42 m"),
            "v_x": _t(0.012, 0.014, "−0.42 < x < 0.42 m"),
        },
        # no damping in the wall contacts: the moving mesh walls' per-contact velocity carries
        # round-off that seeds the lattice's buckling (sims/liggghts/inc/materials.in)
        liggghts_vars="-var E_REST_W 1.0"),
    "gravity": TestSpec(
        "gravity", "gravity", "random", "gravity", "(iii) gravity, random configuration",
        "Grav, R", "A.4.7", moving_walls=(),
        thesis={
            "P_z": _t(0.065, 0.060, "−0.34 < z < 0.34 m, t = 2.4 s"),
            "P_t": _t(0.059, None, "z = −0.34 m, t = 2.4 s", "one value (end of the run)"),
        }),
    "gravity-cubic": TestSpec(
        "gravity-cubic", "gravity", "cubic", "gravity", "(iv) gravity, simple cubic formation",
        "Grav, C", "A.4.6", moving_walls=(),
        thesis={
            "u_z_top": _t(0.021, None, "t = 2.4 s", "signed −0.021 (−5.5e-4 m): top-layer travel"),
        }),
    "triax": TestSpec(
        "triax", "triax", "random", "triax", "(v) triaxial test, random configuration",
        "Triax, R", "A.4.8", window_offset=0.1, moving_walls=("zlo", "zhi"),
        thesis={
            "eps_xx": _t(0.25, 0.08, "t > 0.7 s"),
            "eps_yy": _t(0.073, 0.122, "t > 0.7 s"),
            "eps_zz": _t(0.021, 0.011, "t > 0.7 s"),
        }),
    "shear": TestSpec(
        "shear", "shear", "random", "shear", "(vi) simple shear, random configuration",
        "Shear, R", "A.4.9", moving_walls=(),
        thesis={
            "eps_xz": _t(0.27, 0.10, "t > 0.6 s"),
        }),
}

# Table 1, qualitative grades (for the report)
TABLE1_GRADES = {
    "Iso, R": {"rho": "excellent", "u_i": "very good", "v_i": "okay", "P": "very good",
               "sigma_ii": "very good", "sigma_ij": "good", "tr_eps": "excellent",
               "eps_ii": "good", "eps_ij": "okay", "eps_rate_ii": "very good", "S": "good"},
    "Iso, C": {"u_i": "excellent", "v_i": "excellent", "sigma_ij": "excellent", "tr_eps": "good",
               "eps_ii": "good", "eps_ij": "excellent"},
    "Grav, R": {"u_i": "very good", "P": "very good", "sigma_ii": "very good",
                "sigma_ij": "very good", "tr_eps": "good", "eps_ii": "poor", "eps_ij": "poor",
                "eps_rate_ii": "good", "S": "good"},
    "Grav, C": {"u_i": "excellent", "sigma_ij": "excellent", "tr_eps": "excellent",
                "eps_ii": "excellent", "eps_ij": "excellent"},
    "Triax, R": {"u_i": "very good", "tr_eps": "good", "eps_ii": "very good", "eps_ij": "good"},
    "Shear, R": {"u_i": "good", "tr_eps": "good", "eps_ii": "poor", "eps_ij": "okay"},
}

# what each metric key means (report rows)
QUANTITY_LABELS = {
    "rho": "ρ_CG vs M/V (wall box)",
    "P": "P_CG vs (p_x+p_y+p_z)/3 of the walls (A.4.1 for a cube)",
    "sigma_xx": "−σ_xx,CG vs (p_xlo+p_xhi)/2",
    "sigma_yy": "−σ_yy,CG vs (p_ylo+p_yhi)/2",
    "sigma_zz": "−σ_zz,CG vs (p_zlo+p_zhi)/2",
    "tr_eps": "tr ε_CG vs ΔV/V0 (Eq. 7, thesis definition)",
    "tr_eps_eulerian": "tr ε_CG vs Σ (L−L0)/L (affine, Eulerian)",
    "tr_eps_rate": "tr ε̇_CG vs V̇/V from wall speeds",
    "tr_eps_rate_a42": "tr ε̇_CG vs A.4.2 piecewise estimate",
    "S": "S_CG vs wall power / V (A.4.3)",
    "u_x": "u_x,CG(x) vs affine Eq. (11a), central interval",
    "v_x": "v_x,CG(x) vs affine Eq. (12a), central interval",
    "boundary_distance_r": "distance from walls where profile error > 5 % (in r̄)",
    "P_z": "P_CG(z) vs p_top + ρ g (z_top − z) (Eq. 15)",
    "P_t": "P_CG(z_probe) vs Eq. (15) at the end",
    "sigma_zz_z": "−σ_zz,CG(z) vs vertical force balance",
    "u_z_top": "u_z,CG at the top layer vs the top wall's travel (probe, A.4.6)",
    "eps_xx": "ε_xx,CG vs (L−L0)/L0",
    "eps_yy": "ε_yy,CG vs (L−L0)/L0",
    "eps_zz": "ε_zz,CG vs (L−L0)/L0",
    "eps_xx_eulerian": "ε_xx,CG vs (L−L0)/L",
    "eps_yy_eulerian": "ε_yy,CG vs (L−L0)/L",
    "eps_zz_eulerian": "ε_zz,CG vs (L−L0)/L",
    "eps_xz": "ε_xz,CG vs ½ tan θ",
    "u_x_z": "u_x,CG(z) vs tan θ (z − z_c), central interval",
    "u_x_corrected": "u_x(x) as u_x, near-wall corrected (domain walls, linear fit)",
    "v_x_corrected": "v_x(x) as v_x, near-wall corrected (domain walls, linear fit)",
    "u_x_averaged": "u_x(x) in averaged coordinates (kernel across y, z between the walls; linear fit)",
    "v_x_averaged": "v_x(x) in averaged coordinates (kernel across y, z between the walls; linear fit)",
    "tr_eps_lagrangian": "det F − 1 (Lagrangian, F = ∂x/∂X) vs ΔV/V0: like with like",
    "eps_xx_lagrangian": "ε_xx (Lagrangian, sym ∂u/∂X) vs (L−L0)/L0: like with like",
    "eps_yy_lagrangian": "ε_yy (Lagrangian, sym ∂u/∂X) vs (L−L0)/L0: like with like",
    "eps_zz_lagrangian": "ε_zz (Lagrangian, sym ∂u/∂X) vs (L−L0)/L0: like with like",
    "u_z_top_slab": "u_z,CG at the top layer on the slab, plain kernel (the thesis' field), vs the top wall's travel",
    "u_z_top_corrected": "u_z at the top layer as u_z_top, near-wall corrected slab (domain walls, linear fit)",
    "P_z_slab": "P_CG(z) on the slab, plain kernel, vs Eq. (15)",
    "P_t_slab": "P_CG(z_probe) on the slab, plain kernel, vs Eq. (15) at the end",
    "tr_eps_as_thesis": "tr ε_CG (Eulerian) vs ΔV/V0, as the thesis compared them",
    "rho_as_thesis": "ρ_CG (central region) vs M/V (wall box), as the thesis compared them",
    "rho_region": "ρ_CG vs the exact density of the bulk (middle of the box): like with like in region",
    "tr_eps_region": "det F − 1 vs the bulk's volume strain from exact densities: like with like in region",
    "eps_xx_as_thesis": "ε_xx,CG (Eulerian) vs (L−L0)/L0, as the thesis compared them",
    "eps_yy_as_thesis": "ε_yy,CG (Eulerian) vs (L−L0)/L0, as the thesis compared them",
    "eps_zz_as_thesis": "ε_zz,CG (Eulerian) vs (L−L0)/L0, as the thesis compared them",
    "u_x_slab": "u_x,CG(x) on the slab (the thesis' profile) vs affine Eq. (11a)",
    "v_x_slab": "v_x,CG(x) on the slab, dumped velocities (the thesis' profile) vs Eq. (12a)",
    "tr_eps_rate_instantaneous": "tr ε̇_CG from the dumped velocities vs V̇/V from wall speeds",
    "S_instantaneous": "S_CG from the dumped velocities vs wall power / V (A.4.3)",
    "eps_xz_sample": "ε_xz (Lagrangian) averaged over the whole sample vs ½ tan θ",
    "eps_xx_sample": "ε_xx (Lagrangian) averaged over the whole sample vs (L−L0)/L0",
    "eps_yy_sample": "ε_yy (Lagrangian) averaged over the whole sample vs (L−L0)/L0",
    "eps_zz_sample": "ε_zz (Lagrangian) averaged over the whole sample vs (L−L0)/L0",
    "tr_eps_rate_window": "tr ε̇ from the engine's window-averaged velocities vs the walls' over the same window",
    "S_window": "S from the engine's window-averaged velocities vs the walls' power over the same window",
    "v_x_window": "v_x(x) averaged coordinates, window-averaged velocities, vs the walls' window speeds",
    "tr_eps_rate_displacement": "tr ε̇ from displacement velocities (2 dumps) vs the walls' over the same window",
    "S_displacement": "S from displacement velocities (2 dumps) vs the walls' power over the same window",
    "v_x_displacement": "v_x(x) averaged coordinates, displacement velocities, vs the walls' window speeds",
}
#: rows that measure a thesis quantity another way: shown against that quantity's thesis
#: number, not counted in the verdict totals (the quantity's own row is)
VARIANT_OF = {"u_x_corrected": "u_x", "v_x_corrected": "v_x", "u_x_averaged": "u_x",
              "v_x_averaged": "v_x", "tr_eps_lagrangian": "tr_eps",
              "eps_xx_lagrangian": "eps_xx", "eps_yy_lagrangian": "eps_yy",
              "eps_zz_lagrangian": "eps_zz", "tr_eps_rate_displacement": "tr_eps_rate",
              "S_displacement": "S", "v_x_displacement": "v_x", "u_x_slab": "u_x",
              "tr_eps_rate_window": "tr_eps_rate", "S_window": "S", "v_x_window": "v_x",
              "eps_xx_sample": "eps_xx", "eps_yy_sample": "eps_yy", "eps_zz_sample": "eps_zz",
              "eps_xz_sample": "eps_xz",
              "v_x_slab": "v_x", "tr_eps_rate_instantaneous": "tr_eps_rate",
              "S_instantaneous": "S", "P_z_slab": "P_z", "P_t_slab": "P_t",
              "tr_eps_as_thesis": "tr_eps", "rho_as_thesis": "rho", "rho_region": "rho",
              "tr_eps_region": "tr_eps", "u_z_top_slab": "u_z_top",
              "u_z_top_corrected": "u_z_top", "u_z_top_averaged": "u_z_top",
              "eps_xx_as_thesis": "eps_xx",
              "eps_yy_as_thesis": "eps_yy", "eps_zz_as_thesis": "eps_zz"}
