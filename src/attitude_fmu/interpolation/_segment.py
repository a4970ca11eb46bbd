"""One interval built on Python floats from the few samples around it (the FMU's path).

:func:`build_segment` runs the same kernels as the batch
:class:`~attitude_fmu.interpolation.Interpolator` (:func:`._branches.branch`,
the interval builders of :mod:`._fits`, :mod:`._timing`, :mod:`._squad`,
:func:`._form.form_coeffs`) with :class:`~attitude_fmu._ops.FloatOps`:
tens of microseconds per interval, no numpy. The samples are taken as
valid (the stream checks them as they arrive).

Where a window holds more than one interval (squad's three), the stream's
successive windows share all but one of them: the branches of the
intervals of recent windows are kept (:data:`_BRANCHES`, keyed by the
interval's samples exactly as given, so a kept branch is the one
:func:`._branches.branch` would compute again).
"""

from __future__ import annotations

import functools
from collections import OrderedDict

from .. import _kernels
from .._ops import FloatOps
from ._branches import branch
from ._registry import METHODS, builder, check_turn, window

#: ``(q_a, q_b, T, w_a, w_b) -> branch(...)`` of the intervals of recent multi-interval
#: windows (the sign-chained ``q_a``); the oldest goes when it holds :data:`_KEEP` entries
#: (each step one C call: safe with streams built from several threads).
_BRANCHES: OrderedDict = OrderedDict()
_KEEP = 16


def build_segment(method, t, q, w, i, *, degree=None, **options):
    """The segment of interval ``i`` of ``Interpolator(t, q, w, method, ...)``, built on floats.

    Parameters
    ----------
    method : str
        A method whose interval depends on a few samples: ``linear``,
        ``slerp``, ``hermite``, ``polynomial`` of degree 3 with rates (the
        hermite cubic) and ``squad``.
    t : sequence of float
        Sample times (s), strictly increasing.
    q : sequence of 4-tuples
        Unit attitudes, scalar last.
    w : sequence of 3-tuples, or None
        Body rates (rad/s); None for none.
    i : int
        Interval index; only the samples of its window (:func:`._registry.window`)
        are read.
    degree : int, optional
        ``polynomial`` only (3).
    **options
        ``timing``, ``base`` (or its alias ``mean_rate``), ``normalize``, as
        for the Interpolator: ``hermite`` takes the two-sided base by default
        (:data:`~._registry.BASE`), as the batch path does.

    Returns
    -------
    segment
        ``seg(t) -> (q, w)`` tuples of floats, ``seg.ambiguous`` the pi/T
        rule of the interval. Its sign follows the first sample of the window.
    """
    make, degree, before, after = _plan(method, degree, w is not None)
    lo = i - before if i > before else 0
    hi = i + 1 + after
    if hi > len(t) - 1:
        hi = len(t) - 1
    # the sign chain and rotations of the window's intervals
    qa = tuple(q[lo])
    qs = [qa]
    phis = []
    amb = False
    keep = hi - lo > 1
    for k in range(lo, hi):
        wa = wb = None
        if w is not None:
            wa, wb = tuple(w[k]), tuple(w[k + 1])
        qb = tuple(q[k + 1])
        T = t[k + 1] - t[k]
        got = None
        if keep:
            key = (qa, qb, T, wa, wb)
            got = _BRANCHES.get(key)
        if got is None:
            if w is not None:
                check_turn(wa, wb, t[k], t[k + 1], k)
            got = branch(qa, qb, T, wa, wb, FloatOps)
            if keep:
                if len(_BRANCHES) >= _KEEP:
                    _BRANCHES.popitem(last=False)
                _BRANCHES[key] = got
        phi, flip, ambiguous = got
        qa = (-qb[0], -qb[1], -qb[2], -qb[3]) if flip else qb
        qs.append(qa)
        phis.append(phi)
        if k == i:
            amb = ambiguous
    options["degree"] = degree
    seg = make(method, t, qs, phis, w, i, i - lo, options)
    seg.ambiguous = bool(amb)
    return seg


@functools.lru_cache(maxsize=64)
def _plan(method, degree, rates):
    """The segment builder, the degree and the window of ``method`` (``rates``: ``w`` given)."""
    make = builder(method, "segment")
    if make is None:
        raise ValueError(
            f"method {method!r} has no float interval builder; use Interpolator(...).segment(i)."
        )
    d = METHODS[method].stream_degree if degree is None else degree
    return (make, d, *window(method, d, rates))


def kernel_spec(seg):
    """``seg.kernel_spec()``: ``(key, column, make_formula)`` of its form's kernel, or None
    (a segment without one, or a callable timing)."""
    spec = getattr(seg, "kernel_spec", None)
    return None if spec is None else spec()


def compiled(seg):
    """``seg`` evaluated by its form's compiled kernel: ``ev(t) -> (q, w)`` tuples, with
    ``ev.ambiguous`` and ``ev.coefficients`` of ``seg``; ``seg`` itself where there is no
    kernel (no compiler and none prebuilt, ``ATTITUDE_FMU_NO_CC``, a callable timing).

    The kernel runs the formula the segment runs on floats, operation for operation
    (:mod:`attitude_fmu._kernels`): the same values, in about a fifth of the time.
    """
    spec = kernel_spec(seg)
    if spec is None:
        return seg
    key, column, make_formula = spec
    fn = _kernels.one(key, make_formula, len(column))
    if fn is None:
        return seg
    ev = _kernels.evaluator(fn, column)
    ev.ambiguous = seg.ambiguous
    ev.coefficients = lambda: column  # (kernel_spec's column is seg.coefficients())
    return ev
