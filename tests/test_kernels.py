"""The fused C kernels (attitude_fmu._kernels): traced from the formulas, compiled, cached, optional.

What a kernel computes is proved by the truth tests of test_interpolation.py
and friends, which run over the ``"kernel"`` path (conftest.py) as over the
others. Here: the tracing itself, when kernels are used, and the fallbacks.
"""

import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from attitude_fmu import _kernels
from attitude_fmu.interpolation import Interpolator, _interpolator
from attitude_fmu.testing import coning

needs_cc = pytest.mark.skipif(not _kernels.available(), reason="no C compiler here")


def test_a_compiler_here_means_kernels():
    # where the suite runs (CI installs gcc with the FMU's shim), kernels are on: the
    # "kernel" path of the truth tests is not silently skipped
    if shutil.which("cc") or shutil.which("gcc"):
        assert os.environ.get("ATTITUDE_FMU_NO_CC") or _kernels.available()


def test_trace_merges_common_subexpressions_and_folds_constants():
    tr = _kernels._Trace()
    x, y = tr.node("in", 0), tr.node("in", 1)
    a = x * y + 2.0
    b = x * y + 2.0  # the same expression: the same node
    assert a.k == b.k
    n = len(tr.nodes)
    c = 2.0 * 3.0 + x  # Python folds the constants before the trace sees them
    assert len(tr.nodes) == n + 2  # one constant, one sum
    assert tr.nodes[c.k][0] == "+"
    with pytest.raises(_kernels.Untraceable):
        bool(x < y)  # a data-dependent branch cannot be traced


def test_source_prints_each_operation_once():
    def formula(G, tq, ops):
        s = G[0] * tq + G[1]
        c, sn = ops.cos_sin(s)
        q = (c, sn, s * s, ops.select(s < 0.0, -s, s))
        return q, 1.0, (c * s, sn * s, ops.sqrt(s * s)), 2.0

    tr = _kernels._Trace()
    G = [tr.node("in", r) for r in range(2)]
    q, rq, w, rw = formula(G, tr.node("in", -1), _kernels.SymOps)
    outs = [c.k for c in q] + [(c * rw).k for c in w]
    src = _kernels._c_source(tr, 2, outs)
    loop, single = src.split("void one(")  # the two entry points, one body each
    for part, row in ((loop, "G[j * 2 + 1]"), (single, "g[1]")):
        lines = [ln.split("=", 1)[1] for ln in part.splitlines() if ln.strip().startswith("const double v")]
        assert len(lines) == len(set(lines))  # no operation twice
        assert part.count("cos(") == 1 and part.count("sin(") == 1
        assert row in part


@needs_cc
def test_kernel_equals_its_formula_on_numpy():
    # a formula with every primitive the evaluators use, compiled, against the same
    # formula on numpy arrays (the kernel's contract: the same operations in IEEE double)
    from attitude_fmu._ops import ArrayOps

    def formula(G, tq, ops):
        u = (tq - G[0]) / G[1]
        c, s = ops.cos(u * G[2]), ops.sin(u * G[2])
        r = ops.sqrt(c * c + G[3] * G[3])
        a = ops.atan2(s, c)
        sel = ops.select((u < 0.5) & (G[3] > 0.0), a, -a)
        p, d = ops.horner_d(ops.rows(G, 4, 3, 4), u)
        return (p[0] + sel, p[1] * r, p[2] - c, p[3] / r), 1.0 / r, (d[0], d[1] + s, abs(d[2])), 0.5

    rng = np.random.default_rng(1)
    K, M = 50, 5000
    G = np.ascontiguousarray(rng.normal(size=(16, K)))
    G[1] = rng.uniform(0.5, 2.0, K)
    idx = np.sort(rng.integers(0, K, M))
    tq = G[0, idx] + rng.uniform(0, 1, M) * G[1, idx]
    k = _kernels.kernel(formula, 16)
    assert k is not None
    qk, wk = np.empty((M, 4)), np.empty((M, 3))
    k(np.ascontiguousarray(G.T), idx, tq, qk, wk)
    q, rq, w, rw = formula(np.take(G, idx, axis=1), tq, ArrayOps)
    np.testing.assert_allclose(qk, (np.array(q) * rq).T, rtol=0, atol=1e-13)
    np.testing.assert_allclose(wk, (np.array(w) * rw).T, rtol=0, atol=1e-13)


@needs_cc
def test_large_batches_use_the_kernel_small_ones_numpy():
    t = np.linspace(0.0, 10.0, 101)
    q, w = coning(t)
    itp = Interpolator(t, q, w, "hermite")
    itp(np.linspace(0, 10, 10))
    assert "_kern" not in itp.__dict__  # nothing compiled for a small call
    tq = np.linspace(0, 10, _interpolator.KERNEL_MIN)
    qk, wk = itp(tq)
    assert itp._kern is not None
    saved = _interpolator.KERNEL_MIN
    _interpolator.KERNEL_MIN = np.inf
    try:
        qn, wn = itp(tq)
    finally:
        _interpolator.KERNEL_MIN = saved
    assert qk.flags.c_contiguous and wk.flags.c_contiguous
    np.testing.assert_allclose(qk, qn, rtol=0, atol=2e-15)  # the sin/cos of libm vs the tan form
    np.testing.assert_allclose(wk, wn, rtol=0, atol=1e-14)


def test_callable_timing_has_no_kernel():
    t = np.linspace(0.0, 10.0, 11)
    q, _ = coning(t)
    itp = Interpolator(t, q, None, "slerp", timing=lambda u: u * u)
    assert itp._kernel() is None
    assert itp(np.linspace(0, 10, _interpolator.KERNEL_MIN))[0].shape == (_interpolator.KERNEL_MIN, 4)


_CHILD = textwrap.dedent(
    """
    import warnings, numpy as np
    from attitude_fmu import _kernels
    from attitude_fmu.interpolation import Interpolator
    from attitude_fmu.testing import coning
    t = np.linspace(0.0, 10.0, 101)
    q, w = coning(t)
    tq = np.linspace(0, 10, 5000)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        itp = Interpolator(t, q, w, "hermite")
        qo, wo = itp(tq)
    qt, wt = coning(tq)
    err = np.max(np.abs(np.abs(np.sum(qo * qt, axis=1)) - 1.0))
    print(_kernels.available(), itp._kern is not None, err < 1e-12, [str(c.message)[:60] for c in caught])
    """
)


def _child(env_extra, tmp_path):
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path), **env_extra)
    r = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_no_cc_switch_keeps_numpy(tmp_path):
    out = _child({"ATTITUDE_FMU_NO_CC": "1"}, tmp_path)
    assert out == "False False True []"
    assert not any(tmp_path.iterdir())  # nothing compiled, nothing cached


def test_a_failing_compiler_warns_once_and_falls_back(tmp_path):
    out = _child({"CC": shutil.which("false") or "/bin/false"}, tmp_path)
    assert out.startswith("False False True ['attitude_fmu: the C compiler"), out


@needs_cc
def test_compiled_kernels_are_cached_across_processes(tmp_path):
    assert _child({}, tmp_path).startswith("True True True")
    so = sorted(p.name for p in tmp_path.rglob("*.so"))
    assert so  # one cached library per kernel
    mtimes = [p.stat().st_mtime_ns for p in tmp_path.rglob("*.so")]
    assert _child({}, tmp_path).startswith("True True True")
    assert [p.stat().st_mtime_ns for p in tmp_path.rglob("*.so")] == mtimes  # loaded, not rebuilt


# ---- the per-step path: one query of one interval (the stream's segments)


def _segments():
    """A segment of every method and option the stream builds on floats, on coning samples
    turning by 0.06, 1.4 and 7.1 rad per interval (base="auto" takes both of its forms)."""
    from attitude_fmu.interpolation import BASES, TIMINGS
    from attitude_fmu.interpolation._segment import build_segment

    out = []
    for scale in (25.0, 1.0, 0.2):
        t = np.linspace(0.0, 6.0, 7) / scale
        q, w = coning(t)
        tl = t.tolist()
        ql, wl = [tuple(r) for r in q.tolist()], [tuple(r) for r in w.tolist()]
        variants = [("linear", {}, None), ("squad", {}, None), ("hermite", {}, wl)]
        variants += [("slerp", {"timing": x}, wl) for x in TIMINGS]
        variants += [("hermite", {"base": b}, wl) for b in BASES]
        for m, opts, ww in variants:
            for i in (0, 2, 5):
                out.append(
                    (
                        f"{m} {opts} T={tl[1]:.3g} i={i}",
                        build_segment(m, tl, ql, ww, i, **opts),
                        tl[i],
                        tl[i + 1],
                    )
                )
    return out


@needs_cc
def test_a_compiled_segment_is_its_float_segment():
    # the kernel runs the formula the float segment runs, operation for operation, with
    # libm's sin/cos as math's: the same values to an ulp or two
    from attitude_fmu.interpolation._segment import compiled

    kinds = set()
    for name, seg, a, b in _segments():
        ev = compiled(seg)
        assert ev is not seg, name
        assert ev.ambiguous == seg.ambiguous and ev.coefficients() == seg.coefficients()
        kinds.add(type(seg).__name__)
        for x in np.linspace(a, b, 9).tolist() + [a - 0.3 * (b - a), b + 0.3 * (b - a)]:
            (q1, w1), (q2, w2) = ev(x), seg(x)
            assert type(q1[0]) is float and len(q1) == 4 and len(w1) == 3
            np.testing.assert_allclose(q1, q2, rtol=0, atol=4e-16, err_msg=name)
            np.testing.assert_allclose(w1, w2, rtol=1e-15, atol=1e-15 / (b - a), err_msg=name)
    assert kinds == {"FormSegment", "TwoSidedSegment", "SquadSegment"}


def test_a_callable_timing_keeps_the_float_segment():
    from attitude_fmu.interpolation._segment import build_segment, compiled

    t = [0.0, 1.0, 2.0]
    q, _ = coning(np.array(t))
    seg = build_segment("slerp", t, [tuple(r) for r in q.tolist()], None, 0, timing=lambda u: u * u)
    assert compiled(seg) is seg


_PREBUILT_CHILD = textwrap.dedent(
    """
    import os, sys, numpy as np
    from attitude_fmu import _kernels, stream
    from attitude_fmu.interpolation._segment import build_segment, compiled
    from attitude_fmu.testing import coning
    _kernels.PREBUILT = sys.argv[1]
    if sys.argv[2] == "build":
        _kernels.prebuild(stream.kernel_sources(), _kernels.PREBUILT)
    _kernels.use_prebuilt_only()
    t = [0.0, 0.5, 1.0, 1.5]
    q, w = coning(np.array(t))
    ql, wl = [tuple(r) for r in q.tolist()], [tuple(r) for r in w.tolist()]
    out = []
    for m in ("linear", "slerp", "hermite", "polynomial", "squad"):
        seg = build_segment("hermite" if m == "polynomial" else m, t, ql, None if m == "linear" else wl, 1)
        out.append(compiled(seg) is not seg)
    print(_kernels.available(), out)
    """
)


@needs_cc
def test_prebuilt_kernels_only(tmp_path):
    """After use_prebuilt_only (what the FMU does) kernels come from PREBUILT alone:
    those prebuilt there run, and without them the floats do; nothing is compiled or
    cached at run time. prebuild itself takes what the cache has."""
    cache = tmp_path / "cache"
    cache.mkdir()
    env = dict(os.environ, XDG_CACHE_HOME=str(cache))

    def child(where, mode):
        r = subprocess.run(
            [sys.executable, "-c", _PREBUILT_CHILD, str(where), mode],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()

    def files(d):
        return sorted(str(p.relative_to(d)) for p in d.rglob("*") if p.is_file())

    assert child(tmp_path / "none", "run") == "False [False, False, False, False, False]"
    assert files(cache) == []  # a run after use_prebuilt_only compiles and caches nothing
    assert child(tmp_path / "pre", "build") == "True [True, True, True, True, True]"
    built = files(tmp_path / "pre")
    assert (
        built
        and files(cache)
        and {p.rsplit("/", 1)[1] for p in files(cache)} == {p.rsplit("/", 1)[1] for p in built}
    )  # what the prebuild compiled is cached too
    cached = files(cache)
    assert child(tmp_path / "pre", "run") == "True [True, True, True, True, True]"
    assert files(tmp_path / "pre") == built and files(cache) == cached

    # a second prebuild copies from the cache: it needs no working compiler
    env["CC"] = shutil.which("false") or "/bin/false"
    assert child(tmp_path / "again", "build") == "True [True, True, True, True, True]"
    assert files(tmp_path / "again") == built
    for name in built:
        assert (tmp_path / "again" / name).read_bytes() == (tmp_path / "pre" / name).read_bytes()


@needs_cc
@pytest.mark.parametrize("uniform", [True, False])
def test_the_kernel_finds_each_querys_interval_as_the_interpolator_does(uniform):
    # a formula that outputs its interval's index: the loop's lookup (idx=None) against
    # Interpolator._locate, on sorted, shuffled and sample-time queries, both ends included
    def formula(G, tq, ops):
        return (G[0], tq, 0.0 * tq, 0.0 * tq), 1.0, (0.0 * tq, 0.0 * tq, 0.0 * tq), 1.0

    k = _kernels.kernel(formula, 1)
    rng = np.random.default_rng(3)
    N = 1001
    t = np.linspace(-5.0, 5.0, N) if uniform else np.cumsum(rng.uniform(0.01, 1.0, N))
    q, w = coning(t)
    itp = Interpolator(t, q, w, "hermite")
    assert (itp._step is not None) == uniform
    GT = np.arange(N - 1, dtype=float)[:, None].copy()
    tq = np.concatenate([rng.uniform(t[0], t[-1], 3000), t, np.nextafter(t, -np.inf)[1:], [t[-1]] * 3])
    for order in (np.argsort(tq), rng.permutation(tq.size)):
        x = tq[order]
        qo, wo = np.empty((x.size, 4)), np.empty((x.size, 3))
        k(GT, None, x, qo, wo, t, itp._step)
        want = itp._locate(x)
        assert np.array_equal(qo[:, 0], want.astype(float))
        assert np.all(t[want] <= x) and np.all((x < t[want + 1]) | (want == N - 2))
