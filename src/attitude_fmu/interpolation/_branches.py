"""Branches: the sign chain and the rotation vector of each interval (the pi/T rule).

One kernel, :func:`branch`, on components (floats on the per-step path,
arrays over intervals in batch; see :mod:`attitude_fmu._ops`).
"""

from __future__ import annotations

import math

import numpy as np

from .. import _scalar as S
from .._ops import ArrayOps

#: From positions alone an interval is flagged ambiguous when its short-way
#: angle exceeds this (rad): a modest rate error then makes the other way
#: round as likely (the design's pi/T rule).
AMBIGUOUS_ANGLE = 0.9 * math.pi

#: Below this norm of vec(q_i* q_{i+1}) the rotation axis of the relative
#: attitude is rounding noise; the axis then comes from the rates.
_AXIS_MIN = 1e-4

_TWO_PI = 2.0 * math.pi


def round_parity(x, odd, ops):
    """Nearest integer to ``x``, or nearest odd (``odd`` True) / even (False) integer."""
    if odd is None:
        return ops.round(x)
    o = ops.select(odd, 1.0, 0.0)
    return 2.0 * ops.round((x - o) / 2.0) + o


def nearest_branch(d, pred, sign, ops):
    """Rotation vector ``phi`` with ``exp(phi/2) = +-d`` nearest to ``pred`` (rad).

    ``d`` a unit relative attitude (4 components), ``pred`` a predicted
    rotation vector (3 components). The candidates are ``(2 theta + 2 pi k) e``
    for the axis ``e`` and half-angle ``theta`` of ``d``, with ``exp(phi/2) =
    (-1)^k d``. ``sign`` (+-1), when not None, fixes ``(-1)^k`` (candidates
    4 pi apart). Returns ``phi`` and ``flip`` (True where ``exp(phi/2) = -d``).
    Where ``d`` is within 1e-4 of +-1 its axis is rounding noise: the axis is
    then taken from ``pred``, the turns from ``|pred|``, and the small rest of
    ``d`` added (``exp(phi/2)`` is then ``+-d`` to within ~1e-4 |k|).
    """
    vx, vy, vz, c = d
    return _nearest(d, ops.sqrt(vx * vx + vy * vy + vz * vz), pred, sign, ops)


def _nearest(d, s, pred, sign, ops):
    """:func:`nearest_branch` with ``s = |vec(d)|`` given (:func:`branch` has it)."""
    vx, vy, vz, c = d
    px, py, pz = pred
    # the axis of d; where d is within 1e-4 of +-1 (bad) phi and flip are replaced below, so
    # what e is there does not matter (v itself: finite)
    sd = ops.select(s > _AXIS_MIN, s, 1.0)
    ex, ey, ez = vx / sd, vy / sd, vz / sd
    theta = ops.atan2(s, c)  # [0, pi]
    x = ((px * ex + py * ey + pz * ez) - 2.0 * theta) / _TWO_PI
    k = round_parity(x, None if sign is None else sign < 0.0, ops)
    a = 2.0 * theta + _TWO_PI * k
    phi = (a * ex, a * ey, a * ez)
    flip = (k % 2) != 0
    bad = s <= _AXIS_MIN
    if ops.any(bad):
        # the axis from pred (the x axis where pred = 0)
        pn = ops.sqrt(px * px + py * py + pz * pz)
        pos = pn > 0.0
        pd = ops.select(pos, pn, 1.0)
        ep = (ops.select(pos, px / pd, 1.0), ops.select(pos, py / pd, 0.0), ops.select(pos, pz / pd, 0.0))
        sig = ops.select(c < 0.0, -1.0, 1.0)
        lx, ly, lz = ops.qlog((vx * sig, vy * sig, vz * sig, c * sig))
        # exp(phi/2) = (-1)^m sig d: m odd where the wanted sign differs from sig
        odd = None if sign is None else (sign * sig) < 0.0
        m = round_parity(pn / _TWO_PI, odd, ops)
        b = _TWO_PI * m
        phi = (
            ops.select(bad, b * ep[0] + 2.0 * lx, phi[0]),
            ops.select(bad, b * ep[1] + 2.0 * ly, phi[1]),
            ops.select(bad, b * ep[2] + 2.0 * lz, phi[2]),
        )
        flip = ops.select(bad, (sig * ops.select(m % 2 != 0, -1.0, 1.0)) < 0.0, flip)
    return phi, flip


def branch(qa, qb, T, wa, wb, ops):
    """Rotation of one interval (or of each, in batch) from its end samples.

    Without rates (``wa`` None) the short way (``|phi| <= pi``). With rates,
    the rotation joining the samples that lies nearest to the rate
    prediction ``T (w_a + w_b) / 2``, any angle (turns included); the sign
    of ``q_b`` from where the attitudes coasted half a step from both ends
    meet.

    Parameters
    ----------
    qa, qb : 4 components
        Unit end attitudes (scalar last).
    T : component
        Interval (s).
    wa, wb : 3 components or None
        End body rates (rad/s).
    ops : FloatOps or ArrayOps

    Returns
    -------
    phi : 3 components
        Rotation vector (rad) in the body axes of ``qa``:
        ``qa (x) exp(phi/2) = +-qb``.
    flip : bool component
        True where ``qa (x) exp(phi/2) = -qb`` (the chain flips ``qb``).
    ambiguous : bool component
        The pi/T rule: short-way angle above :data:`AMBIGUOUS_ANGLE`, or
        ``max(|w_a|, |w_b|) T > pi``.
    """
    d = S.qmul(S.qconj(qa), qb)
    vx, vy, vz, c = d
    s = ops.sqrt(vx * vx + vy * vy + vz * vz)
    ambiguous = 2.0 * ops.atan2(s, ops.fabs(c)) > AMBIGUOUS_ANGLE
    if wa is None:
        flip = c < 0.0
        sg = ops.select(flip, -1.0, 1.0)
        lx, ly, lz = ops.qlog((vx * sg, vy * sg, vz * sg, c * sg))
        return (2.0 * lx, 2.0 * ly, 2.0 * lz), flip, ambiguous
    a0, a1, a2 = wa
    b0, b1, b2 = wb
    na = ops.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    nb = ops.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    ambiguous = ambiguous | (ops.maximum(na, nb) * T > math.pi)
    h = 0.25 * T
    m1 = S.qmul(qa, ops.qexp((h * a0, h * a1, h * a2)))
    m2 = S.qmul(qb, ops.qexp((-h * b0, -h * b1, -h * b2)))
    sign = ops.select(m1[0] * m2[0] + m1[1] * m2[1] + m1[2] * m2[2] + m1[3] * m2[3] < 0.0, -1.0, 1.0)
    hT = 0.5 * T
    pred = (hT * (a0 + b0), hT * (a1 + b1), hT * (a2 + b2))
    phi, flip = _nearest(d, s, pred, sign, ops)
    return phi, flip, ambiguous


def _branches(q, w, t):
    """Sign-continuous samples and the rotation vector of each interval (batch :func:`branch`).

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
    qa, qb = tuple(q[:-1].T), tuple(q[1:].T)
    wa = wb = None
    if w is not None:
        wa, wb = tuple(w[:-1].T), tuple(w[1:].T)
    phi, flip, ambiguous = branch(qa, qb, T, wa, wb, ArrayOps)
    signs = np.concatenate([[1.0], np.cumprod(np.where(flip, -1.0, 1.0))])
    return q * signs[:, None], np.stack(phi, axis=1), np.asarray(ambiguous)
