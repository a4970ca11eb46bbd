"""Interpolation against truth: analytic spins and a spin-plus-coning motion with an analytic rate."""

import math

import numpy as np
import pytest
from conftest import call_batch, evaluate
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose, assert_array_equal

from attitude_fmu import quaternion as Q
from attitude_fmu.interpolation import METHODS, Interpolator, interpolate
from attitude_fmu.testing import angle_error, coning, spin
from attitude_fmu.testing import free_body_inertia as free_body

SAMPLE_ANGLE = 1e-15  # rad: samples reproduced
SAMPLE_RATE = 1e-12  # rad/s: given rates reproduced by the rate-using methods
SPIN_EXACT = 1e-14  # rad: slerp on a constant-rate spin
MEAN_RATE_EXACT = 1e-9  # rad: mean_rate methods on a constant-rate spin, several turns per step
STREAM_SIDE = 1e-8  # rad: attitude change over the +-1e-9 s the stream path straddles a sample with
KINEMATIC = 1e-7  # rad/s: returned rate vs central difference of the attitude
C1_JUMP = 1e-9  # rad/s: rate jump across a sample for the C1 methods


# Every method and the options that make it one variant; "rates": whether w is passed.
VARIANTS = [
    ("linear", {}, False),
    ("linear", {"normalize": False}, False),
    ("slerp", {}, False),
    ("slerp", {"timing": "smoothstep"}, False),
    ("slerp", {"timing": "smootherstep"}, False),
    ("slerp", {"timing": "rates"}, True),
    ("slerp", {"timing": lambda u: u * u * (3.0 - 2.0 * u)}, False),
    ("slerp", {"timing": (lambda u: u * u, lambda u: 2.0 * u)}, False),
    ("hermite", {"mean_rate": False}, True),
    ("hermite", {"mean_rate": True}, True),
    ("polynomial", {"degree": 7, "mean_rate": False}, True),
    ("polynomial", {"degree": 7, "mean_rate": True}, True),
    ("polynomial", {"degree": 3}, False),
    ("polynomial", {"degree": 5, "window": 9}, False),
    ("polynomial", {"degree": 3, "window": 4}, True),
    ("squad", {}, False),
]


def _label(v):
    return "f" if callable(v) or isinstance(v, tuple) else v


IDS = [method + "".join(f"-{k}={_label(v)}" for k, v in opts.items()) for method, opts, _ in VARIANTS]


def make(method, opts, rates, t, q, w, **more):
    return Interpolator(t, q, w if rates else None, method, **opts, **more)


@pytest.fixture
def samples():
    t = np.concatenate([[0.0], np.cumsum(np.linspace(0.3, 0.6, 14))])  # uneven spacing
    q, w = coning(t)
    return t, q, w


def test_registry_lists_every_method():
    assert set(METHODS) == {"linear", "slerp", "hermite", "polynomial", "squad", "propagate"}


def test_registry_names_builders_that_exist_and_the_fmu_ships():
    # every builder an entry names resolves; its module is imported by _builder_modules, so
    # the FMU's bundler (which follows import statements) ships it
    import ast
    import inspect

    from attitude_fmu.interpolation import _registry as R

    tree = ast.parse(inspect.getsource(R._builder_modules))
    shipped = {"." + a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
    for method, spec in METHODS.items():
        assert spec.batch, method
        for kind in ("batch", "segment", "interval"):
            path = getattr(spec, kind)
            if path:
                assert path.partition(":")[0] in shipped, (method, kind, path)
                assert callable(R.builder(method, kind)), (method, kind)


def test_registry_claims_are_what_the_tests_measure():
    # the continuity and order the registry states are the ones the tests below measure
    for method, opts, _rates, order in ORDERS:
        expected = METHODS[method].order
        if method == "polynomial":
            expected = opts.get("degree", METHODS[method].degree) + 1
        if method == "squad":
            expected += 1  # interior intervals; the registry gives the end ones'
        assert order == expected, (method, opts)
    for method, _opts, _rates in C1_VARIANTS:
        assert METHODS[method].continuity == 1
    for method, _opts, _rates in C0_VARIANTS:
        assert METHODS[method].continuity == 0
    # needs_rates: refused without them
    for method, spec in METHODS.items():
        if spec.needs_rates:
            with pytest.raises(ValueError, match="needs the body rates `w`"):
                Interpolator([0.0, 1.0], [[0, 0, 0, 1.0]] * 2, None, method, inertia=[1.0, 1.0, 1.0])


# ---------------------------------------------------------------------------
# Samples, exactness


def _least_squares(method, opts, rates):
    need = (opts.get("degree", 0) + 1) // (2 if rates else 1)
    return method == "polynomial" and opts.get("window", 0) > need


# least squares does not pass through the samples (by design): see the noise test below
INTERPOLATING = [v for v in VARIANTS if not _least_squares(*v)]


@pytest.mark.parametrize(
    "method,opts,rates", INTERPOLATING, ids=[i for i, v in zip(IDS, VARIANTS) if not _least_squares(*v)]
)
def test_samples_reproduced(method, opts, rates, samples, path):
    t, q, w = samples
    qo, wo = evaluate(path, t, q, w if rates else None, method, t, **opts)
    if opts.get("normalize", True):
        assert_allclose(np.linalg.norm(qo, axis=-1), 1.0, atol=4e-16)
    assert np.max(angle_error(qo, q)) < SAMPLE_ANGLE
    if path == "segment":
        # and from the interval on the other side of each sample (the batch call takes the right one)
        itp = make(method, opts, rates, t, q, w)
        for i in range(1, t.size):
            assert angle_error(np.array(itp.segment(i - 1)(t[i])[0]), q[i]) < SAMPLE_ANGLE
    if rates and method in ("hermite", "polynomial"):
        assert_allclose(wo, w, atol=SAMPLE_RATE)


@pytest.mark.parametrize("rates", [False, True])
def test_least_squares_window_smooths_noisy_samples(rates):
    """The design: an order below the number of points no longer preserves the
    samples; on noisy telemetry that is the point (it averages the noise)."""
    rng = np.random.default_rng(5)
    T = 0.05  # s: the cubic's model error ~1e-5 rad
    t = np.arange(0.0, 12.01, T)
    q, w = coning(t)
    noise = 1e-3  # rad per axis, per sample
    qn = Q.multiply(q, Q.from_rotvec(rng.normal(scale=noise, size=(t.size, 3))))
    wn = w + rng.normal(scale=noise / T, size=w.shape) if rates else None
    tq = np.linspace(2.0, 10.0, 2001)  # interior: full windows
    truth = coning(tq)[0]
    exact = Interpolator(t, qn, wn, "polynomial", degree=3)
    fit = Interpolator(t, qn, wn, "polynomial", degree=3, window=20)
    e_exact = np.sqrt(np.mean(angle_error(exact(tq)[0], truth) ** 2))
    e_fit = np.sqrt(np.mean(angle_error(fit(tq)[0], truth) ** 2))
    assert e_exact > 0.5 * noise  # interpolation follows the noise
    # 4 coefficients from 20 points: white noise drops by ~sqrt(4/20) = 0.45
    # (measured 0.41 without rates, 0.35 with)
    assert e_fit < 0.5 * e_exact


def test_slerp_exact_on_constant_spin(path):
    for wT in (0.1, 1.0, 2.5, 3.1):  # rad per step, all below pi
        w0 = np.array([0.3, -0.2, 0.5])
        w0 = w0 / np.linalg.norm(w0) * wT
        t = np.arange(6.0)
        q, w = spin(t, w0)
        tq = np.linspace(0.0, 5.0, 501)
        qt, wt = spin(tq, w0)
        qo, wo = evaluate(path, t, q, None, "slerp", tq)
        assert np.max(angle_error(qo, qt)) < SPIN_EXACT
        assert_allclose(wo, wt, atol=SPIN_EXACT)


@pytest.mark.parametrize("turns", [1.5, 2.5])
@pytest.mark.parametrize(
    "method,opts",
    [
        ("hermite", {"mean_rate": True}),
        ("polynomial", {"degree": 7, "mean_rate": True}),
        ("polynomial", {"degree": 11, "mean_rate": True}),
        ("slerp", {"timing": "rates"}),
        ("slerp", {}),
        ("squad", {}),
    ],
)
def test_rate_methods_exact_beyond_pi(turns, method, opts, path):
    """|w| T = 1.5 pi and 2.5 pi: the rates give the branch; scipy's Slerp takes the short way."""
    w0 = np.array([0.3, -0.2, 0.5])
    w0 = w0 / np.linalg.norm(w0) * turns * math.pi
    t = np.arange(8.0)
    q, w = spin(t, w0)
    q = q * np.where(np.arange(8) % 3 == 1, -1.0, 1.0)[:, None]  # signs must not matter
    tq = np.linspace(0.0, 7.0, 701)
    qt, wt = spin(tq, w0)
    qo, wo = evaluate(path, t, q, w, method, tq, **opts)
    assert np.max(angle_error(qo, qt)) < MEAN_RATE_EXACT
    assert_allclose(wo, wt, atol=MEAN_RATE_EXACT)
    assert Interpolator(t, q, w, method, **opts).ambiguous.all()


@pytest.mark.parametrize("turns", [2.0, 2.5])
@pytest.mark.parametrize("method,opts", [("hermite", {"mean_rate": True}), ("slerp", {"timing": "rates"})])
def test_two_samples_whole_turns_apart(turns, method, opts, path):
    """Two samples 2 pi apart (relative attitude -1: no axis) or 2.5 pi, the second one sign-flipped."""
    w0 = np.array([0.0, 0.0, turns * math.pi])
    t = np.array([0.0, 1.0])
    q, w = spin(t, w0)
    q = q * np.array([[1.0], [-1.0]])
    tq = np.linspace(0.0, 1.0, 41)
    qt, wt = spin(tq, w0)
    qo, wo = evaluate(path, t, q, w, method, tq, **opts)
    # (around whole turns the axis comes from the rates: exp(phi/2) is the sample to ~1e-4 |k|,
    # corrected by the tiny linear term of p; measured 2e-16)
    assert np.max(angle_error(qo, qt)) < MEAN_RATE_EXACT
    assert_allclose(wo, wt, atol=MEAN_RATE_EXACT)


def test_scipy_takes_the_short_way_beyond_pi():
    """The reference point of the test above: scipy is off by ~pi mid-interval."""
    from scipy.spatial.transform import Rotation, Slerp

    w0 = np.array([0.0, 0.0, 1.5 * math.pi])
    t = np.arange(4.0)
    q, _ = spin(t, w0)
    tq = np.array([0.5, 1.5])
    qs = Slerp(t, Rotation.from_quat(q))(tq).as_quat()
    assert np.min(angle_error(qs, spin(tq, w0)[0])) > 2.0


# ---------------------------------------------------------------------------
# Convergence orders on the coning truth
#
# The coning truth is of the two-sided base's form, on which the default base
# ("two_sided") is exact at every spacing (tests/test_two_sided.py): there is
# no order to measure. The rate-using rows therefore name the verbatim base
# (the former default on these spacings, < 2 pi per step); the default base's
# orders are measured on a motion outside its form, over every path, in
# tests/test_two_sided.py.

ORDERS = [
    ("linear", {}, False, 2.0),
    ("slerp", {}, False, 2.0),
    ("squad", {}, False, 3.0),  # interior; 2 in the end intervals (one-sided tangents)
    ("hermite", {"base": "verbatim"}, True, 4.0),
    ("hermite", {"mean_rate": True}, True, 4.0),
    ("polynomial", {"degree": 7, "base": "verbatim"}, True, 8.0),
    ("polynomial", {"degree": 7, "mean_rate": True}, True, 8.0),
    ("polynomial", {"degree": 11, "base": "verbatim"}, True, 12.0),
    ("polynomial", {"degree": 3}, False, 4.0),
    ("polynomial", {"degree": 7}, False, 8.0),
]
ORDER_SLACK = 0.3  # measured orders are within this of the nominal one


@pytest.mark.parametrize(
    "method,opts,rates,order",
    ORDERS,
    ids=[m + "".join(f"-{k}={v}" for k, v in o.items()) + f"-rates={r}" for m, o, r, _ in ORDERS],
)
def test_convergence_order(method, opts, rates, order, path):
    """Max attitude error over the intervals that have a full window, as T halves.

    (Near the ends the window is cut like SPICE's, and the degree with it.)
    """
    Ts = [0.8, 0.4, 0.2] if order <= 8 else [1.6, 0.8, 0.4]
    errors = []
    for T in Ts:
        t = np.arange(0.0, 16.0 + 1e-9, T)
        q, w = coning(t)
        deg = opts.get("degree", 3 if method == "hermite" else 1)
        half = (deg + 1) // 2 if rates else (deg + 1)
        margin = max(1, half // 2) * T
        tq = np.linspace(t[0] + margin, t[-1] - margin, 3001)
        qo, _ = evaluate(path, t, q, w if rates else None, method, tq, **opts)
        errors.append(np.max(angle_error(qo, coning(tq)[0])))
    measured = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(measured - order) < ORDER_SLACK * order / 2), (measured, errors)


# ---------------------------------------------------------------------------
# Per-step evaluation on Python floats


@pytest.mark.parametrize("method,opts,rates", VARIANTS, ids=IDS)
def test_segments_take_and_give_python_floats(method, opts, rates, samples):
    t, q, w = samples
    itp = make(method, opts, rates, t, q, w, extrapolate=True)
    for seg, x in (
        (itp.segment(3), t[3] + 0.1),
        (itp.segment(t.size - 1), t[-1] + 0.3),
        (itp.extrapolation_segment("before"), t[0] - 0.3),
    ):
        for arg in (float(x), np.float64(x)):
            qs, ws = seg(arg)
            assert len(qs) == 4 and len(ws) == 3
            assert all(type(v) is float for v in qs + ws)


# ---------------------------------------------------------------------------
# Derivative and continuity


@pytest.mark.parametrize("method,opts,rates", VARIANTS, ids=IDS)
def test_rate_is_the_derivative(method, opts, rates, samples, path):
    t, q, w = samples
    mid = 0.5 * (t[:-1] + t[1:])
    tq = np.concatenate([mid, t[:-1] + 0.1 * np.diff(t), t[1:] - 0.13 * np.diff(t)])
    h = 1e-6
    both = np.concatenate([tq, tq + h, tq - h])
    qall, wall = evaluate(path, t, q, w if rates else None, method, both, **opts)
    M = tq.size
    qa, wa, qp, qm = qall[:M], wall[:M], qall[M : 2 * M], qall[2 * M :]
    # (the stream path may hand back -q: align the signs before differencing)
    qp = qp * np.sign(np.einsum("ij,ij->i", qp, qa))[:, None]
    qm = qm * np.sign(np.einsum("ij,ij->i", qm, qa))[:, None]
    qd = (qp - qm) / (2 * h)
    n2 = np.einsum("ij,ij->i", qa, qa)[:, None]  # normalize=False: the rate of q/|q|
    wd = Q.rate_from_derivative(qa, qd) / n2
    assert_allclose(wd, wa, atol=KINEMATIC)


# (least-squares windows are not continuous at all: each interval has its own fit)
C1_VARIANTS = [
    v
    for v in VARIANTS
    if v[0] in ("hermite", "squad") or (v[0] == "polynomial" and v[2] and "window" not in v[1])
]
C0_VARIANTS = [v for v in VARIANTS if v[0] in ("linear", "slerp") and "timing" not in v[1]]


def _both_sides(path, method, opts, rates, t, q, w):
    """Attitude and rate at each inner sample from the interval before and the one after it.

    The stream cannot be told which interval to use: it is asked at t_i -+ 1e-9 s.
    Returns the attitude tolerance of that path too.
    """
    inner = t[1:-1]
    if path == "stream":
        e = 1e-9
        sides = np.concatenate([inner - e, inner + e])
        qo, wo = evaluate(path, t, q, w if rates else None, method, sides, **opts)
        n = inner.size
        return qo[:n], wo[:n], qo[n:], wo[n:], STREAM_SIDE
    itp = make(method, opts, rates, t, q, w)
    if path in ("batch", "kernel"):  # the batch call takes the right-hand interval at a sample time
        idx = np.arange(1, t.size - 1)
        qa, wa = zip(*[itp.segment(i - 1)(x) for i, x in zip(idx, inner)])
        qb, wb = call_batch(path, itp, inner)
        return np.array(qa), np.array(wa), qb, wb, 1e-15 * 4
    sides = [(itp.segment(i - 1)(t[i]), itp.segment(i)(t[i])) for i in range(1, t.size - 1)]
    qa, wa = zip(*[a for a, _ in sides])
    qb, wb = zip(*[b for _, b in sides])
    return np.array(qa), np.array(wa), np.array(qb), np.array(wb), 1e-15 * 4


@pytest.mark.parametrize("method,opts,rates", C1_VARIANTS)
def test_c1_at_samples(method, opts, rates, samples, path):
    t, q, w = samples
    qa, wa, qb, wb, tol = _both_sides(path, method, opts, rates, t, q, w)
    assert np.max(angle_error(qa, qb)) < tol
    assert np.max(np.abs(np.subtract(wa, wb))) < C1_JUMP


@pytest.mark.parametrize("method,opts,rates", C0_VARIANTS)
def test_c0_only(method, opts, rates, samples, path):
    """Attitude continuous, rate jumping (by the curvature of the motion) at samples."""
    t, q, w = samples
    qa, wa, qb, wb, tol = _both_sides(path, method, opts, rates, t, q, w)
    assert np.max(angle_error(qa, qb)) < tol
    assert np.min(np.max(np.abs(np.subtract(wa, wb)), axis=1)) > 1e-3


# ---------------------------------------------------------------------------
# Signs, ambiguity, raw form


@pytest.mark.parametrize("method,opts,rates", VARIANTS, ids=IDS)
def test_sign_flips_change_nothing(method, opts, rates, samples, rng):
    t, q, w = samples
    tq = np.linspace(t[0], t[-1], 200)
    q0, w0 = make(method, opts, rates, t, q, w)(tq)
    flips = rng.choice([-1.0, 1.0], size=t.size)
    flips[0] = 1.0  # the first sample's sign fixes the output's
    q1, w1 = make(method, opts, rates, t, q * flips[:, None], w)(tq)
    assert_allclose(q1, q0, atol=1e-15 * 8)
    assert_allclose(w1, w0, atol=1e-12)
    q2, w2 = make(method, opts, rates, t, -q, w)(tq)
    assert_allclose(q2, -q0, atol=1e-15 * 8)


def test_outputs_sign_continuous(samples):
    t, q, w = samples
    tq = np.linspace(t[0], t[-1], 2000)
    for method, opts, rates in VARIANTS:
        qo, _ = make(method, opts, rates, t, q, w)(tq)
        # (least-squares fits jump a little at samples, never in sign)
        assert np.min(np.einsum("ij,ij->i", qo[1:], qo[:-1])) > 0.9


def test_linear_raw_form_is_the_design_formula(samples):
    t, q, w = samples
    itp = Interpolator(t, q, method="linear", normalize=False)
    tq = t[3] + np.array([0.1, 0.5, 0.9]) * (t[4] - t[3])
    u = (tq - t[3]) / (t[4] - t[3])
    qc = itp.q
    expected = qc[3] + u[:, None] * (qc[4] - qc[3])
    assert_allclose(itp(tq)[0], expected, atol=1e-16 * 4)


def test_ambiguous_flags():
    t = np.arange(5.0)
    w0 = np.array([0.0, 0.0, 1.0])
    for wT in (0.5, 2.5, 3.0, 4.0):  # rad per step
        q, w = spin(t, w0 * wT)
        # from positions: the short-way angle near pi (2.5 rad is not, 3 rad is; 4 rad looks like 2.28)
        short = min(wT, 2 * math.pi - wT)
        assert (Interpolator(t, q, method="slerp").ambiguous == (short > 0.9 * math.pi)).all()
        # from rates: |w| T > pi as well
        flagged = short > 0.9 * math.pi or wT > math.pi
        assert (Interpolator(t, q, w, method="hermite").ambiguous == flagged).all()
    assert Interpolator(t, spin(t, w0 * 0.5)[0], method="slerp").ambiguous.shape == (4,)


# ---------------------------------------------------------------------------
# Extrapolation


@pytest.mark.parametrize("method,opts,rates", VARIANTS, ids=IDS)
def test_extrapolation_coasts_at_end_rate(method, opts, rates, samples):
    t, q, w = samples
    itp = make(method, opts, rates, t, q, w, extrapolate=True)
    _, w_end = itp(t[-1:])
    _, w_beg = itp(t[:1])
    if rates:
        w_end, w_beg = w[-1:], w[:1]
    q_end, q_beg = itp(t[-1:])[0], itp(t[:1])[0]  # the curve's ends (= samples unless least squares)
    dt = np.array([0.3, 2.0])
    qe, we = itp(t[-1] + dt)
    expected = Q.multiply(q_end, Q.exp(0.5 * dt[:, None] * w_end))
    assert np.max(angle_error(qe, expected)) < 1e-14
    assert_allclose(we, np.broadcast_to(w_end, (2, 3)), atol=1e-14)
    qb, _ = itp(t[0] - dt)
    expected = Q.multiply(q_beg, Q.exp(-0.5 * dt[:, None] * w_beg))
    assert np.max(angle_error(qb, expected)) < 1e-14
    # continuous at the end sample
    qa, _ = itp(np.array([t[-1], np.nextafter(t[-1], np.inf)]))
    assert np.max(np.abs(qa[0] - qa[1])) < 1e-14


def test_extrapolation_of_a_spin_is_exact():
    w0 = np.array([0.2, 0.1, -0.4])
    t = np.arange(4.0)
    q, w = spin(t, w0)
    tq = np.array([3.5, 5.0, 10.0, -2.0])
    qo, wo = Interpolator(t, q, w, "hermite", extrapolate=True)(tq)
    qt, wt = spin(tq, w0)
    assert np.max(angle_error(qo, qt)) < 1e-14
    assert_allclose(wo, wt, atol=1e-15)


def test_scalar_query_shape(samples):
    t, q, w = samples
    qo, wo = Interpolator(t, q, w)(t[2] + 0.1)
    assert qo.shape == (4,) and wo.shape == (3,)


# ---------------------------------------------------------------------------
def test_the_default_method_follows_the_rates(samples):
    """No method named: hermite with rates, slerp without; each the same as when named."""
    t, q, w = samples
    tq = np.linspace(t[0], t[-1], 101)
    assert Interpolator(t, q, w).method == "hermite"
    assert Interpolator(t, q).method == "slerp"
    for ww, named in ((w, "hermite"), (None, "slerp")):
        qa, wa = interpolate(t, q, tq, w=ww)
        qb, wb = interpolate(t, q, tq, w=ww, method=named)
        assert_array_equal(qa, qb)
        assert_array_equal(wa, wb)


# Errors


def test_errors(samples):
    t, q, w = samples
    N = t.size
    cases = [
        (
            dict(method="bogus"),
            "Unknown `method` 'bogus'; valid methods are: linear, slerp, hermite, polynomial",
        ),
        (dict(method="hermite", w=None), "method='hermite' needs the body rates `w`"),
        (dict(method="slerp", timing="rates", w=None), "timing='rates' needs the body rates `w`"),
        (
            dict(method="slerp", timing="fast"),
            "Unknown `timing` 'fast'; valid timings are: linear, smoothstep",
        ),
        (dict(method="slerp", timing=lambda u: u + 0.5), "f(0) = 0 and f(1) = 1"),
        (dict(method="hermite", timing="smoothstep"), "`timing` applies to method='slerp' only"),
        (dict(method="hermite", degree=7), "`degree` applies to method='polynomial' only"),
        (dict(method="slerp", window=4), "`window` applies to method='polynomial' only"),
        (dict(method="polynomial", degree=4), "`degree` must be an odd positive integer"),
        (dict(method="polynomial", degree=1), "`degree` must be at least 3 with rates"),
        (dict(method="polynomial", degree=7, window=3), "`window` must be an integer >= 4"),
        (dict(method="hermite", mean_rate="yes"), "`mean_rate` must be True, False or 'auto'; got 'yes'"),
        (dict(method="propagate"), "method='propagate' needs `inertia`"),
        (dict(method="hermite", torque=[0, 0, 1]), "`torque` needs `inertia`"),
        (dict(q=q[:-1]), f"Expected `q` to have shape ({N}, 4), got ({N - 1}, 4)"),
        (dict(q=q[:, :3]), "Expected `q` to have shape (..., 4), got"),
        (dict(q=np.where(np.arange(N)[:, None] == 2, np.nan, q)), "`q` contains NaN or inf"),
        (
            dict(q=np.where(np.arange(N)[:, None] == 2, 0.0, q)),
            "`q` contains a zero quaternion (at index (2,))",
        ),
        (dict(q=q * 1.01), "usually mean a wrong column order"),
        (dict(w=w[:, :2]), f"Expected `w` to have shape ({N}, 3), got ({N}, 2)"),
        (dict(w=np.where(np.arange(N)[:, None] == 1, np.inf, w)), "`w` contains NaN or inf"),
        (dict(w=np.where(np.arange(N)[:, None] == 1, 1e150, w)), "`w` turns by |w| T = "),
        (dict(t=t[::-1]), "`t` must be strictly increasing; decreasing values"),
        (dict(t=np.where(np.arange(N) == 3, t[2], t)), "`t` must be strictly increasing; duplicate values"),
        (dict(t=t[:1], q=q[:1], w=w[:1]), "Expected at least 2 values in `t`, got 1"),
        (dict(t=np.where(np.arange(N) == 3, np.nan, t)), "`t` contains NaN or inf"),
    ]
    for kw, message in cases:
        args = dict(t=t, q=q, w=w, method="hermite")
        args.update(kw)
        with pytest.raises(ValueError) as exc:
            Interpolator(args.pop("t"), args.pop("q"), args.pop("w"), args.pop("method"), **args)
        assert message in str(exc.value), (kw, str(exc.value))
    itp = Interpolator(t, q, w)
    with pytest.raises(ValueError, match=r"`t_query` has .* outside the samples' span .* extrapolate=True"):
        itp(t[-1] + 1.0)
    with pytest.raises(ValueError, match=r"`t_query` has .* outside"):
        itp(np.array([t[0] - 1e-9, t[1]]))
    with pytest.raises(ValueError, match=r"`t_query` contains NaN"):
        itp([np.nan])
    with pytest.raises(ValueError, match=r"`i` must be an interval index in \[0, 14\]"):
        itp.segment(N)


def test_non_unit_quaternions_are_normalized(samples):
    t, q, w = samples
    a, _ = interpolate(t, q * 1.0005, t[:3] + 0.1, w)
    b, _ = interpolate(t, q, t[:3] + 0.1, w)
    assert_allclose(a, b, atol=1e-15 * 4)


# ---------------------------------------------------------------------------
# Dynamics: method "propagate" and extrapolation with inertia

PROPAGATION = 1e-8  # rad, rad/s: rkmk4 at 0.01 s steps over <= 5 s (the default 1e-3 s: ~1e-12)


def test_propagate_follows_the_free_body():
    t = np.arange(0.0, 10.0 + 1e-9, 0.5)
    q, w = coning(t)
    itp = Interpolator(t, q, w, "propagate", inertia=free_body(), extrapolate=True)
    tq = np.linspace(-2.0, 14.0, 401)
    qo, wo = itp(tq)
    qt, wt = coning(tq)
    assert np.max(angle_error(qo, qt)) < PROPAGATION
    assert_allclose(wo, wt, atol=PROPAGATION)
    # the samples themselves
    qs, ws = itp(t)
    assert np.max(angle_error(qs, q)) < SAMPLE_ANGLE
    assert_allclose(ws, w, atol=SAMPLE_RATE)
    # rate = derivative of the attitude (to the integrator's accuracy)
    h = 1e-6
    tm = 0.5 * (t[:-1] + t[1:]) + 0.003
    qa, wa = itp(tm)
    wd = Q.rate_from_derivative(qa, (itp(tm + h)[0] - itp(tm - h)[0]) / (2 * h))
    assert_allclose(wd, wa, atol=KINEMATIC)


def test_a_stepped_propagation_segment_equals_a_fresh_one():
    t = np.arange(0.0, 4.0 + 1e-9, 0.5)
    q, w = coning(t)
    itp = Interpolator(
        t, q, w, "propagate", inertia=free_body(), torque=[0.01, 0.0, -0.02], step=0.03, extrapolate=True
    )
    N = t.size
    # a segment stepped forward (the FMU's use) gives what a fresh one gives
    seg = itp.segment(N - 1)
    for x in np.arange(t[-1], t[-1] + 0.2, 0.001):
        assert seg(float(x)) == itp.extrapolation_segment()(float(x))


def test_propagate_with_torque_matches_dynamics():
    """Between samples, the attitude is dynamics.propagate from the sample (same steps)."""
    from attitude_fmu.dynamics import propagate

    t = np.array([0.0, 1.0, 2.0])
    q, w = coning(t)
    J = free_body()
    tau = np.array([0.02, -0.01, 0.005])
    itp = Interpolator(t, q, w, "propagate", inertia=J, torque=tau, step=0.01)
    tq = np.array([1.0, 1.25, 1.5, 1.99])
    qp, wp = propagate(itp.q[1], w[1], tq, J, torque=tau, step=0.01)
    qo, wo = itp(tq)
    assert np.max(angle_error(qo, qp)) < 1e-13
    assert_allclose(wo, wp, atol=1e-13)


def test_dynamic_extrapolation_beats_coasting():
    t = np.arange(0.0, 10.0 + 1e-9, 0.5)
    q, w = coning(t)
    tq = np.array([11.0, 13.0, 15.0])
    qt, _ = coning(tq)
    dyn = Interpolator(t, q, w, "hermite", inertia=free_body(), extrapolate=True)(tq)[0]
    coast = Interpolator(t, q, w, "hermite", extrapolate=True)(tq)[0]
    assert np.max(angle_error(dyn, qt)) < PROPAGATION
    assert np.max(angle_error(coast, qt)) > 0.1


def test_dynamics_errors(samples):
    t, q, w = samples
    with pytest.raises(ValueError, match="`inertia` must be positive definite"):
        Interpolator(t, q, w, "propagate", inertia=[[1, 0, 0], [0, -1, 0], [0, 0, 1]])
    with pytest.raises(ValueError, match=r"Expected `torque` to have shape \(3,\)"):
        Interpolator(t, q, w, "propagate", inertia=[1, 2, 2], torque=[1, 2])
    with pytest.raises(ValueError, match="`step` must be a positive time"):
        Interpolator(t, q, w, "propagate", inertia=[1, 2, 2], step=-0.1)
    with pytest.raises(ValueError, match="method='propagate' needs the body rates `w`"):
        Interpolator(t, q, None, "propagate", inertia=[1, 2, 2])


# ---------------------------------------------------------------------------
# Invariants on random data (hypothesis)

_finite = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=25, deadline=None)
@given(
    raw=arrays(float, (6, 4), elements=_finite),
    rates=arrays(float, (6, 3), elements=_finite),
    gaps=arrays(float, 5, elements=st.floats(0.05, 2.0)),
    method=st.sampled_from(["linear", "slerp", "hermite", "polynomial", "squad"]),
)
def test_invariants_on_random_samples(raw, rates, gaps, method):
    """Unit, sign-continuous output; samples reproduced; rate = derivative."""
    from hypothesis import assume

    norms = np.linalg.norm(raw, axis=1)
    assume(np.all(norms > 0.1))
    q = raw / norms[:, None]
    t = np.concatenate([[0.0], np.cumsum(gaps)])
    w = rates if method in ("hermite", "polynomial") else None
    itp = Interpolator(t, q, w, method, **({"degree": 3} if method == "polynomial" else {}))
    tq = np.sort(np.concatenate([t, t[:-1] + 0.37 * gaps, t[:-1] + 0.81 * gaps]))
    qo, wo = itp(tq)
    assert_allclose(np.linalg.norm(qo, axis=1), 1.0, atol=1e-15 * 4)
    assert np.max(angle_error(itp(t)[0], q)) < 1e-14  # random data: larger coefficients
    h = 1e-7
    inner = (tq > t[0] + h) & (tq < t[-1] - h) & ~np.isin(tq, t)
    qd = (itp(tq[inner] + h)[0] - itp(tq[inner] - h)[0]) / (2 * h)
    # random samples and rates make fast, strongly curved motion: loosened, relative to its size
    scale = 1.0 + np.max(np.abs(wo)) ** 2
    assert_allclose(Q.rate_from_derivative(qo[inner], qd), wo[inner], atol=KINEMATIC * 10 * scale)


def test_diverging_integration_names_the_step():
    """30 rad per integrator step: the caller hears about `step` (no garbage comes back)."""
    t, q, w = [0.0, 2.0], [[0.0, 0.0, 0.0, 1.0]] * 2, [[1.0, 0.0, 300.0]] * 2
    for method, more in (("propagate", {}), ("hermite", {"extrapolate": True})):
        itp = Interpolator(t, q, w, method, inertia=[1.0, 1.0, 1.5], step=0.1, **more)
        with pytest.raises(ValueError, match="`step` = 0.1 s is too coarse"):
            itp([1.9, 4.0] if more else [1.9])


# ---------------------------------------------------------------------------
# Odd types (issue 14): a TypeError or ValueError naming the argument, never numpy's own

ODD = [
    ["a", "b"],
    ["1.0", "2.0"],
    {"t": 1.0},
    None,
    [None, 1.0],
    [[1.0, None]],
    {1.0, 2.0},
    object(),
    [1.0, [2.0, 3.0]],
    b"\x00\x01",
]


@pytest.mark.parametrize("arg", ["t", "q", "w", "t_query", "inertia", "torque", "step"])
@pytest.mark.parametrize("odd", ODD, ids=[type(x).__name__ + str(i) for i, x in enumerate(ODD)])
def test_odd_types_name_the_argument(arg, odd, samples):
    t, q, w = samples
    kw = {
        "t": t,
        "q": q,
        "w": w,
        "t_query": t[:3] + 0.1,
        "inertia": [1.0, 2.0, 2.5],
        "torque": None,
        "step": None,
    }
    if odd is None and arg in ("w", "torque", "step"):
        return  # None is their "not given"
    kw[arg] = odd
    with pytest.raises((TypeError, ValueError), match=f"`{arg}`"):
        Interpolator(
            kw["t"],
            kw["q"],
            kw["w"],
            "propagate",
            inertia=kw["inertia"],
            torque=kw["torque"],
            step=kw["step"],
        )(kw["t_query"])


@pytest.mark.parametrize("flag", ["extrapolate", "normalize"])
@pytest.mark.parametrize("odd", ["yes", None, [True], 1.5])
def test_flags_take_booleans_only(flag, odd, samples):
    t, q, w = samples
    with pytest.raises(TypeError, match=f"`{flag}`"):
        Interpolator(t, q, w, **{flag: odd})
