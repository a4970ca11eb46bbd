"""Throughput of the batch interpolators against scipy's Slerp, and the per-step float path, in one run.

    .venv/bin/python bench/interpolation.py            # 1,000,000 queries, best of 5
    .venv/bin/python bench/interpolation.py --quick    # 200,000 queries, best of 3

Data: the coning motion of attitude_fmu.testing (a spin about body z
coning about reference z), 10,001 samples 0.1 s apart, with rates; queries
uniformly random over the span and sorted (as a simulation asks for them).

Batch: wall time of ``Interpolator(...)(t_query)`` (attitude AND rate) per
method, and of scipy's ``Slerp(t, Rotation)(t_query).as_quat()`` (attitude
only) on the same data in the same run; the figure is the throughput ratio
(scipy time / our time). The budget of DESIGN.md: >= 5x for every
interpolating method (``propagate`` integrates the dynamics from each
sample: it has no such budget).

Floor: the memory traffic every evaluation must do (read the query times,
write fresh (M, 4) and (M, 3) outputs), timed in the same run; each method's
time is given as a multiple of it.

Sizes: the same ratio over 1e2, 1e4 and 1e6 samples (``--sizes``).

Per step: one ``segment(i)(t)`` call (plain floats), against an empty Python
function call and one ``_scalar.qmul`` measured in the same run; and the
construction of a 10-sample Interpolator plus its ``segment`` (what the FMU
does when a sample arrives), against scipy's ``Slerp`` built on the same 10
samples; and the stream's float build of one interval from the samples
around it (``interpolation._segment.build_segment``, what the FMU does when a
sample arrives) against a 2-sample Interpolator and ``_scalar.qmul``, with
one evaluation of the segment it builds.
"""

# ruff: noqa: B023 - every timed lambda runs inside the loop iteration that made it
from __future__ import annotations

import argparse
import sys
import time
import timeit

import numpy as np
import scipy
from _report import footer, header
from scipy.spatial.transform import Rotation, Slerp

from attitude_fmu import _kernels, _scalar
from attitude_fmu.interpolation import Interpolator, _interpolator
from attitude_fmu.interpolation._segment import build_segment, compiled
from attitude_fmu.testing import coning, free_body_inertia

BUDGET = 5.0
KERNEL_MIN = _interpolator.KERNEL_MIN

BATCH = [
    ("hermite", {}, True, True),
    ("slerp", {}, False, True),
    ("polynomial", {"degree": 7}, True, True),
    ("linear", {}, False, True),
    ("slerp", {"timing": "rates"}, True, True),
    ("polynomial", {"degree": 7}, False, True),
    ("hermite", {"mean_rate": True}, True, True),
    ("polynomial", {"degree": 11}, True, True),
    ("squad", {}, False, True),
]


def _two_angles(G, tq, ops):
    c1, s1 = ops.cos_sin(G[0] * tq)
    c2, s2 = ops.cos_sin(G[0] * tq + 1.0)
    return (c1, s1, c2, s2), 1.0, (c1 * s2, s1 * c2, c1 * c2), 1.0


def best(f, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def label(method, opts, rates):
    s = method + "".join(f" {k}={v}" for k, v in opts.items())
    return s + (" (w)" if rates else "")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument(
        "--sizes",
        default="100,10000,1000000",
        help="sample counts of the size sweep (comma-separated; '' to skip it)",
    )
    args = ap.parse_args(argv)
    M = 200_000 if args.quick else 1_000_000
    repeat = 3 if args.quick else 5

    t = np.linspace(0.0, 1000.0, 10_001)
    q, w = coning(t)
    tq = np.sort(np.random.default_rng(0).uniform(t[0], t[-1], M))

    slerp = Slerp(t, Rotation.from_quat(q))
    anchor = best(lambda: slerp(tq).as_quat(), repeat)
    header("interpolation.py", scipy=scipy.__version__)
    print(
        f"{M:,} queries, {t.size:,} samples; anchor scipy Slerp: {anchor * 1e3:.1f} ms "
        f"({M / anchor / 1e6:.2f} M/s)\n"
    )
    print(
        "Default: the fused C kernel of each form where one compiles "
        f"(kernels {'on' if _kernels.available() else 'OFF: no compiler or ATTITUDE_FMU_NO_CC'}); "
        "'numpy only': the same call with the kernels off (the fallback). "
        "'first call': the first evaluation of a new Interpolator in this process, "
        "the kernel's compilation or loading from the disk cache included.\n"
    )
    print(
        "| method | ms | M queries/s | x scipy Slerp | budget "
        "| numpy only ms | x scipy Slerp | first call ms |"
    )
    print("|---|---:|---:|---:|---|---:|---:|---:|")
    failed = False
    for method, opts, rates, budgeted in BATCH:
        itp = Interpolator(t, q, w if rates else None, method, **opts)
        t0 = time.perf_counter()
        itp(tq)
        first = time.perf_counter() - t0
        dt = best(lambda: itp(tq), repeat)
        _interpolator.KERNEL_MIN = np.inf
        dn = best(lambda: itp(tq), repeat)
        _interpolator.KERNEL_MIN = KERNEL_MIN
        ratio = anchor / dt
        mark = ""
        if budgeted:
            mark = "ok" if ratio >= BUDGET else f"BELOW {BUDGET:g}x"
            failed |= ratio < BUDGET
        print(
            f"| {label(method, opts, rates)} | {dt * 1e3:.1f} | {M / dt / 1e6:.2f} | {ratio:.2f} | {mark} "
            f"| {dn * 1e3:.1f} | {anchor / dn:.2f} | {first * 1e3:.0f} |"
        )
    # method="propagate": rkmk4 from each sample at the default 1e-3 s step (no budget)
    itp = Interpolator(t, q, w, "propagate", inertia=free_body_inertia())
    dt = best(lambda: itp(tq), repeat)
    print(f"| propagate (w) | {dt * 1e3:.1f} | {M / dt / 1e6:.2f} | {anchor / dt:.2f} |  |")

    # ---- the memory-traffic floor: read the times, write 7 fresh floats per query
    def floor():
        qo = np.empty((M, 4))
        wo = np.empty((M, 3))
        qo[:] = tq[:, None]
        wo[:] = tq[:, None]
        return qo, wo

    dfl = best(floor, repeat)
    print(
        f"\nMemory-traffic floor (read the times, write fresh (M, 4) and (M, 3) arrays): "
        f"{dfl * 1e3:.1f} ms ({M / dfl / 1e6:.1f} M queries/s); each method's time / floor:\n"
    )
    print("| method | x floor |")
    print("|---|---:|")
    for method, opts, rates, _ in BATCH:
        itp = Interpolator(t, q, w if rates else None, method, **opts)
        print(f"| {label(method, opts, rates)} | {best(lambda: itp(tq), repeat) / dfl:.1f} |")
    # what the rate-using forms cannot do without: the two rotation angles' sines and
    # cosines per query (libm), in a kernel that does nothing else (lookup and 7 writes)
    trig = _kernels.kernel(_two_angles, 1)
    if trig is not None:
        GT = np.ones((t.size - 1, 1))
        qo, wo = np.empty((M, 4)), np.empty((M, 3))
        dtr = best(lambda: trig(GT, None, tq, qo, wo, t, t[1] - t[0]), repeat)
        print(
            f"| (a kernel of two sin/cos pairs per query and nothing else: what each rate-using "
            f"form computes besides its arithmetic) | {dtr / dfl:.1f} |"
        )

    # ---- sizes: the same queries over 1e2 .. 1e6 samples
    sizes = [int(x) for x in args.sizes.split(",") if x.strip()]
    if sizes:
        print(
            f"\nSample count sweep ({M:,} queries; ratio = scipy Slerp time / ours on the same "
            "samples, the anchor timed again (best of 2) next to each cell)\n"
        )
        print("| method | " + " | ".join(f"N = {n:,}" for n in sizes) + " |")
        print("|---|" + "---:|" * len(sizes))
        data = []
        for n_s in sizes:
            ts = np.linspace(0.0, 1000.0, n_s)
            qs, ws = coning(ts)
            sl = Slerp(ts, Rotation.from_quat(qs))
            data.append((ts, qs, ws, sl))
        for method, opts, rates, budgeted in BATCH:
            cells = []
            for ts, qs, ws, sl in data:
                itp = Interpolator(ts, qs, ws if rates else None, method, **opts)
                ours = best(lambda: itp(tq), repeat)
                ratio = best(lambda: sl(tq).as_quat(), 2) / ours
                failed |= budgeted and ratio < BUDGET
                cells.append(f"{ratio:.2f}")
            print(f"| {label(method, opts, rates)} | " + " | ".join(cells) + " |")

    # ---- per step
    n = 20_000 if args.quick else 100_000
    t10, q10, w10 = t[:10], q[:10], w[:10]

    def empty(x):
        return x

    a = (0.1, 0.2, 0.3, 0.9)
    t_empty = min(timeit.repeat(lambda: empty(1.0), number=n, repeat=3)) / n
    t_qmul = min(timeit.repeat(lambda: _scalar.qmul(a, a), number=n, repeat=3)) / n
    print(
        f"\nPer step (plain floats): anchors empty call {t_empty * 1e6:.2f} us, "
        f"_scalar.qmul {t_qmul * 1e6:.2f} us\n"
    )
    print(
        "| method | segment(i)(t) us | x empty call | x qmul | build 10 + segment us "
        "| x scipy Slerp(10) build |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    nb = max(200, n // 100)
    t_scipy_build = min(timeit.repeat(lambda: Slerp(t10, Rotation.from_quat(q10)), number=nb, repeat=3)) / nb
    for method, opts, rates, _ in BATCH:
        if method == "polynomial" and opts.get("degree", 7) > 7:
            continue
        ww = w10 if rates else None
        seg = Interpolator(t10, q10, ww, method, **opts).segment(4)
        x = float(0.5 * (t10[4] + t10[5]))
        t_seg = min(timeit.repeat(lambda: seg(x), number=n, repeat=3)) / n
        t_build = (
            min(
                timeit.repeat(
                    lambda: Interpolator(t10, q10, ww, method, **opts).segment(4), number=nb, repeat=3
                )
            )
            / nb
        )
        print(
            f"| {label(method, opts, rates)} | {t_seg * 1e6:.2f} | {t_seg / t_empty:.0f} | "
            f"{t_seg / t_qmul:.1f} | {t_build * 1e6:.0f} | {t_build / t_scipy_build:.1f} |"
        )
    print(f"\n(scipy Slerp on 10 samples builds in {t_scipy_build * 1e6:.0f} us)")

    # ---- one interval built on floats from the samples around it (the FMU's path)
    print(
        "\nOne interval on floats: `build_segment` (successive intervals 1..200 of 202 "
        "samples, as a stream builds them: squad's windows share branches) vs "
        "`Interpolator(2 samples).segment(0)`, "
        "and one call of the segment it builds, on floats and by its compiled kernel "
        "(`compiled(seg)`, what the stream evaluates per step)\n"
    )
    print(
        "| method | build_segment us | x qmul | Interpolator + segment us | speed-up | seg(t) us | x qmul "
        "| compiled us | x qmul |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    ts = t[:4].tolist()
    qs = [tuple(x) for x in q[:4].tolist()]
    ws = [tuple(x) for x in w[:4].tolist()]
    for method, opts, rates in (
        ("linear", {}, False),
        ("slerp", {}, False),
        ("hermite", {}, True),
        ("polynomial", {"degree": 3}, True),
        ("slerp", {"timing": "rates"}, True),
        ("squad", {}, False),
    ):
        i = 1 if method == "squad" else 0
        wl = ws if rates else None
        tl, ql = t[:202].tolist(), [tuple(x) for x in q[:202].tolist()]
        wn = [tuple(x) for x in w[:202].tolist()] if rates else None

        def successive(tl=tl, ql=ql, wn=wn, method=method, opts=opts):
            for j in range(1, 201):
                build_segment(method, tl, ql, wn, j, **opts)

        t_fast = min(timeit.repeat(successive, number=max(1, nb // 20), repeat=3)) / (200 * max(1, nb // 20))
        k = 4 if method == "squad" else 2
        t_slow = (
            min(
                timeit.repeat(
                    lambda: Interpolator(t[:k], q[:k], w[:k] if rates else None, method, **opts).segment(i),
                    number=nb,
                    repeat=3,
                )
            )
            / nb
        )
        seg = build_segment(method, ts, qs, wl, i, **opts)
        x = 0.5 * (ts[i] + ts[i + 1])
        t_seg = min(timeit.repeat(lambda: seg(x), number=n, repeat=3)) / n
        ev = compiled(seg)
        t_ev = min(timeit.repeat(lambda: ev(x), number=n, repeat=3)) / n
        kern = f"{t_ev * 1e6:.2f} | {t_ev / t_qmul:.1f}" if ev is not seg else "(no kernel) |"
        print(
            f"| {label(method, opts, rates)} | {t_fast * 1e6:.1f} | {t_fast / t_qmul:.0f} "
            f"| {t_slow * 1e6:.0f} | {t_slow / t_fast:.0f} | {t_seg * 1e6:.2f} | {t_seg / t_qmul:.1f} "
            f"| {kern} |"
        )
    footer()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
