"""Per-step cost of Attitude.fmu as a ratio to a pass-through pythonfmu FMU.

Both FMUs are built in this run (into a temporary directory). Each case streams
samples of a spin-plus-coning motion (``--sample-rate``, default 10 Hz) one
sample ahead through ``sample.*`` with a constant ``torque``, stepping at
1 ms. The pass-through FMU (bench/passthrough/PassThrough.py) copies
``sample.q``/``sample.w`` to ``q``/``w``: the floor any pythonfmu FMU of this
interface pays. Budget (DESIGN.md): <= 1.5x for the interpolation methods,
<= 3x for ``propagate``.

Drivers (``--driver``):

- ``direct`` (default): fmpy's ``FMU2Slave`` driven by hand, one
  ``fmi2SetReal`` of the 11 inputs, ``fmi2DoStep`` and one ``fmi2GetReal`` of
  the 7 Real outputs per step: the FMU's own cost, what DESIGN.md budgets.
- ``simulate``: ``fmpy.simulate_fmu`` (its input handling costs more than
  either FMU and dilutes the ratio).

It also times instantiate + setupExperiment + enter/exitInitializationMode +
freeInstance (``--instances`` cycles) against the pass-through.

Usage::

    .venv/bin/python bench/fmu_step.py [--steps 20000] [--repeat 3] [--sample-rate 10]
                                       [--driver direct|simulate] [--instances 50]

Prints one line per method: microseconds per step (best of the repeats) and
the ratio to the pass-through measured in the same run.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _report import footer, header

from attitude_fmu.fmu_tools import pythonfmu_build

HERE = Path(__file__).resolve().parent
BUDGET = {"linear": 1.5, "slerp": 1.5, "hermite": 1.5, "polynomial": 1.5, "squad": 1.5, "propagate": 3.0}


def build_passthrough(dest: Path) -> Path:
    return pythonfmu_build(HERE / "passthrough" / "PassThrough.py", dest, "--no-external-tool")


def run_simulate(fmu, inputs, stop, step, start_values, outputs):
    from fmpy import simulate_fmu

    t0 = time.perf_counter()
    res = simulate_fmu(
        str(fmu),
        stop_time=stop,
        output_interval=step,
        input=inputs,
        output=outputs,
        start_values=start_values,
        fmi_type="CoSimulation",
        validate=False,
    )
    el = time.perf_counter() - t0
    assert len(res) == int(round(stop / step)) + 1
    return el


class Direct:
    """One extracted FMU driven through fmpy's FMU2Slave."""

    def __init__(self, fmu, tmp, inputs_names, output_names):
        from fmpy import extract, read_model_description

        self.md = read_model_description(str(fmu))
        self.unzip = extract(str(fmu), unzipdir=str(tmp / Path(fmu).stem))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.in_vr = [self.vr[n] for n in inputs_names]
        self.out_vr = [self.vr[n] for n in output_names]

    def instance(self, params):
        from fmpy.fmi2 import FMU2Slave

        inst = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.unzip,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName="bench",
        )
        inst.instantiate()
        inst.setupExperiment(startTime=0.0)
        inst.enterInitializationMode()
        for k, v in params.items():
            if isinstance(v, str):
                inst.setString([self.vr[k]], [v])
            else:
                inst.setReal([self.vr[k]], [float(v)])
        return inst

    def run(self, params, rows, step):
        inst = self.instance(params)
        in_vr, out_vr = self.in_vr, self.out_vr
        inst.setReal(in_vr, rows[0])
        inst.exitInitializationMode()
        set_real, do_step, get_real = inst.setReal, inst.doStep, inst.getReal
        t0 = time.perf_counter()
        for k in range(1, len(rows)):
            set_real(in_vr, rows[k])
            do_step((k - 1) * step, step)
            get_real(out_vr)
        el = time.perf_counter() - t0
        inst.terminate()
        inst.freeInstance()
        return el

    def cycles(self, params, n):
        t0 = time.perf_counter()
        for _ in range(n):
            inst = self.instance(params)
            inst.exitInitializationMode()
            inst.terminate()
            inst.freeInstance()
        return (time.perf_counter() - t0) / n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000, help="steps of 1 ms per run")
    ap.add_argument("--repeat", type=int, default=3, help="runs per FMU (best is kept)")
    ap.add_argument(
        "--sample-rate", type=float, default=10.0, help="samples per second streamed (Hz, default 10)"
    )
    ap.add_argument("--driver", choices=["direct", "simulate"], default="direct")
    ap.add_argument(
        "--instances", type=int, default=50, help="instantiate/initialize/free cycles timed (0: skip)"
    )
    args = ap.parse_args(argv)
    from attitude_fmu import fmu_interface as FI
    from attitude_fmu.fmu_tools import build_fmu, exit_now, sample_inputs, spin_coning

    step = 1e-3
    stop = args.steps * step
    period = 1.0 / args.sample_rate
    t = period * np.arange(int(round(stop / period)) + 3)
    q, w = spin_coning(t)
    inputs = sample_inputs(t, q, w, ahead=1, torque=(0.01, -0.02, 0.005))
    names = list(FI.INPUTS)
    # the held inputs at each step start (k = 0: initialization), as a master sets them
    rows = []
    for k in range(args.steps + 1):
        tk = k * step
        i = int(np.searchsorted(inputs["time"], tk + 1e-12, side="right")) - 1
        if k == 0:
            i = int(np.searchsorted(inputs["time"], -1e-12, side="left")) - 1
        rows.append([float(inputs[n][max(i, 0)]) for n in names])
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
        drivers = {}
        if args.driver == "direct":
            drivers = {
                anchor: Direct(anchor, tmp, names, list(FI.OUTPUTS)),
                fmu: Direct(fmu, tmp, names, list(FI.OUTPUTS)),
            }
        best = {}
        for _r in range(args.repeat):  # interleaved repeats: drifts hit every case alike
            for name, path, params in cases:
                if args.driver == "direct":
                    el = drivers[path].run(params, rows, step)
                else:
                    el = run_simulate(path, inputs, stop, step, params, list(FI.OUTPUTS))
                best[name] = min(best.get(name, np.inf), el / args.steps)
        cyc = {}
        if args.instances and args.driver == "direct":
            for _r in range(args.repeat):
                for name, path, params in (cases[0], ("hermite", fmu, {"method": "hermite"})):
                    c = drivers[path].cycles(params, args.instances)
                    cyc[name] = min(cyc.get(name, np.inf), c)
    base = best["pass-through"]
    import fmpy

    header("fmu_step.py", fmpy=fmpy.__version__)
    print(
        f"{args.driver} driver, {args.steps} steps of 1 ms, samples at "
        f"{args.sample_rate:g} Hz, best of {args.repeat} interleaved runs\n"
    )
    print("| FMU / method | us/step | ratio to pass-through | budget |")
    print("|---|---:|---:|---:|")
    print(f"| pass-through | {base * 1e6:.2f} | 1.00 | |")
    ok = True
    for m, b in BUDGET.items():
        ratio = best[m] / base
        ok &= ratio <= b
        print(f"| {m} | {best[m] * 1e6:.2f} | {ratio:.2f} | {b:.1f}{'' if ratio <= b else ' OVER'} |")
    if cyc:
        print(
            f"\nInstantiate + initialize + free: pass-through {cyc['pass-through'] * 1e3:.2f} ms, "
            f"Attitude (hermite) {cyc['hermite'] * 1e3:.2f} ms "
            f"({cyc['hermite'] / cyc['pass-through']:.2f}x)."
        )
    footer()
    sys.stdout.flush()
    exit_now(0 if ok else 1)  # a host that loaded pythonfmu FMUs ends here (fmu_tools.exit_now)


if __name__ == "__main__":
    main()
