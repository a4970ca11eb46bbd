"""The C block parser of the numpy-only table path (``attitude_fmu.tables._text.parse_block``).

Truth: Python's ``float`` (correctly rounded, as libc's ``strtod_l`` is) for
the values, bit for bit; ``np.fromstring`` (the path without a C compiler,
``_parse_block_numpy``) for what a block may hold: both parsers accept the
same blocks and give the same bits, or both refuse them (``Irregular``).
"""

import json
import math
import os
import random
import shutil
import struct
import subprocess
import sys
from decimal import Decimal, localcontext

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from attitude_fmu.tables import _text, iter_chunks, read_table, write_table
from attitude_fmu.tables._text import MAX_LINE, Irregular, parse_block

needs_parser = pytest.mark.skipif(
    not _text.compiled_parser(),
    reason="no working C compiler here (or ATTITUDE_FMU_NO_CC): the numpy path only",
)

OK, IRREGULAR, UNSURE = 0, 1, 2


def _code(block: bytes, ncol: int, sep: bytes) -> int:
    """The C parser's verdict on ``block``: 0 parsed, 1 irregular, 2 left to numpy."""
    lines, parse = _text._parser()
    rows = lines(block, len(block))
    out = np.empty((max(rows, 1), ncol))
    return parse(block, len(block), ncol, sep[0], out.ctypes.data, rows, None, 0, None)


def _outcome(fn, block, ncol, sep):
    try:
        v = fn(block, ncol, sep)
    except Irregular:
        return "irregular"
    return v.shape, v.tobytes()


def _bits(a):
    return np.asarray(a, np.float64).view(np.uint64)


def _doubles(rng, n):
    """Random doubles of every magnitude: random bit patterns (subnormals, huge, tiny), plus
    signed zeros, the limits, integers, powers of ten and a few fractions."""
    raw = [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(n)]
    out = [x for x in raw if x == x and abs(x) != float("inf")]
    out += [
        0.0,
        -0.0,
        5e-324,
        -5e-324,
        2.2250738585072014e-308,
        2.2250738585072009e-308,
        1.7976931348623157e308,
    ]
    out += [float(rng.randint(-(10**18), 10**18)) for _ in range(n // 8)]
    out += [10.0**k for k in range(-300, 300, 7)] + [0.1, 0.2, 0.3, 1 / 3, 2 / 3]
    out += [rng.uniform(-1, 1) for _ in range(n // 4)]
    return out


def _texts(rng, x):
    """Decimal texts of ``x`` in the forms files hold them."""
    forms = [repr(x), f"{x:.17g}", f"{x:.16e}", f"{x:.15g}", f"{x:.3e}", f"{x:.6E}", f"{x:.20g}"]
    if x == int(x) and abs(x) < 1e18:
        forms += [str(int(x)), f"{int(x)}.", f"{int(x)}e0", f"+{int(x)}" if x >= 0 else str(int(x))]
    if 0 < abs(x) < 1:
        forms.append(repr(x).replace("0.", ".", 1))  # .5, -.5
    s = rng.choice(forms)
    if s[0] not in "+-" and rng.random() < 0.1:
        s = "+" + s
    return s


@needs_parser
@pytest.mark.parametrize("sep", [b",", b" "])
def test_values_equal_python_float_bit_for_bit(sep):
    rng = random.Random(13)
    ncol = 7
    xs = _doubles(rng, 20_000)
    xs += [0.0] * (-len(xs) % ncol)
    texts = [_texts(rng, x) for x in xs]
    rows = [texts[i : i + ncol] for i in range(0, len(texts), ncol)]
    if sep == b",":
        block = "".join(",".join(r) + "\n" for r in rows).encode()
    else:  # AEM-like: runs of blanks, leading blanks, tabs
        block = "".join(
            " " * rng.randint(0, 3) + "".join(c + rng.choice([" ", "  ", "\t", " \t "]) for c in r) + "\n"
            for r in rows
        ).encode()
    assert _code(block, ncol, sep) == OK  # the C parser did it all
    got = parse_block(block, ncol, sep)
    truth = np.array([[float(c) for c in r] for r in rows])
    assert_array_equal(_bits(got), _bits(truth))
    assert_array_equal(_bits(got), _bits(_text._parse_block_numpy(block, ncol, sep)))
    assert np.signbit(got).sum() == np.signbit(truth).sum()  # negative zeros kept


def _halfway(rng, n):
    """Exact decimal texts of the midpoints between random doubles and the next ones, and of
    numbers just above and below them (the hardest cases of correct rounding)."""
    out = []
    for _ in range(n):
        x = abs(struct.unpack("<d", struct.pack("<Q", rng.getrandbits(63)))[0])
        if not math.isfinite(x) or not math.isfinite(math.nextafter(x, math.inf)):
            continue
        mid = (Decimal(x) + Decimal(math.nextafter(x, math.inf))) / 2  # exact (the context below)
        nudge = mid.scaleb(-40)
        sign = rng.choice(["", "-"])
        out += [sign + f"{v:e}" for v in (mid, mid + nudge, mid - nudge)]
    return out


def _assert_parsed_as_float(texts, ncol):
    """``texts`` as rows of ``ncol`` CSV cells: parsed by the C parser, to float()'s bits."""
    rows = [texts[i : i + ncol] for i in range(0, len(texts), ncol)]
    block = "".join(",".join(r) + "\n" for r in rows).encode()
    assert _code(block, ncol, b",") == OK
    truth = np.array([[float(c) for c in r] for r in rows])
    assert_array_equal(_bits(parse_block(block, ncol, b",")), _bits(truth))


@needs_parser
def test_halfway_cases_round_as_python_float():
    rng = random.Random(11)
    with localcontext() as ctx:
        ctx.prec = 1200
        texts = _halfway(rng, 3_000)
    texts = [t for t in texts if len(t) < 2000]
    texts += ["9007199254740993", "9007199254740995", "2.2250738585072011e-308", "2.4703282292062327e-324"]
    _assert_parsed_as_float(texts[: len(texts) - len(texts) % 3], 3)


@needs_parser
def test_random_digit_strings_of_every_exponent_round_as_python_float():
    """1 to 25 digits, a point anywhere or none, exponents over the whole range: the exact
    methods (up to 19 significant digits, normal results) and strtod_l (the rest) alike."""
    rng = random.Random(17)
    texts = []
    for _ in range(150_000):
        nd = rng.randint(1, 25)
        digits = "".join(rng.choice("0123456789") for _ in range(nd))
        if rng.random() < 0.2:
            digits = "0" * rng.randint(1, 8) + digits  # leading zeros are not significant
        k = rng.randint(0, len(digits))
        mant = digits[:k] + "." + digits[k:] if rng.random() < 0.6 else digits
        if mant == ".":
            mant = "0."
        exp = rng.choice([rng.randint(-30, 30), rng.randint(-345, 310)])
        texts.append(rng.choice(["", "-", "+"]) + mant + (f"e{exp}" if rng.random() < 0.8 else ""))
    _assert_parsed_as_float(texts, 5)


@needs_parser
def test_shortest_repr_of_random_bit_patterns_round_trips():
    rng = np.random.default_rng(5)
    v = rng.integers(0, 2**63, size=(20_000, 8), dtype=np.uint64)
    v |= rng.integers(0, 2, size=v.shape, dtype=np.uint64) << np.uint64(63)
    x = v.view(np.float64)
    x[~np.isfinite(x)] = 1.5
    block = ("\n".join(",".join(repr(c) for c in r) for r in x.tolist()) + "\n").encode()
    assert_array_equal(_bits(parse_block(block, 8, b",")), _bits(x))


@needs_parser
@pytest.mark.parametrize(
    "block, ncol, sep",
    [
        (b"1,2,3\n4,5\n", 3, b","),  # a row with a cell too few
        (b"1,2,3\n4,5,6,7\n", 3, b","),  # a cell too many
        (b"1,2,3\n4,,6\n", 3, b","),  # an empty cell
        (b"1,2,3\n,5,6\n", 3, b","),
        (b"1,2,3\n4,5,\n", 3, b","),
        (b"1,2,3\n4, ,6\n", 3, b","),  # a cell of blanks (np.fromstring read it as -1.0)
        (b"1,2,3\n4,5.5.5,6\n", 3, b","),  # a value strtod does not read to its end
        (b"1,2,3\n4,1e,6\n", 3, b","),
        (b"1,2,3\n4,-,6\n", 3, b","),
        (b"1,2,3\n4,5,6x\n", 3, b","),  # trailing garbage
        (b"1,2,3\n4,5 6,6\n", 3, b","),
        (b"1,2,3\n4,0x10,6\n", 3, b","),  # hexadecimal: strtod would read it, numpy does not
        (b"1,2,3\n\n4,5,6\n", 3, b","),  # a blank line
        (b"\n1,2,3\n", 3, b","),
        (b"1,2,3\r\n\r\n4,5,6\r\n", 3, b","),
        (b"1,2,3\n# a comment\n", 3, b","),  # '#'
        (b"1,2,3\n4,5,6 # a comment\n", 3, b","),
        (b'1,2,3\n"4",5,6\n', 3, b","),  # '"'
        (b"1," + b"0" * MAX_LINE + b",3\n", 3, b","),  # a line over MAX_LINE bytes
        (b"1 2 3\n\n4 5 6\n", 3, b" "),
        (b"1 2 3\n4 5 6 # c\n", 3, b" "),
        (b'1 2 3\n4 "5" 6\n', 3, b" "),
        (b"1 2 " + b"0" * MAX_LINE + b"\n", 3, b" "),
    ],
)
def test_irregular_blocks_are_refused_by_both_parsers(block, ncol, sep):
    assert _code(block, ncol, sep) == IRREGULAR
    with pytest.raises(Irregular):
        parse_block(block, ncol, sep)
    with pytest.raises(Irregular):
        _text._parse_block_numpy(block, ncol, sep)


@needs_parser
@pytest.mark.parametrize(
    "block, ncol, sep, values",
    [
        # what np.fromstring accepts beyond plain decimals, left to it by the C parser
        (b"nan,1\n2,inf\n", 2, b",", [[np.nan, 1], [2, np.inf]]),
        (b"-Infinity,1\n2,NaN\n", 2, b",", [[-np.inf, 1], [2, np.nan]]),
        (b"1\x0b,2\n3,4\n", 2, b",", [[1, 2], [3, 4]]),  # a vertical tab is a blank to numpy
        (b"1,2\n3,4", 2, b",", None),  # no final newline: numpy's verdict (the readers add one)
        (b"1 2\r3 4\n", 2, b" ", None),  # a lone CR
        (b"1 2 3\n4\n", 2, b" ", None),  # 3 + 1 values: numpy checks the total only
    ],
)
def test_what_the_c_grammar_leaves_to_numpy(block, ncol, sep, values):
    assert _code(block, ncol, sep) == UNSURE
    got = _outcome(parse_block, block, ncol, sep)
    assert got == _outcome(_text._parse_block_numpy, block, ncol, sep)
    if values is not None:
        assert_array_equal(parse_block(block, ncol, sep), values)


@needs_parser
@pytest.mark.parametrize(
    "block, ncol, sep, values",
    [
        (b" 1 , 2\t\n+3,\t-4 \r\n", 2, b",", [[1, 2], [3, -4]]),  # blanks around cells, CRLF
        (b"1e5,1E-5\n.5,5.\n", 2, b",", [[1e5, 1e-5], [0.5, 5.0]]),
        (b"1e400,-1e400\n1e-400,-1e-400\n", 2, b",", [[np.inf, -np.inf], [0.0, -0.0]]),  # as float()
        (b"  1   2\n\t3 4  \n", 2, b" ", [[1, 2], [3, 4]]),
    ],
)
def test_what_the_c_parser_accepts_as_numpy_does(block, ncol, sep, values):
    assert _code(block, ncol, sep) == OK
    assert _outcome(parse_block, block, ncol, sep) == _outcome(_text._parse_block_numpy, block, ncol, sep)
    assert_array_equal(_bits(parse_block(block, ncol, sep)), _bits(np.array(values, float)))


@needs_parser
@pytest.mark.parametrize("sep", [b",", b" "])
def test_random_blocks_both_parsers_agree(sep):
    """Rows of numbers with random damage: the same values or the same refusal, either parser."""
    rng = random.Random(7)
    pieces = list("0123456789+-.eE") * 2 + list(' \t,\n#"xn\x0b\r') + ["\r\n", "inf", "nan", "0x1", "1e5"]
    accepted = 0
    for _ in range(20_000):
        ncol = rng.choice([1, 2, 3])
        rows = [[_texts(rng, rng.uniform(-1e3, 1e3)) for _ in range(ncol)] for _ in range(rng.randint(1, 3))]
        text = "".join((sep.decode().join(r)) + "\n" for r in rows)
        for _ in range(rng.randint(0, 2)):
            k = rng.randrange(len(text) + 1)
            cut = rng.randint(0, 2)
            text = text[:k] + rng.choice(pieces + [""]) + text[k + cut :]
        block = text.encode()
        got = _outcome(parse_block, block, ncol, sep)
        assert got == _outcome(_text._parse_block_numpy, block, ncol, sep), block
        accepted += got != "irregular"
    assert accepted > 5_000  # the damage left many blocks regular


def _aem_outcome(block, ncol, c_parser):
    """What the AEM reader's numpy-only data path makes of ``block``: (epoch chars, lengths,
    value bits), or "irregular"; with the C parser's one pass or with numpy's tokenizer."""
    from attitude_fmu.tables import aem

    saved = aem.parse_words_and_numbers
    if not c_parser:
        aem.parse_words_and_numbers = lambda block, ncol, width: None
    try:
        m, length, vals = aem._numpy_data(block, ncol)
    except Irregular:
        return "irregular"
    finally:
        aem.parse_words_and_numbers = saved
    return m.tobytes(), length.tolist(), _bits(vals).tobytes()


@needs_parser
def test_aem_data_lines_in_one_c_pass_are_what_numpys_tokenizer_makes():
    """``EPOCH v1 .. vn`` lines, clean and randomly damaged: the C parser's words and numbers
    equal the numpy tokenizer's (the epoch's bytes and length, the values bit for bit), or
    both refuse the block."""
    rng = random.Random(11)
    pieces = list("0123456789+-.eET:") + [" ", "  ", "\n", ""]
    parsed = 0
    for k in range(5_000):
        ncol = rng.choice([4, 7])
        rows = []
        for _ in range(rng.randint(1, 4)):
            month, day, hour = rng.randint(1, 12), rng.randint(1, 28), rng.randint(0, 23)
            epoch = f"2026-{month:02d}-{day:02d}T{hour:02d}:00:0{k % 10}"
            epoch += rng.choice(["", ".5", ".125000", ".000001"])
            lead = rng.choice(["", "", " "])
            rows.append(lead + " ".join([epoch] + [_texts(rng, rng.uniform(-1, 1)) for _ in range(ncol)]))
        text = "\n".join(rows) + "\n"
        if k % 2:
            for _ in range(rng.randint(1, 2)):
                i = rng.randrange(len(text) + 1)
                text = text[:i] + rng.choice(pieces) + text[i + rng.randint(0, 2) :]
            if not text.endswith("\n"):
                text += "\n"
        block = text.encode()
        got = _aem_outcome(block, ncol, True)
        assert got == _aem_outcome(block, ncol, False), block
        parsed += got != "irregular"
    assert parsed > 2_500  # every clean block, and some damaged ones


_LOCALE_CHILD = r"""
import locale, sys
import numpy as np
locale.setlocale(locale.LC_ALL, sys.argv[1])
assert locale.localeconv()["decimal_point"] == ","
from attitude_fmu.tables import _text
assert _text.compiled_parser()
v = _text.parse_block(b"1.5,-2.25,3e-1\n0.1,7,8.125\n", 3, b",")
print(v.tobytes().hex())
"""


def _comma_locale():
    try:
        names = subprocess.run(["locale", "-a"], capture_output=True, text=True, timeout=30).stdout.split()
    except (OSError, subprocess.SubprocessError):
        return None
    for want in ("de_DE.utf8", "de_DE.UTF-8", "fr_FR.utf8", "fr_FR.UTF-8", "nl_NL.utf8", "it_IT.utf8"):
        if want in names:
            return want
    return None


@needs_parser
def test_a_decimal_comma_locale_does_not_change_the_values():
    """A user's ``locale.setlocale`` (decimal comma) does not reach the parser's C locale."""
    name = _comma_locale()
    if name is None:
        pytest.skip(
            "no locale with a decimal comma installed (`locale -a`; e.g. localedef -i de_DE -f UTF-8)"
        )
    r = subprocess.run(
        [sys.executable, "-c", _LOCALE_CHILD, name], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    want = np.array([[1.5, -2.25, 0.3], [0.1, 7.0, 8.125]])
    assert bytes.fromhex(r.stdout.strip()) == want.tobytes()


_FALLBACK_CHILD = r"""
import json, sys, warnings
import numpy as np
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    from attitude_fmu.tables import _text
    out = {"compiled": _text.compiled_parser(), "blocks": []}
    for block, ncol, sep in json.loads(sys.stdin.read()):
        try:
            v = _text.parse_block(block.encode(), ncol, sep.encode())
            out["blocks"].append(v.tobytes().hex())
        except _text.Irregular:
            out["blocks"].append("irregular")
out["warnings"] = [str(w.message) for w in caught]
print(json.dumps(out))
"""

_BLOCKS = [
    ("1.5,2\n-0,3e-310\n0.1,1e308\n", 2, ","),
    ("1 2 3\n  4\t5 6\n", 3, " "),
    ("1,2\n3,,4\n", 2, ","),
    ("nan,1\n", 2, ","),
    ("1,2\n\n", 2, ","),
]


def _child(env_extra, tmp_path):
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path), **env_extra)
    r = subprocess.run(
        [sys.executable, "-c", _FALLBACK_CHILD],
        input=json.dumps(_BLOCKS),
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _here():
    out = []
    for block, ncol, sep in _BLOCKS:
        try:
            out.append(parse_block(block.encode(), ncol, sep.encode()).tobytes().hex())
        except Irregular:
            out.append("irregular")
    return out


def test_no_cc_gives_the_same_arrays(tmp_path):
    out = _child({"ATTITUDE_FMU_NO_CC": "1"}, tmp_path)
    assert not out["compiled"] and not out["warnings"]
    assert out["blocks"] == _here()
    assert not any(tmp_path.iterdir())  # nothing compiled, nothing cached


def test_a_failing_compiler_warns_and_gives_the_same_arrays(tmp_path):
    out = _child({"CC": shutil.which("false") or "/bin/false"}, tmp_path)
    assert not out["compiled"]
    assert len(out["warnings"]) == 1 and "failed on the table parser" in out["warnings"][0], out
    assert out["blocks"] == _here()


@needs_parser
def test_the_parser_is_compiled_once_and_cached(tmp_path):
    first = _child({}, tmp_path)
    assert first["compiled"] and not first["warnings"]
    (so,) = tmp_path.rglob("*.so")
    mtime = so.stat().st_mtime_ns
    again = _child({}, tmp_path)
    assert again["blocks"] == first["blocks"] == _here()
    assert so.stat().st_mtime_ns == mtime  # loaded from the cache, not rebuilt


# ---- the readers with numpy only (ATTITUDE_FMU_NO_PYARROW=1)


def _table(n):
    from attitude_fmu import quaternion as Q
    from attitude_fmu.tables import AttitudeTable

    rng = np.random.default_rng(3)
    t = np.r_[0.0, np.cumsum(rng.uniform(0.01, 0.2, n - 1))]
    q = Q.normalize(rng.standard_normal((n, 4)))
    w = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-8, 3, (n, 3))
    return AttitudeTable(t, q, w, epoch="2026-01-01T00:00:00")


@pytest.fixture
def numpy_only(monkeypatch):
    monkeypatch.setenv("ATTITUDE_FMU_NO_PYARROW", "1")
    monkeypatch.setattr(_text, "BLOCK", 1 << 15)  # many blocks (~200 rows each) on the threads
    from attitude_fmu.tables import csv

    def refuse(*a, **k):
        raise AssertionError("the line-by-line path was used")

    monkeypatch.setattr(csv, "_read_exact", refuse)


@pytest.mark.parametrize("ext", ["csv", "aem"])
def test_read_table_round_trip_numpy_only(tmp_path, ext, numpy_only):
    tab = _table(20_000)
    back = read_table(write_table(tab, tmp_path / f"r.{ext}"))
    assert_array_equal(back.t, tab.t)  # bit for bit: shortest repr, correctly rounded back
    assert np.max(np.abs(back.q - tab.q)) <= 4.5e-16  # normalized on reading
    if ext == "csv":
        assert_array_equal(back.w, tab.w)
    else:  # through deg/s and back
        assert np.all(np.abs(back.w - tab.w) <= 4.5e-16 * np.abs(tab.w))  # two roundings: 2 ulps


def test_iter_chunks_numpy_only_gives_the_rows_in_order(tmp_path, numpy_only):
    tab = _table(20_000)
    p = write_table(tab, tmp_path / "c.csv")
    got = []
    positions = []

    def on_chunk(k, piece, last):
        if piece is not None:
            got.append(piece)
            positions.append(piece.position)

    iter_chunks(p, on_chunk)
    assert len(got) > 20  # many blocks
    assert_array_equal(np.concatenate([g.t for g in got]), tab.t)
    assert_array_equal(np.concatenate([g.w for g in got]), tab.w)
    assert positions == sorted(positions) and positions[-1] == p.stat().st_size


@pytest.mark.parametrize("bad", ["0.5,,", "x", " ", "1.2.3", "7e"])
def test_a_bad_cell_deep_in_the_file_is_named_by_its_line(tmp_path, bad, monkeypatch):
    monkeypatch.setenv("ATTITUDE_FMU_NO_PYARROW", "1")
    monkeypatch.setattr(_text, "BLOCK", 1 << 15)
    tab = _table(5_000)
    p = write_table(tab, tmp_path / "b.csv")
    lines = p.read_text().split("\n")
    first = next(i for i, ln in enumerate(lines) if ln[:1].isdigit())
    row = 4_321
    cells = lines[first + row].split(",")
    cells[5] = bad
    lines[first + row] = ",".join(cells)
    p.write_text("\n".join(lines))
    with pytest.raises(ValueError, match=f"line {first + row + 1}:"):
        read_table(p)


@pytest.mark.parametrize("no_pyarrow", ["1", ""])
@pytest.mark.parametrize("no_cc", ["1", ""])
def test_a_cell_of_blanks_is_an_error_on_every_path(tmp_path, monkeypatch, no_pyarrow, no_cc):
    """``np.fromstring`` reads a cell of blanks as -1.0: every path names the line instead."""
    monkeypatch.setenv("ATTITUDE_FMU_NO_PYARROW", no_pyarrow)
    if no_cc:
        monkeypatch.setattr(_text, "_parser_fns", ())  # as ATTITUDE_FMU_NO_CC=1 leaves it
    p = tmp_path / "blank.csv"
    p.write_text(
        "t,q1,q2,q3,q4,w1,w2,w3\n0,0,0,0,1,0.1,0.2,0.3\n1,0,0,0,1,0.1, ,0.3\n2,0,0,0,1,0.1,0.2,0.3\n"
    )
    with pytest.raises(ValueError, match=r"line 3: expected a number in column 7 \(w2\)"):
        read_table(p)
