"""Per-step cost of Attitude.fmu under fmpy, as a ratio to a pass-through pythonfmu FMU.

Both FMUs are built in this run (into a temporary directory) and simulated by
``fmpy.simulate_fmu`` with the same input signal (samples of a spin-plus-coning
motion at 10 Hz streamed one sample ahead through ``sample.*``, a constant
``torque``) and the same recorded outputs (``q[1..4]``, ``w[1..3]``), stepping
at 1 ms. The pass-through FMU (bench/passthrough/PassThrough.py) copies
``sample.q``/``sample.w`` to ``q``/``w``: the floor any pythonfmu FMU of this
interface pays under fmpy. Budget (DESIGN.md): <= 1.5x for the interpolation
methods, <= 3x for ``propagate``.

Usage::

    .venv/bin/python bench/fmu_step.py [--steps 20000] [--repeat 3] [--sample-rate 10]

Prints one line per method: microseconds per step (best of the repeats) and
the ratio to the pass-through measured in the same run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
BUDGET = {"linear": 1.5, "slerp": 1.5, "hermite": 1.5, "polynomial": 1.5, "squad": 1.5,
          "propagate": 3.0}
OUTPUTS = [f"q[{i}]" for i in range(1, 5)] + [f"w[{i}]" for i in range(1, 4)]


def build_passthrough(dest: Path) -> Path:
    cmd = [sys.executable, "-m", "pythonfmu", "build", "-f",
           str(HERE / "passthrough" / "PassThrough.py"), "-d", str(dest), "--no-external-tool"]
    subprocess.run(cmd, check=True, capture_output=True)
    return dest / "PassThrough.fmu"


def run(fmu, inputs, stop, step, start_values):
    from fmpy import simulate_fmu
    t0 = time.perf_counter()
    res = simulate_fmu(str(fmu), stop_time=stop, output_interval=step, input=inputs,
                       output=OUTPUTS, start_values=start_values, fmi_type="CoSimulation",
                       validate=False)
    el = time.perf_counter() - t0
    return el, res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="steps of 1 ms per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs per FMU (best is kept)")
    ap.add_argument("--sample-rate", type=float, default=10.0,
                    help="samples per second streamed (Hz, default 10)")
    args = ap.parse_args(argv)
    from attitude_fmu.fmu_tools import build_fmu, sample_inputs, spin_coning

    step = 1e-3
    stop = args.steps * step
    period = 1.0 / args.sample_rate
    t = period * np.arange(int(round(stop / period)) + 3)
    q, w = spin_coning(t)
    inputs = sample_inputs(t, q, w, ahead=1, torque=(0.01, -0.02, 0.005))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        anchor = build_passthrough(tmp)
        fmu = build_fmu(tmp)
        cases = [("pass-through", anchor, {})]
        for m in BUDGET:
            params = {"method": m}
            if m == "propagate":
                params.update({"J[1,1]": 3.0, "J[2,2]": 2.0, "J[3,3]": 1.5})
            cases.append((m, fmu, params))
        best = {}
        for r in range(args.repeat):       # interleaved repeats: drifts hit every case alike
            for name, path, params in cases:
                el, res = run(path, inputs, stop, step, params)
                assert len(res) == args.steps + 1, (name, len(res))
                best[name] = min(best.get(name, np.inf), el / args.steps)
    base = best["pass-through"]
    print(f"fmpy simulate_fmu, {args.steps} steps of 1 ms, samples at {args.sample_rate:g} Hz, "
          f"best of {args.repeat}")
    print(f"{'FMU / method':<14} {'us/step':>8} {'ratio':>6} {'budget':>6}")
    print(f"{'pass-through':<14} {base * 1e6:8.2f} {1.0:6.2f} {'':>6}")
    ok = True
    for m, b in BUDGET.items():
        ratio = best[m] / base
        ok &= ratio <= b
        print(f"{m:<14} {best[m] * 1e6:8.2f} {ratio:6.2f} {b:6.1f}{'' if ratio <= b else '  OVER'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
