"""Large attitude tables: load and evaluate time and memory against size, in one run.

    .venv/bin/python bench/large_table.py             # 10k, 100k, 1M samples, CSV and AEM
    .venv/bin/python bench/large_table.py --quick     # 10k, 30k, 100k samples
    .venv/bin/python bench/large_table.py --formats csv --sizes 10000 1000000

Data: a spin about body z coning about reference z (the coning motion of
tests/test_interpolation.py), with body rates, 0.1 s apart, written with
``write_table`` (CSV, and CCSDS AEM with rates) into a temporary directory.

Each (size, format) runs in a fresh Python process, so its peak resident
set size (``VmHWM`` of /proc/self/status) is its own. The child measures, after importing the
package (its RSS there is the baseline):

* ``read``: ``read_table(path)``;
* ``build``: ``table.interpolator("hermite")``, best of 3 (wall, and the
  user CPU time of that run: the system time of mapping large temporaries
  varies from run to run);
* ``eval``: evaluating attitude and rate at as many query times as samples
  (uniformly random over the span, sorted), best of 3;
* ``peak``: peak RSS minus the baseline, in bytes per sample.

The figures printed are ratios against the smallest size measured in the same
run: ``time ratio / size ratio`` and ``memory ratio / size ratio`` are 1 for
linear scaling (above 1: worse than linear; below 1 at small sizes: fixed
costs amortized), and the marginal memory per sample against the anchor,
``(peak(n) - peak(anchor)) / (n - anchor)``, which is flat for linear memory. No absolute threshold is
asserted; docs/robustness.md records the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

_CHILD = r"""
import json, resource, sys, time
import numpy as np
from attitude_fmu.tables import read_table

def rss():
    # peak RSS of this process image: VmHWM (ru_maxrss would carry the
    # parent's peak across fork/exec on Linux)
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

path, n = sys.argv[1], int(sys.argv[2])
base = rss()
t0 = time.perf_counter()
table = read_table(path)
t1 = time.perf_counter()
after_read = rss()
# build and evaluate: best of 3 (wall), and the user and system CPU time of that best build
build = (float("inf"), 0.0, 0.0)
for _ in range(3):
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    s0 = time.perf_counter()
    itp = table.interpolator("hermite")
    s1 = time.perf_counter()
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    if s1 - s0 < build[0]:
        build = (s1 - s0, r1.ru_utime - r0.ru_utime, r1.ru_stime - r0.ru_stime)
g = np.random.default_rng(1)
tq = np.sort(g.uniform(table.t[0], table.t[-1], n))
ev = float("inf")
for _ in range(3):
    s0 = time.perf_counter()
    q, w = itp(tq)
    ev = min(ev, time.perf_counter() - s0)
ok = bool(np.all(np.isfinite(q)) and np.all(np.isfinite(w)) and len(table) == n)
print(json.dumps(dict(read=t1 - t0, build=build[0], eval=ev, base=base,
                      build_user=build[1], build_sys=build[2],
                      read_mem=after_read - base, peak=rss() - base, ok=ok)))
"""


def coning_table(n, dt=0.1):
    """An AttitudeTable of n samples of the coning motion, with rates."""
    from attitude_fmu import quaternion as Q
    from attitude_fmu.tables import AttitudeTable
    t = np.arange(n) * dt
    alpha = np.array([0.0, 0.0, 0.35])
    beta = np.array([0.0, 0.0, 1.1])
    c = Q.from_axis_angle([1.0, 0.3, 0.0], 0.4)
    q = Q.multiply(Q.multiply(Q.exp(0.5 * t[:, None] * alpha), c), Q.exp(0.5 * t[:, None] * beta))
    w = Q.rotate(Q.conjugate(q), np.broadcast_to(alpha, (n, 3))) + beta
    return AttitudeTable(t, q, w, epoch="2026-01-01T00:00:00",
                         metadata={"OBJECT_NAME": "BENCH", "OBJECT_ID": "2026-000A",
                                   "REF_FRAME_A": "EME2000", "REF_FRAME_B": "SC_BODY_1",
                                   "CENTER_NAME": "EARTH", "TIME_SYSTEM": "UTC"})


def run_child(path, n):
    out = subprocess.run([sys.executable, "-c", _CHILD, path, str(n)], capture_output=True,
                         text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"child failed on {path}:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    from attitude_fmu.tables import write_table
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10k, 30k, 100k samples")
    ap.add_argument("--sizes", type=int, nargs="+", help="sample counts (the first is the anchor)")
    ap.add_argument("--formats", nargs="+", default=["csv", "aem"], choices=["csv", "aem"])
    args = ap.parse_args(argv)
    sizes = args.sizes or ([10_000, 30_000, 100_000] if args.quick else [10_000, 100_000, 1_000_000])
    tmp = tempfile.mkdtemp(prefix="attitude_fmu_bench_")
    rows = []
    try:
        for n in sizes:
            table = coning_table(n)
            for fmt in args.formats:
                path = os.path.join(tmp, f"table_{n}.{fmt}")
                t0 = time.perf_counter()
                write_table(table, path)
                wt = time.perf_counter() - t0
                size = os.path.getsize(path)
                r = run_child(path, n)
                r.update(n=n, fmt=fmt, write=wt, bytes=size)
                rows.append(r)
                os.remove(path)
                print(f"{fmt} {n:>9,d}: file {size / n:6.1f} B/sample, write {wt:7.2f} s, "
                      f"read {r['read']:7.2f} s, build {r['build']:6.3f} s (user {r['build_user']:.3f}, "
                      f"system {r['build_sys']:.3f}), eval {r['eval']:6.3f} s, "
                      f"RSS +{r['read_mem'] / n:6.0f} B/sample after read, peak +{r['peak'] / n:6.0f} "
                      f"B/sample (baseline {r['base'] / 2**20:.0f} MiB), finite {r['ok']}", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print()
    print("Scaling against the smallest size of the same format (1.00 = linear):")
    print(f"{'format':6s} {'samples':>10s} {'size x':>7s} {'read':>6s} {'build':>6s} {'user':>6s} "
          f"{'eval':>6s} {'peak mem':>9s} {'marginal B/sample':>18s}")
    for fmt in args.formats:
        rs = [r for r in rows if r["fmt"] == fmt]
        a = rs[0]
        for r in rs:
            k = r["n"] / a["n"]
            # marginal memory: (peak(n) - peak(anchor)) / (n - anchor), free of fixed costs
            marg = (r["peak"] - a["peak"]) / (r["n"] - a["n"]) if r["n"] > a["n"] else float("nan")
            print(f"{fmt:6s} {r['n']:>10,d} {k:>7.0f} {r['read'] / a['read'] / k:6.2f} "
                  f"{r['build'] / a['build'] / k:6.2f} {r['build_user'] / a['build_user'] / k:6.2f} "
                  f"{r['eval'] / a['eval'] / k:6.2f} "
                  f"{(r['peak'] / a['peak'] / k) if a['peak'] > 0 else float('nan'):9.2f} "
                  f"{marg:18.0f}")
    if not all(r["ok"] for r in rows):
        print("NOT FINITE or samples lost in some run", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
