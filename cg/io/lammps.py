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


def _local_columns(snap, pair_columns):
    """{role: (n,) array} of a contact snapshot: id_i, id_j, dist (or None), force (n, 3)."""
    cols = list(snap.columns)
    if pair_columns is None:
        names = cols[1:] if cols and cols[0] == "index" else cols
        if len(names) not in (6, 9):
            raise DumpError(f"{snap.path}: step {snap.step}: {len(names)} contact columns "
                            f"({' '.join(cols)}); expected the recipe of cg/io/lammps.py, "
                            "[index] patom1 patom2 dist fx fy fz [p1 p2 p3], or give "
                            "pair_columns (cg fields --lammps-pair)")
        d = {r: snap.column(n) for r, n in zip(DEFAULT_LAYOUT, names)}
        F = np.column_stack([d["fx"], d["fy"], d["fz"]])
        if "tx" in d:
            F = F + np.column_stack([d["tx"], d["ty"], d["tz"]])
        return d["id_i"], d["id_j"], d["dist"], F

    def col(expr):
        return sum(snap.column(t.strip()) for t in str(expr).split("+"))

    try:
        force = pair_columns["force"]
        ids = pair_columns["id_i"], pair_columns["id_j"]
    except KeyError as e:
        raise DumpError(f"{snap.path}: pair_columns needs {e.args[0]!r}") from None
    if len(force) != 3:
        raise DumpError(f"{snap.path}: pair_columns 'force' needs three components, got {force!r}")
    dist = col(pair_columns["dist"]) if pair_columns.get("dist") else None
    return col(ids[0]), col(ids[1]), dist, np.column_stack([col(c) for c in force])


def _ids(a, path, step, what):
    if a.size and (np.any(a != np.round(a)) or np.any(a < 1)):
        k = int(np.argmax((a != np.round(a)) | (a < 1)))
        raise DumpError(f"{path}: step {step}: {what} {float(a[k])!r} is not a positive integer id")
    return a.astype(np.int64)


def _index(frame, ids, path, step, what):
    order = np.argsort(frame.ids)
    s = frame.ids[order]
    k = np.clip(np.searchsorted(s, ids), 0, max(s.size - 1, 0))
    bad = (s[k] != ids) if s.size else np.ones(ids.shape, bool)
    if np.any(bad):
        raise DumpError(f"{path}: step {step}: {what} {int(ids[np.argmax(bad)])} is not in the "
                        f"particle dump {frame.source}")
    return order[k]


def _with_contacts(frame, snap, pair_columns):
    ii, jj, dist, F = _local_columns(snap, pair_columns)
    if not np.isfinite(F).all():
        raise DumpError(f"{snap.path}: step {snap.step}: a contact force is not finite")
    i = _index(frame, _ids(ii, snap.path, snap.step, "patom1"), snap.path, snap.step, "patom1")
    j = _index(frame, _ids(jj, snap.path, snap.step, "patom2"), snap.path, snap.step, "patom2")
    keep = np.ones(i.size, bool)
    if dist is not None:          # neighbour-list pairs that do not touch (no 'cutoff radius')
        keep = dist < frame.radii[i] + frame.radii[j]
    return dataclasses.replace(frame, pair_i=i[keep], pair_j=j[keep], pair_force=F[keep],
                               source=f"{frame.source}, {snap.path}")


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
    the recipe above or ``pair_columns``), wall contacts from the particle dump's
    ``wall_fixes`` arrays.  ``walls`` (a separate wall file) is not a LAMMPS output: refused."""
    if walls is not None:
        raise DumpError(f"{walls}: LAMMPS wall contacts come from the particle dump's fix "
                        "wall/gran 'contacts' columns (wall_fixes), not from a file")
    pframes = liggghts.iter_frames(particles, steps=steps, dt=dt, wall_log=wall_log)
    if contacts is None:
        for fr in pframes:
            yield _with_walls(fr, wall_fixes) if wall_fixes else fr
        return
    local = liggghts.iter_dump_local(contacts)
    pending = next(local, None)
    for fr in pframes:
        while pending is not None and pending.step < fr.step:
            pending = next(local, None)
        if pending is None or pending.step != fr.step:
            raise DumpError(f"{contacts}: no contact frame at TIMESTEP {fr.step} (of {fr.source})")
        fr = _with_contacts(fr, pending, pair_columns)
        yield _with_walls(fr, wall_fixes) if wall_fixes else fr


list_steps = liggghts.list_steps
list_step_files = liggghts.list_step_files
