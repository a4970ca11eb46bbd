"""How Attitude.fmu is packaged: its own private library, what it ships, sys.path.

The FMU ships the library modules it runs as ``_attitude_fmu_<tag>`` (a name
no host uses, unique to the build) and a loader module named after the same
tag (resources/slavemodule.txt); the hosts here run in fresh subprocesses
(pythonfmu FMUs corrupt their host at exit: see fmu_helpers.run_script).
"""

from __future__ import annotations

import ast
import json
import shutil
import sys
import textwrap
import zipfile

import numpy as np
import pytest
from fmu_helpers import HERE, run_script
from numpy.testing import assert_allclose

from attitude_fmu.fmu_tools import build_fmu

ROOT = HERE.parent


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    return build_fmu(tmp_path_factory.mktemp("fmu_pack"))


def _slave_module(fmu) -> str:
    with zipfile.ZipFile(fmu) as z:
        return z.read("resources/slavemodule.txt").decode().strip()


#: A host that steps Attitude.fmu instances by hand with fmpy (method propagate
#: from w0 = [0, 0, W] rad/s: q(t) = [0, 0, sin(W t/2), cos(W t/2)] exactly) and
#: prints one JSON line per instance: q after 1 s, the FMU's private package.
_HOST = """
import json, os, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

def open_fmu(path, name, w):
    d = extract(path)
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="Attitude",
                  instanceName=name)
    s.instantiate()
    s.setString([vr["method"]], ["propagate"])
    s.setReal([vr["w0[3]"]], [w])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    return s, vr, open(os.path.join(d, "resources", "slavemodule.txt")).read().strip()

def finish(s, vr, module):
    for k in range(10):
        s.doStep(0.1 * k, 0.1)  # fmpy raises on a status other than OK
    q = s.getReal([vr[f"q[{i}]"] for i in range(1, 5)])
    s.terminate()
    s.freeInstance()
    private = "_attitude_fmu_" + module.split("_", 1)[1]
    print("RESULT", json.dumps({"q": q, "private": private,
                                "version": sys.modules[private].__version__}))
"""


def _host(body):
    return run_script(_HOST + textwrap.dedent(body))


def _results(proc):
    assert proc.returncode == 0, proc.stderr[-3000:]
    return [
        json.loads(line.split(" ", 1)[1]) for line in proc.stdout.splitlines() if line.startswith("RESULT ")
    ]


def _spin(w, t=1.0):
    return [0.0, 0.0, np.sin(0.5 * w * t), np.cos(0.5 * w * t)]


def test_the_fmu_ships_its_own_library_and_only_what_runs(fmu):
    module = _slave_module(fmu)
    assert module.startswith("Attitude_0_") and module.isidentifier()
    private = "_attitude_fmu_" + module.split("_", 1)[1]
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
        sources = {n: z.read(n).decode("utf-8") for n in names if n.endswith(".py")}
    assert f"resources/{module}.py" in names
    shipped = {n.split("/", 2)[2] for n in sources if n.startswith(f"resources/{private}/")}
    assert {
        "__init__.py",
        "stream.py",
        "tables/__init__.py",
        "tables/aem.py",
        "interpolation/__init__.py",
        "fmu/Attitude.py",
    } <= shipped
    for absent in ("cli.py", "plot.py", "fmu_tools.py", "__main__.py", "cosim.py", "testing.py"):
        assert absent not in shipped
    assert not any(n.startswith("resources/attitude_fmu/") for n in names)
    # pythonfmu's runtime modules, privately too; not its build tools
    assert {"_pythonfmu/__init__.py", "_pythonfmu/fmi2slave.py"} <= shipped
    assert not any(n.startswith("resources/pythonfmu/") for n in names)
    for tool in ("builder.py", "csvbuilder.py", "deploy.py"):
        assert not any(n.endswith("/" + tool) for n in names), tool
    # every slave script of fmu/ is shipped, and nothing shipped imports attitude_fmu
    for script in (ROOT / "fmu").glob("*.py"):
        assert f"fmu/{script.name}" in shipped
    for name, text in sources.items():
        for node in ast.walk(ast.parse(text, name)):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                mods = [node.module]
            else:
                continue
            for m in mods:
                assert m.split(".")[0] not in ("attitude_fmu", "Attitude", "_hardened_slave", "pythonfmu"), (
                    name,
                    node.lineno,
                    m,
                )


def test_a_host_that_imported_attitude_fmu_runs_the_fmus_own_copy(fmu):
    # the host's copy is sabotaged: an FMU that ran it would output the marker
    # (pythonfmu too: the FMU's slave class derives from its own copy)
    proc = _host(f"""
        import attitude_fmu.stream as host_stream
        import pythonfmu
        host_stream.SampleStream.output = lambda self, t, tq: ((9.0,) * 4, (9.0,) * 3, 0, 0)
        s = open_fmu({str(fmu)!r}, "att", 1.0)
        private = "_attitude_fmu_" + s[2].split("_", 1)[1]
        mro = sys.modules[private + ".fmu.Attitude"].Attitude.__mro__
        print("BASES", pythonfmu.Fmi2Slave in mro,
              sys.modules[private + "._pythonfmu.fmi2slave"].Fmi2Slave in mro)
        finish(*s)
        print("HOST-COPY", host_stream.SampleStream.output(None, 0, 0)[0][0])
    """)
    (res,) = _results(proc)
    assert_allclose(res["q"], _spin(1.0), rtol=0, atol=1e-12)  # RKMK4 at 1 ms: ~1e-15
    assert res["version"] == "0.1.0"
    assert "HOST-COPY 9.0" in proc.stdout
    assert "BASES False True" in proc.stdout


def test_two_builds_of_different_versions_run_side_by_side_in_one_process(fmu, tmp_path):
    other = tmp_path / "src_tree"
    shutil.copytree(ROOT / "fmu", other / "fmu", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(
        ROOT / "src" / "attitude_fmu",
        other / "src" / "attitude_fmu",
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    init = other / "src" / "attitude_fmu" / "__init__.py"
    text = init.read_text(encoding="utf-8")
    assert '__version__ = "0.1.0"' in text
    init.write_text(text.replace('__version__ = "0.1.0"', '__version__ = "0.1.0.dev7"'), encoding="utf-8")
    fmu_b = build_fmu(tmp_path / "dist_b", source=other)
    assert _slave_module(fmu_b) != _slave_module(fmu)
    # both instances alive at once, interleaved
    proc = _host(f"""
        a = open_fmu({str(fmu)!r}, "a", 1.0)
        b = open_fmu({str(fmu_b)!r}, "b", 2.0)
        finish(*a)
        finish(*b)
    """)
    ra, rb = _results(proc)
    assert (ra["version"], rb["version"]) == ("0.1.0", "0.1.0.dev7")
    assert ra["private"] != rb["private"]
    assert_allclose(ra["q"], _spin(1.0), rtol=0, atol=1e-12)
    assert_allclose(rb["q"], _spin(2.0), rtol=0, atol=1e-12)


def test_instantiate_and_free_leave_sys_path_and_the_loader_as_they_were(fmu):
    # pythonfmu's binary inserts the resources folder at sys.path[0] at every
    # instantiation and releases a reference to the loader's globals it does not
    # own: the loader undoes both (a dict refcount that fell by one per cycle
    # would free the module's globals while in use)
    proc = _host(f"""
        import sys, json
        before = list(sys.path)
        counts = []
        for k in range(6):
            s = open_fmu({str(fmu)!r}, f"i{{k}}", 1.0)
            counts.append(sys.getrefcount(sys.modules[s[2]].__dict__))
            finish(*s)
            assert sys.path == before, sys.path
        print("COUNTS", json.dumps(counts))
    """)
    res = _results(proc)
    assert len(res) == 6
    for r in res:
        assert_allclose(r["q"], _spin(1.0), rtol=0, atol=1e-12)
    counts = json.loads(
        next(ln for ln in proc.stdout.splitlines() if ln.startswith("COUNTS")).split(" ", 1)[1]
    )
    assert len(set(counts[1:])) == 1, counts


# ---------------------------------------------------------------- memory per instance
@pytest.fixture(scope="module")
def passthrough(tmp_path_factory):
    """A bare pythonfmu FMU (bench/passthrough): pythonfmu's own cost per instance."""
    import subprocess
    import sys

    dest = tmp_path_factory.mktemp("passthrough")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pythonfmu",
            "build",
            "-f",
            str(ROOT / "bench" / "passthrough" / "PassThrough.py"),
            "-d",
            str(dest),
            "--no-external-tool",
        ],
        check=True,
        capture_output=True,
    )
    return dest / "PassThrough.fmu"


_CYCLES = """
import gc, os, json
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path, ident = {path!r}, {ident!r}
d = extract(path)
md = read_model_description(path)
def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
def cycle(k):
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=ident, instanceName=f"i{{k}}")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    s.doStep(0.0, 0.01)
    s.terminate()
    s.freeInstance()
for k in range(30):   # warm-up: imports, caches, allocator pools
    cycle(k)
gc.collect()
r0 = rss()
for k in range({n}):
    cycle(k)
gc.collect()
print("GROWTH", json.dumps((rss() - r0) / {n}))
"""


def _growth_per_cycle(path, ident, n=200):
    proc = run_script(_CYCLES.format(path=str(path), ident=ident, n=n), timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(next(ln for ln in proc.stdout.splitlines() if ln.startswith("GROWTH")).split(" ", 1)[1])


def test_instantiate_free_cycles_cost_less_memory_than_a_bare_pythonfmu_fmu(fmu, passthrough):
    # pythonfmu 0.7.0 keeps, per fmi2Instantiate, a list of the MRO of every class
    # the slave module's namespace defines (and the class with it): a bare FMU
    # grows ~15 KiB a cycle. Attitude.fmu's loader defines no class (it imports
    # one), so only pythonfmu's fixed part remains (~3 KiB); the slave module
    # itself, re-executed per instantiation, grew ~105 KiB a cycle. Same run, a
    # ratio: no absolute figure.
    ours = _growth_per_cycle(fmu, "Attitude")
    bare = _growth_per_cycle(passthrough, "PassThrough")
    print(
        f"\nRSS growth per instantiate/free cycle: Attitude.fmu {ours / 1024:.1f} KiB, "
        f"bare pythonfmu FMU {bare / 1024:.1f} KiB"
    )
    assert bare > 0
    assert ours < 0.5 * bare, (ours, bare)


# ---------------------------------------------------------------- documentation, reference
LS_REF = "extra/org.fmi-standard.fmi-ls-ref"


def test_the_fmu_documents_itself(fmu):
    import xml.etree.ElementTree as ET

    with zipfile.ZipFile(fmu) as z:
        md = ET.fromstring(z.read("modelDescription.xml"))
        page = z.read("documentation/index.html").decode("utf-8")
        png = z.read("model.png")
        assert z.read("documentation/fmi-ls-ref.txt")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    for sv in md.find("ModelVariables"):
        assert f"<td>{sv.get('name')}</td>" in page
    for needle in ("scalar\nlast", "ATTITUDE_FMU_LIBPYTHON", "numpy", LS_REF):
        assert needle in page, needle


def test_the_fmu_carries_the_committed_reference_in_the_layered_standard_layout(fmu):
    import xml.etree.ElementTree as ET

    committed = {f.name: f.read_bytes() for f in (ROOT / "fmu" / "reference").iterdir() if f.is_file()}
    assert {
        "Attitude_in.csv",
        "Attitude_ref.csv",
        "Attitude_ref.opt",
        "ReadMe.md",
        "fmi-ls-manifest.xml",
    } <= set(committed)
    with zipfile.ZipFile(fmu) as z:
        shipped = {n[len(LS_REF) + 1 :]: z.read(n) for n in z.namelist() if n.startswith(LS_REF + "/")}
    assert shipped == committed
    root = ET.fromstring(committed["fmi-ls-manifest.xml"])
    ns = "{http://fmi-standard.org/fmi-ls-manifest}"
    assert root.tag == "fmiReferences"
    assert root.get(f"{ns}fmi-ls-name") == "org.fmi-standard.fmi-ls-ref"
    (exp,) = root.findall("Experiment")
    opt = dict(line.split(",") for line in committed["Attitude_ref.opt"].decode().split())
    assert float(exp.get("startTime")) == float(opt["StartTime"])
    assert float(exp.get("stopTime")) == float(opt["StopTime"])
    assert float(exp.get("stepSize")) == float(opt["StepSize"])
    for child in ("Stimuli", "References"):
        assert exp.find(child).get("source") in committed


def test_the_reference_input_starts_at_start_time_with_no_event_there():
    # the Cross-Check rules: the input signal starts at StartTime
    ref = ROOT / "fmu" / "reference"
    opt = dict(line.split(",") for line in (ref / "Attitude_ref.opt").read_text().split())
    t = np.genfromtxt(ref / "Attitude_in.csv", delimiter=",", skip_header=1)[:, 0]
    assert t[0] == float(opt["StartTime"]) and t[1] > t[0]
    assert np.all(np.diff(t) >= 0) and t[-1] >= float(opt["StopTime"])


def test_the_built_fmu_reproduces_the_committed_reference(fmu):
    ref = ROOT / "fmu" / "reference"
    proc = run_script(f"""
        import json
        import numpy as np
        from attitude_fmu.fmu_tools import read_inputs_csv, simulate
        opt = dict(line.split(",") for line in open({str(ref / "Attitude_ref.opt")!r}).read().split())
        res = simulate({str(fmu)!r}, inputs=read_inputs_csv({str(ref / "Attitude_in.csv")!r}),
                       start=float(opt["StartTime"]), stop=float(opt["StopTime"]),
                       step=float(opt["StepSize"]), progress=False)
        names = ["time"] + [f"q[{{i}}]" for i in range(1, 5)] + [f"w[{{i}}]" for i in range(1, 4)]
        print("RUN", json.dumps(np.stack([res[n] for n in names], axis=-1).tolist()))
    """)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = np.array(json.loads(next(ln for ln in proc.stdout.splitlines() if ln.startswith("RUN"))[4:]))
    table = np.genfromtxt(ref / "Attitude_ref.csv", delimiter=",", names=True, deletechars="")
    expected = np.stack([table[n] for n in table.dtype.names], axis=-1)
    assert run.shape == expected.shape
    # the same code on the same kind of machine: equal to rounding (the file
    # holds repr()s); the ReadMe promises 1e-6 to other importers
    assert_allclose(run, expected, rtol=0, atol=1e-12)
    # and the reference itself is the analytic motion to interpolation accuracy
    from fmu_helpers import att_angle

    from attitude_fmu.fmu_tools import spin_coning

    qt, wt = spin_coning(expected[:, 0])
    err = att_angle(expected[:, 1:5], qt)
    assert err[2:].max() < 2e-7  # hermite at 10 Hz on this motion: 8.4e-8
    assert err[:2].max() < 3e-5  # the first step propagates sample 0: 1.3e-5


# ---------------------------------------------------------------- the build's import rewriting
def test_imports_are_rewritten_in_every_form_and_nothing_else_changes():
    from attitude_fmu.fmu_tools import _rewrite_imports

    mapping = {"attitude_fmu": "_attitude_fmu_T", "_hardened_slave": "_attitude_fmu_T.fmu._hardened_slave"}
    src = textwrap.dedent('''\
        """Doc naming attitude_fmu.stream (a string: unchanged)."""
        from __future__ import annotations
        import os, attitude_fmu.tables as T
        from attitude_fmu.stream import (METHODS as M,  # comment
                                         TIMINGS)
        from _hardened_slave import Hardened
        import attitude_fmu
        import attitude_fmu.quaternion
        from . import sibling
        from attitude_fmu_other import x

        def f():
            from attitude_fmu.tables import read_table
            return attitude_fmu.quaternion, read_table, "attitude_fmu"
        ''')
    out = _rewrite_imports(src, mapping, "x.py")
    assert '"""Doc naming attitude_fmu.stream (a string: unchanged)."""' in out
    assert "import os; import _attitude_fmu_T.tables as T" in out
    assert "from _attitude_fmu_T.stream import METHODS as M, TIMINGS" in out
    assert "from _attitude_fmu_T.fmu._hardened_slave import Hardened" in out
    assert "import _attitude_fmu_T as attitude_fmu\n" in out
    assert "import _attitude_fmu_T.quaternion; import _attitude_fmu_T as attitude_fmu" in out
    assert "from . import sibling" in out and "from attitude_fmu_other import x" in out
    assert "    from _attitude_fmu_T.tables import read_table\n" in out
    assert 'return attitude_fmu.quaternion, read_table, "attitude_fmu"' in out
    ast.parse(out)


def test_a_build_ships_every_slave_script_and_rewrites_their_imports_of_each_other(tmp_path):
    # fmu/Attitude.py importing a sibling script (as a hardened base class would be)
    other = tmp_path / "src_tree"
    shutil.copytree(ROOT / "fmu", other / "fmu", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(
        ROOT / "src" / "attitude_fmu",
        other / "src" / "attitude_fmu",
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    (other / "fmu" / "_extra_helper.py").write_text(
        "from attitude_fmu.quaternion import normalize as _n\nMARK = 'helper shipped'\n", encoding="utf-8"
    )
    script = other / "fmu" / "Attitude.py"
    text = script.read_text(encoding="utf-8")
    script.write_text(
        text.replace("import math\n", "import math\nfrom _extra_helper import MARK\n", 1), encoding="utf-8"
    )
    built = build_fmu(tmp_path / "dist", source=other)
    module = _slave_module(built)
    private = "_attitude_fmu_" + module.split("_", 1)[1]
    with zipfile.ZipFile(built) as z:
        attitude = z.read(f"resources/{private}/fmu/Attitude.py").decode()
        helper = z.read(f"resources/{private}/fmu/_extra_helper.py").decode()
    assert f"from {private}.fmu._extra_helper import MARK" in attitude
    assert f"from {private}.quaternion import normalize as _n" in helper
    proc = _host(f"""
        s = open_fmu({str(built)!r}, "att", 1.0)
        finish(*s)
        print("MARK", sys.modules[{private + ".fmu._extra_helper"!r}].MARK)
    """)
    (res,) = _results(proc)
    assert_allclose(res["q"], _spin(1.0), rtol=0, atol=1e-12)
    assert "MARK helper shipped" in proc.stdout


def test_the_version_lives_in_one_place(fmu):
    """The package, the command line and the FMU's modelDescription give attitude_fmu.__version__."""
    import importlib.metadata
    import subprocess
    import xml.etree.ElementTree as ET

    import attitude_fmu

    with zipfile.ZipFile(fmu) as z:
        md = ET.fromstring(z.read("modelDescription.xml"))
    assert md.get("version") == attitude_fmu.__version__
    assert importlib.metadata.version("attitude-fmu") == attitude_fmu.__version__
    out = subprocess.run(
        [sys.executable, "-m", "attitude_fmu", "--version"], capture_output=True, text=True, check=True
    ).stdout
    assert out.split() == ["attitude-fmu", attitude_fmu.__version__]


#: Steps Attitude.fmu under fmpy with samples of a 1 rad/s spin about z streamed one
#: ahead at 100 Hz (1 ms steps), for every method and option the stream builds on
#: floats; prints what the FMU's own copy of attitude_fmu._kernels did.
_KERNEL_HOST = """
import glob, json, math, os, sys, tempfile
cache = tempfile.mkdtemp()
os.environ["XDG_CACHE_HOME"] = cache  # where a compile would land
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

import shutil
path = {fmu!r}
first = d = extract(path)
md = read_model_description(path)
vr = {{v.name: v.valueReference for v in md.modelVariables}}
ins = [vr["sample.q[%d]" % i] for i in range(1, 5)] + [vr["sample.w[%d]" % i] for i in range(1, 4)]
ins.append(vr["sample.t"])
out = [vr["q[%d]" % i] for i in range(1, 5)]
worst = {{}}
for method, opt, value in {variants!r}:
    s = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="Attitude", instanceName="k")
    s.instantiate()
    s.setString([vr["method"]], [method])
    if opt:
        s.setString([vr[opt]], [value])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    def sample(k):
        tk = 0.01 * k
        return [0.0, 0.0, math.sin(tk / 2), math.cos(tk / 2), 0.0, 0.0, 1.0, tk]
    s.setReal(ins, sample(0))
    s.exitInitializationMode()
    for k in range(60):
        t = 0.001 * k
        s.setReal(ins, sample(int(t / 0.01 + 1e-9) + 1))
        s.doStep(t, 0.001)
        q = s.getReal(out)
        te = t + 0.001
        # the method's exact curve: the spin for every method but the two whose time runs
        # unevenly (slerp's smoothstep and smootherstep) and linear (the normalized chord)
        i = int(te / 0.01 + 1e-9)
        u = te / 0.01 - i
        f = {{"smoothstep": 3 * u**2 - 2 * u**3, "smootherstep": u**3 * (10 - 15 * u + 6 * u**2)}}
        angle = 0.01 * (i + f.get(value, u))
        if method == "linear":
            a, b = 0.01 * i, 0.01 * (i + 1)
            angle = 2 * math.atan2((1 - u) * math.sin(a / 2) + u * math.sin(b / 2),
                                   (1 - u) * math.cos(a / 2) + u * math.cos(b / 2))
        # the angle between q and the truth, 2 asin |vec(truth* (x) q)| (about z: two terms)
        c, sn = math.cos(angle / 2), math.sin(angle / 2)
        e = 2 * math.asin(min(1.0, math.hypot(c * q[0] + sn * q[1], c * q[1] - sn * q[0]) +
                                   abs(c * q[2] - sn * q[3])))
        key = method + " " + str(value)
        worst[key] = max(worst.get(key, 0.0), e)
    s.terminate()
    s.freeInstance()
    if d == first:  # the folder the FMU's modules came from goes away (as fmpy's does)
        module = open(os.path.join(d, "resources", "slavemodule.txt")).read().strip()
        shutil.rmtree(first)
        d = extract(path)
K = sys.modules["_attitude_fmu_" + module.split("_", 1)[1] + "._kernels"]
print("RESULT", json.dumps({{
    "compile": K._COMPILE,
    "used": sorted(repr(k) for k, fn in K._ONE.items() if fn is not None),
    "missing": sorted(repr(k) for k, fn in K._ONE.items() if fn is None),
    "loaded": sorted(lib._name for lib in K._LOADED.values()),
    "cache": glob.glob(os.path.join(cache, "**"), recursive=True),
    "worst": worst,
}}))
"""


def test_the_fmu_runs_the_kernels_it_ships_and_compiles_nothing(fmu):
    """Every method and option the stream evaluates by a kernel finds it in the FMU.

    The FMU's copy of the library loads the kernels shipped under
    resources/<private>/_prebuilt/ (compiled by build_fmu from the shipped code
    itself) and never starts a compiler or writes the host's cache; the
    instances after the first find them after the folder of the first is
    deleted (fmpy deletes its extraction folder after a run).
    """
    from attitude_fmu.interpolation import BASES, TIMINGS

    variants = [("linear", None, None), ("squad", None, None)]
    variants += [("slerp", "timing", x) for x in TIMINGS]
    variants += [(m, "base", b) for m in ("hermite", "polynomial") for b in BASES]
    proc = run_script(_KERNEL_HOST.format(fmu=str(fmu), variants=variants))
    (res,) = _results(proc)
    assert res["compile"] is False
    assert res["missing"] == []
    assert {k.split(",")[0] for k in res["used"]} == {"('form'", "('two_sided'", "('squad'"}
    assert res["loaded"] and all("/_prebuilt/" in p for p in res["loaded"])
    assert res["cache"] == [res["cache"][0]]  # the empty cache directory itself
    assert max(res["worst"].values()) < 1e-14, res["worst"]  # each method's own curve, to rounding
    with zipfile.ZipFile(fmu) as z:
        shipped = [n for n in z.namelist() if "/_prebuilt/" in n and n.endswith(".so")]
    assert len(res["loaded"]) == len(shipped)  # each shipped kernel is one the stream uses
