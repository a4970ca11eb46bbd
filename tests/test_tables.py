"""CSV and CCSDS AEM tables: conventions, round trips, segments, malformed files.

Truth: an analytic two-axis motion ``q(t) = exp(a t e1 / 2) (x) exp(b t e2 / 2)``
built with scipy (independent of our algebra), whose body rate is
``w = R(q2)^T a e1 + b e2``. The AEM files are written by these tests in the
layouts of the examples of CCSDS 504.0-B-1 / 504.0-B-2 (header, COMMENT
lines, META/DATA blocks), with the file's numbers derived from the truth by
the standard's own definitions: the A-to-B quaternion's direction cosine
matrix maps vectors in A to vectors in B (checked below against the
standard's formula), rates are in deg/s.
"""

import datetime as dt

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.spatial.transform import Rotation

from attitude_fmu.tables import AttitudeTable, read_table, write_table
from attitude_fmu.testing import angle_error

#: Quaternions read back from 17-digit text: normalization costs an ulp or two.
Q_TOL = 1e-15
#: Rates read back from deg/s: two roundings of the degree conversion (rad/s).
W_TOL = 1e-15
#: Rates derived from central differences of the analytic quaternion (h = 1e-5 s):
#: truncation ~h^2 |q'''| and rounding ~eps/h, both below 1e-9 rad/s.
W_FD_TOL = 1e-8
#: Cubic Hermite over 0.5 s steps of a ~1.4 rad/s motion: error ~T^4 |q''''|/384,
#: ~4e-5 rad; a blend with the other segment would be off by ~1.5 rad.
HERMITE_TOL = 1e-3

A_RATE, B_RATE = 0.3, 1.1  # rad/s
E1 = np.array([1.0, 2.0, 2.0]) / 3.0
E2 = np.array([0.0, 1.0, -1.0]) / np.sqrt(2.0)
EPOCH = dt.datetime(2026, 12, 12, 5, 0, 0)
EPOCH_TEXT = "2026-12-12T05:00:00.000000"
OFFSET_90 = Rotation.from_rotvec([np.pi / 2, 0.0, 0.0])  # the attitude jump of segment 2


def truth(t, offset=None):
    """Attitude (N, 4) scalar last, reference to body, and body rate (N, 3) rad/s."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    r2 = Rotation.from_rotvec(np.outer(t, B_RATE * E2))
    r = Rotation.from_rotvec(np.outer(t, A_RATE * E1)) * r2
    if offset is not None:
        r = offset * r  # a constant rotation on the reference side: same body rate
    w = r2.inv().apply(A_RATE * E1) + B_RATE * E2
    return r.as_quat(), w


def truth_derivative(t, offset=None):
    """q'(t) by central differences of the analytic attitude (signs aligned)."""
    h = 1e-5
    q0, _ = truth(t, offset)
    qp, _ = truth(np.asarray(t) + h, offset)
    qm, _ = truth(np.asarray(t) - h, offset)
    qp *= np.sign(np.sum(qp * q0, axis=1))[:, None]
    qm *= np.sign(np.sum(qm * q0, axis=1))[:, None]
    return (qp - qm) / (2.0 * h)


def ccsds_dcm(q1, q2, q3, qc):
    """CCSDS ADM direction cosine matrix of Q_A2B (scalar QC last): v_B = M v_A."""
    return np.array(
        [
            [q1 * q1 - q2 * q2 - q3 * q3 + qc * qc, 2 * (q1 * q2 + q3 * qc), 2 * (q1 * q3 - q2 * qc)],
            [2 * (q1 * q2 - q3 * qc), -q1 * q1 + q2 * q2 - q3 * q3 + qc * qc, 2 * (q2 * q3 + q1 * qc)],
            [2 * (q1 * q3 + q2 * qc), 2 * (q2 * q3 - q1 * qc), -q1 * q1 - q2 * q2 + q3 * q3 + qc * qc],
        ]
    )


def conj(q):
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def epoch_text(t, doy=False):
    e = EPOCH + dt.timedelta(seconds=float(t))
    return e.strftime("%Y-%jT%H:%M:%S.%f") if doy else e.strftime("%Y-%m-%dT%H:%M:%S.%f")


def fmt(x):
    return repr(float(x))


def data_rows(t, cols, doy=False):
    return [" ".join([epoch_text(ti, doy)] + [fmt(v) for v in row]) for ti, row in zip(t, cols)]


def aem(version, segments, header_comments=("Produced by the attitude-fmu tests.",)):
    """An AEM in the layout of the standard's examples. segments: (meta, rows, data_comments)."""
    lines = [f"CCSDS_AEM_VERS = {version}"]
    lines += [f"COMMENT {c}" for c in header_comments]
    lines += ["CREATION_DATE = 2026-12-12T04:00:00", "ORIGINATOR = NASA/JPL"]
    if version == "2.0":
        lines.append("MESSAGE_ID = ATT-TEST-0001")
    for meta, rows, comments in segments:
        lines += ["", "META_START"]
        lines += ["COMMENT Attitude reconstruction, relative accuracy 0.1 deg per axis."]
        lines += [f"{k:<20s} = {v}" for k, v in meta]
        lines += ["META_STOP", "", "DATA_START"]
        lines += [f"COMMENT {c}" for c in comments]
        lines += rows
        lines += ["DATA_STOP"]
    return "\n".join(lines) + "\n"


def meta(version, t, attitude_type, **extra):
    m = [
        ("OBJECT_NAME", "MARS GLOBAL SURVEYOR"),
        ("OBJECT_ID", "1996-062A"),
        ("CENTER_NAME", "mars barycenter"),
        ("REF_FRAME_A", extra.pop("REF_FRAME_A", "EME2000")),
        ("REF_FRAME_B", extra.pop("REF_FRAME_B", "SC_BODY_1")),
    ]
    if version == "1.0":
        m.append(("ATTITUDE_DIR", extra.pop("ATTITUDE_DIR", "A2B")))
    m += [("TIME_SYSTEM", extra.pop("TIME_SYSTEM", "UTC")), ("START_TIME", epoch_text(t[0]))]
    for key in ("USEABLE_START_TIME", "USEABLE_STOP_TIME"):
        if key in extra:
            m.append((key, epoch_text(extra.pop(key))))
    m += [("STOP_TIME", epoch_text(t[-1])), ("ATTITUDE_TYPE", attitude_type)]
    if version == "1.0":
        m.append(("QUATERNION_TYPE", extra.pop("QUATERNION_TYPE", "LAST")))
    m += list(extra.items())
    return m


T = np.arange(0.0, 20.0 + 1e-9, 0.5)


def write(tmp_path, text, name="att.aem"):
    p = tmp_path / name
    p.write_text(text)
    return p


# ---------------------------------------------------------------------------
# The test data follow the standard's definition
# ---------------------------------------------------------------------------


def test_fixture_quaternion_follows_the_standard_dcm():
    q, _ = truth(T)
    for qi, ri in zip(q, Rotation.from_quat(q).as_matrix()):
        # v_body = R^T v_ref: the A(=reference)-to-B(=body) DCM of the standard
        assert_allclose(ccsds_dcm(*qi), ri.T, atol=1e-15)


def test_fixture_rate_is_the_derivative_of_the_attitude():
    q, w = truth(T[1:-1])
    qdot = truth_derivative(T[1:-1])
    # w = 2 vec(q* (x) q') written out with scipy's rotation: R^T R' = [w x]
    for i in range(len(q)):
        r = Rotation.from_quat(q[i]).as_matrix()
        h = 1e-6
        rp = Rotation.from_quat(truth(T[1 + i] + h)[0][0]).as_matrix()
        rm = Rotation.from_quat(truth(T[1 + i] - h)[0][0]).as_matrix()
        skew = r.T @ (rp - rm) / (2 * h)
        assert_allclose([skew[2, 1], skew[0, 2], skew[1, 0]], w[i], atol=W_FD_TOL)
    assert qdot.shape == q.shape


# ---------------------------------------------------------------------------
# AEM layouts read back to the truth
# ---------------------------------------------------------------------------


def test_v2_quaternion_only(tmp_path):
    q, _ = truth(T)
    text = aem(
        "2.0",
        [
            (
                meta("2.0", T, "QUATERNION", INTERPOLATION_METHOD="LAGRANGE", INTERPOLATION_DEGREE="5"),
                data_rows(T, q),
                [],
            )
        ],
    )
    tab = read_table(write(tmp_path, text))
    assert tab.w is None
    assert_array_equal(tab.t, T)
    assert tab.epoch.startswith("2026-12-12T05:00:00")
    assert np.max(angle_error(tab.q, q)) < Q_TOL * 10
    assert_allclose(tab.q, q, atol=Q_TOL, rtol=0)
    assert (tab.method, tab.degree) == ("polynomial", 5)
    assert tab.metadata["OBJECT_NAME"] == "MARS GLOBAL SURVEYOR"
    assert tab.metadata["body_frame"] == "SC_BODY_1"
    assert tab.metadata["COMMENT"][0] == "Produced by the attitude-fmu tests."


def test_v2_quaternion_derivative(tmp_path):
    tt = T[1:-1]
    q, w = truth(tt)
    qdot = truth_derivative(tt)
    text = aem(
        "2.0",
        [
            (
                meta("2.0", tt, "QUATERNION/DERIVATIVE"),
                data_rows(tt, np.hstack([q, qdot])),
                ["derivatives in 1/s"],
            )
        ],
    )
    tab = read_table(write(tmp_path, text))
    assert_allclose(tab.q, q, atol=Q_TOL, rtol=0)
    assert_allclose(tab.w, w, atol=W_FD_TOL, rtol=0)


@pytest.mark.parametrize("frame", ["SC_BODY_1", "REF_FRAME_B", "EME2000", "REF_FRAME_A"])
def test_v2_angular_velocity_in_deg_per_s(tmp_path, frame):
    q, w = truth(T)
    in_ref = frame in ("EME2000", "REF_FRAME_A")
    omega = Rotation.from_quat(q).apply(w) if in_ref else w  # body -> reference axes
    text = aem(
        "2.0",
        [
            (
                meta(
                    "2.0",
                    T,
                    "QUATERNION/ANGVEL",
                    ANGVEL_FRAME=frame,
                    INTERPOLATION_METHOD="HERMITE",
                    INTERPOLATION_DEGREE="3",
                ),
                data_rows(T, np.hstack([q, np.degrees(omega)])),
                [],
            )
        ],
    )
    tab = read_table(write(tmp_path, text))
    assert_allclose(tab.q, q, atol=Q_TOL, rtol=0)
    # reference-axes rates are rotated back to body axes: a few ulps more
    assert_allclose(tab.w, w, atol=4 * W_TOL if in_ref else W_TOL, rtol=0)
    assert (tab.method, tab.degree) == ("hermite", 3)


def test_v2_body_frame_as_frame_a(tmp_path):
    """REF_FRAME_A = SC_BODY_1: the file's quaternion goes from the body to the reference."""
    q, w = truth(T)
    q_b2r = conj(q)
    for qi, ri in zip(q_b2r, Rotation.from_quat(q).as_matrix()):
        assert_allclose(ccsds_dcm(*qi), ri, atol=1e-15)  # v_ref = M v_body
    # angular velocity of frame B (the reference) relative to A (the body), in A
    text = aem(
        "2.0",
        [
            (
                meta(
                    "2.0",
                    T,
                    "QUATERNION/ANGVEL",
                    REF_FRAME_A="SC_BODY_1",
                    REF_FRAME_B="ICRF",
                    ANGVEL_FRAME="SC_BODY_1",
                ),
                data_rows(T, np.hstack([q_b2r, np.degrees(-w)])),
                [],
            )
        ],
    )
    tab = read_table(write(tmp_path, text))
    assert np.max(angle_error(tab.q, q)) < 1e-14
    assert_allclose(tab.w, w, atol=W_TOL, rtol=0)
    assert tab.metadata["body_frame"] == "SC_BODY_1"
    assert tab.metadata["reference_frame"] == "ICRF"


def test_body_frame_argument_overrides_the_names(tmp_path):
    q, _ = truth(T)
    text = aem(
        "2.0",
        [
            (
                meta("2.0", T, "QUATERNION", REF_FRAME_A="MY_PLATFORM", REF_FRAME_B="MY_INERTIAL"),
                data_rows(T, conj(q)),
                [],
            )
        ],
    )
    p = write(tmp_path, text)
    assert np.max(angle_error(read_table(p, body_frame="MY_PLATFORM").q, q)) < 1e-14
    # without a hint, B is taken as the body
    assert np.max(angle_error(read_table(p).q, conj(q))) < 1e-14
    with pytest.raises(ValueError, match="neither REF_FRAME_A"):
        read_table(p, body_frame="SC_BODY_9")


def test_v1_scalar_first_with_rates(tmp_path):
    q, w = truth(T)
    cols = np.hstack([q[:, [3, 0, 1, 2]], np.degrees(w)])  # QC Q1 Q2 Q3, deg/s
    text = aem(
        "1.0",
        [
            (
                meta("1.0", T, "QUATERNION/RATE", QUATERNION_TYPE="FIRST", RATE_FRAME="REF_FRAME_B"),
                data_rows(T, cols),
                [],
            )
        ],
    )
    tab = read_table(write(tmp_path, text))
    assert_allclose(tab.q, q, atol=Q_TOL, rtol=0)
    assert_allclose(tab.w, w, atol=W_TOL, rtol=0)


def test_v1_day_of_year_epochs(tmp_path):
    q, _ = truth(T)
    text = aem("1.0", [(meta("1.0", T, "QUATERNION"), data_rows(T, q, doy=True), [])])
    tab = read_table(write(tmp_path, text))
    assert_array_equal(tab.t, T)
    assert_allclose(tab.q, q, atol=Q_TOL, rtol=0)


@pytest.mark.parametrize("first", [False, True])
def test_v1_b2a_equals_a2b(tmp_path, first):
    tt = T[1:-1]
    q, w = truth(tt)
    qdot = truth_derivative(tt)
    order = [3, 0, 1, 2] if first else [0, 1, 2, 3]
    qt = "FIRST" if first else "LAST"
    a2b = aem(
        "1.0",
        [
            (
                meta("1.0", tt, "QUATERNION/DERIVATIVE", QUATERNION_TYPE=qt),
                data_rows(tt, np.hstack([q[:, order], qdot[:, order]])),
                [],
            )
        ],
    )
    # the same attitude from B to A: the conjugate, and the conjugate derivative
    b2a = aem(
        "1.0",
        [
            (
                meta("1.0", tt, "QUATERNION/DERIVATIVE", ATTITUDE_DIR="B2A", QUATERNION_TYPE=qt),
                data_rows(tt, np.hstack([conj(q)[:, order], conj(qdot)[:, order]])),
                [],
            )
        ],
    )
    ta = read_table(write(tmp_path, a2b, "a2b.aem"))
    tb = read_table(write(tmp_path, b2a, "b2a.aem"))
    assert np.max(angle_error(ta.q, tb.q)) < 1e-14
    assert np.max(angle_error(tb.q, q)) < 1e-14
    assert_allclose(tb.w, ta.w, atol=1e-15, rtol=0)
    assert_allclose(tb.w, w, atol=W_FD_TOL, rtol=0)


def test_spice_quaternions_via_v1_b2a_scalar_first(tmp_path):
    """SPICE's m2q of the C-matrix (v_body = C v_ref) written as 1.0 FIRST B2A, as docs/data.md says."""
    import spiceypy as spice

    q, _ = truth(T)
    c_matrices = np.ascontiguousarray(np.transpose(Rotation.from_quat(q).as_matrix(), (0, 2, 1)))
    qs = np.array([spice.m2q(np.ascontiguousarray(c)) for c in c_matrices])  # scalar first
    text = aem(
        "1.0",
        [(meta("1.0", T, "QUATERNION", ATTITUDE_DIR="B2A", QUATERNION_TYPE="FIRST"), data_rows(T, qs), [])],
    )
    tab = read_table(write(tmp_path, text))
    assert np.max(angle_error(tab.q, q)) < 1e-14


def test_v1_b2a_quaternion_only(tmp_path):
    q, _ = truth(T)
    b2a = aem("1.0", [(meta("1.0", T, "QUATERNION", ATTITUDE_DIR="B2A"), data_rows(T, conj(q)), [])])
    tab = read_table(write(tmp_path, b2a))
    assert np.max(angle_error(tab.q, q)) < 1e-14


def two_segment_text(version="2.0", gap=0.0):
    t1 = np.arange(0.0, 10.0 + 1e-9, 0.5)
    t2 = np.arange(10.0 + gap, 20.0 + 1e-9, 0.5)
    q1, w1 = truth(t1)
    q2, w2 = truth(t2, OFFSET_90)
    segs = [
        (
            meta(version, t1, "QUATERNION/ANGVEL", ANGVEL_FRAME="SC_BODY_1"),
            data_rows(t1, np.hstack([q1, np.degrees(w1)])),
            ["first arc"],
        ),
        (
            meta(version, t2, "QUATERNION/ANGVEL", ANGVEL_FRAME="SC_BODY_1"),
            data_rows(t2, np.hstack([q2, np.degrees(w2)])),
            ["after the slew"],
        ),
    ]
    return aem(version, segs), (t1, q1, w1), (t2, q2, w2)


def test_two_segments_read_back(tmp_path):
    text, (t1, q1, w1), (t2, q2, w2) = two_segment_text()
    tab = read_table(write(tmp_path, text))
    assert len(tab.segments) == 2
    s1, s2 = tab.segments
    assert_array_equal(s1.t, t1)
    assert_array_equal(s2.t, t2)
    assert_allclose(s1.q, q1, atol=Q_TOL, rtol=0)
    assert_allclose(s2.q, q2, atol=Q_TOL, rtol=0)
    assert_allclose(s2.w, w2, atol=W_TOL, rtol=0)
    assert s2.metadata["SEGMENT_COMMENT"][-1] == "after the slew"
    # the table's own arrays are the concatenation (the boundary time appears twice)
    assert len(tab) == len(t1) + len(t2)
    assert_array_equal(tab.t, np.r_[t1, t2])


@pytest.mark.parametrize("method", ["hermite", "slerp", "linear", "polynomial"])
def test_two_segment_interpolation_never_mixes(tmp_path, method):
    text, (t1, _, _), (t2, _, _) = two_segment_text()
    tab = read_table(write(tmp_path, text))
    itp = tab.interpolator(method)
    tq = np.linspace(0.0, 20.0, 801)
    q, w = itp(tq)
    before, after = tq < 10.0, tq >= 10.0  # the boundary belongs to the later segment
    q1, _ = truth(tq[before])
    q2, w2 = truth(tq[after], OFFSET_90)
    # every position method passes through the samples; between them the error is
    # the method's, far below the 90 deg jump a blend would show
    tol = HERMITE_TOL if method in ("hermite", "polynomial") else 0.1
    assert np.max(angle_error(q[before], q1)) < tol
    assert np.max(angle_error(q[after], q2)) < tol
    # just before and at the boundary: each segment's own end sample
    qb, _ = itp(np.array([10.0 - 1e-9, 10.0]))
    assert angle_error(qb[:1], truth(10.0)[0])[0] < 1e-6
    assert angle_error(qb[1:], truth(10.0, OFFSET_90)[0])[0] < 1e-12
    assert_array_equal(itp.segment_of(np.array([9.99, 10.0, 10.01])), [0, 1, 1])


def test_gap_between_segments_is_an_error_unless_extrapolating(tmp_path):
    text, _, (t2, _, _) = two_segment_text(gap=2.0)
    tab = read_table(write(tmp_path, text))
    with pytest.raises(ValueError, match="outside the usable span of every segment"):
        tab.interpolator("hermite")(np.array([11.0]))
    q, _ = tab.interpolator("hermite", extrapolate=True)(np.array([11.5]))
    # nearest segment is the second (starts at 12): propagated back from its first sample
    q_start = truth(12.0, OFFSET_90)[0]
    assert angle_error(q, q_start)[0] < 1.5  # within a rotation of |w| * 0.5 s of it
    assert angle_error(q, truth(11.5)[0])[0] > 0.5  # not the first segment's attitude


def test_useable_times_restrict_interpolation(tmp_path):
    q, w = truth(T)
    text = aem(
        "2.0",
        [
            (
                meta(
                    "2.0",
                    T,
                    "QUATERNION/ANGVEL",
                    ANGVEL_FRAME="SC_BODY_1",
                    USEABLE_START_TIME=2.0,
                    USEABLE_STOP_TIME=18.0,
                ),
                data_rows(T, np.hstack([q, np.degrees(w)])),
                [],
            )
        ],
    )
    tab = read_table(write(tmp_path, text))
    assert tab.span == (2.0, 18.0)
    assert len(tab) == len(T)  # samples outside the usable span are kept
    itp = tab.interpolator("hermite")
    qi, wi = itp(np.array([2.0, 10.25, 18.0]))
    assert np.max(angle_error(qi, truth(np.array([2.0, 10.25, 18.0]))[0])) < HERMITE_TOL
    with pytest.raises(ValueError, match="usable span"):
        itp(np.array([1.0]))


def test_hermite_from_an_aem_follows_the_truth(tmp_path):
    q, w = truth(T)
    text = aem(
        "2.0",
        [
            (
                meta("2.0", T, "QUATERNION/ANGVEL", ANGVEL_FRAME="SC_BODY_1"),
                data_rows(T, np.hstack([q, np.degrees(w)])),
                [],
            )
        ],
    )
    tab = read_table(write(tmp_path, text))
    tq = np.linspace(0.0, 20.0, 400)
    qi, wi = tab.interpolator()(tq)  # default: hermite, the table has rates
    qt, wt = truth(tq)
    assert np.max(angle_error(qi, qt)) < HERMITE_TOL
    assert np.max(np.abs(wi - wt)) < 20 * HERMITE_TOL  # a derivative: one order less


# ---------------------------------------------------------------------------
# Epochs
# ---------------------------------------------------------------------------


def single(tmp_path, epochs, time_system="UTC"):
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(epochs), 1))
    m = [
        ("OBJECT_NAME", "X"),
        ("OBJECT_ID", "X"),
        ("REF_FRAME_A", "EME2000"),
        ("REF_FRAME_B", "SC_BODY_1"),
        ("TIME_SYSTEM", time_system),
        ("START_TIME", epochs[0]),
        ("STOP_TIME", epochs[-1]),
        ("ATTITUDE_TYPE", "QUATERNION"),
    ]
    rows = [" ".join([e] + [fmt(v) for v in qq]) for e, qq in zip(epochs, q)]
    return write(tmp_path, aem("2.0", [(m, rows, [])]))


def test_utc_leap_second_is_counted(tmp_path):
    p = single(
        tmp_path,
        ["2016-12-31T23:59:58.5", "2016-12-31T23:59:60.25", "2017-01-01T00:00:00.5", "2017-001T00:00:01"],
    )
    assert_array_equal(read_table(p).t, [0.0, 1.75, 3.0, 3.5])


def test_uniform_time_systems_have_no_leap_second(tmp_path):
    p = single(tmp_path, ["2016-12-31T23:59:59", "2017-01-01T00:00:00"], time_system="TAI")
    assert_array_equal(read_table(p).t, [0.0, 1.0])
    bad = single(tmp_path, ["2016-12-31T23:59:59", "2016-12-31T23:59:60"], time_system="TAI")
    with pytest.raises(ValueError, match="invalid time of day"):
        read_table(bad)


def test_leap_second_epoch_round_trips(tmp_path):
    p = single(tmp_path, ["2016-12-31T23:59:59", "2016-12-31T23:59:60.5", "2017-01-01T00:00:01"])
    tab = read_table(p)
    out = write_table(tab, tmp_path / "back.aem")
    assert "2016-12-31T23:59:60.500" in out.read_text()
    assert_array_equal(read_table(out).t, tab.t)


# ---------------------------------------------------------------------------
# Round trips
# ---------------------------------------------------------------------------


def random_table(rng, n=50, rates=True, segments=1, epoch="2026-12-12T05:00:00.123"):
    t = np.r_[0.0, np.cumsum(rng.uniform(0.01, 3.0, n - 1))]
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w = rng.uniform(-1.0, 1.0, (n, 3)) if rates else None  # |w| <= sqrt(3) rad/s
    if segments == 1:
        return AttitudeTable(t, q, w, epoch=epoch)
    cut = n // 2
    segs = [
        AttitudeTable(t[:cut], q[:cut], None if w is None else w[:cut], epoch=epoch),
        AttitudeTable(t[cut - 1 :], q[cut - 1 :], None if w is None else w[cut - 1 :], epoch=epoch),
    ]
    from attitude_fmu.tables import _concat

    return _concat(segs)


@pytest.mark.parametrize(
    "name,opts",
    [("rt.csv", {}), ("rt.csv", {"scalar_first": True}), ("rt.aem", {}), ("rt.aem", {"version": "1.0"})],
)
@pytest.mark.parametrize("rates", [True, False])
@pytest.mark.parametrize("segments", [1, 2])
def test_write_read_round_trip(tmp_path, rng, name, opts, rates, segments):
    tab = random_table(rng, rates=rates, segments=segments)
    path = write_table(tab, tmp_path / name, **opts)
    back = read_table(path, scalar_first=opts.get("scalar_first", False))
    assert len(back.segments) == segments
    for s, b in zip(tab.segments, back.segments):
        assert_array_equal(b.t, s.t)  # times are written with every digit they need
        assert_allclose(b.q, s.q, atol=Q_TOL, rtol=0)
        if rates:
            # |w| <= sqrt(3): two roundings of the deg/s conversion stay below 1e-15
            assert_allclose(b.w, s.w, atol=W_TOL, rtol=0)
        else:
            assert b.w is None
    assert back.epoch.startswith("2026-12-12T05:00:00.123")


def test_aem_round_trip_keeps_absolute_times(tmp_path, rng):
    tab = random_table(rng)
    shifted = AttitudeTable(tab.t + 1234.5678, tab.q, tab.w, epoch=tab.epoch)
    back = read_table(write_table(shifted, tmp_path / "s.aem"))
    # an AEM's times count from its first epoch: the same instants, re-based. Each
    # epoch is exact to its shortest decimal form, so the re-based times are within
    # an ulp of the absolute times (not of the re-based ones) of the binary values.
    assert_allclose(back.t, shifted.t - shifted.t[0], rtol=0, atol=2 * np.spacing(shifted.t.max()))
    assert back.epoch == "2026-12-12T05:20:34.6908"


def test_aem_round_trip_keeps_method_frames_and_span(tmp_path):
    q, w = truth(T)
    text = aem(
        "2.0",
        [
            (
                meta(
                    "2.0",
                    T,
                    "QUATERNION/ANGVEL",
                    ANGVEL_FRAME="SC_BODY_1",
                    REF_FRAME_A="ICRF",
                    USEABLE_START_TIME=1.0,
                    INTERPOLATION_METHOD="HERMITE",
                    INTERPOLATION_DEGREE="5",
                ),
                data_rows(T, np.hstack([q, np.degrees(w)])),
                [],
            )
        ],
    )
    tab = read_table(write(tmp_path, text))
    back = read_table(write_table(tab, tmp_path / "back.aem"))
    assert (back.method, back.degree, back.span) == ("polynomial", 5, (1.0, 20.0))
    assert back.metadata["REF_FRAME_A"] == "ICRF"
    assert back.metadata["INTERPOLATION_METHOD"] == "HERMITE"
    assert back.metadata["OBJECT_ID"] == "1996-062A"


def test_table_without_epoch_is_written_from_j2000(tmp_path, rng):
    tab = random_table(rng, epoch=None)
    text = write_table(tab, tmp_path / "j.aem").read_text()
    assert "START_TIME = 2000-01-01T12:00:00.000" in text
    assert "COMMENT The table had no epoch" in text


# ---------------------------------------------------------------------------
# Malformed AEM files: file, line and what was expected
# ---------------------------------------------------------------------------


def good_text():
    q, w = truth(T[:6])
    return aem("2.0", [(meta("2.0", T[:6], "QUATERNION"), data_rows(T[:6], q), [])])


def line_of(text, needle):
    return next(i for i, line in enumerate(text.splitlines(), start=1) if needle in line)


def expect_error(tmp_path, text, line, phrase):
    p = write(tmp_path, text, "bad.aem")
    with pytest.raises(ValueError) as err:
        read_table(p)
    msg = str(err.value)
    assert str(p) in msg
    assert f"line {line}:" in msg, msg
    assert phrase in msg, msg
    assert "\n" not in msg


def test_missing_data_stop_at_end_of_file(tmp_path):
    text = good_text().replace("DATA_STOP\n", "")
    expect_error(tmp_path, text, len(text.splitlines()) + 1, "expected DATA_STOP")


def test_missing_data_stop_before_next_segment(tmp_path):
    text, _, _ = two_segment_text()
    first_stop = text.index("DATA_STOP\n")
    text = text[:first_stop] + text[first_stop + len("DATA_STOP\n") :]
    second_meta = [i for i, ln in enumerate(text.splitlines(), 1) if ln == "META_START"][1]
    expect_error(tmp_path, text, second_meta, "expected DATA_STOP")


def test_bad_epoch(tmp_path):
    text = good_text()
    bad = epoch_text(T[3])
    text = text.replace(bad + " ", "2026-13-45T05:00:01.500000 ")
    expect_error(tmp_path, text, line_of(text, "2026-13-45"), "bad epoch")


def test_three_columns_instead_of_four(tmp_path):
    text = good_text()
    lines = text.splitlines()
    k = line_of(text, epoch_text(T[2]) + " ")
    lines[k - 1] = " ".join(lines[k - 1].split()[:4])
    expect_error(tmp_path, "\n".join(lines) + "\n", k, "expected an epoch and 4 values")


def test_unknown_attitude_type(tmp_path):
    text = good_text().replace("= QUATERNION\n", "= QUATERNIONS\n")
    expect_error(tmp_path, text, line_of(text, "QUATERNIONS"), "unknown ATTITUDE_TYPE")


@pytest.mark.parametrize(
    "old,new,needle,phrase",
    [
        ("= QUATERNION\n", "= EULER_ANGLE\n", "EULER_ANGLE", "not supported"),
        ("META_STOP\n", "", "DATA_START", "or META_STOP in the metadata block opened at line"),
        ("OBJECT_ID ", "OBJECTID ", "OBJECTID", "unknown metadata keyword"),
        ("= QUATERNION\n", "= QUATERNION/ANGVEL\n", "ATTITUDE_TYPE", "needs ANGVEL_FRAME"),
        ("CCSDS_AEM_VERS = 2.0", "CCSDS_AEM_VERS = 3.0", "CCSDS_AEM_VERS", "expected 1.0 or 2.0"),
    ],
)
def test_other_malformed_metadata(tmp_path, old, new, needle, phrase):
    text = good_text().replace(old, new, 1)
    expect_error(tmp_path, text, line_of(text, needle), phrase)


def test_segments_in_different_time_systems(tmp_path):
    text, _, _ = two_segment_text()
    k = [i for i, ln in enumerate(text.splitlines(), 1) if ln.startswith("TIME_SYSTEM")][1]
    lines = text.splitlines()
    lines[k - 1] = "TIME_SYSTEM          = TAI"
    expect_error(tmp_path, "\n".join(lines) + "\n", k, "one time system")


def test_epoch_outside_start_stop(tmp_path):
    text = good_text().replace(
        f"STOP_TIME            = {epoch_text(T[5])}", f"STOP_TIME            = {epoch_text(T[4])}"
    )
    expect_error(tmp_path, text, line_of(text, epoch_text(T[5]) + " "), "outside START_TIME")


def test_decreasing_epochs(tmp_path):
    text = good_text()
    a, b = epoch_text(T[2]) + " ", epoch_text(T[3]) + " "
    text = text.replace(a, "@").replace(b, a).replace("@", b)
    expect_error(tmp_path, text, line_of(text, a), "strictly increasing")


def test_bad_quaternion_norm(tmp_path):
    text = good_text()
    k = line_of(text, epoch_text(T[1]) + " ")
    lines = text.splitlines()
    parts = lines[k - 1].split()
    lines[k - 1] = " ".join([parts[0], "0.5", "0.5", "0.5", "0.1"])
    expect_error(tmp_path, "\n".join(lines) + "\n", k, "norm")


def test_v1_needs_quaternion_type(tmp_path):
    q, _ = truth(T[:3])
    m = [kv for kv in meta("1.0", T[:3], "QUATERNION") if kv[0] != "QUATERNION_TYPE"]
    text = aem("1.0", [(m, data_rows(T[:3], q), [])])
    expect_error(tmp_path, text, line_of(text, "META_STOP"), "no QUATERNION_TYPE")


def test_xml_aem_is_refused(tmp_path):
    p = write(tmp_path, '<?xml version="1.0"?>\n<aem/>\n', "x.aem")
    with pytest.raises(ValueError, match="only the KVN form"):
        read_table(p)


# ---------------------------------------------------------------------------
# CSV
# ---------------------------------------------------------------------------


def test_csv_with_header_epoch_rates_and_extra_columns(tmp_path):
    q, w = truth(T[:5])
    lines = [
        "# exported by a telemetry tool",
        "# epoch: 2026-12-12T05:00:00",
        "# OBJECT_NAME: SAT",
        "t, q1, q2, q3, q4, w1, w2, w3, mode, temp",
    ]
    for i in range(5):
        lines.append(
            ", ".join(
                [fmt(T[i])]
                + [fmt(x) for x in q[i]]
                + [fmt(x) for x in w[i]]
                + ["FINE" if i % 2 else "COARSE", fmt(20.0 + i)]
            )
        )
    p = write(tmp_path, "\n".join(lines) + "\n", "tm.csv")
    tab = read_table(p)
    assert tab.epoch == "2026-12-12T05:00:00"
    assert tab.metadata["OBJECT_NAME"] == "SAT"
    assert_array_equal(tab.t, T[:5])
    assert_allclose(tab.q, q, atol=Q_TOL, rtol=0)
    assert_array_equal(tab.w, w)
    assert list(tab.columns["mode"]) == ["COARSE", "FINE", "COARSE", "FINE", "COARSE"]
    assert_array_equal(tab.columns["temp"], 20.0 + np.arange(5))


def test_csv_scalar_first(tmp_path):
    q, _ = truth(T[:5])
    rows = ["time,qw,qx,qy,qz"] + [",".join(fmt(x) for x in [T[i], *q[i, [3, 0, 1, 2]]]) for i in range(5)]
    p = write(tmp_path, "\n".join(rows) + "\n", "sf.csv")
    assert_allclose(read_table(p, scalar_first=True).q, q, atol=Q_TOL, rtol=0)


def test_csv_without_header(tmp_path):
    q, w = truth(T[:4])
    p = write(
        tmp_path, "\n".join(",".join(fmt(x) for x in [T[i], *q[i], *w[i]]) for i in range(4)) + "\n", "nh.csv"
    )
    tab = read_table(p)
    assert_array_equal(tab.w, w)


def test_simulate_result_columns_are_understood(tmp_path):
    q, w = truth(T[:4])
    rows = ["time,q[1],q[2],q[3],q[4],w[1],w[2],w[3],ambiguous,extrapolating,samples"]
    rows += [",".join([fmt(T[i])] + [fmt(x) for x in [*q[i], *w[i]]] + ["0", "1", str(i)]) for i in range(4)]
    tab = read_table(write(tmp_path, "\n".join(rows) + "\n", "res.csv"))
    assert_array_equal(tab.w, w)
    assert_array_equal(tab.columns["samples"], [0, 1, 2, 3])


@pytest.mark.parametrize(
    "row,phrase",
    [
        ("1.5, 0, 0, 0", "expected 5 columns"),
        ("1.5, 0, 0, x, 1", "expected a number in column 4"),
        ("0.25, 0, 0, 0, 1", "strictly increasing"),
        ("1.5, 0, 0, 0, 0", "zero quaternion"),
        ("1.5, 0, 0, 0, nan", "finite number"),
    ],
)
def test_malformed_csv(tmp_path, row, phrase):
    text = "t,q1,q2,q3,q4\n0.0,0,0,0,1\n0.5,0,0,0,1\n" + row + "\n"
    p = write(tmp_path, text, "bad.csv")
    with pytest.raises(ValueError) as err:
        read_table(p)
    assert f"{p}, line 4:" in str(err.value)
    assert phrase in str(err.value)


def test_csv_header_must_start_with_time(tmp_path):
    p = write(tmp_path, "q1,q2,q3,q4,t\n0,0,0,1,0\n", "h.csv")
    with pytest.raises(ValueError, match="line 1: expected the first column to be the time"):
        read_table(p)


def test_format_is_chosen_from_content(tmp_path):
    p = write(tmp_path, good_text(), "looks_like.txt")
    assert len(read_table(p)) == 6
    with pytest.raises(ValueError, match="unknown table extension"):
        write_table(read_table(p), tmp_path / "x.json")
    with pytest.raises(FileNotFoundError):
        read_table(tmp_path / "missing.csv")


def test_csv_from_a_spreadsheet_bom_and_crlf(tmp_path):
    p = tmp_path / "excel.csv"
    p.write_bytes(b"\xef\xbb\xbft,q1,q2,q3,q4\r\n0,0,0,0,1\r\n1,0,0,1,0\r\n")
    tab = read_table(p)
    assert_array_equal(tab.t, [0.0, 1.0])
    assert_array_equal(tab.q[1], [0.0, 0.0, 1.0, 0.0])


def test_csv_with_another_delimiter_says_so(tmp_path):
    p = write(tmp_path, "t;q1;q2;q3;q4\n0;0;0;0;1\n", "semi.csv")
    with pytest.raises(ValueError, match="line 1: .*separated by commas"):
        read_table(p)
