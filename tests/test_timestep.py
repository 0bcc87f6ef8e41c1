"""The time steps of the LIGGGHTS scripts against the contact model (sims/liggghts/in.collision):
a head-on collision must give the restitution the materials set (0.5) and last enough steps,
at the tests' step (inc/materials.in) and at the larger step of the sample's creation
(DT_SAMPLE of inc/size_full.in, issue 14)."""
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SIMDIR = ROOT / "sims" / "liggghts"
E_SET = 0.5          # inc/materials.in, E_REST

pytestmark = pytest.mark.skipif(shutil.which("liggghts") is None,
                                reason="LIGGGHTS ('liggghts') is not on PATH (make deb)")


def _index_var(path, name):
    m = re.search(rf"^variable\s+{name}\s+(?:index|equal)\s+(\S+)", path.read_text(), re.M)
    assert m, f"{path}: no variable {name}"
    return float(m.group(1))


def collide(tmp_path, dt, v, wall):
    r = subprocess.run(["liggghts", "-in", str(SIMDIR / "in.collision"), "-log", "none",
                        "-var", "SIMDIR", str(SIMDIR), "-var", "DTC", repr(dt), "-var", "V", str(v),
                        "-var", "R", "0.012", "-var", "WALL", str(int(wall))],
                       capture_output=True, text=True, timeout=120, cwd=tmp_path)
    m = re.search(r"^COLLISION dt \S+ restitution (\S+) contact_steps (\S+)", r.stdout, re.M)
    assert r.returncode == 0 and m, r.stdout[-1500:] + r.stderr[-1500:]
    return float(m.group(1)), round(float(m.group(2)))


@pytest.mark.parametrize("wall", [False, True], ids=["sphere-sphere", "sphere-wall"])
def test_restitution_and_contact_steps_at_the_scripts_time_steps(tmp_path, wall):
    """The smallest spheres (R = 1.2 cm) at 0.2 m/s and 0.5 m/s approach (the sample's fast
    stage reaches rms speeds of ~0.2 m/s).  Measured: e = 0.4997 / 0.5000 at dt = 1e-5 s;
    at 1e-4 s 0.5057 (13 steps) and 0.5175 (11 steps); at 5e-5 s 0.5016 (26 steps)."""
    dt_test = _index_var(SIMDIR / "inc" / "materials.in", "DT")
    dt_sample = _index_var(SIMDIR / "inc" / "size_full.in", "DT_SAMPLE")
    assert dt_sample > dt_test            # the point of DT_SAMPLE
    for v, tol in ((0.1, 0.02), (0.25, 0.05)):
        e_conv, n_conv = collide(tmp_path, 1e-5, v, wall)
        assert e_conv == pytest.approx(E_SET, rel=2e-3)        # the converged integration
        for dt in (dt_test, dt_sample):
            e, n = collide(tmp_path, dt, v, wall)
            assert e == pytest.approx(e_conv, rel=tol), (dt, v, e)
            assert n >= 10, (dt, v, n)                         # steps per contact
            assert abs(n * dt - n_conv * 1e-5) <= dt           # the same contact duration
