"""Beyond the samples: constant-rate coasting and the rigid-body dynamics (method ``propagate``)."""

from __future__ import annotations

import numpy as np

from .. import _scalar as S
from .._ops import ArrayOps, FloatOps
from ..dynamics import MAX_STEPS, DivergenceError, _step_rkmk4, fixed_steps, scalar_inertia
from ._registry import MAX_ANGLE_PER_STEP

#: Default integration step (s) of the rigid-body propagation everywhere: method
#: ``propagate``, dynamic extrapolation and the FMU's plant past the newest
#: sample (rkmk4 errors ~1e-13 rad over 0.5 s at 5 rad/s; 0.01 s gives ~1e-9).
PROPAGATION_STEP = 1e-3

#: Times within this relative rounding (of |t|) of a grid point are taken at
#: the grid point: the time itself is not known better.
_ON_GRID = 8.0 * 2.220446049250313e-16


def grid_point(t, t0, hs, ops):
    """Where a propagation from ``t0`` on the grid ``t0 + k hs`` stands at ``t``.

    Returns ``(x, k, rest, near)``: ``x = (t - t0) / hs`` steps, the grid
    index ``k`` at or before ``t`` (0 at or before ``t0``; a time within
    rounding ``near`` of a grid point is that grid point: a caller stepping
    by the grid's step lands there, and then pays one step, not two), and the
    partial step ``rest = (t - t0) - k hs`` taken from it when
    ``rest * sign(hs) > near``.
    """
    x = (t - t0) / hs
    h = ops.fabs(hs)
    near = _ON_GRID * ops.maximum(ops.maximum(ops.fabs(t), ops.fabs(t0)), h)
    n = ops.round(x)
    k = ops.select(x > 0.0, ops.select(ops.fabs(x - n) * h <= near, n, ops.floor(x)), 0.0)
    return x, k, (t - t0) - k * hs, near


def _check_steps(x, t, h, t0):
    if not x <= MAX_STEPS:
        raise ValueError(
            f"`t_query` {t!r} is {x:.3g} steps of `step` = {h!r} s from the "
            f"sample at {t0!r}, more than {MAX_STEPS:.0e}; use a larger `step`."
        )


def coast(q, w, dt, ops):
    """Attitude after ``dt`` (s) at the constant body rate ``w``: ``q (x) exp(w dt / 2)``.

    :func:`attitude_fmu._scalar.coast` with the backend's exponential.
    """
    return S.coast(q, w, dt, ops.qexp)


class CoastSegment:
    """Attitude at constant body rate from an end sample (:func:`coast` on floats)."""

    __slots__ = ("ambiguous", "q0", "t0", "w0")

    def __init__(self, t0, q0, w0):
        self.t0, self.q0, self.w0 = t0, q0, w0
        self.ambiguous = False

    def __call__(self, t):
        return coast(self.q0, self.w0, float(t) - self.t0, FloatOps), self.w0


def _coast(q0, w0, dt):
    """:func:`coast` over query offsets ``dt`` (M,): q (M, 4), w (M, 3)."""
    q = coast(tuple(np.asarray(q0, dtype=float)), tuple(np.asarray(w0, dtype=float)), dt, ArrayOps)
    return np.stack(np.broadcast_arrays(*q), axis=1), np.broadcast_to(w0, (len(dt), 3)).copy()


def _check_coast(w0, dt):
    """Refuse an extrapolation that turns by more than :data:`MAX_ANGLE_PER_STEP`."""
    turn = float(np.sqrt(np.dot(w0, w0))) * float(np.max(np.abs(dt), initial=0.0))
    if not turn <= MAX_ANGLE_PER_STEP:
        raise ValueError(
            f"`t_query` extrapolates {float(np.max(np.abs(dt))):.6g} s past the samples, "
            f"a turn of {turn:.3g} rad at the end rate; more than "
            f"{MAX_ANGLE_PER_STEP:g} rad has lost its attitude to rounding."
        )


def is_isotropic(J):
    """Whether the inertia rows ``J`` are ``d I`` exactly (a torque-free body then coasts)."""
    d = J[0][0]
    return all(J[i][j] == (d if i == j else 0.0) for i in range(3) for j in range(3))


class DynamicsSegment:
    """Rigid-body propagation from one state on Python floats: ``seg(t) -> (q, w)`` tuples.

    The one propagation policy of the package and of the FMU's plant: fixed
    steps of ``h`` (s) of ``dynamics.rigid_body_step`` (rkmk4) from
    ``(q0, w0)`` at ``t0`` along the grid ``t0 + k h`` (``t0 - k h`` for
    ``direction = -1``), then one partial step to ``t``; with the torque
    ``tau`` (N.m, body) constant. A torque-free isotropic body coasts in
    closed form (:func:`coast`, what the steps give to rounding). The latest
    grid state is kept, so a caller moving forward in time pays one step per
    grid point passed; moving back restarts from ``t0``.
    """

    __slots__ = (
        "J",
        "Jinv",
        "_k",
        "_q",
        "_w",
        "ambiguous",
        "coasting",
        "direction",
        "h",
        "q0",
        "t0",
        "tau",
        "w0",
    )

    def __init__(self, t0, q0, w0, h, tau, J, Jinv, direction=1.0):
        self.t0, self.q0, self.w0, self.h, self.tau = t0, q0, w0, h, tau
        self.J, self.Jinv, self.direction = J, Jinv, direction
        self.coasting = tau[0] == 0.0 and tau[1] == 0.0 and tau[2] == 0.0 and is_isotropic(J)
        self.ambiguous = False
        self._k, self._q, self._w = 0, q0, w0

    def steps_to(self, t):
        """Integration steps a call at ``t`` takes from the kept grid state (0 when coasting)."""
        if self.coasting:
            return 0.0
        x = (float(t) - self.t0) / (self.h * self.direction)
        return x - self._k if x >= self._k else x

    def __call__(self, t):
        t = float(t)
        if self.coasting:
            return coast(self.q0, self.w0, t - self.t0, FloatOps), self.w0
        hs = self.h * self.direction
        _check_steps((t - self.t0) / hs, t, self.h, self.t0)
        _, k, rest, near = grid_point(t, self.t0, hs, FloatOps)
        k = int(k)
        if k < self._k:
            self._k, self._q, self._w = 0, self.q0, self.w0
        q, w = self._q, self._w
        J, Jinv, tau = self.J, self.Jinv, self.tau
        try:
            if self._k < k:
                q, w = fixed_steps("rkmk4", self.t0 + self._k * hs, q, w, hs, k - self._k, tau, J, Jinv)
                self._k = k
            self._q, self._w = q, w
            if rest * self.direction > near:
                q, w = fixed_steps("rkmk4", t - rest, q, w, rest, 1, tau, J, Jinv)
        except DivergenceError as exc:
            self._k, self._q, self._w = 0, self.q0, self.w0
            raise DivergenceError(self.t0, t, self.h, self.w0, exc.cause) from None
        return q, w

    def rebase(self):
        """Move the start to the kept grid state (the same grid; forgets the earlier part)."""
        if self._k and not self.coasting:
            self.t0 = self.t0 + self._k * self.h * self.direction
            self.q0, self.w0 = self._q, self._w
            self._k = 0


def _dynamics_states(seg, tq):
    """:class:`DynamicsSegment` over queries ``tq`` (M,), taken in time order."""
    order = np.argsort(tq * seg.direction, kind="stable")
    qo = np.empty((tq.size, 4))
    wo = np.empty((tq.size, 3))
    for k in order:
        qo[k], wo[k] = seg(float(tq[k]))
    return qo, wo


class _Propagation:
    """Method ``propagate``: interval i integrates the dynamics from sample i (C0 at best).

    :meth:`evaluate` is :class:`DynamicsSegment` over many queries at once:
    the intervals the queries fall in are stepped together on their grids
    (one ``rigid_body_step`` on arrays per grid step, over the intervals
    still stepping), each query takes the state at its grid point
    (:func:`grid_point`) and one vectorized partial step from there: what
    the float path computes, to rounding (the float path also removes the
    rounding from the norm after each step).
    """

    #: Queries per :meth:`evaluate` call (the grid is stepped once per call).
    block = 1 << 18

    def __init__(self, itp, Qc):
        self._J, self._Jinv = J, Jinv = scalar_inertia(itp.inertia)
        self._tau = tau = (0.0, 0.0, 0.0) if itp.torque is None else tuple(float(x) for x in itp.torque)
        self._h = PROPAGATION_STEP if itp.step is None else itp.step
        self._t, self._q, self._w = itp.t, Qc, itp.w
        self._coasting = tau == (0.0, 0.0, 0.0) and is_isotropic(J)

    def evaluate(self, idx, tq, q_out, w_out):
        t0 = self._t[idx]
        W0 = self._w[idx].T
        if self._coasting:
            q = coast(tuple(self._q[idx].T), tuple(W0), tq - t0, ArrayOps)
            for k in range(4):
                q_out[k] = q[k]
            w_out[...] = W0
            return
        h, tau, J, Jinv = self._h, self._tau, self._J, self._Jinv
        x = (tq - t0) / h
        far = ~(x <= MAX_STEPS)
        if far.any():
            j = int(np.argmax(far))
            _check_steps(x[j], float(tq[j]), h, float(t0[j]))
        _, k, rest, near = grid_point(tq, t0, h, ArrayOps)
        k = k.astype(np.intp)
        # the intervals by their last grid index, descending: the ones still stepping are a prefix
        U, inv = np.unique(idx, return_inverse=True)
        kmax = np.zeros(U.size, dtype=np.intp)
        np.maximum.at(kmax, inv, k)
        order = np.argsort(-kmax, kind="stable")
        pos = np.empty_like(order)
        pos[order] = np.arange(U.size)
        col = pos[inv]  # each query's column in the state arrays
        kmax = kmax[order]
        neg = -kmax
        Qs = np.ascontiguousarray(self._q[U[order]].T)
        Ws = np.ascontiguousarray(self._w[U[order]].T)
        byk = np.argsort(k, kind="stable")
        vals, first = np.unique(k[byk], return_index=True)
        last = np.append(first[1:], byk.size)
        with np.errstate(all="ignore"):
            j = 0
            for v, a, b in zip(vals.tolist(), first.tolist(), last.tolist()):
                while j < v:  # step every interval whose queries reach past grid point j
                    n = int(np.searchsorted(neg, -j))
                    qn, wn = _step_rkmk4(
                        0.0, tuple(Qs[:, :n]), tuple(Ws[:, :n]), h, tau, J, Jinv, True, ArrayOps.qexp
                    )
                    Qs[:, :n] = qn
                    Ws[:, :n] = wn
                    j += 1
                sel = byk[a:b]
                c = col[sel]
                q_out[:, sel] = Qs[:, c]
                w_out[:, sel] = Ws[:, c]
            part = np.nonzero(rest > near)[0]
            for a in range(0, part.size, 65536):
                sel = part[a : a + 65536]
                qn, wn = _step_rkmk4(
                    0.0,
                    tuple(q_out[:, sel]),
                    tuple(w_out[:, sel]),
                    rest[sel],
                    tau,
                    J,
                    Jinv,
                    True,
                    ArrayOps.qexp,
                )
                q_out[:, sel] = qn
                w_out[:, sel] = wn
        bad = ~(np.isfinite(q_out).all(axis=0) & np.isfinite(w_out).all(axis=0))
        if bad.any():
            j = int(np.argmax(bad))
            raise DivergenceError(float(t0[j]), float(tq[j]), h, W0[:, j].tolist())

    def segment(self, i, direction=1.0):
        t, q, w = self._t, self._q, self._w
        return DynamicsSegment(
            float(t[i]),
            tuple(q[i].tolist()),
            tuple(w[i].tolist()),
            self._h,
            self._tau,
            self._J,
            self._Jinv,
            direction,
        )


def build_batch(method, itp, Qc, phi, options):
    """Method ``propagate`` over every interval (the registry's ``batch`` builder)."""
    return _Propagation(itp, Qc)


def _dynamics_segment(itp, t0, q0, w0, direction):
    J, Jinv = scalar_inertia(itp.inertia)
    tau = (0.0, 0.0, 0.0) if itp.torque is None else tuple(float(x) for x in itp.torque)
    h = PROPAGATION_STEP if itp.step is None else itp.step
    return DynamicsSegment(
        float(t0), tuple(np.asarray(q0).tolist()), tuple(np.asarray(w0).tolist()), h, tau, J, Jinv, direction
    )
