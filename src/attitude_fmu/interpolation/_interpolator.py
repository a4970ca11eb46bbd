"""The :class:`Interpolator`: validation, the method dispatch, evaluation in blocks."""

from __future__ import annotations

import numpy as np

from .. import _kernels
from .. import quaternion as Q
from .._checks import as_flag, as_query, as_scalar, as_times, as_vectors
from .._ops import ArrayOps
from ._branches import _branches
from ._extrapolate import CoastSegment, _check_coast, _coast, _dynamics_segment, _dynamics_states
from ._registry import (
    _check_base,
    _check_intervals,
    _check_method,
    _check_turns,
    builder,
    default_method,
    needs_rates,
)

#: Queries are evaluated in blocks of this many (fits the caches).
_BLOCK = 16384

#: From this many queries on, a form with a ``formula`` is evaluated by its
#: fused C kernel (:mod:`attitude_fmu._kernels`) where one can be compiled.
KERNEL_MIN = 4096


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
    method : str, optional
        One of :data:`METHODS`; by default ``"hermite"`` when ``w`` is given
        and ``"slerp"`` when it is not (:data:`~._registry.DEFAULT_METHOD`):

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
    base : {"two_sided", "verbatim", "mean_rate", "auto"}, optional
        ``hermite``/``polynomial``: the motion the polynomial is fitted
        around (docs/interpolation.md). ``"two_sided"`` (default,
        :data:`BASE`; with rates): ``exp(a t/2) q_i exp(b t/2)``, a constant
        reference rate ``a`` and body rate ``b`` solved from both samples and
        rates, exact for constant spin, Earth rotation and torque-free
        axisymmetric coning at any number of turns per step; on intervals
        whose rates refute it, the mean rotation. ``"verbatim"``: the
        design's formula in the components (SPICE CK type 5's).
        ``"mean_rate"``: the constant rotation joining ``q_i`` to ``q_{i+1}``
        on the branch the rates predict removed (Orekit's form; exact for a
        constant body-rate spin). ``"auto"``: verbatim, and the mean rotation
        on intervals turning more than :data:`MEAN_RATE_AUTO_ANGLE` (the
        former default). Without rates ``"two_sided"`` is ``"verbatim"``.
        Every base is per interval and keeps C1: each matches the samples'
        attitude and rate. The same base on every path: :meth:`segment`, the
        stream and the FMU.
    mean_rate : bool or "auto", optional
        The former name of ``base``: ``True`` is ``"mean_rate"``, ``False``
        ``"verbatim"``, ``"auto"`` ``"auto"`` (a ValueError when both are
        given and disagree).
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

    def __init__(
        self,
        t,
        q,
        w=None,
        method=None,
        *,
        timing="linear",
        degree=None,
        window=None,
        base=None,
        mean_rate=None,
        normalize=True,
        extrapolate=False,
        inertia=None,
        torque=None,
        step=None,
    ):
        method = _check_method(default_method(w is not None) if method is None else method)
        t = as_times(t, "t", min_count=2)
        N = t.size
        q = Q.as_quaternion(q, "q")
        if q.shape != (N, 4):
            raise ValueError(f"Expected `q` to have shape ({N}, 4), got {q.shape}.")
        _check_intervals(np.diff(t), t)
        if w is not None:
            w = as_vectors(w, "w", (N, 3))
            _check_turns(w, t)
        if needs_rates(method, timing) and w is None:
            what = "method='slerp' with timing='rates'" if method == "slerp" else f"method={method!r}"
            raise ValueError(f"{what} needs the body rates `w` (shape ({N}, 3), rad/s); got w=None.")
        if method != "slerp" and not (isinstance(timing, str) and timing == "linear"):
            raise ValueError(
                f"`timing` applies to method='slerp' only; got timing={timing!r} with method={method!r}."
            )
        if method != "polynomial":
            if degree is not None and not (method == "hermite" and degree == 3):
                raise ValueError(
                    f"`degree` applies to method='polynomial' only; got degree={degree!r} "
                    f"with method={method!r}."
                )
            if window is not None:
                raise ValueError(
                    f"`window` applies to method='polynomial' only; got window={window!r} "
                    f"with method={method!r}."
                )
        self.method = method
        self.t = t
        dt = np.diff(t)
        h = (t[-1] - t[0]) / (N - 1)
        uniform = N > 2 and np.max(np.abs(dt - h)) <= 1e-9 * h
        self._step = h if uniform else None
        self._inv_step = 1.0 / h
        self.w = w
        self.extrapolate = as_flag(extrapolate, "extrapolate")
        self.base = _check_base(base, mean_rate)
        self.normalize = as_flag(normalize, "normalize")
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
        # the method's batch builder, as its registry entry names it
        options = {"timing": timing, "degree": degree, "window": window}
        self._form = builder(method, "batch")(method, self, Qc, phi, options)
        Qc = self.q = getattr(self._form, "chain", Qc)  # the signs the two-sided bases reach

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
            raise ValueError(
                "method='propagate' needs `inertia` (shape (3, 3) or (3,), kg.m2); got inertia=None."
            )
        from .._checks import as_inertia

        self.inertia = as_inertia(inertia, "inertia")
        if torque is not None:
            torque = as_vectors(torque, "torque", (3,))
        self.torque = torque
        if step is not None:
            step = as_scalar(step, "step")
            if not step > 0.0:
                raise ValueError(f"`step` must be a positive time (s); got {step!r}.")
        self.step = step

    # ---- evaluation
    def _locate(self, tq):
        """Interval index of each time (``t[i] <= tq < t[i+1]``, the last interval for ``t[-1]``)."""
        t = self.t
        last = t.size - 2
        if self._step is not None:
            # uniform samples: the guess is off by at most one; fix it exactly
            # (t[0] <= tq <= t[-1] here, so the guess is never negative)
            x = tq - t[0]
            x *= self._inv_step
            idx = x.astype(np.intp)
            np.minimum(idx, last, out=idx)
            idx -= t[idx] > tq
            idx += t[idx + 1] <= tq
            np.minimum(idx, last, out=idx)
            return idx
        idx = np.searchsorted(t, tq, side="right") - 1
        np.clip(idx, 0, last, out=idx)
        return idx

    def _kernel(self):
        """The form's fused kernel, compiled (or loaded) on first use; None where there is none."""
        k = self.__dict__.get("_kern", False)
        if k is False:
            f = getattr(self._form, "formula", None)
            k = None if f is None else _kernels.kernel(f, self._form._G.shape[0])
            # the kernel reads the table interval-major (one more copy of it)
            self._kern_G = None if k is None else np.ascontiguousarray(self._form._G.T)
            self._kern = k
        return k

    def _eval_interior(self, tq, idx=None):
        M = tq.size
        qo = np.empty((M, 4))  # C-ordered outputs, written in place block by block
        wo = np.empty((M, 3))
        if M >= KERNEL_MIN and self._kernel() is not None:
            self._kern(self._kern_G, idx, tq, qo, wo, self.t, self._step)  # idx None: found in C
            return qo, wo
        form = self._form
        formula = getattr(form, "formula", None)
        B = getattr(form, "block", _BLOCK)
        for s in range(0, M, B):
            e = min(M, s + B)
            ib = self._locate(tq[s:e]) if idx is None else idx[s:e]
            q_out, w_out = qo[s:e].T, wo[s:e].T
            if formula is None:
                form.evaluate(ib, tq[s:e], q_out, w_out)
                continue
            # the form's one formula on the block's gathered columns (as the kernel runs it)
            q, rq, w, rw = formula(np.take(form._G, ib, axis=1), tq[s:e], ArrayOps)
            for k in range(4):
                np.multiply(q[k], rq, out=q_out[k])
            for k in range(3):
                np.multiply(w[k], rw, out=w_out[k])
        return qo, wo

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
        end_is_sample = self.method == "propagate"  # interval i ends just before sample i+1
        if not end_is_sample and (
            not self.extrapolate or (tq.size and tq.min() >= t[0] and tq.max() <= t[-1])
        ):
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
        samples).
        """
        N = self.t.size
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i <= N - 1:
            raise ValueError(
                f"`i` must be an interval index in [0, {N - 1}] ({N - 1} = past the "
                f"newest sample); got {i!r}."
            )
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
        return CoastSegment(float(t0), tuple(q0.tolist()), tuple(np.asarray(w0).tolist()))


def interpolate(t, q, t_query, w=None, method=None, **options):
    """Attitude and body rate at ``t_query``: ``Interpolator(t, q, w, method, **options)(t_query)``.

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
    method : str, optional
        A name in :data:`METHODS`; by default ``"hermite"`` with ``w`` and
        ``"slerp"`` without (:data:`~._registry.DEFAULT_METHOD`).
    **options
        Keywords of :class:`Interpolator`.

    Returns
    -------
    q : ndarray, shape (M, 4)
    w : ndarray, shape (M, 3)
    """
    return Interpolator(t, q, w, method, **options)(t_query)
