r"""Species: the fields of some particle types only (MercuryCG's species selection).

:func:`select_types` keeps the particles whose type is among ``types`` (LIGGGHTS' atom type,
YADE's and MercuryDPM's species: ``frame.meta["atom_types"]``) and, with ``contacts="both"``
(default), the pair contacts with both ends among them.  ``contacts="any"`` also keeps the
contacts with one end among them: such a contact acts on the kept particle a from a body outside
the selection, exactly as a wall does, so it becomes a boundary contact of a at the contact point
c (the dumped one, else the branch midpoint) with the force on a.  Its stress is then
−f ⊗ (X_a − c) ψ along X_a → c, and its force enters the boundary force field t_b: for two
species s and s′ the stresses add up to the mixture's,

.. math:: σ = σ_s + σ_{s′} \quad\text{(the cross contact's branch } X_a − X_b
          = (X_a − c) + (c − X_b)\text{ split at c)},

which :mod:`tests.test_species` checks to round-off.  Wall contacts are kept with their
particle.  Per-particle metadata arrays follow the selection; the displacement still matches
the reference by id, so the reference frame need not be selected.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .frame import Frame, FrameError

CONTACT_MODES = ("both", "any")
#: wall id of the boundary contacts made from cross-species pairs (walls count from 0)
CROSS_WALL_ID = -1


def parse_types(text):
    """``"1,2"`` or an iterable → sorted tuple of distinct non-negative ints."""
    items = [s.strip() for s in text.split(",")] if isinstance(text, str) else list(text)
    try:
        out = sorted({int(s) for s in items if s != ""})
    except (TypeError, ValueError):
        raise ValueError(f"types must be integers separated by commas (e.g. 1,2), got {text!r}") from None
    if not out or min(out) < 0:
        raise ValueError(f"types must name at least one non-negative type, got {text!r}")
    return tuple(out)


def frame_types(frame: Frame) -> np.ndarray:
    t = frame.meta.get("atom_types")
    if t is None:
        raise FrameError(f"{frame.source}: the frame has no particle types (LIGGGHTS: a 'type' "
                         "column in the particle dump; YADE: the 'types' array)")
    t = np.asarray(t)
    if t.shape != (frame.n_particles,):
        raise FrameError(f"{frame.source}: atom_types has shape {t.shape}, expected "
                         f"({frame.n_particles},)")
    return t


def select_types(frame: Frame, types, contacts: str = "both") -> Frame:
    """The frame restricted to particles of ``types`` (see the module docstring)."""
    types = parse_types(types)
    contacts = str(contacts).strip().lower()
    if contacts not in CONTACT_MODES:
        raise ValueError(f"types contacts must be one of {', '.join(CONTACT_MODES)}, got {contacts!r}")
    t = frame_types(frame)
    keep = np.isin(t, types)
    if not keep.any():
        present = ", ".join(str(int(v)) for v in np.unique(t)) or "none"
        raise FrameError(f"{frame.source}: step {frame.step}: no particle of type "
                         f"{','.join(map(str, types))} (types present: {present})")
    n = frame.n_particles
    new = -np.ones(n, np.int64)
    idx = np.flatnonzero(keep)
    new[idx] = np.arange(idx.size)
    ki, kj = keep[frame.pair_i], keep[frame.pair_j]
    both = ki & kj
    br = frame.branches() if frame.n_contacts else np.zeros((0, 3))
    # cross contacts (contacts='any'): a boundary contact of the kept end at the contact point
    cross_i = (ki & ~kj) if contacts == "any" else np.zeros_like(ki)
    cross_j = (kj & ~ki) if contacts == "any" else np.zeros_like(kj)
    if frame.pair_point is not None:
        point = frame.pair_point
    else:
        point = frame.positions[frame.pair_i] - 0.5 * br
    w_part = [new[frame.wall_particle[keep[frame.wall_particle]]],
              new[frame.pair_i[cross_i]], new[frame.pair_j[cross_j]]]
    w_force = [frame.wall_force[keep[frame.wall_particle]], frame.pair_force[cross_i],
               -frame.pair_force[cross_j]]
    w_point = [frame.wall_point[keep[frame.wall_particle]], point[cross_i], point[cross_j]]
    w_id = [frame.wall_id[keep[frame.wall_particle]],
            np.full(int(cross_i.sum()), CROSS_WALL_ID), np.full(int(cross_j.sum()), CROSS_WALL_ID)]
    meta = {}
    for k, v in frame.meta.items():
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == n:
            v = v[idx]
        elif isinstance(v, dict) and k == "atom_extra":
            v = {c: a[idx] for c, a in v.items()}
        meta[k] = v
    meta["types"] = list(types)
    meta["types_contacts"] = contacts
    return dataclasses.replace(
        frame, positions=frame.positions[idx], velocities=frame.velocities[idx],
        radii=frame.radii[idx], masses=frame.masses[idx], ids=frame.ids[idx],
        pair_i=new[frame.pair_i[both]], pair_j=new[frame.pair_j[both]],
        pair_force=frame.pair_force[both], pair_branch=br[both],
        pair_point=None if frame.pair_point is None else frame.pair_point[both],
        wall_particle=np.concatenate(w_part), wall_force=np.concatenate(w_force),
        wall_point=np.concatenate(w_point), wall_id=np.concatenate(w_id), meta=meta)


def present_types(frame: Frame, types=None):
    """The types of ``frame`` (among ``types`` if given), sorted."""
    t = np.unique(frame_types(frame))
    if types is not None:
        t = t[np.isin(t, parse_types(types))]
    return [int(v) for v in t]
