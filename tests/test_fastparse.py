"""The compiled table parser of the text-dump reader (cg.io.fastparse, issue 14): the values it
gives are np.loadtxt's, bit for bit, for every number format, on and off its fast path, in
blocks cut into many parallel chunks; whatever the thread count; and a row that is not plain
numbers goes to the reference parser, which names the line."""
import numba
import numpy as np
import pytest

from cg.io import DumpError, read_dump
from cg.io.liggghts import _parse_rows

FORMATS = ["%.10g", "%.17g", "%.6e", "%g", "%.3f", "%.15g", "%.0f", "%.20e"]


def _values(n=6000, ncol=7, seed=3):
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((n, ncol)) * 10.0 ** rng.uniform(-35, 35, (n, ncol))
    v[::97, 2] = 0.0
    v[::89, 3] = -0.0
    v[::53, 4] = np.round(v[::53, 4])        # integers, as ids are
    return v


def _text(v, fmt, sep=" "):
    return "".join(sep.join(fmt % x for x in row) + "\n" for row in v)


def _bits(a):
    return np.ascontiguousarray(a).view(np.int64)


@pytest.mark.parametrize("fmt", FORMATS)
def test_parser_equals_loadtxt_bit_for_bit(fmt):
    v = _values()
    txt = _text(v, fmt)
    b = txt.encode()
    ref = np.loadtxt(txt.splitlines(), ndmin=2)
    out, clean = _parse_rows(b, 0, len(b), len(v), v.shape[1])
    assert clean and len(b) > 64 * 65536 // 10      # several parallel chunks
    np.testing.assert_array_equal(_bits(out), _bits(ref))


def test_tokens_at_the_edges_of_the_fast_path():
    toks = ["+.5", "5.", "-0", "0e0", "1E+05", "2e-3", ".0", "9007199254740993", "9007199254740992", "9007199254740993e1", "9007199254740995e-1",
            "1234567890123456789", "18446744073709551617", "12345678901234567890123", "1.2345678901234567e-17",
            "1e22", "1e23", "1e-22", "1e-23", "123e-25", "4.9e-324", "1.7976931348623157e308",
            "0.00000000000000000000000000001234", "-7.25e+21", "3\t", "\t4", "  -2"]
    # one token a row: a row with any token off the fast path is parsed whole by float()
    b = "".join(f"{t} 7\n" for t in toks).encode()
    ref = np.loadtxt(b.decode().splitlines(), ndmin=2)
    out, clean = _parse_rows(b, 0, len(b), len(toks), 2)
    assert clean
    np.testing.assert_array_equal(_bits(out), _bits(ref))


def test_result_does_not_depend_on_the_thread_count():
    v = _values(n=20000, seed=5)
    b = _text(v, "%.10g").encode()
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one, _ = _parse_rows(b, 0, len(b), len(v), v.shape[1])
    finally:
        numba.set_num_threads(threads)
    many, _ = _parse_rows(b, 0, len(b), len(v), v.shape[1])
    np.testing.assert_array_equal(_bits(one), _bits(many))


@pytest.mark.parametrize("row", [b"1 2 x\n", b"1 2 3 4\n", b"1 2\n", b"1 nan 3\n", b"1_0 2 3\n",
                                 b"1e 2 3\n", b"- 2 3\n", b"1.2.3 2 3\n", b"1e400 2 3\n",
                                 b"1 2 3\r\n", b"0x1p3 2 3\n", b"1:5 2 3\n", b"2 3 1e5:\n"])
def test_rows_not_plain_numbers_go_to_the_reference_parser(row):
    b = b"1 2 3\n" * 5 + row + b"4 5 6\n"
    _, clean = _parse_rows(b, 0, len(b), 7, 3)
    assert not clean


def _dump(path, rows, nl="\n"):
    head = ["ITEM: TIMESTEP", "10", "ITEM: NUMBER OF ATOMS", str(len(rows)), "ITEM: BOX BOUNDS ff ff ff",
            "0 1", "0 1", "0 1", "ITEM: ATOMS id type x y z"]
    path.write_bytes((nl.join(head + rows) + nl).encode())
    return path


def test_dump_read_equals_loadtxt_and_crlf_and_errors_name_the_line(tmp_path):
    rng = np.random.default_rng(7)
    x = rng.uniform(-1, 1, (3000, 3)) * 10.0 ** rng.uniform(-30, 5, (3000, 3))
    rows = [f"{i + 1} 1 " + " ".join("%.10g" % c for c in r) for i, r in enumerate(x)]
    ref = np.loadtxt(rows, ndmin=2)
    lf = read_dump(_dump(tmp_path / "lf.dump", rows))[0].data
    crlf = read_dump(_dump(tmp_path / "crlf.dump", rows, "\r\n"))[0].data
    np.testing.assert_array_equal(_bits(lf), _bits(ref))
    np.testing.assert_array_equal(_bits(crlf), _bits(ref))
    bad = list(rows)
    bad[1234] = bad[1234].replace(" 1 ", " one ", 1)
    with pytest.raises(DumpError, match=r"bad\.dump: line 1244: .*column 'type' holds non-numeric value 'one'"):
        read_dump(_dump(tmp_path / "bad.dump", bad))
