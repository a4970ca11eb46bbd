"""Fits of ``p``: SPICE-like windows, residuals, Hermite / Lagrange / least squares."""

from __future__ import annotations

import numpy as np

from .. import _scalar as S
from .._ops import ArrayOps
from . import _two_sided as TS
from ._form import _Form, stack
from ._registry import MEAN_RATE_AUTO_ANGLE

_ONE = (0.0, 0.0, 0.0, 1.0)


def _windows(N, m):
    """Window of each interval, centred and truncated at the ends like SPICE CK type 5.

    Interval i takes up to ``m // 2`` samples at or before ``t_i`` and up to
    ``m - m // 2`` after it; near the ends the window is cut (not shifted),
    so the interval stays central and the degree drops there.

    Returns
    -------
    list of (intervals (K_g,), windows (K_g, m_g)) grouped by window size.
    """
    i = np.arange(N - 1)
    lo = np.maximum(0, i + 1 - m // 2)
    hi = np.minimum(N - 1, i + m - m // 2)
    size = hi - lo + 1
    groups = []
    for mg in np.unique(size):
        sel = np.nonzero(size == mg)[0]
        groups.append((sel, lo[sel, None] + np.arange(mg)[None, :]))
    return groups


def residual(A, phi, q, w, u, T, ops):
    """Value ``r`` and u-derivative ``dr`` at node ``u`` of what the polynomial ``p`` fits.

    ``r = exp(-u phi/2) (x) A* (x) q`` and
    ``dr/du = 1/2 (r (x) [T w, 0] - [phi, 0] (x) r)``; with ``A`` None (the
    design's verbatim form, ``phi = 0``) simply ``r = q``, ``dr/du = T q'``.
    Components broadcast (batch: (K, 1) interval values against (K, m)
    window values). ``dr`` is None without ``w``.
    """
    if A is None:
        r = q
    else:
        E = ops.qexp((-0.5 * u * phi[0], -0.5 * u * phi[1], -0.5 * u * phi[2]))
        r = S.qmul(E, S.qmul(S.qconj(A), q))
    if w is None:
        return r, None
    tw = S.qmul(r, (T * w[0], T * w[1], T * w[2], 0.0))
    if A is None:
        return r, tuple(0.5 * x for x in tw)
    pr = S.qmul((phi[0], phi[1], phi[2], 0.0), r)
    return r, tuple(0.5 * (x - y) for x, y in zip(tw, pr))


def hermite_fit(r0, r1, d0, d1):
    """The cubic (ascending rows) from values and u-derivatives at u = 0 and 1 (the design's)."""
    a0, a1, a2, a3 = r0
    b0, b1, b2, b3 = d0
    c0, c1, c2, c3 = d1
    e0, e1, e2, e3 = r1[0] - a0, r1[1] - a1, r1[2] - a2, r1[3] - a3
    s0, s1, s2, s3 = b0 + c0, b1 + c1, b2 + c2, b3 + c3
    return [
        r0,
        d0,
        (3.0 * e0 - b0 - s0, 3.0 * e1 - b1 - s1, 3.0 * e2 - b2 - s2, 3.0 * e3 - b3 - s3),
        (s0 - 2.0 * e0, s1 - 2.0 * e1, s2 - 2.0 * e2, s3 - 2.0 * e3),
    ]


def mean_form(qa, phi, base, ops):
    """``(A, phi)`` of the interval(s): the mean rotation removed or not (``base``).

    ``"mean_rate"``: ``A = q_a`` and the interval's ``phi``; ``"verbatim"``
    (and ``"two_sided"`` without rates): ``A`` None and ``phi = 0`` (the
    verbatim polynomial); ``"auto"``: removed where ``|phi|`` exceeds
    :data:`MEAN_RATE_AUTO_ANGLE`.
    """
    if base == "auto":
        mean = ops.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]) > MEAN_RATE_AUTO_ANGLE
    else:
        mean = base == "mean_rate"
    if not ops.any(mean):
        return None, (0.0, 0.0, 0.0)
    return (
        tuple(ops.select(mean, a, b) for a, b in zip(qa, _ONE)),
        tuple(ops.select(mean, x, 0.0) for x in phi),
    )


def hermite_interval(qa, qb, phi, T, wa, wb, base, ops):
    """``(A, phi, p)`` of the hermite cubic on an interval (or on each, in batch)."""
    A, phi = mean_form(qa, phi, base, ops)
    r0, d0 = residual(A, phi, qa, wa, 0.0, T, ops)
    r1, d1 = residual(A, phi, qb, wb, 1.0, T, ops)
    return A, phi, hermite_fit(r0, r1, d0, d1)


def two_sided_interval(qa, qb, phi, T, wa, wb, ops):
    """``(A, x, y, p, flip)`` of the hermite cubic around the two-sided base (one interval or each).

    The base of :func:`._two_sided.choose` (the two-sided one, or its
    fallbacks: the mean rotation ``y = 0``, the verbatim form ``A = 1``,
    ``x = y = 0``), the design's cubic fitted to what it leaves
    (:func:`._two_sided.residual_nodes`). ``flip``: the base reaches ``-q_b``,
    the sign ``p`` is fitted to at ``u = 1`` (the chain changes sign there).
    The batch path builds the same intervals with :func:`._two_sided.bases`
    and :func:`build_polynomial`.
    """
    d = S.qmul(S.qconj(qa), qb)
    W0 = (T * wa[0], T * wa[1], T * wa[2])
    W1 = (T * wb[0], T * wb[1], T * wb[2])
    x, y, two, flip, verb, f1, v1, r1 = TS._choose(d, W0, W1, phi, ops)
    select = ops.select
    sg = select(flip, -1.0, 1.0)
    if ops.all(two):
        # A = q_a: at u = 1 the residual f1* q_a* (sg q_b) is the solver's f1* d, times sg
        A = qa
        r1 = (sg * r1[0], sg * r1[1], sg * r1[2], sg * r1[3])
        d1 = TS.residual_rate(r1, v1, W1)
    else:
        qb = (sg * qb[0], sg * qb[1], sg * qb[2], sg * qb[3])
        A = (
            select(verb, 0.0, qa[0]),
            select(verb, 0.0, qa[1]),
            select(verb, 0.0, qa[2]),
            select(verb, 1.0, qa[3]),
        )
        r1, d1 = TS.residual_at(f1, v1, A, qb, W1)
    # at u = 0 the base is 1 (None) and its rate x + y; at u = 1 the solver's
    r0, d0 = TS.residual_at(None, (x[0] + y[0], x[1] + y[1], x[2] + y[2]), A, qa, W0)
    return A, x, y, hermite_fit(r0, r1, d0, d1), flip


def linear_interval(qa, qb):
    """``(A, phi, p)`` of the element-wise linear form ``q_a + u (q_b - q_a)``."""
    return None, (0.0, 0.0, 0.0), [qa, tuple(b - a for a, b in zip(qa, qb))]


def _fit_general(u, r, dr, degree):
    """Least-squares (exact when square) polynomial of ``degree`` through values (and derivatives)."""
    rows, drows = TS.vandermonde(u, degree + 1)  # (K, m, n)
    rhs = r
    if dr is not None:
        rows = np.concatenate([rows, drows], axis=1)
        rhs = np.concatenate([r, dr], axis=1)
    if rows.shape[1] == degree + 1:
        return np.linalg.solve(rows, rhs)
    return np.linalg.pinv(rows) @ rhs


def _hermite2(r, dr):
    """The design's cubic (K, 4, 4) from values ``r`` and u-derivatives ``dr`` (K, 2, 4) at u = 0, 1."""
    rows = hermite_fit(*(tuple(x.T) for x in (r[:, 0], r[:, 1], dr[:, 0], dr[:, 1])))
    return stack(rows, len(r)).transpose(2, 0, 1)


def build_polynomial(t, Qc, w, phi, method, degree, window, base, normalize):
    """The :class:`_Form` of ``hermite`` / ``polynomial`` on sign-chained samples ``Qc``.

    With ``base="two_sided"`` and rates, a :class:`~._two_sided.TwoSidedForm`
    whose ``chain`` attribute is the sample chain its bases imply.
    """
    N = len(t)
    T = np.diff(t)
    rates = w is not None
    if method == "hermite":
        degree = 3
    if degree is None:
        degree = 7
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 1 or degree % 2 == 0:
        raise ValueError(
            f"`degree` must be an odd positive integer (3, 7, 11, ... with rates; "
            f"1, 3, 5, ... without); got {degree!r}."
        )
    if rates and degree < 3:
        raise ValueError(
            f"`degree` must be at least 3 with rates (a Hermite fit over 2 samples); got {degree}."
        )
    need = (degree + 1) // 2 if rates else degree + 1
    m = need if window is None else window
    if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < need:
        raise ValueError(
            f"`window` must be an integer >= {need} (degree {degree} "
            f"{'with' if rates else 'without'} rates); got {window!r}."
        )
    if base == "two_sided" and rates:
        Qc, A, x, y, two = TS.bases(T, Qc, w, phi)
        p = np.zeros((N - 1, degree + 1, 4))
        for iv, win in _windows(N, int(m)):
            mg = win.shape[1]
            dg = min(degree, 2 * mg - 1)
            u, r, dr = TS.residuals(t, Qc, w, A, x, y, iv, win)
            p[iv, : dg + 1] = _hermite2(r, dr) if mg == 2 and dg == 3 else _fit_general(u, r, dr, dg)
            if dg + 1 < 2 * mg:
                # least squares: the base whose fit leaves the smaller misfit over the window
                # (noise in the end rates makes a two-sided base that the window refutes)
                um, rm, drm = TS.residuals(t, Qc, w, Qc[:-1], phi, np.zeros_like(phi), iv, win)
                pm = _fit_general(um, rm, drm, dg)
                sel = two[iv] & (TS.misfit(um, rm, drm, pm) < TS.misfit(u, r, dr, p[iv, : dg + 1]))
                k = iv[sel]
                A[k], x[k], y[k], two[k] = Qc[k], phi[k], 0.0, False
                p[k, : dg + 1] = pm[sel]
        form = TS.TwoSidedForm(t[:-1], T, A, x, y, p, normalize)
        form.chain, form.two = Qc, two
        return form
    A, phi_m = mean_form(tuple(Qc[:-1].T), tuple(phi.T), base, ArrayOps)
    p = np.zeros((N - 1, degree + 1, 4))
    for iv, win in _windows(N, int(m)):
        mg = win.shape[1]
        dg = min(degree, 2 * mg - 1 if rates else mg - 1)
        Ai = None if A is None else tuple(np.asarray(a)[iv, None] for a in np.broadcast_arrays(*A))
        ph = tuple(np.broadcast_to(x, (N - 1,))[iv, None] for x in phi_m)
        Ti = T[iv, None]
        u = (t[win] - t[iv, None]) / Ti
        qw = tuple(Qc[win].transpose(2, 0, 1))
        ww = None if w is None else tuple(w[win].transpose(2, 0, 1))
        r, dr = residual(Ai, ph, qw, ww, u, Ti, ArrayOps)
        r = np.stack(np.broadcast_arrays(*r), axis=-1)  # (K, m, 4)
        if dr is not None:
            dr = np.stack(np.broadcast_arrays(*dr), axis=-1)
        if rates and mg == 2 and dg == 3:
            p[iv, :4] = _hermite2(r, dr)
        else:
            p[iv, : dg + 1] = _fit_general(u, r, dr, dg)
    return _Form(t[:-1], T, A, phi_m, [tuple(p[:, k].T) for k in range(degree + 1)], normalize)
