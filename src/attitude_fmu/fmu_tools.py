"""Tooling around ``Attitude.fmu``: build, validate, simulate, Cross-Check export.

Used by the ``attitude-fmu`` command, the examples and the tests. pythonfmu
is run as a subprocess (``python -m pythonfmu build``), never imported; fmpy
is imported inside the functions that need it. The build packages the FMU
(docs/hosts.md): a private copy of the library, a loader module, the C front
``fmu/shim/attitude_shim.c`` as the Linux binary, documentation and the
reference experiment ``fmu/reference/``.

Conventions: quaternions ``[x, y, z, w]`` scalar last, reference to body;
body rates (rad/s) in body axes; torque (N.m) in body axes; times in s.
FMU variable names: inputs ``sample.q[1..4]``, ``sample.w[1..3]``,
``sample.t``, ``torque[1..3]``; outputs ``q[1..4]``, ``w[1..3]``,
``ambiguous``, ``extrapolating``, ``samples``.
"""

from __future__ import annotations

import contextlib
import csv
import io
import os
import subprocess
import sys
import time as _time
from pathlib import Path

import numpy as np

from . import fmu_interface as _fmu_interface

__all__ = [
    "build_fmu",
    "validate_fmu",
    "simulate",
    "write_crosscheck",
    "sample_inputs",
    "spin_coning",
    "read_inputs_csv",
    "exit_now",
    "OUTPUTS",
    "INPUTS",
]


def exit_now(code: int = 0):
    """End a process that has run a pythonfmu FMU: flush stdio, then ``os._exit``.

    pythonfmu 0.7.0's library finalizer runs at process exit, after the
    Python host has finalized its interpreter, and touches the freed
    interpreter state: glibc then aborts the host at exit, intermittently,
    with "corrupted double-linked list" or "free(): corrupted unsorted
    chunks" (seen in a core dump inside ``_dl_fini``; reported upstream as
    PythonFMU issues 228 and 229). The run's results are complete by then.
    Skipping the exit-time finalizers avoids it: every entry point of ours
    that loads the FMU in its own process (the ``simulate`` and
    ``crosscheck`` commands, the examples, the test hosts) ends here.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError, AttributeError):
            pass
    os._exit(int(code))


#: Output columns of :func:`simulate` after ``time``.
OUTPUTS = list(_fmu_interface.OUTPUTS + _fmu_interface.DIAGNOSTICS)
#: Input variable names of the FMU.
INPUTS = list(_fmu_interface.INPUTS)

_ROOT = Path(__file__).resolve().parents[2]
_BUILD_OPTIONS = ("--no-external-tool", "--handle-state", "--serialize-state")
#: Library modules that never run inside the FMU (never shipped in it).
_NOT_SHIPPED = ("cli", "plot", "fmu_tools", "__main__")
#: The pythonfmu binary, renamed inside the FMU; binaries/linux64/Attitude.so is the shim.
_REAL_BINARY = "Attitude_pythonfmu.so"
#: The Python the shim loads in a host without one (written at build time).
_PYTHON_CFG = "host_python.cfg"


def _source_files(root=None) -> tuple[Path, Path]:
    root = _ROOT if root is None else Path(root)
    script = root / "fmu" / "Attitude.py"
    package = Path(__file__).resolve().parent if root == _ROOT else root / "src" / "attitude_fmu"
    if not script.is_file():
        raise FileNotFoundError(
            f"{script}: the FMU source fmu/Attitude.py is not there. build_fmu() needs a source "
            "checkout of attitude-fmu (an installed wheel does not ship fmu/); run it from a "
            "git clone installed with `pip install -e .[fmu]`."
        )
    return script, package


# ------------------------------------------------------------ the FMU's private library
def _module_file(package: Path, dotted: str):
    """File of the module ``attitude_fmu.<dotted>`` under ``package`` (None if none)."""
    base = package.joinpath(*dotted.split(".")) if dotted else package
    if base.is_dir() and (base / "__init__.py").is_file():
        return base / "__init__.py"
    f = base.with_suffix(".py") if dotted else None
    return f if f is not None and f.is_file() else None


def _imports_of(tree, own: str, is_package: bool):
    """Absolute names (``attitude_fmu...`` and top-level) every import of ``tree`` may load.

    ``own`` is the dotted name of the module; relative imports are resolved
    against it. ``from M import a`` yields ``M`` and ``M.a`` (``a`` may be a
    submodule).
    """
    import ast

    pkg = own if is_package else own.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = pkg.split(".")
                base = parts[: len(parts) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            yield mod
            for alias in node.names:
                yield f"{mod}.{alias.name}"


def _library_closure(package: Path, scripts) -> list[str]:
    """Modules of the ``attitude_fmu`` package the FMU scripts need (dotted, '' = the package).

    Follows every import (function-level ones too) from the scripts and the
    package's ``__init__``, through the package; raises when a module that
    must not ship (:data:`_NOT_SHIPPED`) is reached.
    """
    import ast

    todo = [("", _module_file(package, ""))]
    seen: dict[str, Path] = {}
    for script in scripts:
        tree = ast.parse(script.read_text(encoding="utf-8"), str(script))
        for name in _imports_of(tree, script.stem, False):
            if name == "attitude_fmu" or name.startswith("attitude_fmu."):
                sub = name[len("attitude_fmu.") :] if "." in name else ""
                f = _module_file(package, sub)
                if f is not None:
                    todo.append((sub, f))
    while todo:
        sub, f = todo.pop()
        if sub in seen:
            continue
        if sub.split(".")[0] in _NOT_SHIPPED:
            raise RuntimeError(
                f"the FMU would ship attitude_fmu.{sub}, which must not run "
                f"inside it (imported by the FMU's code)"
            )
        seen[sub] = f
        parts = sub.split(".") if sub else []
        for k in range(len(parts)):  # parent packages
            parent = ".".join(parts[:k])
            todo.append((parent, _module_file(package, parent)))
        own = "attitude_fmu" + (f".{sub}" if sub else "")
        tree = ast.parse(f.read_text(encoding="utf-8"), str(f))
        for name in _imports_of(tree, own, f.name == "__init__.py"):
            if name.startswith("attitude_fmu.") or name == "attitude_fmu":
                s = name[len("attitude_fmu.") :] if "." in name else ""
                g = _module_file(package, s)
                if g is not None:
                    todo.append((s, g))
    return sorted(seen)


def _rewrite_imports(text: str, mapping: dict, filename: str) -> str:
    """``text`` with its absolute imports of the names in ``mapping`` renamed.

    ``mapping`` maps a top-level module name to its dotted replacement
    (``attitude_fmu`` -> ``_attitude_fmu_<tag>``, ``Attitude`` ->
    ``_attitude_fmu_<tag>.fmu.Attitude``). Only import statements change;
    the result is checked to import none of the old names.
    """
    import ast

    def renamed(name):
        head, dot, rest = name.partition(".")
        return mapping[head] + dot + rest if head in mapping else None

    tree = ast.parse(text, filename)
    lines = text.splitlines(keepends=True)
    offsets = [0]
    for line in lines:
        offsets.append(offsets[-1] + len(line.encode("utf-8")))
    raw = text.encode("utf-8")
    edits = []
    for node in ast.walk(tree):
        new = None
        if isinstance(node, ast.ImportFrom) and node.level == 0 and renamed(node.module or ""):
            new = ast.unparse(ast.ImportFrom(module=renamed(node.module), names=node.names, level=0))
        elif isinstance(node, ast.Import) and any(renamed(a.name) for a in node.names):
            parts = []
            for a in node.names:
                target = renamed(a.name)
                if target is None:
                    parts.append(ast.unparse(ast.Import(names=[a])))
                elif a.asname:
                    parts.append(f"import {target} as {a.asname}")
                elif "." in a.name:  # `import attitude_fmu.x` binds `attitude_fmu`
                    head = a.name.partition(".")[0]
                    parts.append(f"import {target}; import {mapping[head]} as {head}")
                else:
                    parts.append(f"import {target} as {a.name}")
            new = "; ".join(parts)
        if new is not None:
            start = offsets[node.lineno - 1] + node.col_offset
            end = offsets[node.end_lineno - 1] + node.end_col_offset
            edits.append((start, end, new.encode("utf-8")))
    for start, end, new in sorted(edits, reverse=True):
        raw = raw[:start] + new + raw[end:]
    out = raw.decode("utf-8")
    for node in ast.walk(ast.parse(out, filename)):
        names = (
            [a.name for a in node.names]
            if isinstance(node, ast.Import)
            else [node.module or ""]
            if isinstance(node, ast.ImportFrom) and node.level == 0
            else []
        )
        for name in names:
            if name.partition(".")[0] in mapping:
                raise RuntimeError(f"{filename}:{node.lineno}: import of {name} left unrewritten")
    return out


def _package_version(package: Path) -> str:
    import re

    m = re.search(
        r'^__version__\s*=\s*["\']([^"\']+)["\']', (package / "__init__.py").read_text(encoding="utf-8"), re.M
    )
    if m is None:
        raise RuntimeError(f"{package / '__init__.py'}: no __version__ = '...' line")
    return m.group(1)


def _loader_source(module: str, private: str, class_name: str, modules) -> str:
    """The module pythonfmu's binary imports (named in resources/slavemodule.txt)."""
    return f'''"""Loader of Attitude.fmu, generated by attitude_fmu.fmu_tools.build_fmu: do not edit.

pythonfmu 0.7.0's binary, at every fmi2Instantiate: inserts the resources folder
at sys.path[0], imports this module by the name in slavemodule.txt, executes
this file again with the module's globals and takes the Fmi2Slave subclass it
defines. This file:
- imports the FMU's own copy of the library, `{private}` (a name no host
  uses, unique to this build: two builds load side by side);
- imports every module of that copy now: the modules stay shared by every
  instance of this build, while the folder they came from may be deleted (fmpy
  removes its extraction folder after a run) before a function-level import;
- takes the resources folder off sys.path again (the host's path is left as
  it was);
- gives back the reference to this module's globals that pythonfmu's binary
  releases without owning it, once per instantiation (left alone, the
  dictionary is freed while in use after a few instantiations).
"""
import importlib as _importlib
import os as _os
import sys as _sys
from {private}.fmu.{class_name} import {class_name}

for _m in {sorted(modules)!r}:
    _importlib.import_module(_m)


def _unlist(name):
    """Remove the first sys.path entry holding this FMU's slavemodule.txt."""
    for i, p in enumerate(_sys.path):
        try:
            with open(_os.path.join(p, "slavemodule.txt"), encoding="utf-8") as f:
                mine = f.read().strip() == name
        except (OSError, TypeError, ValueError):
            continue
        if mine:
            del _sys.path[i]
            return


def _keep(namespace):
    try:
        import ctypes
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))
    except Exception:  # no ctypes: hold it from this module (a few bytes each time)
        namespace.setdefault("_held", []).append(namespace)


_unlist({module!r})
_keep(globals())
'''


def _stage_sources(stage: Path, script: Path, package: Path, version: str):
    """Write the FMU's Python files under ``stage``; (loader path, private package dir, tag)."""
    import hashlib
    import re

    scripts = sorted(script.parent.glob("*.py"))
    modules = _library_closure(package, scripts)
    files = {}
    for sub in modules:
        f = _module_file(package, sub)
        files["/".join(f.relative_to(package).parts)] = f.read_text(encoding="utf-8")
    for s in scripts:
        files["fmu/" + s.name] = s.read_text(encoding="utf-8")
    runtime = _pythonfmu_runtime()
    digest = hashlib.sha256()
    for rel, text in sorted([*files.items(), *runtime.items()]):
        digest.update(rel.encode() + b"\0" + text.encode("utf-8") + b"\0")
    tag = re.sub(r"\W", "_", version) + "_" + digest.hexdigest()[:12]
    private = f"_attitude_fmu_{tag}"
    mapping = {"attitude_fmu": private, "pythonfmu": f"{private}._pythonfmu"}
    mapping.update({s.stem: f"{private}.fmu.{s.stem}" for s in scripts})
    root = stage / private
    for rel, text in files.items():
        out = root / rel
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(_rewrite_imports(text, mapping, rel), encoding="utf-8")
    (root / "fmu" / "__init__.py").write_text(
        '"""The FMU\'s slave modules (fmu/*.py of attitude-fmu), imports renamed."""\n', encoding="utf-8"
    )
    # pythonfmu's builder checks the slave class against its own Fmi2Slave: while
    # building, _pythonfmu stands for the installed pythonfmu; the FMU gets copies
    # of pythonfmu's runtime modules in its place (_finish_fmu)
    subs = sorted(rel[len("_pythonfmu/") : -len(".py")] for rel in runtime if not rel.endswith("__init__.py"))
    (root / "_pythonfmu").mkdir()
    (root / "_pythonfmu" / "__init__.py").write_text(
        '"""Build-time stand-in for pythonfmu (the FMU holds copies of its runtime modules)."""\n'
        "import importlib as _importlib\nimport sys as _sys\nimport pythonfmu as _p\n\n"
        f"for _name in {subs!r}:\n"
        '    _sys.modules[__name__ + "." + _name] = _importlib.import_module("pythonfmu." + _name)\n'
        'globals().update({k: v for k, v in vars(_p).items() if not k.startswith("__")})\n',
        encoding="utf-8",
    )
    module = f"{script.stem}_{tag}"
    loader = stage / f"{module}.py"
    dotted = [
        ".".join([private, *Path(rel[: -len(".py")]).parts]).removesuffix(".__init__")
        for rel in [*files, *runtime]
        if rel.endswith(".py")
    ]
    loader.write_text(_loader_source(module, private, script.stem, dotted), encoding="utf-8")
    return loader, root, tag, {f"{private}/{rel}": text for rel, text in runtime.items()}


#: pythonfmu modules that only build FMUs (not shipped).
_PYTHONFMU_BUILD_ONLY = ("builder.py", "csvbuilder.py", "deploy.py", "__main__.py")


def _pythonfmu_runtime() -> dict:
    """pythonfmu's runtime modules, ``{"_pythonfmu/<name>.py": text}`` (no build tools).

    Its ``__init__`` is kept without its import of the builder; the runtime
    modules import each other relatively only (checked).
    """
    import ast
    import importlib.util

    spec = importlib.util.find_spec("pythonfmu")
    if spec is None or spec.origin is None:
        raise RuntimeError("pythonfmu is not installed (pip install -e .[fmu])")
    here = Path(spec.origin).parent
    out = {}
    for f in sorted(here.glob("*.py")):
        if f.name in _PYTHONFMU_BUILD_ONLY:
            continue
        text = f.read_text(encoding="utf-8")
        if f.name == "__init__.py":
            text = "".join(
                line for line in text.splitlines(keepends=True) if not line.startswith("from .builder import")
            )
        for node in ast.walk(ast.parse(text, str(f))):
            absolute = (
                isinstance(node, ast.ImportFrom)
                and node.level == 0
                and (node.module or "").split(".")[0] == "pythonfmu"
            ) or (
                isinstance(node, ast.Import) and any(a.name.split(".")[0] == "pythonfmu" for a in node.names)
            )
            name = getattr(node, "module", None) or ""
            if absolute or (
                isinstance(node, ast.ImportFrom)
                and node.level
                and name.split(".")[0] + ".py" in _PYTHONFMU_BUILD_ONLY
            ):
                raise RuntimeError(
                    f"{f}:{node.lineno}: pythonfmu's runtime imports what is not "
                    f"shipped; attitude-fmu's build must be adapted"
                )
        out[f"_pythonfmu/{f.name}"] = text
    return out


def build_fmu(dest="dist", *, source=None) -> Path:
    """Build ``Attitude.fmu`` with pythonfmu into the directory ``dest``.

    The FMU is built with ``--no-external-tool --handle-state --serialize-state``.
    It ships its own copy of the library modules it runs (not the command
    line, the plots or these tools) and of pythonfmu's runtime modules as the
    package ``_attitude_fmu_<tag>`` (``<tag>``: the version and a hash of the
    shipped sources), with the imports of the slave scripts ``fmu/*.py``
    rewritten to it: a host that has imported ``attitude_fmu`` or ``pythonfmu``
    itself, or another build of the FMU, does not change what the FMU runs.
    numpy comes from the host's interpreter. The Linux binary is the C front
    ``fmu/shim/attitude_shim.c`` (compiled here with gcc) over pythonfmu's.
    The compiled kernels of the stream's per-step evaluation
    (:func:`attitude_fmu.stream.kernel_sources`) ship in the private package;
    the FMU never compiles at run time.

    Parameters
    ----------
    dest : str or path-like
        Output directory (created if missing).
    source : str or path-like, optional
        A source checkout (holding ``fmu/`` and ``src/attitude_fmu/``) to build
        from instead of this one.

    Returns
    -------
    Path
        ``dest/Attitude.fmu``.

    Raises
    ------
    FileNotFoundError
        ``fmu/Attitude.py`` is not found next to the source tree.
    RuntimeError
        pythonfmu failed; the message holds its output.
    """
    import tempfile

    script, package = _source_files(source)
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    version = _package_version(package)
    with tempfile.TemporaryDirectory(prefix="attitude_fmu_build_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        loader, private_dir, tag, runtime = _stage_sources(stage, script, package, version)
        _prebuild_kernels(stage, private_dir.name)
        fmu = pythonfmu_build(
            loader, tmp / "out", *_BUILD_OPTIONS, str(private_dir), cwd=tmp, name="Attitude"
        )
        shim = _build_shim(tmp)
        out = dest / "Attitude.fmu"
        partial = dest / ".Attitude.fmu.partial"
        _finish_fmu(fmu, partial, shim, tmp, runtime)
        os.replace(partial, out)
    return out


def _prebuild_kernels(stage: Path, private: str) -> None:
    """Compile the kernels of the stream's float segments into the staged private package.

    Traced by the staged copy itself (a subprocess importing ``private`` from
    ``stage``), so they are the kernels of the code the FMU ships:
    ``resources/<private>/_prebuilt/<platform>/k<hash>.so``, found by the FMU's
    copy of :mod:`attitude_fmu._kernels` by the hash of the source it traces
    (copied from the kernel cache where an earlier build compiled them).
    """
    code = (
        "import sys\n"
        f"sys.path.insert(0, {str(stage)!r})\n"
        f"from {private} import _kernels, stream\n"
        "_kernels.prebuild(stream.kernel_sources(), _kernels.PREBUILT)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=str(stage), capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the FMU's kernels failed:\n{proc.stderr[-3000:]}")


def pythonfmu_build(script, dest, *options, cwd=None, name=None) -> Path:
    """``pythonfmu build -f script -d dest *options`` (in ``cwd``); the FMU it wrote.

    The FMU is ``dest/<name>.fmu``, ``name`` the slave class (default: the
    script's stem). Raises RuntimeError, with
    pythonfmu's output, when it fails or writes no FMU.
    """
    script, dest = Path(script), Path(dest)
    cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(dest), *options]
    proc = subprocess.run(cmd, cwd=None if cwd is None else str(cwd), capture_output=True, text=True)
    fmu = dest / f"{name or script.stem}.fmu"
    if proc.returncode != 0 or not fmu.is_file():
        raise RuntimeError(f"pythonfmu build failed (exit {proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return fmu


def _build_shim(tmp: Path) -> Path:
    """Compile ``fmu/shim/attitude_shim.c`` (the FMU's Linux binary) into ``tmp``."""
    import shutil

    src = _ROOT / "fmu" / "shim" / "attitude_shim.c"
    cc = os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise RuntimeError(
            "building Attitude.fmu needs a C compiler (gcc) for its Linux "
            "binary fmu/shim/attitude_shim.c: install gcc (./build.sh does)"
        )
    out = tmp / "Attitude.so"
    cmd = [
        cc,
        "-shared",
        "-fPIC",
        "-O2",
        "-fvisibility=hidden",
        "-Wall",
        "-o",
        str(out),
        str(src),
        "-ldl",
        "-lpthread",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {src} failed ({' '.join(cmd)}):\n{proc.stderr}")
    return out


def _host_python_cfg() -> str:
    """resources/host_python.cfg: the Python the shim loads in a host without one.

    This interpreter: its shared libpython, its home (``sys.base_prefix``) and
    the site-packages that hold numpy (a venv's included).
    """
    import site
    import sysconfig

    lines = [
        "# The Python the FMU's binary loads in a host that has none (a C host, the",
        "# Ecos command line); recorded by attitude_fmu.fmu_tools.build_fmu.",
        "# Overridden by $ATTITUDE_FMU_LIBPYTHON, $ATTITUDE_FMU_PYTHONHOME and",
        "# $ATTITUDE_FMU_PYTHONPATH (docs/hosts.md).",
    ]
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    for var in ("INSTSONAME", "LDLIBRARY"):
        name = sysconfig.get_config_var(var) or ""
        if name.endswith(".so") or ".so." in name:
            lib = Path(libdir) / name
            if lib.is_file():
                lines.append(f"libpython={lib}")
                break
    lines.append(f"home={sys.base_prefix}")
    sites = []
    for d in [*site.getsitepackages(), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]:
        if d not in sites and Path(d).is_dir():
            sites.append(d)
    lines += [f"site={d}" for d in sites]
    return "\n".join(lines) + "\n"


def _finish_fmu(built: Path, out: Path, shim: Path, tmp: Path, runtime: dict):
    """Copy pythonfmu's FMU ``built`` to ``out`` with the shim as its Linux binary.

    pythonfmu's own copy of itself (resources/pythonfmu/, build tools included)
    is left out: the private package holds ``runtime``, its runtime modules.

    Adds the recorded Python (resources/host_python.cfg), the documentation
    (documentation/index.html, generated from the model description, and
    fmi-ls-ref.txt), the icon model.png and the committed reference experiment
    fmu/reference/ under extra/org.fmi-standard.fmi-ls-ref/.
    """
    import zipfile

    binary = "binaries/linux64/Attitude.so"
    with zipfile.ZipFile(built) as zin, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zout:
        md = zin.read("modelDescription.xml")
        for info in zin.infolist():
            name = info.filename
            if name.startswith("resources/pythonfmu/") or any(
                name.startswith(f"resources/{k.rpartition('/')[0]}/") for k in runtime
            ):
                continue
            data = zin.read(name)
            if info.filename == binary:
                zout.writestr(f"binaries/linux64/{_REAL_BINARY}", data)
                zout.writestr(binary, shim.read_bytes())
            else:
                zout.writestr(info.filename, data)
        for rel, text in runtime.items():
            zout.writestr(f"resources/{rel}", text)
        zout.writestr(f"resources/{_PYTHON_CFG}", _host_python_cfg())
        zout.writestr("documentation/index.html", _documentation_html(md))
        zout.writestr("documentation/fmi-ls-ref.txt", _LS_REF_TXT)
        png = tmp / "model.png"
        _draw_model_png(png)
        zout.write(png, "model.png")
        reference = _ROOT / "fmu" / "reference"
        for f in sorted(reference.glob("*")) if reference.is_dir() else []:
            if f.is_file() and f.suffix != ".fmu":
                zout.write(f, f"{LS_REF_DIR}/{f.name}")


_LS_REF_TXT = """Attitude.fmu: reference experiment (FMI layered standard for reference results)

extra/org.fmi-standard.fmi-ls-ref/ holds one experiment, listed in its
fmi-ls-manifest.xml: samples of an analytic spin-plus-coning motion at 10 Hz
streamed one sample ahead (Attitude_in.csv), default parameters (method
hermite), communication steps of 0.01 s from 0 to 2 s, and the FMU's outputs
q[1..4] and w[1..3] at every communication point (Attitude_ref.csv).
Attitude_ref.opt gives the same settings in the FMI Cross-Check format and
ReadMe.md says how far the reference is from the analytic motion. A result
within 1e-6 of the reference on every output reproduces it.
"""


def _documentation_html(model_description: bytes) -> str:
    """documentation/index.html: variables (from the model description), conventions, hosts."""
    import html
    import xml.etree.ElementTree as ET

    root = ET.fromstring(model_description)
    rows = []
    for sv in root.find("ModelVariables"):
        typ = sv[0]
        cells = [
            sv.get("name"),
            sv.get("causality", "local"),
            sv.get("variability", ""),
            typ.tag,
            typ.get("unit", ""),
            typ.get("start", ""),
            sv.get("description", ""),
        ]
        rows.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    exp = root.find("DefaultExperiment")
    default = (
        "" if exp is None else ", ".join(f"{k} = {html.escape(v)}" for k, v in sorted(exp.attrib.items()))
    )
    e = html.escape
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Attitude.fmu</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #bbb;padding:2px 6px;font-size:90%}}
code{{background:#f4f4f4}}</style></head><body>
<h1>Attitude.fmu <small>{e(root.get("version", ""))}</small></h1>
<p>{e(root.get("description", ""))}. FMI {e(root.get("fmiVersion", ""))} Co-Simulation,
generated by {e(root.get("generationTool", ""))} (attitude-fmu); GUID
<code>{e(root.get("guid", ""))}</code>. Default experiment: {default}.</p>
<img src="../model.png" alt="" width="128" height="128">

<h2>Conventions</h2>
<ul>
<li>Quaternion <code>[x, y, z, w]</code> = <code>[e sin(phi/2), cos(phi/2)]</code>: scalar
last (<code>q[4]</code>), Hamilton product, attitude of the body relative to the reference
frame (<code>v_ref = R(q) v_body</code>); q and -q are the same attitude, outputs are
sign-continuous.</li>
<li>Body rate <code>w</code> in body axes (rad/s), <code>q' = 1/2 q (x) [w, 0]</code>; the
output <code>w</code> is the exact derivative of the output <code>q</code>.</li>
<li>SI units: s, rad, rad/s, N.m, kg.m2; inertia <code>J</code> in body axes, symmetric
positive definite.</li>
<li>Samples are streamed through <code>sample.q</code>, <code>sample.w</code> and
<code>sample.t</code>: a new sample is taken when <code>sample.t</code> changes. Past the
newest sample the output is propagated and <code>extrapolating</code> is true. The
<code>table</code> parameter names a CSV or CCSDS AEM file whose samples come first.</li>
<li>Errors (bad parameters, bad samples) are logged with the variable and the value, and
the step is refused (fmi2Discard); nothing held is lost.</li>
</ul>

<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>unit</th>
<th>start</th><th>description</th></tr>
{chr(10).join(rows)}
</table>

<h2>Host requirements</h2>
<ul>
<li>Python 3 with numpy. The FMU ships its own copy of the attitude_fmu modules it runs
(under a private name: a host that imported attitude_fmu, or another build of this FMU,
changes nothing) and of pythonfmu's runtime modules; numpy is not shipped.</li>
<li>A Python host (fmpy, libcosimpy, ecospy, ...) runs the FMU in its own interpreter,
which must have numpy.</li>
<li>Any other host on Linux (a C program, the Ecos command line): the FMU's binary loads
the Python it was built with (named in <code>resources/host_python.cfg</code>). Another
one is chosen with the environment variables <code>ATTITUDE_FMU_LIBPYTHON</code> (its
<code>libpython3.x.so</code>), <code>ATTITUDE_FMU_PYTHONHOME</code> and
<code>ATTITUDE_FMU_PYTHONPATH</code> (site-packages holding numpy, <code>:</code>-separated).
Without a usable Python, fmi2Instantiate fails with a logged message.</li>
<li>The resource location must be a <code>file:</code> URI (percent-encoded as RFC 3986
asks) or an absolute path; any characters are allowed in the path.</li>
<li>String values are UTF-8; other bytes are refused by fmi2SetString with fmi2Error.</li>
</ul>

<h2>Limits</h2>
<ul>
<li>Co-Simulation only; no directional derivatives, input or output derivatives,
fmi2CancelStep or fmi2GetStatus (they return fmi2Error).</li>
<li>The host process should end without running its exit-time finalizers once the
FMU has been loaded (pythonfmu 0.7.0's library can abort a Python host at exit).</li>
<li>pythonfmu keeps 3 to 5 KiB per fmi2Instantiate/fmi2FreeInstance cycle and a few
hundred bytes per logged message for the life of the process.</li>
<li>A step costs tens of microseconds (Python): see the project's benchmarks.</li>
</ul>

<h2>Reference results</h2>
<p><code>extra/org.fmi-standard.fmi-ls-ref/</code> (FMI layered standard for reference
results, see <a href="fmi-ls-ref.txt">fmi-ls-ref.txt</a>): the input signal, the
reference outputs and the settings of one experiment.</p>
</body></html>
"""


def _draw_model_png(path: Path):
    """The FMU's icon: body axes and the rotation between two attitudes (matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(1.28, 1.28), dpi=100)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_aspect("equal")
    ax.axis("off")
    th = np.linspace(0.25 * np.pi, 1.85 * np.pi, 60)
    ax.plot(0.85 * np.cos(th), 0.85 * np.sin(th), color="0.4", lw=2)
    ax.annotate(
        "",
        xy=(0.85 * np.cos(th[-1]), 0.85 * np.sin(th[-1])),
        xytext=(0.85 * np.cos(th[-3]), 0.85 * np.sin(th[-3])),
        arrowprops={"arrowstyle": "-|>", "color": "0.4", "lw": 2},
    )
    for (dx, dy), c in (((0.6, -0.25), "tab:red"), ((0.15, 0.6), "tab:green"), ((-0.45, -0.4), "tab:blue")):
        ax.annotate("", xy=(dx, dy), xytext=(0, 0), arrowprops={"arrowstyle": "-|>", "color": c, "lw": 2.5})
    ax.text(0.0, -1.05, "q, w", ha="center", va="bottom", fontsize=11)
    fig.savefig(path, dpi=100, transparent=False, facecolor="white")


def validate_fmu(path) -> list[str]:
    """Problems fmpy's validation finds in the FMU (an empty list when none).

    Parameters
    ----------
    path : str or path-like
        The ``.fmu`` file.

    Returns
    -------
    list of str
    """
    from fmpy.validation import validate_fmu as _validate

    return [str(p) for p in _validate(str(path))]


# the analytic truth lives in attitude_fmu.testing (re-exported for old callers)
from .testing import angle_error, spin_coning  # noqa: E402, F401


def sample_inputs(t, q, w=None, *, ahead=1, start=None, torque=None):
    """fmpy input signal (structured array) that streams samples through ``sample.*``.

    The sample inputs are piecewise constant: sample ``k`` is presented from
    ``t[k - ahead]`` until ``t[k - ahead + 1]`` (``ahead=1``: one sample
    ahead, what a look-ahead producer or a table gives; ``ahead=0``: each
    sample arrives at its own time tag, causal streaming). A switch is a pair
    of rows at the same time (fmpy's event convention): at ``start`` the
    initialization sees sample 0 and the first step sees sample ``ahead``.

    Parameters
    ----------
    t : array_like, shape (N,)
        Sample time tags (s), strictly increasing.
    q : array_like, shape (N, 4)
        Sample attitudes, scalar last.
    w : array_like, shape (N, 3), optional
        Sample body rates (rad/s); zeros when omitted.
    ahead : int
        How many samples ahead of time the producer sends (>= 0). A master
        sets one value per input per step, so with ``ahead > 1`` samples
        1 .. ahead-1 are never presented (the first step sees sample
        ``ahead``): the first interval then spans ``ahead`` periods.
    start : float, optional
        Simulation start time (s); default ``t[0]``.
    torque : array_like, shape (3,), optional
        Constant body torque (N.m) to add as the ``torque[1..3]`` inputs.

    Returns
    -------
    numpy structured array
        Columns ``time`` and the ``sample.*`` (and ``torque[*]``) inputs.
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    w = np.zeros((t.size, 3)) if w is None else np.asarray(w, dtype=float)
    start = float(t[0] if start is None else start)
    names = INPUTS[:8] + (INPUTS[8:] if torque is not None else [])
    rows = []

    def values(k):
        v = list(q[k]) + list(w[k]) + [t[k]]
        if torque is not None:
            v += [float(x) for x in torque]
        return v

    rows.append([start - 1.0] + values(0))
    rows.append([start] + values(0))
    k = min(ahead, t.size - 1)
    rows.append([start] + values(k))
    while k + 1 < t.size:
        switch = t[k + 1 - ahead]
        if switch > start:
            rows.append([switch] + values(k))
            rows.append([switch] + values(k + 1))
        else:
            rows[-1] = [start] + values(k + 1)
        k += 1
    rows.append([max(t[-1], start) + 1e3] + values(t.size - 1))
    dtype = [("time", float)] + [(n, float) for n in names]
    return np.array([tuple(r) for r in rows], dtype=dtype)


def read_inputs_csv(path):
    """Read an input CSV (header ``time``, then FMU input names) as a structured array."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    header = [h.strip() for h in rows[0]]
    if not header or header[0] != "time":
        raise ValueError(f"{path}: the first column must be `time`, got {header[:1]}.")
    data = [tuple(float(x) for x in r) for r in rows[1:] if r]
    return np.array(data, dtype=[(h, float) for h in header])


def _write_csv(array, path):
    """Write a structured array as CSV (lossless floats), atomically (tables.replace_atomically)."""
    from .tables import replace_atomically

    names = list(array.dtype.names)

    def write(tmp):
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            wr = csv.writer(f, lineterminator="\n")
            wr.writerow(names)
            for row in array:
                wr.writerow(
                    [
                        repr(float(v)) if array.dtype[n].kind == "f" else str(int(v))
                        for v, n in zip(row, names)
                    ]
                )

    return replace_atomically(path, write)


def _write_text(path, text):
    """Write ``text`` to ``path`` atomically: a killed run never leaves a partial file."""
    from .tables import replace_atomically

    return replace_atomically(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def simulate(
    fmu_path,
    *,
    table=None,
    inputs=None,
    method="hermite",
    stop,
    step,
    parameters=None,
    progress=True,
    start=0.0,
):
    """Run ``Attitude.fmu`` under fmpy (co-simulation) and return its outputs.

    Parameters
    ----------
    fmu_path : str or path-like
        The FMU.
    table : str or path-like, optional
        CSV or CCSDS AEM table given to the FMU's ``table`` parameter.
    inputs : str, path-like or numpy structured array, optional
        Input signal: a CSV (``time`` then FMU input names, e.g. from
        :func:`sample_inputs`) or the structured array itself.
    method : str
        The ``method`` parameter.
    stop : float
        Stop time (s).
    step : float
        Communication step (s).
    parameters : dict, optional
        Further start values by FMU variable name (``"delay"``, ``"J[1,1]"``, ...).
    progress : bool
        Show a tqdm progress bar when the run takes longer than a second.
    start : float
        Start time (s).

    Returns
    -------
    numpy structured array
        Columns ``time``, ``q[1..4]``, ``w[1..3]``, ``ambiguous``,
        ``extrapolating``, ``samples``.

    Raises
    ------
    RuntimeError
        The FMU refused a step (bad input or parameter): the message gives the
        time and the FMU's first logged error. The FMU's log is printed.
    """
    from fmpy import simulate_fmu

    start_values = {"method": method}
    if table is not None:
        start_values["table"] = str(Path(table).resolve())
    if parameters:
        start_values.update(parameters)
    if inputs is not None and not isinstance(inputs, np.ndarray):
        inputs = read_inputs_csv(inputs)
    bar = None
    callback = None
    if progress:
        from tqdm import tqdm

        # the bar starts at the first step, after initialization (where the FMU reads
        # its table): its rate and ETA are those of the steps alone
        span = float(stop - start)
        state = {"bar": None, "shown": 0.0, "last": 0.0}

        def callback(t, recorder):
            now = _time.perf_counter()
            if state["bar"] is None:
                state["bar"] = tqdm(
                    total=span,
                    delay=1.0,
                    unit="s",
                    desc="simulate",
                    disable=None,
                    bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} s [{elapsed}<{remaining}]",
                )
                state["last"] = now
            elif now - state["last"] > 0.1:
                done = min(span, float(t - start))
                state["bar"].update(done - state["shown"])
                state["shown"], state["last"] = done, now
            return True

    try:
        # fmpy prints "Warning: missing input for variable ..." for every input the
        # signal leaves unconnected; those are deliberate here (an unset sample.t
        # means "no streamed samples"), so silence them and nothing else
        sink = io.StringIO()
        quiet = os.environ.get("ATTITUDE_FMU_STDERR")
        os.environ["ATTITUDE_FMU_STDERR"] = "0"  # (its log is printed below: no stderr copy)
        with contextlib.redirect_stdout(sink):
            result = simulate_fmu(
                str(fmu_path),
                start_time=start,
                stop_time=stop,
                output_interval=step,
                start_values=start_values,
                input=inputs,
                output=list(OUTPUTS),
                step_finished=callback,
                fmi_type="CoSimulation",
                debug_logging=True,
            )  # the FMU logs only warnings and errors
    finally:
        if quiet is None:
            os.environ.pop("ATTITUDE_FMU_STDERR", None)
        else:
            os.environ["ATTITUDE_FMU_STDERR"] = quiet
        logged = [
            line
            for line in sink.getvalue().splitlines()
            if not line.startswith("Warning: missing input for variable")
        ]
        for line in logged:
            print(line)
        bar = state["bar"] if progress else None
        if bar is not None:
            end_t = float(result["time"][-1]) if "result" in locals() and len(result) else None
            if end_t is not None:  # the last steps, so that a finished run shows 100%
                bar.update(min(span, end_t - start) - state["shown"])
            bar.close()
    end = float(result["time"][-1]) if len(result) else start
    if end < stop - 1e-9 * max(1.0, abs(stop)):
        errors = [line for line in logged if line.startswith("[ERROR]")]
        why = errors[0][len("[ERROR] ") :] if errors else "no message logged"
        raise RuntimeError(f"the FMU refused a step at t = {end!r} s: {why}")
    return result


#: The reference experiment (fmu/reference/, the FMU's extra/, the Cross-Check
#: export): samples of :func:`spin_coning` at 10 Hz streamed one sample ahead,
#: default parameters (hermite), 0.01 s communication steps from 0 to 2 s.
REFERENCE = {"start": 0.0, "stop": 2.0, "step": 0.01, "period": 0.1}
#: Where the FMI layered standard for reference results puts its files in an FMU.
LS_REF_DIR = "extra/org.fmi-standard.fmi-ls-ref"


def reference_inputs():
    """The input signal of the reference experiment (starts at StartTime, no event there).

    Sample ``k`` is presented one sample ahead, from ``t[k - 1]`` to ``t[k]``
    (as :func:`sample_inputs` with ``ahead=1``), except that sample 0 is held
    from StartTime to the first communication point: the switch to sample 1
    is an event at ``StartTime + step``, never at StartTime itself, so every
    importer (whichever side of an event at StartTime it applies) presents
    sample 0 at initialization and during the first step.
    """
    r = REFERENCE
    t = np.arange(r["start"], r["stop"] + 1.5 * r["period"], r["period"])
    q, w = spin_coning(t)
    rows = sample_inputs(t, q, w, ahead=1, start=r["start"])
    rows = rows[(rows["time"] >= r["start"]) & (rows["time"] <= r["stop"] + r["period"])]
    # rows[0] = (start, sample 0), rows[1] = (start, sample 1): the switch moves
    # to the first communication point
    when = r["start"] + r["step"]
    hold, switch = rows[0].copy(), rows[1].copy()
    hold["time"] = switch["time"] = when
    rest = rows[2:]
    return np.array([rows[0], hold, switch] + list(rest[rest["time"] > when]), dtype=rows.dtype)


def write_reference(dest, fmu_path) -> list[Path]:
    """Write the reference experiment of ``fmu_path`` into ``dest``.

    Files (the FMI Cross-Check names, which the Reference-FMUs use too):
    ``Attitude_in.csv`` (:func:`reference_inputs`), ``Attitude_ref.csv`` (the
    FMU's outputs ``q[1..4]``, ``w[1..3]`` under fmpy, checked against the
    analytic motion), ``Attitude_ref.opt``, ``ReadMe.md``, and the manifest of
    the FMI layered standard for reference results, ``fmi-ls-manifest.xml``.
    The FMU is run in this process (end it with :func:`exit_now`).

    Parameters
    ----------
    dest : str or path-like
        Output directory (created if missing).
    fmu_path : str or path-like
        The FMU.

    Returns
    -------
    list of Path
        The files written.
    """
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    r = REFERENCE
    inputs = reference_inputs()
    fin = dest / "Attitude_in.csv"
    _write_csv(inputs, fin)
    res = simulate(fmu_path, inputs=inputs, stop=r["stop"], step=r["step"], start=r["start"], progress=False)
    qt, _ = spin_coning(res["time"])
    qr = np.stack([res[f"q[{i}]"] for i in range(1, 5)], axis=-1)
    err = angle_error(qr, qt)
    if not err.max() < 1e-4:  # hermite at 10 Hz: ~1e-7; the first step propagates: ~1e-5
        raise RuntimeError(f"the reference run is {err.max():.3g} rad off the analytic motion")
    ref = np.zeros(res.shape, dtype=[("time", float)] + [(n, float) for n in OUTPUTS[:7]])
    for n in ref.dtype.names:
        ref[n] = res[n]
    fref = dest / "Attitude_ref.csv"
    _write_csv(ref, fref)
    fopt = dest / "Attitude_ref.opt"
    _write_text(
        fopt, f"StartTime,{r['start']!r}\nStopTime,{r['stop']!r}\nStepSize,{r['step']!r}\nRelTol,1e-6\n"
    )
    readme = dest / "ReadMe.md"
    _write_text(
        readme,
        "# Attitude.fmu (attitude-fmu), FMI 2.0 Co-Simulation: reference experiment\n\n"
        "Samples of an analytic spin-plus-coning motion (spin 2 rad/s about body z, whose\n"
        "axis cones at 0.3 rad about reference z at 0.7 rad/s) at 10 Hz are streamed one\n"
        "sample ahead through `sample.q[1..4]`, `sample.w[1..3]` and `sample.t`\n"
        "(`Attitude_in.csv`, from StartTime; a pair of rows at the same time is a switch of\n"
        "the held sample, at a communication point: sample 0 is held at initialization and\n"
        "during the first step, sample k + 1 from t = 0.1 k on). With the default parameters\n"
        "(`method = hermite`) the FMU interpolates them; `Attitude_ref.csv` holds its outputs\n"
        "`q[1..4]` (scalar last) and `w[1..3]` (rad/s) at every 0.01 s communication point,\n"
        f"computed with fmpy {_fmpy_version()}.\n\n"
        f"From t = 0.02 s on the reference is within {err[2:].max():.1e} rad (attitude angle)\n"
        "of the analytic motion, the accuracy of cubic Hermite interpolation at this sample\n"
        f"rate; at t = 0.01 s, after a first step that propagates sample 0 with its rate,\n"
        f"within {err[:2].max():.1e} rad. Compare with a tolerance of 1e-6 on every output.\n\n"
        "Importers: the FMU needs Python 3 with numpy. Python hosts run it in their own\n"
        "interpreter; other hosts (C programs, the Ecos command line) need nothing: the\n"
        "FMU's binary loads the Python it was built with (see the FMU's\n"
        "documentation/index.html for the environment variables that name another).\n",
    )
    manifest = dest / "fmi-ls-manifest.xml"
    _write_text(
        manifest,
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<fmiReferences xmlns:fmi-ls="http://fmi-standard.org/fmi-ls-manifest"\n'
        '    fmi-ls:fmi-ls-name="org.fmi-standard.fmi-ls-ref" fmi-ls:fmi-ls-version="1.0.0-rc.1"\n'
        '    fmi-ls:fmi-ls-description="Layered Standard providing related files, reference '
        'stimuli and results for an FMU.">\n'
        f'  <Experiment name="spin_coning_hermite" description="10 Hz samples of a spin-plus-'
        f'coning motion streamed one sample ahead, default parameters (hermite)"\n'
        f'      startTime="{r["start"]!r}" stopTime="{r["stop"]!r}" stepSize="{r["step"]!r}" '
        f'tolerance="1e-6">\n'
        '    <Stimuli source="Attitude_in.csv"/>\n'
        '    <References source="Attitude_ref.csv"/>\n'
        "  </Experiment>\n"
        '  <Related type="text/markdown" source="ReadMe.md" role="documentation" '
        'description="The reference experiment"/>\n'
        '  <Related type="text/plain" source="Attitude_ref.opt" role="settings" '
        'description="The experiment settings in the FMI Cross-Check format"/>\n'
        "</fmiReferences>\n",
    )
    return [fin, fref, fopt, readme, manifest]


def write_crosscheck(dest, fmu_path=None) -> list[Path]:
    """Write an FMI Cross-Check export of ``Attitude.fmu`` into ``dest``.

    Files: ``Attitude.fmu``, ``Attitude_in.csv``, ``Attitude_ref.csv``,
    ``Attitude_ref.opt`` and ``ReadMe.md`` of the reference experiment
    (:func:`write_reference`, :data:`REFERENCE`). The input file starts at
    StartTime and has no event there (the Cross-Check rules).

    Parameters
    ----------
    dest : str or path-like
        Output directory (created if missing).
    fmu_path : str or path-like, optional
        An existing FMU to export; built with :func:`build_fmu` when omitted.

    Returns
    -------
    list of Path
        The files written.
    """
    import shutil

    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    fmu = dest / "Attitude.fmu"
    if fmu_path is None:
        built = build_fmu(dest)
        if built.resolve() != fmu.resolve():
            shutil.copy2(built, fmu)
    elif Path(fmu_path).resolve() != fmu.resolve():
        from .tables import replace_atomically

        replace_atomically(fmu, lambda tmp: shutil.copy2(fmu_path, tmp))
    files = write_reference(dest, fmu)
    files[-1].unlink()  # the layered standard's manifest is for inside an FMU
    return [fmu] + files[:-1]


def _fmpy_version() -> str:
    try:
        import fmpy

        return fmpy.__version__
    except Exception:  # pragma: no cover
        return "(unknown version)"


if __name__ == "__main__":  # python -m attitude_fmu.fmu_tools reference DEST [FMU]
    if len(sys.argv) in (3, 4) and sys.argv[1] == "reference":
        for _p in write_reference(
            sys.argv[2], sys.argv[3] if len(sys.argv) == 4 else build_fmu(Path(sys.argv[2]) / "_build")
        ):
            print(_p)
        exit_now(0)
    print("usage: python -m attitude_fmu.fmu_tools reference DEST [FMU]", file=sys.stderr)
    exit_now(2)
