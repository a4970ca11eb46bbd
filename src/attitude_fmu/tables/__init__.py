"""Attitude tables: CSV and CCSDS AEM (KVN) files in and out.

One in-memory form, :class:`AttitudeTable`, in the conventions of the whole
package:

* ``t`` : seconds from ``epoch`` (float64, strictly increasing per segment);
* ``q`` : quaternions ``[x, y, z, w]``, scalar LAST, Hamilton, describing the
  attitude of the body relative to the reference frame
  (``v_ref = R(q) v_body``, "reference to body");
* ``w`` : body rate in BODY axes, rad/s, with ``q' = 1/2 q (x) [w, 0]``
  (or ``None`` when the file carries no rates).

Every conversion from another convention (scalar-first exports, CCSDS AEM
``QUATERNION_TYPE``/``ATTITUDE_DIR``, rates in deg/s or in reference axes,
quaternion derivatives) happens in this module and nowhere else.

:func:`read_table` chooses the format from the content (a file whose first
non-blank line is ``CCSDS_AEM_VERS = ...`` is an AEM) or the extension;
:func:`write_table` chooses it from the extension (``.csv`` or ``.aem``).
A malformed file raises ``ValueError`` whose message names the file, the
line number and what was expected; nothing is silently dropped.

The package: ``_table.py`` (the table), ``csv.py`` and ``aem.py`` (the
formats, columnar: see ``docs/data.md``), ``_epoch.py`` (epochs and leap
seconds, scalar and vectorized), ``_text.py`` (bounded block-wise text I/O).
:class:`SegmentedInterpolator` lives in :mod:`attitude_fmu.interpolation.segmented` and is
re-exported here.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from ..interpolation.segmented import SegmentedInterpolator
from ._table import AttitudeTable, _concat, identity_metadata  # noqa: F401 (_concat: the CLI)
from .aem import AemWriter, _read_aem, read_aem, write_aem  # noqa: F401
from .csv import CsvWriter, _csv_chunks, _times_file, read_csv, write_csv  # noqa: F401

__all__ = [
    "AttitudeTable",
    "SegmentedInterpolator",
    "read_table",
    "write_table",
    "read_csv",
    "write_csv",
    "read_aem",
    "write_aem",
    "identity_metadata",
    "iter_chunks",
    "replace_atomically",
]


def _is_aem(path: Path) -> bool:
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as f:
            for _ in range(1000):
                line = f.readline(4096)
                if not line:
                    break
                s = line.strip()
                if not s:
                    continue
                return s.upper().startswith("CCSDS_AEM_VERS") or s.startswith("<")
    except OSError:
        return path.suffix.lower() == ".aem"
    return path.suffix.lower() == ".aem"


def _kind(path, scalar_first):
    """``(Path, is an AEM)`` of a table file that exists; ``scalar_first`` refused for an AEM."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    aem = _is_aem(path)
    if aem and scalar_first:
        raise ValueError(
            f"{path}: `scalar_first` applies to CSV files only; an AEM states its own quaternion order."
        )
    return path, aem


def read_table(
    path: str | os.PathLike, *, scalar_first: bool = False, body_frame: str | None = None, strict: bool = True
) -> AttitudeTable:
    """Read a CSV or CCSDS AEM (KVN) attitude table.

    Parameters
    ----------
    path : str or path-like
        The file. It is an AEM when its first non-blank line starts with
        ``CCSDS_AEM_VERS`` (or its extension is ``.aem``), a CSV otherwise.
    scalar_first : bool
        CSV only: the four quaternion columns are ``[w, x, y, z]``
        (scalar first) instead of ``[x, y, z, w]``.
    body_frame : str, optional
        AEM only: the name of the body frame (``REF_FRAME_A`` or
        ``REF_FRAME_B``'s value) when it cannot be told from the names.
    strict : bool
        AEM only: False reads data epochs outside ``START_TIME`` ..
        ``STOP_TIME`` and a useable span beyond the data, with a warning
        (see :func:`read_aem`).

    Returns
    -------
    AttitudeTable
        In this package's conventions (see the module docstring).

    Raises
    ------
    ValueError
        A malformed file: the message names the file, the line and what was
        expected.
    FileNotFoundError
        No such file.
    """
    path, aem = _kind(path, scalar_first)
    if aem:
        return read_aem(path, body_frame=body_frame, strict=strict)
    return read_csv(path, scalar_first=scalar_first)


def iter_chunks(path, on_chunk, *, scalar_first=False, body_frame=None, strict=True) -> None:
    """Read a table a block of samples at a time, without holding it whole.

    ``on_chunk(k, table, last)`` is called with consecutive pieces of segment
    ``k`` (``AttitudeTable``, times from the file's epoch as :func:`read_table`
    gives them, each checked as :func:`read_table` checks it), then once with
    ``(k, None, True)`` at the end of the segment. A piece's ``useable``
    attribute holds the segment's ``(USEABLE_START, USEABLE_STOP)`` in s
    (``None`` when the file gives none). Checks that need the whole segment
    (the useable span against the data, the interpolation degree against the
    count) run at its end, before ``last``. Errors are those of
    :func:`read_table`; memory is proportional to a block (4 MiB of text).
    """
    path, aem = _kind(path, scalar_first)
    if aem:
        with open(path, "rb") as f:
            _read_aem(f, path, body_frame, strict, on_chunk=on_chunk)
        return
    _csv_chunks(path, scalar_first, on_chunk)


def replace_atomically(path, write):
    """Call ``write(tmp)`` on a temporary file next to ``path``, then rename it to ``path``.

    A run killed (or failing) before the end leaves ``path`` as it was, and
    no file that looks complete; the temporary file (``.NAME.PID.tmpEXT``, in
    the same directory, the same extension) is removed on an error. Returns
    ``path``.
    """
    import os

    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    return path


def write_table(table: AttitudeTable, path: str | os.PathLike, **options) -> Path:
    """Write ``table`` as CSV (``.csv``) or CCSDS AEM KVN (``.aem``), chosen by extension.

    ``options`` go to :func:`write_csv` or :func:`write_aem`. The file is
    written under a temporary name and renamed into place at the end
    (:func:`replace_atomically`): a killed run leaves no partial table.
    Returns the path.
    """
    path = Path(path)
    ext = path.suffix.lower()
    writer: Callable[..., Path]
    if ext == ".csv":
        writer = write_csv
    elif ext == ".aem":
        writer = write_aem
    else:
        raise ValueError(f"{path}: unknown table extension {ext!r}; expected '.csv' or '.aem'.")
    replace_atomically(path, lambda tmp: writer(table, tmp, **options))
    return path
