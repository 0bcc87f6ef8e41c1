r"""Particle velocities other than the engine's instantaneous ones.

The dumped velocity V_a(t) of a dense packing carries non-affine motion on ~10 ms scales (force
chains building and collapsing) that the continuum rate fields are not about.  The displacement
velocity over a window,

.. math:: V_a^{Δ}(t) = \frac{X_a(t_+) - X_a(t_-)}{t_+ - t_-},

with t₋ ≤ t ≤ t₊ the neighbouring frames (central difference; one-sided at the ends of a
series), is the time average of V_a over [t₋, t₊] exactly (it is the integral of V_a), so v,
ε̇ and S built from it are the window averages of the Lagrangian particle motion, centred at t
when the frames are evenly spaced.  Particles are matched by id; across periodic boundaries the
difference is taken as the minimum image.

The window velocity is the engine's own time average of V_a over the W steps ending at the
dump (LIGGGHTS ``fix ave/atom 1 W N vx vy vz``, YADE the displacement over those W steps),
read with the frame (``frame.meta["window_velocities"]``, its length in seconds in
``frame.meta["velocity_window_s"]``): a backward window [t − W Δt, t].  A dump written before
the window had filled (LIGGGHTS writes zeros at step 0) records length 0 and is refused.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .frame import Frame, FrameError

MODES = ("instantaneous", "window", "displacement")


def check_mode(mode):
    m = "instantaneous" if mode is None else str(mode).strip().lower()
    if m not in MODES:
        raise ValueError(f"velocity must be one of {', '.join(MODES)}, got {mode!r}")
    return m


def neighbours(steps, step):
    """(previous, next) steps around ``step`` in the sorted ``steps`` (``step`` itself at an end)."""
    steps = sorted(int(s) for s in steps)
    if len(steps) < 2:
        raise ValueError("velocity 'displacement' needs at least two frames")
    try:
        i = steps.index(int(step))
    except ValueError:
        raise ValueError(f"step {step} is not among the series' steps") from None
    return steps[max(i - 1, 0)], steps[min(i + 1, len(steps) - 1)]


def displacement_velocities(frame: Frame, before: Frame, after: Frame) -> np.ndarray:
    """(X(after) − X(before)) / (t_after − t_before) for the particles of ``frame``, by id."""
    dt = float(after.time) - float(before.time)
    if not dt > 0:
        raise FrameError(f"{after.source}: velocity 'displacement' needs frames later in time than "
                         f"{before.source} (t = {after.time:g} s after t = {before.time:g} s)")
    xa = _by_id(frame, after)
    xb = _by_id(frame, before)
    d = xa - xb
    if frame.box is not None and any(frame.periodic):
        d = frame.minimum_image(d)
    return d / dt


def _by_id(frame, other):
    order = np.argsort(other.ids)
    sid = other.ids[order]
    k = np.clip(np.searchsorted(sid, frame.ids), 0, max(sid.size - 1, 0))
    bad = (sid.size == 0) | (sid[k] != frame.ids) if sid.size else np.ones(frame.n_particles, bool)
    if np.any(bad):
        raise FrameError(f"{other.source}: particle id {frame.ids[np.flatnonzero(bad)[0]]} of "
                         f"{frame.source} is missing (velocity 'displacement' matches by id)")
    return other.positions[order[k]]


def window_velocities(frame: Frame):
    """(V, [t − W, t]): the frame's window-averaged velocities and their window (FrameError
    when the frame has none or its window had not filled)."""
    V = frame.meta.get("window_velocities")
    if V is None:
        raise FrameError(f"{frame.source}: velocity 'window' needs window-averaged velocity "
                         "columns (LIGGGHTS: f_vwin[1] f_vwin[2] f_vwin[3] and v_vwin_t from "
                         "fix ave/atom, see sims/liggghts/inc/dumps.in; YADE: vel_window)")
    W = frame.meta.get("velocity_window_s")
    if W is None or not float(W) > 0:
        raise FrameError(f"{frame.source}: step {frame.step}: the velocity window had not filled "
                         f"(window length {W!r} s): no window-averaged velocity at this step")
    return np.asarray(V, float), [float(frame.time) - float(W), float(frame.time)]


def has_window(frame: Frame) -> bool:
    """Whether the frame carries window-averaged velocities (filled or not)."""
    return frame.meta.get("window_velocities") is not None


def averaged(frame: Frame, mode: str, before: Frame = None, after: Frame = None):
    """(the frame with its velocities averaged as ``mode`` says, the window [t₋, t₊]):
    ``"window"`` the frame's own window average, ``"displacement"`` the displacement from
    ``before`` to ``after`` (its neighbouring frames)."""
    if mode == "window":
        V, win = window_velocities(frame)
    elif mode == "displacement":
        V, win = displacement_velocities(frame, before, after), [float(before.time), float(after.time)]
    else:
        raise ValueError(f"velocity must be 'window' or 'displacement', got {mode!r}")
    return with_velocities(frame, V, mode), win


def with_velocities(frame: Frame, V, mode="displacement") -> Frame:
    """A copy of ``frame`` with velocities ``V``."""
    return dataclasses.replace(frame, velocities=np.asarray(V, float),
                               meta={**frame.meta, "velocity": mode})
