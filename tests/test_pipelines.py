"""pipelines/: unit tests of the engine references and error metrics (synthetic wall logs with
known answers), and small-size smoke runs of the iso and gravity pipelines (LIGGGHTS)."""
import json
import shutil

import numpy as np
import pytest

from pipelines import metrics as M
from pipelines import references as ref

WALLS = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")


# ---------------------------------------------------------------------------------------------
# synthetic wall logs
# ---------------------------------------------------------------------------------------------
def box_log(t, L0, c0, speed, p, dc=(0.0, 0.0, 0.0)):
    """Wall log of a box whose walls move inwards at ``speed`` (per axis, m/s, each wall) while
    the centre drifts at ``dc`` (m/s); the packing pushes each wall with pressure ``p`` (per
    axis).  Column layout of sims/liggghts/inc/dumps.in (force ON the wall)."""
    t = np.asarray(t, float)
    L0, c0, speed, p, dc = (np.asarray(a, float) for a in (L0, c0, speed, p, dc))
    L = L0[None, :] - 2 * speed[None, :] * t[:, None]
    c = c0[None, :] + dc[None, :] * t[:, None]
    A = np.stack([L[:, 1] * L[:, 2], L[:, 0] * L[:, 2], L[:, 0] * L[:, 1]], -1)
    log = {"time": t, "step": np.round(t / 5e-5)}
    for w in WALLS:
        a = "xyz".index(w[0])
        sgn = -1.0 if w.endswith("lo") else 1.0
        pos = c.copy()
        pos[:, a] = c[:, a] + sgn * L[:, a] / 2
        vel = np.zeros_like(c)
        vel[:, a] = -sgn * speed[a] + dc[a]
        vel[:, [b for b in range(3) if b != a]] = dc[[b for b in range(3) if b != a]]
        force = np.zeros_like(c)
        force[:, a] = sgn * p[a] * A[:, a]      # pushed outwards by the packing
        for k, comp in enumerate("xyz"):
            log[f"{w}_{comp}"] = pos[:, k]
            log[f"{w}_v{comp}"] = vel[:, k]
            log[f"{w}_f{comp}"] = force[:, k]
    return log, L, c


T = np.linspace(0.0, 1.0, 201)
L0 = (0.2, 0.3, 0.4)
C0 = (0.01, -0.02, 0.03)
SPEED = (0.005, 0.01, 0.02)


def test_box_geometry_and_volume():
    log, L, c = box_log(T, L0, C0, SPEED, (1e3, 1e3, 1e3), dc=(0.001, 0, -0.002))
    np.testing.assert_allclose(ref.box_lengths(log), L, rtol=1e-12)
    np.testing.assert_allclose(ref.box_center(log), c, atol=1e-15)
    np.testing.assert_allclose(ref.box_volume(log), np.prod(L, axis=1), rtol=1e-12)
    np.testing.assert_allclose(ref.face_areas(log)[:, 0], L[:, 1] * L[:, 2], rtol=1e-12)
    np.testing.assert_allclose(ref.box_rates(log), np.tile(-2 * np.array(SPEED), (T.size, 1)), atol=1e-15)
    np.testing.assert_allclose(ref.center_velocity(log), np.tile([0.001, 0, -0.002], (T.size, 1)), atol=1e-15)
    M_tot = 12.5
    np.testing.assert_allclose(ref.density(log, M_tot), M_tot / np.prod(L, axis=1), rtol=1e-12)


def test_strains_both_definitions():
    log, L, _ = box_log(T, L0, C0, SPEED, (1e3, 1e3, 1e3))
    V = np.prod(L, axis=1)
    V0 = np.prod(L0)
    np.testing.assert_allclose(ref.volume_strain(log), V / V0 - 1, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ref.volume_strain(log, definition="eulerian"),
                               np.sum((L - np.array(L0)) / L, axis=1), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ref.normal_strains(log), (L - np.array(L0)) / np.array(L0), atol=1e-15)
    np.testing.assert_allclose(ref.normal_strains(log, definition="eulerian"),
                               (L - np.array(L0)) / L, atol=1e-15)
    # at 3 % isotropic compression the two definitions differ at second order: 3.09 % vs 3.00 %
    e = ref.normal_strains(box_log([0.0, 1.0], (1, 1, 1), (0, 0, 0), (0.015,) * 3, (0,) * 3)[0])
    assert np.isclose(e[-1, 0], -0.03)
    e2 = ref.normal_strains(box_log([0.0, 1.0], (1, 1, 1), (0, 0, 0), (0.015,) * 3, (0,) * 3)[0],
                            definition="eulerian")
    assert np.isclose(e2[-1, 0], -0.03 / 0.97)
    with pytest.raises(ValueError):
        ref.normal_strains(log, definition="lagrangian")


def test_strain_rate_is_dlogV_dt():
    log, L, _ = box_log(T, L0, C0, SPEED, (1e3, 1e3, 1e3))
    rate = ref.volume_strain_rate(log)
    np.testing.assert_allclose(rate, np.sum(-2 * np.array(SPEED) / L, axis=1), rtol=1e-12)
    # = d ln V / dt (numerical derivative of the exact volume)
    dlnV = np.gradient(np.log(ref.box_volume(log)), T)
    np.testing.assert_allclose(rate[1:-1], dlnV[1:-1], rtol=1e-4)
    np.testing.assert_allclose(ref.normal_strain_rates(log), -2 * np.array(SPEED) / L, rtol=1e-12)


def test_pressure_and_power():
    p = np.array([1e3, 2e3, 4e3])
    log, L, _ = box_log(T, L0, C0, SPEED, p)
    A = np.stack([L[:, 1] * L[:, 2], L[:, 0] * L[:, 2], L[:, 0] * L[:, 1]], -1)
    np.testing.assert_allclose(ref.wall_pressures(log), np.repeat(np.tile(p, (T.size, 1)), 2, axis=1),
                               rtol=1e-12)
    np.testing.assert_allclose(ref.axis_pressures(log), np.tile(p, (T.size, 1)), rtol=1e-12)
    # A.4.1: total normal force over total area
    np.testing.assert_allclose(ref.pressure(log), (A * p).sum(1) / A.sum(1), rtol=1e-12)
    np.testing.assert_allclose(ref.mean_stress(log), p.mean(), rtol=1e-12)
    # A.4.3: each wall moves inwards at speed s against the force p A: power 2 Σ s p A
    P_in = 2 * (np.array(SPEED) * p * A).sum(1)
    np.testing.assert_allclose(ref.wall_power(log), P_in, rtol=1e-12)
    np.testing.assert_allclose(ref.power_density(log), P_in / np.prod(L, axis=1), rtol=1e-12)
    assert np.all(ref.power_density(log) > 0)      # energy into the sample: S > 0 (cg sign)


def test_isotropic_power_equals_sigma_colon_rate():
    """For σ = −P I: S = σ : ε̇ = −P tr ε̇ — the wall power per volume must agree."""
    log, _, _ = box_log(T, L0, C0, SPEED, (5e3, 5e3, 5e3), dc=(0.003, 0.0, 0.0))
    np.testing.assert_allclose(ref.power_density(log), -ref.pressure(log) * ref.volume_strain_rate(log),
                               rtol=1e-12)


def test_static_walls_give_zero_rate_and_power():
    log, _, _ = box_log(T, L0, C0, (0, 0, 0), (1e3, 1e3, 1e3))
    assert np.all(ref.volume_strain_rate(log) == 0)
    assert np.all(ref.power_density(log) == 0)
    assert np.all(ref.volume_strain(log) == 0)
    assert ref.motion_phases(log)["t_full"] is None


def test_motion_phases_of_a_ramp():
    t = np.arange(0, 1.0, 0.001)
    vw = 0.025 * np.clip((t - 0.5) / 0.1, 0, 1) * (t < 0.8)
    log, _, _ = box_log(t, L0, C0, (0, 0, 0), (0, 0, 0))
    for w in WALLS:
        a = "xyz"[("xyz".index(w[0]))]
        log[f"{w}_v{a}"] = vw * (1 if w.endswith("lo") else -1)
    ph = ref.motion_phases(log)
    assert ph["t_start"] == pytest.approx(0.501)
    assert ph["t_full"] == pytest.approx(0.6)
    assert ph["t_first_stop"] == pytest.approx(0.8)
    assert ph["t_stop"] == pytest.approx(0.8)
    assert ph["v_max"] == pytest.approx(0.025)


def test_a42_estimate_integrates_to_the_final_volume_strain():
    t = np.linspace(0, 1.2, 120001)
    est = ref.volume_strain_rate_a42(t, 0.5, 0.1, 1.076, -0.087)
    assert np.trapezoid(est, t) == pytest.approx(-0.087, rel=1e-4)
    assert est[t < 0.5].max() == 0 and np.all(est[t > 1.076] == 0)
    const = est[(t > 0.61) & (t < 1.07)]
    assert np.allclose(const, const[0])


def test_affine_fields_and_hydrostatic():
    # box from centre 0, L0 = 1 to centre 0.01, L = 0.97: the walls' own displacements
    c0, Lo, c, L = 0.0, 1.0, 0.01, 0.97
    u = ref.affine_displacement(np.array([c - L / 2, c + L / 2]), c0, Lo, c, L)
    np.testing.assert_allclose(u, [(c - L / 2) - (c0 - Lo / 2), (c + L / 2) - (c0 + Lo / 2)], atol=1e-15)
    v = ref.affine_velocity(np.array([c - L / 2, c + L / 2]), c, L, 0.0, -0.05)
    np.testing.assert_allclose(v, [0.025, -0.025])
    # Eq. (11a) at first order
    assert ref.eq11a_displacement(0.4, -0.03, 1.0, 1.0) == pytest.approx(-0.012)
    z = np.array([-0.5, 0.0, 0.5, 0.7])
    np.testing.assert_allclose(ref.hydrostatic_pressure(z, 1300.0, 9.81, 0.5, 100.0),
                               [100 + 1300 * 9.81, 100 + 1300 * 9.81 * 0.5, 100, 100])
    assert ref.shear_strain_xz(np.radians(3.0)) == pytest.approx(0.5 * 0.0524077793)
    assert ref.shear_displacement_x(0.1, 0.0, np.radians(45)) == pytest.approx(0.1)


def test_rows_at_steps():
    log = {"step": np.array([8, 16, 24, 32.0])}
    np.testing.assert_array_equal(ref.rows_at_steps(log, [0, 8, 16, 17, 23, 80]), [0, 0, 1, 1, 2, 3])


# ---------------------------------------------------------------------------------------------
# metrics
# ---------------------------------------------------------------------------------------------
def test_stats_and_series_error():
    t = np.linspace(0, 1, 11)
    ref_ = np.full(11, 2.0)
    cg = ref_ * (1 + np.array([0, 0, 0, 0, 0, 0, 0.1, -0.1, 0.1, -0.1, 0.1]))
    s = M.series_error(t, cg, ref_, 0.55, None)
    assert s["n"] == 5 and s["mean_abs"] == pytest.approx(0.1) and s["std_abs"] == pytest.approx(0.0)
    assert s["bias"] == pytest.approx(0.02)
    s2 = M.series_error(t, cg, ref_, 0.55, 0.8, include_to=False)
    assert s2["n"] == 2
    assert M.stats([np.nan])["n"] == 0


def test_central_mask_and_region_mean():
    x = np.linspace(-0.5, 0.5, 11)
    z = np.linspace(-0.5, 0.5, 11)
    m = M.central_mask(x, z, (0.0, 0.0), (1.0, 1.0), 0.5)
    assert m.sum() == 25           # |x|, |z| <= 0.25: 5 x 5 voxel centres
    a = np.add.outer(x, z)
    assert M.region_mean(a, m) == pytest.approx(0.0, abs=1e-12)


def test_profile_error_and_boundary_distance():
    x = np.linspace(-0.49, 0.49, 50)
    ana = 0.03 * x
    den = np.abs(ana[np.abs(x) <= 0.4]).max()         # thesis: max |ana| over the interval
    cg = ana + np.where(np.abs(x) > 0.3, 0.2, 0.01) * den
    st, err = M.profile_error(x, cg, ana, -0.5, 0.5, 0.1, "max")
    np.testing.assert_allclose(err, np.where(np.abs(x) > 0.3, 0.2, 0.01))
    # error > 5 % for |x| > 0.3: the first failing voxel centre seen from the centre is the
    # boundary-affected distance
    d = 0.5 - x[x > 0.3].min()
    assert st["boundary_distance_hi"] == pytest.approx(d)
    assert st["boundary_distance_lo"] == pytest.approx(d)
    assert st["boundary_distance"] == pytest.approx(d)
    assert st["interval"] == pytest.approx([-0.4, 0.4])
    assert st["n"] == int(np.sum(np.abs(x) <= 0.4))
    # a perfect profile: nothing fails
    st2, _ = M.profile_error(x, ana, ana, -0.5, 0.5, 0.1, "max")
    assert st2["boundary_distance"] == 0.0 and st2["mean_abs"] == 0.0
    # local normalisation
    st3, e3 = M.profile_error(x, 1.1 * (1 + x), 1 + x, -0.5, 0.5, 0.0, "local")
    assert st3["mean_abs"] == pytest.approx(0.1)


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------
def test_unknown_engine(capsys):
    from pipelines.run import run, PipelineError
    with pytest.raises(PipelineError, match="unknown engine 'mercury'"):
        run("iso", size="small", engine="mercury")


def test_engine_paths(tmp_path):
    from pipelines.run import result_dir, run_dir, samples_dir
    assert result_dir(tmp_path, "iso", "full") == tmp_path / "iso"
    assert result_dir(tmp_path, "iso", "small", "yade") == tmp_path / "iso-yade-small"
    assert run_dir(tmp_path, "gravity", "small", "yade") == tmp_path / "yade" / "gravity_small"
    assert samples_dir(tmp_path, "yade") == tmp_path / "yade" / "samples"
    assert samples_dir(tmp_path) == tmp_path / "samples"


# ---------------------------------------------------------------------------------------------
# smoke runs (LIGGGHTS, small size, every 160th step dumped)
# ---------------------------------------------------------------------------------------------
needs_liggghts = pytest.mark.skipif(shutil.which("liggghts") is None,
                                    reason="LIGGGHTS ('liggghts') is not on PATH (make deb)")
SMOKE_VARS = "-var DUMPEVERY 160"


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("pipelines")


def _run(name, work, figures=True, readme=None):
    from pipelines.run import run
    return run(name, "small", np_=1, runs=work / "runs", results=work / "results",
               vars_=SMOKE_VARS, quiet=True, figures=figures, readme=readme)


@needs_liggghts
def test_iso_smoke(work):
    readme = work / "README.md"
    readme.write_text("# x\n<!-- iso-time:start -->\nold\n<!-- iso-time:end -->\n")
    data = _run("iso", work, readme=readme)
    res = work / "results" / "iso-small"
    # the run made its sample and simulation: its times replace the README block
    block = readme.read_text().split("<!-- iso-time:start -->\n")[1].split("<!-- iso-time:end -->")[0]
    smp = data["metrics"]["sample"]
    assert block.startswith("`make iso-test` took **") and "old" not in block
    assert (f"sample creation {smp['creation_wall_clock_s']:.0f} s ({smp['steps']} steps of 5e-05 s; "
            "300 spheres") in block
    assert f"coarse graining of {data['run']['n_frames']} frames" in block
    assert data["run"]["simulation"]["sample_created"] and smp["steps"] == 66000
    # the quick-test sample keeps the tests' step (size_small.in sets no DT_SAMPLE)
    assert smp["time_step_s"] == 5e-5 and smp["simulated_time_s"] == pytest.approx(3.3, abs=1e-9)
    m = json.loads((res / "metrics.json").read_text())
    for key in ("rho", "P", "tr_eps", "tr_eps_eulerian", "tr_eps_rate", "S", "u_x", "v_x",
                "boundary_distance_r", "sigma_xx"):
        assert key in m["metrics"], key
    assert "P_mean_stress" not in m["metrics"]          # one P row per test
    # the sample it started from (measured: 300 spheres, packing fraction 0.5759, accepted at
    # 972-1023 Pa)
    smp = m["metrics"]["sample"]
    assert smp == data["metrics"]["sample"] and smp["n_particles"] == 300 and abs(smp["packing_fraction"] - 0.5759) < 5e-4
    assert smp["within_tolerance"] and 950 < smp["mean_pressure_Pa"] < 1050
    assert "The sample: 300 spheres" in (res / "report.md").read_text()
    assert {c["quantity"] for c in m["comparison"]} >= {"rho", "P", "tr_eps", "u_x"}
    assert all(c["verdict"] in ("better", "worse", "within spread", "—") for c in m["comparison"])
    # bounds from the measured small-size run (300 spheres, R = 1.0 d; LIGGGHTS on 1 rank is
    # deterministic) with a margin: P 4.1 %, tr ε Eulerian 8.8 % (ρ and tr ε: below); from the
    # dumped velocities and on the slab (the thesis' way) tr ε̇ 47 %, S 45 %, u_x 43 %, v_x 334 %.
    # Without the 8 % gradient correction tr ε_Eulerian is 16 %.
    mm = m["metrics"]
    bounds = {"rho": 0.08, "P": 0.06, "tr_eps_eulerian": 0.12,
              "tr_eps_rate_instantaneous": 0.7, "S_instantaneous": 0.65, "u_x_slab": 0.6,
              "v_x_slab": 4.7}
    for key, b in bounds.items():
        assert mm[key]["n"] >= 5, key
        assert mm[key]["mean_abs"] < b, (key, mm[key]["mean_abs"])
    assert mm["P"]["max_abs"] < 0.10 and mm["rho"]["max_abs"] < 0.10
    # ρ like with like in region: against the exact density of the middle of the box
    # (measured 4.1 %; 5.9 % against the slab's central region: at this size the kernel reaches
    # the wall layers), the thesis' M/V beside it (5.7 %); the box's middle is 10.2 % denser
    # than M/V (a small box is mostly wall layer)
    assert mm["rho"]["promoted_from"] == "rho_region" and mm["rho"]["n"] >= 5
    assert mm["rho"]["mean_abs"] < 0.06 and mm["rho"]["slab"]["mean_abs"] < 0.08
    assert mm["rho_as_thesis"]["mean_abs"] < 0.08 and mm["rho_as_thesis"]["bias"] > 0
    assert 0.05 < mm["rho"]["bulk_over_box"] < 0.15
    # near-wall and like-with-like extras (measured: det F − 1 vs ΔV/V0 5.5 %, vs the bulk's
    # volume strain from exact densities 7.5–8.3 % (the "bulk" of a 6 d box is no bulk), u_x 43 %
    # plain, 38 % corrected slab, 25 % averaged coordinates with the linear fit, all within 2
    # stderr; v_x averaged 159 %)
    assert mm["tr_eps"]["promoted_from"] == "tr_eps_region"
    assert mm["tr_eps"]["n"] >= 5 and mm["tr_eps"]["mean_abs"] < 0.12
    assert mm["tr_eps_lagrangian"]["n"] >= 5 and mm["tr_eps_lagrangian"]["mean_abs"] < 0.08
    assert mm["tr_eps_as_thesis"]["mean_abs"] < 0.07 and mm["tr_eps_as_thesis"]["bias"] < 0
    # the rows take the like-with-like values, the thesis-style ones stay beside them
    assert mm["u_x"]["promoted_from"] == "u_x_averaged" and mm["u_x"]["mean_abs"] < 0.35
    assert mm["u_x_slab"]["mean_abs"] < 0.6 and mm["u_x_corrected"]["mean_abs"] < 0.55
    assert mm["v_x_averaged"]["mean_abs"] < 2.2
    for key in ("u_x_corrected", "u_x", "v_x_corrected", "v_x_averaged", "v_x"):
        assert 0.0 <= mm[key]["within_noise"] <= 1.0 and mm[key]["stderr_median"] > 0, key
    bd = mm["boundary_distance_r"]
    assert "averaged coordinates" in bd["from"] and bd["value"] == mm["u_x"]["boundary_distance_r"]
    assert bd["plain_value"] == mm["u_x_slab"]["boundary_distance_r"]
    comp = {c["quantity"]: c for c in m["comparison"]}
    assert {"u_x_slab", "tr_eps_as_thesis", "tr_eps_rate_instantaneous"} <= set(comp)
    # the packing rings between the walls (measured: periods 7.6, 9.2, 7.6 ms in x, y, z from
    # the wall log), longer than the engine's 8 ms window: the rows take the displacement
    # velocities over two dump intervals (16 ms), the shortest window that covers it
    vw = mm["velocity_window"]
    assert vw["mode"] == "displacement" and 0.007 < vw["period_s"] < 0.012
    assert vw["windows_s"] == pytest.approx({"window": 160 * 5e-5, "displacement": 2 * 160 * 5e-5})
    assert "displacement velocities" in comp["tr_eps_rate"]["label"]
    assert "(window 16 ms)" in comp["tr_eps_rate"]["label"]
    # rates from displacement velocities (measured: tr ε̇ 13.0 %, S 15.2 %, v_x 20.5 %) and from
    # the engine's window averages (fix ave/atom over the 160 steps = 8 ms before each dump;
    # tr ε̇ 23.4 %, S 22.7 %, v_x 46.8 %), against 47 %, 45 %, 334 % from the dumped velocities
    # on the slab
    for key, old, b, bw in (("tr_eps_rate", "tr_eps_rate_instantaneous", 0.2, 0.35),
                            ("S", "S_instantaneous", 0.23, 0.34), ("v_x", "v_x_slab", 0.35, 0.7)):
        e, w = mm[key], mm[f"{key}_window"]
        assert e["promoted_from"] == f"{key}_displacement", key
        assert e["n"] >= 5 and e["mean_abs"] < b and e["mean_abs"] < 0.6 * mm[old]["mean_abs"], key
        assert w["n"] >= 5 and w["mean_abs"] < bw and w["mean_abs"] < 0.6 * mm[old]["mean_abs"], key
        assert w["window_s"] == pytest.approx(160 * 5e-5) and e["window_s"] == pytest.approx(2 * 160 * 5e-5)
    # each v_x profile at the last frame whose window lies at full speed; the 8 ms window's
    # signed error is mostly the packing's own mean v_x over it (measured +45.8 % and +41.0 %
    # of the profile's norm; over 16 ms +1.1 % and +3.7 %)
    t_stop = m["run"]["rate_window"][1]
    for e in (mm["v_x"], mm["v_x_window"]):
        assert e["window"][1] <= t_stop + 1e-9 and e["window"][0] < e["t"] <= e["window"][1]
    assert mm["v_x"]["t"] < mm["v_x_window"]["t"]          # the central window reaches on
    w = mm["v_x_window"]
    assert w["sample_mean_v_x_rel"] > 0.2 and abs(w["bias"] - w["sample_mean_v_x_rel"]) < 0.1
    assert abs(mm["v_x"]["sample_mean_v_x_rel"]) < 0.1
    assert "the rows take `displacement` velocities" in (res / "report.md").read_text()
    # how quasi-static (measured: I up to 2.0e-3, KE up to 0.84 % of the walls' 46.9 J)
    q = mm["quasi_static"]
    assert 5e-4 < q["inertial_number_max"] < 5e-3 and q["inertial_number_median"] <= q["inertial_number_max"]
    assert 2e-3 < q["kinetic_to_wall_work"] < 0.03 and 30 < q["wall_work_J"] < 70
    assert mm["tr_eps"]["bias"] < 0 and mm["tr_eps_eulerian"]["bias"] < 0   # CG compresses less
    assert m["run"]["sim_params"]["dt"] == 5e-5 and m["run"]["sim_params"]["restitution"] == 0.5
    assert m["run"]["code"]["commit"] is None or len(m["run"]["code"]["commit"]) == 40
    report = (res / "report.md").read_text()
    assert "Table 1" in report and "8.5 %" in report     # thesis P beside ours
    assert "How quasi-static: inertial number" in report
    assert "restitution 0.5, Poisson 0.3" in report and "dt = 5e-05 s" in report
    assert (res / "vtk" / "cg.pvd").is_file()
    assert len(list((res / "vtk").glob("cg_*.vti"))) == m["run"]["n_frames"] > 50
    assert (res / "figures" / "fig34-36_pressure_t.png").is_file()
    assert (res / "figures" / "fig24_density_map.png").is_file()
    assert data["run"]["timings"]["simulation_s"] > 0
    # resume: the simulation and every CG frame are skipped on a second run
    data2 = _run("iso", work, figures=False)
    assert data2["run"]["timings"]["simulation_s"] < 1.0
    assert data2["run"]["timings"]["coarse_graining_s"] < 1.0


@needs_liggghts
def test_iso_dask_workers_equal_serial(work):
    """--workers 2: frames coarse-grained on a loopback Dask cluster equal the serial ones."""
    from cg.vtk import read_vti
    from pipelines.run import run
    res = work / "results" / "iso-small" / "vtk"
    if not (res / "cg.pvd").is_file():
        _run("iso", work, figures=False)
    serial = {k: read_vti(res / f"cg_{k:05d}.vti")[1] for k in (0, 7, 40)}
    readme = work / "README-reused.md"
    text = "<!-- iso-time:start -->\nold\n<!-- iso-time:end -->\n"
    readme.write_text(text)
    data = run("iso", "small", np_=1, runs=work / "runs", results=work / "results",
               vars_=SMOKE_VARS, quiet=True, figures=False, force_cg=True, workers=2, readme=readme)
    assert data["run"]["timings"]["coarse_graining_s"] > 0
    assert readme.read_text() == text         # a reused simulation times nothing: block kept
    for k, f in serial.items():
        g = read_vti(res / f"cg_{k:05d}.vti")[1]
        assert set(g) == set(f)
        for name in f:
            np.testing.assert_array_equal(g[name], f[name], err_msg=f"frame {k} {name}")


@needs_liggghts
def test_gravity_smoke(work):
    _run("gravity", work)
    res = work / "results" / "gravity-small"
    m = json.loads((res / "metrics.json").read_text())
    mm = m["metrics"]
    for key in ("P_z", "P_t", "sigma_zz_z", "P_z_monotone", "u_z_top_particles"):
        assert key in mm, key
    assert mm["P_z_monotone"]["monotone"], "hydrostatic CG P(z) must grow with depth"
    # measured small size: P(z) 5.5 % with the walls' domain and renormalised sums (5.3 %
    # plain), σ_zz balance 6.3 %, P_t 8.2 % (13.3 % plain: the kernel cut by the bottom wall)
    assert mm["P_z"]["promoted_from"] == "P_z_corrected" and mm["P_t"]["promoted_from"] == "P_t_corrected"
    assert mm["P_z"]["mean_abs"] < 0.08 and mm["P_z"]["n"] >= 4
    assert mm["P_z_slab"]["mean_abs"] < 0.08
    assert mm["sigma_zz_z"]["mean_abs"] < 0.09
    assert mm["P_t"]["mean_abs"] < 0.12 and mm["P_t_slab"]["mean_abs"] < 0.2
    assert mm["P_t"]["mean_abs"] < mm["P_t_slab"]["mean_abs"]
    # the small random packing keeps pressing the top wall (≈ 500 Pa): no probe, no u_z_top
    assert mm["P_z"]["top_in_contact"] and "u_z_top" not in mm
    assert mm["u_z_top_particles"]["u_particles"] < 0       # the packing settles
    # measured: KE at the end 0.014 % of the potential energy the settling released (0.094 J)
    q = mm["quasi_static"]
    assert q["inertial_number"] is None and 0.05 < q["potential_released_J"] < 0.2
    assert 0 < q["kinetic_to_potential"] < 2e-3
    assert m["run"]["sim_params"]["gravity"] == 9.81
    assert "g = 9.81 m/s² (the run's)" in (res / "report.md").read_text()
    assert (res / "figures" / "fig73-75_pressure_z.png").is_file()


@needs_liggghts
def test_gravity_cubic_smoke_probe_wall(work):
    """Test (iv): the top wall comes down as the thesis' probe; u_z of the top layer against
    its travel."""
    _run("gravity-cubic", work, figures=False)
    res = work / "results" / "gravity-cubic-small"
    mm = json.loads((res / "metrics.json").read_text())["metrics"]
    u = mm["u_z_top"]
    assert u["reference"] == "top wall travel (probe)"
    # measured: travel −0.1745 mm, rests with 0.205 N (the weight is 82 N)
    assert -3e-4 < u["u_ref"] < -1e-4 and 0 < u["force_N"] < 0.5
    assert u["t_probe_start"] == pytest.approx(0.6, abs=1e-3)
    # measured: averaged coordinates +0.09 %, the slab's plain kernel −6.8 % (it also weighs
    # the layers below, which settled less); the row is the averaged one
    assert u["promoted_from"] == "u_z_top_averaged" and abs(u["bias"]) < 0.01
    assert mm["u_z_top_slab"]["bias"] < -0.04 and abs(mm["u_z_top_corrected"]["bias"]) < 0.01
    assert mm["sigma_zz_z"]["mean_abs"] < 0.075                # measured 5.0 %
    # the lattice carries no lateral stress: P = −σ_zz/3 is far from ρgh (physics, not CG)
    assert mm["P_z"]["mean_abs"] > 0.5
    # the consistency check reads the row's profile (measured +0.40 %; the slab's −6.5 %)
    up = mm["u_z_top_particles"]
    assert up["profile"] == "averaged" and up["n_top_particles"] == 25
    assert abs(up["rel_diff"]) < 0.01 and up["rel_diff_slab"] < -0.04


@needs_liggghts
def test_triax_smoke(work):
    _run("triax", work, figures=False)
    res = work / "results" / "triax-small"
    mm = json.loads((res / "metrics.json").read_text())["metrics"]
    # measured small size: ε_zz 8.3 % against (L − L0)/L0, 1.3 % against (L − L0)/L (the
    # Eulerian strain CG gives), ε_xx 12 %, P 6.2 %
    assert mm["eps_zz_as_thesis"]["n"] >= 20
    assert mm["eps_zz_as_thesis"]["mean_abs"] < 0.12
    assert mm["eps_zz_eulerian"]["mean_abs"] < 0.02
    assert mm["eps_xx_as_thesis"]["mean_abs"] < 0.17
    assert mm["P"]["mean_abs"] < 0.09
    # the rows are the Lagrangian ε_ii averaged over the whole sample against (L − L0)/L0
    # (measured at this size, 300 spheres: 25.0 %, 5.3 %, 8.1 %; at full size 0.6–2.2 %); the
    # central-region Lagrangian ones (7.6 %, 5.8 %, 7.9 %) and the Eulerian CG strain against
    # it, as the thesis did, stay beside them
    for c, b in zip("xyz", (0.35, 0.09, 0.12)):
        assert mm[f"eps_{c}{c}"]["promoted_from"] == f"eps_{c}{c}_sample"
        assert mm[f"eps_{c}{c}"]["n"] >= 20 and mm[f"eps_{c}{c}"]["mean_abs"] < b, c
        assert mm[f"eps_{c}{c}_lagrangian"]["mean_abs"] < 0.12, c
    # the run's own non-uniformity (measured: the particles of the central slab region
    # +89 %, +20 %, +46 % from the walls; all particles −1.1 %, +2.5 %, +10.8 %)
    h = mm["heterogeneity"]
    assert h["whole_sample"]["n"] == 300 and 0 < h["central_slab"]["n"] < 300
    assert max(abs(v) for v in h["whole_sample"]["relative_to_walls"]) < 0.2
    assert max(abs(v) for v in h["central_slab"]["relative_to_walls"]) > 0.1
    assert mm["eps_zz_as_thesis"]["mean_abs"] < 0.12 and mm["eps_xx_as_thesis"]["mean_abs"] < 0.17
    assert mm["eps_zz_as_thesis"]["bias"] > 0   # engineering strain smaller in magnitude than CG's


@needs_liggghts
def test_shear_smoke(work):
    _run("shear", work, figures=False)
    res = work / "results" / "shear-small"
    mm = json.loads((res / "metrics.json").read_text())["metrics"]
    # measured small size: ε_xz 13.1 % (CG below ½ tan θ: bias −12.8 %), u_x(z) 26.9 % of
    # max |u|, mean |tr ε| 0.0023 (Eq. 14c: 0) against ε_xz ≈ 0.026
    assert mm["eps_xz"]["n"] >= 50
    assert mm["eps_xz"]["mean_abs"] < 0.19 and mm["eps_xz"]["bias"] < 0
    # beside it, not promoted: the Lagrangian ε_xz averaged over the whole sample (measured
    # 11.8 %, below ½ tan θ: the particles lag the frictionless rotating walls; full size −25 %)
    e = mm["eps_xz_sample"]
    assert e["n"] >= 50 and e["mean_abs"] < 0.17 and e["bias"] < 0 and "promoted_from" not in mm["eps_xz"]
    assert mm["u_x_z"]["mean_abs"] < 0.38 and mm["u_x_z"]["n"] >= 5
    assert mm["tr_eps_abs_mean"]["value"] < 0.005
needs_yade = pytest.mark.skipif(shutil.which("yade") is None,
                                reason="YADE ('yade') is not on PATH (make deb)")


@needs_liggghts
@needs_yade
def test_iso_smoke_yade_beside_liggghts(work):
    """ENGINE=yade: the same pipeline on YADE frames; the report puts LIGGGHTS beside it."""
    from pipelines.run import run
    if not (work / "results" / "iso-small" / "metrics.json").is_file():
        _run("iso", work, figures=False)
    data = run("iso", "small", engine="yade", runs=work / "runs", results=work / "results",
               vars_=SMOKE_VARS, quiet=True, figures=False)
    res = work / "results" / "iso-yade-small"
    m = json.loads((res / "metrics.json").read_text())
    assert m["run"]["engine"] == "yade" and data["run"]["n_frames"] > 50
    assert (work / "runs" / "yade" / "iso_small" / "post" / "walls.txt").is_file()
    assert m["metrics"]["P"]["max_abs"] < 0.20
    assert m["metrics"]["rho"]["max_abs"] < 0.10
    lig = json.loads((work / "results" / "iso-small" / "metrics.json").read_text())
    other = m["other_engines"]["liggghts"]["rows"]
    assert other["P"]["mean"] == pytest.approx(lig["metrics"]["P"]["mean_abs"])
    report = (res / "report.md").read_text()
    assert "ours (YADE)" in report and "LIGGGHTS (same test)" in report
    # YADE's window velocities (sims/yade/common.py): the displacement over the VWIN steps
    # before each dump, here the whole 160-step dump interval, divided by its duration
    from cg.io import yade as Y
    post = work / "runs" / "yade" / "iso_small" / "post"
    steps = Y.list_steps(str(post / "frame_*.npz"))
    f0, f1 = Y.iter_frames(str(post / "frame_*.npz"), steps=steps[10:12])
    assert f1.step - f0.step == 160 and f1.meta["velocity_window_s"] == pytest.approx(160 * 5e-5)
    np.testing.assert_allclose(f1.meta["window_velocities"],
                               (f1.positions - f0.positions) / (160 * 5e-5), rtol=0, atol=1e-12)
    assert Y.read_frame(post / "frame_0.npz").meta["velocity_window_s"] == 0.0
    # YADE's packing rings too, with periods about the 8 ms window (measured: 6.8, 7.6, 8.4 ms
    # with the collider's Verlet distance -0.5; 8.0, 7.6, 7.6 ms with -0.1: the same physics,
    # another chaotic realisation), so either mode may be the one whose window covers the
    # longest period; the rows take that mode's velocities
    vw = m["metrics"]["velocity_window"]
    assert 0.006 < vw["period_s"] < 0.012
    covers = vw["windows_s"]["window"] >= vw["period_s"] * (1 - 1e-9)
    assert vw["mode"] == ("window" if covers else "displacement")
    assert m["metrics"]["v_x"]["promoted_from"] == f"v_x_{vw['mode']}"
    assert m["metrics"]["tr_eps_rate"]["promoted_from"] == f"tr_eps_rate_{vw['mode']}"


def test_same_sample_needs_liggghts_sample(tmp_path):
    from pipelines.run import PipelineError, run
    with pytest.raises(PipelineError, match="sample.dump is missing"):
        run("iso", "small", engine="yade", runs=tmp_path, results=tmp_path, same_sample=True)
    with pytest.raises(PipelineError, match="for YADE runs"):
        run("iso", "small", engine="liggghts", runs=tmp_path, results=tmp_path, same_sample=True)


def _cube_log(pressures, L=1.0):
    """A two-row wall log of a cube of edge L whose six walls press with ``pressures`` at the
    end (row 0: no load)."""
    rows = []
    for p in (np.zeros(6), np.asarray(pressures, float)):
        r = {"time": float(len(rows)), "step": float(len(rows))}
        for a, ax in enumerate("xyz"):
            for k, (side, sgn) in enumerate((("lo", 1.0), ("hi", -1.0))):
                w = f"{ax}{side}"
                for c in "xyz":
                    r[f"{w}_{c}"] = (sgn * -0.5 * L) if c == ax else 0.0
                    r[f"{w}_v{c}"] = 0.0
                    # the force on the wall points out of the box
                    r[f"{w}_f{c}"] = (-sgn * p[2 * a + k] * L * L) if c == ax else 0.0
        rows.append(r)
    return {key: np.array([r[key] for r in rows]) for key in rows[0]}


def test_lattice_check_and_the_cubic_tests_wall_restitution():
    from pipelines.analysis import LATTICE_SPREAD, lattice_check
    from pipelines.config import TESTS
    from pipelines.run import sim_settings

    held = lattice_check(_cube_log([2e5] * 6), 0.5)
    assert held["held"] and held["wall_pressure_spread"] == pytest.approx(0.0, abs=1e-12)
    assert held["wall_pressures_end"] == pytest.approx([2e5] * 6)
    p = [2e5, 2e5, 2e5, 2e5, 2e5, 2e5 * (1 - 2 * LATTICE_SPREAD)]
    bad = lattice_check(_cube_log(p), 0.5)
    assert not bad["held"] and bad["wall_pressure_spread"] == pytest.approx(
        2 * LATTICE_SPREAD / np.mean(np.array(p) / 2e5), rel=1e-9)
    # the report says what the numbers are: an exactly symmetric lattice (spread 0, as the
    # full-size LIGGGHTS iso C gives) reads 0 %, not nan; walls that never pressed are said
    from pipelines.report import lattice_line
    assert held["wall_pressure_spread_max"] == 0.0
    line = lattice_line(held)
    assert "pressing 0 %" in line and "nan" not in line and "held" in line
    assert "pressing 6.1 %" in lattice_line(bad) and "buckled" in lattice_line(bad)
    assert "never pressed" in lattice_line(lattice_check(_cube_log([2e5] * 6), 5.0))
    # the lattice test runs LIGGGHTS without wall damping (the seed of its buckling), the
    # random ones with it; YADE gets no LIGGGHTS variables
    s = sim_settings(TESTS["iso-cubic"], "small", 1, "-var DUMPEVERY 160")
    assert s["vars"].split() == ["-var", "E_REST_W", "1.0", "-var", "DUMPEVERY", "160"]
    assert "E_REST_W" not in sim_settings(TESTS["iso"], "small", 1, None)["vars"]
    assert "E_REST_W" not in sim_settings(TESTS["iso-cubic"], "small", 1, None, engine="yade")["vars"]


@needs_liggghts
def test_sample_takes_only_the_seed_from_vars(tmp_path):
    """run.sh: the sample a test makes on the way takes ``-var SEED`` from VARS and none of the
    test's other overrides, and another seed gives another packing (the spread over seeds)."""
    import os
    import subprocess
    import sys

    from pipelines.run import ROOT

    env = dict(os.environ, SAMPLES=str(tmp_path / "samples"), PYTHON=sys.executable,
               OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    run_sh = str(ROOT / "sims" / "liggghts" / "run.sh")
    res = subprocess.run(["bash", run_sh, "iso", "SIZE=small", f"OUT={tmp_path / 'iso'}",
                          "VARS=-var SEED 67867967 -var DUMPEVERY 160"],
                         env=env, capture_output=True, text=True, errors="replace")
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    launches = [ln for ln in res.stdout.splitlines() if "liggghts -in" in ln]
    sample = [ln for ln in launches if "in.sample_random" in ln]
    test = [ln for ln in launches if "in.iso" in ln]
    assert len(sample) == 1 and len(test) == 1
    assert sample[0].rstrip().endswith("-var SEED 67867967") and "DUMPEVERY" not in sample[0]
    assert "-var DUMPEVERY 160" in test[0]
    res = subprocess.run(["bash", run_sh, "sample_random", "SIZE=small", f"OUT={tmp_path / 'default'}"],
                         env=env, capture_output=True, text=True, errors="replace")
    assert res.returncode == 0, res.stdout[-2000:]
    a = np.loadtxt(tmp_path / "samples" / "random_small" / "sample.dump", skiprows=9)
    b = np.loadtxt(tmp_path / "default" / "sample.dump", skiprows=9)
    assert a.shape == b.shape                        # the same spheres (NPART), another packing
    assert np.abs(a[:, 2:5] - b[:, 2:5]).max() > 1e-3
    # the packing's seed is read back from the sample's own log and goes into metrics.json
    from pipelines.run import TESTS, PipelineError, simulate
    from pipelines.sample import insertion_seed, statistics
    assert insertion_seed(tmp_path / "samples" / "random_small") == 67867967
    assert insertion_seed(tmp_path / "default") == 86028121            # in.sample_random's default
    assert statistics([0.01], [1, 1, 1], tmp_path / "default")["insertion_seed"] == 86028121
    # a sample folder made with one seed is not used for another: one line naming it
    with pytest.raises(PipelineError, match=r"random_small: its packing was inserted with seed "
                                            r"67867967, not the SEED 49979693"):
        simulate(TESTS["iso"], "small", 1, tmp_path / "iso2", tmp_path / "samples",
                 vars_="-var SEED 49979693")
    assert not (tmp_path / "iso2").exists()


def test_thesis_run_settings_hash_the_engine_inputs(tmp_path):
    """A thesis test's run is made from its engine inputs: in.<test> and what it includes (the
    size file by its definitions), the runner and the mesh maker; an edit of an included file
    changes its hash, a comment in the size file or an edit of a file the test does not
    include does not."""
    import shutil as sh

    from pipelines.inputs import test_inputs
    from pipelines.run import ROOT

    d = tmp_path / "liggghts"
    sh.copytree(ROOT / "sims" / "liggghts", d)
    a = test_inputs("iso", "small", simdir=d)
    assert a == test_inputs("iso", "small")                          # contents, not the folder
    assert {"in.iso", "inc/contacts.in", "inc/dumps.in", "inc/params.in", "run.sh",
            "inc/size_small.in (definitions)"} <= set(a)
    assert "inc/soil_materials.in" not in a and "in.wheel" not in a
    (d / "inc" / "soil_materials.in").write_text("# the wheel's soil\n")
    with open(d / "inc" / "size_small.in", "a") as fh:
        fh.write("   # a comment\n")
    assert test_inputs("iso", "small", simdir=d) == a
    with open(d / "inc" / "params.in", "a") as fh:                   # included by dumps.in
        fh.write("variable X equal 1\n")
    b = test_inputs("iso", "small", simdir=d)
    assert {k for k in a if a[k] != b[k]} == {"inc/params.in"}
    y = test_inputs("iso", "small", "yade", same_sample=True)
    assert set(y) == {"iso.py", "common.py", "run.sh", "sample_liggghts.py"}


def test_simulate_reruns_on_other_inputs_and_adopts_on_request(tmp_path, monkeypatch, caplog):
    """A finished run whose marker holds other input hashes (or none: made before they were
    recorded) is rerun, with a line naming the changed inputs; --adopt-sim takes it as it is
    and records the adoption and the hashes before."""
    import logging

    from pipelines import run as R

    samples, rundir = tmp_path / "samples", tmp_path / "iso_small"
    (samples / "random_small").mkdir(parents=True)
    (samples / "random_small" / "sample.restart").write_bytes(b"restart")
    (rundir / "post").mkdir(parents=True)
    (rundir / "post" / "walls.txt").write_text("# t\n")
    spec = R.TESTS["iso"]
    settings = R.sim_settings(spec, "small", 1, None)
    marker = rundir / "pipeline_sim.json"
    old = {"settings": settings, "finished": "2026-12-19T10:00:00",
           "sample_stamp": R._stamp(samples / "random_small" / "sample.restart")}
    marker.write_text(json.dumps(old))                                 # no inputs recorded
    monkeypatch.setattr(R.shutil, "which", lambda exe: None)          # a rerun stops here
    with caplog.at_level(logging.INFO, logger="pipelines"):
        with pytest.raises(R.PipelineError, match="is not on PATH"):
            R.simulate(spec, "small", 1, rundir, samples)
    assert "made from other engine inputs (not recorded), rerunning" in caplog.text
    marker.write_text(json.dumps(old))
    done = R.simulate(spec, "small", 1, rundir, samples, adopt=True)
    assert done["reused"] and done["adopted"]["inputs_before"] is None
    m = json.loads(marker.read_text())
    assert m["settings"]["inputs"] == R.inputs.test_inputs("iso", "small")
    assert m["finished"] == old["finished"] and m["adopted"]["at"]
    assert R.simulate(spec, "small", 1, rundir, samples)["reused"]    # now it is the same
    # one input hash off: rerun, naming it; another variable: adoption does not apply
    m["settings"]["inputs"]["inc/contacts.in"] = "0" * 64
    marker.write_text(json.dumps(m))
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="pipelines"):
        with pytest.raises(R.PipelineError, match="is not on PATH"):
            R.simulate(spec, "small", 1, rundir, samples)
    assert "made from other engine inputs (inc/contacts.in)" in caplog.text
    marker.write_text(json.dumps(m))
    with pytest.raises(R.PipelineError, match="is not on PATH"):
        R.simulate(spec, "small", 1, rundir, samples, vars_="-var DUMPEVERY 80", adopt=True)
