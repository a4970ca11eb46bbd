"""Attitude tables: CSV and CCSDS AEM (KVN) files in and out.

One in-memory form, :class:`AttitudeTable`, in the conventions of the whole
package:

* ``t`` : seconds from ``epoch`` (float64, strictly increasing per segment);
* ``q`` : quaternions ``[x, y, z, w]``, scalar LAST, Hamilton, describing the
  attitude of the body relative to the reference frame
  (``v_ref = R(q) v_body``, "reference to body");
* ``w`` : body rate in BODY axes, rad/s, with ``q' = 1/2 q (x) [w, 0]``
  (or ``None`` when the file carries no rates).

Every conversion from another convention (scalar-first exports, CCSDS AEM
``QUATERNION_TYPE``/``ATTITUDE_DIR``, rates in deg/s or in reference axes,
quaternion derivatives) happens in this module and nowhere else.

:func:`read_table` chooses the format from the content (a file whose first
non-blank line is ``CCSDS_AEM_VERS = ...`` is an AEM) or the extension;
:func:`write_table` chooses it from the extension (``.csv`` or ``.aem``).
A malformed file raises ``ValueError`` whose message names the file, the
line number and what was expected; nothing is silently dropped.
"""

from __future__ import annotations

import csv
import os
import re
from pathlib import Path

import numpy as np

from . import quaternion as Q
from ._checks import as_array, as_times

__all__ = ["AttitudeTable", "SegmentedInterpolator", "read_table", "write_table",
           "read_csv", "write_csv", "read_aem", "write_aem"]


# ---------------------------------------------------------------------------
# The in-memory table
# ---------------------------------------------------------------------------

class AttitudeTable:
    """Time-tagged attitude samples, in this package's conventions.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times, s from ``epoch``. Strictly increasing within a segment;
        a multi-segment table may repeat a boundary time (see ``segments``).
    q : array_like, shape (N, 4)
        Attitude quaternions ``[x, y, z, w]`` (scalar last, reference to
        body). Normalized on construction; kept with the signs given.
    w : array_like, shape (N, 3), optional
        Body rates in body axes, rad/s.
    epoch : str, optional
        ISO 8601 time of ``t = 0`` (``YYYY-MM-DDThh:mm:ss[.f]``), in the time
        system ``metadata.get("TIME_SYSTEM", "UTC")``.
    metadata : dict, optional
        Header and metadata keywords (AEM) or comment keys (CSV), as strings.
    segments : list of AttitudeTable, optional
        The segments of a multi-segment table (AEM META/DATA blocks, or the
        ``segment`` column of a CSV). When given, ``t``, ``q``, ``w`` of the
        table are their concatenation, and interpolation must go through
        :meth:`interpolator` (which never mixes segments). A single-segment
        table has ``segments == [table]``.
    method, degree : str, int, optional
        Default interpolation method (one of :mod:`attitude_fmu.interpolation`'s
        names) and degree, e.g. from the AEM ``INTERPOLATION_METHOD`` /
        ``INTERPOLATION_DEGREE``.
    span : (float, float), optional
        Usable time span, s from ``epoch`` (the AEM ``USEABLE_START_TIME`` /
        ``USEABLE_STOP_TIME``); defaults to ``(t[0], t[-1])``.
    columns : dict of str to ndarray, optional
        Extra CSV columns (shape (N,) each), kept so that nothing is dropped.
    source : str, optional
        The file the table was read from (used in messages).
    """

    def __init__(self, t, q, w=None, *, epoch=None, metadata=None, segments=None,
                 method=None, degree=None, span=None, columns=None, source=None):
        self.source = source
        self.epoch = epoch
        self.metadata = dict(metadata or {})
        self.method = method
        self.degree = None if degree is None else int(degree)
        self._segments = list(segments) if segments else []
        if self._segments and len(self._segments) > 1:
            self.t = as_array(t, "t")
            if self.t.ndim != 1:
                raise ValueError(f"Expected `t` to be 1-D, got shape {self.t.shape}.")
        else:
            self._segments = []
            self.t = as_times(t, "t")
        n = self.t.size
        self.q = Q.as_quaternion(q, "q")
        if self.q.shape != (n, 4):
            raise ValueError(f"Expected `q` to have shape {(n, 4)}, got {self.q.shape}.")
        if w is None:
            self.w = None
        else:
            self.w = as_array(w, "w")
            if self.w.shape != (n, 3):
                raise ValueError(f"Expected `w` to have shape {(n, 3)}, got {self.w.shape}.")
        self.columns = {}
        for name, col in (columns or {}).items():
            col = np.asarray(col)
            if col.shape != (n,):
                raise ValueError(f"Expected column `{name}` to have shape {(n,)}, got {col.shape}.")
            self.columns[name] = col
        if span is None:
            span = (float(self.t[0]), float(self.t[-1])) if n else (0.0, 0.0)
        self.span = (float(span[0]), float(span[1]))

    @property
    def segments(self) -> list:
        """The segments, each an :class:`AttitudeTable` with increasing ``t``."""
        return self._segments if self._segments else [self]

    def __len__(self) -> int:
        return int(self.t.size)

    def __repr__(self) -> str:
        rates = "with rates" if self.w is not None else "no rates"
        where = f" from {self.source}" if self.source else ""
        return (f"<AttitudeTable{where}: {len(self)} samples in {len(self.segments)} "
                f"segment(s), {rates}, epoch {self.epoch}, method {self.method}>")

    def interpolator(self, method=None, *, degree=None, extrapolate=False, **options):
        """One interpolator per segment, dispatched by time (segments never mix).

        Parameters
        ----------
        method : str, optional
            Interpolation method; defaults to ``self.method``, else
            ``"hermite"`` when the table has rates and ``"slerp"`` otherwise.
        degree : int, optional
            Polynomial degree; defaults to ``self.degree`` for ``"polynomial"``.
        extrapolate : bool
            Allow queries outside every segment's usable span (each goes to
            the nearest segment, which extrapolates).
        **options
            Passed to :class:`attitude_fmu.interpolation.Interpolator`.

        Returns
        -------
        SegmentedInterpolator
            Callable ``itp(tq) -> (q (M, 4), w (M, 3))``.
        """
        return SegmentedInterpolator(self, method=method, degree=degree,
                                     extrapolate=extrapolate, **options)


def _concat(segments, **kw) -> AttitudeTable:
    """A table made of ``segments`` (one segment: that segment itself)."""
    if len(segments) == 1:
        return segments[0]
    first = segments[0]
    has_w = all(s.w is not None for s in segments)
    t = np.concatenate([s.t for s in segments])
    q = np.concatenate([s.q for s in segments])
    w = np.concatenate([s.w for s in segments]) if has_w else None
    names = set(first.columns)
    for s in segments[1:]:
        names &= set(s.columns)
    columns = {k: np.concatenate([s.columns[k] for s in segments]) for k in first.columns
               if k in names}
    span = (min(s.span[0] for s in segments), max(s.span[1] for s in segments))
    kw.setdefault("epoch", first.epoch)
    kw.setdefault("metadata", first.metadata)
    kw.setdefault("method", first.method)
    kw.setdefault("degree", first.degree)
    kw.setdefault("source", first.source)
    return AttitudeTable(t, q, w, segments=segments, span=span, columns=columns, **kw)


class SegmentedInterpolator:
    """Interpolate a (possibly multi-segment) table without mixing segments.

    Each query time ``tq`` is served by the segment whose usable span
    contains it; at a time shared by two segments (the end of one, the start
    of the next) the LATER segment serves it. A time in no segment is an
    error unless ``extrapolate=True``, in which case the nearest segment
    extrapolates. See :meth:`AttitudeTable.interpolator`.

    Attributes
    ----------
    interpolators : list of attitude_fmu.interpolation.Interpolator
        One per segment, built from that segment's samples only.
    spans : list of (float, float)
        The usable span of each segment, s from the table's epoch.
    """

    def __init__(self, table, method=None, *, degree=None, extrapolate=False, **options):
        from .interpolation import Interpolator

        self.table = table
        self.extrapolate = bool(extrapolate)
        self.spans = [s.span for s in table.segments]
        self.interpolators = []
        self.methods = []
        for seg in table.segments:
            m = method or seg.method or ("hermite" if seg.w is not None else "slerp")
            opts = dict(options)
            d = degree if degree is not None else seg.degree
            if m == "polynomial" and d is not None:
                opts.setdefault("degree", d)
            w = seg.w
            if m in ("linear", "slerp", "squad") or (m == "polynomial" and
                                                     seg.metadata.get("INTERPOLATION_METHOD") == "LAGRANGE"):
                # Position-only methods; LAGRANGE in an AEM means Lagrange on q alone.
                w = None if m == "polynomial" else w
            self.methods.append(m)
            self.interpolators.append(Interpolator(seg.t, seg.q, w, method=m, **opts))

    def segment_of(self, tq) -> np.ndarray:
        """Index of the segment serving each query time, shape (M,) (-1: none)."""
        tq = np.atleast_1d(np.asarray(tq, dtype=np.float64))
        idx = np.full(tq.shape, -1, dtype=np.intp)
        for k in range(len(self.spans) - 1, -1, -1):
            lo, hi = self.spans[k]
            idx[(idx < 0) & (tq >= lo) & (tq <= hi)] = k
        return idx

    def __call__(self, tq):
        """Attitude (M, 4) and body rate (M, 3, rad/s) at times ``tq`` (s from epoch)."""
        tq = as_array(tq, "t_query")
        scalar = tq.ndim == 0
        tq = np.atleast_1d(tq)
        idx = self.segment_of(tq)
        missing = idx < 0
        if np.any(missing):
            bad = float(tq[np.argmax(missing)])
            if not self.extrapolate:
                spans = ", ".join(f"[{lo!r}, {hi!r}]" for lo, hi in self.spans)
                raise ValueError(
                    f"`t_query` has {bad!r}, outside the usable span of every segment "
                    f"({spans}); pass extrapolate=True to propagate from the nearest one.")
            centers = np.array([0.5 * (lo + hi) for lo, hi in self.spans])
            dist = np.array([[max(lo - x, x - hi, 0.0) for lo, hi in self.spans]
                             for x in tq[missing]])
            idx[missing] = np.argmin(dist + 0.0 * centers, axis=1)
        q = np.empty(tq.shape + (4,))
        w = np.empty(tq.shape + (3,))
        for k, itp in enumerate(self.interpolators):
            sel = idx == k
            if not np.any(sel):
                continue
            lo, hi = self.table.segments[k].t[0], self.table.segments[k].t[-1]
            outside = bool(np.any((tq[sel] < lo) | (tq[sel] > hi)))
            if outside:
                qk, wk = itp(tq[sel], extrapolate=True) if _takes_extrapolate(itp) else itp(tq[sel])
            else:
                qk, wk = itp(tq[sel])
            q[sel], w[sel] = qk, wk
        if scalar:
            return q[0], w[0]
        return q, w


def _takes_extrapolate(itp) -> bool:
    import inspect
    try:
        return "extrapolate" in inspect.signature(itp.__call__).parameters
    except (TypeError, ValueError):  # pragma: no cover
        return False


# ---------------------------------------------------------------------------
# Format dispatch
# ---------------------------------------------------------------------------

def _is_aem(path: Path) -> bool:
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as f:
            for line in f:
                s = line.strip()
                if not s:
                    continue
                return s.upper().startswith("CCSDS_AEM_VERS") or s.startswith("<")
    except OSError:
        return path.suffix.lower() == ".aem"
    return path.suffix.lower() == ".aem"


def read_table(path, *, scalar_first=False, body_frame=None) -> AttitudeTable:
    """Read a CSV or CCSDS AEM (KVN) attitude table.

    Parameters
    ----------
    path : str or path-like
        The file. It is an AEM when its first non-blank line starts with
        ``CCSDS_AEM_VERS`` (or its extension is ``.aem``), a CSV otherwise.
    scalar_first : bool
        CSV only: the four quaternion columns are ``[w, x, y, z]``
        (scalar first) instead of ``[x, y, z, w]``.
    body_frame : str, optional
        AEM only: the name of the body frame (``REF_FRAME_A`` or
        ``REF_FRAME_B``'s value) when it cannot be told from the names.

    Returns
    -------
    AttitudeTable
        In this package's conventions (see the module docstring).

    Raises
    ------
    ValueError
        A malformed file: the message names the file, the line and what was
        expected.
    FileNotFoundError
        No such file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if _is_aem(path):
        if scalar_first:
            raise ValueError(f"{path}: `scalar_first` applies to CSV files only; an AEM "
                             "states its own quaternion order.")
        return read_aem(path, body_frame=body_frame)
    return read_csv(path, scalar_first=scalar_first)


def write_table(table: AttitudeTable, path, **options) -> Path:
    """Write ``table`` as CSV (``.csv``) or CCSDS AEM KVN (``.aem``), chosen by extension.

    ``options`` go to :func:`write_csv` or :func:`write_aem`. Returns the path.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".csv":
        return write_csv(table, path, **options)
    if ext == ".aem":
        return write_aem(table, path, **options)
    raise ValueError(f"{path}: unknown table extension {ext!r}; expected '.csv' or '.aem'.")


# ---------------------------------------------------------------------------
# CSV
# ---------------------------------------------------------------------------

_TIME_NAMES = {"t", "time", "t_s", "time_s"}
_RATE_NAMES = [{"w1", "w[1]", "wx", "w_x", "omega1", "omega_x"},
               {"w2", "w[2]", "wy", "w_y", "omega2", "omega_y"},
               {"w3", "w[3]", "wz", "w_z", "omega3", "omega_z"}]
_COMMENT_KEY = re.compile(r"^#\s*([A-Za-z_][A-Za-z0-9_ ]*?)\s*[:=]\s*(.*?)\s*$")


def _norm_name(s: str) -> str:
    return re.sub(r"\s+", "", s).lower()


def _float_cell(text, path, line, col, name):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{path}, line {line}: expected a number in column {col + 1} "
                         f"({name}), got {text!r}.") from None
    if not np.isfinite(v):
        raise ValueError(f"{path}, line {line}: column {col + 1} ({name}) is {text!r}; "
                         "expected a finite number.")
    return v


def _check_rows(path, lines, t, q, what="CSV"):
    """Times increasing and quaternions valid, errors naming the line."""
    d = np.diff(t)
    if np.any(d <= 0.0):
        k = int(np.argmax(d <= 0.0))
        kind = "the same as" if d[k] == 0.0 else "earlier than"
        raise ValueError(f"{path}, line {lines[k + 1]}: time {t[k + 1]!r} is {kind} the "
                         f"previous sample's {t[k]!r} (line {lines[k]}); expected strictly "
                         "increasing times.")
    try:
        qn = Q.as_quaternion(q, "q")
    except ValueError:
        for k in range(len(q)):
            try:
                Q.as_quaternion(q[k], "q")
            except ValueError as exc:
                raise ValueError(f"{path}, line {lines[k]}: bad quaternion {q[k].tolist()}: "
                                 f"{exc}") from None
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
    """
    path = Path(path)
    meta: dict = {}
    epoch = None
    header = None
    rows: list = []
    lines: list = []
    with open(path, newline="", encoding="utf-8") as f:
        # Comments are handled before the csv module sees the line; the
        # reader is fed one physical line at a time so line numbers are exact.
        for lineno, raw in enumerate(f, start=1):
            s = raw.strip()
            if not s:
                continue
            if s.startswith("#"):
                m = _COMMENT_KEY.match(s)
                if m:
                    key, val = m.group(1).strip(), m.group(2)
                    if key.lower() == "epoch":
                        epoch = val
                    else:
                        meta[key] = val
                continue
            cells = next(csv.reader([raw], skipinitialspace=True))
            cells = [c.strip() for c in cells]
            if header is None and not rows:
                try:
                    [float(c) for c in cells]
                except ValueError:
                    header = cells
                    header_line = lineno
                    continue
            rows.append(cells)
            lines.append(lineno)
    if header is None:
        ncol = len(rows[0]) if rows else 0
        if ncol not in (5, 8):
            raise ValueError(f"{path}, line {lines[0] if lines else 1}: a CSV without a header "
                             f"needs 5 columns (t, q1..q4) or 8 (t, q1..q4, w1..w3), got {ncol}.")
        header = (["t", "q1", "q2", "q3", "q4"] + (["w1", "w2", "w3"] if ncol == 8 else []))
        header_line = None
    names = [_norm_name(h) for h in header]
    where = f"line {header_line}" if header_line else "header"
    if len(names) < 5:
        raise ValueError(f"{path}, {where}: expected at least 5 columns (t, q1, q2, q3, q4), "
                         f"got {len(names)}: {header}.")
    if names[0] not in _TIME_NAMES:
        raise ValueError(f"{path}, {where}: expected the first column to be the time "
                         f"('t' or 'time', s), got {header[0]!r}.")
    if len(set(names)) != len(names):
        raise ValueError(f"{path}, {where}: duplicate column names in {header}.")
    has_w = len(names) >= 8 and all(names[5 + i] in _RATE_NAMES[i] for i in range(3))
    if not has_w and any(n in s for s in _RATE_NAMES for n in names[5:8]):
        raise ValueError(f"{path}, {where}: rate columns must be columns 6-8 in the order "
                         f"w1, w2, w3; got {header[5:]}.")
    if not rows:
        raise ValueError(f"{path}: no data rows after the header; expected at least one sample.")
    ncol = len(names)
    nnum = 8 if has_w else 5
    data = np.empty((len(rows), nnum))
    for r, (cells, lineno) in enumerate(zip(rows, lines)):
        if len(cells) != ncol:
            raise ValueError(f"{path}, line {lineno}: expected {ncol} columns ({', '.join(header)}), "
                             f"got {len(cells)}.")
        for c in range(nnum):
            data[r, c] = _float_cell(cells[c], path, lineno, c, header[c])
    t = data[:, 0]
    qraw = data[:, 1:5]
    if scalar_first:
        qraw = qraw[:, [1, 2, 3, 0]]
    w = data[:, 5:8] if has_w else None
    columns = {}
    for c in range(nnum, ncol):  # extra columns: numbers if they all parse, else text
        text = [cells[c] for cells in rows]
        try:
            col = np.array([float(x) for x in text])
        except ValueError:
            col = np.array(text, dtype=object)
        else:
            if names[c] in ("segment", "samples") and np.all(col == np.round(col)):
                col = col.astype(np.int64)
        columns[header[c]] = col
    if scalar_first:
        meta.setdefault("converted_from", "scalar-first CSV columns [w, x, y, z]")
    seg_name = next((h for h in header if _norm_name(h) == "segment"), None)
    if seg_name is not None:
        seg = np.asarray(columns[seg_name], dtype=np.float64)
        starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
        bounds = list(starts) + [len(t)]
        segments = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            qs = _check_rows(path, lines[a:b], t[a:b], qraw[a:b])
            cols = {k: v[a:b] for k, v in columns.items()}
            segments.append(AttitudeTable(t[a:b], qs, None if w is None else w[a:b],
                                          epoch=epoch, metadata=meta, columns=cols,
                                          source=str(path)))
        return _concat(segments)
    qn = _check_rows(path, lines, t, qraw)
    return AttitudeTable(t, qn, w, epoch=epoch, metadata=meta, columns=columns,
                         source=str(path))


def _fmt(x) -> str:
    """Shortest text that reads back to the same float64."""
    return repr(float(x))


def write_csv(table: AttitudeTable, path, *, scalar_first=False) -> Path:
    """Write ``table`` as CSV: ``# epoch`` comment, header, one row per sample.

    Floats are written with the shortest representation that reads back to
    the same float64 (a lossless round trip). A multi-segment table gets a
    ``segment`` column. ``scalar_first`` writes ``[w, x, y, z]`` (header
    ``t, q0, q1, q2, q3``; read it back with ``scalar_first=True``).
    """
    path = Path(path)
    segs = table.segments
    header = ["t"] + (["q0", "q1", "q2", "q3"] if scalar_first else ["q1", "q2", "q3", "q4"])
    if table.w is not None:
        header += ["w1", "w2", "w3"]
    extra = [k for k in table.columns if _norm_name(k) != "segment"]
    header += extra
    if len(segs) > 1:
        header.append("segment")
        seg_id = np.concatenate([np.full(len(s), k) for k, s in enumerate(segs)])
    q = table.q[:, [3, 0, 1, 2]] if scalar_first else table.q
    with open(path, "w", newline="", encoding="utf-8") as f:
        f.write("# attitude-fmu table: t in s from epoch; q = [x, y, z, w] (scalar last unless "
                "noted), reference to body; w = body rate in body axes, rad/s\n")
        if table.epoch:
            f.write(f"# epoch: {table.epoch}\n")
        if scalar_first:
            f.write("# quaternion columns: scalar first (q0 = w)\n")
        for k, v in table.metadata.items():
            if str(k).lower() != "epoch" and "\n" not in str(v) and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_ ]*", str(k)):
                f.write(f"# {k}: {v}\n")
        wr = csv.writer(f, lineterminator="\n")
        wr.writerow(header)
        for i in range(len(table)):
            row = [_fmt(table.t[i])] + [_fmt(x) for x in q[i]]
            if table.w is not None:
                row += [_fmt(x) for x in table.w[i]]
            for k in extra:
                v = table.columns[k][i]
                row.append(_fmt(v) if isinstance(v, (float, np.floating)) else str(v))
            if len(segs) > 1:
                row.append(str(int(seg_id[i])))
            wr.writerow(row)
    return path


# AEM support is below (read_aem / write_aem).
def read_aem(path, *, body_frame=None) -> AttitudeTable:  # replaced below
    raise ValueError(f"{path}: CCSDS AEM reading is not available yet.")


def write_aem(table, path, **options):  # replaced below
    raise ValueError(f"{path}: CCSDS AEM writing is not available yet.")


def _times_file(path) -> np.ndarray:
    """Query times (s) from a text file: one per line, or the first column of a CSV.

    Blank lines and ``#`` comments are skipped; a first line that is not a
    number is taken as a header.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    values, lines = [], []
    with open(path, newline="", encoding="utf-8") as f:
        for lineno, raw in enumerate(f, start=1):
            s = raw.strip()
            if not s or s.startswith("#"):
                continue
            cell = next(csv.reader([raw], skipinitialspace=True))[0].strip()
            try:
                values.append(float(cell))
            except ValueError:
                if not values:
                    continue  # header
                raise ValueError(f"{path}, line {lineno}: expected a time in s, got {cell!r}.") from None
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
        raise ValueError(f"{path}, line {lines[k + 1]}: time {t[k + 1]!r} does not follow "
                         f"{t[k]!r}; expected strictly increasing times.")
    return t
