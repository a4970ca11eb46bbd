"""Helpers of the FMU tests: the truth, input schedules, subprocess hosts.

The FMU runs under fmpy in the test process (one build per session), and in
fresh subprocesses for libcosimpy, ecospy, the bad-input cases and anything
that must not share a process with other loaded FMUs (pythonfmu FMUs that
share a module name cannot coexist in one process, see FMI-NOTES.md).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from attitude_fmu.fmu_interface import OUTPUTS
from attitude_fmu.testing import angle_error as att_angle  # noqa: F401 (the FMU tests import it from here)

HERE = Path(__file__).resolve().parent
OUT_NAMES = list(OUTPUTS)


def quats(res):
    return np.stack([res[f"q[{i}]"] for i in range(1, 5)], axis=-1)


def rates(res):
    return np.stack([res[f"w[{i}]"] for i in range(1, 4)], axis=-1)


def held_values(inputs, t):
    """Input values a master applies at step start ``t`` (after a switch at ``t``)."""
    times = inputs["time"]
    i = int(np.searchsorted(times, t + 1e-12 * max(1.0, abs(t)), side="right")) - 1
    i = max(i, 0)
    return {n: float(inputs[n][i]) for n in inputs.dtype.names if n != "time"}


def initial_values(inputs, start):
    """Input values at initialization (before the switch at ``start``)."""
    times = inputs["time"]
    i = int(np.searchsorted(times, start - 1e-12 * max(1.0, abs(start)), side="left")) - 1
    i = max(i, 0)
    return {n: float(inputs[n][i]) for n in inputs.dtype.names if n != "time"}


def compile_c(source: Path, dest_dir: Path) -> Path:
    """``source`` (a C host of the FMU) compiled with gcc into ``dest_dir``; the executable's path."""
    cc = shutil.which("gcc") or shutil.which("cc")
    assert cc is not None, "gcc is needed (./build.sh installs it)"
    exe = dest_dir / "host"
    subprocess.run(
        [cc, "-O2", "-Wall", "-o", str(exe), str(source), "-ldl", "-lm"], check=True, capture_output=True
    )
    return exe


def run_script(code: str, *, timeout=120, cwd=None) -> subprocess.CompletedProcess:
    """Run Python ``code`` in a fresh interpreter (tests dir on sys.path).

    A script that runs to its end leaves through ``fmu_tools.exit_now(0)``:
    pythonfmu 0.7.0's library corrupts a Python host's heap in its exit-time
    finalizer (see ``exit_now``), an upstream fault after every FMI call has
    returned; the hosts here judge our FMU, so they stop before it. A script
    that raises or calls ``sys.exit`` still exits the ordinary way.
    """
    # imported first: a host may replace `attitude_fmu` by the FMU's copy and delete it
    prelude = (
        f"import sys\nsys.path.insert(0, {str(HERE)!r})\n"
        "from attitude_fmu.fmu_tools import exit_now as _exit_now\n"
    )
    epilogue = "\n_exit_now(0)\n"
    return subprocess.run(
        [sys.executable, "-c", prelude + textwrap.dedent(code) + epilogue],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
    )


# --------------------------------------------------------------- manual hosts
def host_libcosim(fmu, inputs, params, stop, step, out_file):
    """Step ``fmu`` under libcosimpy with the held ``inputs``; save outputs to ``out_file``."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    ns = int(round(step * 1e9))
    ex = CosimExecution.from_step_size(step_size=ns)
    idx = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path=str(fmu), instance_name="att"))
    manip = CosimManipulator.create_override()
    ex.add_manipulator(manipulator=manip)
    obs = CosimObserver.create_last_value()
    ex.add_observer(observer=obs)
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    for name, value in params.items():
        if isinstance(value, str):
            ex.string_initial_value(idx, vr[name], value)
        elif isinstance(value, int):
            ex.integer_initial_value(idx, vr[name], value)
        else:
            ex.real_initial_value(idx, vr[name], float(value))
    for name, value in initial_values(inputs, 0.0).items():
        ex.real_initial_value(idx, vr[name], value)
    out_vr = [vr[n] for n in OUT_NAMES]
    rows = []
    n_steps = int(round(stop / step))
    for k in range(n_steps):
        t = k * step
        vals = held_values(inputs, t)
        manip.slave_real_values(idx, [vr[n] for n in vals], list(vals.values()))
        ex.step()
        rows.append([(k + 1) * step] + list(obs.last_real_values(idx, out_vr)))
    np.save(out_file, np.array(rows))


def host_ecos(fmu, inputs, params, stop, step, out_file):
    """Step ``fmu`` under ecospy with the held ``inputs``; save outputs to ``out_file``."""
    from ecospy import EcosSimulation, EcosSimulationStructure

    ss = EcosSimulationStructure()
    ss.add_model("att", str(fmu))
    init = {f"att::{k}": (float(v) if isinstance(v, float) else v) for k, v in params.items()}
    init.update({f"att::{k}": v for k, v in initial_values(inputs, 0.0).items()})
    ss.add_parameter_set("init", init)
    rows = []
    with EcosSimulation(structure=ss, step_size=step) as sim:
        sim.init(parameter_set="init")
        n_steps = int(round(stop / step))
        for k in range(n_steps):
            t = k * step
            for name, value in held_values(inputs, t).items():
                sim.set_real(f"att::{name}", value)
            sim.step()
            rows.append([(k + 1) * step] + [sim.get_real(f"att::{n}") for n in OUT_NAMES])
        sim.terminate()
    np.save(out_file, np.array(rows))


def run_host(host, fmu, inputs, params, stop, step, tmp_path):
    """Run ``host_libcosim`` or ``host_ecos`` in a subprocess; rows (time, q, w)."""
    inp = tmp_path / f"{host}_in.npy"
    out = tmp_path / f"{host}_out.npy"
    np.save(inp, inputs)
    proc = run_script(f"""
        import json, numpy as np, fmu_helpers
        fmu_helpers.{host}({str(fmu)!r}, np.load({str(inp)!r}), json.loads({json.dumps(json.dumps(params))}),
                           {stop!r}, {step!r}, {str(out)!r})
        print("HOST-DONE")
    """)
    assert proc.returncode == 0 and "HOST-DONE" in proc.stdout, (
        f"{host} exited {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-3000:]}"
    )
    return np.load(out)
