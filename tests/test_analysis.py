"""Known answers for the analysis of every thesis test (pipelines/analysis.py).

Synthetic series of exact fields (tests/synthetic.py: affine compression, hydrostatic
gravity with the probe wall, simple shear) go through the same path as a real run — .vti
frames read back by ``load_series``, then ``analyse`` — and every metric must come out at its
known value: 0 to round-off where the CG field is the reference's own continuum field, the
second-order difference where the thesis' definition differs from the Eulerian field, and a
5 % perturbation of one component at its exact effect.
"""
import numpy as np
import pytest

import synthetic as syn
from pipelines import analysis
from pipelines import references as ref

EXACT = 1e-12


def _run(ctx, writer):
    s = analysis.load_series(writer, ctx, _select(ctx, writer))
    return (*analysis.analyse(ctx, s), s)


def _select(ctx, writer):
    """The frames whose slices the pipelines keep (profiles): all of them here."""
    return [t for _, t in writer.frames()]


def _scale(field, idx, f=1.05):
    def perturb(fs):
        fs[field][idx] *= f
    return perturb


def _window_rows(ctx, s, t_from, t_to, include_to=True):
    from pipelines import metrics as M
    w = M.window(s.time, t_from, t_to, include_to)
    return ref.rows_at_steps(ctx.wall_log, s.step[w])


# ---------------------------------------------------------------------------------------------
# iso
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def iso_exact(tmp_path_factory):
    ctx, w = syn.iso(tmp_path_factory.mktemp("iso"))
    return (ctx, *_run(ctx, w))


def test_iso_exact_affine_field_gives_zero_errors(iso_exact):
    ctx, m, info, plot, s = iso_exact
    for k in ("rho", "P", "sigma_xx", "sigma_yy", "sigma_zz", "tr_eps_eulerian", "tr_eps_rate", "S"):
        assert m[k]["n"] >= 10, k
        assert m[k]["mean_abs"] < EXACT and m[k]["max_abs"] < EXACT, (k, m[k])
    for k in ("u_x", "v_x"):
        assert m[k]["max_abs"] < EXACT, (k, m[k])
        assert m[k]["boundary_distance"] == 0.0
    assert m["boundary_distance_r"]["value"] == 0.0
    assert m["sigma_offdiag_ratio"] == 0.0 and m["eps_offdiag_ratio"] == 0.0
    # the window: after the ramp (0.5 + 0.1 s) until the last wall stops
    L0 = np.array([0.88, 0.9, 0.86])
    t_stop = (0.5 + 0.05 + 0.03 * L0 / 0.05).max()
    assert info["window"][0] == pytest.approx(0.6, abs=1e-9)
    assert info["window"][1] == pytest.approx(t_stop, abs=syn.WALLEVERY * syn.DT)
    assert info["rate_window"][1] < info["window"][1]       # first wall stop
    # u_x at compression complete, v_x in the last frame at full speed
    assert plot["profiles"]["u_x"]["t"] >= info["window"][1] - 1e-9
    assert plot["profiles"]["v_x"]["t"] < info["rate_window"][1]


def test_iso_thesis_volume_strain_differs_at_second_order(iso_exact):
    """tr ε_CG (Eulerian, Σ (1 − L0/L)) against ΔV/V0: the known second-order difference."""
    ctx, m, info, _, s = iso_exact
    wl = _window_rows(ctx, s, *info["window"])
    L = ref.box_lengths(ctx.wall_log)
    L0 = L[0]
    cg = np.sum(1 - L0 / L[wl], axis=1)
    thesis = np.prod(L[wl], axis=1) / np.prod(L0) - 1
    e = np.abs(cg / thesis - 1)
    assert m["tr_eps"]["mean_abs"] == pytest.approx(e.mean(), rel=1e-10)
    assert 0.02 < m["tr_eps"]["mean_abs"] < 0.06       # about 3 % at 3 % compression


def test_iso_perturbations_come_out_at_their_size(tmp_path):
    ctx, w = syn.iso(tmp_path / "rho", perturb=_scale("density", Ellipsis))
    m = _run(ctx, w)[0]
    assert m["rho"]["mean_abs"] == pytest.approx(0.05, abs=EXACT)
    assert m["rho"]["bias"] == pytest.approx(0.05, abs=EXACT)
    assert m["P"]["mean_abs"] < EXACT

    ctx, w = syn.iso(tmp_path / "sxx", perturb=_scale("stress", (Ellipsis, 0, 0)))
    m = _run(ctx, w)[0]
    assert m["sigma_xx"]["mean_abs"] == pytest.approx(0.05, abs=EXACT)
    assert m["sigma_yy"]["mean_abs"] < EXACT
    # p_x : p_y : p_z = 1 : 1.02 : 0.98, so P moves by 0.05 p_x / 3 p_x
    assert m["P"]["mean_abs"] == pytest.approx(0.05 / 3, abs=EXACT)

    ctx, w = syn.iso(tmp_path / "vx", perturb=_scale("velocity", (Ellipsis, 0)))
    m, _, plot, s = _run(ctx, w)
    assert m["v_x"]["max_abs"] == pytest.approx(0.05, abs=EXACT)
    p = plot["profiles"]["v_x"]
    x = p["x"][(p["x"] >= p["interval"][0]) & (p["x"] <= p["interval"][1])]
    c = 0.5 * (p["lo"] + p["hi"])
    assert m["v_x"]["mean_abs"] == pytest.approx(0.05 * np.mean(np.abs(x - c)) / np.max(np.abs(x - c)),
                                                 rel=1e-9)
    assert m["u_x"]["max_abs"] < EXACT
    assert m["v_x"]["boundary_distance"] > 0      # outside the interval |v| exceeds its max

    ctx, w = syn.iso(tmp_path / "rate", perturb=_scale("strain_rate", (Ellipsis, 0, 0)))
    m, info, _, s = _run(ctx, w)
    rows = _window_rows(ctx, s, info["rate_window"][0], info["rate_window"][1], include_to=False)
    rate = ref.normal_strain_rates(ctx.wall_log)[rows]
    p = ref.axis_pressures(ctx.wall_log)[rows]
    assert m["tr_eps_rate"]["mean_abs"] == pytest.approx(np.mean(0.05 * rate[:, 0] / rate.sum(1)), rel=1e-9)
    assert m["S"]["mean_abs"] == pytest.approx(
        np.mean(0.05 * p[:, 0] * rate[:, 0] / (p * rate).sum(1)), rel=1e-9)
    assert m["tr_eps_eulerian"]["mean_abs"] < EXACT


def test_load_series_reads_back_the_central_region(tmp_path):
    ctx, w = syn.iso(tmp_path)
    s = analysis.load_series(w, ctx, [0.7])
    assert len(s.time) == len(w.frames()) and np.all(np.diff(s.step) == syn.DUMPEVERY)
    L = ref.box_lengths(ctx.wall_log)[ref.rows_at_steps(ctx.wall_log, s.step)]
    np.testing.assert_allclose(s.avg["rho"], ctx.total_mass / np.prod(L, axis=1), rtol=1e-13)
    assert len(s.slices) == 1
    with pytest.raises(RuntimeError, match="no CG frames"):
        from cg.vtk import SeriesWriter
        analysis.load_series(SeriesWriter(tmp_path / "empty", "cg", formats=("vti",)), ctx)


def test_iso_without_wall_motion_is_refused(tmp_path):
    ctx, w = syn.iso(tmp_path)
    for k in ctx.wall_log:
        if "_v" in k:
            ctx.wall_log[k] = 0 * ctx.wall_log[k]
    s = analysis.load_series(w, ctx)
    with pytest.raises(RuntimeError, match="no wall motion"):
        analysis.analyse(ctx, s)


# ---------------------------------------------------------------------------------------------
# triax
# ---------------------------------------------------------------------------------------------
def test_triax_exact_and_perturbed(tmp_path):
    ctx, w = syn.triax(tmp_path / "exact")
    m, info, _, s = _run(ctx, w)
    for c in "xyz":
        assert m[f"eps_{c}{c}_eulerian"]["n"] >= 10
        assert m[f"eps_{c}{c}_eulerian"]["mean_abs"] < EXACT, c
        assert m[f"sigma_{c}{c}"]["mean_abs"] < EXACT, c
    assert m["P"]["mean_abs"] < EXACT and m["tr_eps_eulerian"]["mean_abs"] < EXACT
    # thesis definition (L − L0)/L0 against the Eulerian 1 − L0/L: |L0/L − 1|
    rows = _window_rows(ctx, s, *info["window"])
    L = ref.box_lengths(ctx.wall_log)
    for i, c in enumerate("xyz"):
        assert m[f"eps_{c}{c}"]["mean_abs"] == pytest.approx(np.mean(np.abs(L[0, i] / L[rows, i] - 1)),
                                                             rel=1e-9)
    assert 0.05 < m["eps_zz"]["mean_abs"] < 0.12          # up to 10 % axial strain
    assert info["window"][0] == pytest.approx(0.5 + 0.1 + 0.1, abs=1e-9)   # window_offset 0.1 s

    ctx, w = syn.triax(tmp_path / "ezz", perturb=_scale("strain", (Ellipsis, 2, 2)))
    m = _run(ctx, w)[0]
    assert m["eps_zz_eulerian"]["mean_abs"] == pytest.approx(0.05, abs=EXACT)
    assert m["eps_xx_eulerian"]["mean_abs"] < EXACT


# ---------------------------------------------------------------------------------------------
# gravity (the probe wall)
# ---------------------------------------------------------------------------------------------
def test_gravity_exact_hydrostatic_and_probe(tmp_path):
    ctx, w, known = syn.gravity(tmp_path / "exact")
    m, info, plot, s = _run(ctx, w)
    for k in ("P_z", "sigma_zz_z"):
        assert m[k]["n"] >= 10 and m[k]["mean_abs"] < EXACT, (k, m[k])
        assert m[k]["boundary_distance"] == 0.0
    assert m["P_t"]["mean_abs"] < EXACT and m["P_t"]["last_quarter"]["max_abs"] < EXACT
    assert m["P_z_monotone"]["monotone"] and m["P_z_monotone"]["n_increasing_steps"] == 0
    assert info["rho"] == pytest.approx(known["rho"], rel=1e-12)
    assert m["P_z"]["top_in_contact"] is False          # the probe rests with 0.05 N only
    u = m["u_z_top"]
    assert u["u_ref"] == pytest.approx(known["settle"], rel=1e-12)   # the wall's travel
    assert u["mean_abs"] < EXACT
    assert u["z_layer"] == pytest.approx(known["z_layer"], abs=1e-12)
    assert u["t_probe_start"] == pytest.approx(2.0, abs=syn.WALLEVERY * syn.DT)
    up = m["u_z_top_particles"]
    assert up["u_particles"] == pytest.approx(known["settle"], rel=1e-9)
    assert abs(up["rel_diff"]) < 1e-9

    ctx, w, _ = syn.gravity(tmp_path / "uz", perturb=_scale("displacement", (Ellipsis, 2)))
    m = _run(ctx, w)[0]
    assert m["u_z_top"]["mean_abs"] == pytest.approx(0.05, abs=EXACT)

    ctx, w, _ = syn.gravity(tmp_path / "szz", perturb=_scale("stress", (Ellipsis, 2, 2)))
    m = _run(ctx, w)[0]
    assert m["sigma_zz_z"]["mean_abs"] == pytest.approx(0.05, abs=EXACT)
    assert m["P_z"]["mean_abs"] == pytest.approx(0.05 / 3, abs=EXACT)


def test_probe_travel_only_when_the_wall_rests_on_the_packing(tmp_path):
    ctx, w, known = syn.gravity(tmp_path)
    wl = ctx.wall_log
    last = int(wl["step"][-1])
    pr = analysis.probe_travel(wl, last)
    assert pr["travel"] == pytest.approx(known["settle"]) and pr["force_N"] > 0
    # still coming down (the frame before it touched): no travel to compare with
    t_mid = 2.1
    assert analysis.probe_travel(wl, int(round(t_mid / syn.DT))) is None
    # a top wall that never moved (the packing still presses it)
    still = dict(wl, zhi_z=np.full_like(wl["zhi_z"], wl["zhi_z"][0]), zhi_vz=0 * wl["zhi_vz"])
    assert analysis.probe_travel(still, last) is None
    # resting but not pushed (lost contact)
    loose = dict(wl, zhi_fz=0 * wl["zhi_fz"])
    assert analysis.probe_travel(loose, last) is None


# ---------------------------------------------------------------------------------------------
# shear
# ---------------------------------------------------------------------------------------------
def test_shear_exact_and_perturbed(tmp_path):
    ctx, w = syn.shear(tmp_path / "exact")
    m, info, plot, s = _run(ctx, w)
    assert m["eps_xz"]["n"] >= 10 and m["eps_xz"]["mean_abs"] < EXACT
    assert m["S"]["n"] >= 5 and m["S"]["mean_abs"] < EXACT
    assert m["u_x_z"]["max_abs"] < EXACT and m["u_x_z"]["boundary_distance"] == 0.0
    assert m["tr_eps_abs_mean"]["value"] == 0.0
    ph = info["phases"]
    assert ph["theta_end"] == pytest.approx(np.radians(3.0), rel=1e-3)
    assert ph["omega_max"] == pytest.approx(0.05)
    assert info["window"][0] == pytest.approx(0.5 + 0.25, abs=1e-9)

    ctx, w = syn.shear(tmp_path / "exz", perturb=_scale("strain", (Ellipsis, slice(None), slice(None))))
    m = _run(ctx, w)[0]
    assert m["eps_xz"]["mean_abs"] == pytest.approx(0.05, abs=EXACT)


def test_shear_phases_and_missing_log():
    t = np.arange(1, 2001) * 1e-3
    om = 0.05 * np.clip((t - 0.5) / 0.25, 0, 1) * (t < 1.5)
    ph = analysis.shear_phases({"time": t, "omega": om, "theta": np.cumsum(om) * 1e-3})
    assert ph["t_start"] == pytest.approx(0.501) and ph["t_full"] == pytest.approx(0.75)
    assert ph["t_stop"] == pytest.approx(1.5)
    with pytest.raises(RuntimeError, match="omega is zero"):
        analysis.shear_phases({"time": t, "omega": 0 * t, "theta": 0 * t})


def test_shear_without_its_log_is_refused(tmp_path):
    ctx, w = syn.shear(tmp_path)
    s = analysis.load_series(w, ctx)
    ctx.shear_log = None
    with pytest.raises(RuntimeError, match="shear.txt"):
        analysis.analyse(ctx, s)


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------
def test_offdiag_ratio_and_band_profile():
    T = np.zeros((4, 3, 3))
    T[:, 0, 0], T[:, 1, 1], T[:, 2, 2] = -2.0, -2.0, -2.0
    T[:, 0, 2] = 0.1
    assert analysis._offdiag_ratio(T, np.ones(4, bool)) == pytest.approx(0.05)
    assert analysis._offdiag_ratio(T, np.zeros(4, bool)) is None
    x = np.linspace(-1, 1, 21)
    z = np.linspace(-1, 1, 11)
    sl = np.add.outer(x, 0 * z) + np.add.outer(0 * x, z ** 2)
    # along x: averaged over the central z band |z| <= 0.5 frac L_z
    prof = analysis.band_profile(sl, 0, (0, 0, 0), (2, 2, 2), frac=0.5, x=x, z=z)
    np.testing.assert_allclose(prof, x + np.mean(z[np.abs(z) <= 0.5] ** 2))
    assert analysis.first_at_or_after([0.1, 0.2, 0.3], 0.25) == 2
    assert analysis.first_at_or_after([0.1, 0.2, 0.3], 0.5) == 2


def test_mass_in_box_known_answers():
    """The exact region density behind the like-with-like ρ row: spheres wholly inside or out
    count 1 or 0, a sphere cut through its centre ½, a corner ¼ or ⅛ (lattice), a cap of
    height h its share π h² (3r − h)/3 of the sphere, an edge cut into two caps' share (the
    lattice's error < 1.5 % of one sphere), and many random spheres split between two boxes that
    tile their domain add up to the total."""
    from pipelines.references import mass_in_box

    r = 0.02
    one = ([[0.0, 0.0, 0.0]], [r], [2.0])
    assert mass_in_box(*one, [-1, -1, -1], [1, 1, 1]) == 2.0
    assert mass_in_box(*one, [0.5, 0.5, 0.5], [1, 1, 1]) == 0.0
    assert mass_in_box(*one, [-1, -1, 0.0], [1, 1, 1]) == pytest.approx(1.0, abs=1e-12)
    assert mass_in_box(*one, [0.0, 0.0, -1], [1, 1, 1]) == pytest.approx(0.5, abs=1e-12)
    assert mass_in_box(*one, [0.0, 0.0, 0.0], [1, 1, 1]) == pytest.approx(0.25, abs=1e-12)
    for h in (0.004, 0.013, 0.031):
        cap = np.pi * h * h * (3 * r - h) / 3 / (4 / 3 * np.pi * r**3)
        assert mass_in_box(*one, [-1, -1, r - h], [1, 1, 1]) == pytest.approx(2 * cap, rel=1e-12)
        assert mass_in_box(*one, [-1, -1, -1], [1, 1, h - r]) == pytest.approx(2 * cap, rel=1e-12)
    # two faces that do not meet inside the sphere's reach: the caps add (lattice)
    two = mass_in_box(*one, [-1, -1, -r / 2], [1, 1, r / 2])
    cap = np.pi * (r / 2) ** 2 * (3 * r - r / 2) / 3 / (4 / 3 * np.pi * r**3)
    assert two == pytest.approx(2 * (1 - 2 * cap), abs=2 * 0.015)
    rng = np.random.default_rng(3)
    x = rng.uniform(0.0, 1.0, (400, 3))
    rad = rng.uniform(0.01, 0.03, 400)
    m = rng.uniform(0.5, 1.5, 400)
    lo, mid, hi = np.array([-1.0, -1, -1]), np.array([0.43, 2, 2]), np.array([2.0, 2, 2])
    a = mass_in_box(x, rad, m, lo, mid)
    b = mass_in_box(x, rad, m, np.array([0.43, -1, -1]), hi)
    assert a + b == pytest.approx(m.sum(), rel=1e-12)
    assert 0.3 * m.sum() < a < 0.55 * m.sum()
