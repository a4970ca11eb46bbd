"""Attitude.fmu: the pythonfmu co-simulation slave over :mod:`attitude_fmu.stream`.

A thin adapter: it declares the FMI variables (structured names, units,
descriptions), hands streamed samples and torque to a
:class:`attitude_fmu.stream.SampleStream`, and copies its answer to the
outputs. No algorithm lives here.

Conventions (those of the library): quaternion ``[x, y, z, w]`` scalar last
(``q[4]`` is the scalar), Hamilton product, reference-to-body attitude, body
rates in body axes (rad/s), torque in body axes (N.m), inertia in body axes
(kg.m2), times in s.

Crash safety: pythonfmu turns an exception escaping ``do_step``, a getter or a
setter into fmi2Fatal and a corrupted host heap, so every entry point here
catches everything, logs a message naming the variable and the value, and
refuses the step (``do_step`` returns False: fmi2Discard) or ignores the value.
Bad parameters are reported at initialization; every later step is refused.
A refused step changes nothing held (a sample it took is given back and
offered again). Calls out of the FMI 2.0 order (a second
fmi2ExitInitializationMode, fmi2SetupExperiment after initialization,
fmi2DoStep after fmi2Terminate or going back in time, a negative or non-finite
step) are logged and ignored or refused: pythonfmu can return only fmi2OK or
fmi2Fatal from every call but fmi2DoStep, so "ignored" comes with fmi2OK.
"""

import math
import os
import json
import traceback
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import (Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability,
                       Integer, Real, String)
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

_IN = Fmi2Causality.input
_OUT = Fmi2Causality.output
_PAR = Fmi2Causality.parameter
_CONT = Fmi2Variability.continuous
_DISC = Fmi2Variability.discrete
_FIXED = Fmi2Variability.fixed

# name -> (kg, m, s, rad) exponents of the SI base units
_UNITS = {"s": (0, 0, 1, 0), "rad/s": (0, 0, -1, 1), "N.m": (1, 2, -2, 0),
          "kg.m2": (1, 2, 0, 0)}

from attitude_fmu.stream import METHODS as _METHOD_NAMES, TIMINGS as _TIMING_NAMES

# the library's registries (attitude_fmu.interpolation.METHODS, TIMINGS), for the
# parameter descriptions
_METHODS = ", ".join(_METHOD_NAMES)
_TIMINGS = ", ".join(_TIMING_NAMES)

# Input slots in self._u
_SQ, _SW, _ST, _TQ = 0, 4, 7, 8
#: Relative tolerance on the communication point of fmi2DoStep: the FMU's end of
#: step (the master's point + step size) and the master's next point (its own
#: sum, or t0 + n h) differ by an ulp or two of t (~1e-16 relative).
_TIME_TOLERANCE = 1e-13
_INPUT_NAMES = ([f"sample.q[{i}]" for i in range(1, 5)] + [f"sample.w[{i}]" for i in range(1, 4)]
                + ["sample.t"] + [f"torque[{i}]" for i in range(1, 4)])


class Attitude(Fmi2Slave):
    """Continuous attitude and body rate from streamed samples, a table, or torque."""

    author = "attitude-fmu"
    description = ("Attitude quaternion interpolation of streamed or tabulated samples "
                   "and rigid-body attitude propagation driven by torque (FMI 2.0 CS)")
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0,
                                                    step_size=0.001)
        # inputs: sample.q[1..4], sample.w[1..3], sample.t, torque[1..3]
        self._u = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        # parameters
        self._p = {"method": "hermite", "timing": "linear", "degree": 3, "table": "",
                   "delay": 0.0, "J": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                   "q0": [0.0, 0.0, 0.0, 1.0], "w0": [0.0, 0.0, 0.0]}
        # outputs
        self._q = (0.0, 0.0, 0.0, 1.0)
        self._w = (0.0, 0.0, 0.0)
        self._extrapolating = True
        self._ambiguous = False
        self._samples = 0
        self._accepted = 0
        self._rejected = 0
        # hidden state
        self._rejected_key = None    # repr(sample.t) of the last sample counted as rejected
        self._undo = None            # what a refused step gives back (see do_step)
        self._stream = None
        self._failed = None          # message of a failed initialization
        self._initialized = False
        self._touched = False        # sample.t set by the master at least once
        self._last_st = None         # last sample.t value seen (exact float)
        self._start_time = 0.0
        self._phase = "instantiated"  # -> "init" -> "step" -> "terminated" (FMI 2.0 states)
        self._time = 0.0             # communication time: the end of the last step taken
        self._last_refusal = None    # message of the last refused step (logged once a run)
        self._units = {}
        self._reported = set()       # (variable, value) pairs already logged
        self._declare()

    # ------------------------------------------------------------ variables
    def _var(self, var, unit=None):
        self.register_variable(var, nested=False)
        if unit is not None:
            self._units[var.name] = unit

    def _declare(self):
        u = self._u
        p = self._p
        qdesc = ["x (vector part, 1st)", "y (vector part, 2nd)", "z (vector part, 3rd)",
                 "scalar part"]
        for i in range(4):
            self._var(Real(f"sample.q[{i + 1}]", causality=_IN, variability=_CONT,
                           start=u[_SQ + i],
                           description=f"Sample attitude quaternion, {qdesc[i]}; reference to "
                                       f"body, scalar last (normalized if not unit)",
                           getter=lambda k=_SQ + i: u[k],
                           setter=lambda v, k=_SQ + i: u.__setitem__(k, v)))
        for i in range(3):
            self._var(Real(f"sample.w[{i + 1}]", causality=_IN, variability=_CONT,
                           start=0.0,
                           description=f"Sample body rate, body axis {i + 1}",
                           getter=lambda k=_SW + i: u[k],
                           setter=lambda v, k=_SW + i: u.__setitem__(k, v)), "rad/s")
        self._var(Real("sample.t", causality=_IN, variability=_CONT, start=0.0,
                       description="Time tag of the sample; a new sample is taken whenever "
                                   "it increases (by more than a relative 1e-12)",
                       getter=lambda: u[_ST], setter=self._set_sample_t), "s")
        for i in range(3):
            self._var(Real(f"torque[{i + 1}]", causality=_IN, variability=_CONT, start=0.0,
                           description=f"External torque on the body, body axis {i + 1}",
                           getter=lambda k=_TQ + i: u[k],
                           setter=lambda v, k=_TQ + i: u.__setitem__(k, v)), "N.m")

        def par_setter(key, idx=None):
            def setter(v):
                if self._phase in ("step", "terminated"):
                    self._warn_once(f"{self._pname(key, idx)}", v,
                                    f"parameter {self._pname(key, idx)} is fixed after "
                                    f"initialization; the value {v!r} is ignored.")
                    return
                if idx is None:
                    p[key] = v
                else:
                    p[key][idx] = v
            return setter

        self._var(String("method", causality=_PAR, variability=_FIXED, start=p["method"],
                         description=f"Interpolation method, one of: {_METHODS}",
                         getter=lambda: p["method"], setter=par_setter("method")))
        self._var(String("timing", causality=_PAR, variability=_FIXED, start=p["timing"],
                         description=f"Time function of slerp, one of: {_TIMINGS}",
                         getter=lambda: p["timing"], setter=par_setter("timing")))
        self._var(Integer("degree", causality=_PAR, variability=_FIXED, start=p["degree"],
                          description="Polynomial degree (method polynomial)",
                          getter=lambda: p["degree"], setter=par_setter("degree")))
        for i in range(3):
            for j in range(3):
                k = 3 * i + j
                self._var(Real(f"J[{i + 1},{j + 1}]", causality=_PAR, variability=_FIXED,
                               start=p["J"][k],
                               description=f"Inertia tensor in body axes, row {i + 1}, "
                                           f"column {j + 1} (symmetric positive definite)",
                               getter=lambda k=k: p["J"][k], setter=par_setter("J", k)),
                          "kg.m2")
        for i in range(4):
            self._var(Real(f"q0[{i + 1}]", causality=_PAR, variability=_FIXED,
                           start=p["q0"][i],
                           description=f"Initial attitude before any sample, {qdesc[i]}",
                           getter=lambda k=i: p["q0"][k], setter=par_setter("q0", i)))
        for i in range(3):
            self._var(Real(f"w0[{i + 1}]", causality=_PAR, variability=_FIXED, start=0.0,
                           description=f"Initial body rate before any sample, body axis {i + 1}",
                           getter=lambda k=i: p["w0"][k], setter=par_setter("w0", i)),
                      "rad/s")
        self._var(String("table", causality=_PAR, variability=_FIXED, start="",
                         description="Path of a CSV or CCSDS AEM attitude table used before "
                                     "the streamed samples (empty: none)",
                         getter=lambda: p["table"], setter=par_setter("table")))
        self._var(Real("delay", causality=_PAR, variability=_FIXED, start=0.0,
                       description="Output delay: the output at t is the attitude at t - delay",
                       getter=lambda: p["delay"], setter=par_setter("delay")), "s")

        for i in range(4):
            self._var(Real(f"q[{i + 1}]", causality=_OUT, variability=_CONT,
                           description=f"Attitude quaternion, {qdesc[i]}; reference to body, "
                                       f"scalar last, sign-continuous",
                           getter=lambda k=i: self._q[k]))
        for i in range(3):
            self._var(Real(f"w[{i + 1}]", causality=_OUT, variability=_CONT,
                           description=f"Body rate, body axis {i + 1} (exact derivative of q)",
                           getter=lambda k=i: self._w[k]), "rad/s")
        self._var(Boolean("ambiguous", causality=_OUT, variability=_DISC,
                          description="The interval being interpolated may rotate faster "
                                      "than pi per sample interval (positions alone "
                                      "cannot tell)",
                          getter=lambda: self._ambiguous))
        self._var(Boolean("extrapolating", causality=_OUT, variability=_DISC,
                          description="The output is propagated past the newest sample "
                                      "(or no sample is held yet)",
                          getter=lambda: self._extrapolating))
        self._var(Integer("samples", causality=_OUT, variability=_DISC,
                          description="Number of samples held in memory (table rows plus "
                                      "the streamed window)",
                          getter=lambda: self._samples))
        self._var(Integer("accepted", causality=_OUT, variability=_DISC,
                          description="Number of samples accepted since initialization "
                                      "(table rows plus streamed samples taken)",
                          getter=lambda: self._accepted))
        self._var(Integer("rejected", causality=_OUT, variability=_DISC,
                          description="Number of streamed samples rejected since "
                                      "initialization, each logged with its reason (older "
                                      "time tag, NaN/inf, zero quaternion, rate too high, "
                                      "interpolation not finite)",
                          getter=lambda: self._rejected))
        self._real_vars = {vr: v for vr, v in self.vars.items() if isinstance(v, Real)}
        # fast paths of set_real/get_real (the per-step calls): input slots, output slots
        self._in_slot = {vr: k for k, name in enumerate(_INPUT_NAMES)
                         for vr, v in self.vars.items() if v.name == name}
        out_names = [f"q[{i}]" for i in range(1, 5)] + [f"w[{i}]" for i in range(1, 4)]
        self._out_slot = {vr: k for k, name in enumerate(out_names)
                          for vr, v in self.vars.items() if v.name == name}

    def _set_sample_t(self, v):
        self._u[_ST] = v
        self._touched = True

    @staticmethod
    def _pname(key, idx):
        if idx is None:
            return key
        if key == "J":
            return f"J[{idx // 3 + 1},{idx % 3 + 1}]"
        return f"{key}[{idx + 1}]"

    # ------------------------------------------------------------ XML
    def to_xml(self, model_options=dict()):
        """pythonfmu's XML plus UnitDefinitions, units, InitialUnknowns."""
        root = super().to_xml(model_options)
        children = list(root)
        cs = root.find("CoSimulation")
        units = Element("UnitDefinitions")
        for name, (kg, m, s, rad) in _UNITS.items():
            unit = SubElement(units, "Unit", {"name": name})
            base = {k: str(v) for k, v in (("kg", kg), ("m", m), ("s", s), ("rad", rad)) if v}
            SubElement(unit, "BaseUnit", base)
        root.insert(children.index(cs) + 1, units)
        for sv in root.find("ModelVariables"):
            unit = self._units.get(sv.get("name"))
            if unit is not None:
                sv.find("Real").set("unit", unit)
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            init = SubElement(structure, "InitialUnknowns")
            for u in outputs:
                SubElement(init, "Unknown", {"index": u.get("index")})
        return root

    # ------------------------------------------------------------ logging
    def _warn_once(self, key, value, msg, status=Fmi2Status.warning):
        k = (key, repr(value))
        if k in self._reported:
            return
        if len(self._reported) > 1000:
            self._reported.clear()
        self._reported.add(k)
        self.log(msg, status)

    def _error(self, msg):
        self.log(msg, Fmi2Status.error)

    # ------------------------------------------------------------ life cycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            if self._phase != "instantiated":
                self._error(f"fmi2SetupExperiment(startTime = {start_time!r}) in the "
                            f"{self._phase!r} state is not allowed (only right after "
                            f"fmi2Instantiate or fmi2Reset); ignored.")
                return
            self._start_time = float(start_time)
            self._time = self._start_time
        except Exception as exc:  # never let anything out
            self._error(f"setup_experiment: start time {start_time!r}: {exc}")

    def enter_initialization_mode(self):
        try:
            if self._phase != "instantiated":
                self._error(f"fmi2EnterInitializationMode in the {self._phase!r} state is not "
                            f"allowed; ignored.")
                return
            self._phase = "init"
        except Exception:
            pass

    def exit_initialization_mode(self):
        try:
            if self._phase in ("step", "terminated"):
                self._error(f"fmi2ExitInitializationMode in the {self._phase!r} state is not "
                            f"allowed; ignored (the samples held are kept).")
                return
            if self._phase != "init":
                self.log("fmi2ExitInitializationMode without fmi2EnterInitializationMode; "
                         "initializing anyway.", Fmi2Status.warning)
            self._phase = "step"
            self._time = self._start_time
        except Exception:
            pass
        try:
            self._stream = self._make_stream()
        except Exception as exc:
            self._failed = f"initialization failed: {exc}"
            self._error(self._failed + " Every step will be refused.")
            self._initialized = True
            return
        self._initialized = True
        self._samples = self._stream.samples
        self._accepted = self._stream.samples  # the table rows
        try:
            ok = self._take_inputs(self._start_time)
            self._last_refusal = None  # the first refused step says why again
            if not ok:
                return
            self._compute(self._start_time, (0.0, 0.0, 0.0))
        except ValueError as exc:
            self._error(f"initialization: {exc}")
        except Exception as exc:
            self._error(f"initialization: {type(exc).__name__}: {exc}")

    def _make_stream(self, p=None, start_time=None):
        from attitude_fmu.stream import SampleStream
        p = self._p if p is None else p
        start_time = self._start_time if start_time is None else start_time
        table = None
        if p["table"]:
            table = self._read_table(p["table"])
        J = p["J"]
        for k, v in enumerate(J):
            if not math.isfinite(v):
                raise ValueError(f"parameter {self._pname('J', k)} = {v!r} is not finite.")
        inertia = [J[0:3], J[3:6], J[6:9]]
        try:
            return SampleStream(p["method"], timing=p["timing"], degree=p["degree"],
                                inertia=inertia, q0=p["q0"], w0=p["w0"], delay=p["delay"],
                                table=table, start_time=start_time)
        except ValueError as exc:
            msg = str(exc)
            if "inertia" in msg:
                msg = f"parameters J[1,1]..J[3,3] = {inertia}: {msg}"
            raise ValueError(msg) from None

    def _read_table(self, path):
        from attitude_fmu.tables import read_table
        candidates = [path]
        if not os.path.isabs(path) and self.resources:
            candidates.append(os.path.join(self.resources, path))
        for c in candidates:
            if os.path.isfile(c):
                try:
                    return read_table(c)
                except Exception as exc:
                    raise ValueError(f"parameter table = {path!r}: cannot read it: {exc}") from None
        raise ValueError(f"parameter table = {path!r}: no such file (looked in the working "
                         f"directory {os.getcwd()!r} and the FMU resources).")

    def terminate(self):
        try:
            if self._phase != "step":
                self.log(f"fmi2Terminate in the {self._phase!r} state (before "
                         f"initialization); nothing to terminate.", Fmi2Status.warning)
            self._phase = "terminated"
        except Exception:
            pass

    def reset(self):
        try:
            self._stream = None
            self._initialized = False
            self._failed = None
            self._touched = False
            self._last_st = None
            self._phase = "instantiated"
            self._last_refusal = None
        except Exception:
            pass

    # ------------------------------------------------------------ stepping
    def _take_inputs(self, now):
        """Check the inputs and offer a changed sample; False refuses the step.

        ``now`` is the communication time the next output is for (s).
        """
        u = self._u
        s = sum(u)
        if s - s != 0.0:  # some input is NaN or inf
            for k, (name, x) in enumerate(zip(_INPUT_NAMES, u)):
                if not math.isfinite(x):
                    msg = f"input {name} = {x!r} is not finite; step refused."
                    if k <= _ST and self._touched and u[_ST] != self._last_st:
                        self._count_rejection(u[_ST])  # a new sample with a NaN: rejected
                        msg += f" (The sample at sample.t = {u[_ST]!r} is rejected.)"
                    return self._refuse(msg)
        st = u[_ST]
        if self._touched and st != self._last_st:
            stream = self._stream
            # a step refused after the sample was taken gives it back (do_step)
            self._undo = (stream.get_state(), self._samples, self._accepted)
            try:
                status, warning = stream.add(st, (u[0], u[1], u[2], u[3]), (u[4], u[5], u[6]),
                                             now=now - stream.delay)
            except ValueError:
                self._undo = None
                self._count_rejection(st)
                raise
            self._last_st = st  # (not when add raised: the sample is offered again)
            if status == "new":
                self._accepted += 1
            elif status == "old":
                self._count_rejection(st)
            if warning is not None:
                self._warn_once("sample", st, warning)
            self._samples = stream.samples
        return True

    def _count_rejection(self, st):
        """Count the sample tagged ``st`` as rejected (once however often it is offered)."""
        key = repr(st)
        if key != self._rejected_key:
            self._rejected_key = key
            self._rejected += 1

    def _compute(self, t, torque):
        q, w, ex, amb = self._stream.output(t, torque)
        self._q = q
        self._w = w
        self._extrapolating = ex
        self._ambiguous = amb

    def _give_back(self):
        """Undo the sample taken in a step that is then refused: a refused step changes nothing."""
        if self._undo is not None:
            state, self._samples, self._accepted = self._undo
            self._undo = None
            try:
                self._stream.set_state(state)
            except Exception as exc:  # (never seen) never let anything out of do_step
                self._error(f"restoring the samples held before the refused step: {exc}")

    def _refuse(self, msg):
        """Log why a step is refused (once while the same reason repeats); False."""
        if msg != self._last_refusal:
            self._last_refusal = msg
            self._error(msg)
        return False

    def _check_step(self, current_time, step_size):
        """Why ``doStep(current_time, step_size)`` cannot be taken, or None."""
        if self._phase == "terminated":
            return "fmi2DoStep after fmi2Terminate; step refused (fmi2Reset first)."
        if self._failed is not None:
            return self._failed + " Step refused."
        if self._stream is None or self._phase != "step":
            return "fmi2DoStep before initialization (fmi2ExitInitializationMode); step refused."
        end = current_time + step_size
        if not (math.isfinite(current_time) and math.isfinite(step_size) and math.isfinite(end)):
            return (f"fmi2DoStep(currentCommunicationPoint = {current_time!r}, "
                    f"communicationStepSize = {step_size!r}): not finite; step refused.")
        if step_size < 0.0:
            return (f"fmi2DoStep with a negative communicationStepSize = {step_size!r} at "
                    f"t = {current_time!r}; step refused.")
        tol = _TIME_TOLERANCE * max(1.0, abs(self._time))
        if current_time < self._time - tol:
            return (f"fmi2DoStep at currentCommunicationPoint = {current_time!r}, before the end "
                    f"of the last step (t = {self._time!r}): going back needs "
                    f"fmi2SetFMUstate; step refused.")
        if current_time > self._time + tol:
            self._warn_once("gap", None,
                            f"fmi2DoStep at currentCommunicationPoint = {current_time!r}, after "
                            f"the end of the last step (t = {self._time!r}); continuing from "
                            f"{current_time!r}.")
        return None

    def do_step(self, current_time, step_size):
        self._undo = None
        try:
            why = self._check_step(current_time, step_size)
            if why is not None:
                return self._refuse(why)
            end = current_time + step_size
            if not self._take_inputs(end):
                return False
            u = self._u
            self._compute(end, (u[_TQ], u[_TQ + 1], u[_TQ + 2]))
            self._time = end
            self._last_refusal = None
            return True
        except ValueError as exc:
            self._give_back()
            self._last_st = None  # offer the sample again next step
            return self._refuse(f"{exc} (at t = {current_time!r}); step refused.")
        except Exception as exc:
            self._give_back()
            self._error(f"do_step at t = {current_time!r}, h = {step_size!r}: "
                        f"{type(exc).__name__}: {exc}; step refused.\n{traceback.format_exc()}")
            return False

    # ------------------------------------------------------------ getters/setters
    def set_real(self, vrs, values):
        try:
            slots = self._in_slot
            u = self._u
            for vr, v in zip(vrs, values):
                k = slots.get(vr)
                if k is None:
                    self._set_real_one(vr, v)
                else:
                    u[k] = v
                    if k == _ST:
                        self._touched = True
        except Exception:
            for vr, v in zip(vrs, values):
                self._set_real_one(vr, v)

    def _wrong_reference(self, vr, kind):
        """Message for a value reference that is not a ``kind`` variable of this FMU."""
        var = self.vars.get(vr) if isinstance(vr, int) else None
        if var is None:
            return f"valueReference {vr!r} is no variable of this FMU"
        return (f"valueReference {vr} is {var.name!r}, a {type(var).__name__} variable, "
                f"not a {kind}")

    def _set_real_one(self, vr, v):
        var = self._real_vars.get(vr)
        if var is None:
            self._error(f"fmi2SetReal: {self._wrong_reference(vr, 'Real')}; value {v!r} ignored.")
            return
        if var.setter is None:
            self._error(f"fmi2SetReal: {var.name} is an output and cannot be set; value {v!r} "
                        f"ignored.")
            return
        try:
            var.setter(v)
        except Exception as exc:
            self._bad_set(vr, v, exc)

    def _bad_set(self, vr, v, exc):
        try:
            name = self.vars[vr].name
        except Exception:
            name = f"valueReference {vr}"
        self._error(f"setting {name} = {v!r} failed ({exc}); ignored.")

    def _safe_set(self, kind, vrs, values):
        for vr, v in zip(vrs, values):
            var = self.vars.get(vr) if isinstance(vr, int) else None
            if var is None or type(var).__name__ != kind:
                self._error(f"fmi2Set{kind}: {self._wrong_reference(vr, kind)}; value {v!r} "
                            f"ignored.")
                continue
            if var.setter is None:
                self._error(f"fmi2Set{kind}: {var.name} is an output and cannot be set; value "
                            f"{v!r} ignored.")
                continue
            try:
                var.setter(v)
            except Exception as exc:
                self._bad_set(vr, v, exc)

    def set_integer(self, vrs, values):
        self._safe_set("Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._safe_set("Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._safe_set("String", vrs, values)

    def get_real(self, vrs):
        try:
            slots = self._out_slot
            y = self._q + self._w
            return [y[slots[vr]] for vr in vrs]  # the per-step call: outputs only
        except Exception:
            return self._safe_get("Real", vrs, math.nan, float)

    def _safe_get(self, kind, vrs, fallback, convert):
        """Values of ``vrs``; ``fallback`` (and a logged error) for a wrong reference."""
        out = []
        for vr in vrs:
            var = self.vars.get(vr) if isinstance(vr, int) else None
            if var is None or type(var).__name__ != kind:
                self._error(f"fmi2Get{kind}: {self._wrong_reference(vr, kind)}; returned "
                            f"{fallback!r}.")
                out.append(fallback)
                continue
            try:
                out.append(convert(var.getter()))
            except Exception as exc:
                self._error(f"fmi2Get{kind}: {var.name}: {exc}; returned {fallback!r}.")
                out.append(fallback)
        return out

    def get_integer(self, vrs):
        return self._safe_get("Integer", vrs, 0, int)

    def get_boolean(self, vrs):
        return self._safe_get("Boolean", vrs, False, bool)

    def get_string(self, vrs):
        return self._safe_get("String", vrs, "", str)

    # ------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        try:
            return {"u": list(self._u), "p": {k: (list(v) if isinstance(v, list) else v)
                                              for k, v in self._p.items()},
                    "out": (self._q, self._w, self._extrapolating, self._ambiguous,
                            self._samples, self._accepted, self._rejected),
                    "stream": None if self._stream is None else self._stream.get_state(),
                    "hidden": (self._failed, self._initialized, self._touched, self._last_st,
                               self._start_time, self._phase, self._time, self._rejected_key)}
        except Exception as exc:
            self._error(f"get FMU state: {type(exc).__name__}: {exc}")
            return {}

    def _set_fmu_state(self, state):
        """Restore a state of :meth:`_get_fmu_state`: all of it, or (bad state) none of it."""
        try:
            if not state:
                self._error("set FMU state: empty or unreadable state ignored; nothing changed.")
                return
            u = [float(x) for x in state["u"]]
            p = {k: (list(v) if isinstance(v, list) else v) for k, v in state["p"].items()}
            if len(u) != len(self._u) or set(p) != set(self._p):
                raise ValueError("not a state of this FMU")
            (failed, initialized, touched, last_st, start_time, phase, time,
             rejected_key) = state["hidden"]
            q, w, extrapolating, ambiguous, samples, accepted, rejected = state["out"]
            q, w = tuple(float(x) for x in q), tuple(float(x) for x in w)
            if len(q) != 4 or len(w) != 3:
                raise ValueError("not a state of this FMU")
            stream = None
            if state["stream"] is not None:
                if p == self._p and self._stream is not None:
                    stream, undo = self._stream, self._stream.get_state()
                else:
                    stream, undo = self._make_stream(p, start_time), None
                try:
                    stream.set_state(state["stream"])
                except Exception:
                    if undo is not None:
                        stream.set_state(undo)
                    raise
        except Exception as exc:
            self._error(f"set FMU state: {type(exc).__name__}: {exc}; state not restored, "
                        f"nothing changed.")
            return
        self._u[:] = u
        self._p.clear()
        self._p.update(p)
        (self._failed, self._initialized, self._touched, self._last_st, self._start_time,
         self._phase, self._time, self._rejected_key) = (
            failed, initialized, touched, last_st, start_time, phase, time, rejected_key)
        (self._q, self._w, self._extrapolating, self._ambiguous, self._samples,
         self._accepted, self._rejected) = (q, w, extrapolating, ambiguous, samples,
                                            int(accepted), int(rejected))
        self._stream = stream
        self._last_refusal = None

    # Serialized states are JSON (plain numbers, strings, lists; floats round-trip
    # exactly, inf and NaN as Infinity/NaN): unlike a pickle, bytes from a file
    # cannot run code when deserialized. Tuples come back as lists; _set_fmu_state
    # and SampleStream.set_state convert them.
    @staticmethod
    def _fmu_state_to_bytes(state):
        try:
            return json.dumps(state).encode("utf-8")
        except Exception:
            return b"{}"

    @staticmethod
    def _fmu_state_from_bytes(state):
        try:
            out = json.loads(bytes(state).decode("utf-8"))
            return out if isinstance(out, dict) else {}
        except Exception:
            return {}
