"""sims/liggghts/in.sample_random's gain schedule (issue 14: the full-size sample in fewer steps,
with the same statistics), run at the quick-test size with the full size's parameters."""
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pipelines import sample

ROOT = Path(__file__).resolve().parents[1]
RUN_SH = ROOT / "sims" / "liggghts" / "run.sh"
# the defaults of in.sample_random (size_small.in keeps the first protocol for the smoke tests)
SCHEDULE = {"KPMID": 0.3, "PMID": 0.5, "PHIMID": 0.57, "KPFINE": 0.2, "PFINE": 0.8, "BIAS": 0.03}

# packing fraction of the quick-test sample of the first protocol (size_small.in's defaults),
# measured: 0.5759
PHI_OLD = 0.5759

pytestmark = pytest.mark.skipif(shutil.which("liggghts") is None,
                                reason="LIGGGHTS ('liggghts') is not on PATH (make deb)")


@pytest.mark.parametrize("extra", [{}, {"PHIMID": 0.45, "PMID": 0.9}],
                         ids=["full-size schedule", "middle stage entered on the packing fraction"])
def test_gain_schedule_small_sample(tmp_path, extra):
    out = tmp_path / "random_small"
    r = subprocess.run(["bash", str(RUN_SH), "sample_random", "SIZE=small", f"OUT={out}",
                        "VARS=" + " ".join(f"-var {k} {v}" for k, v in {**SCHEDULE, **extra}.items())],
                       capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    screen = (out / "screen.txt").read_text()
    # the three stages in order, the middle one entered on the packing fraction or the pressure
    sw = re.findall(r"SERVO switching to kp (\S+) at step (\d+), packing fraction (\S+)", screen)
    assert [k for k, _, _ in sw] == ["0.3", "0.2"], sw
    assert int(sw[0][1]) < int(sw[1][1])
    assert float(sw[0][2]) < float(sw[1][2]) < 0.7
    # measured: 500 Pa is passed at phi = 0.518 (first case); with PHIMID 0.45 the packing
    # fraction comes first (checked every 250 steps, in which phi grows by up to 0.02)
    lo, hi = (0.45, 0.475) if extra else (0.5, 0.57)
    assert lo < float(sw[0][2]) < hi, sw
    assert "SAMPLE done" in screen and "WARNING" not in screen
    # the particles' volume the script computes is the dump's
    vpart = float(re.search(r"SAMPLE particle volume (\S+) m3", screen).group(1))
    a = np.loadtxt(out / "sample.dump", skiprows=9)
    assert vpart == pytest.approx(np.sum(4.0 / 3.0 * np.pi * a[:, 8] ** 3), rel=1e-12)
    walls = np.loadtxt(out / "sample.walls")
    s = sample.statistics(a[:, 8], walls[1::2] - walls[0::2], out)
    # accepted at rest within 5 % of 1 kPa (static check), 300 spheres, the packing fraction of
    # the first protocol's sample within 0.01
    assert s["n_particles"] == 300 and s["within_tolerance"], s
    assert abs(s["packing_fraction"] - PHI_OLD) < 0.01, s["packing_fraction"]


def test_sample_time_step_leaves_the_tests_step(tmp_path):
    """A sample made with DT_SAMPLE = 1e-4 s (the full size's, at the quick-test size): the
    servo log advances by WALLEVERY·1e-4 s, the statistics hold, and a test started from that
    sample runs at the tests' own dt (inc/materials.in), not at the one in the restart file."""
    samples = tmp_path / "samples"
    out = samples / "random_small"
    vars_ = {**SCHEDULE, "DT_SAMPLE": "1e-4"}
    r = subprocess.run(["bash", str(RUN_SH), "sample_random", "SIZE=small", f"OUT={out}",
                        "VARS=" + " ".join(f"-var {k} {v}" for k, v in vars_.items())],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    a = np.loadtxt(out / "sample.dump", skiprows=9)
    walls = np.loadtxt(out / "sample.walls")
    s = sample.statistics(a[:, 8], walls[1::2] - walls[0::2], out)
    assert s["time_step_s"] == 1e-4 and s["within_tolerance"], s
    assert abs(s["packing_fraction"] - PHI_OLD) < 0.01, s["packing_fraction"]
    assert s["simulated_time_s"] == pytest.approx(s["steps"] * 1e-4, rel=1e-9)
    servo = np.loadtxt(out / "post" / "servo.txt")
    np.testing.assert_allclose(np.diff(servo[:, 1]), 8 * 1e-4, rtol=1e-6)   # WALLEVERY 8
    iso = tmp_path / "iso"
    r = subprocess.run(["bash", str(RUN_SH), "iso", "SIZE=small", f"SAMPLES={samples}", f"OUT={iso}",
                        "VARS=-var THOLD 0.01 -var TPOST 0.0 -var EPS 0.001"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    params = dict(ln.split(None, 1) for ln in (iso / "post" / "sim_params.txt").read_text().splitlines())
    dt = float(params["dt"])
    assert dt == 5e-5
    t = np.loadtxt(iso / "post" / "walls.txt", usecols=0)
    np.testing.assert_allclose(np.diff(t), 8 * dt, rtol=1e-6)
