"""Rigid-body dynamics against closed forms: Euler's equations and their integrators.

Truths used: constant (and polynomial, piecewise) torque about a principal
axis from rest; the torque-free axisymmetric body (q(t) = A(t) q0 C(t)); the
torque-free asymmetric body (Jacobi elliptic functions); conservation of the
inertial angular momentum H_ref = R(q) J w, of the energy, and H_ref' = tau_ref
for a torque fixed in the reference frame; the frame change of a body
described in rotated axes; measured convergence orders (of the steps and of
the dense output); scipy's DOP853, an independent implementation of dop853;
results at 1e6 output times against the stepped values.
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.special import ellipj

from attitude_fmu import quaternion as Q
from attitude_fmu.dynamics import (
    DEFAULT_STEP,
    FIXED_STEP_METHODS,
    METHODS,
    angular_momentum,
    norm_error,
    propagate,
    rigid_body_step,
    rotational_energy,
    scalar_inertia,
)
from attitude_fmu.testing import angle_error as angle

# Tolerances (rad for attitude angles, rad/s for rates, dimensionless when relative)
EXACT_ANGLE = 1e-12  # rad: rkmk4 is exact for rotations about a fixed axis
EXACT_RATE = 1e-12  # rad/s
AXISYM_RK4 = 2e-5  # rad after 100 s at h = 0.1 s (issue 3)
AXISYM_RKMK4 = 1e-5  # rad after 100 s at h = 0.1 s (issue 3)
JACOBI_RATE = 1e-9  # rad/s, dopri5 at rtol 1e-12 (issue 3)
H_RELATIVE_DOPRI5 = 1e-10  # relative drift of H_ref, dopri5 at rtol 1e-12
H_RELATIVE_SPLITTING = 1e-13  # relative drift of H_ref after 1e5 splitting steps
UNIT_NORM = 1e-15  # | |q| - 1 |
SCALAR_VS_BATCH = 1e-15  # same numbers from both paths
TWIN = 1e-12  # rad and rad/s: rotated-axes body vs its principal twin

I_AXI = np.diag([2.0, 2.0, 1.0])
I_ASYM = np.array([1.0, 2.0, 3.0])


# ---------------------------------------------------------------------------
# Closed forms
# ---------------------------------------------------------------------------


def axisymmetric_truth(q0, w0, t, It=2.0, Ia=1.0):
    """Torque-free axisymmetric body (I = diag(It, It, Ia)): q(t) = A(t) (x) q0 (x) C(t).

    A turns about the inertial angular momentum at |H| / It, C about the body
    symmetry axis at -lambda, lambda = (Ia - It) w3 / It; the body rate is
    w(t) = R(C(t))^T w0 (the transverse rate turns at lambda in the body).
    """
    J = np.diag([It, It, Ia])
    H = Q.rotate(q0, J @ w0)
    h = np.linalg.norm(H)
    lam = (Ia - It) * w0[2] / It
    A = Q.from_axis_angle(H / h, h * t / It)
    C = Q.from_axis_angle([0.0, 0.0, 1.0], -lam * t)
    q = Q.multiply(Q.multiply(A, q0), C)
    w = Q.rotate(Q.conjugate(C), np.broadcast_to(w0, (t.size, 3)))
    return q, w


def jacobi_rates(I, w0, t):
    """Body rates of the torque-free asymmetric body I1 < I2 < I3 (Landau & Lifshitz, sec. 37).

    ``w0 = (a, 0, c)`` with ``a, c > 0``. For M^2 > 2 E I2 (tumbling about the
    major axis): w1 = A cn(tau), w2 = B sn(tau), w3 = C dn(tau); for
    M^2 < 2 E I2 (about the minor axis) the suffixes 1 and 3 swap. In both
    cases w2 starts increasing, as I2 w2'(0) = (I3 - I1) w3 w1 > 0 says.
    """
    I1, I2, I3 = I
    a, b, c = w0
    assert b == 0.0 and a > 0.0 and c > 0.0
    E2 = I1 * a * a + I3 * c * c  # 2 E
    M2 = (I1 * a) ** 2 + (I3 * c) ** 2  # |H|^2
    swap = M2 < E2 * I2
    if swap:
        I1, I3 = I3, I1
    k2 = (I2 - I1) * (E2 * I3 - M2) / ((I3 - I2) * (M2 - E2 * I1))
    rate = math.sqrt((I3 - I2) * (M2 - E2 * I1) / (I1 * I2 * I3))
    sn, cn, dn, _ = ellipj(rate * t, k2)
    w1 = math.sqrt((E2 * I3 - M2) / (I1 * (I3 - I1))) * cn
    w2 = math.sqrt((E2 * I3 - M2) / (I2 * (I3 - I2))) * sn
    w3 = math.sqrt((M2 - E2 * I1) / (I3 * (I3 - I1))) * dn
    if swap:
        return np.stack([w3, w2, w1], axis=-1)
    return np.stack([w1, w2, w3], axis=-1)


def principal_slew(q0, axis, w0, tau, inertia, t):
    """Constant torque about a principal axis with the rate along it: theta = w0 t + tau t^2 / (2 I)."""
    e = np.asarray(axis, float) / np.linalg.norm(axis)
    theta = w0 * t + 0.5 * tau / inertia * t * t
    q = Q.multiply(q0, Q.from_axis_angle(e, theta))
    w = np.outer(w0 + tau / inertia * t, e)
    return q, w


def relative_drift(H):
    return np.max(np.linalg.norm(H - H[0], axis=-1)) / np.linalg.norm(H[0])


Q0 = Q.from_rotvec([0.2, -0.4, 0.7])
Q0_FLOATS = tuple(float(x) for x in Q0)


# ---------------------------------------------------------------------------
# Constant and piecewise torques about a principal axis: exact for rkmk4
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("k", [0, 1, 2])
def test_constant_torque_from_rest_rkmk4_exact(k):
    e = np.eye(3)[k]
    tau = 0.05
    t = np.linspace(0.0, 20.0, 41)
    q, w = propagate(Q0, [0.0, 0.0, 0.0], t, I_ASYM, torque=tau * e, method="rkmk4", step=0.05)
    qt, wt = principal_slew(Q0, e, 0.0, tau, I_ASYM[k], t)
    assert np.max(angle(q, qt)) <= EXACT_ANGLE
    assert_allclose(w, wt, atol=EXACT_RATE, rtol=0)


@pytest.mark.parametrize(
    "method, tol",
    [
        ("rk4", 1e-8),  # rad: RK4 on the quaternion components is not exact, O(h^4)
        ("splitting", 1e-12),  # the rotation about one principal axis is solved exactly
        ("dopri5", 1e-9),  # rad: within rtol 1e-10 over 20 s
        ("dop853", 1e-9),  # rad: within rtol 1e-10 over 20 s
    ],
)
def test_constant_torque_from_rest_other_methods(method, tol):
    e = np.array([0.0, 1.0, 0.0])
    tau = 0.05
    t = np.linspace(0.0, 20.0, 41)
    q, w = propagate(Q0, [0.0, 0.3, 0.0], t, I_ASYM, torque=tau * e, method=method, step=0.05, rtol=1e-10)
    qt, wt = principal_slew(Q0, e, 0.3, tau, I_ASYM[1], t)
    assert np.max(angle(q, qt)) <= tol
    assert_allclose(w, wt, atol=tol, rtol=0)


def test_time_dependent_torque_callable_rkmk4_exact():
    # tau(t) = a t about axis 3 from rest: w = a t^2 / (2 I), theta = a t^3 / (6 I);
    # RK4 integrates the cubic exactly, so rkmk4 is exact to rounding.
    a, I3 = 0.01, I_ASYM[2]
    t = np.linspace(0.0, 10.0, 21)
    q, w = propagate(
        Q0, [0, 0, 0], t, I_ASYM, torque=lambda tt, qq, ww: [0.0, 0.0, a * tt], method="rkmk4", step=0.1
    )
    theta = a * t**3 / (6 * I3)
    qt = Q.multiply(Q0, Q.from_axis_angle([0, 0, 1.0], theta))
    assert np.max(angle(q, qt)) <= EXACT_ANGLE
    assert_allclose(w[:, 2], a * t**2 / (2 * I3), atol=EXACT_RATE, rtol=0)


def piecewise_truth(t, tt, tv, hold, inertia):
    """theta(t), w(t) about one principal axis from rest under sampled scalar torque."""

    def tau_at(s):
        if hold == "zoh":
            k = np.clip(np.searchsorted(tt, s, side="right") - 1, 0, tt.size - 1)
            return tv[k]
        return np.interp(s, tt, tv)

    # integrate exactly: torque piecewise polynomial of degree <= 1 between knots
    knots = np.union1d(tt, t)
    knots = knots[(knots >= t[0]) & (knots <= t[-1])]
    th, om = [0.0], [0.0]
    for a, b in zip(knots[:-1], knots[1:]):
        # the torque is linear on (a, b) (zoh: constant)
        if hold == "zoh":
            ta = tb = tau_at(0.5 * (a + b))
        else:
            ta, tb = np.interp(a, tt, tv), np.interp(b, tt, tv)
        h = b - a
        slope = (tb - ta) / h
        th.append(th[-1] + om[-1] * h + (ta * h * h / 2 + slope * h**3 / 6) / inertia)
        om.append(om[-1] + (ta * h + slope * h * h / 2) / inertia)
    idx = np.searchsorted(knots, t)
    return np.array(th)[idx], np.array(om)[idx]


@pytest.mark.parametrize("hold", ["zoh", "linear"])
@pytest.mark.parametrize(
    "method, tol", [("rkmk4", EXACT_ANGLE), ("splitting", 1e-12), ("dopri5", 1e-9), ("dop853", 1e-9)]
)
def test_sampled_torque_holds_against_closed_form(hold, method, tol):
    # torque samples off the output grid: their times become step boundaries,
    # so the jumps (zoh) and kinks (linear) never fall inside a step.
    tt = np.array([0.3, 1.7, 2.2, 4.05, 6.5])
    tv = np.array([0.02, -0.05, 0.01, 0.04, 0.0])
    t = np.linspace(0.0, 8.0, 17)
    torque = (tt, np.outer(tv, [1.0, 0.0, 0.0]))
    q, w = propagate(
        Q0, [0, 0, 0], t, I_ASYM, torque=torque, torque_hold=hold, method=method, step=0.05, rtol=1e-11
    )
    theta, omega = piecewise_truth(t, tt, tv, hold, I_ASYM[0])
    qt = Q.multiply(Q0, Q.from_axis_angle([1.0, 0, 0], theta))
    if method == "splitting" and hold == "linear":
        # the kicks integrate a linear torque's impulse exactly but miss its
        # b h^3 / 6 share of the angle each step: theta is off by
        # h^2 / 6 (tau(t) - tau(t0)) / I, O(h^2) (2.9e-5 rad here)
        tol = 1.1 * 0.05**2 / 6 * np.ptp(tv) / I_ASYM[0]
    assert np.max(angle(q, qt)) <= tol
    assert_allclose(w[:, 0], omega, atol=max(tol, EXACT_RATE), rtol=0)


# ---------------------------------------------------------------------------
# Torque-free axisymmetric body: accuracy and convergence order
# ---------------------------------------------------------------------------

W_AXI = np.array([0.3, -0.2, 1.0])


def axisym_error(method, h, T=100.0):
    t = np.linspace(0.0, T, 101)
    q, w = propagate(Q0, W_AXI, t, I_AXI, method=method, step=h)
    qt, wt = axisymmetric_truth(Q0, W_AXI, t)
    return np.max(angle(q, qt)), np.max(np.abs(w - wt))


def test_axisymmetric_closed_form_is_a_solution():
    # the truth itself: derivative of q gives w, and w satisfies Euler's equations
    t = np.linspace(0.0, 10.0, 2001)
    q, w = axisymmetric_truth(Q0, W_AXI, t)
    qd = np.gradient(q, t, axis=0, edge_order=2)
    assert_allclose(Q.rate_from_derivative(q, qd)[5:-5], w[5:-5], atol=1e-5)
    wd = np.gradient(w, t, axis=0, edge_order=2)
    euler = np.linalg.solve(I_AXI, -np.cross(w, w @ I_AXI).T).T
    assert_allclose(wd[5:-5], euler[5:-5], atol=1e-5)


@pytest.mark.parametrize("method, tol", [("rk4", AXISYM_RK4), ("rkmk4", AXISYM_RKMK4)])
def test_axisymmetric_accuracy_and_order(method, tol):
    e1, _ = axisym_error(method, 0.1)
    e2, _ = axisym_error(method, 0.05)
    assert e1 <= tol
    order = math.log2(e1 / e2)
    assert 3.7 <= order <= 4.4, order


def test_splitting_and_dopri5_orders():
    e1, _ = axisym_error("splitting", 0.1, T=20.0)
    e2, _ = axisym_error("splitting", 0.05, T=20.0)
    assert 1.9 <= math.log2(e1 / e2) <= 2.1
    # one fixed step of dopri5's 5th-order formula: global order 5 (measured
    # on the rates; the attitude error has partial cancellations that make its
    # ratio wander between 4.5 and 6.5)
    J, Ji = scalar_inertia(I_AXI)
    errs = []
    for n in (100, 200):
        q, w, h = Q0_FLOATS, tuple(W_AXI), 10.0 / n
        for _ in range(n):
            q, w = rigid_body_step(q, w, h, (0.0, 0.0, 0.0), J, Ji, "dopri5")
        _, wt = axisymmetric_truth(Q0, W_AXI, np.array([10.0]))
        errs.append(np.max(np.abs(np.array(w) - wt[0])))
    assert 4.7 <= math.log2(errs[0] / errs[1]) <= 5.3


def test_dopri5_meets_its_tolerance_on_axisymmetric_body():
    t = np.linspace(0.0, 100.0, 1001)
    qt, wt = axisymmetric_truth(Q0, W_AXI, t)
    for rtol, tol in ((1e-8, 1e-6), (1e-11, 1e-9)):  # global error ~ 100x rtol over 100 s
        stats = {}
        q, w = propagate(Q0, W_AXI, t, I_AXI, method="dopri5", rtol=rtol, atol=1e-14, stats=stats)
        assert np.max(angle(q, qt)) <= tol
        assert_allclose(w, wt, atol=tol, rtol=0)
        assert stats["rhs"] >= 6 * stats["steps"]
    # the largest step is honoured
    stats = {}
    propagate(Q0, W_AXI, t[:11], I_AXI, method="dopri5", rtol=1e-3, step=0.01, stats=stats)
    assert stats["steps"] >= 1.0 / 0.01


# ---------------------------------------------------------------------------
# Torque-free asymmetric body: Jacobi elliptic functions
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("w0", [(0.5, 0.0, 1.0), (1.0, 0.0, 0.3)])
def test_jacobi_closed_form_is_a_solution(w0):
    # the truth itself satisfies Euler's equations (finite differences)
    t = np.linspace(0.0, 20.0, 4001)
    w = jacobi_rates(I_ASYM, np.array(w0), t)
    assert_allclose(w[0], w0, atol=1e-15)
    wd = np.gradient(w, t, axis=0, edge_order=2)
    J = np.diag(I_ASYM)
    euler = np.linalg.solve(J, -np.cross(w, w @ J).T).T
    assert_allclose(wd[5:-5], euler[5:-5], atol=1e-5)


@pytest.mark.parametrize("w0", [(0.5, 0.0, 1.0), (1.0, 0.0, 0.3)])
def test_asymmetric_body_against_jacobi_elliptic(w0):
    w0 = np.array(w0)
    t = np.linspace(0.0, 100.0, 1001)
    wt = jacobi_rates(I_ASYM, w0, t)
    q, w = propagate(Q0, w0, t, I_ASYM, method="dopri5", rtol=1e-12, atol=1e-14)
    assert_allclose(w, wt, atol=JACOBI_RATE, rtol=0)
    assert relative_drift(angular_momentum(q, w, I_ASYM)) <= H_RELATIVE_DOPRI5


@pytest.mark.parametrize("method, tol", [("rk4", 1e-8), ("rkmk4", 1e-8), ("splitting", 1e-3)])
def test_fixed_step_methods_against_jacobi_elliptic(method, tol):
    # tolerances in rad/s at h = 0.01 s over 100 s: ~4e-9 for the 4th-order
    # methods, ~4e-4 for the 2nd-order splitting
    w0 = np.array([0.5, 0.0, 1.0])
    t = np.linspace(0.0, 100.0, 101)
    q, w = propagate(Q0, w0, t, I_ASYM, method=method, step=0.01)
    assert_allclose(w, jacobi_rates(I_ASYM, w0, t), atol=tol, rtol=0)


# ---------------------------------------------------------------------------
# Long runs: invariants of the splitting, unit norm
# ---------------------------------------------------------------------------

N_LONG = 100_000


@pytest.fixture(scope="module")
def long_splitting():
    t = np.linspace(0.0, N_LONG * 0.01, N_LONG + 1)  # one step per output
    w0 = np.array([0.2, 0.6, -0.4])
    q, w = propagate(Q0, w0, t, I_ASYM, method="splitting", step=0.01)
    return t, q, w


def test_splitting_keeps_inertial_momentum_over_1e5_steps(long_splitting):
    _, q, w = long_splitting
    assert relative_drift(angular_momentum(q, w, I_ASYM)) <= H_RELATIVE_SPLITTING


def test_splitting_energy_error_is_bounded(long_splitting):
    t, q, w = long_splitting
    T = rotational_energy(w, I_ASYM)
    err = np.abs(T / T[0] - 1.0)
    first = np.max(err[: N_LONG // 10])  # the first 100 s
    # no secular growth: the whole 1000 s stays within the band of the first 100 s
    assert np.max(err) <= 1.2 * first
    # and the band is the O(h^2) modified-energy offset, not drift
    assert first <= 1e-5


def test_splitting_unit_norm_over_1e5_steps(long_splitting):
    _, q, _ = long_splitting
    assert np.max(np.abs(norm_error(q))) <= UNIT_NORM


def test_rkmk4_unit_norm_over_1e5_steps():
    t = np.linspace(0.0, N_LONG * 0.01, N_LONG + 1)
    q, _ = propagate(Q0, [0.2, 0.6, -0.4], t, I_ASYM, torque=[0.001, 0.0, -0.002], method="rkmk4", step=0.01)
    assert np.max(np.abs(norm_error(q))) <= UNIT_NORM


def test_rkmk4_is_unit_by_construction_before_rounding_cleanup():
    # even a huge step (3 rad of rotation) leaves |q| = 1 before the renormalization
    from attitude_fmu.dynamics import _step_rkmk4

    J, Ji = scalar_inertia(I_ASYM)
    q, _ = _step_rkmk4(0.0, tuple(Q0), (1.0, 2.0, -2.0), 1.0, (0.1, 0.2, 0.3), J, Ji, _raw=True)
    assert abs(math.sqrt(sum(x * x for x in q)) - 1.0) <= 4 * UNIT_NORM


@settings(max_examples=20, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3),
    st.floats(1.0, 2.0),
    st.floats(1.0, 2.0),
)
def test_splitting_invariants_hypothesis(rv, w0, a, b):
    # any body (rotated axes, moments in [1, 2] satisfy the triangle inequality), any rate
    P = Q.as_matrix(Q.from_rotvec(rv))
    J = P @ np.diag([1.0, a, b]) @ P.T
    t = np.linspace(0.0, 10.0, 11)
    q, w = propagate(Q0, w0, t, J, method="splitting", step=0.01)
    H = angular_momentum(q, w, J)
    scale = max(np.linalg.norm(H[0]), 1e-300)
    assert np.max(np.linalg.norm(H - H[0], axis=-1)) <= 1e-13 * max(scale, 1.0)
    assert np.max(np.abs(norm_error(q))) <= UNIT_NORM


@settings(max_examples=20, deadline=None)
@given(
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    st.integers(0, 2),
    st.floats(-0.1, 0.1),
    st.floats(-1.0, 1.0),
)
def test_rkmk4_exact_about_any_principal_axis(rv, k, tau, w0):
    # constant torque along a principal axis of a body in rotated axes, rate along it
    P = Q.as_matrix(Q.from_rotvec(rv))
    moments = np.array([1.0, 1.5, 2.0])
    J = P @ np.diag(moments) @ P.T
    e = P[:, k]
    t = np.linspace(0.0, 5.0, 6)
    q, w = propagate(Q0, w0 * e, t, J, torque=tau * e, method="rkmk4", step=0.1)
    qt, wt = principal_slew(Q0, e, w0, tau, moments[k], t)
    assert np.max(angle(q, qt)) <= EXACT_ANGLE
    assert_allclose(w, wt, atol=EXACT_RATE, rtol=0)


# ---------------------------------------------------------------------------
# The adaptive pairs (dopri5, dop853): generated float steps, orders,
# tolerance, dense output, invariants, many output times
# ---------------------------------------------------------------------------

ADAPTIVE = ("dopri5", "dop853")


@pytest.mark.parametrize("principal", [True, False])
@pytest.mark.parametrize("callable_tau", [False, True])
@pytest.mark.parametrize("method", ADAPTIVE)
def test_generated_rhs_is_eulers_equations(method, principal, callable_tau):
    # the written-out right-hand side of each variant against _qdot/_wdot
    from attitude_fmu.dynamics import _RK, _inertia_params, _qdot, _torque_arg, _wdot

    J = I_ASYM if principal else [[1.2, 0.1, -0.05], [0.1, 2.0, 0.2], [-0.05, 0.2, 2.6]]
    Jr, Jir = scalar_inertia(J)
    pr, P = _inertia_params(Jr, Jir)
    assert pr is principal
    tau = (lambda t, q, w: (0.01 * t, -0.1 * w[1], q[0])) if callable_tau else (0.01, -0.02, 0.03)
    rhs, _ = _RK[method, pr, callable_tau]
    rng = np.random.default_rng(7)
    for _ in range(5):
        y = tuple(float(x) for x in rng.normal(size=7))
        ta = tau(0.3, y[:4], y[4:]) if callable_tau else tau
        ref = _qdot(y[:4], y[4:]) + _wdot(y[4:], ta, Jr, Jir)
        assert_allclose(rhs(0.3, y, _torque_arg(pr, P, tau), P), ref, atol=1e-15, rtol=1e-14)


@pytest.mark.parametrize("principal", [True, False])
def test_dop853_step_and_dense_output_match_scipy(principal):
    # an independent implementation of the same tableau: scipy's DOP853 (numpy),
    # one step of h from the same state, its solution and its dense output
    from scipy.integrate import DOP853

    from attitude_fmu.dynamics import _RK, _dense_eval, _inertia_params, _qdot, _torque_arg, _wdot

    J = I_ASYM if principal else [[1.2, 0.1, -0.05], [0.1, 2.0, 0.2], [-0.05, 0.2, 2.6]]
    Jr, Jir = scalar_inertia(J)
    pr, P = _inertia_params(Jr, Jir)
    tau = (0.01, -0.02, 0.03)

    def f(t, y):
        y = tuple(y)
        return np.array(_qdot(y[:4], y[4:]) + _wdot(y[4:], tau, Jr, Jir))

    y0 = Q0_FLOATS + (0.5, -0.3, 1.0)
    h = 0.4
    sp = DOP853(f, 0.0, np.array(y0), h, first_step=h, max_step=h, rtol=1e-3, atol=1e-3)
    sp.step()
    assert sp.t == h
    rhs, step = _RK["dop853", pr, False]
    arg = _torque_arg(pr, P, tau)
    yn, _, err, F = step(0.0, y0, h, rhs(0.0, y0, arg, P), arg, P, 1e-3, 1e-3, True)
    assert err <= 1.0
    assert_allclose(yn, sp.y, atol=1e-15, rtol=0)
    tq = np.linspace(0.0, h, 9)[1:-1]
    Y = np.empty((tq.size, 7))
    _dense_eval("dop853", tq, Y, [(0, tq.size, 0.0, h, y0, F)])
    assert_allclose(Y, sp.dense_output()(tq).T, atol=1e-15, rtol=0)


@pytest.mark.parametrize("method, order", [("dopri5", 5), ("dop853", 8)])
def test_adaptive_formulas_convergence_order(method, order):
    # fixed steps of the high-order formula (rigid_body_step): global order
    # on the axisymmetric body, rates and attitude
    J, Ji = scalar_inertia(I_AXI)
    ns = (10, 20) if method == "dop853" else (100, 200)  # errors well above rounding
    errs = []
    for n in ns:
        q, w, h = Q0_FLOATS, tuple(W_AXI), 10.0 / n
        for _ in range(n):
            q, w = rigid_body_step(q, w, h, (0.0, 0.0, 0.0), J, Ji, method)
        qt, wt = axisymmetric_truth(Q0, W_AXI, np.array([10.0]))
        errs.append((np.max(np.abs(np.array(w) - wt[0])), angle(np.array(q), qt[0])[()]))
    rate_order = math.log2(errs[0][0] / errs[1][0])
    angle_order = math.log2(errs[0][1] / errs[1][1])
    # measured: dop853 8.1 and 8.0, dopri5 4.9 and 4.5 (the attitude error
    # of dopri5 has partial cancellations, as in test_splitting_and_dopri5_orders)
    assert order - 0.6 <= rate_order <= order + 0.6, rate_order
    assert order - 0.6 <= angle_order <= order + 0.6, angle_order


@pytest.mark.parametrize("method, order", [("dopri5", 5), ("dop853", 8)])
def test_dense_output_local_order(method, order):
    # one step of h from the exact state; the dense output inside the step
    # (x = 1/3, 2/3) has a local error O(h^order): dopri5's interpolant is
    # of 4th order (order 5), dop853's of 7th order (order 8)
    from attitude_fmu.dynamics import _RK, _dense_eval, _inertia_params, _torque_arg

    Jr, Jir = scalar_inertia(I_ASYM)
    pr, P = _inertia_params(Jr, Jir)
    rhs, step = _RK[method, pr, False]
    arg = _torque_arg(pr, P, (0.0, 0.0, 0.0))
    w0 = np.array([0.5, 0.0, 1.0])
    y0 = (0.0, 0.0, 0.0, 1.0) + tuple(w0)
    errs = []
    for h in (0.8, 0.4):
        _, _, _, F = step(0.0, y0, h, rhs(0.0, y0, arg, P), arg, P, 1.0, 1.0, True)
        tq = np.array([h / 3, 2 * h / 3])
        Y = np.empty((2, 7))
        _dense_eval(method, tq, Y, [(0, 2, 0.0, h, y0, F)])
        errs.append(np.max(np.abs(Y[:, 4:] - jacobi_rates(I_ASYM, w0, tq))))
    measured = math.log2(errs[0] / errs[1])
    assert order - 0.5 <= measured <= order + 1.0, measured  # measured 4.8 and 7.8


@pytest.mark.parametrize("method", ADAPTIVE)
def test_adaptive_error_follows_the_tolerance(method):
    # axisymmetric body, 100 s: the global error stays within 100 rtol and
    # falls with rtol (x1000 tighter: at least x100 smaller). Measured for
    # dop853 (angle, rate): 2e-6/7e-8 at 1e-7, 2e-10/8e-12 at 1e-11.
    t = np.linspace(0.0, 100.0, 1001)
    qt, wt = axisymmetric_truth(Q0, W_AXI, t)
    errs = []
    for rtol in (1e-6, 1e-9, 1e-12):
        stats = {}
        q, w = propagate(Q0, W_AXI, t, I_AXI, method=method, rtol=rtol, atol=rtol * 1e-2, stats=stats)
        e = max(np.max(angle(q, qt)), np.max(np.abs(w - wt)))
        assert e <= 100 * rtol, (rtol, e)
        errs.append(e)
        assert stats["steps"] + stats["rejected"] > 0
    assert errs[1] <= errs[0] / 100 and errs[2] <= errs[1] / 100, errs


def test_dop853_needs_fewer_steps_than_dopri5_when_tight():
    t = np.linspace(0.0, 100.0, 101)
    s5, s8 = {}, {}
    propagate(Q0, W_AXI, t, I_AXI, method="dopri5", rtol=1e-10, atol=1e-12, stats=s5)
    propagate(Q0, W_AXI, t, I_AXI, method="dop853", rtol=1e-10, atol=1e-12, stats=s8)
    assert s8["steps"] * 4 <= s5["steps"], (s5, s8)
    assert s8["rhs"] == 1 + 1 + 12 * (s8["steps"] + s8["rejected"]) + 3 * s8["dense_steps"]


@pytest.mark.parametrize("w0", [(0.5, 0.0, 1.0), (1.0, 0.0, 0.3)])
def test_dop853_against_jacobi_and_invariants(w0):
    # torque-free asymmetric body: rates against Jacobi's elliptic functions,
    # inertial momentum and energy constant (measured 2e-12, 1.3e-12, 9e-13)
    w0 = np.array(w0)
    t = np.linspace(0.0, 100.0, 1001)
    q, w = propagate(Q0, w0, t, I_ASYM, method="dop853", rtol=1e-12, atol=1e-14)
    assert_allclose(w, jacobi_rates(I_ASYM, w0, t), atol=JACOBI_RATE, rtol=0)
    assert relative_drift(angular_momentum(q, w, I_ASYM)) <= H_RELATIVE_DOPRI5
    T = rotational_energy(w, I_ASYM)
    assert np.max(np.abs(T / T[0] - 1.0)) <= H_RELATIVE_DOPRI5


@pytest.mark.parametrize("method", ADAPTIVE)
def test_dense_output_accuracy_between_steps(method):
    # 20001 outputs over 100 s, many per step: every one within the error
    # the tolerance gives at the step ends (global error ~ 15 rtol here)
    t = np.linspace(0.0, 100.0, 20001)
    stats = {}
    q, w = propagate(Q0, W_AXI, t, I_AXI, method=method, rtol=1e-10, atol=1e-12, stats=stats)
    assert stats["steps"] < t.size / 5  # the outputs are dense, not steps
    qt, wt = axisymmetric_truth(Q0, W_AXI, t)
    assert np.max(angle(q, qt)) <= 1e-8
    assert_allclose(w, wt, atol=1e-8, rtol=0)
    assert np.max(np.abs(norm_error(q))) <= UNIT_NORM


@pytest.mark.parametrize("method", ADAPTIVE)
def test_adaptive_steps_do_not_depend_on_the_output_times(method):
    # 1e6 output times give, at any subset of them, bit for bit what the
    # subset alone gives (the same steps, the same dense polynomials), with
    # torque sample times as step boundaries
    t = np.linspace(0.0, 50.0, 1_000_001)
    torque = (np.array([3.3, 17.0, 31.7]), np.array([[0.01, 0, 0], [0, -0.02, 0.01], [0, 0, 0]]))
    s_all, s_sub = {}, {}
    q, w = propagate(Q0, W_AXI, t, I_AXI, torque=torque, method=method, rtol=1e-9, stats=s_all)
    sub = np.r_[0 : t.size : 7919, t.size - 1]
    qs, ws = propagate(Q0, W_AXI, t[sub], I_AXI, torque=torque, method=method, rtol=1e-9, stats=s_sub)
    assert s_all["steps"] == s_sub["steps"] and s_all["rejected"] == s_sub["rejected"]
    np.testing.assert_array_equal(q[sub], qs)
    np.testing.assert_array_equal(w[sub], ws)
    assert q.flags.c_contiguous and w.flags.c_contiguous


def test_one_adaptive_step_is_rigid_body_step():
    # the batch path and the float step share one implementation: a run of
    # one step (loose tolerance, step = span) is rigid_body_step's step
    J = [[1.2, 0.1, -0.05], [0.1, 2.0, 0.2], [-0.05, 0.2, 2.6]]
    Jr, Jir = scalar_inertia(J)
    tau = (0.01, -0.02, 0.005)
    for method in ADAPTIVE:
        stats = {}
        qb, wb = propagate(
            Q0, [0.3, -0.2, 1.0], [0.0, 0.05], J, torque=tau, method=method, rtol=1e-3, atol=1e-3, stats=stats
        )
        assert stats["steps"] == 1 and stats["rejected"] == 0
        q, w = rigid_body_step(Q0_FLOATS, (0.3, -0.2, 1.0), 0.05, tau, Jr, Jir, method)
        np.testing.assert_array_equal(qb[1], q)
        np.testing.assert_array_equal(wb[1], w)


def test_fixed_step_1e6_outputs_are_the_stepped_values():
    # 1e6 output times 1e-4 s apart (finer than the step): each output is
    # one rigid_body_step from the output before it, bit for bit (checked
    # from 2000 random outputs, and by stepping the first 1000 through)
    n = 1_000_000
    t = np.linspace(0.0, 100.0, n + 1)
    tau = (0.001, 0.0, -0.002)
    stats = {}
    q, w = propagate(Q0, [0.5, 0.0, 1.0], t, I_ASYM, torque=tau, method="rkmk4", stats=stats)
    assert stats["steps"] == n
    assert q.shape == (n + 1, 4) and q.flags.c_contiguous and w.flags.c_contiguous
    Jr, Jir = scalar_inertia(I_ASYM)
    tl = t.tolist()
    for k in np.random.default_rng(3).integers(0, n, 2000).tolist():
        qs, ws = rigid_body_step(
            tuple(q[k].tolist()), tuple(w[k].tolist()), tl[k + 1] - tl[k], tau, Jr, Jir, "rkmk4"
        )
        assert q[k + 1].tolist() == list(qs) and w[k + 1].tolist() == list(ws), k
    qs, ws = Q0_FLOATS, (0.5, 0.0, 1.0)
    for k in range(1000):
        qs, ws = rigid_body_step(qs, ws, tl[k + 1] - tl[k], tau, Jr, Jir, "rkmk4")
    assert q[1000].tolist() == list(qs) and w[1000].tolist() == list(ws)


# ---------------------------------------------------------------------------
# Torques that depend on the state
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "method, tol",
    [("rk4", 1e-9), ("rkmk4", 1e-9), ("dopri5", 1e-11), ("dop853", 1e-11), ("splitting", 1e-13)],
)
def test_inertially_fixed_torque_grows_momentum_linearly(method, tol):
    # tau_body = R(q)^T tau_ref  =>  H_ref(t) = H_ref(0) + tau_ref t, whatever the motion.
    # Tolerances relative to |H|, h = 0.01 s over 20 s: the 4th-order methods
    # are off by O(h^4) (2e-10 measured), dopri5 by its rtol 1e-11. The
    # splitting is exact to rounding: each half kick adds R(q) (h/2) R(q)^T
    # tau_ref = (h/2) tau_ref to H_ref, and the drift between them keeps H_ref.
    tau_ref = np.array([0.01, -0.02, 0.005])
    w0 = np.array([0.5, 0.0, 1.0])
    t = np.linspace(0.0, 20.0, 21)
    q, w = propagate(
        Q0,
        w0,
        t,
        I_ASYM,
        method=method,
        step=0.01,
        rtol=1e-11,
        torque=lambda tt, qq, ww: Q.rotate(Q.conjugate(qq), tau_ref),
    )
    H = angular_momentum(q, w, I_ASYM)
    H0 = angular_momentum(Q0, w0, I_ASYM)
    assert_allclose(H, H0 + np.outer(t, tau_ref), atol=tol * np.linalg.norm(H0), rtol=0)


@pytest.mark.parametrize("method, order", [("rk4", 4), ("rkmk4", 4), ("splitting", 2)])
def test_damping_torque_closed_form_and_order(method, order):
    # tau = -k w about principal axis 2 from w0: w = w0 exp(-k t / I),
    # theta = w0 I / k (1 - exp(-k t / I)). A torque that depends on w: the
    # splitting's Heun kicks keep it second order.
    k, I2, w0 = 0.3, I_ASYM[1], 0.8
    t = np.linspace(0.0, 10.0, 11)
    theta = w0 * I2 / k * (1.0 - np.exp(-k * t / I2))
    qt = Q.multiply(Q0, Q.from_axis_angle([0, 1.0, 0], theta))
    errs = []
    for h in (0.1, 0.05):
        q, w = propagate(Q0, [0, w0, 0], t, I_ASYM, torque=lambda tt, qq, ww: -k * ww, method=method, step=h)
        errs.append(np.max(angle(q, qt)))
        assert_allclose(w[:, 1], w0 * np.exp(-k * t / I2), atol=1e-5, rtol=0)
    assert errs[0] <= 1e-4  # rad, measured 2e-8 (rk4), 8e-10 (rkmk4), 2e-5 (splitting)
    assert abs(math.log2(errs[0] / errs[1]) - order) <= 0.2


@pytest.mark.parametrize("method", ["dopri5", "dop853"])
def test_damping_torque_adaptive(method):
    k, I2, w0 = 0.3, I_ASYM[1], 0.8
    t = np.linspace(0.0, 10.0, 11)
    q, w = propagate(
        Q0, [0, w0, 0], t, I_ASYM, torque=lambda tt, qq, ww: -k * ww, method=method, rtol=1e-11, atol=1e-14
    )
    theta = w0 * I2 / k * (1.0 - np.exp(-k * t / I2))
    assert np.max(angle(q, Q.multiply(Q0, Q.from_axis_angle([0, 1.0, 0], theta)))) <= 1e-10
    assert_allclose(w[:, 1], w0 * np.exp(-k * t / I2), atol=1e-10, rtol=0)


# ---------------------------------------------------------------------------
# Non-diagonal inertia: the same motion as the principal-axis twin
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("torque_p", [None, (0.01, -0.02, 0.015)])
def test_rotated_axes_match_principal_twin(method, torque_p):
    qP = Q.from_rotvec([0.4, -1.1, 0.7])  # R(qP) = P: principal -> body axes
    P = Q.as_matrix(qP)
    Jb = P @ np.diag(I_ASYM) @ P.T
    wp0 = np.array([0.5, 0.1, 1.0])
    qp0 = Q0
    # v_body = P v_p, so R(q_b) = R(q_p) P^T:  q_b = q_p (x) qP*
    qb0 = Q.multiply(qp0, Q.conjugate(qP))
    t = np.linspace(0.0, 20.0, 21)
    kw = dict(method=method, step=0.01)
    if method == "dopri5":
        # a loose tolerance with a largest step makes every step the largest
        # one in both frames, so the two runs take the same steps
        kw.update(rtol=1e-3, atol=1e-3)
    tb = None if torque_p is None else P @ np.asarray(torque_p)
    qp, wp = propagate(qp0, wp0, t, I_ASYM, torque=torque_p, **kw)
    qb, wb = propagate(qb0, P @ wp0, t, Jb, torque=tb, **kw)
    assert np.max(angle(qb, Q.multiply(qp, Q.conjugate(qP)))) <= TWIN
    assert_allclose(wb, wp @ P.T, atol=TWIN, rtol=0)


# ---------------------------------------------------------------------------
# Scalar fast path vs batch path
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("method", FIXED_STEP_METHODS)
def test_scalar_path_matches_batch(method):
    J = [[1.2, 0.1, -0.05], [0.1, 2.0, 0.2], [-0.05, 0.2, 2.6]]
    Jr, Jir = scalar_inertia(J)
    tau = (0.01, -0.02, 0.005)
    h, n = 0.01, 500
    t = np.linspace(0.0, n * h, n + 1)
    qb, wb = propagate(Q0, [0.3, -0.2, 1.0], t, J, torque=tau, method=method, step=h)
    q, w = Q0_FLOATS, (0.3, -0.2, 1.0)
    for k in range(n):  # the same steps: the differences of the output times
        q, w = rigid_body_step(q, w, float(t[k + 1] - t[k]), tau, Jr, Jir, method)
        assert type(q) is tuple and type(q[0]) is float and type(w[0]) is float
        assert_allclose(q, qb[k + 1], atol=SCALAR_VS_BATCH, rtol=0)
        assert_allclose(w, wb[k + 1], atol=SCALAR_VS_BATCH, rtol=0)


@pytest.mark.parametrize("method", FIXED_STEP_METHODS)
def test_scalar_path_with_callable_torque_matches_batch(method):
    Jr, Jir = scalar_inertia(I_ASYM)

    def tau_s(t, q, w):  # floats in, floats out: a damping controller
        return (-0.1 * w[0] + 0.01 * math.sin(t), -0.1 * w[1], -0.1 * w[2] + 0.01 * q[0])

    def tau_np(t, q, w):
        return np.array(tau_s(t, tuple(q), tuple(w)))

    h, n = 0.02, 200
    t = np.linspace(0.0, n * h, n + 1)
    qb, wb = propagate(Q0, [0.3, -0.2, 1.0], t, I_ASYM, torque=tau_np, method=method, step=h)
    q, w = Q0_FLOATS, (0.3, -0.2, 1.0)
    for k in range(n):
        q, w = rigid_body_step(q, w, float(t[k + 1] - t[k]), tau_s, Jr, Jir, method, t=float(t[k]))
    assert_allclose(q, qb[-1], atol=SCALAR_VS_BATCH, rtol=0)
    assert_allclose(w, wb[-1], atol=SCALAR_VS_BATCH, rtol=0)


@pytest.mark.parametrize("method", FIXED_STEP_METHODS + ("dopri5", "dop853"))
def test_scalar_path_uses_no_numpy(method, monkeypatch):
    import attitude_fmu.dynamics as D

    Jr, Jir = scalar_inertia([[1.2, 0.1, -0.05], [0.1, 2.0, 0.2], [-0.05, 0.2, 2.6]])
    rigid_body_step(Q0_FLOATS, (0.1, 0.2, 0.3), 0.001, (0.0, 0.0, 0.01), Jr, Jir, method)  # caches the axes
    monkeypatch.setattr(D, "np", None)  # any numpy use in the step would now raise
    q, w = rigid_body_step(Q0_FLOATS, (0.1, 0.2, 0.3), 0.001, (0.0, 0.0, 0.01), Jr, Jir, method)
    assert all(type(x) is float for x in q + w)
    q, w = rigid_body_step(q, w, 0.001, lambda t, q, w: (0.0, -0.1 * w[1], 0.0), Jr, Jir, method)
    assert all(type(x) is float for x in q + w)


def test_splitting_is_time_symmetric_and_steps_run_backward():
    # the splitting composes exact flows symmetrically: a step of -h undoes a
    # step of h up to rounding; rk4/rkmk4 accept negative steps too and come
    # back within their O(h^5) local errors (1.2e-8 rad measured for rkmk4)
    Jr, Jir = scalar_inertia([[1.2, 0.1, -0.05], [0.1, 2.0, 0.2], [-0.05, 0.2, 2.6]])
    tau = (0.01, -0.02, 0.005)
    for method, tol in (("splitting", 1e-15), ("rkmk4", 1e-7), ("rk4", 1e-7)):
        q, w = Q0_FLOATS, (0.3, -0.2, 1.0)
        for _ in range(10):
            q, w = rigid_body_step(q, w, 0.1, tau, Jr, Jir, method)
        for _ in range(10):
            q, w = rigid_body_step(q, w, -0.1, tau, Jr, Jir, method)
        assert angle(np.array(q), Q0) <= 2 * tol, method
        assert_allclose(w, (0.3, -0.2, 1.0), atol=4 * tol, rtol=0)


def test_default_step_and_output_grid():
    # outputs off the default grid: steps are shortened to land on each output
    t = np.array([0.0, 0.013, 0.5, 0.5001, 2.0])
    stats = {}
    q, w = propagate(Q0, W_AXI, t, I_AXI, stats=stats)
    n = sum(math.ceil(round(d / DEFAULT_STEP, 9)) for d in np.diff(t))
    assert stats["steps"] == n
    qt, wt = axisymmetric_truth(Q0, W_AXI, t)
    assert np.max(angle(q, qt)) <= 1e-9
    # a single time returns the initial state (normalized)
    q1, w1 = propagate(Q0 * (1.0 + 1e-4), W_AXI, [3.0], I_AXI)
    assert q1.shape == (1, 4) and w1.shape == (1, 3)
    assert_allclose(q1[0], Q0, atol=1e-16)


# ---------------------------------------------------------------------------
# Invariant helpers
# ---------------------------------------------------------------------------


def test_invariant_helpers():
    J = np.array([[2.0, 0.1, 0.0], [0.1, 3.0, 0.0], [0.0, 0.0, 4.0]])
    w = np.array([[0.1, 0.2, 0.3], [1.0, 0.0, 0.0]])
    q = np.stack([Q.identity(), Q.from_axis_angle([0, 0, 1.0], np.pi / 2)])
    H = angular_momentum(q, w, J)
    assert_allclose(H[0], J @ w[0], atol=1e-16)
    assert_allclose(H[1], [-0.1, 2.0, 0.0], atol=1e-15)  # body x -> reference y
    assert_allclose(rotational_energy(w, J), 0.5 * np.einsum("ni,ij,nj->n", w, J, w), rtol=1e-15)
    assert_allclose(rotational_energy([1.0, 0, 0], [2.0, 3, 4]), 1.0)
    assert_allclose(norm_error([[0, 0, 0, 2.0], [0.6, 0, 0.8, 0]]), [1.0, 0.0], atol=1e-16)


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------

GOOD = dict(q0=Q0, w0=[0.1, 0.2, 0.3], t=[0.0, 1.0], inertia=I_ASYM)


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(inertia=[[1, 0.5, 0], [0, 2, 0], [0, 0, 3]]), "symmetric"),
        (dict(inertia=[1.0, -2.0, 3.0]), "positive definite"),
        (dict(inertia=[1.0, 1.0, 3.0]), "triangle"),
        (dict(inertia=np.eye(2)), "inertia"),
        (dict(inertia=[1.0, np.nan, 3.0]), "inertia"),
        (dict(q0=[0, 0, np.nan, 1.0]), "q0"),
        (dict(q0=[0, 0, 0, 0.0]), "q0"),
        (dict(q0=[0, 0, 1.0]), "q0"),
        (dict(q0=[[0, 0, 0, 1.0]]), "q0"),
        (dict(w0=[0.0, np.inf, 0.0]), "w0"),
        (dict(w0=[0.0, 0.0]), "w0"),
        (dict(t=[0.0, 1.0, 1.0]), "t"),
        (dict(t=[0.0, 2.0, 1.0]), "t"),
        (dict(t=[0.0, np.nan]), "t"),
        (dict(t=[]), "t"),
        (dict(method="euler"), "method"),
        (dict(step=0.0), "step"),
        (dict(step=-1.0), "step"),
        (dict(step=np.nan), "step"),
        (dict(rtol=0.0, method="dopri5"), "rtol"),
        (dict(atol=-1.0, method="dopri5"), "atol"),
        (dict(torque=[1.0, 2.0, 3.0, 4.0]), "torque"),
        (dict(torque=[np.nan, 0, 0]), "torque"),
        (dict(torque=lambda t, q, w: [1.0, 2.0]), "torque"),
        (dict(torque=lambda t, q, w: np.zeros((3, 1))), "torque"),
        (dict(torque=lambda t, q, w: [0.0, np.nan, 0.0]), "torque"),
        (dict(torque=lambda t, q, w: "abc"), "torque"),
        (dict(torque=([0.0, 1.0], [[0, 0, 0]])), "torque"),
        (dict(torque=([1.0, 0.0], [[0, 0, 0], [0, 0, 0]])), "torque"),
        (dict(torque=([0.0, 1.0], [[0, 0, 0], [0, np.inf, 0]])), "torque"),
        (dict(torque_hold="cubic"), "torque_hold"),
    ],
)
def test_bad_input_raises_naming_the_argument(change, match):
    kw = {**GOOD, **change}
    with pytest.raises(ValueError, match=match):
        propagate(kw.pop("q0"), kw.pop("w0"), kw.pop("t"), **kw)


def test_bad_input_to_the_scalar_path():
    with pytest.raises(ValueError, match="method"):
        rigid_body_step(tuple(Q0), (0, 0, 0), 0.1, (0, 0, 0), *scalar_inertia(I_ASYM), "euler")
    with pytest.raises(ValueError, match="triangle"):
        scalar_inertia([1.0, 1.0, 2.5])
    Jr, Jir = scalar_inertia(np.diag(I_ASYM))
    assert Jr == ((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 3.0))
    assert_allclose(np.array(Jir) @ np.array(Jr), np.eye(3), atol=1e-16)


# ---------------------------------------------------------------------------
# The interpolation method "propagate" (attitude_fmu.interpolation) built on this module
# ---------------------------------------------------------------------------


def test_interpolation_propagate_reproduces_constant_torque_slew():
    from attitude_fmu import interpolate

    e, tau = np.array([0.0, 1.0, 0.0]), 0.05
    ts = np.linspace(0.0, 20.0, 11)
    qs, ws = principal_slew(Q0, e, 0.3, tau, I_ASYM[1], ts)
    tq = np.linspace(0.0, 20.0, 401)  # between and on the samples
    qt, wt = principal_slew(Q0, e, 0.3, tau, I_ASYM[1], tq)
    q, w = interpolate(ts, qs, tq, w=ws, method="propagate", inertia=I_ASYM, torque=tau * e)
    assert np.max(angle(q, qt)) <= EXACT_ANGLE
    assert_allclose(w, wt, atol=EXACT_RATE, rtol=0)


def test_interpolation_propagate_torque_free_between_and_past_samples():
    from attitude_fmu import interpolate

    ts = np.linspace(0.0, 100.0, 51)  # a sample every 2 s
    qs, ws = axisymmetric_truth(Q0, W_AXI, ts)
    tq = np.linspace(0.0, 105.0, 1051)
    qt, wt = axisymmetric_truth(Q0, W_AXI, tq)
    q, w = interpolate(ts, qs, tq, w=ws, method="propagate", inertia=I_AXI, extrapolate=True)
    # rkmk4 at the default 10 ms step over at most 2 s (5 s past the end):
    # 2e-11 rad and 5e-11 rad measured
    assert np.max(angle(q, qt)) <= 1e-9
    assert_allclose(w, wt, atol=1e-9, rtol=0)
