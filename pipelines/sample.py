"""What the sample a test starts from is: its size, how dense, how close to the target pressure.

Issue 14 asks for a faster sample protocol *with the same sample statistics* (full size:
24 764 spheres, packing fraction 0.634 ± 0.005, the six wall pressures within 5 % of 1 kPa);
this module measures those statistics for every test, so that a change of protocol shows in
metrics.json (``sample``) and report.md instead of only in the run time.

- packing fraction φ = Σ (4/3) π r³ / (L_x L_y L_z), with the particles of the test's first
  frame (the sample as read back) and the wall box at the test's start (the sample's final
  wall planes): the same volume the servo controlled;
- wall pressures: the last row of the sample's ``post/servo.txt`` (both engines write it with
  the columns ``step time Lx Ly Lz p_xlo p_xhi p_ylo p_yhi p_zlo p_zhi ke``), the state in
  which the sample was accepted;
- the sample's own run time (``runtime.txt``, where the engine's runner wrote one) and its
  number of steps and simulated time (the ``SAMPLE done at step N t T`` line of its
  ``screen.txt``) and its time step (``SAMPLE time step DT s``, which may differ from the
  tests' own: they set theirs after reading the sample);
- the packing's fingerprint (``fingerprint``): a few order-free moments of the first frame's
  spheres, so that two runs (two engines, or runs kept from different days in
  ``records/``) can be checked to start from the same packing.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .jsonio import read_text, runtime_seconds

P0 = 1000.0            # thesis App. A.2: the random sample is made at 1 kPa
TOLERANCE = 0.05       # "within 5 % of 1.0 kPa"


# two runs start from the same packing when their fingerprints agree to this fraction of the
# mean radius: the text dumps' 6 significant digits move a moment by ~1e-7 r, another
# packing of the same protocol by ~1e-2 r
FINGERPRINT_TOL_R = 1e-4


def fingerprint(positions, radii) -> dict:
    """Order-free moments of a packing: the number of spheres, their mean radius r̄, the
    volume-weighted centroid c = Σ r³ x / Σ r³ and radius of gyration
    g = (Σ r³ |x − c|² / Σ r³)^½, and the volume-weighted mean of each coordinate's cube about
    c (which tells apart packings with the same c and g)."""
    x = np.asarray(positions, float)
    r = np.asarray(radii, float)
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] != r.size or r.size == 0:
        raise ValueError(f"fingerprint: {x.shape[0] if x.ndim else 0} positions for {r.size} radii")
    w = r ** 3 / np.sum(r ** 3)
    c = w @ x
    dx = x - c
    return {"n": int(r.size), "mean_radius_m": float(r.mean()),
            "centroid_m": [float(v) for v in c],
            "gyration_m": float(np.sqrt(w @ np.sum(dx * dx, axis=1))),
            "skew_m3": [float(v) for v in w @ dx ** 3]}


def same_packing(a: dict, b: dict, tol_r=FINGERPRINT_TOL_R):
    """Whether two fingerprints are of the same packing (None when either is missing)."""
    if not a or not b:
        return None
    if a["n"] != b["n"]:
        return False
    r = 0.5 * (a["mean_radius_m"] + b["mean_radius_m"])
    g = 0.5 * (a["gyration_m"] + b["gyration_m"])
    # a shift dx of the spheres moves the skew by ~3 g² dx: compared as that length
    lengths = [a["mean_radius_m"] - b["mean_radius_m"], a["gyration_m"] - b["gyration_m"],
               *np.subtract(a["centroid_m"], b["centroid_m"]),
               *np.subtract(a["skew_m3"], b["skew_m3"]) / (3.0 * g * g)]
    return bool(np.max(np.abs(lengths)) <= tol_r * r)


def _last_servo_row(path: Path):
    rows = [ln.split() for ln in path.read_text().splitlines()
            if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise ValueError(f"{path}: no rows")
    last = rows[-1]
    if len(last) < 11:
        raise ValueError(f"{path}: last row has {len(last)} columns, expected at least 11 "
                         "(step time Lx Ly Lz p_xlo p_xhi p_ylo p_yhi p_zlo p_zhi ...)")
    try:
        vals = [float(v) for v in last[:11]]
    except ValueError as e:
        raise ValueError(f"{path}: last row is not numeric ({e})") from None
    return vals


def statistics(radii, box_lengths, sample_dir=None, target=P0, tolerance=TOLERANCE) -> dict:
    """The ``sample`` entry of metrics.json (see the module docstring)."""
    r = np.asarray(radii, float)
    L = np.asarray(box_lengths, float)
    out = {"n_particles": int(r.size),
           "packing_fraction": float(np.sum(4.0 / 3.0 * np.pi * r ** 3) / np.prod(L)),
           "box_m": [float(v) for v in L],
           "source": "particles of the test's first frame over the wall box at its start"}
    if sample_dir is None:
        return out
    sd = Path(sample_dir)
    out["sample_dir"] = str(sd)
    servo = sd / "post" / "servo.txt"
    if servo.is_file():
        row = _last_servo_row(servo)
        p = np.array(row[5:11])
        dev = float(np.max(np.abs(p / target - 1.0)))
        out.update(wall_pressures_Pa=[float(v) for v in p], mean_pressure_Pa=float(p.mean()),
                   target_Pa=float(target), max_deviation=dev, tolerance=float(tolerance),
                   within_tolerance=bool(dev <= tolerance), servo_time_s=float(row[1]),
                   pressures_from=f"{servo} (last row)")
    screen = sd / "screen.txt"
    if screen.is_file():
        text = screen.read_text(errors="replace")
        m = re.search(r"^SAMPLE done at step (\d+)(?: t ([-+.0-9eE]+))?", text, re.M)
        if m:
            out["steps"] = int(m.group(1))
            if m.group(2):
                out["simulated_time_s"] = float(m.group(2))
        m = re.search(r"^SAMPLE time step (\S+) s", text, re.M)
        if m:
            out["time_step_s"] = float(m.group(1))
    seed = insertion_seed(sd)
    if seed is not None:
        out["insertion_seed"] = seed
    secs = runtime_seconds(read_text(sd / "runtime.txt"))
    if secs is not None:
        out["creation_wall_clock_s"] = secs
    return out


def insertion_seed(sample_dir):
    """The seed the packing's spheres were inserted with (LIGGGHTS: the expanded ``fix
    insert/pack ... seed N`` line of the sample's ``log.liggghts``), or None."""
    log = Path(sample_dir) / "log.liggghts"
    if not log.is_file():
        return None
    seeds = re.findall(r"^fix\s+\S+\s+\S+\s+insert/\w+\s+seed\s+(\d+)\b",
                       log.read_text(errors="replace"), re.M)
    return int(seeds[-1]) if seeds else None


def describe(s: dict) -> str:
    """One report line."""
    t = (f"- The sample: {s['n_particles']} spheres, packing fraction {s['packing_fraction']:.4f}")
    if "wall_pressures_Pa" in s:
        p = s["wall_pressures_Pa"]
        t += (f"; wall pressures when accepted {min(p):.4g}–{max(p):.4g} Pa (mean "
              f"{s['mean_pressure_Pa']:.4g} Pa), at most {100 * s['max_deviation']:.2g} % from "
              f"{s['target_Pa']:.4g} Pa ({'within' if s['within_tolerance'] else 'outside'} "
              f"{100 * s['tolerance']:g} %)")
    if "steps" in s:
        t += f"; {s['steps']} steps"
        if "time_step_s" in s:
            t += f" of {s['time_step_s']:g} s"
    if "insertion_seed" in s:
        t += f"; inserted with seed {s['insertion_seed']}"
    if "creation_wall_clock_s" in s:
        t += f"; made in {s['creation_wall_clock_s']:.0f} s"
    return t + " (`sample` in metrics.json)."
