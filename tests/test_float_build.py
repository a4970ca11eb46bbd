"""The per-sample float build (``_segment.build_segment``): what it keeps between builds.

Successive windows of a multi-interval method (squad's three intervals) share
all but one interval, and the build keeps the branches of recent windows
keyed by their samples. A kept branch must be the one the build would
compute again: the segments a stream builds one after the other (every
branch but one reused) are those built with nothing kept, and they
reproduce the samples; nothing kept for one set of samples reaches another;
a rate check still fails on the build that carries the bad rate.
"""

import numpy as np
import pytest

from attitude_fmu import quaternion as Q
from attitude_fmu.interpolation import _segment
from attitude_fmu.interpolation._segment import build_segment
from attitude_fmu.testing import angle_error, coning


def _samples(rng, n=12, dt=0.3, flips=True):
    t = dt * np.arange(n)
    q, w = coning(t, alpha=(0.1, 0.2, 0.9), beta=(0.5, -0.3, 1.7), tilt=1.1)
    if flips:
        # arbitrary sample signs: the sign chain, hence the kept branches' keys, changes
        q = q * rng.choice([-1.0, 1.0], size=(n, 1))
    tl = [float(x) for x in t]
    ql = [tuple(float(c) for c in x) for x in q]
    wl = [tuple(float(c) for c in x) for x in w]
    return tl, ql, wl


def _cold(*args, **kw):
    _segment._BRANCHES.clear()
    return build_segment(*args, **kw)


@pytest.mark.parametrize("rates", [True, False])
@pytest.mark.parametrize("flips", [True, False])
def test_successive_squad_builds_equal_cold_builds(rng, rates, flips):
    t, q, w = _samples(rng, flips=flips)
    w = w if rates else None
    _segment._BRANCHES.clear()
    warm = [build_segment("squad", t, q, w, i) for i in range(len(t) - 1)]  # as a stream does
    for i, seg in enumerate(warm):
        cold = _cold("squad", t, q, w, i)
        assert seg.coefficients() == cold.coefficients()
        assert seg.ambiguous == cold.ambiguous
        # and the segment reproduces its samples (up to the sign of the window's chain)
        for k in (i, i + 1):
            assert angle_error(np.array(seg(t[k])[0]), np.array(q[k])) < 1e-12


def test_nothing_kept_reaches_other_samples(rng):
    t, q, w = _samples(rng, flips=False)
    # the same times and rates, another attitude history (a constant rotation applied)
    r = Q.from_axis_angle([0.2, -1.0, 0.4], 0.7)
    q2 = [tuple(float(c) for c in Q.multiply(r, np.array(x))) for x in q]
    for i in range(len(t) - 1):
        build_segment("squad", t, q, w, i)
        seg = build_segment("squad", t, q2, w, i)
        assert seg.coefficients() == _cold("squad", t, q2, w, i).coefficients()
        for k in (i, i + 1):
            assert angle_error(np.array(seg(t[k])[0]), np.array(q2[k])) < 1e-12


def test_bad_rate_still_refused_after_kept_branches(rng):
    t, q, w = _samples(rng, flips=False)
    _segment._BRANCHES.clear()
    for i in range(1, 6):
        build_segment("squad", t, q, w, i)
    bad = list(w)
    bad[6] = (1e12, 0.0, 0.0)  # 3e11 rad over one interval: refused by the rate check
    with pytest.raises(ValueError, match="turns by"):
        build_segment("squad", t, q, bad, 6)
    # a window whose other intervals were kept: the new interval is still checked
    with pytest.raises(ValueError, match="turns by"):
        build_segment("squad", t, q, bad, 5)


def test_kept_branches_are_bounded(rng):
    t, q, w = _samples(rng, n=40, flips=False)
    for i in range(len(t) - 1):
        build_segment("squad", t, q, w, i)
        assert len(_segment._BRANCHES) <= _segment._KEEP
