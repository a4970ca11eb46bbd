"""Demo that ./build.sh runs: Attitude.fmu under fmpy on streamed samples.

Samples of a spin-plus-coning motion (spin 2 rad/s about body z, coning at
0.3 rad about reference z at 0.7 rad/s) at 5 Hz are streamed through
``sample.*``:

* one sample ahead (a look-ahead producer) with ``method = hermite``: true
  interpolation, C1 rate;
* on time (a real-time producer), the same method: propagated past the
  newest sample (``extrapolating`` true), the output jumps back onto each
  sample as it arrives.

Writes ``out/demo.csv`` (both runs and the analytic truth) and
``out/demo.png`` (q[1..4] and w[1..3] against time, sample instants marked).
Conventions: quaternion [x, y, z, w] scalar last, reference to body; body
rates in rad/s.

Usage::

    .venv/bin/python examples/demo.py [--fmu dist/Attitude.fmu] [--out out]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from attitude_fmu.fmu_tools import build_fmu, sample_inputs, simulate, spin_coning
from attitude_fmu.testing import angle_error

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.2  # s, sample period (5 Hz)
STEP = 0.005  # s, communication step
STOP = 4.0  # s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmu", default=str(ROOT / "dist" / "Attitude.fmu"))
    ap.add_argument("--out", default=str(ROOT / "out"))
    args = ap.parse_args(argv)
    fmu = Path(args.fmu)
    if not fmu.is_file():
        fmu = build_fmu(fmu.parent)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    t = PERIOD * np.arange(int(round(STOP / PERIOD)) + 3)
    q, w = spin_coning(t)
    runs = {
        "lookahead": simulate(
            fmu,
            inputs=sample_inputs(t, q, w, ahead=1),
            method="hermite",
            stop=STOP,
            step=STEP,
            progress=False,
        ),
        "causal": simulate(
            fmu,
            inputs=sample_inputs(t, q, w, ahead=0),
            method="hermite",
            stop=STOP,
            step=STEP,
            progress=False,
        ),
    }
    time = runs["lookahead"]["time"]
    qt, wt = spin_coning(time)

    csv_path = out / "demo.csv"
    with open(csv_path, "w", newline="", encoding="utf-8") as f:
        wr = csv.writer(f, lineterminator="\n")
        cols = [f"q[{i}]" for i in range(1, 5)] + [f"w[{i}]" for i in range(1, 4)]
        wr.writerow(
            ["time"]
            + [f"truth.{c}" for c in cols]
            + [f"{r}.{c}" for r in runs for c in cols + ["extrapolating"]]
        )
        for n, tn in enumerate(time):
            row = [repr(float(tn))] + [repr(float(x)) for x in np.r_[qt[n], wt[n]]]
            for r in runs.values():
                row += [repr(float(r[c][n])) for c in cols] + [str(int(r["extrapolating"][n]))]
            wr.writerow(row)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    colors = ["C0", "C1", "C2", "C3"]
    inside = t <= STOP
    for i in range(4):
        axes[0].plot(
            time,
            runs["lookahead"][f"q[{i + 1}]"],
            color=colors[i],
            lw=1.5,
            label=f"q[{i + 1}] hermite, one sample ahead",
        )
        axes[0].plot(time, runs["causal"][f"q[{i + 1}]"], color=colors[i], lw=0.8, ls="--")
        axes[0].plot(t[inside], q[inside, i], "o", color=colors[i], ms=4)
    for i in range(3):
        axes[1].plot(time, runs["lookahead"][f"w[{i + 1}]"], color=colors[i], lw=1.5, label=f"w[{i + 1}]")
        axes[1].plot(time, runs["causal"][f"w[{i + 1}]"], color=colors[i], lw=0.8, ls="--")
        axes[1].plot(t[inside], w[inside, i], "o", color=colors[i], ms=4)
    for ax in axes:
        for tk in t[inside]:
            ax.axvline(tk, color="0.85", lw=0.6, zorder=0)
        ax.grid(False)
    axes[0].set_ylabel("q (scalar last)")
    axes[1].set_ylabel("body rate w (rad/s)")
    axes[1].set_xlabel("time (s)")
    axes[0].set_title(
        "Attitude.fmu: samples (dots, grey lines) at 5 Hz; solid: hermite one "
        "sample ahead; dashed: causal (extrapolated)",
        fontsize=9,
    )
    axes[0].legend(fontsize=7, ncol=2, loc="lower left")
    fig.tight_layout()
    png_path = out / "demo.png"
    fig.savefig(png_path, dpi=120)

    qa = np.stack([runs["lookahead"][f"q[{i}]"] for i in range(1, 5)], axis=-1)
    err = angle_error(qa, qt)
    print(
        f"{csv_path}\n{png_path}\nhermite one sample ahead: max attitude error "
        f"{err.max():.2e} rad against the analytic motion"
    )
    return 0


if __name__ == "__main__":
    from attitude_fmu.fmu_tools import exit_now

    exit_now(main())  # not a plain exit: pythonfmu's library crashes Python hosts at exit
