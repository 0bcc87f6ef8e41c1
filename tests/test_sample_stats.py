"""pipelines.sample: the statistics of the sample a test starts from (issue 14: a faster sample
protocol must keep them)."""
import math

import numpy as np
import pytest

from pipelines import sample


def _servo(tmp_path, rows):
    d = tmp_path / "s"
    (d / "post").mkdir(parents=True)
    lines = ["# step time_since_servo_start Lx Ly Lz p_xlo p_xhi p_ylo p_yhi p_zlo p_zhi ke"]
    lines += [" ".join(str(v) for v in r) for r in rows]
    (d / "post" / "servo.txt").write_text("\n".join(lines) + "\n")
    return d


def test_packing_fraction_and_pressures_known_answer(tmp_path):
    r = np.array([0.02, 0.017, 0.012, 0.012])
    L = np.array([0.1, 0.2, 0.25])
    d = _servo(tmp_path, [[8, 0.0004, 1, 1, 1, 10, 10, 10, 10, 10, 10, 0.1],
                          [16, 0.0008, 1, 1, 1, 1000, 990, 1010, 1049, 970, 1000, 0.0]])
    (d / "runtime.txt").write_text("878.6 s wall clock, NP=2\n")
    (d / "screen.txt").write_text("SAMPLE time step 1.e-4 s\nSERVO loop 1 step 250\n"
                                  "SAMPLE done at step 135250 t 6.76: p = 1\n")
    s = sample.statistics(r, L, d)
    vol = 4.0 / 3.0 * math.pi * (0.02 ** 3 + 0.017 ** 3 + 2 * 0.012 ** 3)
    assert s["n_particles"] == 4
    assert s["packing_fraction"] == pytest.approx(vol / 0.005, rel=1e-14)
    # the last row, not the first
    assert s["wall_pressures_Pa"] == [1000, 990, 1010, 1049, 970, 1000]
    assert s["max_deviation"] == pytest.approx(0.049) and s["within_tolerance"]
    assert s["mean_pressure_Pa"] == pytest.approx(1003.1666666666666)
    assert s["servo_time_s"] == 0.0008 and s["creation_wall_clock_s"] == 878.6
    assert s["steps"] == 135250 and s["simulated_time_s"] == 6.76 and s["time_step_s"] == 1e-4
    line = sample.describe(s)
    assert "4 spheres" in line and "within 5 %" in line and "970–1049 Pa" in line
    assert "135250 steps of 0.0001 s" in line
    # a YADE-style line without the time, no time-step line: the steps alone
    (d / "screen.txt").write_text("SAMPLE done at step 120: p = 1\n")
    s = sample.statistics(r, L, d)
    assert s["steps"] == 120 and "simulated_time_s" not in s and "time_step_s" not in s


def test_outside_tolerance_and_no_servo_log(tmp_path):
    d = _servo(tmp_path, [[16, 0.1, 1, 1, 1, 1000, 1000, 1000, 1000, 1000, 940]])
    s = sample.statistics([0.5], [1, 1, 1], d)
    assert s["max_deviation"] == pytest.approx(0.06) and not s["within_tolerance"]
    assert "outside 5 %" in sample.describe(s)
    # a lattice sample has no servo log: size and packing fraction only
    s = sample.statistics([0.5], [1, 1, 1], tmp_path)
    assert "wall_pressures_Pa" not in s and s["packing_fraction"] == pytest.approx(math.pi / 6)
    assert "wall pressures" not in sample.describe(s)


@pytest.mark.parametrize("rows, msg", [([], "no rows"), ([[1, 2, 3]], "columns"),
                                       ([[1, 0.1, 1, 1, 1, 1, 1, "x", 1, 1, 1]], "not numeric")])
def test_bad_servo_log_names_the_file(tmp_path, rows, msg):
    d = _servo(tmp_path, rows)
    with pytest.raises(ValueError, match=rf"servo\.txt.*{msg}"):
        sample.statistics([0.5], [1, 1, 1], d)


def _packing(seed, n=2000):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 0.6, (n, 3)), rng.uniform(0.012, 0.02, n)


def test_fingerprint_tells_the_same_packing_from_another():
    """Two runs from one packing agree whatever the order of the spheres and the text dumps'
    6 significant digits; another packing of the same protocol, a shift of 1e-3 r̄ or a
    sphere more do not."""
    x, r = _packing(1)
    fp = sample.fingerprint(x, r)
    assert fp["n"] == 2000 and fp["mean_radius_m"] == pytest.approx(r.mean(), rel=1e-12)
    w = r ** 3 / np.sum(r ** 3)
    np.testing.assert_allclose(fp["centroid_m"], w @ x, rtol=1e-12)
    assert fp["gyration_m"] == pytest.approx(np.sqrt(w @ np.sum((x - w @ x) ** 2, axis=1)), rel=1e-12)
    order = np.random.default_rng(2).permutation(2000)
    as_text = lambda a: np.array([float(f"{v:g}") for v in a.ravel()]).reshape(a.shape)  # noqa: E731
    assert sample.same_packing(fp, sample.fingerprint(as_text(x[order]), as_text(r[order])))
    x2, r2 = _packing(3)
    assert not sample.same_packing(fp, sample.fingerprint(x2, r2))
    assert not sample.same_packing(fp, sample.fingerprint(x + 1e-3 * r.mean(), r))
    assert not sample.same_packing(fp, sample.fingerprint(np.vstack([x, x[:1]]), np.r_[r, r[:1]]))
    # the same centroid and gyration, mirrored: only the third moments tell it apart
    c = np.asarray(fp["centroid_m"])
    assert not sample.same_packing(fp, sample.fingerprint(2 * c - x, r))
    assert sample.same_packing(fp, None) is None
    with pytest.raises(ValueError, match="3 positions for 2000 radii"):
        sample.fingerprint(x[:3], r)
