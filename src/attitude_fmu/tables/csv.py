"""CSV attitude tables: read_csv, write_csv, and query-time files."""

from __future__ import annotations

import csv
import io
import os
import re
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from .. import quaternion as Q
from ._table import AttitudeTable, _concat
from ._text import (
    BLOCK,
    MAX_LINE,
    Irregular,
    arrow_float64,
    blocks,
    count_lines,
    decode,
    format_floats,
    line_blocks,
    parse_blocks,
    pyarrow_csv,
    quote,
    readline,
    text_lines,
)

_TIME_NAMES = {"t", "time", "t_s", "time_s"}
_RATE_NAMES = [
    {"w1", "w[1]", "wx", "w_x", "omega1", "omega_x"},
    {"w2", "w[2]", "wy", "w_y", "omega2", "omega_y"},
    {"w3", "w[3]", "wz", "w_z", "omega3", "omega_z"},
]
_COMMENT_KEY = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_ ]*?)\s*[:=]\s*(.*?)\s*$")


def _norm_name(s: str) -> str:
    return re.sub(r"\s+", "", s).lower()


def _float_cell(text, path, line, col, name):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(
            f"{path}, line {line}: expected a number in column {col + 1} ({name}), got {quote(text)}."
        ) from None
    if not np.isfinite(v):
        raise ValueError(
            f"{path}, line {line}: column {col + 1} ({name}) is {quote(text)}; expected a finite number."
        )
    return v


def _check_rows(path, lines, t, q):
    """Times increasing and quaternions valid, errors naming the line."""
    d = np.diff(t)
    if np.any(d <= 0.0):
        k = int(np.argmax(d <= 0.0))
        kind = "the same as" if d[k] == 0.0 else "earlier than"
        raise ValueError(
            f"{path}, line {lines[k + 1]}: time {t[k + 1]!r} is {kind} the "
            f"previous sample's {t[k]!r} (line {lines[k]}); expected strictly "
            "increasing times."
        )
    try:
        qn = Q.as_quaternion(q, "q")
    except ValueError:
        for k in range(len(q)):
            try:
                Q.as_quaternion(q[k], "q")
            except ValueError as exc:
                raise ValueError(f"{path}, line {lines[k]}: bad quaternion {q[k].tolist()}: {exc}") from None
        raise  # pragma: no cover
    return qn


def read_csv(path, *, scalar_first=False) -> AttitudeTable:
    """Read a CSV attitude table (see :func:`read_table` and ``docs/data.md``).

    Layout: optional ``# key: value`` comment lines (``# epoch: 2026-01-01T00:00:00``
    sets the epoch; other keys go to ``metadata``), then a header row, then
    one row per sample. Columns by position: time (s), four quaternion
    components (``q1 q2 q3 q4`` = ``x y z w``, or ``w x y z`` with
    ``scalar_first``), then, if the header names them ``w1 w2 w3`` (or
    ``w[1]``.., ``wx``..), body rates in rad/s, then any other columns
    (kept in ``columns``). A column named ``segment`` (integers) splits the
    table into segments. A file without a header must have 5 or 8 columns.

    The rows are parsed a block at a time straight into numpy arrays (by
    ``pyarrow.csv`` when it is installed, a block on each of up to 4
    threads, else by numpy); a file with text columns, quoted fields or
    comment lines among the rows is read line by line. Either way a line is
    at most 64 KiB and the memory taken is proportional to the samples
    returned.

    Parameters
    ----------
    path : str or path-like
        The CSV file (comma separated).
    scalar_first : bool
        The quaternion columns are ``w x y z`` (converted to ``x y z w``).

    Returns
    -------
    AttitudeTable

    Raises
    ------
    ValueError
        A malformed row or header, naming the file, the line and what was
        expected.
    """
    path = Path(path)
    with open(path, "rb") as f:
        pre = _preamble(f, path)
        try:
            if pre.irregular:
                raise Irregular
            table = _read_fast(f, path, pre, scalar_first)
        except Irregular:
            table = None
    if table is None:
        table = _read_exact(path, scalar_first)
    return table


class _Preamble:
    """What precedes the rows: metadata, epoch, header and where the rows start."""

    def __init__(self):
        self.meta = {}
        self.epoch = None
        self.header = None
        self.header_line = None
        self.data_offset = 0
        self.data_line = 1
        self.irregular = False


def _comment(pre, s):
    m = _COMMENT_KEY.match(s)
    if m:
        key, val = m.group(1).strip(), m.group(2)
        if key.lower() == "epoch":
            pre.epoch = val
        elif key == "COMMENT":
            pre.meta.setdefault(key, []).append(val)
        else:
            pre.meta[key] = val


def _preamble(f, path) -> _Preamble:
    """Comment lines and the header (line by line, bounded); ``f`` is left at the first row."""
    pre = _Preamble()
    lineno = 0
    while True:
        offset = f.tell()
        lineno += 1
        raw = readline(f, path, lineno)
        if not raw:
            pre.data_offset, pre.data_line = offset, lineno
            return pre
        if lineno == 1 and raw.startswith(b"\xef\xbb\xbf"):  # a spreadsheet's BOM
            raw = raw[3:]
            offset += 3
        s = decode(raw, path, lineno).strip()
        if not s:
            continue
        if s.startswith("#"):
            _comment(pre, s)
            continue
        cells = _cells(s, path, lineno)
        try:
            [float(c) for c in cells]
        except ValueError:
            pre.header, pre.header_line = cells, lineno
            pre.data_offset, pre.data_line = f.tell(), lineno + 1
        else:
            pre.data_offset, pre.data_line = offset, lineno
            f.seek(offset)
            if '"' in s:
                pre.irregular = True
        return pre


def _cells(s, path, lineno):
    try:
        return [c.strip() for c in next(csv.reader([s], skipinitialspace=True))]
    except csv.Error as exc:
        raise ValueError(f"{path}, line {lineno}: not a CSV row ({exc}).") from None


class _Layout:
    """The columns of a CSV: names, which are rates and extras."""

    def __init__(self, path, header, header_line, first_row_len):
        if header is None:
            ncol = first_row_len
            if ncol not in (5, 8):
                raise ValueError(
                    f"{path}, line {header_line or 1}: a CSV without a header "
                    f"needs 5 columns (t, q1..q4) or 8 (t, q1..q4, w1..w3), got {ncol}."
                )
            header = ["t", "q1", "q2", "q3", "q4"] + (["w1", "w2", "w3"] if ncol == 8 else [])
            header_line = None
        names = [_norm_name(h) for h in header]
        where = f"line {header_line}" if header_line else "header"
        shown = quote(", ".join(header))
        if len(names) < 5:
            hint = " (values must be separated by commas)" if len(names) == 1 else ""
            raise ValueError(
                f"{path}, {where}: expected at least 5 columns (t, q1, q2, q3, q4), "
                f"got {len(names)}: {shown}{hint}."
            )
        if names[0] not in _TIME_NAMES:
            raise ValueError(
                f"{path}, {where}: expected the first column to be the time "
                f"('t' or 'time', s), got {quote(header[0])}."
            )
        if len(set(names)) != len(names):
            raise ValueError(f"{path}, {where}: duplicate column names in {shown}.")
        has_w = len(names) >= 8 and all(names[5 + i] in _RATE_NAMES[i] for i in range(3))
        if not has_w and any(n in s for s in _RATE_NAMES for n in names[5:8]):
            raise ValueError(
                f"{path}, {where}: rate columns must be columns 6-8 in the order "
                f"w1, w2, w3; got {quote(', '.join(header[5:]))}."
            )
        nnum = 8 if has_w else 5
        if "segment" in names[:nnum]:
            c = names.index("segment")
            raise ValueError(
                f"{path}, {where}: column {c + 1} is named 'segment', but it is a "
                f"{'time' if c == 0 else 'quaternion' if c < 5 else 'rate'} column; "
                "the segment column must come after them."
            )
        self.header, self.names, self.where = header, names, where
        self.has_w, self.nnum, self.ncol = has_w, nnum, len(names)
        self.seg_col = names.index("segment") if "segment" in names else None


def _read_fast(f, path, pre, scalar_first):
    """All-numeric rows, a block at a time; ``Irregular`` for anything else."""
    pacsv = pyarrow_csv()
    first = f.tell()
    # the layout needs the width of the first row when there is no header
    peek = f.readline(MAX_LINE + 1)
    f.seek(first)
    if not peek.strip():
        raise Irregular  # no rows, or a blank line first: the exact path says so
    lay = _Layout(path, pre.header, pre.header_line, len(peek.split(b",")))

    def destination():
        """The arrays, of the count of rows (counted first, so that they are allocated once)."""
        with open(path, "rb") as g:
            g.seek(first)
            return _Destination(count_lines(g), lay, scalar_first)

    done, dest = False, None
    if pacsv is not None:
        done, dest = _columns_pyarrow(pacsv, f, lay, destination)
    if not done:
        f.seek(first)
        dest = dest or destination()
        _columns_numpy(f, path, pre, lay, dest)
    return _table_of(path, pre, lay, dest.cols, scalar_first, assembled=dest)


class _Destination:
    """The arrays a table is read into: ``t``, ``q``, ``w`` and the extra columns.

    ``cols`` lists the file's columns in order, each a view of the array it
    belongs in (the quaternion columns are views of ``q``, in the order of
    ``scalar_first``), so that the parsers write every value once, in place.
    The parsers :meth:`check` each block of rows once written (while it is
    in cache, and while the next block is parsed).
    """

    def __init__(self, n, lay, scalar_first):
        self.t = np.empty(n)
        self.q = np.empty((n, 4))
        self.w = np.empty((n, 3)) if lay.has_w else None
        order = [3, 0, 1, 2] if scalar_first else [0, 1, 2, 3]
        self.cols = [self.t] + [self.q[:, k] for k in order]
        if lay.has_w:
            self.cols += [self.w[:, k] for k in range(3)]
        self.cols += [np.empty(n) for _ in range(lay.nnum, lay.ncol)]

    def check(self, i, j):
        """Rows ``i:j``: times and rates finite, quaternions normalized in place (as ``_unit``).

        ``Irregular`` for anything ``_table_of`` would refuse.
        """
        w = None if self.w is None else self.w[i:j]
        if not (_finite(self.t[i:j]) and (w is None or _finite(w))):
            raise Irregular
        try:
            _unit(self.q[i:j])
        except ValueError:
            raise Irregular from None


def _finite(a) -> bool:
    """All of ``a`` finite: its sum is (else, as the sum may overflow, each value is checked)."""
    return bool(np.isfinite(np.add.reduce(a, axis=None))) or bool(np.isfinite(a).all())


#: Blocks pyarrow parses at once, one on each thread (and one more being copied):
#: the memory taken is the arrays plus about 3 blocks of text and parsed
#: values per thread.
_ARROW_THREADS = max(
    1, min(4, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)
)


def _columns_pyarrow(pacsv, f, lay, destination):
    """Columns by pyarrow's CSV reader: (True, the :class:`_Destination`), or (False, it or None).

    Blocks of lines are parsed on :data:`_ARROW_THREADS` threads (a block
    each, while the previous is copied and checked, and, at the start, while
    the rows are counted for ``destination()``); each block's table is
    dropped once copied, so that the memory taken is the arrays plus a few
    blocks. (pyarrow's streaming reader reads ahead of its consumer without
    bound: the whole file, in its buffers; its whole-file reader holds the
    whole file as text and as columns.)
    """
    import pyarrow as pa

    names = [f"c{i}" for i in range(lay.ncol)]
    opts = dict(
        read_options=pacsv.ReadOptions(column_names=names, use_threads=False, block_size=BLOCK + MAX_LINE),
        parse_options=pacsv.ParseOptions(delimiter=",", ignore_empty_lines=False),
        convert_options=pacsv.ConvertOptions(
            column_types={c: pa.float64() for c in names}, quoted_strings_can_be_null=False
        ),
    )
    dest = None
    i = 0
    pending: deque = deque()

    def take():
        nonlocal i, dest
        if dest is None:
            dest = destination()
        tbl = pending.popleft().result()
        j = i + tbl.num_rows
        if j > len(dest.t):
            raise Irregular
        for c in range(lay.ncol):
            arrow_float64(tbl.column(c), dest.cols[c][i:j])
        dest.check(i, j)
        i = j

    threads = _ARROW_THREADS
    try:
        with ThreadPoolExecutor(threads) as workers:
            # a block stays valid while it is parsed and until its table is copied
            for block in line_blocks(f, buffers=threads + 1):
                if len(pending) == threads:
                    take()
                pending.append(workers.submit(pacsv.read_csv, pa.py_buffer(block), **opts))
                if dest is None and len(pending) == threads:
                    dest = destination()  # while the first blocks are parsed
            while pending:
                take()
    except (pa.ArrowInvalid, pa.ArrowException, ValueError, Irregular):
        return False, dest  # the numpy path takes it (and names the line of any error)
    if dest is None:
        dest = destination()  # no rows (the numpy path says so)
    return i == len(dest.t), dest


def _columns_numpy(f, path, pre, lay, dest):
    """Columns by the block parser (C on :data:`_ARROW_THREADS` threads, else numpy), a block
    at a time, into ``dest`` (a :class:`_Destination`), in the order of the file."""
    out = dest.cols
    n = out[0].size
    i = 0
    for _, v in parse_blocks(blocks(f, path, pre.data_line, numbered=False), lay.ncol, b",", _ARROW_THREADS):
        j = i + len(v)
        if j > n:
            raise Irregular
        for c in range(lay.ncol):
            out[c][i:j] = v[:, c]
        dest.check(i, j)
        i = j
    if i != n:
        raise Irregular


def _table_of(path, pre, lay, cols, scalar_first, assembled=None):
    """The table from checked-or-not columns; anything wrong is ``Irregular``.

    ``assembled``: the :class:`_Destination` that ``cols`` are views of, its
    rows checked and normalized (else the columns are copied into ``t``,
    ``q`` and ``w``, and checked here).
    """
    n = cols[0].size
    if n == 0:
        raise Irregular
    if assembled is not None:
        t, q, w = assembled.t, assembled.q, assembled.w
    else:
        t = cols[0]
        order = [2, 3, 4, 1] if scalar_first else [1, 2, 3, 4]
        q = np.empty((n, 4))
        for k, c in enumerate(order):
            q[:, k] = cols[c]
        w = None
        if lay.has_w:
            w = np.empty((n, 3))
            for k in range(3):
                w[:, k] = cols[5 + k]
    if assembled is None and not (_all_finite(t) and _all_finite(q) and (w is None or _all_finite(w))):
        raise Irregular
    columns = {}
    for c in range(lay.nnum, lay.ncol):
        col = cols[c]
        if lay.names[c] in ("segment", "samples") and np.all(col == np.round(col)):
            col = col.astype(np.int64)
        columns[lay.header[c]] = col
    meta = pre.meta
    if scalar_first:
        meta.setdefault("converted_from", "scalar-first CSV columns [w, x, y, z]")
    if lay.seg_col is not None:
        seg = cols[lay.seg_col]
        if not np.all(np.isfinite(seg)):
            raise Irregular
        starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    else:
        starts = np.array([0])
    bounds = list(starts) + [n]
    try:
        qn = q if assembled is not None else _unit(q)
    except ValueError:
        raise Irregular from None
    segments = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a > 1 and not np.all(np.diff(t[a:b]) > 0.0):
            raise Irregular
        segments.append(
            AttitudeTable._trusted(
                t[a:b],
                qn[a:b],
                None if w is None else w[a:b],
                epoch=pre.epoch,
                metadata=meta,
                columns={k: v[a:b] for k, v in columns.items()},
                source=str(path),
            )
        )
    if len(segments) == 1:
        return segments[0]
    span = (min(s.span[0] for s in segments), max(s.span[1] for s in segments))
    return AttitudeTable._trusted(
        t,
        qn,
        w,
        epoch=pre.epoch,
        metadata=meta,
        segments=segments,
        span=span,
        columns=columns,
        source=str(path),
    )


#: Rows a whole-array check or conversion takes at a time (its temporaries stay small).
_ROWS = 1 << 16


def _all_finite(a) -> bool:
    """``np.isfinite(a).all()``, a block of rows at a time."""
    return all(np.isfinite(a[i : i + _ROWS]).all() for i in range(0, len(a), _ROWS))


def _unit(q):
    """Unit quaternions (in place of ``q``), refusing what ``as_quaternion`` refuses."""
    tol = Q.NORM_TOLERANCE
    for i in range(0, len(q), _ROWS):
        b = q[i : i + _ROWS]
        n = np.sqrt(np.einsum("ij,ij->i", b, b))
        if not np.all(np.abs(n - 1.0) <= tol) or not np.all(n > 0.0):
            raise ValueError("norm")
        b /= n[:, None]
    return q


def _read_exact(path, scalar_first):
    """Line by line: any layout the format allows, and the exact line of any error."""
    pre = _Preamble()
    header = None
    header_line = None
    rows: list = []
    lines: list = []
    with open(path, "rb") as f:
        for lineno, s in text_lines(f, path):
            if not s:
                continue
            if s.startswith("#"):
                _comment(pre, s)
                continue
            cells = _cells(s, path, lineno)
            if header is None and not rows:
                try:
                    [float(c) for c in cells]
                except ValueError:
                    header, header_line = cells, lineno
                    continue
            rows.append(cells)
            lines.append(lineno)
    lay = _Layout(
        path,
        header,
        header_line if header is not None else (lines[0] if lines else 1),
        len(rows[0]) if rows else 0,
    )
    header = lay.header
    if not rows:
        raise ValueError(f"{path}: no data rows after the header; expected at least one sample.")
    ncol, nnum = lay.ncol, lay.nnum
    data = np.empty((len(rows), nnum))
    for r, (cells, lineno) in enumerate(zip(rows, lines)):
        if len(cells) != ncol:
            raise ValueError(
                f"{path}, line {lineno}: expected {ncol} columns "
                f"({quote(', '.join(header))}), got {len(cells)}."
            )
        for c in range(nnum):
            data[r, c] = _float_cell(cells[c], path, lineno, c, header[c])
    t = data[:, 0]
    qraw = data[:, 1:5]
    if scalar_first:
        qraw = qraw[:, [1, 2, 3, 0]]
    w = data[:, 5:8] if lay.has_w else None
    columns = {}
    for c in range(nnum, ncol):  # extra columns: numbers if they all parse, else text
        text = [cells[c] for cells in rows]
        try:
            col = np.array([float(x) for x in text])
        except ValueError:
            col = np.array(text, dtype=object)
            if c == lay.seg_col:
                k = next(i for i, x in enumerate(text) if not _is_number(x))
                raise ValueError(
                    f"{path}, line {lines[k]}: the segment column holds "
                    f"{quote(text[k])}; expected an integer segment number."
                ) from None
        else:
            if lay.names[c] in ("segment", "samples") and np.all(col == np.round(col)):
                col = col.astype(np.int64)
        columns[header[c]] = col
    meta = pre.meta
    if scalar_first:
        meta.setdefault("converted_from", "scalar-first CSV columns [w, x, y, z]")
    if lay.seg_col is not None:
        seg = np.asarray(columns[header[lay.seg_col]], dtype=np.float64)
        bad = ~np.isfinite(seg)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ValueError(
                f"{path}, line {lines[k]}: the segment number is not finite; "
                "expected an integer segment number."
            )
        starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
        bounds = list(starts) + [len(t)]
        segments = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            qs = _check_rows(path, lines[a:b], t[a:b], qraw[a:b])
            cols = {k: v[a:b] for k, v in columns.items()}
            segments.append(
                AttitudeTable(
                    t[a:b],
                    qs,
                    None if w is None else w[a:b],
                    epoch=pre.epoch,
                    metadata=meta,
                    columns=cols,
                    source=str(path),
                )
            )
        return _concat(segments)
    qn = _check_rows(path, lines, t, qraw)
    return AttitudeTable(t, qn, w, epoch=pre.epoch, metadata=meta, columns=columns, source=str(path))


def _is_number(x):
    try:
        float(x)
    except ValueError:
        return False
    return True


def _fmt(x) -> str:
    """Shortest text that reads back to the same float64."""
    return repr(float(x))


#: Rows formatted at a time.
_WRITE_ROWS = 1 << 16


def write_csv(table: AttitudeTable, path, *, scalar_first=False) -> Path:
    """Write ``table`` as CSV: ``# epoch`` comment, header, one row per sample.

    Floats are written with the shortest representation that reads back to
    the same float64 (a lossless round trip). A multi-segment table gets a
    ``segment`` column. ``scalar_first`` writes ``[w, x, y, z]`` (header
    ``t, q0, q1, q2, q3``; read it back with ``scalar_first=True``).
    Rows are formatted a block at a time (by ``pyarrow.csv`` when installed).

    Parameters
    ----------
    table : AttitudeTable
    path : str or path-like
    scalar_first : bool

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    with open(path, "wb") as f:
        w = CsvWriter(f, table, scalar_first=scalar_first)
        w.write_rows(table, segment_ids=_segment_ids(table))
    return path


def _segment_ids(table):
    segs = table.segments
    if len(segs) == 1:
        return None
    return np.concatenate([np.full(len(s), k, dtype=np.int64) for k, s in enumerate(segs)])


class CsvWriter:
    """Writes the comment lines and header of ``table``, then its rows, block by block.

    ``template`` gives the layout (epoch, metadata, rates or not, extra
    columns); :meth:`write_rows` appends the rows of any table of that
    layout (``interpolate`` streams its output through one writer).
    """

    def __init__(self, f, template, *, scalar_first=False, segmented=None):
        self.f = f
        self.scalar_first = scalar_first
        segmented = len(template.segments) > 1 if segmented is None else segmented
        self.has_w = template.w is not None
        self.extra = [k for k in template.columns if not segmented or _norm_name(k) != "segment"]
        self.segmented = segmented
        header = ["t"] + (["q0", "q1", "q2", "q3"] if scalar_first else ["q1", "q2", "q3", "q4"])
        if self.has_w:
            header += ["w1", "w2", "w3"]
        header += self.extra
        if segmented:
            header.append("segment")
        out = [
            "# attitude-fmu table: t in s from epoch; q = [x, y, z, w] (scalar last unless "
            "noted), reference to body; w = body rate in body axes, rad/s"
        ]
        if template.epoch:
            out.append(f"# epoch: {template.epoch}")
        if scalar_first:
            out.append("# quaternion columns: scalar first (q0 = w)")
        for k, v in template.metadata.items():
            if str(k).lower() in ("epoch", "segment_comment") or not re.fullmatch(
                r"[A-Za-z_][A-Za-z0-9_ ]*", str(k)
            ):
                continue
            for item in v if isinstance(v, (list, tuple)) else [v]:
                out.append(f"# {k}: {' '.join(str(item).split())}")
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(header)
        f.write(("\n".join(out) + "\n" + buf.getvalue()).encode("utf-8"))

    def write_rows(self, table, segment_ids=None):
        """Append the rows of ``table`` (its layout must be the template's)."""
        n = len(table)
        q = table.q[:, [3, 0, 1, 2]] if self.scalar_first else table.q
        cols = [table.t] + [q[:, k] for k in range(4)]
        if self.has_w:
            cols += [table.w[:, k] for k in range(3)]
        cols += [np.asarray(table.columns[k]) for k in self.extra]
        if self.segmented:
            cols.append(np.zeros(n, np.int64) if segment_ids is None else segment_ids)
        for a in range(0, n, _WRITE_ROWS):
            b = min(n, a + _WRITE_ROWS)
            self.f.write(format_rows([c[a:b] for c in cols], ","))


def format_rows(cols, sep: str) -> bytes:
    """The lines of columns (each (n,): float, integer or text), ``sep``-separated, as bytes."""
    pacsv = pyarrow_csv()
    numeric = all(c.dtype.kind in "fiub" for c in cols)
    if pacsv is not None and numeric:
        import io as _io

        import pyarrow as pa

        tbl = pa.table({f"c{i}": c for i, c in enumerate(cols)})
        buf = _io.BytesIO()
        pacsv.write_csv(
            tbl,
            buf,
            write_options=pacsv.WriteOptions(include_header=False, delimiter=sep, quoting_style="none"),
        )
        return buf.getvalue()
    n = cols[0].size
    if all(c.dtype.kind == "f" for c in cols):
        block = np.empty((n, len(cols)))
        for k, c in enumerate(cols):
            block[:, k] = c
        lines = format_floats(block)
        text = "\n".join(lines) + "\n" if n else ""
        return (text.replace(",", sep) if sep != "," else text).encode("ascii")
    # mixed columns: each formatted on its own, rows joined
    parts = []
    for c in cols:
        if c.dtype.kind == "f":
            parts.append(format_floats(c.reshape(n, 1)))
        elif c.dtype.kind in "iub":
            parts.append([str(int(x)) for x in c.tolist()])
        else:
            parts.append([_text_cell(x) for x in c.tolist()])
    return "".join(sep.join(row) + "\n" for row in zip(*parts)).encode("utf-8")


def _text_cell(x):
    s = str(x)
    if any(ch in s for ch in ',"\n\r'):
        s = '"' + s.replace('"', '""') + '"'
    return s


def _times_file(path) -> np.ndarray:
    """Query times (s) from a text file: one per line, or the first column of a CSV.

    Blank lines and ``#`` comments are skipped; a first line that is not a
    number is taken as a header.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    values, lines = [], []
    first = True
    with open(path, "rb") as f:
        for lineno, s in text_lines(f, path):
            if not s or s.startswith("#"):
                continue
            cell = _cells(s, path, lineno)[0]
            try:
                values.append(float(cell))
            except ValueError:
                if first:
                    first = False
                    continue  # a header
                raise ValueError(f"{path}, line {lineno}: expected a time in s, got {quote(cell)}.") from None
            first = False
            lines.append(lineno)
    if not values:
        raise ValueError(f"{path}: no times found; expected one number per line.")
    t = np.array(values)
    bad = ~np.isfinite(t)
    if np.any(bad):
        raise ValueError(f"{path}, line {lines[int(np.argmax(bad))]}: time is not finite.")
    d = np.diff(t)
    if np.any(d <= 0.0):
        k = int(np.argmax(d <= 0.0))
        raise ValueError(
            f"{path}, line {lines[k + 1]}: time {t[k + 1]!r} does not follow "
            f"{t[k]!r}; expected strictly increasing times."
        )
    return t


def _csv_chunks(path, scalar_first, on_chunk):
    """Hand the CSV to ``on_chunk(k, table, last)`` a block of rows at a time (see iter_chunks).

    A file the block parser cannot take (text columns, quoted fields, comment
    lines among the rows) is read whole and handed over in pieces.
    """
    path = Path(path)
    with open(path, "rb") as f:
        pre = _preamble(f, path)
        first = f.tell()
        peek = f.readline(MAX_LINE + 1)
        f.seek(first)
        whole = pre.irregular or not peek.strip()
        if not whole:
            lay = _Layout(path, pre.header, pre.header_line, len(peek.split(b",")))
            k = -1
            prev_seg = None
            last_t = None
            try:
                # each block's first line, and the file's position after it, taken as it is
                # read (the parser reads ahead)
                read = (((n, f.tell()), block) for n, block in blocks(f, path, pre.data_line))
                for (lineno, position), v in parse_blocks(  # noqa: B007 (read after the loop)
                    read, lay.ncol, b",", _ARROW_THREADS
                ):
                    seg = v[:, lay.seg_col] if lay.seg_col is not None else np.zeros(len(v))
                    cuts = np.flatnonzero(seg[1:] != seg[:-1]) + 1
                    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(v)]):
                        if prev_seg is None or seg[a] != prev_seg:
                            if k >= 0:
                                on_chunk(k, None, True)
                            k += 1
                            prev_seg, last_t = seg[a], None
                        cols = [v[a:b, c].copy() for c in range(lay.ncol)]
                        tab = _table_of(path, pre, lay, cols, scalar_first)
                        if last_t is not None and not tab.t[0] > last_t:
                            raise Irregular
                        last_t = tab.t[-1]
                        tab.useable = (None, None)
                        tab.position = position
                        on_chunk(k, tab, False)
                if k >= 0:
                    on_chunk(k, None, True)
                return
            except Irregular as exc:
                if exc.args:  # the block the parser refused
                    lineno, _ = exc.args[0]
                if k >= 0:
                    # rows were handed over already: the exact reader names the bad line
                    _read_exact(path, scalar_first)
                    raise ValueError(
                        f"{path}: a row the block parser refused after line "
                        f"{lineno}; read it with read_table."
                    ) from None
    table = read_csv(path, scalar_first=scalar_first)
    for k, seg in enumerate(table.segments):
        for a in range(0, len(seg), 1 << 16):
            b = min(len(seg), a + (1 << 16))
            part = AttitudeTable._trusted(
                seg.t[a:b],
                seg.q[a:b],
                None if seg.w is None else seg.w[a:b],
                epoch=seg.epoch,
                metadata=seg.metadata,
                method=seg.method,
                degree=seg.degree,
                columns={c: v[a:b] for c, v in seg.columns.items()},
                source=seg.source,
            )
            part.useable = (None, None)
            on_chunk(k, part, False)
        on_chunk(k, None, True)
