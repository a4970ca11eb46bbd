"""The two-sided exponential base: its rates recovered from samples of motion of its form.

Truths: ``q(t) = exp(t a/2) (x) c (x) exp(t b/2)`` with ``a`` a constant rate in
reference axes and ``b`` in body axes (constant spin, Earth rotation,
torque-free axisymmetric coning), and ``spin_coning`` of the FMU tools.
"""

import math

import numpy as np
import pytest
from conftest import evaluate
from numpy.testing import assert_allclose

from attitude_fmu import quaternion as Q
from attitude_fmu.interpolation import BASE, Interpolator
from attitude_fmu.interpolation import _two_sided as TS
from attitude_fmu.testing import angle_error as angle
from attitude_fmu.testing import spin_coning

EXACT = 1e-13  # rad: the base reproduces the truth (rounding, several turns)
# rad: the rates themselves. The split s along the axis of d enters the
# attitude at third order in the step (~|W|^2/12 per unit s), so rounding
# moves it by ~eps 12/|W|^2 at small steps, a move the base does not see (EXACT).
RATES = 1e-11


def two_sided(t, a, b, c):
    """Attitude and body rate of ``exp(t a/2) (x) c (x) exp(t b/2)``: w = R(q)^T a + b."""
    t = np.asarray(t, dtype=float)[:, None]
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    q = Q.multiply(Q.multiply(Q.exp(0.5 * t * a), np.asarray(c, dtype=float)), Q.exp(0.5 * t * b))
    w = Q.rotate(Q.conjugate(q), np.broadcast_to(a, q[:, :3].shape)) + b
    return q, w


def interval(q, w, t):
    """(d, W0, W1) of the interval [t0, t1] with d = q0* (x) q1 on the continuous branch."""
    T = t[1] - t[0]
    d = Q.multiply(Q.conjugate(q[0]), q[1])
    return tuple(d), tuple(T * w[0]), tuple(T * w[1])


def check_exact(q_true, x, y, q0):
    """The base reproduces the truth across the interval, not only at its ends."""
    u = np.linspace(0.0, 1.0, 33)
    qb = Q.multiply(
        Q.multiply(q0, Q.exp(0.5 * u[:, None] * np.asarray(x))), Q.exp(0.5 * u[:, None] * np.asarray(y))
    )
    assert np.max(angle(qb, q_true)) < EXACT


@pytest.mark.parametrize("per_step", [0.05, 0.5, 1.0, 1.5, 2.0, 2.5])
def test_spin_coning_recovered(per_step):
    """spin_coning: a = cone_rate z (reference), b = (spin - cone_rate) z (body), at 0.05-2.5 pi per step."""
    spin, cone, half = 2.0, 0.7, 0.3
    _, w0 = spin_coning([0.0], spin=spin, cone_rate=cone, half_angle=half)
    T = per_step * math.pi / np.linalg.norm(w0[0])
    t = np.array([0.4, 0.4 + T])
    u = np.linspace(0.0, 1.0, 33)
    tt = t[0] + u * T
    # the continuous truth (spin_coning makes consecutive samples sign-continuous, not the motion)
    q, w = two_sided(tt, (0.0, 0.0, cone), (0.0, 0.0, spin - cone), Q.exp([0.15, 0.0, 0.0]))
    qs, ws = spin_coning(tt, spin=spin, cone_rate=cone, half_angle=half)
    assert np.max(angle(q, qs)) < 1e-14 and np.max(np.abs(w - ws)) < 1e-14
    d, W0, W1 = interval(q[[0, -1]], w[[0, -1]], t)
    x, y, res, flip, solved = TS.solve(d, W0, W1)
    assert solved and not flip and res < 1e-15
    assert_allclose(x, Q.rotate(Q.conjugate(q[0]), [0.0, 0.0, cone * T]), rtol=0, atol=RATES)
    assert_allclose(y, [0.0, 0.0, (spin - cone) * T], rtol=0, atol=RATES)
    check_exact(q, x, y, q[0])


def random_motion(rng):
    a = rng.normal(size=3)
    b = rng.normal(size=3)
    c = Q.normalize(rng.normal(size=4))
    return a, b, c


@pytest.mark.parametrize("seed", range(6))
def test_random_two_sided_motion(seed):
    """Random a, b, c at 0.05-2.5 pi per step: the solver's base is the motion, when its root is found.

    The restarts reach roots a few half-periods from s = 0; motion whose
    reference rate turns more than ~6 pi per step beyond that is outside the
    search (the caller then falls back), which the check on ``res`` tells.
    """
    rng = np.random.default_rng(seed)
    found = 0
    for _ in range(40):
        a, b, c = random_motion(rng)
        t0 = rng.uniform(-5.0, 5.0)
        _, w = two_sided([t0], a, b, c)
        T = rng.uniform(0.05, 2.5) * math.pi / np.linalg.norm(w[0])
        u = np.linspace(0.0, 1.0, 33)
        q, w = two_sided(t0 + u * T, a, b, c)
        d, W0, W1 = interval(q[[0, -1]], w[[0, -1]], [t0, t0 + T])
        x, y, res, flip, solved = TS.solve(d, W0, W1)
        assert solved
        xt = Q.rotate(Q.conjugate(q[0]), a * T)
        if np.linalg.norm(xt) < 3.0 * math.pi:
            assert res < 1e-14 and not flip
        if res < 1e-14:
            found += 1
            assert not flip
            check_exact(q, x, y, q[0])
            qe, we = TS.base_end(x, y)
            assert angle(np.array(qe), np.array(d)) < EXACT
            assert_allclose(we, W1, rtol=0, atol=EXACT)
    assert found >= 30


def test_constant_spin_body_axis():
    """a = 0: the base is q0 exp(u W/2) (any split along the spin axis is the same motion)."""
    w = np.array([0.3, -0.2, 0.9])
    c = Q.normalize(np.array([0.1, 0.2, 0.3, 0.9]))
    for T in (0.1, 3.0, 7.0):  # up to two turns
        u = np.linspace(0.0, 1.0, 33)
        q, ww = two_sided(u * T, (0.0, 0.0, 0.0), w, c)
        d, W0, W1 = interval(q[[0, -1]], ww[[0, -1]], [0.0, T])
        x, y, res, flip, solved = TS.solve(d, W0, W1)
        assert solved and res < 1e-15 and not flip
        check_exact(q, x, y, q[0])


def test_constant_spin_reference_axis():
    """b = 0: a rotation about a fixed reference axis is also one at a constant body rate.

    Every split of the rate between a and b along that axis is the same
    motion; the solver takes the one with the smallest a (x = 0).
    """
    a = np.array([0.0, 0.6, 0.8]) * 1.3
    c = Q.normalize(np.array([0.4, -0.2, 0.1, 0.8]))
    T = 2.0
    u = np.linspace(0.0, 1.0, 33)
    q, w = two_sided(u * T, a, (0.0, 0.0, 0.0), c)
    d, W0, W1 = interval(q[[0, -1]], w[[0, -1]], [0.0, T])
    x, y, res, flip, solved = TS.solve(d, W0, W1)
    assert solved and res < 1e-15
    assert_allclose(x, 0.0, atol=EXACT)
    check_exact(q, x, y, q[0])


def test_earth_rotation_4h():
    """Earth rotation sampled every 4 h (Orekit's GTOD case): one axis, equal rates; the base is exact."""
    omega = 7.292115e-5
    T = 4 * 3600.0
    c = Q.exp([0.0, 0.0, -1.96])
    u = np.linspace(0.0, 1.0, 33)
    q, w = two_sided(u * T, (0.0, 0.0, omega), (0.0, 0.0, 0.0), c)
    d, W0, W1 = interval(q[[0, -1]], w[[0, -1]], [0.0, T])
    x, y, res, flip, solved = TS.solve(d, W0, W1)
    assert solved and res < 1e-15
    check_exact(q, x, y, q[0])


def test_whole_turn_is_not_solved():
    """A relative attitude within rounding of a whole number of turns has no axis: not solved."""
    W = (0.0, 0.0, 2.0 * math.pi)
    d = tuple(Q.exp(0.5 * np.array(W)))
    x, y, res, flip, solved = TS.solve(d, W, W)
    assert not solved
    assert x == (0.0, 0.0, 0.0) and y == W


def test_fixed_axis_acceleration_has_no_exact_base():
    """w = (w0 + eta t) e: every split of the rates along e is the same coast at w_i, and misses q_i+1."""
    e = np.array([0.0, 0.6, 0.8])
    w0, eta, T = 0.5, 0.4, 2.0
    th = w0 * T + 0.5 * eta * T * T
    d = tuple(Q.exp(0.5 * th * e))
    x, y, res, flip, solved = TS.solve(d, tuple(w0 * T * e), tuple((w0 + eta * T) * e))
    assert solved
    # the miss is the coast's: half of eta T^2 / 2 (|vec| of the half-angle quaternion)
    assert res == pytest.approx(math.sin(0.25 * eta * T * T), rel=1e-12)


def test_array_backend_equals_float_backend():
    """The same formulas on arrays over intervals (the batch path) and on floats (the per-step path)."""
    rng = np.random.default_rng(7)
    ds, W0s, W1s = [], [], []
    for _ in range(25):
        a, b, c = random_motion(rng)
        T = rng.uniform(0.05, 2.5) * math.pi / np.linalg.norm(a + b)
        q, w = two_sided([0.0, T], a, b, c)
        d, W0, W1 = interval(q, w + rng.normal(scale=0.01, size=w.shape), [0.0, T])
        ds.append(d)
        W0s.append(W0)
        W1s.append(W1)
    ds, W0s, W1s = np.array(ds), np.array(W0s), np.array(W1s)
    xa, ya, ra, fa, sa = TS.solve(tuple(ds.T), tuple(W0s.T), tuple(W1s.T), TS.ArrayOps)
    for k in range(len(ds)):
        xf, yf, rf, ff, sf = TS.solve(tuple(ds[k]), tuple(W0s[k]), tuple(W1s[k]))
        assert sf == bool(sa[k]) and ff == bool(fa[k])
        assert_allclose(xf, np.array(xa)[:, k], rtol=0, atol=1e-12)
        assert_allclose(yf, np.array(ya)[:, k], rtol=0, atol=1e-12)
        assert rf == pytest.approx(float(ra[k]), abs=1e-12)


# ---------------------------------------------------------------------------
# The base inside the rate-using methods


def wobbling(t, a=(0.0, 0.2, 0.5), b=(0.1, 0.0, 1.1), g=(0.6, -0.3, 0.2), k=0.08):
    """A motion outside the base's form: ``exp(t a/2) c exp(t b/2) exp(s(t) g/2)``, ``s = k t^2``.

    Body rate, exactly: ``w = R(c E_b E_g)^T a + R(E_g)^T b + s'(t) g``.
    """
    t = np.asarray(t, dtype=float)[:, None]
    a, b, g = (np.asarray(v, dtype=float) for v in (a, b, g))
    c = Q.normalize(np.array([0.2, -0.1, 0.3, 0.9]))
    Eb = Q.exp(0.5 * t * b)
    Eg = Q.exp(0.5 * k * t * t * g)
    q = Q.multiply(Q.multiply(Q.multiply(Q.exp(0.5 * t * a), c), Eb), Eg)
    w = (
        Q.rotate(Q.conjugate(Q.multiply(c, Q.multiply(Eb, Eg))), np.broadcast_to(a, q[:, :3].shape))
        + Q.rotate(Q.conjugate(Eg), np.broadcast_to(b, q[:, :3].shape))
        + 2.0 * k * t * g
    )
    return q, w


def test_wobbling_rate_is_its_derivative():
    from attitude_fmu.quaternion import rate_from_derivative

    t = np.linspace(0.0, 5.0, 11)
    h = 1e-6
    q, w = wobbling(t)
    qd = (wobbling(t + h)[0] - wobbling(t - h)[0]) / (2 * h)
    assert_allclose(rate_from_derivative(q, qd), w, atol=1e-8)


@pytest.mark.parametrize(
    "method,opts,order,Ts",
    [("hermite", {}, 4.0, (0.1, 0.05, 0.025)), ("polynomial", {"degree": 7}, 8.0, (0.1, 0.05))],
)
def test_default_base_convergence_order(method, opts, order, Ts, path):
    """Off the base's form the default keeps the method's order (max error as T halves, full windows).

    Over every path (batch, segment, the stream's per-sample builder).

    Measured where every interval takes the base's first root (0.26 rad per
    step and below); at coarser steps some intervals change root or base and
    the error falls faster than the order (T = 0.4 -> 0.2 -> 0.1: 4.1, 5.5
    for hermite).
    """
    errors = []
    for T in Ts:
        t = np.arange(0.0, 16.0 + 1e-9, T)
        q, w = wobbling(t)
        half = (opts.get("degree", 3) + 1) // 2
        margin = max(1, half // 2) * T
        tq = np.linspace(t[0] + margin, t[-1] - margin, 3001)
        qo, _ = evaluate(path, t, q, w, method, tq, **opts)
        errors.append(np.max(Q.angle_between(qo, wobbling(tq)[0])))
    measured = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(measured - order) < 0.15 * order), (measured, errors)


@pytest.mark.parametrize("per_step", [0.05, 0.5, 1.5, 2.5])
@pytest.mark.parametrize(
    "method,opts",
    [("hermite", {}), ("polynomial", {"degree": 7}), ("polynomial", {"degree": 5, "window": 5})],
)
def test_default_is_exact_on_coning(per_step, method, opts, path):
    """Torque-free axisymmetric coning, 0.05-2.5 pi per step: exact with the default base (least squares too).

    On every path (batch, segment, the stream's per-sample builder; the
    stream skips least squares, which it does not offer).
    """
    a, b, c = np.array([0.0, 0.0, 0.7]), np.array([0.0, 0.0, 1.3]), Q.exp([0.15, 0.0, 0.0])
    T = per_step * math.pi / np.linalg.norm(two_sided([0.0], a, b, c)[1][0])
    t = 0.3 + np.arange(12) * T
    q, w = two_sided(t, a, b, c)
    q = q * np.where(np.arange(12) % 3 == 1, -1.0, 1.0)[:, None]  # signs are free
    tq = np.linspace(t[0], t[-1], 1001)
    qt, wt = two_sided(tq, a, b, c)
    qo, wo = evaluate(path, t, q, w, method, tq, **opts)
    assert np.max(angle(qo, qt)) < 1e-13
    assert np.max(np.abs(wo - wt)) < 1e-13 / T
    assert np.min(np.einsum("ij,ij->i", qo[1:], qo[:-1])) > 0.0  # sign-continuous


def test_base_names_and_alias():
    t = np.arange(4.0)
    q, w = two_sided(t, (0.0, 0.0, 0.3), (0.0, 0.1, 0.9), Q.exp([0.1, 0.0, 0.0]))
    assert Interpolator(t, q, w).base == BASE == "two_sided"
    assert Interpolator(t, q, w, mean_rate=True).base == "mean_rate"
    assert Interpolator(t, q, w, mean_rate=False).base == "verbatim"
    assert Interpolator(t, q, w, base="mean_rate", mean_rate=True).base == "mean_rate"
    with pytest.raises(ValueError, match="contradicts"):
        Interpolator(t, q, w, base="two_sided", mean_rate=False)
    with pytest.raises(
        ValueError, match="Unknown `base` 'both'; valid bases are: verbatim, mean_rate, two_sided"
    ):
        Interpolator(t, q, w, base="both")
