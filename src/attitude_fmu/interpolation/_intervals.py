"""The methods that are an instance of the form: their interval builders and their builders.

Each interval builder maps the end samples of an interval (or of every
interval, in batch) to ``(A, phi, p, timing, normalize)`` of :mod:`._form`,
on components with either backend. :func:`form_batch` (the batch
:class:`~attitude_fmu.interpolation.Interpolator`) and :func:`form_segment`
(the FMU's per-sample :func:`._segment.build_segment`) run the one a
method's registry entry names (:attr:`~._registry.MethodSpec.interval`). A
new two-sample method of the form is its interval builder in its own module
and its :data:`~._registry.METHODS` entry, with ``batch`` and ``segment``
naming the two builders here.
"""

from __future__ import annotations

import numpy as np

from .._ops import ArrayOps, FloatOps
from ._fits import build_polynomial, hermite_interval, linear_interval, two_sided_interval
from ._form import FormSegment, _Form
from ._registry import _check_base, builder
from ._timing import check_timing, slerp_interval
from ._two_sided import TwoSidedSegment, form_constants


def linear(qa, qb, phi, T, wa, wb, opts, ops):
    A, ph, p = linear_interval(qa, qb)
    return A, ph, p, None, bool(opts.get("normalize", True))


def slerp(qa, qb, phi, T, wa, wb, opts, ops):
    A, ph, p, tim = slerp_interval(qa, qb, phi, T, wa, wb, check_timing(opts.get("timing", "linear")), ops)
    return A, ph, p, tim, True


def hermite(qa, qb, phi, T, wa, wb, opts, ops):
    # the verbatim, mean-rate and auto bases; the two-sided base (the default) is not of the
    # form: :func:`._fits.two_sided_interval` (per step) and :func:`._fits.build_polynomial` (batch)
    base = _check_base(opts.get("base"), opts.get("mean_rate"))
    if base == "two_sided":
        raise ValueError("the two-sided base is not an interval of the form; use _fits.two_sided_interval.")
    A, ph, p = hermite_interval(qa, qb, phi, T, wa, wb, base, ops)
    return A, ph, p, None, bool(opts.get("normalize", True))


# ---- the builders the registry names (``batch``: every interval on arrays; ``segment``: one on floats)


def form_batch(method, itp, Qc, phi, options):
    """The :class:`._form._Form` of every interval of ``itp`` (sign-chained ``Qc``, rotations ``phi``)."""
    t, w = itp.t, itp.w
    T = np.diff(t)
    wa = wb = None
    if w is not None:
        wa, wb = tuple(w[:-1].T), tuple(w[1:].T)
    opts = {"timing": options.get("timing", "linear"), "base": itp.base, "normalize": itp.normalize}
    interval = builder(method, "interval")
    A, ph, p, tim, norm = interval(tuple(Qc[:-1].T), tuple(Qc[1:].T), tuple(phi.T), T, wa, wb, opts, ArrayOps)
    return _Form(t[:-1], T, A, ph, p, norm, tim)


def form_segment(method, t, qs, phis, w, i, j, options):
    """Interval ``i`` on floats from the window's chain ``qs``, ``phis`` (interval ``i`` at ``j``)."""
    t0 = t[i]
    T = t[i + 1] - t0
    wa = wb = None
    if w is not None:
        wa, wb = w[i], w[i + 1]
    A, ph, p, tim, norm = builder(method, "interval")(qs[j], qs[j + 1], phis[j], T, wa, wb, options, FloatOps)
    return FormSegment.build(t0, T, A, ph, p, tim, norm)


def hermite_batch(method, itp, Qc, phi, options):
    if itp.base == "two_sided":
        return polynomial_batch(method, itp, Qc, phi, options)
    return form_batch(method, itp, Qc, phi, options)


def hermite_segment(method, t, qs, phis, w, i, j, options):
    if _check_base(options.get("base"), options.get("mean_rate")) != "two_sided":
        return form_segment("hermite", t, qs, phis, w, i, j, options)
    t0 = t[i]
    T = t[i + 1] - t0
    wa = wb = None
    if w is not None:
        wa, wb = w[i], w[i + 1]
    A, x, y, p, _ = two_sided_interval(qs[j], qs[j + 1], phis[j], T, wa, wb, FloatOps)
    return TwoSidedSegment(
        t0, T, tuple(p[::-1]), form_constants(A, x, y, FloatOps), bool(options.get("normalize", True))
    )


def polynomial_batch(method, itp, Qc, phi, options):
    """hermite's two-sided base and polynomial (a :class:`._form._Form` or a two-sided form)."""
    return build_polynomial(
        itp.t, Qc, itp.w, phi, method, options.get("degree"), options.get("window"), itp.base, itp.normalize
    )


def polynomial_segment(method, t, qs, phis, w, i, j, options):
    """polynomial of degree 3 with rates: the hermite cubic."""
    if w is None or options.get("degree", 3) != 3:
        raise ValueError("build_segment builds polynomial of degree 3 with rates only (the hermite cubic).")
    return hermite_segment("hermite", t, qs, phis, w, i, j, options)
