"""Fuzzing of the readers in cg.io (issue 9): whatever the bytes of a dump, a contact file, a
wall log or a YADE frame archive, each entry point either returns a valid result (a
:class:`cg.Frame` passes its own validation and holds finite, consistent arrays) or raises one
:class:`cg.io.DumpError` that starts with a file name and names the fuzzed file.  Any other
exception, and any warning (they are turned into errors here), is a failure.

The inputs are (a) arbitrary bytes, (b) mutations of the real small LIGGGHTS dumps in
tests/data/liggghts/iso_random_small/post (and of small excerpts of them, where a mutation hits
the header more often): truncation, flipped / inserted / deleted bytes, a token replaced by
junk, lines dropped, duplicated or swapped, changed header counts, box bounds, boundary flags,
labels and column names; (c) gzip-compressed variants, whole or broken; and for YADE archives
arbitrary and mutated bytes, truncated zips and archives with missing, misshapen, non-finite or
wrongly typed arrays.  Runs are derandomised so that CI sees the same examples every time.
"""
from __future__ import annotations

import gzip
import os
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from cg.cli import main as cli_main  # noqa: E402
from cg.frame import Frame  # noqa: E402
from cg.io import (  # noqa: E402
    DumpError, WallLog, info, iter_frames, iter_yade_frames, list_steps, read_frame,
    read_wall_log, read_yade_frame,
)
from cg.io import yade as yio  # noqa: E402

POST = Path(__file__).parent / "data" / "liggghts" / "iso_random_small" / "post"
YADE_FRAME = Path(__file__).parent / "data" / "yade" / "iso_liggghts_small" / "post" \
    / "frame_12000.npz"
STEPS = (12000, 12080)
ROLES = ("particles", "contacts", "walls")
STEM = {"particles": "part", "contacts": "contacts", "walls": "wallcontacts"}
DT = 5e-5

#: deterministic, bounded runs (the whole file takes ~25 s on the 2-core machine here);
#: tmp_path is function-scoped, so every example empties and reuses one folder under it
#: CG_FUZZ_SCALE=20 runs twenty times as many examples (a deeper run by hand),
#: CG_FUZZ_RANDOM=1 new ones each time
FUZZ = dict(deadline=None, derandomize=not os.environ.get("CG_FUZZ_RANDOM"), database=None,
            print_blob=False, suppress_health_check=[HealthCheck.function_scoped_fixture])
SCALE = float(os.environ.get("CG_FUZZ_SCALE", "1"))
N = 200                                    # examples per fuzzed input kind


def fuzz(n=N, **kw):
    return settings(max_examples=max(1, int(n * SCALE)), **FUZZ, **kw)


# ----------------------------------------------------------------------------------------
# the inputs: real files and small excerpts of them
# ----------------------------------------------------------------------------------------

def _real(role, step=STEPS[0]) -> bytes:
    return (POST / f"{STEM[role]}.{step}.dump").read_bytes()


def _excerpt():
    """A self-consistent small frame cut from the real one: the particles of the first pair
    and wall contacts, every pair and wall contact among them (headers with the new counts)."""
    def split(b):
        lines = b.decode().splitlines(keepends=True)
        return lines[:9], lines[9:]

    ph, prows = split(_real("particles"))
    ch, crows = split(_real("contacts"))
    wh, wrows = split(_real("walls"))
    keep = set()
    for r in crows[:4]:
        keep.update(int(float(t)) for t in r.split()[6:8])
    keep.update(int(float(r.split()[8])) for r in wrows[:2])
    prows = [r for r in prows if int(r.split()[0]) in keep]
    crows = [r for r in crows if {int(float(t)) for t in r.split()[6:8]} <= keep]
    wrows = [r for r in wrows if int(float(r.split()[8])) in keep]

    def join(h, rows):
        h = list(h)
        h[3] = f"{len(rows)}\n"
        return "".join(h + rows).encode()
    return {"particles": join(ph, prows), "contacts": join(ch, crows), "walls": join(wh, wrows)}


FULL = {r: _real(r) for r in ROLES}
SMALL = _excerpt()
SECOND = {r: _real(r, STEPS[1]) for r in ROLES}
WALL_LOG = (POST / "walls.txt").read_bytes()
WALL_LOG_SMALL = b"".join(WALL_LOG.splitlines(keepends=True)[:6])

JUNK = ["nan", "NaN", "-nan", "inf", "-Infinity", "1e999", "-1e999", "1e308", "-1.7e308",
        "1e-320", "-", "+", "", ".", "e", "1e", "0x10", "1_0", "1,5", "abc", "ITEM:", "#",
        "ITEM: TIMESTEP", "0", "-1", "-0", "1.5", "2", "3", "301", "9" * 20, str(2 ** 63),
        str(2 ** 64), "9" * 400, "9" * 5000, "\x00", "\t", "\r", "\xff", "é"]
COLUMNS = ["id", "type", "x", "y", "z", "xs", "xu", "vx", "vy", "vz", "radius", "diameter",
           "mass", "density", "fx", "c_cpl[1]", "c_cpl[0]", "c_cpl[16]", "c_cwl[3]", "f_x[2]",
           "c_cpl[99999999999999999999]", "c_cpl[" + "9" * 5000 + "]"]
PREFIXES = [b"", b"ITEM: TIMESTEP\n", b"ITEM: TIMESTEP\n12000\nITEM: NUMBER OF ATOMS\n",
            b"\x1f\x8b", b"\x1f\x8b\x08\x00", b"# step a\n", b"#", b"PK\x03\x04",
            b"\x93NUMPY\x01\x00"]


def _junk(draw):
    return draw(st.one_of(st.sampled_from(JUNK), st.text(max_size=6),
                          st.integers(-3, 10 ** 30).map(str))).encode("utf-8", "replace")


def _pos(draw, data, end=False):
    return draw(st.integers(0, len(data) if end else max(len(data) - 1, 0)))


def _lines(data):
    return data.splitlines(keepends=True)


# every mutation: (draw, bytes) -> bytes
def m_truncate(draw, d):
    return d[:_pos(draw, d, end=True)]


def m_flip(draw, d):
    if not d:
        return d
    i = _pos(draw, d)
    return d[:i] + bytes([d[i] ^ (1 << draw(st.integers(0, 7)))]) + d[i + 1:]


def m_insert(draw, d):
    i = _pos(draw, d, end=True)
    extra = draw(st.one_of(st.binary(min_size=1, max_size=8),
                           st.sampled_from([b"\n", b" ", b"\x00", b"\r", b"ITEM: "])))
    return d[:i] + extra + d[i:]


def m_delete(draw, d):
    i = _pos(draw, d)
    return d[:i] + d[i + draw(st.integers(1, 16)):]


def m_token(draw, d):
    toks = [m.span() for m in re.finditer(rb"\S+", d)]
    if not toks:
        return d
    a, b = toks[draw(st.integers(0, len(toks) - 1))]
    return d[:a] + _junk(draw) + d[b:]


def m_header_token(draw, d):
    toks = [m.span() for m in re.finditer(rb"\S+", d[:800])]
    if not toks:
        return d
    a, b = toks[draw(st.integers(0, len(toks) - 1))]
    return d[:a] + _junk(draw) + d[b:]


def m_line(draw, d):
    lines = _lines(d)
    if not lines:
        return d
    k = draw(st.integers(0, len(lines) - 1))
    how = draw(st.sampled_from(["drop", "duplicate", "swap", "blank", "cut", "join"]))
    if how == "drop":
        del lines[k]
    elif how == "duplicate":
        lines.insert(k, lines[k])
    elif how == "swap":
        j = draw(st.integers(0, len(lines) - 1))
        lines[k], lines[j] = lines[j], lines[k]
    elif how == "blank":
        lines.insert(k, b"\n")
    elif how == "cut":                     # a row with fewer (or no) columns
        toks = lines[k].split()
        lines[k] = b" ".join(toks[:draw(st.integers(0, max(len(toks) - 1, 0)))]) + b"\n"
    else:
        lines[k] = lines[k].rstrip(b"\r\n") + b" "
    return b"".join(lines)


def m_count(draw, d):
    m = re.search(rb"ITEM: NUMBER OF[^\n]*\n([^\n]*)", d)
    if not m:
        return d
    n = int(m.group(1)) if m.group(1).strip().isdigit() else 0
    if draw(st.booleans()):
        v = str(draw(st.integers(max(n - 2, -1), n + 2))).encode()
    else:
        v = _junk(draw)
    return d[:m.start(1)] + v + d[m.end(1):]


def m_box(draw, d):
    m = re.search(rb"ITEM: BOX BOUNDS([^\n]*)\n([^\n]*)\n([^\n]*)\n([^\n]*)\n", d)
    if not m:
        return d
    g = draw(st.integers(1, 4))
    if g == 1:
        v = draw(st.sampled_from([b" pp pp pp", b" pp ff ff", b" ff", b"", b" xy xz yz pp pp pp",
                                  b" fm ss xx", b" pp pp pp extra"]))
    else:
        lo, hi = (m.group(g).split() + [b"0", b"0"])[:2]
        v = draw(st.sampled_from([hi + b" " + lo, lo + b" " + lo, lo, b"", lo + b" " + hi + b" 0",
                                  b"-1e308 1e308", b"0 1e-320", b"-0.17 0.17 0.0"]))
        if draw(st.booleans()):
            v = _junk(draw) + b" " + hi if draw(st.booleans()) else lo + b" " + _junk(draw)
    return d[:m.start(g)] + v + d[m.end(g):]


def m_columns(draw, d):
    m = re.search(rb"ITEM: (ATOMS|ENTRIES|CONTACTS|WALLCONTACTS)([^\n]*)", d)
    if not m:
        return d
    label, cols = m.group(1), m.group(2).split()
    how = draw(st.sampled_from(["rename", "drop", "add", "duplicate", "label", "shuffle"]))
    if how == "rename" and cols:
        cols[draw(st.integers(0, len(cols) - 1))] = draw(st.sampled_from(COLUMNS)).encode()
    elif how == "drop" and cols:
        del cols[draw(st.integers(0, len(cols) - 1))]
    elif how == "add":
        cols.insert(draw(st.integers(0, len(cols))), draw(st.sampled_from(COLUMNS)).encode())
    elif how == "duplicate" and cols:
        cols.append(cols[draw(st.integers(0, len(cols) - 1))])
    elif how == "label":
        label = draw(st.sampled_from([b"ATOMS", b"ENTRIES", b"CONTACTS", b"", b"BOX BOUNDS"]))
    elif how == "shuffle":
        cols = draw(st.permutations(cols))
    return d[:m.start()] + b"ITEM: " + label + b" " + b" ".join(cols) + d[m.end():]


OPS = [m_truncate, m_flip, m_insert, m_delete, m_token, m_header_token, m_line, m_line,
       m_count, m_box, m_columns]


@st.composite
def mutated(draw, bases):
    """One to three mutations of one of ``bases`` (bytes)."""
    d = draw(st.sampled_from(bases))
    for _ in range(draw(st.integers(1, 3))):
        d = draw(st.sampled_from(OPS))(draw, d)
    return d


@st.composite
def gzipped(draw, payloads):
    """A payload gzip-compressed: whole, truncated, with a flipped byte, with trailing junk,
    or as two gzip members."""
    raw = draw(payloads)
    z = gzip.compress(raw, compresslevel=1, mtime=0)
    how = draw(st.sampled_from(["whole", "truncate", "flip", "trailing", "members"]))
    if how == "truncate":
        z = z[:draw(st.integers(0, len(z) - 1))]
    elif how == "flip":
        z = m_flip(draw, z)
    elif how == "trailing":
        z += draw(st.sampled_from([b"\x00\x00", b"junk", b"\x1f\x8b", b"\x1f\x8b\x08"]))
    elif how == "members":
        z += gzip.compress(draw(payloads), compresslevel=1, mtime=0)
    return z


def arbitrary():
    return st.one_of(st.binary(max_size=400),
                     st.builds(lambda a, b: a + b, st.sampled_from(PREFIXES),
                               st.binary(max_size=400)))


def dump_bytes(role):
    """Payloads for one dump file: mutations of the full or the excerpted real file, gzip
    variants of those, and arbitrary bytes."""
    bases = [FULL[role], SMALL[role]]
    return st.one_of(mutated(bases), mutated([SMALL[role]]), gzipped(mutated([SMALL[role]])),
                     arbitrary())


# ----------------------------------------------------------------------------------------
# the property
# ----------------------------------------------------------------------------------------

def _folder(tmp_path) -> Path:
    """An empty folder for one example (the previous example's files removed)."""
    d = tmp_path / "example"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir()
    return d


def outcome(fn, fuzzed, files):
    """``fn()``'s result, or None after a DumpError that starts with one of ``files`` and
    names ``fuzzed``; anything else (another exception, a warning) propagates."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return fn()
        except DumpError as e:
            msg = str(e)
            assert str(fuzzed) in msg, msg
            assert msg.startswith(tuple(str(f) for f in files)), msg
            assert "\n" not in msg.rstrip(), msg
            return None


def check_frame(fr):
    assert isinstance(fr, Frame)
    n, m, k = fr.n_particles, fr.n_contacts, fr.n_wall_contacts
    for a, shape in ((fr.positions, (n, 3)), (fr.velocities, (n, 3)), (fr.radii, (n,)),
                     (fr.masses, (n,)), (fr.pair_force, (m, 3)), (fr.wall_force, (k, 3)),
                     (fr.wall_point, (k, 3))):
        assert a.shape == shape and a.dtype == np.float64 and np.isfinite(a).all()
    for a in (fr.pair_point, fr.pair_branch):
        assert a is None or (a.shape == (m, 3) and np.isfinite(a).all())
    assert (fr.radii > 0).all() and (fr.masses > 0).all()
    assert fr.ids.shape == (n,) and np.unique(fr.ids).size == n and (fr.ids >= 0).all()
    for a, size in ((fr.pair_i, n), (fr.pair_j, n), (fr.wall_particle, n)):
        assert a.dtype == np.int64 and (a.size == 0 or (a.min() >= 0 and a.max() < size))
    assert fr.pair_j.shape == (m,) and fr.wall_id.shape == (k,) and (fr.wall_id >= 0).all()
    assert isinstance(fr.step, int) and np.isfinite(fr.time)
    if fr.box is not None:
        assert fr.box.shape == (3, 2) and np.isfinite(fr.box).all()
        assert (fr.box[:, 0] <= fr.box[:, 1]).all()


def write(folder, name, data: bytes) -> Path:
    p = folder / name
    p.write_bytes(data)
    return p


def _name(role, step, data):
    return f"{STEM[role]}.{step}.dump" + (".gz" if data[:2] == b"\x1f\x8b" else "")


# ----------------------------------------------------------------------------------------
# LIGGGHTS: read_frame, iter_frames, list_steps, info, read_wall_log
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("role", ROLES)
@fuzz()
@given(data=st.data())
def test_read_frame(tmp_path, role, data):
    d = _folder(tmp_path)
    small = data.draw(st.booleans(), label="excerpt")
    src = SMALL if small else FULL
    fuzzed = data.draw(dump_bytes(role) if small else mutated([FULL[role]]), label=role)
    files = {r: write(d, _name(r, STEPS[0], fuzzed if r == role else src[r]),
                      fuzzed if r == role else src[r]) for r in ROLES}
    fr = outcome(lambda: read_frame(files["particles"], files["contacts"], files["walls"], dt=DT),
                 files[role], files.values())
    if fr is not None:
        check_frame(fr)
        assert fr.step == 12000 or role == "particles"


@fuzz(n=N // 2)
@given(data=st.data())
def test_iter_frames(tmp_path, data):
    d = _folder(tmp_path)
    role = data.draw(st.sampled_from(ROLES), label="role")
    which = data.draw(st.sampled_from(STEPS), label="step")
    src = {STEPS[0]: SMALL, STEPS[1]: SECOND}
    bases = [SMALL[role]] if which == STEPS[0] else [SECOND[role]]
    fuzzed = data.draw(st.one_of(mutated(bases), gzipped(mutated(bases))), label="bytes")
    target = None
    for s in STEPS:
        for r in ROLES:
            b = fuzzed if (r, s) == (role, which) else src[s][r]
            p = write(d, _name(r, s, b), b)
            target = p if (r, s) == (role, which) else target
    globs = [str(d / f"{STEM[r]}.*.dump*") for r in ROLES]
    frames = outcome(lambda: list(iter_frames(*globs, dt=DT)), target, list(d.iterdir()))
    if frames is not None:
        for fr in frames:
            check_frame(fr)
        steps = [fr.step for fr in frames]
        assert steps == sorted(set(steps)) and len(steps) <= 2


@fuzz()
@given(data=st.data())
def test_list_steps_and_info(tmp_path, data):
    d = _folder(tmp_path)
    role = data.draw(st.sampled_from(ROLES), label="role")
    b = data.draw(dump_bytes(role), label="bytes")
    p = write(d, _name(role, STEPS[0], b), b)
    steps = outcome(lambda: list_steps(p), p, [p])
    if steps is not None:
        assert steps and all(isinstance(s, int) for s in steps)
    res = outcome(lambda: info(p), p, [p])
    if res is not None:
        assert res["kind"] in ("custom", "local", "wall_log")
        if res["kind"] != "wall_log":
            assert res["frames"] == len(res["steps"]) == len(res["rows"]) >= 1
            assert res["steps"] == steps
            assert res["columns"] and all(n >= 0 for n in res["rows"])
            assert np.isfinite(res["box"]).all()
        else:
            assert res["rows"] >= 1


@fuzz()
@given(b=st.one_of(mutated([WALL_LOG, WALL_LOG_SMALL]), gzipped(mutated([WALL_LOG_SMALL])),
                   arbitrary()))
def test_read_wall_log_and_info(tmp_path, b):
    d = _folder(tmp_path)
    p = write(d, "walls.txt" + (".gz" if b[:2] == b"\x1f\x8b" else ""), b)
    log = outcome(lambda: read_wall_log(p), p, [p])
    if log is not None:
        assert isinstance(log, WallLog) and log and len(set(log)) == len(log)
        sizes = {a.shape for a in log.values()}
        assert len(sizes) == 1 and sizes.pop()[0] >= 1
        assert all(a.dtype == np.float64 and np.isfinite(a).all() for a in log.values())
    res = outcome(lambda: info(p), p, [p])
    if log is not None and res is not None and res["kind"] == "wall_log":
        assert res["columns"] == list(log) and res["rows"] == len(next(iter(log.values())))


@fuzz()
@given(b=arbitrary(), role=st.sampled_from(ROLES + ("log",)))
def test_arbitrary_bytes_every_entry_point(tmp_path, b, role):
    d = _folder(tmp_path)
    p = write(d, "x.dump" + (".gz" if b[:2] == b"\x1f\x8b" else ""), b)
    files = {r: write(d, f"{STEM[r]}.{STEPS[0]}.dump", SMALL[r]) for r in ROLES}
    if role in ROLES:
        files[role] = p
        fr = outcome(lambda: read_frame(files["particles"], files["contacts"], files["walls"]),
                     p, files.values())
        if fr is not None:
            check_frame(fr)
        out = outcome(lambda: list(iter_frames(files["particles"], files["contacts"],
                                               files["walls"])), p, files.values())
        for fr in out or []:
            check_frame(fr)
    else:
        outcome(lambda: read_wall_log(p), p, [p])
        outcome(lambda: read_frame(files["particles"], wall_log=p), p, [p])
    outcome(lambda: list_steps(p), p, [p])
    outcome(lambda: info(p), p, [p])


@fuzz()
@given(role=st.sampled_from(ROLES + ("log",)), data=st.data())
def test_truncation_never_reads_a_wrong_frame(tmp_path, role, data):
    """A file cut at any byte either reads exactly as the whole file (a wall log: as its first
    rows) or raises: no frame with a row cut inside its last number, no wall log with a
    shortened last value."""
    d = _folder(tmp_path)
    whole = WALL_LOG_SMALL if role == "log" else SMALL[role]
    cut = data.draw(st.integers(0, len(whole)), label="cut")
    gz = data.draw(st.booleans(), label="gzip")
    files = {r: write(d, _name(r, STEPS[0], SMALL[r]), SMALL[r]) for r in ROLES}
    full = {r: write(d, "whole." + _name(r, STEPS[0], SMALL[r]), SMALL[r]) for r in ROLES}
    b = gzip.compress(whole[:cut], mtime=0) if gz else whole[:cut]
    if role == "log":
        p = write(d, "walls.txt" + (".gz" if gz else ""), b)
        log = outcome(lambda: read_wall_log(p), p, [p])
        if log is not None:
            # cut between rows, a log is its first rows (as when it is read during the run)
            ref = read_wall_log(write(d, "whole.txt", whole))
            n = len(log[next(iter(log))])
            assert list(log) == list(ref) and all(np.array_equal(log[k], ref[k][:n]) for k in ref)
        return
    files[role] = p = write(d, _name(role, STEPS[0], b), b)
    fr = outcome(lambda: read_frame(*files.values()), p, files.values())
    if fr is not None:
        ref = read_frame(*full.values())
        for name in ("positions", "velocities", "radii", "masses", "ids", "pair_i", "pair_j",
                     "pair_force", "pair_point", "wall_particle", "wall_force", "wall_point"):
            assert np.array_equal(getattr(fr, name), getattr(ref, name)), name


@pytest.mark.parametrize("role", ROLES + ("log",))
def test_cut_inside_the_last_row_raises(tmp_path, role):
    """Every cut inside the last row (before its newline) is an error, whether the shortened
    row still has all its columns or not."""
    whole = WALL_LOG_SMALL if role == "log" else SMALL[role]
    start = whole.rstrip(b"\n").rfind(b"\n") + 1
    p = tmp_path / ("walls.txt" if role == "log" else _name(role, STEPS[0], whole))
    others = [write(tmp_path, _name(r, STEPS[0], SMALL[r]), SMALL[r]) for r in ROLES]
    for cut in range(start + 1, len(whole) - 1, max(1, (len(whole) - start) // 150)):
        p.write_bytes(whole[:cut])
        if role == "log":
            with pytest.raises(DumpError, match=re.escape(str(p)) + r": line \d+: "):
                read_wall_log(p)
            continue
        files = [p if r == role else f for r, f in zip(ROLES, others)]
        msg = re.escape(str(p)) + r": line \d+: .*(values|end of line)"
        with pytest.raises(DumpError, match=msg):
            read_frame(*files)
        with pytest.raises(DumpError, match=re.escape(str(p))):
            info(p)


def test_excerpt_is_a_valid_frame(tmp_path):
    """The fuzz bases themselves read cleanly (so the fuzzing starts from valid files)."""
    files = {r: write(tmp_path, _name(r, STEPS[0], SMALL[r]), SMALL[r]) for r in ROLES}
    fr = read_frame(files["particles"], files["contacts"], files["walls"], dt=DT)
    check_frame(fr)
    assert 5 <= fr.n_particles < 40 and fr.n_contacts >= 4 and fr.n_wall_contacts >= 2


# ----------------------------------------------------------------------------------------
# cg info on a dump whose last row is cut short
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("cut", ["last column", "half a row", "junk value", "blank row"])
def test_cli_info_reports_short_last_row(tmp_path, capsys, cut):
    text = FULL["particles"].decode().rstrip("\n")
    head, last = text.rsplit("\n", 1)
    toks = last.split()
    last = {"last column": " ".join(toks[:-1]), "half a row": " ".join(toks[:6]),
            "junk value": " ".join(toks[:-1] + ["1.0e"]), "blank row": ""}[cut]
    p = tmp_path / "part.12000.dump"
    p.write_text(head + "\n" + last + "\n")
    assert cli_main(["info", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"cg: error: {p}: line 309: "), err
    assert len(err.splitlines()) == 1
    with pytest.raises(DumpError, match=r"line 309: step 12000: "):
        info(p)
    gz = tmp_path / "part.12000.dump.gz"
    gz.write_bytes(gzip.compress(p.read_bytes()))
    with pytest.raises(DumpError, match=re.escape(f"{gz}: line 309: step 12000: ")):
        info(gz)


# ----------------------------------------------------------------------------------------
# YADE frame archives
# ----------------------------------------------------------------------------------------

YADE_BYTES = YADE_FRAME.read_bytes() if YADE_FRAME.exists() else b""
needs_yade = pytest.mark.skipif(not YADE_BYTES, reason="no YADE test frame in tests/data/yade")


def _yade_arrays():
    with np.load(YADE_FRAME) as z:
        return {k: z[k] for k in z.files}


YADE_ARRAYS = _yade_arrays() if YADE_BYTES else {}


def _stored(arrays) -> bytes:
    """The archive uncompressed (np.savez), so that byte mutations reach the .npy headers."""
    import io
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


YADE_STORED = _stored(YADE_ARRAYS) if YADE_BYTES else b""


def m_npy_header(draw, d):
    """A junk token or flipped byte inside one of the .npy headers of a stored archive."""
    heads = [m.span() for m in re.finditer(rb"\{'descr'[^\n]*\n", d)]
    if not heads:
        return d
    a, b = heads[draw(st.integers(0, len(heads) - 1))]
    head = d[a:b]
    if draw(st.booleans()):
        head = m_flip(draw, head)
    else:
        i = draw(st.integers(0, len(head)))
        j = draw(st.integers(i, min(len(head), i + 12)))
        head = head[:i] + draw(st.sampled_from(
            [b"{", b"}", b"(", b")", b"'", b",", b"#", b"\\", b"-1", b"9" * 30, b"'<U99999999'",
             b"'O'", b"'V8'", b"'<a8'", b"[('a', '<f8')]", b"None", b"True", b"1e999",
             b"(3000000000, 3000000000)", b"\x00", b"\xff"])) + head[j:]
    return d[:a] + head + d[b:]


def _bad_array(draw, a):
    how = draw(st.sampled_from(["nan", "inf", "shape", "row", "scalar", "empty", "str", "complex",
                                "bool", "object", "float", "huge", "uint64", "int8", "negative",
                                "longdouble"]))
    a = np.array(a)
    if a.dtype.kind not in "biuf" and how not in ("shape", "row", "scalar", "empty", "object"):
        a = np.zeros(a.shape)                           # e.g. 'format', 'wall_names'
    if how in ("nan", "inf") and a.size:
        a = a.astype(np.float64)
        a.reshape(-1)[draw(st.integers(0, a.size - 1))] = np.nan if how == "nan" else -np.inf
    elif how == "shape":
        a = a.reshape(-1)[:, None] if a.ndim <= 1 else a[..., :1]
    elif how == "row" and a.ndim:
        a = a[:-1] if draw(st.booleans()) else np.concatenate([a, a[:1]])
    elif how == "scalar":
        a = np.array(a.reshape(-1)[0] if a.size else 0)
    elif how == "empty":
        a = a[:0] if a.ndim else np.zeros(0)
    elif how == "str":
        a = a.astype(str)
    elif how == "complex":
        a = a.astype(complex)
    elif how == "bool":
        a = a.astype(bool)
    elif how == "object":
        a = a.astype(object)
    elif how == "float" and a.size:
        a = a.astype(np.float64) + 0.5
    elif how == "huge" and a.size:
        a = a.astype(np.float64)
        a.reshape(-1)[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from(
            [1e30, -1e300, 1.7e308, 2.0 ** 63, 2.0 ** 53 + 1]))
    elif how == "uint64" and a.size:
        a = np.abs(a).astype(np.uint64)
        a.reshape(-1)[0] = 2 ** 64 - 1
    elif how == "int8":
        a = a.astype(np.int8)
    elif how == "longdouble" and a.size:
        a = a.astype(np.longdouble)
        a.reshape(-1)[draw(st.integers(0, a.size - 1))] = np.longdouble("1e4000")
    elif how == "negative" and a.dtype.kind in "iuf":
        a = -np.abs(a.astype(np.float64 if a.dtype.kind == "f" else np.int64))
    return a


@st.composite
def yade_archive(draw):
    """The real frame's arrays with one to three of them removed, replaced or broken."""
    arrays = dict(YADE_ARRAYS)
    names = sorted(set(yio.REQUIRED) | set(arrays))
    for _ in range(draw(st.integers(1, 3))):
        name = draw(st.sampled_from(names))
        if draw(st.integers(0, 4)) == 0:
            arrays.pop(name, None)
        else:
            with np.errstate(all="ignore"):
                arrays[name] = _bad_array(draw, arrays.get(name, np.zeros(3)))
    return arrays


@st.composite
def yade_bytes(draw):
    how = draw(st.sampled_from(["truncate", "flip", "mutate", "header", "header", "arbitrary"]))
    if how == "header":
        d = YADE_STORED
        for _ in range(draw(st.integers(1, 2))):
            d = m_npy_header(draw, d)
        return d
    if how == "truncate":
        base = draw(st.sampled_from([YADE_BYTES, YADE_STORED]))
        return base[:draw(st.integers(0, len(base) - 1))]
    if how == "flip":
        return m_flip(draw, YADE_BYTES)
    if how == "mutate":
        d = YADE_BYTES
        for _ in range(draw(st.integers(1, 3))):
            d = draw(st.sampled_from([m_flip, m_insert, m_delete, m_truncate]))(draw, d)
        return d
    return draw(arbitrary())


def _check_yade(p, extra=()):
    fr = outcome(lambda: read_yade_frame(p), p, [p, *extra])
    if fr is not None:
        check_frame(fr)
    steps = outcome(lambda: yio.list_steps(p), p, [p])
    if steps is not None:
        assert len(steps) == 1 and isinstance(steps[0], int)
    frames = outcome(lambda: list(iter_yade_frames([p], dt=DT)), p, [p])
    for fr in frames or []:
        check_frame(fr)


@needs_yade
@fuzz()
@given(arrays=yade_archive(), compressed=st.booleans())
def test_yade_archive_arrays(tmp_path, arrays, compressed):
    p = _folder(tmp_path) / "frame_12000.npz"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                # numpy's warnings while writing junk
        (np.savez_compressed if compressed else np.savez)(p, **arrays)
    _check_yade(p)


@needs_yade
@fuzz()
@given(b=yade_bytes())
def test_yade_archive_bytes(tmp_path, b):
    p = write(_folder(tmp_path), "frame_12000.npz", b)
    _check_yade(p)


@needs_yade
def test_yade_real_frame_is_valid():
    check_frame(read_yade_frame(YADE_FRAME))
