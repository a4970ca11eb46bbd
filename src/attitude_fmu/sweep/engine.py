"""The sweep engine: chunks of runs on ``dask.distributed``, no run lost or duplicated.

By default a :class:`distributed.LocalCluster` of worker processes, one
thread each (an FMU runs inside the interpreter under its lock), as many
as the machine has cores; ``scheduler=ADDRESS`` sends the same chunks to
an existing cluster; ``workers=0`` runs them in this process, without
Dask (the serial reference).

Each chunk is one Dask task: a list of run ids, run one after the other
on one worker with one model instance. Unless a chunk size is given, the
chunks are sized as the sweep goes (guided self-scheduling): the first
ones hold one run each; then each new chunk holds about
:data:`CHUNK_SECONDS` of runs (from the median time of the runs finished
so far), at most a quarter of the remaining runs per worker (so the last
chunks are small and the workers finish together) and at most
:data:`MAX_CHUNK` runs. Two chunks per worker are in flight, so a worker
never waits for the client. A chunk costs the client, the scheduler and
the worker about 25 ms of CPU whatever its length (Dask's task round trip,
the retry count, the Parquet part), which chunks of one short run would
pay again and again. When a worker dies, the scheduler
gives its chunks to another worker (``distributed.scheduler.allowed-
failures`` times); the rows of a chunk come back only as the result of
its task, so a run is counted once whatever happens, and the rows it
gives record ``retries``, how often a worker running the chunk was lost.
A chunk that no worker could finish gives status ``lost`` rows (a resume
runs them again).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
import sys
import time
import uuid
from dataclasses import dataclass

import numpy as np

from .dispersions import Held, draw_run
from .models import Discarded, get_model
from .reductions import derived, reduce
from .results import ResultStore, format_summary, summary

__all__ = ["run_sweep", "run_one", "run_chunk", "SweepResult", "default_workers"]

#: Wall time of the runs of one chunk the engine aims at (s), when no chunk size is given.
CHUNK_SECONDS = 2.0
#: Largest chunk the engine makes by itself (runs).
MAX_CHUNK = 256
#: Chunks in flight per worker.
IN_FLIGHT = 2
#: Sampling interval of Dask's profiler in the workers of the engine's own local
#: cluster (Dask's default is 10 ms; the worker's event loop then takes the
#: interpreter lock from the running model 100 times a second).
PROFILE_INTERVAL = "100ms"


def default_workers() -> int:
    """Worker processes of a local cluster: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _resolve_paths(values, base_dir):
    """String values naming a file relative to the spec's directory become absolute."""
    out = {}
    for n, v in values.items():
        if isinstance(v, str) and v and not os.path.isabs(v):
            p = os.path.join(base_dir, v)
            if os.path.isfile(p):
                v = os.path.abspath(p)
        out[n] = v
    return out


def _columns(values) -> dict:
    """Dispersed values as result columns (a held sequence by its RMS)."""
    return {
        (f"{n}.rms" if isinstance(v, Held) else n): (v.rms() if isinstance(v, Held) else v)
        for n, v in values.items()
    }


def run_one(spec, k: int, model=None, keep_series=None) -> tuple:
    """Run ``k`` of ``spec``: its row (dict) and, when asked, its time series.

    Never raises for a failing run: the row's ``status`` says what happened.
    """
    values = draw_run(spec.dispersions, spec.seed, k, spec.runs)
    row = {
        "run": int(k),
        "status": "ok",
        "message": "",
        "retries": 0,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        **_columns(values),
    }
    t0 = time.perf_counter()
    series = None
    try:
        if model is None:
            model = get_model(spec)
        params = _resolve_paths({**spec.parameters, **values}, spec.base_dir)
        series = model.run(params, spec.start, spec.stop, spec.step)
    except Discarded as exc:
        row["status"], row["message"] = "discarded", str(exc)
    except Exception as exc:  # the run's error, reported in its row
        row["status"], row["message"] = "error", f"{type(exc).__name__}: {exc}"
    row["seconds"] = time.perf_counter() - t0
    sig = derived(series, spec.target) if series is not None else None
    for name, r in spec.reductions.items():
        opts = {f: v for f, v in r.items() if f not in ("of", "reduce")}
        if sig is None or row["status"] != "ok":
            row[name] = float("nan")
        else:
            row[name] = reduce(sig["time"], sig[r["of"]], r["reduce"], **opts)
    keep = spec.timeseries if keep_series is None else keep_series
    if keep and sig is not None and row["status"] == "ok":
        return row, {n: np.asarray(sig[n]) for n in ("time", *keep) if n in sig}
    return row, None


def run_chunk(spec, ids) -> tuple:
    """Rows and series of the runs ``ids`` (one task of the engine)."""
    rows, series = [], []
    for k in ids:
        row, s = run_one(spec, k)
        rows.append(row)
        if s is not None:
            series.append((int(k), s))
    return rows, series


@dataclass
class SweepResult:
    """What :func:`run_sweep` returns.

    ``table`` every run's row (pyarrow Table sorted by run id), ``summary``
    the summary dict (:func:`.results.summary`), ``ran`` the ids run now,
    ``skipped`` the ids found finished in the output, ``output`` the file.
    """

    table: object
    summary: dict
    ran: list
    skipped: list
    output: object
    store: object = None

    def __str__(self):
        return format_summary(self.summary)


def _chunks(ids, size):
    return [ids[i : i + size] for i in range(0, len(ids), size)]


def _lost_rows(spec, ids, why):
    rows = []
    for k in ids:
        row = {
            "run": int(k),
            "status": "lost",
            "message": why,
            "retries": 0,
            "worker": "",
            "seconds": float("nan"),
            **_columns(draw_run(spec.dispersions, spec.seed, k, spec.runs)),
        }
        row.update({n: float("nan") for n in spec.reductions})
        rows.append(row)
    return rows


def _suspicious(keys, dask_scheduler=None):
    """How often each task's worker died while running it (on the scheduler)."""
    out = {}
    for k in keys:
        ts = dask_scheduler.tasks.get(k)
        out[k] = int(getattr(ts, "suspicious", 0) or 0) if ts is not None else 0
    return out


def run_sweep(
    spec,
    *,
    runs=None,
    workers=None,
    scheduler=None,
    output=None,
    rerun=None,
    progress=True,
    chunk=None,
    log=None,
) -> SweepResult:
    """Run a sweep (see :mod:`attitude_fmu.sweep`).

    Parameters
    ----------
    spec : Spec or str or path-like
        The spec, or its TOML file.
    runs : int, optional
        Run count (default: the spec's).
    workers : int, optional
        Worker processes of the local cluster (default: the machine's
        cores); 0 runs in this process without Dask.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); then
        ``workers`` must be None.
    output : str or path-like, optional
        ``RESULT.parquet``; an existing one of the same spec is resumed
        (its finished runs are skipped).
    rerun : iterable of int, optional
        Run only these ids again (replacing their rows in ``output``).
    progress : bool
        Show a progress bar (tqdm) and the dashboard address.
    chunk : int, optional
        Runs per task (default: the spec's ``[sweep] chunk``; else, on Dask,
        chunks sized as the sweep goes, about :data:`CHUNK_SECONDS` each (see
        the module docstring), and in this process about eight chunks, at
        most 32 runs each).
    log : callable, optional
        ``log(str)`` for the engine's messages (default: print to stderr
        when ``progress``).

    Returns
    -------
    SweepResult
    """
    from . import load_spec

    if not hasattr(spec, "dispersions"):
        spec = load_spec(spec)
    if runs is not None:
        spec = spec.with_runs(runs)
    if scheduler is not None and workers is not None:
        raise ValueError("give either `workers` (a local cluster) or `scheduler`, not both")
    if workers is not None and (not isinstance(workers, int) or workers < 0):
        raise ValueError(f"`workers` must be a non-negative integer, got {workers!r}")
    if log is None:
        log = (lambda msg: print(msg, file=sys.stderr, flush=True)) if progress else (lambda m: None)
    store = ResultStore(output, spec)
    if rerun is not None:
        todo = sorted({int(k) for k in rerun})
        bad = [k for k in todo if not 0 <= k < spec.runs]
        if bad:
            raise ValueError(f"`rerun` ids {bad} are not runs of this sweep (0 .. {spec.runs - 1})")
        skipped = []
    else:
        done = store.finished()
        todo = [k for k in range(spec.runs) if k not in done]
        skipped = sorted(done & set(range(spec.runs)))
        if skipped:
            log(f"resuming {output}: {len(skipped)} runs finished, {len(todo)} to run")
    if todo:
        if workers == 0:
            _run_serial(spec, todo, store, progress, chunk)
        else:
            _run_dask(spec, todo, store, progress, chunk, workers, scheduler, log)
    store.write()
    table = store.table()
    return SweepResult(
        table=table,
        summary=summary(table, spec.reductions),
        ran=todo,
        skipped=skipped,
        output=store.output,
        store=store,
    )


def _bar(total, progress):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="sweep", file=sys.stderr)


def _chunk_size(spec, n, workers, chunk):
    size = chunk or spec.chunk
    if size is None:
        size = max(1, min(32, math.ceil(n / (8 * max(1, workers)))))
    return int(size)


def _guided_size(remaining, workers, seconds):
    """Runs of the next chunk: ``seconds`` the run times so far (see the module docstring)."""
    if not seconds:
        return 1
    per_run = max(float(np.median(seconds)), 1e-6)
    by_time = max(1, int(CHUNK_SECONDS / per_run))
    by_tail = max(1, math.ceil(remaining / (4 * max(1, workers))))
    return max(1, min(by_time, by_tail, MAX_CHUNK))


def _run_serial(spec, todo, store, progress, chunk):
    bar = _bar(len(todo), progress)
    try:
        for ids in _chunks(todo, _chunk_size(spec, len(todo), 1, chunk)):
            rows, series = run_chunk(spec, ids)
            store.add(rows, series)
            if bar is not None:
                bar.update(len(ids))
    finally:
        if bar is not None:
            bar.close()


def _local_cluster(n):
    import dask
    from distributed import LocalCluster

    opts = {}
    if dask.config.get("distributed.worker.profile.interval") == "10ms":  # Dask's default
        opts["distributed.worker.profile.interval"] = PROFILE_INTERVAL
    with dask.config.set(opts):  # the nanny hands this configuration to its worker
        return LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
        )


def _run_dask(spec, todo, store, progress, chunk, workers, scheduler, log):
    from collections import deque

    from distributed import Client, as_completed

    cluster = None
    if scheduler is None:
        cluster = _local_cluster(workers or default_workers())
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        nworkers = max(1, len(client.scheduler_info().get("workers", {})))
        log(f"Dask dashboard: {client.dashboard_link} ({nworkers} workers)")
        token = uuid.uuid4().hex[:8]
        fixed = chunk or spec.chunk
        pending = deque(todo)
        seconds = deque(maxlen=MAX_CHUNK)  # of the latest runs: they size the next chunks
        futures = {}
        queue = as_completed()

        def submit():
            size = int(fixed) if fixed else _guided_size(len(pending), nworkers, seconds)
            ids = [pending.popleft() for _ in range(min(size, len(pending)))]
            key = f"sweep-{spec.fingerprint()}-{token}-{ids[0]}"
            fut = client.submit(run_chunk, spec, ids, key=key, pure=False)
            futures[fut] = ids
            queue.add(fut)

        while pending and len(futures) < IN_FLIGHT * nworkers:
            submit()
        bar = _bar(len(todo), progress)
        try:
            for fut in queue:
                ids = futures.pop(fut)
                try:
                    rows, series = fut.result()
                except Exception as exc:  # KilledWorker: every worker that took it died
                    rows, series = _lost_rows(spec, ids, f"{type(exc).__name__}: {exc}"), []
                try:
                    retried = client.run_on_scheduler(_suspicious, [fut.key]).get(fut.key, 0)
                except Exception:  # pragma: no cover - the count is informative only
                    retried = 0
                for r in rows:
                    r["retries"] = retried
                    if r["status"] != "lost":
                        seconds.append(r["seconds"])
                store.add(rows, series)
                fut.release()
                if pending:
                    submit()
                if bar is not None:
                    bar.update(len(ids))
        finally:
            if bar is not None:
                bar.close()
    finally:
        if cluster is not None:
            _quiet_teardown(client)
        client.close()
        if cluster is not None:
            with _distributed_logs_off():
                cluster.close()


def _silence_distributed():  # pragma: no cover - runs in the workers
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


def _quiet_teardown(client):
    """Silence Dask's own logs in the workers of a cluster the sweep started.

    Called when the sweep is over (every result stored, or the sweep
    interrupted), before the cluster is closed. A
    worker whose heartbeat is in flight while it closes its connections logs
    "Failed to communicate with scheduler during heartbeat" with a traceback
    (dask/distributed#7105): a race of Dask's teardown, not an error of any
    run. The workers of a cluster given by ``--scheduler`` are left as they
    are.
    """
    try:
        client.run(_silence_distributed, on_error="ignore")
    except Exception:  # pragma: no cover - a worker already gone needs no silencing
        pass


@contextlib.contextmanager
def _distributed_logs_off():
    """Dask's loggers of this process (scheduler, nannies) off while the local cluster closes."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)
