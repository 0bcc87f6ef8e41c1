"""Displacement velocities (cg.velocity) and the windowed rates of pipelines.windowed."""
import numpy as np
import pytest

import cg
from cg.frame import FrameError
from cg.kernel import Gaussian
from cg.velocity import (check_mode, displacement_velocities, neighbours, window_velocities,
                         with_velocities)
from cg.validation import walled_lattice
from pipelines import windowed

A = np.diag([-0.03, -0.02, -0.01])


def _series(times=(0.0, 0.5, 1.0), n=12):
    """The walled lattice at X(t) = (I + A t) X₀ (velocity A X₀ at every t), with a wall log."""
    fr0, ref, _ = walled_lattice(n=n, A=np.zeros((3, 3)), jitter=0.05)
    X0 = ref.positions
    frames, rows = [], []
    for k, t in enumerate(times):
        F = np.eye(3) + A * t
        hi = F @ np.full(3, float(n))
        walls = {"time": t, "step": float(k)}
        for a, ax in enumerate("xyz"):
            walls[f"{ax}lo_{ax}"], walls[f"{ax}hi_{ax}"] = 0.0, float(hi[a])
            walls[f"{ax}lo_v{ax}"], walls[f"{ax}hi_v{ax}"] = 0.0, float(A[a, a] * n)
            for c in "xyz":
                walls[f"{ax}lo_f{c}"] = walls[f"{ax}hi_f{c}"] = 0.0
                if c != ax:
                    walls[f"{ax}lo_{c}"] = walls[f"{ax}hi_{c}"] = 0.0
                    walls[f"{ax}lo_v{c}"] = walls[f"{ax}hi_v{c}"] = 0.0
        rows.append(walls)
        rng = np.random.default_rng(k)
        frames.append(cg.Frame(positions=X0 @ F.T, velocities=rng.normal(0, 1, X0.shape),  # noise
                               radii=ref.radii, masses=ref.masses, ids=ref.ids, time=t, step=k,
                               walls=walls))
    log = {key: np.array([r[key] for r in rows]) for key in rows[0]}
    return frames, ref, log


def test_displacement_velocity_is_the_window_mean():
    frames, ref, _ = _series()
    V = displacement_velocities(frames[1], frames[0], frames[2])
    np.testing.assert_allclose(V, ref.positions @ A.T, atol=1e-12)       # (X(1) − X(0))/1
    shuffled = frames[2]
    perm = np.random.default_rng(0).permutation(shuffled.n_particles)
    other = cg.Frame(positions=shuffled.positions[perm], velocities=shuffled.velocities[perm],
                     radii=shuffled.radii[perm], masses=shuffled.masses[perm],
                     ids=shuffled.ids[perm], time=1.0, step=2)
    np.testing.assert_allclose(displacement_velocities(frames[1], frames[0], other), V, atol=1e-12)
    assert with_velocities(frames[1], V).meta["velocity"] == "displacement"
    assert neighbours([0, 1, 2], 0) == (0, 1) and neighbours([2, 0, 1], 1) == (0, 2)
    with pytest.raises(ValueError, match="two frames"):
        neighbours([3], 3)
    with pytest.raises(ValueError, match="velocity must be"):
        check_mode("windowed")
    assert check_mode("Window") == "window"
    few = cg.Frame(positions=other.positions[:10], velocities=other.velocities[:10],
                   radii=other.radii[:10], masses=other.masses[:10], ids=other.ids[:10] + 10 ** 6,
                   time=1.0, step=2, source="later.dump")
    with pytest.raises(FrameError, match="later.dump: particle id"):
        displacement_velocities(frames[1], frames[0], few)
    with pytest.raises(FrameError, match="later in time"):
        displacement_velocities(frames[1], frames[2], frames[0])


def test_rate_series_recovers_the_affine_rate_under_velocity_noise():
    """The dumped velocities are pure noise (σ = 1); the displacement velocities give the
    affine rate A(I + At)⁻¹, whose trace the walls' window references give exactly."""
    frames, ref, log = _series()
    grid = cg.Grid.slab(np.full(3, 6.0), 0.75, n=16)
    by_step = {f.step: f for f in frames}
    read = lambda steps: [by_step[s] for s in steps]                       # noqa: E731
    rs, prof = windowed.rate_series(read, read, [1], ref, Gaussian(1.5), grid, log, 0.3,
                                    profile_steps=[1], all_steps=[0, 1, 2])
    W = windowed.window_references(log, rs["t"], rs["t_minus"], rs["t_plus"])
    exact = np.trace(A @ np.linalg.inv(np.eye(3) + 0.5 * A))
    assert W["tr_eps_rate"][0] == pytest.approx(np.sum(np.diag(A) / (1 + 0.5 * np.diag(A))), rel=1e-12)
    assert rs["tr_eps_rate"][0] == pytest.approx(exact, rel=2e-3)
    assert W["tr_eps_rate"][0] == pytest.approx(exact, rel=1e-12)
    p = prof[1]
    x = p["coord"]
    inside = (x > 0) & (x < 12 * (1 + 0.5 * A[0, 0]))
    v_exact = A[0, 0] / (1 + 0.5 * A[0, 0]) * x
    assert np.abs(p["cg"][inside] - v_exact[inside]).max() < 1e-12          # linear fit, exact
    assert p["window"] == [0.0, 1.0]
    # the packing's own mean velocity over the window (the report's rigid-motion diagnostic)
    Vd = (frames[2].positions - frames[0].positions) / 1.0
    np.testing.assert_allclose(p["mean_velocity"], ref.masses @ Vd / ref.masses.sum(), atol=1e-12)
    # the instantaneous (noise) velocities would give nothing like it
    f = cg.coarse_grain(frames[1], grid, Gaussian(1.5), fields=["strain_rate"])
    tr = np.trace(f["strain_rate"][8, 1, 8])
    assert abs(tr - exact) > 10 * abs(exact) * 2e-3


WIN = __import__("pathlib").Path(__file__).parent / "data" / "liggghts" / "window_small" / "post"


def test_liggghts_window_columns_are_the_mean_velocity_over_the_window():
    """fix ave/atom's mean of v over the 80 steps before step 800 is the displacement over
    those steps divided by 4 ms, to O(Δt) (measured 0.41 % rms); the dumped velocity is not."""
    from cg import io

    f0, f720, f800 = io.iter_frames(str(WIN / "part.*.dump"), dt=5e-5)
    assert f0.meta["velocity_window_s"] == 0.0 and f800.meta["velocity_window_s"] == pytest.approx(0.004)
    V, win = window_velocities(f800)
    assert win == pytest.approx([0.036, 0.04])
    D = (f800.positions - f720.positions) / 0.004            # same id order (sorted dumps)
    assert np.array_equal(f720.ids, f800.ids)
    rms = lambda a: np.sqrt(np.mean(a ** 2))                 # noqa: E731
    assert rms(V - D) < 0.01 * rms(D)
    assert rms(f800.velocities - D) > 0.1 * rms(D)
    assert "atom_extra" not in f800.meta                       # the columns were recognised
    with pytest.raises(FrameError, match=r"part\.0\.dump: step 0: the velocity window had not filled"):
        window_velocities(f0)
    bare = cg.Frame(positions=f0.positions, velocities=f0.velocities, radii=f0.radii,
                    masses=f0.masses, source="old.dump")
    with pytest.raises(FrameError, match=r"old\.dump: velocity 'window' needs window-averaged"):
        window_velocities(bare)


def test_liggghts_window_columns_must_come_together(tmp_path):
    from cg import io
    from cg.io import DumpError

    lines = (WIN / "part.800.dump").read_text().splitlines()
    hdr = lines.index(next(l for l in lines if l.startswith("ITEM: ATOMS")))
    cut = [l for l in lines]
    cut[hdr] = cut[hdr].replace(" v_vwin_t", "")
    cut[hdr + 1:] = [" ".join(r.split()[:-1]) for r in cut[hdr + 1:]]
    (tmp_path / "part.800.dump").write_text("\n".join(cut) + "\n")
    with pytest.raises(DumpError, match=r"part\.800\.dump: step 800: missing column 'v_vwin_t'"):
        next(io.iter_frames(str(tmp_path / "part.800.dump")))
    rows = [r.split() for r in lines[hdr + 1:]]
    rows[5][-1] = "0.008"
    (tmp_path / "p2.dump").write_text("\n".join(lines[:hdr + 1] + [" ".join(r) for r in rows]) + "\n")
    with pytest.raises(DumpError, match=r"p2\.dump: step 800: column 'v_vwin_t' differs"):
        next(io.iter_frames(str(tmp_path / "p2.dump")))


def test_cli_velocity_window(tmp_path, capsys):
    """cg fields --velocity window: the field's mass-weighted mean velocity is that of the
    window columns, and the window is recorded; step 0 (not filled) is one error line."""
    from cg import io
    from cg.cli import main
    from cg.vtk import read_npz

    args = ["fields", "--dt", "5e-5", "-q", "--fields", "density,velocity", "--grid", "box",
            "--pad", "3R", "--velocity", "window"]
    assert main([*args, "--particles", str(WIN / "part.800.dump"), "-o", str(tmp_path / "w")]) == 0
    grid, f, meta = read_npz(tmp_path / "w" / "cg_00000.npz")
    assert meta["velocity"] == "window" and meta["velocity_window"] == pytest.approx([0.036, 0.04])
    assert meta["options"] == {"velocity": "window"}
    fr = next(io.iter_frames(str(WIN / "part.800.dump"), dt=5e-5))
    Vw = fr.meta["window_velocities"]
    p = (f["density"][..., None] * np.nan_to_num(f["velocity"])).sum((0, 1, 2)) / f["density"].sum()
    want = (fr.masses[:, None] * Vw).sum(0) / fr.masses.sum()
    assert p == pytest.approx(want, rel=2e-3)
    inst = (fr.masses[:, None] * fr.velocities).sum(0) / fr.masses.sum()
    assert np.abs(p - inst).max() > 0.05 * np.abs(want).max()
    capsys.readouterr()
    assert main([*args, "--particles", str(WIN / "part.0.dump"), "-o", str(tmp_path / "z")]) == 2
    err = capsys.readouterr().err
    assert "part.0.dump" in err and "had not filled" in err and err.count("error") == 1


def test_rate_series_from_window_velocities():
    """With window velocities A X(t) (exact affine) and noisy dumped ones, the rate series is the
    affine rate and each window is [t − W, t]; no neighbouring frames are read."""
    frames, ref, log = _series()
    W = 0.25
    for fr in frames:
        fr.meta["window_velocities"] = fr.positions @ np.linalg.solve((np.eye(3) + A * fr.time).T, A.T)
        fr.meta["velocity_window_s"] = W
    grid = cg.Grid.slab(np.full(3, 6.0), 0.75, n=16)
    by_step = {f.step: f for f in frames}
    read = lambda steps: [by_step[s] for s in steps]                       # noqa: E731
    asked = []
    rs, prof = windowed.rate_series(read, lambda s: asked.append(list(s)) or read(s), [1], ref,
                                    Gaussian(1.5), grid, log, 0.3, profile_steps=[1],
                                    all_steps=[0, 1, 2], velocity="window")
    assert asked == []
    assert rs["t_minus"][0] == pytest.approx(0.25) and rs["t_plus"][0] == pytest.approx(0.5)
    exact = np.trace(A @ np.linalg.inv(np.eye(3) + 0.5 * A))
    assert rs["tr_eps_rate"][0] == pytest.approx(exact, rel=2e-3)
    assert prof[1]["window"] == pytest.approx([0.25, 0.5])
    with pytest.raises(ValueError, match="velocity must be"):
        windowed.rate_series(read, read, [1], ref, Gaussian(1.5), grid, log, 0.3, velocity="x")


def test_rate_series_modes_read_each_frame_once():
    """Both modes from one pass: each frame with contacts is read once, and each mode gives
    what rate_series gives alone; frames without window columns leave the window mode out."""
    frames, ref, log = _series()
    for fr in frames:
        fr.meta["window_velocities"] = fr.positions @ np.linalg.solve((np.eye(3) + A * fr.time).T, A.T)
        fr.meta["velocity_window_s"] = 0.25
    grid = cg.Grid.slab(np.full(3, 6.0), 0.75, n=16)
    by_step = {f.step: f for f in frames}
    asked = []

    def read(steps):
        asked.extend(steps)
        return [by_step[s] for s in steps]

    res = windowed.rate_series_modes(read, lambda st: [by_step[s] for s in st], [1], ref,
                                     Gaussian(1.5), grid, log, 0.3, profile_steps=[1],
                                     all_steps=[0, 1, 2])
    assert asked == [1] and set(res) == {"window", "displacement"}
    for mode in res:
        alone = windowed.rate_series(lambda st: [by_step[s] for s in st],
                                     lambda st: [by_step[s] for s in st], [1], ref, Gaussian(1.5),
                                     grid, log, 0.3, profile_steps=[1], all_steps=[0, 1, 2],
                                     velocity=mode)
        np.testing.assert_array_equal(res[mode][0]["tr_eps_rate"], alone[0]["tr_eps_rate"])
        np.testing.assert_array_equal(res[mode][1][1]["cg"], alone[1][1]["cg"])
    assert res["window"][0]["t_minus"][0] == pytest.approx(0.25)
    assert res["displacement"][0]["t_minus"][0] == pytest.approx(0.0)
    for fr in frames:
        del fr.meta["window_velocities"]
    plain = windowed.rate_series_modes(read, lambda st: [by_step[s] for s in st], [1], ref,
                                       Gaussian(1.5), grid, log, 0.3, all_steps=[0, 1, 2])
    assert set(plain) == {"displacement"}


def test_rate_series_power_density_is_coarse_grains_bit_for_bit():
    """The series share one contact-stress loop per frame between the modes; S must still be
    the central-region mean of coarse_grain's own power density of the averaged frame."""
    import dataclasses

    from cg.velocity import averaged
    from pipelines import metrics as M
    from pipelines import references as ref_

    frames, ref, log = _series()
    rng = np.random.default_rng(7)
    for k, fr in enumerate(frames):
        X = fr.positions
        i = rng.integers(0, len(X), 400)
        j = (i + rng.choice([1, 12, 144], 400)) % len(X)          # lattice neighbours (mostly)
        f = rng.normal(0, 1, (400, 3))
        frames[k] = dataclasses.replace(
            fr, pair_i=i, pair_j=j, pair_force=f, pair_point=0.5 * (X[i] + X[j]),
            meta={**fr.meta, "window_velocities": rng.normal(0, 1, X.shape),
                  "velocity_window_s": 0.25})
    grid = cg.Grid.slab(np.full(3, 6.0), 0.75, n=16)
    by_step = {f.step: f for f in frames}
    read = lambda steps: [by_step[s] for s in steps]                       # noqa: E731
    res = windowed.rate_series_modes(read, read, [1], ref, Gaussian(1.5), grid, log, 0.3,
                                     all_steps=[0, 1, 2])
    x, z = grid.axis(0), grid.axis(2)
    rows = ref_.rows_at_steps(log, [1])[0]
    c, L = ref_.box_center(log)[rows], ref_.box_lengths(log)[rows]
    mask = M.central_mask(x, z, c[[0, 2]], L[[0, 2]], 0.3)
    for mode, nb in (("window", [None, None]), ("displacement", [frames[0], frames[2]])):
        fv, _ = averaged(frames[1], mode, *nb)
        S = cg.coarse_grain(fv, grid, Gaussian(1.5), reference=ref,
                            fields=["power_density"])["power_density"][:, 1, :]
        want = float(M.region_mean(np.asarray(S, float), mask))
        assert want != 0.0
        assert res[mode][0]["S"][0] == want


def test_rate_series_take_the_series_contact_stress():
    """With the contact stress of the CG series (its central layer) the frames are read without
    contacts and the rates are those of the contact loop bit for bit; the stress given is the
    one used (zeros change S), and a stress of the wrong shape is one error naming the step."""
    import dataclasses

    frames, ref, log = _series()
    rng = np.random.default_rng(3)
    for k, fr in enumerate(frames):
        X = fr.positions
        i = rng.integers(0, len(X), 400)
        j = (i + rng.choice([1, 12, 144], 400)) % len(X)
        frames[k] = dataclasses.replace(
            fr, pair_i=i, pair_j=j, pair_force=rng.normal(0, 1, (400, 3)),
            pair_point=0.5 * (X[i] + X[j]))
    bare = {f.step: dataclasses.replace(f, pair_i=None, pair_j=None, pair_force=None,
                                        pair_point=None) for f in frames}
    assert all(f.n_contacts == 0 for f in bare.values())
    by_step = {f.step: f for f in frames}
    grid = cg.Grid.slab(np.full(3, 6.0), 0.75, n=16)
    k = Gaussian(1.5)
    layer = {s: cg.coarse_grain(f, grid, k, fields=["contact_stress"])["contact_stress"][:, 1]
             for s, f in by_step.items()}
    read = lambda steps: [by_step[s] for s in steps]                       # noqa: E731
    read_bare = lambda steps: [bare[s] for s in steps]                     # noqa: E731
    args = ([1], ref, k, grid, log, 0.3)
    full = windowed.rate_series_modes(read, read_bare, *args, all_steps=[0, 1, 2])
    fast = windowed.rate_series_modes(read_bare, read_bare, *args, all_steps=[0, 1, 2],
                                      contact_stress=layer.get)
    zero = windowed.rate_series_modes(read_bare, read_bare, *args, all_steps=[0, 1, 2],
                                      contact_stress=lambda s: np.zeros_like(layer[s]))
    rs, rf, rz = full["displacement"][0], fast["displacement"][0], zero["displacement"][0]
    assert rs["S"][0] == rf["S"][0] and rs["tr_eps_rate"][0] == rf["tr_eps_rate"][0]
    assert abs(rz["S"][0] - rs["S"][0]) > 1e-6 * abs(rs["S"][0])
    with pytest.raises(ValueError, match="step 1: no contact stress"):
        windowed.rate_series_modes(read_bare, read_bare, *args, all_steps=[0, 1, 2],
                                   contact_stress=lambda s: layer[s][:-1])


def _ringing_log(T=0.0328, dt=4e-4, t_end=1.1, amp=450.0, noise=100.0, trend=50.0, seed=0):
    """A wall log whose x walls feel a net force ringing at period T (plus noise and a drift),
    y walls white noise only, z walls an exact balance."""
    rng = np.random.default_rng(seed)
    t = np.arange(dt, t_end, dt)
    F = 6e4 + 1e4 * t
    net_x = amp * np.sin(2 * np.pi * t / T) * np.exp(-(t - 0.6) / 0.3) + rng.normal(0, noise, t.size)
    log = {"time": t,
           "xlo_fx": -F + 0.5 * (net_x + trend * t), "xhi_fx": F + 0.5 * (net_x + trend * t),
           "ylo_fy": -F + rng.normal(0, noise, t.size), "yhi_fy": F + rng.normal(0, noise, t.size),
           "zlo_fz": -F, "zhi_fz": F.copy()}
    return log


def test_oscillation_period_from_the_net_wall_force():
    """The packing's rigid oscillation between the walls: its period from the wall log's net
    force on each pair of walls; noise or an exact balance give none."""
    T = 0.0328
    per = windowed.oscillation_periods(_ringing_log(T=T), 0.6, 1.078)
    # within 3 %: a decaying ringing's autocorrelation peaks a little off its period
    assert per["x"]["period_s"] == pytest.approx(T, rel=0.03)
    assert per["x"]["peak"] > 0.2 and per["x"]["mean_force_N"] == pytest.approx(6e4 + 1e4 * 0.84, rel=0.01)
    assert per["y"]["period_s"] is None                                  # white noise: no lobe
    assert per["z"]["period_s"] is None and per["z"]["rms_N"] == 0.0
    assert windowed.oscillation_periods(_ringing_log(T=0.05), 0.6, 1.078)["x"]["period_s"] == \
        pytest.approx(0.05, rel=0.03)
    # a window too short to hold a lobe of the autocorrelation: nothing to say
    assert windowed.oscillation_periods(_ringing_log(T=T), 0.6, 0.62)["x"]["period_s"] is None


def test_choose_velocity_covers_the_longest_period():
    per = lambda *T: {a: {"period_s": t} for a, t in zip("xyz", T)}     # noqa: E731
    wins = {"window": 0.02, "displacement": 0.04}
    assert windowed.choose_velocity(wins, per(0.0328, 0.0308, 0.0348)) == ("displacement", 0.0348)
    assert windowed.choose_velocity(wins, per(0.015, None, 0.012)) == ("window", 0.015)
    assert windowed.choose_velocity(wins, per(0.02, None, None)) == ("window", 0.02)   # equal: the engine's
    assert windowed.choose_velocity(wins, per(0.09, None, None)) == ("displacement", 0.09)  # none covers
    assert windowed.choose_velocity(wins, per(None, None, None)) == (None, None)
    assert windowed.choose_velocity({"window": 0.04, "displacement": 0.04},
                                    per(0.09, None, None)) == ("window", 0.09)


def test_promote_takes_the_chosen_velocities():
    from pipelines.analysis import promote

    def rows():
        return {"S": {"mean_abs": 0.2}, "S_window": {"mean_abs": 0.05, "window_s": 0.02},
                "S_displacement": {"mean_abs": 0.08, "window_s": 0.04},
                "v_x": {"mean_abs": 0.5}, "v_x_window": {"mean_abs": 0.1, "window_s": 0.02},
                "v_x_displacement": {"mean_abs": 0.04, "window_s": 0.04}}
    m = {**rows(), "velocity_window": {"mode": "displacement"}}
    promote(m)
    assert m["S"]["promoted_from"] == "S_displacement" and m["S"]["mean_abs"] == 0.08
    assert "window 40 ms" in m["S"]["label"] and m["S_window"]["mean_abs"] == 0.05
    assert m["v_x"]["promoted_from"] == "v_x_displacement" and m["v_x_slab"] == {"mean_abs": 0.5}
    m = {**rows(), "velocity_window": {"mode": None}}                  # nothing rings
    promote(m)
    assert m["S"]["promoted_from"] == "S_window" and m["v_x"]["promoted_from"] == "v_x_window"
    m = rows()
    del m["S_displacement"]
    m["velocity_window"] = {"mode": "displacement"}                      # the chosen one is missing
    promote(m)
    assert m["S"]["promoted_from"] == "S_window" and m["v_x"]["promoted_from"] == "v_x_displacement"
