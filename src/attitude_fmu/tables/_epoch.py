"""Epochs: ISO calendar or day-of-year strings <-> exact seconds, with UTC leap seconds."""

from __future__ import annotations

import bisect
import datetime as _dt
import decimal
import re

_DEC = decimal.Context(prec=60)

#: Days (UTC) at whose end a leap second 23:59:60 was inserted (IERS
#: Bulletin C; none announced after 2016-12-31, TAI - UTC = 37 s since 2017).
_LEAP_DAYS = [
    (1972, 6, 30),
    (1972, 12, 31),
    (1973, 12, 31),
    (1974, 12, 31),
    (1975, 12, 31),
    (1976, 12, 31),
    (1977, 12, 31),
    (1978, 12, 31),
    (1979, 12, 31),
    (1981, 6, 30),
    (1982, 6, 30),
    (1983, 6, 30),
    (1985, 6, 30),
    (1987, 12, 31),
    (1989, 12, 31),
    (1990, 12, 31),
    (1992, 6, 30),
    (1993, 6, 30),
    (1994, 6, 30),
    (1995, 12, 31),
    (1997, 6, 30),
    (1998, 12, 31),
    (2005, 12, 31),
    (2008, 12, 31),
    (2012, 6, 30),
    (2015, 6, 30),
    (2016, 12, 31),
]
_LEAP_ORD = [_dt.date(*d).toordinal() for d in _LEAP_DAYS]

_EPOCH_RE = re.compile(
    r"^(?P<year>\d{4})-(?:(?P<month>\d{2})-(?P<day>\d{2})|(?P<doy>\d{3}))"
    r"T(?P<h>\d{2}):(?P<m>\d{2}):(?P<s>\d{2})(?P<frac>\.\d*)?Z?$"
)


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
            raise ValueError(
                f"{text!r} is not an epoch of the form YYYY-MM-DDThh:mm:ss[.d] or YYYY-DDDThh:mm:ss[.d]"
            )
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
        is_leap_second = sec == 60 and h == 23 and mi == 59 and utc and date.toordinal() in _LEAP_ORD
        if h > 23 or mi > 59 or (sec > 59 and not is_leap_second):
            raise ValueError(f"{text!r} has an invalid time of day")
        day_sec = h * 3600 + mi * 60 + sec
        count = _DEC.add(decimal.Decimal(date.toordinal() * 86400 + day_sec), frac)
        if utc:
            count = _DEC.add(count, bisect.bisect_left(_LEAP_ORD, date.toordinal()))
        return cls(count, utc)

    def plus(self, seconds) -> _Epoch:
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
# Vectorized epochs: arrays of instants as (whole seconds, attoseconds)
# ---------------------------------------------------------------------------
#
# An array of instants is a pair of int64 arrays ``(sec, atto)``: ``sec`` is
# the whole-second count of :class:`_Epoch` (proleptic Gregorian ordinal day
# * 86400 + second of day, plus the leap seconds before that day for UTC)
# and ``atto`` the fraction in units of 1e-18 s (0 <= atto < 1e18). It is
# exact for every epoch written with at most 18 decimals of a second (finer
# digits are rounded to the attosecond; :func:`seconds_between` then takes
# them exactly from the text, see ``exact``).

import numpy as np  # noqa: E402  (the scalar part above is numpy-free)

_ATTO = 10**18
_ORD_1970 = _dt.date(1970, 1, 1).toordinal()
_LEAP_ORD_A = np.array(_LEAP_ORD, dtype=np.int64)
#: The count at which leap second k (0-based) starts: the end of its day, plus k.
_LEAP_COUNT_A = (_LEAP_ORD_A + 1) * 86400 + np.arange(len(_LEAP_ORD), dtype=np.int64)
_LD_EXACT = np.finfo(np.longdouble).nmant >= 63  # x87 extended: 64-bit significand
#: Longest epoch text accepted (a date, a time and 40 decimals).
MAX_EPOCH_CHARS = 64
_D = np.int64


def _digits(m, cols):
    """Integer value of the digit columns ``cols`` of the char matrix ``m`` and a validity mask."""
    d = m[:, cols].astype(_D) - 48
    ok = np.all((d >= 0) & (d <= 9), axis=1)
    v = np.zeros(len(m), _D)
    for j in range(len(cols)):
        v = v * 10 + d[:, j]
    return v, ok


def parse_epochs(m, lengths, *, utc):
    """Parse a char matrix of epochs (N, W) uint8, NUL padded, each of ``lengths`` chars.

    Forms ``YYYY-MM-DDThh:mm:ss[.d*][Z]`` and ``YYYY-DDDThh:mm:ss[.d*][Z]``
    (CCSDS 502.0 / 504.0 ASCII time codes A and B), row by row.

    Returns
    -------
    sec, atto : ndarray of int64, shape (N,)
    bad : int
        Index of the first malformed row, or -1.
    exact : ndarray of intp
        Rows with more than 18 decimals (their ``atto`` is rounded down).
    """
    n, width = m.shape
    if width < 24:
        m = np.concatenate([m, np.zeros((n, 24 - width), np.uint8)], axis=1)
    lengths = np.asarray(lengths, _D)
    z = m[np.arange(n), np.maximum(lengths - 1, 0)] == ord("Z")
    end = lengths - z  # chars before an optional trailing Z
    ok = (m[:, 4] == ord("-")) & (end >= 17)
    cal = (m[:, 7] == ord("-")) & (m[:, 10] == ord("T"))
    doy_form = (~cal) & (m[:, 8] == ord("T"))
    ok &= cal | doy_form
    year, o1 = _digits(m, [0, 1, 2, 3])
    month, o2 = _digits(m, [5, 6])
    day, o3 = _digits(m, [8, 9])
    doy, o4 = _digits(m, [5, 6, 7])
    ok &= o1 & np.where(cal, o2 & o3, o4)
    base = np.where(cal, 0, -2)  # the time of day starts 2 chars earlier in the DOY form
    rows = np.arange(n)[:, None]
    uniform = bool(cal.all())  # (the usual file) every column is where the calendar form has it
    tm = m[:, 11:19] if uniform else m[rows, base[:, None] + np.arange(11, 19)]  # hh:mm:ss
    h, o5 = _digits(tm, [0, 1])
    mi, o6 = _digits(tm, [3, 4])
    s, o7 = _digits(tm, [6, 7])
    ok &= o5 & o6 & o7 & (tm[:, 2] == ord(":")) & (tm[:, 5] == ord(":"))
    p0 = 19 + base  # where '.' goes
    nfrac = end - p0 - 1  # decimals
    has_dot = end > p0
    at_p0 = m[:, 19] if uniform else m[np.arange(n), np.minimum(p0, m.shape[1] - 1)]
    ok &= (end == p0) | (has_dot & (at_p0 == ord(".")))
    nfrac = np.where(has_dot, nfrac, 0)
    # decimals: up to 18 exactly, the rest flagged
    wf = int(nfrac.max()) if n else 0
    atto = np.zeros(n, _D)
    if wf > 0:
        inside = np.arange(wf) < nfrac[:, None]
        if uniform:  # wf <= width - 20: the decimals' columns are in m
            fc = m[:, 20 : 20 + wf].astype(_D) - 48
        else:
            idx = (p0 + 1)[:, None] + np.arange(wf)
            fc = m[rows, np.minimum(idx, m.shape[1] - 1)].astype(_D) - 48
        ok &= np.all(~inside | ((fc >= 0) & (fc <= 9)), axis=1)
        fc = np.where(inside, fc, 0)
        k = min(wf, 18)
        atto = fc[:, :k] @ (10 ** np.arange(17, 17 - k, -1, dtype=_D))  # exact: below 10^18
    exact = np.flatnonzero(nfrac > 18)
    # calendar -> days since 1970 (numpy datetime64 on the date part, which checks it)
    month = np.where(cal, month, 1)
    day = np.where(cal, day, 1)
    ok &= (month >= 1) & (month <= 12) & (day >= 1) & (day <= 31) & (year >= 1)
    yok = np.where(ok, year, 2000)
    y0 = (yok - 1970).astype("datetime64[Y]")
    mdays = (y0 + (np.where(ok, month, 1) - 1).astype("timedelta64[M]")).astype("datetime64[D]")
    leap_year = (yok % 4 == 0) & ((yok % 100 != 0) | (yok % 400 == 0))
    dim = np.array([31, 28, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31], _D)[np.where(ok, month, 1) - 1]
    dim = dim + ((np.where(ok, month, 1) == 2) & leap_year)
    ok &= np.where(cal, day <= dim, (doy >= 1) & (doy <= 365 + leap_year))
    days = mdays.astype(_D) + np.where(cal, day, doy) - 1
    ordinal = days + _ORD_1970
    leap_second = (s == 60) & (h == 23) & (mi == 59) & utc & np.isin(ordinal, _LEAP_ORD_A)
    ok &= (h <= 23) & (mi <= 59) & ((s <= 59) | leap_second)
    sec = ordinal * 86400 + h * 3600 + mi * 60 + s
    if utc:
        sec = sec + np.searchsorted(_LEAP_ORD_A, ordinal, side="left")
    bad = int(np.argmin(ok)) if not np.all(ok) else -1
    return sec, atto, bad, exact


def epochs_from_text(texts, *, utc):
    """``parse_epochs`` on a sequence of strings (bytes or str); returns (sec, atto, bad, exact)."""
    b = [x.encode("ascii", "replace") if isinstance(x, str) else bytes(x) for x in texts]
    w = max([len(x) for x in b] + [1])
    m = np.frombuffer(b"".join(x.ljust(w, b"\0") for x in b), np.uint8).reshape(len(b), w)
    return parse_epochs(m, [len(x) for x in b], utc=utc)


def to_epoch(sec, atto, utc) -> _Epoch:
    """One instant of an array as an :class:`_Epoch`."""
    return _Epoch(_DEC.add(decimal.Decimal(int(sec)), decimal.Decimal(int(atto)).scaleb(-18)), utc)


def from_epoch(e: _Epoch):
    """(sec, atto) of an :class:`_Epoch`, the fraction rounded down to the attosecond."""
    whole = int(e.count.to_integral_value(rounding=decimal.ROUND_FLOOR))
    atto = int(
        _DEC.multiply(
            _DEC.subtract(e.count, decimal.Decimal(whole)), decimal.Decimal(_ATTO)
        ).to_integral_value(rounding=decimal.ROUND_FLOOR)
    )
    return whole, atto


#: Rows computed at a time by :func:`seconds_between` (its temporaries stay small).
_ROWS = 1 << 16


def seconds_between(sec, atto, sec0, atto0):
    """float64 seconds from ``(sec0, atto0)`` to each ``(sec, atto)``, correctly rounded.

    Computed in extended precision (64-bit significand) and rounded once;
    the rare results within 0.004 ulp of a rounding midpoint are recomputed
    exactly (and all of them where ``long double`` is only a double).
    """
    sec = np.asarray(sec, _D)
    atto = np.asarray(atto, _D)
    if sec.ndim != 1 or sec.size <= _ROWS:
        return _seconds_between(sec, atto, sec0, atto0)
    out = np.empty(sec.shape)
    for i in range(0, sec.size, _ROWS):
        out[i : i + _ROWS] = _seconds_between(sec[i : i + _ROWS], atto[i : i + _ROWS], sec0, atto0)
    return out


def _seconds_between(sec, atto, sec0, atto0):
    ds = np.asarray(sec, _D) - _D(sec0)
    da = np.asarray(atto, _D) - _D(atto0)
    if _LD_EXACT:
        x = ds.astype(np.longdouble) + da.astype(np.longdouble) / np.longdouble(_ATTO)
        t = x.astype(np.float64)
        err = np.abs(x - t.astype(np.longdouble)).astype(np.float64)
        sp = np.spacing(np.abs(t))
        mant = np.frexp(t)[0]
        risky = (np.abs(err - 0.5 * sp) <= 4e-3 * sp) | (np.abs(np.abs(mant) - 0.5) == 0.0)
        risky &= ds != 0
        risky |= (ds == 0) & (da != 0) & (np.abs(err - 0.5 * sp) <= 4e-3 * sp)
        fix = np.flatnonzero(risky)
    else:  # pragma: no cover - platforms whose long double is a double
        t = np.empty(ds.shape)
        fix = range(ds.size)
    for i in fix:
        t[i] = float(_DEC.add(decimal.Decimal(int(ds[i])), decimal.Decimal(int(da[i])).scaleb(-18)))
    return t


def add_seconds(sec0, atto0, digits_int, digits_atto):
    """(sec, atto) of ``(sec0, atto0)`` plus whole seconds and attoseconds (signed, any size)."""
    a = _D(atto0) + digits_atto
    carry = np.floor_divide(a, _ATTO)
    return _D(sec0) + digits_int + carry, a - carry * _ATTO


def format_epochs(sec, atto, *, utc, min_decimals=3) -> np.ndarray:
    """``YYYY-MM-DDThh:mm:ss.f`` texts of instants (S array), every significant decimal, at least 3.

    A UTC leap second is shown as ``23:59:60.f`` of its day.
    """
    sec = np.asarray(sec, _D)
    atto = np.asarray(atto, _D)
    n = sec.size
    leap = np.zeros(n, bool)
    if utc:
        j = np.searchsorted(_LEAP_COUNT_A, sec, side="right")  # leap seconds started at or before
        on = (j > 0) & (sec == _LEAP_COUNT_A[np.maximum(j - 1, 0)])
        leap = on
        sec = sec - np.where(on, j, j)  # on a leap second: j - 1 passed, and show second 59 + 1
    days, day_sec = np.divmod(sec, 86400)
    h, rem = np.divmod(day_sec, 3600)
    mi, s = np.divmod(rem, 60)
    s = s + leap
    date = (days - _ORD_1970).astype("datetime64[D]").astype("S10")
    # 18 decimals, the trailing zeros dropped (at least min_decimals kept)
    frac = np.zeros((n, 18), np.uint8)
    a = atto.copy()
    for j in range(17, -1, -1):
        a, r = np.divmod(a, 10)
        frac[:, j] = r
    nz = frac != 0
    last = np.where(nz.any(axis=1), 17 - np.argmax(nz[:, ::-1], axis=1), -1)
    keep = np.maximum(last + 1, min_decimals)
    out = np.zeros((n, 20 + 18), np.uint8)
    out[:, :10] = np.frombuffer(date.tobytes(), np.uint8).reshape(n, 10)
    out[:, 10] = ord("T")
    for c, v in ((11, h), (14, mi), (17, s)):
        out[:, c] = 48 + v // 10
        out[:, c + 1] = 48 + v % 10
    out[:, 13] = out[:, 16] = ord(":")
    out[:, 19] = ord(".")
    out[:, 20:] = np.where(np.arange(18) < keep[:, None], frac + 48, 0)
    return out.view("S38").ravel()


#: The characters of the calendar form ``YYYY-MM-DDThh:mm:ss`` that are not digits.
_SEPARATORS = ((4, ord("-")), (7, ord("-")), (10, ord("T")), (13, ord(":")), (16, ord(":")))


def parse_epochs_arrow(col, *, utc):
    """``parse_epochs`` of a pyarrow string array, by pyarrow's kernels, or None.

    Takes the calendar form ``YYYY-MM-DDThh:mm:ss[.d*]`` only (no leap second
    23:59:60, no day-of-year form, no 'Z': any of those, or any invalid epoch,
    gives None, and the caller parses the array with :func:`parse_epochs`,
    which names the row). The characters are checked against the form on the
    array's bytes (every byte a digit but the separators, each in its place);
    the date and time of day are pyarrow's ISO 8601 cast to whole seconds,
    which checks the calendar; the first 18 decimals are read as an integer.

    Returns
    -------
    (sec, atto, exact) as :func:`parse_epochs` (without ``bad``), or None.
    """
    import pyarrow as pa
    import pyarrow.compute as pc

    n = len(col)
    if n == 0 or col.null_count:
        return None
    bufs = col.buffers()
    off = np.frombuffer(bufs[1], np.int32, count=n + 1, offset=4 * col.offset)
    lengths = np.diff(off)
    if int(lengths.min()) < 19 or int(lengths.max()) > MAX_EPOCH_CHARS:
        return None
    data = np.frombuffer(bufs[2], np.uint8)[off[0] : off[-1]]
    starts = off[:-1] - off[0]
    dotted = lengths > 19
    # the separators in place and no other byte that is not a digit
    if np.count_nonzero((data - np.uint8(48)) > 9) != 5 * n + np.count_nonzero(dotted):
        return None
    for p, c in _SEPARATORS:
        if not np.all(data[starts + p] == c):
            return None
    if not np.all(data[(starts + 19)[dotted]] == ord(".")):
        return None
    try:
        b = col.cast(pa.binary())
        whole = pc.binary_slice(b, 0, 19).cast(pa.string())
        sec = _arrow_int64(pc.cast(pc.cast(whole, pa.timestamp("s")), pa.int64()))
        if np.any(dotted):
            frac = pc.utf8_rpad(pc.binary_slice(b, 20, 38).cast(pa.string()), 18, "0")
            atto = _arrow_int64(pc.cast(frac, pa.int64()))
        else:
            atto = np.zeros(n, _D)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None  # an invalid date or time of day, or a leap second
    ordinal = sec // 86400 + _ORD_1970
    sec += _ORD_1970 * 86400
    if utc:
        sec += np.searchsorted(_LEAP_ORD_A, ordinal, side="left")
    return sec, atto, np.flatnonzero(lengths > 38)


def _arrow_int64(arr) -> np.ndarray:
    """A pyarrow integer array or chunked array (no nulls) as a new numpy int64 array."""
    chunks = arr.chunks if hasattr(arr, "chunks") else [arr]
    out = np.empty(sum(len(c) for c in chunks), _D)
    i = 0
    for c in chunks:
        k = len(c)
        width = c.type.bit_width // 8
        dt = {4: np.int32, 8: np.int64}[width]
        out[i : i + k] = np.frombuffer(c.buffers()[1], dt, count=k, offset=width * c.offset)
        i += k
    return out
