"""What a simulation is made from: the SHA-256 of its engine inputs (contents, not times, so
that a fresh checkout or another worktree of the same code reuses a run).

A size file counts by its definitions (comments and spacing left out): a corrected comment
does not make a run stale.
"""
from __future__ import annotations

import hashlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SIMS = ROOT / "sims"

_INCLUDE = re.compile(r"^\s*include\s+\$\{SIMDIR\}/(\S+)", re.M)


def file_hash(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def hashes(d, names) -> dict:
    return {n: file_hash(Path(d) / n) for n in names}


def definitions_hash(path) -> str:
    """SHA-256 of a size file's definitions: comments and spacing left out."""
    lines = (" ".join(ln.split("#")[0].split()) for ln in Path(path).read_text().splitlines())
    return hashlib.sha256("\n".join(ln for ln in lines if ln).encode()).hexdigest()


def liggghts_includes(script, size, simdir=None) -> list:
    """``script`` and the files it includes from the scripts' folder, recursively
    (``include ${SIMDIR}/...``, ``${SIZE}`` substituted), in order of first use."""
    d = Path(simdir or SIMS / "liggghts")
    names, todo = [], [script]
    while todo:
        n = todo.pop(0)
        if n in names:
            continue
        names.append(n)
        todo += [m.replace("${SIZE}", size) for m in _INCLUDE.findall((d / n).read_text())]
    return names


def test_inputs(sim, size, engine="liggghts", same_sample=False, simdir=None) -> dict:
    """{input: SHA-256} of a thesis test's engine run: LIGGGHTS ``in.<sim>`` with what it
    includes (the size file by its definitions), the runner and the mesh maker; YADE the
    test's script, ``common.py`` and the runner (and the converter of the LIGGGHTS packing
    when it starts from one)."""
    if engine == "yade":
        d = Path(simdir or SIMS / "yade")
        names = [f"{sim}.py", "common.py", "run.sh"] + (["sample_liggghts.py"] if same_sample else [])
        return hashes(d, names)
    d = Path(simdir or SIMS / "liggghts")
    out = {}
    for n in liggghts_includes(f"in.{sim}", size, d) + ["run.sh", "launch.sh", "make_meshes.py"]:
        if re.fullmatch(r"inc/size_\w+\.in", n):
            out[n + " (definitions)"] = definitions_hash(d / n)
        else:
            out[n] = file_hash(d / n)
    return out
