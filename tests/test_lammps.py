"""LAMMPS granular dumps (cg.io.lammps) on a real run: sims/lammps/in.granular_small, 240
spheres with Hertz + Mindlin friction settled in a box of fix wall/gran planes
(tests/data/lammps/README.md)."""
from pathlib import Path

import numpy as np
import pytest

import cg
from cg.io import DumpError, lammps

POST = Path(__file__).parent / "data" / "lammps" / "granular_small" / "post"
PARTS, CONTS = str(POST / "part.*.dump"), str(POST / "contacts.*.dump")
WALLS = ["wz", "wx", "wy"]
G = np.array([0.0, 0.0, -9.81])


def _frames(**kw):
    return list(lammps.iter_frames(PARTS, CONTS, wall_fixes=WALLS, dt=2e-5, **kw))


def _balance(fr):
    """Per-particle residual of Newton's law: Σ pair + Σ wall + m g − dumped total force."""
    F = np.zeros((fr.n_particles, 3))
    np.add.at(F, fr.pair_i, fr.pair_force)
    np.add.at(F, fr.pair_j, -fr.pair_force)
    np.add.at(F, fr.wall_particle, fr.wall_force)
    F += fr.masses[:, None] * G
    return np.abs(F - fr.meta["atom_forces"]).max(), np.abs(fr.pair_force).max()


def test_forces_balance_with_friction_and_walls():
    """The total contact force is pair/local fx fy fz (normal) + p1 p2 p3 (tangential): with
    the walls' and gravity it gives the dumped per-atom force, to the dump's 12 digits on the
    setup frame and to the damping's half-step lag (measured 5e-5 N of 9 N) mid-run."""
    f0, f1 = _frames()
    assert (f0.step, f1.step) == (80000, 80100) and f0.time == pytest.approx(1.6)
    assert f0.n_particles == 240 and f0.n_contacts > 400 and f0.n_wall_contacts > 50
    assert set(np.unique(f0.wall_id)) == {0, 1, 2}
    r0, fmax = _balance(f0)
    assert r0 < 1e-9 * fmax, r0
    assert _balance(f1)[0] < 2e-5 * fmax
    # without the tangential part the balance is off by the friction
    d = f0.pair_i, f0.pair_j
    normal = list(lammps.iter_frames(PARTS, CONTS, wall_fixes=WALLS, pair_columns={
        "id_i": "c_prop[1]", "id_j": "c_prop[2]", "dist": "c_pl[1]",
        "force": ["c_pl[2]", "c_pl[3]", "c_pl[4]"]}))[0]
    assert np.array_equal(normal.pair_i, d[0]) and _balance(normal)[0] > 0.1 * fmax
    # repulsive pairs, wall forces push away from the wall's contact point
    assert np.mean(np.einsum("ij,ij->i", f0.pair_force, f0.branches()) > 0) > 0.99
    away = f0.positions[f0.wall_particle] - f0.wall_point
    assert np.all(np.einsum("ij,ij->i", f0.wall_force, away) > 0)
    assert "atom_extra" not in f0.meta


def test_stress_integral_is_the_love_weber_sum_and_carries_the_weight():
    """∫σ_c dV over a grid enclosing the bed is the Love–Weber sum −Σ f⊗l over pairs and wall
    segments (the kernel integrates to 1 along each branch); its zz part is the bed's weight
    moment g Σ m z (floor contacts at z = 0) less the side walls' friction and the residual
    motion: measured 2.5 % apart."""
    fr = _frames()[0]
    k = cg.kernel.Gaussian(0.02)
    g = cg.Grid.box(fr.bounds(), 0.01, pad=0.1)
    f = cg.coarse_grain(fr, g, k, fields=["contact_stress"])
    integral = f["contact_stress"].sum((0, 1, 2)) * np.prod(g.spacing)
    lw = -(np.einsum("ki,kj->ij", fr.pair_force, fr.branches())
           + np.einsum("ki,kj->ij", fr.wall_force, fr.positions[fr.wall_particle] - fr.wall_point))
    np.testing.assert_allclose(integral, lw, rtol=2e-3, atol=2e-3 * np.abs(lw).max())
    W = np.sum(fr.masses * 9.81 * fr.positions[:, 2])
    assert -lw[2, 2] == pytest.approx(W, rel=0.05)


def test_cli_engine_lammps(tmp_path):
    from cg.cli import main
    from cg.vtk import read_npz

    assert main(["fields", "--engine", "lammps", "--particles", PARTS, "--contacts", CONTS,
                 "--wall-fixes", "wz,wx,wy", "--dt", "2e-5", "-q", "--fields", "density,stress",
                 "--grid", "box", "-o", str(tmp_path)]) == 0
    _, f, meta = read_npz(tmp_path / "cg_00000.npz")
    assert np.nanmax(f["density"]) > 500 and np.nanmin(np.trace(f["stress"], axis1=-2, axis2=-1)) < 0


def test_errors_name_the_file(tmp_path):
    with pytest.raises(DumpError, match=r"wall fix 'wq': missing column 'f_wq\[1\]'"):
        list(lammps.iter_frames(PARTS, CONTS, wall_fixes=["wq"]))
    lines = (POST / "contacts.80000.dump").read_text().splitlines()
    h = next(i for i, l in enumerate(lines) if l.startswith("ITEM: ENTRIES"))
    rows = lines[h + 1:]
    v = rows[3].split()
    v[1] = "99999"
    rows[3] = " ".join(v)
    (tmp_path / "contacts.80000.dump").write_text("\n".join(lines[:h + 1] + rows) + "\n")
    with pytest.raises(DumpError, match=r"contacts\.80000\.dump: line 13: patom1 99999 is not in "
                                        r"the particle dump .*part\.80000\.dump \(step 80000\)"):
        next(lammps.iter_frames(str(POST / "part.80000.dump"), str(tmp_path / "contacts.80000.dump")))
    with pytest.raises(DumpError, match="not from a file"):
        next(lammps.iter_frames(PARTS, CONTS, "walls.dump"))


def test_cli_reader_options_errors(tmp_path, capsys):
    from cg.cli import main

    base = ["fields", "--particles", PARTS, "--contacts", CONTS, "--dt", "2e-5", "-q",
            "-o", str(tmp_path / "o")]
    assert main(base + ["--wall-fixes", "wz"]) == 2            # engine guessed: liggghts
    assert "--wall-fixes: for --engine lammps" in capsys.readouterr().err
    assert main(base + ["--engine", "lammps", "--pair-columns", "id_i=c_prop[1],fx=c_pl[2]"]) == 2
    assert "missing id_j, fy, fz" in capsys.readouterr().err
    cols = "id_i=c_prop[1],id_j=c_prop[2],dist=c_pl[1],fx=c_pl[2],fy=c_pl[3],fz=c_pl[4]"
    assert main(base + ["--engine", "lammps", "--pair-columns", cols, "--fields", "density"]) == 0
    import json
    run = json.loads((tmp_path / "o" / "run.json").read_text())
    assert run["reader_options"]["pair_columns"]["force"] == ["c_pl[2]", "c_pl[3]", "c_pl[4]"]


def test_contact_frames_of_other_steps_are_skipped_unparsed(tmp_path):
    """steps=[80100] reads the second contact frame only: a first one with a broken row does
    not stop it (and is reported when asked for)."""
    for p in POST.glob("*.dump"):
        (tmp_path / p.name).write_text(p.read_text())
    bad = tmp_path / "contacts.80000.dump"
    lines = bad.read_text().splitlines()
    lines[12] = "1 2 oops"
    bad.write_text("\n".join(lines) + "\n")
    parts, conts = str(tmp_path / "part.*.dump"), str(tmp_path / "contacts.*.dump")
    fr, = lammps.iter_frames(parts, conts, steps=[80100])
    assert fr.step == 80100 and fr.n_contacts > 400
    with pytest.raises(DumpError, match=r"contacts\.80000\.dump: line 13"):
        list(lammps.iter_frames(parts, conts, steps=[80000]))
