"""Benchmark of the sweep engine: runs per second against a plain serial loop, and scaling.

For the library model (``propagate``) and the FMU model (``Attitude.fmu`` in
``propagate``), in the same run:

* the serial loop: the same runs in this process (``run_one(spec, k)`` for
  each ``k``, no engine, no Parquet);
* the engine on a local Dask cluster of 1 .. all cores (the engine's own
  cluster, started and warmed before: start-up, FMU extraction and the
  client's first sweep, which imports pyarrow, not counted; the sweep is
  sent to its scheduler);
* the anchor: a pure-Python busy loop as long as one run of the model, put
  in place of the model (``run_chunk`` of the engine runs it instead of the
  model, everything else is the engine: chunks, rows, Parquet parts, the
  scheduler query), serially and on the same clusters. Its scaling is what
  the machine gives any single-threaded Python task with the scheduler and
  the client on the same cores; the model's scaling is also given relative
  to it;
* the engine in this process (``workers=0``), once.

The measurements are interleaved (serial, 1, 2, ... workers, the anchor
after each, then the other way round) and repeated; every ratio is taken
within one repetition and the table gives their medians. The CPU time of
this process and its workers, and of the whole machine, is read around each
measurement: the cores the neighbours used meanwhile (``others``) and the
CPU seconds a run costs in the workers (if they grew with the number of
workers, the workers would be doing more work, not waiting for the cores).

    .venv/bin/python bench/sweep.py                  # library and FMU, runs of 0.2 to 0.5 s
    .venv/bin/python bench/sweep.py --quick          # a smoke run

This process loads the FMU (the serial loop of the FMU model), so it ends
through ``exit_now`` (pythonfmu's exit-time crash, docs/fmu.md).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SPEC = """
[sweep]
runs = {runs}
seed = 1

[model]
{model}
stop = {stop}
step = 0.1

[parameters]
J = [3.0, 2.5, 2.0]
"torque[3]" = 0.001
{method}

[dispersions.J]
kind = "inertia"
rel_std = 0.05

[dispersions.q0]
kind = "uniform-rotation"

[dispersions.w0]
kind = "noise"
std = [0.05, 0.05, 0.05]

[outputs]
target = [0.0, 0.0, 0.0, 1.0]

[outputs.reductions]
pointing_end = {{ of = "pointing", reduce = "final" }}
rate_max = {{ of = "rate", reduce = "max" }}
"""


def _spec(tmp, name, model, method, runs, stop):
    from attitude_fmu import sweep

    p = Path(tmp) / f"{name}.toml"
    p.write_text(SPEC.format(runs=runs, model=model, stop=stop, method=method), encoding="utf-8")
    return sweep.load_spec(p)


# ---------------------------------------------------------------------------
# The anchor: a busy loop in place of the model
# ---------------------------------------------------------------------------


def _spin(n):
    x = 0
    for i in range(n):
        x += i * i
    return x


class _Busy:
    """A model whose run is ``_spin(n)``: pure Python, no numpy, no FMI."""

    def __init__(self, n):
        self.n = n

    def run(self, values, start, stop, step):
        import numpy as np

        _spin(self.n)
        t = np.array([start, stop])
        out = {"time": t}
        out.update({f"q[{i}]": np.array([0.0, 0.0]) for i in range(1, 4)})
        out["q[4]"] = np.array([1.0, 1.0])
        out.update({f"w[{i}]": np.array([0.0, 0.0]) for i in range(1, 4)})
        return out


def _busy_chunk_of(n):
    def busy_chunk(spec, ids):  # pickled by value (defined in __main__)
        from attitude_fmu.sweep.engine import run_one

        model = _Busy(n)
        rows = [run_one(spec, k, model)[0] for k in ids]
        return rows, []

    return busy_chunk


@contextlib.contextmanager
def _busy_engine(n):
    """The engine with the anchor's busy loop in place of the model."""
    from attitude_fmu.sweep import engine

    saved = engine.run_chunk
    engine.run_chunk = _busy_chunk_of(n)
    try:
        yield
    finally:
        engine.run_chunk = saved


def _calibrate(seconds):
    """``n`` such that ``_spin(n)`` takes about ``seconds`` here (the faster of three)."""
    n = 100_000
    best = min(_timed(_spin, n) for _ in range(3))
    return max(1, int(n * seconds / best))


def _timed(f, *a):
    t0 = time.perf_counter()
    f(*a)
    return time.perf_counter() - t0


# ---------------------------------------------------------------------------
# CPU accounting
# ---------------------------------------------------------------------------


def _cpu_ours():
    """CPU seconds of this process and all its descendants (nannies, workers)."""
    import psutil

    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for p in me.children(recursive=True):
        with contextlib.suppress(psutil.Error):
            total += sum(p.cpu_times()[:2])
    return total


def _cpu_machine():
    import psutil

    c = psutil.cpu_times()
    return c.user + c.nice + c.system + c.irq + c.softirq


def _cpu_workers(client):
    """CPU seconds of each worker process of ``client``'s cluster."""

    def cpu():
        import psutil

        return sum(psutil.Process().cpu_times()[:2])

    return sum(client.run(cpu).values())


def _schedstat():
    """This process's threads: {thread id: (ns on a core, ns runnable waiting for a core)}."""
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/schedstat") as f:
                on, wait = f.read().split()[:2]
        except OSError:  # the thread ended
            continue
        out[int(tid)] = (int(on), int(wait))
    return out


def _busiest_wait(before, after):
    """Seconds the busiest thread (most time on a core in between) waited for a core."""
    deltas = [(after[t][0] - before.get(t, (0, 0))[0], after[t][1] - before.get(t, (0, 0))[1]) for t in after]
    return max(deltas)[1] * 1e-9 if deltas else 0.0


def _measure(f, runs, client=None):
    """Run ``f()``: its wall time, the cores it and the neighbours used, CPU per run in workers,
    and the time the thread(s) running the model waited for a core (runnable, not running)."""
    if client is not None:
        w0, s0 = _cpu_workers(client), client.run(_schedstat)
    else:
        s0 = _schedstat()
    o0, m0, t0 = _cpu_ours(), _cpu_machine(), time.perf_counter()
    inside = f()
    dt = time.perf_counter() - t0
    o1, m1 = _cpu_ours(), _cpu_machine()
    if client is not None:
        per_run = (_cpu_workers(client) - w0) / runs
        s1 = client.run(_schedstat)
        wait = statistics.mean(_busiest_wait(s0[a], s1[a]) for a in s1)  # the workers run side by side
    else:
        per_run = (o1 - o0) / runs
        wait = _busiest_wait(s0, _schedstat())
    return {
        "t": dt,
        "ours": (o1 - o0) / dt,
        "others": max(0.0, (m1 - m0) - (o1 - o0)) / dt,
        "cpu_per_run": per_run,
        "inside": inside,
        "wait": wait,
        "t_own": dt - wait,  # the wall time less the waits for a core
    }


# ---------------------------------------------------------------------------
# The measurements
# ---------------------------------------------------------------------------


def _serial(spec, model):
    from attitude_fmu.sweep.engine import run_one

    def loop():
        for k in range(spec.runs):
            run_one(spec, k, model)
        return None

    return loop


def _on_cluster(spec, cluster, tmp):
    from attitude_fmu.sweep.engine import run_sweep

    def sweep():
        out = Path(tmp) / f"out-{time.monotonic_ns()}.parquet"
        res = run_sweep(spec, scheduler=cluster.scheduler_address, output=out, progress=False)
        assert res.summary["status"]["ok"] == spec.runs, res.summary
        return float(sum(res.table.column("seconds").to_pylist()))  # in model.run, all workers

    return sweep


def _bench_model(name, spec, cores, repeats, tmp):
    from distributed import Client

    from attitude_fmu.sweep.engine import _local_cluster, run_chunk, run_one, run_sweep
    from attitude_fmu.sweep.models import get_model

    model = get_model(spec)
    run_one(spec, 0, model)  # warm: imports, extraction, first instance
    per_run = min(_timed(run_one, spec, k, model) for k in range(3))
    n_spin = _calibrate(per_run)
    busy = _Busy(n_spin)
    clusters = {}
    try:
        for w in range(1, cores + 1):
            cluster = _local_cluster(w)
            client = Client(cluster)
            client.gather(  # warm every worker: imports, the model
                [
                    client.submit(run_chunk, spec, [0], pure=False, workers=[a])
                    for a in client.scheduler_info()["workers"]
                ]
            )
            clusters[w] = (cluster, client)
            # and the engine's first sweep in this process (pyarrow's import, the first Parquet part)
            one = spec.with_runs(1)
            run_sweep(
                one,
                scheduler=cluster.scheduler_address,
                output=Path(tmp) / f"warm-{spec.fingerprint()}-{w}.parquet",
                progress=False,
            )
        got = []  # one dict per repetition: config -> measurement
        for r in range(repeats):
            order = ["serial", *range(1, cores + 1)]
            if r % 2:
                order.reverse()
            rep = {}
            for c in order:
                if c == "serial":
                    rep["serial"] = _measure(_serial(spec, model), spec.runs)
                    rep["anchor serial"] = _measure(_serial(spec, busy), spec.runs)
                else:
                    cluster, client = clusters[c]
                    rep[c] = _measure(_on_cluster(spec, cluster, tmp), spec.runs, client)
                    with _busy_engine(n_spin):
                        rep[f"anchor {c}"] = _measure(_on_cluster(spec, cluster, tmp), spec.runs, client)
            got.append(rep)
            print(f"#   {name}, repetition {r + 1}: " + _raw(rep, cores), flush=True)
    finally:
        _quiet()
        for cluster, client in clusters.values():
            client.close()
            cluster.close()
    out = Path(tmp) / f"out-0-{time.monotonic_ns()}.parquet"
    t0 = time.perf_counter()
    run_sweep(spec, workers=0, output=out, progress=False)
    t_inproc = time.perf_counter() - t0
    return got, t_inproc, per_run


def _quiet():
    """Dask's INFO messages off (a closing LocalCluster gives its loggers their levels back)."""
    import logging

    for name in list(logging.root.manager.loggerDict):
        if name.startswith("distributed"):
            logging.getLogger(name).setLevel(logging.ERROR)


def _raw(rep, cores):
    cells = []
    for c in ("serial", *range(1, cores + 1)):
        m, a = rep[c], rep["anchor serial" if c == "serial" else f"anchor {c}"]
        label = c if c == "serial" else f"{c}w"
        cells.append(
            f"{label} {m['t']:.2f} s, {m['wait']:.2f} s waiting for a core (anchor {a['t']:.2f} s, "
            f"{a['wait']:.2f} s; ours {m['ours']:.2f}, others {m['others']:.2f} cores)"
        )
    return "; ".join(cells)


def _med(xs):
    return statistics.median(xs)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=None, help="runs per measurement")
    ap.add_argument("--stop", type=float, default=None, help="simulated s per run")
    ap.add_argument("--repeats", type=int, default=None, help="repetitions of the interleaved measurements")
    ap.add_argument("--quick", action="store_true", help="a smoke run (few, short runs)")
    ap.add_argument("--models", default="library,fmu")
    args = ap.parse_args(argv)
    cores = max(1, len(os.sched_getaffinity(0)))
    runs = args.runs or (4 * cores if args.quick else 8 * cores)
    repeats = args.repeats or (1 if args.quick else 3)
    stop = args.stop or (5.0 if args.quick else None)
    fmu = ROOT / "dist" / "Attitude.fmu"
    models = {
        "library": ('kind = "library"\nfunction = "propagate"', 'method = "rkmk4"', 100.0),
        "fmu": (f'kind = "fmu"\nfmu = "{fmu}"', 'method = "propagate"', 20.0),
    }
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(
        f"# sweep engine benchmark: {cores} cores, {runs} runs per measurement, {repeats} repetitions, "
        f"load average {load}"
    )
    print(
        "# each repetition: wall time, the time waiting for a core, "
        "the cores this benchmark used (ours) and the neighbours used (others)"
    )
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.models.split(","):
            model, method, default_stop = models[name]
            spec = _spec(tmp, name, model, method, runs, stop or default_stop)
            results[name] = _bench_model(name, spec, cores, repeats, tmp)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"# load average at the end {load}; medians over the repetitions of same-repetition ratios\n")
    ws = range(1, cores + 1)
    print(
        "| model | run (s) | serial runs/s | engine in-process | "
        + " | ".join(f"{w} worker{'s' if w > 1 else ''}: runs/s (speed-up, efficiency)" for w in ws)
        + f" | anchor efficiency on {cores} | model / anchor "
        f"| efficiency on {cores} less the waits for a core: model, anchor "
        f"| CPU per run in the workers, 1 / {cores} (s) "
        "| others (cores) | overhead per run vs serial (ms) | outside the model per run (ms) |"
    )
    print("|---" * (4 + cores + 7) + "|")
    for name, (got, t_inproc, _per_run) in results.items():
        cells = []
        for w in ws:
            rate = _med([runs / g[w]["t"] for g in got])
            s = _med([g["serial"]["t"] / g[w]["t"] for g in got])
            e = _med([g["serial"]["t"] / (w * g[w]["t"]) for g in got])
            cells.append(f"{rate:.2f} ({s:.2f}x, {e:.2f})")
        e_model = [g["serial"]["t"] / (cores * g[cores]["t"]) for g in got]
        e_anchor = [g["anchor serial"]["t"] / (cores * g[f"anchor {cores}"]["t"]) for g in got]
        e_own = [g["serial"]["t_own"] / (cores * g[cores]["t_own"]) for g in got]
        e_anchor_own = [g["anchor serial"]["t_own"] / (cores * g[f"anchor {cores}"]["t_own"]) for g in got]
        t_serial = _med([g["serial"]["t"] for g in got])
        cpu1 = _med([g[1]["cpu_per_run"] for g in got])
        cpun = _med([g[cores]["cpu_per_run"] for g in got])
        others = _med([g[c]["others"] for g in got for c in g])
        over = _med([(g[1]["t"] - g["serial"]["t"]) / runs for g in got])
        outside = _med([(g[1]["t"] - g[1]["inside"]) / runs for g in got])
        print(
            f"| {name} | {t_serial / runs:.3f} | {runs / t_serial:.2f} | "
            f"{runs / t_inproc:.2f} ({t_serial / t_inproc:.2f}x) | "
            + " | ".join(cells)
            + f" | {_med(e_anchor):.2f} | {_med([m / a for m, a in zip(e_model, e_anchor)]):.2f} | "
            f"{_med(e_own):.2f}, {_med(e_anchor_own):.2f} | "
            f"{cpu1:.3f} / {cpun:.3f} | {others:.2f} | {1e3 * over:.1f} | {1e3 * outside:.1f} |",
            flush=True,
        )
    from attitude_fmu.fmu_tools import exit_now

    exit_now(0)


if __name__ == "__main__":
    sys.exit(main())
