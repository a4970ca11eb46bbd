"""Telemetry-scale tables: lossless round trips at 10^6 rows, both engines, and exact epochs.

Truth: the coning motion (spin about body z coning about reference z), with
its analytic body rate; the round trip must give back the same float64
times bit for bit, the rates bit for bit (CSV; AEM: two roundings of the
degree conversion) and the quaternions to their normalization (an ulp or two).
"""

import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from attitude_fmu import quaternion as Q
from attitude_fmu.tables import AttitudeTable, read_table, write_table
from attitude_fmu.tables import _epoch as E
from attitude_fmu.tables._epoch import _Epoch

#: Normalization on reading: |q| rounds to 1 +- an ulp, q / |q| moves each component by ~2 ulps.
Q_TOL = 4.5e-16
#: Rates through deg/s and back: two roundings of the conversion (rad/s, |w| ~ 1.5).
W_AEM_TOL = 2e-15


def coning_table(n, dt=0.1, epoch="2026-01-01T00:00:00"):
    t = np.arange(n) * dt
    alpha = np.array([0.0, 0.0, 0.35])
    beta = np.array([0.0, 0.0, 1.1])
    c = Q.from_axis_angle([1.0, 0.3, 0.0], 0.4)
    q = Q.multiply(Q.multiply(Q.exp(0.5 * t[:, None] * alpha), c), Q.exp(0.5 * t[:, None] * beta))
    w = Q.rotate(Q.conjugate(q), np.broadcast_to(alpha, (n, 3))) + beta
    return AttitudeTable(
        t,
        q,
        w,
        epoch=epoch,
        metadata={
            "OBJECT_NAME": "BENCH",
            "OBJECT_ID": "2026-000A",
            "REF_FRAME_A": "EME2000",
            "REF_FRAME_B": "SC_BODY_1",
            "CENTER_NAME": "EARTH",
            "TIME_SYSTEM": "UTC",
        },
    )


ENGINES = ["pyarrow", "numpy"]


@pytest.fixture(params=ENGINES)
def engine(request, monkeypatch):
    if request.param == "pyarrow":
        pytest.importorskip("pyarrow")
        monkeypatch.delenv("ATTITUDE_FMU_NO_PYARROW", raising=False)
    else:
        monkeypatch.setenv("ATTITUDE_FMU_NO_PYARROW", "1")
    return request.param


def _no_line_by_line(monkeypatch):
    """The columnar paths only: the line-by-line readers would fail the test."""
    from attitude_fmu.tables import aem, csv

    def refuse(*a, **k):
        raise AssertionError("the line-by-line path was used")

    monkeypatch.setattr(csv, "_read_exact", refuse)
    monkeypatch.setattr(aem, "_parse_data_lines", refuse)


def check_round_trip(tab, back, ext):
    assert_array_equal(back.t, tab.t)
    assert np.max(np.abs(back.q - tab.q)) <= Q_TOL
    if ext == "csv":
        assert_array_equal(back.w, tab.w)
    else:
        assert np.max(np.abs(back.w - tab.w)) <= W_AEM_TOL


@pytest.mark.parametrize("ext", ["csv", "aem"])
def test_round_trip_a_million_rows(tmp_path, ext, monkeypatch):
    """The default engine (pyarrow when installed, as in the test extra)."""
    _no_line_by_line(monkeypatch)
    tab = coning_table(1_000_000)
    back = read_table(write_table(tab, tmp_path / f"m.{ext}"))
    check_round_trip(tab, back, ext)
    assert back.epoch.startswith("2026-01-01T00:00:00")


@pytest.mark.slow
@pytest.mark.parametrize("ext", ["csv", "aem"])
def test_round_trip_a_million_rows_numpy(tmp_path, ext, monkeypatch):
    monkeypatch.setenv("ATTITUDE_FMU_NO_PYARROW", "1")
    _no_line_by_line(monkeypatch)
    tab = coning_table(1_000_000)
    back = read_table(write_table(tab, tmp_path / f"m.{ext}"))
    check_round_trip(tab, back, ext)


@pytest.mark.parametrize("ext", ["csv", "aem"])
def test_round_trip_both_engines(tmp_path, ext, engine, monkeypatch):
    _no_line_by_line(monkeypatch)
    tab = coning_table(50_000, dt=0.013)
    back = read_table(write_table(tab, tmp_path / f"s.{ext}"))
    check_round_trip(tab, back, ext)


@pytest.mark.parametrize("ext", ["csv", "aem"])
def test_engines_write_files_that_read_the_same(tmp_path, ext, monkeypatch):
    """Either engine's file, read by either engine, gives the same arrays."""
    pytest.importorskip("pyarrow")
    tab = coning_table(5_000, dt=0.37)
    files = {}
    for eng in ENGINES:
        if eng == "numpy":
            monkeypatch.setenv("ATTITUDE_FMU_NO_PYARROW", "1")
        else:
            monkeypatch.delenv("ATTITUDE_FMU_NO_PYARROW", raising=False)
        files[eng] = write_table(tab, tmp_path / f"{eng}.{ext}")
    reads = []
    for eng in ENGINES:
        if eng == "numpy":
            monkeypatch.setenv("ATTITUDE_FMU_NO_PYARROW", "1")
        else:
            monkeypatch.delenv("ATTITUDE_FMU_NO_PYARROW", raising=False)
        reads += [read_table(p) for p in files.values()]
    for r in reads[1:]:
        assert_array_equal(r.t, reads[0].t)
        assert_array_equal(r.q, reads[0].q)
        assert_array_equal(r.w, reads[0].w)


def _aem_lines(path):
    text = path.read_text()
    head, rest = text.split("DATA_START\n", 1)
    body, tail = rest.split("DATA_STOP", 1)
    return head + "DATA_START\n", body.splitlines(), "DATA_STOP" + tail


@pytest.mark.parametrize(
    "spacing",
    [
        lambda ln: "  " + ln.replace(" ", "   "),  # leading and repeated spaces
        lambda ln: ln.replace(" ", "\t") + " ",  # tabs, a trailing space
        lambda ln: ln + "\r",  # CRLF
    ],
)
def test_aem_whitespace_takes_the_columnar_path(tmp_path, engine, spacing, monkeypatch):
    """Any spacing the standard allows is read by the block parser (not line by line), the same."""
    tab = coning_table(70_000)  # more than one 4 MiB block
    src = write_table(tab, tmp_path / "a.aem")
    head, body, tail = _aem_lines(src)
    odd = tmp_path / "b.aem"
    odd.write_text(head + "".join(spacing(ln) + "\n" for ln in body) + tail)
    _no_line_by_line(monkeypatch)
    back = read_table(odd)
    assert_array_equal(back.t, tab.t)
    assert_array_equal(back.q, read_table(src).q)


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda ln: ln.rsplit(" ", 1)[0], "got 6 value(s) after the epoch"),
        (lambda ln: ln.replace("T", "X", 1), "bad epoch"),
        (lambda ln: ln.replace(" ", " nan ", 1).rsplit(" ", 1)[0], "expected a finite number"),
        (lambda ln: "COMMENT " + ln, None),  # allowed: kept, and the line's sample is gone
    ],
)
def test_aem_error_deep_in_a_block_names_its_line(tmp_path, engine, damage, message):
    tab = coning_table(70_000)
    head, body, tail = _aem_lines(write_table(tab, tmp_path / "a.aem"))
    row = 61_234  # in a late block
    body[row] = damage(body[row])
    bad = tmp_path / "bad.aem"
    bad.write_text(head + "\n".join(body) + "\n" + tail)
    line = head.count("\n") + row + 1
    if message is None:
        back = read_table(bad)
        assert len(back) == len(tab) - 1 and back.metadata["COMMENT"][-1] == body[row][8:]
        return
    with pytest.raises(ValueError, match=f"line {line}: .*{re.escape(message)}"):
        read_table(bad)


def _csv_lines(path):
    text = path.read_text()
    head, body = text.split("\nt,", 1)
    header, body = body.split("\n", 1)
    return head + "\nt," + header + "\n", body.splitlines()


@pytest.mark.parametrize("block", [1 << 10, 1 << 12, 3 << 13])
@pytest.mark.parametrize("variant", ["plain", "no final newline", "crlf", "segments and a column"])
def test_csv_read_in_many_blocks_is_the_same(tmp_path, engine, block, variant, monkeypatch):
    """Blocks of any size (lines cut at every place) give the table read in one block."""
    from attitude_fmu.tables import _text

    tab = coning_table(4_000, dt=0.21)
    if variant == "segments and a column":
        half = len(tab) // 2
        parts = [tab.t[:half], tab.t[half:]]
        tab = AttitudeTable(
            tab.t,
            tab.q,
            tab.w,
            epoch=tab.epoch,
            segments=[
                AttitudeTable(t, tab.q[k : k + len(t)], tab.w[k : k + len(t)], columns={"gain": t * 3.0})
                for t, k in zip(parts, [0, half])
            ],
            columns={"gain": tab.t * 3.0},
        )
    p = write_table(tab, tmp_path / "a.csv")
    if variant == "no final newline":
        p.write_bytes(p.read_bytes().rstrip(b"\n"))
    elif variant == "crlf":
        p.write_bytes(p.read_bytes().replace(b"\n", b"\r\n"))
    whole = read_table(p)
    monkeypatch.setattr(_text, "BLOCK", block)
    _no_line_by_line(monkeypatch)
    if engine == "pyarrow":  # and not numpy's, after a refusal by pyarrow
        from attitude_fmu.tables import csv

        monkeypatch.setattr(csv, "_columns_numpy", lambda *a: pytest.fail("pyarrow refused the blocks"))
    back = read_table(p)
    check_round_trip(tab, back, "csv")
    assert_array_equal(back.q, whole.q)
    assert len(back.segments) == len(tab.segments)
    for a, b in zip(back.segments, whole.segments):
        assert_array_equal(a.t, b.t)
        assert_array_equal(a.q, b.q)
        assert a.columns.keys() == b.columns.keys()
        for k in a.columns:
            assert_array_equal(a.columns[k], b.columns[k])


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda ln: ln.rsplit(",", 1)[0], "expected 8 columns"),
        (lambda ln: "nan" + ln[ln.index(",") :], "expected a finite number"),
        (lambda ln: "0.5" + ln[ln.index(",") :], "earlier than the previous sample"),
        (lambda ln: ",".join(c if k != 4 else "0.5" for k, c in enumerate(ln.split(","))), "bad quaternion"),
        (lambda ln: ",".join(c if k != 6 else "inf" for k, c in enumerate(ln.split(","))), "finite number"),
        (lambda ln: ",".join(c if k != 2 else "x" for k, c in enumerate(ln.split(","))), "expected a number"),
    ],
)
def test_csv_error_deep_in_a_block_names_its_line(tmp_path, engine, damage, message, monkeypatch):
    """A bad row in a late block, parsed while others are: the line-by-line reader names it."""
    from attitude_fmu.tables import _text

    monkeypatch.setattr(_text, "BLOCK", 1 << 14)  # blocks of ~100 rows
    tab = coning_table(3_000)
    head, body = _csv_lines(write_table(tab, tmp_path / "a.csv"))
    row = 2_345  # in the 22nd block
    body[row] = damage(body[row])
    bad = tmp_path / "bad.csv"
    bad.write_text(head + "\n".join(body) + "\n")
    line = head.count("\n") + row + 1
    with pytest.raises(ValueError, match=f"line {line}: .*{re.escape(message)}"):
        read_table(bad)


def test_random_times_round_trip_through_aem_epochs(tmp_path, engine):
    """Times of every magnitude (1e-9 .. 1e8 s, leap seconds crossed) come back bit for bit."""
    g = np.random.default_rng(7)
    t = np.sort(np.concatenate([[0.0], 10.0 ** g.uniform(-9, 8.5, 3000)]))
    t = np.unique(t)
    q = Q.exp(0.5 * np.outer(np.sin(t), [0.3, 0.2, 0.1]))
    tab = AttitudeTable(t, q, epoch="2016-12-31T23:59:59.75", metadata={"TIME_SYSTEM": "UTC"})
    back = read_table(write_table(tab, tmp_path / "r.aem"))
    assert_array_equal(back.t, t)


@pytest.mark.parametrize("t_last", [4e11, 1e17, 1e300])  # 12,700 years; the exponent forms
def test_an_aem_epoch_beyond_the_year_9999_is_refused_by_name(tmp_path, engine, t_last):
    t = np.array([0.0, 1.0, t_last])
    tab = AttitudeTable(t, np.tile([0.0, 0.0, 0.0, 1.0], (3, 1)), epoch="2026-01-01T00:00:00")
    with pytest.raises(ValueError, match=r"t = .* s from the epoch is outside the years 1 \.\. 9999"):
        write_table(tab, tmp_path / "r.aem")
    assert not (tmp_path / "r.aem").exists()


def test_vectorized_epochs_agree_with_the_exact_scalar_parser():
    g = np.random.default_rng(11)
    texts = []
    for _ in range(3000):
        day = int(g.integers(0, 20000))
        y, m, d = str(np.datetime64("1972-01-01") + day).split("-")
        if g.random() < 0.3:
            doy = (np.datetime64(f"{y}-{m}-{d}") - np.datetime64(f"{y}-01-01")).astype(int) + 1
            date = f"{y}-{doy:03d}"
        else:
            date = f"{y}-{m}-{d}"
        frac = "".join(str(x) for x in g.integers(0, 10, int(g.integers(0, 18))))
        texts.append(
            f"{date}T{int(g.integers(0, 24)):02d}:{int(g.integers(0, 60)):02d}:"
            f"{int(g.integers(0, 60)):02d}" + (f".{frac}" if frac else "")
        )
    texts += ["2016-12-31T23:59:60.25", "1998-12-31T23:59:60", "2017-001T00:00:00.5Z"]
    sec, atto, bad, exact = E.epochs_from_text(texts, utc=True)
    assert bad == -1 and exact.size == 0
    ref = [E.from_epoch(_Epoch.parse(x, utc=True)) for x in texts]
    assert_array_equal(sec, [r[0] for r in ref])
    assert_array_equal(atto, [r[1] for r in ref])
    iso = E.format_epochs(sec, atto, utc=True)
    assert [x.decode() for x in iso] == [_Epoch.parse(x, utc=True).iso() for x in texts]
    z = E.from_epoch(_Epoch.parse(texts[0], utc=True))
    e0 = _Epoch.parse(texts[0], utc=True)
    assert_array_equal(E.seconds_between(sec, atto, *z), [_Epoch.parse(x, utc=True).minus(e0) for x in texts])


@pytest.mark.parametrize(
    "bad",
    [
        "2023-02-29T00:00:00",
        "2016-12-30T23:59:60",
        "2026-01-01T24:00:00",
        "2026-366T00:00:00",
        "2026-01-01 00:00:00",
        "2026-01-01T00:00:00.5x",
    ],
)
def test_vectorized_epochs_refuse_what_the_scalar_parser_refuses(bad):
    with pytest.raises(ValueError):
        _Epoch.parse(bad, utc=True)
    assert E.epochs_from_text(["2026-01-01T00:00:00", bad], utc=True)[2] == 1


def _random_calendar_epochs(g, count):
    texts = []
    for _ in range(count):
        day = int(g.integers(-700000, 2900000))
        date = str(np.datetime64("1972-01-01") + day)
        frac = "".join(str(x) for x in g.integers(0, 10, int(g.integers(0, 41))))
        texts.append(
            f"{date}T{int(g.integers(0, 24)):02d}:{int(g.integers(0, 60)):02d}:"
            f"{int(g.integers(0, 60)):02d}" + (f".{frac}" if frac or g.random() < 0.05 else "")
        )
    return texts


@pytest.mark.parametrize("utc", [True, False])
def test_arrow_epochs_agree_with_the_exact_scalar_parser(utc):
    pa = pytest.importorskip("pyarrow")
    texts = _random_calendar_epochs(np.random.default_rng(12), 4000)
    texts += ["0001-01-01T00:00:00", "9999-12-31T23:59:59.999999999999999999999", "2016-12-31T23:59:59."]
    got = E.parse_epochs_arrow(pa.array(texts, pa.string()), utc=utc)
    assert got is not None
    sec, atto, exact = got
    ref = [E.from_epoch(_Epoch.parse(x, utc=utc)) for x in texts]
    assert_array_equal(sec, [r[0] for r in ref])
    assert_array_equal(atto, [r[1] for r in ref])
    assert_array_equal(exact, [i for i, x in enumerate(texts) if len(x) > 38])
    # a slice of a longer array (an offset into its buffers) reads the same
    arr = pa.array(["x"] + texts, pa.string()).slice(1)
    assert_array_equal(E.parse_epochs_arrow(arr, utc=utc)[0], sec)


@pytest.mark.parametrize("utc", [True, False])
def test_vectorized_epochs_agree_with_the_exact_scalar_parser_in_either_form(utc):
    """Calendar epochs alone (the columns where that form has them: the shortcut of the
    usual file) and mixed with day-of-year epochs (each row's own columns): the exact
    scalar parser's instants, with Z or without, leap seconds included."""
    g = np.random.default_rng(5)
    cal = _random_calendar_epochs(g, 3000)
    cal += ["0001-01-01T00:00:00Z", "2016-12-31T23:59:60.25", "1999-03-04T05:06:07.Z", "2026-02-28T23:59:59"]
    doy = ["2016-366T23:59:60.5", "2026-001T00:00:00", "2026-059T12:00:00.123456789012345678Z"]
    for texts in (cal, cal + doy, doy + cal):
        sec, atto, bad, exact = E.epochs_from_text(texts, utc=utc)
        # no leap second outside UTC: those rows are refused, the rest compared
        keep = [i for i, x in enumerate(texts) if utc or ":60" not in x]
        assert bad == (-1 if utc else min(set(range(len(texts))) - set(keep)))
        ref = {i: E.from_epoch(_Epoch.parse(texts[i].rstrip("Z"), utc=utc)) for i in keep}
        assert_array_equal(sec[keep], [ref[i][0] for i in keep])
        assert_array_equal(atto[keep], [ref[i][1] for i in keep])
        decimals = [len(x.rstrip("Z").split(".")[1]) if "." in x else 0 for x in texts]
        assert_array_equal(exact, [i for i, k in enumerate(decimals) if k > 18])


@pytest.mark.parametrize(
    "other",
    [
        "2016-12-31T23:59:60.25",  # a leap second: the vectorized numpy parser takes it
        "2017-001T00:00:00.5",  # day of year: likewise
        "2026-01-01T00:00:00Z",
        "2023-02-29T00:00:00",
        "2026-01-01T24:00:00",
        "2026-01-01T00:60:00",
        "2026-13-01T00:00:00",
        "2026-01-01 00:00:00",
        "2026-01-01T00:00:00.5x",
        "2026-01-01T00:00:00,5",
        "2026-01-01T00:00:0",
        "2026-01-01T00:00+01",
        "2026-01-01T00:00:00.-5",
        "+026-01-01T00:00:00",
        "2026-01-01T00:00:00." + "1" * 60,
    ],
)
def test_arrow_epochs_leave_every_other_form_to_the_numpy_parser(other):
    """None for anything but valid calendar epochs; the numpy parser agrees with the scalar one on it."""
    pa = pytest.importorskip("pyarrow")
    assert E.parse_epochs_arrow(pa.array(["2026-01-01T00:00:00", other], pa.string()), utc=True) is None
    sec, atto, bad, _ = E.epochs_from_text(["2026-01-01T00:00:00", other], utc=True)
    try:
        ref = E.from_epoch(_Epoch.parse(other, utc=True))
    except ValueError:
        assert bad == 1
    else:
        assert bad == -1 and (sec[1], atto[1]) == ref


# ---------------------------------------------------------------------------
# A killed interpolate leaves no complete-looking output
# ---------------------------------------------------------------------------


def _start_and_kill(src, out, ext):
    """Start ``interpolate``, kill it while it writes its temporary output; True if killed."""
    env = dict(os.environ, ATTITUDE_FMU_NO_PYARROW="1")  # the slower engine: time to kill it
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "attitude_fmu",
            "interpolate",
            str(src),
            "--rate",
            "50",
            "--method",
            "slerp",
            "-o",
            str(out),
            "--quiet",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    tmp = out.with_name(f".{out.stem}.{proc.pid}.tmp.{ext}")
    deadline = time.monotonic() + 300
    seen = None
    while proc.poll() is None and time.monotonic() < deadline:
        if tmp.exists():
            seen = seen or time.monotonic()
            # a CSV grows as it goes; an AEM segment is spooled, then copied at its end
            if tmp.stat().st_size > 1_000_000 or time.monotonic() - seen > 1.0:
                break
        time.sleep(0.01)
    killed = proc.poll() is None
    proc.kill()
    proc.wait()
    return killed


@pytest.mark.slow
@pytest.mark.parametrize("ext", ["csv", "aem"])
def test_killed_interpolate_leaves_no_output(tmp_path, ext):
    src = write_table(coning_table(200_000), tmp_path / "big.csv")
    out = tmp_path / f"out.{ext}"
    assert _start_and_kill(src, out, ext), "finished before it was killed; use a larger table"
    assert not out.exists()
    # an earlier output stays as it was
    out.write_text("previous\n")
    assert _start_and_kill(src, out, ext)
    assert out.read_text() == "previous\n"
