"""The numeric bodies of a dump's snapshots parsed in one pass: a numba kernel (exact, as
Python's ``float``, for up to 15 significant digits), threads over long stretches, and
``pyarrow.csv`` or ``pandas.read_csv`` for what the kernel leaves."""

from __future__ import annotations

import io
import os

import numpy as np
import pandas as pd
from llvmlite import ir as _ir
from numba import types as _types
from numba.extending import intrinsic as _intrinsic

from ..errors import DumpError
from ..kinematics.compiled import lazy as _lazy  # (numba's njit, cached versions read without the registries)
from .dump_scan import skip_lines

try:  # optional fallback for numbers the numba kernel leaves to others (e.g. %.17g)
    import pyarrow as _pa
    import pyarrow.csv as _pacsv
except ImportError:  # pragma: no cover - exercised where pyarrow is absent
    _pa = _pacsv = None


def parse_numbers(buffers, names: list[str], nrows: int, where=None, threads: int | None = None,
                  counts=None) -> dict[str, np.ndarray]:
    """Parse whitespace-separated numeric rows into float64 columns.

    A numba kernel (:func:`_parse_block`) reads the bodies in place, in one pass, and
    exactly (as Python's ``float``) for the usual dump formats; where too many tokens
    fall outside its fast path (e.g. 17-digit ``%.17g`` output), ``pyarrow.csv`` or
    pandas's C engine parse the joined bodies instead.

    Parameters
    ----------
    buffers : list of (bytes, starts, ends)
        A file's text and the byte ranges of its bodies (rows separated by ``\\n``).
    names : list of str
        One name per column.
    nrows : int
        Rows in all (the snapshots' NUMBER OF ATOMS / ENTRIES).
    where : callable, optional
        ``where(row) -> "file:line"`` for error messages.
    threads : int, optional
        Threads parsing independent stretches of rows at once (the kernel releases the
        GIL); ``os.cpu_count()`` by default, 1 for one pass in this thread. The result
        is the same whatever the number; on any malformed row the serial path runs
        again so that errors are those of the one-thread pass.
    counts : list of lists of int, optional
        Rows of each body (NUMBER OF ATOMS / ENTRIES), per buffer: where to split them.

    Returns
    -------
    dict of str to (nrows,) float64 ndarray
    """
    out = np.empty((len(names), nrows))
    workers = thread_count(threads)
    # threads only for large bodies: with many small files, the Python work around each
    # one (holding the GIL) costs more than a second thread gains
    if workers > 1 and counts is not None and nrows >= 2 * _MIN_TASK_ROWS * len(buffers):
        done = _parse_threaded(buffers, counts, names, nrows, where, out, workers)
        if done is not None:
            return done
    row = 0
    for text, starts, ends in buffers:
        data = np.frombuffer(text, dtype=np.uint8)
        slow = np.empty((max(64, nrows // 20), 4), dtype=np.int64)
        first = row
        row, nslow, bad = _parse_block(data, np.asarray(starts, np.int64), np.asarray(ends, np.int64), row,
                                       len(names), _POW10, out, slow)
        if bad >= 0:
            _locate(b"".join(text[s:e] for s, e in zip(starts, ends)), names,
                    where and (lambda r, first=first: where(first + r)))
        if nslow < 0:  # mostly tokens beyond the fast path: let a general parser have it all
            return _parse_other(b"".join(t[s:e] for t, ss, ee in buffers for s, e in zip(ss, ee)), names, where)
        for r, col, start, end in slow[:nslow]:
            token = text[start:end]
            try:
                out[col, r] = float(token)
            except ValueError:
                loc = where(int(r)) if where else f"row {r + 1}"
                raise DumpError(f"{loc}: column {names[col]!r} holds {token.decode('ascii', 'replace')!r}, "
                                "not a number") from None
    if row != nrows:
        raise DumpError(f"{where(0) if where else 'rows'}: parsed {row} rows where the headers declare {nrows}")
    return {name: out[k] for k, name in enumerate(names)}


_MIN_TASK_ROWS = 20000  # rows below which a stretch is not worth a thread of its own


def thread_count(threads: int | None) -> int:
    """Threads to use: ``os.cpu_count()`` for None, else at least 1."""
    return (os.cpu_count() or 1) if threads is None else max(1, int(threads))


def _split(array, starts, ends, counts, pieces):
    """Cut one buffer's bodies into ``pieces`` stretches of about equal rows at line
    starts: lists of (starts, ends, first row, rows)."""
    total = int(sum(counts))
    cum = np.concatenate([[0], np.cumsum(counts)])
    cuts = [total * j // pieces for j in range(pieces + 1)]
    where = []  # (body index, byte position) of each cut
    for r in cuts:
        k = min(int(np.searchsorted(cum, r, side="right") - 1), len(counts) - 1)
        if r >= total:
            where.append((len(counts) - 1, int(ends[-1])))
            continue
        pos, got = skip_lines(array, int(starts[k]), r - int(cum[k]))
        if got != r - cum[k]:
            return None
        where.append((k, int(pos)))
    out = []
    for j in range(pieces):
        (k0, p0), (k1, p1) = where[j], where[j + 1]
        ss = [p0] + [int(starts[k]) for k in range(k0 + 1, k1 + 1)]
        ee = [int(ends[k]) for k in range(k0, k1)] + [p1]
        out.append((np.asarray(ss, np.int64), np.asarray(ee, np.int64), cuts[j], cuts[j + 1] - cuts[j]))
    return out


def _parse_threaded(buffers, counts_of, names, nrows, where, out, workers):
    """:func:`parse_numbers` over stretches of rows in a thread pool, or None where the
    one-thread pass must decide (a malformed row, too many slow tokens in a stretch,
    bodies whose rows are not their lines)."""
    from concurrent.futures import ThreadPoolExecutor

    tasks = []  # (buffer index, data, starts, ends, first row, rows)
    row = 0
    for b, ((text, starts, ends), counts) in enumerate(zip(buffers, counts_of)):
        data = np.frombuffer(text, dtype=np.uint8)
        total = int(sum(counts))
        pieces = max(1, min(workers, total // _MIN_TASK_ROWS))
        parts = _split(data, starts, ends, counts, pieces) if pieces > 1 else \
            [(np.asarray(starts, np.int64), np.asarray(ends, np.int64), 0, total)]
        if parts is None:
            return None
        tasks.extend((b, data, ss, ee, row + r0, rows) for ss, ee, r0, rows in parts)
        row += total
    if row != nrows:
        return None

    def run(task):
        b, data, ss, ee, r0, rows = task
        slow = np.empty((max(64, rows // 20), 4), dtype=np.int64)
        got, nslow, bad = _parse_block(data, ss, ee, 0, len(names), _POW10, out[:, r0:r0 + rows], slow)
        return got == rows and bad < 0 and nslow >= 0, slow[:max(nslow, 0)], r0

    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(run, tasks))
    if not all(ok for ok, _, _ in results):
        return None
    # the one-thread pass, file by file: too many slow tokens -> a general parser for all
    for b, (text, starts, ends) in enumerate(buffers):
        mine = [(slow, r0) for (ok, slow, r0), t in zip(results, tasks) if t[0] == b]
        if sum(len(slow) for slow, _ in mine) > max(64, nrows // 20):
            return _parse_other(b"".join(t[s:e] for t, ss, ee in buffers for s, e in zip(ss, ee)), names, where)
        for slow, r0 in mine:
            for r, col, start, end in slow:
                token = text[start:end]
                r = int(r) + r0
                try:
                    out[col, r] = float(token)
                except ValueError:
                    loc = where(r) if where else f"row {r + 1}"
                    raise DumpError(f"{loc}: column {names[col]!r} holds {token.decode('ascii', 'replace')!r}, "
                                    "not a number") from None
    return {name: out[k] for k, name in enumerate(names)}


def _parse_other(buf, names, where):
    first = bytes(buf[: bytes(buf[:65536]).find(b"\n") + 1 or len(buf)])
    trailing = first.endswith(b" \n") or first.endswith(b" ")
    regular = not (b"  " in first or first.startswith(b" ") or b"\t" in first or b"\r" in first)
    if _pacsv is not None and regular:
        try:
            return _parse_arrow(buf, names, trailing)
        except (_pa.ArrowInvalid, _pa.ArrowTypeError):
            pass  # irregular rows somewhere: find them or fall back to pandas
    return _parse_pandas(buf, names, where)


_POW10 = np.array([10.0**k for k in range(23)])


@_intrinsic
def _byte(typingctx, buf, i):
    """``buf[i]`` as int64 without numba's negative-index wraparound (``0 <= i <
    buf.size`` is the caller's duty): it costs three instructions a byte in the
    parser's inner loops (about 30 % of its time)."""
    sig = _types.int64(buf, _types.int64)

    def codegen(context, builder, signature, args):
        array = context.make_array(signature.args[0])(context, builder, args[0])
        pointer = builder.gep(array.data, [args[1]], inbounds=True)
        return builder.zext(builder.load(pointer), _ir.IntType(64))

    return sig, codegen


@_lazy(nogil=True, error_model="numpy")
def _parse_block(buf, starts, ends, row, ncols, pow10, out, slow):
    """Parse rows of ncols whitespace-separated numbers into out[col, row] (float64).

    Exact (correctly rounded) for tokens of <= 15 significant digits and decimal
    exponents within +-22 (Clinger's fast path: an exact integer mantissa times or
    over an exact power of ten, one rounding); other tokens (nan, inf, long or odd
    ones) are listed in ``slow`` (row, col, start, end) for Python's float().
    ``buf[starts[k]:ends[k]]`` are the bodies; rows go to ``out[:, row:]``.
    Returns (next row, number of slow tokens or -1 if ``slow`` is full, first
    malformed row or -1).
    """
    nslow = 0
    col = 0
    nrows = out.shape[1]
    for k in range(starts.size):
        i = starts[k]
        n = ends[k]
        while i < n:
            c = _byte(buf, i)
            if c == 32 or c == 9 or c == 13:
                i += 1
                continue
            if c == 10:
                if col != 0:
                    if col != ncols:
                        return row, nslow, row
                    row += 1
                    col = 0
                i += 1
                continue
            # a token: sign, digits, '.', digits, exponent; d is the next byte - '0'
            # The integer and fraction digits in one loop (a '.' sets where the fraction starts):
            # 1-5 % slower than two loops written out (400k x 8 '%.10g' numbers, CPU time side by
            # side, session 6), the same bits; as an njit helper called twice, ~15 % slower.
            start = i
            neg = c == 45
            signed = (c == 45) | (c == 43)
            i += signed
            mant = 0
            digits = 0  # significant digits: from the first non-zero one
            d = _byte(buf, i) - 48 if i < n else -1
            fraction = -1  # where the digits after '.' start, once a '.' is read
            while True:
                if 0 <= d <= 9:
                    mant = mant * 10 + d
                    digits += mant != 0
                elif d == -2 and fraction < 0:  # '.'
                    fraction = i + 1
                else:
                    break
                i += 1
                d = _byte(buf, i) - 48 if i < n else -1
            if fraction < 0:
                exp10 = 0
                seen = i > start + signed
            else:
                exp10 = fraction - i
                seen = i > start + signed + 1
            ok = seen and digits <= 15
            if seen and (d == 53 or d == 21):  # 'e' or 'E'
                i += 1
                eneg = False
                if i < n:
                    s = _byte(buf, i)
                    eneg = s == 45
                    i += (s == 45) | (s == 43)
                e = 0
                first = i
                d = _byte(buf, i) - 48 if i < n else -1
                while 0 <= d <= 9:
                    e = e * 10 + d
                    i += 1
                    d = _byte(buf, i) - 48 if i < n else -1
                if i == first or i - first > 4:
                    ok = False
                exp10 += -e if eneg else e
            if i < n and not (d == -16 or d == -38 or d == -39 or d == -35):  # not ' ' '\n' '\t' '\r'
                ok = False
                while i < n:
                    c = _byte(buf, i)
                    if c == 32 or c == 10 or c == 9 or c == 13:
                        break
                    i += 1
            if col >= ncols or row >= nrows:
                return row, nslow, row
            if ok and -22 <= exp10 <= 22:
                v = float(mant)
                v = v * pow10[exp10] if exp10 >= 0 else v / pow10[-exp10]
            elif ok and mant == 0:
                v = 0.0
            else:
                ok = False
                v = np.nan
            if not ok:
                if nslow >= slow.shape[0]:
                    return row, -1, -1
                slow[nslow, 0] = row
                slow[nslow, 1] = col
                slow[nslow, 2] = start
                slow[nslow, 3] = i
                nslow += 1
            out[col, row] = -v if neg else v
            col += 1
    if col != 0:
        if col != ncols:
            return row, nslow, row
        row += 1
    return row, nslow, -1


def _parse_arrow(buf, names, trailing):
    cols = list(names) + (["_trailing_"] if trailing else [])
    table = _pacsv.read_csv(
        _pa.py_buffer(buf),
        read_options=_pacsv.ReadOptions(column_names=cols, block_size=1 << 24),
        parse_options=_pacsv.ParseOptions(delimiter=" ", quote_char=False, double_quote=False),
        convert_options=_pacsv.ConvertOptions(
            column_types={c: _pa.float64() for c in names},
            include_columns=list(names),
            strings_can_be_null=False,
            quoted_strings_can_be_null=False,
        ),
    )
    return {c: table.column(c).to_numpy() for c in names}


def _parse_pandas(buf, names, where):
    extra = ["_extra1_", "_extra2_"]
    try:
        frame = pd.read_csv(
            io.BytesIO(bytes(buf)), sep=r"\s+", header=None, names=list(names) + extra,
            dtype=np.float64, engine="c", na_filter=True, skip_blank_lines=True,
        )
    except ValueError:
        frame = None
    if frame is not None and len(frame) == bytes(buf).count(b"\n") + (not bytes(buf).endswith(b"\n")):
        ragged = frame[extra].notna().any(axis=1) | frame[list(names)].isna().any(axis=1)
        if not ragged.any():
            return {c: frame[c].to_numpy() for c in names}
    _locate(buf, names, where)  # raises with file:line where the rows are malformed
    if frame is None:
        raise DumpError(f"{where(0) if where else 'rows'}: the rows could not be parsed as numbers")
    return {c: frame[c].to_numpy() for c in names}  # only literal nan: kept


def _locate(buf, names, where):
    """Find the first malformed row (slow, Python: on the error path only) and raise."""
    for row, raw in enumerate(bytes(buf).split(b"\n")):
        if not raw.strip():
            continue
        tokens = raw.split()
        loc = where(row) if where else f"row {row + 1}"
        if len(tokens) != len(names):
            raise DumpError(
                f"{loc}: {len(tokens)} values where the header names {len(names)} columns "
                f"({' '.join(names[:8])}{' ...' if len(names) > 8 else ''})"
            )
        for name, tok in zip(names, tokens):
            try:
                float(tok)
            except ValueError:
                raise DumpError(f"{loc}: column {name!r} holds {tok.decode('ascii', 'replace')!r}, not a number") from None
