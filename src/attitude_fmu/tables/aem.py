"""CCSDS Attitude Ephemeris Messages (KVN): read_aem, write_aem."""

from __future__ import annotations

import datetime as _dt
import re
import warnings
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from .. import quaternion as Q
from . import _epoch as E
from ._epoch import _Epoch
from ._table import AttitudeTable, _concat_views
from ._text import (
    BLOCK,
    MAX_LINE,
    Irregular,
    arrow_float64,
    decode,
    format_floats,
    newlines,
    parse_block,
    parse_words_and_numbers,
    pyarrow_csv,
    quote,
    text_lines,
)
from .csv import _ARROW_THREADS, _ROWS, _all_finite, _check_rows, _unit

_HEADER_KEYS = {"CCSDS_AEM_VERS", "CLASSIFICATION", "CREATION_DATE", "ORIGINATOR", "MESSAGE_ID"}
_META_KEYS = {
    "OBJECT_NAME",
    "OBJECT_ID",
    "CENTER_NAME",
    "REF_FRAME_A",
    "REF_FRAME_B",
    "ATTITUDE_DIR",
    "TIME_SYSTEM",
    "START_TIME",
    "USEABLE_START_TIME",
    "USEABLE_STOP_TIME",
    "STOP_TIME",
    "ATTITUDE_TYPE",
    "QUATERNION_TYPE",
    "EULER_ROT_SEQ",
    "RATE_FRAME",
    "ANGVEL_FRAME",
    "INTERPOLATION_METHOD",
    "INTERPOLATION_DEGREE",
}
_REQUIRED_META = (
    "OBJECT_NAME",
    "OBJECT_ID",
    "REF_FRAME_A",
    "REF_FRAME_B",
    "TIME_SYSTEM",
    "START_TIME",
    "STOP_TIME",
    "ATTITUDE_TYPE",
)
#: Quaternion attitude types: number of values after the epoch, and what they are.
_QUAT_TYPES = {
    "QUATERNION": (4, "Q1 Q2 Q3 QC"),
    "QUATERNION/DERIVATIVE": (8, "Q1 Q2 Q3 QC Q1_DOT Q2_DOT Q3_DOT QC_DOT"),
    "QUATERNION/ANGVEL": (7, "Q1 Q2 Q3 QC ANGVEL_X ANGVEL_Y ANGVEL_Z"),
    "QUATERNION/RATE": (7, "Q1 Q2 Q3 QC X_RATE Y_RATE Z_RATE"),
}
_OTHER_TYPES = {
    "EULER_ANGLE",
    "EULER_ANGLE/RATE",
    "EULER_ANGLE/DERIVATIVE",
    "EULER_ANGLE/ANGVEL",
    "SPIN",
    "SPIN/NUTATION",
    "SPIN/NUTATION_MOM",
}
#: Spacecraft-fixed frame names of the SANA registry (the rest are references).
_BODY_FRAME_RE = re.compile(
    r"^(SC_BODY|ACTUATOR|CSS|DSS|ESA|GYRO|IMU|INSTRUMENT|MTA|RW|SA|"
    r"SENSOR|STARTRACKER|STAR_TRACKER|TAM)(_|\d|$)",
    re.IGNORECASE,
)
_KVN_RE = re.compile(r"^([A-Z][A-Z0-9_]*)\s*=\s*(.*?)\s*$")
_TIME_SYSTEMS_UTC = {"UTC"}
#: TIME_SYSTEM values of the SANA registry that CCSDS 504.0-B-2 refers to
#: (its annex of time systems), with calendar epochs.
_TIME_SYSTEMS = {
    "BDT",
    "GMST",
    "GPS",
    "GST",
    "GLONASS",
    "IRNSS",
    "QZSS",
    "TAI",
    "TCB",
    "TCG",
    "TDB",
    "TT",
    "UT1",
    "UTC",
}
#: Time systems of the registry whose epochs are relative to another epoch (MET,
#: MRT, SCLK): not readable without that reference.
_RELATIVE_TIME_SYSTEMS = {"MET", "MRT", "SCLK"}
#: INTERPOLATION_DEGREE's grammar: an unsigned integer.
_DEGREE_RE = re.compile(r"^[0-9]{1,9}$")
#: Highest INTERPOLATION_DEGREE read (SPICE CK type 5's MAXDEG); the data must
#: also hold enough samples for it.
MAX_DEGREE = 23
#: Keywords that a version 2.0 message no longer has: accepted with the value
#: that version 2.0 fixes (as Orekit does), refused with any other.
_V2_FIXED = {"ATTITUDE_DIR": "A2B", "QUATERNION_TYPE": "LAST"}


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


def read_aem(path, *, body_frame=None, strict=True) -> AttitudeTable:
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
    strict : bool
        True (default): data epochs must lie inside ``START_TIME`` ..
        ``STOP_TIME`` and the useable span inside the data, as the standard
        says. False reads a file that breaks only these two rules (real files
        start a fraction of a millisecond early), with a warning: epochs
        outside START..STOP are kept, and a useable span beyond the data is
        cut to the data. Nothing else is relaxed.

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
    with open(path, "rb") as f:
        return _read_aem(f, path, body_frame, strict)


def _read_aem(f, path, body_frame, strict, on_chunk=None):
    pos = {"lineno": 0}
    stream = None

    header: dict = {"COMMENT": []}
    segments_raw = []  # dicts: meta, meta_lines, rows [(lineno, tokens)], comments
    state = "header"
    seg = None
    data_start_line = meta_start_line = None
    version = None

    first_seen = False
    for lineno, s in text_lines(f, path, pos):
        if not s:
            continue
        if not first_seen:
            first_seen = True
            if s.startswith("<"):
                _fail(path, lineno, "this is an XML message; only the KVN form of the AEM is supported.")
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
                seg = {"meta": {}, "meta_lines": {}, "rows": [], "comments": [], "start_line": lineno}
                meta_start_line = lineno
                continue
            if not m:
                _fail(
                    path, lineno, f"expected a header line 'KEYWORD = value' or META_START, got {quote(s)}."
                )
            key, val = m.group(1), m.group(2)
            if version is None and key != "CCSDS_AEM_VERS":
                _fail(path, lineno, f"expected CCSDS_AEM_VERS as the first keyword, got {key}.")
            if key not in _HEADER_KEYS:
                _fail(
                    path,
                    lineno,
                    f"unknown header keyword {key}; expected one of {', '.join(sorted(_HEADER_KEYS))}.",
                )
            if key in header:
                _fail(path, lineno, f"{key} given twice in the header.")
            if key == "CCSDS_AEM_VERS":
                if val not in ("1.0", "2.0", "1", "2"):
                    _fail(path, lineno, f"CCSDS_AEM_VERS = {quote(val)}; expected 1.0 or 2.0.")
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
                _fail(
                    path,
                    lineno,
                    f"expected 'KEYWORD = value' or META_STOP in the metadata "
                    f"block opened at line {meta_start_line}, got {quote(s)}.",
                )
            key, val = m.group(1), m.group(2)
            if key not in _META_KEYS:
                hint = " (the block has no META_STOP?)" if key in ("DATA_START",) else ""
                _fail(
                    path,
                    lineno,
                    f"unknown metadata keyword {key}{hint}; expected one of "
                    f"{', '.join(sorted(_META_KEYS))} or META_STOP.",
                )
            if key in seg["meta"]:
                _fail(path, lineno, f"{key} given twice in the metadata block.")
            seg["meta"][key] = val
            seg["meta_lines"][key] = lineno
        elif state == "between_meta_data":
            if s != "DATA_START":
                _fail(path, lineno, f"expected DATA_START after META_STOP, got {quote(s)}.")
            data_start_line = lineno
            if on_chunk is None:
                seg["data"] = _data_section(f, path, seg, lineno, pos)
            else:  # each block becomes a table of its own, handed over and forgotten
                if stream is None:
                    stream = {
                        "head": {k: v for k, v in header.items() if k != "COMMENT" or v},
                        "epoch0": None,
                        "k": -1,
                        "ts0": seg["meta"]["TIME_SYSTEM"].strip().upper(),
                    }
                _stream_section(f, path, seg, lineno, pos, version, body_frame, strict, stream, on_chunk)
            segments_raw.append(seg)
            state = "after_data"
        elif state == "after_data":
            if s != "META_START":
                _fail(
                    path,
                    lineno,
                    f"expected META_START (a new segment) or the end of the file "
                    f"after DATA_STOP, got {quote(s)}.",
                )
            state = "meta"
            seg = {"meta": {}, "meta_lines": {}, "rows": [], "comments": [], "start_line": lineno}
            meta_start_line = lineno
    end = pos["lineno"]
    if state == "header":
        _fail(
            path,
            end,
            "expected META_START before the end of the file (no segment found)."
            if version is not None
            else "expected CCSDS_AEM_VERS = 1.0 or 2.0; the file is empty.",
        )
    if state == "meta":
        _fail(
            path,
            end,
            f"expected META_STOP to close the metadata block opened at line "
            f"{meta_start_line} before the end of the file.",
        )
    if state == "between_meta_data":
        _fail(path, end, "expected DATA_START after META_STOP before the end of the file.")
    if state == "data":
        _fail(
            path,
            end,
            f"expected DATA_STOP to close the data block opened at line "
            f"{data_start_line} before the end of the file.",
        )

    if on_chunk is not None:
        return None
    head = {k: v for k, v in header.items() if k != "COMMENT" or v}
    epoch0 = None
    tables = []
    ts0 = segments_raw[0]["meta"]["TIME_SYSTEM"].strip().upper()
    for seg in segments_raw:
        ts = seg["meta"]["TIME_SYSTEM"].strip().upper()
        if ts != ts0:
            _fail(
                path,
                seg["meta_lines"]["TIME_SYSTEM"],
                f"TIME_SYSTEM = {ts} differs from the "
                f"first segment's {ts0}; expected one time system for the whole file.",
            )
        tab, epoch0 = _segment_table(path, seg, version, head, epoch0, body_frame, strict)
        seg["data"] = None  # released as soon as the segment is built
        tables.append(tab)
    table = _concat_views(tables)
    if len(tables) > 1:
        table.metadata = dict(tables[0].metadata)
        table.metadata["segments"] = str(len(tables))
    return table


def _check_meta(path, seg, version, stop_line):
    meta, lines = seg["meta"], seg["meta_lines"]
    for key in _REQUIRED_META:
        if key not in meta:
            _fail(
                path,
                stop_line,
                f"the metadata block opened at line {seg['start_line']} has no "
                f"{key}; expected it before META_STOP.",
            )
    at = meta["ATTITUDE_TYPE"].upper()
    ln = lines["ATTITUDE_TYPE"]
    if at in _OTHER_TYPES:
        _fail(
            path,
            ln,
            f"ATTITUDE_TYPE = {quote(meta['ATTITUDE_TYPE'])} is not supported; expected one "
            f"of {', '.join(_QUAT_TYPES)} (quaternion types).",
        )
    if at not in _QUAT_TYPES:
        _fail(
            path,
            ln,
            f"unknown ATTITUDE_TYPE = {quote(meta['ATTITUDE_TYPE'])}; expected one of "
            f"{', '.join(_QUAT_TYPES)}.",
        )
    if version == 1:
        for key in ("ATTITUDE_DIR", "QUATERNION_TYPE"):
            if key not in meta:
                _fail(
                    path,
                    stop_line,
                    f"the metadata block opened at line {seg['start_line']} has "
                    f"no {key}; AEM 1.0 requires it for quaternions.",
                )
    if version == 2:
        for key, fixed in _V2_FIXED.items():
            if key in meta and meta[key].upper() != fixed:
                _fail(
                    path,
                    lines[key],
                    f"{key} = {quote(meta[key])} in a version 2.0 message: "
                    f"CCSDS 504.0-B-2 removed {key} (its quaternion is always "
                    "REF_FRAME_A to REF_FRAME_B, scalar QC last); write the file as version 1.0 "
                    "or convert its quaternions.",
                )
    ts = meta["TIME_SYSTEM"].strip().upper()
    if ts not in _TIME_SYSTEMS:
        why = (
            " (its epochs are relative to a reference this reader does not have)"
            if ts in _RELATIVE_TIME_SYSTEMS
            else ""
        )
        _fail(
            path,
            lines["TIME_SYSTEM"],
            f"TIME_SYSTEM = {quote(meta['TIME_SYSTEM'])} is not a "
            f"time system this reader knows{why}; expected one of "
            f"{', '.join(sorted(_TIME_SYSTEMS))}.",
        )
    if "ATTITUDE_DIR" in meta and meta["ATTITUDE_DIR"].upper() not in ("A2B", "B2A"):
        _fail(
            path, lines["ATTITUDE_DIR"], f"ATTITUDE_DIR = {quote(meta['ATTITUDE_DIR'])}; expected A2B or B2A."
        )
    if "QUATERNION_TYPE" in meta and meta["QUATERNION_TYPE"].upper() not in ("FIRST", "LAST"):
        _fail(
            path,
            lines["QUATERNION_TYPE"],
            f"QUATERNION_TYPE = {quote(meta['QUATERNION_TYPE'])}; expected FIRST or LAST.",
        )
    if at in ("QUATERNION/ANGVEL", "QUATERNION/RATE"):
        key = "ANGVEL_FRAME" if at == "QUATERNION/ANGVEL" else "RATE_FRAME"
        alt = "RATE_FRAME" if key == "ANGVEL_FRAME" else "ANGVEL_FRAME"
        if key not in meta and alt not in meta:
            _fail(
                path,
                lines["ATTITUDE_TYPE"],
                f"ATTITUDE_TYPE = {at} needs {key} (the frame the "
                "rates are expressed in); none given before META_STOP.",
            )
    if "INTERPOLATION_DEGREE" in meta:
        text = meta["INTERPOLATION_DEGREE"].strip()
        d = int(text) if _DEGREE_RE.match(text) else -1
        if d > MAX_DEGREE:
            _fail(
                path,
                lines["INTERPOLATION_DEGREE"],
                f"INTERPOLATION_DEGREE = {d} is above "
                f"{MAX_DEGREE}, the highest degree read (SPICE CK type 5's limit).",
            )
        if d < 1:
            _fail(
                path,
                lines["INTERPOLATION_DEGREE"],
                f"INTERPOLATION_DEGREE = {quote(meta['INTERPOLATION_DEGREE'])}; expected a positive integer.",
            )
    if "INTERPOLATION_METHOD" in meta and meta["INTERPOLATION_METHOD"].upper() not in (
        "LINEAR",
        "HERMITE",
        "LAGRANGE",
    ):
        _fail(
            path,
            lines["INTERPOLATION_METHOD"],
            f"INTERPOLATION_METHOD = "
            f"{quote(meta['INTERPOLATION_METHOD'])}; expected LINEAR, HERMITE or LAGRANGE.",
        )


def _resolve_frame(path, line, value, a, b, key):
    """'A' or 'B' for a RATE_FRAME / ANGVEL_FRAME value."""
    v = value.strip().upper()
    if v in ("REF_FRAME_A", "A") or (v == a.upper() and v != b.upper()):
        return "A"
    if v in ("REF_FRAME_B", "B") or (v == b.upper() and v != a.upper()):
        return "B"
    _fail(path, line, f"{key} = {quote(value)}; expected REF_FRAME_A ({a}) or REF_FRAME_B ({b}).")


class _Data:
    """The data lines of a segment as arrays: epochs (sec, atto), values, and their line numbers.

    The values are kept as ``q4`` (N, 4), the quaternion as written, and
    ``rest`` (N, ncol - 4), the rates or derivatives (None without), so that
    the table's arrays are made from them in place.
    """

    def __init__(self, capacity=0, ncol=0):
        self.parts = []  # (first row, line numbers (n,) or first line int, n)
        self.sec, self.atto, self.q4, self.rest = [], [], [], []
        self.exact = {}  # row -> _Epoch, for epochs with more than 18 decimals
        self.comments = []
        self.n = 0
        self.capacity = capacity  # rows allocated at once (an upper bound of the count)
        if capacity:
            self.sec = np.empty(capacity, np.int64)
            self.atto = np.empty(capacity, np.int64)
            self.q4 = np.empty((capacity, 4))
            self.rest = np.empty((capacity, ncol - 4)) if ncol > 4 else None

    def add(self, sec, atto, vals, lines, exact=()):
        self.parts.append((self.n, lines, len(sec)))
        for r, e in exact:
            self.exact[self.n + r] = e
        if self.capacity:
            a, b = self.n, self.n + len(sec)
            if b > self.capacity:  # pragma: no cover - the count is an upper bound
                raise AssertionError("more data lines than counted")
            self.sec[a:b], self.atto[a:b], self.q4[a:b] = sec, atto, vals[:, :4]
            if self.rest is not None:
                self.rest[a:b] = vals[:, 4:]
        else:
            self.sec.append(sec)
            self.atto.append(atto)
            self.q4.append(vals[:, :4])
            self.rest.append(vals[:, 4:])
        self.n += len(sec)

    def finish(self, ncol):
        if self.capacity:
            n = self.n
            self.sec, self.atto, self.q4 = self.sec[:n], self.atto[:n], self.q4[:n]
            if self.rest is not None:
                self.rest = self.rest[:n]
            return

        def cat(xs, dt, shape):
            return np.concatenate(xs) if xs else np.empty(shape, dt)

        self.sec = cat(self.sec, np.int64, (0,))
        self.atto = cat(self.atto, np.int64, (0,))
        self.q4 = cat(self.q4, np.float64, (0, 4))
        self.rest = cat(self.rest, np.float64, (0, ncol - 4)) if ncol > 4 else None

    def vals(self, rows=slice(None)):
        """The values of ``rows`` as written, (k, ncol) (a copy)."""
        q = self.q4[rows]
        return q if self.rest is None else np.concatenate([q, self.rest[rows]], axis=1)

    def __getitem__(self, k):
        """Line number of row ``k``."""
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(self.n))]
        k = int(k)
        for first, lines, _n in reversed(self.parts):
            if k >= first:
                return lines + (k - first) if isinstance(lines, int) else int(lines[k - first])
        raise IndexError(k)


def _stream_section(f, path, seg, start_line, pos, version, body_frame, strict, stream, on_chunk):
    """A data section handed to ``on_chunk(k, table, last)`` a block at a time (see iter_chunks)."""
    ts = seg["meta"]["TIME_SYSTEM"].strip().upper()
    if ts != stream["ts0"]:
        _fail(
            path,
            seg["meta_lines"]["TIME_SYSTEM"],
            f"TIME_SYSTEM = {ts} differs from the "
            f"first segment's {stream['ts0']}; expected one time system for the whole file.",
        )
    stream["k"] += 1
    k = stream["k"]
    ctx = {"prev": None, "first": None, "n": 0}

    def sink(part):
        seg["data"] = part
        tab, stream["epoch0"] = _segment_table(
            path, seg, version, stream["head"], stream["epoch0"], body_frame, strict, ctx=ctx
        )
        seg["data"] = None
        tab.position = f.tell()
        on_chunk(k, tab, False)

    _data_section(f, path, seg, start_line, pos, sink=sink)
    _segment_end(path, seg, stream["epoch0"], strict, ctx)
    on_chunk(k, None, True)


def _data_section(f, path, seg, start_line, pos, sink=None):
    """Read the data lines after DATA_START (at ``start_line``) up to DATA_STOP, a block at a time.

    Returns the lines as a :class:`_Data`, or, with ``sink``, hands each block's
    ``_Data`` to ``sink`` and returns the count of lines.
    """
    meta = seg["meta"]
    at = meta["ATTITUDE_TYPE"].upper()
    ncol = _QUAT_TYPES[at][0]
    utc = meta["TIME_SYSTEM"].strip().upper() in _TIME_SYSTEMS_UTC
    lineno = start_line + 1  # of the next line to read
    carry = b""
    offset = f.tell()
    start = offset

    def allocated():
        """The arrays of the section, allocated once (counted while the first blocks are parsed)."""
        with open(path, "rb") as g:
            g.seek(start)
            return _Data(_count_section(g), ncol)

    data = None if sink is None else _Data()
    # blocks parsed on threads (a block each, in the order of the file), taken in order
    pending: deque = deque()
    threads = _ARROW_THREADS

    def take():
        nonlocal data
        if data is None:
            data = allocated()
        job, block, first = pending.popleft()
        try:
            sec, atto, vals, exact = job.result()
        except Irregular:
            _parse_data_lines(path, block, first, ncol, utc, data, seg, start_line)
        else:
            data.add(sec, atto, vals, first, exact)
        if sink is not None and data.n:
            data.finish(ncol)
            total = getattr(sink, "total", 0) + data.n
            sink(data)
            sink.total = total
            data = _Data()

    def drain():
        nonlocal data
        while pending:
            take()
        if data is None:
            data = allocated()

    def unclosed():
        drain()
        _fail(
            path,
            lineno,
            f"expected DATA_STOP to close the data block opened at line {start_line} "
            "before the end of the file.",
        )

    with ThreadPoolExecutor(threads) as workers:
        while True:
            chunk = f.read(BLOCK // 2)  # half blocks: two are parsed at once
            buf = carry + chunk if carry else chunk
            if not chunk and not buf:
                unclosed()
            stop = _find_stop(buf)
            if stop is not None:
                block, rest_at = buf[: stop[0]], stop[1]
            else:
                cut = buf.rfind(b"\n") + 1 if chunk else len(buf)
                if cut == 0:
                    if len(buf) > MAX_LINE:
                        drain()
                        raise ValueError(
                            f"{path}, line {lineno}: the line is longer than {MAX_LINE} "
                            f"bytes; expected a data line (it starts {quote(buf[:80])})."
                        )
                    carry = buf
                    offset += len(chunk)
                    continue
                block, carry = buf[:cut], buf[cut:]
            if block:
                nlines = newlines(block) + (0 if block.endswith(b"\n") else 1)
                if len(pending) == threads:
                    take()
                pending.append((workers.submit(_parse_data_fast, block, ncol, utc, nlines), block, lineno))
                lineno += nlines
                if data is None and len(pending) == threads:
                    data = allocated()
            if stop is not None:
                drain()
                # continue line by line after the DATA_STOP line
                consumed = len(buf) - len(chunk)  # bytes of buf that came before this chunk
                f.seek(offset + rest_at - consumed)
                pos["lineno"] = lineno  # the DATA_STOP line
                if (data.n if sink is None else getattr(sink, "total", 0)) == 0:
                    _fail(
                        path,
                        lineno,
                        f"the data block opened at line {start_line} has no data lines; "
                        "expected at least one.",
                    )
                data.finish(ncol)
                return data
            if not chunk:
                unclosed()
            offset += len(chunk)


def _count_section(f):
    """Lines from the position of ``f`` to DATA_STOP (or the end), an upper bound of the rows."""
    start = f.tell()
    n = 0
    carry = b""
    while True:
        chunk = f.read(BLOCK)
        if not chunk:
            n += 1
            break
        buf = carry + chunk
        stop = _find_stop(buf)
        if stop is not None:
            n += newlines(buf, 0, stop[0])
            break
        cut = buf.rfind(b"\n") + 1
        n += newlines(buf, 0, cut)
        carry = buf[cut:]
    f.seek(start)
    return max(n, 1)


_STOP_RE = re.compile(rb"(?m)^[ \t]*DATA_STOP[ \t]*\r?(?:\n|$)")


def _find_stop(buf):
    """(start of the DATA_STOP line, end of it) in ``buf``, or None."""
    # 'D' is in no data line (a number or an epoch): a one-byte search is the fast one
    at = buf.find(b"D")
    while at >= 0:
        if buf.startswith(b"DATA_STOP", at):
            line = buf.rfind(b"\n", 0, at) + 1
            m = _STOP_RE.match(buf, line)
            if m is not None:
                return m.start(), m.end()
        at = buf.find(b"D", at + 1)
    return None


#: The bytes of regular data lines (any other: a keyword, a COMMENT, a word).
_DATA_BYTES = b"0123456789+-.:TeE \n"


def _parse_data_fast(block, ncol, utc, nlines=None):
    """Regular lines ``EPOCH v1 .. vncol`` (spaces between): arrays, or ``Irregular``."""
    if not block.endswith(b"\n"):
        block += b"\n"
    # pyarrow first, on single-space lines: any other line (a COMMENT, a keyword,
    # a blank line, a tab, two spaces: an empty field) fails its column count,
    # its float columns (no nulls) or the epoch parse below
    pacsv = pyarrow_csv()
    got = None
    if pacsv is not None:
        got = _pyarrow_data(pacsv, block, ncol, nlines)
    if got is not None:
        col, vals = got
        epochs = E.parse_epochs_arrow(col, utc=utc)
        if epochs is not None:
            sec, atto, long_rows = epochs
        else:
            m, length = _arrow_chars(col)
    else:
        if b"\r" in block:
            block = block.replace(b"\r\n", b"\n")
        if b"\t" in block:
            block = block.replace(b"\t", b" ")
        if block[:1] == b"\n" or b"\n\n" in block or block.translate(None, _DATA_BYTES):
            raise Irregular  # a blank line, a keyword, a COMMENT, a word: line by line
        m, length, vals = _numpy_data(block, ncol)
        epochs = None
    if epochs is None:
        sec, atto, bad, long_rows = E.parse_epochs(m, length, utc=utc)
        if bad >= 0:
            raise Irregular
        texts = [m[r, : length[r]].tobytes() for r in long_rows]
    else:
        texts = [col[int(r)].as_py().encode("ascii") for r in long_rows]
    exact = [(int(r), _Epoch.parse(x.decode("ascii"), utc=utc)) for r, x in zip(long_rows, texts)]
    return sec, atto, vals, exact


def _gather(data, starts, length):
    """Char matrix (n, max length), NUL padded, of the byte ranges ``starts`` + ``length``."""
    width = int(length.max())
    if width > E.MAX_EPOCH_CHARS or int(length.min()) < 1:
        raise Irregular
    cols = np.arange(width)
    return np.where(
        cols < length[:, None], data[np.minimum(starts[:, None] + cols, data.size - 1)], 0
    ).astype(np.uint8)


def _numpy_data(block, ncol):
    """(epoch chars, lengths, values) of lines ``EPOCH v1 .. vncol`` without pyarrow, or ``Irregular``.

    In one pass of the C block parser where it compiled
    (:func:`parse_words_and_numbers`); what it leaves, and everything without
    it, by numpy's tokenizer below (the same arrays: tested).
    Spaces separate the fields (any number; tabs and CR are replaced before).
    The arrays made are of the size of the block's whitespace and epochs, not
    of its bytes (besides one copy of the block).
    """
    got = parse_words_and_numbers(block, ncol, E.MAX_EPOCH_CHARS)  # one pass of C, where it compiled
    if got is not None:
        return got
    a = np.frombuffer(block, np.uint8)
    nl = np.flatnonzero(a == 10)
    n = nl.size
    starts = np.r_[0, nl[:-1] + 1]
    if n == 0 or int(np.max(nl - starts)) > MAX_LINE:
        raise Irregular
    sp = np.flatnonzero((a == 32) | (a == 10))  # the whitespace (about ncol + 1 per line)
    after = sp + 1
    after = after[after < a.size]
    tstart = after[(a[after] != 32) & (a[after] != 10)]  # a token starts after whitespace
    if a[0] != 32:
        tstart = np.r_[0, tstart]
    # the epoch: each line's first token, which must start the line's text
    k = np.searchsorted(tstart, starts)
    if np.any(k >= tstart.size):
        raise Irregular
    s0 = tstart[k]
    if np.any(s0 >= nl):
        raise Irregular  # a blank line
    per_line = np.diff(np.searchsorted(tstart, nl), prepend=0)
    if np.any(per_line != ncol + 1):
        raise Irregular
    e0 = sp[np.searchsorted(sp, s0)]  # the epoch's end
    length = e0 - s0
    m = _gather(a, s0, length)
    # the values: the block with its epochs blanked
    b = a.copy()
    first = np.cumsum(length) - length
    b[np.repeat(s0 - first, length) + np.arange(int(length.sum()))] = 32
    vals = parse_block(b.tobytes(), ncol, b" ")
    if vals.shape != (n, ncol):
        raise Irregular
    return m, length, vals


def _pyarrow_data(pacsv, block, ncol, nlines=None):
    """(epoch column (pyarrow strings), values) of single-space separated lines by pyarrow, or None."""
    import pyarrow as pa

    names = [f"c{i}" for i in range(ncol + 1)]
    try:
        tbl = pacsv.read_csv(
            pa.py_buffer(block),
            read_options=pacsv.ReadOptions(column_names=names, block_size=1 << 22),
            parse_options=pacsv.ParseOptions(delimiter=" ", quote_char=False, ignore_empty_lines=False),
            convert_options=pacsv.ConvertOptions(
                column_types={names[0]: pa.string(), **{c: pa.float64() for c in names[1:]}}
            ),
        )
    except (pa.ArrowException, ValueError):
        return None
    n = tbl.num_rows
    if n != (newlines(block) if nlines is None else nlines):
        return None
    vals = np.empty((n, ncol))
    try:
        for c in range(ncol):
            arrow_float64(tbl.column(c + 1), vals[:, c])
    except Irregular:
        return None
    col = tbl.column(0)
    return (col.chunks[0] if col.num_chunks == 1 else col.combine_chunks()), vals


def _arrow_chars(col):
    """(char matrix, lengths) of a pyarrow string array, for :func:`E.parse_epochs`."""
    bufs = col.buffers()
    off = np.frombuffer(bufs[1], np.int32, count=len(col) + 1, offset=4 * col.offset).astype(np.int64)
    data = np.frombuffer(bufs[2], np.uint8) if bufs[2] is not None else np.zeros(1, np.uint8)
    length = off[1:] - off[:-1]
    return _gather(data, off[:-1], length), length


def _parse_data_lines(path, block, first_line, ncol, utc, data, seg, start_line):
    """Line by line, naming the line of any error (and COMMENT lines kept)."""
    names = _QUAT_TYPES[seg["meta"]["ATTITUDE_TYPE"].upper()][1]
    at = seg["meta"]["ATTITUDE_TYPE"].upper()
    sec, atto, vals, lines, exact = [], [], [], [], []
    for i, raw in enumerate(block.split(b"\n")):
        lineno = first_line + i
        s = decode(raw, path, lineno).strip()
        if not s:
            continue
        if s.startswith("COMMENT") and (s == "COMMENT" or s[7] in " \t"):
            seg["comments"].append(s[7:].strip())
            continue
        if s in ("META_START", "DATA_START", "META_STOP") or _KVN_RE.match(s):
            _fail(
                path,
                lineno,
                f"expected DATA_STOP to close the data block opened at line {start_line}, got {quote(s)}.",
            )
        tokens = s.split()
        if len(tokens) != ncol + 1:
            _fail(
                path,
                lineno,
                f"expected an epoch and {ncol} values ({names}) for ATTITUDE_TYPE = "
                f"{at}, got {len(tokens) - 1} value(s) after the epoch.",
            )
        try:
            e = _Epoch.parse(tokens[0], utc=utc)
        except ValueError as exc:
            _fail(path, lineno, f"bad epoch: {exc}.")
        row = []
        for c, tok in enumerate(tokens[1:]):
            try:
                v = float(tok)
            except ValueError:
                v = np.nan
            if not np.isfinite(v):
                _fail(
                    path,
                    lineno,
                    f"value {c + 1} ({names.split()[c]}) is {quote(tok)}; expected a finite number.",
                )
            row.append(v)
        a, b = E.from_epoch(e)
        if len(str(e.count)) > 30:
            exact.append((len(sec), e))
        sec.append(a)
        atto.append(b)
        vals.append(row)
        lines.append(lineno)
    if sec:
        data.add(
            np.array(sec, np.int64),
            np.array(atto, np.int64),
            np.array(vals).reshape(-1, ncol),
            np.array(lines),
            exact,
        )


def _segment_table(path, seg, version, head, epoch0, body_frame, strict=True, ctx=None):
    """The table of a segment (or, with ``ctx``, of one block of its data lines)."""
    meta, lines = seg["meta"], seg["meta_lines"]
    at = meta["ATTITUDE_TYPE"].upper()
    ncol, names = _QUAT_TYPES[at]
    time_system = meta["TIME_SYSTEM"].strip().upper()
    utc = time_system in _TIME_SYSTEMS_UTC
    data = seg["data"]
    rows_lines = data

    def epoch_of(key):
        try:
            return _Epoch.parse(meta[key], utc=utc)
        except ValueError as exc:
            _fail(path, lines[key], f"bad {key}: {exc}.")

    start, stop = epoch_of("START_TIME"), epoch_of("STOP_TIME")
    if stop.count < start.count:
        _fail(
            path,
            lines["STOP_TIME"],
            f"STOP_TIME {quote(meta['STOP_TIME'])} is before START_TIME {quote(meta['START_TIME'])}.",
        )
    sec, atto = data.sec, data.atto
    n = sec.size
    for i in range(0, n, _ROWS):
        if not (
            _all_finite(data.q4[i : i + _ROWS])
            and (data.rest is None or _all_finite(data.rest[i : i + _ROWS]))
        ):
            block = data.vals(slice(i, i + _ROWS))
            r, c = np.argwhere(~np.isfinite(block))[0]
            _fail(
                path,
                data[i + r],
                f"value {c + 1} ({names.split()[c]}) is {block[r, c]!r}; expected a finite number.",
            )
    # strictly increasing epochs
    if ctx is not None and ctx["prev"] is not None:
        ps, pa_ = ctx["prev"]
        if not (sec[0] > ps or (sec[0] == ps and atto[0] > pa_)):
            _fail(
                path,
                data[0],
                f"epoch {_iso(sec, atto, 0, utc)} does not follow the previous "
                "one; expected strictly increasing epochs.",
            )
    if n > 1:
        inc = (sec[1:] > sec[:-1]) | ((sec[1:] == sec[:-1]) & (atto[1:] > atto[:-1]))
        if not np.all(inc):
            r = int(np.argmin(inc)) + 1
            _fail(
                path,
                data[r],
                f"epoch {_iso(sec, atto, r, utc)} does not follow the previous "
                f"one (line {data[r - 1]}); expected strictly increasing epochs.",
            )
    # inside START_TIME .. STOP_TIME
    s_sec, s_atto = E.from_epoch(start)
    p_sec, p_atto = E.from_epoch(stop)
    before = (sec < s_sec) | ((sec == s_sec) & (atto < s_atto))
    after = (sec > p_sec) | ((sec == p_sec) & (atto > p_atto))
    outside = before | after
    if np.any(outside):
        r = int(np.argmax(outside))
        what = (
            f"epoch {_iso(sec, atto, r, utc)} is outside START_TIME .. STOP_TIME "
            f"({quote(meta['START_TIME'])} .. {quote(meta['STOP_TIME'])}) of this segment"
        )
        if strict:
            _fail(
                path,
                data[r],
                f"{what}; pass strict=False (the command line: --lenient) to read it anyway, with a warning.",
            )
        lo = float(E.seconds_between(sec[:1], atto[:1], s_sec, s_atto)[0])
        hi = float(E.seconds_between(sec[-1:], atto[-1:], p_sec, p_atto)[0])
        warnings.warn(
            f"{path}, line {data[r]}: {what}: {int(outside.sum())} data line(s) outside "
            f"(by up to {max(-lo, hi, 0.0):.3g} s); read anyway (strict=False).",
            stacklevel=4,
        )
    if epoch0 is None:
        epoch0 = E.to_epoch(sec[0], atto[0], utc) if 0 not in data.exact else data.exact[0]
    z_sec, z_atto = E.from_epoch(epoch0)
    t = E.seconds_between(sec, atto, z_sec, z_atto)
    for r, e in data.exact.items():
        t[r] = e.minus(epoch0)
    if data.exact and 0 in data.exact and epoch0 is data.exact[0]:
        pass
    first_e = E.to_epoch(sec[0], atto[0], utc)
    last_e = E.to_epoch(sec[-1], atto[-1], utc)
    if ctx is not None:  # one block of a streamed segment: the span is checked at its end
        if ctx["first"] is None:
            ctx["first"] = first_e
        ctx["prev"] = (sec[-1], atto[-1])
        ctx["last"] = last_e
        ctx["n"] += n
        ctx["lines"] = lines
        ctx["utc"] = utc
        useable = []
        for key in ("USEABLE_START_TIME", "USEABLE_STOP_TIME"):
            useable.append(epoch_of(key).minus(epoch0) if key in meta else None)

    def span_of(key, default):
        if key not in meta:
            return default
        e = epoch_of(key)
        if e.count < start.count or e.count > stop.count:
            _fail(path, lines[key], f"{key} {quote(meta[key])} is outside START_TIME .. STOP_TIME.")
        if e.count < first_e.count or e.count > last_e.count:
            what = (
                f"{key} {quote(meta[key])} is outside the data's epochs "
                f"({first_e.iso()} .. {last_e.iso()}); nothing to interpolate there"
            )
            if strict:
                _fail(
                    path,
                    lines[key],
                    f"{what}; pass strict=False (the command line: --lenient) "
                    "to cut the useable span to the data, with a warning.",
                )
            warnings.warn(
                f"{path}, line {lines[key]}: {what}; the useable span is cut to the data (strict=False).",
                stacklevel=4,
            )
            return default
        return e.minus(epoch0)

    if ctx is not None:
        span = (float(t[0]), float(t[-1]))
    else:
        span = (span_of("USEABLE_START_TIME", float(t[0])), span_of("USEABLE_STOP_TIME", float(t[-1])))
    if span[1] < span[0]:
        _fail(path, lines["USEABLE_STOP_TIME"], "USEABLE_STOP_TIME is before USEABLE_START_TIME.")
    if "INTERPOLATION_DEGREE" in meta and ctx is None:
        d = int(meta["INTERPOLATION_DEGREE"])
        has_rates = at != "QUATERNION"
        most = 2 * n - 1 if has_rates else n - 1
        if d > most and n > 1:
            _fail(
                path,
                lines["INTERPOLATION_DEGREE"],
                f"INTERPOLATION_DEGREE = {d} needs more "
                f"samples than the segment's {n} (at most degree {most} "
                f"{'with' if has_rates else 'without'} rates).",
            )

    # --- conventions -> ours -------------------------------------------------
    first = meta.get("QUATERNION_TYPE", "LAST").upper() == "FIRST"
    order = [1, 2, 3, 0] if first else [0, 1, 2, 3]
    q_file = data.q4[:, order] if first else data.q4  # made the table's q in place
    a_name, b_name = meta["REF_FRAME_A"].strip(), meta["REF_FRAME_B"].strip()
    direction = meta.get("ATTITUDE_DIR", "A2B").upper()
    src, dst = ("A", "B") if direction == "A2B" else ("B", "A")
    body = _body_frame_of(path, lines, a_name, b_name, body_frame)
    name = {"A": a_name, "B": b_name}
    norms = np.sqrt(np.einsum("ij,ij->i", q_file, q_file)) if at == "QUATERNION/DERIVATIVE" else None
    try:
        qn = _unit(q_file)  # in place (a block of rows at a time: the bad row's block is untouched)
    except ValueError:
        _check_rows(path, rows_lines, t, q_file)  # names the line
        raise
    # q_sd: attitude of dst relative to src, v_src = R(q_sd) v_dst
    if body == dst:
        q, conj = qn, False
    else:
        qn[:, :3] *= -1.0  # the conjugate, in place
        q, conj = qn, True
    w = None
    if at == "QUATERNION/DERIVATIVE":
        qdot = data.rest[:, order] / norms[:, None]
        if conj:
            qdot = Q.conjugate(qdot)
        w = Q.rate_from_derivative(q, qdot)
    elif at in ("QUATERNION/ANGVEL", "QUATERNION/RATE"):
        key = "ANGVEL_FRAME" if "ANGVEL_FRAME" in meta else "RATE_FRAME"
        frame = _resolve_frame(path, lines[key], meta[key], a_name, b_name, key)
        omega = np.radians(data.rest, out=data.rest)  # of dst relative to src, in `frame` axes, rad/s
        if conj:
            np.negative(omega, out=omega)  # of body (= src) relative to the reference (= dst)
        if frame == body:
            w = omega
        else:
            w = Q.rotate(Q.conjugate(q), omega)  # reference axes -> body axes
    del sec, atto  # the parsed columns: released before the table is returned
    data.sec = data.atto = data.q4 = data.rest = None
    method, degree = _map_method(
        meta.get("INTERPOLATION_METHOD"),
        int(meta["INTERPOLATION_DEGREE"]) if "INTERPOLATION_DEGREE" in meta else None,
        w is not None,
    )
    md = dict(head)
    md.update(meta)
    if seg["comments"]:
        md["COMMENT"] = list(head.get("COMMENT", [])) + seg["comments"]
        md["SEGMENT_COMMENT"] = list(seg["comments"])
    md["body_frame"] = name[body]
    md["reference_frame"] = name["A" if body == "B" else "B"]
    md["TIME_SYSTEM"] = time_system
    if w is not None and not np.all(np.isfinite(w)):
        r = int(np.argmax(~np.all(np.isfinite(w), axis=1)))
        _fail(
            path,
            data[r],
            f"the body rate from this line's values ({names}) is not finite "
            "(an overflow); expected rates a double can hold.",
        )
    tab = AttitudeTable._trusted(
        np.ascontiguousarray(t),
        q,
        w,
        epoch=epoch0.iso(),
        metadata=md,
        method=method,
        degree=degree,
        span=span,
        source=str(path),
    )
    if ctx is not None:
        tab.useable = tuple(useable)
    return tab, epoch0


def _segment_end(path, seg, epoch0, strict, ctx):
    """The checks of a streamed segment that need all of its data lines (span, degree)."""
    meta, lines = seg["meta"], seg["meta_lines"]
    utc = ctx["utc"]
    first_e, last_e = ctx["first"], ctx["last"]
    start = _Epoch.parse(meta["START_TIME"], utc=utc)
    stop = _Epoch.parse(meta["STOP_TIME"], utc=utc)
    for key in ("USEABLE_START_TIME", "USEABLE_STOP_TIME"):
        if key not in meta:
            continue
        e = _Epoch.parse(meta[key], utc=utc)
        if e.count < start.count or e.count > stop.count:
            _fail(path, lines[key], f"{key} {quote(meta[key])} is outside START_TIME .. STOP_TIME.")
        if (e.count < first_e.count or e.count > last_e.count) and strict:
            _fail(
                path,
                lines[key],
                f"{key} {quote(meta[key])} is outside the data's epochs "
                f"({first_e.iso()} .. {last_e.iso()}); nothing to interpolate there; pass "
                "strict=False (the command line: --lenient) to cut the useable span to the "
                "data, with a warning.",
            )
    if "INTERPOLATION_DEGREE" in meta:
        d = int(meta["INTERPOLATION_DEGREE"])
        n = ctx["n"]
        has_rates = meta["ATTITUDE_TYPE"].upper() != "QUATERNION"
        most = 2 * n - 1 if has_rates else n - 1
        if d > most and n > 1:
            _fail(
                path,
                lines["INTERPOLATION_DEGREE"],
                f"INTERPOLATION_DEGREE = {d} needs more "
                f"samples than the segment's {n} (at most degree {most} "
                f"{'with' if has_rates else 'without'} rates).",
            )


def _iso(sec, atto, r, utc):
    return E.to_epoch(sec[r], atto[r], utc).iso()


def _body_frame_of(path, lines, a, b, body_frame):
    if body_frame is not None:
        bf = body_frame.strip().upper()
        if bf in (a.upper(), "REF_FRAME_A") and bf != b.upper():
            return "A"
        if bf in (b.upper(), "REF_FRAME_B") and bf != a.upper():
            return "B"
        _fail(
            path,
            lines.get("REF_FRAME_A"),
            f"body_frame = {quote(body_frame)} is neither REF_FRAME_A ({a}) nor REF_FRAME_B ({b}).",
        )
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


def write_aem(
    table: AttitudeTable,
    path,
    *,
    version="2.0",
    originator=None,
    object_name=None,
    object_id=None,
    reference_frame=None,
    body_frame=None,
    time_system=None,
) -> Path:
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
    with open(path, "wb") as f:
        wr = AemWriter(
            f,
            table,
            path=path,
            version=version,
            originator=originator,
            object_name=object_name,
            object_id=object_id,
            reference_frame=reference_frame,
            body_frame=body_frame,
            time_system=time_system,
        )
        for seg in table.segments:
            if len(seg) == 0:
                raise ValueError(f"{path}: cannot write an empty segment.")
            wr.write_meta(seg, seg.t[0], seg.t[-1])
            for a in range(0, len(seg), _WRITE_ROWS):
                b = min(len(seg), a + _WRITE_ROWS)
                f.write(wr.data_lines(seg.t[a:b], seg.q[a:b], None if seg.w is None else seg.w[a:b]))
            f.write(b"DATA_STOP\n")
    return path


#: Rows formatted at a time.
_WRITE_ROWS = 1 << 16


class AemWriter:
    """Writes an AEM's header, then segments: :meth:`write_meta` and :meth:`data_lines` blocks.

    ``template`` gives the header's metadata, the epoch and the time system
    (see :func:`write_aem` for the options).
    """

    def __init__(
        self,
        f,
        template,
        *,
        path,
        version="2.0",
        originator=None,
        object_name=None,
        object_id=None,
        reference_frame=None,
        body_frame=None,
        time_system=None,
    ):
        v = str(version)
        if v not in ("1.0", "2.0", "1", "2"):
            raise ValueError(f"Expected `version` to be '1.0' or '2.0', got {version!r}.")
        self.f, self.path = f, path
        self.v1 = v1 = v.startswith("1")
        md = template.metadata
        self.ts = ts = (time_system or md.get("TIME_SYSTEM") or "UTC").upper()
        self.utc = utc = ts in _TIME_SYSTEMS_UTC
        comments = []
        if template.epoch:
            try:
                self.e0 = _Epoch.parse(template.epoch, utc=utc)
            except ValueError as exc:
                raise ValueError(f"{path}: the table's epoch cannot be written: {exc}.") from None
        else:
            self.e0 = _Epoch.parse("2000-01-01T12:00:00", utc=utc)
            comments.append(
                f"The table had no epoch: times are written from 2000-01-01T12:00:00 {ts} (t = 0)."
            )
        self.z = E.from_epoch(self.e0)
        self.ref = reference_frame or md.get("reference_frame") or "EME2000"
        self.body = body_frame or md.get("body_frame") or "SC_BODY_1"
        self.object_name, self.object_id = object_name, object_id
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
        f.write(("\n".join(out) + "\n").encode("utf-8"))

    def epoch_texts(self, t) -> np.ndarray:
        """``epoch + t`` as AEM epochs (S array), with the shortest digits of each ``t``."""
        return _epoch_texts(self.e0, self.z, np.asarray(t, np.float64), self.utc)

    def write_meta(self, seg, t_first, t_last):
        """META_START .. META_STOP and DATA_START of a segment whose data spans t_first .. t_last."""
        sm = seg.metadata
        v1 = self.v1
        has_w = seg.w is not None
        first, last = (x.decode() for x in self.epoch_texts([t_first, t_last]))
        out = ["", "META_START"]
        for c in sm.get("SEGMENT_COMMENT", []):
            out.append(f"COMMENT {c}")
        out.append(f"OBJECT_NAME = {self.object_name or sm.get('OBJECT_NAME') or 'UNKNOWN'}")
        out.append(f"OBJECT_ID = {self.object_id or sm.get('OBJECT_ID') or 'UNKNOWN'}")
        if sm.get("CENTER_NAME"):
            out.append(f"CENTER_NAME = {sm['CENTER_NAME']}")
        out.append(f"REF_FRAME_A = {self.ref}")
        out.append(f"REF_FRAME_B = {self.body}")
        if v1:
            out.append("ATTITUDE_DIR = A2B")
        out.append(f"TIME_SYSTEM = {self.ts}")
        out.append(f"START_TIME = {first}")
        lo, hi = seg.span
        if lo != t_first:
            out.append(f"USEABLE_START_TIME = {self.e0.plus(lo).iso()}")
        if hi != t_last:
            out.append(f"USEABLE_STOP_TIME = {self.e0.plus(hi).iso()}")
        out.append(f"STOP_TIME = {last}")
        if v1:
            out.append(f"ATTITUDE_TYPE = {'QUATERNION/RATE' if has_w else 'QUATERNION'}")
            out.append("QUATERNION_TYPE = LAST")
            if has_w:
                out.append("RATE_FRAME = REF_FRAME_B")
        else:
            out.append(f"ATTITUDE_TYPE = {'QUATERNION/ANGVEL' if has_w else 'QUATERNION'}")
            if has_w:
                out.append(f"ANGVEL_FRAME = {self.body}")
        im, deg = _aem_method(seg)
        orig = sm.get("INTERPOLATION_METHOD")
        if (
            orig
            and "INTERPOLATION_DEGREE" in sm
            and _map_method(orig, int(sm["INTERPOLATION_DEGREE"]), has_w) == (seg.method, seg.degree)
        ):
            im, deg = orig.upper(), int(sm["INTERPOLATION_DEGREE"])  # keep the file's own word
        if im:
            out.append(f"INTERPOLATION_METHOD = {im}")
            out.append(f"INTERPOLATION_DEGREE = {deg}")
        out += ["META_STOP", "", "DATA_START"]
        self.f.write(("\n".join(out) + "\n").encode("utf-8"))

    def data_lines(self, t, q, w=None) -> bytes:
        """The data lines (bytes) of samples ``t`` (s from the epoch), ``q`` and body rates ``w``."""
        texts = self.epoch_texts(t)
        cols = [q[:, k] for k in range(4)]
        if w is not None:
            wdeg = np.degrees(w)
            cols += [wdeg[:, k] for k in range(3)]
        pacsv = pyarrow_csv()
        if pacsv is not None:
            import io

            import pyarrow as pa

            tbl = pa.table({"e": _arrow_strings(texts), **{f"c{i}": c for i, c in enumerate(cols)}})
            buf = io.BytesIO()
            pacsv.write_csv(
                tbl,
                buf,
                write_options=pacsv.WriteOptions(include_header=False, delimiter=" ", quoting_style="none"),
            )
            return buf.getvalue()
        block = np.empty((len(texts), len(cols)))
        for k, c in enumerate(cols):
            block[:, k] = c
        lines = format_floats(block)
        return "".join(
            f"{e} {ln.replace(',', ' ')}\n" for e, ln in zip((x.decode() for x in texts.tolist()), lines)
        ).encode("ascii")


def _arrow_strings(texts):
    """A pyarrow string array of a NUL-padded ``S`` array (ASCII), made from its bytes."""
    import pyarrow as pa

    n = texts.size
    m = texts.view(np.uint8).reshape(n, texts.dtype.itemsize)
    keep = m != 0
    offsets = np.zeros(n + 1, np.int32)
    np.cumsum(keep.sum(axis=1), out=offsets[1:])
    data = m[keep]
    return pa.StringArray.from_buffers(n, pa.py_buffer(offsets), pa.py_buffer(data))


def _shortest_digits(t):
    """The shortest round-trip texts of ``t`` as a NUL-padded char matrix (n, W) and lengths."""
    n = t.size
    pacsv = pyarrow_csv()
    if pacsv is not None:
        import pyarrow as pa
        import pyarrow.compute as pc

        arr = pc.cast(pa.array(t), pa.string())
        bufs = arr.buffers()
        off = np.frombuffer(bufs[1], np.int32, count=n + 1, offset=4 * arr.offset).astype(np.int64)
        data = np.frombuffer(bufs[2], np.uint8)
        starts, ends = off[:-1], off[1:]
    else:
        text = repr(t.tolist()).encode("ascii")[1:-1]
        data = np.frombuffer(text, np.uint8)
        commas = np.flatnonzero(data == 44)
        starts = np.r_[0, commas + 2]
        ends = np.r_[commas, data.size]
    lengths = ends - starts
    width = int(lengths.max()) if n else 1
    cols = np.arange(width)
    m = np.where(cols < lengths[:, None], data[np.minimum(starts[:, None] + cols, data.size - 1)], 0).astype(
        np.uint8
    )
    return m, lengths


def _outside_aem(t):
    return ValueError(
        f"t = {t!r} s from the epoch is outside the years 1 .. 9999 that an AEM epoch can write."
    )


def _epoch_text(e0, t):
    """``e0 + t`` as an epoch text (bytes), exactly."""
    try:
        return e0.plus(float(t)).iso().encode("ascii")
    except (OverflowError, ValueError):
        raise _outside_aem(t) from None


def _epoch_texts(e0, z, t, utc):
    """``e0 + t`` (t with its shortest decimal digits, added exactly) as epoch texts."""
    n = t.size
    m, lengths = _shortest_digits(t)
    neg = m[:, 0] == ord("-")
    special = np.any((m == ord("e")) | (m == ord("E")) | (m == ord("n")) | (m == ord("i")), axis=1)
    is_dot = m == ord(".")
    has_dot = is_dot.any(axis=1)
    dot = np.where(has_dot, np.argmax(is_dot, axis=1), lengths)
    d = m.astype(np.int64) - 48
    whole = np.zeros(n, np.int64)
    atto = np.zeros(n, np.int64)
    nfrac = np.where(has_dot, lengths - dot - 1, 0)
    for j in range(m.shape[1]):
        is_int = (j >= neg) & (j < dot)
        whole = np.where(is_int, whole * 10 + d[:, j], whole)
        k = j - dot - 1  # fraction digit index
        is_frac = (k >= 0) & (k < np.minimum(nfrac, 18))
        atto = np.where(is_frac, atto + d[:, j] * 10 ** np.clip(17 - k, 0, 17), atto)
    # written from their exact sums below (their digits above are not all digits)
    slow = special | (nfrac > 18) | (dot - neg > 17)
    sign = np.where(neg, -1, 1)
    sec, at = E.add_seconds(z[0], z[1], np.where(slow, 0, sign * whole), np.where(slow, 0, sign * atto))
    days = sec // 86400
    out = (days < 1) | (days > _dt.date.max.toordinal())
    if np.any(out):
        raise _outside_aem(t[int(np.argmax(out))])
    slow = np.flatnonzero(slow)
    texts = E.format_epochs(sec, at, utc=utc)
    if slow.size:
        fixed = {int(r): _epoch_text(e0, t[r]) for r in slow}
        width = max(texts.dtype.itemsize, max(len(x) for x in fixed.values()))
        texts = texts.astype(f"S{width}")
        for r, x in fixed.items():
            texts[r] = x
    return texts
