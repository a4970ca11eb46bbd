"""Robustness of Attitude.fmu: random FMI call sequences, a short soak, no sample
lost, and coexistence with another pythonfmu FMU (issue 6).

Every FMU run here happens in a fresh subprocess (an exception escaping the
FMU corrupts the host's heap, and a rebuilt FMU with the same module name
would run stale code in a process that already loaded one: FMI-NOTES.md); the
test asserts that the subprocess exits normally.

The call-sequence model (:class:`Sequence`) drives one instance through
fmpy's low-level API (``FMU2Slave``) with a seeded random choice of calls:
instantiate, setupExperiment, enter/exitInitializationMode, parameters (valid
and invalid), inputs (samples of an analytic spin-plus-coning truth at 10 Hz,
and bad values: NaN, inf, a zero quaternion, huge and tiny components, huge
rates, torques and time tags, time tags going backwards), doStep with random
step sizes (including zero, negative, non-finite and huge) and wrong
communication points, get/set/free/serialize/deserialize FMU state (and
corrupted bytes), bad value references, reset, terminate, freeInstance and
instantiate again, with the calls legal in each FMI state and some that are
not. After every call it checks the answer: no fmi2Fatal, nothing a host would
not expect, a log message for every misuse, a refused step (fmi2Discard)
wherever the step cannot be taken, finite unit outputs, nothing held lost
after a refusal, and, while only truth samples were accepted, the
interpolated output on the truth.

Seeds: ``range(ATTITUDE_FMU_SEQUENCES)`` (default 200) of 150 actions each,
batched 100 to a subprocess; a subprocess that dies names the seed it
was running.

Conventions: quaternions ``[x, y, z, w]`` scalar last, reference to body;
body rates (rad/s) and torques (N.m) in body axes; times in s.
"""

from __future__ import annotations

import json
import math
import os
import random

import numpy as np
import pytest
from fmu_helpers import att_angle, run_script

from attitude_fmu import fmu_interface as FI
from attitude_fmu.fmu_tools import build_fmu

#: Number of random call sequences (set ATTITUDE_FMU_SEQUENCES for more).
SEQUENCES = int(os.environ.get("ATTITUDE_FMU_SEQUENCES", "200"))
#: FMI calls per sequence.
CALLS = 150
#: Sequences per subprocess (a fresh interpreter costs ~1 s; a sequence ~0.1 s).
BATCH = 100
PERIOD = 0.1  # s, time between truth samples (10 Hz)
SPIN = 2.0  # rad/s, spin of the truth about body z
# rad, accuracy of the interpolated output on the truth at 10 Hz, scaled by the
# host as (interval / PERIOD)^order when samples were skipped: hermite/polynomial
# are fourth order (3e-7 rad at 0.1 s, test_fmu.ACCURACY), linear/slerp second
# order (3e-4 rad at 0.1 s); squad, streamed, uses end conditions on the newest
# interval (docs/fmu.md, "Known limits"), hence its looser bound
TRUTH_TOL = {"hermite": 1e-6, "polynomial": 1e-6, "linear": 1e-3, "slerp": 1e-3, "squad": 1e-2}
# s, longest sample interval (caught-up samples) whose output is checked on the
# truth: |w| T = 0.8 rad at the truth's 2 rad/s; over 1.8 s (3.6 rad, beyond pi)
# positions alone cannot tell the way round (the ambiguity rule)
MAX_GAP = 0.4
UNIT = 1e-12  # |q| - 1 allowed on any output (rounding of a normalization)

OUT = list(FI.OUTPUTS)
INPUTS = list(FI.INPUTS)
METHODS = ["linear", "slerp", "hermite", "polynomial", "squad", "propagate"]


def truth(t):
    """Truth attitude and body rate at time ``t`` (s) as tuples."""
    from attitude_fmu.fmu_tools import spin_coning

    q, w = spin_coning([t], spin=SPIN)
    return tuple(map(float, q[0])), tuple(map(float, w[0]))


# ====================================================================== the host
class _Log:
    """FMU log messages received through the fmpy logger callback."""

    def __init__(self):
        self.messages = []

    def __call__(self, component, instance_name, status, category, message):
        self.messages.append((int(status), message.decode("utf-8", "replace")))

    def take(self):
        out, self.messages = self.messages, []
        return out


# Words that may appear in no log message: an exception the FMU did not expect
# (caught, but a bug) or one pythonfmu turned into fmi2Fatal.
_FORBIDDEN = (
    "Traceback",
    "Fatal py exception",
    "TypeError",
    "AttributeError",
    "KeyError",
    "IndexError",
    "ZeroDivisionError",
    "OverflowError",
    "math domain error",
    "UnboundLocalError",
    "NameError",
    "RuntimeError",
)


class Sequence:
    """One seeded random FMI call sequence with its checks.

    The host keeps a model of what the FMU holds (FMI state, communication
    time, parameters, presented inputs, newest accepted time tag, whether a
    sample not on the truth was accepted) and checks each answer against it.
    ``problems`` lists every check that failed, with the call history.
    """

    def __init__(self, seed, fmu, unzip, md, calls=CALLS):
        self.rng = random.Random(seed)
        self.seed = seed
        self.fmu, self.unzip, self.md = fmu, unzip, md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.calls = calls
        self.problems = []
        self.history = []
        self.stats = {
            "calls": 0,
            "steps": 0,
            "refused": 0,
            "truth_checks": 0,
            "state_restores": 0,
            "instances": 0,
        }
        self.inst = None
        self.log = _Log()
        self.states = []  # (fmi2FMUstate, host snapshot)
        self.blobs = []  # (bytes, host snapshot)
        self.n_instances = 0
        self.debug = bool(os.environ.get("FUZZ_DEBUG"))
        self._fresh_model()

    # ------------------------------------------------------------ model
    def _fresh_model(self):
        self.warned = set()  # messages the instance logs once only (not part of FMU state)
        self.m = {
            "phase": "instantiated",
            "t": 0.0,
            "params": {},
            "bad_params": False,
            "u": [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0],
            "touched": False,
            "newest": -math.inf,
            "k": -1,
            "poisoned": False,
            "exotic": False,
            "out": None,
            "refusal_logged": False,
            "far": False,
            "accepted": [],
        }

    def _snapshot(self):
        return json.loads(json.dumps(self.m))

    def problem(self, what):
        self.problems.append(f"seed {self.seed}: {what}\n  calls: {' | '.join(self.history[-12:])}")

    # ------------------------------------------------------------ FMI calls
    def call(self, name, fn, *args, **kwargs):
        """Run one FMI call; return (status, log messages, result)."""
        from fmpy.fmi1 import FMICallException

        self.history.append(name)
        self.stats["calls"] += 1
        result = None
        try:
            result = fn(*args, **kwargs)
            status = 0
        except FMICallException as exc:
            status = exc.status
        except Exception as exc:  # the host itself failed: a problem, keep going
            self.problem(f"{name}: host exception {type(exc).__name__}: {exc}")
            status = -1
        msgs = self.log.take()
        if self.debug:
            print(f"  {name} -> {status} {msgs}")
        if status == 4:
            self.problem(f"{name} returned fmi2Fatal; log: {msgs}")
        for _, text in msgs:
            if any(word in text for word in _FORBIDDEN):
                self.problem(f"{name} logged an unexpected exception: {text[:500]}")
        return status, msgs, result

    def expect_log(self, name, msgs, why):
        if not msgs:
            self.problem(f"{name}: {why}, but nothing was logged")

    def outputs(self):
        st, _, y = self.call("getReal(outputs)", self.inst.getReal, [self.vr[n] for n in OUT])
        st2, _, b = self.call(
            "getBoolean", self.inst.getBoolean, [self.vr["extrapolating"], self.vr["ambiguous"]]
        )
        st3, _, n = self.call("getInteger(samples)", self.inst.getInteger, [self.vr["samples"]])
        if st or st2 or st3:
            self.problem(f"getting outputs: statuses {st}, {st2}, {st3}")
            return None
        return {"y": list(y), "extrapolating": bool(b[0]), "samples": int(n[0])}

    # ------------------------------------------------------------ actions
    def act_instantiate(self):
        from ctypes import byref

        from fmpy import calloc, free
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy

        self.n_instances += 1
        self.stats["instances"] += 1
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self.log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(cb))
        self._callbacks = cb  # keep the ctypes objects alive
        self.inst = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.unzip,
            modelIdentifier="Attitude",
            instanceName=f"s{self.seed}_{self.n_instances}",
        )
        st, msgs, _ = self.call("instantiate", self.inst.instantiate, callbacks=cb, loggingOn=True)
        if st:
            self.problem(f"instantiate: status {st}")
        self._fresh_model()

    def act_free(self):
        for s, _ in self.states:
            self.call("freeFMUstate", self.inst.freeFMUstate, s)
        self.states = []
        if self.m["phase"] == "step":
            self.call("terminate", self.inst.terminate)
        st, _, _ = self.call("freeInstance", self.inst.freeInstance)
        if st:
            self.problem(f"freeInstance: status {st}")
        self.inst = None

    def act_setup(self):
        start = self.rng.choice([0.0, 0.0, 1.5, -2.0])
        phase = self.m["phase"]
        st, msgs, _ = self.call(f"setupExperiment({start})", self.inst.setupExperiment, startTime=start)
        if st:
            self.problem(f"setupExperiment: status {st}")
        if phase == "instantiated":
            self.m["t"] = start
        else:
            self.expect_log(f"setupExperiment in phase {phase}", msgs, "a misuse")

    def act_enter(self):
        phase = self.m["phase"]
        st, msgs, _ = self.call("enterInitializationMode", self.inst.enterInitializationMode)
        if st:
            self.problem(f"enterInitializationMode: status {st}")
        if phase == "instantiated":
            self.m["phase"] = "init"
        elif phase in ("step", "terminated"):
            self.expect_log("enterInitializationMode after initialization", msgs, "a misuse")

    def act_exit(self):
        phase = self.m["phase"]
        before = self.outputs() if phase == "step" else None
        st, msgs, _ = self.call("exitInitializationMode", self.inst.exitInitializationMode)
        if st:
            self.problem(f"exitInitializationMode: status {st}")
        if phase in ("instantiated", "init"):
            self.m["phase"] = "step"
            failed = any("initialization failed" in text for _, text in msgs)
            if self.m["bad_params"] and not failed:
                self.problem("exitInitializationMode with a bad parameter did not fail")
            # inertia combinations (e.g. the triangle inequality) are the FMU's to judge
            self.m["bad_params"] = self.m["bad_params"] or failed
            self._take_inputs_at_init()
            self.m["out"] = self.outputs()
        else:
            self.expect_log(f"exitInitializationMode in phase {phase}", msgs, "a misuse")
            if before is not None:
                after = self.outputs()
                if after and after["samples"] < before["samples"]:
                    self.problem(
                        "a second exitInitializationMode lost held samples "
                        f"({before['samples']} -> {after['samples']})"
                    )

    def _take_inputs_at_init(self):
        # exit_initialization_mode offers the presented sample (if it is new and clean)
        if not self.m["bad_params"] and self._inputs_clean() != "refuse":
            self._accept_presented()

    # parameters: (name, value, bad?)
    PARAMS = [
        ("method", "hermite", False),
        ("method", "slerp", False),
        ("method", "linear", False),
        ("method", "polynomial", False),
        ("method", "squad", False),
        ("method", "propagate", False),
        ("method", "cubic", True),
        ("method", None, True),
        ("timing", "smoothstep", False),
        ("timing", "rates", False),
        ("timing", "fast", True),
        ("degree", 5, False),
        ("degree", 4, True),
        ("degree", -1, True),
        ("delay", 0.05, False),
        ("delay", -1.0, True),
        ("delay", math.nan, True),
        ("J[1,1]", 3.0, False),
        ("J[2,2]", 2.0, False),
        ("J[1,1]", -1.0, True),
        ("J[2,3]", math.inf, True),
        ("q0[1]", 1.0, False),
        ("w0[3]", 1.0, False),
        ("table", "/nonexistent/table.csv", True),
    ]

    def act_param(self):
        # a bad parameter fails the initialization for the instance's whole life:
        # one draw in four, so that most instances go on stepping
        bad_draw = self.rng.random() < 0.25
        name, value, bad = self.rng.choice([p for p in self.PARAMS if p[2] == bad_draw])
        phase = self.m["phase"]
        vr = [self.vr[name]]
        if isinstance(value, str) or value is None:
            fn = self.inst.setString
        elif isinstance(value, int):
            fn = self.inst.setInteger
        else:
            fn = self.inst.setReal
        st, msgs, _ = self.call(f"set {name}={value!r}", fn, vr, [value])
        if st:
            self.problem(f"setting parameter {name}: status {st}")
        if phase in ("instantiated", "init"):
            self.m["params"][name] = value
            self.m["bad_params"] = self._params_bad()
        elif (name, repr(value)) not in self.warned:  # (logged once per value)
            self.expect_log(f"setting {name} after initialization", msgs, "a fixed parameter")
            self.warned.add((name, repr(value)))

    def _params_bad(self):
        p = self.m["params"]
        bad = {(n, repr(v)) for n, v, b in self.PARAMS if b}
        if p.get("method", "hermite") != "polynomial":
            bad.discard(("degree", "4"))
            bad.discard(("degree", "-1"))
        return any((n, repr(v)) in bad for n, v in p.items())

    def method(self):
        return self.m["params"].get("method", "hermite")

    # inputs
    def _present(self, values, what):
        names = list(values)
        st, msgs, _ = self.call(
            f"setReal {what}", self.inst.setReal, [self.vr[n] for n in names], [values[n] for n in names]
        )
        if st:
            self.problem(f"setReal {what}: status {st}")
        for n, v in values.items():
            self.m["u"][INPUTS.index(n)] = v
            if n == "sample.t" and not math.isnan(v):
                self.m["touched"] = True  # (NaN, the start value, is no sample until then)

    def _sample_values(self, k, scale=1.0, w_override=None, t_override=None):
        tk = k * PERIOD
        q, w = truth(tk)
        vals = {f"sample.q[{i + 1}]": q[i] * scale for i in range(4)}
        w = w if w_override is None else w_override
        vals.update({f"sample.w[{i + 1}]": w[i] for i in range(3)})
        vals["sample.t"] = tk if t_override is None else t_override
        return vals

    def act_next_sample(self):
        k = self.m["k"] + self.rng.choice([1, 1, 1, 2])
        if self.rng.random() < 0.3:  # catch up: the next sample ahead of the output time
            tau = self.m["t"] - (self.m["params"].get("delay") or 0.0)
            if math.isfinite(tau) and abs(tau) < 1e3:
                k = max(k, math.floor(tau / PERIOD) + 1)
        self.m["k"] = k
        self._present(self._sample_values(k), f"sample {k}")
        self.m["exotic"] = False

    def act_bad_input(self):
        kind = self.rng.choice(
            [
                "nan",
                "inf",
                "zero_q",
                "backwards",
                "huge_q",
                "tiny_q",
                "non_unit",
                "huge_w",
                "huge_torque",
                "huge_t",
                "torque",
                "nan_torque",
            ]
        )
        k = self.m["k"] + 1
        if kind in ("nan", "inf"):
            name = self.rng.choice(INPUTS)
            self._present({name: math.nan if kind == "nan" else -math.inf}, f"{name}={kind}")
        elif kind == "nan_torque":
            self._present({"torque[2]": math.nan}, "torque[2]=nan")
        elif kind == "zero_q":
            v = self._sample_values(k)
            v.update({f"sample.q[{i}]": 0.0 for i in range(1, 5)})
            self._present(v, f"zero quaternion at sample {k}")
            self.m["k"] = k
        elif kind == "backwards":
            older = (self.m["newest"] - 0.05) if math.isfinite(self.m["newest"]) else -1.0
            v = self._sample_values(k, t_override=older)
            self._present(v, f"sample.t backwards ({older})")
        elif kind in ("huge_q", "tiny_q", "non_unit"):
            scale = {"huge_q": 1e200, "tiny_q": 1e-200, "non_unit": 2.0}[kind]
            self._present(self._sample_values(k, scale=scale), f"sample {k} q x {scale}")
            self.m["k"] = k
        elif kind == "huge_w":
            self._present(self._sample_values(k, w_override=(0.0, 1e300, 0.0)), f"sample {k} w = 1e300")
            self.m["k"] = k
        elif kind == "huge_torque":
            self._present({"torque[1]": 1e300}, "torque[1] = 1e300")
            self.m["exotic"] = True
        elif kind == "torque":
            self._present({"torque[3]": self.rng.uniform(-0.5, 0.5)}, "torque[3]")
        elif kind == "huge_t":
            self._present(self._sample_values(k, t_override=1e300), f"sample {k} at t = 1e300")
            self.m["k"] = k
            self.m["exotic"] = True

    def act_clean_inputs(self):
        k = max(self.m["k"], 0)
        v = self._sample_values(k)
        v.update({f"torque[{i}]": 0.0 for i in range(1, 4)})
        self._present(v, "clean inputs")
        self.m["exotic"] = False

    def _inputs_clean(self):
        """'ok', 'refuse' (NaN/inf, new zero quaternion) or 'exotic' (may go either way)."""
        u = self.m["u"]
        if not all(
            math.isfinite(x)
            for k, x in enumerate(u)
            if not (k == 7 and math.isnan(x) and not self.m["touched"])
        ):
            return "refuse"
        new = self.m["touched"] and u[7] - self.m["newest"] > 1e-12 * max(1.0, abs(u[7]))
        if new and (all(x == 0.0 for x in u[:4]) or max(map(abs, u[4:7])) > 1e6):
            return "refuse"
        if self.m["far"]:  # after a huge step, propagating from a new sample may be refused
            return "exotic"
        if self.m["exotic"] or max(abs(x) for x in u[8:]) > 1e100 or (new and u[7] > 1e100):
            return "exotic"
        return "ok"

    def _accept_presented(self):
        u = self.m["u"]
        new = self.m["touched"] and u[7] - self.m["newest"] > 1e-12 * max(1.0, abs(u[7]))
        if not new:
            return
        k = round(u[7] / PERIOD)
        on_truth = abs(u[7] - k * PERIOD) < 1e-12 and not self.m["exotic"]
        if on_truth:
            q, w = truth(k * PERIOD)
            big = max(map(abs, u[:4]))
            if big == 0.0:
                self.problem(f"a zero quaternion at t = {u[7]!r} was taken as a sample")
                big = 1.0
            qs = np.array(u[:4]) / big
            on_truth = att_angle(qs / np.linalg.norm(qs), q) < 1e-12 and np.allclose(
                u[4:7], w, rtol=0, atol=1e-15
            )
        if not on_truth:
            self.m["poisoned"] = True
        else:
            self.m["accepted"] = (self.m["accepted"] + [u[7]])[-6:]
        self.m["newest"] = u[7]

    def act_step(self):
        kind = self.rng.choice(
            ["normal"] * 8 + ["zero", "negative", "nan", "inf", "huge", "wrong_time_back", "wrong_time_fwd"]
        )
        h = {
            "normal": self.rng.choice([0.001, 0.01, 0.03, 0.05, 0.1]),
            "zero": 0.0,
            "negative": -0.01,
            "nan": math.nan,
            "inf": math.inf,
            "huge": 1e12,
        }.get(kind, 0.01)
        t = self.m["t"]
        if kind == "wrong_time_back":
            t = t - max(0.5, 1e-11 * abs(t))
        elif kind == "wrong_time_fwd":
            t = t + max(0.25, 1e-11 * abs(t))
        phase = self.m["phase"]
        before = self.outputs() if phase == "step" else None
        st, msgs, _ = self.call(
            f"doStep(t={t!r}, h={h!r}) [{kind}]",
            self.inst.doStep,
            currentCommunicationPoint=t,
            communicationStepSize=h,
        )
        if st not in (0, 1, 2):
            self.problem(f"doStep {kind}: status {st} (expected OK or Discard)")
        self.stats["steps"] += 1
        self.stats["refused"] += st == 2
        clean = self._inputs_clean()
        must_refuse = (
            phase != "step"
            or self.m["bad_params"]
            or clean == "refuse"
            or kind in ("negative", "nan", "inf", "wrong_time_back")
        )
        if must_refuse and st != 2:
            self.problem(
                f"doStep {kind} in phase {phase} (inputs {clean}, bad params "
                f"{self.m['bad_params']}) was not refused: status {st}"
            )
        if st == 2:
            # the reason of a refusal is logged once while it repeats (a master that
            # goes on stepping, as Ecos does, would otherwise flood the log)
            if not msgs and not self.m["refusal_logged"]:
                self.problem(f"doStep {kind}: a refused step, but nothing was logged")
            self.m["refusal_logged"] = self.m["refusal_logged"] or bool(msgs)
        elif kind == "wrong_time_fwd" and phase == "step" and "gap" not in self.warned:
            self.expect_log("doStep after a gap", msgs, "a communication point past the FMU time")
        if any("after the end of the last step" in text for _, text in msgs):
            self.warned.add("gap")  # (logged once per instance)
        if not must_refuse and clean == "ok" and st != 0 and kind != "huge":
            self.problem(f"doStep {kind} with clean inputs refused (status {st}): {msgs}")
        if phase != "step":
            return
        after = self.outputs()
        if after is None:
            return
        self._check_outputs(after, f"after doStep {kind}")
        if st == 2 and before is not None:
            if repr(after["y"]) != repr(before["y"]):
                self.problem(f"refused doStep {kind} changed the outputs")
            if after["samples"] < before["samples"]:
                self.problem(f"refused doStep {kind} lost held samples")
        if st in (0, 1):
            self.m["refusal_logged"] = False
            self.m["far"] = self.m["far"] or kind == "huge"
            self._accept_presented()
            self.m["t"] = t + h
            self._check_truth(after, self.m["t"])
        self.m["out"] = after

    def _check_outputs(self, out, where):
        y = out["y"]
        if not all(math.isfinite(x) for x in y):
            self.problem(f"{where}: non-finite output {y}")
            return
        n = math.sqrt(sum(x * x for x in y[:4]))
        if abs(n - 1.0) > UNIT:
            self.problem(f"{where}: |q| = {n!r}")

    def _check_truth(self, out, t):
        method = self.method()
        if (
            self.m["poisoned"]
            or out["extrapolating"]
            or method not in TRUTH_TOL
            or self.m["bad_params"]
            or set(self.m["params"]) - {"method", "delay", "degree"}
        ):
            return
        tau = t - (self.m["params"].get("delay") or 0.0)
        times = self.m["accepted"]
        if len(times) < 2 or not times[0] <= tau <= times[-1]:
            return
        # the error grows with the interval as T^4 (rates) or T^2 (positions only);
        # the window of polynomial/squad spans the neighbouring intervals too
        gap = max(b - a for a, b in zip(times, times[1:]))
        if gap > MAX_GAP:  # the error laws hold for intervals well below pi / |w|
            return
        order = 4 if method in ("hermite", "polynomial") else 2
        tol = TRUTH_TOL[method] * max(1.0, gap / PERIOD) ** order
        q, _ = truth(tau)
        err = float(att_angle(out["y"][:4], q))
        self.stats["truth_checks"] += 1
        if err > tol:
            self.problem(
                f"{method} output at t = {t!r} is {err:.3g} rad off the truth "
                f"(tolerance {tol:.3g} for samples {times})"
            )

    def act_get_state(self):
        st, msgs, s = self.call("getFMUstate", self.inst.getFMUstate)
        if st:
            self.problem(f"getFMUstate: status {st}")
            return
        self.states.append((s, self._snapshot()))
        if self.rng.random() < 0.5:
            st, _, blob = self.call("serializeFMUstate", self.inst.serializeFMUstate, s)
            if st:
                self.problem(f"serializeFMUstate: status {st}")
            else:
                self.blobs.append((blob, self._snapshot()))

    def act_set_state(self):
        if self.rng.random() < 0.5 and self.states:
            s, snap = self.rng.choice(self.states)
            st, msgs, _ = self.call("setFMUstate", self.inst.setFMUstate, s)
        elif self.blobs:
            blob, snap = self.rng.choice(self.blobs)
            corrupt = self.rng.random() < 0.25
            if corrupt:
                blob = blob[: len(blob) // 2] + bytes(self.rng.randrange(256) for _ in range(8))
            st, msgs, s = self.call("deSerializeFMUstate", self.inst.deSerializeFMUstate, blob)
            if st:
                self.problem(f"deSerializeFMUstate: status {st}")
                return
            st, msgs, _ = self.call(
                "setFMUstate(deserialized%s)" % (" corrupt" if corrupt else ""), self.inst.setFMUstate, s
            )
            self.call("freeFMUstate", self.inst.freeFMUstate, s)
            if corrupt:
                if st:
                    self.problem(f"setFMUstate(corrupt): status {st}")
                self.expect_log("setFMUstate with corrupt bytes", msgs, "a bad state")
                return
        else:
            return
        if st:
            self.problem(f"setFMUstate: status {st}")
            return
        self.m = json.loads(json.dumps(snap))
        self.m["refusal_logged"] = False
        self.stats["state_restores"] += 1
        if self.m["phase"] == "step" and self.m["out"] is not None:
            out = self.outputs()
            if out is not None and out != self.m["out"]:
                self.problem(f"after setFMUstate the outputs {out} differ from the saved {self.m['out']}")

    def act_free_state(self):
        if self.states:
            i = self.rng.randrange(len(self.states))
            s, _ = self.states.pop(i)
            st, _, _ = self.call("freeFMUstate", self.inst.freeFMUstate, s)
            if st:
                self.problem(f"freeFMUstate: status {st}")

    def act_bad_reference(self):
        kind = self.rng.choice(["getReal", "getInteger", "setReal", "setString"])
        if kind == "getReal":
            st, msgs, _ = self.call("getReal([9999])", self.inst.getReal, [9999])
        elif kind == "getInteger":
            st, msgs, _ = self.call("getInteger([q[1]])", self.inst.getInteger, [self.vr["q[1]"]])
        elif kind == "setReal":
            st, msgs, _ = self.call("setReal([method])", self.inst.setReal, [self.vr["method"]], [1.0])
        else:
            st, msgs, _ = self.call("setString([q[1]])", self.inst.setString, [self.vr["q[1]"]], ["x"])
        if st not in (0, 1, 3):
            self.problem(f"{kind} on a wrong value reference: status {st}")
        self.expect_log(f"{kind} on a wrong value reference", msgs, "a misuse")

    def act_reset(self):
        st, msgs, _ = self.call("reset", self.inst.reset)
        if st:
            self.problem(f"reset: status {st}")
        self._fresh_model()

    def act_terminate(self):
        phase = self.m["phase"]
        st, msgs, _ = self.call("terminate", self.inst.terminate)
        if st:
            self.problem(f"terminate: status {st}")
        self.m["phase"] = "terminated"
        if phase != "step":
            self.expect_log(f"terminate in phase {phase}", msgs, "a misuse")

    # ------------------------------------------------------------ driver
    def weights(self):
        phase = self.m["phase"]
        w = {
            "bad_reference": 1,
            "get_state": 3,
            "set_state": 3,
            "free_state": 1,
            "reset": 1,
            "free": 1,
            "terminate": 1,
            "setup": 1,
            "enter": 1,
            "exit": 1,
            "param": 1,
            "next_sample": 3,
            "bad_input": 2,
            "clean_inputs": 1,
            "step": 3,
        }
        if phase == "instantiated":
            w.update(setup=6, enter=6, param=5, next_sample=2)
        elif phase == "init":
            w.update(exit=10, param=4, next_sample=3)
        elif phase == "step":
            w.update(step=25, next_sample=10, bad_input=3, clean_inputs=6)
        elif phase == "terminated":
            w.update(reset=4, free=3)
        return w

    def run(self):
        self.act_instantiate()
        for _ in range(self.calls):
            if self.inst is None:
                self.act_instantiate()
                continue
            w = self.weights()
            names = list(w)
            action = self.rng.choices(names, weights=[w[n] for n in names])[0]
            getattr(self, f"act_{action}")()
        if self.inst is not None:
            self.act_free()
        return self.problems


def fuzz_batch(fmu, seeds, unzip):
    """Run the sequences ``seeds`` on ``fmu`` (in this process); print one line per seed."""
    from fmpy import read_model_description

    md = read_model_description(fmu)
    total = {}
    for seed in seeds:
        print("SEQ-START", seed, flush=True)
        seq = Sequence(seed, fmu, unzip, md)
        problems = seq.run()
        for k, v in seq.stats.items():
            total[k] = total.get(k, 0) + v
        print("SEQ-END", seed, json.dumps(problems), flush=True)
    print("BATCH-DONE", json.dumps(total), flush=True)


# ====================================================================== tests
@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("fmu_robust"))


@pytest.fixture(scope="module")
def unzipped(fmu, tmp_path_factory):
    from fmpy import extract

    return extract(str(fmu), unzipdir=str(tmp_path_factory.mktemp("unzipped")))


def _run_batch(fmu, unzip, seeds):
    return _collect(
        run_script(
            f"""
        import test_fmu_robustness as T
        T.fuzz_batch({str(fmu)!r}, {list(seeds)!r}, {str(unzip)!r})
    """,
            timeout=600,
        )
    )


def _collect(proc):
    """(proc, {seed: problems} of the sequences that ended, seeds that started but did not)."""
    started = [int(ln.split()[1]) for ln in proc.stdout.splitlines() if ln.startswith("SEQ-START")]
    ended = {}
    for ln in proc.stdout.splitlines():
        if ln.startswith("SEQ-END"):
            _, seed, rest = ln.split(" ", 2)
            ended[int(seed)] = json.loads(rest)
    crashed = [s for s in started if s not in ended]
    return proc, ended, crashed


@pytest.mark.parametrize("batch", range(max(1, -(-SEQUENCES // BATCH))))
def test_random_call_sequences_never_crash_and_answer_each_misuse(fmu, unzipped, batch):
    seeds = range(batch * BATCH, min(SEQUENCES, (batch + 1) * BATCH))
    proc, ended, crashed = _run_batch(fmu, unzipped, seeds)
    assert not crashed, (
        f"the host died (exit {proc.returncode}) in sequence seed {crashed[0]}; "
        f"rerun: Sequence({crashed[0]}, ...).run()\n{proc.stderr[-3000:]}"
    )
    assert proc.returncode == 0 and "BATCH-DONE" in proc.stdout, (
        f"exit {proc.returncode}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    )
    problems = [p for s in seeds for p in ended[s]]
    assert not problems, f"{len(problems)} problems, first ones:\n" + "\n".join(problems[:8])


# ====================================================================== SampleStream
# Regressions of what the call sequences found in the stream behind do_step
# (each failed before the commit that added it; see docs/robustness.md, "FMU").
SAME = 1e-15  # absolute, unit quaternion components / rad/s: the same rounding path


def _stream(method="hermite", **kw):
    from attitude_fmu.stream import SampleStream

    return SampleStream(method, **kw)


def _seeded(method="hermite", n=2, **kw):
    s = _stream(method, **kw)
    for k in range(n):
        q, w = truth(k * PERIOD)
        assert s.add(k * PERIOD, q, w)[0] == "new"
    return s


@pytest.mark.parametrize("scale", [1e200, 1e-200, 1e300, 5e-324 * 2**60])
def test_huge_and_tiny_sample_quaternions_are_normalized_not_zeroed(scale):
    # |q| of 1e200 components overflowed to inf (q / inf: a zero quaternion held,
    # then "`q` contains a zero quaternion" raised from inside add, with the
    # sample already in the buffer); 1e-200 ones underflowed to 0 ("zero quaternion")
    s = _seeded(n=1)
    q1, w1 = truth(PERIOD)
    status, warning = s.add(PERIOD, [x * scale for x in q1], w1)
    assert status == "new" and "normalized" in warning
    q, w, extrapolating, _ = s.output(PERIOD)
    assert not extrapolating
    assert att_angle(q, q1) < 1e-15 and abs(math.sqrt(sum(x * x for x in q)) - 1.0) < 4e-16
    assert np.allclose(w, w1, rtol=0, atol=1e-12)  # hermite reproduces the sample rate


def test_a_rate_faster_than_max_rate_is_refused_and_nothing_changes():
    # a 1e300 rad/s rate was taken; every later output then raised "math domain error"
    from attitude_fmu.stream import MAX_RATE

    s = _seeded()
    before = s.get_state()
    q2, _ = truth(2 * PERIOD)
    with pytest.raises(ValueError, match=r"faster than 1e\+06 rad/s \(wrong units\?\)"):
        s.add(2 * PERIOD, q2, (0.0, 2 * MAX_RATE, 0.0))
    assert s.get_state() == before
    with pytest.raises(ValueError, match="`w0`"):
        _stream(w0=(0.0, 0.0, 1e300))


def test_a_sample_whose_interval_does_not_interpolate_is_refused_and_nothing_changes():
    # an accepted sample whose interval could not be evaluated left the stream
    # refusing every step; now add checks the new interval and changes nothing
    s = _stream()
    s.add(0.0, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 1e6))
    before = s.get_state()
    with pytest.raises(ValueError, match=r"sample at t = 1000.0 .* refused: the interpolation"):
        s.add(1000.0, (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 1e6))  # 1e9 rad in one interval
    assert s.get_state() == before
    # the held sample still coasts at its rate: q = exp(w t / 2) about z
    q, w, _, _ = s.output(1e-3)
    assert att_angle(q, (0.0, 0.0, math.sin(500.0), math.cos(500.0))) < 1e-9
    assert w == (0.0, 0.0, 1e6)


def test_a_torque_that_overflows_the_propagation_is_refused_and_the_plant_kept():
    # a 1e300 N.m torque turned the plant state to NaN for good
    s = _seeded(n=1, inertia=[[3.0, 0, 0], [0, 2.0, 0], [0, 0, 1.5]])
    clean = _seeded(n=1, inertia=[[3.0, 0, 0], [0, 2.0, 0], [0, 0, 1.5]])
    s.output(0.01)
    clean.output(0.01)
    with pytest.raises(ValueError, match=r"torque \[1e\+300, 0.0, 0.0\] N.m gives a non-finite"):
        s.output(0.02, (1e300, 0.0, 0.0))
    assert s.output(0.03) == clean.output(0.03)


@pytest.mark.parametrize("method", ["propagate", "hermite"])
def test_a_jump_too_long_to_propagate_is_refused_quickly_and_changes_nothing(method):
    # doStep(h = 1e12) looped over 1e15 rigid-body substeps (the host hung); an
    # infinite one raised OverflowError from int(inf)
    from attitude_fmu.stream import MAX_SUBSTEPS

    kw = {"inertia": [[3.0, 0, 0], [0, 2.0, 0], [0, 0, 1.5]]}
    s, clean = _seeded(method, n=1, **kw), _seeded(method, n=1, **kw)
    for t in (1e12, math.inf):
        with pytest.raises(ValueError, match=rf"more than {MAX_SUBSTEPS} substeps|not finite"):
            s.output(t, (0.0, 0.0, 0.1))
    assert s.output(0.05, (0.0, 0.0, 0.1)) == clean.output(0.05, (0.0, 0.0, 0.1))


def test_a_coast_that_overflows_is_refused_and_changes_nothing():
    # closed-form coast by |w| t beyond ~1e154 rad: "math domain error" from sin(inf),
    # after the coast's end time had already been moved (every later output failed)
    s, clean = _seeded(n=1), _seeded(n=1)
    with pytest.raises(ValueError, match=r"coasting 1e\+300 s at w = .* non-finite"):
        s.output(1e300)
    assert s.output(0.05) == clean.output(0.05)
    q0, w0 = truth(0.0)
    # torque-free isotropic coast from sample 0 at its rate: q0 (x) exp(w0 t / 2)
    from attitude_fmu import _scalar as S

    assert att_angle(s.output(0.07)[0], S.qmul(q0, S.qexp(tuple(0.035 * x for x in w0)))) < 1e-15


# ====================================================================== FMU misuse
# One scripted case per misuse the call sequences found answered wrongly (each
# failed before the commit that fixed fmu/Attitude.py): (status, log text).
def _misuse_cases(seq):
    """Run the scripted misuse cases on fresh instances; {name: (status, log, extra)}."""
    vr = seq.vr
    out = {}

    def fresh(method="hermite", **params):
        if seq.inst is not None:
            seq.act_free()
        seq.act_instantiate()
        i = seq.inst
        i.setupExperiment(startTime=0.0)
        i.enterInitializationMode()
        i.setString([vr["method"]], [method])
        for k, v in params.items():
            i.setReal([vr[k]], [v])
        seq._present(seq._sample_values(0), "sample 0")
        i.exitInitializationMode()
        seq._present(seq._sample_values(1), "sample 1")
        st, msgs, _ = seq.call("doStep", i.doStep, currentCommunicationPoint=0.0, communicationStepSize=0.05)
        assert st == 0, msgs
        return i

    def record(name, st, msgs, **extra):
        out[name] = (st, " | ".join(text for _, text in msgs), extra)

    def counts(i):
        return dict(
            zip(
                ["samples", "accepted", "rejected"],
                i.getInteger([vr["samples"], vr["accepted"], vr["rejected"]]),
            )
        )

    def y(i):
        return i.getReal([vr[n] for n in OUT])

    i = fresh()
    before = y(i)
    st, msgs, _ = seq.call("neg", i.doStep, currentCommunicationPoint=0.05, communicationStepSize=-0.01)
    record("negative_step", st, msgs, unchanged=y(i) == before)
    st, msgs, _ = seq.call("nan", i.doStep, currentCommunicationPoint=0.05, communicationStepSize=math.nan)
    record("nan_step", st, msgs, unchanged=y(i) == before)
    st, msgs, _ = seq.call("nan_t", i.doStep, currentCommunicationPoint=math.nan, communicationStepSize=0.01)
    record("nan_time", st, msgs, unchanged=y(i) == before)
    st, msgs, _ = seq.call("back", i.doStep, currentCommunicationPoint=0.0, communicationStepSize=0.01)
    st2, _, _ = seq.call("on", i.doStep, currentCommunicationPoint=0.05, communicationStepSize=0.01)
    record("back_in_time", st, msgs, unchanged=True, then=st2)
    st, msgs, _ = seq.call("gap", i.doStep, currentCommunicationPoint=0.08, communicationStepSize=0.01)
    record("gap", st, msgs)
    held = counts(i)
    st, msgs, _ = seq.call("exit2", i.exitInitializationMode)
    record("second_exit", st, msgs, kept=counts(i) == held)
    st, msgs, _ = seq.call("setup2", i.setupExperiment, startTime=5.0)
    st2, _, _ = seq.call("on", i.doStep, currentCommunicationPoint=0.09, communicationStepSize=0.01)
    record("setup_after_init", st, msgs, then=st2)
    st, msgs, _ = seq.call("enter2", i.enterInitializationMode)
    record("enter_after_init", st, msgs)
    st, msgs, _ = seq.call("getReal9999", i.getReal, [9999])
    record("get_unknown_reference", st, msgs, value=repr(i.getReal([9999])[0]))
    st, msgs, _ = seq.call("getInteger(q)", i.getInteger, [vr["q[1]"]])
    record("get_wrong_type", st, msgs)
    st, msgs, _ = seq.call("setReal(method)", i.setReal, [vr["method"]], [1.0])
    record("set_wrong_type", st, msgs)
    st, msgs, _ = seq.call("setReal(q)", i.setReal, [vr["q[1]"]], [1.0])
    record("set_output", st, msgs, unchanged=y(i) == y(i))
    before = y(i)
    s = i.deSerializeFMUstate(b"\x80\x04garbage" * 4)
    st, msgs, _ = seq.call("setFMUstate(garbage)", i.setFMUstate, s)
    i.freeFMUstate(s)
    record("garbage_state", st, msgs, unchanged=y(i) == before)
    # a pickle that would create a file when unpickled: state bytes must never run code
    import pickle
    import tempfile

    marker = os.path.join(tempfile.mkdtemp(), "ran")

    class Evil:
        def __reduce__(self):
            return (open, (marker, "w"))

    s = i.deSerializeFMUstate(pickle.dumps(Evil()))
    st, msgs, _ = seq.call("setFMUstate(pickle)", i.setFMUstate, s)
    i.freeFMUstate(s)
    record("pickle_state", st, msgs, unchanged=y(i) == before, ran=os.path.exists(marker))
    seq.call("terminate", i.terminate)
    st, msgs, _ = seq.call(
        "after terminate", i.doStep, currentCommunicationPoint=0.1, communicationStepSize=0.01
    )
    record("step_after_terminate", st, msgs)

    # a step refused after its new sample was taken gives the sample back
    i = fresh("hermite")
    i.setReal([vr["torque[3]"]], [0.1])  # past the newest sample: the dynamics run
    seq._present(seq._sample_values(2), "sample 2")
    held = counts(i)
    st, msgs, _ = seq.call("huge", i.doStep, currentCommunicationPoint=0.05, communicationStepSize=1e12)
    kept = counts(i) == held
    st2, _, _ = seq.call("on", i.doStep, currentCommunicationPoint=0.05, communicationStepSize=0.05)
    record("refused_step_gives_back_its_sample", st, msgs, kept=kept, then=st2, after=counts(i), held=held)
    seq.act_free()
    return out


def misuse_host(fmu, unzip):
    from fmpy import read_model_description

    seq = Sequence(0, fmu, unzip, read_model_description(fmu))
    out = _misuse_cases(seq)
    print("MISUSE", json.dumps(out), flush=True)
    print("PROBLEMS", json.dumps(seq.problems), flush=True)


MISUSE = {  # case: (status, text in the log)
    "negative_step": (2, "negative communicationStepSize = -0.01 at t = 0.05; step refused"),
    "nan_step": (2, "communicationStepSize = nan): not finite; step refused"),
    "nan_time": (2, "fmi2DoStep(currentCommunicationPoint = nan"),
    "back_in_time": (
        2,
        "before the end of the last step (t = 0.05): going back needs fmi2SetFMUstate; step refused",
    ),
    "gap": (0, "after the end of the last step (t = 0.060000000000000005); continuing"),
    "second_exit": (0, "fmi2ExitInitializationMode in the 'step' state is not allowed; ignored"),
    "setup_after_init": (0, "fmi2SetupExperiment(startTime = 5.0) in the 'step' state is not allowed"),
    "enter_after_init": (0, "fmi2EnterInitializationMode in the 'step' state is not allowed"),
    "get_unknown_reference": (0, "fmi2GetReal: valueReference 9999 is no variable of this FMU"),
    "get_wrong_type": (0, "is 'q[1]', a Real variable, not a Integer"),  # (after 'valueReference N')
    "set_wrong_type": (0, "fmi2SetReal: valueReference 11 is 'method', a String variable"),
    "set_output": (0, "fmi2SetReal: q[1] is an output and cannot be set"),
    "garbage_state": (0, "set FMU state: empty or unreadable state ignored; nothing changed"),
    "pickle_state": (0, "set FMU state: empty or unreadable state ignored; nothing changed"),
    "step_after_terminate": (2, "fmi2DoStep after fmi2Terminate; step refused"),
    "refused_step_gives_back_its_sample": (2, "needs more than 100000 substeps"),
}


def test_each_misuse_is_answered_with_a_status_and_a_message(fmu, unzipped):
    proc = run_script(f"""
        import test_fmu_robustness as T
        T.misuse_host({str(fmu)!r}, {str(unzipped)!r})
    """)
    assert proc.returncode == 0, f"host died ({proc.returncode})\n{proc.stderr[-3000:]}"
    lines = dict(ln.split(" ", 1) for ln in proc.stdout.splitlines() if " " in ln)
    got = json.loads(lines["MISUSE"])
    assert json.loads(lines["PROBLEMS"]) == []
    for case, (status, text) in MISUSE.items():
        st, log, extra = got[case]
        assert st == status, (case, st, log)
        assert text in log, (case, log)
        for k, v in extra.items():
            if k in ("unchanged", "kept"):
                assert v is True, (case, k)
    assert got["back_in_time"][2]["then"] == 0
    assert got["setup_after_init"][2]["then"] == 0  # the start time was not moved
    assert got["get_unknown_reference"][2]["value"] == "nan"
    assert got["pickle_state"][2]["ran"] is False  # (pickled states, until JSON, ran it)
    give = got["refused_step_gives_back_its_sample"][2]
    assert give["then"] == 0
    # sample 2 was given back by the refused step, then taken once by the next one
    assert give["after"]["accepted"] == give["held"]["accepted"] + 1
    assert give["after"]["rejected"] == give["held"]["rejected"] == 0


def test_an_old_sample_is_ignored_whatever_its_rate():
    # an old time tag loses nothing when ignored: its (bad) rate must not refuse the step
    s = _seeded(n=2)
    q0, _ = truth(0.0)
    assert s.add(0.05, q0, (0.0, 1e300, 0.0))[0] == "old"


# ====================================================================== no sample lost
LOST_STEP = 0.01  # s, communication step (sample times are on its grid)
LOST_SAMPLES = 40  # truth samples streamed at 10 Hz


def _lost_schedule():
    """Good samples k = 0..N-1 and the bad ones presented just before some of them.

    Returns {k: (kind, time tag, q, w)} of the bad sample presented at the step
    where good sample k is first presented (between t_{k-1} and t_k).
    """
    bad = {}
    for k, kind in [
        (3, "nan_q"),
        (7, "zero_q"),
        (11, "old"),
        (15, "fast"),
        (19, "nan_w"),
        (23, "old"),
        (27, "zero_q"),
        (31, "fast"),
        (35, "nan_t"),
    ]:
        tag = (k - 0.5) * PERIOD
        q, w = truth(tag)
        q, w = list(q), list(w)
        if kind == "nan_q":
            q[1] = math.nan
        elif kind == "zero_q":
            q = [0.0] * 4
        elif kind == "old":
            tag = (k - 2.5) * PERIOD  # older than sample k-1, already held
        elif kind == "fast":
            w = [0.0, 0.0, 2e6]  # rad/s: a unit error
        elif kind == "nan_w":
            w[2] = math.nan
        elif kind == "nan_t":
            tag = math.nan
        bad[k] = (kind, tag, q, w)
    return bad


def lost_host(fmu, unzip, method):
    """Stream the schedule; print the FMU's counters, log and the outputs at sample times."""
    from fmpy import read_model_description

    seq = Sequence(0, fmu, unzip, read_model_description(fmu))
    vr = seq.vr
    seq.act_instantiate()
    i = seq.inst
    i.setupExperiment(startTime=0.0)
    i.enterInitializationMode()
    i.setString([vr["method"]], [method])
    seq._present(seq._sample_values(0), "sample 0")
    i.exitInitializationMode()
    bad = _lost_schedule()
    logs, outputs, statuses = [], {}, []
    per = int(round(PERIOD / LOST_STEP))
    n_steps = (LOST_SAMPLES - 1) * per
    for n in range(n_steps):
        t = n * LOST_STEP
        k = n // per + 1  # sample k presented from t_{k-1}
        tries = [seq._sample_values(k)]
        if n % per == 0 and k in bad:
            kind, tag, q, w = bad[k]
            v = {f"sample.q[{j + 1}]": q[j] for j in range(4)}
            v.update({f"sample.w[{j + 1}]": w[j] for j in range(3)})
            v["sample.t"] = tag
            tries.insert(0, v)
        for v in tries:  # a refused step is retried, same time
            names = list(v)
            i.setReal([vr[x] for x in names], [v[x] for x in names])
            st, msgs, _ = seq.call(
                "doStep", i.doStep, currentCommunicationPoint=t, communicationStepSize=LOST_STEP
            )
            logs += [text for _, text in msgs]
            statuses.append(st)
            if st == 0:
                break
        assert st == 0, (t, logs[-3:])
        if (n + 1) % per == 0:
            outputs[(n + 1) // per] = i.getReal([vr[x] for x in OUT])
    counts = i.getInteger([vr["samples"], vr["accepted"], vr["rejected"]])
    seq.act_free()
    print(
        "LOST",
        json.dumps(
            {
                "counts": counts,
                "logs": logs,
                "outputs": outputs,
                "statuses": statuses,
                "problems": seq.problems,
            }
        ),
        flush=True,
    )


@pytest.mark.parametrize("method", ["hermite", "slerp"])
def test_no_sample_lost_each_is_used_or_rejected_with_its_reason(fmu, unzipped, method):
    proc = run_script(f"""
        import test_fmu_robustness as T
        T.lost_host({str(fmu)!r}, {str(unzipped)!r}, {method!r})
    """)
    assert proc.returncode == 0, f"host died ({proc.returncode})\n{proc.stderr[-3000:]}"
    res = json.loads(next(ln for ln in proc.stdout.splitlines() if ln.startswith("LOST ")).split(" ", 1)[1])
    assert res["problems"] == []
    bad = _lost_schedule()
    held, accepted, rejected = res["counts"]
    # every sample streamed is counted once: the good ones taken, the bad ones rejected
    assert accepted == LOST_SAMPLES and rejected == len(bad)
    assert held <= 3  # the window (2) plus the newest
    log = "\n".join(res["logs"])
    reasons = {
        "nan_q": "input sample.q[2] = nan is not finite",
        "zero_q": "is a zero quaternion",
        "old": "is older than the newest sample held",
        "fast": "is faster than 1e+06 rad/s",
        "nan_w": "input sample.w[3] = nan is not finite",
        "nan_t": "input sample.t = nan is not finite",
    }
    for _k, (kind, tag, _, _) in bad.items():
        # each rejected sample is in the log with its time tag and its reason
        line = next((ln for ln in res["logs"] if repr(tag) in ln and reasons[kind] in ln), None)
        assert line is not None, (kind, tag, log[-3000:])
    # the refused steps are exactly those that presented a NaN/zero/fast sample
    assert res["statuses"].count(2) == sum(kind != "old" for kind, *_ in bad.values())
    # every accepted sample is used: the output passes through it at its time
    # (an interpolation reproduces its samples, to rounding: a few 1e-16 rad)
    for k, y in res["outputs"].items():
        q, w = truth(int(k) * PERIOD)
        assert att_angle(y[:4], q) < 1e-14, k
        if method == "hermite":  # hermite also reproduces the sample rates
            assert np.allclose(y[4:], w, rtol=0, atol=1e-12), k


# ====================================================================== soak
SOAK_STEPS = 100_000  # 1 ms steps: 100 s streamed at 10 Hz (~5 s of CPU)
# KiB, RSS growth allowed between 20k and 100k steps. Measured: ~200 KiB, a
# growth that levels off by ~200k steps (the allocator warming up: 0 KiB from
# 200k to 1M, docs/robustness.md). A leak of one 32-byte object per step would
# add 2.5 MiB over these 80k steps, one 1 KiB interpolator per sample 0.8 MiB.
SOAK_GROWTH_KIB = 640
SOAK_ACCURACY = 3e-7  # rad, hermite at 10 Hz on the truth (test_fmu.ACCURACY)


def test_soak_memory_stays_flat_and_outputs_finite(fmu):
    from fmu_helpers import HERE

    proc = run_script(
        f"""
        import runpy, sys
        sys.argv = ["soak", "--steps", "{SOAK_STEPS}", "--checkpoints", "20000,{SOAK_STEPS}",
                    "--fmu", {str(fmu)!r}, "--json"]
        runpy.run_path({str(HERE.parent / "bench" / "soak.py")!r}, run_name="__main__")
    """,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    first, last = res["checkpoints"]
    assert (first["steps"], last["steps"]) == (20000, SOAK_STEPS)
    assert last["rss_kib"] - first["rss_kib"] < SOAK_GROWTH_KIB, res["checkpoints"]
    assert res["bad_outputs"] == 0
    assert res["max_error_rad"] < SOAK_ACCURACY
    # every sample streamed was taken, none lost or rejected; only the window is held
    assert res["accepted"] == res["presented"] == SOAK_STEPS // 100 + 1
    assert res["rejected"] == 0 and res["held_max"] <= 3


# ====================================================================== coexistence
COEXIST = {
    "hermite": {"method": "hermite"},
    "slerp_delayed": {"method": "slerp", "delay": 0.05},
    "plant": {"method": "propagate", "J[1,1]": 3.0, "J[2,2]": 2.0, "J[3,3]": 1.5},
}


@pytest.fixture(scope="module")
def passthrough(tmp_path_factory):
    import subprocess
    import sys

    from fmu_helpers import HERE

    dest = tmp_path_factory.mktemp("passthrough")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pythonfmu",
            "build",
            "-f",
            str(HERE.parent / "bench" / "passthrough" / "PassThrough.py"),
            "-d",
            str(dest),
            "--no-external-tool",
        ],
        check=True,
        capture_output=True,
    )
    return dest / "PassThrough.fmu"


def coexist_host(fmu, passthrough, together, steps=60, h=0.01):
    """Run the COEXIST instances (with the pass-through FMU loaded too, if ``together``)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(fmu)

    def make(name, params):
        inst = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="Attitude", instanceName=name)
        inst.instantiate()
        inst.setupExperiment(startTime=0.0)
        inst.enterInitializationMode()
        for k, v in params.items():
            (inst.setString if isinstance(v, str) else inst.setReal)([vr[k]], [v])
        inst.setReal([vr[n] for n in INPUTS], _inputs(0))
        inst.exitInitializationMode()
        return inst

    def _inputs(k, torque=0.02):
        q, w = truth(k * PERIOD)
        return list(q) + list(w) + [k * PERIOD, 0.0, 0.0, torque]

    out = {name: [] for name in COEXIST}
    pt_out = []
    if together:
        pmd = read_model_description(passthrough)
        pvr = {v.name: v.valueReference for v in pmd.modelVariables}
        pt = FMU2Slave(
            guid=pmd.guid,
            unzipDirectory=extract(passthrough),
            modelIdentifier="PassThrough",
            instanceName="pt",
        )
        pt.instantiate()
        pt.setupExperiment(startTime=0.0)
        pt.enterInitializationMode()
        pt.exitInitializationMode()
        insts = {name: make(name, p) for name, p in COEXIST.items()}
        groups = [insts]
    else:
        groups = [{name: make(name, p)} for name, p in COEXIST.items()]
    for group in groups:  # alone: one instance after the other; together: interleaved
        for n in range(steps):
            k = int(n * h / PERIOD + 1e-9) + 1
            for name, inst in group.items():
                inst.setReal([vr[x] for x in INPUTS], _inputs(k))
                inst.doStep(currentCommunicationPoint=n * h, communicationStepSize=h)
                out[name].append(inst.getReal([vr[x] for x in OUT]))
            if together:
                pt.setReal([pvr[x] for x in INPUTS], _inputs(k))
                pt.doStep(currentCommunicationPoint=n * h, communicationStepSize=h)
                pt_out.append((pt.getReal([pvr[x] for x in OUT]), _inputs(k)[:7]))
        for inst in group.values():
            inst.terminate()
            inst.freeInstance()
    if together:
        pt.terminate()
        pt.freeInstance()
    print("COEXIST", json.dumps({"out": out, "pt": pt_out}), flush=True)


def test_beside_another_pythonfmu_fmu_instances_run_side_by_side_independently(fmu, passthrough):
    runs = {}
    for together in (False, True):
        proc = run_script(f"""
            import test_fmu_robustness as T
            T.coexist_host({str(fmu)!r}, {str(passthrough)!r}, {together!r})
        """)
        assert proc.returncode == 0, f"host died ({proc.returncode})\n{proc.stderr[-3000:]}"
        runs[together] = json.loads(
            next(ln for ln in proc.stdout.splitlines() if ln.startswith("COEXIST ")).split(" ", 1)[1]
        )
    alone, both = runs[False]["out"], runs[True]["out"]
    for name in COEXIST:
        # side by side (interleaved, next to the pass-through) = alone, to the bit
        assert both[name] == alone[name], name
        assert all(math.isfinite(x) for row in both[name] for x in row)
    assert both["hermite"] != both["slerp_delayed"] != both["plant"]
    # the pass-through did its own job: its outputs are its sample inputs
    assert all(y == u for y, u in runs[True]["pt"]) and len(runs[True]["pt"]) == 60
    # and each Attitude instance did its: hermite on the truth (4th order at 10 Hz)
    for n, y in enumerate(both["hermite"]):
        q, _ = truth((n + 1) * 0.01)
        assert att_angle(y[:4], q) < SOAK_ACCURACY


def test_a_host_that_dies_mid_batch_is_reported_with_the_seed():
    # the harness itself: a subprocess killed inside sequence 7 names seed 7
    proc = _collect(
        run_script("""
        import os
        print("SEQ-START 6", flush=True)
        print("SEQ-END 6 []", flush=True)
        print("SEQ-START 7", flush=True)
        os.abort()
    """)
    )
    _, ended, crashed = proc
    assert ended == {6: []} and crashed == [7] and proc[0].returncode != 0
