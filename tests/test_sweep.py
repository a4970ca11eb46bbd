"""The sweep engine: dispersions against their distributions, specs refused with
key and line, a Dask sweep equal to the serial loop value for value, an external
scheduler, a worker killed mid-sweep, rerun and resume.

Runs are small (a few runs of a few ms) so the file stays fast on 2 cores.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")
stats = pytest.importorskip("scipy.stats")

from attitude_fmu import propagate, sweep  # noqa: E402
from attitude_fmu.sweep import dispersions as D  # noqa: E402
from attitude_fmu.sweep.dispersions import draw_run  # noqa: E402
from attitude_fmu.sweep.engine import run_chunk, run_one  # noqa: E402
from attitude_fmu.sweep.reductions import pointing_error, reduce  # noqa: E402
from attitude_fmu.sweep.results import read_result  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
#: Significance of the distribution tests (fixed seeds: a pass is reproducible).
ALPHA = 1e-3

LIBRARY_SPEC = """
[sweep]
runs = 12
seed = 7

[model]
kind = "library"
function = "propagate"
stop = 2.0
step = 0.25

[parameters]
J = [3.0, 2.5, 2.0]
"torque[3]" = 0.01

[dispersions.J]
kind = "inertia"
rel_std = 0.05
axes_std = 0.02

[dispersions.q0]
kind = "uniform-rotation"

[dispersions.w0]
kind = "noise"
std = [0.1, 0.1, 0.1]

[dispersions.method]
kind = "choice"
values = ["rk4", "rkmk4"]

[outputs]
target = [0.0, 0.0, 0.0, 1.0]

[outputs.reductions]
pointing_end = { of = "pointing", reduce = "final" }
rate_max = { of = "rate", reduce = "max" }
w3_rms = { of = "w[3]", reduce = "rms" }
"""


def _spec(tmp_path, text=LIBRARY_SPEC, name="lib.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


_DROP = ("worker", "seconds", "retries")  # where and how fast: not the run's result


def _same(v):
    """NaN as a value that compares equal to itself (floats otherwise exact)."""
    return "NaN" if isinstance(v, float) and v != v else v


def _rows(table):
    """Rows by run id, with only the columns that are the runs' results."""
    return {r["run"]: {k: _same(v) for k, v in r.items() if k not in _DROP} for r in table.to_pylist()}


def _serial(spec, ids):
    """The same runs done by a plain loop in this process."""
    out = {}
    for k in ids:
        row, _ = run_one(spec, k)
        out[k] = {n: _same(v) for n, v in row.items() if n not in _DROP}
    return out


# ---------------------------------------------------------------------------
# Dispersions against their distributions
# ---------------------------------------------------------------------------


def test_uniform_rotation_is_uniform_on_so3():
    # For the Haar measure the rotation angle has the CDF (theta - sin theta)/pi
    # and the image of any fixed axis is uniform on the sphere.
    qs = np.array([D.uniform_rotation(D.run_rng(11, k, "q0")) for k in range(4000)])
    assert np.allclose(np.linalg.norm(qs, axis=1), 1.0, atol=1e-15)
    theta = 2.0 * np.arccos(np.clip(np.abs(qs[:, 3]), 0.0, 1.0))
    p = stats.kstest(theta, lambda x: (x - np.sin(x)) / np.pi).pvalue
    assert p > ALPHA, p
    from attitude_fmu.quaternion import rotate

    z = rotate(qs, np.array([0.0, 0.0, 1.0]))  # cos(polar angle) is uniform on [-1, 1]
    assert stats.kstest(z[:, 2], stats.uniform(-1.0, 2.0).cdf).pvalue > ALPHA
    azimuth = np.arctan2(z[:, 1], z[:, 0])
    assert stats.kstest(azimuth, stats.uniform(-np.pi, 2 * np.pi).cdf).pvalue > ALPHA
    # and a biased sampler fails the same test (the test can fail)
    biased = qs.copy()
    biased[:, 3] *= 1.3
    biased /= np.linalg.norm(biased, axis=1, keepdims=True)
    theta_b = 2.0 * np.arccos(np.clip(np.abs(biased[:, 3]), 0.0, 1.0))
    assert stats.kstest(theta_b, lambda x: (x - np.sin(x)) / np.pi).pvalue < ALPHA


def test_small_rotation_angle_is_chi3_about_the_nominal():
    nominal = np.array([0.1, -0.2, 0.3, 0.9])
    nominal /= np.linalg.norm(nominal)
    sigma = 0.02
    qs = np.array([D.small_rotation(D.run_rng(3, k, "q0"), nominal, [sigma] * 3) for k in range(3000)])
    angle = pointing_error(qs, nominal)
    # an isotropic N(0, sigma^2 I) rotation vector has |d| / sigma ~ chi(3)
    assert stats.kstest(angle / sigma, stats.chi(3).cdf).pvalue > ALPHA
    # per-axis std: the body-axis components of q_nominal* (x) q
    from attitude_fmu.quaternion import as_rotvec, conjugate, multiply

    d = as_rotvec(multiply(conjugate(nominal), qs))
    for axis, s in enumerate([0.01, 0.02, 0.04]):
        q1 = np.array(
            [D.small_rotation(D.run_rng(5, k, "q0"), nominal, [0.01, 0.02, 0.04]) for k in range(2000)]
        )
        d = as_rotvec(multiply(conjugate(nominal), q1))
        assert stats.kstest(d[:, axis] / s, stats.norm.cdf).pvalue > ALPHA


def test_inertia_dispersion_stays_physical_and_centred():
    # A nominal close to the triangle limit and a wide dispersion: many raw draws
    # are not physical and must be drawn again.
    nominal = np.diag([1.0, 1.0, 1.9])
    Js = np.array(
        [D.inertia_dispersion(D.run_rng(1, k, "J"), nominal, rel_std=0.1, axes_std=0.3) for k in range(2000)]
    )
    ev = np.linalg.eigvalsh(Js)
    assert np.all(ev[:, 0] > 0.0)
    assert np.all(ev[:, 2] <= ev[:, 0] + ev[:, 1])
    assert np.allclose(Js, np.swapaxes(Js, 1, 2), atol=0.0)
    # without the triangle limit nearby, the moments are N(m, (rel_std m)^2)
    Js = np.array(
        [
            D.inertia_dispersion(D.run_rng(2, k, "J"), np.diag([3.0, 2.5, 2.0]), rel_std=0.02)
            for k in range(2000)
        ]
    )
    ev = np.linalg.eigvalsh(Js)
    for i, m in enumerate([2.0, 2.5, 3.0]):
        assert stats.kstest((ev[:, i] - m) / (0.02 * m), stats.norm.cdf).pvalue > ALPHA


def test_normal_uniform_choice_grid_lhs():
    specs = {
        "a": D.Dispersion("a", "normal", ("a",), {"mean": np.array([1.5]), "std": np.array([0.3])}),
        "b": D.Dispersion("b", "uniform", ("b",), {"low": np.array([-2.0]), "high": np.array([5.0])}),
        "c": D.Dispersion("c", "choice", ("c",), {"values": ["x", "y", "z"], "weights": [0.5, 0.3, 0.2]}),
        "g1": D.Dispersion("g1", "grid", ("g1",), {"values": [1, 2, 3]}),
        "g2": D.Dispersion("g2", "grid", ("g2",), {"values": [10.0, 20.0]}),
        "h": D.Dispersion("h", "lhs", ("h",), {"low": 0.0, "high": 4.0}),
    }
    n = 600
    draws = [D.draw_run(list(specs.values()), 9, k, n) for k in range(n)]
    a = np.array([d["a"] for d in draws])
    b = np.array([d["b"] for d in draws])
    assert stats.kstest((a - 1.5) / 0.3, stats.norm.cdf).pvalue > ALPHA
    assert stats.kstest(b, stats.uniform(-2.0, 7.0).cdf).pvalue > ALPHA
    counts = [sum(d["c"] == v for d in draws) for v in "xyz"]
    assert stats.chisquare(counts, [0.5 * n, 0.3 * n, 0.2 * n]).pvalue > ALPHA
    # full factorial, last key fastest, every point equally often
    assert [(d["g1"], d["g2"]) for d in draws[:6]] == [
        (1, 10.0),
        (1, 20.0),
        (2, 10.0),
        (2, 20.0),
        (3, 10.0),
        (3, 20.0),
    ]
    # Latin hypercube: exactly one run in each of the n strata
    h = np.array([d["h"] for d in draws])
    assert np.array_equal(np.sort(np.floor(h / 4.0 * n)), np.arange(n))


def test_draws_depend_on_seed_run_and_key_only():
    ds = [
        D.Dispersion("x", "normal", ("x",), {"mean": np.zeros(1), "std": np.ones(1)}),
        D.Dispersion("q0", "uniform-rotation", tuple(f"q0[{i}]" for i in range(1, 5)), {}),
    ]
    a = D.draw_run(ds, 5, 17, 100)
    b = D.draw_run(ds[::-1], 5, 17, 100)  # order of the dispersions does not matter
    c = D.draw_run(ds[1:], 5, 17, 100)  # nor does another dispersion
    assert a == b and {k: a[k] for k in c} == c
    assert D.draw_run(ds, 5, 18, 100) != a and D.draw_run(ds, 6, 17, 100) != a


def test_reductions_against_closed_forms():
    t = np.linspace(0.0, 2.0 * np.pi, 20001)
    y = np.sin(t)
    assert reduce(t, y, "rms") == pytest.approx(1.0 / np.sqrt(2.0), rel=1e-7)
    assert reduce(t, y, "mean") == pytest.approx(0.0, abs=1e-9)
    assert reduce(t, y, "max") == pytest.approx(1.0, abs=1e-7)
    assert reduce(t, y, "min", after=np.pi) == pytest.approx(-1.0, abs=1e-7)
    assert reduce(t, y, "final") == y[-1]
    # crossing of a line: exact by linear interpolation between samples
    tt = np.array([0.0, 1.0, 2.0, 3.0])
    assert reduce(tt, 10.0 - 3.0 * tt, "crossing", below=2.5) == pytest.approx(2.5)
    assert reduce(tt, tt, "crossing", above=0.25) == pytest.approx(0.25)
    assert np.isnan(reduce(tt, tt, "crossing", above=5.0))
    # pointing error: the angle of a known rotation, either sign
    q = np.array([[0.0, 0.0, np.sin(0.35), np.cos(0.35)], [0.0, 0.0, -np.sin(0.35), -np.cos(0.35)]])
    assert np.allclose(pointing_error(q, [0, 0, 0, 1]), 0.7, atol=1e-15)


# ---------------------------------------------------------------------------
# Bad specs: refused before any run, with the key and its line
# ---------------------------------------------------------------------------

BAD = [
    ("unknown variable", '[parameters]\n"J[1,1]" = 1.0\nbogus = 3\n', 3, "bogus", "unknown variable"),
    ("unknown group", '[dispersions.wx]\nkind = "noise"\nstd = 0.1\n', 1, "wx", "unknown variable"),
    ("bad distribution", '[dispersions.q0]\nkind = "gaussian"\n', 2, "kind", "unknown distribution"),
    (
        "missing field",
        '[dispersions."torque[1]"]\nkind = "normal"\nmean = 0.0\n',
        1,
        "torque[1]",
        "needs `std`",
    ),
    (
        "negative std",
        '[dispersions.w0]\nkind = "noise"\n\nstd = [0.1, -0.1, 0.1]\n',
        4,
        "std",
        "non-negative",
    ),
    (
        "non-physical inertia nominal",
        '[dispersions.J]\nkind = "inertia"\nnominal = [1.0, 1.0, 3.0]\nrel_std = 0.1\n',
        3,
        "nominal",
        "not physical",
    ),
    (
        "non-physical fixed inertia",
        '[parameters]\n"torque[1]" = 0.0\nJ = [1.0, 2.0, -1.0]\n',
        3,
        "J",
        "not physical",
    ),
    (
        "unknown reduction",
        "[outputs]\ntarget = [0, 0, 0, 1]\n[outputs.reductions]\n"
        'e = { of = "pointing", reduce = "median" }\n',
        4,
        "reduce",
        "unknown reduction",
    ),
    (
        "pointing without target",
        '[outputs.reductions]\ne = { of = "pointing", reduce = "final" }\n',
        2,
        "of",
        "needs [outputs] target",
    ),
    ("wrong type", "[parameters]\nmethod = 3\n", 2, "method", "string variable"),
]


@pytest.mark.parametrize("what, body, line, key, words", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_is_refused_with_key_and_line(tmp_path, what, body, line, key, words):
    head = '[sweep]\nruns = 2\n[model]\nkind = "library"\nstop = 1.0\nstep = 0.5\n'
    p = _spec(tmp_path, head + body)
    with pytest.raises(sweep.SpecError) as err:
        sweep.load_spec(p)
    msg = str(err.value)
    assert msg.startswith(f"{p}:{line + head.count(chr(10))}:"), msg
    assert key in msg and words in msg, msg


def test_bad_spec_from_the_command_line_runs_nothing(tmp_path):
    p = _spec(tmp_path, LIBRARY_SPEC.replace('kind = "choice"', 'kind = "pick"'))
    out = tmp_path / "r.parquet"
    proc = subprocess.run(
        [str(VENV_BIN / "attitude-fmu"), "sweep", str(p), "-o", str(out), "--workers", "0"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 1
    line = LIBRARY_SPEC.splitlines().index('kind = "pick"'.replace("pick", "choice")) + 1
    assert f"{p}:{line}: [dispersions.method] kind: unknown distribution 'pick'" in proc.stderr
    assert not out.exists() and not Path(str(out) + ".parts").exists()


# ---------------------------------------------------------------------------
# The engine
# ---------------------------------------------------------------------------


def test_library_runs_are_the_library():
    # A run of the library model is attitude_fmu.propagate with the run's values.
    spec = sweep.parse(textwrap.dedent(LIBRARY_SPEC))
    row, series = run_one(spec, 3, keep_series=("q[1]", "q[2]", "q[3]", "q[4]", "w[3]"))
    J = np.array([row[f"J[{i},{j}]"] for i in (1, 2, 3) for j in (1, 2, 3)]).reshape(3, 3)
    q0 = [row[f"q0[{i}]"] for i in range(1, 5)]
    w0 = [row[f"w0[{i}]"] for i in range(1, 4)]
    q, w = propagate(q0, w0, series["time"], inertia=J, torque=[0.0, 0.0, 0.01], method=row["method"])
    assert np.array_equal(series["q[4]"], q[:, 3]) and np.array_equal(series["w[3]"], w[:, 2])
    assert row["pointing_end"] == pointing_error(q[-1:], [0, 0, 0, 1])[0]
    assert row["w3_rms"] == reduce(series["time"], w[:, 2], "rms")


def test_local_cluster_equals_serial_loop(tmp_path):
    spec = sweep.load_spec(_spec(tmp_path))
    res = sweep.run_sweep(spec, workers=2, output=tmp_path / "r.parquet", progress=False, chunk=2)
    got = _rows(res.table)
    assert sorted(got) == list(range(spec.runs))
    assert got == _serial(spec, range(spec.runs))  # value for value
    assert {r["status"] for r in got.values()} == {"ok"}
    assert len({r["worker"] for r in res.table.to_pylist()}) == 2  # both workers ran some
    table, meta = read_result(tmp_path / "r.parquet")
    assert _rows(table) == got and meta["fingerprint"] == spec.fingerprint()
    assert res.summary["status"]["ok"] == spec.runs
    d = res.summary["reductions"]["rate_max"]
    v = np.array([r["rate_max"] for r in got.values()])
    assert d["mean"] == pytest.approx(v.mean()) and d["p99"] == pytest.approx(np.percentile(v, 99))


# A worker whose heartbeat fails while the cluster closes (a race of Dask's own
# teardown, dask/distributed#7105) logs an error with a traceback. The race cannot
# be timed from outside, so the script makes one worker's heartbeat fail: first
# while the sweep could still be running (it must be heard), then after the
# engine's teardown step (it must not).
_HEARTBEAT_SCRIPT = """
import sys
from distributed import Client
from attitude_fmu.sweep.engine import _local_cluster, _quiet_teardown

async def heartbeat_fails(dask_worker):
    async def refused(**kwargs):
        raise OSError("heartbeat refused by the test")
    dask_worker.scheduler.heartbeat_worker = refused
    try:
        await dask_worker.heartbeat()
    finally:
        del dask_worker.scheduler.heartbeat_worker

if __name__ == "__main__":  # the nannies start their workers by spawning
    cluster = _local_cluster(1)
    client = Client(cluster)
    client.run(heartbeat_fails)
    print("-- teardown --", file=sys.stderr, flush=True)
    _quiet_teardown(client)
    client.run(heartbeat_fails)
    client.close()
    cluster.close()
"""


def test_the_teardown_of_the_local_cluster_prints_no_heartbeat_race(tmp_path):
    script = tmp_path / "heartbeat.py"
    script.write_text(_HEARTBEAT_SCRIPT, encoding="utf-8")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    running, teardown = proc.stderr.split("-- teardown --")
    assert "Failed to communicate with scheduler during heartbeat" in running  # heard while running
    assert "heartbeat refused by the test" in running
    assert "Traceback" not in teardown and "ERROR" not in teardown, teardown


def test_guided_chunks_on_workers_equal_the_serial_loop(tmp_path):
    # no chunk size: chunks of one run first, then sized from the run times
    from attitude_fmu.sweep.engine import CHUNK_SECONDS, MAX_CHUNK, _guided_size

    spec = sweep.load_spec(_spec(tmp_path, LIBRARY_SPEC.replace("runs = 12", "runs = 40")))
    res = sweep.run_sweep(spec, workers=2, output=tmp_path / "r.parquet", progress=False)
    got = _rows(res.table)
    assert sorted(got) == list(range(spec.runs)) and got == _serial(spec, range(spec.runs))
    assert _guided_size(100, 2, []) == 1  # nothing timed yet
    assert _guided_size(10_000, 2, [CHUNK_SECONDS / 10] * 5) == 10  # by time
    assert _guided_size(40, 2, [1e-4] * 5) == 5  # a quarter of the rest per worker
    assert _guided_size(10**9, 2, [1e-9]) == MAX_CHUNK
    assert _guided_size(3, 4, [1e-4]) == 1


def test_rerun_reproduces_runs_bit_for_bit_and_resume_skips_finished(tmp_path):
    spec = sweep.load_spec(_spec(tmp_path))
    out = tmp_path / "r.parquet"
    full = _rows(sweep.run_sweep(spec, workers=0, progress=False).table)
    # a sweep stopped after two chunks: their parts are on disk, nothing else
    from attitude_fmu.sweep.results import ResultStore

    store = ResultStore(out, spec)
    for ids in ([0, 1, 2], [5, 6]):
        store.add(*run_chunk(spec, ids))
    res = sweep.run_sweep(spec, workers=2, output=out, progress=False, chunk=3)
    assert res.skipped == [0, 1, 2, 5, 6] and res.ran == [3, 4, 7, 8, 9, 10, 11]
    assert _rows(res.table) == full and not Path(str(out) + ".parts").exists()
    # resuming a finished sweep runs nothing
    again = sweep.run_sweep(spec, workers=0, output=out, progress=False)
    assert again.ran == [] and _rows(again.table) == full
    # --rerun from the command line, on one worker: the same rows, bit for bit
    proc = subprocess.run(
        [
            str(VENV_BIN / "attitude-fmu"),
            "sweep",
            str(tmp_path / "lib.toml"),
            "-o",
            str(out),
            "--rerun",
            "4,9-10",
            "--workers",
            "1",
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "run 9: ok, pointing_end = " in proc.stdout
    table, _ = read_result(out)
    rows = table.to_pylist()
    assert sorted(r["run"] for r in rows) == list(range(spec.runs))
    assert _rows(table) == full
    # another spec into the same output is refused
    other = sweep.load_spec(_spec(tmp_path, LIBRARY_SPEC.replace("seed = 7", "seed = 8"), "b.toml"))
    with pytest.raises(ValueError, match="another spec"):
        sweep.run_sweep(other, workers=0, output=out, progress=False)


def test_a_failing_run_has_its_status_and_message(tmp_path):
    text = LIBRARY_SPEC.replace('values = ["rk4", "rkmk4"]', 'values = ["rk4", "euler"]')
    spec = sweep.load_spec(_spec(tmp_path, text))
    res = sweep.run_sweep(spec, workers=0, progress=False)
    rows = res.table.to_pylist()
    bad = [r for r in rows if r["method"] == "euler"]
    assert bad and all(
        r["status"] == "error" and "Unknown `method` 'euler'" in r["message"] and np.isnan(r["rate_max"])
        for r in bad
    )
    assert all(r["status"] == "ok" for r in rows if r["method"] == "rk4")
    assert res.summary["status"]["error"] == len(bad)


# ---------------------------------------------------------------------------
# A real scheduler and two workers; one of them killed mid-sweep
# ---------------------------------------------------------------------------


@pytest.fixture
def cluster(tmp_path, request):
    """A `dask scheduler` and two `dask worker` processes on 127.0.0.1, random ports.

    Parametrized indirectly with the scheduler's ``allowed-failures`` (default 3).
    """
    sched_file = tmp_path / "scheduler.json"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    allowed = getattr(request, "param", None)
    sched_env = (
        dict(env)
        if allowed is None
        else dict(env, DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES=str(allowed))
    )
    procs = [
        subprocess.Popen(
            [
                str(VENV_BIN / "dask"),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            stdout=subprocess.DEVNULL,
            stderr=open(tmp_path / "scheduler.log", "w"),
            env=sched_env,
        )
    ]
    try:
        address = _scheduler_address(sched_file, procs[0], tmp_path / "scheduler.log")
        for i in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        str(VENV_BIN / "dask"),
                        "worker",
                        address,
                        "--nthreads",
                        "1",
                        "--no-nanny",
                        "--host",
                        "127.0.0.1",
                        "--no-dashboard",
                        "--name",
                        f"w{i}",
                    ],
                    stdout=subprocess.DEVNULL,
                    stderr=open(tmp_path / f"worker{i}.log", "w"),
                    env=env,
                    cwd=str(tmp_path),
                )
            )
        from distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=60)
        yield address, procs[1:]
    finally:  # also when the setup failed: no scheduler or worker outlives the test
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def _scheduler_address(sched_file, proc, log, timeout=60.0):
    """The address in the scheduler file, once the scheduler has written it whole.

    (The file exists, empty or partly written, before it holds the address.)
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the scheduler exited ({proc.returncode}): {log.read_text()[-2000:]}")
        try:
            return json.loads(sched_file.read_text())["address"]
        except (OSError, ValueError, KeyError):
            time.sleep(0.1)
    pytest.fail(f"no scheduler address in {timeout} s: {log.read_text()[-2000:]}")


def test_external_scheduler_gives_the_same_results(tmp_path, cluster):
    address, _ = cluster
    spec = sweep.load_spec(_spec(tmp_path))
    out = tmp_path / "r.parquet"
    proc = subprocess.run(
        [
            str(VENV_BIN / "attitude-fmu"),
            "sweep",
            str(tmp_path / "lib.toml"),
            "--scheduler",
            address,
            "-o",
            str(out),
            "--chunk",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "Dask dashboard:" in proc.stderr and "12 runs: ok 12" in proc.stdout
    table, _ = read_result(out)
    assert _rows(table) == _serial(spec, range(spec.runs))


# runs of ~50 ms (a fine integration step) in chunks of 2: the kill lands mid-chunk
KILL_SPEC = (
    LIBRARY_SPEC.replace("runs = 12", "runs = 40")
    .replace("stop = 2.0", "stop = 20.0")
    .replace('values = ["rk4", "rkmk4"]', 'values = ["rk4"]')
)


def _sweep_and_kill(tmp_path, address, worker):
    """Start the sweep of KILL_SPEC on ``address``, SIGKILL ``worker`` after 3 chunks."""
    spec_path = _spec(tmp_path, KILL_SPEC)
    out = tmp_path / "r.parquet"
    parts = Path(str(out) + ".parts")
    proc = subprocess.Popen(
        [
            str(VENV_BIN / "attitude-fmu"),
            "sweep",
            str(spec_path),
            "--scheduler",
            address,
            "-o",
            str(out),
            "--chunk",
            "2",
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(parts.glob("*.rows.parquet"))) < 3:
        time.sleep(0.02)
    assert proc.poll() is None, "the sweep ended before the kill"
    os.kill(worker.pid, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    return sweep.load_spec(spec_path), spec_path, out, stdout


def test_worker_killed_mid_sweep_loses_and_duplicates_no_run(tmp_path, cluster):
    address, workers = cluster
    spec, _, out, _ = _sweep_and_kill(tmp_path, address, workers[0])
    table, _ = read_result(out)
    runs = table.column("run").to_pylist()
    assert sorted(runs) == list(range(spec.runs))  # every run exactly once
    assert set(table.column("status").to_pylist()) == {"ok"}
    assert _rows(table) == _serial(spec, range(spec.runs))
    assert max(table.column("retries").to_pylist()) >= 1  # the lost chunk was run again


# ---------------------------------------------------------------------------
# The FMU model (run by the command line in subprocesses: a Python host of a
# pythonfmu FMU must end through os._exit, see docs/fmu.md)
# ---------------------------------------------------------------------------

FMU_SPEC = """
[sweep]
runs = 8
seed = 3

[model]
kind = "fmu"
fmu = "{fmu}"
stop = 1.0
step = 0.05

[parameters]
J = [3.0, 2.5, 2.0]
"torque[3]" = 0.01

[dispersions.method]
kind = "choice"
values = ["propagate", "nonsense"]

[dispersions.J]
kind = "inertia"
rel_std = 0.05

[dispersions.q0]
kind = "uniform-rotation"

[dispersions.w0]
kind = "noise"
std = [0.1, 0.1, 0.1]

[dispersions.torque]
kind = "noise"
std = [0.02, 0.02, 0.02]
interval = 0.25

[outputs]
target = [0.0, 0.0, 0.0, 1.0]
timeseries = ["q[1]", "q[2]", "q[3]", "q[4]", "w[1]", "w[2]", "w[3]"]

[outputs.reductions]
pointing_end = {{ of = "pointing", reduce = "final" }}
rate_max = {{ of = "rate", reduce = "max" }}
"""


@pytest.fixture(scope="module")
def attitude_fmu(tmp_path_factory):
    from attitude_fmu.fmu_tools import build_fmu

    return build_fmu(tmp_path_factory.mktemp("fmu"))


def test_fmu_sweep_on_workers_equals_serial_and_the_library(tmp_path, attitude_fmu):
    spec_path = _spec(tmp_path, FMU_SPEC.format(fmu=attitude_fmu), "fmu.toml")
    spec = sweep.load_spec(spec_path)  # reads the model description only: no FMU loaded here
    outs = {}
    for workers in ("0", "2"):
        out = tmp_path / f"w{workers}.parquet"
        proc = subprocess.run(
            [
                str(VENV_BIN / "attitude-fmu"),
                "sweep",
                str(spec_path),
                "-o",
                str(out),
                "--workers",
                workers,
                "--chunk",
                "2",
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, proc.stderr
        assert "corrupted" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
        outs[workers] = out
    serial, _ = read_result(outs["0"])
    dask, _ = read_result(outs["2"])
    assert _rows(serial) == _rows(dask)  # value for value, one FMU instance reset between runs
    rows = dask.to_pylist()
    assert sorted(r["run"] for r in rows) == list(range(8))
    # the refused initialization is a discarded run with the FMU's own message; the
    # instance is reset and the next run on that worker is fine
    for r in rows:
        if r["method"] == "nonsense":
            assert r["status"] == "discarded" and "Unknown `method` 'nonsense'" in r["message"]
        else:
            assert r["status"] == "ok"
    assert {r["status"] for r in rows} == {"ok", "discarded"}
    # Attitude.fmu in `propagate` integrates what attitude_fmu.propagate integrates
    from attitude_fmu.sweep.results import read_timeseries

    ts = read_timeseries(outs["2"]).to_pydict()
    run = np.asarray(ts["run"])
    for r in (r for r in rows if r["status"] == "ok"):
        sel = run == r["run"]
        t = np.asarray(ts["time"])[sel]
        J = np.array([r[f"J[{i},{j}]"] for i in (1, 2, 3) for j in (1, 2, 3)]).reshape(3, 3)
        held = draw_run(spec.dispersions, spec.seed, r["run"], spec.runs)
        tau = np.stack([held[f"torque[{i}]"].values for i in (1, 2, 3)], axis=-1)
        assert np.allclose(
            np.sqrt(np.mean(tau**2, axis=0)), [r[f"torque[{i}].rms"] for i in (1, 2, 3)], rtol=1e-15, atol=0
        )
        q, w = propagate(
            [r[f"q0[{i}]"] for i in range(1, 5)],
            [r[f"w0[{i}]"] for i in range(1, 4)],
            t,
            inertia=J,
            torque=(0.25 * np.arange(len(tau)), tau),
        )
        qf = np.stack([np.asarray(ts[f"q[{i}]"])[sel] for i in range(1, 5)], axis=-1)
        wf = np.stack([np.asarray(ts[f"w[{i}]"])[sel] for i in range(1, 4)], axis=-1)
        # same integrator, same steps: agreement to rounding (1e-12 rad over 20 steps)
        angle = [pointing_error(qf[i : i + 1], q[i])[0] for i in range(t.size)]
        assert np.max(angle) < 1e-12
        assert np.max(np.abs(wf - w)) < 1e-12
        assert r["pointing_end"] == pytest.approx(pointing_error(q[-1:], [0, 0, 0, 1])[0], abs=1e-12)


def test_closed_loop_sweep_on_workers_equals_serial(tmp_path, attitude_fmu):
    pytest.importorskip("attitude_fmu.cosim")
    from attitude_fmu.cosim import build_controller_fmu

    controller = build_controller_fmu(tmp_path / "ctrl")
    text = (ROOT / "examples" / "sweep" / "closed_loop.toml").read_text(encoding="utf-8")
    text = (
        text.replace("runs = 1000", "runs = 4")
        .replace("stop = 30.0", "stop = 3.0")
        .replace('"../../dist/Attitude.fmu"', json.dumps(str(attitude_fmu)))
        .replace('"../../dist/Controller.fmu"', json.dumps(str(controller)))
        .replace("after = 20.0", "after = 2.0")
    )
    spec_path = _spec(tmp_path, text, "loop.toml")
    tables = {}
    for workers in ("0", "2"):
        out = tmp_path / f"w{workers}.parquet"
        proc = subprocess.run(
            [
                str(VENV_BIN / "attitude-fmu"),
                "sweep",
                str(spec_path),
                "-o",
                str(out),
                "--workers",
                workers,
                "--chunk",
                "2",
                "--quiet",
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert proc.returncode == 0, proc.stderr
        tables[workers], _ = read_result(out)
    assert _rows(tables["0"]) == _rows(tables["2"])
    rows = tables["2"].to_pylist()
    assert [r["status"] for r in rows] == ["ok"] * 4
    target = [0.0, 0.0, 0.25881904510252074, 0.9659258262890683]
    for r in rows:  # the controller turns every body towards the target
        start = pointing_error(np.array([[r[f"plant.q0[{i}]"] for i in range(1, 5)]]), target)[0]
        assert r["pointing_30s"] < start


def test_plot_of_a_sweep_result(tmp_path):
    pytest.importorskip("matplotlib")
    spec = sweep.load_spec(_spec(tmp_path, LIBRARY_SPEC.replace('"rkmk4"]', '"euler"]')))
    out = tmp_path / "r.parquet"
    sweep.run_sweep(spec, workers=0, output=out, progress=False)
    png = tmp_path / "r.png"
    proc = subprocess.run(
        [str(VENV_BIN / "attitude-fmu"), "plot", str(out), "-o", str(png), "--size", "900x600"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    from matplotlib.image import imread

    assert imread(png).shape[:2] == (600, 900)


@pytest.mark.parametrize("cluster", [0], indirect=True)
def test_chunk_no_worker_could_finish_is_lost_then_resumed(tmp_path, cluster):
    # allowed-failures = 0: the chunks of the killed worker fail (KilledWorker)
    address, workers = cluster
    spec, spec_path, out, stdout = _sweep_and_kill(tmp_path, address, workers[0])
    table, _ = read_result(out)
    rows = table.to_pylist()
    assert sorted(r["run"] for r in rows) == list(range(spec.runs))
    lost = [r for r in rows if r["status"] == "lost"]
    assert lost and all("KilledWorker" in r["message"] for r in lost)
    assert f"lost {len(lost)}" in stdout
    # the same spec and output again: only the lost runs run, on the worker left
    proc = subprocess.run(
        [
            str(VENV_BIN / "attitude-fmu"),
            "sweep",
            str(spec_path),
            "--scheduler",
            address,
            "-o",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert f"({len(lost)} run now, {spec.runs - len(lost)} already finished)" in proc.stdout
    table, _ = read_result(out)
    assert _rows(table) == _serial(spec, range(spec.runs))


def test_interpolate_model_is_the_library_over_a_grid_of_methods(tmp_path):
    from attitude_fmu import interpolate
    from attitude_fmu.fmu_tools import spin_coning
    from attitude_fmu.tables import AttitudeTable, write_table

    t = np.arange(0.0, 4.01, 0.5)
    q, w = spin_coning(t)
    # rates 5 % off the attitudes: the default (two-sided) base is exact on spin_coning
    # itself at every degree, so the degrees would give the same values
    w = 1.05 * w
    write_table(AttitudeTable(t, q, w), tmp_path / "samples.csv")
    spec = sweep.load_spec(
        _spec(
            tmp_path,
            """
        [model]
        kind = "library"
        function = "interpolate"
        stop = 4.0
        step = 0.1
        [parameters]
        table = "samples.csv"
        [dispersions.method]
        kind = "grid"
        values = ["linear", "hermite", "polynomial"]
        [dispersions.degree]
        kind = "grid"
        values = [3, 5]
        [outputs]
        target = [0.0, 0.0, 0.0, 1.0]
        [outputs.reductions]
        p_end = { of = "pointing", reduce = "final" }
        w1_max = { of = "w[1]", reduce = "max" }
        p_mid = { of = "pointing", reduce = "final", before = 1.25 }
        """,
            "itp.toml",
        )
    )
    assert spec.runs == 6  # the full factorial
    res = sweep.run_sweep(spec, workers=0, progress=False)
    rows = res.table.to_pylist()
    p = {(r["method"], r["degree"]): r["p_mid"] for r in rows}  # at t = 1.2, between samples
    assert p["polynomial", 3] != p["polynomial", 5]  # the degree reaches the model
    assert [(r["method"], r["degree"]) for r in rows] == [
        ("linear", 3),
        ("linear", 5),
        ("hermite", 3),
        ("hermite", 5),
        ("polynomial", 3),
        ("polynomial", 5),
    ]
    tq = np.linspace(0.0, 4.0, 41)
    for r in rows:
        assert r["status"] == "ok", r["message"]
        opts = {"degree": r["degree"]} if r["method"] == "polynomial" else {}
        qi, wi = interpolate(t, q, tq, w=w, method=r["method"], extrapolate=True, **opts)
        assert r["p_end"] == pointing_error(qi[-1:], [0, 0, 0, 1])[0]
        assert r["w1_max"] == np.max(wi[:, 0])
        assert r["p_mid"] == pointing_error(qi[12:13], [0, 0, 0, 1])[0]


def test_held_torque_noise_is_the_library_with_torque_samples(tmp_path):
    text = (
        LIBRARY_SPEC.replace('"torque[3]" = 0.01', '"torque[3]" = 0.01\n')
        + """
[dispersions.torque]
kind = "noise"
std = [0.003, 0.002, 0.001]
interval = 0.5
"""
    )
    spec = sweep.load_spec(_spec(tmp_path, text))
    assert spec.dispersed[-3:] == ("torque[1].rms", "torque[2].rms", "torque[3].rms")
    row, series = run_one(spec, 5, keep_series=("q[1]", "q[2]", "q[3]", "q[4]"))
    held = draw_run(spec.dispersions, spec.seed, 5, spec.runs)
    tau = np.stack([held[f"torque[{i}]"].values for i in (1, 2, 3)], axis=-1)
    assert tau.shape == (5, 3)  # t = 0, 0.5, .., 2.0
    J = np.array([row[f"J[{i},{j}]"] for i in (1, 2, 3) for j in (1, 2, 3)]).reshape(3, 3)
    q, _ = propagate(
        [row[f"q0[{i}]"] for i in range(1, 5)],
        [row[f"w0[{i}]"] for i in range(1, 4)],
        series["time"],
        inertia=J,
        torque=(0.5 * np.arange(5), tau),
        method=row["method"],
    )
    assert np.array_equal(series["q[2]"], q[:, 1])
    assert row["torque[2].rms"] == pytest.approx(np.sqrt(np.mean(tau[:, 1] ** 2)), rel=1e-15)
    # the sequence is N(mean, std^2) per axis, mean from [parameters] (0, 0, 0.01)
    seqs = np.array(
        [
            [draw_run(spec.dispersions, spec.seed, k, spec.runs)[f"torque[{i}]"].values for i in (1, 2, 3)]
            for k in range(400)
        ]
    )  # (run, axis, interval)
    for axis, (m, s) in enumerate([(0.0, 0.003), (0.0, 0.002), (0.01, 0.001)]):
        z = (seqs[:, axis].ravel() - m) / s
        assert stats.kstest(z, stats.norm.cdf).pvalue > ALPHA
    # a sequence needs an input: w0 is an initial value
    bad = text.replace(
        '[dispersions.w0]\nkind = "noise"\n', '[dispersions.w0]\nkind = "noise"\ninterval = 0.5\n'
    )
    with pytest.raises(
        sweep.SpecError, match=r"\[dispersions.w0\] interval: a noise sequence needs an input"
    ):
        sweep.load_spec(_spec(tmp_path, bad, "bad.toml"))
