"""The polynomial form ``q = A exp(f phi/2) p/|p|``: its coefficients and its one evaluator.

On interval ``i`` (normalized time ``u = (t - t_i) / T``)

.. math::

    q(u) = A \\otimes \\exp(f(u)\\,\\varphi/2) \\otimes \\frac{p(u)}{|p(u)|},
    \\qquad
    w(u) = \\frac{f'(u)\\,\\mathrm{vec}(p^* [\\varphi, 0]\\, p)
                  + 2\\,\\mathrm{vec}(p^* p')}{|p|^2\\,T}

``A (x) p``, ``A (x) [e, 0] (x) p`` (``e = phi/|phi|``) and
``vec(p* [phi, 0] p)`` are polynomials in ``u``: :func:`form_coeffs` computes
them once per interval, :func:`form_eval` evaluates them (Horner sums and one
``sin``/``cos``). Both are written once on components
(:mod:`attitude_fmu._ops`): the batch :class:`_Form` runs them over arrays of
intervals and queries, :class:`FormSegment` over the floats of one interval.
"""

from __future__ import annotations

import numpy as np

from .. import _scalar as S
from .._ops import ArrayOps, FloatOps

_ONE = (0.0, 0.0, 0.0, 1.0)


def form_coeffs(A, phi, p, ops):
    """Coefficients ``(PA, PB, theta, V1)`` of the form (ascending powers of ``u``).

    Parameters
    ----------
    A : 4 components or None
        Start attitude (None: the identity, the design's verbatim polynomial).
    phi : 3 components
        Rotation vector (rad).
    p : list of n 4-component rows
        The polynomial, ascending powers.
    ops : FloatOps or ArrayOps

    Returns
    -------
    PA : list of n rows ``A (x) p_k``
    PB : list of n rows ``A (x) [e, 0] (x) p_k``, or None where ``phi = 0`` everywhere
    theta : component, ``|phi| / 2`` (0.0 with ``PB`` None)
    V1 : list of 2n-1 3-component rows of ``vec(p* [phi, 0] p)``, or None with ``PB``
    """
    th = 0.5 * ops.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    PA = list(p) if A is None else [S.qmul(A, pk) for pk in p]
    if not ops.any(th > 0.0):
        return PA, None, 0.0, None
    den = ops.select(th > 0.0, 2.0 * th, 1.0)
    B = S.qmul(_ONE if A is None else A, (phi[0] / den, phi[1] / den, phi[2] / den, 0.0))
    PB = [S.qmul(B, pk) for pk in p]
    ph4 = (phi[0], phi[1], phi[2], 0.0)
    bq = [S.qmul(ph4, pk) for pk in p]
    ac = [S.qconj(pk) for pk in p]
    n = len(p)
    V1 = [None] * (2 * n - 1)
    for i in range(n):
        for j in range(n):
            m = S.qmul(ac[i], bq[j])
            r = V1[i + j]
            V1[i + j] = m[:3] if r is None else (r[0] + m[0], r[1] + m[1], r[2] + m[2])
    return PA, PB, th, V1


def poly_d(F, u):
    """Value and derivative at ``u`` of the time polynomial ``F`` (descending powers)."""
    v = d = 0.0
    for a in F:
        d = d * u + v
        v = v * u + a
    return v, d


def form_eval(PA, PB, theta, V1, timing, normalize, u, T, ops):
    """Attitude and body rate of the form at ``u`` (interval length ``T``, s).

    ``PA``, ``PB``, ``V1`` in the backend's layout (``ops.horner``): rows of
    floats (:class:`FormSegment`), or arrays (n, c, B) gathered for the
    queries. ``timing``: None for ``f(u) = u``, ``("poly", F)`` with ``F``
    descending components, or ``("call", f, df)``. Returns 4 and 3
    components.
    """
    (ax, ay, az, aw), (dx, dy, dz, dw) = ops.horner_d(PA, u)
    n2 = ax * ax + ay * ay + az * az + aw * aw
    # 2 vec(pa* pa') = 2 (aw da_v - dw a_v - a_v x da_v)
    wx = 2.0 * (aw * dx - dw * ax - (ay * dz - az * dy))
    wy = 2.0 * (aw * dy - dw * ay - (az * dx - ax * dz))
    wz = 2.0 * (aw * dz - dw * az - (ax * dy - ay * dx))
    if PB is not None:
        vx, vy, vz = ops.horner(V1, u)
        if timing is None:
            g = u
            wx, wy, wz = wx + vx, wy + vy, wz + vz
        else:
            if timing[0] == "poly":
                g, gd = poly_d(timing[1], u)
            else:
                g = ops.value(timing[1], u)
                gd = ops.value(timing[2], u)
            wx, wy, wz = wx + gd * vx, wy + gd * vy, wz + gd * vz
        ang = theta * g
        c, s = ops.cos_sin(ang)
        bx, by, bz, bw = ops.horner(PB, u)
        ax, ay, az, aw = c * ax + s * bx, c * ay + s * by, c * az + s * bz, c * aw + s * bw
    if normalize:
        r = ops.sqrt(n2)
        ax, ay, az, aw = ax / r, ay / r, az / r, aw / r
    den = n2 * T
    return (ax, ay, az, aw), (wx / den, wy / den, wz / den)


def stack(rows, K):
    """Rows of components (floats or (K,) arrays) as one array (n, c, K)."""
    return np.array([[np.broadcast_to(c, (K,)) for c in row] for row in rows])


class _FormShape:
    """What the layout of a form's table column and its evaluation depend on.

    ``n`` polynomial rows, ``pb`` (the rotation part is there), ``tim_rows``
    (which timing coefficients are per interval, in the table; None: none),
    ``timing`` (the constants of the others) and ``normalize``.
    """

    def __init__(self, n, pb, tim_rows, timing, normalize):
        self._n, self._pb, self._tim_rows = n, pb, tim_rows
        self.timing, self.normalize = timing, normalize

    def _split(self, G, ops=ArrayOps):
        """(t0, T, PA, theta, PB, V1, timing) of a gathered table (F, B) or column, in ``ops``' layout."""
        n = self._n
        PA = ops.rows(G, 2, n, 4)
        o = 2 + 4 * n
        theta = PB = V1 = None
        if self._pb:
            theta = G[o]
            PB = ops.rows(G, o + 1, n, 4)
            o += 1 + 4 * n
            V1 = ops.rows(G, o, 2 * n - 1, 3)
            o += 3 * (2 * n - 1)
        tim = self.timing
        if self._tim_rows is not None:
            F, j = [], o
            for f, per in zip(tim[1], self._tim_rows):
                if per:
                    F.append(G[j])
                    j += 1
                else:
                    F.append(f)
            tim = ("poly", tuple(F))
        return G[0], G[1], PA, theta, PB, V1, tim

    def formula(self, G, tq, ops):
        """One query's ``(q, 1, w, 1)`` from its interval's table column ``G`` (components) and
        time ``tq``: the one evaluation, on arrays of queries here and traced into a fused
        kernel by :mod:`attitude_fmu._kernels` (``timing=("call", ...)`` is not traceable)."""
        t0, T, PA, theta, PB, V1, tim = self._split(G, ops)
        q, w = form_eval(PA, PB, theta, V1, tim, self.normalize, (tq - t0) / T, T, ops)
        return q, 1.0, w, 1.0


class _Form(_FormShape):
    """The form over K intervals: :func:`form_coeffs` on arrays.

    ``A`` (4 components or None), ``phi`` (3), ``p`` (rows of 4), each
    component a float or a (K,) array; ``timing`` as for :func:`form_eval`
    (``F`` components floats or (K,) arrays). Everything an evaluation reads
    is one table (F, K), so a block of queries gathers its intervals' data
    with one ``take``.
    """

    def __init__(self, t0, T, A, phi, p, normalize=True, timing=None):
        K = len(T)
        PA, PB, th, V1 = form_coeffs(A, phi, p, ArrayOps)
        n = len(PA)
        rows = [
            np.asarray(t0, dtype=float)[None],
            np.asarray(T, dtype=float)[None],
            stack(PA, K).reshape(4 * n, K),
        ]
        self._pb = PB is not None
        if self._pb:
            rows += [
                np.broadcast_to(th, (K,))[None],
                stack(PB, K).reshape(4 * n, K),
                stack(V1, K).reshape(3 * (2 * n - 1), K),
            ]
        # per-interval time-polynomial coefficients join the table; constants stay floats
        self._tim_rows = None
        if timing is not None and timing[0] == "poly":
            self._tim_rows = [np.ndim(f) != 0 for f in timing[1]]
            rows += [np.asarray(f, dtype=float)[None] for f in timing[1] if np.ndim(f) != 0]
        self._G = np.ascontiguousarray(np.concatenate(rows, axis=0))
        super().__init__(n, self._pb, self._tim_rows, timing, normalize)

    def segment(self, i):
        t0, T, PA, theta, PB, V1, tim = self._split(self._G[:, i : i + 1])

        def rows(C):
            return None if C is None else tuple(tuple(r) for r in C[..., 0].tolist())

        if tim is not None and tim[0] == "poly":
            tim = ("poly", tuple(float(np.ravel(f)[0]) for f in tim[1]))
        return FormSegment(
            float(t0[0]),
            float(T[0]),
            rows(PA),
            rows(PB),
            0.0 if theta is None else float(theta[0]),
            rows(V1),
            tim,
            self.normalize,
        )


class FormSegment:
    """One interval of the form on Python floats: ``seg(t) -> (q, w)`` tuples.

    :func:`form_eval` with :class:`~attitude_fmu._ops.FloatOps`. Valid for any
    ``t``; meant for ``t`` in the interval it was made for.
    """

    __slots__ = ("T", "ambiguous", "normalize", "pa", "pb", "t0", "theta", "timing", "v1")

    def __init__(self, t0, T, pa, pb, theta, v1, timing, normalize):
        self.t0, self.T, self.pa, self.pb, self.theta = t0, T, pa, pb, theta
        self.v1, self.timing, self.normalize = v1, timing, normalize
        self.ambiguous = False

    @classmethod
    def build(cls, t0, T, A, phi, p, timing=None, normalize=True):
        """The segment of the form with ``A``, ``phi``, ``p`` (floats), via :func:`form_coeffs`."""
        PA, PB, th, V1 = form_coeffs(A, phi, p, FloatOps)
        return cls(
            t0,
            T,
            tuple(PA),
            None if PB is None else tuple(PB),
            th,
            None if V1 is None else tuple(V1),
            timing,
            normalize,
        )

    def __call__(self, t):
        T = self.T
        return form_eval(
            self.pa,
            self.pb,
            self.theta,
            self.v1,
            self.timing,
            self.normalize,
            (float(t) - self.t0) / T,
            T,
            FloatOps,
        )

    def coefficients(self):
        """Every float the segment evaluates (for a finiteness check): its column of the
        table of a form of its shape, in the table's order (every timing coefficient in it)."""
        out = [self.t0, self.T]
        for r in self.pa:
            out.extend(r)
        if self.pb is not None:
            out.append(self.theta)
            for rows in (self.pb, self.v1):
                for r in rows:
                    out.extend(r)
        if self.timing is not None and self.timing[0] == "poly":
            out.extend(self.timing[1])
        return out

    def kernel_spec(self):
        """``(key, column, make_formula)`` for :func:`attitude_fmu._kernels.one`: this
        segment's column (:meth:`coefficients`) and the formula of a form of its shape;
        None for a timing given as callables (not traceable)."""
        tim = self.timing
        if tim is not None and tim[0] != "poly":
            return None
        n, pb = len(self.pa), self.pb is not None
        tim_rows = None if tim is None else (True,) * len(tim[1])
        col = self.coefficients()
        nz = self.normalize
        return ("form", n, pb, tim_rows, nz), col, lambda: _FormShape(n, pb, tim_rows, tim, nz).formula
