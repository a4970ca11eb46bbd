"""The in-memory attitude table: :class:`AttitudeTable` and helpers to combine tables."""

from __future__ import annotations

import numpy as np

from .. import quaternion as Q
from .._checks import as_array, as_times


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

    def __init__(
        self,
        t,
        q,
        w=None,
        *,
        epoch=None,
        metadata=None,
        segments=None,
        method=None,
        degree=None,
        span=None,
        columns=None,
        source=None,
    ):
        self._describe(source, epoch, metadata, method, degree)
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
        self._set_span(span)
        if not self.span[0] <= self.span[1]:
            raise ValueError(f"Expected `span` to be (start, stop) with start <= stop, got {span!r}.")

    @classmethod
    def _trusted(
        cls,
        t,
        q,
        w=None,
        *,
        epoch=None,
        metadata=None,
        segments=None,
        method=None,
        degree=None,
        span=None,
        columns=None,
        source=None,
    ) -> AttitudeTable:
        """A table from arrays a reader has already checked (no copy, no validation).

        ``t`` float64 (N,), ``q`` unit quaternions (N, 4), ``w`` (N, 3) or None,
        ``columns`` of shape (N,): the readers validate them (naming the line)
        before calling this, so the arrays are not copied a second time.
        """
        self = cls.__new__(cls)
        self._describe(source, epoch, metadata, method, degree)
        self._segments = list(segments) if segments and len(segments) > 1 else []
        self.t, self.q, self.w = t, q, w
        self.columns = dict(columns or {})
        self._set_span(span)
        return self

    def _describe(self, source, epoch, metadata, method, degree):
        self.source = source
        self.epoch = epoch
        self.metadata = dict(metadata or {})
        self.method = method
        self.degree = None if degree is None else int(degree)

    def _set_span(self, span):
        """``span``, or the first to the last time."""
        if span is None:
            span = (float(self.t[0]), float(self.t[-1])) if self.t.size else (0.0, 0.0)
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
        return (
            f"<AttitudeTable{where}: {len(self)} samples in {len(self.segments)} "
            f"segment(s), {rates}, epoch {self.epoch}, method {self.method}>"
        )

    def interpolator(self, method=None, *, degree=None, extrapolate=False, **options):
        """One interpolator per segment, dispatched by time (segments never mix).

        Parameters
        ----------
        method : str, optional
            Interpolation method; defaults to ``self.method``, else
            ``"hermite"`` when the table has rates and ``"slerp"`` otherwise
            (:data:`attitude_fmu.interpolation.DEFAULT_METHOD`).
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
        from ..interpolation.segmented import SegmentedInterpolator

        return SegmentedInterpolator(self, method=method, degree=degree, extrapolate=extrapolate, **options)


#: Metadata that describe a file's layout rather than the attitude's identity;
#: :func:`identity_metadata` leaves them out of a derived (e.g. resampled) table.
_LAYOUT_KEYS = {
    "CCSDS_AEM_VERS",
    "CREATION_DATE",
    "START_TIME",
    "STOP_TIME",
    "USEABLE_START_TIME",
    "USEABLE_STOP_TIME",
    "ATTITUDE_TYPE",
    "QUATERNION_TYPE",
    "ATTITUDE_DIR",
    "RATE_FRAME",
    "ANGVEL_FRAME",
    "INTERPOLATION_METHOD",
    "INTERPOLATION_DEGREE",
    "SEGMENT_COMMENT",
    "EULER_ROT_SEQ",
    "segments",
    "converted_from",
}


def identity_metadata(metadata) -> dict:
    """The metadata worth carrying to a table derived from another (object, frames, time system)."""
    return {k: (list(v) if isinstance(v, list) else v) for k, v in metadata.items() if k not in _LAYOUT_KEYS}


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
    columns = {k: np.concatenate([s.columns[k] for s in segments]) for k in first.columns if k in names}
    span = (min(s.span[0] for s in segments), max(s.span[1] for s in segments))
    kw.setdefault("epoch", first.epoch)
    kw.setdefault("metadata", first.metadata)
    kw.setdefault("method", first.method)
    kw.setdefault("degree", first.degree)
    kw.setdefault("source", first.source)
    return AttitudeTable(t, q, w, segments=segments, span=span, columns=columns, **kw)


def _concat_views(segments, **kw) -> AttitudeTable:
    """Like :func:`_concat` for checked segments, which then become views of the whole.

    The segments' own arrays are released, so the table holds each sample
    once (the concatenation is the only copy).
    """
    if len(segments) == 1:
        return segments[0]
    first = segments[0]
    has_w = all(s.w is not None for s in segments)
    t = np.concatenate([s.t for s in segments])
    q = np.concatenate([s.q for s in segments])
    w = np.concatenate([s.w for s in segments]) if has_w else None
    names = [k for k in first.columns if all(k in s.columns for s in segments[1:])]
    columns = {k: np.concatenate([s.columns[k] for s in segments]) for k in names}
    a = 0
    for s in segments:
        b = a + len(s)
        s.t, s.q = t[a:b], q[a:b]
        if w is not None:
            s.w = w[a:b]
        s.columns = {
            k: (v[a:b] if k in columns else s.columns[k])
            for k, v in {**s.columns, **columns}.items()
            if k in s.columns
        }
        a = b
    span = (min(s.span[0] for s in segments), max(s.span[1] for s in segments))
    kw.setdefault("epoch", first.epoch)
    kw.setdefault("metadata", first.metadata)
    kw.setdefault("method", first.method)
    kw.setdefault("degree", first.degree)
    kw.setdefault("source", first.source)
    return AttitudeTable._trusted(t, q, w, segments=segments, span=span, columns=columns, **kw)
