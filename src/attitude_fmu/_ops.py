"""The two backends of the interpolation kernels: primitives only, never formulas.

Every interpolation formula (branches, fits, timings, form coefficients and
their evaluation, squad, coasting) is written once, in
:mod:`attitude_fmu.interpolation`, as straight-line arithmetic on 4-tuples
(quaternions ``(x, y, z, w)``, scalar last) and 3-tuples (vectors) of
*components*. A component is

* a Python float on the per-step path (:data:`FloatOps`: the FMU's
  ``do_step``, where numpy on 4-element arrays costs ~100 us a call), or
* a numpy array over intervals or queries on the batch path
  (:data:`ArrayOps`), or
* a traced symbol (:class:`attitude_fmu._kernels.SymOps`, the same
  primitives recording each operation), from which a batch evaluation is
  compiled into one fused C loop.

The formulas use ``+ - * /``, the quaternion products of
:mod:`attitude_fmu._scalar` (which are plain arithmetic and so serve both)
and the handful of primitives below, each of which exists once per
backend: elementary functions, a select, Horner sums (the one loop whose
batch form must run in place), the quaternion exponential and logarithm
(delegated to :mod:`attitude_fmu._scalar` and :mod:`attitude_fmu.quaternion`).
"""

from __future__ import annotations

import math

import numpy as np

from . import _scalar as S
from . import quaternion as Q


class FloatOps:
    """Primitives on Python floats (the per-step path)."""

    sqrt = staticmethod(math.sqrt)
    sin = staticmethod(math.sin)
    cos = staticmethod(math.cos)
    atan2 = staticmethod(math.atan2)
    fabs = staticmethod(abs)
    qexp = staticmethod(S.qexp)
    qlog = staticmethod(S.qlog)

    @staticmethod
    def select(c, a, b):
        """``a`` where ``c`` else ``b`` (both already evaluated)."""
        return a if c else b

    @staticmethod
    def cos_sin(a):
        """``cos(a)``, ``sin(a)``."""
        return math.cos(a), math.sin(a)

    @staticmethod
    def any(c):
        return bool(c)

    @staticmethod
    def all(c):
        return bool(c)

    @staticmethod
    def round(x):
        return float(round(x))

    @staticmethod
    def value(f, u):
        """A user callable's value at ``u``, as a component."""
        return float(f(u))

    @staticmethod
    def maximum(a, b):
        return a if a >= b else b

    @staticmethod
    def zeros_like(x):
        return 0.0

    @staticmethod
    def horner(C, u):
        """Value at ``u`` of the polynomial with coefficient rows ``C`` (ascending powers).

        ``C``: a sequence of n rows of 3 or 4 floats; returns a tuple.
        """
        if len(C[0]) == 3:
            ax, ay, az = C[-1]
            for k in range(len(C) - 2, -1, -1):
                cx, cy, cz = C[k]
                ax = ax * u + cx
                ay = ay * u + cy
                az = az * u + cz
            return ax, ay, az
        ax, ay, az, aw = C[-1]
        for k in range(len(C) - 2, -1, -1):
            cx, cy, cz, cw = C[k]
            ax = ax * u + cx
            ay = ay * u + cy
            az = az * u + cz
            aw = aw * u + cw
        return ax, ay, az, aw

    @staticmethod
    def horner_d(C, u):
        """Value and u-derivative at ``u`` of the quaternion polynomial rows ``C`` (ascending powers)."""
        ax, ay, az, aw = C[-1]
        if len(C) == 1:
            return (ax, ay, az, aw), (0.0, 0.0, 0.0, 0.0)
        # the first step written out (as on arrays): d = C[n-1], a = C[n-1] u + C[n-2]
        dx, dy, dz, dw = ax, ay, az, aw
        cx, cy, cz, cw = C[-2]
        ax, ay, az, aw = ax * u + cx, ay * u + cy, az * u + cz, aw * u + cw
        for k in range(len(C) - 3, -1, -1):
            cx, cy, cz, cw = C[k]
            dx = dx * u + ax
            dy = dy * u + ay
            dz = dz * u + az
            dw = dw * u + aw
            ax = ax * u + cx
            ay = ay * u + cy
            az = az * u + cz
            aw = aw * u + cw
        return (ax, ay, az, aw), (dx, dy, dz, dw)

    @staticmethod
    def few(c):
        """Indices of the True entries of ``c`` when they are at most half (an iteration then goes
        on with those only); None when not worth it, always on floats."""
        return None

    @staticmethod
    def take(x, k):
        """``x`` at indices ``k`` (a float is the same everywhere)."""
        return x

    @staticmethod
    def put(x, k, part):
        """``x`` with ``part`` at indices ``k``."""
        return part

    @staticmethod
    def floor(x):
        return math.floor(x)


class ArrayOps:
    """Primitives on numpy arrays (the batch path); Horner sums run in place."""

    sqrt = staticmethod(np.sqrt)
    sin = staticmethod(np.sin)
    cos = staticmethod(np.cos)
    atan2 = staticmethod(np.arctan2)
    fabs = staticmethod(np.abs)
    round = staticmethod(np.round)
    select = staticmethod(np.where)
    maximum = staticmethod(np.maximum)
    zeros_like = staticmethod(np.zeros_like)

    @staticmethod
    def any(c):
        return bool(np.any(c))

    @staticmethod
    def all(c):
        return bool(np.all(c))

    @staticmethod
    def cos_sin(a):
        """``cos(a)``, ``sin(a)`` from one ``tan(a/2)`` (one libm call where two cost ~30 %
        more): ``c = (1 - t)(1 + t) / (1 + t^2)``, ``s = 2 t / (1 + t^2)``; within a few ulps
        of 1 of ``np.cos``/``np.sin`` in absolute terms for any ``a`` (``|t|`` near the pole
        at ``a = pi`` stays below ~1e16, so ``t^2`` never overflows)."""
        t = np.tan(0.5 * a)
        r = t * t
        r += 1.0
        np.reciprocal(r, out=r)
        c = 1.0 - t
        c *= 1.0 + t
        c *= r
        t *= r
        t *= 2.0
        return c, t

    @staticmethod
    def value(f, u):
        """A user callable's value at ``u``, as a component."""
        return np.asarray(f(u), dtype=float) * np.ones_like(u)

    @staticmethod
    def qexp(v):
        """:func:`attitude_fmu.quaternion.exp` on components (the same series below 1e-4)."""
        x, y, z = v
        a = np.sqrt(x * x + y * y + z * z)
        s = Q._sinc(a)
        return x * s, y * s, z * s, np.cos(a)

    @staticmethod
    def qlog(q):
        """:func:`attitude_fmu.quaternion.log` on components."""
        v = Q.log(np.stack(np.broadcast_arrays(*q), axis=-1))
        return v[..., 0], v[..., 1], v[..., 2]

    @staticmethod
    def rows(G, start, n, c):
        """Rows ``n`` x ``c`` of a table ``G`` (F, B) from row ``start``: the horner layout (n, c, B)."""
        return G[start : start + n * c].reshape((n, c) + G.shape[1:])

    @staticmethod
    def horner(C, u):
        """Value at ``u`` (B,) of the polynomials ``C`` (n, c, B), ascending powers: (c, B)."""
        acc = C[-1].copy()
        for k in range(C.shape[0] - 2, -1, -1):
            acc *= u
            acc += C[k]
        return acc

    @staticmethod
    def horner_d(C, u):
        """Value and u-derivative at ``u`` (B,) of ``C`` (n, c, B): two (c, B) arrays."""
        n = C.shape[0]
        if n == 1:
            return C[0].copy(), np.zeros_like(C[0])
        # the first step written out: d = C[n-1], acc = C[n-1] u + C[n-2]
        d = C[-1].copy()
        acc = C[-1] * u
        acc += C[-2]
        for k in range(n - 3, -1, -1):
            d *= u
            d += acc
            acc *= u
            acc += C[k]
        return acc, d

    @staticmethod
    def few(c):
        """Indices of the True entries of ``c`` when they are at most half (an iteration then goes
        on with those only); None when not worth it."""
        c = np.asarray(c)
        if c.ndim != 1 or 2 * np.count_nonzero(c) > c.size:
            return None
        return np.flatnonzero(c)

    @staticmethod
    def take(x, k):
        """``x`` at indices ``k`` (a float is the same everywhere)."""
        return x[k] if np.ndim(x) else x

    @staticmethod
    def put(x, k, part):
        """A copy of ``x`` with ``part`` at indices ``k``."""
        x = np.array(x)
        x[k] = part
        return x

    floor = staticmethod(np.floor)
