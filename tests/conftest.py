"""Shared test helpers: tolerances with units, a reproducible RNG, and the evaluation paths.

The ``path`` fixture runs one truth test over each way the library computes
an interpolation (after quaternionic's jit/non-jit fixture and scipy's
``xp``): ``"batch"`` (``Interpolator(...)(t_query)``, numpy over queries),
``"kernel"`` (the same call through the fused C kernel traced from the same
formula, :mod:`attitude_fmu._kernels`, whatever the number of queries),
``"segment"`` (``Interpolator(...).segment(i)(t)``, the same coefficients on
Python floats) and ``"stream"`` (a :class:`~attitude_fmu.stream.SampleStream`
fed the samples one at a time, building each interval on floats from the
samples around it, as the FMU does). The paths are kept equal by the truth
tests they all pass, not by comparing them with each other.
"""

import numpy as np
import pytest

PATHS = ("batch", "kernel", "segment", "stream")


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


@pytest.fixture(params=PATHS)
def path(request):
    return request.param


def random_quaternions(rng, n):
    """n unit quaternions, uniformly distributed on the sphere, scalar last."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _stream_options(method, w, opts):
    """SampleStream keywords for ``Interpolator(method, **opts)``; None without such a variant."""
    opts = dict(opts)
    kw = {}
    if method == "propagate":
        return None
    from attitude_fmu.interpolation._registry import _check_base

    kw["base"] = _check_base(opts.pop("base", None), opts.pop("mean_rate", None))
    if opts.pop("normalize", True) is not True:
        return None
    if "window" in opts:
        return None
    if method == "slerp":
        timing = opts.pop("timing", "linear")
        if not isinstance(timing, str):
            return None
        kw["timing"] = timing
    if method == "polynomial":
        if w is None:
            return None  # the stream's polynomial is a Hermite fit on the sample rates
        kw["degree"] = opts.pop("degree", 7)
    if method == "hermite":
        opts.pop("degree", None)
    if opts or (w is None and method == "hermite"):
        return None
    from attitude_fmu.interpolation import uses_rates

    if w is not None and not uses_rates(method, kw.get("timing", "linear")):
        return None  # the FMU takes position-only methods' branches from the positions
    return kw


def call_batch(path, itp, tq):
    """``itp(tq)`` on numpy (``"batch"``) or through its C kernel (``"kernel"``, any query count;
    skipped where there is no compiler, or no kernel for the variant)."""
    from attitude_fmu import _kernels
    from attitude_fmu.interpolation import _interpolator

    if path == "kernel":
        if not _kernels.available():
            pytest.skip("no C compiler here for the kernels")
        if itp._kernel() is None:
            pytest.skip(f"{itp.method} has no kernel here (a user callable in its formula)")
    saved = _interpolator.KERNEL_MIN
    _interpolator.KERNEL_MIN = 0 if path == "kernel" else np.inf
    try:
        return itp(tq)
    finally:
        _interpolator.KERNEL_MIN = saved


def evaluate(path, t, q, w, method, t_query, **opts):
    """``(q, w)`` arrays of ``Interpolator(t, q, w, method, **opts)`` at ``t_query`` over ``path``.

    ``"stream"`` skips the test (pytest.skip) for variants the FMU's stream
    does not offer (callable timings, ``normalize``/``window`` options,
    position-only polynomial). Attitudes may differ from another
    path's by their overall sign (``q`` and ``-q``): compare them with a
    sign-invariant angle.
    """
    from attitude_fmu.interpolation import Interpolator, window

    tq = np.asarray(t_query, dtype=float)
    if path in ("batch", "kernel"):
        return call_batch(path, Interpolator(t, q, w, method, **opts), tq)
    if path == "segment":
        itp = Interpolator(t, q, w, method, **opts)
        idx = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
        out = [itp.segment(int(i))(float(x)) for i, x in zip(idx, tq)]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out])
    from attitude_fmu.stream import SampleStream

    kw = _stream_options(method, w, opts)
    if kw is None:
        pytest.skip(f"the stream has no {method} {opts} variant")
    s = SampleStream(method, **kw)
    after = window(method, kw.get("degree"), True)[1] + 1
    order = np.argsort(tq, kind="stable")
    qo = np.empty((tq.size, 4))
    wo = np.empty((tq.size, 3))
    n = 0
    ww = np.zeros((len(t), 3)) if w is None else w
    for k in order:
        x = float(tq[k])
        # the samples of the interval holding x and of its window ahead
        i = int(np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 2))
        while n < len(t) and n <= i + after:
            s.add(float(t[n]), tuple(map(float, q[n])), tuple(map(float, ww[n])), now=x)
            n += 1
        qs, ws, extrap, _ = s.output(x)
        assert not extrap, f"stream extrapolating at {x} inside the samples"
        qo[k], wo[k] = qs, ws
    return qo, wo
