"""Tests of cg.io (LIGGGHTS dump custom / dump local / fix print readers)."""
from __future__ import annotations

import gzip
import re
import time
import types
from pathlib import Path

import numpy as np
import pytest

from cg.frame import Frame
from cg.io import (
    DumpError, KNOWN_PAIR_LAYOUTS, KNOWN_WALL_LAYOUTS, PAIR_KEYWORDS, WALL_KEYWORDS,
    contact_layout, expand_paths, info, iter_frames, list_steps,
    read_dump_custom, read_dump_local, read_frame, read_wall_log,
)

PART_COLS = "id type x y z vx vy vz radius mass fx fy fz".split()
PAIR_KW = ["pos", "id", "force", "contactPoint"]        # 15 columns (the sims/ choice)
WALL_KW = ["pos", "id", "force"]                         # 12 columns


# ----------------------------------------------------------------------------------------
# writers of synthetic dumps
# ----------------------------------------------------------------------------------------

def _fmt(v):
    if isinstance(v, str):
        return v
    if float(v).is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(float(v))


def write_custom(path, frames, columns=PART_COLS, boundary=("ff", "ff", "ff"),
                 box=((-1, 1), (-1, 1), (-1, 1)), gz=False):
    """frames: list of (step, rows) with rows a list of row lists (or 2-D array)."""
    out = []
    for step, rows in frames:
        out.append(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{len(rows)}\n"
                   f"ITEM: BOX BOUNDS {' '.join(boundary)}\n")
        out += [f"{lo} {hi}\n" for lo, hi in box]
        out.append("ITEM: ATOMS " + " ".join(columns) + " \n")
        out += [" ".join(_fmt(v) for v in r) + " \n" for r in rows]
    text = "".join(out)
    path = Path(path)
    if gz:
        with gzip.open(path, "wt") as fh:
            fh.write(text)
    else:
        path.write_text(text)
    return path


def write_local(path, frames, ncol=None, label="ENTRIES", compute="c_cpl",
                boundary=("ff", "ff", "ff"), box=((-1, 1), (-1, 1), (-1, 1)), gz=False,
                columns=None):
    out = []
    for step, rows in frames:
        rows = [list(r) for r in rows]
        n = ncol if ncol is not None else (len(rows[0]) if rows else 0)
        cols = columns or [f"{compute}[{k + 1}]" for k in range(n)]
        out.append(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF {label}\n{len(rows)}\n"
                   f"ITEM: BOX BOUNDS {' '.join(boundary)}\n")
        out += [f"{lo} {hi}\n" for lo, hi in box]
        out.append(f"ITEM: {label} " + " ".join(cols) + " \n")
        out += [" ".join(_fmt(v) for v in r) + " \n" for r in rows]
    text = "".join(out)
    path = Path(path)
    if gz:
        with gzip.open(path, "wt") as fh:
            fh.write(text)
    else:
        path.write_text(text)
    return path


def scene(step=1000, periodic_x=False):
    """Four spheres in contact in a row along x (ids 10, 20, 30, 40), one wall contact."""
    ids = np.array([10, 20, 30, 40])
    r = np.array([0.1, 0.1, 0.15, 0.1])
    X = np.array([[-0.5, 0.0, 0.0], [-0.31, 0.0, 0.0], [-0.07, 0.0, 0.0], [0.17, 0.0, 0.0]])
    V = np.arange(12, dtype=float).reshape(4, 3) * 0.01
    m = 2000 * 4 / 3 * np.pi * r ** 3
    pairs = [(0, 1), (1, 2), (2, 3)]
    if periodic_x:
        # box [-1, 1] periodic in x: particle 40 moved to x = 0.93, touching 10 at -0.5?  no:
        # put 10 at -0.95 and a new neighbour across the boundary at 0.86 (gap 2-1.81=0.19)
        X[0, 0] = -0.95
        X[3, 0] = 0.86
        pairs = [(0, 3), (1, 2)]
    rows_p = []
    for a, b in pairs:
        xi, xj = X[a].copy(), X[b].copy()
        d = xi - xj
        per = 0
        if periodic_x and abs(d[0]) > 1.0:
            per = 1
            xj_img = xj.copy()
            xj_img[0] += 2.0 * np.round(d[0] / 2.0)
        else:
            xj_img = xj
        l = xi - xj_img
        nrm = l / np.linalg.norm(l)
        f = 5.0 * nrm + np.array([0.0, 0.3, 0.0])          # repulsive + tangential
        cp = (xi * r[b] + xj_img * r[a]) / (r[a] + r[b])
        rows_p.append([*xi, *xj, ids[a], ids[b], per, *f, *cp])
    rows_w = [[-0.6, 0.0, 0.0, *X[0], 3, 7, ids[0], 2.0, 0.0, 0.0]]
    F = np.zeros((4, 3))
    for row, (a, b) in zip(rows_p, pairs):
        F[a] += row[9:12]
        F[b] -= row[9:12]
    F[0] += rows_w[0][9:12]
    rows = [[ids[k], 1, *X[k], *V[k], r[k], m[k], *F[k]] for k in range(4)]
    return types.SimpleNamespace(step=step, ids=ids, X=X, V=V, r=r, m=m, F=F, pairs=pairs,
                                 rows=rows, rows_p=rows_p, rows_w=rows_w)


def write_scene(tmp_path, step=1000, **kw):
    s = scene(step, **kw)
    bnd = ("pp", "ff", "ff") if kw.get("periodic_x") else ("ff", "ff", "ff")
    p = write_custom(tmp_path / f"part.{step}.dump", [(step, s.rows)], boundary=bnd)
    c = write_local(tmp_path / f"contacts.{step}.dump", [(step, s.rows_p)], ncol=15,
                    label="CONTACTS", boundary=bnd)
    w = write_local(tmp_path / f"wall.{step}.dump", [(step, s.rows_w)], ncol=12,
                    compute="c_cwl", boundary=bnd)
    return s, p, c, w


def expect_error(path, fn, *args, match=None, **kw):
    """Exactly one DumpError whose message starts with the file path (and matches)."""
    with pytest.raises(DumpError) as ei:
        fn(*args, **kw)
    msg = str(ei.value)
    assert msg.startswith(str(path)), msg
    if match:
        assert re.search(match, msg, re.I), msg
    return msg


# ----------------------------------------------------------------------------------------
# dump custom
# ----------------------------------------------------------------------------------------

def test_read_particles(tmp_path):
    s, p, _, _ = write_scene(tmp_path)
    f = read_frame(p)
    assert isinstance(f, Frame)
    assert f.step == 1000 and f.time == 1000.0 and f.meta["time_is_step"] is True
    np.testing.assert_array_equal(f.ids, s.ids)
    np.testing.assert_allclose(f.positions, s.X)
    np.testing.assert_allclose(f.velocities, s.V)
    np.testing.assert_allclose(f.radii, s.r)
    np.testing.assert_allclose(f.masses, s.m)
    np.testing.assert_allclose(f.meta["atom_forces"], s.F)
    np.testing.assert_array_equal(f.meta["atom_types"], 1)
    assert f.meta["velocities_missing"] is False
    np.testing.assert_allclose(f.box, [[-1, 1]] * 3)
    assert f.periodic == (False, False, False)
    assert f.source == str(p)
    assert f.n_contacts == 0 and f.n_wall_contacts == 0
    f2 = read_frame(p, dt=2e-5)
    assert f2.time == pytest.approx(1000 * 2e-5) and f2.meta["time_is_step"] is False


def test_column_order_independence(tmp_path):
    s = scene()
    a = read_frame(write_custom(tmp_path / "a.dump", [(5, s.rows)]))
    perm = [9, 4, 0, 12, 2, 8, 7, 1, 3, 11, 5, 10, 6]
    cols = [PART_COLS[k] for k in perm]
    rows = [[r[k] for k in perm] for r in s.rows]
    b = read_frame(write_custom(tmp_path / "b.dump", [(5, rows)], columns=cols))
    for name in ("ids", "positions", "velocities", "radii", "masses"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.meta["atom_forces"], b.meta["atom_forces"])


def test_gzip_transparent(tmp_path):
    s = scene()
    plain = read_frame(write_custom(tmp_path / "p.dump", [(7, s.rows)]))
    gz = read_frame(write_custom(tmp_path / "p.dump.gz", [(7, s.rows)], gz=True))
    np.testing.assert_array_equal(plain.positions, gz.positions)
    # content decides, not the name
    odd = read_frame(write_custom(tmp_path / "p_gz.dump", [(7, s.rows)], gz=True))
    np.testing.assert_array_equal(plain.positions, odd.positions)
    assert list_steps(tmp_path / "p.dump.gz") == [7]


def test_gzip_contacts_too(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "p.dump.gz", [(7, s.rows)], gz=True)
    c = write_local(tmp_path / "c.dump.gz", [(7, s.rows_p)], ncol=15, gz=True)
    f = read_frame(p, c)
    assert f.n_contacts == 3


def test_multi_frame_file(tmp_path):
    s = scene()
    frames = [(st, [[r[0], r[1], r[2] + 0.001 * k, *r[3:]] for r in s.rows])
              for k, st in enumerate((0, 500, 1000))]
    p = write_custom(tmp_path / "all.dump", frames)
    c = write_local(tmp_path / "allc.dump", [(st, s.rows_p) for st in (0, 500, 1000)], ncol=15)
    assert list_steps(p) == [0, 500, 1000]
    got = list(iter_frames(str(p), str(c)))
    assert [f.step for f in got] == [0, 500, 1000]
    assert [f.positions[0, 0] for f in got] == pytest.approx([-0.5, -0.499, -0.498])
    assert all(f.n_contacts == 3 for f in got)
    f = read_frame(p, c, step=500)
    assert f.step == 500 and f.positions[0, 0] == pytest.approx(-0.499)
    snaps = read_dump_custom(p)
    assert [sn.step for sn in snaps] == [0, 500, 1000] and snaps[1].n == 4
    assert snaps[0].column("radius").tolist() == list(s.r)


def test_numeric_step_sort(tmp_path):
    s = scene()
    for st in (10000, 1000, 2000, 100000):
        write_custom(tmp_path / f"part.{st}.dump", [(st, s.rows)])
    paths = expand_paths(str(tmp_path / "part.*.dump"))
    assert [Path(p).name for p in paths] == ["part.1000.dump", "part.2000.dump",
                                            "part.10000.dump", "part.100000.dump"]
    assert list_steps(str(tmp_path / "part.*.dump")) == [1000, 2000, 10000, 100000]
    assert [f.step for f in iter_frames(str(tmp_path / "part.*.dump"))] == [1000, 2000, 10000,
                                                                             100000]
    # explicit lists are sorted the same way
    lst = [tmp_path / "part.10000.dump", tmp_path / "part.1000.dump"]
    assert [f.step for f in iter_frames(lst)] == [1000, 10000]


def test_iter_frames_steps_every_and_laziness(tmp_path):
    s = scene()
    for st in range(0, 1000, 100):
        write_custom(tmp_path / f"part.{st}.dump", [(st, s.rows)])
        write_local(tmp_path / f"cont.{st}.dump", [(st, s.rows_p)], ncol=15)
    it = iter_frames(str(tmp_path / "part.*.dump"), str(tmp_path / "cont.*.dump"))
    assert iter(it) is it and not isinstance(it, list)
    assert next(it).step == 0
    it.close()
    got = [f.step for f in iter_frames(str(tmp_path / "part.*.dump"), every=3)]
    assert got == [0, 300, 600, 900]
    got = [f.step for f in iter_frames(str(tmp_path / "part.*.dump"),
                                       str(tmp_path / "cont.*.dump"), steps=[200, 700])]
    assert got == [200, 700]
    with pytest.raises(DumpError, match="no particle frame at TIMESTEP 250"):
        list(iter_frames(str(tmp_path / "part.*.dump"), steps=[200, 250]))


def test_scaled_coordinates(tmp_path):
    s = scene()
    box = ((-2.0, 2.0), (0.0, 1.0), (-1.0, 3.0))
    lo, hi = np.array(box).T
    cols = ["id", "xs", "ys", "zs", "radius", "mass"]
    X = np.array([[-1.0, 0.25, 2.0], [1.5, 0.75, -0.5]])
    S = (X - lo) / (hi - lo)
    rows = [[1, *S[0], 0.1, 1.0], [2, *S[1], 0.1, 1.0]]
    f = read_frame(write_custom(tmp_path / "s.dump", [(1, rows)], columns=cols, box=box))
    np.testing.assert_allclose(f.positions, X)
    assert f.meta["coordinates"] == "xs"


def test_unwrapped_coordinates_accepted(tmp_path):
    cols = ["id", "xu", "yu", "zu", "radius", "mass"]
    f = read_frame(write_custom(tmp_path / "u.dump", [(1, [[1, 3.5, 0, 0, 0.1, 1.0]])],
                                columns=cols))
    assert f.positions[0, 0] == 3.5 and f.meta["coordinates"] == "xu"


def test_velocities_default_zero_and_mass_from_density(tmp_path):
    cols = ["id", "x", "y", "z", "radius", "density"]
    f = read_frame(write_custom(tmp_path / "d.dump", [(1, [[1, 0, 0, 0, 0.5, 3000.0]])],
                                columns=cols))
    assert f.meta["velocities_missing"] is True and f.meta["mass_from_density"] is True
    np.testing.assert_array_equal(f.velocities, 0.0)
    assert f.masses[0] == pytest.approx(3000 * 4 / 3 * np.pi * 0.125)


def test_blank_lines_and_empty_frame(tmp_path):
    p = tmp_path / "e.dump"
    p.write_text("ITEM: TIMESTEP\n3\nITEM: NUMBER OF ATOMS\n0\nITEM: BOX BOUNDS ff ff ff\n"
                 "0 1\n0 1\n0 1\nITEM: ATOMS id x y z radius mass\n\n")
    f = read_frame(p)
    assert f.n_particles == 0 and f.step == 3


# ----------------------------------------------------------------------------------------
# contacts
# ----------------------------------------------------------------------------------------

def test_contacts_and_walls(tmp_path):
    s, p, c, w = write_scene(tmp_path)
    f = read_frame(p, c, w, pair_keywords=PAIR_KW, wall_keywords=WALL_KW)
    assert f.source == f"{p}, {c}, {w}"
    np.testing.assert_array_equal(f.pair_i, [a for a, _ in s.pairs])
    np.testing.assert_array_equal(f.pair_j, [b for _, b in s.pairs])
    np.testing.assert_allclose(f.pair_force, np.array(s.rows_p)[:, 9:12])
    np.testing.assert_allclose(f.pair_point, np.array(s.rows_p)[:, 12:15])
    assert f.pair_branch is None
    assert f.meta["pair_point_source"] == "dump"
    np.testing.assert_array_equal(f.wall_particle, [0])
    np.testing.assert_array_equal(f.wall_id, [3])
    np.testing.assert_array_equal(f.meta["wall_triangle"], [7])
    np.testing.assert_allclose(f.wall_force, [[2.0, 0, 0]])
    np.testing.assert_allclose(f.wall_point, [[-0.6, 0, 0]])
    # force balance and repulsive sign
    F = np.zeros((4, 3))
    np.add.at(F, f.pair_i, f.pair_force)
    np.add.at(F, f.pair_j, -f.pair_force)
    np.add.at(F, f.wall_particle, f.wall_force)
    np.testing.assert_allclose(F, f.meta["atom_forces"], atol=1e-12)
    assert (np.einsum("ij,ij->i", f.pair_force, f.branches()) > 0).all()
    # inferred layouts give the same frame
    g = read_frame(p, c, w)
    assert g.meta["pair_keywords"] == tuple(PAIR_KW) and g.meta["pair_keywords_inferred"]
    np.testing.assert_array_equal(g.pair_point, f.pair_point)


def test_keyword_order_irrelevant(tmp_path):
    s, p, c, w = write_scene(tmp_path)
    a = read_frame(p, c, w, pair_keywords="contactPoint force id pos",
                   wall_keywords=["force", "pos", "id"])
    b = read_frame(p, c, w, pair_keywords=PAIR_KW, wall_keywords=WALL_KW)
    np.testing.assert_array_equal(a.pair_force, b.pair_force)
    np.testing.assert_array_equal(a.wall_point, b.wall_point)


def test_contact_point_from_radii_when_absent(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(1000, s.rows)])
    rows = [r[6:12] for r in s.rows_p]                       # 'id force' only: 6 columns
    c = write_local(tmp_path / "c.dump", [(1000, rows)], ncol=6)
    f = read_frame(p, c)
    assert f.meta["pair_keywords"] == ("id", "force")
    assert f.meta["pair_point_source"].startswith("radius-weighted")
    np.testing.assert_allclose(f.pair_point, np.array(s.rows_p)[:, 12:15], atol=1e-12)


def test_periodic_minimum_image_branch(tmp_path):
    s, p, c, w = write_scene(tmp_path, periodic_x=True)
    f = read_frame(p, c, w)
    assert f.periodic == (True, False, False)
    assert f.meta["pair_periodic"].tolist() == [True, False]
    assert f.pair_branch is not None
    # 10 at x=-0.95, 40 at x=0.86: minimum-image branch X_10 - X_40 = +0.19 (not -1.81)
    np.testing.assert_allclose(f.pair_branch[0], [0.19, 0, 0], atol=1e-12)
    np.testing.assert_allclose(f.pair_branch[1], s.X[1] - s.X[2], atol=1e-12)
    assert (np.einsum("ij,ij->i", f.pair_force, f.branches()) > 0).all()
    # the contact point x = -0.95 - 0.19 / 2 = -1.045 is outside the box: wrapped to 0.955
    assert -1 <= f.pair_point[0, 0] <= 1
    np.testing.assert_allclose(f.pair_point[0, 0], 0.955, atol=1e-12)
    g = read_frame(p, walls=w)
    assert g.n_contacts == 0 and g.pair_branch is None and g.n_wall_contacts == 1
    # a wall-contact file given as pair contacts does not fit (mesh index 3 as periodic flag)
    expect_error(w, read_frame, p, w, match="periodic-flag")
    # displacement helper of Frame agrees on the periodic image
    assert f.displacements(f).max() == 0


def test_layout_widths_documented():
    # engine-notes examples: 28 and 22 pair columns, 18 wall columns; LIGGGHTS default 25
    assert contact_layout("pair", "pos vel id force force_normal force_tangential delta "
                                  "contactPoint").width == 28
    assert contact_layout("pair", "pos vel id force delta contactPoint").width == 22
    assert contact_layout("pair", "pos vel id force torque history contactArea").width == 25
    assert contact_layout("wall", "pos vel id force").width == 18
    assert contact_layout("pair", PAIR_KW).width == 15
    assert contact_layout("wall", WALL_KW).width == 12
    # checked on LIGGGHTS 3.8.0 output: these 10 keywords -> 32 columns in this order
    L = contact_layout("pair", "contactPoint delta force_tangential force id vel pos torque "
                               "contactArea force_normal")
    assert L.width == 32
    assert L.fields["id_i"] == (12, 13) and L.fields["force"] == (15, 18)
    assert L.fields["force_normal"] == (18, 21) and L.fields["torque"] == (24, 27)
    assert L.fields["contactArea"] == (27, 28) and L.fields["delta"] == (28, 29)
    assert L.fields["contactPoint"] == (29, 32)
    W = contact_layout("wall", "force delta id vel pos force_normal")
    assert W.width == 22 and W.fields["id"] == (14, 15) and W.fields["delta"] == (21, 22)
    assert W.fields["point"] == (0, 3) and W.fields["pos"] == (3, 6)
    assert sum(PAIR_KEYWORDS[k] for k in ("pos", "id", "force")) == 12
    assert WALL_KEYWORDS["id"] == 3
    assert contact_layout("pair", "history:5 id force").width == 11
    for known in KNOWN_PAIR_LAYOUTS + KNOWN_WALL_LAYOUTS:
        assert "id" in known and "force" in known
    with pytest.raises(ValueError):
        contact_layout("pair", "id force bogus")


def test_inference_resolves_equal_widths_from_data(tmp_path):
    # 21 columns: 'pos vel id force contactPoint' vs 'pos id force force_normal
    # force_tangential contactPoint' -- the id columns (integers, particle ids) decide
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(1000, s.rows)])
    rows = []
    for r in s.rows_p:
        rows.append([*r[0:6], 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, *r[6:9], *r[9:12], *r[12:15]])
    c = write_local(tmp_path / "c.dump", [(1000, rows)], ncol=21)
    f = read_frame(p, c)
    assert f.meta["pair_keywords"] == ("pos", "vel", "id", "force", "contactPoint")
    rows2 = [[*r[0:6], *r[6:9], *r[9:12], 1, 2, 3, 4, 5, 6, *r[12:15]] for r in s.rows_p]
    c2 = write_local(tmp_path / "c2.dump", [(1000, rows2)], ncol=21)
    f2 = read_frame(p, c2)
    assert "force_normal" in f2.meta["pair_keywords"]
    np.testing.assert_allclose(f2.meta["pair_extra"]["force_normal"], [[1, 2, 3]] * 3)
    # both readings plausible -> ambiguous
    rows3 = [[*r[0:6], 10, 20, 0, 1, 1, 1, 10, 20, 0, 1, 1, 1, 0, 0, 0] for r in s.rows_p]
    c3 = write_local(tmp_path / "c3.dump", [(1000, rows3)], ncol=21)
    expect_error(c3, read_frame, p, c3, match="ambiguous")
    # an empty frame of an ambiguous width is fine
    c4 = write_local(tmp_path / "c4.dump", [(1000, [])], ncol=21)
    assert read_frame(p, c4).n_contacts == 0


def test_subset_of_compute_columns(tmp_path):
    # a dump local that writes only some compute columns, named c_cpl[k]
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(1000, s.rows)])
    rows = [[r[6], r[7], r[8], r[9], r[10], r[11]] for r in s.rows_p]
    cols = [f"c_cpl[{k}]" for k in (7, 8, 9, 10, 11, 12)]
    c = write_local(tmp_path / "c.dump", [(1000, rows)], columns=cols)
    f = read_frame(p, c, pair_keywords=PAIR_KW)
    np.testing.assert_allclose(f.pair_force, np.array(s.rows_p)[:, 9:12])
    expect_error(c, read_frame, p, c, match="pair_keywords")


def test_wall_log(tmp_path):
    log = tmp_path / "walls.txt"
    log.write_text("# time step xlo_x xlo_fx\n0 0 -1.0 0.0\n0.1 500 -0.9 10.0\n"
                   "0.2 1000 -0.8 20.0\n")
    t = read_wall_log(log)
    assert list(t) == ["time", "step", "xlo_x", "xlo_fx"]
    np.testing.assert_allclose(t["xlo_fx"], [0, 10, 20])
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(700, s.rows), (1000, s.rows)])
    f = read_frame(p, wall_log=log)
    assert f.walls == {"time": 0.1, "step": 500.0, "xlo_x": -0.9, "xlo_fx": 10.0}
    assert f.meta["wall_log_step"] == 500
    got = [fr.walls["xlo_x"] for fr in iter_frames(p, wall_log=t)]
    assert got == [-0.9, -0.8]
    early = write_custom(tmp_path / "q.dump", [(-5, s.rows)])
    assert read_frame(early, wall_log=t).walls is None


def test_info(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(0, s.rows), (10, s.rows[:2])])
    d = info(p)
    assert d["kind"] == "custom" and d["frames"] == 2 and d["steps"] == [0, 10]
    assert d["first_step"] == 0 and d["last_step"] == 10 and d["atoms"] == [4, 2]
    assert d["columns"] == PART_COLS and d["box"] == [[-1, 1]] * 3
    c = write_local(tmp_path / "c.dump", [(0, s.rows_p)], ncol=15, label="CONTACTS")
    d = info(c)
    assert d["kind"] == "local" and d["entries"] == [3] and d["label"] == "CONTACTS"
    assert d["layouts"]["pair"] == ["pos id force contactPoint"]
    assert read_dump_local(c)[0].data.shape == (3, 15)
    log = tmp_path / "w.txt"
    log.write_text("# step a\n1 2\n3 4\n")
    assert info(log) == {"kind": "wall_log", "path": str(log), "columns": ["step", "a"],
                         "rows": 2, "first_step": 1, "last_step": 3}


def test_parse_speed_25k(tmp_path):
    rng = np.random.default_rng(0)
    n = 25000
    A = np.column_stack([np.arange(1, n + 1), np.ones(n), rng.uniform(-1, 1, (n, 3)),
                         rng.normal(size=(n, 3)), np.full(n, 0.01), np.full(n, 1e-3),
                         rng.normal(size=(n, 3))])
    p = tmp_path / "big.dump"
    with open(p, "w") as fh:
        fh.write(f"ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS ff ff ff\n"
                 "-1 1\n-1 1\n-1 1\nITEM: ATOMS " + " ".join(PART_COLS) + "\n")
        np.savetxt(fh, A, fmt="%d %d" + " %.10g" * 11)
    t0 = time.perf_counter()
    f = read_frame(p)
    dt = time.perf_counter() - t0
    assert f.n_particles == n
    assert dt < 1.0, f"25k-particle frame took {dt:.2f} s"


REAL_BOX = "ITEM: BOX BOUNDS pp ff ff\n-0.05 0.05\n-0.05 0.05\n-0.01 0.2\n"
# verbatim excerpts of LIGGGHTS 3.8.0 output (300 spheres settled on a mesh floor, periodic x,
# 'compute pair/gran/local contactPoint delta force_tangential force id vel pos torque
# contactArea force_normal', 'compute wall/gran/local force delta id vel pos force_normal')
REAL_PART = """\
ITEM: TIMESTEP
30000
ITEM: NUMBER OF ATOMS
5
""" + REAL_BOX + """\
ITEM: ATOMS id type x y z vx vy vz radius mass fx fy fz omegax omegay omegaz 
42 1 -0.0255481 -0.043297 0.00596249 0.00866394 -0.00950637 -0.00084774 0.006 0.00180956 0.00081396 -0.00205382 -0.00108746 1.56241 1.3882 -0.988963 
60 1 -0.0425458 -0.0400073 0.0169353 0.00455873 -0.0014079 -0.00326196 0.006 0.00180956 -0.00513342 -0.00107804 -0.00198628 -0.382396 -0.39679 -0.812321 
190 1 0.0472257 -0.0393889 0.0129579 0.00341874 -0.000325156 -0.0016322 0.005 0.0010472 -0.00136338 -5.24713e-06 -0.00242068 -0.920168 0.729738 -0.115748 
206 1 -0.0462507 -0.0450068 0.0078799 0.00424463 0.00140276 -0.00560084 0.005 0.0010472 -0.00030272 -0.000514587 -0.00113498 1.39645 0.768097 0.996563 
276 1 -0.0363961 -0.045011 0.00626606 0.00579929 0.000817143 -0.00187347 0.005 0.0010472 0.000376344 -0.000534095 -0.00150067 -0.426016 -1.62045 -1.09353 
"""
REAL_PAIRS = """\
ITEM: TIMESTEP
30000
ITEM: NUMBER OF CONTACTS
3
""" + REAL_BOX + "ITEM: CONTACTS " + " ".join(f"c_cpl[{k}]" for k in range(1, 33)) + """ 
-0.0462507 -0.0450068 0.0078799 -0.0363961 -0.045011 0.00626606 0.00424463 0.00140276 -0.00560084 0.00579929 0.000817143 -0.00187347 206 276 0 -0.0187888 0.00172563 0.00209125 -0.0186323 8.00222e-06 0.00305132 -0.00015649 0.00171763 -0.000960078 1.38802e-06 4.85685e-06 8.46293e-06 2.22239e-07 1.41582e-05 -0.0413234 -0.0450089 0.00707298 
-0.0462507 -0.0450068 0.0078799 0.0472257 -0.0393889 0.0129579 0.00424463 0.00140276 -0.00560084 0.00342525 -0.000325131 -0.00162064 206 190 1 0.00130213 -0.00126889 -0.00279801 0.00194794 -0.00167751 -0.00151627 -0.000645808 0.000408624 -0.00128174 -4.63787e-06 -5.82048e-06 4.81212e-07 7.47696e-08 4.76112e-06 -0.0495125 -0.0421978 0.0104189 
-0.0462507 -0.0450068 0.0078799 -0.0425458 -0.0400073 0.0169353 0.00424463 0.00140276 -0.00560084 0.00455873 -0.0014079 -0.00326196 206 60 0 -0.011681 -0.0101087 -0.00992778 -0.00563812 -0.00760833 -0.0137806 -0.00604287 -0.00250039 0.00385282 1.90451e-05 -3.13576e-05 9.52063e-06 2.17323e-07 1.26898e-05 -0.0445666 -0.0427343 0.011996 
"""
REAL_WALL = """\
ITEM: TIMESTEP
30000
ITEM: NUMBER OF ENTRIES
1
""" + REAL_BOX + "ITEM: ENTRIES " + " ".join(f"c_cwl[{k}]" for k in range(1, 23)) + """ 
-0.0255481 -0.043297 0 -0.0255481 -0.043297 0.00596249 0 0 0 0.00866394 -0.00950637 -0.00084774 0 0 42 -0.0200378 0.0239858 0.132054 -0 -0 0.132054 3.75075e-05 
"""


def test_real_32_column_layout_excerpt(tmp_path):
    p, c, w = tmp_path / "part.dump", tmp_path / "pairs.dump", tmp_path / "wall.dump"
    p.write_text(REAL_PART)
    c.write_text(REAL_PAIRS)
    w.write_text(REAL_WALL)
    kw_pair = "contactPoint delta force_tangential force id vel pos torque contactArea force_normal"
    kw_wall = "force delta id vel pos force_normal"
    expect_error(c, read_frame, p, c, match="32 columns fit no known")
    f = read_frame(p, c, w, pair_keywords=kw_pair, wall_keywords=kw_wall)
    ex = f.meta["pair_extra"]
    np.testing.assert_allclose(ex["pos_i"], f.positions[f.pair_i], atol=1e-9)
    np.testing.assert_allclose(ex["vel_i"], f.velocities[f.pair_i], atol=1e-9)
    np.testing.assert_allclose(ex["force_normal"] + ex["force_tangential"], f.pair_force,
                               atol=1e-7)            # 6-digit %g output
    assert f.meta["pair_periodic"].tolist() == [False, True, False]
    b = f.branches()
    assert 0 < b[1, 0] < 0.01                            # minimum image across x = +-0.05
    ri, rj = f.radii[f.pair_i], f.radii[f.pair_j]
    np.testing.assert_allclose(ri + rj - np.linalg.norm(b, axis=1), ex["delta"], atol=1e-7)
    cp = f.positions[f.pair_i] - (ri / (ri + rj))[:, None] * b
    np.testing.assert_allclose(cp, f.pair_point, atol=1e-7)
    assert (np.einsum("ij,ij->i", f.pair_force, b) > 0).all()
    # the normal part is along x_i - x_j
    nrm = b / np.linalg.norm(b, axis=1)[:, None]
    np.testing.assert_allclose(np.cross(ex["force_normal"], nrm), 0, atol=1e-6)
    assert f.wall_particle.tolist() == [0] and f.wall_id.tolist() == [0]
    np.testing.assert_allclose(f.wall_point, [[-0.0255481, -0.043297, 0.0]])
    np.testing.assert_allclose(f.wall_force, [[-0.0200378, 0.0239858, 0.132054]])
    np.testing.assert_allclose(f.radii[0] - np.linalg.norm(f.positions[0] - f.wall_point[0]),
                               f.meta["wall_extra"]["delta"][0], atol=1e-8)


# ----------------------------------------------------------------------------------------
# error cases: exactly one DumpError naming the file
# ----------------------------------------------------------------------------------------

def test_error_truncated_frame_eof(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "t.dump", [(1, s.rows)])
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines[:-2]))
    expect_error(p, read_frame, p, match="truncated frame.*4.*2 rows")
    expect_error(p, list_steps, p, match="truncated")


def test_error_truncated_frame_next_item(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "t.dump", [(1, s.rows), (2, s.rows)])
    lines = p.read_text().splitlines(keepends=True)
    del lines[10]                                   # one atom row of the first frame
    p.write_text("".join(lines))
    expect_error(p, lambda: list(iter_frames(p)), match="truncated frame at step 1.*3 rows")


def test_error_truncated_header(tmp_path):
    p = tmp_path / "h.dump"
    p.write_text("ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n")
    expect_error(p, read_frame, p, match="truncated")


@pytest.mark.parametrize("drop,what", [("radius", "radius"), ("id", "id"), ("z", "z"),
                                       ("mass", "mass")])
def test_error_missing_column(tmp_path, drop, what):
    s = scene()
    keep = [k for k, c in enumerate(PART_COLS) if c != drop]
    p = write_custom(tmp_path / "m.dump", [(1, [[r[k] for k in keep] for r in s.rows])],
                     columns=[PART_COLS[k] for k in keep])
    expect_error(p, read_frame, p, match=f"missing column '{what}'")


def test_error_partial_velocities(tmp_path):
    s = scene()
    keep = [k for k, c in enumerate(PART_COLS) if c != "vy"]
    p = write_custom(tmp_path / "v.dump", [(1, [[r[k] for k in keep] for r in s.rows])],
                     columns=[PART_COLS[k] for k in keep])
    expect_error(p, read_frame, p, match="missing column 'vy'")


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf"])
def test_error_nan_value(tmp_path, bad):
    s = scene()
    rows = [list(r) for r in s.rows]
    rows[2][3] = bad
    p = write_custom(tmp_path / "n.dump", [(1, rows)])
    expect_error(p, read_frame, p, match=r"line 12: .*column 'y'.*non-finite")


def test_error_non_numeric(tmp_path):
    s = scene()
    rows = [list(r) for r in s.rows]
    rows[1][4] = "abc"
    p = write_custom(tmp_path / "x.dump", [(1, rows)])
    expect_error(p, read_frame, p, match=r"line 11: .*column 'z'.*non-numeric value 'abc'")


def test_error_ragged_row(tmp_path):
    s = scene()
    rows = [list(r) for r in s.rows]
    rows[3] = rows[3][:-1]
    p = write_custom(tmp_path / "r.dump", [(1, rows)])
    expect_error(p, read_frame, p, match=r"line 13: .*12 values.*13 columns")


def test_error_bad_timestep(tmp_path):
    p = tmp_path / "b.dump"
    p.write_text("ITEM: TIMESTEP\nfoo\n")
    expect_error(p, read_frame, p, match="TIMESTEP value 'foo'")


def test_error_duplicate_ids(tmp_path):
    s = scene()
    rows = [list(r) for r in s.rows]
    rows[3][0] = rows[1][0]
    p = write_custom(tmp_path / "d.dump", [(1, rows)])
    expect_error(p, read_frame, p, match=r"line 13: duplicate particle id 20 .*line 11")


def test_error_non_integer_id(tmp_path):
    s = scene()
    rows = [list(r) for r in s.rows]
    rows[0][0] = 1.5
    p = write_custom(tmp_path / "i.dump", [(1, rows)])
    expect_error(p, read_frame, p, match="particle id")


def test_error_empty_and_missing_files(tmp_path):
    e = tmp_path / "empty.dump"
    e.write_text("")
    expect_error(e, read_frame, e, match="empty file")
    b = tmp_path / "blank.dump"
    b.write_text("\n\n")
    expect_error(b, read_frame, b, match="empty file")
    m = tmp_path / "missing.dump"
    expect_error(m, read_frame, m, match="no such file")
    pat = str(tmp_path / "nothing.*.dump")
    expect_error(pat, iter_frames, pat, match="no particle files match")
    expect_error(pat, list_steps, pat, match="no dump files match")
    expect_error(e, read_wall_log, e, match="empty")
    expect_error(tmp_path, read_frame, tmp_path, match="directory")


def test_error_not_a_dump(tmp_path):
    p = tmp_path / "junk.txt"
    p.write_text("hello world\n1 2 3\n")
    expect_error(p, read_frame, p, match="not a LIGGGHTS dump")


def test_error_corrupt_gzip(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "c.dump.gz", [(1, s.rows)] * 1, gz=True)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    expect_error(p, read_frame, p, match="gzip|truncated")


def test_error_unknown_particle_id_in_contacts(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(1000, s.rows)])
    rows = [list(r) for r in s.rows_p]
    rows[1][7] = 99
    c = write_local(tmp_path / "c.dump", [(1000, rows)], ncol=15)
    msg = expect_error(c, read_frame, p, c, pair_keywords=PAIR_KW,
                       match=r"line 11: particle id 99 is not in the particle dump")
    assert str(p) in msg
    w_rows = [list(r) for r in s.rows_w]
    w_rows[0][8] = 77
    w = write_local(tmp_path / "w.dump", [(1000, w_rows)], ncol=12)
    expect_error(w, read_frame, p, walls=w, wall_keywords=WALL_KW, match="particle id 77")


def test_error_step_mismatch(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(1000, s.rows)])
    c = write_local(tmp_path / "c.dump", [(2000, s.rows_p)], ncol=15)
    msg = expect_error(c, read_frame, p, c, match="TIMESTEP 2000 does not match TIMESTEP 1000")
    assert str(p) in msg
    c2 = write_local(tmp_path / "c2.dump", [(500, s.rows_p), (2000, s.rows_p)], ncol=15)
    msg = expect_error(c2, read_frame, p, c2, match="no frame at TIMESTEP 1000")
    assert str(p) in msg and "500" in msg and "2000" in msg


def test_error_iter_frames_missing_contact_frame(tmp_path):
    s = scene()
    for st in (100, 200, 300):
        write_custom(tmp_path / f"part.{st}.dump", [(st, s.rows)])
    for st in (100, 300):
        write_local(tmp_path / f"cont.{st}.dump", [(st, s.rows_p)], ncol=15)
    it = iter_frames(str(tmp_path / "part.*.dump"), str(tmp_path / "cont.*.dump"))
    assert next(it).step == 100
    expect_error(tmp_path / "cont.300.dump", next, it,
                 match=r"no contact frame at TIMESTEP 200 of .*part\.200\.dump.*next contact "
                       "frame is TIMESTEP 300")
    for st in (100, 200):
        write_local(tmp_path / f"wc.{st}.dump", [(st, s.rows_w)], ncol=12)
    it = iter_frames(str(tmp_path / "part.*.dump"), walls=str(tmp_path / "wc.*.dump"))
    assert [next(it).step, next(it).step] == [100, 200]
    expect_error(tmp_path / "wc.200.dump", next, it, match="no wall-contact frame at TIMESTEP 300")


def test_error_steps_not_increasing(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(200, s.rows), (100, s.rows)])
    expect_error(p, lambda: list(iter_frames(p)), match="TIMESTEP 100 does not come after")


def test_error_wrong_column_count_for_layout(tmp_path):
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(1000, s.rows)])
    c = write_local(tmp_path / "c.dump", [(1000, s.rows_p)], ncol=15)
    expect_error(c, read_frame, p, c, pair_keywords=["pos", "vel", "id", "force"],
                 match="15 columns.*give 18.*wrong column count")
    rows = [r[:14] for r in s.rows_p]
    c2 = write_local(tmp_path / "c2.dump", [(1000, rows)], ncol=14)
    expect_error(c2, read_frame, p, c2, match="14 columns fit no known pair/gran/local layout")
    w = write_local(tmp_path / "w.dump", [(1000, [r + [0.0] for r in s.rows_w])], ncol=13)
    expect_error(w, read_frame, p, walls=w, match="13 columns fit no known wall/gran/local")


def test_error_layout_does_not_fit_data(tmp_path):
    # the right width but the wrong keywords: ids land on float columns
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(1000, s.rows)])
    c = write_local(tmp_path / "c.dump", [(1000, s.rows_p)], ncol=15)
    expect_error(c, read_frame, p, c, pair_keywords="id force contactPoint delta history:5",
                 match="do not fit")


def test_error_bad_keyword(tmp_path):
    s, p, c, w = write_scene(tmp_path)
    expect_error(c, read_frame, p, c, pair_keywords="pos id force bogus", match="bogus")


def test_error_wrong_file_kind(tmp_path):
    s, p, c, w = write_scene(tmp_path)
    expect_error(c, read_frame, c, match="dump local file.*expected a dump custom")
    expect_error(p, read_frame, p, p, match="dump custom file.*expected a dump local contact")


def test_error_non_positive_radius(tmp_path):
    s = scene()
    rows = [list(r) for r in s.rows]
    rows[2][8] = 0.0
    p = write_custom(tmp_path / "z.dump", [(1, rows)])
    expect_error(p, read_frame, p, match="line 12: radius")


def test_error_triclinic(tmp_path):
    p = tmp_path / "tri.dump"
    p.write_text("ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS xy xz yz pp pp pp\n"
                 "0 1 0\n0 1 0\n0 1 0\nITEM: ATOMS id x y z radius mass\n1 0.5 0.5 0.5 0.1 1\n")
    expect_error(p, read_frame, p, match="triclinic")


def test_error_wall_log(tmp_path):
    a = tmp_path / "a.txt"
    a.write_text("# step f\n1 2\n3\n")
    expect_error(a, read_wall_log, a, match=r"line 3: 1 values.*2 columns")
    b = tmp_path / "b.txt"
    b.write_text("# step f\n1 2\n\n3 nan\n")
    expect_error(b, read_wall_log, b, match=r"line 4: .*'f'.*non-finite")
    c = tmp_path / "c.txt"
    c.write_text("1 2\n3 4\n")
    expect_error(c, read_wall_log, c, match="title")
    d = tmp_path / "d.txt"
    d.write_text("# step f\n")
    expect_error(d, read_wall_log, d, match="no data rows")
    e = tmp_path / "e.txt"
    e.write_text("# a f\n1 2\n")
    s = scene()
    p = write_custom(tmp_path / "p.dump", [(1, s.rows)])
    expect_error(e, read_frame, p, wall_log=e, match="no 'step' column")


# ----------------------------------------------------------------------------------------
# real LIGGGHTS output (tests/data/liggghts/, produced by a colleague)
# ----------------------------------------------------------------------------------------

DATA = Path(__file__).parent / "data" / "liggghts"
MESH_ORDER = ("xlo", "xhi", "ylo", "yhi", "zlo", "zhi")   # sims/liggghts: wall/gran mesh order


def _real_cases():
    if not DATA.is_dir():
        return []
    return sorted(p for p in DATA.iterdir()
                  if (p / "post").is_dir() and any((p / "post").glob("part.*.dump*")))


REAL = _real_cases()
needs_real = pytest.mark.skipif(
    not REAL, reason="no real LIGGGHTS dumps under tests/data/liggghts/<case>/post/ "
                     "(they are produced by sims/liggghts; see tests/data/liggghts/README)")


def _files(case, stem):
    post = case / "post"
    plain = sorted(post.glob(f"{stem}.*.dump"))
    return [str(p) for p in plain] or [str(p) for p in sorted(post.glob(f"{stem}.*.dump.gz"))]


def _real_frames(case, **kw):
    parts, cont, wall = (_files(case, s) for s in ("part", "contacts", "wallcontacts"))
    log = case / "post" / "walls.txt"
    return iter_frames(parts, cont or None, wall or None,
                       wall_log=log if log.exists() else None, **kw)


def _case_ids(cases):
    return [c.name for c in cases]


@needs_real
@pytest.mark.parametrize("case", REAL, ids=_case_ids(REAL))
def test_real_counts_and_ids(case):
    parts, cont, wall = (_files(case, s) for s in ("part", "contacts", "wallcontacts"))
    pinfo = info(parts)
    assert pinfo["kind"] == "custom" and pinfo["frames"] >= 1
    assert list_steps(parts) == pinfo["steps"]
    if cont:
        cinfo = info(cont)
        assert cinfo["kind"] == "local" and set(pinfo["steps"]) <= set(cinfo["steps"])
    frames = 0
    raw_c = iter(read_dump_local(cont)) if cont else None
    raw_w = iter(read_dump_local(wall)) if wall else None
    for k, f in enumerate(_real_frames(case)):
        frames += 1
        assert f.step == pinfo["steps"][k]
        assert f.n_particles == pinfo["atoms"][k] > 0
        assert np.unique(f.ids).size == f.n_particles
        assert f.box is not None and f.meta["velocities_missing"] is False
        if raw_c is not None:
            rc = next(s for s in raw_c if s.step == f.step)
            assert f.n_contacts == rc.n > 0
            L = contact_layout("pair", f.meta["pair_keywords"])
            a, b = L.fields["id_i"][0], L.fields["id_j"][0]
            np.testing.assert_array_equal(f.ids[f.pair_i], rc.data[:, a].astype(int))
            np.testing.assert_array_equal(f.ids[f.pair_j], rc.data[:, b].astype(int))
            if "pos_i" in L.fields:
                lo, hi = L.fields["pos_i"]
                np.testing.assert_allclose(f.positions[f.pair_i], rc.data[:, lo:hi],
                                           rtol=0, atol=1e-6 * np.ptp(f.box))
            assert f.pair_point is not None
        if raw_w is not None:
            rw = next(s for s in raw_w if s.step == f.step)
            assert f.n_wall_contacts == rw.n
            L = contact_layout("wall", f.meta["wall_keywords"])
            np.testing.assert_array_equal(f.ids[f.wall_particle],
                                          rw.data[:, L.fields["id"][0]].astype(int))
            np.testing.assert_array_equal(f.wall_id, rw.data[:, L.fields["mesh"][0]].astype(int))
    assert frames == pinfo["frames"]


@needs_real
@pytest.mark.parametrize("case", REAL, ids=_case_ids(REAL))
def test_real_force_balance_and_sign(case):
    checked = 0
    for f in _real_frames(case):
        fd = f.meta.get("atom_forces")
        if fd is None or not f.n_contacts:
            continue
        F = np.zeros((f.n_particles, 3))
        np.add.at(F, f.pair_i, f.pair_force)
        np.add.at(F, f.pair_j, -f.pair_force)
        np.add.at(F, f.wall_particle, f.wall_force)
        # scale: sum of the magnitudes of the contact forces on each particle
        S = np.zeros(f.n_particles)
        np.add.at(S, f.pair_i, np.linalg.norm(f.pair_force, axis=1))
        np.add.at(S, f.pair_j, np.linalg.norm(f.pair_force, axis=1))
        np.add.at(S, f.wall_particle, np.linalg.norm(f.wall_force, axis=1))
        err = np.linalg.norm(F - fd, axis=1)
        touching = S > 0
        rel = err[touching] / S[touching]
        # dumped contact forces are recomputed at dump time: agreement to ~1 % (engine notes)
        assert np.percentile(rel, 95) < 0.01, np.percentile(rel, [50, 95, 100])
        assert rel.max() < 0.05, rel.max()
        assert np.abs(fd[~touching]).max(initial=0) < 0.05 * S[touching].mean()
        assert err.sum() < 0.03 * S.sum()
        # force on i from j is repulsive: f . (X_i - X_j) > 0 for almost all contacts
        pos = np.einsum("ij,ij->i", f.pair_force, f.branches()) > 0
        assert pos.mean() > 0.98, pos.mean()
        # wall contact forces push particles away from the wall: f . (X - point) > 0
        if f.n_wall_contacts:
            wpos = np.einsum("ij,ij->i", f.wall_force,
                             f.positions[f.wall_particle] - f.wall_point) > 0
            assert wpos.mean() > 0.98, wpos.mean()
        checked += 1
    if not checked:
        pytest.skip(f"{case.name}: no frame with fx fy fz and contacts")


@needs_real
@pytest.mark.parametrize("case", REAL, ids=_case_ids(REAL))
def test_real_wall_log_matches_wall_contacts(case):
    """Per mesh, the summed wall-contact forces on the particles equal minus the mesh force
    of the 'stress' module logged by fix print (checks mesh index <-> wall order)."""
    checked = 0
    for f in _real_frames(case):
        if f.walls is None or not f.n_wall_contacts:
            continue
        assert f.meta["wall_log_step"] <= f.step
        if f.meta["wall_log_step"] != f.step:
            continue
        for m, name in enumerate(MESH_ORDER):
            keys = [f"{name}_f{c}" for c in "xyz"]
            if not all(k in f.walls for k in keys):
                continue
            mesh_force = np.array([f.walls[k] for k in keys])
            on_particles = f.wall_force[f.wall_id == m].sum(axis=0)
            scale = max(np.abs(mesh_force).max(), 1e-12)
            np.testing.assert_allclose(on_particles, -mesh_force, rtol=0, atol=0.01 * scale)
            checked += 1
    if not checked:
        pytest.skip(f"{case.name}: no wall log row at a dumped step with <wall>_fx columns")


@needs_real
@pytest.mark.parametrize("case", REAL, ids=_case_ids(REAL))
def test_real_gzip_copy_matches(case):
    pairs = [(p, Path(str(p) + ".gz")) for p in sorted((case / "post").glob("*.dump"))
             if Path(str(p) + ".gz").exists()]
    if not pairs:
        pytest.skip(f"{case.name}: no .dump.gz copies")
    for plain, gz in pairs:
        kind = info(plain)["kind"]
        assert info(gz)["kind"] == kind
        read = read_dump_custom if kind == "custom" else read_dump_local
        a, b = read(plain), read(gz)
        assert [s.step for s in a] == [s.step for s in b]
        for sa, sb in zip(a, b):
            np.testing.assert_array_equal(sa.data, sb.data)


ISO = DATA / "iso_random_small"


@pytest.mark.skipif(not (ISO / "post" / "part.12000.dump").exists(),
                    reason="tests/data/liggghts/iso_random_small/ is absent (see its README)")
def test_real_iso_random_small_reference_values():
    """Numbers from tests/data/liggghts/README.md (sims/liggghts/check_dumps.py)."""
    post = ISO / "post"
    assert list_steps(str(post / "part.*.dump")) == [12000, 12080]
    log = read_wall_log(post / "walls.txt")
    assert len(log) == 56 and log["step"].size == 31 and log["step"][0] == 11920
    frames = list(iter_frames(str(post / "part.*.dump"), str(post / "contacts.*.dump"),
                              str(post / "wallcontacts.*.dump"), dt=5e-5, wall_log=log))
    assert [f.step for f in frames] == [12000, 12080]
    assert [f.time for f in frames] == pytest.approx([0.600, 0.604])
    assert [(f.n_particles, f.n_contacts, f.n_wall_contacts) for f in frames] == \
        [(300, 750, 214), (300, 756, 218)]
    expected = {12000: dict(L=(0.20586, 0.20681, 0.20706), p=39438.65, pw=39428.82, maxerr=0.49),
                12080: dict(L=(0.20566, 0.20661, 0.20686), p=44133.40, pw=44139.70, maxerr=0.077)}
    for f in frames:
        ref = expected[f.step]
        assert f.meta["pair_keywords"] == ("pos", "id", "force", "contactPoint")
        assert f.meta["wall_keywords"] == ("pos", "id", "force")
        assert f.periodic == (False, False, False) and f.pair_branch is None
        assert f.masses.sum() == pytest.approx(10.5218, abs=1e-4)
        counts = [int(np.sum(np.isclose(f.radii, r))) for r in (0.012, 0.017, 0.020)]
        assert counts == [145, 76, 79]
        np.testing.assert_array_equal(np.unique(f.wall_id), np.arange(6))
        # box from the logged wall planes (the dump BOX BOUNDS is the larger domain)
        L = np.array([f.walls[f"{a}hi_{a}"] - f.walls[f"{a}lo_{a}"] for a in "xyz"])
        np.testing.assert_allclose(L, ref["L"], atol=1e-5)
        V = L.prod()
        sig = (np.einsum("ki,kj->ij", f.pair_force, f.branches())
               + np.einsum("ki,kj->ij", f.wall_force,
                           f.positions[f.wall_particle] - f.wall_point)) / V
        assert np.trace(sig) / 3 == pytest.approx(ref["p"], rel=1e-5)
        area = [L[1] * L[2], L[0] * L[2], L[0] * L[1]]
        pw = np.mean([abs(f.walls[f"{w}_f{a}"]) / area[k]
                      for k, a in enumerate("xyz") for w in (f"{a}lo", f"{a}hi")])
        assert pw == pytest.approx(ref["pw"], rel=1e-5)
        F = np.zeros((f.n_particles, 3))
        np.add.at(F, f.pair_i, f.pair_force)
        np.add.at(F, f.pair_j, -f.pair_force)
        np.add.at(F, f.wall_particle, f.wall_force)
        err = np.abs(F - f.meta["atom_forces"]).max()
        assert err == pytest.approx(ref["maxerr"], rel=0.05)
    gz = read_frame(post / "part.12000.dump.gz")
    np.testing.assert_array_equal(gz.positions, frames[0].positions)


def test_selected_steps_jump_over_earlier_files(tmp_path):
    """With ``steps``, the readers go straight to the file that holds the step (the earlier
    files' frames are neither parsed nor checked): a damaged earlier file does not stop the
    frame asked for, which equals the one read from the intact set."""
    import shutil

    from cg.io import iter_frames

    src = Path(__file__).parent / "data" / "liggghts" / "iso_random_small" / "post"
    for p in src.glob("*.dump"):
        shutil.copy(p, tmp_path / p.name)
    pats = [str(tmp_path / f"{n}.*.dump") for n in ("part", "contacts", "wallcontacts")]
    good = next(iter_frames(*[str(src / f"{n}.*.dump") for n in ("part", "contacts",
                                                                 "wallcontacts")], steps=[12080]))
    for n in ("part", "contacts", "wallcontacts"):
        p = tmp_path / f"{n}.12000.dump"
        p.write_text(p.read_text()[: len(p.read_text()) // 2])
    fr = next(iter_frames(*pats, steps=[12080]))
    for k in ("positions", "velocities", "pair_i", "pair_j", "pair_force", "wall_force"):
        np.testing.assert_array_equal(getattr(fr, k), getattr(good, k), err_msg=k)
    with pytest.raises(DumpError, match=r"part.12000.dump: .*truncated"):
        next(iter_frames(*pats, steps=[12000]))
    with pytest.raises(DumpError, match="truncated"):
        list(iter_frames(*pats))


def test_columns_copy_equals_the_fancy_index():
    """The reader's column copy: consecutive columns through a slice, others through a fancy
    index; the same values either way, a C-contiguous array that owns its data."""
    from cg.io.liggghts import _columns

    data = np.random.default_rng(0).normal(size=(50, 9))
    for cols in ([2, 3, 4], [4, 2, 3], [0, 8], [5]):
        got = _columns(data, cols)
        assert np.array_equal(got, data[:, cols]) and got.flags.c_contiguous and got.base is None
        got[0, 0] = np.nan
        assert not np.isnan(data).any()
