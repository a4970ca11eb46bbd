"""The two-sided exponential base of the rate-using methods: solving for its two rates.

On an interval ``[t_i, t_i+1]`` (``T = t_i+1 - t_i``, ``u = (t - t_i)/T``) the
base motion is

    q_b(u) = exp(u a T/2) (x) q_i (x) exp(u b T/2) = q_i (x) exp(u x/2) (x) exp(u y/2)

with ``a`` a constant rate in reference axes, ``b`` a constant rate in body
axes, and, in the body axes of ``q_i`` and scaled by ``T``, ``x = T R_i^T a``
and ``y = T b`` (rad). Torque-free axisymmetric motion (spin about the
symmetry axis while it cones about the angular momentum), constant spin and
Earth rotation are of this form exactly. Its body rate is
``w_b(u) T = R(exp(u y/2))^T x + y``, so the end rates give
``x + y = W0`` and ``R(d)^T x + y = W1`` (``W = T w``, ``d = q_i* (x) q_i+1``)
and hence ``(I - R(d)^T) x = W0 - W1``: ``x`` is fixed up to the axis ``e``
of ``d``, ``x = x_p + s e`` with

    x_p = D/2 - cot(theta)/2 e x D,      D = the part of W0 - W1 normal to e,

``theta`` the half angle of ``d``. The attitude condition
``exp(x/2) exp(y/2) = d`` fixes ``s``: it is solved by Gauss-Newton, with
the exact derivative, on the vector part of ``exp(y/2)* exp(x/2)* d`` (a
zero-residual problem for motion of the base's form, so the iteration
converges quadratically to rounding), started from the ``s`` of a third-order
model of the condition where the rates are small (:func:`_start`; one or two
steps then reach rounding) and from ``s = 0`` (the smallest ``a``)
elsewhere. The residual is close to periodic in ``s`` for large ``s``
(period ~ 2 pi), so when the first root leaves a large residual on data of the
base's form (rate change normal to ``e``, rates of one norm) the iteration
is restarted a few half-periods away and the smallest exact root is kept;
off that form and beyond the pi/T rule, a root one or two half-periods away
replaces the first only when it halves the residual. :func:`choose` then
keeps the base or falls back (mean rotation, verbatim form). See
docs/interpolation.md for the derivation and its degenerate cases.

Every formula here is written once, on tuples of *components* (floats on
the per-step path, numpy arrays over intervals on the batch path) with the
primitives of an ``ops`` backend (:mod:`attitude_fmu._ops`): the batch
:class:`TwoSidedForm` and the per-step :class:`TwoSidedSegment` (built by
:func:`._fits.two_sided_interval`, the batch and float hermite alike) run the
same :func:`choose`, :func:`residual_nodes`, :func:`form_constants` and
:func:`combine`.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .. import _scalar as S
from .._ops import ArrayOps, FloatOps

__all__ = ["solve", "choose", "bases", "residuals", "misfit", "TwoSidedForm", "TwoSidedSegment"]

#: Below this norm of vec(d) the axis of the relative attitude is rounding
#: noise: the base is not solved there (the caller falls back).
_AXIS_MIN = 1e-6

#: Largest number of Gauss-Newton iterations per start (quadratic convergence:
#: 4-6 suffice in the basin; the clipped steps of a far start need more).
_ITERATIONS = 24

#: A start's step is clipped to this (rad): a trust region that keeps the
#: iteration in the basin it started in.
_MAX_STEP = 1.0

#: Below this squared residual (|vec(err)| ~ 3e-13 rad) a Gauss-Newton step takes the slope
#: of the step before (one slope fewer per solve; the root is unchanged).
_STALE = 1e-25

#: A root whose residual |vec(err)| (about half the attitude miss, rad) is
#: below this counts as exact.
EXACT = 1e-9

#: Restart the iteration away from s = 0 when the first root leaves a
#: residual above this (rad): a root a few periods away may be exact.
RESTART = 1e-3

#: The two-sided base is refuted where the end rate it reaches misses the
#: sample's by more than this multiple of the mean rotation's average miss.
REFUTE = 1.0

#: A base that reaches ``-d`` (the other sign of the next sample) is used
#: only when it misses ``d`` by less than this residual (about half the
#: angle, rad): only then does it tell the sign better than the chain does.
FLIP_TRUST = 0.05

#: A split with ``|x| + |y|`` above this multiple of ``|W0| + |W1|`` (the
#: reference and body rates nearly cancelling: what noise or motion off the
#: base's form makes of the split at small steps) is replaced by ``s = 0``.
SPLIT_MAX = 4.0

#: The mean rotation is no base where it misses the end rates by more than
#: this on average (rad): the verbatim form is used there.
MEAN_MISS_MAX = 1.0

#: :func:`bases` solves fewer intervals than this one by one on floats.
_FLOAT_BELOW = 24

#: :func:`bases` solves the intervals in chunks of this many on arrays.
_CHUNK = 16384

#: Offsets of the restarts (rad, half-periods of the residual in s).
_RESTARTS = tuple(k * math.pi for k in (1, -1, 2, -2, 3, -3, 4, -4, 6, -6))


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _exph(v, ops):
    """``exp(v/2)``: the rotation by |v| about v, as a quaternion of components."""
    return ops.qexp((0.5 * v[0], 0.5 * v[1], 0.5 * v[2]))


def _residual(d, xp, e, W0, s, ops):
    """``r = exp(y/2)* exp(x/2)* d`` at ``x = xp + s e``, ``y = W0 - x``; and ``x``, ``y``,
    ``f = exp(x/2) exp(y/2)``, ``exp(x/2)`` and ``exp(y/2)``."""
    x0, x1, x2 = x = (xp[0] + s * e[0], xp[1] + s * e[1], xp[2] + s * e[2])
    y0, y1, y2 = y = (W0[0] - x0, W0[1] - x1, W0[2] - x2)
    qexp = ops.qexp
    Ex = qexp((0.5 * x0, 0.5 * x1, 0.5 * x2))
    Ey = qexp((0.5 * y0, 0.5 * y1, 0.5 * y2))
    f = S.qmul(Ex, Ey)
    return S.qmul((-f[0], -f[1], -f[2], f[3]), d), x, y, f, Ex, Ey


def _jr(v, Ev, e, ops):
    """``Jr(v) e``: the right Jacobian of the rotation vector ``v`` applied to ``e``.

    ``d exp(v/2) = exp(v/2) (x) [Jr(v) dv / 2, 0]`` with
    ``Jr(v) = I - (1 - cos n)/n^2 [v]x + (n - sin n)/n^3 [v]x^2``, ``n = |v|``;
    the two coefficients from ``Ev = exp(v/2) = (sin(n/2) v/n, cos(n/2))`` (no
    trigonometric call): ``1 - cos n = 2 |vec Ev|^2`` and
    ``n sin n = 2 cos(n/2) (vec Ev . v)``.
    """
    v0, v1, v2 = v
    e0, e1, e2 = e
    E0, E1, E2, E3 = Ev
    n2 = v0 * v0 + v1 * v1 + v2 * v2
    small = n2 < 1e-6  # n < 1e-3: the series
    select = ops.select
    nn = select(small, 1.0, n2)
    c1 = 2.0 * (E0 * E0 + E1 * E1 + E2 * E2) / nn
    c2 = (n2 - 2.0 * E3 * (E0 * v0 + E1 * v1 + E2 * v2)) / (nn * nn)
    if ops.any(small):
        c1 = select(small, 0.5 - n2 / 24.0, c1)
        c2 = select(small, 1.0 / 6.0 - n2 / 120.0, c2)
    # v x e and v x (v x e)
    a0, a1, a2 = v1 * e2 - v2 * e1, v2 * e0 - v0 * e2, v0 * e1 - v1 * e0
    b0, b1, b2 = v1 * a2 - v2 * a1, v2 * a0 - v0 * a2, v0 * a1 - v1 * a0
    return (e0 - c1 * a0 + c2 * b0, e1 - c1 * a1 + c2 * b1, e2 - c1 * a2 + c2 * b2)


def _slope(x, y, Ex, Ey, e, ops):
    """``g`` with ``dr/ds = 1/2 [g, 0] (x) r`` for the residual of :func:`_residual`:
    ``g = Jr(y) e - R(exp(y/2))^T Jr(x) e``."""
    j0, j1, j2 = _jr(y, Ey, e, ops)
    r0, r1, r2 = S.rotate((-Ey[0], -Ey[1], -Ey[2], Ey[3]), _jr(x, Ex, e, ops))
    return (j0 - r0, j1 - r1, j2 - r2)


def _gauss_newton(d, xp, e, W0, s, ops, iterations=_ITERATIONS, state=None):
    """Iterate on ``s`` from ``s``; returns ``s``, the residual ``|vec(err)|``, whether err ~ -1,
    and ``f = exp(x/2) exp(y/2)``, ``exp(y/2)``, ``err = f* d``, ``x`` and ``y`` at the final ``s``.

    Gauss-Newton with the exact derivative, so that it converges to rounding
    also where the residual is not zero (data off the base's form). Each
    interval stops on its own (floats and arrays take the same steps): at a
    residual at rounding, a step below 1e-13 (1 + |s|), or a step below
    1e-9 (1 + |s|) that no longer lowers the residual. In batch, once at
    most half of the intervals iterate, the iteration goes on with those only
    (``state``: their residual of :func:`_residual` at ``s``). The masks are combined
    with ``&`` (bools on floats, bool arrays in batch).
    """
    live = True
    select = ops.select
    fabs = ops.fabs
    r, x, y, f, Ex, Ey = _residual(d, xp, e, W0, s, ops) if state is None else state
    g = None
    for it in range(iterations):
        # the nearest of +-err: the sign of its scalar part (both signs are the same attitude)
        r0, r1, r2, r3 = r
        sg = select(r3 < 0.0, -1.0, 1.0)
        rv0, rv1, rv2 = r0 * sg, r1 * sg, r2 * sg
        rr = rv0 * rv0 + rv1 * rv1 + rv2 * rv2
        live = live & (rr > 1e-32)
        if not ops.any(live):
            break  # rr is |vec(err)|^2 at the final s
        keep = ops.few(live)
        if keep is not None:
            # the rest on the live intervals only; the others are final
            def sub(c, k=keep):
                return tuple(ops.take(v, k) for v in c)

            part = _gauss_newton(
                *(sub(c) for c in (d, xp, e, W0)),
                ops.take(s, keep),
                ops,
                iterations - it,
                tuple(sub(c) for c in (r, x, y, f, Ex, Ey)),
            )
            res = ops.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            out = [ops.put(a, keep, b) for a, b in zip((s, res, r3 < 0.0), part[:3])]
            for fa, pa in zip((f, Ey, r, x, y), part[3:]):
                out.append(tuple(ops.put(a, keep, b) for a, b in zip(fa, pa)))
            return tuple(out)
        # the slope where it was last taken while the residual is at rounding (the last step of a
        # zero-residual solve: the root is where r = 0 with any slope; the slope moves by
        # ~|step| |dJ/ds| / |J| since, so the root moves by less than rounding)
        if g is None or ops.any(live & (rr >= _STALE)):
            g0, g1, g2 = g = _slope(x, y, Ex, Ey, e, ops)
        # J = vec(1/2 [g, 0] (x) r) * sg = 1/2 (r_w g + g x r_v) * sg
        rw = r3 * sg
        J0 = 0.5 * (rw * g0 + (g1 * rv2 - g2 * rv1))
        J1 = 0.5 * (rw * g1 + (g2 * rv0 - g0 * rv2))
        J2 = 0.5 * (rw * g2 + (g0 * rv1 - g1 * rv0))
        JJ = J0 * J0 + J1 * J1 + J2 * J2
        # |J| at rounding: every s is the same motion; keep it
        ok = live & (JJ > 1e-28)
        step = select(ok, -(J0 * rv0 + J1 * rv1 + J2 * rv2) / select(ok, JJ, 1.0), 0.0)
        step = select(step > _MAX_STEP, _MAX_STEP, select(step < -_MAX_STEP, -_MAX_STEP, step))
        s = s + step
        r, x, y, f, Ex, Ey = _residual(d, xp, e, W0, s, ops)
        rr2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
        astep = fabs(step)
        tol = 1.0 + fabs(s)
        stalled = (astep <= 1e-9 * tol) & (rr2 >= rr)
        live = select(stalled, False, live & (astep > 1e-13 * tol))
    else:
        rr = rr2
    return s, ops.sqrt(rr), r[3] < 0.0, f, Ey, r, x, y


def _start(d, sn, e, xp, W0, nw, solved, ops):
    """The start of the Gauss-Newton iteration: ``s`` of the third-order model of the attitude
    condition (0 where the model does not hold).

    With ``x = xp + s e``, ``y = W0 - x``, the rotation vector of ``exp(x/2) exp(y/2)`` is
    (Baker-Campbell-Hausdorff) ``W0 + x x W0 / 2 + (2x - W0) x (x x W0) / 12 + O(|W|^4)``;
    matching it to ``Z = 2 theta e`` (``d``'s) is a quadratic ``F0 + s F1 + s^2 F2 = 0``
    in ``s``, solved by least squares and one Newton step. Its error in ``s`` is
    ~|W|^2 relative (3e-5 at 0.013 rad per step), so the iteration then converges in
    one step where it took two from ``s = 0``. Used where the rates are small
    (``|W0| + |W1| < 1`` rad), the model's ``s`` is well conditioned and no larger than
    the rates; elsewhere (and for constant spin, where every ``s`` is the same motion)
    the smallest split ``s = 0``.
    """
    select = ops.select
    e0, e1, e2 = e
    w0, w1, w2 = W0
    p0, p1, p2 = xp
    z = 2.0 * ops.atan2(sn, d[3])
    # P = xp x W0, Q = e x W0, U = 2 xp - W0
    P0, P1, P2 = p1 * w2 - p2 * w1, p2 * w0 - p0 * w2, p0 * w1 - p1 * w0
    Q0, Q1, Q2 = e1 * w2 - e2 * w1, e2 * w0 - e0 * w2, e0 * w1 - e1 * w0
    U0, U1, U2 = 2.0 * p0 - w0, 2.0 * p1 - w1, 2.0 * p2 - w2
    # F0 = W0 - Z + P/2 + U x P / 12
    a0 = w0 - z * e0 + 0.5 * P0 + (U1 * P2 - U2 * P1) / 12.0
    a1 = w1 - z * e1 + 0.5 * P1 + (U2 * P0 - U0 * P2) / 12.0
    a2 = w2 - z * e2 + 0.5 * P2 + (U0 * P1 - U1 * P0) / 12.0
    # F1 = Q/2 + (U x Q + 2 e x P) / 12
    b0 = 0.5 * Q0 + ((U1 * Q2 - U2 * Q1) + 2.0 * (e1 * P2 - e2 * P1)) / 12.0
    b1 = 0.5 * Q1 + ((U2 * Q0 - U0 * Q2) + 2.0 * (e2 * P0 - e0 * P2)) / 12.0
    b2 = 0.5 * Q2 + ((U0 * Q1 - U1 * Q0) + 2.0 * (e0 * P1 - e1 * P0)) / 12.0
    # F2 = e x Q / 6
    c0, c1, c2 = (e1 * Q2 - e2 * Q1) / 6.0, (e2 * Q0 - e0 * Q2) / 6.0, (e0 * Q1 - e1 * Q0) / 6.0
    bb = b0 * b0 + b1 * b1 + b2 * b2
    nw2 = nw * nw
    ok = solved & (nw < 1.0) & (bb > 1e-16 * nw2 * nw2)
    s = -(a0 * b0 + a1 * b1 + a2 * b2) / select(ok, bb, 1.0)
    # one Newton step on the quadratic
    g0, g1, g2 = a0 + s * (b0 + s * c0), a1 + s * (b1 + s * c1), a2 + s * (b2 + s * c2)
    h0, h1, h2 = b0 + 2.0 * s * c0, b1 + 2.0 * s * c1, b2 + 2.0 * s * c2
    hh = h0 * h0 + h1 * h1 + h2 * h2
    ok = ok & (hh > 0.25 * bb)
    s = s - (g0 * h0 + g1 * h1 + g2 * h2) / select(ok, hh, 1.0)
    return select(ok & (ops.fabs(s) <= nw), s, 0.0)


def _split(xp, e, W0, s, ops):
    """``|x| + |y|`` of the split at ``s`` (:func:`_split_of` of its ``x``, ``y``)."""
    x = (xp[0] + s * e[0], xp[1] + s * e[1], xp[2] + s * e[2])
    return _split_of(x, (W0[0] - x[0], W0[1] - x[1], W0[2] - x[2]), ops)


def _split_of(x, y, ops):
    """``|x| + |y|``: how far the reference and body rates of a split are apart."""
    return _norm(x, ops) + _norm(y, ops)


def solve(d, W0, W1, ops=FloatOps):
    """The two rates of the two-sided base on one interval (or on arrays of intervals).

    Parameters
    ----------
    d : 4 components
        ``q_i* (x) q_i+1`` (unit, on the sign chain of the samples).
    W0, W1 : 3 components each
        ``T w_i`` and ``T w_i+1`` (rad; body rates times the interval).
    ops : FloatOps or ArrayOps
        The backend of the components.

    Returns
    -------
    x, y : 3 components each
        ``T R_i^T a`` and ``T b`` (rad, body axes of ``q_i``):
        ``q_b(u) = q_i exp(u x/2) exp(u y/2)``.
    res : component
        ``|vec(exp(y/2)* exp(x/2)* d)|``: about half the angle (rad) by which
        the base misses ``q_i+1``; 0 to rounding for motion of the base's form.
    flip : component of bool
        True where the base reaches ``-d`` rather than ``d`` (the same
        attitude, the other sign: the sample chain disagrees with the base).
    solved : component of bool
        False where the relative attitude is within rounding of a whole
        number of turns (its axis is noise): ``x = 0``, ``y = W0`` there and
        the caller should use another base.
    """
    return _solve(d, W0, W1, ops)[:5]


def _solve(d, W0, W1, ops=FloatOps):
    """:func:`solve`, and ``f = exp(x/2) exp(y/2)``, ``exp(y/2)`` and the residual ``f* d`` of
    its base."""
    vx, vy, vz, c = d
    sn = ops.sqrt(vx * vx + vy * vy + vz * vz)
    solved = sn > _AXIS_MIN
    select = ops.select
    inv = 1.0 / select(solved, sn, 1.0)
    e0, e1, e2 = e = (vx * inv, vy * inv, vz * inv)
    hc = 0.5 * (c * inv)  # cot(theta) / 2, theta the half angle of d
    w0, w1, w2 = W0
    u0, u1, u2 = W1
    D0, D1, D2 = w0 - u0, w1 - u1, w2 - u2
    de = e0 * D0 + e1 * D1 + e2 * D2
    # Dp: the part of W0 - W1 normal to e; xp = Dp/2 - cot(theta)/2 e x Dp
    P0, P1, P2 = D0 - de * e0, D1 - de * e1, D2 - de * e2
    xp = (
        0.5 * P0 - hc * (e1 * P2 - e2 * P1),
        0.5 * P1 - hc * (e2 * P0 - e0 * P2),
        0.5 * P2 - hc * (e0 * P1 - e1 * P0),
    )
    # every interval solved (its axis not noise): the float path's case
    fresh = ops.all(solved)
    if not fresh:
        xp = tuple(select(solved, v, 0.0) for v in xp)
    sqrt = ops.sqrt
    n0 = sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    n1 = sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    s, res, flip, f, Ey, r, x, y = _gauss_newton(
        d, xp, e, W0, _start(d, sn, e, xp, W0, n0 + n1, solved, ops), ops
    )
    # f, Ey, r, x and y stay those of the final s unless a branch below changes s
    wide = solved & (res > RESTART)
    if ops.any(wide):
        zero = 0.0 * sn
        # an exact root elsewhere needs data of the base's form: the rate change normal to e
        # and rates of one norm (both to rounding); only then restart
        form = ops.fabs(de) + ops.fabs(n0 - n1) <= 1e-9 * (n0 + n1)
        need = wide & form
        if ops.any(need):
            # the first exact root in the order of increasing |s0|; inexact ones are not taken
            best_s, best_r, best_f = s, res, flip
            found = select(need, res <= EXACT, True)  # nothing left to find
            for s0 in _RESTARTS:
                s1, r1, f1 = _gauss_newton(d, xp, e, W0, zero + s0, ops)[:3]
                exact = r1 <= EXACT
                take = select(found, False, exact)
                best_s = select(take, s1, best_s)
                best_r = select(take, r1, best_r)
                best_f = select(take, f1, best_f)
                found = select(take, exact, found)
                if ops.all(found):
                    break
            s, res, flip, fresh = best_s, best_r, best_f, False
        # data off the base's form with a large residual: the nearest roots one and two
        # half-periods away; of those about as close to the data, the smallest split
        # (only beyond the pi/T rule, where the first root is ambiguous too: below it, measured
        # best on tumbling and slews)
        fast = select(n0 > n1, n0, n1) > math.pi
        off = select(form, False, fast & solved & (res > RESTART))
        if ops.any(off):
            split = _split(xp, e, W0, s, ops)
            cands = [(s, res, flip, split)]
            for s0 in _RESTARTS[:4]:
                s1, r1, f1 = _gauss_newton(d, xp, e, W0, s + s0, ops)[:3]
                cands.append((s1, r1, f1, _split(xp, e, W0, s1, ops)))
            # another root replaces the first only if it is clearly closer to the data (half
            # the residual); of those, the smallest split
            bs, br, bf, bl = s, res, flip, 1e300 + 0.0 * res
            for c in cands[1:]:
                take = off & (c[1] < 0.5 * res) & (c[3] < bl)
                bs = select(take, c[0], bs)
                br = select(take, c[1], br)
                bf = select(take, c[2], bf)
                bl = select(take, c[3], bl)
            s, res, flip, fresh = bs, br, bf, False
    # a split far larger than the rates (x and y nearly cancelling) is what noise, or motion
    # off the base's form, makes of the split's weak observability at small steps
    # (|J| ~ |W|^2/12): not a motion; the smallest reference rate (s = 0) is kept instead
    if not fresh:
        x = (xp[0] + s * e0, xp[1] + s * e1, xp[2] + s * e2)
        y = (w0 - x[0], w1 - x[1], w2 - x[2])
    big = _split_of(x, y, ops) > SPLIT_MAX * (n0 + n1)
    unsolved = not ops.all(solved)
    if unsolved or ops.any(big):
        if ops.any(big):
            r0 = _residual(d, xp, e, W0, 0.0 * sn, ops)[0]
            fresh = False
            s = select(big, 0.0, s)
            res = select(big, sqrt(r0[0] * r0[0] + r0[1] * r0[1] + r0[2] * r0[2]), res)
            flip = select(big, r0[3] < 0.0, flip)
        s = select(solved, s, 0.0)
        x = (xp[0] + s * e0, xp[1] + s * e1, xp[2] + s * e2)
        y = (w0 - x[0], w1 - x[1], w2 - x[2])
    if not fresh:
        Ey = _exph(y, ops)
        f = S.qmul(_exph(x, ops), Ey)
        r = S.qmul((-f[0], -f[1], -f[2], f[3]), d)
    return x, y, res, flip, solved, f, Ey, r


def _end_rate(x, y, Ey):
    """The base's scaled body rate ``R(exp(y/2))^T x + y`` (at ``u = 1``; ``Ey = exp(y/2)``)."""
    xr = S.rotate(S.qconj(Ey), x)
    return (xr[0] + y[0], xr[1] + y[1], xr[2] + y[2])


def base_end(x, y, ops=FloatOps):
    """The base at ``u = 1`` and its body rate there: ``exp(x/2) exp(y/2)`` and ``R(exp(y/2))^T x + y``."""
    Ey = _exph(y, ops)
    return S.qmul(_exph(x, ops), Ey), _end_rate(x, y, Ey)


# --------------------------------------------------------------------------
# The residual left by the base, and the form q = q_i exp(u x/2) exp(u y/2) p/|p|


def residual_nodes(A, x, y, u, q, W, ops=ArrayOps):
    """Values and u-derivatives at nodes ``u`` of ``r = exp(u y/2)* exp(u x/2)* A* q``.

    ``A`` the start attitude, ``q`` the attitude and ``W = T w`` the scaled
    body rate at the node: ``dr/du = 1/2 (r [W, 0] - [v(u), 0] r)`` with
    ``v(u) = R(exp(u y/2))^T x + y`` the base's scaled body rate. Components
    broadcast (intervals by nodes on the batch path).
    """
    Ey = _exph((u * y[0], u * y[1], u * y[2]), ops)
    f = S.qmul(_exph((u * x[0], u * x[1], u * x[2]), ops), Ey)
    return residual_at(f, _end_rate(x, y, Ey), A, q, W)


def residual_at(f, v, A, q, W):
    """:func:`residual_nodes` at one node from the base there: ``f = exp(u x/2) exp(u y/2)``
    (None: 1, the base at ``u = 0``) and its scaled body rate ``v`` (plain arithmetic: either
    backend)."""
    r = S.qmul(S.qconj(A), q)
    if f is not None:
        r = S.qmul(S.qconj(f), r)
    return r, residual_rate(r, v, W)


def residual_rate(r, v, W):
    """``dr/du = 1/2 (r [W, 0] - [v, 0] r)`` of the residual ``r`` at a node (:func:`residual_at`)."""
    # = 1/2 [r_w (W - v) + r_v x (W + v), r_v . (v - W)]
    rx, ry, rz, rw = r
    W0, W1, W2 = W
    v0, v1, v2 = v
    m0, m1, m2 = W0 - v0, W1 - v1, W2 - v2
    p0, p1, p2 = W0 + v0, W1 + v1, W2 + v2
    return (
        0.5 * (rw * m0 + (ry * p2 - rz * p1)),
        0.5 * (rw * m1 + (rz * p0 - rx * p2)),
        0.5 * (rw * m2 + (rx * p1 - ry * p0)),
        -0.5 * (rx * m0 + ry * m1 + rz * m2),
    )


def form_constants(A, x, y, ops=ArrayOps):
    """Per-interval constants of the form: the unit quaternions ``A``, ``A x^``,
    ``A y^``, ``A x^ y^``, the half-angle rates ``|x|/2``, ``|y|/2`` and the
    base rate's terms ``v(u) = v0 + cos(|y| u) vc + sin(|y| u) vs``."""
    x0, x1, x2 = x
    y0, y1, y2 = y
    nx = ops.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    ny = ops.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    ix = 1.0 / ops.select(nx > 0.0, nx, 1.0)
    iy = 1.0 / ops.select(ny > 0.0, ny, 1.0)
    e0, e1, e2 = y0 * iy, y1 * iy, y2 * iy
    ey = (e0, e1, e2, 0.0 * ny)
    Ax = S.qmul(A, (x0 * ix, x1 * ix, x2 * ix, 0.0 * nx))
    Ay = S.qmul(A, ey)
    Axy = S.qmul(Ax, ey)
    # x = xpar + xperp about the axis of y
    xe = x0 * e0 + x1 * e1 + x2 * e2
    q0, q1, q2 = xe * e0, xe * e1, xe * e2
    k0, k1, k2 = xperp = (x0 - q0, x1 - q1, x2 - q2)
    v0 = (q0 + y0, q1 + y1, q2 + y2)
    vs = (-(e1 * k2 - e2 * k1), -(e2 * k0 - e0 * k2), -(e0 * k1 - e1 * k0))  # -(y^ x xperp)
    return tuple(A), Ax, Ay, Axy, 0.5 * nx, 0.5 * ny, v0, xperp, vs


def combine(p, dp, u, consts, normalize, ops):
    """Attitude, the factor ``r`` that normalizes it, ``n2 T`` times the body rate, and ``n2``,
    of the form at ``u``, from ``p`` and ``dp/du`` there (``r = 1`` unless ``normalize``)."""
    A, Ax, Ay, Axy, hx, hy, v0, vc, vs = consts
    a1 = hx * u
    a2 = hy * u
    c1, s1 = ops.cos_sin(a1)
    c2, s2 = ops.cos_sin(a2)
    k0, k1, k2, k3 = c1 * c2, s1 * c2, c1 * s2, s1 * s2
    q = S.qmul(
        (
            k0 * A[0] + k1 * Ax[0] + k2 * Ay[0] + k3 * Axy[0],
            k0 * A[1] + k1 * Ax[1] + k2 * Ay[1] + k3 * Axy[1],
            k0 * A[2] + k1 * Ax[2] + k2 * Ay[2] + k3 * Axy[2],
            k0 * A[3] + k1 * Ax[3] + k2 * Ay[3] + k3 * Axy[3],
        ),
        p,
    )
    px, py, pz, pw = p
    dx, dy, dz, dw = dp
    pv2 = px * px + py * py + pz * pz
    pw2 = pw * pw
    n2 = pv2 + pw2
    cy = c2 * c2 - s2 * s2
    sy = 2.0 * s2 * c2
    v = (v0[0] + cy * vc[0] + sy * vs[0], v0[1] + cy * vc[1] + sy * vs[1], v0[2] + cy * vc[2] + sy * vs[2])
    # n2 R(p/|p|)^T v + 2 vec(p* p')
    #   = (pw^2 - |pv|^2) v + 2 (pv.v) pv + 2 pw p'v - 2 p'w pv - 2 pv x (pw v + p'v)
    f = pw2 - pv2
    g = 2.0 * (px * v[0] + py * v[1] + pz * v[2]) - 2.0 * dw
    m = (pw * v[0] + dx, pw * v[1] + dy, pw * v[2] + dz)
    cr = (py * m[2] - pz * m[1], pz * m[0] - px * m[2], px * m[1] - py * m[0])
    wT = (
        f * v[0] + g * px + 2.0 * (pw * dx - cr[0]),
        f * v[1] + g * py + 2.0 * (pw * dy - cr[1]),
        f * v[2] + g * pz + 2.0 * (pw * dz - cr[2]),
    )
    # the factor that normalizes q (the caller applies it, on arrays into its
    # output): by |q| itself, not |p|: equal in exact arithmetic (|M| = 1), but
    # the rounding of M would leave |q| a few ulps off 1
    r = 1.0 / ops.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]) if normalize else 1.0
    return q, r, wT, n2


class TwoSidedForm:
    """Per-interval coefficients of ``q = A exp(u x/2) exp(u y/2) p/|p|`` and its two evaluators.

    Arrays over K intervals: ``t0``, ``T`` (K,); ``A`` (K, 4) start
    attitudes; ``x``, ``y`` (K, 3) the base's scaled rates (``y = 0`` gives
    the mean-rotation form ``A exp(u x/2) p``, ``x = y = 0`` and ``A = 1``
    the verbatim one); ``p`` (K, n, 4) the residual polynomial, ascending
    powers of ``u``.
    """

    def __init__(self, t0, T, A, x, y, p, normalize=True):
        self.t0 = t0
        self.T = T
        self.normalize = normalize
        c = form_constants(tuple(A.T), tuple(x.T), tuple(y.T), ArrayOps)
        A_, Ax, Ay, Axy, hx, hy, v0, vc, vs = c
        K, n = p.shape[0], p.shape[1]
        self._n = n
        # one (2 + 4n + 27, K) table: t0, T, p (ascending rows), the constants; one take per query block
        self._G = np.ascontiguousarray(
            np.vstack(
                [
                    np.asarray(t0, dtype=float)[None],
                    np.asarray(T, dtype=float)[None],
                    p.transpose(1, 2, 0).reshape(4 * n, K),
                    np.array(A_),
                    np.array(Ax),
                    np.array(Ay),
                    np.array(Axy),
                    hx[None],
                    hy[None],
                    np.array(v0),
                    np.array(vc),
                    np.array(vs),
                ]
            )
        )

    @staticmethod
    def _split(C):
        return (
            tuple(C[0:4]),
            tuple(C[4:8]),
            tuple(C[8:12]),
            tuple(C[12:16]),
            C[16],
            C[17],
            tuple(C[18:21]),
            tuple(C[21:24]),
            tuple(C[24:27]),
        )

    def formula(self, G, tq, ops):
        """One query's ``(q, r, wT, s)`` (attitude ``q r``, rate ``wT s``) from its interval's
        table column ``G`` (components) and time ``tq``: the one evaluation, on arrays of
        queries here and traced into a fused kernel by :mod:`attitude_fmu._kernels`."""
        return _formula(self._n, self.normalize, G, tq, ops)

    def segment(self, i):
        """Plain-float evaluator of interval ``i``."""
        n = self._n
        col = self._G[:, i]
        P = col[2 : 2 + 4 * n].reshape(n, 4)
        return TwoSidedSegment(
            float(col[0]),
            float(col[1]),
            tuple(tuple(r) for r in P[::-1].tolist()),
            self._split(col[2 + 4 * n :].tolist()),
            self.normalize,
        )


def _formula(n, normalize, G, tq, ops):
    """:meth:`TwoSidedForm.formula` of a form with ``n`` polynomial rows."""
    T = G[1]
    u = (tq - G[0]) / T
    pa, da = ops.horner_d(ops.rows(G, 2, n, 4), u)
    q, r, wT, n2 = combine(tuple(pa), tuple(da), u, TwoSidedForm._split(G[2 + 4 * n :]), normalize, ops)
    return q, r, wT, 1.0 / (n2 * T)


class TwoSidedSegment:
    """Plain-float evaluator of one interval of a :class:`TwoSidedForm`: ``seg(t) -> (q, w)``."""

    __slots__ = ("t0", "T", "pa", "consts", "normalize", "ambiguous")

    def __init__(self, t0, T, pa, consts, normalize):
        # pa: the rows of p, highest power first; kept lowest first for FloatOps.horner_d
        self.t0, self.T, self.pa = t0, T, tuple(reversed(pa))
        self.consts, self.normalize = consts, normalize
        self.ambiguous = False

    def __call__(self, t):
        T = self.T
        u = (float(t) - self.t0) / T
        p, dp = FloatOps.horner_d(self.pa, u)
        q, r, wT, n2 = combine(p, dp, u, self.consts, self.normalize, FloatOps)
        den = n2 * T
        return (q[0] * r, q[1] * r, q[2] * r, q[3] * r), (wT[0] / den, wT[1] / den, wT[2] / den)

    def coefficients(self):
        """Every float the segment evaluates (for a finiteness check): its column of the
        form's table, in the table's order."""
        out = [self.t0, self.T]
        for r in self.pa:
            out.extend(r)
        for c in self.consts:
            out.extend(c if isinstance(c, tuple) else (c,))
        return out

    def kernel_spec(self):
        """``(key, column, make_formula)`` for :func:`attitude_fmu._kernels.one`: this
        interval's column of its form's table, and the form's formula."""
        n, nz = len(self.pa), self.normalize
        return ("two_sided", n, nz), self.coefficients(), lambda: functools.partial(_formula, n, nz)


# --------------------------------------------------------------------------
# The batch construction: the base of every interval, and the residuals to fit


def _norm(v, ops):
    return ops.sqrt(_dot(v, v))


def choose(d, W0, W1, phi, ops=FloatOps):
    """The base of one interval (or of arrays of intervals): the two-sided one unless the rates refute it.

    ``d = q_i* (x) q_i+1`` on the chain, ``W0``, ``W1`` the scaled end rates,
    ``phi`` the mean rotation on the chain's branch. The two-sided base meets
    the start rate and, for motion of its form, the end rate. Where the data
    break the form (angular acceleration along the rotation axis: the end
    rate the base reaches misses ``W1`` by more than the mean rotation misses
    the two end rates on average) and where the base would overrule the
    chain's sign without being close to the data (:data:`FLIP_TRUST`), the
    base is the mean rotation (``x = phi``, ``y = 0``).

    Where the mean rotation misses the end rates by more than
    :data:`MEAN_MISS_MAX` on average too (near whole turns its axis is that
    of ``d``, not the motion's), there is no base: the verbatim form.

    Returns ``x``, ``y`` (3 components each), ``two`` (the two-sided base is
    used), ``flip`` (it reaches ``-d``: the next samples change sign; only
    where its residual is below :data:`FLIP_TRUST`) and ``verbatim`` (no
    base: ``A = 1``, ``x = y = 0``).
    """
    return _choose(d, W0, W1, phi, ops)[:5]


def _choose(d, W0, W1, phi, ops=FloatOps):
    """:func:`choose`, and the chosen base at ``u = 1``: ``f = exp(x/2) exp(y/2)``, its
    scaled body rate ``v1``, and, where the base is the two-sided one, the residual ``f* d``
    that :func:`_solve` left."""
    x, y, res, flip, solved, f, Ey, r = _solve(d, W0, W1, ops)
    v1 = _end_rate(x, y, Ey)
    sqrt, select = ops.sqrt, ops.select
    u0, u1, u2 = W1
    p0, p1, p2 = phi
    a0, a1, a2 = v1[0] - u0, v1[1] - u1, v1[2] - u2
    miss_two = sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    a0, a1, a2 = W0[0] - p0, W0[1] - p1, W0[2] - p2
    b0, b1, b2 = u0 - p0, u1 - p1, u2 - p2
    miss_mean = 0.5 * (sqrt(a0 * a0 + a1 * a1 + a2 * a2) + sqrt(b0 * b0 + b1 * b1 + b2 * b2))
    # a base that reaches -d overrules the chain's sign only when it is close to the data
    trusted = select(flip, res < FLIP_TRUST, True)
    two = solved & trusted & (miss_two <= REFUTE * miss_mean)
    # the mean rotation itself is refuted where it misses the rates by more than MEAN_MISS_MAX
    # (its axis is that of a near-whole-turn d, not the motion's): the verbatim form there
    verb = select(two, False, miss_mean > MEAN_MISS_MAX)
    if not ops.all(two):
        # the fallbacks: y = 0, so f = exp(x/2) and v1 = x
        xm = tuple(ops.select(verb, 0.0, phi[k]) for k in range(3))
        fm = _exph(xm, ops)
        f = tuple(ops.select(two, f[k], fm[k]) for k in range(4))
        v1 = tuple(ops.select(two, v1[k], xm[k]) for k in range(3))
        x = tuple(ops.select(two, x[k], xm[k]) for k in range(3))
        y = tuple(ops.select(two, y[k], 0.0 * phi[k]) for k in range(3))
    return x, y, two, two & flip, verb, f, v1, r


def bases(T, Qc, w, phi):
    """:func:`choose` on every interval (batch path), and the sample chain the bases imply.

    ``T`` (K,) intervals, ``Qc`` (K+1, 4) the sign-chained samples,
    ``w`` (K+1, 3) body rates, ``phi`` (K, 3) the mean rotations.
    Returns the chain with the signs the two-sided bases reach (they tell the
    sign from the motion itself), the start attitudes ``A`` (K, 4) of the
    bases (1 where there is none), ``x``, ``y`` (K, 3) and ``two`` (K,).
    """
    d = _qmul_np(Qc[:-1] * np.array([-1.0, -1.0, -1.0, 1.0]), Qc[1:])
    W0 = T[:, None] * w[:-1]
    W1 = T[:, None] * w[1:]
    if len(T) <= _FLOAT_BELOW:
        # a few intervals (the stream's buffers): the same formulas on floats beat numpy's call overhead
        rows = [
            choose(
                tuple(d[k].tolist()),
                tuple(W0[k].tolist()),
                tuple(W1[k].tolist()),
                tuple(phi[k].tolist()),
                FloatOps,
            )
            for k in range(len(T))
        ]
        x = np.array([r[0] for r in rows]).reshape(-1, 3).T
        y = np.array([r[1] for r in rows]).reshape(-1, 3).T
        two, flip, verb = (np.array([r[j] for r in rows], dtype=bool) for j in (2, 3, 4))
    else:
        # in chunks: the arrays of a chunk stay in cache, and each chunk iterates only as long
        # as its own slowest interval needs
        K = len(T)
        x, y = np.empty((3, K)), np.empty((3, K))
        two, flip, verb = np.empty(K, bool), np.empty(K, bool), np.empty(K, bool)
        for a in range(0, K, _CHUNK):
            c = slice(a, a + _CHUNK)
            xc, yc, two[c], flip[c], verb[c] = choose(
                tuple(d[c].T), tuple(W0[c].T), tuple(W1[c].T), tuple(phi[c].T), ArrayOps
            )
            x[:, c], y[:, c] = xc, yc
    sgn = np.concatenate([[1.0], np.cumprod(np.where(flip, -1.0, 1.0))])
    Qc = Qc * sgn[:, None]
    A = np.where(np.asarray(verb)[:, None], np.array([0.0, 0.0, 0.0, 1.0]), Qc[:-1])
    return Qc, A, np.array(x).T, np.array(y).T, np.asarray(two)


def _qmul_np(a, b):
    return np.stack(S.qmul(tuple(np.moveaxis(a, -1, 0)), tuple(np.moveaxis(b, -1, 0))), axis=-1)


def vandermonde(u, n):
    """Powers ``u^k`` (..., n) of the nodes ``u`` and their u-derivatives ``k u^(k-1)``, k < n."""
    V = np.empty(u.shape + (n,))
    V[..., 0] = 1.0
    V[..., 1:] = u[..., None]
    np.cumprod(V, axis=-1, out=V)
    dV = np.zeros_like(V)
    np.multiply(V[..., :-1], np.arange(1.0, n), out=dV[..., 1:])
    return V, dV


def misfit(u, r, dr, p):
    """Squared misfit (K,) of the polynomials ``p`` (K, n, 4) to values ``r`` and u-derivatives ``dr``
    at nodes ``u`` (K, m)."""
    V, dV = vandermonde(u, p.shape[1])
    ev = V @ p - r
    ed = dV @ p - dr
    return np.einsum("kmj,kmj->k", ev, ev) + np.einsum("kmj,kmj->k", ed, ed)


def residuals(t, Qc, w, A, x, y, iv, win):
    """Nodes u (K, m), values r (K, m, 4) and u-derivatives dr (K, m, 4) of the residual on
    intervals ``iv``."""
    T = t[iv + 1] - t[iv]
    u = (t[win] - t[iv, None]) / T[:, None]
    A = tuple(A[iv].T[:, :, None])
    xx = tuple(x[iv].T[:, :, None])
    yy = tuple(y[iv].T[:, :, None])
    q = tuple(np.moveaxis(Qc[win], -1, 0))
    W = tuple(np.moveaxis(T[:, None, None] * w[win], -1, 0))
    r, dr = residual_nodes(A, xx, yy, u, q, W, ArrayOps)
    return u, np.stack(r, axis=-1), np.stack(dr, axis=-1)
