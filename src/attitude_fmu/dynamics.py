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
    ``step``), with the 4th-order dense output at the requested times.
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
method's mathematics.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from . import quaternion as _quat
from ._checks import as_array, as_inertia, as_times, as_vectors
from ._scalar import qexp, qmul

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
METHODS = ("rk4", "rkmk4", "dopri5", "splitting")
#: The integrators with a fixed step; :func:`rigid_body_step` also accepts
#: ``"dopri5"`` (one step of its 5th-order formula, no step control).
FIXED_STEP_METHODS = ("rk4", "rkmk4", "splitting")
#: Default fixed step (s) of the fixed-step methods. At body rates near
#: 1 rad/s it leaves rk4/rkmk4 4e-9 rad/s off after 100 s of tumbling
#: (bench/dynamics.py); the error scales as (|w| h)^4. ``dopri5`` has no
#: largest step by default.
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
            f"({wn * step:.3g} rad per step); use a smaller `step`.")


def _finite(q, w):
    return (math.isfinite(q[0] + q[1] + q[2] + q[3])
            and math.isfinite(w[0] + w[1] + w[2]))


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
                raise DivergenceError(t if t0 is None else t0, t + n * h, abs(h),
                                      w if w0 is None else w0)
    except (ArithmeticError, ValueError) as exc:
        if isinstance(exc, DivergenceError) or not (
                isinstance(exc, ArithmeticError) or str(exc) == "math domain error"):
            raise  # a torque callable's own ValueError passes unchanged
        raise DivergenceError(t if t0 is None else t0, t + n * h, abs(h),
                              w if w0 is None else w0, exc) from None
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
    return (0.5 * (qw * wx + qy * wz - qz * wy),
            0.5 * (qw * wy - qx * wz + qz * wx),
            0.5 * (qw * wz + qx * wy - qy * wx),
            -0.5 * (qx * wx + qy * wy + qz * wz))


def _normalized(q):
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return (x / n, y / n, z / n, w / n)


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
    return (wx + 0.5 * cx + (py * cz - pz * cy) / 12.0,
            wy + 0.5 * cy + (pz * cx - px * cz) / 12.0,
            wz + 0.5 * cz + (px * cy - py * cx) / 12.0)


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


def _step_rkmk4(t, q, w, h, tau, J, Jinv, _raw=False):
    # RK4 on (phi, w) with phi(0) = 0, q = q_n (x) exp(phi / 2). Stage
    # attitudes are only needed by a torque that depends on them.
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
    qn = _expmap(q, phi)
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
    s2 = 2.0 * s * c      # sin(alpha)
    c2 = 2.0 * s * s      # 1 - cos(alpha)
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


# Dormand-Prince 5(4) tableau, error weights and dense-output polynomial
# (Dormand & Prince 1980; Shampine 1986 dense output), as in scipy's RK45.
_DP_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0)
_DP_A = ((),
         (1 / 5,),
         (3 / 40, 9 / 40),
         (44 / 45, -56 / 15, 32 / 9),
         (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
         (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656))
_DP_B = (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84)
_DP_E = (-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40)
_DP_P = ((1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432),
         (0.0, 0.0, 0.0, 0.0),
         (0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799),
         (0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072),
         (0.0, 127303824393 / 49829197408, -318862633887 / 49829197408,
          701980252875 / 199316789632),
         (0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844),
         (0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423))


def _rhs7(t, y, tau, J, Jinv):
    """Right-hand side of the 7-state ``y = (q, w)`` (the stage ``q`` is used as is)."""
    q = (y[0], y[1], y[2], y[3])
    w = (y[4], y[5], y[6])
    return _qdot(q, w) + _wdot(w, tau(t, q, w) if callable(tau) else tau, J, Jinv)


def _dopri_stages(t, y, h, k1, tau, J, Jinv):
    """The six stages after ``k1`` and the 5th-order solution: ``(y_new, [k1..k7])``."""
    K = [k1]
    for s in range(1, 6):
        a = _DP_A[s]
        ys = tuple(y[i] + h * sum(a[j] * K[j][i] for j in range(s)) for i in range(7))
        K.append(_rhs7(t + _DP_C[s] * h, ys, tau, J, Jinv))
    y_new = tuple(y[i] + h * sum(_DP_B[j] * K[j][i] for j in range(6)) for i in range(7))
    K.append(_rhs7(t + h, y_new, tau, J, Jinv))
    return y_new, K


def _step_dopri5(t, q, w, h, tau, J, Jinv):
    y = tuple(q) + tuple(w)
    y_new, _ = _dopri_stages(t, y, h, _rhs7(t, y, tau, J, Jinv), tau, J, Jinv)
    return _normalized(y_new[:4]), y_new[4:]


_STEPPERS = {"rk4": _step_rk4, "rkmk4": _step_rkmk4, "splitting": _step_splitting,
             "dopri5": _step_dopri5}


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
    method : {"rk4", "rkmk4", "splitting", "dopri5"}
        ``"dopri5"`` takes one step of its 5th-order formula without step control.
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
    return (tuple(tuple(float(x) for x in row) for row in a),
            tuple(tuple(float(x) for x in row) for row in inv))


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


def _segments(t, breaks):
    """Integration segments: output times merged with the torque breakpoints inside."""
    inner = breaks[(breaks > t[0]) & (breaks < t[-1])]
    grid = np.union1d(t, inner)
    return [float(x) for x in grid], {float(x): k for k, x in enumerate(t)}


#: Evaluations of Euler's equations per step (the splitting takes 5 exact rotations instead).
_RHS_PER_STEP = {"rk4": 4, "rkmk4": 4, "splitting": 0}


#: Most fixed steps one :func:`propagate` call takes (about 10 minutes of a
#: float stepper); a longer run is refused with a ValueError naming `step`.
MAX_STEPS = 10**8


def _propagate_fixed(method, q, w, t, torque, step, J, Jinv, stats):
    w0 = w
    need = (t[-1] - t[0]) / step
    if not need <= MAX_STEPS:
        raise ValueError(f"`t` spans {t[-1] - t[0]:.6g} s: {need:.3g} fixed steps of `step` = {step!r} s, "
                         f"more than {MAX_STEPS:.0e}; use a larger `step`, dopri5, or a shorter span.")
    grid, out_index = _segments(t, torque.breaks)
    Q = np.empty((t.size, 4))
    W = np.empty((t.size, 3))
    Q[0], W[0] = q, w
    nsteps = 0
    for a, b in zip(grid[:-1], grid[1:]):
        tau = torque.piece(a, b)
        n = max(1, math.ceil((b - a) / step * (1.0 - 1e-12)))
        h = (b - a) / n
        q, w = fixed_steps(method, a, q, w, h, n, tau, J, Jinv, w0=w0, t0=grid[0])
        nsteps += n
        k = out_index.get(b)
        if k is not None:
            Q[k], W[k] = q, w
    if stats is not None:
        stats.update(steps=nsteps, rejected=0, rhs=_RHS_PER_STEP[method] * nsteps)
    return Q, W


def _error_norm(e, y, y_new, rtol, atol):
    s = 0.0
    for i in range(7):
        sc = atol + rtol * max(abs(y[i]), abs(y_new[i]))
        s += (e[i] / sc) ** 2
    return math.sqrt(s / 7.0)


def _propagate_dopri5(q, w, t, torque, hmax, rtol, atol, J, Jinv, stats):
    # The state is integrated as 7 plain components (its quaternion norm
    # drifts by the global error, ~rtol); outputs are normalized.
    grid, _ = _segments(t, torque.breaks)
    out_t = [float(x) for x in t]
    Q = np.empty((t.size, 4))
    W = np.empty((t.size, 3))
    Q[0], W[0] = q, w
    y = tuple(q) + tuple(w)
    nrhs = nsteps = nrej = 0
    k_out = 1
    safety, fac_min, fac_max = 0.9, 0.2, 10.0
    h = None
    for a, b in zip(grid[:-1], grid[1:]):
        tau = torque.piece(a, b)
        tc = a
        k1 = _rhs7(tc, y, tau, J, Jinv)
        nrhs += 1
        if h is None:
            # Hairer's initial step (as scipy's select_initial_step), order 5
            d0 = _error_norm(y, y, y, rtol, atol)
            d1 = _error_norm(k1, y, y, rtol, atol)
            h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
            h0 = min(h0, b - a, hmax)
            y1 = tuple(y[i] + h0 * k1[i] for i in range(7))
            f1 = _rhs7(tc + h0, y1, tau, J, Jinv)
            nrhs += 1
            d2 = _error_norm(tuple(f1[i] - k1[i] for i in range(7)), y, y, rtol, atol) / h0
            h1 = (max(1e-6, h0 * 1e-3) if max(d1, d2) <= 1e-15
                  else (0.01 / max(d1, d2)) ** 0.2)
            h = min(100.0 * h0, h1, hmax)
        while tc < b:
            h = min(h, hmax)
            last = tc + h * (1.0 + 1e-10) >= b
            hh = b - tc if last else h
            y_new, K = _dopri_stages(tc, y, hh, k1, tau, J, Jinv)
            nrhs += 6
            e = tuple(hh * sum(_DP_E[j] * K[j][i] for j in range(7)) for i in range(7))
            err = _error_norm(e, y, y_new, rtol, atol)
            if not err <= 1.0:  # rejected (a NaN from an overflow too)
                nrej += 1
                h = hh * (fac_min if not err < math.inf else max(fac_min, safety * err ** -0.2))
                if h < 1e-14 * max(1.0, abs(tc)):
                    raise RuntimeError(
                        f"dopri5: the step fell below {h:.3g} s at t={tc!r} (rtol={rtol:g}, "
                        f"atol={atol:g}); the torque or the tolerances make the problem too stiff.")
                continue
            t_new = b if last else tc + hh
            # dense output at every requested time inside (tc, t_new]
            while k_out < len(out_t) and out_t[k_out] <= t_new:
                to = out_t[k_out]
                if to == t_new:
                    yo = y_new
                else:
                    th = (to - tc) / hh
                    pw = (th, th * th, th ** 3, th ** 4)
                    cj = [sum(_DP_P[j][m] * pw[m] for m in range(4)) for j in range(7)]
                    yo = tuple(y[i] + hh * sum(cj[j] * K[j][i] for j in range(7))
                               for i in range(7))
                Q[k_out] = _normalized(yo[:4])
                W[k_out] = yo[4:]
                k_out += 1
            y, k1, tc = y_new, K[6], t_new   # FSAL
            nsteps += 1
            fac = fac_max if err == 0.0 else min(fac_max, safety * err ** -0.2)
            if not last:
                h = hh * fac
    if stats is not None:
        stats.update(steps=nsteps, rejected=nrej, rhs=nrhs)
    return Q, W


def propagate(q0, w0, t, inertia, torque=None, method="rkmk4", step=None,
              torque_hold="zoh", rtol=1e-9, atol=1e-12, stats=None):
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
    method : {"rk4", "rkmk4", "dopri5", "splitting"}
        The integrator (see the module docstring).
    step : float, optional
        Fixed step (s) of rk4, rkmk4 and splitting (default :data:`DEFAULT_STEP`,
        shortened so that steps end on every output time), or the largest
        step of dopri5 (default: none).
    torque_hold : {"zoh", "linear"}
        Zero-order hold or linear interpolation between torque samples.
    rtol, atol : float
        dopri5's relative and absolute tolerances (per state component,
        quaternion components and rad/s).
    stats : dict, optional
        Filled with ``steps``, ``rejected`` and ``rhs`` (evaluations of
        Euler's equations; the splitting evaluates none, it takes 5 exact
        rotations per step).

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
    if method == "dopri5":
        return _propagate_dopri5(q, w, tv, tq, math.inf if step is None else step,
                                 float(rtol), float(atol), J, Jinv, stats)
    return _propagate_fixed(method, q, w, tv, tq,
                            DEFAULT_STEP if step is None else step, J, Jinv, stats)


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
