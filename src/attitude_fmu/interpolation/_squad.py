"""Shoemake's squad (spherical quadrangle) with its exact derivative.

``q(u) = S1 (x) exp(h L)``, ``S1 = q_i exp(u phi/2)``, ``S2 = a_i exp(u psi/2)``,
``L = log(S1* S2)``, ``h = 2u(1-u)`` (Shoemake, "Animating rotation with
quaternion curves", SIGGRAPH 1985, in the rotation-vector form). The inner
points ``a_i`` (leaving ``q_i``) and ``b_{i+1}`` (arriving at ``q_{i+1}``,
with ``a_i exp(psi/2) = b_{i+1}``) give the rate ``Omega_i`` at each sample
from both sides, so the curve is C1.

:func:`sample_rate`, :func:`squad_points` and :func:`squad_eval` are
written once on components (:mod:`attitude_fmu._ops`): :class:`_Squad` runs
them over arrays, :class:`SquadSegment` over the floats of one interval.
"""

from __future__ import annotations

import numpy as np

from .. import _scalar as S
from .._ops import ArrayOps, FloatOps
from ._branches import nearest_branch


def sample_rate(phi_a, T_a, phi_b, T_b):
    """``Omega`` (rad/s) at the sample between interval a (before) and b (after).

    The interval rates ``phi/T`` weighted by the other interval's length; at
    the first (``phi_a`` None) and last (``phi_b`` None) sample, the rate of
    the one interval there.
    """
    if phi_a is None:
        return phi_b[0] / T_b, phi_b[1] / T_b, phi_b[2] / T_b
    if phi_b is None:
        return phi_a[0] / T_a, phi_a[1] / T_a, phi_a[2] / T_a
    Tab = T_a + T_b
    fa, fb = T_b / (T_a * Tab), T_a / (T_b * Tab)
    return fa * phi_a[0] + fb * phi_b[0], fa * phi_a[1] + fb * phi_b[1], fa * phi_a[2] + fb * phi_b[2]


def squad_points(qa, qb, phi, T, Oa, Ob, ops):
    """Inner point ``a`` and rotation ``psi`` (``a exp(psi/2) = b``) of an interval.

    ``log(q_a* a) = T Omega_a / 4 - phi / 4`` and
    ``log(q_b* b) = phi / 4 - T Omega_b / 4``; ``psi`` is the rotation a -> b
    on the branch nearest ``phi``.
    """
    h = 0.25 * T
    f0, f1, f2 = 0.25 * phi[0], 0.25 * phi[1], 0.25 * phi[2]
    a = S.qmul(qa, ops.qexp((h * Oa[0] - f0, h * Oa[1] - f1, h * Oa[2] - f2)))
    b = S.qmul(qb, ops.qexp((f0 - h * Ob[0], f1 - h * Ob[1], f2 - h * Ob[2])))
    psi, _ = nearest_branch(S.qmul(S.qconj(a), b), phi, 1.0, ops)
    return a, psi


def _axis(v, ops):
    """Half the angle and the unit axis of the rotation vector ``v`` (the x axis at 0)."""
    n = ops.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    ok = n > 0.0
    nd = ops.select(ok, n, 1.0)
    return 0.5 * n, (ops.select(ok, v[0] / nd, 1.0), v[1] / nd, v[2] / nd)


def squad_record(A, phi, a, psi, ops):
    """What :func:`squad_eval` reads of an interval, computed once per interval.

    With ``exp(u phi/2) = (e1 sin(u th1), cos(u th1))`` (likewise ``psi``):
    ``S1 = c1 A + s1 A e1``, and ``D = S1* S2`` is the sum of the four
    products ``P_jk`` of ``A*, (A e1)*`` by ``a, a e2`` weighted by
    ``c1 c2, c1 s2, s1 c2, s1 s2``. Returns ``(th1, th2, A, Ae1, P, phi)``
    with ``P`` the 16 components of ``P00, P01, P10, P11``.
    """
    th1, e1 = _axis(phi, ops)
    th2, e2 = _axis(psi, ops)
    Ae1 = S.qmul(A, (e1[0], e1[1], e1[2], 0.0))
    ae2 = S.qmul(a, (e2[0], e2[1], e2[2], 0.0))
    Ac, Ae1c = S.qconj(A), S.qconj(Ae1)
    P = S.qmul(Ac, a) + S.qmul(Ac, ae2) + S.qmul(Ae1c, a) + S.qmul(Ae1c, ae2)
    return th1, th2, A, Ae1, P, phi


def squad_eval(th1, th2, A, Ae1, P, phi, u, T, ops):
    """squad attitude and body rate (the exact derivative) at ``u``: 4 and 3 components.

    The interval as :func:`squad_record` gives it; ``q = S1 exp(h L)``,
    ``L = log(D)``, ``h = 2u(1-u)``, and the rate ``(R(E*) phi + 2 vec(E* E')) / T``
    with ``E = exp(h L)``.
    """
    a1, a2 = u * th1, u * th2
    (c1, s1), (c2, s2) = ops.cos_sin(a1), ops.cos_sin(a2)
    k00, k01, k10, k11 = c1 * c2, c1 * s2, s1 * c2, s1 * s2
    # dk/du (c' = -th s, s' = th c)
    d00 = -(th1 * k10 + th2 * k01)
    d01 = th2 * k00 - th1 * k11
    d10 = th1 * k00 - th2 * k11
    d11 = th1 * k01 + th2 * k10
    vx = k00 * P[0] + k01 * P[4] + k10 * P[8] + k11 * P[12]
    vy = k00 * P[1] + k01 * P[5] + k10 * P[9] + k11 * P[13]
    vz = k00 * P[2] + k01 * P[6] + k10 * P[10] + k11 * P[14]
    c = k00 * P[3] + k01 * P[7] + k10 * P[11] + k11 * P[15]
    Dx = d00 * P[0] + d01 * P[4] + d10 * P[8] + d11 * P[12]
    Dy = d00 * P[1] + d01 * P[5] + d10 * P[9] + d11 * P[13]
    Dz = d00 * P[2] + d01 * P[6] + d10 * P[10] + d11 * P[14]
    Dw = d00 * P[3] + d01 * P[7] + d10 * P[11] + d11 * P[15]
    # L = log(D) = g vec(D) and its derivative g Dd + vec(D) k1
    s_2 = vx * vx + vy * vy + vz * vz
    s = ops.sqrt(s_2)
    b = ops.atan2(s, c)
    small = s < 1e-3
    ss = ops.select(small, 1.0, s)
    g = ops.select(small, 1.0 + s_2 / 6.0 + 0.075 * (s_2 * s_2), b / ss)
    H = ops.select(small, -2.0 / 3.0 - s_2 / 5.0, (c * s - b) / (ss * ss * ss))
    k1 = (vx * Dx + vy * Dy + vz * Dz) * H - Dw
    h = 2.0 * u * (1.0 - u)
    hd = 2.0 - 4.0 * u
    hg, hdg = h * g, hd * g
    x0, x1, x2 = hg * vx, hg * vy, hg * vz
    hk = h * k1
    y0 = hdg * vx + hg * Dx + hk * vx
    y1 = hdg * vy + hg * Dy + hk * vy
    y2 = hdg * vz + hg * Dz + hk * vz
    # E = exp(x) and its derivative
    an2 = x0 * x0 + x1 * x1 + x2 * x2
    an = ops.sqrt(an2)
    tiny = an < 1e-4
    ca, sa = ops.cos_sin(an)
    sinc = ops.select(tiny, 1.0 - an2 / 6.0 + an2 * an2 / 120.0, sa / ops.select(tiny, 1.0, an))
    small = an < 1e-3
    sa = ops.select(small, 1.0, an)
    xy = x0 * y0 + x1 * y1 + x2 * y2
    xk = xy * ops.select(small, -1.0 / 3.0 + an2 / 30.0, (ca - sinc) / (sa * sa))
    E = (x0 * sinc, x1 * sinc, x2 * sinc, ca)
    Ed = (y0 * sinc + x0 * xk, y1 * sinc + x1 * xk, y2 * sinc + x2 * xk, -sinc * xy)
    S1 = (c1 * A[0] + s1 * Ae1[0], c1 * A[1] + s1 * Ae1[1], c1 * A[2] + s1 * Ae1[2], c1 * A[3] + s1 * Ae1[3])
    q = S.qmul(S1, E)
    Ec = (-E[0], -E[1], -E[2], ca)
    r1 = S.rotate(Ec, phi)
    r2 = S.qmul(Ec, Ed)
    iT = 1.0 / T
    return q, ((r1[0] + 2.0 * r2[0]) * iT, (r1[1] + 2.0 * r2[1]) * iT, (r1[2] + 2.0 * r2[2]) * iT)


class _Squad:
    """squad over every interval of sign-chained samples ``Qc`` with rotations ``phi``."""

    def __init__(self, t, Qc, phi):
        T = np.diff(t)
        N = len(t)
        ph = tuple(phi.T)
        Om = np.empty((3, N))
        Om[:, 0] = sample_rate(None, None, phi[0], T[0])
        Om[:, -1] = sample_rate(phi[-1], T[-1], None, None)
        if N > 2:
            Om[:, 1:-1] = sample_rate(tuple(phi[:-1].T), T[:-1], tuple(phi[1:].T), T[1:])
        A = tuple(Qc[:-1].T)
        a, psi = squad_points(A, tuple(Qc[1:].T), ph, T, tuple(Om[:, :-1]), tuple(Om[:, 1:]), ArrayOps)
        th1, th2, A, Ae1, P, ph = squad_record(A, ph, a, psi, ArrayOps)
        # one table (31, K): t0, T, th1, th2, A, A e1, P, phi; a block gathers it with one take
        rows = (t[:-1], T, th1, th2, *A, *Ae1, *P, *ph)
        self._G = np.empty((len(rows), N - 1))
        for k, r in enumerate(rows):
            self._G[k] = r

    @staticmethod
    def _split(G):
        return G[0], G[1], (G[2], G[3], G[4:8], G[8:12], G[12:28], G[28:31])

    @staticmethod
    def formula(G, tq, ops):
        """One query's ``(q, 1, w, 1)`` from its interval's table column ``G`` (components) and
        time ``tq``: the one evaluation, on arrays of queries here and traced into a fused
        kernel by :mod:`attitude_fmu._kernels`."""
        t0, T, rec = _Squad._split(G)
        q, w = squad_eval(*rec, (tq - t0) / T, T, ops)
        return q, 1.0, w, 1.0

    def segment(self, i):
        t0, T, (th1, th2, A, Ae1, P, phi) = self._split(self._G[:, i].tolist())
        return SquadSegment(t0, T, (th1, th2, tuple(A), tuple(Ae1), tuple(P), tuple(phi)))


def build_batch(method, itp, Qc, phi, options):
    """The batch form of squad (the registry's ``batch`` builder)."""
    return _Squad(itp.t, Qc, phi)


def build_segment(method, t, qs, phis, w, i, j, options):
    """Interval ``i`` on floats from the window's chain (the registry's ``segment`` builder).

    ``qs``, ``phis``: the sign-chained samples and rotations of the window,
    interval ``i`` at ``j``; the rates at its ends from the intervals on both
    sides where there are.
    """
    phi = phis[j]
    t0 = t[i]
    T = t[i + 1] - t0
    Oa = sample_rate(phis[j - 1], t0 - t[i - 1], phi, T) if j > 0 else sample_rate(None, None, phi, T)
    if j + 1 < len(phis):
        Ob = sample_rate(phi, T, phis[j + 1], t[i + 2] - t[i + 1])
    else:
        Ob = sample_rate(phi, T, None, None)
    A = qs[j]
    a, psi = squad_points(A, qs[j + 1], phi, T, Oa, Ob, FloatOps)
    return SquadSegment(t0, T, squad_record(A, phi, a, psi, FloatOps))


class SquadSegment:
    """squad on one interval on Python floats: ``seg(t) -> (q, w)`` tuples (:func:`squad_eval`)."""

    __slots__ = ("T", "ambiguous", "rec", "t0")

    def __init__(self, t0, T, rec):
        self.t0, self.T, self.rec = t0, T, rec
        self.ambiguous = False

    def __call__(self, t):
        T = self.T
        return squad_eval(*self.rec, (float(t) - self.t0) / T, T, FloatOps)

    def coefficients(self):
        """Every float the segment evaluates (for a finiteness check): its column of the
        form's table, in the table's order."""
        th1, th2, A, Ae1, P, phi = self.rec
        return [self.t0, self.T, th1, th2, *A, *Ae1, *P, *phi]

    def kernel_spec(self):
        """``(key, column, make_formula)`` for :func:`attitude_fmu._kernels.one`."""
        return ("squad",), self.coefficients(), lambda: _Squad.formula
