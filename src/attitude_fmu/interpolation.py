"""Attitude interpolation: every method of the design, behind one registry.

Conventions (those of :mod:`attitude_fmu.quaternion`): quaternions
``[x, y, z, w]`` scalar LAST, Hamilton product, reference-to-body attitude
(``v_ref = R(q) v_body``), body rates ``w`` in BODY axes (rad/s),
``q' = 1/2 q (x) [w, 0]``. Times in seconds, strictly increasing.

Every method returns a unit, sign-continuous attitude and the body rate that
is the exact derivative of that attitude, ``w = 2 vec(q* (x) q')``.

One representation serves most methods. On interval ``i`` (``t_i <= t <=
t_{i+1}``, ``T = t_{i+1} - t_i``, normalized time ``u = (t - t_i) / T``)

.. math::

    q(u) = A \\otimes \\exp(f(u)\\,\\varphi/2) \\otimes \\frac{p(u)}{|p(u)|},
    \\qquad
    w(u) = \\frac{f'(u)\\,\\mathrm{vec}(p^* [\\varphi, 0]\\, p)
                  + 2\\,\\mathrm{vec}(p^* p')}{|p|^2\\,T}

with ``A`` the start attitude, ``phi`` a rotation vector (rad, body axes of
``A``), ``f`` the time function and ``p`` a polynomial per component:

* ``linear``, ``hermite``, ``polynomial`` with ``mean_rate=False``: ``A = 1``,
  ``phi = 0``, ``p`` the design's polynomial in the components;
* the same with ``mean_rate=True``: ``A = q_i``, ``phi`` the rotation that
  joins ``q_i`` to ``q_{i+1}`` on the branch the rates predict, ``f(u) = u``,
  and ``p`` fitted to what is left (``p = 1`` for a constant-rate spin);
* ``slerp``: ``A = q_i``, ``p = 1``, ``f`` the timing.

``A (x) p`` and ``A (x) [e, 0] (x) p`` (``e = phi/|phi|``) and both
numerators of ``w`` are polynomials in ``u``, precomputed per interval, so an
evaluation costs Horner sums and one ``sin``/``cos``. ``squad`` and
``propagate`` (the rigid-body dynamics of :mod:`attitude_fmu.dynamics`) have
their own evaluators. :meth:`Interpolator.segment` gives the same
mathematics on plain Python floats for per-step callers, and
:func:`two_sample_segment` builds a two-sample segment without numpy.

Branches: without rates every interval takes the short way; with rates the
sign and the number of turns come from them (see :func:`_branches`), and
:attr:`Interpolator.ambiguous` flags the design's pi/T rule.
See docs/interpolation.md for the methods and docs/accuracy.md for errors.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import _scalar as S
from . import quaternion as Q
from ._checks import as_array, as_query, as_times, as_vectors
from .dynamics import DEFAULT_STEP, MAX_STEPS, DivergenceError, fixed_steps, scalar_inertia

__all__ = ["METHODS", "TIMINGS", "MEAN_RATE", "MEAN_RATE_AUTO_ANGLE", "AMBIGUOUS_ANGLE", "MAX_ANGLE_PER_STEP",
           "Interpolator", "interpolate", "two_sample_segment", "float_segment"]

#: Default of ``mean_rate`` for the rate-using methods (hermite, polynomial):
#: ``"auto"`` removes the mean rotation only on intervals that turn by more
#: than :data:`MEAN_RATE_AUTO_ANGLE`, and keeps the design's verbatim
#: polynomial (SPICE's) elsewhere, where it was measured more accurate on
#: coning motion. See docs/interpolation.md for the measurements.
MEAN_RATE = "auto"

#: ``mean_rate="auto"`` switches to the mean-rotation form above this
#: rotation per interval (rad): a polynomial in the components can no longer
#: follow more than a full turn between two samples.
MEAN_RATE_AUTO_ANGLE = 2.0 * math.pi

#: From positions alone an interval is flagged ambiguous when its short-way
#: angle exceeds this (rad): a modest rate error then makes the other way
#: round as likely (the design's pi/T rule).
AMBIGUOUS_ANGLE = 0.9 * math.pi

#: Below this norm of vec(q_i* q_{i+1}) the rotation axis of the relative
#: attitude is rounding noise; the axis then comes from the rates.
_AXIS_MIN = 1e-4

#: Largest accepted rotation per sample interval from the rates, |w| T (rad).
#: Beyond it the angle has lost its fractional turns to rounding (and such a
#: rate is a units bug, not a motion); a ValueError names `w`.
MAX_ANGLE_PER_STEP = 1e8

#: Shortest accepted sample interval (s): below it a rotation over the
#: interval overflows ``phi / T`` (the subnormal range).
MIN_INTERVAL = 1e-300

#: Queries are evaluated in blocks of this many (fits the caches).
_BLOCK = 8192

TIMINGS = ("linear", "smoothstep", "smootherstep", "rates")
_TIMING_POLY = {
    "smoothstep": (0.0, 0.0, 3.0, -2.0),
    "smootherstep": (0.0, 0.0, 0.0, 10.0, -15.0, 6.0),
}
_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------
# Small numpy helpers on quaternion arrays (..., 4)

def _conv(a, b):
    """Coefficients of the quaternion product of two polynomials.

    ``a`` (K, na, 4), ``b`` (K, nb, 4), ascending powers -> (K, na+nb-1, 4).
    """
    K, na, _ = a.shape
    nb = b.shape[1]
    out = np.zeros((K, na + nb - 1, 4))
    for i in range(na):
        out[:, i:i + nb] += Q.multiply(a[:, i:i + 1], b)
    return out


def _pure(v):
    """Pure quaternion ``[v, 0]`` of vectors (..., 3)."""
    return np.concatenate([v, np.zeros(v.shape[:-1] + (1,))], axis=-1)


def _horner(C, u):
    """Evaluate polynomials with coefficients ``C`` (n, ..., B) ascending at ``u`` (B,)."""
    acc = C[-1].copy()
    for k in range(C.shape[0] - 2, -1, -1):
        acc *= u
        acc += C[k]
    return acc


def _horner_s(C, u):
    """Scalar twin of :func:`_horner`: ``C`` is a tuple (descending powers) of tuples."""
    it = iter(C)
    acc = list(next(it))
    n = len(acc)
    for c in it:
        for j in range(n):
            acc[j] = acc[j] * u + c[j]
    return acc


def _poly_s(c, u):
    """Scalar polynomial (coefficients descending) and its derivative at ``u``."""
    v = 0.0
    d = 0.0
    for a in c:
        d = d * u + v
        v = v * u + a
    return v, d


def _poly_d(c, u):
    """numpy twin of :func:`_poly_s`: ``c`` (n, B) descending powers."""
    v = np.zeros_like(u)
    d = np.zeros_like(u)
    for a in c:
        d *= u
        d += v
        v *= u
        v += a
    return v, d


# --------------------------------------------------------------------------
# Branches: the sign chain and the rotation of each interval

def _nearest_branch(d, pred, sign=None):
    """Rotation vector ``phi`` with ``exp(phi/2) = +-d`` nearest to ``pred`` (rad).

    ``d`` (K, 4) unit relative attitudes, ``pred`` (K, 3) predicted rotation
    vectors. The candidates are ``(2 theta + 2 pi k) e`` for the axis ``e`` and
    half-angle ``theta`` of ``d``, with ``exp(phi/2) = (-1)^k d``. ``sign``
    (K,) of +-1, when given, fixes ``(-1)^k`` (candidates 4 pi apart).
    Returns ``phi`` and ``flip`` (True where ``exp(phi/2) = -d``).
    Where ``d`` is within 1e-4 of +-1 its axis is rounding noise: the axis is
    then taken from ``pred``, the turns from ``|pred|``, and the small rest of
    ``d`` added (``exp(phi/2)`` is then ``+-d`` to within ~1e-4 |k|).
    """
    v = d[:, :3]
    s = np.sqrt(np.einsum("ij,ij->i", v, v))
    c = d[:, 3]
    pn = np.sqrt(np.einsum("ij,ij->i", pred, pred))
    ep = np.where(pn[:, None] > 0.0, pred / np.where(pn > 0.0, pn, 1.0)[:, None],
                  np.array([1.0, 0.0, 0.0]))
    good = s > _AXIS_MIN
    e = np.where(good[:, None], v / np.where(good, s, 1.0)[:, None], ep)
    theta = np.arctan2(s, c)                       # [0, pi]
    x = (np.einsum("ij,ij->i", pred, e) - 2.0 * theta) / (2.0 * math.pi)
    k = _round_parity(x, None if sign is None else sign < 0.0)
    phi = ((2.0 * theta + 2.0 * math.pi * k)[:, None]) * e
    flip = (k % 2) != 0
    if not np.all(good):
        bad = ~good
        sig = np.where(c[bad] < 0.0, -1.0, 1.0)
        psi = 2.0 * Q.log(d[bad] * sig[:, None])
        # exp(phi/2) = (-1)^m sig d: m odd where the wanted sign differs from sig
        odd = None if sign is None else (sign[bad] * sig) < 0.0
        m = _round_parity(pn[bad] / (2.0 * math.pi), odd)
        phi[bad] = (2.0 * math.pi * m)[:, None] * ep[bad] + psi
        flip[bad] = (sig * np.where(m % 2 != 0, -1.0, 1.0)) < 0.0
    return phi, flip


def _round_parity(x, odd):
    """Nearest integer to ``x``, or nearest odd (``odd`` True) / even (False) integer."""
    if odd is None:
        return np.round(x)
    o = odd.astype(float)
    return 2.0 * np.round((x - o) / 2.0) + o


def _branches(q, w, t):
    """Sign-continuous samples and the rotation vector of each interval.

    Without rates each interval takes the short way (``|phi| <= pi``). With
    rates, the rotation is the one joining the samples that lies nearest to
    the rate prediction ``T (w_i + w_{i+1}) / 2``: any angle, turns included.

    Returns
    -------
    Qc : ndarray, shape (N, 4)
        Samples with signs chained so that ``Qc[i] (x) exp(phi_i / 2) = Qc[i+1]``.
    phi : ndarray, shape (N-1, 3)
        Rotation vectors (rad) in the body axes of ``Qc[i]``.
    ambiguous : ndarray of bool, shape (N-1,)
        The pi/T rule.
    """
    T = np.diff(t)
    d = Q.multiply(Q.conjugate(q[:-1]), q[1:])
    v = d[:, :3]
    s = np.sqrt(np.einsum("ij,ij->i", v, v))
    c = d[:, 3]
    ambiguous = 2.0 * np.arctan2(s, np.abs(c)) > AMBIGUOUS_ANGLE
    if w is None:
        flip = c < 0.0
        phi = 2.0 * Q.log(np.where(flip[:, None], -d, d))
    else:
        wn = np.sqrt(np.einsum("ij,ij->i", w, w))
        ambiguous |= np.maximum(wn[:-1], wn[1:]) * T > math.pi
        # the sign of q_{i+1}: where the attitudes coasted half a step from
        # both ends meet; the turns: from the mean of the end rates
        m1 = Q.multiply(q[:-1], Q.exp(0.25 * T[:, None] * w[:-1]))
        m2 = Q.multiply(q[1:], Q.exp(-0.25 * T[:, None] * w[1:]))
        sign = np.where(np.einsum("ij,ij->i", m1, m2) < 0.0, -1.0, 1.0)
        phi, flip = _nearest_branch(d, 0.5 * T[:, None] * (w[:-1] + w[1:]), sign)
    signs = np.concatenate([[1.0], np.cumprod(np.where(flip, -1.0, 1.0))])
    return q * signs[:, None], phi, ambiguous


# --------------------------------------------------------------------------
# The polynomial form and its two evaluators

class _Form:
    """Per-interval coefficients of ``q = A exp(f phi/2) p/|p|`` (see module docstring).

    Arrays over K intervals: ``t0``, ``T`` (K,); ``PA = A (x) p`` and
    ``PB = A (x) [e, 0] (x) p`` (n, 4, K), ascending powers of ``u`` (``PB``
    None when every ``phi`` is 0); ``theta = |phi|/2`` (K,); ``V1`` (2n-1, 3,
    K) the coefficients of ``vec(p* [phi, 0] p)`` (None with ``PB``). The
    other part of the rate, ``2 vec(p* p') = 2 vec(PA* PA')``, comes from the
    value and derivative of ``PA`` at the query. ``timing``: None for
    ``f(u) = u``, ``("poly", F)`` with descending coefficients F (nf, K), or
    ``("call", f, df)``.
    """

    def __init__(self, t0, T, A, phi, p, normalize=True, timing=None):
        self.t0 = t0
        self.T = T
        self.normalize = normalize
        self.timing = timing
        th = 0.5 * np.sqrt(np.einsum("ij,ij->i", phi, phi))
        PA = p if A is None else Q.multiply(A[:, None, :], p)
        self.PA = np.ascontiguousarray(PA.transpose(1, 2, 0))
        if np.any(th > 0.0):
            e = phi / np.where(th > 0.0, 2.0 * th, 1.0)[:, None]
            B = Q.multiply(A, _pure(e))
            self.PB = np.ascontiguousarray(Q.multiply(B[:, None, :], p).transpose(1, 2, 0))
            self.theta = th
            V1 = _conv(Q.conjugate(p), Q.multiply(_pure(phi)[:, None, :], p))[..., :3]
            self.V1 = np.ascontiguousarray(V1.transpose(1, 2, 0))
        else:
            self.PB = self.theta = self.V1 = None

    # ---- batch
    def evaluate(self, idx, tq, q_out, w_out):
        """Fill ``q_out`` (4, B) and ``w_out`` (3, B) for intervals ``idx`` at times ``tq``."""
        T = np.take(self.T, idx)
        u = tq - np.take(self.t0, idx)
        u /= T
        C = np.take(self.PA, idx, axis=2)
        pa = C[-1].copy()
        da = np.zeros_like(pa)
        for k in range(C.shape[0] - 2, -1, -1):
            da *= u
            da += pa
            pa *= u
            pa += C[k]
        ax, ay, az, aw = pa
        dx, dy, dz, dw = da
        n2 = ax * ax + ay * ay + az * az + aw * aw
        # 2 vec(pa* pa') = 2 (aw da_v - dw a_v - a_v x da_v)
        w_out[0] = aw * dx - dw * ax - (ay * dz - az * dy)
        w_out[1] = aw * dy - dw * ay - (az * dx - ax * dz)
        w_out[2] = aw * dz - dw * az - (ax * dy - ay * dx)
        w_out *= 2.0
        if self.PB is not None:
            if self.timing is None:
                g = u
                w_out += _horner(np.take(self.V1, idx, axis=2), u)
            else:
                if self.timing[0] == "poly":
                    g, gd = _poly_d(np.take(self.timing[1], idx, axis=1), u)
                else:
                    g = np.asarray(self.timing[1](u), dtype=float) * np.ones_like(u)
                    gd = np.asarray(self.timing[2](u), dtype=float) * np.ones_like(u)
                w_out += gd * _horner(np.take(self.V1, idx, axis=2), u)
            ang = np.take(self.theta, idx) * g
            pb = _horner(np.take(self.PB, idx, axis=2), u)
            np.multiply(np.cos(ang), pa, out=q_out)
            pb *= np.sin(ang)
            q_out += pb
        else:
            q_out[...] = pa
        if self.normalize:
            q_out /= np.sqrt(n2)
        n2 *= T
        w_out /= n2

    # ---- scalar
    def segment(self, i):
        def desc(C):
            return tuple(tuple(r) for r in C[::-1, :, i].tolist())
        tim = self.timing
        if tim is not None and tim[0] == "poly":
            tim = ("poly", tuple(tim[1][:, i].tolist()))
        return _PolySegment(
            float(self.t0[i]), float(self.T[i]), desc(self.PA),
            None if self.PB is None else desc(self.PB),
            0.0 if self.theta is None else float(self.theta[i]),
            None if self.V1 is None else desc(self.V1),
            tim, self.normalize)


class _PolySegment:
    """Plain-float evaluator of one interval of a :class:`_Form` (no numpy inside the call).

    ``seg(t) -> (q, w)``: tuples of 4 and 3 floats. Valid for any ``t``; it is
    meant for ``t`` in the interval it was made for.
    """

    __slots__ = ("t0", "T", "pa", "pb", "theta", "v1", "timing", "normalize", "ambiguous")

    def __init__(self, t0, T, pa, pb, theta, v1, timing, normalize):
        self.t0, self.T, self.pa, self.pb, self.theta = t0, T, pa, pb, theta
        self.v1, self.timing, self.normalize = v1, timing, normalize
        self.ambiguous = False

    def __call__(self, t):
        T = self.T
        u = (float(t) - self.t0) / T
        it = iter(self.pa)
        ax, ay, az, aw = next(it)
        dx = dy = dz = dw = 0.0
        for cx, cy, cz, cw in it:
            dx = dx * u + ax
            dy = dy * u + ay
            dz = dz * u + az
            dw = dw * u + aw
            ax = ax * u + cx
            ay = ay * u + cy
            az = az * u + cz
            aw = aw * u + cw
        n2 = ax * ax + ay * ay + az * az + aw * aw
        vx = (aw * dx - dw * ax - (ay * dz - az * dy)) * 2.0
        vy = (aw * dy - dw * ay - (az * dx - ax * dz)) * 2.0
        vz = (aw * dz - dw * az - (ax * dy - ay * dx)) * 2.0
        if self.pb is not None:
            tim = self.timing
            ux, uy, uz = _horner_s(self.v1, u)
            if tim is None:
                g = u
                vx, vy, vz = vx + ux, vy + uy, vz + uz
            else:
                if tim[0] == "poly":
                    g, gd = _poly_s(tim[1], u)
                else:
                    g = float(tim[1](u))
                    gd = float(tim[2](u))
                vx, vy, vz = vx + gd * ux, vy + gd * uy, vz + gd * uz
            ang = self.theta * g
            c = math.cos(ang)
            s = math.sin(ang)
            bx, by, bz, bw = _horner_s(self.pb, u)
            ax = c * ax + bx * s
            ay = c * ay + by * s
            az = c * az + bz * s
            aw = c * aw + bw * s
        if self.normalize:
            r = math.sqrt(n2)
            ax, ay, az, aw = ax / r, ay / r, az / r, aw / r
        den = n2 * T
        return (ax, ay, az, aw), (vx / den, vy / den, vz / den)


# --------------------------------------------------------------------------
# Fits of p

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


def _residuals(t, Qc, w, A, phi, iv, win):
    """Nodes u (K, m), values r (K, m, 4) and u-derivatives dr (K, m, 4) to fit on intervals ``iv``.

    ``r_j = exp(-u_j phi/2) (x) A* (x) q_j`` and
    ``dr/du = 1/2 (r (x) [T w_j, 0] - [phi, 0] (x) r)``; with ``A = 1`` and
    ``phi = 0`` (the design's verbatim form) simply ``r_j = q_j``,
    ``dr/du = T q_j'`` (pass ``A = None`` for that everywhere).
    """
    T = t[iv + 1] - t[iv]
    u = (t[win] - t[iv, None]) / T[:, None]
    if A is None:
        r = Qc[win]
        dr = None if w is None else 0.5 * Q.multiply(r, _pure(T[:, None, None] * w[win]))
        return u, r, dr
    ph = phi[iv]
    E = Q.exp(-0.5 * u[..., None] * ph[:, None, :])
    r = Q.multiply(E, Q.multiply(Q.conjugate(A[iv])[:, None, :], Qc[win]))
    dr = None
    if w is not None:
        dr = 0.5 * (Q.multiply(r, _pure(T[:, None, None] * w[win]))
                    - Q.multiply(_pure(ph)[:, None, :], r))
    return u, r, dr


def _fit_hermite2(r, dr):
    """Cubic from values and u-derivatives at u = 0 and 1 (the design's 3rd order), (K, 4, 4)."""
    p0, p1 = r[:, 0], r[:, 1]
    d0, d1 = dr[:, 0], dr[:, 1]
    return np.stack([p0, d0, 3.0 * (p1 - p0) - 2.0 * d0 - d1,
                     2.0 * (p0 - p1) + d0 + d1], axis=1)


def _fit_general(u, r, dr, degree):
    """Least-squares (exact when square) polynomial of ``degree`` through values (and derivatives)."""
    K, m = u.shape
    powers = np.arange(degree + 1, dtype=float)
    rows = u[..., None] ** powers                                 # (K, m, n)
    rhs = r
    if dr is not None:
        drows = np.zeros_like(rows)
        drows[..., 1:] = powers[1:] * u[..., None] ** powers[:-1]
        rows = np.concatenate([rows, drows], axis=1)
        rhs = np.concatenate([r, dr], axis=1)
    if rows.shape[1] == degree + 1:
        return np.linalg.solve(rows, rhs)
    return np.linalg.pinv(rows) @ rhs


# --------------------------------------------------------------------------
# squad

class _Squad:
    """Shoemake's squad per interval, with exact derivative.

    ``q(u) = S1 (x) exp(h L)``, ``S1 = q_i exp(u phi/2)``,
    ``S2 = a_i exp(u psi/2)``, ``L = log(S1* S2)``, ``h = 2u(1-u)``.
    The inner points ``a_i`` (leaving ``q_i``) and ``b_{i+1}`` (arriving at
    ``q_{i+1}``, with ``a_i exp(psi/2) = b_{i+1}``) give the rate
    ``Omega_i`` at each sample from both sides, so the curve is C1.
    """

    def __init__(self, t, Qc, phi):
        T = np.diff(t)
        N = len(t)
        vel = phi / T[:, None]
        Om = np.empty((N, 3))
        Om[0] = vel[0]
        Om[-1] = vel[-1]
        if N > 2:
            Ta, Tb = T[:-1, None], T[1:, None]
            Om[1:-1] = (Tb * vel[:-1] + Ta * vel[1:]) / (Ta + Tb)
        L0 = 0.25 * (T[:, None] * Om[:-1] - phi)     # log(q_i* a_i)
        L1 = 0.25 * (phi - T[:, None] * Om[1:])      # log(q_{i+1}* b_{i+1})
        a = Q.multiply(Qc[:-1], Q.exp(L0))
        b = Q.multiply(Qc[1:], Q.exp(L1))
        # psi: rotation a -> b on the branch nearest phi (b* a differs from phi by little)
        psi, _ = _nearest_branch(Q.multiply(Q.conjugate(a), b), phi, np.ones(N - 1))
        self.t0 = t[:-1]
        self.T = T
        self.A = Qc[:-1].T.copy()
        self.phi = phi.T.copy()
        self.a = a.T.copy()
        self.psi = psi.T.copy()

    def evaluate(self, idx, tq, q_out, w_out):
        T = self.T[idx]
        u = (tq - self.t0[idx]) / T
        q, w = _squad_eval(np, np.take(self.A, idx, axis=1), np.take(self.phi, idx, axis=1),
                           np.take(self.a, idx, axis=1),
                           np.take(self.psi, idx, axis=1), u, T)
        q_out[...] = q
        w_out[...] = w

    def segment(self, i):
        return _SquadSegment(float(self.t0[i]), float(self.T[i]),
                             tuple(self.A[:, i].tolist()), tuple(self.phi[:, i].tolist()),
                             tuple(self.a[:, i].tolist()), tuple(self.psi[:, i].tolist()))


def _squad_eval(xp, A, phi, a, psi, u, T):
    """squad attitude and rate over arrays of queries (``xp = np``). Its float twin
    is :class:`_SquadSegment`, kept equal to it by tests/test_interpolation.py
    and tests/test_stream.py."""
    sqrt, sin, cos, atan2 = xp.sqrt, xp.sin, xp.cos, (xp.arctan2 if xp is np else xp.atan2)

    def where(c, x, y):
        return xp.where(c, x, y) if xp is np else (x if c else y)

    def exph(v, uu):
        # exp(uu v / 2)
        x, y, z = (0.5 * uu * v[0], 0.5 * uu * v[1], 0.5 * uu * v[2])
        n = sqrt(x * x + y * y + z * z)
        small = n < 1e-4
        n2 = n * n
        sc = where(small, 1.0 - n2 / 6.0 + n2 * n2 / 120.0, sin(n) / where(small, 1.0, n))
        return (x * sc, y * sc, z * sc, cos(n))

    S1 = S.qmul(A, exph(phi, u))
    S2 = S.qmul(a, exph(psi, u))
    D = S.qmul((-S1[0], -S1[1], -S1[2], S1[3]), S2)
    hp = (0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2], 0.0 * u)
    hs = (0.5 * psi[0], 0.5 * psi[1], 0.5 * psi[2], 0.0 * u)
    m1 = S.qmul(hp, D)
    m2 = S.qmul(D, hs)
    Dd = tuple(m2[k] - m1[k] for k in range(4))
    vx, vy, vz, c = D
    s = sqrt(vx * vx + vy * vy + vz * vz)
    b = atan2(s, c)
    small = s < 1e-3
    ss = where(small, 1.0, s)
    g = where(small, 1.0 + s * s / 6.0 + 3.0 * s ** 4 / 40.0, b / ss)
    H = where(small, -2.0 / 3.0 - s * s / 5.0, (c * s - b) / (ss * ss * ss))
    vv = vx * Dd[0] + vy * Dd[1] + vz * Dd[2]
    k1 = vv * H - Dd[3]
    L = (g * vx, g * vy, g * vz)
    Ld = (g * Dd[0] + vx * k1, g * Dd[1] + vy * k1, g * Dd[2] + vz * k1)
    h = 2.0 * u * (1.0 - u)
    hd = 2.0 - 4.0 * u
    x = (h * L[0], h * L[1], h * L[2])
    xd = tuple(hd * L[k] + h * Ld[k] for k in range(3))
    an = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
    a2 = an * an
    sinc = where(an < 1e-4, 1.0 - a2 / 6.0 + a2 * a2 / 120.0, sin(an) / where(an < 1e-4, 1.0, an))
    sa = where(an < 1e-3, 1.0, an)
    K = where(an < 1e-3, -1.0 / 3.0 + a2 / 30.0, (cos(an) - sinc) / (sa * sa))
    xx = x[0] * xd[0] + x[1] * xd[1] + x[2] * xd[2]
    E = (x[0] * sinc, x[1] * sinc, x[2] * sinc, cos(an))
    Ed = tuple(xd[k] * sinc + x[k] * xx * K for k in range(3)) + (-sinc * xx,)
    q = S.qmul(S1, E)
    Ec = (-E[0], -E[1], -E[2], E[3])
    r1 = S.qmul(Ec, S.qmul((phi[0], phi[1], phi[2], 0.0 * u), E))
    r2 = S.qmul(Ec, Ed)
    w = tuple((r1[k] + 2.0 * r2[k]) / T for k in range(3))
    if xp is np:
        return np.stack(q), np.stack(w)
    return q, w


class _SquadSegment:
    """Plain-float squad on one interval: ``seg(t) -> (q, w)`` tuples."""

    __slots__ = ("t0", "T", "A", "phi", "a", "psi", "hp", "hs", "ambiguous")

    def __init__(self, t0, T, A, phi, a, psi):
        self.t0, self.T, self.A, self.phi, self.a, self.psi = t0, T, A, phi, a, psi
        self.hp = (0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2], 0.0)
        self.hs = (0.5 * psi[0], 0.5 * psi[1], 0.5 * psi[2], 0.0)
        self.ambiguous = False

    def __call__(self, t):
        # :func:`_squad_eval` on floats, with its quaternion products and exponentials written
        # out (the same floating-point operations in the same order, less the terms
        # multiplied by the zero scalar parts of hp, hs and [phi, 0]: ~2x faster)
        T = self.T
        u = (float(t) - self.t0) / T
        h2 = 0.5 * u
        sqrt, sin, cos = math.sqrt, math.sin, math.cos
        # S1 = A (x) exp(u phi / 2)
        p0, p1, p2 = self.phi
        x, y, z = h2 * p0, h2 * p1, h2 * p2
        n = sqrt(x * x + y * y + z * z)
        if n < 1e-4:
            n2 = n * n
            sc = 1.0 - n2 / 6.0 + n2 * n2 / 120.0
        else:
            sc = sin(n) / n
        ex, ey, ez, ew = x * sc, y * sc, z * sc, cos(n)
        px, py, pz, pw = self.A
        ax = pw * ex + px * ew + py * ez - pz * ey
        ay = pw * ey - px * ez + py * ew + pz * ex
        az = pw * ez + px * ey - py * ex + pz * ew
        aw = pw * ew - px * ex - py * ey - pz * ez
        # S2 = a (x) exp(u psi / 2)
        s0, s1, s2 = self.psi
        x, y, z = h2 * s0, h2 * s1, h2 * s2
        n = sqrt(x * x + y * y + z * z)
        if n < 1e-4:
            n2 = n * n
            sc = 1.0 - n2 / 6.0 + n2 * n2 / 120.0
        else:
            sc = sin(n) / n
        ex, ey, ez, ew = x * sc, y * sc, z * sc, cos(n)
        px, py, pz, pw = self.a
        bx = pw * ex + px * ew + py * ez - pz * ey
        by = pw * ey - px * ez + py * ew + pz * ex
        bz = pw * ez + px * ey - py * ex + pz * ew
        bw = pw * ew - px * ex - py * ey - pz * ez
        # D = S1* (x) S2
        px, py, pz, pw = -ax, -ay, -az, aw
        vx = pw * bx + px * bw + py * bz - pz * by
        vy = pw * by - px * bz + py * bw + pz * bx
        vz = pw * bz + px * by - py * bx + pz * bw
        c = pw * bw - px * bx - py * by - pz * bz
        # Dd = D (x) hs - hp (x) D
        hx, hy, hz, _ = self.hp
        kx, ky, kz, _ = self.hs
        m1x = hx * c + hy * vz - hz * vy
        m1y = -hx * vz + hy * c + hz * vx
        m1z = hx * vy - hy * vx + hz * c
        m1w = -hx * vx - hy * vy - hz * vz
        d0 = (vx * 0.0 + c * kx + vy * kz - vz * ky) - m1x
        d1 = (vy * 0.0 + c * ky - vx * kz + vz * kx) - m1y
        d2 = (vz * 0.0 + c * kz + vx * ky - vy * kx) - m1z
        d3 = (c * 0.0 - vx * kx - vy * ky - vz * kz) - m1w
        s = sqrt(vx * vx + vy * vy + vz * vz)
        b = math.atan2(s, c)
        if s < 1e-3:
            g = 1.0 + s * s / 6.0 + 3.0 * s ** 4 / 40.0
            H = -2.0 / 3.0 - s * s / 5.0
        else:
            g = b / s
            H = (c * s - b) / (s * s * s)
        k1 = (vx * d0 + vy * d1 + vz * d2) * H - d3
        L0, L1, L2 = g * vx, g * vy, g * vz
        h = 2.0 * u * (1.0 - u)
        hd = 2.0 - 4.0 * u
        x0, x1, x2 = h * L0, h * L1, h * L2
        y0 = hd * L0 + h * (g * d0 + vx * k1)
        y1 = hd * L1 + h * (g * d1 + vy * k1)
        y2 = hd * L2 + h * (g * d2 + vz * k1)
        an = sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        a2 = an * an
        sinc = 1.0 - a2 / 6.0 + a2 * a2 / 120.0 if an < 1e-4 else sin(an) / an
        ca = cos(an)
        K = -1.0 / 3.0 + a2 / 30.0 if an < 1e-3 else (ca - sinc) / (an * an)
        xx = x0 * y0 + x1 * y1 + x2 * y2
        Ex, Ey, Ez, Ew = x0 * sinc, x1 * sinc, x2 * sinc, ca
        xk = xx * K
        Fx, Fy, Fz, Fw = y0 * sinc + x0 * xk, y1 * sinc + x1 * xk, y2 * sinc + x2 * xk, -sinc * xx
        # q = S1 (x) E
        q = (aw * Ex + ax * Ew + ay * Ez - az * Ey,
             aw * Ey - ax * Ez + ay * Ew + az * Ex,
             aw * Ez + ax * Ey - ay * Ex + az * Ew,
             aw * Ew - ax * Ex - ay * Ey - az * Ez)
        # w = (E* (x) [phi, 0] (x) E + 2 E* (x) Ed) / T  (vector parts)
        gx = p0 * Ew + p1 * Ez - p2 * Ey
        gy = -p0 * Ez + p1 * Ew + p2 * Ex
        gz = p0 * Ey - p1 * Ex + p2 * Ew
        gw = -p0 * Ex - p1 * Ey - p2 * Ez
        cx, cy, cz = -Ex, -Ey, -Ez
        r1x = Ew * gx + cx * gw + cy * gz - cz * gy
        r1y = Ew * gy - cx * gz + cy * gw + cz * gx
        r1z = Ew * gz + cx * gy - cy * gx + cz * gw
        r2x = Ew * Fx + cx * Fw + cy * Fz - cz * Fy
        r2y = Ew * Fy - cx * Fz + cy * Fw + cz * Fx
        r2z = Ew * Fz + cx * Fy - cy * Fx + cz * Fw
        return q, ((r1x + 2.0 * r2x) / T, (r1y + 2.0 * r2y) / T, (r1z + 2.0 * r2z) / T)


# --------------------------------------------------------------------------
# Extrapolation by coasting (constant body rate)

class _CoastSegment:
    """Attitude at constant body rate from an end sample: ``q_e (x) exp(w_e (t - t_e)/2)``."""

    __slots__ = ("t0", "q0", "w0", "ambiguous")

    def __init__(self, t0, q0, w0):
        self.t0, self.q0, self.w0 = t0, q0, w0
        self.ambiguous = False

    def __call__(self, t):
        return S.coast(self.q0, self.w0, float(t) - self.t0), self.w0


def _coast(q0, w0, dt):
    """numpy twin of :class:`_CoastSegment`: q (M, 4), w (M, 3)."""
    qq = Q.multiply(q0, Q.exp(0.5 * dt[:, None] * w0))
    return qq, np.broadcast_to(w0, (len(dt), 3)).copy()


# --------------------------------------------------------------------------
# The registry

class _Method(NamedTuple):
    needs_rates: bool
    description: str


#: Every interpolation method, by name.
METHODS = {
    "linear": _Method(False, "element-wise linear in the components, normalized (C0, order 2)"),
    "slerp": _Method(False, "rotation about the eigen-axis with a time function f "
                            "(C0; smoothed with timing='rates')"),
    "hermite": _Method(True, "cubic per component from q and q' at both ends (C1, order 4)"),
    "polynomial": _Method(False, "Hermite (with w) or Lagrange (without) over a sliding window, or least squares"),
    "squad": _Method(False, "Shoemake's spherical quadrangle, from positions (C1)"),
    "propagate": _Method(True, "rigid-body dynamics integrated from each sample (needs inertia)"),
}


def _check_turns(w, t):
    """Refuse rates that turn more than :data:`MAX_ANGLE_PER_STEP` over an interval."""
    wn = np.sqrt(np.einsum("ij,ij->i", w, w))
    T = np.diff(t)
    turn = np.maximum(wn[:-1], wn[1:]) * T
    if turn.size and not np.max(turn) <= MAX_ANGLE_PER_STEP:
        i = int(np.argmax(np.where(np.isfinite(turn), turn, np.inf)))
        raise ValueError(
            f"`w` turns by |w| T = {turn[i]:.3g} rad over interval {i} (t = {t[i]!r} .. {t[i + 1]!r}); "
            f"more than {MAX_ANGLE_PER_STEP:g} rad per sample interval is not a usable rate "
            "(wrong units?).")


def _check_method(method):
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"Unknown `method` {method!r}; valid methods are: {', '.join(METHODS)}.")
    return method


def _timing_pair(timing):
    """(f, f') from a callable or a (f, f') pair; f' by central differences when absent."""
    if isinstance(timing, tuple) and len(timing) == 2 and all(callable(x) for x in timing):
        return timing
    f = timing
    h = 1e-6

    def df(u):
        return (np.asarray(f(u + h), dtype=float) - np.asarray(f(u - h), dtype=float)) / (2 * h)
    return f, df


def _checked_timing(timing):
    """(f, f') of a callable timing, after checking f(0) = 0 and f(1) = 1."""
    f, df = _timing_pair(timing)
    try:
        ends = np.asarray(f(np.array([0.0, 1.0])), dtype=float)
    except Exception as exc:  # noqa: BLE001 - report what the callable did
        raise ValueError(f"`timing` callable failed on u=[0, 1]: {exc!r}") from None
    if ends.shape != (2,) or abs(ends[0]) > 1e-12 or abs(ends[1] - 1.0) > 1e-12:
        raise ValueError(f"`timing` must satisfy f(0) = 0 and f(1) = 1 (and accept arrays); "
                         f"got f([0, 1]) = {ends.tolist()}.")
    return f, df


def _check_intervals(T, t, name="t"):
    """Refuse sample intervals so short that a rotation over them overflows the rate."""
    if T.size and not np.min(T) >= MIN_INTERVAL:
        i = int(np.argmin(T))
        raise ValueError(f"`{name}` has an interval of {float(T[i])!r} s "
                         f"(t = {float(t[i])!r} .. {float(t[i + 1])!r}); "
                         f"intervals shorter than {MIN_INTERVAL:g} s overflow the rates.")


def _check_coast(w0, dt):
    """Refuse an extrapolation that turns by more than :data:`MAX_ANGLE_PER_STEP`."""
    turn = float(np.sqrt(np.dot(w0, w0))) * float(np.max(np.abs(dt), initial=0.0))
    if not turn <= MAX_ANGLE_PER_STEP:
        raise ValueError(f"`t_query` extrapolates {float(np.max(np.abs(dt))):.6g} s past the samples, "
                         f"a turn of {turn:.3g} rad at the end rate; more than "
                         f"{MAX_ANGLE_PER_STEP:g} rad has lost its attitude to rounding.")


class Interpolator:
    """Continuous attitude and body rate from time-tagged attitude samples.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times (s), strictly increasing, N >= 2.
    q : array_like, shape (N, 4)
        Attitudes ``[x, y, z, w]`` (scalar last, reference to body). Normalized;
        a norm farther than 1e-3 from 1 raises. Signs are free: the samples are
        made sign-continuous (from the rates when given).
    w : array_like, shape (N, 3), optional
        Body rates (rad/s, body axes). Needed by ``hermite``, ``propagate`` and
        ``slerp`` with ``timing="rates"``; with them ``polynomial`` is a
        Hermite fit; every method takes the branch (and turns) of each
        interval from them.
    method : str
        One of :data:`METHODS`:

        ``"linear"``
            ``q = q_i + u (q_{i+1} - q_i)``, normalized (``normalize=False``:
            raw). C0, order 2.
        ``"slerp"``
            ``q = q_i (x) exp(f(u) phi/2)`` with ``phi`` the rotation vector
            from ``q_i`` to ``q_{i+1}``. C0 (rate jumps at samples), order 2.
        ``"hermite"``
            The design's cubic per component, from ``q`` and
            ``q' = 1/2 q (x) [w, 0]`` at both ends. C1, order 4.
        ``"polynomial"``
            Degree ``degree`` (odd). With ``w``: Hermite on q and q' over
            (degree+1)/2 samples (SPICE CK type 5 subtype 0). Without:
            Lagrange over degree+1 samples (subtype 1). With ``window`` more
            samples than that, a least-squares fit that smooths noise but no
            longer passes through the samples. C1 with rates, C0 without;
            order degree+1. High orders oscillate between samples (Runge's
            phenomenon) and amplify noise: keep the degree low (3..11) unless
            the data are smooth and exact.
        ``"squad"``
            Shoemake's spherical quadrangle, positions only. C1, order 2.
        ``"propagate"``
            The rigid-body dynamics (:mod:`attitude_fmu.dynamics`, rkmk4 with
            fixed step ``step``) integrated from sample i across interval i
            (needs ``w`` and ``inertia``; ``torque`` constant). The attitude
            jumps at each sample by the propagation's error (C-1); at
            ``t[i+1]`` it is sample i+1. The rate is the integrated rate.
    timing : str or callable or (callable, callable)
        slerp's time function ``f`` (``f(0) = 0``, ``f(1) = 1``):
        ``"linear"``, ``"smoothstep"`` (3u^2-2u^3), ``"smootherstep"``
        (6u^5-15u^4+10u^3), ``"rates"`` (a cubic whose end slopes match the
        sample rates projected on the rotation axis; needs ``w``), a callable
        accepting arrays, or a pair ``(f, df/du)``. Without the derivative it
        is taken by central differences (error ~1e-10).
    degree : int, optional
        Polynomial degree (``polynomial`` only; default 7).
    window : int, optional
        Samples per fit (``polynomial`` only); more than the degree needs
        gives a least-squares fit. Near the ends (and with fewer samples than
        the window) the window is cut like SPICE's, and the degree drops to
        what the remaining samples fix.
    mean_rate : bool or "auto"
        ``hermite``/``polynomial``: ``True`` fits the polynomial to what
        remains after removing the constant rotation joining ``q_i`` to
        ``q_{i+1}`` on the branch the rates predict (exact for a constant-rate
        spin at any number of turns per step); ``False`` is the design's
        formula verbatim (and SPICE's); ``"auto"`` (default, :data:`MEAN_RATE`)
        removes it only on intervals turning more than
        :data:`MEAN_RATE_AUTO_ANGLE`. The switch is per interval and keeps C1:
        both forms match the samples' attitude and rate.
    normalize : bool
        Normalize the polynomial methods' output (default). ``False`` returns
        the raw polynomial (the design's form); the rate is still that of the
        attitude it represents.
    extrapolate : bool
        Allow queries outside ``[t[0], t[-1]]``: the attitude is propagated from
        the end sample at its rate (its sample rate ``w`` when given, else the
        method's rate there), or with the rigid-body dynamics when ``inertia``
        is given.
    inertia : array_like, shape (3, 3) or (3,), optional
        Body inertia (kg.m2), for ``propagate`` and dynamic extrapolation.
    torque : array_like, shape (3,), optional
        Constant external torque (N.m, body axes) for those.
    step : float, optional
        Integrator step (s) for those (default ``dynamics.DEFAULT_STEP``,
        0.01 s): fixed steps along ``t_i + k step`` from the sample, then one
        partial step to the query time, the same for every query.

    Attributes
    ----------
    t, q, w : ndarray
        Validated samples; ``q`` unit and sign-continuous (the chain the
        interpolation uses), ``w`` None when not given.
    ambiguous : ndarray of bool, shape (N-1,)
        Intervals whose rotation cannot be told from positions alone: the
        short-way angle exceeds :data:`AMBIGUOUS_ANGLE`, or ``|w| T > pi``.
        Methods given rates resolve them; without rates they take the short way.
    """

    def __init__(self, t, q, w=None, method="hermite", *, timing="linear", degree=None,
                 window=None, mean_rate=MEAN_RATE, normalize=True, extrapolate=False,
                 inertia=None, torque=None, step=None):
        method = _check_method(method)
        t = as_times(t, "t", min_count=2)
        N = t.size
        q = Q.as_quaternion(q, "q")
        if q.shape != (N, 4):
            raise ValueError(f"Expected `q` to have shape ({N}, 4), got {q.shape}.")
        _check_intervals(np.diff(t), t)
        if w is not None:
            w = as_vectors(w, "w", (N, 3))
            _check_turns(w, t)
        spec = METHODS[method]
        needs_w = spec.needs_rates or (method == "slerp" and isinstance(timing, str) and timing == "rates")
        if needs_w and w is None:
            what = "method='slerp' with timing='rates'" if method == "slerp" else f"method={method!r}"
            raise ValueError(f"{what} needs the body rates `w` (shape ({N}, 3), rad/s); got w=None.")
        if method != "slerp" and not (isinstance(timing, str) and timing == "linear"):
            raise ValueError(f"`timing` applies to method='slerp' only; got timing={timing!r} "
                             f"with method={method!r}.")
        if method != "polynomial":
            if degree is not None and not (method == "hermite" and degree == 3):
                raise ValueError(f"`degree` applies to method='polynomial' only; got degree={degree!r} "
                                 f"with method={method!r}.")
            if window is not None:
                raise ValueError(f"`window` applies to method='polynomial' only; got window={window!r} "
                                 f"with method={method!r}.")
        self.method = method
        self.t = t
        dt = np.diff(t)
        h = (t[-1] - t[0]) / (N - 1)
        uniform = N > 2 and np.max(np.abs(dt - h)) <= 1e-9 * h
        self._step = h if uniform else None
        self._inv_step = 1.0 / h
        self.w = w
        self.extrapolate = bool(extrapolate)
        if not (mean_rate == "auto" or isinstance(mean_rate, (bool, np.bool_))):
            raise ValueError(f"`mean_rate` must be True, False or 'auto'; got {mean_rate!r}.")
        self.mean_rate = mean_rate if mean_rate == "auto" else bool(mean_rate)
        self.normalize = bool(normalize)
        self.inertia = None
        self.torque = None
        self.step = step
        if inertia is not None or method == "propagate":
            self._set_dynamics(inertia, torque, step)
        elif torque is not None:
            raise ValueError("`torque` needs `inertia` (shape (3, 3) or (3,), kg.m2); got inertia=None.")

        Qc, phi, self.ambiguous = _branches(q, w, t)
        self.q = Qc
        self._phi = phi
        T = np.diff(t)
        if method == "linear":
            r = np.stack([Qc[:-1], Qc[1:] - Qc[:-1]], axis=1)
            self._form = _Form(t[:-1], T, None, np.zeros((N - 1, 3)), r, self.normalize)
        elif method == "slerp":
            self._form = self._build_slerp(Qc, phi, T, timing)
        elif method in ("hermite", "polynomial"):
            self._form = self._build_polynomial(Qc, phi, T, degree, window)
        elif method == "squad":
            self._form = _Squad(t, Qc, phi)
        else:  # propagate
            self._form = _Propagation(self, Qc)

        # extrapolation from both ends
        # from the curve's ends (the samples, except for least squares), at the
        # sample rates when given, else at the method's rates there
        if method == "propagate":
            qe = Qc[[-1, 0]]
        else:
            qe, we = self._eval_interior(np.array([t[-1], t[0]]), np.array([N - 2, 0]))
        if w is not None:
            we = w[[-1, 0]]
        self._ends = ((t[-1], qe[0], we[0]), (t[0], qe[1], we[1]))

    # ---- construction helpers
    def _set_dynamics(self, inertia, torque, step):
        if inertia is None:
            raise ValueError("method='propagate' needs `inertia` (shape (3, 3) or (3,), kg.m2); got inertia=None.")
        from ._checks import as_inertia
        self.inertia = as_inertia(inertia, "inertia")
        if torque is not None:
            torque = as_vectors(torque, "torque", (3,))
        self.torque = torque
        if step is not None:
            step = float(as_array(step, "step"))
            if not step > 0.0:
                raise ValueError(f"`step` must be a positive time (s); got {step!r}.")
        self.step = step

    def _build_slerp(self, Qc, phi, T, timing):
        K = len(T)
        A = Qc[:-1]
        tim = None
        if isinstance(timing, str):
            if timing not in TIMINGS:
                raise ValueError(f"Unknown `timing` {timing!r}; valid timings are: "
                                 f"{', '.join(TIMINGS)}, or a callable f(u) with f(0)=0, f(1)=1.")
            if timing in _TIMING_POLY:
                F = np.array(_TIMING_POLY[timing])[::-1, None] * np.ones((1, K))
                tim = ("poly", np.ascontiguousarray(F))
            elif timing == "rates":
                ang = np.sqrt(np.einsum("ij,ij->i", phi, phi))
                ok = ang > 1e-12
                e = phi / np.where(ok, ang, 1.0)[:, None]
                m0 = np.where(ok, T * np.einsum("ij,ij->i", self.w[:-1], e) / np.where(ok, ang, 1.0), 1.0)
                m1 = np.where(ok, T * np.einsum("ij,ij->i", self.w[1:], e) / np.where(ok, ang, 1.0), 1.0)
                F = np.stack([m0 + m1 - 2.0, 3.0 - 2.0 * m0 - m1, m0, np.zeros(K)])
                tim = ("poly", F)
        elif callable(timing) or isinstance(timing, tuple):
            f, df = _checked_timing(timing)
            tim = ("call", f, df)
        else:
            raise ValueError(f"Unknown `timing` {timing!r}; valid timings are: "
                             f"{', '.join(TIMINGS)}, or a callable f(u) with f(0)=0, f(1)=1.")
        # p = 1, corrected by a tiny linear term where phi could not join the
        # samples exactly (rotations within 1e-4 rad of whole turns).
        end = Q.multiply(Q.exp(-0.5 * phi), Q.multiply(Q.conjugate(A), Qc[1:]))
        if np.max(np.abs(end - _IDENTITY)) > 1e-13:
            p = np.stack([np.broadcast_to(_IDENTITY, (K, 4)), end - _IDENTITY], axis=1)
        else:
            p = np.broadcast_to(_IDENTITY, (K, 1, 4)).copy()
        return _Form(self.t[:-1], T, A, phi, p, True, tim)

    def _build_polynomial(self, Qc, phi, T, degree, window):
        N = len(self.t)
        w = self.w
        rates = w is not None
        if self.method == "hermite":
            degree = 3
        if degree is None:
            degree = 7
        if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 1 or degree % 2 == 0:
            raise ValueError(f"`degree` must be an odd positive integer (3, 7, 11, ... with rates; "
                             f"1, 3, 5, ... without); got {degree!r}.")
        if rates and degree < 3:
            raise ValueError(f"`degree` must be at least 3 with rates (a Hermite fit over 2 samples); got {degree}.")
        need = (degree + 1) // 2 if rates else degree + 1
        m = need if window is None else window
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) or m < need:
            raise ValueError(f"`window` must be an integer >= {need} (degree {degree} "
                             f"{'with' if rates else 'without'} rates); got {window!r}.")
        # which intervals remove the mean rotation
        if self.mean_rate == "auto":
            mean = np.sqrt(np.einsum("ij,ij->i", phi, phi)) > MEAN_RATE_AUTO_ANGLE
        else:
            mean = np.full(N - 1, bool(self.mean_rate))
        if mean.any():
            A = np.where(mean[:, None], Qc[:-1], _IDENTITY)
            phi = np.where(mean[:, None], phi, 0.0)
        else:       # the design's verbatim form everywhere
            A = None
            phi = np.zeros_like(phi)
        p = np.zeros((N - 1, degree + 1, 4))
        for iv, win in _windows(N, int(m)):
            mg = win.shape[1]
            dg = min(degree, 2 * mg - 1 if rates else mg - 1)
            u, r, dr = _residuals(self.t, Qc, w, A, phi, iv, win)
            if rates and mg == 2 and dg == 3:
                p[iv, :4] = _fit_hermite2(r, dr)
            else:
                p[iv, :dg + 1] = _fit_general(u, r, dr, dg)
        return _Form(self.t[:-1], T, A, phi, p, self.normalize)

    # ---- evaluation
    def _locate(self, tq):
        """Interval index of each time (``t[i] <= tq < t[i+1]``, the last interval for ``t[-1]``)."""
        t = self.t
        last = t.size - 2
        if self._step is not None:
            # uniform samples: the guess is off by at most one; fix it exactly
            idx = ((tq - t[0]) * self._inv_step).astype(np.intp)
            np.clip(idx, 0, last, out=idx)
            idx -= t[idx] > tq
            np.clip(idx, 0, last, out=idx)
            idx += (t[idx + 1] <= tq) & (idx < last)
            return idx
        idx = np.searchsorted(t, tq, side="right") - 1
        np.clip(idx, 0, last, out=idx)
        return idx

    def _eval_interior(self, tq, idx=None):
        M = tq.size
        qo = np.empty((4, M))
        wo = np.empty((3, M))
        for s in range(0, M, _BLOCK):
            e = min(M, s + _BLOCK)
            ib = self._locate(tq[s:e]) if idx is None else idx[s:e]
            self._form.evaluate(ib, tq[s:e], qo[:, s:e], wo[:, s:e])
        return qo.T, wo.T

    def __call__(self, t_query):
        """Attitude and body rate at ``t_query``.

        Parameters
        ----------
        t_query : array_like, shape (M,) or scalar
            Times (s); inside ``[t[0], t[-1]]`` unless ``extrapolate=True``.

        Returns
        -------
        q : ndarray, shape (M, 4)
            Unit attitudes ``[x, y, z, w]``, sign-continuous in time.
        w : ndarray, shape (M, 3)
            Body rates (rad/s), the exact derivative of ``q``.
        """
        t = self.t
        tq = as_query(t_query, t[0], t[-1], extrapolate=self.extrapolate, name="t_query")
        shape = tq.shape
        tq = tq.ravel()
        end_is_sample = self.method == "propagate"     # interval i ends just before sample i+1
        if not end_is_sample and (not self.extrapolate
                                  or (tq.size and tq.min() >= t[0] and tq.max() <= t[-1])):
            qo, wo = self._eval_interior(tq)
        else:
            inside = (tq >= t[0]) & ((tq < t[-1]) if end_is_sample else (tq <= t[-1]))
            qo = np.empty((tq.size, 4))
            wo = np.empty((tq.size, 3))
            if inside.any():
                qo[inside], wo[inside] = self._eval_interior(tq[inside])
            for side, sel in ((0, (tq >= t[-1]) if end_is_sample else (tq > t[-1])), (1, tq < t[0])):
                if sel.any():
                    qo[sel], wo[sel] = self._extrapolate(side, tq[sel])
        return qo.reshape(shape + (4,)), wo.reshape(shape + (3,))

    def _extrapolate(self, side, tq):
        t0, q0, w0 = self._ends[side]
        _check_coast(w0, tq - t0)
        if self.inertia is not None:
            return _dynamics_states(_dynamics_segment(self, t0, q0, w0, -1.0 if side else 1.0), tq)
        return _coast(q0, w0, tq - t0)

    def segment(self, i):
        """Plain-float evaluator of interval ``i`` (``t[i] <= t <= t[i+1]``).

        ``seg = itp.segment(i); q, w = seg(t)`` gives tuples of 4 and 3 Python
        floats, with no numpy inside the call: the same mathematics as the
        batch call, for callers that step one time at a time. ``i = N-1``
        gives the extrapolation past the newest sample (see
        :meth:`extrapolation_segment`). The segment does not check ``t``;
        its ``ambiguous`` attribute is ``itp.ambiguous[i]`` (False past the
        samples). :func:`two_sample_segment` builds the same object from two
        samples without numpy.
        """
        N = self.t.size
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i <= N - 1:
            raise ValueError(f"`i` must be an interval index in [0, {N - 1}] ({N - 1} = past the "
                             f"newest sample); got {i!r}.")
        if i == N - 1:
            return self.extrapolation_segment()
        seg = self._form.segment(int(i))
        seg.ambiguous = bool(self.ambiguous[i])
        return seg

    def extrapolation_segment(self, side="after"):
        """Plain-float evaluator past the newest sample (``side="after"``) or before the first.

        Coasts at the end sample's rate, or integrates the rigid-body dynamics
        when ``inertia`` was given.
        """
        if side not in ("after", "before"):
            raise ValueError(f"`side` must be 'after' or 'before'; got {side!r}.")
        t0, q0, w0 = self._ends[0 if side == "after" else 1]
        if self.inertia is not None:
            return _dynamics_segment(self, t0, q0, w0, 1.0 if side == "after" else -1.0)
        return _CoastSegment(float(t0), tuple(q0.tolist()), tuple(np.asarray(w0).tolist()))


# --------------------------------------------------------------------------
# Dynamics (method "propagate" and dynamic extrapolation)

class _DynamicsSegment:
    """Plain-float rigid-body propagation from one state: ``seg(t) -> (q, w)`` tuples.

    The mathematics (the same for the batch call): fixed steps of ``h`` (s)
    of ``dynamics.rigid_body_step`` (rkmk4) from ``(q0, w0)`` at ``t0`` along
    the grid ``t0 + k h`` (``t0 - k h`` for ``direction = -1``), then one
    partial step to ``t``. The latest grid state is kept, so a caller moving
    forward in time (an FMU stepping) pays one step per grid point passed;
    moving back restarts from ``t0``.
    """

    __slots__ = ("t0", "q0", "w0", "h", "tau", "J", "Jinv", "direction", "_k", "_q", "_w", "ambiguous")

    def __init__(self, t0, q0, w0, h, tau, J, Jinv, direction=1.0):
        self.t0, self.q0, self.w0, self.h, self.tau = t0, q0, w0, h, tau
        self.J, self.Jinv, self.direction = J, Jinv, direction
        self.ambiguous = False
        self._k, self._q, self._w = 0, q0, w0

    def __call__(self, t):
        t = float(t)
        hs = self.h * self.direction
        x = (t - self.t0) / hs
        if not x <= MAX_STEPS:
            raise ValueError(f"`t_query` {t!r} is {x:.3g} steps of `step` = {self.h!r} s from the "
                             f"sample at {self.t0!r}, more than {MAX_STEPS:.0e}; use a larger `step`.")
        k = int(math.floor(x)) if x > 0.0 else 0
        if k < self._k:
            self._k, self._q, self._w = 0, self.q0, self.w0
        q, w = self._q, self._w
        J, Jinv, tau = self.J, self.Jinv, self.tau
        try:
            if self._k < k:
                q, w = fixed_steps("rkmk4", self.t0 + self._k * hs, q, w, hs, k - self._k, tau, J, Jinv)
                self._k = k
            self._q, self._w = q, w
            rest = (t - self.t0) - k * hs
            if rest * self.direction > 0.0:
                q, w = fixed_steps("rkmk4", t - rest, q, w, rest, 1, tau, J, Jinv)
        except DivergenceError as exc:
            self._k, self._q, self._w = 0, self.q0, self.w0
            raise DivergenceError(self.t0, t, self.h, self.w0, exc.cause) from None
        return q, w


def _dynamics_states(seg, tq):
    """Batch twin of :class:`_DynamicsSegment`: the same calls, queries taken in time order."""
    order = np.argsort(tq * seg.direction, kind="stable")
    qo = np.empty((tq.size, 4))
    wo = np.empty((tq.size, 3))
    for k in order:
        qo[k], wo[k] = seg(float(tq[k]))
    return qo, wo


class _Propagation:
    """Method ``propagate``: interval i integrates the dynamics from sample i (C0 at best)."""

    def __init__(self, itp, Qc):
        J, Jinv = scalar_inertia(itp.inertia)
        tau = (0.0, 0.0, 0.0) if itp.torque is None else tuple(float(x) for x in itp.torque)
        h = DEFAULT_STEP if itp.step is None else itp.step
        t, w = itp.t, itp.w
        self._args = [(float(t[i]), tuple(Qc[i].tolist()), tuple(w[i].tolist()), h, tau, J, Jinv)
                      for i in range(t.size)]

    def evaluate(self, idx, tq, q_out, w_out):
        for i in np.unique(idx):
            sel = np.nonzero(idx == i)[0]
            qo, wo = _dynamics_states(self.segment(int(i)), tq[sel])
            q_out[:, sel] = qo.T
            w_out[:, sel] = wo.T

    def segment(self, i, direction=1.0):
        return _DynamicsSegment(*self._args[i], direction)


def _dynamics_segment(itp, t0, q0, w0, direction):
    J, Jinv = scalar_inertia(itp.inertia)
    tau = (0.0, 0.0, 0.0) if itp.torque is None else tuple(float(x) for x in itp.torque)
    h = DEFAULT_STEP if itp.step is None else itp.step
    return _DynamicsSegment(float(t0), tuple(np.asarray(q0).tolist()), tuple(np.asarray(w0).tolist()),
                            h, tau, J, Jinv, direction)


# --------------------------------------------------------------------------
# Two samples on plain floats (the streaming FMU's construction path)

def _round_parity_s(x, odd):
    if odd is None:
        return float(round(x))
    o = 1.0 if odd else 0.0
    return 2.0 * round((x - o) / 2.0) + o


def _nearest_branch_s(d, pred, sign):
    """Float twin of :func:`_nearest_branch` for one interval (``sign`` None, 1.0 or -1.0)."""
    vx, vy, vz, c = d
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    px, py, pz = pred
    pn = math.sqrt(px * px + py * py + pz * pz)
    ep = (px / pn, py / pn, pz / pn) if pn > 0.0 else (1.0, 0.0, 0.0)
    good = s > _AXIS_MIN
    e = (vx / s, vy / s, vz / s) if good else ep
    theta = math.atan2(s, c)
    x = ((px * e[0] + py * e[1] + pz * e[2]) - 2.0 * theta) / (2.0 * math.pi)
    k = _round_parity_s(x, None if sign is None else sign < 0.0)
    a = 2.0 * theta + 2.0 * math.pi * k
    phi = (a * e[0], a * e[1], a * e[2])
    flip = (k % 2) != 0
    if not good:
        sig = -1.0 if c < 0.0 else 1.0
        lx, ly, lz = S.qlog((d[0] * sig, d[1] * sig, d[2] * sig, d[3] * sig))
        odd = None if sign is None else (sign * sig) < 0.0
        m = _round_parity_s(pn / (2.0 * math.pi), odd)
        b = 2.0 * math.pi * m
        phi = (b * ep[0] + 2.0 * lx, b * ep[1] + 2.0 * ly, b * ep[2] + 2.0 * lz)
        flip = (sig * (-1.0 if m % 2 != 0 else 1.0)) < 0.0
    return phi, flip


def _unit_s(q, name, index=None):
    """``q / |q|`` as 4 floats; ValueError naming ``name`` (``name[index]``) unless unit."""
    x, y, z, w = map(float, q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or abs(n - 1.0) > Q.NORM_TOLERANCE:
        if index is not None:
            name = f"{name}[{index}]"
        raise ValueError(f"`{name}` must be a finite unit quaternion (norm within "
                         f"{Q.NORM_TOLERANCE:g} of 1); got {tuple(q)!r}.")
    return (x / n, y / n, z / n, w / n)


def two_sample_segment(t0, q0, t1, q1, w0=None, w1=None, method="hermite", *,
                       timing="linear", mean_rate=MEAN_RATE, normalize=True):
    """The segment of interval 0 of a 2-sample :class:`Interpolator`, built on plain floats.

    ``two_sample_segment(t0, q0, t1, q1, w0, w1, method, ...)`` equals
    ``Interpolator([t0, t1], [q0, q1], [w0, w1], method, ...).segment(0)``
    (to a few ulps, tested) at a small fraction of its cost: no numpy, for
    callers that build a segment whenever a sample arrives (the FMU).

    Parameters
    ----------
    t0, t1 : float
        Sample times (s), ``t1 > t0``.
    q0, q1 : sequence of 4 floats
        Attitudes ``(x, y, z, w)`` scalar last (normalized; the norm must be
        within 1e-3 of 1). The output's sign follows ``q0``.
    w0, w1 : sequence of 3 floats, optional
        Body rates (rad/s); required by ``hermite`` and ``timing="rates"``.
    method : {"linear", "slerp", "hermite"}
        The two-sample methods (``polynomial``, ``squad`` and ``propagate``
        need an :class:`Interpolator`).
    timing, mean_rate, normalize
        As for :class:`Interpolator` (``timing`` a name or a ``(f, df)`` pair
        or callable).

    Returns
    -------
    segment
        ``seg(t) -> (q, w)`` tuples of floats, with ``seg.ambiguous`` the pi/T
        rule of the interval.
    """
    if method not in ("linear", "slerp", "hermite"):
        raise ValueError(f"`method` must be 'linear', 'slerp' or 'hermite' for two_sample_segment; "
                         f"got {method!r} (use Interpolator(...).segment(i) for the others).")
    t0 = float(t0)
    t1 = float(t1)
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise ValueError(f"`t1` must be later than `t0` (both finite); got t0={t0!r}, t1={t1!r}.")
    if not t1 - t0 >= MIN_INTERVAL:
        raise ValueError(f"`t1` - `t0` = {t1 - t0!r} s; intervals shorter than {MIN_INTERVAL:g} s "
                         "overflow the rates.")
    qa = _unit_s(q0, "q0")
    qb = _unit_s(q1, "q1")
    rates = w0 is not None and w1 is not None
    if (w0 is None) != (w1 is None):
        raise ValueError("Give both `w0` and `w1` or neither.")
    if rates:
        w0 = tuple(float(v) for v in w0)
        w1 = tuple(float(v) for v in w1)
        if len(w0) != 3 or len(w1) != 3 or not all(math.isfinite(v) for v in w0 + w1):
            raise ValueError(f"`w0` and `w1` must be 3 finite numbers (rad/s); got {w0!r}, {w1!r}.")
        turn = max(math.sqrt(sum(v * v for v in w0)), math.sqrt(sum(v * v for v in w1))) * (t1 - t0)
        if not turn <= MAX_ANGLE_PER_STEP:
            raise ValueError(f"`w0`/`w1` turn by |w| T = {turn:.3g} rad over the interval; more than "
                             f"{MAX_ANGLE_PER_STEP:g} rad is not a usable rate (wrong units?).")
    needs = method == "hermite" or (method == "slerp" and timing == "rates")
    if needs and not rates:
        what = "method='slerp' with timing='rates'" if method == "slerp" else f"method={method!r}"
        raise ValueError(f"{what} needs the body rates `w0` and `w1` (rad/s); got None.")
    if not (mean_rate == "auto" or isinstance(mean_rate, (bool, np.bool_))):
        raise ValueError(f"`mean_rate` must be True, False or 'auto'; got {mean_rate!r}.")
    T = t1 - t0

    # branch (twin of _branches)
    d = S.qmul(S.qconj(qa), qb)
    vx, vy, vz, c = d
    sd = math.sqrt(vx * vx + vy * vy + vz * vz)
    ambiguous = 2.0 * math.atan2(sd, abs(c)) > AMBIGUOUS_ANGLE
    if not rates:
        flip = c < 0.0
        lx, ly, lz = S.qlog(tuple(-x for x in d) if flip else d)
        phi = (2.0 * lx, 2.0 * ly, 2.0 * lz)
    else:
        n0 = math.sqrt(w0[0] * w0[0] + w0[1] * w0[1] + w0[2] * w0[2])
        n1 = math.sqrt(w1[0] * w1[0] + w1[1] * w1[1] + w1[2] * w1[2])
        ambiguous = ambiguous or max(n0, n1) * T > math.pi
        h = 0.25 * T
        m1 = S.qmul(qa, S.qexp((h * w0[0], h * w0[1], h * w0[2])))
        m2 = S.qmul(qb, S.qexp((-h * w1[0], -h * w1[1], -h * w1[2])))
        sign = -1.0 if (m1[0] * m2[0] + m1[1] * m2[1] + m1[2] * m2[2] + m1[3] * m2[3]) < 0.0 else 1.0
        hT = 0.5 * T
        pred = (hT * (w0[0] + w1[0]), hT * (w0[1] + w1[1]), hT * (w0[2] + w1[2]))
        phi, flip = _nearest_branch_s(d, pred, sign)
    if flip:
        qb = (-qb[0], -qb[1], -qb[2], -qb[3])
    one = (0.0, 0.0, 0.0, 1.0)
    tim = None
    A = None
    if method == "linear":
        p = [qa, tuple(qb[k] - qa[k] for k in range(4))]
        phi = (0.0, 0.0, 0.0)
    elif method == "hermite":
        ang = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
        mean = (ang > MEAN_RATE_AUTO_ANGLE) if mean_rate == "auto" else bool(mean_rate)
        if mean:
            A = qa
            r0 = S.qmul(S.qexp((-0.0 * phi[0], -0.0 * phi[1], -0.0 * phi[2])), S.qmul(S.qconj(qa), qa))
            r1 = S.qmul(S.qexp((-0.5 * phi[0], -0.5 * phi[1], -0.5 * phi[2])), S.qmul(S.qconj(qa), qb))
            ph4 = (phi[0], phi[1], phi[2], 0.0)
            a0 = S.qmul(r0, (T * w0[0], T * w0[1], T * w0[2], 0.0))
            b0 = S.qmul(ph4, r0)
            a1 = S.qmul(r1, (T * w1[0], T * w1[1], T * w1[2], 0.0))
            b1 = S.qmul(ph4, r1)
            d0 = tuple(0.5 * (a0[k] - b0[k]) for k in range(4))
            d1 = tuple(0.5 * (a1[k] - b1[k]) for k in range(4))
        else:
            r0, r1 = qa, qb
            phi = (0.0, 0.0, 0.0)
            a0 = S.qmul(r0, (T * w0[0], T * w0[1], T * w0[2], 0.0))
            a1 = S.qmul(r1, (T * w1[0], T * w1[1], T * w1[2], 0.0))
            d0 = tuple(0.5 * x for x in a0)
            d1 = tuple(0.5 * x for x in a1)
        p = [r0, d0,
             tuple(3.0 * (r1[k] - r0[k]) - 2.0 * d0[k] - d1[k] for k in range(4)),
             tuple(2.0 * (r0[k] - r1[k]) + d0[k] + d1[k] for k in range(4))]
    else:  # slerp
        A = qa
        if isinstance(timing, str):
            if timing not in TIMINGS:
                raise ValueError(f"Unknown `timing` {timing!r}; valid timings are: "
                                 f"{', '.join(TIMINGS)}, or a callable f(u) with f(0)=0, f(1)=1.")
            if timing in _TIMING_POLY:
                tim = ("poly", tuple(_TIMING_POLY[timing][::-1]))
            elif timing == "rates":
                ang = math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
                if ang > 1e-12:
                    e = (phi[0] / ang, phi[1] / ang, phi[2] / ang)
                    m0 = T * (w0[0] * e[0] + w0[1] * e[1] + w0[2] * e[2]) / ang
                    mm = T * (w1[0] * e[0] + w1[1] * e[1] + w1[2] * e[2]) / ang
                else:
                    m0 = mm = 1.0
                tim = ("poly", (m0 + mm - 2.0, 3.0 - 2.0 * m0 - mm, m0, 0.0))
        else:
            f, df = _checked_timing(timing)
            tim = ("call", f, df)
        end = S.qmul(S.qexp((-0.5 * phi[0], -0.5 * phi[1], -0.5 * phi[2])), S.qmul(S.qconj(qa), qb))
        if max(abs(end[k] - one[k]) for k in range(4)) > 1e-13:
            p = [one, tuple(end[k] - one[k] for k in range(4))]
        else:
            p = [one]
    # coefficients (twin of _Form)
    th = 0.5 * math.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    PA = p if A is None else [S.qmul(A, pk) for pk in p]
    PB = V1 = None
    if th > 0.0:
        e2 = 2.0 * th
        B = S.qmul(A, (phi[0] / e2, phi[1] / e2, phi[2] / e2, 0.0))
        PB = [S.qmul(B, pk) for pk in p]
        ph4 = (phi[0], phi[1], phi[2], 0.0)
        bq = [S.qmul(ph4, pk) for pk in p]
        ac = [S.qconj(pk) for pk in p]
        n = len(p)
        V = [[0.0, 0.0, 0.0, 0.0] for _ in range(2 * n - 1)]
        for i in range(n):
            for j in range(n):
                m = S.qmul(ac[i], bq[j])
                row = V[i + j]
                for k in range(4):
                    row[k] += m[k]
        V1 = tuple(tuple(r[:3]) for r in V[::-1])
    seg = _PolySegment(t0, T, tuple(tuple(x) for x in PA[::-1]),
                       None if PB is None else tuple(tuple(x) for x in PB[::-1]),
                       th if PB is not None else 0.0, V1, tim, bool(normalize) if method != "slerp" else True)
    seg.ambiguous = bool(ambiguous)
    return seg


def _branch_s(qa, qb, T, wa, wb):
    """Float twin of :func:`_branches` for one interval: (phi, flip)."""
    d = S.qmul(S.qconj(qa), qb)
    if wa is None:
        flip = d[3] < 0.0
        lx, ly, lz = S.qlog(tuple(-x for x in d) if flip else d)
        return (2.0 * lx, 2.0 * ly, 2.0 * lz), flip
    h = 0.25 * T
    m1 = S.qmul(qa, S.qexp((h * wa[0], h * wa[1], h * wa[2])))
    m2 = S.qmul(qb, S.qexp((-h * wb[0], -h * wb[1], -h * wb[2])))
    sign = -1.0 if (m1[0] * m2[0] + m1[1] * m2[1] + m1[2] * m2[2] + m1[3] * m2[3]) < 0.0 else 1.0
    hT = 0.5 * T
    pred = (hT * (wa[0] + wb[0]), hT * (wa[1] + wb[1]), hT * (wa[2] + wb[2]))
    return _nearest_branch_s(d, pred, sign)


def float_segment(t, q, i, w=None, method="hermite", **options):
    """The segment of interval ``i`` of ``Interpolator(t, q, w, method, **options)``, built on floats.

    For the methods whose interval depends on a few samples: ``linear``,
    ``slerp`` and ``hermite`` (samples i and i+1, see
    :func:`two_sample_segment`) and ``squad`` (samples i-1 .. i+2, those of
    ``t`` that exist). Pass only the samples around the interval: the cost
    grows with ``i`` (the sign chain from ``q[0]``, which the output's sign
    follows, as the Interpolator's). Equal to the :class:`Interpolator`
    segment to a few ulps (tested); tens of us instead of a few hundred.

    Parameters
    ----------
    t : sequence of float, length N >= 2
        Sample times (s), strictly increasing.
    q : sequence of N sequences of 4 floats
        Attitudes ``(x, y, z, w)``, scalar last.
    i : int
        Interval index, ``0 <= i <= N - 2``.
    w : sequence of N sequences of 3 floats, optional
        Body rates (rad/s).
    method, **options
        As for :class:`Interpolator` (``squad`` takes none).
    """
    N = len(t)
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i <= N - 2:
        raise ValueError(f"`i` must be an interval index in [0, {N - 2}]; got {i!r}.")
    if method != "squad":
        qi = _unit_s(q[0], "q[0]")
        for k in range(i):             # the sign chain up to sample i, as the Interpolator makes it
            qb = _unit_s(q[k + 1], "q", k + 1)
            wa = None if w is None else tuple(float(v) for v in w[k])
            wb = None if w is None else tuple(float(v) for v in w[k + 1])
            _, flip = _branch_s(qi, qb, float(t[k + 1]) - float(t[k]), wa, wb)
            qi = (-qb[0], -qb[1], -qb[2], -qb[3]) if flip else qb
        return two_sample_segment(t[i], qi, t[i + 1], q[i + 1],
                                  None if w is None else w[i], None if w is None else w[i + 1],
                                  method, **options)
    if options:
        raise ValueError(f"method='squad' takes no options; got {sorted(options)}.")
    lo, hi = max(0, i - 1), min(N - 1, i + 2)
    tt = [float(x) for x in t[:hi + 1]]
    for k in range(lo, hi):
        if not (tt[k + 1] > tt[k] and math.isfinite(tt[k]) and math.isfinite(tt[k + 1])):
            raise ValueError(f"`t` must be finite and strictly increasing; got {tt[lo:hi + 1]!r}.")
    Ts = [tt[k + 1] - tt[k] for k in range(hi)]
    # the chain from the first sample of the whole list, as the Interpolator makes it
    qs = [_unit_s(q[0], "q[0]")]
    ws = None if w is None else [tuple(float(v) for v in x) for x in w[:hi + 1]]
    if ws is not None:
        for k in range(hi):
            turn = max(math.sqrt(sum(v * v for v in ws[k])), math.sqrt(sum(v * v for v in ws[k + 1]))) * Ts[k]
            if not turn <= MAX_ANGLE_PER_STEP:
                raise ValueError(f"`w` turns by |w| T = {turn:.3g} rad over interval {k}; more than "
                                 f"{MAX_ANGLE_PER_STEP:g} rad is not a usable rate (wrong units?).")
    phis = []
    amb = False
    qmul = S.qmul
    for k in range(hi):
        qb = _unit_s(q[k + 1], "q", k + 1)
        qa = qs[k]
        if ws is None:              # _branch_s without rates, written out
            d = qmul((-qa[0], -qa[1], -qa[2], qa[3]), qb)
            flip = d[3] < 0.0
            lx, ly, lz = S.qlog((-d[0], -d[1], -d[2], -d[3]) if flip else d)
            phi = (2.0 * lx, 2.0 * ly, 2.0 * lz)
        else:
            phi, flip = _branch_s(qa, qb, Ts[k], ws[k], ws[k + 1])
        if k == i:
            d = qmul((-qa[0], -qa[1], -qa[2], qa[3]), qb)
            sd = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            amb = 2.0 * math.atan2(sd, abs(d[3])) > AMBIGUOUS_ANGLE
            if ws is not None:
                amb = amb or max(math.sqrt(sum(v * v for v in ws[k])),
                                 math.sqrt(sum(v * v for v in ws[k + 1]))) * Ts[k] > math.pi
        qs.append((-qb[0], -qb[1], -qb[2], -qb[3]) if flip else qb)
        phis.append(phi)

    def omega(j):                       # twin of _Squad's Om at sample j
        if j == 0 or j == N - 1:
            p, T = phis[0 if j == 0 else N - 2], Ts[0 if j == 0 else N - 2]
            return (p[0] / T, p[1] / T, p[2] / T)
        Ta, Tb = Ts[j - 1], Ts[j]
        pa, pb = phis[j - 1], phis[j]
        va = (pa[0] / Ta, pa[1] / Ta, pa[2] / Ta)
        vb = (pb[0] / Tb, pb[1] / Tb, pb[2] / Tb)
        Tab = Ta + Tb
        return ((Tb * va[0] + Ta * vb[0]) / Tab, (Tb * va[1] + Ta * vb[1]) / Tab,
                (Tb * va[2] + Ta * vb[2]) / Tab)
    T = Ts[i]
    phi = phis[i]
    Oa, Ob = omega(i), omega(i + 1)
    L0 = (0.25 * (T * Oa[0] - phi[0]), 0.25 * (T * Oa[1] - phi[1]), 0.25 * (T * Oa[2] - phi[2]))
    L1 = (0.25 * (phi[0] - T * Ob[0]), 0.25 * (phi[1] - T * Ob[1]), 0.25 * (phi[2] - T * Ob[2]))
    a = qmul(qs[i], S.qexp(L0))
    b = qmul(qs[i + 1], S.qexp(L1))
    psi, _ = _nearest_branch_s(qmul((-a[0], -a[1], -a[2], a[3]), b), phi, 1.0)
    seg = _SquadSegment(tt[i], T, qs[i], phi, a, psi)
    seg.ambiguous = bool(amb)
    return seg


def interpolate(t, q, t_query, w=None, method="hermite", **options):
    """Attitude and body rate at ``t_query`` from samples: ``Interpolator(t, q, w, method, **options)(t_query)``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample times (s), strictly increasing.
    q : array_like, shape (N, 4)
        Sample attitudes ``[x, y, z, w]``, scalar last.
    t_query : array_like, shape (M,)
        Query times (s).
    w : array_like, shape (N, 3), optional
        Sample body rates (rad/s).
    method : str
        A name in :data:`METHODS`.
    **options
        Keywords of :class:`Interpolator`.

    Returns
    -------
    q : ndarray, shape (M, 4)
    w : ndarray, shape (M, 3)
    """
    return Interpolator(t, q, w, method, **options)(t_query)
