"""Species (cg.species, cg fields --types/--types-contacts/--per-type) on real LIGGGHTS dumps
whose atom types are set by radius (0.012 → 1, 0.017 → 2, 0.020 → 3)."""
import json
from pathlib import Path

import numpy as np
import pytest

import cg
from cg import io
from cg.frame import FrameError
from cg.kernel import Gaussian
from cg.species import CROSS_WALL_ID, parse_types, select_types

DATA = Path(__file__).parent / "data" / "liggghts" / "iso_random_small" / "post"
RADIUS_TYPE = {0.012: 1, 0.017: 2, 0.02: 3}


def _typed_dumps(tmp):
    """Copies of the two frames with the type column set from the radius."""
    for name in ("contacts", "wallcontacts"):
        for p in DATA.glob(f"{name}.*.dump"):
            (tmp / p.name).write_text(p.read_text())
    for p in DATA.glob("part.*.dump"):
        lines = p.read_text().splitlines()
        h = next(i for i, l in enumerate(lines) if l.startswith("ITEM: ATOMS"))
        cols = lines[h].split()[2:]
        it, ir = cols.index("type"), cols.index("radius")
        for k in range(h + 1, len(lines)):
            v = lines[k].split()
            v[it] = str(RADIUS_TYPE[round(float(v[ir]), 3)])
            lines[k] = " ".join(v)
        (tmp / p.name).write_text("\n".join(lines) + "\n")
    return tmp


@pytest.fixture(scope="module")
def typed(tmp_path_factory):
    return _typed_dumps(tmp_path_factory.mktemp("typed"))


def _frame(d, k=1):
    frames = list(io.iter_frames(str(d / "part.*.dump"), str(d / "contacts.*.dump"),
                                 str(d / "wallcontacts.*.dump"), dt=5e-5))
    return frames[k], frames[0]


def test_parse_types():
    assert parse_types("2, 1,2") == (1, 2) and parse_types([3]) == (3,)
    for bad in ("", "a", "-1", "1.5"):
        with pytest.raises(ValueError, match="types must"):
            parse_types(bad)


def test_species_add_up_to_the_mixture(typed):
    """contacts='any': ρ, momentum and contact stress of type 1 plus types 2, 3 are the
    mixture's (the cross contacts split at their contact point); 'both' drops them."""
    fr, ref = _frame(typed)
    grid = cg.Grid.box(fr.bounds(), 0.02, pad=0.05)
    k = Gaussian(0.03)
    names = ["density", "momentum", "contact_stress"]
    mix = cg.coarse_grain(fr, grid, k, fields=names)
    a, b = select_types(fr, [1], "any"), select_types(fr, "2,3", "any")
    assert a.n_particles + b.n_particles == fr.n_particles
    fa, fb = (cg.coarse_grain(s, grid, k, fields=names) for s in (a, b))
    t = fr.meta["atom_types"]
    cross = np.sum((t[fr.pair_i] == 1) != (t[fr.pair_j] == 1))
    assert cross > 20
    assert np.sum(a.wall_id == CROSS_WALL_ID) == cross == np.sum(b.wall_id == CROSS_WALL_ID)
    for name in names:
        scale = np.abs(mix[name]).max()
        np.testing.assert_allclose(fa[name] + fb[name], mix[name], rtol=0, atol=1e-10 * scale)
        assert np.abs(fa[name]).max() > 0.05 * scale and np.abs(fb[name]).max() > 0.05 * scale
    # without dumped contact points the split is at the branch midpoint: still exact
    import dataclasses
    nopt = dataclasses.replace(fr, pair_point=None)
    sa, sb = (cg.coarse_grain(select_types(nopt, ty, "any"), grid, k, fields=["contact_stress"])
              for ty in ([1], [2, 3]))
    np.testing.assert_allclose(sa["contact_stress"] + sb["contact_stress"], mix["contact_stress"],
                               rtol=0, atol=1e-10 * np.abs(mix["contact_stress"]).max())
    both = select_types(fr, [1], "both")
    assert both.n_contacts == np.sum((t[fr.pair_i] == 1) & (t[fr.pair_j] == 1))
    assert not np.any(both.wall_id == CROSS_WALL_ID)
    fs = cg.coarse_grain(both, grid, k, fields=["contact_stress"])
    assert np.abs(fs["contact_stress"] - fa["contact_stress"]).max() > 1e-3 * np.abs(mix["contact_stress"]).max()
    # displacements still match the whole reference by id; per-particle meta follows
    np.testing.assert_array_equal(a.displacements(ref), fr.displacements(ref)[t == 1])
    assert np.all(a.meta["atom_types"] == 1) and a.meta["types"] == [1]


def test_species_errors(typed):
    fr, _ = _frame(typed)
    with pytest.raises(FrameError, match=r"no particle of type 7 \(types present: 1, 2, 3\)"):
        select_types(fr, [7])
    with pytest.raises(ValueError, match="types contacts must be"):
        select_types(fr, [1], "either")
    bare = cg.Frame(positions=fr.positions, velocities=fr.velocities, radii=fr.radii,
                    masses=fr.masses, source="bare.dump")
    with pytest.raises(FrameError, match=r"bare\.dump: the frame has no particle types"):
        select_types(bare, [1])


def _run(out, d, *extra):
    from cg.cli import main

    return main(["fields", "--particles", str(d / "part.*.dump"), "--contacts",
                 str(d / "contacts.*.dump"), "--walls", str(d / "wallcontacts.*.dump"),
                 "--dt", "5e-5", "-q", "--fields", "density,stress", "-o", str(out), *extra])


def test_cli_types_and_per_type(typed, tmp_path, capsys):
    from cg.vtk import read_npz

    assert _run(tmp_path / "all", typed) == 0
    assert _run(tmp_path / "t", typed, "--types", "2,3", "--types-contacts", "any", "--per-type") == 0
    _, mix, _ = read_npz(tmp_path / "all" / "cg_00001.npz")
    _, f, meta = read_npz(tmp_path / "t" / "cg_00001.npz")
    assert meta["types"] == [2, 3] and meta["types_contacts"] == "any" and meta["per_type"] == [2, 3]
    run = json.loads((tmp_path / "t" / "run.json").read_text())
    assert run["options"]["types"] == [2, 3] and run["options"]["per_type"] is True
    assert "density_type1" not in f
    np.testing.assert_allclose(f["density_type2"] + f["density_type3"], f["density"],
                               atol=1e-12 * f["density"].max())
    assert 0.3 * mix["density"].max() < f["density"].max() < mix["density"].max()
    capsys.readouterr()
    assert _run(tmp_path / "x", typed, "--types-contacts", "any") == 2
    assert "--types-contacts: needs --types" in capsys.readouterr().err
    assert _run(tmp_path / "y", DATA, "--types", "2") == 2
    err = capsys.readouterr().err
    assert "no particle of type 2" in err and err.count("error") == 1


def test_per_type_and_std_fields_keep_their_units_in_netcdf():
    pytest.importorskip("xarray")
    from cg.netcdf import to_xarray

    g = cg.Grid([0, 0, 0], 1.0, (2, 2, 2))
    one = np.ones((2, 2, 2))
    ds = to_xarray(g, {"density_type2": one, "density_std": one, "stress_type1": np.ones((2, 2, 2, 3, 3)),
                       "density_stderr": one}, {"kernel": "gaussian"})
    assert ds["density_type2"].attrs["units"] == "kg m-3" and ds["density_std"].attrs["units"] == "kg m-3"
    assert ds["stress_type1"].attrs["units"] == "Pa" and ds["density_stderr"].attrs["units"] == "kg m-3"
