"""make bench-e2e's dumps are the bench lattice exactly as LIGGGHTS would write it."""
import numpy as np
import pytest

from cg import io
from cg.bench import lattice_frame
from cg.bench_e2e import run, write_dumps


def test_dumps_read_back_as_the_lattice(tmp_path):
    fr = write_dumps(tmp_path, n=6)
    back = next(io.iter_frames(str(tmp_path / "part.0.dump"), str(tmp_path / "contacts.0.dump")))
    assert back.n_particles == 6 ** 3 and back.n_contacts == 3 * 5 * 36
    np.testing.assert_allclose(back.positions, fr.positions, rtol=1e-9)
    np.testing.assert_allclose(back.pair_force, fr.pair_force, rtol=1e-9)
    np.testing.assert_array_equal(back.ids[back.pair_i] - 1, fr.pair_i)
    assert lattice_frame(n=6)[0].n_contacts == back.n_contacts


def test_run_times_every_stage():
    r = run(repeat=1, shape=6, n=6)
    assert set(r["best"]) == {"end_to_end", "startup", "read", "compute", "write"}
    assert all(v > 0 for v in r["best"].values())
    assert r["particles"] == 216 and r["grid"] == [6, 6, 6]


def test_readme_block_holds_the_run_figures(tmp_path, capsys):
    from cg import bench_e2e

    r = {"particles": 216, "contacts": 540, "grid": [6, 6, 6], "cpus": 2, "load": 0.5,
         "dump_bytes": {"a": 2 ** 20}, "best": {"end_to_end": 0.7, "startup": 0.25, "read": 0.1,
                                               "compute": 0.31, "write": 0.05},
         "all": {"end_to_end": [0.8, 0.7], "startup": [0.25, 0.3], "read": [0.1, 0.2],
                 "compute": [0.31, 0.4], "write": [0.05, 0.06]}}
    b = bench_e2e.block(r)
    assert "| end to end | 0.700 | 0.800, 0.700 | ≤ 0.6: missed |" in b
    assert "| startup | 0.250 | 0.250, 0.300 | ≤ 0.3: met |" in b
    assert "| write | 0.050 | 0.050, 0.060 | — |" in b and "best of 2" in b
    readme = tmp_path / "README.md"
    readme.write_text("# x\n<!-- bench-e2e:start -->\nold\n<!-- bench-e2e:end -->\ntail\n")
    assert bench_e2e.main(["--repeat", "1", "--shape", "6", "--n", "6", "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert "old" not in text and text.endswith("<!-- bench-e2e:end -->\ntail\n")
    assert "| read |" in text and "216 particles" in text
    readme.write_text("no markers\n")
    assert bench_e2e.main(["--repeat", "1", "--shape", "6", "--n", "6", "--readme", str(readme)]) == 2
    assert "needs exactly one '<!-- bench-e2e:start -->'" in capsys.readouterr().err


def test_bench_readme_block(tmp_path, capsys):
    """make bench writes what it printed into the README's bench block, stamped, with the
    issue's targets (total ≤ 0.6 s, peak ≤ 400 MB) met or missed; no block: one error line."""
    from cg import bench
    readme = tmp_path / "README.md"
    readme.write_text("# x\n<!-- bench:start -->\nold\n<!-- bench:end -->\ntail\n")
    assert bench.main(["--repeat", "1", "--n", "6", "--shape", "6", "--no-scaling",
                       "--readme", str(readme)]) == 0
    printed = capsys.readouterr().out
    text = readme.read_text()
    body = text.split("<!-- bench:start -->\n")[1].split("<!-- bench:end -->")[0]
    assert "old" not in body and text.endswith("<!-- bench:end -->\ntail\n")
    assert body.startswith("Written by `make bench` (code `")
    # the block holds the printed figures, and the verdicts follow from them
    tot = float(printed.split("total (best of 1): ")[1].split(" s")[0])
    peak = float(printed.split("peak memory (max RSS): ")[1].split(" MB")[0])
    assert f"total (best of 1): {tot:.3f} s" in body and f"peak memory (max RSS): {peak:.0f} MB" in body
    assert f"best total {tot:.3f} s against ≤ 0.6 s: {'met' if tot <= 0.6 else 'missed'}" in body
    assert f"peak memory {peak:.0f} MB against ≤ 400 MB: {'met' if peak <= 400 else 'missed'}" in body
    readme.write_text("# no block\n")
    assert bench.main(["--repeat", "1", "--n", "6", "--shape", "6", "--no-scaling",
                       "--readme", str(readme)]) == 2
    assert "bench" in capsys.readouterr().err


def test_bench_scale_readme_block(tmp_path, capsys):
    """make bench-scale writes what it printed into the README's bench-scale block."""
    from cg import bench_scale
    readme = tmp_path / "README.md"
    readme.write_text("<!-- bench-scale:start -->\nold\n<!-- bench-scale:end -->\n")
    assert bench_scale.main(["--frames", "3", "--sizes", "6,8", "--readme", str(readme)]) == 0
    printed = capsys.readouterr().out
    body = readme.read_text().split("<!-- bench-scale:start -->\n")[1]
    assert body.startswith("Written by `make bench-scale` (code `") and "old" not in body
    lines = [ln for ln in printed.splitlines() if ln.startswith(("3-frame series", "frame n ="))]
    assert len(lines) == 4 and all(ln in body for ln in lines)
    readme.write_text("# none\n")
    assert bench_scale.main(["--frames", "3", "--sizes", "6", "--readme", str(readme)]) == 2
    assert "bench-scale: " in capsys.readouterr().err
