"""Bounded, block-wise text I/O shared by the CSV and AEM modules.

* every line is at most :data:`MAX_LINE` bytes (longer: a ``ValueError``
  naming the line), and a message quotes at most :data:`QUOTE` characters
  of the input (:func:`quote`);
* numbers are parsed and formatted a block of rows at a time, by
  ``pyarrow`` when it is installed (a fast path), else by numpy; neither
  creates a Python object per row for the numbers.
"""

from __future__ import annotations

import os
import warnings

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


def parse_block(block: bytes, ncol: int, sep: bytes) -> np.ndarray:
    """Numbers of a block of regular lines, shape (rows, ncol); ``Irregular`` otherwise.

    Regular: every line holds exactly ``ncol`` numbers separated by one
    ``sep`` (``b","``) or by whitespace (``b" "``), no blank, comment or
    quoted line, no line over MAX_LINE bytes.
    """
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
    else:
        text = block
    with warnings.catch_warnings():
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
