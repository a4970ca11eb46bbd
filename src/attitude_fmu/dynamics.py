"""Rigid-body attitude dynamics: Euler's equations and their integrators.

Equations (body axes, SI units)::

    J w' = tau - w x (J w)            Euler's equations, w body rate (rad/s)
    q'   = 1/2 q (x) [w, 0]           attitude kinematics

Conventions (the same everywhere in attitude_fmu): quaternions ``[x, y, z, w]``
scalar LAST, Hamilton product, ``q`` the attitude of the body relative to the
reference frame (``v_ref = R(q) v_body``), ``w`` and the torque ``tau`` (N.m)
in BODY axes, ``J`` the full symmetric inertia tensor (kg.m2) in body axes.

Integrators (:data:`METHODS`):

``"rk4"``
    Classical Runge-Kutta on ``(q, w)``, ``q`` renormalized after each step.
    Order 4.
``"rkmk4"``
    Runge-Kutta-Munthe-Kaas of order 4 on SU(2) x R3: the attitude advances as
    ``q (x) exp(phi / 2)`` with the rotation vector ``phi`` from RK4 on
    ``phi' = dexp^-1_phi(w)`` (series truncated after the 1/12 term, enough
    for order 4). Unit norm by construction: the only renormalization removes
    the rounding of the product. Exact for rotations about a fixed axis.
``"dopri5"``
    Dormand-Prince 5(4), adaptive (``rtol``, ``atol``, largest step
    ``step``), with Shampine's 4th-order dense output at the requested times.
``"dop853"``
    Dormand-Prince 8(5,3) with Hairer's error estimate and step control
    (DOP853), adaptive like dopri5, with its 7th-order dense output. The
    method for tight tolerances: fewer, costlier steps.
``"splitting"``
    Symmetric (Strang) splitting of the free rigid body into rotations about
    the three principal axes (McLachlan 1993; Reich 1994; Dullweber,
    Leimkuhler & McLachlan 1997), each solved exactly, with the torque as a
    half kick on the body angular momentum before and after. Order 2,
    symplectic: without torque the inertial angular momentum is exact to
    rounding and the energy error stays bounded.

:func:`propagate` integrates over an array of times (numpy in, numpy out).
:func:`rigid_body_step` takes ONE step on plain Python floats (no numpy in the
call, ~10 us): the FMU's path. The fixed-step branch of :func:`propagate`
calls the same stepper, so both paths share one implementation of each
method's mathematics. The adaptive pairs follow the same pattern: their step
is straight-line float code generated once from the tableau (see the
section "adaptive Runge-Kutta pairs"), called by the adaptive driver and by
``rigid_body_step(..., method="dopri5" | "dop853")`` alike. The adaptive
steps do not stop at the output times: a step with outputs inside it
computes its dense-output coefficients, and all outputs are evaluated at
the end in vectorized passes (a small fraction of a step per output time).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import quaternion as _quat
from ._checks import as_array, as_inertia, as_times, as_vectors
from ._scalar import qexp, qmul, qnormalize

__all__ = [
    "METHODS",
    "FIXED_STEP_METHODS",
    "DEFAULT_STEP",
    "TORQUE_HOLDS",
    "propagate",
    "rigid_body_step",
    "scalar_inertia",
    "angular_momentum",
    "rotational_energy",
    "norm_error",
    "DivergenceError",
    "MAX_STEPS",
]

#: Every integrator :func:`propagate` accepts.
METHODS = ("rk4", "rkmk4", "dopri5", "dop853", "splitting")
#: The integrators with a fixed step; :func:`rigid_body_step` also accepts
#: ``"dopri5"`` and ``"dop853"`` (one step of their 5th- and 8th-order
#: formulas, no step control).
FIXED_STEP_METHODS = ("rk4", "rkmk4", "splitting")
#: Default fixed step (s) of the fixed-step methods. At body rates near
#: 1 rad/s it leaves rk4/rkmk4 4e-9 rad/s off after 100 s of tumbling
#: (bench/dynamics.py); the error scales as (|w| h)^4. ``dopri5`` and
#: ``dop853`` have no largest step by default.
DEFAULT_STEP = 0.01
#: How torque samples ``(t_tau, tau)`` are held between their times.
TORQUE_HOLDS = ("zoh", "linear")


class DivergenceError(ValueError):
    """A fixed-step integration blew up: the step is too coarse for the rate.

    A ``ValueError`` (the input, ``step``, is what must change) that names
    the span, the step and the rotation per step. Explicit Runge-Kutta
    methods lose stability past a few rad per step.
    """

    def __init__(self, t0, t1, step, w0, cause=None):
        wn = math.sqrt(sum(float(x) * float(x) for x in w0))
        self.cause = cause
        why = f" ({cause})" if cause else ""
        super().__init__(
            f"The rigid-body integration from t = {t0!r} to {t1!r} diverged{why}: "
            f"`step` = {step!r} s is too coarse for |w| = {wn:.6g} rad/s "
            f"({wn * step:.3g} rad per step); use a smaller `step`."
        )


def _finite(q, w):
    return math.isfinite(q[0] + q[1] + q[2] + q[3]) and math.isfinite(w[0] + w[1] + w[2])


def fixed_steps(stepper_name, t, q, w, h, n, tau, J, Jinv, w0=None, t0=None):
    """``n`` steps of ``h`` from ``(q, w)`` at ``t`` on plain floats, checked.

    The one loop of fixed steps shared by :func:`propagate` and the
    interpolation's dynamics segments. Raises :class:`DivergenceError` as
    soon as the state stops being finite (or the arithmetic fails on it),
    instead of returning NaN or an ``OverflowError``.
    """
    stepper = _STEPPERS[stepper_name]
    try:
        for j in range(n):
            q, w = stepper(t + j * h, q, w, h, tau, J, Jinv)
            if not _finite(q, w):
                raise DivergenceError(t if t0 is None else t0, t + n * h, abs(h), w if w0 is None else w0)
    except (ArithmeticError, ValueError) as exc:
        if isinstance(exc, DivergenceError) or not (
            isinstance(exc, ArithmeticError) or str(exc) == "math domain error"
        ):
            raise  # a torque callable's own ValueError passes unchanged
        raise DivergenceError(
            t if t0 is None else t0, t + n * h, abs(h), w if w0 is None else w0, exc
        ) from None
    return q, w


# ---------------------------------------------------------------------------
# Plain-float building blocks (tuples of floats; no numpy)
# ---------------------------------------------------------------------------


def _matvec(M, v):
    (a, b, c), (d, e, f), (g, h, i) = M
    x, y, z = v
    return (a * x + b * y + c * z, d * x + e * y + f * z, g * x + h * y + i * z)


def _wdot(w, tau, J, Jinv):
    """Euler's equations: ``J^-1 (tau - w x J w)`` (rad/s2)."""
    wx, wy, wz = w
    (a, b, c), (d, e, f), (g, h, i) = J
    hx = a * wx + b * wy + c * wz
    hy = d * wx + e * wy + f * wz
    hz = g * wx + h * wy + i * wz
    rx = tau[0] - (wy * hz - wz * hy)
    ry = tau[1] - (wz * hx - wx * hz)
    rz = tau[2] - (wx * hy - wy * hx)
    (a, b, c), (d, e, f), (g, h, i) = Jinv
    return (a * rx + b * ry + c * rz, d * rx + e * ry + f * rz, g * rx + h * ry + i * rz)


def _qdot(q, w):
    """``1/2 q (x) [w, 0]``."""
    qx, qy, qz, qw = q
    wx, wy, wz = w
    return (
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        -0.5 * (qx * wx + qy * wy + qz * wz),
    )


_normalized = qnormalize  # q / |q| on 4 floats (one formula, in _scalar)


def _renormalized(q):
    """Remove the rounding from the norm of a quaternion that is unit up to rounding.

    A first-order (Newton) correction ``q (1 - (|q|^2 - 1) / 2)``: dividing
    by a rounded ``|q|`` at every step biases the direction (a secular drift of
    the inertial momentum of 2e-13 in 1e5 splitting steps, against a random
    walk of 5e-14 with this form). Falls back to the division when the norm is
    off by more than rounding.
    """
    x, y, z, w = q
    d = ((x * x + y * y) + (z * z + w * w)) - 1.0
    if abs(d) > 1e-8:
        return _normalized(q)
    f = -0.5 * d
    return (x + x * f, y + y * f, z + z * f, w + w * f)


def _dexpinv(phi, w):
    """``dexp^-1_phi(w) = w + 1/2 phi x w + 1/12 phi x (phi x w)`` (right trivialization).

    ``phi' `` for ``R = R_n Exp(phi)`` with body rate ``w``; the series is
    truncated after the 1/12 term, which is enough for order 4.
    """
    px, py, pz = phi
    wx, wy, wz = w
    cx = py * wz - pz * wy
    cy = pz * wx - px * wz
    cz = px * wy - py * wx
    return (
        wx + 0.5 * cx + (py * cz - pz * cy) / 12.0,
        wy + 0.5 * cy + (pz * cx - px * cz) / 12.0,
        wz + 0.5 * cz + (px * cy - py * cx) / 12.0,
    )


def _expmap(q, phi):
    """``q (x) exp(phi / 2)``: ``q`` turned by the body rotation vector ``phi`` (rad)."""
    return qmul(q, qexp((0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2])))


# ---------------------------------------------------------------------------
# The steppers: one implementation of each method. ``tau`` is a 3-tuple
# (constant over the step) or a callable ``tau(t, q, w) -> 3-tuple`` of floats.
# ---------------------------------------------------------------------------


def _step_rk4(t, q, w, h, tau, J, Jinv):
    f = callable(tau)
    h2 = 0.5 * h
    k1q = _qdot(q, w)
    k1w = _wdot(w, tau(t, q, w) if f else tau, J, Jinv)
    q2 = (q[0] + h2 * k1q[0], q[1] + h2 * k1q[1], q[2] + h2 * k1q[2], q[3] + h2 * k1q[3])
    w2 = (w[0] + h2 * k1w[0], w[1] + h2 * k1w[1], w[2] + h2 * k1w[2])
    k2q = _qdot(q2, w2)
    k2w = _wdot(w2, tau(t + h2, q2, w2) if f else tau, J, Jinv)
    q3 = (q[0] + h2 * k2q[0], q[1] + h2 * k2q[1], q[2] + h2 * k2q[2], q[3] + h2 * k2q[3])
    w3 = (w[0] + h2 * k2w[0], w[1] + h2 * k2w[1], w[2] + h2 * k2w[2])
    k3q = _qdot(q3, w3)
    k3w = _wdot(w3, tau(t + h2, q3, w3) if f else tau, J, Jinv)
    q4 = (q[0] + h * k3q[0], q[1] + h * k3q[1], q[2] + h * k3q[2], q[3] + h * k3q[3])
    w4 = (w[0] + h * k3w[0], w[1] + h * k3w[1], w[2] + h * k3w[2])
    k4q = _qdot(q4, w4)
    k4w = _wdot(w4, tau(t + h, q4, w4) if f else tau, J, Jinv)
    h6 = h / 6.0
    qn = _normalized(tuple(q[i] + h6 * (k1q[i] + 2.0 * (k2q[i] + k3q[i]) + k4q[i]) for i in range(4)))
    wn = tuple(w[i] + h6 * (k1w[i] + 2.0 * (k2w[i] + k3w[i]) + k4w[i]) for i in range(3))
    return qn, wn


def _step_rkmk4(t, q, w, h, tau, J, Jinv, _raw=False, exp=qexp):
    # RK4 on (phi, w) with phi(0) = 0, q = q_n (x) exp(phi / 2). Stage
    # attitudes are only needed by a torque that depends on them. With a
    # constant torque, ``_raw=True`` and an array exponential ``exp``
    # (``_ops.ArrayOps.qexp``) the components may be arrays (the
    # interpolation's vectorized propagation).
    f = callable(tau)
    h2 = 0.5 * h
    k1p = (h * w[0], h * w[1], h * w[2])
    k1w = _wdot(w, tau(t, q, w) if f else tau, J, Jinv)
    p2 = (0.5 * k1p[0], 0.5 * k1p[1], 0.5 * k1p[2])
    w2 = (w[0] + h2 * k1w[0], w[1] + h2 * k1w[1], w[2] + h2 * k1w[2])
    d = _dexpinv(p2, w2)
    k2p = (h * d[0], h * d[1], h * d[2])
    k2w = _wdot(w2, tau(t + h2, _expmap(q, p2), w2) if f else tau, J, Jinv)
    p3 = (0.5 * k2p[0], 0.5 * k2p[1], 0.5 * k2p[2])
    w3 = (w[0] + h2 * k2w[0], w[1] + h2 * k2w[1], w[2] + h2 * k2w[2])
    d = _dexpinv(p3, w3)
    k3p = (h * d[0], h * d[1], h * d[2])
    k3w = _wdot(w3, tau(t + h2, _expmap(q, p3), w3) if f else tau, J, Jinv)
    p4 = k3p
    w4 = (w[0] + h * k3w[0], w[1] + h * k3w[1], w[2] + h * k3w[2])
    d = _dexpinv(p4, w4)
    k4p = (h * d[0], h * d[1], h * d[2])
    k4w = _wdot(w4, tau(t + h, _expmap(q, p4), w4) if f else tau, J, Jinv)
    phi = tuple((k1p[i] + 2.0 * (k2p[i] + k3p[i]) + k4p[i]) / 6.0 for i in range(3))
    qn = qmul(q, exp((0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2])))  # _expmap(q, phi)
    if not _raw:  # a product of unit quaternions: this only removes rounding
        qn = _renormalized(qn)
    wn = tuple(w[i] + h * (k1w[i] + 2.0 * (k2w[i] + k3w[i]) + k4w[i]) / 6.0 for i in range(3))
    return qn, wn


@functools.lru_cache(maxsize=64)
def _principal(J):
    """Principal axes (body-axis unit vectors) and moments of ``J`` (rows), ascending.

    A diagonal tensor gives the exact coordinate axes; otherwise numpy's
    ``eigh``, computed once per tensor and cached.
    """
    (a, b, c), (d, e, f), (g, h, i) = J
    if b == c == d == f == g == h == 0.0:
        axes = [((1.0, 0.0, 0.0), a), ((0.0, 1.0, 0.0), e), ((0.0, 0.0, 1.0), i)]
        axes.sort(key=lambda pm: pm[1])
        return tuple(axes)
    ev, vec = np.linalg.eigh(np.array(J, dtype=np.float64))
    return tuple((tuple(float(x) for x in vec[:, k]), float(ev[k])) for k in range(3))


def _axis_turn(r, M, p, inertia, dt):
    """Exact flow of ``H_p = (p.M)^2 / (2 I_p)`` for ``dt``: the body turns about ``p``.

    ``alpha = dt (p.M) / I_p``; the turn ``r <- r (x) [p sin(alpha/2), cos(alpha/2)]``
    accumulates; the body momentum ``M`` turns by ``-alpha`` about ``p``
    (Rodrigues, with ``1 - cos alpha = 2 sin^2(alpha/2)`` so that the
    component along ``p`` is untouched).
    """
    px, py, pz = p
    Mx, My, Mz = M
    half = 0.5 * dt * (px * Mx + py * My + pz * Mz) / inertia
    s = math.sin(half)
    c = math.cos(half)
    r = qmul(r, (px * s, py * s, pz * s, c))
    cx = py * Mz - pz * My
    cy = pz * Mx - px * Mz
    cz = px * My - py * Mx
    ddx = py * cz - pz * cy
    ddy = pz * cx - px * cz
    ddz = px * cy - py * cx
    s2 = 2.0 * s * c  # sin(alpha)
    c2 = 2.0 * s * s  # 1 - cos(alpha)
    return r, (Mx - s2 * cx + c2 * ddx, My - s2 * cy + c2 * ddy, Mz - s2 * cz + c2 * ddz)


_IDENTITY = (0.0, 0.0, 0.0, 1.0)


def _turn_increment(u, c, v):
    """``R(r) v - v`` for the unit quaternion ``r = (u, c)``, without forming ``R(r) v``.

    The rotation formula ``v + c t + u x t``, ``t = 2 u x v``, minus ``v``:
    small for a small turn, and free of the rounding of ``|v|``-sized sums.
    """
    ux, uy, uz = u
    vx, vy, vz = v
    tx = 2.0 * (uy * vz - uz * vy)
    ty = 2.0 * (uz * vx - ux * vz)
    tz = 2.0 * (ux * vy - uy * vx)
    return (c * tx + (uy * tz - uz * ty), c * ty + (uz * tx - ux * tz), c * tz + (ux * ty - uy * tx))


def _step_splitting(t, q, w, h, tau, J, Jinv):
    # kick(h/2) . R1(h/2) R2(h/2) R3(h) R2(h/2) R1(h/2) . kick(h/2), with
    # R_i the exact turn about principal axis i and M = J w the body momentum.
    #
    # Rounding is kept from drifting the inertial momentum H = R(q) M:
    # - the five turns compose into one near-identity turn r; q <- q (x) r and
    #   M <- R(r)^T M are applied once, so H is invariant up to one product's
    #   rounding per step;
    # - only increments are formed: w <- w + J^-1 dM and q <- q + q (x) (r - 1),
    #   with dM = R(r)^T M0 - M0 + kicks and r - 1 from the vector part of r.
    #   A round trip J^-1 (J w) would multiply M by fl(J^-1) J = 1 + O(eps) at
    #   every step (a drift of 2e-12 in 1e5 steps for diag(1, 2, 3)), and
    #   sums of |M|-sized terms with a steady small torque round the same way
    #   step after step (like t += h).
    #
    # A callable torque kicks by Heun's rule at frozen (t, q): second order
    # also when it depends on w (damping); for a torque of (t, q) alone both
    # evaluations agree and the kick is exactly (h/2) tau.
    f = callable(tau)
    (p1, i1), (p2, i2), (p3, i3) = _principal(J)
    M0 = _matvec(J, w)
    h2 = 0.5 * h
    K = _kick(t, q, w, tau, h2, Jinv) if f else (h2 * tau[0], h2 * tau[1], h2 * tau[2])
    Mk = (M0[0] + K[0], M0[1] + K[1], M0[2] + K[2])  # sets the turn angles only
    r, M = _axis_turn(_IDENTITY, Mk, p1, i1, h2)
    r, M = _axis_turn(r, M, p2, i2, h2)
    r, M = _axis_turn(r, M, p3, i3, h)
    r, M = _axis_turn(r, M, p2, i2, h2)
    r, _ = _axis_turn(r, M, p1, i1, h2)
    ux, uy, uz, rw = r
    if rw < 0.0:
        ux, uy, uz, rw = -ux, -uy, -uz, -rw
    s2 = ux * ux + uy * uy + uz * uz
    if s2 < 0.5:  # a turn below 90 deg: r unit through its scalar part, r - 1 without cancellation
        rw = math.sqrt(1.0 - s2)
        d = -s2 / (1.0 + rw)
    else:
        n = math.sqrt(s2 + rw * rw)
        ux, uy, uz, rw = ux / n, uy / n, uz / n, rw / n
        d = rw - 1.0
    dq = qmul(q, (ux, uy, uz, d))  # q (x) (r - 1)
    q = _renormalized((q[0] + dq[0], q[1] + dq[1], q[2] + dq[2], q[3] + dq[3]))
    # R(r)^T M - M0 for M = M0 + kick: the turn by r* = (-u, rw)
    u = (-ux, -uy, -uz)
    d0 = _turn_increment(u, rw, M0)
    dk = _turn_increment(u, rw, K)
    dM = (d0[0] + (K[0] + dk[0]), d0[1] + (K[1] + dk[1]), d0[2] + (K[2] + dk[2]))
    if f:
        dw = _matvec(Jinv, dM)
        K = _kick(t + h, q, (w[0] + dw[0], w[1] + dw[1], w[2] + dw[2]), tau, h2, Jinv)
    dM = (dM[0] + K[0], dM[1] + K[1], dM[2] + K[2])
    dw = _matvec(Jinv, dM)
    return q, (w[0] + dw[0], w[1] + dw[1], w[2] + dw[2])


def _kick(t, q, w, tau, dt, Jinv):
    """Momentum change of ``M' = tau(t, q, w)`` over ``dt`` at frozen ``t, q`` (Heun)."""
    ta = tau(t, q, w)
    d = _matvec(Jinv, ta)
    tb = tau(t, q, (w[0] + dt * d[0], w[1] + dt * d[1], w[2] + dt * d[2]))
    if ta == tb:
        return (dt * ta[0], dt * ta[1], dt * ta[2])
    hd = 0.5 * dt
    return (hd * (ta[0] + tb[0]), hd * (ta[1] + tb[1]), hd * (ta[2] + tb[2]))


# ---------------------------------------------------------------------------
# The adaptive Runge-Kutta pairs: one step per pair, generated from its tableau.
#
# A tableau loop over tuples costs ~40 ns per multiply-add in generator
# expressions and sums; the same arithmetic written as straight-line code on
# local floats costs a third of it. The step of each pair is therefore
# generated once, at import, from its tableau below: every stage combination,
# Euler's equations and the kinematics appear as plain expressions on the 7
# components (q, w). There are four variants per pair: principal (diagonal)
# or full inertia, and a torque held constant over the step (passed as
# J^-1 tau) or a callable evaluated at every stage. `_RK_SOURCE` keeps the
# generated text (and linecache shows it in tracebacks and profiles).
#
# The generated step is the only implementation of each pair: the batch
# driver (`_propagate_adaptive`) and `rigid_body_step(..., method)` call it.
# ---------------------------------------------------------------------------


class _Tableau:
    """An explicit Runge-Kutta pair: stage rows ``A[s] = ((j, a_sj), ...)``, FSAL."""

    def __init__(self, name, c, a, b, stages, err_order, extra=()):
        self.name, self.c, self.a, self.b = name, c, a, b
        self.stages = stages  # stages before the new solution (k0 .. k_{stages-1})
        self.err_order = err_order  # order of the error estimate: steps scale as err^(-1/(p+1))
        self.extra = extra  # stage numbers only the dense output needs


# Dormand-Prince 5(4) (Dormand & Prince 1980) with Shampine's 4th-order dense
# output (Shampine 1986), as in scipy's RK45.
_DP5 = _Tableau(
    "dopri5",
    c=(0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0),
    a={
        1: ((0, 1 / 5),),
        2: ((0, 3 / 40), (1, 9 / 40)),
        3: ((0, 44 / 45), (1, -56 / 15), (2, 32 / 9)),
        4: ((0, 19372 / 6561), (1, -25360 / 2187), (2, 64448 / 6561), (3, -212 / 729)),
        5: ((0, 9017 / 3168), (1, -355 / 33), (2, 46732 / 5247), (3, 49 / 176), (4, -5103 / 18656)),
    },
    b=((0, 35 / 384), (2, 500 / 1113), (3, 125 / 192), (4, -2187 / 6784), (5, 11 / 84)),
    stages=6,
    err_order=4,
)
_DP5_E = (
    (0, -71 / 57600),
    (2, 71 / 16695),
    (3, -71 / 1920),
    (4, 17253 / 339200),
    (5, -22 / 525),
    (6, 1 / 40),
)
# dense output y(t + x h) = y + x (Q0 + x (Q1 + x (Q2 + x Q3))), Q_m = h sum_j P[m][j] k_j
_DP5_P = (
    ((0, 1.0), (2, 0.0), (3, 0.0), (4, 0.0), (5, 0.0), (6, 0.0)),
    (
        (0, -8048581381 / 2820520608),
        (2, 131558114200 / 32700410799),
        (3, -1754552775 / 470086768),
        (4, 127303824393 / 49829197408),
        (5, -282668133 / 205662961),
        (6, 40617522 / 29380423),
    ),
    (
        (0, 8663915743 / 2820520608),
        (2, -68118460800 / 10900136933),
        (3, 14199869525 / 1410260304),
        (4, -318862633887 / 49829197408),
        (5, 2019193451 / 616988883),
        (6, -110615467 / 29380423),
    ),
    (
        (0, -12715105075 / 11282082432),
        (2, 87487479700 / 32700410799),
        (3, -10690763975 / 1880347072),
        (4, 701980252875 / 199316789632),
        (5, -1453857185 / 822651844),
        (6, 69997945 / 29380423),
    ),
)

# DOP853: Dormand-Prince 8(5,3) (Prince & Dormand 1981; Hairer, Norsett &
# Wanner, Solving ODEs I, II.5 and II.10, and their dop853.f): 12 stages for
# the 8th-order solution, FSAL, the error estimate combining the 5th- and
# 3rd-order embedded formulas, and a 7th-order dense output from 3 more
# stages (13, 14, 15). The coefficients as in dop853.f (and scipy's DOP853).
_D8 = _Tableau(
    "dop853",
    c=(
        0.0,
        0.526001519587677318785587544488e-01,
        0.789002279381515978178381316732e-01,
        0.118350341907227396726757197510,
        0.281649658092772603273242802490,
        0.333333333333333333333333333333,
        0.25,
        0.307692307692307692307692307692,
        0.651282051282051282051282051282,
        0.6,
        0.857142857142857142857142857142,
        1.0,
        1.0,
        0.1,
        0.2,
        0.777777777777777777777777777778,
    ),
    a={
        1: ((0, 5.26001519587677318785587544488e-2),),
        2: ((0, 1.97250569845378994544595329183e-2), (1, 5.91751709536136983633785987549e-2)),
        3: ((0, 2.95875854768068491816892993775e-2), (2, 8.87627564304205475450678981324e-2)),
        4: (
            (0, 2.41365134159266685502369798665e-1),
            (2, -8.84549479328286085344864962717e-1),
            (3, 9.24834003261792003115737966543e-1),
        ),
        5: (
            (0, 3.7037037037037037037037037037e-2),
            (3, 1.70828608729473871279604482173e-1),
            (4, 1.25467687566822425016691814123e-1),
        ),
        6: (
            (0, 3.7109375e-2),
            (3, 1.70252211019544039314978060272e-1),
            (4, 6.02165389804559606850219397283e-2),
            (5, -1.7578125e-2),
        ),
        7: (
            (0, 3.70920001185047927108779319836e-2),
            (3, 1.70383925712239993810214054705e-1),
            (4, 1.07262030446373284651809199168e-1),
            (5, -1.53194377486244017527936158236e-2),
            (6, 8.27378916381402288758473766002e-3),
        ),
        8: (
            (0, 6.24110958716075717114429577812e-1),
            (3, -3.36089262944694129406857109825),
            (4, -8.68219346841726006818189891453e-1),
            (5, 2.75920996994467083049415600797e1),
            (6, 2.01540675504778934086186788979e1),
            (7, -4.34898841810699588477366255144e1),
        ),
        9: (
            (0, 4.77662536438264365890433908527e-1),
            (3, -2.48811461997166764192642586468),
            (4, -5.90290826836842996371446475743e-1),
            (5, 2.12300514481811942347288949897e1),
            (6, 1.52792336328824235832596922938e1),
            (7, -3.32882109689848629194453265587e1),
            (8, -2.03312017085086261358222928593e-2),
        ),
        10: (
            (0, -9.3714243008598732571704021658e-1),
            (3, 5.18637242884406370830023853209),
            (4, 1.09143734899672957818500254654),
            (5, -8.14978701074692612513997267357),
            (6, -1.85200656599969598641566180701e1),
            (7, 2.27394870993505042818970056734e1),
            (8, 2.49360555267965238987089396762),
            (9, -3.0467644718982195003823669022),
        ),
        11: (
            (0, 2.27331014751653820792359768449),
            (3, -1.05344954667372501984066689879e1),
            (4, -2.00087205822486249909675718444),
            (5, -1.79589318631187989172765950534e1),
            (6, 2.79488845294199600508499808837e1),
            (7, -2.85899827713502369474065508674),
            (8, -8.87285693353062954433549289258),
            (9, 1.23605671757943030647266201528e1),
            (10, 6.43392746015763530355970484046e-1),
        ),
        13: (
            (0, 5.61675022830479523392909219681e-2),
            (6, 2.53500210216624811088794765333e-1),
            (7, -2.46239037470802489917441475441e-1),
            (8, -1.24191423263816360469010140626e-1),
            (9, 1.5329179827876569731206322685e-1),
            (10, 8.20105229563468988491666602057e-3),
            (11, 7.56789766054569976138603589584e-3),
            (12, -8.298e-3),
        ),
        14: (
            (0, 3.18346481635021405060768473261e-2),
            (5, 2.83009096723667755288322961402e-2),
            (6, 5.35419883074385676223797384372e-2),
            (7, -5.49237485713909884646569340306e-2),
            (10, -1.08347328697249322858509316994e-4),
            (11, 3.82571090835658412954920192323e-4),
            (12, -3.40465008687404560802977114492e-4),
            (13, 1.41312443674632500278074618366e-1),
        ),
        15: (
            (0, -4.28896301583791923408573538692e-1),
            (5, -4.69762141536116384314449447206),
            (6, 7.68342119606259904184240953878),
            (7, 4.06898981839711007970213554331),
            (8, 3.56727187455281109270669543021e-1),
            (12, -1.39902416515901462129418009734e-3),
            (13, 2.9475147891527723389556272149),
            (14, -9.15095847217987001081870187138),
        ),
    },
    b=(
        (0, 5.42937341165687622380535766363e-2),
        (5, 4.45031289275240888144113950566),
        (6, 1.89151789931450038304281599044),
        (7, -5.8012039600105847814672114227),
        (8, 3.1116436695781989440891606237e-1),
        (9, -1.52160949662516078556178806805e-1),
        (10, 2.01365400804030348374776537501e-1),
        (11, 4.47106157277725905176885569043e-2),
    ),
    stages=12,
    err_order=7,
    extra=(13, 14, 15),
)
_D8_E5 = (
    (0, 0.1312004499419488073250102996e-1),
    (5, -0.1225156446376204440720569753e1),
    (6, -0.4957589496572501915214079952),
    (7, 0.1664377182454986536961530415e1),
    (8, -0.3503288487499736816886487290),
    (9, 0.3341791187130174790297318841),
    (10, 0.8192320648511571246570742613e-1),
    (11, -0.2235530786388629525884427845e-1),
)
# the 3rd-order estimate: b minus the weights of the embedded 3rd-order formula
_D8_E3 = tuple(
    (
        j,
        bj
        - {
            0: 0.244094488188976377952755905512,
            8: 0.733846688281611857341361741547,
            11: 0.220588235294117647058823529412e-1,
        }.get(j, 0.0),
    )
    for j, bj in _D8.b
)
# dense output F3..F6 = h sum_j D[r][j] k_j (F0..F2 from the ends, see _dense_src)
_D8_D = (
    (
        (0, -0.84289382761090128651353491142e1),
        (5, 0.56671495351937776962531783590),
        (6, -0.30689499459498916912797304727e1),
        (7, 0.23846676565120698287728149680e1),
        (8, 0.21170345824450282767155149946e1),
        (9, -0.87139158377797299206789907490),
        (10, 0.22404374302607882758541771650e1),
        (11, 0.63157877876946881815570249290),
        (12, -0.88990336451333310820698117400e-1),
        (13, 0.18148505520854727256656404962e2),
        (14, -0.91946323924783554000451984436e1),
        (15, -0.44360363875948939664310572000e1),
    ),
    (
        (0, 0.10427508642579134603413151009e2),
        (5, 0.24228349177525818288430175319e3),
        (6, 0.16520045171727028198505394887e3),
        (7, -0.37454675472269020279518312152e3),
        (8, -0.22113666853125306036270938578e2),
        (9, 0.77334326684722638389603898808e1),
        (10, -0.30674084731089398182061213626e2),
        (11, -0.93321305264302278729567221706e1),
        (12, 0.15697238121770843886131091075e2),
        (13, -0.31139403219565177677282850411e2),
        (14, -0.93529243588444783865713862664e1),
        (15, 0.35816841486394083752465898540e2),
    ),
    (
        (0, 0.19985053242002433820987653617e2),
        (5, -0.38703730874935176555105901742e3),
        (6, -0.18917813819516756882830838328e3),
        (7, 0.52780815920542364900561016686e3),
        (8, -0.11573902539959630126141871134e2),
        (9, 0.68812326946963000169666922661e1),
        (10, -0.10006050966910838403183860980e1),
        (11, 0.77771377980534432092869265740),
        (12, -0.27782057523535084065932004339e1),
        (13, -0.60196695231264120758267380846e2),
        (14, 0.84320405506677161018159903784e2),
        (15, 0.11992291136182789328035130030e2),
    ),
    (
        (0, -0.25693933462703749003312586129e2),
        (5, -0.15418974869023643374053993627e3),
        (6, -0.23152937917604549567536039109e3),
        (7, 0.35763911791061412378285349910e3),
        (8, 0.93405324183624310003907691704e2),
        (9, -0.37458323136451633156875139351e2),
        (10, 0.10409964950896230045147246184e3),
        (11, 0.29840293426660503123344363579e2),
        (12, -0.43533456590011143754432175058e2),
        (13, 0.96324553959188282948394950600e2),
        (14, -0.39177261675615439165231486172e2),
        (15, -0.14972683625798562581422125276e3),
    ),
)

_TABLEAUS = {"dopri5": _DP5, "dop853": _D8}


def _rhs_src(k, z, tex, diag, fun):
    """Source lines setting ``{k}0 .. {k}6`` to the derivative of the state named ``z``.

    The written-out form of :func:`_qdot` and :func:`_wdot` (tested against
    them). Principal inertia: ``w_i' = c_i w_j w_k + tau_i / I_i`` with
    ``c_i = (I_j - I_k) / I_i`` (``i, j, k`` cyclic); full inertia:
    ``J^-1 (tau - w x J w)``. A constant torque arrives as ``u = J^-1 tau``.
    """
    qx, qy, qz, qw, wx, wy, wz = z
    lines = []
    if fun:
        lines.append(f"tx, ty, tz = tau({tex}, ({qx}, {qy}, {qz}, {qw}), ({wx}, {wy}, {wz}))")
    lines += [
        f"{k}0 = 0.5 * ({qw} * {wx} + {qy} * {wz} - {qz} * {wy})",
        f"{k}1 = 0.5 * ({qw} * {wy} - {qx} * {wz} + {qz} * {wx})",
        f"{k}2 = 0.5 * ({qw} * {wz} + {qx} * {wy} - {qy} * {wx})",
        f"{k}3 = -0.5 * ({qx} * {wx} + {qy} * {wy} + {qz} * {wz})",
    ]
    if diag:
        u = ("d0 * tx", "d1 * ty", "d2 * tz") if fun else ("u0", "u1", "u2")
        lines += [
            f"{k}4 = c0 * {wy} * {wz} + {u[0]}",
            f"{k}5 = c1 * {wz} * {wx} + {u[1]}",
            f"{k}6 = c2 * {wx} * {wy} + {u[2]}",
        ]
        return lines
    lines += [
        f"hx = J00 * {wx} + J01 * {wy} + J02 * {wz}",
        f"hy = J10 * {wx} + J11 * {wy} + J12 * {wz}",
        f"hz = J20 * {wx} + J21 * {wy} + J22 * {wz}",
        f"rx = {wy} * hz - {wz} * hy",
        f"ry = {wz} * hx - {wx} * hz",
        f"rz = {wx} * hy - {wy} * hx",
    ]
    if fun:
        lines += ["rx = tx - rx", "ry = ty - ry", "rz = tz - rz"]
        return lines + [f"{k}{4 + i} = K{i}0 * rx + K{i}1 * ry + K{i}2 * rz" for i in range(3)]
    return lines + [f"{k}{4 + i} = u{i} - (K{i}0 * rx + K{i}1 * ry + K{i}2 * rz)" for i in range(3)]


def _comb(row, i):
    """``a_0 * k0_i + a_1 * k1_i + ...`` for a row ``((j, a_j), ...)`` (zeros dropped)."""
    return " + ".join(f"{a!r} * k{j}_{i}" for j, a in row if a != 0.0)


def _stage_src(tab, s, diag, fun):
    z = tuple(f"z{i}" for i in range(7))
    lines = [f"z{i} = y{i} + h * ({_comb(tab.a[s], i)})" for i in range(7)]
    return lines + _rhs_src(f"k{s}_", z, f"t + {tab.c[s]!r} * h", diag, fun)


def _error_src(tab):
    """Lines setting ``err``: the scaled error norm of the step (<= 1: accepted)."""
    lines = []
    for i in range(7):
        lines += [f"a = abs(y{i})", f"b = abs(n{i})", f"s{i} = 1.0 / (atol + rtol * (a if a > b else b))"]
    if tab is _DP5:
        lines += [f"e{i} = h * ({_comb(_DP5_E, i)}) * s{i}" for i in range(7)]
        lines.append("err = math.sqrt((" + " + ".join(f"e{i} * e{i}" for i in range(7)) + ") / 7.0)")
        return lines
    # DOP853: |h| |e5|^2 / sqrt(n (|e5|^2 + 0.01 |e3|^2)) (Hairer's dop853.f)
    lines += [f"e{i} = ({_comb(_D8_E5, i)}) * s{i}" for i in range(7)]
    lines += [f"g{i} = ({_comb(_D8_E3, i)}) * s{i}" for i in range(7)]
    lines += [
        "e = " + " + ".join(f"e{i} * e{i}" for i in range(7)),
        "g = " + " + ".join(f"g{i} * g{i}" for i in range(7)),
        "if e == 0.0 and g == 0.0:",
        "    err = 0.0",
        "else:",
        "    err = abs(h) * e / math.sqrt((e + 0.01 * g) * 7.0)",
    ]
    return lines


def _dense_src(tab, diag, fun):
    """Lines setting ``F``: the dense-output coefficients of the step, 7 per power."""
    lines = []
    if tab is _DP5:
        names = [f"F{m}_{i}" for m in range(4) for i in range(7)]
        lines += [f"F{m}_{i} = h * ({_comb(_DP5_P[m], i)})" for m in range(4) for i in range(7)]
    else:
        for s in tab.extra:
            lines += _stage_src(tab, s, diag, fun)
        names = [f"F{m}_{i}" for m in range(7) for i in range(7)]
        for i in range(7):
            lines += [
                f"F0_{i} = n{i} - y{i}",
                f"F1_{i} = h * k0_{i} - F0_{i}",
                f"F2_{i} = 2.0 * F0_{i} - h * (k12_{i} + k0_{i})",
            ]
        lines += [f"F{3 + r}_{i} = h * ({_comb(_D8_D[r], i)})" for r in range(4) for i in range(7)]
    return lines + ["F = (" + ", ".join(names) + ")"]


def _rk_source(tab, diag, fun):
    """Source of ``rhs(t, y, tau, P)`` and ``step(t, y, h, k0, tau, P, rtol, atol, dense)``.

    ``step`` returns ``(y_new, f_new, err, F)``: the new state, its
    derivative (the next step's first stage), the error norm, and the
    dense-output coefficients when ``dense`` is true and ``err <= 1`` (else None).
    """
    if diag:
        params = "c0, c1, c2, d0, d1, d2 = P"
    else:
        params = (
            ", ".join(
                [f"J{i}{j}" for i in range(3) for j in range(3)]
                + [f"K{i}{j}" for i in range(3) for j in range(3)]
            )
            + " = P"
        )
    head = ["y0, y1, y2, y3, y4, y5, y6 = y", params]
    if not fun:
        head.append("u0, u1, u2 = tau")
    y = tuple(f"y{i}" for i in range(7))
    rhs = (
        ["def rhs(t, y, tau, P):"]
        + ["    " + x for x in head + _rhs_src("k", y, "t", diag, fun)]
        + ["    return (" + ", ".join(f"k{i}" for i in range(7)) + ")"]
    )
    body = head + [", ".join(f"k0_{i}" for i in range(7)) + " = k0"]
    for s in range(1, tab.stages):
        body += _stage_src(tab, s, diag, fun)
    n = tab.stages  # the FSAL stage: the derivative at the new solution
    body += [f"n{i} = y{i} + h * ({_comb(tab.b, i)})" for i in range(7)]
    body += _rhs_src(f"k{n}_", tuple(f"n{i}" for i in range(7)), "t + h", diag, fun)
    body += _error_src(tab)
    body += ["F = None", "if dense and err <= 1.0:"]
    body += ["    " + x for x in _dense_src(tab, diag, fun)]
    body.append(
        "return (("
        + ", ".join(f"n{i}" for i in range(7))
        + "), ("
        + ", ".join(f"k{n}_{i}" for i in range(7))
        + "), err, F)"
    )
    step = ["def step(t, y, h, k0, tau, P, rtol, atol, dense):"] + ["    " + x for x in body]
    return "\n".join(rhs + [""] + step) + "\n"


_RK_SOURCE: dict[str, str] = {}


def _compile_rk():
    import linecache

    funcs = {}
    for name, tab in _TABLEAUS.items():
        for diag in (True, False):
            for fun in (False, True):
                src = _rk_source(tab, diag, fun)
                fname = (
                    f"<attitude_fmu.dynamics: {name}, {'principal' if diag else 'full'} "
                    f"inertia, {'callable' if fun else 'constant'} torque>"
                )
                ns = {"math": math}
                exec(compile(src, fname, "exec"), ns)  # noqa: S102 (our own generated source)
                linecache.cache[fname] = (len(src), None, src.splitlines(True), fname)
                _RK_SOURCE[name, diag, fun] = src
                funcs[name, diag, fun] = (ns["rhs"], ns["step"])
    return funcs


#: (method, principal inertia, callable torque) -> (rhs, step)
_RK = _compile_rk()


@functools.lru_cache(maxsize=64)
def _inertia_params(J, Jinv):
    """``(principal, P)``: the inertia as the generated steps take it.

    A diagonal tensor gives ``P = (c0, c1, c2, 1/I0, 1/I1, 1/I2)`` with
    ``c_i = (I_j - I_k) / I_i``; any other ``P = J`` then ``J^-1``, row by row.
    """
    (a, b, c), (d, e, f), (g, h, i) = J
    if b == c == d == f == g == h == 0.0:
        return True, ((e - i) / a, (i - a) / e, (a - e) / i, 1.0 / a, 1.0 / e, 1.0 / i)
    return False, tuple(x for row in J for x in row) + tuple(x for row in Jinv for x in row)


def _torque_arg(principal, P, tau):
    """What the generated steps take as torque: a callable as is, a constant as ``J^-1 tau``."""
    if callable(tau):
        return tau
    tx, ty, tz = tau
    if principal:
        return (P[3] * tx, P[4] * ty, P[5] * tz)
    K = P[9:]
    return (
        K[0] * tx + K[1] * ty + K[2] * tz,
        K[3] * tx + K[4] * ty + K[5] * tz,
        K[6] * tx + K[7] * ty + K[8] * tz,
    )


def _adaptive_step(name, t, q, w, h, tau, J, Jinv):
    """One step of an adaptive pair's high-order formula, without step control."""
    principal, P = _inertia_params(J, Jinv)
    rhs, step = _RK[name, principal, callable(tau)]
    arg = _torque_arg(principal, P, tau)
    y = (q[0], q[1], q[2], q[3], w[0], w[1], w[2])
    yn, _, _, _ = step(t, y, h, rhs(t, y, arg, P), arg, P, 1.0, 1.0, False)
    return _normalized(yn[:4]), yn[4:]


def _step_dopri5(t, q, w, h, tau, J, Jinv):
    return _adaptive_step("dopri5", t, q, w, h, tau, J, Jinv)


def _step_dop853(t, q, w, h, tau, J, Jinv):
    return _adaptive_step("dop853", t, q, w, h, tau, J, Jinv)


_STEPPERS = {
    "rk4": _step_rk4,
    "rkmk4": _step_rkmk4,
    "splitting": _step_splitting,
    "dopri5": _step_dopri5,
    "dop853": _step_dop853,
}


def rigid_body_step(q, w, h, tau, J_rows, Jinv_rows, method="rkmk4", t=0.0):
    """One fixed step of the attitude dynamics on plain Python floats (the FMU's path).

    No validation and no numpy: the caller validates once (:func:`scalar_inertia`
    for the inertia) and calls this every step.

    Parameters
    ----------
    q : tuple of 4 floats
        Unit attitude quaternion ``(x, y, z, w)``, scalar last, at the step's start.
    w : tuple of 3 floats
        Body rate (rad/s, body axes) at the step's start.
    h : float
        Step (s); negative integrates backward (the splitting is
        time-symmetric: a step of ``-h`` undoes one of ``h`` up to rounding).
    tau : tuple of 3 floats or callable
        Body torque (N.m), held over the step; or ``tau(t, q, w) -> 3 floats``
        evaluated at the stages (``q``, ``w`` given as tuples).
    J_rows, Jinv_rows : tuple of 3 tuples of 3 floats
        Inertia tensor (kg.m2) and its inverse, from :func:`scalar_inertia`.
    method : {"rk4", "rkmk4", "splitting", "dopri5", "dop853"}
        ``"dopri5"`` and ``"dop853"`` take one step of their 5th- and 8th-order
        formulas without step control (the formulas of :func:`propagate`'s
        adaptive steps).
    t : float
        Time (s) at the step's start, passed to a callable ``tau``.

    Returns
    -------
    q, w : tuple of 4 floats, tuple of 3 floats
        Attitude (unit) and body rate after ``h``.
    """
    try:
        stepper = _STEPPERS[method]
    except KeyError:
        raise ValueError(f"Unknown `method` {method!r}; expected one of {METHODS}.") from None
    return stepper(t, q, w, h, tau, J_rows, Jinv_rows)


def scalar_inertia(J):
    """Validated inertia and its inverse as plain-float rows, for :func:`rigid_body_step`.

    Parameters
    ----------
    J : array_like, shape (3, 3) or (3,)
        Symmetric positive-definite inertia tensor (kg.m2) in body axes, or its
        3 principal moments; checked by :func:`attitude_fmu._checks.as_inertia`
        (symmetry, positive definiteness, triangle inequality).

    Returns
    -------
    J_rows, Jinv_rows : tuple of 3 tuples of 3 floats
    """
    a = as_inertia(J, "inertia")
    inv = np.linalg.inv(a)
    inv = 0.5 * (inv + inv.T)
    return (
        tuple(tuple(float(x) for x in row) for row in a),
        tuple(tuple(float(x) for x in row) for row in inv),
    )


# ---------------------------------------------------------------------------
# Torque models
# ---------------------------------------------------------------------------


def _user_torque(fun):
    """Wrap a user ``torque(t, q, w)`` (numpy in) into a checked tuple-returning callable."""

    def wrapped(t, q, w):
        r = fun(t, np.array(q), np.array(w))
        try:
            a = np.asarray(r, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"`torque` callable must return 3 numbers (N.m), got {r!r}.") from None
        if a.shape != (3,):
            raise ValueError(f"`torque` callable must return shape (3,), got {a.shape} at t={t!r}.")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"`torque` callable returned NaN or inf at t={t!r}: {a.tolist()}.")
        return (float(a[0]), float(a[1]), float(a[2]))

    return wrapped


class _Torque:
    """A torque model over time: breakpoints and one smooth piece per segment."""

    def __init__(self, torque, torque_hold):
        self.breaks = np.empty(0)
        if torque_hold not in TORQUE_HOLDS:
            raise ValueError(f"Unknown `torque_hold` {torque_hold!r}; expected one of {TORQUE_HOLDS}.")
        self.hold = torque_hold
        if torque is None:
            self.kind, self.value = "const", (0.0, 0.0, 0.0)
        elif callable(torque):
            self.kind, self.value = "callable", _user_torque(torque)
        elif isinstance(torque, (tuple, list)) and len(torque) == 2:
            tt = as_times(torque[0], "torque[0] (torque sample times)")
            tv = as_vectors(torque[1], "torque[1] (torque samples)", (tt.size, 3))
            self.kind, self.tt, self.tv = "samples", tt, tv
            self.breaks = tt
        else:
            v = as_vectors(torque, "torque", (3,))
            self.kind, self.value = "const", tuple(float(x) for x in v)

    def piece(self, t0, t1):
        """Torque on ``[t0, t1]`` (no breakpoint inside): a tuple or a callable."""
        if self.kind != "samples":
            return self.value
        tt, tv = self.tt, self.tv
        tm = 0.5 * (t0 + t1)
        k = int(np.searchsorted(tt, tm, side="right")) - 1
        if self.hold == "zoh" or k < 0 or k >= tt.size - 1:
            # zero-order hold; before the first and after the last sample the
            # end value is held (for both holds)
            return tuple(float(x) for x in tv[min(max(k, 0), tt.size - 1)])
        ta, a = float(tt[k]), tuple(float(x) for x in tv[k])
        dt = float(tt[k + 1]) - ta
        s = tuple((float(tv[k + 1][i]) - a[i]) / dt for i in range(3))

        def linear(t, q, w):
            u = t - ta
            return (a[0] + s[0] * u, a[1] + s[1] * u, a[2] + s[2] * u)

        return linear


# ---------------------------------------------------------------------------
# Batch propagation
# ---------------------------------------------------------------------------


#: Evaluations of Euler's equations per step (the splitting takes 5 exact rotations instead).
_RHS_PER_STEP = {"rk4": 4, "rkmk4": 4, "splitting": 0}


#: Most fixed steps one :func:`propagate` call takes (about 10 minutes of a
#: float stepper); a longer run is refused with a ValueError naming `step`.
MAX_STEPS = 10**8


def _propagate_fixed(method, q, w, t, torque, step, J, Jinv, stats):
    # Steps end on every output time and torque sample time: each interval
    # of the merged grid takes ceil(length / step) equal steps. The loop
    # does per interval only what the steps need; the outputs are gathered
    # in flat lists and written to the arrays a block at a time.
    w0 = w
    need = (t[-1] - t[0]) / step
    if not need <= MAX_STEPS:
        raise ValueError(
            f"`t` spans {t[-1] - t[0]:.6g} s: {need:.3g} fixed steps of `step` = {step!r} s, "
            f"more than {MAX_STEPS:.0e}; use a larger `step`, dopri5/dop853, or a shorter span."
        )
    inner = torque.breaks[(torque.breaks > t[0]) & (torque.breaks < t[-1])]
    if inner.size:
        grid = np.union1d(t, inner)
        is_out = np.isin(grid, t).tolist()
    else:
        grid, is_out = t, None
    grid = grid.tolist()
    Q = np.empty((t.size, 4))
    W = np.empty((t.size, 3))
    Q[0], W[0] = q, w
    Qf, Wf = Q.reshape(-1), W.reshape(-1)
    qbuf, wbuf = [], []
    put_q, put_w = qbuf.extend, wbuf.extend
    k0 = 1  # the output index of qbuf[0]
    stepper = _STEPPERS[method]
    samples = torque.kind == "samples"
    tau = torque.value if not samples else None
    inv_step = (1.0 - 1e-12) / step
    nsteps = 0
    a = grid[0]
    isfinite = math.isfinite
    try:
        for j in range(1, len(grid)):
            b = grid[j]
            if samples:
                tau = torque.piece(a, b)
            n = math.ceil((b - a) * inv_step)
            if n <= 1:
                n = 1
                q, w = stepper(a, q, w, b - a, tau, J, Jinv)
            else:
                h = (b - a) / n
                for i in range(n):
                    q, w = stepper(a + i * h, q, w, h, tau, J, Jinv)
                    if not isfinite(q[0] + q[1] + q[2] + q[3] + w[0] + w[1] + w[2]):
                        break
            nsteps += n
            if not isfinite(q[0] + q[1] + q[2] + q[3] + w[0] + w[1] + w[2]):
                raise DivergenceError(grid[0], b, step, w0)
            if is_out is None or is_out[j]:
                put_q(q)
                put_w(w)
                if len(wbuf) >= 3 * _DENSE_BLOCK:
                    m = len(wbuf) // 3
                    Qf[4 * k0 : 4 * (k0 + m)] = qbuf
                    Wf[3 * k0 : 3 * (k0 + m)] = wbuf
                    k0 += m
                    qbuf.clear()
                    wbuf.clear()
            a = b
    except (ArithmeticError, ValueError) as exc:
        if isinstance(exc, DivergenceError) or not (
            isinstance(exc, ArithmeticError) or str(exc) == "math domain error"
        ):
            raise  # a torque callable's own ValueError passes unchanged
        raise DivergenceError(grid[0], b, step, w0, exc) from None
    m = len(wbuf) // 3
    Qf[4 * k0 : 4 * (k0 + m)] = qbuf
    Wf[3 * k0 : 3 * (k0 + m)] = wbuf
    if stats is not None:
        stats.update(steps=nsteps, rejected=0, rhs=_RHS_PER_STEP[method] * nsteps)
    return Q, W


def _error_norm(e, y, rtol, atol):
    """RMS of ``e`` scaled by ``atol + rtol |y|`` (the initial-step heuristic's norm)."""
    s = 0.0
    for i in range(7):
        s += (e[i] / (atol + rtol * abs(y[i]))) ** 2
    return math.sqrt(s / 7.0)


def _initial_step(rhs, t, y, k1, arg, P, order, span, hmax, rtol, atol):
    """Hairer's starting step (Solving ODEs I, II.4; as scipy's ``select_initial_step``)."""
    d0 = _error_norm(y, y, rtol, atol)
    d1 = _error_norm(k1, y, rtol, atol)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, span, hmax)
    f1 = rhs(t + h0, tuple(y[i] + h0 * k1[i] for i in range(7)), arg, P)
    d2 = _error_norm(tuple(f1[i] - k1[i] for i in range(7)), y, rtol, atol) / h0
    h1 = max(1e-6, h0 * 1e-3) if max(d1, d2) <= 1e-15 else (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1, hmax)


#: Right-hand-side evaluations per step of the adaptive pairs (the first
#: stage is the previous step's last), and per dense output of a step.
_RHS_PER_ADAPTIVE_STEP = {"dopri5": 6, "dop853": 12}
_RHS_PER_DENSE = {"dopri5": 0, "dop853": 3}
#: Output times evaluated per numpy pass of the dense output.
_DENSE_BLOCK = 1 << 15


def _propagate_adaptive(name, q, w, t, torque, hmax, rtol, atol, J, Jinv, stats):
    # The state is integrated as 7 plain components (its quaternion norm
    # drifts by the global error, ~rtol); outputs are normalized. The steps
    # do not depend on the output times: they stop only at torque sample
    # times and at t[-1]. A step with output times inside it computes its
    # dense-output coefficients (floats, in the generated step); all those
    # outputs are evaluated at the end, vectorized (`_dense_eval`).
    tab = _TABLEAUS[name]
    principal, P = _inertia_params(J, Jinv)
    n = t.size
    Q = np.empty((n, 4))
    W = np.empty((n, 3))
    Q[0], W[0] = q, w
    y = (q[0], q[1], q[2], q[3], w[0], w[1], w[2])
    inner = torque.breaks[(torque.breaks > t[0]) & (torque.breaks < t[-1])]
    grid = [float(t[0])] + [float(x) for x in inner] + [float(t[-1])]
    at_end, dense = [], []  # (output index, y) at step ends; dense steps
    nrhs = nsteps = nrej = ndense = 0
    k_out = 1
    t_next = float(t[1]) if n > 1 else math.inf
    safety, fac_min, fac_max = 0.9, 0.2, 10.0
    expo = -1.0 / (tab.err_order + 1)
    per_step = _RHS_PER_ADAPTIVE_STEP[name]
    h = None
    for a, b in zip(grid[:-1], grid[1:]):
        if not b > a:
            continue
        tau = torque.piece(a, b)
        rhs, step = _RK[name, principal, callable(tau)]
        arg = _torque_arg(principal, P, tau)
        tc = a
        k1 = rhs(tc, y, arg, P)
        nrhs += 1
        if h is None:
            h = _initial_step(rhs, tc, y, k1, arg, P, tab.err_order, b - a, hmax, rtol, atol)
            nrhs += 1
        rejected = False
        while tc < b:
            h = min(h, hmax)
            last = tc + h * (1.0 + 1e-10) >= b
            hh = b - tc if last else h
            t_new = b if last else tc + hh
            want = t_next < t_new
            y_new, f_new, err, F = step(tc, y, hh, k1, arg, P, rtol, atol, want)
            nrhs += per_step
            if not err <= 1.0:  # rejected (a NaN from an overflow too)
                nrej += 1
                rejected = True
                h = hh * (fac_min if not err < math.inf else max(fac_min, safety * err**expo))
                if h < 1e-14 * max(1.0, abs(tc)):
                    raise RuntimeError(
                        f"{name}: the step fell below {h:.3g} s at t={tc!r} (rtol={rtol:g}, "
                        f"atol={atol:g}); the torque or the tolerances make the problem too stiff."
                    )
                continue
            nsteps += 1
            if t_next <= t_new:
                hi = int(np.searchsorted(t, t_new, side="right"))
                top = hi
                if t[hi - 1] == t_new:
                    top = hi - 1
                    at_end.append((top, y_new))
                if top > k_out:
                    dense.append((k_out, top, tc, hh, y, F))
                    ndense += 1
                k_out = hi
                t_next = float(t[k_out]) if k_out < n else math.inf
            y, k1, tc = y_new, f_new, t_new  # FSAL
            fac = fac_max if err == 0.0 else min(fac_max, safety * err**expo)
            if rejected:
                fac = min(1.0, fac)
                rejected = False
            if not last:
                h = hh * fac
    if at_end:
        k = np.fromiter((a[0] for a in at_end), np.int64, len(at_end))
        Q[k], W[k] = _split_state(np.array([a[1] for a in at_end]))
    for k, acc in _dense_blocks(name, t, dense):
        Q[k], W[k] = _split_state(acc)
    if stats is not None:
        stats.update(
            steps=nsteps, rejected=nrej, rhs=nrhs + _RHS_PER_DENSE[name] * ndense, dense_steps=ndense
        )
    return Q, W


def _dense_eval(name, t, Y, dense):
    """Write the dense output of the steps ``dense`` at their output times into ``Y`` (n, 7)."""
    for k, acc in _dense_blocks(name, t, dense):
        Y[k] = acc


def _dense_blocks(name, t, dense):
    """The dense output of the steps ``dense`` at their output times: ``(k, y)`` blocks.

    ``dense``: ``(lo, hi, t0, h, y0, F)`` per step, outputs ``lo .. hi-1``
    inside it. One numpy pass per block of output times: ``x = (t - t0) / h``
    and the step's polynomial in ``x`` (DOP853: ``y0 + x (F0 + (1 - x) (F1 +
    x (F2 + ...)))``, Hairer's form; dopri5: ``y0 + x (Q0 + x (Q1 + ...))``).
    """
    if not dense:
        return
    lo = np.fromiter((d[0] for d in dense), np.int64, len(dense))
    hi = np.fromiter((d[1] for d in dense), np.int64, len(dense))
    T0 = np.fromiter((d[2] for d in dense), np.float64, len(dense))
    H = np.fromiter((d[3] for d in dense), np.float64, len(dense))
    Y0 = np.array([d[4] for d in dense])
    m = 4 if name == "dopri5" else 7
    # (power, step, component): one contiguous gather per power
    F = np.ascontiguousarray(np.array([d[5] for d in dense]).reshape(len(dense), m, 7).transpose(1, 0, 2))
    counts = hi - lo
    total = int(counts.sum())
    step_of = np.repeat(np.arange(len(dense)), counts)
    out = np.arange(total) + np.repeat(lo - (np.cumsum(counts) - counts), counts)
    for s in range(0, total, _DENSE_BLOCK):
        r = step_of[s : s + _DENSE_BLOCK]
        k = out[s : s + _DENSE_BLOCK]
        x = ((t[k] - T0[r]) / H[r])[:, None]
        x1 = x if m == 4 else 1.0 - x
        acc = np.take(F[m - 1], r, axis=0)
        for j in range(m - 2, -1, -1):
            acc *= x if j % 2 or m == 4 else x1
            acc += np.take(F[j], r, axis=0)
        acc *= x
        acc += np.take(Y0, r, axis=0)
        yield k, acc


def _split_state(Y):
    """``(q, w)`` C-ordered from the 7-column states, ``q`` normalized (the arithmetic of ``qnormalize``)."""
    x, y, z, s = Y[:, 0], Y[:, 1], Y[:, 2], Y[:, 3]
    nq = np.sqrt(x * x + y * y + z * z + s * s)
    return Y[:, :4] / nq[:, None], np.ascontiguousarray(Y[:, 4:])


def propagate(
    q0: ArrayLike,
    w0: ArrayLike,
    t: ArrayLike,
    inertia: ArrayLike,
    torque: ArrayLike | Callable[..., Any] | None = None,
    method: str = "rkmk4",
    step: float | None = None,
    torque_hold: str = "zoh",
    rtol: float = 1e-9,
    atol: float = 1e-12,
    stats: dict | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Integrate the rigid-body attitude dynamics from ``(q0, w0)`` at ``t[0]``.

    .. math::

        J \\dot\\omega = \\tau - \\omega \\times J \\omega, \\qquad
        \\dot q = \\tfrac12 q \\otimes [\\omega, 0]

    Parameters
    ----------
    q0 : array_like, shape (4,)
        Attitude at ``t[0]``, ``[x, y, z, w]`` scalar last, reference to body
        (normalized; a norm farther than 1e-3 from 1 is refused).
    w0 : array_like, shape (3,)
        Body rate at ``t[0]`` (rad/s, body axes).
    t : array_like, shape (N,)
        Strictly increasing times (s); ``t[0]`` is the epoch of ``q0``, ``w0``.
    inertia : array_like, shape (3, 3) or (3,)
        Symmetric positive-definite inertia tensor (kg.m2, body axes), or the
        3 principal moments.
    torque : None, array_like (3,), callable or (t_tau, tau)
        Body torque (N.m): none; constant; ``torque(t, q, w) -> (3,)``
        (``q`` (4,), ``w`` (3,) arrays); or samples ``t_tau`` (M,) s,
        ``tau`` (M, 3) held as ``torque_hold`` says (their end values are held
        before the first and after the last sample time). Sample times inside
        ``t`` become step boundaries, so a jump never falls inside a step.
    method : {"rk4", "rkmk4", "dopri5", "dop853", "splitting"}
        The integrator (see the module docstring).
    step : float, optional
        Fixed step (s) of rk4, rkmk4 and splitting (default :data:`DEFAULT_STEP`,
        shortened so that steps end on every output time), or the largest
        step of dopri5 and dop853 (default: none; their steps end on the
        torque sample times and ``t[-1]`` only, outputs in between come from
        the dense output).
    torque_hold : {"zoh", "linear"}
        Zero-order hold or linear interpolation between torque samples.
    rtol, atol : float
        dopri5's and dop853's relative and absolute tolerances (per state
        component, quaternion components and rad/s).
    stats : dict, optional
        Filled with ``steps``, ``rejected`` and ``rhs`` (evaluations of
        Euler's equations; the splitting evaluates none, it takes 5 exact
        rotations per step); for dopri5 and dop853 also ``dense_steps``, the
        steps that computed a dense output (dop853: 3 evaluations each,
        counted in ``rhs``).

    Returns
    -------
    q : ndarray, shape (N, 4)
        Unit attitudes at ``t``, scalar last, sign-continuous.
    w : ndarray, shape (N, 3)
        Body rates at ``t`` (rad/s).

    Raises
    ------
    ValueError
        Bad shapes, NaN or inf, non-increasing ``t``, an inertia that is not
        symmetric, not positive definite or violates the triangle inequality,
        an unknown ``method``/``torque_hold``, a non-positive ``step``,
        ``rtol`` or ``atol``, a torque callable returning the wrong shape.
    """
    if method not in METHODS:
        raise ValueError(f"Unknown `method` {method!r}; expected one of {METHODS}.")
    qv = _quat.as_quaternion(q0, "q0")
    if qv.shape != (4,):
        raise ValueError(f"Expected `q0` to have shape (4,), got {qv.shape}.")
    wv = as_vectors(w0, "w0", (3,))
    tv = as_times(t, "t")
    J, Jinv = scalar_inertia(inertia)
    tq = _Torque(torque, torque_hold)
    for name, val in (("rtol", rtol), ("atol", atol)):
        v = float(as_array(val, name))
        if not v > 0.0:
            raise ValueError(f"`{name}` must be positive, got {val!r}.")
    if step is not None:
        step = float(as_array(step, "step"))
        if not step > 0.0:
            raise ValueError(f"`step` must be positive, got {step!r}.")
    q = tuple(float(x) for x in qv)
    w = tuple(float(x) for x in wv)
    if method in _TABLEAUS:
        return _propagate_adaptive(
            method, q, w, tv, tq, math.inf if step is None else step, float(rtol), float(atol), J, Jinv, stats
        )
    return _propagate_fixed(method, q, w, tv, tq, DEFAULT_STEP if step is None else step, J, Jinv, stats)


# ---------------------------------------------------------------------------
# Invariants
# ---------------------------------------------------------------------------


def angular_momentum(q, w, inertia) -> np.ndarray:
    """Inertial angular momentum ``H_ref = R(q) J w`` (kg.m2/s), shape (..., 3).

    Constant for a torque-free body.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Attitudes, scalar last, reference to body.
    w : array_like, shape (..., 3)
        Body rates (rad/s).
    inertia : array_like, shape (3, 3) or (3,)
    """
    J = as_inertia(inertia)
    return _quat.rotate(q, np.einsum("ij,...j->...i", J, np.asarray(w, dtype=np.float64)))


def rotational_energy(w, inertia) -> np.ndarray:
    """Rotational kinetic energy ``T = 1/2 w . J w`` (J), shape (...,)."""
    J = as_inertia(inertia)
    w = np.asarray(w, dtype=np.float64)
    return 0.5 * np.einsum("...i,ij,...j->...", w, J, w)


def norm_error(q) -> np.ndarray:
    """Departure from unit norm ``|q| - 1`` (dimensionless), shape (...,)."""
    q = np.asarray(q, dtype=np.float64)
    return np.sqrt(np.einsum("...i,...i->...", q, q)) - 1.0
