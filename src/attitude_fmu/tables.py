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

import bisect
import csv
import datetime as _dt
import decimal
import re
from pathlib import Path

import numpy as np

from . import quaternion as Q
from ._checks import as_array, as_times

__all__ = ["AttitudeTable", "SegmentedInterpolator", "read_table", "write_table",
           "read_csv", "write_csv", "read_aem", "write_aem", "identity_metadata"]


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
        if not self.span[0] <= self.span[1]:
            raise ValueError(f"Expected `span` to be (start, stop) with start <= stop, got {span!r}.")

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


#: Metadata that describe a file's layout rather than the attitude's identity;
#: :func:`identity_metadata` leaves them out of a derived (e.g. resampled) table.
_LAYOUT_KEYS = {"CCSDS_AEM_VERS", "CREATION_DATE", "START_TIME", "STOP_TIME",
                "USEABLE_START_TIME", "USEABLE_STOP_TIME", "ATTITUDE_TYPE", "QUATERNION_TYPE",
                "ATTITUDE_DIR", "RATE_FRAME", "ANGVEL_FRAME", "INTERPOLATION_METHOD",
                "INTERPOLATION_DEGREE", "SEGMENT_COMMENT", "EULER_ROT_SEQ", "segments",
                "converted_from"}


def identity_metadata(metadata) -> dict:
    """The metadata worth carrying to a table derived from another (object, frames, time system)."""
    return {k: (list(v) if isinstance(v, list) else v) for k, v in metadata.items()
            if k not in _LAYOUT_KEYS}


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
        for k, seg in enumerate(table.segments):
            m = method or seg.method or ("hermite" if seg.w is not None else "slerp")
            opts = dict(options)
            d = degree if degree is not None else (seg.degree if m == "polynomial" else None)
            if d is not None:
                opts["degree"] = d
            w = seg.w
            if (method is None and m == "polynomial"
                    and str(seg.metadata.get("INTERPOLATION_METHOD", "")).upper() == "LAGRANGE"):
                w = None  # the file asks for Lagrange: positions only
            if len(seg) < 2:
                where = f" of {seg.source}" if seg.source else ""
                raise ValueError(f"Segment {k + 1}{where} has {len(seg)} sample; interpolating "
                                 "needs at least 2.")
            self.methods.append(m)
            try:
                itp = Interpolator(seg.t, seg.q, w, method=m, extrapolate=self.extrapolate, **opts)
            except ValueError as exc:
                where = f"{seg.source}, segment {k + 1}" if seg.source else f"segment {k + 1}"
                raise ValueError(f"{where}: {exc}") from None
            self.interpolators.append(itp)

    def segment_of(self, tq) -> np.ndarray:
        """Index of the segment serving each query time, shape (M,) (-1: none)."""
        tq = np.atleast_1d(np.asarray(tq, dtype=np.float64))
        idx = np.full(tq.shape, -1, dtype=np.intp)
        for k in range(len(self.spans) - 1, -1, -1):
            lo, hi = self.spans[k]
            idx[(idx < 0) & (tq >= lo) & (tq <= hi)] = k
        return idx

    def ambiguous_at(self, tq, segment=None) -> np.ndarray:
        """Whether the sample interval holding each time is flagged ambiguous, shape (M,).

        ``segment`` forces the segment (default: the one serving each time);
        times outside a segment's samples are never ambiguous (extrapolation).
        See ``Interpolator.ambiguous``.
        """
        tq = np.atleast_1d(np.asarray(tq, dtype=np.float64))
        idx = np.full(tq.shape, segment, dtype=np.intp) if segment is not None \
            else self.segment_of(tq)
        out = np.zeros(tq.shape, dtype=bool)
        for k, itp in enumerate(self.interpolators):
            sel = idx == k
            if not np.any(sel):
                continue
            ts = self.table.segments[k].t
            flags = np.asarray(getattr(itp, "ambiguous", np.zeros(len(ts) - 1, bool)), bool)
            i = np.clip(np.searchsorted(ts, tq[sel], side="right") - 1, 0, len(ts) - 2)
            inside = (tq[sel] >= ts[0]) & (tq[sel] <= ts[-1])
            out[sel] = flags[i] & inside
        return out

    def __call__(self, tq):
        """Attitude (M, 4) and body rate (M, 3, rad/s) at times ``tq`` (s from epoch).

        Each segment's output is sign-continuous; across a segment boundary
        the sign is whatever that segment's samples have.
        """
        tq = as_array(tq, "t_query")
        scalar = tq.ndim == 0
        tq = np.atleast_1d(tq)
        if tq.ndim != 1:
            raise ValueError(f"Expected `t_query` to be 1-D, got shape {tq.shape}.")
        idx = self.segment_of(tq)
        missing = idx < 0
        if np.any(missing):
            if not self.extrapolate:
                bad = float(tq[np.argmax(missing)])
                spans = ", ".join(f"[{lo!r}, {hi!r}]" for lo, hi in self.spans)
                raise ValueError(
                    f"`t_query` has {bad!r}, outside the usable span of every segment "
                    f"({spans}); pass extrapolate=True to propagate from the nearest one.")
            lo = np.array([a for a, _ in self.spans])
            hi = np.array([b for _, b in self.spans])
            x = tq[missing][:, None]
            dist = np.maximum(np.maximum(lo - x, x - hi), 0.0)
            idx[missing] = np.argmin(dist, axis=1)
        q = np.empty(tq.shape + (4,))
        w = np.empty(tq.shape + (3,))
        for k, itp in enumerate(self.interpolators):
            sel = idx == k
            if np.any(sel):
                q[sel], w[sel] = itp(tq[sel])
        if scalar:
            return q[0], w[0]
        return q, w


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


def _check_rows(path, lines, t, q):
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

    Parameters
    ----------
    path : str or path-like
        The CSV file (comma separated, parsed with the :mod:`csv` module).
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
    meta: dict = {}
    epoch = None
    header = None
    rows: list = []
    lines: list = []
    with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: spreadsheet exports' BOM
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
                    elif key == "COMMENT":
                        meta.setdefault(key, []).append(val)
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
        hint = " (values must be separated by commas)" if len(names) == 1 else ""
        raise ValueError(f"{path}, {where}: expected at least 5 columns (t, q1, q2, q3, q4), "
                         f"got {len(names)}: {header}{hint}.")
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
    segs = table.segments
    header = ["t"] + (["q0", "q1", "q2", "q3"] if scalar_first else ["q1", "q2", "q3", "q4"])
    if table.w is not None:
        header += ["w1", "w2", "w3"]
    extra = [k for k in table.columns if len(segs) == 1 or _norm_name(k) != "segment"]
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
            if str(k).lower() in ("epoch", "segment_comment") or not re.fullmatch(
                    r"[A-Za-z_][A-Za-z0-9_ ]*", str(k)):
                continue
            for item in (v if isinstance(v, (list, tuple)) else [v]):
                f.write(f"# {k}: {' '.join(str(item).split())}\n")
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


# ---------------------------------------------------------------------------
# Epochs: ISO calendar or day-of-year strings <-> exact seconds
# ---------------------------------------------------------------------------

_DEC = decimal.Context(prec=60)

#: Days (UTC) at whose end a leap second 23:59:60 was inserted (IERS
#: Bulletin C; none announced after 2016-12-31, TAI - UTC = 37 s since 2017).
_LEAP_DAYS = [
    (1972, 6, 30), (1972, 12, 31), (1973, 12, 31), (1974, 12, 31), (1975, 12, 31),
    (1976, 12, 31), (1977, 12, 31), (1978, 12, 31), (1979, 12, 31), (1981, 6, 30),
    (1982, 6, 30), (1983, 6, 30), (1985, 6, 30), (1987, 12, 31), (1989, 12, 31),
    (1990, 12, 31), (1992, 6, 30), (1993, 6, 30), (1994, 6, 30), (1995, 12, 31),
    (1997, 6, 30), (1998, 12, 31), (2005, 12, 31), (2008, 12, 31), (2012, 6, 30),
    (2015, 6, 30), (2016, 12, 31),
]
_LEAP_ORD = [_dt.date(*d).toordinal() for d in _LEAP_DAYS]

_EPOCH_RE = re.compile(
    r"^(?P<year>\d{4})-(?:(?P<month>\d{2})-(?P<day>\d{2})|(?P<doy>\d{3}))"
    r"T(?P<h>\d{2}):(?P<m>\d{2}):(?P<s>\d{2})(?P<frac>\.\d*)?Z?$")


class _Epoch:
    """An instant as an exact count of seconds (Decimal) in a uniform scale.

    For UTC the count includes the leap seconds, so differences are true
    elapsed SI seconds; other time systems (TAI, TT, GPS, TDB, ...) are
    counted uniformly.
    """

    __slots__ = ("count", "utc")

    def __init__(self, count, utc):
        self.count = count
        self.utc = utc

    @classmethod
    def parse(cls, text, *, utc=True):
        m = _EPOCH_RE.match(text.strip())
        if not m:
            raise ValueError(f"{text!r} is not an epoch of the form YYYY-MM-DDThh:mm:ss[.d] "
                             "or YYYY-DDDThh:mm:ss[.d]")
        year = int(m["year"])
        try:
            if m["doy"] is not None:
                doy = int(m["doy"])
                if not 1 <= doy <= (366 if _is_leap_year(year) else 365):
                    raise ValueError(f"day of year {doy} out of range")
                date = _dt.date(year, 1, 1) + _dt.timedelta(days=doy - 1)
            else:
                date = _dt.date(year, int(m["month"]), int(m["day"]))
        except ValueError as exc:
            raise ValueError(f"{text!r} is not a valid date ({exc})") from None
        h, mi, sec = int(m["h"]), int(m["m"]), int(m["s"])
        fr = m["frac"] or ""
        frac = decimal.Decimal("0" + fr) if len(fr) > 1 else decimal.Decimal(0)
        is_leap_second = (sec == 60 and h == 23 and mi == 59 and utc
                          and date.toordinal() in _LEAP_ORD)
        if h > 23 or mi > 59 or (sec > 59 and not is_leap_second):
            raise ValueError(f"{text!r} has an invalid time of day")
        day_sec = h * 3600 + mi * 60 + sec
        count = decimal.Decimal(date.toordinal() * 86400 + day_sec) + frac
        if utc:
            count += bisect.bisect_left(_LEAP_ORD, date.toordinal())
        return cls(count, utc)

    def plus(self, seconds) -> "_Epoch":
        return _Epoch(_DEC.add(self.count, decimal.Decimal(repr(float(seconds)))), self.utc)

    def minus(self, other) -> float:
        return float(_DEC.subtract(self.count, other.count))

    def iso(self) -> str:
        """``YYYY-MM-DDThh:mm:ss.ffffff`` with every significant digit (at least 3)."""
        count = self.count
        whole = int(count.to_integral_value(rounding=decimal.ROUND_FLOOR))
        frac = _DEC.subtract(count, decimal.Decimal(whole))
        leap_second = False
        if self.utc:
            # leap k (0-based) occupies the counts [start(D_k + 1) + k, ... + k + 1)
            k = 0
            for k_, d in enumerate(_LEAP_ORD):
                a = (d + 1) * 86400 + k_
                if whole >= a + 1:
                    k = k_ + 1
                elif whole == a:
                    leap_second, k = True, k_
                    break
                else:
                    break
            whole -= k
        if leap_second:
            whole -= 1  # show as 23:59:60 of the leap day
        days, day_sec = divmod(whole, 86400)
        date = _dt.date.fromordinal(days)
        h, rem = divmod(day_sec, 3600)
        mi, sec = divmod(rem, 60)
        if leap_second:
            sec += 1
        digits = format(frac, "f").split(".")[1] if "." in format(frac, "f") else ""
        digits = digits.rstrip("0").ljust(3, "0")
        return f"{date.isoformat()}T{h:02d}:{mi:02d}:{sec:02d}.{digits}"


def _is_leap_year(y):
    return y % 4 == 0 and (y % 100 != 0 or y % 400 == 0)


# ---------------------------------------------------------------------------
# CCSDS AEM (KVN)
# ---------------------------------------------------------------------------

_HEADER_KEYS = {"CCSDS_AEM_VERS", "CLASSIFICATION", "CREATION_DATE", "ORIGINATOR", "MESSAGE_ID"}
_META_KEYS = {"OBJECT_NAME", "OBJECT_ID", "CENTER_NAME", "REF_FRAME_A", "REF_FRAME_B",
              "ATTITUDE_DIR", "TIME_SYSTEM", "START_TIME", "USEABLE_START_TIME",
              "USEABLE_STOP_TIME", "STOP_TIME", "ATTITUDE_TYPE", "QUATERNION_TYPE",
              "EULER_ROT_SEQ", "RATE_FRAME", "ANGVEL_FRAME", "INTERPOLATION_METHOD",
              "INTERPOLATION_DEGREE"}
_REQUIRED_META = ("OBJECT_NAME", "OBJECT_ID", "REF_FRAME_A", "REF_FRAME_B", "TIME_SYSTEM",
                  "START_TIME", "STOP_TIME", "ATTITUDE_TYPE")
#: Quaternion attitude types: number of values after the epoch, and what they are.
_QUAT_TYPES = {
    "QUATERNION": (4, "Q1 Q2 Q3 QC"),
    "QUATERNION/DERIVATIVE": (8, "Q1 Q2 Q3 QC Q1_DOT Q2_DOT Q3_DOT QC_DOT"),
    "QUATERNION/ANGVEL": (7, "Q1 Q2 Q3 QC ANGVEL_X ANGVEL_Y ANGVEL_Z"),
    "QUATERNION/RATE": (7, "Q1 Q2 Q3 QC X_RATE Y_RATE Z_RATE"),
}
_OTHER_TYPES = {"EULER_ANGLE", "EULER_ANGLE/RATE", "EULER_ANGLE/DERIVATIVE", "EULER_ANGLE/ANGVEL",
                "SPIN", "SPIN/NUTATION", "SPIN/NUTATION_MOM"}
#: Spacecraft-fixed frame names of the SANA registry (the rest are references).
_BODY_FRAME_RE = re.compile(r"^(SC_BODY|ACTUATOR|CSS|DSS|ESA|GYRO|IMU|INSTRUMENT|MTA|RW|SA|"
                            r"SENSOR|STARTRACKER|STAR_TRACKER|TAM)(_|\d|$)", re.IGNORECASE)
_KVN_RE = re.compile(r"^([A-Z][A-Z0-9_]*)\s*=\s*(.*?)\s*$")
_TIME_SYSTEMS_UTC = {"UTC"}


def _fail(path, line, msg):
    where = f"{path}, line {line}" if line else f"{path}"
    raise ValueError(f"{where}: {msg}")


def _map_method(method, degree, has_w):
    """AEM INTERPOLATION_METHOD/DEGREE -> our (method, degree)."""
    if method is None:
        return None, degree
    m = method.upper()
    if m == "LINEAR":
        return "linear", degree
    if m == "HERMITE":
        if has_w and degree in (None, 3):
            return "hermite", degree
        return "polynomial", degree
    if m == "LAGRANGE":
        return "polynomial", degree
    return None, degree


def _is_body(name):
    return bool(_BODY_FRAME_RE.match(name.strip()))


def read_aem(path, *, body_frame=None) -> AttitudeTable:
    """Read a CCSDS Attitude Ephemeris Message in KVN, version 1.0 or 2.0.

    Supported: header (``CCSDS_AEM_VERS``, ``CLASSIFICATION``,
    ``CREATION_DATE``, ``ORIGINATOR``, ``MESSAGE_ID``), ``COMMENT`` lines,
    any number of ``META_START``/``META_STOP`` + ``DATA_START``/``DATA_STOP``
    segments with ``ATTITUDE_TYPE`` ``QUATERNION``, ``QUATERNION/DERIVATIVE``,
    ``QUATERNION/ANGVEL`` (2.0) and ``QUATERNION/RATE`` (1.0). See
    ``docs/data.md`` for the conversions.

    Conventions converted to ours (scalar last, reference to body, body
    rates in rad/s):

    * the quaternion goes from ``REF_FRAME_A`` to ``REF_FRAME_B`` (2.0, and 1.0
      with ``ATTITUDE_DIR = A2B``) or from B to A (1.0 ``B2A``); its order
      is ``Q1 Q2 Q3 QC`` (2.0, and 1.0 ``QUATERNION_TYPE = LAST``) or
      ``QC Q1 Q2 Q3`` (1.0 ``FIRST``);
    * the body frame is whichever of A and B is a spacecraft-fixed frame
      (``SC_BODY_1``, ``INSTRUMENT_2``, ...), else ``body_frame``, else B;
    * rates (``ANGVEL_*`` / ``*_RATE``, deg/s) are the angular velocity of
      the quaternion's destination frame relative to its source frame,
      expressed in ``ANGVEL_FRAME`` / ``RATE_FRAME``; they are converted to
      rad/s, to the body frame's rate relative to the reference, in body axes;
    * derivatives ``Q*_DOT`` (1/s) give the rate ``w = 2 vec(q* (x) q')``.

    Times are seconds from the first data epoch (``epoch``); for
    ``TIME_SYSTEM = UTC`` they count the leap seconds in between.
    ``USEABLE_START_TIME``/``USEABLE_STOP_TIME`` become each segment's
    ``span`` (interpolation is offered only inside it); samples outside it
    are kept (they serve interpolation near the edges).

    Parameters
    ----------
    path : str or path-like
        The KVN file.
    body_frame : str, optional
        Which of ``REF_FRAME_A`` / ``REF_FRAME_B`` (by name, or those two
        words) is the body, when the names do not tell.

    Returns
    -------
    AttitudeTable
        One segment per META/DATA block (``table.segments``); ``metadata``
        holds the header and the first segment's keywords, ``COMMENT`` lines
        (a list), and the derived ``body_frame`` / ``reference_frame``.

    Raises
    ------
    ValueError
        A malformed file, naming it, the line and what was expected.
    """
    path = Path(path)
    with open(path, "r", encoding="utf-8-sig") as f:
        raw_lines = f.read().splitlines()
    first = next((l.strip() for l in raw_lines if l.strip()), "")
    if first.startswith("<"):
        _fail(path, 1, "this is an XML message; only the KVN form of the AEM is supported.")

    header: dict = {"COMMENT": []}
    segments_raw = []  # dicts: meta, meta_lines, rows [(lineno, tokens)], comments
    state = "header"
    seg = None
    data_start_line = meta_start_line = None
    version = None

    for lineno, raw in enumerate(raw_lines, start=1):
        s = raw.strip()
        if not s:
            continue
        if s.startswith("COMMENT"):
            if s == "COMMENT" or s[7] in " \t":
                text = s[7:].strip()
                if state == "header":
                    header["COMMENT"].append(text)
                elif state in ("meta", "data"):
                    seg["comments"].append(text)
                else:  # between DATA_STOP and META_START
                    header["COMMENT"].append(text)
                continue
        if state == "header":
            m = _KVN_RE.match(s)
            if s == "META_START":
                if version is None:
                    _fail(path, lineno, "expected CCSDS_AEM_VERS = 1.0 or 2.0 as the first keyword.")
                for key in ("CREATION_DATE", "ORIGINATOR"):
                    if key not in header:
                        _fail(path, lineno, f"the header has no {key}; expected it before META_START.")
                state = "meta"
                seg = {"meta": {}, "meta_lines": {}, "rows": [], "comments": [],
                       "start_line": lineno}
                meta_start_line = lineno
                continue
            if not m:
                _fail(path, lineno, f"expected a header line 'KEYWORD = value' or META_START, "
                      f"got {s!r}.")
            key, val = m.group(1), m.group(2)
            if version is None and key != "CCSDS_AEM_VERS":
                _fail(path, lineno, f"expected CCSDS_AEM_VERS as the first keyword, got {key}.")
            if key not in _HEADER_KEYS:
                _fail(path, lineno, f"unknown header keyword {key}; expected one of "
                      f"{', '.join(sorted(_HEADER_KEYS))}.")
            if key in header:
                _fail(path, lineno, f"{key} given twice in the header.")
            if key == "CCSDS_AEM_VERS":
                if val not in ("1.0", "2.0", "1", "2"):
                    _fail(path, lineno, f"CCSDS_AEM_VERS = {val!r}; expected 1.0 or 2.0.")
                version = 1 if val.startswith("1") else 2
            if key == "CREATION_DATE":
                try:
                    _Epoch.parse(val)
                except ValueError as exc:
                    _fail(path, lineno, f"bad CREATION_DATE: {exc}.")
            header[key] = val
        elif state == "meta":
            if s == "META_STOP":
                _check_meta(path, seg, version, lineno)
                state = "between_meta_data"
                continue
            m = _KVN_RE.match(s)
            if not m:
                _fail(path, lineno, f"expected 'KEYWORD = value' or META_STOP in the metadata "
                      f"block opened at line {meta_start_line}, got {s!r}.")
            key, val = m.group(1), m.group(2)
            if key not in _META_KEYS:
                hint = " (the block has no META_STOP?)" if key in ("DATA_START",) else ""
                _fail(path, lineno, f"unknown metadata keyword {key}{hint}; expected one of "
                      f"{', '.join(sorted(_META_KEYS))} or META_STOP.")
            if key in seg["meta"]:
                _fail(path, lineno, f"{key} given twice in the metadata block.")
            seg["meta"][key] = val
            seg["meta_lines"][key] = lineno
        elif state == "between_meta_data":
            if s != "DATA_START":
                _fail(path, lineno, f"expected DATA_START after META_STOP, got {s!r}.")
            state = "data"
            data_start_line = lineno
        elif state == "data":
            if s == "DATA_STOP":
                if not seg["rows"]:
                    _fail(path, lineno, f"the data block opened at line {data_start_line} has no "
                          "data lines; expected at least one.")
                segments_raw.append(seg)
                state = "after_data"
                continue
            if s in ("META_START", "DATA_START", "META_STOP") or _KVN_RE.match(s):
                _fail(path, lineno, f"expected DATA_STOP to close the data block opened at line "
                      f"{data_start_line}, got {s!r}.")
            seg["rows"].append((lineno, s.split()))
        elif state == "after_data":
            if s != "META_START":
                _fail(path, lineno, f"expected META_START (a new segment) or the end of the file "
                      f"after DATA_STOP, got {s!r}.")
            state = "meta"
            seg = {"meta": {}, "meta_lines": {}, "rows": [], "comments": [], "start_line": lineno}
            meta_start_line = lineno
    end = len(raw_lines) + 1
    if state == "header":
        _fail(path, end, "expected META_START before the end of the file (no segment found)."
              if version is not None else "expected CCSDS_AEM_VERS = 1.0 or 2.0; the file is empty.")
    if state == "meta":
        _fail(path, end, f"expected META_STOP to close the metadata block opened at line "
              f"{meta_start_line} before the end of the file.")
    if state == "between_meta_data":
        _fail(path, end, "expected DATA_START after META_STOP before the end of the file.")
    if state == "data":
        _fail(path, end, f"expected DATA_STOP to close the data block opened at line "
              f"{data_start_line} before the end of the file.")

    head = {k: v for k, v in header.items() if k != "COMMENT" or v}
    epoch0 = None
    tables = []
    ts0 = segments_raw[0]["meta"]["TIME_SYSTEM"].strip().upper()
    for seg in segments_raw:
        ts = seg["meta"]["TIME_SYSTEM"].strip().upper()
        if ts != ts0:
            _fail(path, seg["meta_lines"]["TIME_SYSTEM"], f"TIME_SYSTEM = {ts} differs from the "
                  f"first segment's {ts0}; expected one time system for the whole file.")
        tab, epoch0 = _segment_table(path, seg, version, head, epoch0, body_frame)
        tables.append(tab)
    table = _concat(tables)
    if len(tables) > 1:
        table.metadata = dict(tables[0].metadata)
        table.metadata["segments"] = str(len(tables))
    return table


def _check_meta(path, seg, version, stop_line):
    meta, lines = seg["meta"], seg["meta_lines"]
    for key in _REQUIRED_META:
        if key not in meta:
            _fail(path, stop_line, f"the metadata block opened at line {seg['start_line']} has no "
                  f"{key}; expected it before META_STOP.")
    at = meta["ATTITUDE_TYPE"].upper()
    ln = lines["ATTITUDE_TYPE"]
    if at in _OTHER_TYPES:
        _fail(path, ln, f"ATTITUDE_TYPE = {meta['ATTITUDE_TYPE']} is not supported; expected one "
              f"of {', '.join(_QUAT_TYPES)} (quaternion types).")
    if at not in _QUAT_TYPES:
        _fail(path, ln, f"unknown ATTITUDE_TYPE = {meta['ATTITUDE_TYPE']!r}; expected one of "
              f"{', '.join(_QUAT_TYPES)}.")
    if version == 1:
        for key in ("ATTITUDE_DIR", "QUATERNION_TYPE"):
            if key not in meta:
                _fail(path, stop_line, f"the metadata block opened at line {seg['start_line']} has "
                      f"no {key}; AEM 1.0 requires it for quaternions.")
    if "ATTITUDE_DIR" in meta and meta["ATTITUDE_DIR"].upper() not in ("A2B", "B2A"):
        _fail(path, lines["ATTITUDE_DIR"], f"ATTITUDE_DIR = {meta['ATTITUDE_DIR']!r}; expected "
              "A2B or B2A.")
    if "QUATERNION_TYPE" in meta and meta["QUATERNION_TYPE"].upper() not in ("FIRST", "LAST"):
        _fail(path, lines["QUATERNION_TYPE"], f"QUATERNION_TYPE = {meta['QUATERNION_TYPE']!r}; "
              "expected FIRST or LAST.")
    if at in ("QUATERNION/ANGVEL", "QUATERNION/RATE"):
        key = "ANGVEL_FRAME" if at == "QUATERNION/ANGVEL" else "RATE_FRAME"
        alt = "RATE_FRAME" if key == "ANGVEL_FRAME" else "ANGVEL_FRAME"
        if key not in meta and alt not in meta:
            _fail(path, lines["ATTITUDE_TYPE"], f"ATTITUDE_TYPE = {at} needs {key} (the frame the "
                  "rates are expressed in); none given before META_STOP.")
    if "INTERPOLATION_DEGREE" in meta:
        try:
            d = int(meta["INTERPOLATION_DEGREE"])
        except ValueError:
            d = -1
        if d < 1:
            _fail(path, lines["INTERPOLATION_DEGREE"], f"INTERPOLATION_DEGREE = "
                  f"{meta['INTERPOLATION_DEGREE']!r}; expected a positive integer.")
    if "INTERPOLATION_METHOD" in meta and meta["INTERPOLATION_METHOD"].upper() not in (
            "LINEAR", "HERMITE", "LAGRANGE"):
        _fail(path, lines["INTERPOLATION_METHOD"], f"INTERPOLATION_METHOD = "
              f"{meta['INTERPOLATION_METHOD']!r}; expected LINEAR, HERMITE or LAGRANGE.")


def _resolve_frame(path, line, value, a, b, key):
    """'A' or 'B' for a RATE_FRAME / ANGVEL_FRAME value."""
    v = value.strip().upper()
    if v in ("REF_FRAME_A", "A") or (v == a.upper() and v != b.upper()):
        return "A"
    if v in ("REF_FRAME_B", "B") or (v == b.upper() and v != a.upper()):
        return "B"
    _fail(path, line, f"{key} = {value!r}; expected REF_FRAME_A ({a}) or REF_FRAME_B ({b}).")


def _segment_table(path, seg, version, head, epoch0, body_frame):
    meta, lines = seg["meta"], seg["meta_lines"]
    at = meta["ATTITUDE_TYPE"].upper()
    ncol, names = _QUAT_TYPES[at]
    time_system = meta["TIME_SYSTEM"].strip().upper()
    utc = time_system in _TIME_SYSTEMS_UTC

    def epoch_of(key):
        try:
            return _Epoch.parse(meta[key], utc=utc)
        except ValueError as exc:
            _fail(path, lines[key], f"bad {key}: {exc}.")

    start, stop = epoch_of("START_TIME"), epoch_of("STOP_TIME")
    if stop.count < start.count:
        _fail(path, lines["STOP_TIME"], f"STOP_TIME {meta['STOP_TIME']} is before START_TIME "
              f"{meta['START_TIME']}.")
    n = len(seg["rows"])
    vals = np.empty((n, ncol))
    epochs = []
    for r, (lineno, tokens) in enumerate(seg["rows"]):
        if len(tokens) != ncol + 1:
            _fail(path, lineno, f"expected an epoch and {ncol} values ({names}) for ATTITUDE_TYPE = "
                  f"{at}, got {len(tokens) - 1} value(s) after the epoch.")
        try:
            e = _Epoch.parse(tokens[0], utc=utc)
        except ValueError as exc:
            _fail(path, lineno, f"bad epoch: {exc}.")
        if e.count < start.count or e.count > stop.count:
            _fail(path, lineno, f"epoch {tokens[0]} is outside START_TIME .. STOP_TIME "
                  f"({meta['START_TIME']} .. {meta['STOP_TIME']}) of this segment.")
        if epochs and e.count <= epochs[-1].count:
            _fail(path, lineno, f"epoch {tokens[0]} does not follow the previous one "
                  f"(line {seg['rows'][r - 1][0]}); expected strictly increasing epochs.")
        epochs.append(e)
        for c, tok in enumerate(tokens[1:]):
            try:
                v = float(tok)
            except ValueError:
                v = np.nan
            if not np.isfinite(v):
                _fail(path, lineno, f"value {c + 1} ({names.split()[c]}) is {tok!r}; expected a "
                      "finite number.")
            vals[r, c] = v
    if epoch0 is None:
        epoch0 = epochs[0]
    t = np.array([e.minus(epoch0) for e in epochs])

    def span_of(key, default):
        if key not in meta:
            return default
        e = epoch_of(key)
        if e.count < start.count or e.count > stop.count:
            _fail(path, lines[key], f"{key} {meta[key]} is outside START_TIME .. STOP_TIME.")
        if e.count < epochs[0].count or e.count > epochs[-1].count:
            _fail(path, lines[key], f"{key} {meta[key]} is outside the data's epochs "
                  f"({epochs[0].iso()} .. {epochs[-1].iso()}); nothing to interpolate there.")
        return e.minus(epoch0)

    span = (span_of("USEABLE_START_TIME", float(t[0])), span_of("USEABLE_STOP_TIME", float(t[-1])))
    if span[1] < span[0]:
        _fail(path, lines["USEABLE_STOP_TIME"], "USEABLE_STOP_TIME is before USEABLE_START_TIME.")

    # --- conventions -> ours -------------------------------------------------
    first = meta.get("QUATERNION_TYPE", "LAST").upper() == "FIRST"
    order = [1, 2, 3, 0] if first else [0, 1, 2, 3]
    q_file = vals[:, order]
    a_name, b_name = meta["REF_FRAME_A"].strip(), meta["REF_FRAME_B"].strip()
    direction = meta.get("ATTITUDE_DIR", "A2B").upper()
    src, dst = ("A", "B") if direction == "A2B" else ("B", "A")
    body = _body_frame_of(path, lines, a_name, b_name, body_frame)
    name = {"A": a_name, "B": b_name}
    rows_lines = [ln for ln, _ in seg["rows"]]
    norms = np.linalg.norm(q_file, axis=1)
    qn = _check_rows(path, rows_lines, t, q_file)
    # q_sd: attitude of dst relative to src, v_src = R(q_sd) v_dst
    if body == dst:
        q, conj = qn, False
    else:
        q, conj = Q.conjugate(qn), True
    w = None
    if at == "QUATERNION/DERIVATIVE":
        qdot = vals[:, 4:8][:, order] / norms[:, None]
        if conj:
            qdot = Q.conjugate(qdot)
        w = Q.rate_from_derivative(q, qdot)
    elif at in ("QUATERNION/ANGVEL", "QUATERNION/RATE"):
        key = "ANGVEL_FRAME" if "ANGVEL_FRAME" in meta else "RATE_FRAME"
        frame = _resolve_frame(path, lines[key], meta[key], a_name, b_name, key)
        omega = np.radians(vals[:, 4:7])  # of dst relative to src, in `frame` axes, rad/s
        if conj:
            omega = -omega  # of body (= src) relative to the reference (= dst)
        if frame == body:
            w = omega
        else:
            w = Q.rotate(Q.conjugate(q), omega)  # reference axes -> body axes
    method, degree = _map_method(meta.get("INTERPOLATION_METHOD"),
                                 int(meta["INTERPOLATION_DEGREE"]) if "INTERPOLATION_DEGREE" in meta
                                 else None, w is not None)
    md = dict(head)
    md.update(meta)
    if seg["comments"]:
        md["COMMENT"] = list(head.get("COMMENT", [])) + seg["comments"]
        md["SEGMENT_COMMENT"] = list(seg["comments"])
    md["body_frame"] = name[body]
    md["reference_frame"] = name["A" if body == "B" else "B"]
    md["TIME_SYSTEM"] = time_system
    tab = AttitudeTable(t, q, w, epoch=epoch0.iso(), metadata=md, method=method, degree=degree,
                        span=span, source=str(path))
    return tab, epoch0


def _body_frame_of(path, lines, a, b, body_frame):
    if body_frame is not None:
        bf = body_frame.strip().upper()
        if bf in (a.upper(), "REF_FRAME_A") and bf != b.upper():
            return "A"
        if bf in (b.upper(), "REF_FRAME_B") and bf != a.upper():
            return "B"
        _fail(path, lines.get("REF_FRAME_A"), f"body_frame = {body_frame!r} is neither REF_FRAME_A "
              f"({a}) nor REF_FRAME_B ({b}).")
    ba, bb = _is_body(a), _is_body(b)
    if ba and not bb:
        return "A"
    return "B"


def _aem_method(table):
    """Our (method, degree) -> AEM INTERPOLATION_METHOD / DEGREE, or (None, None)."""
    m, d = table.method, table.degree
    if m == "linear":
        return "LINEAR", d or 1
    if m == "hermite":
        return "HERMITE", d or 3
    if m == "polynomial" and d is not None:
        return ("HERMITE" if table.w is not None else "LAGRANGE"), d
    return None, None


def write_aem(table: AttitudeTable, path, *, version="2.0", originator=None,
              object_name=None, object_id=None, reference_frame=None, body_frame=None,
              time_system=None) -> Path:
    """Write ``table`` as a CCSDS AEM in KVN (version ``"2.0"`` or ``"1.0"``).

    One META/DATA segment per table segment. The quaternion goes from
    ``REF_FRAME_A`` = the reference frame to ``REF_FRAME_B`` = the body frame
    (so ``Q1 Q2 Q3 QC`` are our ``x y z w``; 1.0 writes ``QUATERNION_TYPE =
    LAST`` and ``ATTITUDE_DIR = A2B``). Rates, when present, are written as
    ``QUATERNION/ANGVEL`` (2.0) or ``QUATERNION/RATE`` (1.0) in deg/s in the
    body frame. Epochs are ``epoch + t`` with every digit needed to read
    back the same float64 times; a table without an epoch is written from
    ``2000-01-01T12:00:00`` (noted in a COMMENT). Frame and object names
    default to the table's metadata, else ``EME2000`` / ``SC_BODY_1`` /
    ``UNKNOWN``. Extra ``columns`` have no place in an AEM and are not written.

    Parameters
    ----------
    table : AttitudeTable
    path : str or path-like
    version : {"2.0", "1.0"}
        AEM version (CCSDS 504.0-B-2 or 504.0-B-1).
    originator, object_name, object_id : str, optional
        ``ORIGINATOR``, ``OBJECT_NAME``, ``OBJECT_ID``.
    reference_frame, body_frame : str, optional
        ``REF_FRAME_A`` and ``REF_FRAME_B``.
    time_system : str, optional
        ``TIME_SYSTEM`` of ``table.epoch`` (default: the table's, else UTC).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    v = str(version)
    if v not in ("1.0", "2.0", "1", "2"):
        raise ValueError(f"Expected `version` to be '1.0' or '2.0', got {version!r}.")
    v1 = v.startswith("1")
    md = table.metadata
    ts = (time_system or md.get("TIME_SYSTEM") or "UTC").upper()
    utc = ts in _TIME_SYSTEMS_UTC
    comments = []
    if table.epoch:
        try:
            e0 = _Epoch.parse(table.epoch, utc=utc)
        except ValueError as exc:
            raise ValueError(f"{path}: the table's epoch cannot be written: {exc}.") from None
    else:
        e0 = _Epoch.parse("2000-01-01T12:00:00", utc=utc)
        comments.append("The table had no epoch: times are written from 2000-01-01T12:00:00 "
                        f"{ts} (t = 0).")
    ref = reference_frame or md.get("reference_frame") or "EME2000"
    body = body_frame or md.get("body_frame") or "SC_BODY_1"
    out = [f"CCSDS_AEM_VERS = {'1.0' if v1 else '2.0'}"]
    for c in list(md.get("COMMENT", [])) if isinstance(md.get("COMMENT"), list) else []:
        if c not in md.get("SEGMENT_COMMENT", []):
            out.append(f"COMMENT {c}")
    for c in comments:
        out.append(f"COMMENT {c}")
    if not v1 and md.get("CLASSIFICATION"):
        out.append(f"CLASSIFICATION = {md['CLASSIFICATION']}")
    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")
    out.append(f"CREATION_DATE = {now}")
    out.append(f"ORIGINATOR = {originator or md.get('ORIGINATOR') or 'attitude-fmu'}")
    if not v1 and md.get("MESSAGE_ID"):
        out.append(f"MESSAGE_ID = {md['MESSAGE_ID']}")
    for seg in table.segments:
        sm = seg.metadata
        if len(seg) == 0:
            raise ValueError(f"{path}: cannot write an empty segment.")
        epochs = [e0.plus(x) for x in seg.t]
        has_w = seg.w is not None
        out.append("")
        out.append("META_START")
        for c in sm.get("SEGMENT_COMMENT", []):
            out.append(f"COMMENT {c}")
        out.append(f"OBJECT_NAME = {object_name or sm.get('OBJECT_NAME') or 'UNKNOWN'}")
        out.append(f"OBJECT_ID = {object_id or sm.get('OBJECT_ID') or 'UNKNOWN'}")
        if sm.get("CENTER_NAME"):
            out.append(f"CENTER_NAME = {sm['CENTER_NAME']}")
        out.append(f"REF_FRAME_A = {ref}")
        out.append(f"REF_FRAME_B = {body}")
        if v1:
            out.append("ATTITUDE_DIR = A2B")
        out.append(f"TIME_SYSTEM = {ts}")
        out.append(f"START_TIME = {epochs[0].iso()}")
        lo, hi = seg.span
        if lo != seg.t[0]:
            out.append(f"USEABLE_START_TIME = {e0.plus(lo).iso()}")
        if hi != seg.t[-1]:
            out.append(f"USEABLE_STOP_TIME = {e0.plus(hi).iso()}")
        out.append(f"STOP_TIME = {epochs[-1].iso()}")
        if v1:
            out.append(f"ATTITUDE_TYPE = {'QUATERNION/RATE' if has_w else 'QUATERNION'}")
            out.append("QUATERNION_TYPE = LAST")
            if has_w:
                out.append("RATE_FRAME = REF_FRAME_B")
        else:
            out.append(f"ATTITUDE_TYPE = {'QUATERNION/ANGVEL' if has_w else 'QUATERNION'}")
            if has_w:
                out.append(f"ANGVEL_FRAME = {body}")
        im, deg = _aem_method(seg)
        orig = sm.get("INTERPOLATION_METHOD")
        if orig and "INTERPOLATION_DEGREE" in sm and _map_method(
                orig, int(sm["INTERPOLATION_DEGREE"]), has_w) == (seg.method, seg.degree):
            im, deg = orig.upper(), int(sm["INTERPOLATION_DEGREE"])  # keep the file's own word
        if im:
            out.append(f"INTERPOLATION_METHOD = {im}")
            out.append(f"INTERPOLATION_DEGREE = {deg}")
        out.append("META_STOP")
        out.append("")
        out.append("DATA_START")
        wdeg = np.degrees(seg.w) if has_w else None
        for i, e in enumerate(epochs):
            fields = [e.iso()] + [_fmt(x) for x in seg.q[i]]
            if has_w:
                fields += [_fmt(x) for x in wdeg[i]]
            out.append(" ".join(fields))
        out.append("DATA_STOP")
    with open(path, "w", encoding="utf-8") as f:
        f.write("\n".join(out) + "\n")
    return path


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
    with open(path, newline="", encoding="utf-8") as f:
        for lineno, raw in enumerate(f, start=1):
            s = raw.strip()
            if not s or s.startswith("#"):
                continue
            cell = next(csv.reader([raw], skipinitialspace=True))[0].strip()
            try:
                values.append(float(cell))
            except ValueError:
                if first:
                    first = False
                    continue  # a header
                raise ValueError(f"{path}, line {lineno}: expected a time in s, got {cell!r}.") from None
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
        raise ValueError(f"{path}, line {lines[k + 1]}: time {t[k + 1]!r} does not follow "
                         f"{t[k]!r}; expected strictly increasing times.")
    return t
