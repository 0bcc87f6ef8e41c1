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
