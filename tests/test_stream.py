"""SampleStream: the FMU's sample buffer and output-at-time logic, without the FMU.

Truths: the analytic spin-plus-coning motion (exact rate), constant-rate
coasting in closed form, and theta = tau t^2 / (2 I) for a constant torque
about a principal axis from rest.
"""

from __future__ import annotations

import math
import pickle
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from attitude_fmu import _scalar as S
from attitude_fmu.stream import METHODS, SampleStream, window_size
from attitude_fmu.tables import AttitudeTable
from attitude_fmu.testing import angle_error as att_angle
from attitude_fmu.testing import spin_coning

PERIOD = 0.1  # s
ULP_JITTER = 4.4e-16  # s, what fmpy's input interpolation does to a held 2.3
EXACT = 4e-16  # dimensionless / rad/s, a few ulps
HERMITE_ACCURACY = 3e-7  # rad, cubic Hermite at 10 Hz on this motion (see test_fmu.py)
HERMITE_RATE_ACCURACY = 5e-6  # rad/s, its derivative (one order lower; measured 2.3e-6)
INTERP = [m for m in METHODS if m != "propagate"]


def coning(n):
    t = PERIOD * np.arange(n)
    q, w = spin_coning(t)
    return t, q, w


def stream_lookahead(method, t, q, w, step=0.01, **kw):
    """Feed samples one ahead of the output time, as a look-ahead producer does."""
    s = SampleStream(method, **kw)
    out = []
    s.add(t[0], q[0], w[0], now=t[0])
    k = 1
    times = np.arange(0.0, t[-2] + 1e-9, step)
    for tt in times:
        while k < len(t) and t[k - 1] <= tt + 1e-12:
            s.add(t[k], q[k], w[k], now=tt)
            k += 1
        out.append(s.output(tt) + (s.samples,))
    return times, out


# ---------------------------------------------------------------- sample intake
def test_ulp_jitter_of_a_held_time_tag_is_the_same_sample():
    s = SampleStream("hermite")
    assert s.add(2.3, (0, 0, 0, 1), (0, 0, 0.1))[0] == "new"
    for jitter in (ULP_JITTER, -ULP_JITTER, 2 * ULP_JITTER):
        assert s.add(2.3 + jitter, (0, 0, 0, 1), (0, 0, 0.1)) == ("same", None)
    assert s.samples == 1
    assert s.add(2.3 + 1e-6, (0, 0, 0, 1), (0, 0, 0.1))[0] == "new"
    assert s.samples == 2


def test_time_going_backwards_is_rejected_with_a_message_and_changes_nothing():
    s = SampleStream("slerp")
    s.add(1.0, (0, 0, 0, 1))
    s.add(1.1, (0, 0, math.sin(0.05), math.cos(0.05)))
    before = s.get_state()
    status, msg = s.add(0.5, (0, 0, 0, 1))
    assert status == "old"
    assert "`t` = 0.5" in msg and "1.1" in msg
    assert (msg.argument, msg.index) == ("t", None)
    assert s.get_state() == before


@pytest.mark.parametrize(
    "q, w, t, name, where",
    [
        ((0, float("nan"), 0, 1), (0, 0, 0), 1.0, "`q[1]` = nan is not finite", ("q", 1)),
        ((0, 0, 0, 1), (0, 0, float("inf")), 1.0, "`w[2]` = inf is not finite", ("w", 2)),
        ((0, 0, 0, 1), (0, 0, 0), float("nan"), "`t` = nan is not finite", ("t", None)),
        ((0, 0, 0, 0), (0, 0, 0), 1.0, "`q` = [0.0, 0.0, 0.0, 0.0] is a zero quaternion", ("q", None)),
        ((0, 0, 0, 1), (0, 2e6, 0), 1.0, "`w` = [0.0, 2000000.0, 0.0] rad/s is faster", ("w", None)),
        ((0, 0, 1), (0, 0, 0), 1.0, "`q` = (0, 0, 1) is not 4 numbers", ("q", None)),
        ((0, 0, 0, 1), (0, "a", 0), 1.0, "`w` = (0, 'a', 0) is not 3 numbers", ("w", None)),
    ],
)
def test_bad_samples_raise_naming_the_argument_and_keep_what_is_held(q, w, t, name, where):
    from attitude_fmu.stream import SampleError

    s = SampleStream("hermite")
    s.add(0.5, (0, 0, 0, 1))
    before = s.get_state()
    with pytest.raises(SampleError, match=re.escape(name)) as info:
        s.add(t, q, w)
    assert isinstance(info.value, ValueError)
    assert (info.value.argument, info.value.index) == where
    assert s.get_state() == before
    # an adapter renders the same message with its own names (the FMU: sample.q[2])
    arg, i = where
    lib = f"`{arg}`" if i is None else f"`{arg}[{i}]`"
    assert str(info.value).count(lib) == 1

    def adapter(a, k=None):
        return f"in.{a}" + ("" if k is None else f"<{k + 1}>")

    assert info.value.message(adapter) == str(info.value).replace(lib, adapter(arg, i))


def test_non_unit_quaternion_is_normalized_with_a_warning():
    s = SampleStream("linear")
    status, msg = s.add(0.0, (0.0, 0.0, 0.0, 2.0))
    assert status == "new" and "normalized" in msg and "norm 2.0" in msg
    q, _, _, _ = s.output(0.0)
    assert q == (0.0, 0.0, 0.0, 1.0)
    assert s.add(0.1, (0.0, 0.0, 1e-12, 1.0))[1] is None  # within the unit tolerance: silent


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            {"method": "cubic"},
            "Unknown `method` 'cubic'; valid names: linear, slerp, hermite, polynomial, squad, propagate",
        ),
        (
            {"method": "slerp", "timing": "fast"},
            "Unknown `timing` 'fast'; valid names: linear, smoothstep, smootherstep, rates",
        ),
        ({"method": "polynomial", "degree": 4}, "`degree` must be an odd integer"),
        ({"delay": -1.0}, "`delay` must be finite and >= 0"),
        ({"inertia": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}, "inertia"),
        ({"q0": (0, 0, 0, 0)}, "`q0`"),
        ({"w0": (0, float("nan"), 0)}, "`w0`"),
    ],
)
def test_bad_parameters_raise_with_the_name(kwargs, match):
    method = kwargs.pop("method", "hermite")
    with pytest.raises(ValueError, match=match.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        SampleStream(method, **kwargs)


def test_window_sizes():
    assert [window_size(m) for m in ("linear", "slerp", "hermite", "squad", "propagate")] == [2, 2, 2, 4, 1]
    assert window_size("polynomial", 7) == 4


# ---------------------------------------------------------------- outputs
def test_lookahead_hermite_matches_truth_and_memory_stays_flat():
    t, q, w = coning(60)
    times, out = stream_lookahead("hermite", t, q, w)
    qo = np.array([o[0] for o in out])
    wo = np.array([o[1] for o in out])
    qt, wt = spin_coning(times)
    assert att_angle(qo, qt).max() < HERMITE_ACCURACY
    assert np.abs(wo - wt).max() < HERMITE_RATE_ACCURACY
    assert not any(o[2] for o in out[1:])
    assert max(o[4] for o in out) <= window_size("hermite") + 1


@pytest.mark.parametrize("method", METHODS)
def test_memory_is_flat_over_a_long_stream(method):
    n = 400
    t = 0.01 * np.arange(n)
    q = np.zeros((n, 4))
    q[:, 2] = np.sin(0.5 * 0.3 * t)  # 0.3 rad/s about z
    q[:, 3] = np.cos(0.5 * 0.3 * t)
    w = np.tile([0.0, 0.0, 0.3], (n, 1))
    s = SampleStream(method, inertia=None)
    held = []
    for k in range(n):
        s.add(t[k], q[k], w[k], now=t[k - 1] if k else 0.0)
        s.output(t[k - 1] + 0.005 if k else 0.0)
        held.append(s.samples)
    assert max(held) <= window_size(method) + 1


def test_past_the_newest_sample_the_output_coasts_and_says_so():
    s = SampleStream("hermite")
    w = (0.1, -0.2, 0.3)
    s.add(0.0, (0, 0, 0, 1), w)
    s.add(0.1, S.coast((0, 0, 0, 1), w, 0.1), w)
    q, wo, extrap, amb = s.output(0.25)
    assert extrap and not amb
    assert att_angle(np.array(q), np.array(S.coast((0, 0, 0, 1), w, 0.25))) < 1e-15
    assert_allclose(wo, w, atol=1e-15)


def test_delay_gives_the_output_of_the_earlier_time():
    t, q, w = coning(30)
    now = SampleStream("hermite")
    late = SampleStream("hermite", delay=0.25)
    for k in range(len(t)):
        now.add(t[k], q[k], w[k])
        late.add(t[k], q[k], w[k])
    for tt in np.arange(0.3, 2.5, 0.037):
        a = now.output(tt - 0.25)
        b = late.output(tt)
        assert_allclose(b[0], a[0], atol=EXACT)
        assert_allclose(b[1], a[1], atol=EXACT)
        assert b[2] == a[2]


def test_before_any_sample_the_plant_runs_from_q0_w0():
    w0 = (0.0, 0.0, 0.5)
    s = SampleStream("hermite", q0=(0, 0, 0, 2.0), w0=w0, start_time=1.0)
    q, w, extrap, _ = s.output(3.0)
    assert extrap
    assert_allclose(q, S.coast((0, 0, 0, 1), w0, 2.0), atol=EXACT)


def test_propagate_with_constant_torque_matches_closed_form():
    tau, I = 0.3, 2.0
    s = SampleStream("propagate", inertia=[3.0, I, 1.5])
    for tt in np.arange(0.01, 1.0 + 1e-9, 0.01):
        q, w, extrap, _ = s.output(tt, (0.0, tau, 0.0))
    theta = tau * tt**2 / (2 * I)
    assert extrap
    assert att_angle(np.array(q), np.array([0, math.sin(theta / 2), 0, math.cos(theta / 2)])) < 1e-12
    assert_allclose(w, (0.0, tau * tt / I, 0.0), atol=1e-12)


def test_a_table_precedes_the_stream_and_older_samples_are_rejected():
    t, q, w = coning(12)

    class Table:
        pass

    tab = Table()
    tab.t, tab.q, tab.w = t[:8], q[:8], w[:8]
    s = SampleStream("hermite", table=tab)
    assert s.samples == 8
    assert s.add(t[5], q[5], w[5])[0] == "old"
    for k in range(8, 12):  # output still at the table's end: its last interval is kept
        assert s.add(t[k], q[k], w[k], now=t[7])[0] == "new"
    for tt in (0.05, 0.73, 0.95, 1.05):
        qo, _, extrap, _ = s.output(tt)
        assert not extrap
        assert att_angle(np.array(qo), spin_coning([tt])[0][0]) < HERMITE_ACCURACY


def test_state_round_trip_continues_bit_identically():
    t, q, w = coning(20)
    s = SampleStream("slerp", delay=0.05)
    for k in range(8):
        s.add(t[k], q[k], w[k])
        s.output(t[k] + 0.03, (0.0, 0.0, 0.0))
    blob = pickle.dumps(s.get_state())

    def continue_(stream):
        out = []
        for k in range(8, 20):
            stream.add(t[k], q[k], w[k], now=t[k] - 0.05)
            out.append(stream.output(t[k] + 0.01, (0.0, 0.0, 0.0)))
        return out

    first = continue_(s)
    fresh = SampleStream("slerp", delay=0.05)
    fresh.set_state(pickle.loads(blob))
    assert continue_(fresh) == first


def test_segments_of_a_table_never_mix_and_a_gap_is_propagated():
    from attitude_fmu.tables import AttitudeTable

    t, q, w = coning(20)
    a = AttitudeTable(t[:8], q[:8], w[:8])
    b = AttitudeTable(t[10:], q[10:], w[10:])
    # two segments with a gap between 0.7 s and 1.0 s
    table = AttitudeTable(np.r_[t[:8], t[10:]], np.r_[q[:8], q[10:]], np.r_[w[:8], w[10:]], segments=[a, b])
    s = SampleStream("hermite", table=table)
    for tt in (0.31, 1.37, 1.85):
        qo, _, extrap, _ = s.output(tt)
        assert not extrap
        assert att_angle(np.array(qo), spin_coning([tt])[0][0]) < HERMITE_ACCURACY
    # in the gap between 0.7 and 1.0 the output coasts from the last sample before it
    qo, wo, extrap, _ = s.output(0.85)
    assert extrap
    assert att_angle(np.array(qo), np.array(S.coast(tuple(q[7]), tuple(w[7]), 0.15))) < 1e-12
    assert_allclose(wo, w[7], atol=EXACT)


@settings(max_examples=30, deadline=None)
@given(
    gaps=st.lists(st.floats(0.01, 0.5), min_size=2, max_size=12),
    repeats=st.lists(st.integers(1, 4), min_size=12, max_size=12),
    method=st.sampled_from(["linear", "slerp", "hermite"]),
)
def test_jittered_repeats_never_make_new_intervals(gaps, repeats, method):
    # every sample is re-presented a few times with ulp jitter, as fmpy does
    t = np.concatenate([[0.0], np.cumsum(gaps)])
    q, w = spin_coning(t)
    s = SampleStream(method)
    taken = 0
    for k in range(len(t)):
        for r in range(repeats[k % len(repeats)]):
            tk = t[k] + r * np.spacing(max(t[k], 1.0)) * (-1) ** r
            status, _ = s.add(tk, q[k], w[k], now=t[max(k - 1, 0)])
            taken += status == "new"
        tau = 0.5 * (t[k - 1] + t[k]) if k else 0.0  # mid-interval of the newest pair
        qo, wo, extrap, _ = s.output(tau)
        assert extrap == (k == 0)
        assert abs(math.sqrt(sum(x * x for x in qo)) - 1.0) < EXACT
        assert all(math.isfinite(x) for x in wo)
    assert taken == len(t)


def test_a_position_only_table_takes_lagrange_polynomials_and_refuses_hermite():
    from attitude_fmu.tables import AttitudeTable

    t, q, w = coning(16)
    table = AttitudeTable(t, q)  # no rates
    with pytest.raises(ValueError, match="has no rates, and method 'hermite' needs them"):
        SampleStream("hermite", table=table)
    s = SampleStream("polynomial", degree=3, table=table)
    # cubic Lagrange over 4 samples at 10 Hz: 6.9e-7 rad measured on the inner
    # intervals (centred windows); the first and last intervals sit at the edge
    # of their window, where the cubic's error is ~20x larger (1.3e-4 measured)
    for tt in np.arange(0.0, 1.5, 0.013):
        qo, _, extrap, _ = s.output(tt)
        assert not extrap
        edge = tt < t[1] or tt > t[-2]
        assert att_angle(np.array(qo), spin_coning([tt])[0][0]) < (3e-4 if edge else 1e-6)
    # past the end: coasts at the rate of the last interval's end
    end_q, end_w, _, _ = s.output(t[-1])
    qo, wo, extrap, _ = s.output(t[-1] + 0.05)
    assert extrap
    assert_allclose(wo, end_w, atol=EXACT)
    assert att_angle(np.array(qo), np.array(S.coast(end_q, end_w, 0.05))) < 1e-12
    state = pickle.loads(pickle.dumps(s.get_state()))
    s.set_state(state)
    assert s.output(t[-1] + 0.06)[0] == s.output(t[-1] + 0.06)[0]


# ---------------------------------------------------------------- one propagation
ONE_POLICY = 1e-14  # rad, rad/s: the same steps on the same grid, to rounding


@pytest.mark.parametrize("torque", [(0.0, 0.0, 0.0), (0.02, -0.01, 0.005)])
def test_past_the_newest_sample_the_stream_is_the_library_propagation(torque):
    # one policy: the FMU's plant and Interpolator(method="propagate") integrate the
    # same rkmk4 steps on the grid from the sample (before, 0.01 s vs 1e-3 s substeps
    # differed by 3.6e-9 rad after 0.5 s)
    from attitude_fmu.interpolation import Interpolator

    J = np.diag([1.0, 2.0, 3.0])
    t = np.array([0.0, 0.1])
    q, w = spin_coning(t, spin=5.3)
    s = SampleStream("propagate", inertia=J)
    s.add(t[0], q[0], w[0])
    s.add(t[1], q[1], w[1])
    tq = t[1] + np.arange(1, 51) * 0.0107  # FMU steps off the 1e-3 s grid
    itp = Interpolator(t, q, w, "propagate", inertia=J, torque=torque, extrapolate=True)
    qi, wi = itp(tq)
    for k, x in enumerate(tq):
        qs, ws, extrap, _ = s.output(float(x), torque)
        assert extrap
        assert att_angle(np.array(qs), qi[k]) < ONE_POLICY
        assert_allclose(ws, wi[k], rtol=0, atol=ONE_POLICY)
    # and both are the dynamics' own propagate to its accuracy
    from attitude_fmu.dynamics import propagate

    qp, _ = propagate(q[1], w[1], np.concatenate([[t[1]], tq]), J, torque=np.array(torque), step=1e-4)
    assert np.max(att_angle(qi, qp[1:])) < 1e-11


def test_a_torque_change_restarts_the_propagation_where_it_acted():
    # the torque given with a call acts since the previous call: a change restarts the
    # grid there, so a held torque after a change is one propagation from that time
    from attitude_fmu.dynamics import propagate

    J = np.diag([1.0, 2.0, 3.0])
    s = SampleStream("propagate", inertia=J)
    q0, w0 = (0.0, 0.0, 0.0, 1.0), (0.3, -0.2, 0.5)
    s.add(0.0, q0, w0)
    s.output(0.25, (0.0, 0.0, 0.0))
    q1, w1, _, _ = s.output(0.5, (0.0, 0.0, 0.0))
    tau = np.array([0.05, 0.0, -0.02])
    out = [s.output(x, tuple(tau)) for x in (0.6, 0.83, 1.2)]
    qp, wp = propagate(np.array(q1), np.array(w1), np.array([0.5, 0.6, 0.83, 1.2]), J, torque=tau, step=1e-5)
    for (qs, ws, _, _), qr, wr in zip(out, qp[1:], wp[1:]):
        assert att_angle(np.array(qs), qr) < 1e-12
        assert_allclose(ws, wr, rtol=0, atol=1e-12)


def test_a_refused_sample_leaves_no_segment_behind():
    # segments are cached under the samples they depend on: after a refused sample
    # (rate above MAX_RATE), a sample with the same time tag must give its own interval
    s = SampleStream("hermite")
    s.add(0.0, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    s.add(0.1, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="faster than"):
        s.add(0.2, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 2e6))
    half = 0.5 * 0.1 * 1.0  # rad: 1 rad/s about z over 0.1 s, half angle
    s.add(0.2, (0.0, 0.0, math.sin(half), math.cos(half)), (0.0, 0.0, 1.0))
    q, w, extrap, _ = s.output(0.2)
    assert not extrap
    assert_allclose(q, (0.0, 0.0, math.sin(half), math.cos(half)), atol=EXACT)
    assert_allclose(w, (0.0, 0.0, 1.0), atol=EXACT)


@pytest.mark.parametrize(
    "kw",
    [
        {"q0": None},
        {"q0": ["a"] * 4},
        {"w0": {}},
        {"delay": "x"},
        {"delay": [1.0, 2.0]},
        {"start_time": [None]},
        {"degree": "3", "method": "polynomial"},
        {"method": None},
        {"timing": 3},
    ],
)
def test_odd_parameter_types_name_the_parameter(kw):
    name = [k for k in kw if k != "method" or len(kw) == 1][0]
    with pytest.raises((TypeError, ValueError), match=f"`{name}`"):
        SampleStream(**kw)


# ---------------------------------------------------------------- base
@pytest.mark.parametrize("method", ["hermite", "polynomial"])
def test_base_is_the_librarys_on_streamed_and_table_intervals(method):
    # spin_coning is torque-free axisymmetric coning: the two-sided base (the
    # default) is exact on it, the verbatim one (SPICE's) errs by the cubic's
    # 1e-7; each base gives the Interpolator's values, streamed and from a table
    from attitude_fmu.interpolation import BASE, BASES, Interpolator

    t, q, w = coning(12)
    tq = np.arange(0.0, t[-2] + 1e-9, 0.01)
    qt, wt = spin_coning(tq)
    table = AttitudeTable(t, q, w)
    err = {}
    for base in BASES:
        opts = {"degree": 3} if method == "polynomial" else {}
        qi, wi = Interpolator(t, q, w, method, base=base, **opts)(tq)
        times, out = stream_lookahead(method, t, q, w, base=base)
        assert_allclose(times, tq, rtol=0, atol=0)
        qs, ws = np.array([o[0] for o in out]), np.array([o[1] for o in out])
        s = SampleStream(method, base=base, table=table)
        tab = [s.output(float(x)) for x in tq]
        assert not any(o[2] for o in tab)
        for qo, wo in ((qs, ws), (np.array([o[0] for o in tab]), np.array([o[1] for o in tab]))):
            assert att_angle(qo, qi).max() < 1e-14
            assert np.abs(wo - wi).max() < 1e-12
        err[base] = att_angle(qs, qt).max()
    assert SampleStream(method).base == BASE == "two_sided"
    assert err["two_sided"] < 1e-12
    assert err["verbatim"] > 1e-9  # the option reaches the intervals


def test_an_unknown_base_is_refused_naming_it():
    with pytest.raises(ValueError, match=r"Unknown `base` 'spice'; valid bases are: verbatim, mean_rate"):
        SampleStream("hermite", base="spice")


# ---------------------------------------------------------------- tables as arrays
def test_a_table_is_held_as_its_arrays_memory_per_row_is_flat():
    # the stream keeps the table's own arrays (nothing per row) and builds the
    # intervals it outputs from the rows of their windows
    import tracemalloc

    n = 200_000
    t, q, w = coning(n)
    table = AttitudeTable(t, q, w)
    tracemalloc.start()
    try:
        s = SampleStream("hermite", table=table)
        held = tracemalloc.get_traced_memory()[0]
        tq = np.array([0.05, 1234.56, t[-1] - 0.03])
        out = [s.output(float(x)) for x in tq]
        current, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert s.samples == n
    assert held < 2 * n and current < 2 * n  # < 2 B/row held (the arrays were 64 B/row)
    assert peak < 100 * n  # the load's checks (the rows as tuples took ~400 B/row)
    qt, _ = spin_coning(tq)
    assert att_angle(np.array([o[0] for o in out]), qt).max() < 1e-12  # two-sided: exact
    assert not any(o[2] for o in out)


def test_table_rows_are_made_sign_continuous():
    # rows of either sign: the rows held (the buffer seed, propagation anchors)
    # are the table's up to sign, each with a positive dot with the one before
    rng = np.random.default_rng(5)
    t, q, w = coning(40)
    signs = rng.choice([-1.0, 1.0], size=40)
    table = AttitudeTable(t, q * signs[:, None], w)
    for method in ("hermite", "squad", "propagate", "polynomial"):
        s = SampleStream(method, table=table, degree=7)
        plain = SampleStream(method, table=AttitudeTable(t, q, w), degree=7)
        buf = np.array([r[1] for r in s.get_state()["buf"]])
        assert len(buf) == window_size(method, 7)
        k = len(buf)
        assert_allclose(np.abs(buf), np.abs(q[-k:]), rtol=0, atol=EXACT)
        assert np.all(np.einsum("ij,ij->i", buf[1:], buf[:-1]) > 0.0)
        for x in (0.05, 1.25, 3.85, 4.2):  # (4.2: past the table, propagated)
            qo, qp = s.output(x)[0], plain.output(x)[0]
            assert att_angle(np.array(qo), np.array(qp)) < 1e-12  # the signs change nothing
            if method == "hermite" and x < t[-1]:
                assert att_angle(np.array(qo), spin_coning([x])[0][0]) < 1e-12  # two-sided: exact


@pytest.mark.parametrize("method", INTERP)
def test_table_intervals_are_the_whole_table_interpolators(method):
    # each interval is built from its window's rows (polynomial of degree 7: an
    # Interpolator per block of 64 intervals): the values of the Interpolator on
    # the whole table, across the blocks' boundaries and at the ends
    from attitude_fmu.interpolation import Interpolator

    t, q, w = coning(150)
    opts = {"degree": 7} if method == "polynomial" else {}
    itp = Interpolator(t, q, w if method != "slerp" and method != "linear" else None, method, **opts)
    s = SampleStream(method, table=AttitudeTable(t, q, w), **opts)
    tq = np.sort(np.concatenate([np.linspace(0.0, t[-1], 997), t[60:70] + 1e-3, [t[-1]]]))
    qi, wi = itp(tq)
    out = [s.output(float(x)) for x in tq]
    assert not any(o[2] for o in out)
    assert att_angle(np.array([o[0] for o in out]), qi).max() < 1e-14
    assert np.abs(np.array([o[1] for o in out]) - wi).max() < 1e-11
