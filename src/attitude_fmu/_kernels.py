"""Fused C kernels traced from the formulas: the third backend of :mod:`attitude_fmu._ops`.

The batch evaluators run a formula written once on *components*
(:mod:`attitude_fmu._ops`) over numpy arrays: one numpy pass per operation,
~150 passes per query for a Hermite interval, each reading and writing memory.
This module runs the same formula once more, on :class:`Sym` components that
record every operation instead of performing it (a trace: a straight-line
program with common subexpressions merged), prints that program as one C
loop over the queries (the gather of each query's interval data included,
outputs written C-ordered), compiles it with the system C compiler and calls
it through :mod:`ctypes`. No formula is written here: what the kernel
computes is what the formula computes, operation for operation, in IEEE
double precision (``-ffp-contract=off``: no fused multiply-add, so results
equal the numpy path's to the last bit except where the libm's ``sin``/``cos``
differ from the numpy path's tangent form, a few ulps).

A kernel is compiled once per formula and structure (e.g. the polynomial
degree) and cached on disk (``$XDG_CACHE_HOME/attitude_fmu`` or
``~/.cache/attitude_fmu``, by the hash of its source), so later processes
load it in ~1 ms. Where no C compiler works, or with the environment
variable ``ATTITUDE_FMU_NO_CC=1``, :func:`kernel` returns None and the
callers keep the numpy path: results are the same to rounding either way.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import platform
import shlex
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import threading
import warnings

import numpy as np

from ._ops import FloatOps

__all__ = ["Sym", "SymOps", "Untraceable", "kernel", "available"]


class Untraceable(Exception):
    """The formula asked for something a kernel cannot do (a user callable, a data-dependent branch)."""


class _Trace:
    """The program being recorded: nodes ``(op, args)`` with common subexpressions merged."""

    def __init__(self):
        self.nodes = []
        self._index = {}

    def node(self, op, *args):
        key = (op, *args)
        k = self._index.get(key)
        if k is None:
            k = len(self.nodes)
            self.nodes.append(key)
            self._index[key] = k
        return Sym(self, k)


def _arg(tr, x):
    """A node index for ``x`` (a Sym of this trace, or a Python number as a constant)."""
    if isinstance(x, Sym):
        if x.tr is not tr:
            raise Untraceable("components of two traces mixed")
        return x.k
    if isinstance(x, (bool, np.bool_)):
        return tr.node("const", float(bool(x))).k
    if isinstance(x, (int, float, np.floating, np.integer)):
        return tr.node("const", float(x)).k
    raise Untraceable(f"a {type(x).__name__} in a traced formula")


class Sym:
    """A traced component: arithmetic records a node instead of computing."""

    __slots__ = ("k", "tr")
    __array_ufunc__ = None  # numpy scalars defer to Sym's reflected operators

    def __init__(self, tr, k):
        self.tr, self.k = tr, k

    def _bin(self, op, other, swap=False):
        a, b = self.k, _arg(self.tr, other)
        return self.tr.node(op, b, a) if swap else self.tr.node(op, a, b)

    def __add__(self, o):
        return self._bin("+", o)

    def __radd__(self, o):
        return self._bin("+", o, True)

    def __sub__(self, o):
        return self._bin("-", o)

    def __rsub__(self, o):
        return self._bin("-", o, True)

    def __mul__(self, o):
        return self._bin("*", o)

    def __rmul__(self, o):
        return self._bin("*", o, True)

    def __truediv__(self, o):
        return self._bin("/", o)

    def __rtruediv__(self, o):
        return self._bin("/", o, True)

    def __neg__(self):
        return self.tr.node("neg", self.k)

    def __pos__(self):
        return self

    def __abs__(self):
        return self.tr.node("fabs", self.k)

    def __lt__(self, o):
        return self._bin("<", o)

    def __le__(self, o):
        return self._bin("<=", o)

    def __gt__(self, o):
        return self._bin(">", o)

    def __ge__(self, o):
        return self._bin(">=", o)

    def __and__(self, o):
        return self._bin("&&", o)

    __rand__ = __and__

    def __or__(self, o):
        return self._bin("||", o)

    __ror__ = __or__

    def __invert__(self):
        return self.tr.node("!", self.k)

    def __bool__(self):
        raise Untraceable("a branch on a traced value")

    __hash__ = None  # type: ignore[assignment]


def _tr(*xs):
    for x in xs:
        if isinstance(x, Sym):
            return x.tr
    return None


def _unary(name, fn):
    def f(x):
        tr = _tr(x)
        return fn(x) if tr is None else tr.node(name, x.k)

    f.__name__ = name
    return staticmethod(f)


class SymOps:
    """The primitives of :mod:`attitude_fmu._ops` on traced components.

    The layout of polynomial rows is that of :class:`~attitude_fmu._ops.FloatOps`
    (a sequence of rows of components, ascending powers).
    """

    sqrt = _unary("sqrt", math.sqrt)
    sin = _unary("sin", math.sin)
    cos = _unary("cos", math.cos)
    fabs = _unary("fabs", abs)

    @staticmethod
    def atan2(y, x):
        tr = _tr(y, x)
        if tr is None:
            return math.atan2(y, x)
        return tr.node("atan2", _arg(tr, y), _arg(tr, x))

    @staticmethod
    def cos_sin(a):
        return SymOps.cos(a), SymOps.sin(a)

    @staticmethod
    def select(c, a, b):
        tr = _tr(c, a, b)
        if tr is None:
            return a if c else b
        return tr.node("?", _arg(tr, c), _arg(tr, a), _arg(tr, b))

    @staticmethod
    def maximum(a, b):
        return SymOps.select(a >= b, a, b)

    @staticmethod
    def any(c):
        raise Untraceable("ops.any on a traced value")

    @staticmethod
    def value(f, u):
        raise Untraceable("a user callable")

    @staticmethod
    def rows(G, start, n, c):
        """Rows ``n`` x ``c`` of the components ``G[start:]`` (the horner layout)."""
        return [tuple(G[start + i * c : start + (i + 1) * c]) for i in range(n)]

    # the float path's Horner sums, which are plain arithmetic on rows of components
    horner = staticmethod(FloatOps.horner)
    horner_d = staticmethod(FloatOps.horner_d)


# ---- printing a trace as C

_C_BIN = {"+", "-", "*", "/", "<", "<=", ">", ">=", "&&", "||"}
_C_FUN = {"sqrt", "sin", "cos", "fabs", "atan2"}


def _literal(x):
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    return repr(x)


def _c_source(tr, n_rows, outputs):
    """C source of the loop: ``outputs`` (q0..q3, w0..w2 node indices) from the table's rows and ``tq``.

    The table is read interval-major (``G[j * n_rows + r]``, the transpose of the
    forms' (rows, intervals) layout): a query's interval data are a few adjacent
    cache lines, which keeps the kernel fast when the intervals do not fit the caches.
    """
    live = set()
    stack = list(outputs)
    while stack:
        k = stack.pop()
        if k in live:
            continue
        live.add(k)
        op, *args = tr.nodes[k]
        if op not in ("const", "in"):
            stack.extend(args)
    body = []
    for k in sorted(live):
        op, *a = tr.nodes[k]
        if op == "const":
            e = _literal(a[0])
        elif op == "in":
            e = "tq" if a[0] < 0 else f"G[j * {n_rows} + {a[0]}]"
        elif op in _C_BIN:
            e = f"v{a[0]} {op} v{a[1]}"
        elif op == "neg":
            e = f"-v{a[0]}"
        elif op == "!":
            e = f"!v{a[0]}"
        elif op == "?":
            e = f"v{a[0]} ? v{a[1]} : v{a[2]}"
        elif op in _C_FUN:
            e = f"{op}({', '.join(f'v{x}' for x in a)})"
        else:  # pragma: no cover - every op SymOps records is printed above
            raise Untraceable(op)
        body.append(f"        const double v{k} = {e};")
    stores = [f"        Q[4 * m + {i}] = v{k};" for i, k in enumerate(outputs[:4])]
    stores += [f"        W[3 * m + {i}] = v{k};" for i, k in enumerate(outputs[4:])]
    return "\n".join(
        [
            "/* generated by attitude_fmu._kernels from a traced formula: do not edit */",
            "#include <math.h>",
            "#include <stdint.h>",
            f"/* {n_rows} table rows */",
            "void kernel(const double *G, int64_t K, const int64_t *idx, const double *TQ,",
            "            int64_t M, double *Q, double *W)",
            "{",
            "    for (int64_t m = 0; m < M; ++m) {",
            "        const int64_t j = idx[m];",
            "        const double tq = TQ[m];",
            *body,
            *stores,
            "    }",
            "}",
            "",
        ]
    )


# ---- compiling and loading

_LOCK = threading.Lock()
_LOADED: dict[str, object] = {}
_BROKEN = False  # the compiler failed once in this process: do not try again

_ARGTYPES = [
    ctypes.c_void_p,
    ctypes.c_int64,
    ctypes.c_void_p,
    ctypes.c_void_p,
    ctypes.c_int64,
    ctypes.c_void_p,
    ctypes.c_void_p,
]


def _cache_dir():
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    tag = f"kernels-{sys.implementation.cache_tag}-{sys.platform}-{platform.machine()}"
    return os.path.join(base, "attitude_fmu", tag)


def _compiler():
    """The C compiler's command (``$CC``, else the one Python was built with, else ``cc``/``gcc``)
    as a list, or None."""
    cmd = shlex.split(os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc")
    exe = shutil.which(cmd[0]) if cmd else None
    if exe is None:
        exe, cmd = shutil.which("cc") or shutil.which("gcc"), []
        if exe is None:
            return None
    return [exe, *cmd[1:]]


def available():
    """Whether kernels can be used here (a C compiler, and not ``ATTITUDE_FMU_NO_CC``)."""
    return not _BROKEN and not os.environ.get("ATTITUDE_FMU_NO_CC") and _compiler() is not None


def _load(src):
    global _BROKEN
    key = hashlib.sha256(src.encode()).hexdigest()[:24]
    with _LOCK:
        fn = _LOADED.get(key)
        if fn is not None:
            return fn
        d = _cache_dir()
        so = os.path.join(d, f"k{key}.so")
        if not os.path.exists(so):
            cc = _compiler()
            if cc is None:
                return None
            os.makedirs(d, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=d) as tmp:
                c = os.path.join(tmp, "k.c")
                out = os.path.join(tmp, "k.so")
                with open(c, "w") as f:
                    f.write(src)
                cmd = [*cc, "-O2", "-shared", "-fPIC", "-ffp-contract=off", "-fno-math-errno"]
                r = subprocess.run([*cmd, "-o", out, c, "-lm"], capture_output=True, text=True)
                if r.returncode != 0:
                    _BROKEN = True
                    warnings.warn(
                        f"attitude_fmu: the C compiler {' '.join(cc)} failed on a kernel "
                        f"({r.stderr.strip()[:300]}); batch evaluation stays on numpy "
                        "(the same results, about half the speed). Set ATTITUDE_FMU_NO_CC=1 "
                        "to skip the attempt.",
                        RuntimeWarning,
                        stacklevel=4,
                    )
                    return None
                os.replace(out, so)  # atomic: a concurrent process sees all of it or none
        lib = ctypes.CDLL(so)
        fn = lib.kernel
        fn.argtypes = _ARGTYPES
        fn.restype = None
        _LOADED[key] = fn
        return fn


class Kernel:
    """A compiled formula: ``k(GT, idx, tq, q_out, w_out)`` fills the outputs of every query.

    ``GT``: the form's table interval-major, shape (intervals, rows), C-contiguous.
    """

    def __init__(self, fn, n_rows, src):
        self._fn, self.n_rows, self.source = fn, n_rows, src

    def __call__(self, GT, idx, tq, q_out, w_out):
        assert GT.dtype == np.float64 and GT.flags.c_contiguous and GT.shape[1] == self.n_rows
        idx = np.ascontiguousarray(idx, dtype=np.int64)
        tq = np.ascontiguousarray(tq, dtype=np.float64)
        assert q_out.flags.c_contiguous and w_out.flags.c_contiguous
        self._fn(
            GT.ctypes.data,
            GT.shape[0],
            idx.ctypes.data,
            tq.ctypes.data,
            tq.size,
            q_out.ctypes.data,
            w_out.ctypes.data,
        )


def kernel(formula, n_rows):
    """The compiled kernel of ``formula(G, tq, ops) -> (q, rq, w, rw)`` over a table of ``n_rows``.

    ``formula`` is called once with :class:`SymOps` and traced components (the
    table's rows and the query time); the kernel computes, per query,
    ``q * rq`` and ``w * rw`` into C-ordered (M, 4) and (M, 3) outputs. None
    when kernels are unavailable or the formula cannot be traced.
    """
    if not available():
        return None
    tr = _Trace()
    G = [tr.node("in", r) for r in range(n_rows)]
    tq = tr.node("in", -1)
    try:
        q, rq, w, rw = formula(G, tq, SymOps)
        outs = [_arg(tr, c if isinstance(rq, float) and rq == 1.0 else c * rq) for c in q]
        outs += [_arg(tr, c if isinstance(rw, float) and rw == 1.0 else c * rw) for c in w]
    except Untraceable:
        return None
    src = _c_source(tr, n_rows, outs)
    try:
        fn = _load(src)
    except OSError:  # no writable cache, a library that does not load: numpy it is
        global _BROKEN
        _BROKEN = True
        return None
    return None if fn is None else Kernel(fn, n_rows, src)
