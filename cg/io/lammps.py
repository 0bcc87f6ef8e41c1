"""LAMMPS granular dumps -> :class:`cg.Frame` (``cg fields --engine lammps``).

Particles: ``dump custom`` files, the same format as LIGGGHTS' (:mod:`cg.io.liggghts`: ``id``,
positions, ``radius``, ``mass`` or ``density``, optional velocities and more).

Pair contacts: a ``dump local`` of two computes, in this order (the recipe; the ``index``
column is optional)::

    compute prop all property/local patom1 patom2 cutoff radius
    compute pl   all pair/local dist fx fy fz p1 p2 p3 cutoff radius
    dump cont all local N contacts.*.dump index c_prop[1] c_prop[2] c_pl[1] c_pl[2] c_pl[3] c_pl[4] c_pl[5] c_pl[6] c_pl[7]

Measured on LAMMPS 2022-01 (``pair granular`` hertz/material + mindlin, and
``gran/hertz/history``; tests/data/lammps): ``fx fy fz`` of ``pair/local`` is only the
*normal* force on patom1 from patom2 (damping included); ``p1 p2 p3`` of both styles is the
tangential (friction) force on patom1.  The total force is their sum: with it the per-atom
forces balance the dumped ``fx fy fz`` to 1e-15 N; without ``p1..p3`` they are off by the
friction (4 N at forces of 9 N).  So the reader adds ``p1..p3`` when the dump has them
(seven columns after the ids) and takes the normal force alone when it has only ``dist fx fy
fz`` (frictionless).  Each pair is listed once, in either order; without ``cutoff radius`` the
neighbour-list pairs that do not touch are listed with zeros and are dropped here
(dist ≥ r_i + r_j).  ``pair_columns`` names the columns when the dump follows another order:
``{"id_i": "c_prop[1]", "id_j": "c_prop[2]", "dist": "c_pl[1]", "force": ["c_pl[2]+c_pl[5]",
"c_pl[3]+c_pl[6]", "c_pl[4]+c_pl[7]"]}`` (each force component a sum of columns).

Wall contacts: ``fix wall/gran ... contacts`` keeps, per atom and per fix, one wall contact:
``f_ID[1]`` 1 if touching, ``f_ID[2..4]`` the wall's force on the atom (normal + tangential),
``f_ID[5..7]`` the contact point.  ``wall_fixes`` names the fixes whose arrays the particle
dump holds (``dump custom ... f_wz[1] f_wz[2] ... f_wz[7]``); their order is the wall id.
"""
from __future__ import annotations

import dataclasses
from typing import Iterable, Iterator, Optional

import numpy as np

from . import liggghts
from .errors import DumpError

DEFAULT_LAYOUT = ("id_i", "id_j", "dist", "fx", "fy", "fz", "tx", "ty", "tz")


def _local_columns(h, data, pair_columns):
    """(id_i, id_j, dist or None, force (n, 3)) of a contact frame (header ``h``, rows
    ``data``)."""
    idx = liggghts._colindex(h)

    def col(expr):
        out = 0.0
        for name in (t.strip() for t in str(expr).split("+")):
            if name not in idx:
                raise DumpError(f"{h.path}: step {h.step}: missing column {name!r} "
                                f"(columns: {' '.join(h.columns)})")
            out = out + data[:, idx[name]]
        return out

    if pair_columns is None:
        names = h.columns[1:] if h.columns and h.columns[0] == "index" else h.columns
        if len(names) not in (6, 9):
            raise DumpError(f"{h.path}: step {h.step}: {len(names)} contact columns "
                            f"({' '.join(h.columns)}); expected the recipe of cg/io/lammps.py, "
                            "[index] patom1 patom2 dist fx fy fz [p1 p2 p3], or give "
                            "pair_columns (cg fields --pair-columns)")
        d = dict(zip(DEFAULT_LAYOUT, names))
        force = [d["fx"], d["fy"], d["fz"]]
        if "tx" in d:
            force = [f"{n}+{t}" for n, t in zip(force, (d["tx"], d["ty"], d["tz"]))]
        pair_columns = {"id_i": d["id_i"], "id_j": d["id_j"], "dist": d["dist"], "force": force}
    try:
        force = pair_columns["force"]
        ids = pair_columns["id_i"], pair_columns["id_j"]
    except KeyError as e:
        raise DumpError(f"{h.path}: pair_columns needs {e.args[0]!r}") from None
    if len(force) != 3:
        raise DumpError(f"{h.path}: pair_columns 'force' needs three components, got {force!r}")
    dist = col(pair_columns["dist"]) if pair_columns.get("dist") else None
    return col(ids[0]), col(ids[1]), dist, np.column_stack([col(c) for c in force])


def _with_contacts(frame, h, data, pair_columns):
    ii, jj, dist, F = _local_columns(h, data, pair_columns)
    ids = liggghts._IdMap(frame.ids, frame.source, frame.step)
    i, j = (ids.index(liggghts._integral(a, h.path, what, h.data_line), h.path, h.data_line, what)
            for a, what in ((ii, "patom1"), (jj, "patom2")))
    keep = np.ones(i.size, bool)
    if dist is not None:          # neighbour-list pairs that do not touch (no 'cutoff radius')
        keep = dist < frame.radii[i] + frame.radii[j]
    return dataclasses.replace(frame, pair_i=i[keep], pair_j=j[keep], pair_force=F[keep],
                               source=f"{frame.source}, {h.path}")


def _with_walls(frame, wall_fixes):
    extra = dict(frame.meta.get("atom_extra") or {})
    parts, forces, points, wids = [], [], [], []
    for w, fid in enumerate(wall_fixes):
        names = [f"f_{fid}[{k}]" for k in range(1, 8)]
        miss = [n for n in names if n not in extra]
        if miss:
            raise DumpError(f"{frame.source}: step {frame.step}: wall fix {fid!r}: missing "
                            f"column {miss[0]!r} (dump f_{fid}[1] .. f_{fid}[7] of 'fix "
                            f"{fid} ... wall/gran ... contacts')")
        on = extra[names[0]] > 0.5
        parts.append(np.flatnonzero(on))
        forces.append(np.column_stack([extra[n][on] for n in names[1:4]]))
        points.append(np.column_stack([extra[n][on] for n in names[4:7]]))
        wids.append(np.full(int(on.sum()), w))
        for n in names:
            extra.pop(n)
    meta = {**frame.meta, "wall_fixes": list(wall_fixes)}
    if extra:
        meta["atom_extra"] = extra
    else:
        meta.pop("atom_extra", None)
    return dataclasses.replace(frame, wall_particle=np.concatenate(parts),
                               wall_force=np.concatenate(forces), wall_point=np.concatenate(points),
                               wall_id=np.concatenate(wids), meta=meta)


def iter_frames(particles, contacts=None, walls=None, *, steps: Optional[Iterable[int]] = None,
                dt: Optional[float] = None, wall_log=None, pair_columns=None, wall_fixes=None,
                **_) -> Iterator:
    """Frames of LAMMPS dumps: particles (``dump custom``), pair contacts (``dump local``,
    the recipe above or ``pair_columns``; the contact frames of unwanted steps are skipped
    unparsed), wall contacts from the particle dump's ``wall_fixes`` arrays.  ``walls`` (a
    separate wall file) is not a LAMMPS output: refused."""
    if walls is not None:
        raise DumpError(f"{walls}: LAMMPS wall contacts come from the particle dump's fix "
                        "wall/gran 'contacts' columns (wall_fixes), not from a file")
    pframes = liggghts.iter_frames(particles, steps=steps, dt=dt, wall_log=wall_log)
    cpaths = liggghts.expand_paths(contacts, "contact files") if contacts is not None else None

    def gen():
        cs = liggghts._Stream(cpaths, "local", "contact") if cpaths else None
        try:
            for fr in pframes:
                if cs is not None:
                    fr = _with_contacts(fr, *cs.find(fr.step, fr.source), pair_columns)
                yield _with_walls(fr, wall_fixes) if wall_fixes else fr
        finally:
            if cs is not None:
                cs.close()
    return gen()


list_steps = liggghts.list_steps
list_step_files = liggghts.list_step_files
