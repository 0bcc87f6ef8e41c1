"""What a simulation used, read back from the run: one source for dt, gravity and materials.

Every test script writes ``post/sim_params.txt``, one ``name value`` line per parameter
(LIGGGHTS: ``sims/liggghts/inc/params.in`` and ``in.wheel``; YADE:
``sims/yade/common.py:write_sim_params``).  The pipelines take the time step, gravity and the
material numbers of their reports from this file, so a change in ``sims/`` cannot leave a
stale literal behind: a run without the file, or without a needed entry, is refused.
"""
from __future__ import annotations

import math
from pathlib import Path

FILE = "sim_params.txt"
REQUIRED = ("dt", "gravity")


class SimParamsError(RuntimeError):
    pass


def path(rundir) -> Path:
    return Path(rundir) / "post" / FILE


def parse(text: str, source="<text>") -> dict:
    """``name value`` lines → dict (numbers as float, anything else as str).  A repeated
    name keeps its last value (a script may override a default it appended earlier)."""
    out = {}
    for n, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split(None, 1)
        if len(parts) != 2:
            raise SimParamsError(f"{source}: line {n}: expected 'name value', got {s!r}")
        k, v = parts[0], parts[1].strip()
        try:
            x = float(v)
        except ValueError:
            out[k] = v
            continue
        if not math.isfinite(x):
            raise SimParamsError(f"{source}: line {n}: {k} is {v}")
        out[k] = x
    return out


def read(rundir, required=REQUIRED) -> dict:
    """The parameters of the run in ``rundir`` (``post/sim_params.txt``); every name in
    ``required`` must be there and numeric."""
    p = path(rundir)
    try:
        text = p.read_text()
    except OSError as e:
        raise SimParamsError(f"{p}: cannot read the simulation parameters ({e.strerror or e}); "
                             "the run predates them: rerun the simulation (--force-sim)") from None
    d = parse(text, str(p))
    missing = [k for k in required if not isinstance(d.get(k), float)]
    if missing:
        raise SimParamsError(f"{p}: no numeric {', '.join(missing)}")
    dt = d["dt"]
    if not dt > 0:
        raise SimParamsError(f"{p}: dt must be positive, got {dt:g}")
    return d


def describe(p: dict) -> str:
    """One line for a report: the contact model's numbers as the run used them."""
    bits = []
    if "restitution" in p:
        bits.append(f"restitution {p['restitution']:g}")
        w = p.get("restitution_wall")
        if w is not None and w != p["restitution"]:
            bits.append(f"{w:g} at the walls")
    if "poisson_ratio" in p:
        bits.append(f"Poisson {p['poisson_ratio']:g}")
    if "youngs_modulus_particle" in p:
        bits.append(f"E = {p['youngs_modulus_particle']:.3g} Pa (particles)")
    if "youngs_modulus_wall" in p:
        bits.append(f"{p['youngs_modulus_wall']:.3g} Pa (walls)")
    if "friction" in p:
        bits.append(f"friction {p['friction']:g}")
    bits.append(f"dt = {p['dt']:g} s")
    if p.get("gravity"):
        bits.append(f"g = {p['gravity']:g} m/s²")
    if "velocity_window_steps" in p:
        bits.append(f"window-averaged velocities over {int(p['velocity_window_steps'])} steps")
    return ", ".join(bits)
