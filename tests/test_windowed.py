"""Displacement velocities (cg.velocity) and the windowed rates of pipelines.windowed."""
import numpy as np
import pytest

import cg
from cg.frame import FrameError
from cg.kernel import Gaussian
from cg.velocity import check_mode, displacement_velocities, neighbours, with_velocities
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
        check_mode("window")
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
    # the instantaneous (noise) velocities would give nothing like it
    f = cg.coarse_grain(frames[1], grid, Gaussian(1.5), fields=["strain_rate"])
    tr = np.trace(f["strain_rate"][8, 1, 8])
    assert abs(tr - exact) > 10 * abs(exact) * 2e-3
