"""The ``attitude-fmu`` command, end to end in subprocesses.

Every subcommand runs as ``python -m attitude_fmu ...`` in a fresh process
(the FMU is loaded in its own process, see FMI-NOTES). Results are checked
against the analytic motion of ``test_tables`` (scipy-built truth), never
against the code itself. ``build``/``validate``/``simulate``/``crosscheck``
build the FMU from ``fmu/Attitude.py`` first.
"""

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.spatial.transform import Rotation
from test_tables import HERMITE_TOL, OFFSET_90, T, aem, angle_error, data_rows, meta, truth, two_segment_text

from attitude_fmu.tables import read_table

ROOT = Path(__file__).resolve().parents[1]
SUBCOMMANDS = ["build", "validate", "interpolate", "simulate", "plot", "crosscheck"]
#: Pixel standard deviation of a blank (single-colour) image is 0; a plot with
#: curves, text and shading is far above this (measured ~0.1 on a 0..1 scale).
MIN_PIXEL_STD = 0.02


def run(*args, cwd=None):
    proc = subprocess.run(
        [sys.executable, "-m", "attitude_fmu", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )
    return proc


def assert_one_line_error(proc, *phrases):
    assert proc.returncode == 1, (proc.returncode, proc.stdout, proc.stderr)
    err = proc.stderr.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    for p in phrases:
        assert p in err, err


def write_motion_aem(path, rates=True):
    q, w = truth(T)
    if rates:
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
    else:
        text = aem("2.0", [(meta("2.0", T, "QUATERNION"), data_rows(T, q), [])])
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------
# Usage
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("sub", [None] + SUBCOMMANDS)
def test_help(sub):
    proc = run(*([sub] if sub else []), "--help")
    assert proc.returncode == 0, proc.stderr
    assert f"usage: attitude-fmu{' ' + sub if sub else ''}" in proc.stdout


def test_version():
    proc = run("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("attitude-fmu ")


@pytest.mark.parametrize(
    "args",
    [
        [],
        ["frobnicate"],
        ["interpolate", "x.aem", "-o", "y.csv"],  # neither --rate nor --times
        ["interpolate", "x.aem", "--rate", "1", "--times", "t.txt", "-o", "y.csv"],
        ["interpolate", "x.aem", "--rate", "1", "--method", "cubic", "-o", "y.csv"],
        ["simulate", "--stop", "1", "-o", "r.csv"],  # no --step
        ["simulate", "--stop", "one", "--step", "0.1", "-o", "r.csv"],
        ["plot", "r.csv"],  # no -o
    ],
)
def test_bad_usage_exits_2(tmp_path, args):
    proc = run(*args, cwd=tmp_path)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert "usage: attitude-fmu" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_bad_input_file_gives_one_line_with_the_line_number(tmp_path):
    src = write_motion_aem(tmp_path / "m.aem").read_text().replace("DATA_STOP\n", "")
    bad = tmp_path / "bad.aem"
    bad.write_text(src)
    proc = run("interpolate", bad, "--rate", "1", "-o", tmp_path / "o.csv")
    assert_one_line_error(proc, str(bad), f"line {len(src.splitlines()) + 1}", "DATA_STOP")
    assert not (tmp_path / "o.csv").exists()


def test_missing_input_file(tmp_path):
    proc = run("plot", tmp_path / "nothing.csv", "-o", tmp_path / "p.png")
    assert_one_line_error(proc, "nothing.csv", "no such file")


def test_bad_csv_row_in_plot(tmp_path):
    p = tmp_path / "r.csv"
    p.write_text("time,q[1],q[2],q[3],q[4]\n0,0,0,0,1\n1,0,0,oops,1\n")
    assert_one_line_error(run("plot", p, "-o", tmp_path / "p.png"), "line 3", "oops")


# ---------------------------------------------------------------------------
# interpolate
# ---------------------------------------------------------------------------


def test_interpolate_at_a_rate_follows_the_truth(tmp_path):
    src = write_motion_aem(tmp_path / "m.aem")
    out = tmp_path / "out.csv"
    proc = run("interpolate", src, "--rate", 8, "--method", "hermite", "-o", out)
    assert proc.returncode == 0, proc.stderr
    tab = read_table(out)
    assert_allclose(tab.t, np.arange(0.0, 20.0 + 1e-9, 0.125), rtol=0, atol=1e-12)
    qt, wt = truth(tab.t)
    assert np.max(angle_error(tab.q, qt)) < HERMITE_TOL
    assert np.max(np.abs(tab.w - wt)) < 20 * HERMITE_TOL  # a derivative: one order less
    assert tab.epoch.startswith("2026-12-12T05:00:00")


def test_interpolate_base_option_is_the_library_base(tmp_path):
    from attitude_fmu.interpolation import Interpolator

    src = write_motion_aem(tmp_path / "m.aem")
    table = read_table(src)
    for base in ("verbatim", "two_sided"):
        out = tmp_path / f"{base}.csv"
        proc = run("interpolate", src, "--rate", 8, "--method", "hermite", "--base", base, "-o", out)
        assert proc.returncode == 0, proc.stderr
        tab = read_table(out)
        ql, _ = Interpolator(table.t, table.q, table.w, "hermite", base=base)(tab.t)
        assert np.max(angle_error(tab.q, ql)) < 1e-12, base
    # (the two bases differ on this motion, so the option is seen)
    assert np.max(angle_error(read_table(tmp_path / "verbatim.csv").q, tab.q)) > 1e-9
    proc = run("interpolate", src, "--rate", 8, "--base", "spice", "-o", tmp_path / "x.csv")
    assert proc.returncode == 2 and "invalid choice: 'spice'" in proc.stderr


def test_interpolate_at_given_times_to_an_aem(tmp_path):
    src = write_motion_aem(tmp_path / "m.aem", rates=False)
    times = tmp_path / "times.txt"
    tq = np.array([0.1, 3.3, 7.77, 12.5, 19.9])
    times.write_text(
        "# query times, s from the table's epoch\nt\n" + "\n".join(repr(float(x)) for x in tq) + "\n"
    )
    out = tmp_path / "out.aem"
    proc = run("interpolate", src, "--times", times, "--method", "slerp", "--timing", "smoothstep", "-o", out)
    assert proc.returncode == 0, proc.stderr
    tab = read_table(out)
    # an AEM counts from its first epoch (0.1 s after the input's)
    assert_allclose(tab.t + 0.1, tq, rtol=0, atol=1e-12)
    # slerp passes through the samples and stays within ~1/8 of a 0.7 rad step between
    assert np.max(angle_error(tab.q, truth(tq)[0])) < 0.1


def test_interpolate_two_segments_keeps_them_apart(tmp_path):
    text, _, _ = two_segment_text()
    src = tmp_path / "two.aem"
    src.write_text(text)
    out = tmp_path / "out.aem"
    proc = run("interpolate", src, "--rate", 4, "--method", "hermite", "-o", out)
    assert proc.returncode == 0, proc.stderr
    tab = read_table(out)
    assert len(tab.segments) == 2
    s1, s2 = tab.segments
    assert s1.t[-1] == 10.0 and s2.t[0] == 10.0
    assert np.max(angle_error(s1.q, truth(s1.t)[0])) < HERMITE_TOL
    assert np.max(angle_error(s2.q, truth(s2.t, OFFSET_90)[0])) < HERMITE_TOL


def test_interpolate_flags_the_ambiguous_intervals(tmp_path):
    from attitude_fmu.tables import AttitudeTable, write_table

    # a spin about a fixed axis speeding up: 1 s steps of 1.15 .. 3.85 rad
    t = np.arange(0.0, 10.0)
    axis = np.array([0.0, 0.3, 1.0]) / np.linalg.norm([0.0, 0.3, 1.0])
    angle = 1.0 * t + 0.15 * t**2
    q = Rotation.from_rotvec(np.outer(angle, axis)).as_quat()
    src = write_table(AttitudeTable(t, q, epoch="2026-12-12T05:00:00"), tmp_path / "spin.aem")
    out = tmp_path / "out.csv"
    proc = run("interpolate", src, "--rate", 4, "--method", "slerp", "-o", out)
    assert proc.returncode == 0, proc.stderr
    tab = read_table(out)
    # truth: the short-way angle between consecutive samples, from scipy
    step = (Rotation.from_quat(q[1:]) * Rotation.from_quat(q[:-1]).inv()).magnitude()
    interval = np.clip(np.searchsorted(t, tab.t, side="right") - 1, 0, len(t) - 2)
    expected = step[interval] > 0.9 * np.pi
    assert expected.any() and not expected.all()
    assert_array_equal(tab.columns["ambiguous"].astype(bool), expected)
    assert "START_TIME" not in tab.metadata  # the source's layout is not carried over


# ---------------------------------------------------------------------------
# plot
# ---------------------------------------------------------------------------


def result_csv(path, ambiguous=True):
    t = np.linspace(0.0, 10.0, 201)
    q, w = truth(t)
    amb = ((t > 3.0) & (t < 4.5)).astype(int) if ambiguous else np.zeros(t.size, int)
    samples = np.floor(t / 0.5).astype(int) + 1
    rows = ["time,q[1],q[2],q[3],q[4],w[1],w[2],w[3],ambiguous,extrapolating,samples"]
    rows += [
        ",".join(
            [repr(float(t[i]))]
            + [repr(float(x)) for x in [*q[i], *w[i]]]
            + [str(amb[i]), "0", str(samples[i])]
        )
        for i in range(t.size)
    ]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_interpolate_summary_names_every_segment_method(tmp_path):
    text, _, _ = two_segment_text()
    k = text.rindex("META_STOP")  # the second segment asks for linear interpolation
    text = text[:k] + "INTERPOLATION_METHOD = LINEAR\nINTERPOLATION_DEGREE = 1\n" + text[k:]
    src = tmp_path / "two.aem"
    src.write_text(text)
    proc = run("interpolate", src, "--rate", "4", "-o", tmp_path / "o.aem")
    assert proc.returncode == 0, proc.stderr
    first = read_table(src).segments[0]
    expected = "hermite" if first.w is not None else "slerp"
    assert f"(segment 1 {expected}, segment 2 linear)" in proc.stdout, proc.stdout
    assert [s.method for s in read_table(tmp_path / "o.aem").segments][1] == "linear"


@pytest.mark.parametrize("method", ["hermite", "slerp", "linear", "squad", "polynomial"])
@pytest.mark.parametrize("ext", ["csv", "aem"])
def test_interpolate_streamed_equals_the_whole_table(tmp_path, monkeypatch, method, ext):
    """Block by block (small blocks: many of them) gives what the whole-table interpolator gives."""
    from test_tables_large import coning_table

    from attitude_fmu import cli
    from attitude_fmu.tables import _text, write_table
    from attitude_fmu.tables import aem as aem_mod

    monkeypatch.setattr(_text, "BLOCK", 1 << 15)
    monkeypatch.setattr(aem_mod, "BLOCK", 1 << 15)
    src = write_table(coning_table(6000), tmp_path / f"in.{ext}")
    out = tmp_path / "out.csv"
    assert (
        cli.main(["interpolate", str(src), "--rate", "7.3", "--method", method, "-o", str(out), "--quiet"])
        == 0
    )
    got = read_table(out)
    full = read_table(src)
    q, w = full.interpolator(method)(got.t)
    assert len(got) == int(np.floor(full.t[-1] * 7.3 + 1e-9)) + 1
    # Not bit for bit: on a uniform grid an interpolator locates a query from its own
    # first sample and mean step, (t - t_first) / h, and a block's t_first and h differ
    # from the whole table's: the interval parameter moves by a few ulps (measured: q
    # within 3 ulps after the read-back normalization; w within 5 ulps of |w|, 27 for
    # squad, whose rate differentiates a product of four slerps of that parameter).
    assert np.max(np.abs(got.q - q)) <= 8 * np.spacing(1.0)
    assert np.max(np.abs(got.w - w)) <= 64 * np.spacing(np.max(np.abs(w)))


def test_interpolate_refuses_to_overwrite_its_input(tmp_path):
    src = write_motion_aem(tmp_path / "m.aem")
    before = src.read_bytes()
    proc = run("interpolate", src, "--rate", "2", "-o", src)
    assert_one_line_error(proc, "names the input file")
    assert src.read_bytes() == before
    times = tmp_path / "t.txt"
    times.write_text("1\n2\n")
    proc = run("interpolate", src, "--times", times, "-o", tmp_path / "t.txt")
    assert_one_line_error(proc, "names the input file")


def test_plot_refuses_to_write_over_its_csv(tmp_path):
    src = tmp_path / "r.csv"
    q, w = truth(T[:5])
    from attitude_fmu.tables import AttitudeTable, write_table

    write_table(AttitudeTable(T[:5], q, w), src)
    before = src.read_bytes()
    assert_one_line_error(run("plot", src, "-o", src), "names the input file")
    assert_one_line_error(run("plot", src, "-o", tmp_path / "r.jpg"), "expected a .png")
    assert src.read_bytes() == before


def test_interpolate_lenient_reads_an_early_epoch(tmp_path):
    from test_tables_strict import early_text

    src = tmp_path / "early.aem"
    src.write_text(early_text())
    proc = run("interpolate", src, "--rate", "2", "-o", tmp_path / "o.csv")
    assert_one_line_error(proc, "--lenient")
    proc = run("interpolate", src, "--rate", "2", "--lenient", "-o", tmp_path / "o.csv")
    assert proc.returncode == 0, proc.stderr
    assert "outside START_TIME" in proc.stderr  # the warning
    assert len(read_table(tmp_path / "o.csv")) == 6


def test_plot_writes_a_png_of_the_right_size_that_is_not_blank(tmp_path):
    import matplotlib.image as mpimg

    res = result_csv(tmp_path / "res.csv")
    png = tmp_path / "res.png"
    proc = run("plot", res, "-o", png, "--size", "900x600", "--title", "test")
    assert proc.returncode == 0, proc.stderr
    img = mpimg.imread(png)
    assert img.shape[:2] == (600, 900)
    assert img[..., :3].std() > MIN_PIXEL_STD
    # the ambiguous interval is shaded: the same result without the flag differs
    plain = tmp_path / "plain.png"
    assert (
        run(
            "plot",
            result_csv(tmp_path / "plain.csv", ambiguous=False),
            "-o",
            plain,
            "--size",
            "900x600",
            "--title",
            "test",
        ).returncode
        == 0
    )
    assert np.abs(mpimg.imread(plain)[..., :3] - img[..., :3]).max() > 0.1


def test_plot_of_a_table_marks_its_samples(tmp_path):
    import matplotlib.image as mpimg

    src = write_motion_aem(tmp_path / "m.aem")
    out = tmp_path / "dense.csv"
    assert run("interpolate", src, "--rate", 10, "-o", out).returncode == 0
    png = tmp_path / "dense.png"
    proc = run("plot", out, "-o", png, "--samples", src)
    assert proc.returncode == 0, proc.stderr
    assert mpimg.imread(png).shape[:2] == (800, 1200)  # the default size


# ---------------------------------------------------------------------------
# build, validate, simulate, crosscheck (the FMU)
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def built_fmu(tmp_path_factory):
    dest = tmp_path_factory.mktemp("dist")
    proc = run("build", "--dest", dest, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    fmu = dest / "Attitude.fmu"
    assert proc.stdout.strip().endswith("Attitude.fmu")
    return fmu


def test_build(built_fmu):
    assert built_fmu.is_file()
    with zipfile.ZipFile(built_fmu) as z:
        assert "modelDescription.xml" in z.namelist()


def test_validate(built_fmu):
    proc = run("validate", built_fmu)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "valid: no problems found" in proc.stdout
    assert "outputs" in proc.stdout and "q[1]" in proc.stdout


def test_validate_a_file_that_is_not_an_fmu(tmp_path):
    bogus = tmp_path / "bogus.fmu"
    bogus.write_text("not a zip")
    proc = run("validate", bogus)
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr + proc.stdout


@pytest.mark.parametrize("fmt", ["aem", "csv"])
def test_simulate_a_table(built_fmu, tmp_path, fmt):
    src = write_motion_aem(tmp_path / "m.aem")
    if fmt == "csv":  # the FMU's `table` parameter takes both formats
        from attitude_fmu.tables import write_table

        src = write_table(read_table(src), tmp_path / "m.csv")
    out = tmp_path / "res.csv"
    proc = run(
        "simulate",
        "--fmu",
        built_fmu,
        "--table",
        src,
        "--method",
        "hermite",
        "--stop",
        19.5,
        "--step",
        0.05,
        "--quiet",
        "-o",
        out,
    )
    assert proc.returncode == 0, proc.stderr
    header = out.read_text().splitlines()[0].split(",")
    assert header[0] == "time"
    assert set(header[1:]) == {
        "q[1]",
        "q[2]",
        "q[3]",
        "q[4]",
        "w[1]",
        "w[2]",
        "w[3]",
        "ambiguous",
        "extrapolating",
        "samples",
        "accepted",
        "rejected",
    }
    tab = read_table(out)
    qt, wt = truth(tab.t)
    assert np.max(angle_error(tab.q, qt)) < HERMITE_TOL
    assert np.max(np.abs(tab.w - wt)) < 20 * HERMITE_TOL
    assert not np.any(tab.columns["extrapolating"])
    # and the result plots
    assert run("plot", out, "-o", tmp_path / "res.png").returncode == 0


def test_simulate_streamed_inputs(built_fmu, tmp_path):
    from attitude_fmu.cli import write_result_csv
    from attitude_fmu.fmu_tools import sample_inputs

    tt = np.arange(0.0, 6.0 + 1e-9, 0.5)
    q, w = truth(tt)
    inputs = write_result_csv(sample_inputs(tt, q, w, ahead=1), tmp_path / "in.csv")
    out = tmp_path / "res.csv"
    proc = run(
        "simulate", "--fmu", built_fmu, "--inputs", inputs, "--stop", 5.0, "--step", 0.1, "--quiet", "-o", out
    )
    assert proc.returncode == 0, proc.stderr
    tab = read_table(out)
    assert np.max(angle_error(tab.q, truth(tab.t)[0])) < HERMITE_TOL


def test_simulate_a_malformed_table_is_one_line(built_fmu, tmp_path):
    src = write_motion_aem(tmp_path / "m.aem")
    text = src.read_text().replace("= QUATERNION/ANGVEL", "= QUATERNION/WHATEVER")
    src.write_text(text)
    proc = run(
        "simulate", "--fmu", built_fmu, "--table", src, "--stop", 1, "--step", 0.1, "-o", tmp_path / "r.csv"
    )
    line = next(i for i, ln in enumerate(text.splitlines(), 1) if "WHATEVER" in ln)
    assert_one_line_error(proc, f"line {line}", "ATTITUDE_TYPE")


def test_simulate_hermite_on_a_position_only_table_is_refused(built_fmu, tmp_path):
    src = write_motion_aem(tmp_path / "m.aem", rates=False)
    proc = run(
        "simulate",
        "--fmu",
        built_fmu,
        "--table",
        src,
        "--method",
        "hermite",
        "--stop",
        1,
        "--step",
        0.1,
        "-o",
        tmp_path / "r.csv",
    )
    assert_one_line_error(proc, "needs body rates")


def test_simulate_reports_a_refused_step(built_fmu, tmp_path):
    src = write_motion_aem(tmp_path / "m.aem")
    proc = run(
        "simulate",
        "--fmu",
        built_fmu,
        "--table",
        src,
        "--method",
        "propagate",
        "--param",
        "J[1,1]=-1",
        "--stop",
        1,
        "--step",
        0.1,
        "-o",
        tmp_path / "r.csv",
    )
    assert_one_line_error(proc, "refused a step")


def test_crosscheck(built_fmu, tmp_path):
    dest = tmp_path / "cc"
    proc = run("crosscheck", "--dest", dest, "--fmu", built_fmu)
    assert proc.returncode == 0, proc.stderr
    for name in ("Attitude.fmu", "Attitude_in.csv", "Attitude_ref.csv", "Attitude_ref.opt"):
        assert (dest / name).is_file(), name
    ref = read_table(dest / "Attitude_ref.csv")
    assert len(ref) > 10 and ref.w is not None
