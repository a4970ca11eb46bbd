"""Large attitude tables: CSV and AEM read/write time and read memory, against pyarrow and pandas.

    .venv/bin/python bench/large_table.py                 # 10^4, 10^5, 10^6 rows
    .venv/bin/python bench/large_table.py --quick         # 10^4, 3x10^4, 10^5 rows
    .venv/bin/python bench/large_table.py --sizes 1e6     # one size
    .venv/bin/python bench/large_table.py --sizes 1e4,1e5,1e6,1e7 --engines ours,pyarrow
                                                          # a sweep to 10^7 (~1.6 GB per file)
    .venv/bin/python bench/large_table.py --huge          # adds 10^7 rows

Data: the coning motion (spin about body z coning about reference z) with
body rates, 0.1 s apart: 8 float64 per row (t, q, w), 64 B/row of arrays.

Every measurement runs in a fresh Python process (after its imports), so
each read's peak resident set (``VmHWM`` of /proc/self/status, else
``ru_maxrss``) is its own; the figure printed is (peak - baseline) / the
bytes of the arrays returned. In the same run, for the same files:

* ``ours``: ``attitude_fmu.tables.read_table`` / ``write_table`` with pyarrow
  (the default when it is installed) and with numpy only
  (``ATTITUDE_FMU_NO_PYARROW=1``);
* ``pyarrow``: ``pyarrow.csv.read_csv`` / ``write_csv`` of the same columns;
* ``pandas``: ``pandas.read_csv(comment="#")`` / ``DataFrame.to_csv``
  (``float_format=None``: shortest repr), skipped when pandas is missing.

Printed: seconds (best of ``--repeat``), the ratios the goals are stated in
(ours / pyarrow for CSV; our AEM / our CSV), memory per array byte, and, for
the sizes swept, the time per row (ns) and the peak memory per row (B) of
each size, and the scaling of each time against the smallest size (time
ratio / size ratio: 1.00 is linear). ``--engines`` picks among ``ours``
(with pyarrow), ``numpy`` (ours without it), ``pyarrow`` and ``pandas``
(the last two: the anchors). The files are written to a temporary
directory (``--dir``) and removed after each size. No threshold is
asserted: this prints figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

_CHILD = r"""
import json, os, resource, sys, time
import numpy as np
op, engine, path, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
if engine == "numpy":
    os.environ["ATTITUDE_FMU_NO_PYARROW"] = "1"
sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[5])))

def peak():
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

from attitude_fmu.tables import read_table, write_table
if engine in ("pyarrow", "ours", "numpy"):
    try:
        import pyarrow as pa, pyarrow.csv as pacsv
        pa.array(np.zeros(3)).to_numpy()  # its first call's one-time cost, outside the timing
    except ImportError:
        pa = None
if engine == "pandas":
    import pandas as pd
out = {}
if op == "write":
    from large_table import coning_table
    tab = coning_table(n)
    base = peak()
    t0 = time.perf_counter()
    if engine in ("ours", "numpy"):
        write_table(tab, path)
    elif engine == "pyarrow":
        cols = {"t": tab.t, **{f"q{k + 1}": tab.q[:, k] for k in range(4)},
                **{f"w{k + 1}": tab.w[:, k] for k in range(3)}}
        pacsv.write_csv(pa.table(cols), path)
    elif engine == "pandas":
        cols = {"t": tab.t, **{f"q{k + 1}": tab.q[:, k] for k in range(4)},
                **{f"w{k + 1}": tab.w[:, k] for k in range(3)}}
        pd.DataFrame(cols).to_csv(path, index=False)
    out["time"] = time.perf_counter() - t0
else:
    base = peak()
    t0 = time.perf_counter()
    if engine in ("ours", "numpy"):
        tab = read_table(path)
        nbytes = tab.t.nbytes + tab.q.nbytes + (0 if tab.w is None else tab.w.nbytes)
        rows = len(tab)
    elif engine == "pyarrow":
        tbl = pacsv.read_csv(path, read_options=pacsv.ReadOptions(skip_rows=0))
        nbytes, rows = tbl.nbytes, tbl.num_rows
    elif engine == "pandas":
        df = pd.read_csv(path, comment="#")
        nbytes, rows = int(df.memory_usage(index=False).sum()), len(df)
    out["time"] = time.perf_counter() - t0
    out["peak"] = peak() - base
    out["nbytes"] = nbytes
    out["rows"] = rows
print(json.dumps(out))
"""


def coning_table(n, dt=0.1):
    """An AttitudeTable of n samples of the coning motion, with rates."""
    import numpy as np

    from attitude_fmu import quaternion as Q
    from attitude_fmu.tables import AttitudeTable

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
        epoch="2026-01-01T00:00:00",
        metadata={
            "OBJECT_NAME": "BENCH",
            "OBJECT_ID": "2026-000A",
            "REF_FRAME_A": "EME2000",
            "REF_FRAME_B": "SC_BODY_1",
            "CENTER_NAME": "EARTH",
            "TIME_SYSTEM": "UTC",
        },
    )


def child(op, engine, path, n):
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, op, engine, path, str(n), __file__],
        capture_output=True,
        text=True,
        check=False,
    )
    if out.returncode != 0:
        raise RuntimeError(f"{op} {engine} {path}:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def best(op, engine, path, n, repeat):
    rs = [child(op, engine, path, n) for _ in range(repeat)]
    r = min(rs, key=lambda x: x["time"])
    if "peak" in r:
        r["peak"] = min(x["peak"] for x in rs)
    return r


def available(mod):
    try:
        __import__(mod)
    except ImportError:
        return False
    return True


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10^4, 3x10^4, 10^5 rows")
    ap.add_argument(
        "--sizes", nargs="+", help="row counts, e.g. 1e4,1e5,1e6 (the first is the anchor of the scaling)"
    )
    ap.add_argument("--huge", action="store_true", help="add 10^7 rows")
    ap.add_argument("--repeat", type=int, default=2, help="runs per figure (best is kept)")
    ap.add_argument(
        "--engines", help="comma separated: ours, numpy, pyarrow, pandas (default: all installed)"
    )
    ap.add_argument("--dir", help="where the files go (default: a new temporary directory)")
    args = ap.parse_args(argv)
    sizes = parse_sizes(args.sizes) if args.sizes else None
    sizes = sizes or ([10_000, 30_000, 100_000] if args.quick else [10_000, 100_000, 1_000_000])
    if args.huge and 10_000_000 not in sizes:
        sizes = sizes + [10_000_000]
    have_pa, have_pd = available("pyarrow"), available("pandas")
    engines = ["ours", "numpy"] if have_pa else ["numpy"]
    anchors = (["pyarrow"] if have_pa else []) + (["pandas"] if have_pd else [])
    if args.engines:
        want = [e.strip() for e in args.engines.split(",") if e.strip()]
        unknown = set(want) - {"ours", "numpy", "pyarrow", "pandas"}
        if unknown:
            ap.error(f"unknown engines {sorted(unknown)}; expected ours, numpy, pyarrow, pandas")
        engines = [e for e in engines if e in want]
        anchors = [e for e in anchors if e in want]
        if not engines:
            ap.error("--engines must name ours or numpy")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"# {platform.node()} {platform.machine()}, {os.cpu_count()} cpus, load {load:.2f}, "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; python {platform.python_version()}"
        f"; engines {engines}, anchors {anchors or 'none (pip install pyarrow pandas)'}"
    )
    tmp = tempfile.mkdtemp(prefix="attitude_fmu_bench_", dir=args.dir)
    rows = {}
    try:
        for n in sizes:
            r = rows[n] = {}
            for fmt in ("csv", "aem"):
                for eng in engines:
                    p = os.path.join(tmp, f"{eng}_{n}.{fmt}")
                    r[("write", fmt, eng)] = best("write", eng, p, n, args.repeat)
                    r[("read", fmt, eng)] = best("read", eng, p, n, args.repeat)
                    r[("bytes", fmt, eng)] = os.path.getsize(p)
                    os.remove(p)
            for eng in anchors:
                p = os.path.join(tmp, f"{eng}_{n}.csv")
                r[("write", "csv", eng)] = best("write", eng, p, n, args.repeat)
                r[("read", "csv", eng)] = best("read", eng, p, n, args.repeat)
                os.remove(p)
            # the anchors also read our own CSV (comments and all): the same bytes
            p = os.path.join(tmp, f"ours_{n}.csv")
            child("write", engines[0], p, n)
            for eng in anchors:
                if eng == "pandas":
                    r[("read", "ourcsv", eng)] = best("read", eng, p, n, args.repeat)
            os.remove(p)
            report_size(n, r, engines, anchors)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    report_per_row(rows, sizes, engines, anchors)
    report_scaling(rows, sizes, engines)
    return 0


def parse_sizes(items):
    """Row counts from ``["1e4,1e5", "1000000"]``."""
    out = []
    for item in items:
        for x in item.split(","):
            if x.strip():
                v = float(x)
                if v < 1 or v != int(v):
                    raise SystemExit(f"--sizes: {x!r} is not a positive row count")
                out.append(int(v))
    return out


def report_size(n, r, engines, anchors):
    print(f"\n## {n:,d} rows")
    print(f"{'operation':<14s} " + " ".join(f"{e:>10s}" for e in engines + anchors) + "   ratios")
    for op in ("write", "read"):
        cells = []
        for e in engines + anchors:
            x = r.get((op, "csv", e))
            cells.append(f"{x['time']:10.3f}" if x else f"{'-':>10s}")
        ratio = ""
        if "pyarrow" in anchors and (op, "csv", "pyarrow") in r:
            pa_t = r[(op, "csv", "pyarrow")]["time"]
            ratio = "  ".join(f"{e}/pyarrow {r[(op, 'csv', e)]['time'] / pa_t:.2f}x" for e in engines)
        print(f"{op + ' CSV':<14s} " + " ".join(cells) + "   " + ratio)
    for op in ("write", "read"):
        cells = [f"{r[(op, 'aem', e)]['time']:10.3f}" for e in engines]
        cells += [f"{'-':>10s}" for _ in anchors]
        ratio = "  ".join(
            f"{e} AEM/CSV {r[(op, 'aem', e)]['time'] / r[(op, 'csv', e)]['time']:.2f}x" for e in engines
        )
        print(f"{op + ' AEM':<14s} " + " ".join(cells) + "   " + ratio)
    print("peak memory while reading, over the bytes of the arrays returned:")
    for fmt in ("csv", "aem"):
        for e in engines + (anchors if fmt == "csv" else []):
            x = r.get(("read", fmt, e))
            if x:
                print(
                    f"  {fmt} {e:<8s} {x['peak'] / max(x['nbytes'], 1):5.2f}x "
                    f"({x['peak'] / n:6.0f} B/row; arrays {x['nbytes'] / n:4.0f} B/row)"
                )
    for e in engines:
        print(
            f"  file size {e}: CSV {r[('bytes', 'csv', e)] / n:.0f} B/row, "
            f"AEM {r[('bytes', 'aem', e)] / n:.0f} B/row"
        )
    if ("read", "ourcsv", "pandas") in r:
        print(f"  pandas reading our CSV: {r[('read', 'ourcsv', 'pandas')]['time']:.3f} s")
    sys.stdout.flush()


def report_per_row(rows, sizes, engines, anchors):
    """Time per row (ns) and peak memory while reading per row (B), size by size."""
    keys = [(op, fmt, e) for e in engines for fmt in ("csv", "aem") for op in ("read", "write")]
    keys += [(op, "csv", e) for e in anchors for op in ("read", "write")]
    print("\n## per row: time (ns/row) and, for reads, peak memory (B/row; the arrays: 64 B/row)")
    print(f"{'rows':>11s} " + " ".join(f"{op[0]}{fmt}:{e[:2]:>2s}".rjust(13) for op, fmt, e in keys))
    for n in sizes:
        cells = []
        for key in keys:
            x = rows[n].get(key)
            if x is None:
                cells.append(f"{'-':>13s}")
            elif "peak" in x:
                cells.append(f"{x['time'] / n * 1e9:6.0f} {x['peak'] / n:4.0f} B".rjust(13))
            else:
                cells.append(f"{x['time'] / n * 1e9:6.0f}".rjust(13))
        print(f"{n:>11,d} " + " ".join(cells))


def report_scaling(rows, sizes, engines):
    if len(sizes) < 2:
        return
    a = sizes[0]
    print(f"\n## scaling against {a:,d} rows (time ratio / size ratio; 1.00 = linear)")
    keys = [(op, fmt, e) for e in engines for fmt in ("csv", "aem") for op in ("read", "write")]
    print(f"{'rows':>11s} " + " ".join(f"{op[0]}{fmt}:{e[:2]:>2s}" for op, fmt, e in keys))
    for n in sizes[1:]:
        k = n / a
        print(
            f"{n:>11,d} "
            + " ".join(f"{rows[n][key]['time'] / rows[a][key]['time'] / k:>9.2f}" for key in keys)
        )


if __name__ == "__main__":
    sys.exit(main())
