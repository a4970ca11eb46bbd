"""The ``attitude-fmu`` command.

Subcommands::

    attitude-fmu build [--dest DIR]                 build dist/Attitude.fmu
    attitude-fmu validate [FMU]                     fmpy validation + a readable summary
    attitude-fmu interpolate TABLE (--rate HZ | --times FILE) [--method M]
                 [--degree N] [--timing F] [--base B] -o OUT   resample a CSV/AEM table
    attitude-fmu simulate [--table T | --inputs CSV] [--method M] --stop S
                 --step DT -o OUT.csv               run the FMU under fmpy
    attitude-fmu plot RESULT.csv -o OUT.png         quaternion and rates vs time
                                                    (RESULT.parquet: a sweep's statistics)
    attitude-fmu crosscheck [--dest DIR]            FMI Cross-Check style export
    attitude-fmu sweep SPEC.toml [--runs N] [--workers K | --scheduler ADDR]
                 [--output RESULT.parquet] [--rerun IDS]  Monte Carlo on Dask

Exit status: 0 on success, 1 on a bad input file or a failed check (with a
one-line message, no traceback; set ``ATTITUDE_FMU_DEBUG=1`` to see it), 2 on
bad usage (argparse's convention).
Conventions of the tables: see :mod:`attitude_fmu.tables`.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from .interpolation import BASE, BASES, TIMINGS, default_method, needs_rates
from .interpolation import METHODS as _METHODS

PROG = "attitude-fmu"
DEFAULT_FMU = Path("dist") / "Attitude.fmu"

#: Method names, from the interpolation registry (the one list).
METHODS = tuple(_METHODS)


class CommandError(Exception):
    """An error reported as one line on stderr, exit status 1."""


def _one_line(exc: BaseException) -> str:
    msg = str(exc) or type(exc).__name__
    if isinstance(exc, KeyError) and exc.args:
        msg = str(exc.args[0])
    return " ".join(msg.split())


# ---------------------------------------------------------------------------
# Subcommands
# ---------------------------------------------------------------------------


def _fmu_tools():
    try:
        from . import fmu_tools
    except ImportError as exc:
        raise CommandError(f"the FMU tools are not available ({exc}); install attitude-fmu[fmu]") from None
    return fmu_tools


def cmd_build(args) -> int:
    path = _fmu_tools().build_fmu(dest=args.dest)
    print(path)
    return 0


def cmd_validate(args) -> int:
    fmu = Path(args.fmu)
    if not fmu.is_file():
        raise CommandError(f"{fmu}: no such FMU (run `{PROG} build` first)")
    tools = _fmu_tools()
    try:
        problems = list(tools.validate_fmu(str(fmu)))
    except Exception as exc:
        raise CommandError(f"{fmu}: not a valid FMU ({_one_line(exc)})") from None
    for line in _fmu_summary(fmu):
        print(line)
    if problems:
        print(f"{len(problems)} problem(s):")
        for p in problems:
            print(f"  - {' '.join(str(p).split())}")
        return 1
    print("valid: no problems found")
    return 0


def _fmu_summary(fmu: Path) -> list:
    """A few readable lines about an FMU's model description (fmpy)."""
    try:
        from fmpy import read_model_description

        md = read_model_description(str(fmu), validate=False)
    except Exception as exc:  # the validation result above is what matters
        return [f"{fmu}: (no summary: {_one_line(exc)})"]
    lines = [
        f"{fmu}: FMI {md.fmiVersion} {md.modelName!r}"
        + (" (Co-Simulation)" if md.coSimulation is not None else "")
    ]
    by = {}
    for v in md.modelVariables:
        by.setdefault(v.causality, []).append(v)
    for causality in ("input", "parameter", "output", "local", "calculatedParameter"):
        vs = by.get(causality, [])
        if not vs:
            continue
        names = ", ".join(f"{v.name}" + (f" [{v.unit}]" if getattr(v, "unit", None) else "") for v in vs)
        lines.append(f"  {causality}s ({len(vs)}): {names}")
    if md.unitDefinitions:
        lines.append("  units: " + ", ".join(u.name for u in md.unitDefinitions))
    return lines


def _refuse_overwrite(output, *inputs):
    """CommandError when ``output`` names one of the input files (it would be lost)."""
    out = Path(output)
    for opt, p in inputs:
        if p is None:
            continue
        same = False
        try:
            same = out.exists() and Path(p).exists() and os.path.samefile(out, p)
        except OSError:
            pass
        if same or out.resolve() == Path(p).resolve():
            raise CommandError(
                f"-o {output} names the input file given to {opt}; choose "
                "another output file (the input would be overwritten)"
            )


def _interpolate_options(args):
    opts = {}
    if args.degree is not None:
        opts["degree"] = args.degree
    if args.timing is not None:
        opts["timing"] = args.timing
    if args.base is not None:
        opts["base"] = args.base
    if args.inertia is not None:
        opts["inertia"] = _floats(args.inertia, "--inertia", (3, 9))
        if len(opts["inertia"]) == 9:
            opts["inertia"] = np.reshape(opts["inertia"], (3, 3))
    if args.torque is not None:
        opts["torque"] = _floats(args.torque, "--torque", (3,))
    return opts


def cmd_interpolate(args) -> int:
    from .interpolation import Interpolator  # noqa: F401  (fail early if absent)

    _refuse_overwrite(args.output, ("TABLE", args.table), ("--times", args.times))
    ext = Path(args.output).suffix.lower()
    if ext not in (".csv", ".aem"):
        raise CommandError(f"{args.output}: unknown table extension {ext!r}; expected '.csv' or '.aem'")
    opts = _interpolate_options(args)
    if args.rate is not None:
        if not (args.rate > 0.0 and np.isfinite(args.rate)):
            raise CommandError(f"--rate must be a positive number of Hz, got {args.rate!r}")
        from .tables import replace_atomically

        summary = {}
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            replace_atomically(Path(args.output), lambda tmp: _interpolate_stream(args, opts, tmp, summary))
        if not summary.get("n"):
            raise CommandError("no query time falls inside the table's usable span")
        print(f"{args.output}: {summary['n']} samples ({_methods_phrase(summary['methods'])})")
        return 0
    return _interpolate_times(args, opts)


def _methods_phrase(methods):
    """'hermite' or 'segment 1 hermite, segment 2 slerp' (every segment's method)."""
    if len(methods) == 1:
        return methods[0]
    if len(set(methods)) == 1:
        return f"{methods[0]} in all {len(methods)} segments"
    return ", ".join(f"segment {k + 1} {m}" for k, m in enumerate(methods))


def _interpolate_times(args, opts) -> int:
    """--times: the table read whole, the times (a file in memory) served by their segments."""
    from .tables import AttitudeTable, _times_file, identity_metadata, read_table, write_table

    table = read_table(args.table, scalar_first=args.scalar_first, strict=not args.lenient)
    itp = table.interpolator(args.method, extrapolate=args.extrapolate, **opts)
    tq = _times_file(args.times)
    q, w = itp(tq)
    cols = {"ambiguous": itp.ambiguous_at(tq).astype(np.int64)}
    if len(table.segments) > 1:
        cols["segment"] = itp.segment_of(tq)
    method = itp.methods[0]
    degree = args.degree if args.degree is not None else (table.degree if method == "polynomial" else None)
    out = AttitudeTable(
        tq,
        q,
        w,
        epoch=table.epoch,
        metadata=identity_metadata(table.metadata),
        method=method,
        degree=degree,
        columns=cols,
    )
    path = write_table(out, args.output)
    print(f"{path}: {len(out)} samples ({_methods_phrase(itp.methods)})")
    return 0


#: Samples kept from one block to the next when streaming: the windows of every
#: method (polynomial degree d: d + 1 samples; squad: 2 on each side) fit in it.
_OVERLAP = 64

_BASE_HELP = (
    f"base motion of hermite and polynomial with rates (default {BASE}: exact for constant "
    "spin and torque-free coning; verbatim: SPICE's form; mean_rate: Orekit's)"
)


class _Resampler:
    """``interpolate --rate`` over a table read block by block (tables.iter_chunks).

    Each segment's samples go through a buffer: the queries up to _OVERLAP / 2
    samples before its end are served by an interpolator of the buffer, then
    the buffer keeps its last _OVERLAP samples (branch-continuous, as the
    interpolator made them) and takes the next block. Every query thus sees
    the samples the whole-table interpolator would use, with the same signs.
    """

    def __init__(self, args, opts, out_path, summary, bar):
        self.args, self.opts, self.out_path = args, opts, Path(out_path)
        self.summary = summary
        self.summary.update(n=0, methods=[])
        self.bar = bar
        self.dt = 1.0 / args.rate
        self.t0 = None
        self.seg = None
        self.f = open(self.out_path, "wb")
        self.writer = None
        self.aem = self.out_path.suffix.lower() == ".aem"
        self.segmented = _segment_hint(args.table)

    # -- input
    def __call__(self, k, chunk, last):
        if last:
            self._finish_segment()
            return
        if self.seg is None or self.seg["k"] != k:
            self._start_segment(k, chunk)
        s = self.seg
        if s["buf"] is None:
            s["buf"] = (chunk.t, chunk.q, chunk.w)
        else:
            bt, bq, bw = s["buf"]
            s["buf"] = (
                np.concatenate([bt, chunk.t]),
                np.concatenate([bq, chunk.q]),
                None if bw is None or chunk.w is None else np.concatenate([bw, chunk.w]),
            )
        s["last_t"] = float(chunk.t[-1])
        if len(s["buf"][0]) > 2 * _OVERLAP:
            self._serve(final=False)
        if self.bar is not None and getattr(chunk, "position", None) is not None:
            self.bar.update(chunk.position - self.bar.n)

    def _start_segment(self, k, chunk):
        lo_u, hi_u = getattr(chunk, "useable", (None, None))
        lo = float(chunk.t[0]) if lo_u is None else max(lo_u, float(chunk.t[0]))
        if self.t0 is None:
            self.t0 = lo
        method = self.args.method or chunk.method or default_method(chunk.w is not None)
        degree = (
            self.args.degree
            if self.args.degree is not None
            else (chunk.degree if method == "polynomial" else None)
        )
        self.seg = {
            "k": k,
            "template": chunk,
            "buf": None,
            "lo": lo,
            "hi_u": hi_u,
            "next": int(np.ceil((lo - self.t0) / self.dt - 1e-9)),
            "method": method,
            "degree": degree,
            "spool": None,
            "first_tq": None,
            "last_tq": None,
            "count": 0,
        }
        self.summary["methods"].append(method)

    def _finish_segment(self):
        s = self.seg
        if s is None:
            return
        if s["buf"] is not None and len(s["buf"][0]) < 2:
            where = f" of {self.args.table}"
            raise ValueError(
                f"Segment {s['k'] + 1}{where} has {len(s['buf'][0])} sample; interpolating needs at least 2."
            )
        self._serve(final=True)
        if self.aem and s["spool"] is not None:
            import shutil

            tmpl = self._out_table(np.array([s["first_tq"], s["last_tq"]]), None, None, None)
            self.writer.write_meta(tmpl, s["first_tq"], s["last_tq"])
            s["spool"].seek(0)
            shutil.copyfileobj(s["spool"], self.f)
            s["spool"].close()
            self.f.write(b"DATA_STOP\n")
        self.seg = None

    # -- evaluation
    def _serve(self, final):
        from .tables import AttitudeTable

        s = self.seg
        bt, bq, bw = s["buf"]
        hi = s["hi_u"] if s["hi_u"] is not None else s["last_t"]
        hi = min(hi, s["last_t"])
        limit = hi if final else float(bt[-_OVERLAP // 2 - 1])
        k1 = int(np.floor((min(limit, hi) - self.t0) / self.dt + 1e-9))
        if not final:  # strictly before the limit: the rest waits for the next block
            k1 = min(k1, int(np.ceil((limit - self.t0) / self.dt)) - 1)
        k0 = s["next"]
        tmpl = s["template"]
        if k1 >= k0:
            tq = np.clip(self.t0 + self.dt * np.arange(k0, k1 + 1), s["lo"], hi)
            part = AttitudeTable._trusted(
                bt,
                bq,
                bw,
                epoch=tmpl.epoch,
                metadata=tmpl.metadata,
                method=tmpl.method,
                degree=tmpl.degree,
                source=tmpl.source,
            )
            opts = dict(self.opts)
            itp = part.interpolator(self.args.method, extrapolate=self.args.extrapolate, **opts)
            q, w = itp.interpolators[0](tq)
            amb = itp.ambiguous_at(tq, segment=0).astype(np.int64)
            self._write(tq, q, w, amb)
            s["next"] = k1 + 1
            keep_q = itp.interpolators[0].q  # branch-continuous, as served
        else:
            itp = None
            keep_q = bq
        if not final:
            s["buf"] = (bt[-_OVERLAP:], keep_q[-_OVERLAP:], None if bw is None else bw[-_OVERLAP:])

    def _out_table(self, tq, q, w, amb):
        from .tables import AttitudeTable, identity_metadata

        s = self.seg
        tmpl = s["template"]
        n = len(tq)
        return AttitudeTable._trusted(
            tq,
            np.zeros((n, 4)) if q is None else q,
            (None if tmpl.w is None and w is None else (np.zeros((n, 3)) if w is None else w)),
            epoch=tmpl.epoch,
            metadata=identity_metadata(tmpl.metadata),
            method=s["method"],
            degree=s["degree"],
            columns={"ambiguous": np.zeros(n, np.int64) if amb is None else amb},
        )

    def _write(self, tq, q, w, amb):
        from .tables import AemWriter, CsvWriter

        s = self.seg
        out = self._out_table(tq, q, w, amb)
        if self.writer is None:
            if self.aem:
                self.writer = AemWriter(self.f, out, path=self.out_path)
            else:
                self.writer = CsvWriter(self.f, out, segmented=self.segmented)
        if self.aem:
            import tempfile

            if s["spool"] is None:
                s["spool"] = tempfile.TemporaryFile(dir=self.out_path.parent)
                s["first_tq"] = float(tq[0])
            for a in range(0, len(tq), 1 << 16):
                b = min(len(tq), a + (1 << 16))
                s["spool"].write(self.writer.data_lines(tq[a:b], q[a:b], w[a:b]))
            s["last_tq"] = float(tq[-1])
        else:
            ids = np.full(len(tq), s["k"], np.int64) if self.segmented else None
            self.writer.write_rows(out, segment_ids=ids)
        s["count"] += len(tq)
        self.summary["n"] += len(tq)

    def close(self):
        self.f.close()


def _segment_hint(path) -> bool:
    """Whether the table may have several segments (an AEM with two META_START, a CSV
    `segment` column), read from the file's bytes without parsing it."""
    from .tables import _is_aem

    p = Path(path)
    if _is_aem(p):
        n = 0
        with open(p, "rb") as f:
            tail = b""
            while True:
                chunk = f.read(1 << 22)
                if not chunk:
                    break
                n += (tail + chunk).count(b"META_START") - tail.count(b"META_START")
                tail = chunk[-16:]
                if n > 1:
                    return True
        return False
    with open(p, "rb") as f:
        for _ in range(200):
            line = f.readline(65536)
            if not line:
                break
            s = line.strip()
            if s and not s.startswith(b"#"):
                return b"segment" in s.lower()
    return False


def _interpolate_stream(args, opts, tmp, summary):
    from .tables import iter_chunks

    bar = None
    if not args.quiet:
        try:
            from tqdm import tqdm
        except ImportError:  # the progress bar is optional
            tqdm = None
        if tqdm is not None:
            # on a terminal only (disable=None), from the bytes read
            bar = tqdm(
                total=os.path.getsize(args.table),
                unit="B",
                unit_scale=True,
                desc="interpolate",
                delay=0.5,
                file=sys.stderr,
                disable=None,
            )
    res = _Resampler(args, opts, tmp, summary, bar)
    try:
        iter_chunks(args.table, res, scalar_first=args.scalar_first, strict=not args.lenient)
        if bar is not None:
            bar.update(bar.total - bar.n)  # read to the end: 100%
    finally:
        res.close()
        if bar is not None:
            bar.close()


def _floats(text, option, counts):
    try:
        vals = [float(x) for x in text.replace(",", " ").split()]
    except ValueError:
        vals = []
    if len(vals) not in counts:
        raise CommandError(
            f"{option} expects {' or '.join(map(str, counts))} comma-separated numbers, got {text!r}"
        )
    return np.array(vals)


def _parse_params(items) -> dict:
    params = {}
    for item in items or []:
        if "=" not in item:
            raise CommandError(f"--param expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        params[name.strip()] = _auto(value.strip())
    return params


def _auto(text):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    return text


def cmd_simulate(args) -> int:
    tools = _fmu_tools()
    fmu = Path(args.fmu)
    if not fmu.is_file():
        raise CommandError(f"{fmu}: no such FMU (run `{PROG} build` first)")
    for opt, p in (("--table", args.table), ("--inputs", args.inputs)):
        if p is not None and not Path(p).is_file():
            raise CommandError(f"{p}: no such file (given to {opt})")
    if args.table is not None:
        # the FMU reads the table (once); here only whether it has rates, from its
        # header lines: a malformed table fails in the FMU, with its line number
        _refuse_overwrite(args.output, ("--table", args.table))
        needs = _needs_rates(args.method, args.timing)
        if needs and not _table_has_rates(args.table):
            raise CommandError(
                f"{args.table}: {needs} needs body rates and the table has none; "
                "use slerp, linear, squad or polynomial, or a table with rates"
            )
    if args.inputs is not None:
        _refuse_overwrite(args.output, ("--inputs", args.inputs))
    params = _parse_params(args.param)
    if args.degree is not None:
        params["degree"] = args.degree
    if args.timing is not None:
        params["timing"] = args.timing
    if args.base is not None:
        params["base"] = args.base
    if not (args.step > 0.0 and args.stop > 0.0):
        raise CommandError(f"--stop and --step must be positive, got {args.stop!r} and {args.step!r}")
    result = tools.simulate(
        str(fmu),
        table=args.table,
        inputs=args.inputs,
        method=args.method,
        stop=args.stop,
        step=args.step,
        parameters=params or None,
        progress=not args.quiet,
    )
    path = write_result_csv(result, args.output)
    end = float(result["time"][-1]) if len(result) else float("nan")
    if not end >= args.stop - 0.5 * args.step:
        raise CommandError(
            f"the FMU refused a step at t = {end:g} s, before --stop {args.stop:g} s "
            "(check the parameters; fmpy with debug_logging=True shows the FMU's "
            f"message); partial result in {path}"
        )
    print(f"{path}: {len(result)} rows")
    return 0


def _table_has_rates(path) -> bool:
    """Whether every segment of a table has body rates, from its header lines only.

    CSV: the header names columns 6-8 as rates; AEM: no ``ATTITUDE_TYPE =
    QUATERNION`` (positions only) among its metadata. An unreadable header
    answers True: the reader's own message comes later, naming the line.
    """
    import re

    from .tables import _is_aem

    p = Path(path)
    if _is_aem(p):
        kinds = set()
        pat = re.compile(rb"(?m)^[ \t]*ATTITUDE_TYPE[ \t]*=[ \t]*([A-Z/_]+)")
        with open(p, "rb") as f:
            tail = b""
            while True:
                chunk = f.read(1 << 22)
                if not chunk:
                    break
                buf = tail + chunk
                cut = buf.rfind(b"\n") + 1
                kinds.update(m.group(1).upper() for m in pat.finditer(buf, 0, cut))
                tail = buf[cut:][-4096:]
            kinds.update(m.group(1).upper() for m in pat.finditer(tail))
        return bool(kinds) and b"QUATERNION" not in kinds
    from .tables.csv import _RATE_NAMES, _norm_name

    with open(p, "rb") as f:
        for _ in range(1000):
            line = f.readline(65536)
            if not line:
                return True
            text = line.decode("utf-8", "replace").strip().lstrip("\ufeff")
            if not text or text.startswith("#"):
                continue
            cells = [_norm_name(c) for c in text.split(",")]
            try:
                [float(c) for c in cells]
                return len(cells) >= 8  # no header: 8 columns are t, q, w
            except ValueError:
                return len(cells) >= 8 and all(cells[5 + i] in _RATE_NAMES[i] for i in range(3))
    return True


def _needs_rates(method, timing):
    """A phrase naming what needs rates, or '' (from the interpolation registry)."""
    if not needs_rates(method, timing):
        return ""
    return "slerp with timing rates" if _METHODS[method].needs_rates is False else f"method {method}"


def write_result_csv(result, path) -> Path:
    """Write a numpy structured array (fmpy result) as CSV, lossless floats.

    Written under a temporary name and renamed into place at the end: a
    killed run leaves no file that looks complete.
    """
    from .tables import replace_atomically
    from .tables.csv import format_rows

    path = Path(path)
    names = list(result.dtype.names)

    def write(tmp):
        with open(tmp, "wb") as f:
            f.write((",".join(names) + "\n").encode("utf-8"))
            for a in range(0, len(result), 1 << 16):
                block = result[a : a + (1 << 16)]
                cols = [
                    np.asarray(block[n]).astype(np.int64)
                    if block.dtype[n].kind == "b"
                    else np.asarray(block[n])
                    for n in names
                ]
                f.write(format_rows(cols, ","))

    return replace_atomically(path, write)


def cmd_plot(args) -> int:
    from .plot import plot_result
    from .tables import replace_atomically

    _refuse_overwrite(args.output, ("RESULT", args.result), ("--samples", args.samples))
    if Path(args.output).suffix.lower() != ".png":
        raise CommandError(f"-o {args.output}: expected a .png file (the plot is a PNG)")
    size = _parse_size(args.size)
    if str(args.result).lower().endswith(".parquet"):  # a sweep result
        from .plot import plot_sweep

        path = replace_atomically(
            Path(args.output), lambda tmp: plot_sweep(args.result, tmp, size=size, title=args.title)
        )
    else:
        path = replace_atomically(
            Path(args.output),
            lambda tmp: plot_result(args.result, tmp, samples=args.samples, size=size, title=args.title),
        )
    print(path)
    return 0


def _parse_size(text):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise CommandError(f"--size expects WIDTHxHEIGHT in pixels, got {text!r}") from None
    if w < 100 or h < 100:
        raise CommandError(f"--size must be at least 100x100 pixels, got {text!r}")
    return w, h


def cmd_crosscheck(args) -> int:
    fmu = args.fmu
    if fmu is not None and not Path(fmu).is_file():
        raise CommandError(f"{fmu}: no such FMU")
    paths = _fmu_tools().write_crosscheck(args.dest, fmu_path=fmu)
    for p in paths:
        print(p)
    return 0


def cmd_sweep(args) -> int:
    try:
        from . import sweep
        from .sweep.engine import run_sweep
    except ImportError as exc:
        raise CommandError(
            f"the sweep engine is not available ({exc}); install attitude-fmu[sweep]"
        ) from None
    spec = sweep.load_spec(args.spec)
    rerun = sweep.parse_ids(args.rerun) if args.rerun is not None else None
    output = args.output or Path(args.spec).with_suffix(".parquet").name
    result = run_sweep(
        spec,
        runs=args.runs,
        workers=args.workers,
        scheduler=args.scheduler,
        output=output,
        rerun=rerun,
        progress=not args.quiet,
        chunk=args.chunk,
    )
    if rerun is not None:
        for row in result.table.to_pylist():
            if row["run"] in set(rerun):
                print(
                    f"run {row['run']}: {row['status']}"
                    + "".join(f", {n} = {row[n]!r}" for n in spec.reductions)
                    + (f" ({row['message']})" if row["message"] else "")
                )
    print(result)
    print(
        f"{result.output}: {len(result.table)} runs ({len(result.ran)} run now, "
        f"{len(result.skipped)} already finished)"
    )
    return 0


# ---------------------------------------------------------------------------
# Parser
# ---------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Attitude interpolation and integration: build, check and run the "
        "Attitude FMU, resample CSV / CCSDS AEM attitude tables, plot results.",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser(
        "build",
        help="build dist/Attitude.fmu",
        description="Build the FMI 2.0 Co-Simulation FMU Attitude.fmu with pythonfmu.",
    )
    p.add_argument("--dest", default="dist", help="output directory (default: dist)")
    p.set_defaults(func=cmd_build)

    p = sub.add_parser(
        "validate",
        help="validate an FMU (fmpy) and summarize it",
        description="Run fmpy's validation on an FMU and print a readable "
        "summary of its variables. Exit 1 if problems are found.",
    )
    p.add_argument("fmu", nargs="?", default=str(DEFAULT_FMU), help=f"the FMU (default: {DEFAULT_FMU})")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser(
        "interpolate",
        help="resample an attitude table with any method",
        description="Read a CSV or CCSDS AEM attitude table and write it "
        "resampled (CSV or AEM, by the output's extension). "
        "Segments of an AEM are never mixed.",
    )
    p.add_argument("table", help="input table (.csv or .aem)")
    when = p.add_mutually_exclusive_group(required=True)
    when.add_argument(
        "--rate",
        type=float,
        metavar="HZ",
        help="output sample rate (Hz), on a grid from the first usable time",
    )
    when.add_argument(
        "--times",
        metavar="FILE",
        help="file of query times (s from the table's epoch), one per line (or the first column of a CSV)",
    )
    p.add_argument(
        "--method",
        choices=METHODS,
        default=None,
        help="interpolation method (default: the table's, else hermite with rates / slerp without)",
    )
    p.add_argument("--degree", type=int, default=None, help="polynomial degree")
    p.add_argument(
        "--timing",
        choices=TIMINGS,
        default=None,
        help="slerp time function (rates: matches the sample rates)",
    )
    p.add_argument("--base", choices=BASES, default=None, help=_BASE_HELP)
    p.add_argument(
        "--inertia",
        metavar="J",
        help="body inertia (kg.m2) for --method propagate: 'Jxx,Jyy,Jzz' or the 9 components of the tensor",
    )
    p.add_argument("--torque", metavar="T", help="constant body torque 'Tx,Ty,Tz' (N.m)")
    p.add_argument(
        "--extrapolate", action="store_true", help="allow query times outside the table (propagated)"
    )
    p.add_argument(
        "--scalar-first", action="store_true", help="the input CSV's quaternion columns are scalar first"
    )
    p.add_argument(
        "--lenient",
        action="store_true",
        help="AEM: read data epochs outside START_TIME..STOP_TIME and a useable span "
        "beyond the data, with a warning (the standard refuses them)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="output table (.csv or .aem), written under a temporary name and "
        "renamed at the end; never the input file",
    )
    p.set_defaults(func=cmd_interpolate)

    p = sub.add_parser(
        "simulate",
        help="run the FMU under fmpy and write a result CSV",
        description="Simulate dist/Attitude.fmu with fmpy, fed from a table "
        "(the FMU's `table` parameter) or an input CSV, and write "
        "time, q[1..4], w[1..3], ambiguous, extrapolating, samples, accepted, rejected.",
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--table", help="CSV or AEM attitude table given to the FMU")
    src.add_argument("--inputs", help="CSV of input signals (time, then FMU input names)")
    p.add_argument("--fmu", default=str(DEFAULT_FMU), help=f"the FMU (default: {DEFAULT_FMU})")
    p.add_argument(
        "--method", choices=METHODS, default="hermite", help="interpolation method (default: hermite)"
    )
    p.add_argument("--degree", type=int, default=None, help="polynomial degree")
    p.add_argument("--timing", choices=TIMINGS, default=None, help="slerp time function")
    p.add_argument("--base", choices=BASES, default=None, help=_BASE_HELP)
    p.add_argument(
        "--param",
        action="append",
        metavar="NAME=VALUE",
        help="set an FMU parameter (repeatable), e.g. --param delay=0.1",
    )
    p.add_argument("--stop", type=float, required=True, help="stop time (s)")
    p.add_argument("--step", type=float, required=True, help="communication step (s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("-o", "--output", required=True, help="result CSV")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "plot",
        help="plot a result CSV to a PNG",
        description="Plot quaternion components and body rates against time "
        "(headless), marking sample instants and shading "
        "intervals flagged ambiguous.",
    )
    p.add_argument(
        "result",
        help="result CSV (from simulate or interpolate) or any table, "
        "or a sweep result (.parquet: histograms and scatter)",
    )
    p.add_argument("-o", "--output", required=True, help="output PNG")
    p.add_argument(
        "--samples",
        metavar="TABLE",
        help="table whose sample instants are marked (default: where the `samples` column changes)",
    )
    p.add_argument(
        "--size", default="1200x800", metavar="WxH", help="image size in pixels (default: 1200x800)"
    )
    p.add_argument("--title", default=None, help="figure title")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser(
        "crosscheck",
        help="write the FMI Cross-Check style export",
        description="Write the FMU, its reference inputs and results in the "
        "layout of the FMI Cross-Check repository.",
    )
    p.add_argument("--dest", default="crosscheck", help="output directory (default: crosscheck)")
    p.add_argument("--fmu", default=None, help="the FMU (default: build or use dist/Attitude.fmu)")
    p.set_defaults(func=cmd_crosscheck)

    p = sub.add_parser(
        "sweep",
        help="Monte Carlo / parameter sweep on Dask",
        description="Run the sweep of SPEC.toml (docs/sweep.md) on a local Dask "
        "cluster or an existing one; write one row per run to "
        "Parquet and print a summary. The same spec and output "
        "resume a stopped sweep.",
    )
    p.add_argument("spec", help="the sweep spec (TOML)")
    p.add_argument("--runs", type=int, default=None, help="run count (default: the spec's)")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="K",
        help="worker processes of the local cluster (default: one per core; "
        "0: run in this process without Dask)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of an existing Dask scheduler (tcp://host:8786)",
    )
    p.add_argument(
        "--output",
        "-o",
        default=None,
        metavar="RESULT.parquet",
        help="result file (default: the spec's name with .parquet, here)",
    )
    p.add_argument(
        "--rerun",
        default=None,
        metavar="IDS",
        help="run only these ids again, e.g. 17,42,100-110 (rows replaced)",
    )
    p.add_argument("--chunk", type=int, default=None, help="runs per Dask task")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
    return parser


#: Subcommands that load the FMU's library into this process.
_HOSTS_FMU = ("simulate", "crosscheck", "sweep")


def main(argv=None) -> int:
    """Run the command; returns the exit status (argparse exits 2 on bad usage).

    ``simulate`` and ``crosscheck`` run the FMU in this process and so end
    it through :func:`attitude_fmu.fmu_tools.exit_now` instead of returning
    (pythonfmu's library crashes a Python host at interpreter exit).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    code = _run(args)
    if args.command in _HOSTS_FMU:
        from .fmu_tools import exit_now

        exit_now(code)
    return code


def _run(args) -> int:
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bad input file or a failed run: one line, no traceback
        if os.environ.get("ATTITUDE_FMU_DEBUG"):
            raise
        print(f"{PROG} {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
