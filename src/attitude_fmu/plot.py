"""Plots of attitude results (matplotlib, headless ``Agg`` backend).

:func:`plot_result` draws the quaternion components ``q1..q4`` (scalar last)
and the body rates ``w1..w3`` (rad/s, body axes) against time, marks the
sample instants, and shades the intervals flagged ``ambiguous`` (and, more
lightly, ``extrapolating``). It reads any table :func:`attitude_fmu.tables.
read_table` reads: the CSV written by ``attitude-fmu simulate`` (columns
``time, q[1..4], w[1..3], ambiguous, extrapolating, samples, accepted, rejected``), by
``attitude-fmu interpolate``, or a CSV / AEM table itself.

Imported lazily by the command line; the library never imports matplotlib.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_result"]

#: Default image size in pixels (width, height) and resolution.
DEFAULT_SIZE = (1200, 800)
DPI = 100

_Q_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
_W_COLORS = ("tab:purple", "tab:brown", "tab:cyan")


def _runs(flag):
    """(start, stop) index pairs of the runs where ``flag`` is true."""
    f = np.asarray(flag, dtype=bool)
    if f.size == 0:
        return []
    edges = np.diff(np.r_[0, f.astype(np.int8), 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))


def _column(table, *names):
    for key, col in table.columns.items():
        if key.strip().lower() in names:
            return np.asarray(col)
    return None


def plot_result(result, output, *, samples=None, size=DEFAULT_SIZE, title=None) -> Path:
    """Plot a result table to a PNG of exactly ``size`` pixels.

    Parameters
    ----------
    result : str or path-like or AttitudeTable
        The result (see the module docstring).
    output : str or path-like
        The PNG to write.
    samples : str or path-like or AttitudeTable or array_like, optional
        Sample instants to mark: a table (its times) or times (s). Default:
        where the result's ``samples`` column changes, else the result's own
        rows when it has no such column and at most 200 rows.
    size : (int, int)
        Image width and height in pixels.
    title : str, optional
        Figure title (default: the result's file name).

    Returns
    -------
    Path
        ``output``.
    """
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from .tables import AttitudeTable, read_table

    tab = result if isinstance(result, AttitudeTable) else read_table(result)
    name = Path(result).name if not isinstance(result, AttitudeTable) else (tab.source or "table")
    t = tab.t
    if samples is None:
        counter = _column(tab, "samples")
        if counter is not None:
            c = counter.astype(float)
            ts = t[np.flatnonzero(np.diff(np.r_[c[0] if c.size else 0.0, c]) != 0.0)]
            if c.size and c[0] > 0:
                ts = np.r_[t[0], ts]
        elif len(t) <= 200:
            ts = t
        else:
            ts = np.empty(0)
    elif isinstance(samples, AttitudeTable):
        ts = samples.t
    elif isinstance(samples, (str, Path)):
        ts = read_table(samples).t
    else:
        ts = np.asarray(samples, dtype=float).ravel()
    ts = np.unique(ts[(ts >= t.min()) & (ts <= t.max())]) if t.size else ts

    width, height = (int(size[0]), int(size[1]))
    nrow = 2 if tab.w is not None else 1
    fig, axes = plt.subplots(nrow, 1, sharex=True, squeeze=False,
                             figsize=(width / DPI, height / DPI), dpi=DPI)
    axes = axes[:, 0]
    try:
        ax = axes[0]
        for k in range(4):
            ax.plot(t, tab.q[:, k], color=_Q_COLORS[k], lw=1.4,
                    label=f"q{k + 1}" + (" (scalar)" if k == 3 else ""))
        if ts.size:
            for k in range(4):
                ax.plot(ts, np.interp(ts, t, tab.q[:, k]), "o", ms=3.5, color=_Q_COLORS[k],
                        mec="k", mew=0.4, label="samples" if k == 0 else None, zorder=3)
        ax.set_ylabel("quaternion [x, y, z, w]")
        ax.set_ylim(-1.08, 1.08)
        if tab.w is not None:
            axw = axes[1]
            for k in range(3):
                axw.plot(t, tab.w[:, k], color=_W_COLORS[k], lw=1.4, label=f"w{k + 1}")
            if ts.size:
                for k in range(3):
                    axw.plot(ts, np.interp(ts, t, tab.w[:, k]), "o", ms=3.0, color=_W_COLORS[k],
                             mec="k", mew=0.4, zorder=3)
            axw.set_ylabel("body rate (rad/s)")
        amb = _column(tab, "ambiguous")
        ext = _column(tab, "extrapolating")
        shaded = []
        for flag, color, alpha, label in ((ext, "0.6", 0.15, "extrapolating"),
                                          (amb, "tab:red", 0.18, "ambiguous")):
            if flag is None:
                continue
            for i0, i1 in _runs(np.asarray(flag, dtype=float) != 0.0):
                # a flag at row i covers the interval up to the next row
                x0, x1 = t[i0], t[min(i1 + 1, len(t) - 1)]
                if x1 <= x0:
                    x1 = x0 + (t[-1] - t[0]) * 1e-3 if len(t) > 1 else x0 + 1.0
                for a in axes:
                    a.axvspan(x0, x1, color=color, alpha=alpha, lw=0,
                              label=label if (a is axes[0] and label not in shaded) else None)
                shaded.append(label)
        for a in axes:
            a.grid(True, alpha=0.3)
            a.legend(loc="upper right", fontsize=8, ncol=4, framealpha=0.85)
        axes[-1].set_xlabel("time (s)" + (f" from {tab.epoch}" if tab.epoch else ""))
        fig.suptitle(title if title is not None else name)
        fig.tight_layout()
        output = Path(output)
        fig.savefig(output, dpi=DPI, format="png")
    finally:
        plt.close(fig)
    return output
