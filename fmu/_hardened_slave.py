"""A hardened pythonfmu co-simulation slave: the FMI 2.0 machinery, no model.

Shipped inside the FMU next to the model script (``fmu/Attitude.py``), which
subclasses :class:`HardenedSlave` and supplies the variables and the step.
What it does for any model built on it (pythonfmu 0.7.0):

- **FMI 2.0 states.** instantiated -> init -> step -> terminated, with every
  call out of order (a second fmi2ExitInitializationMode, fmi2SetupExperiment
  after initialization, fmi2DoStep before initialization, after fmi2Terminate
  or going back in time, a negative or non-finite step) logged and ignored
  or refused. pythonfmu can return only fmi2OK or fmi2Fatal from every call
  but fmi2DoStep, so "ignored" comes with fmi2OK.
- **Nothing escapes.** pythonfmu turns an exception leaving ``do_step``, a
  getter or a setter into fmi2Fatal, and a later fmi2FreeInstance then
  corrupts the host's heap; every entry point here catches everything, logs
  a message, and refuses the step or ignores the value.
- **Guarded, cheap get/set.** A wrong value reference, a wrong type or an
  output being set is logged and ignored (getters return a fallback). The
  per-step calls (setReal of the inputs, getReal of the Real outputs) take a
  fast path: the inputs are value references ``0 .. n-1`` and the Real
  outputs a contiguous block.
- **Values through the C front.** Under the FMU's C front
  (``fmu/shim/attitude_shim.c``, the Linux binary) the inputs live in the
  front's per-instance buffer (``self._u`` is a ctypes view of it) and the
  Real outputs are published there after every step: in step mode the front
  answers fmi2SetReal of inputs and fmi2GetReal of the Real outputs itself,
  without entering Python (see :class:`_Front`). Without the front (pythonfmu's
  own binary, another platform) ``self._u`` is a list and every call comes here.
- **The XML pythonfmu does not write.** UnitDefinitions with display units,
  ``unit``, ``quantity`` and ``displayUnit`` on Reals, NaN start values
  spelled as XML Schema wants (``NaN``), ModelStructure dependencies
  (outputs computed in fmi2DoStep depend on no input) and InitialUnknowns.
- **FMU state as JSON** (plain numbers, strings, lists): bytes from a file
  cannot run code. A state is checked whole before anything changes.
- **Logging that reaches the user.** pythonfmu 0.7.0 forwards a message only
  when the master enabled debug logging *and* listed the message's category
  (so ``logAll`` alone shows nothing), and each message leaks a few hundred
  bytes inside it. Errors must reach the user on every master's defaults
  (FMI 2.0 lets an FMU report errors whatever the debug logging), so
  messages go straight to the master's logger callback: errors always,
  warnings unless debug logging names categories without them, and
  ``logTrace`` (status OK) messages only when debug logging is on for
  ``logTrace`` or ``logAll`` (or for all categories). Repeated messages of
  one kind are rate-limited: the first :data:`LOG_REPEAT` are logged, then
  one line with the count at 100, 1000, 10000, ... of them.
"""

import ctypes
import json
import math
import os
import re
import sys
import traceback
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

__all__ = [
    "HardenedSlave",
    "LOG_REPEAT",
    "TIME_TOLERANCE",
    "MAX_STATE_SAMPLES",
    "check_keys",
    "check_numbers",
    "check_unit",
    "check_plain",
]

#: Messages of one kind logged in full; later ones are counted (one line at 100,
#: 1000, 10000, ... of them).
LOG_REPEAT = 20
#: Relative tolerance on the communication point of fmi2DoStep: the FMU's end of
#: step (the master's point + step size) and the master's next point (its own
#: sum, or t0 + n h) differ by an ulp or two of t (~1e-16 relative).
TIME_TOLERANCE = 1e-13

_CAUSALITY = {
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
    "parameter": Fmi2Causality.parameter,
}
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}
_FALLBACK = {"Real": (math.nan, float), "Integer": (0, int), "Boolean": (False, bool), "String": ("", str)}
_LEVELS = {
    Fmi2Status.ok: 0,
    Fmi2Status.warning: 1,
    Fmi2Status.discard: 2,
    Fmi2Status.error: 3,
    Fmi2Status.fatal: 4,
}
# Errors are also written to stderr unless the environment variable
# ATTITUDE_FMU_STDERR=0 (Ecos shows FMU messages only at its debug log level).
#: Numbers in a message: messages that differ only there are of one kind.
_NUMBER = re.compile(r"[-+]?(?:\d[\d.]*(?:e[-+]?\d+)?|nan|inf)")
_STATUS_CATEGORY = {
    0: "logTrace",
    1: "logStatusWarning",
    2: "logStatusDiscard",
    3: "logStatusError",
    4: "logStatusFatal",
}


class _NativeLogger:
    """The master's fmi2CallbackLogger, reached through pythonfmu 0.7.0's logger object.

    pythonfmu hands the slave the address of its C++ ``Fmi2Logger`` (keyword
    ``logger``): a vtable pointer, ``bool debugLogging_``, ``std::string
    instanceName_``, ``std::vector<std::string> categories_`` and the
    ``fmi2CallbackFunctions*`` (libstdc++ layout, x86-64). The layout is
    checked (the instance name must be found where it should be) before any
    pointer in it is followed; when the check fails, :meth:`attach` returns
    None and messages go through pythonfmu's own queue.
    """

    _CB = ctypes.CFUNCTYPE(
        None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p
    )

    def __init__(self, addr, words, name):
        self._addr = addr
        self._words = words
        self._name = name
        funcs = (ctypes.c_void_p * 5).from_address(words[9])
        self._env = funcs[4]
        self._fn = self._CB(funcs[0])
        self._on = ctypes.c_uint8.from_address(addr + 8)  # debugLogging_, read live

    @classmethod
    def attach(cls, addr, instance_name):
        try:
            if not isinstance(addr, int) or addr <= 4096 or addr % 8:
                return None
            if ctypes.sizeof(ctypes.c_void_p) != 8:
                return None
            name = str(instance_name).encode("utf-8")
            words = (ctypes.c_uint64 * 10).from_address(addr)
            flag = ctypes.c_uint8.from_address(addr + 8).value
            data, size = words[2], words[3]
            if flag not in (0, 1) or size != len(name):
                return None
            if size <= 15:
                if data != addr + 32:  # the short-string buffer inside the object
                    return None
            elif not (words[4] >= size and data > 4096):
                return None
            if ctypes.string_at(data, size) != name:
                return None
            begin, end, cap = words[6], words[7], words[8]
            if not (begin <= end <= cap) or (end - begin) % 32 or end - begin > 32 * 1000:
                return None
            if not words[9] or words[9] % 8:
                return None
            funcs = (ctypes.c_void_p * 5).from_address(words[9])
            if not funcs[0]:
                return None
            return cls(addr, words, name)
        except Exception:
            return None

    def on(self):
        """Whether the master turned debug logging on (one read: the per-step check)."""
        return self._on.value != 0

    def settings(self):
        """(debug logging on, categories) as the master last set them."""
        w = self._words
        on = self._on.value != 0
        cats = []
        for p in range(w[6], w[7], 32):
            s = (ctypes.c_uint64 * 2).from_address(p)
            if s[1] > 256:
                continue
            cats.append(ctypes.string_at(s[0], s[1]).decode("utf-8", "replace"))
        return on, cats

    def __call__(self, level, category, msg):
        # the message is a printf format for the master: a lone % would read varargs
        text = msg.replace("%", "%%").encode("utf-8", "replace")
        self._fn(self._env, self._name, level, category.encode("ascii"), text)


class _FrontLayout(ctypes.Structure):
    """The C front's per-instance buffer: ``Front`` of fmu/shim/attitude_shim.c."""

    _fields_ = [
        ("magic", ctypes.c_uint),
        ("size", ctypes.c_uint),
        ("n_u", ctypes.c_int),
        ("y_first", ctypes.c_int),
        ("n_y", ctypes.c_int),
        ("watch", ctypes.c_int),
        ("inputs_direct", ctypes.c_int),
        ("outputs_valid", ctypes.c_int),
        ("seen", ctypes.c_int),
        ("spare", ctypes.c_int),
        ("u", ctypes.c_double * 16),
        ("y", ctypes.c_double * 8),
        ("served", ctypes.c_ulonglong * 2),
    ]


_FRONT_MAGIC = 0x31465441  # "ATF1"
_FRONT_PENDING = "attitude_fmu_front_pending"
# slots of the int fields in _Front.flags (n_u, y_first, n_y, watch, inputs_direct, ...)
_F_WATCH, _F_DIRECT, _F_VALID, _F_SEEN = 3, 4, 5, 6


class _Front:
    """The C front's buffer of this instance: inputs ``u``, Real outputs ``y``, flags.

    The front (fmu/shim/attitude_shim.c) hands out the buffer of the instance
    it is instantiating (``attitude_fmu_front_pending``, while pythonfmu builds
    the slave). ``flags[_F_DIRECT]``: the front may store fmi2SetReal of inputs
    ``0 .. n_u-1`` itself (step mode only); ``flags[_F_VALID]``: ``y`` holds the
    current Real outputs, which the front then serves; ``flags[_F_SEEN]``: a
    direct set left the watched input holding a number (merged into
    ``_watched`` before that flag is next read or written).
    """

    __slots__ = ("flags", "u", "y")

    def __init__(self, addr, n_u, y_first, n_y):
        layout = _FrontLayout.from_address(addr)
        layout.n_u, layout.y_first, layout.n_y, layout.watch = n_u, y_first, n_y, -1
        layout.inputs_direct = layout.outputs_valid = layout.seen = 0
        self.flags = (ctypes.c_int * 8).from_address(addr + _FrontLayout.n_u.offset)
        self.u = (ctypes.c_double * n_u).from_address(addr + _FrontLayout.u.offset)
        self.y = (ctypes.c_double * n_y).from_address(addr + _FrontLayout.y.offset)

    @classmethod
    def attach(cls, resources, model, n_u, y_first, n_y):
        """The buffer the front made for the instance being instantiated, or None.

        Looked up in the loaded binary of this FMU (``binaries/linux64/<model>.so``
        beside the resources, else any loaded ``<model>.so``), opened with
        RTLD_NOLOAD: nothing is loaded, and a binary without the front (pythonfmu's
        own) has no such function.
        """
        try:
            if not sys.platform.startswith("linux") or ctypes.sizeof(ctypes.c_void_p) != 8:
                return None
            if not resources or not 0 < n_u <= 16 or not 0 < n_y <= 8:
                return None
            name = f"{model}.so"
            beside = os.path.join(os.path.dirname(os.path.realpath(resources)), "binaries", "linux64", name)
            addr = _pending_front(beside)
            if not addr:
                for path in _loaded_libraries("/" + name):
                    addr = _pending_front(path)
                    if addr:
                        break
            if not addr:
                return None
            head = (ctypes.c_uint * 2).from_address(addr)
            if head[0] != _FRONT_MAGIC or head[1] != ctypes.sizeof(_FrontLayout):
                return None
            return cls(addr, n_u, y_first, n_y)
        except Exception:
            return None


def _pending_front(path):
    """``attitude_fmu_front_pending()`` of the loaded library ``path`` (0: none)."""
    import _ctypes

    try:
        handle = _ctypes.dlopen(path, os.RTLD_NOLOAD | os.RTLD_LAZY)
    except OSError:
        return 0  # not loaded
    try:
        fn = ctypes.CFUNCTYPE(ctypes.c_void_p)(_ctypes.dlsym(handle, _FRONT_PENDING))
        return fn() or 0
    except OSError:
        return 0  # no front in it
    finally:
        _ctypes.dlclose(handle)


def _loaded_libraries(suffix):
    """Paths of the libraries mapped into this process whose names end with ``suffix``."""
    out = []
    try:
        with open("/proc/self/maps", "rb") as f:
            for line in f:
                path = line.rstrip(b"\n").split(None, 5)[-1]
                if path.endswith(os.fsencode(suffix)):
                    p = os.fsdecode(path)
                    if p not in out:
                        out.append(p)
    except OSError:
        pass
    return out


class HardenedSlave(Fmi2Slave):
    """FMI 2.0 co-simulation slave base: states, guarded get/set, XML, JSON state, logging.

    A subclass declares its variables with :meth:`_declare_variables`,
    implements :meth:`_initialize` (fmi2ExitInitializationMode: build the
    model; raise to fail it), :meth:`_step` (one communication step; return
    False or raise ValueError to refuse it), :meth:`_model_state` and
    :meth:`_check_model_state` (FMU state), and may implement
    :meth:`_preview` (outputs in Initialization Mode), :meth:`_give_back`
    (undo a refused step) and :meth:`_reset` (fmi2Reset).
    """

    log_categories = {
        "logStatusWarning": "Log messages with fmi2Warning status.",
        "logStatusDiscard": "Log messages with fmi2Discard status.",
        "logStatusError": "Log messages with fmi2Error status.",
        "logStatusFatal": "Log messages with fmi2Fatal status.",
        "logTrace": "Trace of the model's work (status OK): samples taken and rejected, "
        "interval switches, extrapolation start and end.",
        "logAll": "Log all messages.",
    }
    #: Schema tag of the FMU state (bumped when its layout changes).
    STATE_SCHEMA = "hardened-slave/1"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._native = _NativeLogger.attach(kwargs.get("logger"), self.instance_name)
        self._log_counts = {}
        self._mute = False  # no logging (the Initialization Mode preview)
        self._phase = "instantiated"  # -> "init" -> "step" -> "terminated" (FMI 2.0 states)
        self._start_time = 0.0
        self._time = 0.0  # communication time: the end of the last step taken
        self._failed = None  # message of a failed initialization
        self._last_refusal = None  # message of the last refused step (logged once a run)
        self._dirty = True  # something was set in Initialization Mode
        self._watch_slot = None  # an input whose NaN start value means "not set yet"
        self._watched = False  # it has been set to a number since instantiation
        self._specs = ()
        self._initial_dependencies = ()
        self._front = None  # the C front's buffer (_Front), when there is one

    # ------------------------------------------------------------ variables
    def _declare_variables(self, specs, getter, setter):
        """Declare ``specs`` (dicts of :mod:`attitude_fmu.fmu_interface`) in order.

        ``getter(spec)`` and ``setter(spec)`` make the accessors (``setter``
        returns None for outputs). Inputs must come first (value references
        ``0 .. n-1`` are the input slots) and the Real outputs must be one
        contiguous block (the fast paths of :meth:`set_real`, :meth:`get_real`).
        The pythonfmu variables are registered only when first needed (the XML,
        a value reference off the fast paths): instantiation stays cheap.
        ``self._u`` (the input slots, start values) must be set before: under the
        C front it is then replaced by a view of the front's buffer holding them.
        """
        self._specs = specs
        self._accessors = (getter, setter)
        layout = _LAYOUTS.get(id(specs))
        if layout is None or layout[0] is not specs:
            kinds = [s["causality"] for s in specs]
            n = kinds.count("input")
            assert kinds[:n] == ["input"] * n
            out = [vr for vr, s in enumerate(specs) if s["causality"] == "output" and s["type"] == "Real"]
            assert out == list(range(out[0], out[0] + len(out))) if out else True
            layout = (specs, n, out)
            _LAYOUTS[id(specs)] = layout
        _, self._n_inputs, out = layout
        self._all_inputs = list(range(self._n_inputs))
        self._y_first = out[0] if out else 0
        self._all_outputs = list(out)
        front = _Front.attach(self.resources, type(self).__name__, self._n_inputs, self._y_first, len(out))
        if front is not None:
            try:
                front.u[:] = self._u  # the start values; from now on the inputs live there
                self._u = front.u
                self._front = front
            except Exception:
                pass

    def _vars(self):
        """pythonfmu's variables (``self.vars``), registered on first use."""
        if not self.vars and self._specs:
            getter, setter = self._accessors
            for spec in self._specs:
                var_type = _TYPES[spec["type"]]
                causality = spec["causality"]
                if causality == "parameter":
                    variability = Fmi2Variability.fixed
                elif spec["type"] == "Real":
                    variability = Fmi2Variability.continuous
                else:
                    variability = Fmi2Variability.discrete
                kw = {
                    "causality": _CAUSALITY[causality],
                    "variability": variability,
                    "description": spec["description"],
                    "getter": getter(spec),
                }
                if causality != "output":
                    kw["start"] = spec["start"]
                    kw["setter"] = setter(spec)
                self.register_variable(var_type(spec["name"], **kw), nested=False)
        return self.vars

    def _real_outputs(self):
        """The Real outputs in value-reference order (a tuple or list): the model's."""
        raise NotImplementedError

    # ------------------------------------------------------------ XML
    def to_xml(self, model_options=dict()):  # noqa: B006 (pythonfmu's own signature)
        """pythonfmu's XML plus units, quantities, display units and ModelStructure."""
        self._vars()
        root = super().to_xml(model_options)
        children = list(root)
        cs = root.find("CoSimulation")
        units = Element("UnitDefinitions")
        for name, ((kg, m, s, rad), display) in self.UNITS.items():
            unit = SubElement(units, "Unit", {"name": name})
            base = {k: str(v) for k, v in (("kg", kg), ("m", m), ("s", s), ("rad", rad)) if v}
            SubElement(unit, "BaseUnit", base)
            for dname, factor in display.items():
                SubElement(unit, "DisplayUnit", {"name": dname, "factor": repr(factor)})
        root.insert(children.index(cs) + 1, units)
        index = {}
        for k, sv in enumerate(root.find("ModelVariables")):
            spec = self._specs[k]
            index[spec["name"]] = str(k + 1)
            real = sv.find("Real")
            if real is None:
                continue
            if real.get("start") in ("nan", "-nan"):
                real.set("start", "NaN")  # XML Schema's spelling (fmpy, libcosim, Ecos read it)
            for attr, key in (("quantity", "quantity"), ("unit", "unit"), ("displayUnit", "display_unit")):
                if spec.get(key):
                    real.set(attr, spec[key])
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        if outputs is not None:
            deps = " ".join(sorted((index[n] for n in self._initial_dependencies), key=int))
            init = SubElement(structure, "InitialUnknowns")
            for u in outputs:
                u.set("dependencies", "")  # computed in fmi2DoStep: no direct feedthrough
                SubElement(init, "Unknown", {"index": u.get("index"), "dependencies": deps})
        return root

    UNITS = {}

    # ------------------------------------------------------------ logging
    def _emit(self, msg, level, category):
        if level >= 3 and os.environ.get("ATTITUDE_FMU_STDERR", "1") != "0":
            # Ecos shows FMU messages only at its debug log level: errors also go to stderr
            try:
                sys.stderr.write(f"[{self.modelName} {self.instance_name}] ERROR: {msg}\n")
                sys.stderr.flush()
            except Exception:
                pass
        native = self._native
        if native is None:
            status = [
                Fmi2Status.ok,
                Fmi2Status.warning,
                Fmi2Status.discard,
                Fmi2Status.error,
                Fmi2Status.fatal,
            ][level]
            self.log(msg.replace("%", "%%"), status, category)
            return
        if level < 3:
            on, cats = native.settings()
            if level == 0:
                if not on or (cats and category not in cats and "logAll" not in cats):
                    return
            elif on and cats and category not in cats and "logAll" not in cats:
                return
        native(level, category, msg)

    def _log(self, msg, status=Fmi2Status.warning, kind=None, category=None):
        """Log ``msg``, rate-limited per ``kind`` (default: the message with its numbers
        blanked, so that one message repeated at every step is one kind)."""
        if self._mute:
            return
        try:
            level = _LEVELS.get(status, 3)
            category = category or _STATUS_CATEGORY[level]
            key = _NUMBER.sub("#", msg) if kind is None else kind
            n = self._log_counts.get(key, 0) + 1
            if len(self._log_counts) < 10000 or key in self._log_counts:
                self._log_counts[key] = n
            if n <= LOG_REPEAT:
                self._emit(msg, level, category)
            elif n in (100, 1000, 10000, 100000) or (n > 100000 and n % 1000000 == 0):
                self._emit(
                    f"{n} messages of this kind so far (only the first {LOG_REPEAT} are "
                    f"logged in full); the latest: {msg}",
                    level,
                    category,
                )
        except Exception:
            pass

    def _error(self, msg, kind=None):
        self._log(msg, Fmi2Status.error, kind)

    def _warn(self, msg, kind=None):
        self._log(msg, Fmi2Status.warning, kind)

    def _trace(self, msg, kind=None):
        """A ``logTrace`` message (status OK): only when the master asked for it."""
        native = self._native
        if native is not None:
            try:
                on, cats = native.settings()
                if not on or (cats and "logTrace" not in cats and "logAll" not in cats):
                    return  # (skip building the message's rate-limit entry)
            except Exception:
                return
        self._log(msg, Fmi2Status.ok, kind, "logTrace")

    def _tracing(self):
        """Whether :meth:`_trace` messages would be logged (to skip building them)."""
        native = self._native
        if native is None:
            return True
        try:
            if not native.on():
                return False
            on, cats = native.settings()
        except Exception:
            return False
        return on and (not cats or "logTrace" in cats or "logAll" in cats)

    def _refuse(self, msg):
        """Log why a step is refused (once while the same reason repeats); False."""
        if msg != self._last_refusal:
            self._last_refusal = msg
            self._error(msg)
        return False

    # ------------------------------------------------------------ the C front
    def _front_mode(self):
        """Tell the C front what it may serve in the FMI state the slave is now in.

        Step mode: inputs set directly, and the Real outputs (published now).
        Any other state: nothing (every call comes to Python).
        """
        front = self._front
        if front is None:
            return
        try:
            flags = front.flags
            k = self._watch_slot
            flags[_F_WATCH] = -1 if k is None else k
            if self._phase == "step":
                front.y[:] = self._real_outputs()
                flags[_F_VALID] = 1
                flags[_F_DIRECT] = 1
            else:
                flags[_F_DIRECT] = 0
                flags[_F_VALID] = 0
        except Exception:
            pass

    def _front_seen(self):
        """Merge the front's record of direct sets into ``_watched`` (before it is read
        or written): set_real would have set it then."""
        front = self._front
        if front is not None and front.flags[_F_SEEN]:
            front.flags[_F_SEEN] = 0
            self._watched = True

    # ------------------------------------------------------------ life cycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            if self._phase != "instantiated":
                self._error(
                    f"fmi2SetupExperiment(startTime = {start_time!r}) in the "
                    f"{self._phase!r} state is not allowed (only right after "
                    f"fmi2Instantiate or fmi2Reset); ignored."
                )
                return
            self._start_time = float(start_time)
            self._time = self._start_time
            self._dirty = True
        except Exception as exc:  # never let anything out
            self._error(f"setup_experiment: start time {start_time!r}: {exc}")

    def enter_initialization_mode(self):
        try:
            if self._phase != "instantiated":
                self._error(
                    f"fmi2EnterInitializationMode in the {self._phase!r} state is not allowed; ignored."
                )
                return
            self._phase = "init"
            self._dirty = True
            self._front_mode()
        except Exception:
            pass

    def exit_initialization_mode(self):
        try:
            if self._phase in ("step", "terminated"):
                self._error(
                    f"fmi2ExitInitializationMode in the {self._phase!r} state is not "
                    f"allowed; ignored (the samples held are kept)."
                )
                return
            if self._phase != "init":
                self._warn(
                    "fmi2ExitInitializationMode without fmi2EnterInitializationMode; initializing anyway."
                )
            self._phase = "step"
            self._time = self._start_time
        except Exception:
            pass
        try:
            self._initialize(True)
        except Exception as exc:
            self._error(f"initialization: {type(exc).__name__}: {exc}")
        self._last_refusal = None  # the first refused step says why again
        self._front_mode()

    def terminate(self):
        try:
            if self._phase != "step":
                self._warn(
                    f"fmi2Terminate in the {self._phase!r} state (before "
                    f"initialization); nothing to terminate."
                )
            self._phase = "terminated"
            self._front_mode()
        except Exception:
            pass

    def reset(self):
        # (pythonfmu 0.7.0 answers fmi2Reset with a new instance; kept for others)
        try:
            self._front_seen()
            self._phase = "instantiated"
            self._failed = None
            self._last_refusal = None
            self._dirty = True
            self._reset()
            self._front_mode()
        except Exception:
            pass

    def _reset(self):
        pass

    def _initialize(self, final):
        """Build the model from the parameters and inputs (``final``: for the run)."""
        raise NotImplementedError

    def _preview(self):
        """Compute the outputs in Initialization Mode (called when a getter runs there)."""

    # ------------------------------------------------------------ stepping
    def _check_step(self, current_time, step_size):
        """Why ``doStep(current_time, step_size)`` cannot be taken, or None."""
        if self._phase == "terminated":
            return "fmi2DoStep after fmi2Terminate; step refused (fmi2Reset first)."
        if self._failed is not None:
            return self._failed + " Step refused."
        if self._phase != "step":
            return "fmi2DoStep before initialization (fmi2ExitInitializationMode); step refused."
        end = current_time + step_size
        if not (math.isfinite(current_time) and math.isfinite(step_size) and math.isfinite(end)):
            return (
                f"fmi2DoStep(currentCommunicationPoint = {current_time!r}, "
                f"communicationStepSize = {step_size!r}): not finite; step refused."
            )
        if step_size < 0.0:
            return (
                f"fmi2DoStep with a negative communicationStepSize = {step_size!r} at "
                f"t = {current_time!r}; step refused."
            )
        tol = TIME_TOLERANCE * max(1.0, abs(self._time))
        if current_time < self._time - tol:
            return (
                f"fmi2DoStep at currentCommunicationPoint = {current_time!r}, before the end "
                f"of the last step (t = {self._time!r}): going back needs "
                f"fmi2SetFMUstate; step refused."
            )
        if current_time > self._time + tol:
            self._warn(
                f"fmi2DoStep at currentCommunicationPoint = {current_time!r}, after "
                f"the end of the last step (t = {self._time!r}); continuing from "
                f"{current_time!r}.",
                kind="gap",
            )
        return None

    def do_step(self, current_time, step_size):
        front = self._front
        if front is None:
            return self._do_step(current_time, step_size)
        flags = front.flags
        if flags[_F_SEEN]:  # (_front_seen inline: the per-step path)
            flags[_F_SEEN] = 0
            self._watched = True
        ok = self._do_step(current_time, step_size)
        if self._phase == "step":
            try:  # publish the outputs for the front's fmi2GetReal (whatever the step did)
                front.y[:] = self._real_outputs()
                flags[_F_VALID] = 1
            except Exception:
                pass
        return ok

    def _do_step(self, current_time, step_size):
        try:
            why = self._check_step(current_time, step_size)
            if why is not None:
                return self._refuse(why)
            end = current_time + step_size
            if not self._step(current_time, end):
                return False
            self._time = end
            self._last_refusal = None
            return True
        except ValueError as exc:
            self._give_back()
            return self._refuse(f"{exc} (at t = {current_time!r}); step refused.")
        except Exception as exc:
            self._give_back()
            self._error(
                f"do_step at t = {current_time!r}, h = {step_size!r}: "
                f"{type(exc).__name__}: {exc}; step refused.\n{traceback.format_exc()}"
            )
            return False

    def _step(self, current_time, end):
        raise NotImplementedError

    def _give_back(self):
        """Undo what a step that is then refused changed (nothing by default)."""

    # ------------------------------------------------------------ getters/setters
    def set_real(self, vrs, values):
        try:
            if self._phase == "init":
                self._dirty = True
            u = self._u
            if vrs == self._all_inputs:  # the per-step call of most masters
                u[:] = values
            else:
                n = self._n_inputs
                for vr, v in zip(vrs, values):
                    if vr.__class__ is int and 0 <= vr < n:
                        u[vr] = v
                    else:
                        self._set_one("Real", vr, v)
        except Exception:
            for vr, v in zip(vrs, values):
                self._set_one("Real", vr, v)
        k = self._watch_slot
        if k is not None and not self._watched:
            x = self._u[k]
            self._watched = x == x

    def _wrong_reference(self, vr, kind):
        """Message for a value reference that is not a ``kind`` variable of this FMU."""
        var = self._vars().get(vr) if isinstance(vr, int) else None
        if var is None:
            return f"valueReference {vr!r} is no variable of this FMU"
        return f"valueReference {vr} is {var.name!r}, a {type(var).__name__} variable, not a {kind}"

    def _set_one(self, kind, vr, v):
        try:
            var = self._vars().get(vr) if isinstance(vr, int) else None
            if var is None or type(var).__name__ != kind:
                self._error(f"fmi2Set{kind}: {self._wrong_reference(vr, kind)}; value {v!r} ignored.")
                return
            if var.setter is None:
                self._error(f"fmi2Set{kind}: {var.name} is an output and cannot be set; value {v!r} ignored.")
                return
            if self._phase == "init":
                self._dirty = True
            var.setter(v)
        except Exception as exc:
            try:
                name = self._vars()[vr].name
            except Exception:
                name = f"valueReference {vr}"
            self._error(f"setting {name} = {v!r} failed ({exc}); ignored.")

    def set_integer(self, vrs, values):
        for vr, v in zip(vrs, values):
            self._set_one("Integer", vr, v)

    def set_boolean(self, vrs, values):
        for vr, v in zip(vrs, values):
            self._set_one("Boolean", vr, v)

    def set_string(self, vrs, values):
        for vr, v in zip(vrs, values):
            self._set_one("String", vr, v)

    def _before_get(self):
        if self._phase == "init" and self._dirty:
            self._dirty = False
            try:
                self._preview()
            except Exception:
                pass

    def get_real(self, vrs):
        try:
            if self._phase == "init":
                self._before_get()
            if vrs == self._all_outputs:  # the per-step call: the Real outputs
                return list(self._real_outputs())
            y = self._real_outputs()
            first = self._y_first
            last = first + len(y)
            if all(vr.__class__ is int and first <= vr < last for vr in vrs):
                return [y[vr - first] for vr in vrs]
            return self._safe_get("Real", vrs)  # inputs, parameters (or a wrong reference)
        except Exception:
            return self._safe_get("Real", vrs)

    def _safe_get(self, kind, vrs):
        """Values of ``vrs``; a fallback (and a logged error) for a wrong reference."""
        fallback, convert = _FALLBACK[kind]
        if self._phase == "init":
            self._before_get()
        out = []
        for vr in vrs:
            var = self._vars().get(vr) if isinstance(vr, int) else None
            if var is None or type(var).__name__ != kind:
                self._error(f"fmi2Get{kind}: {self._wrong_reference(vr, kind)}; returned {fallback!r}.")
                out.append(fallback)
                continue
            try:
                out.append(convert(var.getter()))
            except Exception as exc:
                self._error(f"fmi2Get{kind}: {var.name}: {exc}; returned {fallback!r}.")
                out.append(fallback)
        return out

    def get_integer(self, vrs):
        return self._safe_get("Integer", vrs)

    def get_boolean(self, vrs):
        return self._safe_get("Boolean", vrs)

    def get_string(self, vrs):
        return self._safe_get("String", vrs)

    # ------------------------------------------------------------ FMU state
    def _base_state(self):
        return {
            "phase": self._phase,
            "start_time": self._start_time,
            "time": self._time,
            "failed": self._failed,
        }

    def _get_fmu_state(self):
        try:
            self._front_seen()
            return {"schema": self.STATE_SCHEMA, "base": self._base_state(), "model": self._model_state()}
        except Exception as exc:
            self._error(f"get FMU state: {type(exc).__name__}: {exc}")
            return {}

    def _set_fmu_state(self, state):
        """Restore a state of :meth:`_get_fmu_state`: all of it, or (bad state) none of it."""
        self._front_seen()
        try:
            self._restore_fmu_state(state)
        finally:
            self._front_mode()

    def _restore_fmu_state(self, state):
        try:
            if not state or not isinstance(state, dict):
                self._error("set FMU state: empty or unreadable state ignored; nothing changed.")
                return
            if state.get("schema") != self.STATE_SCHEMA or set(state) != {"schema", "base", "model"}:
                raise ValueError("not a state of this FMU (schema)")
            base = state["base"]
            if not isinstance(base, dict) or set(base) != {"phase", "start_time", "time", "failed"}:
                raise ValueError("not a state of this FMU (base)")
            phase = base["phase"]
            if phase not in ("instantiated", "init", "step", "terminated"):
                raise ValueError(f"unknown FMI state {phase!r}")
            start_time, time = _finite(base["start_time"], "start time"), _finite(base["time"], "time")
            failed = base["failed"]
            if failed is not None and not isinstance(failed, str):
                raise ValueError("the failure message is not a string")
            commit = self._check_model_state(state["model"], phase)
        except ValueError as exc:
            self._error(f"set FMU state: {exc}; state not restored, nothing changed.")
            return
        except Exception as exc:
            self._error(f"set FMU state: {type(exc).__name__}: {exc}; state not restored, nothing changed.")
            return
        try:
            commit()
            self._phase, self._start_time, self._time, self._failed = (phase, start_time, time, failed)
            self._last_refusal = None
            self._dirty = True
        except Exception as exc:  # (never seen) the check passed but the commit failed
            self._error(f"set FMU state: {type(exc).__name__}: {exc}")

    def _model_state(self):
        raise NotImplementedError

    def _check_model_state(self, state, phase):
        """Check a state of :meth:`_model_state` whole; return a function that commits it.

        Raise (ValueError, TypeError, ...) to refuse it: nothing may change here.
        """
        raise NotImplementedError

    # Serialized states are JSON (plain numbers, strings, lists; floats round-trip
    # exactly, inf and NaN as Infinity/NaN): unlike a pickle, bytes from a file
    # cannot run code when deserialized. Tuples come back as lists.
    @staticmethod
    def _fmu_state_to_bytes(state):
        try:
            return json.dumps(state).encode("utf-8")
        except Exception:
            return b"{}"

    @staticmethod
    def _fmu_state_from_bytes(state):
        try:
            if len(state) > MAX_STATE_BYTES:
                return {}
            out = json.loads(bytes(state).decode("utf-8"))
            return out if isinstance(out, dict) else {}
        except Exception:
            return {}


#: id(specs) -> (specs, number of inputs, value references of the Real outputs)
_LAYOUTS = {}
#: Largest serialized FMU state accepted (bytes).
MAX_STATE_BYTES = 1 << 24


def _finite(x, what):
    """``x`` as a finite float (a bool or a string is no number)."""
    if x.__class__ not in (int, float):
        raise ValueError(f"{what} {str(x)[:40]!r} is not a number")
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{what} {x!r} is not finite")
    return x


# ------------------------------------------------------------ checks of a restored state
#: Most samples (list entries of a model's buffer) a restored FMU state may hold.
MAX_STATE_SAMPLES = 100_000
#: Largest deviation of |q| from 1 in a restored FMU state.
STATE_UNIT = 1e-9


def check_keys(d, keys, what):
    if not isinstance(d, dict) or set(d) != keys:
        raise ValueError(f"{what}: not a state of this FMU (keys)")


def check_numbers(x, n, what, finite=True):
    """``x`` as a list of ``n`` floats (no bool, no string; finite unless told)."""
    if not isinstance(x, (list, tuple)) or len(x) != n:
        raise ValueError(f"{what}: not {n} numbers")
    out = []
    for v in x:
        if v.__class__ not in (int, float):
            raise ValueError(f"{what}: {v!r} is not a number")
        v = float(v)
        if finite and not math.isfinite(v):
            raise ValueError(f"{what}: {v!r} is not finite")
        out.append(v)
    return out


def check_unit(x, what):
    q = check_numbers(x, 4, what)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if abs(n - 1.0) > STATE_UNIT:
        raise ValueError(f"{what}: |q| = {n!r}, not 1")
    return tuple(q)


def check_plain(x, what, count):
    """Only lists, numbers, booleans and None (a bounded number of them)."""
    count[0] += 1
    if count[0] > 20 * MAX_STATE_SAMPLES:
        raise ValueError(f"{what}: too large")
    if isinstance(x, dict):
        for k, v in x.items():
            if not isinstance(k, str):
                raise ValueError(f"{what}: a key is not a string")
            check_plain(v, what, count)
    elif isinstance(x, (list, tuple)):
        for v in x:
            check_plain(v, what, count)
    elif x is not None and x.__class__ not in (int, float, bool):
        raise ValueError(f"{what}: {type(x).__name__} value {str(x)[:40]!r}")
