"""Attitude.fmu: the pythonfmu co-simulation slave over :mod:`attitude_fmu.stream`.

A thin adapter: the variables are those of :mod:`attitude_fmu.fmu_interface`;
streamed samples and torque go to a :class:`attitude_fmu.stream.SampleStream`,
whose answer is copied to the outputs. No algorithm lives here, and the FMI
machinery (FMI states, guarded get/set, XML, FMU state, logging) is
:mod:`_hardened_slave`'s.

Conventions (those of the library): quaternion ``[x, y, z, w]`` scalar last
(``q[4]`` is the scalar), Hamilton product, reference-to-body attitude, body
rates in body axes (rad/s), torque in body axes (N.m), inertia in body axes
(kg.m2), times in s.

- A sample is taken when ``sample.t`` holds a finite time tag newer than the
  last one (a few ulps of jitter is the same sample). Its start value is NaN:
  a master that writes every start value presents no sample, so ``q0``,
  ``w0`` (or the table) hold until a real sample arrives. Once a finite time
  tag was seen, a NaN one is an error.
- Outputs are valid whenever a master may read them: in Initialization Mode
  they are computed from the parameters and inputs set so far (``q0``/``w0``,
  the table's first sample, or the sample presented), as
  fmi2ExitInitializationMode will.
- Bad parameters are reported at initialization; every later step is refused.
  A refused step changes nothing held (a sample it took is given back and
  offered again).
"""

import hashlib
import math
import os
from bisect import bisect_left

from _hardened_slave import (
    MAX_STATE_SAMPLES,
    HardenedSlave,
    check_keys,
    check_numbers,
    check_plain,
    check_unit,
)
from pythonfmu.default_experiment import DefaultExperiment

from attitude_fmu import __version__, _kernels
from attitude_fmu.fmu_interface import (
    INPUTS,
    LIBRARY_NAMES,
    PARAMETER_DEFAULTS,
    SAMPLE_Q,
    SAMPLE_T,
    SAMPLE_W,
    UNITS,
    VARIABLES,
)
from attitude_fmu.fmu_interface import J as J_NAMES
from attitude_fmu.interpolation import BASES
from attitude_fmu.stream import METHODS, TIMINGS, SampleStream
from attitude_fmu.tables import read_table

# the FMU runs the kernels it ships (built by fmu_tools.build_fmu) and never a compiler
_kernels.use_prebuilt_only()

# Input slots in self._u (value reference = slot)
_SQ, _SW, _ST, _TQ = 0, 4, 7, 8
#: Largest |J[i,j]| accepted (kg.m2); the Earth's moments are ~8e37 kg.m2. Beyond
#: it the inertia's own checks and the dynamics overflow.
MAX_INERTIA = 1e100
#: Two time tags within the jitter tolerance whose samples differ by more than
#: this (any quaternion or rate component) are two samples, the later rejected.
SAME_SAMPLE = 1e-9
_UNIT_J = PARAMETER_DEFAULTS["J"]
#: Sample inputs a preview or an initial output depends on in Initialization Mode.
_INITIAL_DEPENDENCIES = INPUTS[:8] + tuple(v["name"] for v in VARIABLES if v["causality"] == "parameter")


class Attitude(HardenedSlave):
    """Continuous attitude and body rate from streamed samples, a table, or torque."""

    author = "attitude-fmu"
    description = (
        "Attitude quaternion interpolation of streamed or tabulated samples "
        "and rigid-body attitude propagation driven by torque (FMI 2.0 CS)"
    )
    version = __version__  # the one version: attitude_fmu.__version__
    license = "MIT"
    UNITS = UNITS
    STATE_SCHEMA = "Attitude/2"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.001)
        # inputs: sample.q[1..4], sample.w[1..3], sample.t, torque[1..3]
        self._u = [v["start"] for v in VARIABLES if v["causality"] == "input"]
        self._p = {k: (list(v) if isinstance(v, tuple) else v) for k, v in PARAMETER_DEFAULTS.items()}
        self._clear_outputs()
        # hidden state
        self._rejected_key = None  # repr(sample.t) of the last sample counted as rejected
        self._undo = None  # what a refused step gives back (see _step)
        self._stream = None
        self._table_hash = None  # sha256 of the table file the stream was built with
        self._table_cache = None  # ((path, mtime_ns, size), table, hash)
        self._stream_cache = None  # (parameters key, stream) of the last initialization
        self._watch_slot = _ST  # _watched: sample.t was set to a number (NaN is then an error)
        self._last_st = None  # last sample.t value offered (exact float)
        self._taken = None  # sample.q/sample.w of the last sample taken
        self._interval = None  # (logTrace) the streamed interval last reported
        self._initial_dependencies = _INITIAL_DEPENDENCIES
        self._declare_variables(VARIABLES, self._getter, self._setter)

    def _clear_outputs(self):
        self._q = (0.0, 0.0, 0.0, 1.0)
        self._w = (0.0, 0.0, 0.0)
        self._extrapolating = True
        self._ambiguous = False
        self._samples = 0
        self._accepted = 0
        self._rejected = 0

    # ------------------------------------------------------------ variables
    def _getter(self, spec):
        where, *key = spec["key"]
        if where == "u":
            u, k = self._u, key[0]
            return lambda: u[k]
        if where == "p":
            p, name, idx = self._p, key[0], key[1]
            if idx is None:
                return lambda: p[name]
            return lambda: p[name][idx]
        name, idx = key
        if idx is None:
            return lambda: getattr(self, "_" + name)
        return lambda: getattr(self, "_" + name)[idx]

    def _setter(self, spec):
        where, *key = spec["key"]
        if where == "u":
            u, k = self._u, key[0]
            return lambda v: u.__setitem__(k, v)
        if where != "p":
            return None
        p, name, idx = self._p, key[0], key[1]
        var = spec["name"]

        def setter(v):
            if self._phase in ("step", "terminated"):
                self._warn(
                    f"parameter {var} is fixed after initialization; the value {v!r} is ignored.",
                    kind=("fixed", var, repr(v)),
                )
                return
            if idx is None:
                p[name] = v
            else:
                p[name][idx] = v

        return setter

    def to_xml(self, model_options=dict()):  # noqa: B006 (pythonfmu's own signature)
        root = super().to_xml(model_options)
        for sv in root.find("ModelVariables"):  # the registries' names in the descriptions
            d = sv.get("description", "")
            if "{" in d:
                sv.set(
                    "description",
                    d.format(methods=", ".join(METHODS), timings=", ".join(TIMINGS), bases=", ".join(BASES)),
                )
        return root

    def _real_outputs(self):
        return self._q + self._w

    # ------------------------------------------------------------ initialization
    def _initialize(self, final):
        self._stream = None
        self._undo = None
        self._last_st = None
        self._taken = None
        self._rejected_key = None
        self._failed = None
        self._interval = None
        self._clear_outputs()
        try:
            stream, self._table_hash = self._make_stream(cached=True)
        except Exception as exc:
            if final:
                self._failed = f"initialization failed: {exc}"
                self._error(self._failed + " Every step will be refused.")
            return
        self._stream = stream
        self._samples = stream.samples
        self._accepted = stream.samples  # the table rows
        try:
            if self._take_inputs(self._start_time):
                self._compute(self._start_time, (0.0, 0.0, 0.0))
        except ValueError as exc:
            self._give_back()
            self._last_st = None  # offered again by the first step
            self._error(f"initialization: {exc}")
        if final and self._tracing():
            self._trace(
                f"initialized at t = {self._start_time!r}: method {stream.method}, "
                f"{stream.samples} table samples, output q = {list(self._q)}, "
                f"w = {list(self._w)}."
            )

    def _preview(self):
        # what fmi2ExitInitializationMode will compute, without its messages
        self._mute = True
        try:
            self._initialize(False)
        finally:
            self._mute = False

    def _reset(self):
        self._stream = None
        self._watched = False
        self._last_st = None
        self._taken = None
        self._clear_outputs()

    def _make_stream(self, p=None, start_time=None, cached=False):
        """(SampleStream, table hash) of the parameters ``p`` (ValueError naming FMU variables).

        ``cached``: reuse (reset) the stream of the last call with the same
        parameters, start time and table content (the Initialization Mode
        preview, then fmi2ExitInitializationMode, build one stream, not two).
        """
        p = self._p if p is None else p
        start_time = self._start_time if start_time is None else start_time
        table, digest = None, None
        if p["table"]:
            table, digest = self._read_table(p["table"])
        key = (repr(sorted(p.items())), start_time, digest)
        if cached and self._stream_cache is not None and self._stream_cache[0] == key:
            stream = self._stream_cache[1]
            stream.reset()
            return stream, digest
        J = p["J"]
        for k, v in enumerate(J):
            if not (v.__class__ in (int, float) and math.isfinite(v)):
                raise ValueError(f"parameter {J_NAMES[k]} = {v!r} is not finite.")
        big = max(abs(v) for v in J)
        if not (1.0 / MAX_INERTIA <= big <= MAX_INERTIA):
            raise ValueError(
                f"parameters J[1,1]..J[3,3] = {J}: the largest moment must be "
                f"between {1.0 / MAX_INERTIA:g} and {MAX_INERTIA:g} kg.m2."
            )
        inertia = [J[0:3], J[3:6], J[6:9]]
        try:
            # (the unit tensor is the stream's default: no numpy check for it)
            stream = SampleStream(
                p["method"],
                timing=p["timing"],
                base=p["base"],
                degree=p["degree"],
                inertia=None if tuple(J) == _UNIT_J else inertia,
                q0=p["q0"],
                w0=p["w0"],
                delay=p["delay"],
                table=table,
                start_time=start_time,
            )
        except (ValueError, TypeError) as exc:
            msg = _translate(str(exc))
            if "inertia" in str(exc):
                msg = f"parameters J[1,1]..J[3,3] = {inertia}: {msg}"
            raise ValueError(msg) from None
        if cached:
            self._stream_cache = (key, stream)
        return stream, digest

    def _read_table(self, path):
        """(table, sha256 of the file) of the ``table`` parameter (cached while unchanged)."""
        candidates = [path]
        if not os.path.isabs(path) and self.resources:
            candidates.append(os.path.join(self.resources, path))
        for c in candidates:
            if os.path.isfile(c):
                try:
                    st = os.stat(c)
                    key = (os.path.abspath(c), st.st_mtime_ns, st.st_size)
                    cache = self._table_cache
                    if cache is not None and cache[0] == key:
                        return cache[1], cache[2]
                    digest = _file_hash(c)
                    table = read_table(c)
                except Exception as exc:
                    raise ValueError(
                        f"parameter table = {path!r}: cannot read it: {_translate(str(exc))}"
                    ) from None
                self._table_cache = (key, table, digest)
                return table, digest
        raise ValueError(
            f"parameter table = {path!r}: no such file (looked in the working "
            f"directory {os.getcwd()!r} and the FMU resources)."
        )

    # ------------------------------------------------------------ stepping
    def _step(self, current_time, end):
        self._undo = None
        if self._stream is None:
            return self._refuse(
                "fmi2DoStep before initialization (fmi2ExitInitializationMode); step refused."
            )
        try:
            if not self._take_inputs(end):
                return False
            u = self._u
            self._compute(end, (u[_TQ], u[_TQ + 1], u[_TQ + 2]))
        except ValueError:
            self._last_st = None  # offer the sample again next step
            raise
        return True

    def _take_inputs(self, now):
        """Check the inputs and offer a changed sample; False refuses the step.

        ``now`` is the communication time the next output is for (s).
        """
        u = self._u
        st = u[_ST]
        s = u[0] + u[1] + u[2] + u[3] + u[4] + u[5] + u[6] + u[8] + u[9] + u[10]
        if s - s != 0.0 or (st - st != 0.0 and (st == st or self._watched)):
            # some input is NaN or inf (a NaN sample.t before any finite one: no sample)
            for k, (name, x) in enumerate(zip(INPUTS, u)):
                if k == _ST and x != x and not self._watched:
                    continue
                if not math.isfinite(x):
                    msg = f"input {name} = {x!r} is not finite; step refused."
                    if k <= _ST and st != self._last_st and (st == st or self._watched):
                        self._count_rejection(st)  # a new sample with a NaN: rejected
                        msg += f" (The sample at sample.t = {st!r} is rejected.)"
                    return self._refuse(msg)
        if st != st:
            return True  # no sample presented
        if st == self._last_st:  # the sample already offered (its values may have changed)
            tk = self._taken
            if tk is not None and tk != tuple(u[:7]):
                warning = self._other_values(st)
                if warning is not None:
                    self._warn(warning)
            return True
        stream = self._stream
        # a step refused after the sample was taken gives it back (do_step)
        self._undo = (stream.get_state(), self._samples, self._accepted, self._taken)
        try:
            status, warning = stream.add(
                st, (u[0], u[1], u[2], u[3]), (u[4], u[5], u[6]), now=now - stream.delay
            )
        except ValueError as exc:
            self._undo = None
            self._count_rejection(st)
            msg = _sample_message(exc)
            if self._tracing():
                self._trace(f"sample at t = {st!r} rejected: {msg}")
            raise ValueError(msg) from None
        if warning is not None:
            warning = _sample_message(warning)
        self._last_st = st  # (not when add raised: the sample is offered again)
        if status == "new":
            self._accepted += 1
            self._taken = tuple(u[:7])
            if self._tracing():
                self._trace(
                    f"sample {self._accepted} taken: t = {st!r}, q = {u[:4]}, "
                    f"w = {u[4:7]} ({stream.samples} held)."
                )
        elif status == "old":
            self._count_rejection(st)
            warning = f"{warning} (rejected: {self._rejected} so far)"
        elif self._taken is not None:
            warning = self._other_values(st)
        if warning is not None:
            self._warn(warning)
        self._samples = stream.samples
        return True

    def _other_values(self, st):
        """A sample at the newest time tag (within its jitter) whose values differ from the
        newest sample's: a second sample at that time, rejected; its warning (or None)."""
        u = self._u
        if max(abs(a - b) for a, b in zip(self._taken, u[:7])) <= SAME_SAMPLE:
            return None
        self._count_rejection(st)
        self._taken = tuple(u[:7])  # (these values are reported once)
        return (
            f"sample.t = {st!r} repeats the newest sample's time tag (t = "
            f"{self._stream.newest_time!r}) with other values (sample.q = {u[:4]}, "
            f"sample.w = {u[4:7]}); rejected ({self._rejected} so far)."
        )

    def _count_rejection(self, st):
        """Count the sample tagged ``st`` as rejected (once however often it is offered)."""
        key = repr(st)
        if key != self._rejected_key:
            self._rejected_key = key
            self._rejected += 1

    def _compute(self, t, torque):
        q, w, ex, amb = self._stream.output(t, torque)
        if self._tracing():
            self._trace_output(t, ex)
        self._q = q
        self._w = w
        self._extrapolating = ex
        self._ambiguous = amb

    def _trace_output(self, t, ex):
        """logTrace: extrapolation starting or ending, the streamed interval switching."""
        stream = self._stream
        if ex != self._extrapolating:
            self._trace(
                f"t = {t!r}: extrapolation {'starts' if ex else 'ends'} (newest sample "
                f"t = {stream.newest_time!r})."
            )
        if ex:
            self._interval = None
            return
        tau = t - stream.delay
        times = [r[0] for r in stream.get_state()["buf"]]
        i = bisect_left(times, tau) - 1
        span = (times[i], times[i + 1]) if 0 <= i < len(times) - 1 else None
        if span is not None and span != self._interval:
            self._interval = span
            self._trace(
                f"t = {t!r}: interval switch, now interpolating between the samples at "
                f"t = {span[0]!r} and {span[1]!r} ({stream.method})."
            )

    def _give_back(self):
        """Undo the sample taken in a step that is then refused: a refused step changes nothing."""
        if self._undo is not None:
            state, self._samples, self._accepted, self._taken = self._undo
            self._undo = None
            try:
                self._stream.set_state(state)
            except Exception as exc:  # (never seen) never let anything out of do_step
                self._error(f"restoring the samples held before the refused step: {exc}")

    # ------------------------------------------------------------ FMU state
    def _model_state(self):
        return {
            "u": list(self._u),
            "p": {k: (list(v) if isinstance(v, list) else v) for k, v in self._p.items()},
            "out": [
                list(self._q),
                list(self._w),
                self._extrapolating,
                self._ambiguous,
                self._samples,
                self._accepted,
                self._rejected,
            ],
            "stream": None if self._stream is None else self._stream.get_state(),
            "table_hash": self._table_hash if self._stream is not None else None,
            "hidden": [
                self._watched,
                self._last_st,
                self._rejected_key,
                None if self._taken is None else list(self._taken),
            ],
        }

    def _check_model_state(self, state, phase):
        u, p, out, hidden, stream_state, table_hash = _checked_state(state, self._u, self._p)
        stream = None
        if stream_state is not None:
            if p == self._p and self._stream is not None:
                stream, undo, now_hash = self._stream, self._stream.get_state(), self._table_hash
            else:
                (stream, now_hash), undo = self._make_stream(p, self._start_time), None
            if now_hash != table_hash:
                raise ValueError(
                    f"the table {p['table']!r} is not the one the state was made "
                    f"with (content sha256 {table_hash} then, {now_hash} now)"
                )
            try:
                stream.set_state(stream_state)
            except Exception as exc:
                if undo is not None:
                    stream.set_state(undo)
                raise ValueError(f"the samples held cannot be restored ({str(exc)[:80]})") from None

        def commit():
            self._u[:] = u
            self._p.clear()
            self._p.update(p)
            (
                self._q,
                self._w,
                self._extrapolating,
                self._ambiguous,
                self._samples,
                self._accepted,
                self._rejected,
            ) = out
            self._watched, self._last_st, self._rejected_key, self._taken = hidden
            self._stream = stream
            self._table_hash = table_hash if stream is not None else None
            self._undo = None

        return commit


def _checked_state(state, u_ref, p_ref):
    """The parts of a model state (:meth:`Attitude._model_state`), checked whole.

    Raises ValueError or TypeError naming the first problem: wrong keys,
    types or sizes, non-finite numbers where the model holds finite ones,
    quaternions that are not unit.
    """
    check_keys(state, {"u", "p", "out", "stream", "table_hash", "hidden"}, "state")
    u = check_numbers(state["u"], len(u_ref), "inputs", finite=False)
    p_in = state["p"]
    check_keys(p_in, set(p_ref), "parameters")
    p = {}
    for k in p_ref:
        ref, v = PARAMETER_DEFAULTS[k], p_in[k]
        if isinstance(ref, tuple):
            p[k] = check_numbers(v, len(ref), f"parameter {k}", finite=False)
        elif isinstance(ref, str):  # (None: a master's fmi2SetString with NULL)
            if v is not None and (not isinstance(v, str) or len(v) > 4096):
                raise ValueError(f"parameter {k} is not a string (of at most 4096 characters)")
            p[k] = v
        elif isinstance(ref, int):
            if v.__class__ is not int:
                raise ValueError(f"parameter {k} = {str(v)[:40]!r} is not an integer")
            p[k] = v
        else:
            p[k] = check_numbers([v], 1, f"parameter {k}", finite=False)[0]
    out = state["out"]
    if not isinstance(out, list) or len(out) != 7:
        raise ValueError("outputs: not 7 entries")
    q = check_unit(out[0], "output q")
    w = tuple(check_numbers(out[1], 3, "output w"))
    flags = out[2:4]
    counts = out[4:7]
    if any(f.__class__ is not bool for f in flags):
        raise ValueError("outputs extrapolating/ambiguous are not booleans")
    if any(c.__class__ is not int or c < 0 for c in counts):
        raise ValueError("outputs samples/accepted/rejected are not counts")
    hidden = state["hidden"]
    if not isinstance(hidden, list) or len(hidden) != 4:
        raise ValueError("hidden: not 4 entries")
    seen, last_st, rkey, taken = hidden
    if seen.__class__ is not bool:
        raise ValueError("hidden: not a boolean")
    if last_st is not None:
        last_st = check_numbers([last_st], 1, "last time tag", finite=False)[0]
    if rkey is not None and (not isinstance(rkey, str) or len(rkey) > 64):
        raise ValueError("hidden: the rejected time tag is not a short string")
    if taken is not None:
        taken = tuple(check_numbers(taken, 7, "last sample taken"))
    table_hash = state["table_hash"]
    if table_hash is not None and (not isinstance(table_hash, str) or len(table_hash) != 64):
        raise ValueError("the table hash is not a sha256")
    stream = state["stream"]
    if stream is not None:
        check_plain(stream, "stream", [0])
        if not isinstance(stream, dict):
            raise ValueError("stream: not a mapping")
        buf = stream.get("buf", [])
        if not isinstance(buf, (list, tuple)) or len(buf) > MAX_STATE_SAMPLES:
            raise ValueError(f"stream: more than {MAX_STATE_SAMPLES} samples held")
        last = -math.inf
        for row in buf:
            if not isinstance(row, (list, tuple)) or len(row) != 3:
                raise ValueError("stream: a held sample is not (t, q, w)")
            t = check_numbers([row[0]], 1, "stream: a sample time")[0]
            if not t > last:
                raise ValueError("stream: sample times not increasing")
            last = t
            check_unit(row[1], "stream: a sample quaternion")
            if row[2] is not None:
                check_numbers(row[2], 3, "stream: a sample rate")
        for key in ("plant",):
            if key in stream:
                plant = stream[key]
                if not isinstance(plant, (list, tuple)) or len(plant) != 3:
                    raise ValueError("stream: the plant is not (t, q, w)")
                check_numbers([plant[0]], 1, "stream: the plant time")
                check_unit(plant[1], "stream: the plant quaternion")
                check_numbers(plant[2], 3, "stream: the plant rate")
        if stream.get("plant_torque") is not None:
            check_numbers(stream["plant_torque"], 3, "stream: the plant torque")
        if "plant_time" in stream:
            check_numbers([stream["plant_time"]], 1, "stream: the plant time")
        if stream.get("last_q") is not None:
            check_unit(stream["last_q"], "stream: the last output")
        for key in ("streamed",):
            if key in stream and (stream[key].__class__ is not int or stream[key] < 0):
                raise ValueError(f"stream: {key} is not a count")
    return (
        u,
        p,
        (q, w, flags[0], flags[1], counts[0], counts[1], counts[2]),
        (seen, last_st, rkey, taken),
        stream,
        table_hash,
    )


#: stream.add's arguments -> the inputs that carry them (whole, and per 0-based component).
_SAMPLE_INPUTS = {
    "t": (SAMPLE_T, ()),
    "q": (SAMPLE_Q[0].rsplit("[", 1)[0], SAMPLE_Q),
    "w": (SAMPLE_W[0].rsplit("[", 1)[0], SAMPLE_W),
}


def _sample_input(argument, index=None):
    whole, parts = _SAMPLE_INPUTS[argument]
    return whole if index is None else parts[index]


def _sample_message(msg):
    """A message of stream.add (SampleError or SampleWarning) naming the FMU's inputs (sample.q[2])."""
    render = getattr(msg, "message", None)
    return str(msg) if render is None else render(_sample_input)


def _translate(msg):
    """A library message with its argument names replaced by the FMU's variable names."""
    for lib, fmu in LIBRARY_NAMES.items():
        if lib != fmu:
            msg = msg.replace(f"`{lib}`", f"`{fmu}`")
    return msg


def _file_hash(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
