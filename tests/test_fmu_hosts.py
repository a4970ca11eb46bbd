"""Attitude.fmu in hosts that are not Python, from awkward paths, with bad strings.

The FMU's Linux binary is a C front (fmu/shim/attitude_shim.c) over pythonfmu's
binary: in a host without libpython it loads the Python recorded at build time
(resources/host_python.cfg, or $ATTITUDE_FMU_LIBPYTHON), decodes the resource
URI itself, and refuses non-UTF-8 strings. The hosts here: the project's C
host (examples/c_host/host.c, compiled with gcc), the Ecos command line shipped
by ecospy, fmpy, and ctypes calls on the binary; none uses LD_PRELOAD and none
has the venv on PATH. Every host runs in a subprocess.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmu_helpers import HERE, OUT_NAMES, att_angle, compile_c, run_script
from numpy.testing import assert_allclose

from attitude_fmu.fmu_tools import build_fmu

ROOT = HERE.parent
#: characters that broke pythonfmu's decoding of fmuResourceLocation
AWKWARD = "dir ü#%20 x%"


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("fmu_hosts"))


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    return compile_c(ROOT / "examples" / "c_host" / "host.c", tmp_path_factory.mktemp("c_host"))


def _bare_env(**extra):
    """The environment of a host that knows nothing of Python: no LD_PRELOAD, no venv."""
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("LD_PRELOAD", "PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")
        and not k.startswith("ATTITUDE_FMU_")
    }
    env["PATH"] = "/usr/bin:/bin"
    env.update(extra)
    return env


def _extract(fmu, where: Path) -> Path:
    where.mkdir(parents=True)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(where)
    return where


def _run_c_host(c_host, unzipped, env):
    """The finished host process (``subprocess.CompletedProcess``, with its ``pid``)."""
    from fmpy import read_model_description

    md = read_model_description(str(unzipped / "modelDescription.xml"))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(c_host), str(unzipped), md.guid] + [str(vr[n]) for n in OUT_NAMES]
    with subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) as p:
        try:
            out, err = p.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            p.kill()
            raise
    proc = subprocess.CompletedProcess(args, p.returncode, out, err)
    proc.pid = p.pid
    return proc


def _check_c_host_rows(proc):
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = np.array([[float(x) for x in line.split(",")] for line in proc.stdout.split()])
    assert rows.shape == (100, 8)
    tt = rows[:, 0]
    spin = 1.0  # rad/s about body z, in host.c
    truth = np.stack([0 * tt, 0 * tt, np.sin(spin * tt / 2), np.cos(spin * tt / 2)], axis=-1)
    # hermite at 0.1 rad per interval: ~4e-11 rad, ~1e-8 rad/s
    assert att_angle(rows[:, 1:5], truth).max() < 1e-9
    assert_allclose(rows[:, 5:], np.tile([0.0, 0.0, spin], (len(tt), 1)), atol=1e-7)


# ---------------------------------------------------------------- C host
def test_a_c_host_runs_it_without_ld_preload(fmu, c_host, tmp_path):
    proc = _run_c_host(c_host, _extract(fmu, tmp_path / "plain"), _bare_env())
    _check_c_host_rows(proc)


def test_a_c_host_runs_it_from_a_path_with_umlaut_hash_and_percent(fmu, c_host, tmp_path):
    unzipped = _extract(fmu, tmp_path / AWKWARD)
    proc = _run_c_host(c_host, unzipped, _bare_env())
    _check_c_host_rows(proc)
    assert "%" in str(unzipped)  # so the front did make its symlink
    # the symlink the front made for pythonfmu (in a directory named by the host's
    # process id, so tests running beside this one do not count) is gone after
    # fmi2FreeInstance
    assert list(Path("/tmp").glob(f"attitude_fmu_link_{proc.pid}_*")) == []


def test_without_its_python_instantiation_fails_with_a_message(fmu, c_host, tmp_path):
    missing = tmp_path / "no" / "libpython3.99.so"
    proc = _run_c_host(c_host, _extract(fmu, tmp_path / "u"), _bare_env(ATTITUDE_FMU_LIBPYTHON=str(missing)))
    assert proc.returncode == 1, (proc.returncode, proc.stderr[-2000:])
    assert "fmi2Instantiate failed" in proc.stderr
    # logged through the host's logger callback, status 3 (fmi2Error)
    assert f"[att 3 logStatusError] fmi2Instantiate: cannot load the Python library {missing}" in proc.stderr
    assert "ATTITUDE_FMU_LIBPYTHON" in proc.stderr


def test_the_recorded_python_is_this_one(fmu):
    import sysconfig

    with zipfile.ZipFile(fmu) as z:
        cfg = z.read("resources/host_python.cfg").decode()
        names = z.namelist()
    keys = dict(
        line.split("=", 1)
        for line in cfg.splitlines()
        if "=" in line and not line.startswith("#") and not line.startswith("site=")
    )
    assert Path(keys["libpython"]).is_file()
    assert Path(keys["libpython"]).parent == Path(sysconfig.get_config_var("LIBDIR"))
    assert keys["home"] == sys.base_prefix
    assert f"site={sysconfig.get_paths()['purelib']}" in cfg.splitlines()
    assert {"binaries/linux64/Attitude.so", "binaries/linux64/Attitude_pythonfmu.so"} <= set(names)


# ---------------------------------------------------------------- Ecos command line
def _ssp(fmu, path: Path):
    ssd = textwrap.dedent("""\
        <?xml version="1.0" encoding="UTF-8"?>
        <ssd:SystemStructureDescription
            xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
            xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
            version="1.0" name="spin">
          <ssd:System name="spin">
            <ssd:Elements>
              <ssd:Component name="att" source="resources/Attitude.fmu">
                <ssd:ParameterBindings>
                  <ssd:ParameterBinding>
                    <ssd:ParameterValues>
                      <ssv:ParameterSet version="1.0" name="spin">
                        <ssv:Parameters>
                          <ssv:Parameter name="method"><ssv:String value="propagate"/></ssv:Parameter>
                          <ssv:Parameter name="w0[3]"><ssv:Real value="1.0"/></ssv:Parameter>
                        </ssv:Parameters>
                      </ssv:ParameterSet>
                    </ssd:ParameterValues>
                  </ssd:ParameterBinding>
                </ssd:ParameterBindings>
              </ssd:Component>
            </ssd:Elements>
          </ssd:System>
          <ssd:DefaultExperiment startTime="0" stopTime="1"/>
        </ssd:SystemStructureDescription>
        """)
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(fmu, "resources/Attitude.fmu")
    return path


def _ecos():
    import ecospy

    ecos = Path(ecospy.__file__).parent / "binaries" / "ecos"
    assert ecos.is_file()
    ecos.chmod(ecos.stat().st_mode | 0o111)
    return ecos


def test_the_ecos_command_line_runs_it_without_ld_preload(fmu, tmp_path):
    ecos = _ecos()
    ssp = _ssp(fmu, tmp_path / "spin.ssp")
    work = tmp_path / "run"
    work.mkdir()
    proc = subprocess.run(
        [
            str(ecos),
            "simulate",
            "--path",
            str(ssp),
            "--stopTime",
            "1",
            "--stepSize",
            "0.01",
            "--noParallel",
            "--parameterSet",
            "spin",
        ],
        capture_output=True,
        text=True,
        cwd=work,
        env=_bare_env(),
        timeout=300,
    )
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-2000:])
    (out,) = work.glob("*.csv")
    # fields are separated by ", " (a name such as J[3,1] holds a bare comma)
    rows = [line.rstrip("\n").split(", ") for line in out.read_text().splitlines() if line]
    header = rows[0]
    col = {h: k for k, h in enumerate(header)}
    t = np.array([float(r[col["time"]]) for r in rows[1:]])
    q = np.array([[float(r[col[f"att::q[{i}][REAL]"]]) for i in range(1, 5)] for r in rows[1:]])
    w3 = np.array([float(r[col["att::w[3][REAL]"]]) for r in rows[1:]])
    assert t[-1] > 0.9
    truth = np.stack([0 * t, 0 * t, np.sin(t / 2), np.cos(t / 2)], axis=-1)
    # Ecos writes 6 decimals; the FMU propagates 1 rad/s about z from identity
    assert_allclose(q, truth, rtol=0, atol=1e-6)
    assert_allclose(w3, 1.0, rtol=0, atol=1e-6)


def test_the_ecos_command_line_shows_why_instantiation_failed(fmu, tmp_path):
    # Ecos logs FMU messages at debug level only (and then steps the NULL
    # instance, its own crash): the front also writes the reason to stderr
    missing = tmp_path / "libpython3.99.so"
    proc = subprocess.run(
        [
            str(_ecos()),
            "simulate",
            "--path",
            str(fmu),
            "--stopTime",
            "0.1",
            "--stepSize",
            "0.01",
            "--noParallel",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=_bare_env(ATTITUDE_FMU_LIBPYTHON=str(missing)),
        timeout=300,
    )
    assert f"Attitude.fmu: fmi2Instantiate: cannot load the Python library {missing}" in proc.stderr, (
        proc.returncode,
        proc.stdout[-2000:],
        proc.stderr[-2000:],
    )


# ---------------------------------------------------------------- Python hosts, odd paths
def test_fmpy_runs_it_with_tmpdir_and_extraction_paths_with_umlaut_hash_and_percent(fmu, tmp_path):
    tmpdir = tmp_path / AWKWARD
    tmpdir.mkdir()
    code = f"""
import sys
sys.path.insert(0, {str(HERE)!r})
import numpy as np
from attitude_fmu.fmu_tools import simulate, exit_now
from fmpy import extract
res = simulate({str(fmu)!r}, method="propagate", parameters={{"w0[3]": 1.0}}, stop=1.0,
               step=0.1, progress=False)
d = extract({str(fmu)!r}, unzipdir={str(tmp_path / ("x" + AWKWARD))!r})
res2 = simulate(d, method="propagate", parameters={{"w0[3]": 2.0}}, stop=1.0, step=0.1,
                progress=False)
print("Q3", repr(float(res["q[3]"][-1])), repr(float(res2["q[3]"][-1])))
exit_now(0)
"""
    env = dict(os.environ, TMPDIR=str(tmpdir))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("Q3"))
    q3a, q3b = (float(x) for x in line.split()[1:])
    assert_allclose([q3a, q3b], [np.sin(0.5), np.sin(1.0)], rtol=0, atol=1e-12)


_CTYPES = """
import ctypes, sys, zipfile, tempfile, os, json
from fmpy import read_model_description
fmu = {fmu!r}
d = tempfile.mkdtemp()
zipfile.ZipFile(fmu).extractall(d)
md = read_model_description(fmu)
vr = {{v.name: v.valueReference for v in md.modelVariables}}
lib = ctypes.CDLL(os.path.join(d, "binaries", "linux64", "Attitude.so"))
LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_char_p)
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOGGER), ("allocateMemory", ctypes.c_void_p),
                ("freeMemory", ctypes.c_void_p), ("stepFinished", ctypes.c_void_p),
                ("componentEnvironment", ctypes.c_void_p)]
log = []
@LOGGER
def logger(env, name, status, category, message):
    log.append([status, (category or b"").decode(), message.decode("utf-8", "replace")])
cb = Callbacks(logger, None, None, None, None)
lib.fmi2Instantiate.restype = ctypes.c_void_p
lib.fmi2Instantiate.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                                ctypes.c_void_p, ctypes.c_int, ctypes.c_int]
for f in ("fmi2SetString", "fmi2GetString", "fmi2DoStep", "fmi2SetupExperiment",
          "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2GetReal",
          "fmi2FreeInstance", "fmi2Terminate"):
    getattr(lib, f).argtypes = None
def instantiate(uri):
    return lib.fmi2Instantiate(b"att", 1, md.guid.encode(), uri, ctypes.byref(cb), 0, 0)
def strings(*values):
    return (ctypes.c_char_p * len(values))(*values)
def vrs(*names):
    return (ctypes.c_uint * len(names))(*[vr[n] for n in names])
"""


def test_instantiation_from_a_location_it_cannot_use_fails_cleanly_with_a_message(fmu):
    proc = run_script(
        _CTYPES.format(fmu=str(fmu))
        + """
for uri in (b"http://example.org/resources", b"file://otherhost/tmp/resources",
            b"file:///tmp/%zz/resources", b"file:///no/such/dir/resources", b"relative/resources"):
    c = instantiate(uri)
    print("NULL" if not c else "INSTANCE", uri.decode())
good = ("file://" + os.path.join(d, "resources")).encode()
c = instantiate(good)
print("GOOD", bool(c))
lib.fmi2FreeInstance(ctypes.c_void_p(c))
print("LOG", json.dumps(log))
"""
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert sum(ln.startswith("NULL ") for ln in lines) == 5, proc.stdout
    assert "GOOD True" in lines
    import json

    log = json.loads(next(ln for ln in lines if ln.startswith("LOG"))[4:])
    assert len(log) == 5 and all(s == 3 and c == "logStatusError" for s, c, _ in log)
    messages = [m for _, _, m in log]
    assert "not a file URI" in messages[0]
    assert "host other than localhost" in messages[1]
    assert "two hex digits" in messages[2]
    assert "no slavemodule.txt" in messages[3] and "/no/such/dir/resources" in messages[3]


def test_set_string_refuses_bytes_that_are_not_utf8_with_an_error_not_a_fatal(fmu):
    proc = run_script(
        _CTYPES.format(fmu=str(fmu))
        + """
c = ctypes.c_void_p(instantiate(("file://" + os.path.join(d, "resources")).encode()))
OK, ERROR = 0, 3
results = {}
for key, raw in (("latin1", b"propag\\xe9te"), ("lone_continuation", b"\\x80"),
                 ("overlong", b"\\xc0\\xaf"), ("surrogate", b"\\xed\\xa0\\x80"),
                 ("truncated", b"prop\\xe2\\x82")):
    for name in ("method", "timing", "table"):
        results[f"{key}/{name}"] = lib.fmi2SetString(c, vrs(name), ctypes.c_size_t(1),
                                                      strings(raw))
# nothing was set: a good value still goes through, and the instance steps
results["good"] = lib.fmi2SetString(c, vrs("method"), ctypes.c_size_t(1), strings(b"propagate"))
lib.fmi2SetupExperiment(c, 0, ctypes.c_double(0), ctypes.c_double(0), 0, ctypes.c_double(0))
lib.fmi2EnterInitializationMode(c)
lib.fmi2ExitInitializationMode(c)
results["step"] = lib.fmi2DoStep(c, ctypes.c_double(0.0), ctypes.c_double(0.1), 1)
out = (ctypes.c_char_p * 1)()
lib.fmi2GetString(c, vrs("method"), ctypes.c_size_t(1), out)
results["method"] = out[0].decode()
lib.fmi2Terminate(c)
lib.fmi2FreeInstance(c)
print("RESULTS", json.dumps(results))
print("LOG", json.dumps(log))
"""
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    import json

    lines = proc.stdout.splitlines()
    results = json.loads(next(ln for ln in lines if ln.startswith("RESULTS"))[8:])
    log = json.loads(next(ln for ln in lines if ln.startswith("LOG"))[4:])
    bad = {k: v for k, v in results.items() if "/" in k}
    assert len(bad) == 15 and set(bad.values()) == {3}  # fmi2Error, never fmi2Fatal (4)
    assert results["good"] == 0 and results["step"] == 0 and results["method"] == "propagate"
    refusals = [m for s, _, m in log if s == 3]
    assert len(refusals) == 15
    assert all("is not UTF-8" in m and "refused, nothing set" in m for m in refusals)
    assert "(byte 0xe9 at offset 6)" in refusals[0]


def test_a_statically_linked_python_host_runs_it_on_its_own_interpreter(fmu, tmp_path):
    # Debian's /usr/bin/python3 has libpython linked in (no libpython3.x.so):
    # the front must find its symbols and load no second interpreter
    system = Path("/usr/bin/python3")
    if not system.exists():
        pytest.skip("no /usr/bin/python3 on this machine")
    version = subprocess.run(
        [str(system), "-c", "import sys; print(sys.version_info[:2])"], capture_output=True, text=True
    ).stdout.strip()
    if version != str(tuple(sys.version_info[:2])):
        pytest.skip(f"/usr/bin/python3 is {version}: this venv's numpy does not fit it")
    ldd = subprocess.run(["ldd", str(system.resolve())], capture_output=True, text=True).stdout
    assert "libpython" not in ldd  # statically linked, as Debian builds it
    import sysconfig

    code = f"""
import os, sys
sys.path[:0] = [{sysconfig.get_paths()["purelib"]!r}, {str(ROOT / "src")!r}]
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
d = extract({str(fmu)!r})
md = read_model_description({str(fmu)!r})
vr = {{v.name: v.valueReference for v in md.modelVariables}}
s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="Attitude", instanceName="x")
s.instantiate()
s.setString([vr["method"]], ["propagate"])
s.setReal([vr["w0[3]"]], [1.0])
s.setupExperiment(startTime=0.0)
s.enterInitializationMode()
s.exitInitializationMode()
for k in range(10):
    s.doStep(0.1 * k, 0.1)
print("Q", " ".join(repr(x) for x in s.getReal([vr["q[3]"], vr["q[4]"]])))
print("LIBPYTHON", "libpython" in open("/proc/self/maps").read())
s.terminate()
s.freeInstance()
sys.stdout.flush()
os._exit(0)
"""
    proc = subprocess.run(
        [str(system), "-c", code], capture_output=True, text=True, env=_bare_env(), timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    q = [float(x) for x in next(ln for ln in lines if ln.startswith("Q ")).split()[1:]]
    assert_allclose(q, [np.sin(0.5), np.cos(0.5)], rtol=0, atol=1e-12)
    assert "LIBPYTHON False" in lines
