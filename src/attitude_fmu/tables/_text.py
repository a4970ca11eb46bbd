"""Bounded, block-wise text I/O shared by the CSV and AEM modules.

* every line is at most :data:`MAX_LINE` bytes (longer: a ``ValueError``
  naming the line), and a message quotes at most :data:`QUOTE` characters
  of the input (:func:`quote`);
* numbers are parsed and formatted a block of rows at a time, by
  ``pyarrow`` when it is installed (a fast path), else by numpy, the
  parsing by a small C parser (:func:`parse_block`: libc's ``strtod_l``,
  compiled at first use like the interpolation kernels, blocks on two
  threads) where a C compiler works; none creates a Python object per row
  for the numbers.
"""

from __future__ import annotations

import os
import re
import threading
import warnings
from collections import deque
from concurrent.futures import ThreadPoolExecutor

import numpy as np

#: Longest line accepted in a table file, in bytes (a CSV row or an AEM data
#: line is ~100-300 bytes; this bounds the memory a malformed file can take).
MAX_LINE = 65536
#: Most characters of the input quoted in a message.
QUOTE = 80
#: Bytes read at a time.
BLOCK = 1 << 22


class Irregular(Exception):
    """The fast path cannot parse this block; the exact (line by line) path will say why."""


def quote(text, limit: int = QUOTE) -> str:
    """``repr`` of at most ``limit`` characters of ``text`` (``...`` and the length when cut)."""
    if isinstance(text, (bytes, bytearray)):
        text = bytes(text[: 4 * limit]).decode("utf-8", "replace")
    text = str(text)
    if len(text) <= limit:
        return repr(text)
    return f"{text[:limit]!r}... ({len(text)} characters)"


def pyarrow_csv():
    """``pyarrow.csv`` when installed and not disabled (``ATTITUDE_FMU_NO_PYARROW=1``), else None."""
    if os.environ.get("ATTITUDE_FMU_NO_PYARROW"):
        return None
    try:
        import pyarrow.csv as pacsv
    except ImportError:
        return None
    return pacsv


def readline(f, path, lineno):
    """One line of binary file ``f`` (at most MAX_LINE bytes), or b'' at the end."""
    raw = f.readline(MAX_LINE + 1)
    if len(raw) > MAX_LINE and not raw.endswith(b"\n"):
        raise ValueError(
            f"{path}, line {lineno}: the line is longer than {MAX_LINE} bytes; "
            f"expected a table row (it starts {quote(raw[:QUOTE])})."
        )
    return raw


def text_lines(f, path, state=None):
    """(line number, stripped text) of the lines of binary file ``f``, bounded and decoded.

    A UTF-8 byte-order mark on line 1 is dropped. ``state`` (a dict), when
    given, holds the count of lines read in ``state["lineno"]``.
    """
    state = {"lineno": 0} if state is None else state
    while True:
        state["lineno"] += 1
        lineno = state["lineno"]
        raw = readline(f, path, lineno)
        if not raw:
            return
        if lineno == 1 and raw.startswith(b"\xef\xbb\xbf"):
            raw = raw[3:]
        yield lineno, decode(raw, path, lineno).strip()


def decode(raw, path, lineno) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{path}, line {lineno}: bytes that are not UTF-8 text (at byte "
            f"{exc.start} of the line: {quote(raw[max(0, exc.start - 20) : exc.start + 20])})."
        ) from None


def blocks(f, path, first_line, numbered=True):
    """Blocks of whole lines of the rest of ``f``: yields (first line number, bytes ending in \\n).

    ``numbered=False`` yields None for the line numbers (saves a count of each block).
    """
    carry = b""
    lineno = first_line
    while True:
        chunk = f.read(BLOCK)
        if not chunk:
            if carry:
                if len(carry) > MAX_LINE:
                    raise Irregular
                yield (lineno if numbered else None), carry if carry.endswith(b"\n") else carry + b"\n"
            return
        data = carry + chunk if carry else chunk
        cut = data.rfind(b"\n") + 1
        if cut == 0:
            if len(data) > MAX_LINE:
                raise Irregular
            carry = data
            continue
        block, carry = data[:cut], data[cut:]
        yield (lineno if numbered else None), block
        if numbered:
            lineno += newlines(block)


def newlines(buf, start=0, end=None) -> int:
    """``buf.count(b"\\n", start, end)``, by numpy (several times faster on a block)."""
    a = np.frombuffer(buf, np.uint8)[start:end]
    return int(np.count_nonzero(a == 10))


def count_lines(f) -> int:
    """Lines from the position of binary file ``f`` to its end (a last line without newline counts).

    ``f`` is left where it was. One buffer of :data:`BLOCK` bytes is read
    into and counted by numpy (no bytes object per block).
    """
    start = f.tell()
    buf = bytearray(BLOCK)
    a = np.frombuffer(buf, np.uint8)
    eq = np.empty(len(buf), bool)
    n = 0
    last = 10
    while True:
        got = f.readinto(buf)
        if not got:
            break
        n += int(np.count_nonzero(np.equal(a[:got], 10, out=eq[:got])))
        last = int(a[got - 1])
    del a
    f.seek(start)
    return n + (last != 10)


def line_blocks(f, buffers=2):
    """Blocks of whole lines of the rest of binary file ``f``, as memoryviews of reused buffers.

    Each block holds about :data:`BLOCK` bytes and ends at a line end (the
    last may lack its newline). ``buffers`` buffers are filled in turn: a
    block stays valid until ``buffers - 1`` more have been taken. A line
    over :data:`MAX_LINE` bytes is ``Irregular``.
    """
    size = BLOCK
    bufs = [bytearray(size + MAX_LINE) for _ in range(buffers)]
    k = 0
    carry = b""
    eof = False
    while not eof:
        buf = bufs[k % buffers]
        k += 1
        view = memoryview(buf)
        end = len(carry)
        view[:end] = carry
        while True:
            got = f.readinto(view[end : end + size])
            if not got:
                eof, cut = True, end
                break
            last = buf.rfind(b"\n", end, end + got)  # the carry holds no line end
            end += got
            if last >= 0:
                cut = last + 1
                break
            if end > MAX_LINE:
                raise Irregular
        if cut == 0:
            return
        carry = bytes(view[cut:end])
        if len(carry) > MAX_LINE:
            raise Irregular
        yield view[:cut]


#: The block parser in C (:func:`parse_block`), over a block of lines, the
#: GIL released. Each number is correctly rounded, as Python's ``float``
#: and ``np.fromstring`` round it: by one of two exact methods where they
#: decide (at most 19 significant digits: Clinger's when the digits and the
#: power of ten are exact doubles, else Eisel and Lemire's 128-bit product,
#: the table of fast_float), else by libc's ``strtod_l`` on the C locale
#: (never the process's). It parses plain decimal numbers (digits, sign,
#: point, exponent) between blanks and separators and returns 0; 1 when
#: the block is irregular in a way the numpy parser refuses too (a
#: cell too many or too few, an empty cell, a number not read to its end,
#: a blank line, a line over MAX_LINE bytes, '#' or '"'); 2 for anything
#: else (``nan``, ``inf``, other blanks, a lone CR, a last line without
#: newline...), which the numpy parser then decides, so that what is
#: accepted, and the values, are the same with or without it.
_PARSER_C = r"""
#define _GNU_SOURCE
#include <float.h>
#include <locale.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef __APPLE__
#include <xlocale.h>
#endif

/* Numbers of a block of lines (see attitude_fmu.tables._text.parse_block).
   0: parsed; 1: irregular (the numpy parser refuses it too);
   2: not this parser's grammar (numpy's decides). */

#define MAX_LINE @MAX_LINE@
#define OK 0
#define IRREGULAR 1
#define UNSURE 2

static locale_t C_LOCALE = (locale_t)0;

static void classes(void);

int init(void)
{
    classes();
    if (C_LOCALE == (locale_t)0)
        C_LOCALE = newlocale(LC_NUMERIC_MASK, "C", (locale_t)0);
    return C_LOCALE != (locale_t)0;
}

int64_t lines(const char *s, int64_t n)
{
    int64_t k = 0;
    const char *end = s + n;
    while ((s = memchr(s, '\n', (size_t)(end - s))) != NULL) {
        ++k;
        ++s;
    }
    return k;
}

/* byte classes: 1 a number's character, 2 a blank (space, tab) */
static unsigned char CLASS[256];
static void classes(void)
{
    const char *num = "0123456789+-.eE";
    for (const char *c = num; *c; ++c) CLASS[(unsigned char)*c] = 1;
    CLASS[' '] = 2;
    CLASS['\t'] = 2;
}

/* the verdict on the byte c that ends the cell a..b unexpectedly: after a
   number, in a CSV, any other visible character is garbage to numpy too
   (only a sign or nothing may start its 'nan' and 'inf') */
static int odd(char c, const char *a, const char *b, int comma)
{
    if (comma && c > ' ' && c < 127)
        for (const char *d = a; d < b; ++d)
            if (*d >= '0' && *d <= '9')
                return IRREGULAR;
    return UNSURE;
}

#if defined(__SIZEOF_INT128__) && defined(FLT_EVAL_METHOD) && FLT_EVAL_METHOD == 0
/* 5^q for q in [-342, 308], 128 bits, the top bit set (for q < 0 rounded up):
   the table of Eisel and Lemire's algorithm */
static const uint64_t POW5[651][2] = {
@POW5@
};
static const double P10[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,  1e8,  1e9,  1e10, 1e11,
                               1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* The correctly rounded double of the decimal a..b into *out, when it is all a
   number of at most 19 significant digits that one of two exact methods
   decides: Clinger's (the digits and the power of ten exact doubles: one
   rounding), or Eisel and Lemire's (the digits times a 128-bit 5^q, the cases
   it cannot decide left out); 0 otherwise (subnormals, overflow, more digits,
   anything strtod must judge). */
static int exact(const char *p, const char *b, double *out)
{
    int neg = 0;
    if (*p == '+' || *p == '-') {
        neg = *p == '-';
        ++p;
    }
    const char *d0 = p;
    uint64_t w = 0;
    while (p < b && (unsigned)(*p - '0') < 10) w = 10 * w + (uint64_t)(*p++ - '0');
    int64_t nint = p - d0, nfrac = 0;
    if (p < b && *p == '.') {
        const char *f0 = ++p;
        while (p < b && (unsigned)(*p - '0') < 10) w = 10 * w + (uint64_t)(*p++ - '0');
        nfrac = p - f0;
    }
    if (nint + nfrac == 0)
        return 0;
    int64_t e = 0;
    if (p < b && (*p == 'e' || *p == 'E')) {
        int eneg = 0;
        if (++p < b && (*p == '+' || *p == '-'))
            eneg = *p++ == '-';
        if (p == b || (unsigned)(*p - '0') >= 10)
            return 0;
        for (; p < b && (unsigned)(*p - '0') < 10; ++p)
            if (e < 100000) e = 10 * e + (*p - '0');
        if (eneg) e = -e;
    }
    if (p != b)
        return 0;
    if (nint + nfrac > 19) { /* w overflowed unless all but 19 of the digits are leading zeros */
        int64_t zeros = 0;
        for (const char *z = d0; z < p && (*z == '0' || *z == '.'); ++z) zeros += *z == '0';
        if (nint + nfrac - zeros > 19)
            return 0;
    }
    if (w == 0) {
        *out = neg ? -0.0 : 0.0;
        return 1;
    }
    const int64_t q = e - nfrac; /* the value is w 10^q */
    if (q >= -22 && q <= 22 && w <= (1ULL << 53)) {
        const double d = q < 0 ? (double)w / P10[-q] : (double)w * P10[q];
        *out = neg ? -d : d;
        return 1;
    }
    if (q < -342 || q > 308)
        return 0;
    const int lz = __builtin_clzll(w);
    w <<= lz;
    const uint64_t *t = POW5[q + 342];
    const unsigned __int128 p1 = (unsigned __int128)w * t[0];
    uint64_t hi = (uint64_t)(p1 >> 64), lo = (uint64_t)p1;
    if ((hi & 0x1FF) == 0x1FF) { /* the lower bits may carry: the next 64 bits of 5^q */
        const uint64_t h2 = (uint64_t)(((unsigned __int128)w * t[1]) >> 64);
        lo += h2;
        if (h2 > lo) ++hi;
        if (lo == UINT64_MAX && (q < -27 || q > 55))
            return 0;
    }
    const int upper = (int)(hi >> 63), shift = upper + 9;
    uint64_t m = hi >> shift;
    int64_t p2 = ((217706 * q) >> 16) + 63 + upper - lz + 1023; /* the biased binary exponent */
    if (p2 <= 0)
        return 0; /* subnormal */
    if (lo <= 1 && q >= -4 && q <= 23 && (m & 3) == 1 && (m << shift) == hi)
        m &= ~1ULL; /* exactly halfway: to even */
    m += m & 1;
    m >>= 1;
    if (m >= (2ULL << 52)) {
        m = 1ULL << 52;
        ++p2;
    }
    m &= ~(1ULL << 52);
    if (p2 >= 0x7FF)
        return 0; /* overflow */
    const uint64_t bits = m | ((uint64_t)p2 << 52) | ((uint64_t)neg << 63);
    memcpy(out, &bits, 8);
    return 1;
}
#else
static int exact(const char *p, const char *b, double *out)
{
    (void)p, (void)b, (void)out;
    return 0;
}
#endif

/* words: NULL, or (sep ' ') each line's first token is not a number but a
   word (an AEM epoch) of at most `width` bytes, copied to words[r width ..]
   (zeroed by the caller), its length to length[r] */
int parse(const char *s, int64_t n, int64_t ncol, int sep, double *out, int64_t rows,
          char *words, int64_t width, int64_t *length)
{
    if (n == 0 || s[n - 1] != '\n')
        return UNSURE;
    const char *p = s, *end = s + n;
    const int comma = sep == ',';
    int64_t r = 0;
    while (p < end) {
        const char *line = p;
        if (*p == '\n' || (*p == '\r' && p[1] == '\n'))
            return IRREGULAR; /* a blank line */
        if (r == rows)
            return UNSURE;
        double *o = out + r * ncol;
        if (words) {
            while (*p == ' ') ++p;
            const char *a = p;
            while (*p != ' ' && *p != '\t' && *p != '\n' && *p != '\r') ++p;
            if (p == a || *p != ' ' || p - a > width)
                return UNSURE; /* no word, nothing after it, a word too long */
            memcpy(words + r * width, a, (size_t)(p - a));
            length[r] = p - a;
        }
        for (int64_t c = 0; c < ncol; ++c) {
            while (CLASS[(unsigned char)*p] == 2) ++p;
            const char *a = p;
            while (CLASS[(unsigned char)*p] == 1) ++p;
            const char *b = p;
            while (CLASS[(unsigned char)*p] == 2) ++p;
            const char t = *p; /* what ends the cell */
            const int last = c == ncol - 1;
            if (t == '#' || t == '"')
                return IRREGULAR; /* a comment, a quoted cell */
            if (t == '\n' || (t == '\r' && p[1] == '\n')) {
                if (!last)
                    return comma ? IRREGULAR : UNSURE; /* too few cells */
            } else if (comma && t == ',') {
                if (last)
                    return IRREGULAR; /* too many cells */
            } else if (comma || !(b > a && p > b)) {
                return odd(t, a, b, comma); /* a character no number has */
            } else if (last) {
                return UNSURE; /* too many cells */
            }
            if (a == b)
                return comma ? IRREGULAR : UNSURE; /* an empty cell */
            if (!exact(a, b, &o[c])) {
                char *e;
                o[c] = strtod_l(a, &e, C_LOCALE);
                if (e != b)
                    return comma ? IRREGULAR : UNSURE; /* not all a number */
            }
            if (comma && !last)
                ++p; /* the separator */
        }
        if (*p == '\r') ++p;
        if (p - line + 1 > MAX_LINE + (p[-1] == '\r'))
            return IRREGULAR;
        ++p; /* the line end */
        ++r;
    }
    return r == rows ? OK : UNSURE;
}
"""


def _pow5():
    """The rows of the C parser's table: 128 bits of 5^q for q in [-342, 308], the top bit set
    (q >= 0: truncated; q < 0: 2^b / 5^-q rounded up, b giving 128 bits)."""
    rows = []
    for q in range(-342, 309):
        if q < 0:
            p5 = 5**-q
            z = p5.bit_length()  # 2^(z-1) < 5^-q < 2^z
            c = (1 << (z + 127 if q >= -27 else 2 * z + 128)) // p5 + 1
            c >>= max(0, c.bit_length() - 128)
        else:
            c = 5**q
            c = c << (128 - c.bit_length()) if c.bit_length() < 128 else c >> (c.bit_length() - 128)
        rows.append(f"    {{0x{c >> 64:016x}ULL, 0x{c & (2**64 - 1):016x}ULL}}")
    return ",\n".join(rows)


def _parser_source() -> str:
    return _PARSER_C.replace("@MAX_LINE@", str(MAX_LINE)).replace("@POW5@", _pow5())


_IRREGULAR = 1
_parser_fns = None  # not looked for yet; then (lines, parse), or () without a compiler
_PARSER_LOCK = threading.Lock()


def _bind(so):
    import ctypes

    lib = ctypes.CDLL(so)  # ctypes releases the GIL during each call
    lib.init.argtypes, lib.init.restype = [], ctypes.c_int
    lib.lines.argtypes, lib.lines.restype = [ctypes.c_char_p, ctypes.c_int64], ctypes.c_int64
    i64 = ctypes.c_int64
    ptr = ctypes.c_void_p
    lib.parse.argtypes = [ctypes.c_char_p, i64, i64, ctypes.c_int, ptr, i64, ptr, i64, ptr]
    lib.parse.restype = ctypes.c_int
    if not lib.init():
        raise OSError('newlocale(LC_NUMERIC_MASK, "C") failed')
    return lib


def _parser():
    """(lines, parse) of the compiled block parser, or () where there is none (no compiler,
    ``ATTITUDE_FMU_NO_CC=1``, :func:`attitude_fmu._kernels.use_prebuilt_only`). Looked for once
    per process (compiled at the first use, then loaded from the kernels' cache)."""
    global _parser_fns
    if _parser_fns is not None:
        return _parser_fns
    with _PARSER_LOCK:  # the first blocks may be parsed on two threads at once
        if _parser_fns is None:
            from .. import _kernels

            lib = None
            if _kernels.available():
                try:
                    lib = _kernels._load(
                        _parser_source(),
                        _bind,
                        what="the table parser",
                        fallback="tables are parsed by numpy (the same values, several times slower)",
                    )
                except OSError:
                    lib = None
            _parser_fns = () if lib is None else (lib.lines, lib.parse)
    return _parser_fns


def compiled_parser() -> bool:
    """Whether :func:`parse_block` runs the C parser (and can run on several threads at once)."""
    return bool(_parser())


def parse_block(block: bytes, ncol: int, sep: bytes) -> np.ndarray:
    """Numbers of a block of regular lines, shape (rows, ncol); ``Irregular`` otherwise.

    Regular: every line holds exactly ``ncol`` numbers separated by one
    ``sep`` (``b","``) or by whitespace (``b" "``), no blank, comment or
    quoted line, no line over MAX_LINE bytes. Parsed by the C parser
    (:data:`_PARSER_C`, the GIL released) where it compiled, else (and for
    what it leaves to numpy) by ``np.fromstring``: the same values, bit for bit.
    """
    got = _parse_c(block, ncol, sep)
    if got is not None:
        code, out, _, _ = got
        if code == 0:
            return out
        if code == _IRREGULAR:
            raise Irregular
    return _parse_block_numpy(block, ncol, sep)


def parse_words_and_numbers(block: bytes, ncol: int, width: int):
    """``(words, lengths, values)`` of lines ``WORD v1 .. vncol`` (space-separated) by the C parser.

    Each line's first token (any bytes but blanks and line ends, at most
    ``width`` of them: an AEM epoch) as a NUL-padded char matrix (rows,
    longest) and its length; the numbers as :func:`parse_block` gives them,
    shape (rows, ncol). None where there is no C parser or it leaves the
    block to the caller's numpy path (anything but regular lines), which
    then decides.
    """
    got = _parse_c(block, ncol, b" ", width)
    if got is None or got[0] != 0:
        return None
    _, out, words, length = got
    return words[:, : int(length.max())], length, out


def _parse_c(block, ncol, sep, width=0):
    """The C parser's ``(code, values, words, lengths)`` of ``block``, or None where there is
    no C parser or no line. With ``width``, each line's first token is a word of at most
    ``width`` bytes (``words``, ``lengths``; else both None)."""
    fns = _parser()
    if not fns:
        return None
    lines, parse = fns
    block = bytes(block)
    rows = lines(block, len(block))
    if not rows:
        return None
    out = np.empty((rows, ncol))
    words = length = None
    w_p = l_p = None
    if width:
        words = np.zeros((rows, width), np.uint8)
        length = np.empty(rows, np.int64)
        w_p, l_p = words.ctypes.data, length.ctypes.data
    return parse(block, len(block), ncol, sep[0], out.ctypes.data, rows, w_p, width, l_p), out, words, length


_NUMPY_LOCK = threading.Lock()
_BLANK_BEFORE_COMMA = (b" ,", b"\t,", b"\v,", b"\f,", b"\r,")
_BLANK_CELL = re.compile(rb"(?:^|,)[ \t\v\f\r]*,")


def parse_blocks(items, ncol: int, sep: bytes, threads: int):
    """``(item, parse_block(block, ncol, sep))`` for each ``(item, block)`` of ``items``, in order.

    With the C parser (which releases the GIL), the blocks are parsed on
    ``threads`` threads: the next ones while the caller works on the one
    handed over (``threads`` + 1 blocks in flight); without it, one at a time
    here. A block's ``Irregular`` ends the iteration, raised as
    ``Irregular(item)``.
    """
    if threads < 2 or not compiled_parser():
        for item, block in items:
            yield _parsed(item, parse_block, block, ncol, sep)
        return
    pending: deque = deque()
    with ThreadPoolExecutor(threads) as workers:
        for item, block in items:
            pending.append((item, workers.submit(parse_block, block, ncol, sep)))
            if len(pending) > threads:
                item, job = pending.popleft()
                yield _parsed(item, job.result)
        while pending:
            item, job = pending.popleft()
            yield _parsed(item, job.result)


def _parsed(item, fn, *args):
    try:
        return item, fn(*args)
    except Irregular:
        raise Irregular(item) from None


def _parse_block_numpy(block: bytes, ncol: int, sep: bytes) -> np.ndarray:
    """:func:`parse_block` by ``np.fromstring`` (the path without a C compiler)."""
    if b"\r" in block:
        block = block.replace(b"\r\n", b"\n")
    if block[:1] == b"\n" or b"\n\n" in block or b"#" in block or b'"' in block:
        raise Irregular
    a = np.frombuffer(block, np.uint8)
    nl = np.flatnonzero(a == 10)
    rows = nl.size
    if rows == 0:
        raise Irregular
    lengths = np.diff(nl, prepend=-1)
    if int(lengths.max()) > MAX_LINE:
        raise Irregular
    if sep == b",":
        commas = np.flatnonzero(a == 44)
        per_line = np.diff(np.searchsorted(commas, nl), prepend=0)
        if np.any(per_line != ncol - 1):
            raise Irregular
        text = block.replace(b"\n", b",")
        if any(b in text for b in _BLANK_BEFORE_COMMA) and _BLANK_CELL.search(text):
            raise Irregular  # (np.fromstring reads a cell of blanks as -1.0)
    else:
        text = block
    # one thread at a time: catch_warnings swaps the process's filters (and
    # np.fromstring holds the GIL anyway)
    with _NUMPY_LOCK, warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            v = np.fromstring(text, dtype=np.float64, sep="," if sep == b"," else " ")
        except (ValueError, DeprecationWarning):
            raise Irregular from None
    if v.size != rows * ncol:
        raise Irregular
    return v.reshape(rows, ncol)


def format_floats(block: np.ndarray) -> list:
    """Lines (str, no newline) of the rows of a float block, values joined by ',' (shortest repr)."""
    text = repr(block.tolist())  # the float reprs, by list's C loop
    if block.shape[0] == 0:
        return []
    return text[2:-2].replace(", ", ",").split("],[")


def arrow_float64(column, out=None) -> np.ndarray:
    """A pyarrow float64 column (chunked, no nulls) as one numpy array, read from its buffers.

    (``to_numpy`` would do, but its first call in a process costs about a second.)
    Raises ``Irregular`` on nulls.
    """
    chunks = column.chunks if hasattr(column, "chunks") else [column]
    n = sum(len(c) for c in chunks)
    if out is None:
        out = np.empty(n)
    i = 0
    for c in chunks:
        if c.null_count:
            raise Irregular
        k = len(c)
        out[i : i + k] = np.frombuffer(c.buffers()[1], np.float64, count=k, offset=8 * c.offset)
        i += k
    return out
