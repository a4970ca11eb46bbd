"""Interpolate a (possibly multi-segment) attitude table without mixing segments."""

from __future__ import annotations

import numpy as np

from .._checks import as_array
from ._registry import default_method

__all__ = ["SegmentedInterpolator"]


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
        from ._interpolator import Interpolator

        self.table = table
        self.extrapolate = bool(extrapolate)
        self.spans = [s.span for s in table.segments]
        self.interpolators = []
        self.methods = []
        for k, seg in enumerate(table.segments):
            m = method or seg.method or default_method(seg.w is not None)
            opts = dict(options)
            d = degree if degree is not None else (seg.degree if m == "polynomial" else None)
            if d is not None:
                opts["degree"] = d
            w = seg.w
            if (
                method is None
                and m == "polynomial"
                and str(seg.metadata.get("INTERPOLATION_METHOD", "")).upper() == "LAGRANGE"
            ):
                w = None  # the file asks for Lagrange: positions only
            if len(seg) < 2:
                where = f" of {seg.source}" if seg.source else ""
                raise ValueError(
                    f"Segment {k + 1}{where} has {len(seg)} sample; interpolating needs at least 2."
                )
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
        idx = np.full(tq.shape, segment, dtype=np.intp) if segment is not None else self.segment_of(tq)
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
                    f"({spans}); pass extrapolate=True to propagate from the nearest one."
                )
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
