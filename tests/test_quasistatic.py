"""pipelines.quasistatic on a synthetic wall log with a known answer."""
import numpy as np
import pytest

import cg
from pipelines import quasistatic


def _log(n=11, L0=1.0, v=0.01, F=100.0):
    """A cube whose six walls move in at speed v and are pushed out with force F each."""
    t = np.linspace(0.0, 1.0, n)
    L = L0 - 2 * v * t
    log = {"time": t, "step": np.arange(n, dtype=float)}
    for a, ax in enumerate("xyz"):
        for side, sgn in (("lo", 1.0), ("hi", -1.0)):
            w = ax + side
            for c in "xyz":
                log[f"{w}_{c}"] = (-sgn * L / 2) if c == ax else np.zeros(n)
                log[f"{w}_v{c}"] = np.full(n, sgn * v) if c == ax else np.zeros(n)
                # force on the wall from the packing: outwards
                log[f"{w}_f{c}"] = np.full(n, -sgn * F) if c == ax else np.zeros(n)
    return log, L


def test_inertial_number_and_work_of_a_compressed_cube():
    log, L = _log()
    d, rho_s = 0.035, 2600.0
    ke_t = np.array([0.0, 0.5, 1.0])
    ke = np.array([0.0, 2.0, 1.0])
    q = quasistatic.measures("iso", log, ke_t, ke, d, rho_s, [0.2, 1.0])
    P = 100.0 / L ** 2
    rate = 2 * 0.01 / L
    I = rate * d / np.sqrt(P / rho_s)
    w = log["time"] > 0.2 - 1e-9
    assert q["inertial_number_max"] == pytest.approx(I[w].max(), rel=1e-12)
    assert q["inertial_number_median"] == pytest.approx(np.median(I[w]), rel=1e-12)
    # six walls, each doing F v: 6 F v over 1 s
    assert q["wall_work_J"] == pytest.approx(6 * 100.0 * 0.01, rel=1e-12)
    assert q["kinetic_to_wall_work"] == pytest.approx(2.0 / 6.0, rel=1e-12)
    assert q["ke_max_J"] == 2.0


def test_kinetic_energy_and_gravity_measure():
    n = 5
    X = np.zeros((n, 3))
    fr = [cg.Frame(positions=X + [0, 0, z], velocities=np.full((n, 3), v), radii=np.full(n, 0.1),
                   masses=np.full(n, 2.0), time=t)
          for t, z, v in ((0.0, 1.0, 0.0), (1.0, 0.5, 1.0), (2.0, 0.4, 0.1))]
    t, ke, zc = quasistatic.kinetic_energy(fr)
    assert ke.tolist() == pytest.approx([0.0, 0.5 * 2 * n * 3, 0.5 * 2 * n * 0.03])
    assert zc.tolist() == pytest.approx([1.0, 0.5, 0.4])
    log, _ = _log()
    q = quasistatic.measures("gravity", log, t, ke, 0.035, 2600.0, None, total_mass=10.0,
                             gravity=9.81, zc=zc)
    assert q["potential_released_J"] == pytest.approx(10.0 * 9.81 * 0.6)
    assert q["kinetic_to_potential"] == pytest.approx(ke[-1] / (10.0 * 9.81 * 0.6))
    assert q["inertial_number"] is None and q["kinetic_to_wall_work"] is None
