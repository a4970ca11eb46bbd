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

Each library has a second entry point, ``one``: the same body for one query
of one interval (:func:`one`, :func:`evaluator`), which the stream calls at
every step instead of evaluating its float segment. The FMU ships those
kernels compiled (:func:`prebuild` into :data:`PREBUILT`) and, through
:func:`use_prebuilt_only`, never compiles.
"""

from __future__ import annotations

import array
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

__all__ = ["Sym", "SymOps", "Untraceable", "available", "evaluator", "kernel", "one", "prebuild", "source"]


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
    """C source of the two entry points computing ``outputs`` (q0..q3, w0..w2 node indices).

    ``kernel``: the loop over M queries, each reading its interval's rows of the
    table interval-major (``G[j * n_rows + r]``, the transpose of the forms'
    (rows, intervals) layout: a query's interval data are a few adjacent cache
    lines, which keeps the loop fast when the intervals do not fit the caches)
    and writing C-ordered (M, 4) and (M, 3) outputs. ``one``: one query from
    one interval's column ``g`` (the per-step path of the stream), the 7
    outputs into ``out``. Both run the same straight-line body.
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

    def body(row):
        lines = []
        for k in sorted(live):
            op, *a = tr.nodes[k]
            if op == "const":
                e = _literal(a[0])
            elif op == "in":
                e = "tq" if a[0] < 0 else row(a[0])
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
            lines.append(f"        const double v{k} = {e};")
        return lines

    stores = [f"        Q[4 * m + {i}] = v{k};" for i, k in enumerate(outputs[:4])]
    stores += [f"        W[3 * m + {i}] = v{k};" for i, k in enumerate(outputs[4:])]
    return "\n".join(
        [
            "/* generated by attitude_fmu._kernels from a traced formula: do not edit */",
            "#include <math.h>",
            "#include <stdint.h>",
            f"/* {n_rows} table rows */",
            _LOCATE,
            "void kernel(const double *G, int64_t K, const int64_t *idx, const double *TQ,",
            "            int64_t M, double *Q, double *W, const double *T, double inv_step)",
            "{",
            "    int64_t j = 0;",
            "    for (int64_t m = 0; m < M; ++m) {",
            "        const double tq = TQ[m];",
            "        j = idx ? idx[m] : locate(T, K, tq, j, inv_step);",
            *body(lambda r: f"G[j * {n_rows} + {r}]"),
            *stores,
            "    }",
            "}",
            "",
            "void one(const double *g, double tq, double *out)",
            "{",
            "    {",
            *body(lambda r: f"g[{r}]"),
            *[f"        out[{i}] = v{k};" for i, k in enumerate(outputs)],
            "    }",
            "}",
            "",
        ]
    )


#: The interval of a query time in C: ``i`` with ``T[i] <= x < T[i+1]`` (the
#: last interval for ``x = T[K]``; queries are within ``[T[0], T[K]]``), what
#: ``Interpolator._locate`` gives: the interval of the query before first (O(1) for
#: sorted queries), then the uniform grid's guess (``inv_step > 0``), then bisection.
_LOCATE = """static int64_t locate(const double *T, int64_t K, double x, int64_t j, double inv_step)
{
    if (T[j] <= x && (x < T[j + 1] || (j == K - 1 && x <= T[K])))
        return j;
    if (inv_step > 0.0) {
        int64_t g = (int64_t)((x - T[0]) * inv_step);
        if (g > K - 1) g = K - 1;
        if (g < 0) g = 0;
        if (T[g] > x && g > 0) --g;
        else if (g < K - 1 && T[g + 1] <= x) ++g;
        if (T[g] <= x && (x < T[g + 1] || g == K - 1))
            return g;
    }
    int64_t lo = 0, hi = K; /* T[lo] <= x, and x < T[hi] or hi = K */
    while (hi - lo > 1) {
        const int64_t mid = lo + (hi - lo) / 2;
        if (T[mid] <= x) lo = mid; else hi = mid;
    }
    return lo;
}
"""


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
    ctypes.c_void_p,
    ctypes.c_double,
]


def _tag():
    return f"kernels-{sys.implementation.cache_tag}-{sys.platform}-{platform.machine()}"


def _platform():
    # a kernel calls libm only: any Python of the platform loads it
    return f"{sys.platform}-{platform.machine()}"


def _cache_dir():
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "attitude_fmu", _tag())


#: Kernels compiled ahead of time, beside this module (the FMU ships its
#: kernels there: :func:`prebuild`); looked up before the cache.
PREBUILT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_prebuilt")

#: Whether a kernel missing from :data:`PREBUILT` and the cache is compiled
#: (:func:`use_prebuilt_only` turns it off: the FMU never runs a compiler).
_COMPILE = True


def use_prebuilt_only():
    """Use the kernels of :data:`PREBUILT` only: never compile, never touch the cache.

    The FMU calls it on its own copy of the library: it runs its shipped kernels
    where they load and the float or numpy path elsewhere, and starts no
    compiler and writes no file in the host's process.
    """
    global _COMPILE
    _COMPILE = False
    # loaded now: a host may delete the folder they are in (fmpy removes its extraction
    # folder after a run) while this module, shared by later instances, lives on
    d = os.path.join(PREBUILT, _platform())
    names = sorted(os.listdir(d)) if os.path.isdir(d) else []
    with _LOCK:
        for name in names:
            key, ext = os.path.splitext(name)
            if ext == ".so" and key not in _LOADED:
                try:
                    _LOADED[key] = _open(os.path.join(d, name))
                except OSError:  # another platform's, a damaged file: that kernel is not used
                    pass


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
    """Whether kernels can be used here: not ``ATTITUDE_FMU_NO_CC``, and a C compiler or
    (after :func:`use_prebuilt_only`) a directory of prebuilt kernels for this platform."""
    if _BROKEN or os.environ.get("ATTITUDE_FMU_NO_CC"):
        return False
    if not _COMPILE:
        return bool(_LOADED) or os.path.isdir(os.path.join(PREBUILT, _platform()))
    return _compiler() is not None


def _key(src):
    return "k" + hashlib.sha256(src.encode()).hexdigest()[:24]


def _compile(src, so, cc):
    """Compile ``src`` into the shared library ``so`` (atomically); None, or what ``cc`` said
    when it failed."""
    d = os.path.dirname(so)
    os.makedirs(d, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=d) as tmp:
        c = os.path.join(tmp, "k.c")
        out = os.path.join(tmp, "k.so")
        with open(c, "w") as f:
            f.write(src)
        cmd = [*cc, "-O2", "-shared", "-fPIC", "-ffp-contract=off", "-fno-math-errno"]
        r = subprocess.run([*cmd, "-o", out, c, "-lm"], capture_output=True, text=True)
        if r.returncode != 0:
            return r.stderr.strip()[:300] or f"exit status {r.returncode}"
        os.replace(out, so)  # atomic: a concurrent process sees all of it or none
    return None


def _load(
    src,
    opener=None,
    what="a kernel",
    fallback="evaluation stays on numpy and floats (the same results, about half the speed)",
):
    """The loaded library of ``src`` (prebuilt, cached or compiled now), or None.

    ``opener(path)`` loads it and binds its entry points (default: the kernels'
    ``kernel`` and ``one``); ``what`` and ``fallback`` complete the warning
    given, once, when the compiler fails (then nothing is compiled again in
    this process). OSError when the library does not load.
    """
    global _BROKEN
    key = _key(src)
    with _LOCK:
        lib = _LOADED.get(key)
        if lib is not None:
            return lib
        so = os.path.join(PREBUILT, _platform(), f"{key}.so")
        if not os.path.exists(so):
            if not _COMPILE:
                return None
            so = os.path.join(_cache_dir(), f"{key}.so")
        if not os.path.exists(so):
            cc = _compiler()
            if cc is None:
                return None
            why = _compile(src, so, cc)
            if why is not None:
                _BROKEN = True
                warnings.warn(
                    f"attitude_fmu: the C compiler {' '.join(cc)} failed on {what} "
                    f"({why}); {fallback}. Set ATTITUDE_FMU_NO_CC=1 "
                    "to skip the attempt.",
                    RuntimeWarning,
                    stacklevel=4,
                )
                return None
        lib = _LOADED[key] = (opener or _open)(so)
        return lib


def _open(so):
    lib = ctypes.CDLL(so)
    lib.kernel.argtypes = _ARGTYPES
    lib.kernel.restype = None
    lib.one.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p]
    lib.one.restype = None
    return lib


class Kernel:
    """A compiled formula: ``k(GT, idx, tq, q_out, w_out, t=None, step=None)`` fills the
    outputs of every query.

    ``GT``: the form's table interval-major, shape (intervals, rows), C-contiguous.
    ``idx``: each query's interval, or None to find it in the loop from the sample
    times ``t`` (intervals + 1 of them, queries within ``[t[0], t[-1]]``; ``step``
    their spacing when uniform): the index ``Interpolator._locate`` gives.
    """

    def __init__(self, fn, n_rows, src):
        self._fn, self.n_rows, self.source = fn, n_rows, src

    def __call__(self, GT, idx, tq, q_out, w_out, t=None, step=None):
        assert GT.dtype == np.float64 and GT.flags.c_contiguous and GT.shape[1] == self.n_rows
        tq = np.ascontiguousarray(tq, dtype=np.float64)
        assert q_out.flags.c_contiguous and w_out.flags.c_contiguous
        if idx is None:
            t = np.ascontiguousarray(t, dtype=np.float64)
            assert t.shape == (GT.shape[0] + 1,)
            idx_p, t_p = None, t.ctypes.data
        else:
            idx = np.ascontiguousarray(idx, dtype=np.int64)
            idx_p, t_p = idx.ctypes.data, None
        self._fn(
            GT.ctypes.data,
            GT.shape[0],
            idx_p,
            tq.ctypes.data,
            tq.size,
            q_out.ctypes.data,
            w_out.ctypes.data,
            t_p,
            0.0 if step is None else 1.0 / step,
        )


def source(formula, n_rows):
    """The C source of ``formula(G, tq, ops) -> (q, rq, w, rw)`` over a table of ``n_rows``,
    or None when it cannot be traced.

    ``formula`` is called once with :class:`SymOps` and traced components (the
    table's rows and the query time); the kernel computes ``q * rq`` and
    ``w * rw``.
    """
    tr = _Trace()
    G = [tr.node("in", r) for r in range(n_rows)]
    tq = tr.node("in", -1)
    try:
        q, rq, w, rw = formula(G, tq, SymOps)
        outs = [_arg(tr, c if isinstance(rq, float) and rq == 1.0 else c * rq) for c in q]
        outs += [_arg(tr, c if isinstance(rw, float) and rw == 1.0 else c * rw) for c in w]
    except Untraceable:
        return None
    return _c_source(tr, n_rows, outs)


def kernel(formula, n_rows):
    """The compiled kernel of ``formula(G, tq, ops) -> (q, rq, w, rw)`` over a table of ``n_rows``
    (:func:`source`): per query, ``q * rq`` and ``w * rw`` into C-ordered (M, 4) and (M, 3)
    outputs. None when kernels are unavailable or the formula cannot be traced.
    """
    if not available():
        return None
    src = source(formula, n_rows)
    if src is None:
        return None
    try:
        lib = _load(src)
    except OSError:  # no writable cache, a library that does not load: numpy it is
        global _BROKEN
        _BROKEN = True
        return None
    return None if lib is None else Kernel(lib.kernel, n_rows, src)


#: Per-query entry points by the caller's key of the formula's structure (None: none here).
_ONE: dict[object, object] = {}


def one(key, make_formula, n_rows):
    """The single-query entry point of a formula's kernel: ``f(g, tq, out)`` (``g``: the
    address of one interval's ``n_rows`` doubles, ``out``: of 7 doubles), or None.

    ``key`` names the formula's structure (every formula of one key gives the same
    source); ``make_formula()`` returns the formula, called once per key and process
    (then traced).
    """
    try:
        return _ONE[key]
    except KeyError:
        pass
    fn = None
    if available():
        src = source(make_formula(), n_rows)
        if src is not None:
            try:
                lib = _load(src)
            except OSError:
                lib = None
            fn = None if lib is None else lib.one
    _ONE[key] = fn
    return fn


_ZEROS = array.array("d", bytes(56))


def evaluator(fn, column):
    """``ev(t) -> (q, w)`` float tuples from the single-query entry point ``fn`` (:func:`one`)
    on one interval's ``column`` of floats: the per-step path of the stream."""
    g = array.array("d", column)
    out = array.array("d", _ZEROS)
    ga, oa = g.buffer_info()[0], out.buffer_info()[0]
    tolist = out.tolist

    def ev(t):
        fn(ga, t, oa)
        o = tolist()
        return (o[0], o[1], o[2], o[3]), (o[4], o[5], o[6])

    ev.keep = g  # the column lives as long as the evaluator (``out`` is held by ``tolist``)
    return ev


def prebuild(sources, dest):
    """Compile C ``sources`` (:func:`source`) into ``dest`` as :data:`PREBUILT` lays them out.

    A kernel already in the cache (the same source, hence the same hash) is
    copied from there; one compiled here is cached too where the cache can be
    written, so later builds copy it. Returns the paths written. Raises
    RuntimeError when no compiler works.
    """
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler found ($CC, the one Python was built with, cc, gcc)")
    out = []
    for src in dict.fromkeys(sources):
        key = _key(src)
        so = os.path.join(dest, _platform(), f"{key}.so")
        cached = os.path.join(_cache_dir(), f"{key}.so")
        if not os.path.exists(cached):
            try:
                why = _compile(src, cached, cc)
            except OSError:  # no writable cache: compile into dest alone
                cached, why = None, _compile(src, so, cc)
            if why is not None:
                raise RuntimeError(f"the C compiler {' '.join(cc)} failed on a kernel: {why}")
        if cached is not None:
            os.makedirs(os.path.dirname(so), exist_ok=True)
            tmp = so + ".partial"
            shutil.copyfile(cached, tmp)
            os.replace(tmp, so)
        out.append(so)
    return out
