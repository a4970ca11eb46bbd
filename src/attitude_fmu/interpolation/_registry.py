"""The method registry: names, what each needs, and the checks every path shares."""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

#: The bases of the rate-using methods (hermite, polynomial with rates): the
#: motion the polynomial is fitted around. ``"verbatim"``: none (the design's
#: polynomial in the components, SPICE's); ``"mean_rate"``: the constant
#: rotation joining the samples (Orekit's); ``"two_sided"``:
#: ``exp(a t/2) q_i exp(b t/2)`` with a constant reference rate ``a`` and body
#: rate ``b`` fitted to both samples and rates (exact for constant spin and
#: torque-free axisymmetric coning), the mean rotation where the rates refute
#: it; ``"auto"``: verbatim below :data:`MEAN_RATE_AUTO_ANGLE` per interval,
#: the mean rotation above (the former default). Without rates
#: ``"two_sided"`` cannot be solved and means ``"verbatim"``.
BASES = ("verbatim", "mean_rate", "two_sided", "auto")

#: Default base of the rate-using methods, on every path (batch, segment,
#: stream and FMU); docs/accuracy.md has the measurements.
BASE = "two_sided"

#: Former default of ``mean_rate`` (the alias of ``base``), kept for callers that read it:
#: ``"auto"`` removes the mean rotation only on intervals that turn by more
#: than :data:`MEAN_RATE_AUTO_ANGLE`, and keeps the design's verbatim
#: polynomial (SPICE's) elsewhere, where it was measured more accurate on
#: coning motion. See docs/interpolation.md for the measurements.
MEAN_RATE = "auto"

#: ``mean_rate="auto"`` switches to the mean-rotation form above this
#: rotation per interval (rad): a polynomial in the components can no longer
#: follow more than a full turn between two samples.
MEAN_RATE_AUTO_ANGLE = 2.0 * math.pi

#: Largest accepted rotation per sample interval from the rates, |w| T (rad).
#: Beyond it the angle has lost its fractional turns to rounding (and such a
#: rate is a units bug, not a motion); a ValueError names `w`.
MAX_ANGLE_PER_STEP = 1e8

#: Shortest accepted sample interval (s): below it a rotation over the
#: interval overflows ``phi / T`` (the subnormal range).
MIN_INTERVAL = 1e-300


class MethodSpec(NamedTuple):
    """What every caller needs to know about a method (read by the stream, the FMU, the CLI, tests).

    Attributes
    ----------
    needs_rates : bool
        Refuses ``w=None`` (slerp needs them only with ``timing="rates"``).
    uses_rates : bool
        Fits the rates when given (besides taking the branch from them, which
        every method does).
    before, after : int
        Samples before the interval's first sample and after its last that
        the interval depends on (``propagate``: ``after = -1``, interval i
        depends on sample i alone). ``polynomial``: see :func:`window`.
    continuity : int
        ``k`` of C^k of the attitude (-1: jumps at samples).
    order : int
        Convergence order of the attitude error in the sample interval (0: not
        an interpolation).
    degree : int or None
        Default ``degree`` of the library (:class:`Interpolator`).
    stream_degree : int or None
        Default ``degree`` of the FMU and :class:`~attitude_fmu.stream.SampleStream`
        where it differs from ``degree``, and why below.
    build_on_floats : bool
        The per-step path builds its intervals on floats from the window's
        samples (else it builds an Interpolator on the window per sample).
    description : str
    batch : str
        ``"module:function"`` (in this package) building the method over every
        interval, on arrays: ``f(method, itp, Qc, phi, options) -> form`` with
        ``form.formula(G, tq, ops)`` over its table ``form._G`` (or
        ``form.evaluate(idx, tq, q_out, w_out)``) and ``form.segment(i)`` (and
        ``form.chain`` where it re-chains the sample signs); ``options`` holds
        ``timing``, ``degree`` and ``window``. The :class:`Interpolator`
        calls it.
    segment : str or None
        ``"module:function"`` building one interval on Python floats from the
        window's sign chain: ``f(method, t, qs, phis, w, i, j, options) -> seg``
        (``qs``, ``phis`` the window's chained samples and rotations, interval
        ``i`` at ``j``); :func:`._segment.build_segment` (the FMU's path) calls
        it. None: no float builder.
    interval : str or None
        For a method of the form on two samples: ``"module:function"`` of its
        interval builder ``(qa, qb, phi, T, wa, wb, opts, ops) -> (A, phi, p,
        timing, normalize)``, which ``._intervals.form_batch`` and
        ``._intervals.form_segment`` run.
    """

    needs_rates: bool
    uses_rates: bool
    before: int
    after: int
    continuity: int
    order: int
    degree: int | None
    stream_degree: int | None
    build_on_floats: bool
    description: str
    batch: str = ""
    segment: str | None = None
    interval: str | None = None


#: Why the FMU's polynomial defaults to degree 3 where the library's is 7: the
#: FMU takes a sample within its step budget (1.5x a pass-through) only when
#: the interval is built on floats, which degree 3 with rates is (the hermite
#: cubic, ~20 us); degree 5 and up fit a window with numpy on every sample
#: (0.1-0.6 ms). Offline, degree 7 is SPICE CK type 5's usual choice.

#: Every interpolation method, by name.
METHODS = {
    "linear": MethodSpec(
        False,
        False,
        0,
        0,
        0,
        2,
        None,
        None,
        True,
        "element-wise linear in the components, normalized (C0, order 2)",
        "._intervals:form_batch",
        "._intervals:form_segment",
        "._intervals:linear",
    ),
    "slerp": MethodSpec(
        False,
        False,
        0,
        0,
        0,
        2,
        None,
        None,
        True,
        "rotation about the eigen-axis with a time function f (C0; smoothed with timing='rates')",
        "._intervals:form_batch",
        "._intervals:form_segment",
        "._intervals:slerp",
    ),
    "hermite": MethodSpec(
        True,
        True,
        0,
        0,
        1,
        4,
        3,
        None,
        True,
        "cubic per component from q and q' at both ends (C1, order 4)",
        "._intervals:hermite_batch",
        "._intervals:hermite_segment",
        "._intervals:hermite",
    ),
    "polynomial": MethodSpec(
        False,
        True,
        -1,
        -1,
        1,
        8,
        7,
        3,
        False,
        "Hermite (with w) or Lagrange (without) over a sliding window, or least squares",
        "._intervals:polynomial_batch",
        "._intervals:polynomial_segment",
    ),
    "squad": MethodSpec(
        False,
        False,
        1,
        1,
        1,
        2,
        None,
        None,
        True,
        "Shoemake's spherical quadrangle, from positions (C1)",
        "._squad:build_batch",
        "._squad:build_segment",
    ),
    "propagate": MethodSpec(
        True,
        True,
        0,
        -1,
        -1,
        0,
        None,
        None,
        False,
        "rigid-body dynamics integrated from each sample (needs inertia)",
        "._extrapolate:build_batch",
    ),
}


_BUILDERS: dict[tuple[str, str], Callable[..., Any]] = {}


def _builder_modules():
    """Import the modules the entries name: here as import statements, which the FMU's bundler
    (``fmu_tools``, it follows imports) sees. A new method's module joins this line; a test
    checks that every module an entry names is on it."""
    from . import _extrapolate, _intervals, _squad  # noqa: F401


def builder(method, kind):
    """The function a method's entry names for ``kind`` (``"batch"``, ``"segment"``, ``"interval"``).

    Imported on first use (the registry itself imports no method module);
    None where the entry names none.
    """
    key = (method, kind)
    f = _BUILDERS.get(key)
    if f is None:
        path = getattr(METHODS[method], kind)
        if not path:
            return None
        _builder_modules()
        module, _, name = path.partition(":")
        f = _BUILDERS[key] = getattr(importlib.import_module(module, __package__), name)
    return f


def window(method, degree=None, rates=True):
    """``(before, after)``: samples an interval depends on before its first and after its last sample.

    ``polynomial`` (``degree`` default :attr:`MethodSpec.degree`): a window of
    ``(degree+1)/2`` samples with rates, ``degree+1`` without, centred like
    SPICE CK type 5 (``m // 2`` at or before the interval's first sample).
    """
    spec = METHODS[method]
    if method != "polynomial":
        return spec.before, spec.after
    d = spec.degree if degree is None else int(degree)
    m = max(2, (d + 1) // 2 if rates else d + 1)
    return m // 2 - 1, m - m // 2 - 1


#: The default method with rates and without: hermite (C1, exact for constant
#: spin and coning with its two-sided base) where the samples have rates;
#: slerp (exact for constant spin, needs nothing but positions) where they
#: have none. Read by the Interpolator, the segmented tables and the CLI.
DEFAULT_METHOD = {True: "hermite", False: "slerp"}


def default_method(rates):
    """The method used when none is named: :data:`DEFAULT_METHOD` for samples with ``rates`` or not."""
    return DEFAULT_METHOD[bool(rates)]


def needs_rates(method, timing="linear"):
    """Whether ``method`` (with slerp's ``timing``) refuses to run without rates."""
    slerp_rates = method == "slerp" and isinstance(timing, str) and timing == "rates"
    return METHODS[method].needs_rates or slerp_rates


def uses_rates(method, timing="linear"):
    """Whether ``method`` fits the sample rates when given (besides their branches)."""
    return METHODS[method].uses_rates or needs_rates(method, timing)


def _check_turns(w, t):
    """Refuse rates that turn more than :data:`MAX_ANGLE_PER_STEP` over an interval."""
    wn = np.sqrt(np.einsum("ij,ij->i", w, w))
    T = np.diff(t)
    turn = np.maximum(wn[:-1], wn[1:]) * T
    if turn.size and not np.max(turn) <= MAX_ANGLE_PER_STEP:
        i = int(np.argmax(np.where(np.isfinite(turn), turn, np.inf)))
        raise ValueError(_turn_message(turn[i], i, t[i], t[i + 1]))


def check_turn(wa, wb, t0, t1, i):
    """:func:`_check_turns` for one interval ``i`` on floats."""
    turn = max(
        math.sqrt(wa[0] * wa[0] + wa[1] * wa[1] + wa[2] * wa[2]),
        math.sqrt(wb[0] * wb[0] + wb[1] * wb[1] + wb[2] * wb[2]),
    ) * (t1 - t0)
    if not turn <= MAX_ANGLE_PER_STEP:
        raise ValueError(_turn_message(turn, i, t0, t1))


def _turn_message(turn, i, t0, t1):
    return (
        f"`w` turns by |w| T = {turn:.3g} rad over interval {i} (t = {t0!r} .. {t1!r}); "
        f"more than {MAX_ANGLE_PER_STEP:g} rad per sample interval is not a usable rate "
        "(wrong units?)."
    )


def _check_method(method):
    if not isinstance(method, str) or method not in METHODS:
        raise ValueError(f"Unknown `method` {method!r}; valid methods are: {', '.join(METHODS)}.")
    return method


def _check_intervals(T, t, name="t"):
    """Refuse sample intervals so short that a rotation over them overflows the rate."""
    if T.size and not np.min(T) >= MIN_INTERVAL:
        i = int(np.argmin(T))
        raise ValueError(
            f"`{name}` has an interval of {float(T[i])!r} s "
            f"(t = {float(t[i])!r} .. {float(t[i + 1])!r}); "
            f"intervals shorter than {MIN_INTERVAL:g} s overflow the rates."
        )


def _check_base(base, mean_rate=None):
    """The base name from ``base`` and its alias ``mean_rate`` (True, False, "auto")."""
    alias = None
    if mean_rate is not None:
        auto = isinstance(mean_rate, str) and mean_rate == "auto"
        if not (auto or isinstance(mean_rate, (bool, np.bool_))):
            raise ValueError(f"`mean_rate` must be True, False or 'auto'; got {mean_rate!r}.")
        alias = "auto" if isinstance(mean_rate, str) else ("mean_rate" if mean_rate else "verbatim")
    if base is None:
        return BASE if alias is None else alias
    if not isinstance(base, str) or base not in BASES:
        raise ValueError(f"Unknown `base` {base!r}; valid bases are: {', '.join(BASES)}.")
    if alias is not None and alias != base:
        raise ValueError(f"`mean_rate={mean_rate!r}` (base {alias!r}) contradicts `base={base!r}`; give one.")
    return base
