"""The variables of ``Attitude.fmu``: names, types, units, start values, descriptions.

Plain data, the one place that names the FMU's variables: the FMU
(``fmu/Attitude.py``) registers them from here, in this order (which fixes
their value references), and the command line, the tooling
(:mod:`attitude_fmu.fmu_tools`) and the tests import the names from here.

Conventions: quaternions ``[x, y, z, w]`` scalar last (``q[4]`` is the
scalar), reference to body; body rates in body axes (rad/s); torque in body
axes (N.m); inertia in body axes (kg.m2); times in s. Angles and rates are
declared with the display units deg and deg/s, so tools that show display
units show degrees; values are always exchanged in rad and rad/s.

Each variable is a dict with the keys ``name``, ``type`` (``"Real"``,
``"Integer"``, ``"Boolean"``, ``"String"``), ``causality`` (``"input"``,
``"output"``, ``"parameter"``), ``start`` (inputs and parameters), ``unit``
(or None), ``quantity`` (or None), ``display_unit`` (or None),
``description`` and ``key`` (where the FMU keeps it: ``("u", slot)`` for
inputs, ``("p", name, index)`` for parameters, ``("y", name, index)`` for
outputs).
"""

from __future__ import annotations

import math

from .interpolation import BASE as _BASE
from .interpolation import METHODS as _METHODS

__all__ = [
    "INPUTS",
    "OUTPUTS",
    "DIAGNOSTICS",
    "PARAMETERS",
    "VARIABLES",
    "UNITS",
    "SAMPLE_Q",
    "SAMPLE_W",
    "SAMPLE_T",
    "TORQUE",
    "Q",
    "W",
    "J",
    "Q0",
    "W0",
    "PARAMETER_DEFAULTS",
    "LIBRARY_NAMES",
]

_QPART = ("x (vector part, 1st)", "y (vector part, 2nd)", "z (vector part, 3rd)", "scalar part")

SAMPLE_Q = tuple(f"sample.q[{i}]" for i in range(1, 5))
SAMPLE_W = tuple(f"sample.w[{i}]" for i in range(1, 4))
SAMPLE_T = "sample.t"
TORQUE = tuple(f"torque[{i}]" for i in range(1, 4))
#: Input names, in the order of the FMU's input slots.
INPUTS = SAMPLE_Q + SAMPLE_W + (SAMPLE_T,) + TORQUE
Q = tuple(f"q[{i}]" for i in range(1, 5))
W = tuple(f"w[{i}]" for i in range(1, 4))
#: The Real outputs (attitude and body rate).
OUTPUTS = Q + W
#: The diagnostic outputs (Boolean and Integer).
DIAGNOSTICS = ("ambiguous", "extrapolating", "samples", "accepted", "rejected")
J = tuple(f"J[{i},{j}]" for i in range(1, 4) for j in range(1, 4))
Q0 = tuple(f"q0[{i}]" for i in range(1, 5))
W0 = tuple(f"w0[{i}]" for i in range(1, 4))

#: Default parameter values (the FMU's start values). ``degree`` is the registry's
#: stream default (the reason it differs from the library's is written there).
PARAMETER_DEFAULTS = {
    "method": "hermite",
    "timing": "linear",
    "base": _BASE,
    "degree": _METHODS["polynomial"].stream_degree,
    "table": "",
    "delay": 0.0,
    "J": (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
    "q0": (0.0, 0.0, 0.0, 1.0),
    "w0": (0.0, 0.0, 0.0),
}

#: Units: name -> (kg, m, s, rad exponents of the SI base units, display units as
#: {name: factor}, with display value = value * factor).
UNITS = {
    "s": ((0, 0, 1, 0), {}),
    "rad": ((0, 0, 0, 1), {"deg": 180.0 / math.pi}),
    "rad/s": ((0, 0, -1, 1), {"deg/s": 180.0 / math.pi}),
    "N.m": ((1, 2, -2, 0), {}),
    "kg.m2": ((1, 2, 0, 0), {}),
}

#: Library argument names (in the library's error messages) -> the FMU variables
#: that carry them, for the FMU's messages.
LIBRARY_NAMES = {
    "inertia": "J[1,1]..J[3,3]",
    "q0": "q0[1..4]",
    "w0": "w0[1..3]",
    "method": "method",
    "timing": "timing",
    "base": "base",
    "degree": "degree",
    "delay": "delay",
    "table": "table",
    "start_time": "the start time",
}


def _var(name, type_, causality, key, description, start=None, unit=None, quantity=None, display_unit=None):
    return {
        "name": name,
        "type": type_,
        "causality": causality,
        "key": key,
        "description": description,
        "start": start,
        "unit": unit,
        "quantity": quantity,
        "display_unit": display_unit,
    }


def _variables():
    out = []
    for i, n in enumerate(SAMPLE_Q):
        out.append(
            _var(
                n,
                "Real",
                "input",
                ("u", i),
                f"Sample attitude quaternion, {_QPART[i]}; reference to body, scalar "
                f"last (normalized if not unit)",
                start=1.0 if i == 3 else 0.0,
            )
        )
    for i, n in enumerate(SAMPLE_W):
        out.append(
            _var(
                n,
                "Real",
                "input",
                ("u", 4 + i),
                f"Sample body rate, body axis {i + 1}",
                start=0.0,
                unit="rad/s",
                quantity="AngularVelocity",
                display_unit="deg/s",
            )
        )
    out.append(
        _var(
            SAMPLE_T,
            "Real",
            "input",
            ("u", 7),
            "Time tag of the sample; a new sample is taken whenever it is set to a "
            "finite value newer than the last (NaN, the start value: no sample)",
            start=math.nan,
            unit="s",
            quantity="Time",
        )
    )
    for i, n in enumerate(TORQUE):
        out.append(
            _var(
                n,
                "Real",
                "input",
                ("u", 8 + i),
                f"External torque on the body, body axis {i + 1}",
                start=0.0,
                unit="N.m",
                quantity="Torque",
            )
        )
    d = PARAMETER_DEFAULTS
    out.append(
        _var(
            "method",
            "String",
            "parameter",
            ("p", "method", None),
            "Interpolation method, one of: {methods}",
            start=d["method"],
        )
    )
    out.append(
        _var(
            "timing",
            "String",
            "parameter",
            ("p", "timing", None),
            "Time function of slerp, one of: {timings}",
            start=d["timing"],
        )
    )
    out.append(
        _var(
            "base",
            "String",
            "parameter",
            ("p", "base", None),
            "Base motion of hermite and polynomial with rates, one of: {bases}",
            start=d["base"],
        )
    )
    out.append(
        _var(
            "degree",
            "Integer",
            "parameter",
            ("p", "degree", None),
            "Polynomial degree (method polynomial)",
            start=d["degree"],
        )
    )
    for k, n in enumerate(J):
        out.append(
            _var(
                n,
                "Real",
                "parameter",
                ("p", "J", k),
                f"Inertia tensor in body axes, row {k // 3 + 1}, column {k % 3 + 1} "
                f"(symmetric positive definite)",
                start=d["J"][k],
                unit="kg.m2",
                quantity="MomentOfInertia",
            )
        )
    for i, n in enumerate(Q0):
        out.append(
            _var(
                n,
                "Real",
                "parameter",
                ("p", "q0", i),
                f"Initial attitude before any sample, {_QPART[i]}",
                start=d["q0"][i],
            )
        )
    for i, n in enumerate(W0):
        out.append(
            _var(
                n,
                "Real",
                "parameter",
                ("p", "w0", i),
                f"Initial body rate before any sample, body axis {i + 1}",
                start=d["w0"][i],
                unit="rad/s",
                quantity="AngularVelocity",
                display_unit="deg/s",
            )
        )
    out.append(
        _var(
            "table",
            "String",
            "parameter",
            ("p", "table", None),
            "Path of a CSV or CCSDS AEM attitude table used before the streamed samples (empty: none)",
            start=d["table"],
        )
    )
    out.append(
        _var(
            "delay",
            "Real",
            "parameter",
            ("p", "delay", None),
            "Output delay: the output at t is the attitude at t - delay",
            start=d["delay"],
            unit="s",
            quantity="Time",
        )
    )
    for i, n in enumerate(Q):
        out.append(
            _var(
                n,
                "Real",
                "output",
                ("y", "q", i),
                f"Attitude quaternion, {_QPART[i]}; reference to body, scalar last, sign-continuous",
            )
        )
    for i, n in enumerate(W):
        out.append(
            _var(
                n,
                "Real",
                "output",
                ("y", "w", i),
                f"Body rate, body axis {i + 1} (exact derivative of q)",
                unit="rad/s",
                quantity="AngularVelocity",
                display_unit="deg/s",
            )
        )
    out.append(
        _var(
            "ambiguous",
            "Boolean",
            "output",
            ("y", "ambiguous", None),
            "The interval being interpolated may rotate faster than pi per sample "
            "interval (positions alone cannot tell)",
        )
    )
    out.append(
        _var(
            "extrapolating",
            "Boolean",
            "output",
            ("y", "extrapolating", None),
            "The output is propagated past the newest sample (or no sample is held yet)",
        )
    )
    out.append(
        _var(
            "samples",
            "Integer",
            "output",
            ("y", "samples", None),
            "Number of samples held in memory (table rows plus the streamed window)",
        )
    )
    out.append(
        _var(
            "accepted",
            "Integer",
            "output",
            ("y", "accepted", None),
            "Number of samples accepted since initialization (table rows plus streamed samples taken)",
        )
    )
    out.append(
        _var(
            "rejected",
            "Integer",
            "output",
            ("y", "rejected", None),
            "Number of streamed samples rejected since initialization, each logged "
            "with its reason (older time tag, NaN/inf, zero quaternion, rate too high, "
            "interpolation not finite)",
        )
    )
    return tuple(out)


#: Every variable, in the order the FMU registers them (value reference = position).
VARIABLES = _variables()
#: Parameter names.
PARAMETERS = tuple(v["name"] for v in VARIABLES if v["causality"] == "parameter")
