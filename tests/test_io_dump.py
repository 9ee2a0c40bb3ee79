"""The dump parser itself: exact numbers, the header-run scanner, memory-mapped files.

The numeric kernel is checked against Python's ``float`` on generated tokens (every
format a DEM engine writes, and malformed ones); the run scanner (``_run_kernel``) and
the memory map against the line-by-line scan and plain reads of the same real fixtures.
"""

from __future__ import annotations

import gzip
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fabric.io import dump, dump_scan, dump_text
from fabric.io.dump import DumpError, DumpWarning, parse_numbers, read_dump

DATA = Path(__file__).parent / "data"
SERIES = sorted((DATA / "lammps" / "series").glob("atoms_*.dump.gz"), key=lambda p: int(p.name.split("_")[1][:-8]))
PAIRS = sorted((DATA / "lammps" / "series").glob("pairs_*.dump.gz"), key=lambda p: int(p.name.split("_")[1][:-8]))

FORMATS = ["%.9g", "%.15g", "%.17g", "%g", "%.6e", "%.12e", "%.3f", "%.10f", "%d"]


def _parse(text: str, ncols: int, threads: int = 1) -> np.ndarray:
    raw = text.encode()
    values = parse_numbers([(raw, [0], [len(raw)])], [f"c{k}" for k in range(ncols)], text.count("\n"),
                           threads=threads, counts=[[text.count("\n")]])
    return np.stack([values[f"c{k}"] for k in range(ncols)], axis=1)


def _expected(rows) -> np.ndarray:
    return np.array([[float(t) for t in row] for row in rows])


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
tokens = st.one_of(
    st.builds(lambda x, f: f % x if f != "%d" else "%d" % int(max(min(x, 9e18), -9e18)), finite, st.sampled_from(FORMATS)),
    st.builds(repr, finite),
    st.sampled_from(["0", "-0", "+0", "-0.0", "0e0", "1e-300", "-2.5E+10", "1.", ".5", "-.5", "+7", "nan", "inf",
                     "-inf", "123456789012345678901234567890", "0.000000000000000000000001",
                     "9007199254740993", "1e22", "1e23", "4.9e-324"]),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.lists(tokens, min_size=3, max_size=3), min_size=1, max_size=40))
def test_every_token_parses_as_pythons_float(rows):
    """Bit for bit what ``float(token)`` gives, fast path or not (NaN where NaN)."""
    text = "".join(" ".join(row) + "\n" for row in rows)
    got, expected = _parse(text, 3), _expected(rows)
    np.testing.assert_array_equal(got, expected)
    assert np.array_equal(np.signbit(got), np.signbit(expected))  # -0.0 stays -0.0


@pytest.mark.parametrize("fmt", FORMATS[:-1])
def test_random_values_in_every_format_parse_exactly(fmt):
    rng = np.random.default_rng(7)
    values = rng.normal(size=(4000, 5)) * 10.0 ** rng.integers(-12, 12, size=(4000, 5))
    rows = [[fmt % v for v in row] for row in values]
    text = "".join(" ".join(row) + " \n" for row in rows)  # LIGGGHTS writes a trailing space
    np.testing.assert_array_equal(_parse(text, 5), _expected(rows))
    np.testing.assert_array_equal(_parse(text, 5, threads=2), _expected(rows))


@pytest.mark.parametrize("token", ["1.5x", "--1", "1e", "1e+", ".", "e5", "1e12345", "0x10", "1,5", "1.2.3"])
def test_malformed_tokens_name_the_line_and_column(tmp_path, token):
    text = ("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n3\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\n"
            f"ITEM: ATOMS id x y\n1 0.5 0.5\n2 {token} 0.25\n3 0.1 0.2\n")
    path = tmp_path / "bad.dump"
    path.write_text(text)
    if token == "1e12345":  # a number after all: an overflow to inf, as float() says
        assert read_dump(path).rows["x"].tolist() == [0.5, float("inf"), 0.1]
        return
    with pytest.raises(DumpError, match=re.escape(f"bad.dump:11: column 'x' holds '{token}'")):
        read_dump(path)


def test_rows_with_a_missing_value_name_the_line(tmp_path):
    text = ("ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\n"
            "ITEM: ATOMS id x y\n1 0.5 0.5\n2 0.25\n")
    (tmp_path / "short.dump").write_text(text)
    with pytest.raises(DumpError, match=r"short.dump:11: 2 values where the header names 3 columns"):
        read_dump(tmp_path / "short.dump")


# ----------------------------------------------------------------------------- runs of headers


def _one_file(tmp_path, paths, name="all.dump", transform=lambda text, k: text) -> Path:
    """The per-step files written as one file, as ``dump ... all.dump`` (no ``*``) would."""
    out = tmp_path / name
    out.write_text("".join(transform(gzip.open(p, "rt").read(), k) for k, p in enumerate(paths)))
    return out


def _same(a, b):
    assert a.rows.equals(b.rows)
    assert a.snapshots.equals(b.snapshots)
    for x, y in zip(a.headers, b.headers, strict=True):
        assert (x.line, x.step, x.count, x.body, x.body_line, x.columns, x.units, x.kind) == \
               (y.line, y.step, y.count, y.body, y.body_line, y.columns, y.units, y.kind)
        assert np.array_equal(x.time, y.time, equal_nan=True)
        assert all(np.array_equal(p, q) for p, q in zip(x.box[:3], y.box[:3])) and x.box[3] == y.box[3]


def _both(monkeypatch, path, **kw):
    monkeypatch.setattr(dump_scan, "_RUNS", True)
    fast = read_dump(path, **kw)
    monkeypatch.setattr(dump_scan, "_RUNS", False)
    slow = read_dump(path, **kw)
    return fast, slow


@pytest.mark.parametrize("series", [SERIES, PAIRS], ids=["atoms", "pairs"])
def test_runs_of_headers_equal_the_line_by_line_scan(tmp_path, monkeypatch, series):
    path = _one_file(tmp_path, series)
    fast, slow = _both(monkeypatch, path)
    _same(fast, slow)
    assert len(fast.headers) == len(series)


def test_runs_with_time_units_triclinic_boxes_and_a_change_of_columns(tmp_path, monkeypatch):
    """UNITS only in the first header, TIME in all, a tilted box that changes, and the
    columns changing half way (a new run starts there)."""

    def edit(text, k):
        lines = text.split("\n")
        lines[4] = "ITEM: BOX BOUNDS xy xz yz pp pp pp"
        lines[5:8] = [f"{lines[5 + r]} {0.001 * (k + 1) * (r - 1):.6g}" for r in range(3)]
        if k >= 15:
            lines[8] = lines[8].replace("radius", "diameter")
        head = ("ITEM: UNITS\nsi\n" if k == 0 else "") + f"ITEM: TIME\n{0.08 + 2e-6 * 160 * k!r}\n"
        return head + "\n".join(lines)

    path = _one_file(tmp_path, SERIES, transform=edit)
    fast, slow = _both(monkeypatch, path)
    _same(fast, slow)
    assert fast.units == "si" and fast.snapshots["triclinic"][1:].all()
    assert fast.rows["diameter"].notna().sum() == 15 * 150


def test_a_snapshot_cut_short_inside_a_run(tmp_path, monkeypatch):
    path = _one_file(tmp_path, SERIES)
    text = path.read_bytes()
    path.write_bytes(text[: len(text) * 2 // 3])
    with pytest.warns(DumpWarning, match="is incomplete"):
        fast = read_dump(path)
    monkeypatch.setattr(dump_scan, "_RUNS", False)
    with pytest.warns(DumpWarning, match="is incomplete"):
        slow = read_dump(path)
    _same(fast, slow)
    with pytest.raises(DumpError, match="is incomplete"):
        read_dump(path, strict=True)


def test_a_count_that_lies_inside_a_run_names_the_line(tmp_path):
    def edit(text, k):
        return text.replace("\n150\n", "\n151\n") if k == 7 else text

    path = _one_file(tmp_path, SERIES, transform=edit)
    with pytest.raises(DumpError, match=r"all.dump:\d+: snapshot at step 1120 declares 151 atoms but has 150"):
        read_dump(path)


# ----------------------------------------------------------------------------- memory map


def test_mapped_and_read_files_give_the_same_dump(tmp_path, monkeypatch):
    path = _one_file(tmp_path, SERIES)
    monkeypatch.setattr(dump_text, "_MAP_BYTES", 0)
    mapped = read_dump(path)
    assert type(dump.read_text(path)[0]).__name__ == "mmap"
    monkeypatch.setattr(dump_text, "_MAP_BYTES", 1 << 60)
    read = read_dump(path)
    assert isinstance(dump.read_text(path)[0], bytes)
    _same(mapped, read)


def test_mapped_files_keep_their_errors(tmp_path, monkeypatch):
    monkeypatch.setattr(dump_text, "_MAP_BYTES", 0)
    (tmp_path / "empty.dump").write_text("")
    with pytest.raises(DumpError, match="empty.dump: the file is empty"):
        read_dump(tmp_path / "empty.dump")
    (tmp_path / "blank.dump").write_text("\n\n   \n")
    with pytest.raises(DumpError, match="blank.dump: the file is empty"):
        read_dump(tmp_path / "blank.dump")
    (tmp_path / "x.npz").write_bytes(b"PK\x03\x04" + b"\x00" * 64)
    with pytest.raises(DumpError, match="a zip archive"):
        read_dump(tmp_path / "x.npz")
    path = _one_file(tmp_path, SERIES[:3])
    text = path.read_bytes()
    path.write_bytes(text[:-100])
    with pytest.warns(DumpWarning, match="is incomplete"):
        assert len(read_dump(path).snapshots) == 2


def test_a_gzip_series_read_on_several_threads_is_the_one_thread_dump(monkeypatch):
    """Files (here: of any size) are decompressed ahead in a thread pool; order and values
    do not change."""
    files = SERIES[::-1]  # named out of step order too
    monkeypatch.setattr(dump, "_MIN_TASK_BYTES", 0)
    _same(read_dump(files, threads=3), read_dump(files, threads=1))


# ----------------------------------------------------------------------------- listing and digits


_HEAD = b"ITEM: TIMESTEP\n160\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp pp\n0 1\n0 1\n0 1\nITEM: ATOMS id x\n"


def _first_header_or_error(path, limit):
    from fabric.io import dump_series

    dump_series._first_header_of.cache_clear()
    try:
        return dump_series.first_header(str(path), limit)
    except DumpError as err:
        return str(err)


@settings(max_examples=80, deadline=None)
@given(lead=st.sampled_from([b"", b"ITEM: TIME\n0.5\n", b" " * 5000, b"\n" * 3, b"ITEM: UNITS\nsi\n" + b"#" * 4090 + b"\n"]),
       step=st.sampled_from([b"160", b" 7 ", b"abc", b""]), rows=st.integers(0, 9000), cut=st.integers(0, 80000),
       limit=st.sampled_from([1 << 20, 100, 5000]))
def test_first_header_decides_on_a_few_kib_as_on_64(tmp_path_factory, lead, step, rows, cut, limit):
    """first_header reads 4 KiB of a plain dump first (a series of thousands of files is listed
    before any worker starts): the same step, ``ITEM: TIME`` flag, None or error message as with
    the 64 KiB first read it had, wherever the file is cut."""
    from fabric.io import dump_series

    path = tmp_path_factory.mktemp("head") / "atoms.dump"
    path.write_bytes((lead + _HEAD.replace(b"160", step) + b"1 0.5\n" * rows)[:cut])
    small = _first_header_or_error(path, limit)
    assert dump_series._FIRST_READ == 4096
    try:
        dump_series._FIRST_READ = 1 << 16  # the code path it had: 64 KiB first
        assert _first_header_or_error(path, limit) == small
    finally:
        dump_series._FIRST_READ = 4096
        dump_series._first_header_of.cache_clear()


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e300, 1e300).filter(lambda x: x != 0), min_size=1, max_size=30),  # %.1g keeps them finite
       st.integers(1, 17))
def test_printed_digits_counts_the_shortest_repr(values, printed):
    """printed_digits counts each value's shortest round-trip digits (Python's repr) as
    numpy's format_float_scientific(unique=True) does, for any float, printed with any digits."""
    from fabric.io.dump_checks import printed_digits

    values = np.array([float(f"%.{printed}g" % v) for v in values])
    numpy_digits = max(len(np.format_float_scientific(x, unique=True, trim="-").split("e")[0].replace("-", "")
                           .replace(".", "").lstrip("0")) for x in values)
    assert printed_digits(values, least=1) == min(numpy_digits, 17)
    assert printed_digits(values) == min(max(numpy_digits, 6), 17)
    assert numpy_digits <= printed
