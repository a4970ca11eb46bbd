"""Accuracy per cost of the attitude integrators, against scipy's DOP853, in one run.

    .venv/bin/python bench/dynamics.py            # full table (~1 min on one core)
    .venv/bin/python bench/dynamics.py --quick    # fewer settings

Problems (closed forms, as in tests/test_dynamics.py):

* ``tumble``: torque-free asymmetric body I = diag(1, 2, 3) kg.m2,
  w0 = (0.5, 0, 1.0) rad/s, 100 s, outputs every second. Errors: body rate
  against the Jacobi elliptic solution (rad/s), and the drift of the inertial
  angular momentum |H(t) - H(0)| / |H(0)| (its direction is the attitude's
  closed-form part).
* ``slew``: constant torque 0.05 N.m about principal axis 2 from rest, 20 s,
  outputs every second. Error: attitude angle against theta = tau t^2 / (2 I).

For each method and setting: wall time (best of 3), evaluations of the
right-hand side (Euler's equations + kinematics), and the error. scipy's
``solve_ivp(method="DOP853", dense_output=False, t_eval=...)`` integrates the
same 7-state (q, w) with the same right-hand side written in numpy.

Then the float fast path: ``rigid_body_step`` per call, against two anchors
measured in the same run: one ``_scalar.qmul`` call and an empty Python
function call.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import timeit

import numpy as np
from scipy.integrate import solve_ivp
from scipy.special import ellipj

from attitude_fmu import _scalar
from attitude_fmu import quaternion as Q
from attitude_fmu.dynamics import angular_momentum, propagate, rigid_body_step, scalar_inertia

I_ASYM = np.array([1.0, 2.0, 3.0])
Q0 = Q.from_rotvec([0.2, -0.4, 0.7])


def jacobi_rates(I, w0, t):
    """Body rates of the torque-free body, w0 = (a, 0, c), M^2 > 2 E I2 (Landau & Lifshitz sec. 37)."""
    I1, I2, I3 = I
    a, _, c = w0
    E2 = I1 * a * a + I3 * c * c
    M2 = (I1 * a) ** 2 + (I3 * c) ** 2
    assert M2 > E2 * I2
    k2 = (I2 - I1) * (E2 * I3 - M2) / ((I3 - I2) * (M2 - E2 * I1))
    rate = math.sqrt((I3 - I2) * (M2 - E2 * I1) / (I1 * I2 * I3))
    sn, cn, dn, _ = ellipj(rate * t, k2)
    return np.stack([math.sqrt((E2 * I3 - M2) / (I1 * (I3 - I1))) * cn,
                     math.sqrt((E2 * I3 - M2) / (I2 * (I3 - I2))) * sn,
                     math.sqrt((M2 - E2 * I1) / (I3 * (I3 - I1))) * dn], axis=-1)


def problems():
    w_tumble = np.array([0.5, 0.0, 1.0])
    t_tumble = np.linspace(0.0, 100.0, 101)
    w_truth = jacobi_rates(I_ASYM, w_tumble, t_tumble)

    def err_tumble(q, w):
        H = angular_momentum(q, w, I_ASYM)
        return (np.max(np.abs(w - w_truth)),
                np.max(np.linalg.norm(H - H[0], axis=-1)) / np.linalg.norm(H[0]))

    tau = np.array([0.0, 0.05, 0.0])
    t_slew = np.linspace(0.0, 20.0, 21)
    q_truth = Q.multiply(Q0, Q.from_axis_angle([0, 1.0, 0], 0.5 * 0.05 / I_ASYM[1] * t_slew ** 2))

    def err_slew(q, w):
        return (np.max(Q.angle_between(q, q_truth)), None)

    return {
        "tumble": dict(w0=w_tumble, t=t_tumble, torque=None, err=err_tumble,
                       cols=("rate err rad/s", "H drift rel")),
        "slew": dict(w0=np.zeros(3), t=t_slew, torque=tau, err=err_slew,
                     cols=("angle err rad", "")),
    }


def scipy_run(p, rtol):
    J = np.diag(I_ASYM)
    Jinv = np.linalg.inv(J)
    tau = np.zeros(3) if p["torque"] is None else p["torque"]

    def rhs(t, y):
        q, w = y[:4], y[4:]
        qd = 0.5 * Q.multiply(q, np.append(w, 0.0))
        wd = Jinv @ (tau - np.cross(w, J @ w))
        return np.concatenate([qd, wd])
    sol = solve_ivp(rhs, (p["t"][0], p["t"][-1]), np.concatenate([Q0, p["w0"]]),
                    method="DOP853", t_eval=p["t"], rtol=rtol, atol=rtol * 1e-2)
    y = sol.y.T
    return Q.normalize(y[:, :4]), y[:, 4:], sol.nfev, len(sol.t)


def timed(fn, repeat=3):
    best, out = math.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def settings(quick):
    if quick:
        return {"rk4": [0.05, 0.01], "rkmk4": [0.05, 0.01], "splitting": [0.01, 0.002],
                "dopri5": [1e-8, 1e-11], "scipy DOP853": [1e-8, 1e-11]}
    return {"rk4": [0.1, 0.05, 0.02, 0.01, 0.005],
            "rkmk4": [0.1, 0.05, 0.02, 0.01, 0.005],
            "splitting": [0.02, 0.01, 0.005, 0.002],
            "dopri5": [1e-6, 1e-8, 1e-10, 1e-12],
            "scipy DOP853": [1e-6, 1e-8, 1e-10, 1e-12]}


def accuracy_table(quick):
    rows = []
    for pname, p in problems().items():
        print(f"\n## {pname}: {p['t'][-1]:g} s, {len(p['t'])} outputs")
        c1, c2 = p["cols"]
        print(f"{'method':<13} {'setting':>12} {'time ms':>9} {'RHS evals':>10} {'steps':>7} "
              f"{c1:>15} {c2:>12}")
        for method, values in settings(quick).items():
            for v in values:
                if method == "scipy DOP853":
                    sec, (q, w, nfev, _) = timed(lambda: scipy_run(p, v))
                    steps, label = "", f"rtol {v:.0e}"
                    # scipy's nfev counts every RHS call
                    rhs = nfev
                else:
                    kw = dict(rtol=v, atol=v * 1e-2) if method == "dopri5" else dict(step=v)
                    st = {}
                    sec, (q, w) = timed(lambda: propagate(Q0, p["w0"], p["t"], I_ASYM,
                                                          torque=p["torque"], method=method,
                                                          stats=st, **kw))
                    steps, rhs = st["steps"], st["rhs"]
                    label = f"rtol {v:.0e}" if method == "dopri5" else f"h {v:g}"
                e1, e2 = p["err"](q, w)
                rhs_s = f"{rhs}" if method != "splitting" else "-"
                e2s = "" if e2 is None else f"{e2:.1e}"
                print(f"{method:<13} {label:>12} {sec * 1e3:9.1f} {rhs_s:>10} {steps!s:>7} "
                      f"{e1:15.1e} {e2s:>12}")
                rows.append((pname, method, v, sec, e1))
        print("(the splitting evaluates no right-hand side: 5 exact axis turns per step)")
    return rows


def equal_error_summary(rows):
    """Cheapest setting of each method reaching each target error, vs scipy DOP853's."""
    print("\n## time to reach an error (cheapest setting in the sweep), ratio to scipy DOP853")
    targets = {"tumble": (1e-6, 1e-9), "slew": (1e-6, 1e-9)}
    for pname, tgts in targets.items():
        for tgt in tgts:
            best = {}
            for pn, m, v, sec, e in rows:
                if pn == pname and e <= tgt:
                    best[m] = min(best.get(m, math.inf), sec)
            ref = best.get("scipy DOP853")
            parts = []
            for m in ("rk4", "rkmk4", "splitting", "dopri5", "scipy DOP853"):
                if m in best:
                    ratio = "" if ref is None else f" ({best[m] / ref:.2f}x)"
                    parts.append(f"{m} {best[m] * 1e3:.1f} ms{ratio}")
                else:
                    parts.append(f"{m} not reached")
            print(f"{pname} err <= {tgt:.0e}: " + "; ".join(parts))


def step_cost():
    print("\n## float fast path: one rigid_body_step (h = 1 ms, constant torque, full inertia)")
    J, Ji = scalar_inertia([[1.2, 0.1, 0.0], [0.1, 2.0, 0.05], [0.0, 0.05, 2.6]])
    q = tuple(float(x) for x in Q0)
    w, tau = (0.1, -0.2, 0.3), (0.01, 0.0, -0.02)
    p = (0.1, 0.2, 0.3, 0.927)

    def empty(a, b):
        return a

    def per_call(stmt, n):
        return min(timeit.repeat(stmt, number=n, repeat=5)) / n
    qmul_cost = per_call(lambda: _scalar.qmul(q, p), 200_000)
    call_cost = per_call(lambda: empty(q, p), 200_000)
    print(f"anchor: _scalar.qmul {qmul_cost * 1e6:.3f} us, empty call {call_cost * 1e6:.3f} us")
    print(f"{'method':<10} {'us/step':>8} {'x qmul':>7} {'x call':>7}")
    for m in ("rk4", "rkmk4", "splitting", "dopri5"):
        c = per_call(lambda: rigid_body_step(q, w, 0.001, tau, J, Ji, m), 20_000)
        print(f"{m:<10} {c * 1e6:8.2f} {c / qmul_cost:7.1f} {c / call_cost:7.1f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two settings per method")
    args = ap.parse_args(argv)
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}")
    rows = accuracy_table(args.quick)
    equal_error_summary(rows)
    step_cost()


if __name__ == "__main__":
    main()
