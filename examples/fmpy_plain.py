"""Attitude.fmu with nothing but fmpy and numpy (no attitude_fmu import).

A body spins at a constant body rate ``w``; its attitude is known exactly,
``q(t) = q0 (x) exp([w t / 2, 0])``. Samples of it at 10 Hz are streamed
into the FMU's ``sample.*`` inputs one sample ahead of time (what a
look-ahead producer or a recorded file gives), the FMU interpolates them
(``method = hermite``, cubic with rates) at every 1 ms communication step, and
the result is compared with the exact attitude.

Conventions of the FMU: quaternion ``[x, y, z, w]`` scalar last (``q[4]`` is
the scalar), Hamilton product, reference to body; body rate in body axes
(rad/s); times in s.

fmpy applies an input signal given as a structured array (``time`` then input
names) at the start of each step, interpolating linearly between its rows;
two rows at the same time make a switch. So each sample is held from one
time tag to the next, and the first sample is seen at initialization, the
second by the first step.

Usage::

    .venv/bin/python examples/fmpy_plain.py [--fmu dist/Attitude.fmu] [-o out/fmpy_plain.csv]
"""

import argparse
import os
import sys

import numpy as np
from fmpy import simulate_fmu

W = np.array([0.3, -0.2, 0.5])  # rad/s, body rate (constant)
Q0 = np.array([0.1, 0.2, 0.3, 0.9])  # initial attitude (normalized below)
PERIOD = 0.1  # s, sample period (10 Hz)
STOP = 2.0  # s
STEP = 0.001  # s, communication step


def qmul(p, q):
    """Hamilton product of scalar-last quaternions, shapes (..., 4)."""
    pv, pw = p[..., :3], p[..., 3:]
    qv, qw = q[..., :3], q[..., 3:]
    return np.concatenate(
        [pw * qv + qw * pv + np.cross(pv, qv), pw * qw - np.sum(pv * qv, axis=-1, keepdims=True)], axis=-1
    )


def exact(t):
    """Exact attitude at times ``t`` (N,): q0 (x) exp([w t / 2, 0])."""
    half = 0.5 * np.linalg.norm(W) * np.asarray(t)[:, None]
    axis = W / np.linalg.norm(W)
    delta = np.concatenate([np.sin(half) * axis, np.cos(half)], axis=-1)
    return qmul(Q0 / np.linalg.norm(Q0), delta)


def input_signal(t_samples):
    """fmpy input array streaming sample k over [t[k-1], t[k]) (one sample ahead)."""
    q = exact(t_samples)
    names = (
        [f"sample.q[{i}]" for i in range(1, 5)]
        + [f"sample.w[{i}]" for i in range(1, 4)]
        + ["sample.t"]
        + [f"torque[{i}]" for i in range(1, 4)]
    )

    def row(time, k):
        return (time, *q[k], *W, t_samples[k], 0.0, 0.0, 0.0)

    # initialization (before t = 0) sees sample 0, the first step sample 1
    rows = [row(-1.0, 0), row(0.0, 0), row(0.0, 1)]
    for k in range(2, len(t_samples)):  # switch from sample k-1 to k at t[k-1]
        rows += [row(t_samples[k - 1], k - 1), row(t_samples[k - 1], k)]
    rows.append(row(t_samples[-1] + 1e3, len(t_samples) - 1))
    return np.array(rows, dtype=[("time", float)] + [(n, float) for n in names])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu", default=os.path.join(os.path.dirname(__file__), "..", "dist", "Attitude.fmu"))
    ap.add_argument(
        "-o", "--output", default=os.path.join(os.path.dirname(__file__), "..", "out", "fmpy_plain.csv")
    )
    args = ap.parse_args()

    t_samples = PERIOD * np.arange(int(round(STOP / PERIOD)) + 2)
    outputs = [f"q[{i}]" for i in range(1, 5)] + [f"w[{i}]" for i in range(1, 4)] + ["extrapolating"]
    res = simulate_fmu(
        args.fmu,
        start_time=0.0,
        stop_time=STOP,
        output_interval=STEP,
        start_values={"method": "hermite"},
        input=input_signal(t_samples),
        output=outputs,
        fmi_type="CoSimulation",
        debug_logging=True,
    )  # the FMU logs warnings and errors only
    if res["time"][-1] < STOP - 1e-9:
        sys.exit(f"the FMU stopped at t = {res['time'][-1]} s (see its log above)")

    q = np.stack([res[f"q[{i}]"] for i in range(1, 5)], axis=-1)
    w = np.stack([res[f"w[{i}]"] for i in range(1, 4)], axis=-1)
    truth = exact(res["time"])
    # sign-invariant rotation angle between the FMU's attitude and the exact one:
    # |q - t| = 2 sin(angle/4), |q + t| = 2 cos(angle/4) (stable at every angle, unlike arccos)
    minus, plus = np.linalg.norm(q - truth, axis=-1), np.linalg.norm(q + truth, axis=-1)
    angle = 4.0 * np.arctan2(np.minimum(minus, plus), np.maximum(minus, plus))
    print(
        f"{len(res)} steps to t = {res['time'][-1]} s; attitude error max {angle.max():.2e} rad, "
        f"rate error max {np.abs(w - W).max():.2e} rad/s; extrapolating at any step: "
        f"{bool(res['extrapolating'][1:].any())}"
    )

    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    np.savetxt(
        args.output,
        np.column_stack([res["time"], q, w]),
        delimiter=",",
        comments="",
        header="time,q[1],q[2],q[3],q[4],w[1],w[2],w[3]",
        fmt="%.17g",
    )
    print(f"wrote {args.output}")


if __name__ == "__main__":
    code = 0
    try:
        main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (print(exc.code) or 1)
    # pythonfmu 0.7.0's library faults in its exit-time finalizer after the
    # interpreter is gone (an upstream bug, harmless to the results): leave
    # without running the finalizers. Do the same at the end of your own scripts.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
