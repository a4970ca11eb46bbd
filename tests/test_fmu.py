"""Attitude.fmu under fmpy, libcosimpy and ecospy, against an analytic truth.

The truth is a spin-plus-coning motion with its exact body rate
(:func:`attitude_fmu.fmu_tools.spin_coning`); samples of it at 10 Hz are
streamed through ``sample.*`` while the FMU steps at 1 ms (where continuity is
checked) or 10 ms (elsewhere, to keep the run short). The FMU is built once
per session; libcosimpy, ecospy and the bad-input cases run in subprocesses.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmu_helpers import OUT_NAMES, att_angle, quats, rates, run_host, run_script
from numpy.testing import assert_allclose

from attitude_fmu.fmu_tools import build_fmu, sample_inputs, simulate, spin_coning, validate_fmu

PERIOD = 0.1  # s, sample period (10 Hz)
FINE = 1e-3  # s, communication step where continuity is checked
COARSE = 1e-2  # s, communication step elsewhere
STOP = 2.0  # s
SPIN = 2.0  # rad/s, spin of the truth about body z
# Accuracy of each method on this motion at 10 Hz (attitude rad, rate rad/s).
# Position-only methods are second order: error ~ T^2/8 |d^2 phi/dt^2| with
# |d^2 phi/dt^2| ~ |w|^2 ~ 4.5 rad/s^2 here -> 5e-3 * 0.06 ~ 3e-4 rad; their
# rate is first order (~ T/2 |dw/dt| ~ 1e-2 rad/s). Hermite on rates is fourth
# order: ~ T^4/384 |q''''| (|q''''| ~ |w|^4 / 16 ~ 1.3) ~ 3e-7 rad bound; 9.4e-8 measured.
ACCURACY = {
    "linear": (5e-4, 2e-2),
    "slerp": (5e-4, 2e-2),
    "squad": (5e-4, 2e-2),
    "hermite": (3e-7, 5e-6),
    "polynomial": (3e-7, 5e-6),
}
# rad, slack of the per-step bound |w| dt: rounding, and |w| peaking inside a
# step rather than at its ends (O(|d2w/dt2| dt^3) ~ 1e-9 * 1e-3; 2e-13 measured)
ROUNDING = 1e-12
CONTINUITY = 1e-9  # rad/s, largest rate jump at a sample time allowed for hermite
SAME = 1e-15  # table run vs streamed run (absolute, unit quaternion / rad/s)
HOSTS = 1e-12  # libcosimpy / ecospy vs fmpy (absolute)


def sample_times(stop=STOP, extra=3):
    return PERIOD * np.arange(int(round(stop / PERIOD)) + extra)


@pytest.fixture(scope="session")
def fmu(tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("fmu"))


@pytest.fixture(scope="session")
def samples():
    t = sample_times()
    q, w = spin_coning(t, spin=SPIN)
    return t, q, w


def lookahead_run(fmu, samples, method, step=FINE, stop=STOP, **params):
    t, q, w = samples
    return simulate(
        fmu,
        inputs=sample_inputs(t, q, w, ahead=1),
        method=method,
        stop=stop,
        step=step,
        parameters=params or None,
        progress=False,
    )


# ---------------------------------------------------------------- description
def test_model_description_is_valid_and_complete(fmu):
    assert validate_fmu(fmu) == []
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        names = z.namelist()
    # the FMU's own copy of the library, under a private name (tests/test_fmu_packaging.py)
    assert any(n.startswith("resources/_attitude_fmu_") and n.endswith("/stream.py") for n in names)
    cs = root.find("CoSimulation")
    assert cs.get("needsExecutionTool") == "false"
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    assert {"s", "rad/s", "N.m", "kg.m2"} <= units
    assert root.find("DefaultExperiment") is not None
    assert root.find("TypeDefinitions") is None  # no Enumeration: libcosim/Ecos cannot set one
    svs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    expected = (
        [
            "torque[1]",
            "torque[2]",
            "torque[3]",
            "sample.t",
            "method",
            "timing",
            "base",
            "degree",
            "table",
            "delay",
            "ambiguous",
            "extrapolating",
            "samples",
            "accepted",
            "rejected",
        ]
        + [f"sample.q[{i}]" for i in range(1, 5)]
        + [f"sample.w[{i}]" for i in range(1, 4)]
        + [f"J[{i},{j}]" for i in range(1, 4) for j in range(1, 4)]
        + [f"q0[{i}]" for i in range(1, 5)]
        + [f"w0[{i}]" for i in range(1, 4)]
        + OUT_NAMES
    )
    assert set(expected) == set(svs)
    for name, sv in svs.items():
        assert len(sv.get("description", "")) > 15, name
    for name in ("method", "timing", "base", "table"):
        assert svs[name].find("String") is not None and svs[name].get("variability") == "fixed"
    assert svs["degree"].find("Integer") is not None
    unit_of = {n: sv[0].get("unit") for n, sv in svs.items()}
    for n in ["w[1]", "sample.w[2]", "w0[3]"]:
        assert unit_of[n] == "rad/s"
    assert unit_of["torque[1]"] == "N.m" and unit_of["J[2,3]"] == "kg.m2"
    assert unit_of["sample.t"] == "s" and unit_of["delay"] == "s"
    index = {sv.get("name"): str(k + 1) for k, sv in enumerate(root.find("ModelVariables"))}
    outs = [u.get("index") for u in root.find("ModelStructure/Outputs")]
    init = [u.get("index") for u in root.find("ModelStructure/InitialUnknowns")]
    assert sorted(outs) == sorted(
        index[n] for n in OUT_NAMES + ["ambiguous", "extrapolating", "samples", "accepted", "rejected"]
    )
    assert init == outs


def test_build_without_the_fmu_source_says_what_is_missing(monkeypatch, tmp_path):
    from attitude_fmu import fmu_tools

    monkeypatch.setattr(fmu_tools, "_ROOT", tmp_path)
    with pytest.raises(FileNotFoundError, match=r"fmu/Attitude\.py.*source checkout"):
        fmu_tools.build_fmu(tmp_path / "dist")


# ---------------------------------------------------------------- streaming
@pytest.mark.parametrize("method", list(ACCURACY))
def test_streamed_lookahead_matches_truth(fmu, samples, method):
    res = lookahead_run(fmu, samples, method)
    assert res["time"][-1] == pytest.approx(STOP)
    q, w = quats(res), rates(res)
    qt, wt = spin_coning(res["time"], spin=SPIN)
    tol_q, tol_w = ACCURACY[method]
    assert att_angle(q, qt).max() < tol_q
    assert np.abs(w - wt).max() < tol_w
    assert not res["extrapolating"][1:].any()
    assert not res["ambiguous"].any()
    # flat memory: only the method's window (plus the interval being output) is held
    assert res["samples"].max() <= 5
    # no step rotates the body by more than |w| dt
    step_angle = att_angle(q[1:], q[:-1])
    dt = np.diff(res["time"])
    wmax = np.maximum(np.linalg.norm(w[1:], axis=1), np.linalg.norm(w[:-1], axis=1))
    assert np.all(step_angle <= wmax * dt + ROUNDING)
    # the output quaternion is sign-continuous and unit
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0.0)
    assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15 * 4)


@pytest.mark.parametrize("method", ["hermite", "polynomial"])
def test_base_parameter_gives_the_library_base(fmu, samples, method):
    """``base`` reaches every interval: the FMU equals the library's Interpolator with that base."""
    from attitude_fmu.interpolation import BASES, Interpolator

    t, q, w = samples
    errors = {}
    for base in BASES:
        res = lookahead_run(fmu, samples, method, base=base)
        tq = res["time"][1:]  # (the first output, at t = 0, is the first sample itself)
        degree = {"degree": 3} if method == "polynomial" else {}  # the FMU's default degree
        ql, wl = Interpolator(t, q, w, method, base=base, **degree)(tq)
        assert att_angle(quats(res)[1:], ql).max() < 1e-12, base
        assert np.abs(rates(res)[1:] - wl).max() < 1e-10, base
        errors[base] = att_angle(quats(res), spin_coning(res["time"], spin=SPIN)[0]).max()
    # the default is exact on spin plus coning, the verbatim (SPICE) form is not (7.6e-8 rad here)
    assert errors["two_sided"] < 1e-12 and errors["verbatim"] > 1e-8


def _right_limit(res, k_index, n=4):
    """Cubic extrapolation to time index k from the n outputs after it."""
    t = res["time"][k_index + 1 : k_index + 1 + n]
    w = rates(res)[k_index + 1 : k_index + 1 + n]
    t0 = res["time"][k_index]
    # Lagrange extrapolation (exact for cubics): error ~ h^4 |w''''| ~ 1e-12 * 16
    out = np.zeros(3)
    for i in range(n):
        li = np.prod([(t0 - t[j]) / (t[i] - t[j]) for j in range(n) if j != i])
        out += li * w[i]
    return out


def test_hermite_rate_has_no_jump_at_sample_times(fmu, samples):
    res = {m: lookahead_run(fmu, samples, m) for m in ("hermite", "slerp")}
    for method, r in res.items():
        jumps = []
        for tk in samples[0][1 : int(STOP / PERIOD) - 1]:
            k = int(np.argmin(np.abs(r["time"] - tk)))
            assert abs(r["time"][k] - tk) < 1e-12
            # the output at tk ends the interval before tk (the next sample has not
            # arrived); the rate just after comes from the next interval
            jumps.append(np.abs(rates(r)[k] - _right_limit(r, k)).max())
        if method == "hermite":
            assert max(jumps) < CONTINUITY
        else:  # the measure sees slerp's rate jumps: the test can fail
            assert min(jumps) > 1e3 * CONTINUITY


def test_table_run_equals_streamed_run(fmu, samples, tmp_path):
    from attitude_fmu.tables import AttitudeTable, write_table

    t, q, w = samples
    path = write_table(AttitudeTable(t, q, w), tmp_path / "coning.csv")
    for method in ("hermite", "slerp"):
        streamed = lookahead_run(fmu, samples, method, stop=1.0)
        table = simulate(fmu, table=path, method=method, stop=1.0, step=FINE, progress=False)
        # at t = 0 the streamed FMU holds one sample only (the next arrives with the
        # first step) and outputs that sample's rate; slerp's own rate differs there
        first = 0 if method == "hermite" else 1
        assert_allclose(quats(table), quats(streamed), rtol=0, atol=SAME)
        assert_allclose(rates(table)[first:], rates(streamed)[first:], rtol=0, atol=SAME)
        assert not table["extrapolating"].any()
    # the same samples as a CCSDS AEM (rates in deg/s in the file: converted
    # back to rad/s with a rounding of a few 1e-17, so not bit-equal)
    aem = write_table(AttitudeTable(t, q, w, epoch="2026-01-01T00:00:00"), tmp_path / "c.aem")
    from_aem = simulate(fmu, table=aem, method="hermite", stop=1.0, step=COARSE, progress=False)
    from_csv = simulate(fmu, table=path, method="hermite", stop=1.0, step=COARSE, progress=False)
    assert_allclose(quats(from_aem), quats(from_csv), rtol=0, atol=1e-14)
    assert_allclose(rates(from_aem), rates(from_csv), rtol=0, atol=1e-14)


def test_causal_stream_extrapolates_and_delay_gives_the_shifted_lookahead(fmu, samples):
    t, q, w = samples
    causal = simulate(
        fmu, inputs=sample_inputs(t, q, w, ahead=0), method="hermite", stop=1.0, step=COARSE, progress=False
    )
    # the output is propagated from the newest sample at its rate; the output at
    # t_k is computed in the step that ends there, before sample k arrives
    tt = causal["time"]
    assert causal["extrapolating"].all()
    k = np.maximum(np.ceil(tt / PERIOD - 1e-9).astype(int) - 1, 0)
    from attitude_fmu import _scalar as S

    coast = np.array([S.coast(tuple(q[i]), tuple(w[i]), tt[n] - t[i]) for n, i in enumerate(k)])
    assert att_angle(quats(causal), coast).max() < 1e-12
    assert_allclose(rates(causal), w[k], atol=1e-15)
    # with delay = one period the output is exact interpolation, shifted by it
    delayed = simulate(
        fmu,
        inputs=sample_inputs(t, q, w, ahead=0),
        method="hermite",
        stop=1.5,
        step=COARSE,
        parameters={"delay": PERIOD},
        progress=False,
    )
    ahead = lookahead_run(fmu, samples, "hermite", step=COARSE, stop=1.4)
    shift = int(round(PERIOD / COARSE))
    assert_allclose(delayed["time"][shift:], ahead["time"] + PERIOD, atol=1e-12)
    assert_allclose(quats(delayed)[shift:], quats(ahead), rtol=0, atol=HOSTS)
    assert_allclose(rates(delayed)[shift:], rates(ahead), rtol=0, atol=HOSTS)
    assert not delayed["extrapolating"][shift + 1 :].any()


def test_propagate_from_rest_with_constant_torque_matches_closed_form(fmu):
    # torque along a principal axis of an anisotropic body, from rest: a rotation
    # about that fixed axis with theta = tau t^2 / (2 I), w = tau t / I
    inertia = {"J[1,1]": 3.0, "J[2,2]": 2.0, "J[3,3]": 1.5}
    tau, I = 0.4, 2.0
    inputs = np.array(
        [(0.0, 0.0, tau, 0.0), (10.0, 0.0, tau, 0.0)],
        dtype=[("time", float), ("torque[1]", float), ("torque[2]", float), ("torque[3]", float)],
    )
    res = simulate(
        fmu, inputs=inputs, method="propagate", stop=2.0, step=COARSE, parameters=inertia, progress=True
    )  # the bar shows only after 1 s
    tt = res["time"]
    theta = tau * tt**2 / (2.0 * I)
    expected = np.stack([np.zeros_like(tt), np.sin(theta / 2), np.zeros_like(tt), np.cos(theta / 2)], axis=-1)
    # RKMK4 is exact for a rate linear in time about a fixed axis, up to rounding
    assert att_angle(quats(res), expected).max() < 1e-12
    assert_allclose(rates(res)[:, 1], tau * tt / I, rtol=0, atol=1e-12)
    assert_allclose(rates(res)[:, [0, 2]], 0.0, atol=1e-15)
    assert res["extrapolating"].all()


def _spin_inputs(spin, n=12):
    t = PERIOD * np.arange(n)
    q = np.stack([0 * t, 0 * t, np.sin(spin * t / 2), np.cos(spin * t / 2)], axis=-1)
    w = np.tile([0.0, 0.0, spin], (t.size, 1))
    return sample_inputs(t, q, w, ahead=1)


def test_ambiguous_flags_intervals_faster_than_pi_per_sample(fmu):
    # 30 rad/s about body z at 10 Hz: 3 rad per interval, beyond the 0.9 pi
    # the short way of positions alone can vouch for: slerp flags it
    res = simulate(fmu, inputs=_spin_inputs(30.0), method="slerp", stop=1.0, step=COARSE, progress=False)
    assert res["ambiguous"][1:].all()
    # 40 rad/s: 4 rad per interval (> pi). Positions alone alias it to the
    # 2.28 rad short way, the wrong way round; with the rates hermite flags
    # the interval (|w| T > pi) and follows the true spin
    spin = 40.0
    runs = {
        m: simulate(fmu, inputs=_spin_inputs(spin), method=m, stop=1.0, step=COARSE, progress=False)
        for m in ("slerp", "hermite")
    }
    assert runs["hermite"]["ambiguous"][1:].all()
    tt = runs["hermite"]["time"]
    truth = np.stack([0 * tt, 0 * tt, np.sin(spin * tt / 2), np.cos(spin * tt / 2)], axis=-1)
    # right branch; a cubic in the components at 4 rad per interval is good to
    # ~1e-2 rad (the library's accuracy there; the wrong way round is ~2 rad off)
    assert att_angle(quats(runs["hermite"]), truth).max() < 2e-2
    assert att_angle(quats(runs["slerp"]), truth).max() > 1.0
    # the coning motion (|w| T ~ 0.2 rad) is never flagged
    ts = sample_times(1.0)
    slow = lookahead_run(fmu, (ts, *spin_coning(ts, spin=SPIN)), "slerp", step=COARSE, stop=1.0)
    assert not slow["ambiguous"].any()


# ---------------------------------------------------------------- other hosts
@pytest.mark.parametrize("host", ["host_libcosim", "host_ecos"])
def test_libcosim_and_ecos_give_the_fmpy_outputs(fmu, samples, host, tmp_path):
    t, q, w = samples
    inputs = sample_inputs(t, q, w, ahead=1)
    ref = simulate(fmu, inputs=inputs, method="hermite", stop=1.0, step=COARSE, progress=False)
    rows = run_host(host, fmu, inputs, {"method": "hermite"}, 1.0, COARSE, tmp_path)
    assert rows.shape == (len(ref) - 1, 8)
    assert_allclose(rows[:, 0], ref["time"][1:], atol=1e-12)
    fm = np.stack([ref[n] for n in OUT_NAMES], axis=-1)[1:]
    assert_allclose(rows[:, 1:], fm, rtol=0, atol=HOSTS)


# the C host and the Ecos command line: tests/test_fmu_hosts.py


def test_unconnected_sample_inputs_are_no_sample_in_libcosim_and_ecos(fmu):
    # neither host sets an input nobody connected: the plant coasts from q0, w0
    proc = run_script(f"""
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave
        from ecospy import EcosSimulation, EcosSimulationStructure
        ex = CosimExecution.from_step_size(step_size=10_000_000)
        i = ex.add_local_slave(local_slave=CosimLocalSlave(fmu_path={str(fmu)!r},
                                                           instance_name="att"))
        obs = CosimObserver.create_last_value()
        ex.add_observer(observer=obs)
        vr = {{v.name.decode(): v.reference for v in ex.slave_variables(i)}}
        ex.string_initial_value(i, vr["method"], "propagate")
        ex.real_initial_value(i, vr["w0[3]"], 1.0)
        for k in range(100):
            ex.step()
        print("LIBCOSIM", [obs.last_real_values(i, [vr[n]])[0] for n in ("q[3]", "q[4]", "w[3]")])
        ss = EcosSimulationStructure()
        ss.add_model("att", {str(fmu)!r})
        ss.add_parameter_set("init", {{"att::method": "propagate", "att::w0[3]": 1.0}})
        with EcosSimulation(structure=ss, step_size=0.01) as sim:
            sim.init(parameter_set="init")
            for k in range(100):
                sim.step()
            print("ECOS", [sim.get_real("att::" + n) for n in ("q[3]", "q[4]", "w[3]")])
            sim.terminate()
    """)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for tag in ("LIBCOSIM", "ECOS"):
        line = next(ln for ln in proc.stdout.splitlines() if ln.startswith(tag))
        values = json.loads(line.split(" ", 1)[1])
        # 1 s at 1 rad/s about z from identity; Ecos sums its time steps (rounding)
        assert_allclose(values, [np.sin(0.5), np.cos(0.5), 1.0], rtol=0, atol=1e-14)


@pytest.mark.parametrize("host", ["host_libcosim", "host_ecos"])
def test_a_bad_sample_under_libcosim_and_ecos_is_refused_and_the_host_survives(fmu, samples, host, tmp_path):
    t, q, w = samples
    inputs = sample_inputs(t, q, w, ahead=1)
    bad_from = 0.3  # s: from here on sample.q[2] is NaN
    inputs["sample.q[2]"][inputs["time"] >= bad_from] = np.nan
    inp, out = tmp_path / "in.npy", tmp_path / "out.npy"
    np.save(inp, inputs)
    proc = run_script(f"""
        import numpy as np, fmu_helpers
        fmu_helpers.{host}({str(fmu)!r}, np.load({str(inp)!r}), {{"method": "hermite"}}, 0.6,
                           {COARSE!r}, {str(out)!r})
        print("HOST-DONE")
    """)
    assert proc.returncode == 0 and "HOST-DONE" in proc.stdout, proc.stderr[-3000:]
    if host == "host_libcosim":  # libcosim prints the FMU's log; Ecos keeps it to itself
        assert "input sample.q[2] = nan is not finite; step refused." in proc.stdout
    rows = np.load(out)
    assert np.all(np.isfinite(rows))
    # the outputs stay those of the last step that was taken (libcosim stops
    # stepping, Ecos goes on calling doStep, which refuses every step)
    last_good = rows[np.isclose(rows[:, 0], bad_from)][0]
    after = rows[rows[:, 0] > bad_from + 1e-9]
    assert np.array_equal(after[:, 1:], np.tile(last_good[1:], (len(after), 1)))


# ---------------------------------------------------------------- FMU state
def _instance(fmu, tmp_path, name="att", params=None):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    unzip = extract(str(fmu), unzipdir=str(tmp_path / name))
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inst = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="Attitude", instanceName=name)
    inst.instantiate()
    inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    for k, v in (params or {}).items():
        if isinstance(v, str):
            inst.setString([vr[k]], [v])
        else:
            inst.setReal([vr[k]], [float(v)])
    return inst, vr


def _feed(inst, vr, values):
    names = list(values)
    inst.setReal([vr[n] for n in names], [values[n] for n in names])


def _step_all(inst, vr, inputs, t0, t1, h):
    from fmu_helpers import held_values

    out = []
    n = int(round((t1 - t0) / h))
    for k in range(n):
        t = t0 + k * h
        _feed(inst, vr, held_values(inputs, t))
        inst.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        out.append(inst.getReal([vr[m] for m in OUT_NAMES]) + [float(inst.getInteger([vr["samples"]])[0])])
    return np.array(out)


def test_state_save_restore_is_bit_identical(fmu, samples, tmp_path):
    from fmu_helpers import initial_values

    t, q, w = samples
    inputs = sample_inputs(t, q, w, ahead=1)
    inst, vr = _instance(fmu, tmp_path)
    _feed(inst, vr, initial_values(inputs, 0.0))
    inst.exitInitializationMode()
    h = COARSE
    _step_all(inst, vr, inputs, 0.0, 0.35, h)  # t1 = 0.35 s, mid-interval
    state = inst.getFMUstate()
    blob = inst.serializeFMUstate(state)
    first = _step_all(inst, vr, inputs, 0.35, 0.8, h)  # to t2, across 4 new samples
    inst.setFMUstate(state)
    again = _step_all(inst, vr, inputs, 0.35, 0.8, h)
    assert np.array_equal(first, again)  # bit-identical
    restored = inst.deSerializeFMUstate(blob)
    inst.setFMUstate(restored)
    third = _step_all(inst, vr, inputs, 0.35, 0.8, h)
    assert np.array_equal(first, third)
    inst.freeFMUstate(state)
    inst.freeFMUstate(restored)
    # the samples held are part of the state: a fresh instance restored from the
    # bytes continues exactly like the original
    other, vr2 = _instance(fmu, tmp_path, name="other")
    other.exitInitializationMode()
    st = other.deSerializeFMUstate(blob)
    other.setFMUstate(st)
    fourth = _step_all(other, vr2, inputs, 0.35, 0.8, h)
    assert np.array_equal(first, fourth)
    for i in (inst, other):
        i.terminate()
        i.freeInstance()


def test_instances_in_one_process_are_independent(fmu, samples, tmp_path):
    from fmu_helpers import initial_values

    t, q, w = samples
    inputs = sample_inputs(t, q, w, ahead=1)
    configs = {"a": {"method": "hermite"}, "b": {"method": "slerp", "delay": 0.05}, "c": {"method": "linear"}}
    alone = {}
    for name, params in configs.items():
        inst, vr = _instance(fmu, tmp_path, name=f"alone_{name}", params=params)
        _feed(inst, vr, initial_values(inputs, 0.0))
        inst.exitInitializationMode()
        alone[name] = _step_all(inst, vr, inputs, 0.0, 0.5, COARSE)
        inst.terminate()
        inst.freeInstance()
    insts = {}
    for name, params in configs.items():
        inst, vr = _instance(fmu, tmp_path, name=f"together_{name}", params=params)
        _feed(inst, vr, initial_values(inputs, 0.0))
        inst.exitInitializationMode()
        insts[name] = (inst, vr)
    together = {name: [] for name in configs}
    for k in range(50):  # interleaved, one step each in turn
        for name, (inst, vr) in insts.items():
            together[name].append(_step_all(inst, vr, inputs, k * COARSE, (k + 1) * COARSE, COARSE)[0])
    for name in configs:
        assert np.array_equal(np.array(together[name]), alone[name]), name
    assert not np.allclose(alone["a"], alone["b"])
    for inst, _ in insts.values():
        inst.terminate()
        inst.freeInstance()


# ---------------------------------------------------------------- bad inputs
_BAD_HOST = """
import json, numpy as np
from fmpy import simulate_fmu
from attitude_fmu.fmu_tools import sample_inputs, spin_coning
case = json.loads({case!r})
t = 0.1 * np.arange(6)
q, w = spin_coning(t)
inp = sample_inputs(t, q, w, ahead=1, torque=(0.0, 0.0, 0.0))
for name, row, value in case.get("poke", []):
    inp[name][row:] = value
for row, factor in case.get("scale", []):
    for i in range(1, 5):
        inp["sample.q[%d]" % i][row:] *= factor
res = None
try:
    res = simulate_fmu({fmu!r}, stop_time=0.4, output_interval=0.01, input=inp,
                       start_values=case.get("params", {{}}), debug_logging=True,
                       fmi_type="CoSimulation")
    # fmpy stops at a refused step (fmi2Discard, then fmi2Terminated = true)
    if abs(res["time"][-1] - 0.4) < 1e-9:
        print("SIM-COMPLETED", json.dumps([float(np.linalg.norm([res["q[%d]" % i][-1]
                                                                for i in range(1, 5)]))]))
    else:
        print("SIM-STOPPED at", res["time"][-1])
except Exception as exc:
    print("SIM-EXCEPTION", type(exc).__name__, exc)
print("HOST-OK")
"""

# name: (case, text that must be logged, whether the run completes)
BAD_CASES = {
    "nan_in_sample_q": (
        {"poke": [["sample.q[2]", 5, float("nan")]]},
        "sample.q[2] = nan is not finite",
        False,
    ),
    "inf_in_torque": ({"poke": [["torque[3]", 4, float("inf")]]}, "torque[3] = inf is not finite", False),
    "nan_in_sample_t": ({"poke": [["sample.t", 7, float("nan")]]}, "sample.t = nan is not finite", False),
    "zero_quaternion": (
        {"poke": [[f"sample.q[{i}]", 5, 0.0] for i in range(1, 5)]},
        "is a zero quaternion",
        False,
    ),
    "non_unit_quaternion": ({"scale": [[5, 2.0]]}, "normalized", True),
    "sample_t_backwards": ({"poke": [["sample.t", 7, 0.05]]}, "is older than the newest sample held", True),
    "missing_table": ({"params": {"table": "/nonexistent/samples.csv"}}, "no such file", False),
    "garbage_table": ({"params": {"table": "GARBAGE"}}, "cannot read it", False),
    "bad_inertia": ({"params": {"J[1,1]": -1.0}}, "positive definite", False),
    "unknown_method": (
        {"params": {"method": "cubic"}},
        "Unknown `method` 'cubic'; valid names: linear, slerp, hermite",
        False,
    ),
    "unknown_timing": ({"params": {"method": "slerp", "timing": "fast"}}, "Unknown `timing` 'fast'", False),
    "unknown_base": (
        {"params": {"base": "spice"}},
        "Unknown `base` 'spice'; valid bases are: verbatim, mean_rate, two_sided, auto",
        False,
    ),
}


@pytest.mark.parametrize("name", list(BAD_CASES))
def test_bad_input_is_logged_and_the_host_survives(fmu, tmp_path, name):
    case, message, completes = BAD_CASES[name]
    case = json.loads(json.dumps(case))
    if name == "garbage_table":
        garbage = tmp_path / "garbage.csv"
        garbage.write_bytes(b"\x00\x01 this is not, a table\nnope,nope\n")
        case["params"]["table"] = str(garbage)
    code = _BAD_HOST.format(case=json.dumps(case), fmu=str(fmu))
    proc = run_script(code)
    out = proc.stdout
    assert proc.returncode == 0, f"host died ({proc.returncode}):\n{out[-2000:]}\n{proc.stderr[-2000:]}"
    assert "HOST-OK" in out
    assert message in out, out[-3000:]
    assert ("SIM-COMPLETED" in out) == completes, out[-3000:]
    if completes:
        norm = json.loads(out.split("SIM-COMPLETED", 1)[1].splitlines()[0])[0]
        assert norm == pytest.approx(1.0, abs=1e-15 * 4)


def test_simulate_raises_when_the_fmu_refuses_a_step(fmu, capsys):
    with pytest.raises(
        RuntimeError,
        match=r"refused a step at t = 0.0 s: initialization "
        r"failed: Unknown `method` 'cubic'",
    ):
        simulate(fmu, method="cubic", stop=0.1, step=COARSE, progress=False)
    assert "[ERROR] initialization failed" in capsys.readouterr().out


# ---------------------------------------------------------------- export
def test_crosscheck_export(fmu, tmp_path):
    proc = run_script(f"""
        from attitude_fmu.fmu_tools import write_crosscheck
        for p in write_crosscheck({str(tmp_path / "cc")!r}, fmu_path={str(fmu)!r}):
            print("WROTE", p.name)
    """)
    assert proc.returncode == 0, proc.stderr[-3000:]
    wrote = {line.split()[1] for line in proc.stdout.splitlines() if line.startswith("WROTE")}
    assert wrote == {"Attitude.fmu", "Attitude_in.csv", "Attitude_ref.csv", "Attitude_ref.opt", "ReadMe.md"}
    cc = tmp_path / "cc"
    opt = dict(line.split(",") for line in (cc / "Attitude_ref.opt").read_text().split())
    assert set(opt) == {"StartTime", "StopTime", "StepSize", "RelTol"}
    ref = np.genfromtxt(cc / "Attitude_ref.csv", delimiter=",", names=True, deletechars="")
    assert ref["time"][0] == 0.0 and ref["time"][-1] == pytest.approx(float(opt["StopTime"]))
    qt, _ = spin_coning(ref["time"])
    qr = np.stack([ref[f"q[{i}]"] for i in range(1, 5)], axis=-1)
    # the input starts at StartTime with no event there (Cross-Check rules): the
    # first step propagates sample 0 (1.3e-5 rad), hermite from the second on
    assert att_angle(qr, qt)[2:].max() < ACCURACY["hermite"][0]
    assert att_angle(qr, qt)[:2].max() < 3e-5
    header = (cc / "Attitude_in.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "sample.t" in header


# ---------------------------------------------------------------- examples
@pytest.mark.parametrize(
    "script, produced", [("demo.py", ["demo.csv", "demo.png"]), ("fmpy_recorded.py", ["recorded.csv"])]
)
def test_examples_run(fmu, tmp_path, script, produced):
    from fmu_helpers import HERE

    path = HERE.parent / "examples" / script
    out = ["--out", str(tmp_path)] if script == "demo.py" else ["--out", str(tmp_path / "recorded.csv")]
    proc = run_script(f"""
        import runpy, sys
        sys.argv = [{str(path)!r}, "--fmu", {str(fmu)!r}] + {out!r}
        runpy.run_path({str(path)!r}, run_name="__main__")
    """)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in produced:
        assert (tmp_path / name).stat().st_size > 1000


def test_a_bad_first_sample_is_refused_at_every_step(fmu):
    # a zero quaternion presented at initialization and kept: logged, and the
    # first step is refused too (the sample is not silently forgotten)
    t = PERIOD * np.arange(4)
    q = np.zeros((4, 4))
    inputs = sample_inputs(t, q, np.zeros((4, 3)), ahead=1)
    with pytest.raises(
        RuntimeError,
        match=r"refused a step at t = 0.0 s: initialization: "
        r"sample.q = \[0.0, 0.0, 0.0, 0.0\] is a zero",
    ):
        simulate(fmu, inputs=inputs, method="hermite", stop=0.2, step=COARSE, progress=False)
