"""Strict JSON out of numpy-laden results, written atomically; small file readers."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def jdefault(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def clean(o):
    """NaN/inf → None, recursively, so that the file is strict JSON."""
    if isinstance(o, dict):
        return {k: clean(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [clean(v) for v in o]
    if isinstance(o, np.ndarray):
        return clean(o.tolist())
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def dumps(obj) -> str:
    return json.dumps(clean(obj), indent=2, default=jdefault) + "\n"


def write_json(path, obj):
    """Write ``obj`` to ``path`` through a temporary name (never a half-written file)."""
    from cg.vtk import atomic_path

    with atomic_path(path) as tmp:
        Path(tmp).write_text(dumps(obj))


def read_text(p):
    """Stripped text of a file, or None if it cannot be read."""
    try:
        return Path(p).read_text().strip()
    except OSError:
        return None


def runtime_seconds(runtime_txt):
    """The seconds of a runner's ``runtime.txt`` text ("878.6 s wall clock, NP=2"), or None."""
    try:
        return float(runtime_txt.split()[0])
    except (AttributeError, ValueError, IndexError):
        return None


def code_version(root=None) -> dict:
    """The commit of the code that ran and whether its tracked files differed from it
    (``{"commit": None}`` outside a git checkout)."""
    import subprocess

    root = Path(__file__).resolve().parent.parent if root is None else Path(root)

    def git(*args):
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=30)
    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0:
            return {"commit": None}
        dirty = git("status", "--porcelain", "--untracked-files=no").stdout.strip() != ""
    except (OSError, subprocess.SubprocessError):
        return {"commit": None}
    return {"commit": head.stdout.strip(), "dirty": dirty}


def commit_label(code) -> str:
    """A code_version() as README stamps print it: the commit's first 12 characters in
    backticks, ' (modified)' when tracked files differed from it."""
    return f"`{(code.get('commit') or 'unknown')[:12]}`" + (" (modified)" if code.get("dirty") else "")
