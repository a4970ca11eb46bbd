"""Incremental sample buffer and output-at-time logic behind the FMU's ``do_step``.

A :class:`SampleStream` takes time-tagged attitude samples one at a time (as a
co-simulation master streams them through ``sample.t``, ``sample.q``,
``sample.w``), optionally preceded by a table, and answers "what is the
attitude and body rate at communication time ``t``?" with the output of
``t - delay``:

- between two held samples: the chosen interpolation method, one plain-float
  segment per interval, built from the samples of the method's window
  (:func:`attitude_fmu.interpolation._segment.build_segment`: the kernels of
  the batch Interpolator run on floats) when the interval is first needed
  (tens of us) and then evaluated every step by its form's compiled kernel
  (:func:`~attitude_fmu.interpolation._segment.compiled`: ~2 us, the same
  values as the float evaluation) where there is one, else on plain floats; ``polynomial``
  of degree 5 or more builds an :class:`~attitude_fmu.interpolation.Interpolator`
  on the buffer, once per arriving sample (0.1-0.6 ms);
- past the newest sample: propagated from that sample with its rate (the exact
  rate of the last segment's end when there is one) by the library's one
  propagation (:class:`~attitude_fmu.interpolation._extrapolate.DynamicsSegment`,
  rkmk4 steps of :data:`PROPAGATION_STEP` on the grid from the sample, the
  same answer as ``Interpolator(method="propagate")``), in closed form
  (constant-rate coast) for a torque-free isotropic body; ``extrapolating``
  is then true;
- before any sample (or ``method="propagate"``, which never interpolates): a
  rigid-body plant started from ``q0``, ``w0`` at the start time (or from the
  newest sample, for ``propagate``), driven by the torque.

Conventions: quaternions ``(x, y, z, w)`` scalar last, Hamilton product,
reference-to-body attitude, body rates in body axes (rad/s), torque in body
axes (N.m), inertia a symmetric 3x3 tensor in body axes (kg.m2), times in s.
Outputs are sign-continuous in time (q and -q are the same attitude).

A held sample whose time tag moves by at most :func:`time_tolerance` (a few
ulps of t, at least of 1 s) is the same sample:
masters that interpolate their inputs linearly (fmpy) jitter a held value by
an ulp. A time tag that goes backwards is rejected. The buffer keeps only the
samples the method's window needs around the interval being output, so memory
stays flat over any run length.

Nothing held changes when a call fails: :meth:`SampleStream.add` refuses
(:class:`SampleError`, a ValueError naming the argument ``t``, ``q``, ``w``
and the 0-based component, which an adapter renders with its own names) a
sample with NaN/inf, a zero quaternion, a rate above :data:`MAX_RATE`, or an
interval to it that does not evaluate to finite values, and
:meth:`SampleStream.output` refuses (ValueError) a time whose output would not
be finite (a torque or a jump that overflows the propagation) or
would need more than :data:`MAX_SUBSTEPS` integration steps; the buffer and
the plant state are then as they were.

Everything per step works on Python floats (numpy costs ~100 us per call on
4-element arrays); numpy runs only for polynomial of degree 5 or more (once
per arriving sample, or per block of table intervals) and once over a table
when it is loaded. A table is checked by the table model
(:class:`~attitude_fmu.tables.AttitudeTable`) and held as its own arrays;
its intervals are built from the rows of their windows when first output,
so memory does not grow with the table beyond the arrays themselves.
``bench/stream_step.py`` measures the stream's per-step cost against the
method's own (interval builds and evaluations) in the same run.
"""

from __future__ import annotations

import math
from bisect import bisect_left

from . import _scalar as S
from . import interpolation as _interp
from ._checks import ArgumentTypeError, as_array, as_scalar
from .interpolation._extrapolate import PROPAGATION_STEP, DynamicsSegment
from .interpolation._registry import _check_base, _check_intervals, _check_turns
from .interpolation._segment import build_segment, compiled, kernel_spec

__all__ = [
    "METHODS",
    "PROPAGATION_STEP",
    "SampleError",
    "SampleWarning",
    "TIMINGS",
    "TIME_TOLERANCE",
    "SampleStream",
    "time_tolerance",
    "window_size",
]

#: Method names the stream accepts (the FMU's ``method`` parameter): the names
#: of the :data:`attitude_fmu.interpolation.METHODS` registry.
METHODS = tuple(_interp.METHODS)
#: Time-function names for slerp (the FMU's ``timing`` parameter):
#: :data:`attitude_fmu.interpolation.TIMINGS`.
TIMINGS = tuple(_interp.TIMINGS)
#: Time tags within this many ulps (of t, and at least of 1 s) of each other are
#: the same sample: what a master's arithmetic on a held value gives.
TIME_TOLERANCE_ULPS = 4
#: (Deprecated) the former relative tolerance, 4 ulps of 1 s.
TIME_TOLERANCE = TIME_TOLERANCE_ULPS * math.ulp(1.0)


def time_tolerance(t: float) -> float:
    """Largest jitter (s) of a time tag near ``t`` (s) that is still the same sample."""
    return TIME_TOLERANCE_ULPS * math.ulp(max(1.0, abs(t)))


#: Most rigid-body steps one :meth:`SampleStream.output` call may take (100 s
#: of propagation at :data:`PROPAGATION_STEP`, ~1 s of CPU); a longer jump is
#: refused (ValueError) instead of running for hours.
MAX_SUBSTEPS = 100_000
#: Relative deviation of |q| from 1 accepted silently (dimensionless).
UNIT_TOLERANCE = 1e-9
#: Largest body rate accepted (rad/s), ~1.6e5 turns per second: no body spins
#: near it, so a faster sample (or ``w0``) is a unit error; refused, because
#: held it would make every later interval and propagation unusable.
MAX_RATE = 1e6


def window_size(method: str, degree: int | None = None) -> int:
    """Number of consecutive samples the method needs for one interval.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    degree : int, optional
        Polynomial degree (``method="polynomial"`` only; default the
        stream's, :attr:`~attitude_fmu.interpolation.MethodSpec.stream_degree`).

    Returns
    -------
    int
        Samples kept around the interval being output (>= 1): the
        registry's window (:func:`attitude_fmu.interpolation.window`).
    """
    if degree is None:
        degree = _interp.METHODS[method].stream_degree
    before, after = _interp.window(method, degree, True)
    return before + after + 2


def _rate_ok(w) -> bool:
    """Whether the body rate ``w`` (3 finite floats, rad/s) is at most :data:`MAX_RATE`."""
    a, b, c = (abs(float(x)) for x in w)
    return max(a, b, c) <= MAX_RATE and a * a + b * b + c * c <= MAX_RATE * MAX_RATE


def _finite(*values) -> bool:
    for v in values:
        if not math.isfinite(v):
            return False
    return True


_MAX_RATE2 = MAX_RATE * MAX_RATE
#: The methods that take a ``base`` (the rate-using polynomial ones).
_BASED = ("hermite", "polynomial")


def _library_name(argument, index=None):
    """How the library's messages name an argument of :meth:`SampleStream.add`: `` `q[1]` ``."""
    return f"`{argument}`" if index is None else f"`{argument}[{index}]`"


def _render(template, argument, index, name):
    arg = "" if argument is None else name(argument, index)
    return template.format(arg=arg, t=name("t"), q=name("q"), w=name("w"))


class SampleError(ValueError):
    """A sample refused by :meth:`SampleStream.add`, naming the argument at fault.

    Attributes
    ----------
    argument : str or None
        ``"t"``, ``"q"`` or ``"w"`` (the argument of :meth:`~SampleStream.add`),
        None when the sample as a whole is refused (its interval).
    index : int or None
        The 0-based component of ``argument`` at fault, or None.

    ``str(error)`` names the arguments as the library does (`` `q[1]` ``);
    :meth:`message` renders the same message with other names (an adapter's
    variables).
    """

    def __init__(self, template, argument=None, index=None):
        self.template, self.argument, self.index = template, argument, index
        super().__init__(_render(template, argument, index, _library_name))

    def message(self, name=_library_name):
        """The message with ``name(argument, index=None) -> str`` naming the arguments."""
        return _render(self.template, self.argument, self.index, name)


class SampleWarning(str):
    """A warning of :meth:`SampleStream.add`: a str (library names), with :class:`SampleError`'s
    ``argument``, ``index`` and :meth:`message`."""

    def __new__(cls, template, argument=None, index=None):
        self = super().__new__(cls, _render(template, argument, index, _library_name))
        self.template, self.argument, self.index = template, argument, index
        return self

    message = SampleError.message


def _refuse_shape(t, q, w):
    for name, value, n in (("q", q, 4), ("w", w, 3)):
        try:
            ok = len(value) == n and all(isinstance(float(e), float) for e in value)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise SampleError(
                f"{{{name}}} = {value!r} is not {n} numbers; sample at t = {t!r} refused.", name
            )
    raise SampleError(f"sample at t = {t!r} refused: {{q}} = {q!r}, {{w}} = {w!r} are not numbers.")


def _not_finite(row, exc):
    msg = str(exc).replace("{", "{{").replace("}", "}}")
    return SampleError(
        f"sample at t = {row[0]!r} ({{q}} = {list(row[1])}, {{w}} = {list(row[2])}) refused: "
        f"the interpolation to it is not finite ({msg})."
    )


def _check_segment(seg, ta, tb):
    """Raise ValueError unless the interval ``seg`` from ``ta`` to ``tb`` (s) evaluates to finite values."""
    coefficients = getattr(seg, "coefficients", None)
    if coefficients is not None:
        v = sum(coefficients())
        if v - v != 0.0:
            raise ValueError("its coefficients are not finite")
    # one evaluation inside (finite coefficients can still give |p| = 0)
    tf = 0.5 * (ta + tb)
    q, w = seg(tf)
    v = q[0] + q[1] + q[2] + q[3] + w[0] + w[1] + w[2]
    if v - v != 0.0:
        raise ValueError(f"q = {list(q)}, w = {list(w)} at t = {tf!r}")


class SampleStream:
    """Streamed attitude samples to a continuous attitude and rate.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    timing : str
        Slerp time function, one of :data:`TIMINGS`.
    degree : int, optional
        Polynomial degree for ``method="polynomial"`` (default
        :attr:`~attitude_fmu.interpolation.MethodSpec.stream_degree`, 3: the
        registry says why it differs from the library's 7).
    base : {"two_sided", "verbatim", "mean_rate", "auto"}, optional
        The base of the rate-using methods (``hermite``, ``polynomial``), as
        for :class:`~attitude_fmu.interpolation.Interpolator`: default
        :data:`attitude_fmu.interpolation.BASE` (``"two_sided"``). Applied to
        streamed and table intervals alike; the other methods ignore it.
    inertia : array_like, shape (3, 3) or (3,), optional
        Body inertia tensor (kg.m2). ``None``: unit isotropic (past the newest
        sample the attitude then coasts at constant rate unless torque is
        applied). Required to be symmetric positive definite.
    q0 : sequence of 4 floats
        Attitude at ``start_time`` while no sample is held, scalar last
        (normalized).
    w0 : sequence of 3 floats
        Body rate (rad/s) at ``start_time`` while no sample is held.
    delay : float
        Output delay (s, >= 0): the output at time ``t`` is the attitude at
        ``t - delay``.
    table : AttitudeTable, or an object with ``t`` (N,), ``q`` (N, 4) and ``w`` (N, 3) or None, optional
        Samples known in advance (e.g. :func:`attitude_fmu.tables.read_table`);
        streamed samples continue after its last time. Anything but an
        :class:`~attitude_fmu.tables.AttitudeTable` is made one (its checks;
        quaternions of any norm are normalized, as streamed samples are).
    start_time : float
        Time (s) at which ``q0``, ``w0`` hold.

    Raises
    ------
    ValueError
        Unknown ``method``/``timing``/``base``, bad ``degree``, ``delay``, ``inertia``,
        ``q0``, ``w0`` or table, each message naming the argument.
    """

    def __init__(
        self,
        method="hermite",
        *,
        timing="linear",
        degree=None,
        base=None,
        inertia=None,
        q0=(0.0, 0.0, 0.0, 1.0),
        w0=(0.0, 0.0, 0.0),
        delay=0.0,
        table=None,
        start_time=0.0,
    ):
        if not isinstance(method, str) or method not in METHODS:
            raise ValueError(f"Unknown `method` {method!r}; valid names: {', '.join(METHODS)}.")
        if not isinstance(timing, str) or timing not in TIMINGS:
            raise ValueError(f"Unknown `timing` {timing!r}; valid names: {', '.join(TIMINGS)}.")
        if degree is None:
            degree = _interp.METHODS["polynomial"].stream_degree
        if isinstance(degree, bool) or not isinstance(degree, (int, float)):
            raise ArgumentTypeError(f"Expected `degree` to be an integer, got {type(degree).__name__}.")
        if method == "polynomial" and (int(degree) != degree or degree < 3 or degree % 2 == 0):
            raise ValueError(
                f"`degree` must be an odd integer >= 3 (a Hermite fit on the sample "
                f"rates over (degree+1)/2 samples), got {degree!r}."
            )
        base = _check_base(base)
        delay = as_scalar(delay, "delay", finite=False)
        start_time = as_scalar(start_time, "start_time", finite=False)
        if not (math.isfinite(delay) and delay >= 0.0):
            raise ValueError(f"`delay` must be finite and >= 0 s, got {delay!r}.")
        if not math.isfinite(start_time):
            raise ValueError(f"`start_time` must be finite, got {start_time!r}.")
        self.method = method
        self.timing = timing
        self.degree = int(degree)
        self.base = base
        self.delay = float(delay)
        self.start_time = float(start_time)
        self.window = window_size(method, degree)
        self._lead = _interp.window(method, self.degree, True)[0]  # samples kept before now's interval
        self._set_inertia(inertia)
        q0 = tuple(as_array(q0, "q0", finite=False).ravel().tolist())
        w0 = tuple(as_array(w0, "w0", finite=False).ravel().tolist())
        big = max(map(abs, q0)) if len(q0) == 4 and _finite(*q0) else 0.0
        if big == 0.0:
            raise ValueError(f"`q0` must be 4 finite numbers, not all zero, got {list(q0)}.")
        q0 = tuple(x / big for x in q0)  # (scaled first: |q0| of 1e200 or 1e-162 components)
        if len(w0) != 3 or not _finite(*w0) or not _rate_ok(w0):
            raise ValueError(
                f"`w0` must be 3 finite numbers (rad/s) of norm at most {MAX_RATE:g} rad/s, got {list(w0)}."
            )
        self.q0 = S.qnormalize(q0)
        self.w0 = w0
        self._table = None  # True when a table segment has intervals
        self._table_n = 0  # table rows
        self._table_span = (math.inf, -math.inf)
        self._tsegs = []
        self._tail_rows = []
        if table is not None:
            self._load_table(table)
        self.reset()

    # ------------------------------------------------------------------ setup
    def _set_inertia(self, inertia):
        if inertia is None:
            J = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        else:
            from ._checks import as_inertia

            a = as_inertia(inertia, "inertia")
            J = tuple(tuple(float(x) for x in row) for row in a)
        self.inertia = J
        self._J_rows = None  # built lazily by the dynamics module

    def _dynamics(self):
        if self._J_rows is None:
            from .dynamics import scalar_inertia

            self._J_rows, self._Jinv_rows = scalar_inertia(self.inertia)
        return self._J_rows, self._Jinv_rows

    def _load_table(self, table):
        """Check the table's segments (the table model's checks) and hold them as their arrays."""
        import numpy as np

        from . import quaternion as Q
        from .tables import AttitudeTable

        segments = list(getattr(table, "segments", None) or [table])
        self._tsegs = []  # a _TableSegment per segment
        last = None
        for k, seg in enumerate(segments):
            where = "`table`" if len(segments) == 1 else f"`table` segment {k + 1}"
            if not isinstance(seg, AttitudeTable):  # (a table is checked when it is made)
                try:
                    # quaternions of any norm are normalized (as streamed samples are)
                    q = Q.as_quaternion(seg.q, "q", tolerance=math.inf)
                    seg = AttitudeTable(seg.t, q, getattr(seg, "w", None))
                except (ValueError, TypeError) as exc:
                    raise type(exc)(f"{where}: {exc}") from None
            if len(seg) < 1:
                raise ValueError(f"{where} holds no sample.")
            if seg.w is None and self._uses_rates() and self.method != "polynomial":
                raise ValueError(f"{where} has no rates, and method {self.method!r} needs them.")
            ts = _TableSegment(self, seg.t, seg.q, seg.w)
            if ts.n >= 2 and self.method != "propagate":
                try:  # the checks of every interval's Interpolator, on the whole segment
                    _check_intervals(np.diff(seg.t), seg.t)
                    if ts.w is not None:
                        _check_turns(ts.w, seg.t)
                except ValueError as exc:
                    raise ValueError(f"{where}: {exc}") from None
            # sign-continuous rows across the table (anchors of the propagation, the
            # buffer's seed): a row is negated when its dot with the previous one is < 0
            ts.set_signs(last)
            last = ts.row(ts.n - 1)[1]
            self._tsegs.append(ts)
        tail = self._tsegs[-1]  # streamed samples continue the last segment
        self._tail_rows = [tail.row(i) for i in range(max(0, tail.n - self.window), tail.n)]
        self._table_n = sum(ts.n for ts in self._tsegs)
        self._table_span = (self._tsegs[0].t0, tail.t1)
        self._table = True if any(ts.n >= 2 for ts in self._tsegs) and self.method != "propagate" else None

    def _make_interpolator(self, rows, has_w=True, arrays=None):
        """Interpolator of the method on ``rows`` (t, q, w) tuples, or on ``arrays`` (t, q, w or None)."""
        import numpy as np

        Interpolator = _interp.Interpolator
        if arrays is None:
            t = np.array([r[0] for r in rows])
            q = np.array([r[1] for r in rows])
            rated = has_w and self._uses_rates() and all(r[2] is not None for r in rows)
            w = np.array([r[2] for r in rows]) if rated else None
        else:
            t, q, w = arrays
            rated = w is not None and self._uses_rates()
            w = w if rated else None
        opts = {}
        if self.method == "slerp":
            opts["timing"] = self.timing
        if self.method in _BASED:
            opts["base"] = self.base
        if self.method == "polynomial":
            # while fewer samples than the window arrived, the highest odd degree they
            # allow (Hermite on rates: 2n - 1; Lagrange on positions: n - 1)
            most = 2 * len(t) - 1 if rated else len(t) - 1
            most -= most % 2 == 0
            opts["degree"] = max(1, min(self.degree, most))
        return Interpolator(t, q, w, method=self.method, **opts)

    def _uses_rates(self):
        return _interp.uses_rates(self.method, self.timing)

    # ------------------------------------------------------------------ state
    def reset(self):
        """Forget every streamed sample and restart the plant at ``q0``, ``w0``."""
        rows = self._tail_rows[-self.window :]
        self._buf = list(rows)
        self._streamed = 0
        self._newest_t = rows[-1][0] if rows else -math.inf
        # plant: (time, q, w) integrated with the torque (used before any sample
        # is at or before the output time, and past the newest sample)
        self._plant = (self.start_time, self.q0, self.w0)  # start of the plant's propagation
        self._plant_anchor = None  # time tag of the sample the plant started from
        self._plant_torque = None  # torque of the propagation from _plant (N.m)
        self._plant_time = self.start_time  # the latest time the plant was asked for
        self._plant_seg = None
        self._last_q = None
        self._rebuild()

    def _rebuild(self):
        """Work for the current buffer: its interval segments (a fresh cache), no current segment.

        ``self._segs`` (:class:`_BufferSegments`) when the buffer's intervals
        are built on floats; a sample then extends it in place
        (:meth:`add`). Otherwise (polynomial beyond 2 samples, a table tail
        without rates) an Interpolator on the buffer, rebuilt per sample.
        """
        self._buf_t = [r[0] for r in self._buf]
        self._itp = None
        self._segs = None
        if self.method != "propagate":
            if self._float_window():
                self._segs = _BufferSegments(self, self._buf)
                if len(self._buf) >= 2:
                    self._itp = self._segs
            elif len(self._buf) >= 2:
                self._itp = self._make_interpolator(self._buf, True)
        self._rebuild_caches()

    def _float_window(self):
        """Whether the buffer's segments are built on floats (:class:`_BufferSegments`)."""
        if self.method == "polynomial":
            # degree 3 on 2 samples with rates is the hermite cubic (the same fit)
            return self.window == 2 and all(r[2] is not None for r in self._buf)
        return _interp.METHODS[self.method].build_on_floats

    def _rebuild_caches(self):
        self._seg = None
        self._seg_amb = False
        self._seg_cut = False  # the current segment's window ends at the newest sample, cut
        self._lo, self._hi = math.inf, -math.inf  # time span of the current segment
        self._end_w = None

    def get_state(self) -> dict:
        """Everything that evolves while stepping, as plain Python values.

        The result can be pickled; :meth:`set_state` on a stream built with
        the same parameters restores a bit-identical continuation.
        """
        return {
            "buf": list(self._buf),
            "streamed": self._streamed,
            "newest_t": self._newest_t,
            "plant": self._plant,
            "plant_anchor": self._plant_anchor,
            "plant_torque": self._plant_torque,
            "plant_time": self._plant_time,
            "last_q": self._last_q,
        }

    def set_state(self, state: dict) -> None:
        """Restore what :meth:`get_state` returned (interpolators are rebuilt)."""
        self._buf = [(float(t), tuple(q), None if w is None else tuple(w)) for t, q, w in state["buf"]]
        self._streamed = int(state["streamed"])
        self._newest_t = float(state["newest_t"])
        p = state["plant"]
        self._plant = (float(p[0]), tuple(p[1]), tuple(p[2]))
        self._plant_anchor = state["plant_anchor"]
        tq = state.get("plant_torque")
        self._plant_torque = None if tq is None else tuple(float(x) for x in tq)
        self._plant_time = float(state.get("plant_time", self._plant[0]))
        self._plant_seg = None
        self._last_q = None if state["last_q"] is None else tuple(state["last_q"])
        self._rebuild()

    @property
    def samples(self) -> int:
        """Samples held in memory (table rows plus streamed samples in the buffer)."""
        return self._table_n + min(self._streamed, len(self._buf))

    @property
    def newest_time(self) -> float:
        """Time tag (s) of the newest sample held, ``-inf`` if none."""
        return self._newest_t

    # ------------------------------------------------------------------ input
    def is_new(self, t: float) -> bool:
        """Whether time tag ``t`` (s) is beyond the newest held sample."""
        return t - self._newest_t > time_tolerance(t)

    def add(self, t, q, w=(0.0, 0.0, 0.0), *, now=None):
        """Offer a sample; returns ``"new"``, ``"same"`` or ``"old"`` and a warning.

        Parameters
        ----------
        t : float
            Time tag (s).
        q : sequence of 4 floats
            Attitude, scalar last; normalized (a warning is returned when
            |q| differs from 1 by more than :data:`UNIT_TOLERANCE`).
        w : sequence of 3 floats
            Body rate (rad/s).
        now : float, optional
            Current output time ``t - delay`` (s), used to prune the buffer.

        Returns
        -------
        status : str
            ``"new"`` (taken), ``"same"`` (within the tolerance of the newest
            sample: the same sample, ignored) or ``"old"`` (older than the
            newest sample: rejected, nothing held changes).
        warning : SampleWarning or None
            A message for the log (a str naming the arguments: `` `t` ``,
            `` `q` ``), or None.

        Raises
        ------
        SampleError
            (a ValueError) NaN or inf anywhere, a zero quaternion, a rate above
            :data:`MAX_RATE`, or an interval to the newest held sample whose
            interpolation is not finite; the message names the argument or
            its component, 0-based (`` `q[1]` ``), and the value, as do the
            error's ``argument`` and ``index``. Nothing held changes.
        """
        t = float(t)
        if not math.isfinite(t):
            raise SampleError(f"{{t}} = {t!r} is not finite; sample refused.", "t")
        try:
            x, y, z, s = q
            a, b, c = w
            x, y, z, s, a, b, c = float(x), float(y), float(z), float(s), float(a), float(b), float(c)
        except (ValueError, TypeError):
            _refuse_shape(t, q, w)
        v = x + y + z + s + a + b + c
        if v - v != 0.0:  # NaN or inf somewhere (or a finite sum that overflowed): find it
            for name, values in (("q", (x, y, z, s)), ("w", (a, b, c))):
                for i, e in enumerate(values):
                    if not math.isfinite(e):
                        raise SampleError(
                            f"{{arg}} = {e!r} is not finite; sample at t = {t!r} refused.", name, i
                        )
        newest = self._newest_t
        tol = TIME_TOLERANCE_ULPS * math.ulp(max(1.0, abs(t)))
        if not t - newest > tol:  # (not is_new(t))
            if t < newest - tol:
                return "old", SampleWarning(
                    f"{{t}} = {t!r} is older than the newest sample held (t = {newest!r}); sample ignored.",
                    "t",
                )
            return "same", None
        if not a * a + b * b + c * c <= _MAX_RATE2:
            raise SampleError(
                f"{{w}} = {[a, b, c]} rad/s is faster than {MAX_RATE:g} "
                f"rad/s (wrong units?); sample at t = {t!r} refused.",
                "w",
            )
        big = max(abs(x), abs(y), abs(z), abs(s))
        if big == 0.0:
            raise SampleError(
                f"{{q}} = {[x, y, z, s]} is a zero quaternion; sample at t = {t!r} refused.", "q"
            )
        if 1e-150 < big < 1e150:  # (the same rounding as a table's q / |q|)
            xs, ys, zs, ss, scale = x, y, z, s, 1.0
        else:
            # scaled by the largest component first: |q| of 1e200 or 1e-200 components
            # would overflow to inf (giving a zero quaternion) or underflow to 0
            xs, ys, zs, ss, scale = x / big, y / big, z / big, s / big, big
        ns = math.sqrt(xs * xs + ys * ys + zs * zs + ss * ss)
        n = ns * scale
        warning = None
        if abs(n - 1.0) > UNIT_TOLERANCE:
            warning = SampleWarning(
                f"{{q}} = {[x, y, z, s]} at t = {t!r} has norm {n!r}, not 1; normalized.", "q"
            )
        xs, ys, zs, ss = xs / ns, ys / ns, zs / ns, ss / ns
        buf = self._buf
        if buf:
            lq = buf[-1][1]
            if lq[0] * xs + lq[1] * ys + lq[2] * zs + lq[3] * ss < 0.0:
                xs, ys, zs, ss = -xs, -ys, -zs, -ss
        row = (t, (xs, ys, zs, ss), (a, b, c))
        segs = self._segs
        if segs is not None:
            # the float path: the new interval built and checked first, then the buffer grows in place
            if buf:
                try:
                    segs.check_newest(row)
                except (ValueError, ArithmeticError) as exc:
                    raise _not_finite(row, exc) from None
            buf.append(row)
            self._buf_t.append(t)
            self._streamed += 1
            self._newest_t = t
            self._prune(now)
            if len(buf) >= 2:
                self._itp = segs
            if self._seg_cut or self._lo < self._buf_t[0]:
                self._lo, self._hi = math.inf, -math.inf  # (the current segment changes)
            self._end_w = None
            return "new", warning
        # a new buffer, held only once it is known to interpolate finitely
        kept = (self._buf, self._buf_t, self._itp, self._segs, self._streamed, self._newest_t)
        self._buf = buf + [row]
        self._buf_t = self._buf_t + [t]
        self._streamed += 1
        self._newest_t = t
        try:
            self._prune(now)
            self._rebuild()
            if self._itp is not None:
                n = len(self._buf)
                _check_segment(self._itp.segment(n - 2), self._buf_t[-2], self._buf_t[-1])
        except (ValueError, ArithmeticError) as exc:
            self._buf, self._buf_t, self._itp, self._segs, self._streamed, self._newest_t = kept
            self._rebuild_caches()
            raise _not_finite(row, exc) from None
        return "new", warning

    def _prune(self, now):
        """Drop samples older than the window around the interval of ``now``."""
        buf_t = self._buf_t
        keep_from = len(buf_t) - self.window
        if now is not None:
            if self.method == "propagate":  # the newest sample at or before now
                i = bisect_left(buf_t, now + time_tolerance(now)) - 1
            else:  # the interval containing now (the left one at a sample time)
                i = bisect_left(buf_t, now) - 1
            keep_from = min(keep_from, max(0, i - self._lead))
        if keep_from > 0:
            del self._buf[:keep_from]
            del buf_t[:keep_from]

    # ------------------------------------------------------------------ output
    def output(self, t, torque=(0.0, 0.0, 0.0)):
        """Attitude and rate at communication time ``t`` (the attitude at ``t - delay``).

        Parameters
        ----------
        t : float
            Communication time (s), non-decreasing from call to call.
        torque : sequence of 3 floats
            Body torque (N.m) applied since the previous call (used by the
            plant and past the newest sample).

        Returns
        -------
        q : tuple of 4 floats
            Attitude, scalar last, sign-continuous from call to call.
        w : tuple of 3 floats
            Body rate (rad/s).
        extrapolating : bool
            True unless the output lies between two held samples.
        ambiguous : bool
            True when the interval being interpolated may rotate faster than
            pi/T (the ambiguity rule of position-only methods).

        Raises
        ------
        ValueError
            The output would not be finite (a torque or a time jump that
            overflows the propagation, a coast beyond ~1e154 rad) or needs more
            than :data:`MAX_SUBSTEPS` rigid-body substeps. Nothing held changes.
        """
        tau = t - self.delay
        try:
            if self._lo < tau <= self._hi:  # fast path: still in the current segment
                q, w = self._seg(tau)
                extrap, amb = False, self._seg_amb
            else:
                q, w, extrap, amb = self._output(tau, torque)
        except (ValueError, ArithmeticError) as exc:
            raise ValueError(
                f"the output at t = {t!r} cannot be computed ({exc}); nothing held changed."
            ) from None
        v = q[0] + q[1] + q[2] + q[3] + w[0] + w[1] + w[2]
        if v - v != 0.0:
            raise ValueError(
                f"the output at t = {t!r} is not finite (q = {list(q)}, w = {list(w)}); nothing held changed."
            )
        lq = self._last_q
        if lq is not None and lq[0] * q[0] + lq[1] * q[1] + lq[2] * q[2] + lq[3] * q[3] < 0.0:
            q = (-q[0], -q[1], -q[2], -q[3])
        self._last_q = q
        return q, w, extrap, amb

    def _output(self, tau, torque):
        """The output at ``tau`` off the fast path: select the segment holding it, or propagate."""
        if self.method != "propagate":
            self._lo, self._hi = math.inf, -math.inf
            if self._table is not None and self._table_span[0] <= tau <= self._table_span[1]:
                # the later segment serves a time shared by two; a gap between
                # segments is no interval: the output propagates across it
                for ts in reversed(self._tsegs):
                    if ts.n >= 2 and ts.t0 <= tau <= ts.t1:
                        i = max(0, ts.index(tau) - 1)
                        self._select(ts, ts.t, i, False)
                        break
            elif self._itp is not None and self._buf_t[0] <= tau <= self._buf_t[-1]:
                bt = self._buf_t
                i = max(0, bisect_left(bt, tau) - 1)
                segs = self._segs
                if segs is not None and segs.after and tau == bt[i + 1] and i + 2 < len(bt):
                    # at a sample with the interval after it held (squad, once the sample after
                    # that arrived): that interval at u = 0, as the Interpolator takes it (the
                    # same to rounding as the one before at u = 1: the curve is C1 there),
                    # instead of rebuilding the one before on its longer window for this time
                    i += 1
                # a window reaching the newest sample changes with the next one
                self._select(self._itp, bt, i, segs is None or i + 2 + segs.after > len(bt))
            if self._lo <= tau <= self._hi:
                q, w = self._seg(tau)
                return q, w, False, self._seg_amb
        q, w = self._propagate(tau, torque)
        return q, w, True, False

    def _select(self, itp, times, i, cut):
        """Make interval ``i`` of ``itp`` (sample times ``times``) the current segment.

        ``cut``: the segment changes when a sample arrives (its window reaches
        the newest sample, or the buffer's interpolator is rebuilt per sample).
        """
        self._seg = itp.segment(i)
        self._seg_amb = bool(self._seg.ambiguous)
        self._seg_cut = cut
        self._lo, self._hi = float(times[i]), float(times[i + 1])

    def _anchor(self, tau):
        """Newest held sample at or before ``tau`` as ``(t, q, w)``, or None."""
        buf = self._buf
        if buf and buf[-1][0] <= tau:
            t, q, w = buf[-1]
            if self._itp is not None:
                if self._end_w is None:
                    # rate at the end of the last segment: the exact derivative of the output
                    if self._streamed == 0 and self._table is not None:
                        self._end_w = self._table_rate(t)  # the table's own last segment
                    else:
                        self._end_w = tuple(self._itp.segment(len(buf) - 2)(t)[1])
                w = self._end_w
            return buf[-1][0], q, w
        i = bisect_left(self._buf_t, tau + time_tolerance(tau)) - 1
        if i >= 0:
            return buf[i]
        edge = tau + time_tolerance(tau)
        for ts in reversed(self._tsegs):  # the newest table row before edge
            if ts.t0 < edge:
                return ts.row(ts.index(edge) - 1)
        return None

    def _table_rate(self, t):
        """Rate (rad/s) at table time ``t``: the end of its segment's interval before ``t``."""
        if self.method != "propagate":
            for ts in reversed(self._tsegs):
                if ts.n >= 2 and ts.t0 <= t <= ts.t1:
                    return tuple(ts.segment(max(0, ts.index(t) - 1))(t)[1])
        return (0.0, 0.0, 0.0)  # a lone sample without rates: hold it

    def _propagate(self, tau, torque):
        """Plant / extrapolation from the newest sample at or before ``tau``.

        One :class:`DynamicsSegment` from the anchor (the sample, or ``q0``,
        ``w0`` at the start) while the torque stays the same; when it changes,
        a new one from the state at the previous output time (the torque
        given with a call acts since the previous call).
        """
        # computed into locals and committed only when finite: a huge torque, rate
        # or time jump is refused (ValueError) with the plant state left as it was
        anchor = self._anchor(tau)
        plant, plant_anchor = self._plant, self._plant_anchor
        ptorque, ptime, seg = self._plant_torque, self._plant_time, self._plant_seg
        tq = (float(torque[0]), float(torque[1]), float(torque[2]))
        if anchor is not None and plant_anchor != anchor[0]:
            if anchor[2] is None:  # a table row without rates: the method's rate there
                anchor = (anchor[0], anchor[1], self._table_rate(anchor[0]))
            plant, plant_anchor, ptorque, ptime, seg = anchor, anchor[0], tq, anchor[0], None
        t0, q0, w0 = plant
        if tau <= t0:
            self._plant, self._plant_anchor, self._plant_seg = plant, plant_anchor, seg
            self._plant_torque, self._plant_time = ptorque, ptime
            return q0, w0
        J, Jinv = self._dynamics()
        q = w = (math.nan,) * 4
        try:
            if seg is None and ptorque is not None:
                seg = DynamicsSegment(t0, q0, w0, PROPAGATION_STEP, ptorque, J, Jinv)
            if ptorque != tq:
                if seg is not None and ptime > t0:  # the state where the torque changed
                    plant = (ptime, *seg(ptime))
                seg = DynamicsSegment(*plant, PROPAGATION_STEP, tq, J, Jinv)
            ok = True
        except (ArithmeticError, ValueError):  # overflow inside the integrator (DivergenceError)
            ok = False
        if ok:
            if not seg.steps_to(tau) <= MAX_SUBSTEPS:
                raise ValueError(
                    f"propagating {tau - plant[0]!r} s in one step needs more than "
                    f"{MAX_SUBSTEPS} substeps of {PROPAGATION_STEP} s; take shorter steps"
                )
            try:
                q, w = seg(tau)
            except (ArithmeticError, ValueError):  # DivergenceError, or sin(inf) of a coast
                q = (math.nan,) * 4
        v = q[0] + q[1] + q[2] + q[3] + w[0] + w[1] + w[2]
        if v - v != 0.0:
            if seg is not None and seg.coasting:
                what = f"coasting {tau - seg.t0!r} s at w = {list(seg.w0)} rad/s"
            else:
                what = f"propagating {tau - t0!r} s with torque {list(tq)} N.m"
            raise ValueError(f"{what} gives a non-finite attitude or rate")
        seg.rebase()
        self._plant, self._plant_anchor, self._plant_seg = (seg.t0, seg.q0, seg.w0), plant_anchor, seg
        self._plant_torque, self._plant_time = tq, tau
        return q, w


def kernel_sources():
    """The C sources of every kernel the stream's float segments can run (:func:`compiled`).

    One segment of each method the stream builds on floats, with each of its
    options (slerp's timings, the bases of hermite and polynomial), on samples
    turning by a fraction of a turn and by more than one turn per interval (the
    two forms ``base="auto"`` chooses between), traced into its kernel's source.
    The FMU's build compiles them into the FMU (:func:`attitude_fmu._kernels.prebuild`).
    """
    from . import _kernels

    variants = []
    for m, spec in _interp.METHODS.items():
        if not spec.build_on_floats:
            continue
        if m == "slerp":
            variants += [(m, {"timing": x}) for x in _interp.TIMINGS]
        elif m in _BASED:
            variants += [(m, {"base": b}) for b in _interp.BASES]
        else:
            variants.append((m, {}))
    t = [0.0, 1.0, 2.0, 3.0, 4.0]
    out = []
    for rate in (0.3, 7.5):  # rad/s: 0.3 and 7.5 rad per interval
        w = [(0.2 * rate, -0.1 * rate, rate) for _ in t]
        q = [S.qexp((0.5 * x * w[0][0], 0.5 * x * w[0][1], 0.5 * x * w[0][2])) for x in t]
        w = [(a + 0.01 * k, b, c) for k, (a, b, c) in enumerate(w)]  # rates off the spin: a base to solve
        for m, opts in variants:
            rates = w if _interp.uses_rates(m, opts.get("timing", "linear")) else None
            seg = build_segment(m, t, q, rates, 1, **opts)
            spec = kernel_spec(seg)
            if spec is not None:
                src = _kernels.source(spec[2](), len(spec[1]))
                if src is not None:
                    out.append(src)
    return list(dict.fromkeys(out))


class _BufferSegments:
    """Interval segments of the stream's buffer, built on floats when first asked for.

    Stands in for the buffer's :class:`~attitude_fmu.interpolation.Interpolator`
    (``segment(i)``, with the pi/T flag as ``seg.ambiguous``): interval ``i``
    is :func:`~attitude_fmu.interpolation._segment.build_segment` on the
    samples of the method's window (the registry's), the kernels of the
    Interpolator run on floats, up to the overall sign (``q`` or ``-q``,
    which :meth:`SampleStream.output` makes continuous). Tens of us per
    interval instead of the Interpolator's 0.1-0.6 ms per arriving sample.

    It reads the stream's buffer list, which grows and is pruned in place.
    Segments are cached under the times of their window (first sample, the
    interval's start, last sample): within one buffer's life a time tag
    names one sample, and a window is the buffer's samples between its
    ends, so an interval built before a sample arrived is reused after it
    whenever its window is unchanged.
    """

    __slots__ = ("_cache", "_method", "_opts", "_rates", "_rows", "after", "before")

    def __init__(self, stream, rows):
        self._rows = rows
        m = stream.method
        self._method = "hermite" if m == "polynomial" else m  # degree 3 on 2 samples: the cubic
        self._opts = {"timing": stream.timing} if m == "slerp" else {}
        if m in _BASED:
            self._opts["base"] = stream.base
        self._rates = stream._uses_rates()
        self.before, self.after = _interp.window(self._method)
        self._cache = {}

    def _build(self, rs, j):
        t, q, w = zip(*rs)
        return compiled(build_segment(self._method, t, q, w if self._rates else None, j, **self._opts))

    def _store(self, key, seg):
        cache = self._cache
        if len(cache) > 16:  # drop the intervals the buffer no longer holds
            first = self._rows[0][0]
            for k in [k for k in cache if k[0] < first]:
                del cache[k]
        cache[key] = seg

    def segment(self, i):
        rows = self._rows
        lo = i - self.before if i > self.before else 0
        hi = i + 1 + self.after
        if hi >= len(rows):
            hi = len(rows) - 1
        key = (rows[lo][0], rows[i][0], rows[hi][0])
        seg = self._cache.get(key)
        if seg is None:
            seg = self._build(rows[lo : hi + 1], i - lo)
            self._store(key, seg)
        return seg

    def check_newest(self, row):
        """Build the interval from the newest held sample to ``row`` and check it (ValueError).

        Nothing is held when it fails; when it passes the segment is cached
        for the buffer that ``row`` then extends.
        """
        rs = self._rows[-(self.before + 1) :]
        rs.append(row)
        j = len(rs) - 2
        seg = self._build(rs, j)
        _check_segment(seg, rs[j][0], row[0])
        self._store((rs[0][0], rs[j][0], row[0]), seg)


class _TableSegment:
    """One table segment, held as the table's own arrays (no copy, no per-row objects).

    ``segment(i)`` stands in for an Interpolator over the segment: interval
    ``i`` is built from the rows of its window only, on floats
    (:func:`~attitude_fmu.interpolation._segment.build_segment`, as the
    stream's buffer) or, for the methods without a float builder, by an
    Interpolator on the block of intervals around it and its windows
    (:data:`_TableSegment.BLOCK` intervals): the same fit as on the whole
    segment, each interval depending on its window's samples alone. The last
    few built are kept.
    """

    #: Intervals per Interpolator block (methods without a float interval builder).
    BLOCK = 64

    __slots__ = (
        "_cache",
        "_float",
        "_method",
        "_opts",
        "_stream",
        "after",
        "before",
        "flip",
        "n",
        "q",
        "t",
        "t0",
        "t1",
        "w",
        "w_rows",
    )

    def __init__(self, stream, t, q, w):
        self.t, self.q, self.w_rows = t, q, w
        self.w = w if w is not None and stream._uses_rates() else None  # what the method fits
        self.n = int(t.size)
        self.t0, self.t1 = float(t[0]), float(t[-1])
        self.flip = None
        self._stream = stream
        m = stream.method
        self._float = m != "propagate" and (
            (m == "polynomial" and stream.window == 2 and self.w is not None)
            or (m != "polynomial" and _interp.METHODS[m].build_on_floats)
        )
        self._method = "hermite" if m == "polynomial" else m
        self._opts = {"timing": stream.timing} if m == "slerp" else {}
        if m in _BASED:
            self._opts["base"] = stream.base
        if self._float:
            self.before, self.after = _interp.window(self._method)
        elif m != "propagate":
            self.before, self.after = _interp.window(m, stream.degree, self.w is not None)
        else:
            self.before = self.after = 0
        self._cache = {}

    def set_signs(self, previous):
        """Negate the rows whose dot with the previous row (signed) is < 0; ``previous``: the
        signed last row of the segment before, or None."""
        import numpy as np

        q = self.q
        d = np.einsum("ij,ij->i", q[1:], q[:-1])
        # s_i = s_(i-1) sign(d_i), restarting at +1 where d_i == 0 (no flip there):
        # the parity of the negative dots since the last restart
        c = np.concatenate(([0], np.cumsum(d < 0.0)))
        zero = np.concatenate(([False], d == 0.0))
        restart = zero.copy()
        restart[0] = True
        base = np.maximum.accumulate(np.where(restart, c, 0))
        flip = (c - base) % 2 == 1
        if previous is not None and sum(a * b for a, b in zip(previous, q[0].tolist())) < 0.0:
            flip ^= ~np.logical_or.accumulate(zero)  # the rows up to the first restart
        self.flip = flip if flip.any() else None

    def row(self, i):
        """Row ``i`` as ``(t, q, w)`` floats (``w`` None without rates), sign-continuous."""
        q = tuple(self.q[i].tolist())
        if self.flip is not None and self.flip[i]:
            q = (-q[0], -q[1], -q[2], -q[3])
        w = None if self.w_rows is None else tuple(self.w_rows[i].tolist())
        return float(self.t[i]), q, w

    def index(self, x):
        """First row index whose time is >= ``x`` (bisect_left)."""
        import numpy as np

        return int(np.searchsorted(self.t, x, "left"))

    def segment(self, i):
        seg = self._cache.get(i)
        if seg is not None:
            return seg
        if len(self._cache) > 8:
            self._cache.clear()
        if self._float:
            lo, hi = max(0, i - self.before), min(self.n - 1, i + 1 + self.after)
            t = self.t[lo : hi + 1].tolist()
            q = [tuple(r) for r in self.q[lo : hi + 1].tolist()]
            w = None if self.w is None else [tuple(r) for r in self.w[lo : hi + 1].tolist()]
            seg = compiled(build_segment(self._method, t, q, w, i - lo, **self._opts))
            self._cache[i] = seg
            return seg
        b = i // self.BLOCK
        key = ("block", b)
        itp = self._cache.get(key)
        lo = max(0, b * self.BLOCK - self.before)
        if itp is None:
            hi = min(self.n - 1, (b + 1) * self.BLOCK + self.after)
            sl = slice(lo, hi + 1)
            w = None if self.w is None else self.w[sl]
            itp = self._stream._make_interpolator(None, arrays=(self.t[sl], self.q[sl], w))
            self._cache[key] = itp
        return itp.segment(i - lo)
