"""How values cross the FMU boundary: the C front serves the per-step values (issues 9, 15).

The FMU's Linux binary is a C front (fmu/shim/attitude_shim.c) over pythonfmu's
binary. In step mode it stores fmi2SetReal of the inputs and answers
fmi2GetReal of the Real outputs (published by the slave after each step)
without entering Python; every other call goes to the Python slave, which then
reads and writes the same per-instance buffer. That must change nothing a
master can see. The truth is the same FMU run through pythonfmu's own binary
(shipped inside it as ``Attitude_pythonfmu.so``, loadable by a Python host),
where every call goes to Python: one script of FMI calls (setReal of inputs
interleaved with getReal of those inputs, inputs set in Initialization Mode,
partial and mixed value-reference lists, FMU states restored and serialized,
refused steps, fmi2Reset, fmi2Terminate, two instances interleaved) runs in
three hosts, fmpy on the front, fmpy on pythonfmu's binary and a C host
(tests/fmi_script_host.c) on the front, and every result must agree to the
bit; the results are also checked against what FMI 2.0 says they must be.
Every host runs in a subprocess.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import zipfile
from urllib.parse import quote

import pytest
from fmu_helpers import HERE, compile_c, run_script

from attitude_fmu import fmu_interface as FI
from attitude_fmu.fmu_tools import build_fmu

VR = {v["name"]: k for k, v in enumerate(FI.VARIABLES)}
INPUTS = [VR[n] for n in FI.INPUTS]  # 0 .. 10: the hot inputs
Q = [VR[f"q[{i}]"] for i in range(1, 5)]
W = [VR[f"w[{i}]"] for i in range(1, 4)]
OUT = Q + W  # the hot outputs
COUNTS = [VR["samples"], VR["accepted"], VR["rejected"]]
SAMPLE_T, TORQUE = VR["sample.t"], [VR[f"torque[{i}]"] for i in range(1, 4)]
Q0, W0, DELAY = [VR[f"q0[{i}]"] for i in range(1, 5)], [VR[f"w0[{i}]"] for i in range(1, 4)], VR["delay"]
H = 0.01  # s, communication step
PERIOD = 0.1  # s, sample period
SPIN = 0.7  # rad/s about body z (instance 0)
SPIN_1 = 0.4  # rad/s (instance 1: its own samples)


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("fmu_transport"))


@pytest.fixture(scope="module")
def unzipped(fmu, tmp_path_factory):
    where = tmp_path_factory.mktemp("fmu_transport_unzip")
    with zipfile.ZipFile(fmu) as z:
        z.extractall(where)
    return where


@pytest.fixture(scope="module")
def script_host(tmp_path_factory):
    return compile_c(HERE / "fmi_script_host.c", tmp_path_factory.mktemp("script_host"))


# ====================================================================== the script
def _sample(k, spin=SPIN):
    """sample.q, sample.w, sample.t of sample k (a spin about body z)."""
    t = k * PERIOD
    return [0.0, 0.0, math.sin(0.5 * spin * t), math.cos(0.5 * spin * t), 0.0, 0.0, spin, t]


def _spin(t, spin=SPIN):
    return [0.0, 0.0, math.sin(0.5 * spin * t), math.cos(0.5 * spin * t)]


class Script:
    """FMI calls as lines "<instance> <command> <args>" (see tests/fmi_script_host.c)."""

    def __init__(self):
        self.lines = []

    def __call__(self, inst, cmd, *args):
        self.lines.append(" ".join([str(inst), cmd] + [_text(a) for a in args]))
        return len(self.lines) - 1  # index of its result

    def set(self, inst, vrs, values):
        return self(inst, "set", len(vrs), *vrs, *values)

    def get(self, inst, vrs):
        return self(inst, "get", len(vrs), *vrs)


def _text(a):
    return "nan" if isinstance(a, float) and a != a else (repr(a) if isinstance(a, float) else str(a))


def _inputs(k, torque=(0.0, 0.0, 0.0), spin=SPIN):
    return _sample(k, spin) + list(torque)


def main_script():
    """The script and the indices of the results the checks look at."""
    s, at = Script(), {}
    # instance 0 and, interleaved with it, instance 1 (other inputs: no crosstalk)
    for i in (0, 1):
        s(i, "inst")
        s(i, "setup", 0.0)
        s(i, "enter")
    a = 0.3
    q0 = [0.0, math.sin(a / 2), 0.0, math.cos(a / 2)]
    w0 = [0.0, 0.0, 0.25]
    s.set(0, Q0 + W0, q0 + w0)
    s.set(0, [DELAY], [0.0])
    at["init_preview"] = s.get(0, OUT)  # outputs in Initialization Mode: q0, w0
    at["delay"] = s.get(0, [DELAY])  # a parameter (its reference is just below the outputs')
    at["params"] = s.get(0, Q0 + W0)
    first = _inputs(0, (0.0, 0.0, 0.1))
    s.set(0, INPUTS, first)  # hot inputs in Initialization Mode: Python, the preview follows
    at["init_inputs"] = s.get(0, INPUTS)
    at["init_sample"] = s.get(0, OUT)
    s.set(1, INPUTS, _inputs(0, (0.2, 0.0, 0.0), SPIN_1))
    for i in (0, 1):
        s(i, "exit")
    at["after_init"] = s.get(0, OUT)
    t, steps = 0.0, []
    for n in range(30):
        k = int(math.floor(n * H / PERIOD + 1e-9)) + 1  # one sample ahead
        u = _inputs(k, (0.0, 0.0, 0.1))
        r = {"set": s.set(0, INPUTS, u), "u": u}
        r["get_in"] = s.get(0, INPUTS)  # an input reads what was set
        r["before"] = s.get(0, OUT)  # setting inputs changes no output
        s.set(1, INPUTS, _inputs(k, (0.2, 0.0, 0.0), SPIN_1))
        if n == 12:  # a partial set, out of order, of hot inputs only
            r["partial"] = s.set(0, [TORQUE[2], VR["sample.q[4]"], SAMPLE_T], [0.1, u[3], u[7]])
            r["partial_get"] = s.get(0, [SAMPLE_T, TORQUE[2]])
        if n == 13:  # a reference twice: the last value holds
            s.set(0, [TORQUE[0], TORQUE[0]], [0.5, 0.0])
            r["dup_get"] = s.get(0, [TORQUE[0]])
        if n == 14:  # hot and not hot in one call (a parameter after initialization: ignored)
            r["mixed_set"] = s.set(0, [TORQUE[1], DELAY], [0.0, 1.0])
            r["mixed_get"] = s.get(0, [TORQUE[1], DELAY, Q[0], SAMPLE_T])
        if n == 10:
            s(0, "sget", 0)
            s(0, "ser", 0)
            r["state_out"] = s.get(0, OUT)
            r["state_in"] = s.get(0, INPUTS)
        r["step"] = s(0, "step", t, H)
        s(1, "step", t, H)
        r["after"] = s.get(0, OUT)
        r["mix"] = s.get(0, [VR["sample.w[2]"], Q[1], DELAY, W[2]])
        r["counts"] = s(0, "geti", 3, *COUNTS)
        r["other"] = s.get(1, OUT)
        steps.append(r)
        t += H
    at["steps"] = steps
    # back to the state after step 10's inputs: outputs and inputs as they were
    s(0, "sset", 0)
    at["restored_out"] = s.get(0, OUT)
    at["restored_in"] = s.get(0, INPUTS)
    rerun = []
    for n in range(10, 14):  # the same steps again: the same outputs, to the bit
        s.set(0, INPUTS, steps[n]["u"])
        if n == 12:
            s.set(0, [TORQUE[2], VR["sample.q[4]"], SAMPLE_T], [0.1, steps[n]["u"][3], steps[n]["u"][7]])
        if n == 13:
            s.set(0, [TORQUE[0], TORQUE[0]], [0.5, 0.0])
        s(0, "step", _time(n), H)
        rerun.append(s.get(0, OUT))
    at["rerun"] = rerun
    # from the serialized state too
    s(0, "deser", 0, 1)
    s(0, "sset", 1)
    at["deser_out"] = s.get(0, OUT)
    at["deser_in"] = s.get(0, INPUTS)
    s(0, "sfree", 0)
    s(0, "sfree", 1)
    # a refused step (a non-finite torque) changes nothing; the outputs read as before
    tn = _time(10)
    at["refused_before"] = s.get(0, OUT)
    s.set(0, TORQUE, [float("nan"), 0.0, 0.0])
    at["refused"] = s(0, "step", tn, H)
    at["refused_after"] = s.get(0, OUT)
    at["refused_in"] = s.get(0, TORQUE)
    s.set(0, TORQUE, [0.0, 0.0, 0.1])
    at["back_in_time"] = s(0, "step", tn - 5 * H, H)
    at["back_after"] = s.get(0, OUT)
    at["resumed"] = s(0, "step", tn, H)
    at["resumed_after"] = s.get(0, OUT)
    # terminated: outputs readable, inputs settable and readable
    s(0, "term")
    at["term_out"] = s.get(0, OUT)
    s.set(0, INPUTS, _inputs(9))
    at["term_in"] = s.get(0, INPUTS)
    # fmi2Reset: a fresh instance behind the same component, the front serving it again
    at["reset"] = s(0, "reset")
    s(0, "setup", 0.0)
    s(0, "enter")
    at["reset_init_out"] = s.get(0, OUT)
    s(0, "exit")
    u = _inputs(1)
    served = s(0, "served")
    s.set(0, INPUTS, u)
    at["reset_in"] = s.get(0, INPUTS)
    at["reset_step"] = s(0, "step", 0.0, H)
    at["reset_out"] = s.get(0, OUT)
    at["served_reset"] = (served, s(0, "served"))  # the new slave attached to the front
    at["other_last"] = s.get(1, OUT)
    at["served"] = [s(i, "served") for i in (0, 1)]
    # the same calls on a new instance
    s(2, "inst")
    s(2, "setup", 0.0)
    s(2, "enter")
    at["fresh_init_out"] = s.get(2, OUT)
    s(2, "exit")
    s.set(2, INPUTS, u)
    s(2, "step", 0.0, H)
    at["fresh_out"] = s.get(2, OUT)
    for i in (0, 1, 2):
        s(i, "free")
    return s, at


def _time(n):
    t = 0.0
    for _ in range(n):
        t += H
    return t


def watch_script():
    """A NaN sample.t after a finite one (set in two calls before one step) is an error."""
    s, at = Script(), {}
    s(0, "inst")
    s(0, "setup", 0.0)
    s(0, "enter")
    s(0, "exit")
    at["no_sample"] = s(0, "step", 0.0, H)  # sample.t is NaN (its start value): no sample
    s.set(0, INPUTS, _sample(0)[:7] + [float("nan"), 0.0, 0.0, 0.0])
    at["still_none"] = s(0, "step", H, H)
    s.set(0, [SAMPLE_T], [0.05])
    s.set(0, [SAMPLE_T], [float("nan")])
    at["nan_after_finite"] = s(0, "step", 2 * H, H)
    at["counts"] = s(0, "geti", 3, *COUNTS)
    s(0, "sget", 0)  # (the state records that a time tag was seen)
    at["served"] = [s(0, "served")]
    s(0, "free")
    return s, at


# ====================================================================== the hosts
_FMPY_HOST = """
import ctypes, gc, json, sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
unzipped, binary, lines, out = sys.argv[1:5]
md = read_model_description(unzipped + "/modelDescription.xml")
inst, state, buf = {}, {}, {}
res = []
def arr(t, xs):
    return (t * len(xs))(*xs)
for line in open(lines).read().splitlines():
    i, cmd, *a = line.split()
    s = inst.get(i)
    d = s.dll if s is not None else None
    c = s.component if s is not None else None
    vals = None
    if cmd == "inst":
        s = inst[i] = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=binary,
                                instanceName="att")
        s.instantiate()
        st = 0
    elif cmd == "setup":
        st = d.fmi2SetupExperiment(c, 0, 0.0, float(a[0]), 0, 0.0)
    elif cmd in ("enter", "exit", "term", "reset"):
        st = getattr(d, {"enter": "fmi2EnterInitializationMode", "exit": "fmi2ExitInitializationMode",
                         "term": "fmi2Terminate", "reset": "fmi2Reset"}[cmd])(c)
    elif cmd == "free":
        d.fmi2FreeInstance(c)
        st = 0
    elif cmd in ("set", "get", "geti"):
        n = int(a[0])
        vr = arr(ctypes.c_uint, [int(x) for x in a[1:1 + n]])
        if cmd == "set":
            st = d.fmi2SetReal(c, vr, n, arr(ctypes.c_double, [float(x) for x in a[1 + n:]]))
        elif cmd == "get":
            v = (ctypes.c_double * n)()
            st = d.fmi2GetReal(c, vr, n, v)
            vals = [float(x) for x in v]
        else:
            v = (ctypes.c_int * n)()
            st = d.fmi2GetInteger(c, vr, n, v)
            vals = [int(x) for x in v]
    elif cmd == "step":
        st = d.fmi2DoStep(c, float(a[0]), float(a[1]), 1)
    elif cmd == "sget":
        state[a[0]] = ctypes.c_void_p()
        st = d.fmi2GetFMUstate(c, ctypes.byref(state[a[0]]))
    elif cmd == "sset":
        st = d.fmi2SetFMUstate(c, state[a[0]])
    elif cmd == "sfree":
        st = d.fmi2FreeFMUstate(c, ctypes.byref(state[a[0]]))
    elif cmd == "ser":
        size = ctypes.c_size_t()
        st = d.fmi2SerializedFMUstateSize(c, state[a[0]], ctypes.byref(size))
        buf[a[0]] = ctypes.create_string_buffer(size.value)
        st |= d.fmi2SerializeFMUstate(c, state[a[0]], buf[a[0]], size.value)
    elif cmd == "served":
        counts = (ctypes.c_ulonglong * 2)()
        fn = getattr(d, "attitude_fmu_front_served", None)
        if fn is not None:
            fn.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_ulonglong)]
        st = -1 if fn is None else fn(c, counts)
        vals = [int(x) for x in counts] if st == 0 else None
    elif cmd == "deser":
        state[a[1]] = ctypes.c_void_p()
        st = d.fmi2DeSerializeFMUstate(c, buf[a[0]], len(buf[a[0]]), ctypes.byref(state[a[1]]))
    else:
        raise SystemExit("unknown command " + line)
    res.append([int(st), vals])
    if cmd in ("inst", "exit", "reset"):  # which transport serves this instance
        slaves = [o for o in gc.get_objects() if hasattr(o, "_front") and hasattr(o, "_u")
                  and type(o).__name__ == "Attitude"]
        res[-1].append(sorted(o._front is not None for o in slaves))
json.dump(res, open(out, "w"))
"""


def _run_fmpy(unzipped, binary, script, tmp_path, tag):
    lines, out = tmp_path / f"{tag}.script", tmp_path / f"{tag}.json"
    lines.write_text("\n".join(script.lines) + "\n")
    proc = run_script(
        f"import sys\nsys.argv = ['host', {str(unzipped)!r}, {binary!r}, {str(lines)!r}, {str(out)!r}]\n"
        + _FMPY_HOST,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return [r[:2] for r in json.loads(out.read_text())], json.loads(out.read_text())


def _run_c(script_host, unzipped, script):
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONPATH", "PYTHONHOME")}
    env["PATH"] = "/usr/bin:/bin"
    from fmpy import read_model_description

    guid = read_model_description(str(unzipped / "modelDescription.xml")).guid
    uri = "file://" + quote(str(unzipped / "resources"))
    proc = subprocess.run(
        [str(script_host), str(unzipped / "binaries" / "linux64" / "Attitude.so"), uri, guid],
        input="\n".join(script.lines) + "\n",
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = proc.stdout.splitlines()
    assert len(rows) == len(script.lines), proc.stderr[-3000:]
    out = []
    for line, row in zip(script.lines, rows):
        status, *vals = row.split()
        cmd = line.split()[1]
        conv = float if cmd == "get" else int
        has = cmd in ("get", "geti") or (cmd == "served" and status == "0")
        out.append([int(status), [conv(v) for v in vals] if has else None])
    return out


def _same(a, b, script):
    """Equal results, to the bit (a NaN equals a NaN); the front's counts aside."""
    assert len(a) == len(b) == len(script.lines)
    for k, (ra, rb) in enumerate(zip(a, b)):
        if script.lines[k].split()[1] == "served":
            continue
        assert ra[0] == rb[0], (k, ra, rb)
        va, vb = ra[1], rb[1]
        assert (va is None) == (vb is None), (k, ra, rb)
        if va is not None:
            assert len(va) == len(vb), (k, ra, rb)
            for x, y in zip(va, vb):
                same = x == y and math.copysign(1, x) == math.copysign(1, y)
                assert same or (x != x and y != y), (k, ra, rb)


@pytest.fixture(scope="module")
def runs(fmu, unzipped, script_host, tmp_path_factory):
    """Results of both scripts in the three hosts."""
    tmp = tmp_path_factory.mktemp("fmu_transport_runs")
    out = {}
    for name, make in (("main", main_script), ("watch", watch_script)):
        script, at = make()
        front, front_full = _run_fmpy(unzipped, "Attitude", script, tmp, name + "_front")
        python, python_full = _run_fmpy(unzipped, "Attitude_pythonfmu", script, tmp, name + "_python")
        c = _run_c(script_host, unzipped, script)
        out[name] = {
            "at": at,
            "front": front,
            "front_full": front_full,
            "python": python,
            "python_full": python_full,
            "c": c,
            "script": script,
        }
    return out


# ====================================================================== the tests
def test_the_front_serves_fmpy_and_a_c_host_and_pythonfmus_binary_does_not(runs):
    """The comparison is not vacuous: under Attitude.so every slave uses the front's buffer
    and the front served setReal and getReal calls itself (in fmpy and in the C host),
    under pythonfmu's own binary no slave does (it has no front: the slave's fallback)."""
    for name in ("main", "watch"):
        r = runs[name]
        marks = [row[2] for row in r["front_full"] if len(row) > 2]
        assert marks and all(m and all(m) for m in marks), marks
        marks = [row[2] for row in r["python_full"] if len(row) > 2]
        assert marks and all(m and not any(m) for m in marks), marks
        for host in ("front", "c"):
            for k in r["at"]["served"]:
                status, (sets, gets) = r[host][k]
                assert status == 0 and sets > 0, (name, host, r[host][k])
                if name == "main":
                    assert gets > 0, (name, host, r[host][k])
        assert all(r["python"][k][0] == -1 for k in r["at"]["served"])
    for host in ("front", "c"):
        before, after = (runs["main"][host][k][1] for k in runs["main"]["at"]["served_reset"])
        assert [a - b for a, b in zip(after, before)] == [1, 1], host


@pytest.mark.parametrize("name", ["main", "watch"])
def test_every_result_is_the_same_through_the_front_in_fmpy_and_in_a_c_host_as_through_python(runs, name):
    r = runs[name]
    _same(r["front"], r["python"], r["script"])
    _same(r["c"], r["python"], r["script"])


def _vals(res, k):
    status, vals = res[k]
    assert status == 0, (k, res[k])
    return vals


@pytest.mark.parametrize("host", ["front", "c"])
def test_the_results_are_what_fmi_says(runs, host):
    """Checked on the front's results (the hosts agree with Python by the test above)."""
    r = runs["main"]
    res, at = r[host], r["at"]
    a = 0.3
    # Initialization Mode: the outputs follow q0, w0, then the sample set there
    q0w0 = [0.0, math.sin(a / 2), 0.0, math.cos(a / 2), 0.0, 0.0, 0.25]
    assert max(abs(x - y) for x, y in zip(_vals(res, at["init_preview"]), q0w0)) < 1e-15
    assert _vals(res, at["delay"]) == [0.0]  # parameters read back (not an output)
    assert _vals(res, at["params"]) == q0w0
    first = _inputs(0, (0.0, 0.0, 0.1))
    assert _vals(res, at["init_inputs"]) == first
    init = _vals(res, at["init_sample"])
    assert max(abs(x - y) for x, y in zip(init, first[:7])) < 1e-15
    assert _vals(res, at["after_init"]) == init
    prev = init
    for n, step in enumerate(at["steps"]):
        u = list(step["u"])
        assert res[step["set"]][0] == 0
        assert _vals(res, step["get_in"]) == u  # an input reads what was set, exactly
        assert _vals(res, step["before"]) == prev  # setting inputs changes no output
        if "partial_get" in step:
            assert _vals(res, step["partial_get"]) == [u[7], 0.1]
        if "dup_get" in step:
            assert _vals(res, step["dup_get"]) == [0.0]
        if "mixed_get" in step:
            got = _vals(res, step["mixed_get"])
            assert got[0] == 0.0 and got[1] == 0.0 and got[3] == u[7]  # delay stays 0 (fixed)
            assert got[2] == prev[0]
        assert res[step["step"]][0] == 0, (n, res[step["step"]])
        after = _vals(res, step["after"])
        assert _vals(res, step["mix"]) == [u[5], after[1], 0.0, after[6]]
        # the streamed spins, interpolated: their attitudes about z (each instance its own)
        t = (n + 1) * H
        assert max(abs(x - y) for x, y in zip(after[:4], _spin(t))) < 1e-6
        other = _vals(res, step["other"])
        assert max(abs(x - y) for x, y in zip(other[:4], _spin(t, SPIN_1))) < 1e-6
        prev = after
    steps = at["steps"]
    # a restored state reads the outputs and inputs it was taken with, and reruns to the bit
    assert _vals(res, at["restored_out"]) == _vals(res, steps[10]["state_out"])
    assert _vals(res, at["restored_in"]) == _vals(res, steps[10]["state_in"])
    for k, idx in enumerate(at["rerun"]):
        assert _vals(res, idx) == _vals(res, steps[10 + k]["after"]), k
    assert _vals(res, at["deser_out"]) == _vals(res, steps[10]["state_out"])
    assert _vals(res, at["deser_in"]) == _vals(res, steps[10]["state_in"])
    # a refused step: Discard, outputs unchanged, the input reads what was set
    before = _vals(res, at["refused_before"])
    assert res[at["refused"]][0] == 2
    assert _vals(res, at["refused_after"]) == before
    got = _vals(res, at["refused_in"])
    assert got[0] != got[0] and got[1:] == [0.0, 0.0]
    assert res[at["back_in_time"]][0] == 2
    assert _vals(res, at["back_after"]) == before
    assert res[at["resumed"]][0] == 0
    assert _vals(res, at["resumed_after"]) == _vals(res, steps[10]["after"])
    # terminated: the last outputs; inputs still read what was set
    assert _vals(res, at["term_out"]) == _vals(res, at["resumed_after"])
    assert _vals(res, at["term_in"]) == _inputs(9)
    # after fmi2Reset: a fresh start (identity), then served as before
    assert res[at["reset"]][0] == 0
    assert _vals(res, at["reset_init_out"]) == [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    assert _vals(res, at["reset_in"]) == _inputs(1)
    assert res[at["reset_step"]][0] == 0
    assert _vals(res, at["fresh_init_out"]) == _vals(res, at["reset_init_out"])
    assert _vals(res, at["reset_out"]) == _vals(res, at["fresh_out"])
    assert _vals(res, at["other_last"]) == _vals(res, steps[-1]["other"])


@pytest.mark.parametrize("host", ["front", "c"])
def test_a_nan_time_tag_after_a_finite_one_set_directly_still_refuses_the_step(runs, host):
    r = runs["watch"]
    res, at = r[host], r["at"]
    assert res[at["no_sample"]][0] == 0
    assert res[at["still_none"]][0] == 0
    assert res[at["nan_after_finite"]][0] == 2
    assert _vals(res, at["counts"])[1] == 0  # no sample accepted
