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

* ``linear``, ``hermite``, ``polynomial`` with ``base="verbatim"``: ``A = 1``,
  ``phi = 0``, ``p`` the design's polynomial in the components;
* the same with ``base="mean_rate"``: ``A = q_i``, ``phi`` the rotation that
  joins ``q_i`` to ``q_{i+1}`` on the branch the rates predict, ``f(u) = u``,
  and ``p`` fitted to what is left (``p = 1`` for a constant-rate spin);
* ``slerp``: ``A = q_i``, ``p = 1``, ``f`` the timing.

``hermite`` and ``polynomial`` with rates and ``base="two_sided"`` (the
default, :data:`BASE`) use the form ``q = q_i exp(u x/2) exp(u y/2) p/|p|``
of :mod:`._two_sided` (a constant reference rate and a constant body rate
solved per interval), on every path: batch, :meth:`Interpolator.segment`
and the stream's per-sample builder run the same kernels.

``A (x) p`` and ``A (x) [e, 0] (x) p`` (``e = phi/|phi|``) and both
numerators of ``w`` are polynomials in ``u``, precomputed per interval, so an
evaluation costs Horner sums and one ``sin``/``cos``. ``squad`` and
``propagate`` (the rigid-body dynamics of :mod:`attitude_fmu.dynamics`) have
their own evaluators.

One source per formula: every kernel (branch, fits, timings, form
coefficients and evaluation, squad, coasting) is written once on components
that are arrays over intervals or queries in batch and Python floats per
step (:mod:`attitude_fmu._ops`). :meth:`Interpolator.segment` and the
stream's per-sample builder (:func:`._segment.build_segment`) run the same
code on floats, with no numpy inside the call.

Branches: without rates every interval takes the short way; with rates the
sign and the number of turns come from them (see :func:`._branches.branch`), and
:attr:`Interpolator.ambiguous` flags the design's pi/T rule.
See docs/interpolation.md for the methods and docs/accuracy.md for errors.

Layout of the package (one concern per module): :mod:`._registry` (the
method registry and the checks every path shares), :mod:`._branches` (sign
chain and rotation of each interval), :mod:`._form` (the form above: its
coefficients and its evaluator), :mod:`._fits` (windows and fits of ``p``),
:mod:`._timing` (slerp's time functions), :mod:`._two_sided` (the two-sided
base: its solver and its form), :mod:`._squad`,
:mod:`._extrapolate` (coasting and the rigid-body dynamics),
:mod:`._interpolator` (the public class), :mod:`._segment` (an interval
on floats from the samples around it).
"""

from __future__ import annotations

from ._branches import AMBIGUOUS_ANGLE
from ._interpolator import Interpolator, interpolate
from ._registry import (  # noqa: F401
    BASE,
    BASES,
    DEFAULT_METHOD,
    MAX_ANGLE_PER_STEP,
    MEAN_RATE,
    MEAN_RATE_AUTO_ANGLE,
    METHODS,
    MIN_INTERVAL,
    MethodSpec,
    default_method,
    needs_rates,
    uses_rates,
    window,
)
from ._timing import TIMINGS

__all__ = [
    "AMBIGUOUS_ANGLE",
    "BASE",
    "BASES",
    "DEFAULT_METHOD",
    "MAX_ANGLE_PER_STEP",
    "MEAN_RATE",
    "MEAN_RATE_AUTO_ANGLE",
    "METHODS",
    "TIMINGS",
    "Interpolator",
    "MethodSpec",
    "default_method",
    "interpolate",
    "needs_rates",
    "uses_rates",
    "window",
]
