"""Per-step cost of :class:`attitude_fmu.stream.SampleStream`, and how much of it is the stream's own.

The FMU's ``do_step`` runs a SampleStream: per step it offers the sample
inputs (``add``) and asks for the output (``output``). This script streams
spin-plus-coning samples (``--sample-rate``, default 100 Hz) one sample
ahead and asks for outputs every ``--step`` (default 1 ms): for each step at
time ``t``, ``add`` the samples up to ``t + 1/rate`` with ``now=t``, then
``output(t)``.

Anchor, measured in the same run: the method's own work on the same samples,
with nothing around it: one ``seg(t)`` per step (the segment's compiled
kernel where there is one, as in the stream), and one
:func:`~attitude_fmu.interpolation._segment.build_segment` per interval and
window it is evaluated on (the samples of the method's window the stream
holds at that step; at a sample time, the interval after it once that is
held, as the stream does: each interval is built once). The
stream's own overhead is the difference (validation, normalization, sign,
the buffer, the newest-interval check, output sign continuity, dispatch).

Usage::

    .venv/bin/python bench/stream_step.py [--seconds 2] [--repeat 5] [--sample-rate 100] [--step 0.001]
                                          [--methods linear,slerp,hermite,polynomial,squad]

Prints one line per method: us per step of the stream and of the anchor
(best of the repeats, run alternately), their difference (the stream's own
cost) and its ratio to the anchor. On a loaded machine the difference is
noisy: compare the ratios of several runs.
"""

from __future__ import annotations

import argparse
import time
from bisect import bisect_right

from _report import footer, header

from attitude_fmu import interpolation as I
from attitude_fmu.interpolation._segment import build_segment, compiled
from attitude_fmu.stream import SampleStream
from attitude_fmu.testing import spin_coning


def samples(seconds, rate):
    import numpy as np

    n = int(round(seconds * rate)) + 2
    ts = np.arange(n) / rate
    q, w = spin_coning(ts)
    return ts.tolist(), [tuple(r) for r in q.tolist()], [tuple(r) for r in w.tolist()]


def run_stream(method, ts, qs, ws, steps, dt, period):
    s = SampleStream(method)
    add, output = s.add, s.output
    k, n = 0, len(ts)
    t0 = time.perf_counter()
    for j in range(steps):
        t = j * dt
        horizon = t + period
        while k < n and ts[k] <= horizon:
            add(ts[k], qs[k], ws[k], now=t)
            k += 1
        output(t)
    return time.perf_counter() - t0


def run_anchor(method, ts, qs, ws, steps, dt, period):
    """The method's own work: one seg(t) per step, build_segment once per interval window used
    (evaluated as the stream evaluates it: by its compiled kernel where there is one)."""
    m = "hermite" if method == "polynomial" else method
    before, after = I.window(m)
    rates = I.uses_rates(m)
    seg, lo, hi, key = None, 1.0, 0.0, None
    k, n = 0, len(ts)
    t0 = time.perf_counter()
    for j in range(steps):
        t = j * dt
        horizon = t + period
        while k < n and ts[k] <= horizon:
            k += 1  # the samples the stream holds: ts[:k]
        if not lo <= t < hi or (after and key[1] < min(k - 1, key[0] + 1 + after)):
            # the interval holding t, the one after a sample time once it is held (as the stream)
            i = max(0, min(bisect_right(ts, t, 0, k) - 1, k - 2))
            a, b = max(0, i - before), min(k - 1, i + 1 + after)
            seg = compiled(
                build_segment(m, ts[a : b + 1], qs[a : b + 1], ws[a : b + 1] if rates else None, i - a)
            )
            lo, hi, key = ts[i], ts[i + 1], (i, b)
        seg(t)
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--sample-rate", type=float, default=100.0)
    ap.add_argument("--step", type=float, default=0.001)
    ap.add_argument("--methods", default="linear,slerp,hermite,polynomial,squad")
    a = ap.parse_args(argv)
    header("stream_step.py")
    ts, qs, ws = samples(a.seconds, a.sample_rate)
    steps = int(round(a.seconds / a.step))
    period = 1.0 / a.sample_rate
    print(
        f"{a.sample_rate:g} Hz samples one ahead, outputs every {a.step * 1e3:g} ms, "
        f"{steps} steps, best of {a.repeat}.\n"
    )
    print("| method | stream us/step | anchor us/step | stream's own us/step | own / anchor |")
    print("|---|---|---|---|---|")
    for method in a.methods.split(","):
        st = an = float("inf")
        for _ in range(a.repeat):  # interleaved: a load change hits both alike
            st = min(st, run_stream(method, ts, qs, ws, steps, a.step, period))
            an = min(an, run_anchor(method, ts, qs, ws, steps, a.step, period))
        st, an = st / steps * 1e6, an / steps * 1e6
        print(f"| {method} | {st:.2f} | {an:.2f} | {st - an:.2f} | {(st - an) / an:.2f} |")
    footer()


if __name__ == "__main__":
    main()
