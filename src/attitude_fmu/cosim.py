"""Closed-loop co-simulation tooling: the PD controller FMU, an fmpy master, the SSP.

The closed loop of ``examples/closed_loop/``: ``Attitude.fmu`` in
``method = propagate`` (a rigid-body plant with inertia ``J``, initial state
``q0``, ``w0``) and ``Controller.fmu`` (a PD attitude controller built with
pythonfmu from ``examples/closed_loop/Controller.py``), connected::

    plant.q[1..4] -> controller.q[1..4]
    plant.w[1..3] -> controller.w[1..3]
    controller.torque[1..3] -> plant.torque[1..3]

fmpy has no multi-FMU master for co-simulation: :class:`ClosedLoop` is a small
fixed-step one on fmpy's ``FMU2Slave``, with the coupling of libcosim's and
Ecos' fixed-step algorithms, so the three masters give the same run:

* Initialization Mode: the plant's outputs are passed to the controller, then
  the controller's torque to the plant (initial values along connections);
  after ``fmi2ExitInitializationMode`` every output is passed once more;
* each step from ``t``: both FMUs step from ``t`` on the inputs set before,
  then the outputs read after the step are set as the connected inputs
  (Jacobi: all outputs are read before any input is set). ``Controller.fmu``
  computes its torque in ``fmi2DoStep`` from the inputs held at ``t``, so the
  plant sees over ``[t_k, t_k + h]`` the torque of the state at ``t_k-1`` (at
  ``t_0`` for the first step): one step of computational delay, whatever order
  a master steps in.

Tooling layer: imports fmpy; the library modules never import this one. A
process that ran a :class:`ClosedLoop` must end with
:func:`attitude_fmu.fmu_tools.exit_now` (pythonfmu's exit-time fault, see
docs/fmu.md).

Conventions: quaternions ``[x, y, z, w]`` scalar last, reference to body;
body rates (rad/s) and torques (N.m) in body axes; times in s.
"""

from __future__ import annotations

import math
import shutil
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

__all__ = [
    "build_controller_fmu",
    "build_ssp",
    "ssd_parameters",
    "ClosedLoop",
    "CONNECTIONS",
    "DEFAULT_OUTPUTS",
    "CONTROLLER_SOURCE",
    "SSD_SOURCE",
]

_ROOT = Path(__file__).resolve().parents[2]
#: The controller's pythonfmu source.
CONTROLLER_SOURCE = _ROOT / "examples" / "closed_loop" / "Controller.py"
#: The closed loop's SSP system structure (connections, parameters, step).
SSD_SOURCE = _ROOT / "examples" / "closed_loop" / "SystemStructure.ssd"

#: (from, to) of every connection, names prefixed with the element.
CONNECTIONS = (
    [(f"plant.q[{i}]", f"controller.q[{i}]") for i in range(1, 5)]
    + [(f"plant.w[{i}]", f"controller.w[{i}]") for i in range(1, 4)]
    + [(f"controller.torque[{i}]", f"plant.torque[{i}]") for i in range(1, 4)]
)
#: What :meth:`ClosedLoop.run` returns (after ``time``) unless told otherwise.
DEFAULT_OUTPUTS = tuple(
    [f"plant.q[{i}]" for i in range(1, 5)]
    + [f"plant.w[{i}]" for i in range(1, 4)]
    + [f"controller.torque[{i}]" for i in range(1, 4)]
    + ["controller.error"]
)
_ELEMENTS = ("plant", "controller")
_SSD_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}


def build_controller_fmu(dest="dist") -> Path:
    """Build ``Controller.fmu`` from ``examples/closed_loop/Controller.py`` into ``dest``.

    Built with pythonfmu (``--no-external-tool``), like
    :func:`attitude_fmu.fmu_tools.build_fmu` builds ``Attitude.fmu``. The
    controller uses only the Python standard library.

    Parameters
    ----------
    dest : str or path-like
        Output directory (created if missing).

    Returns
    -------
    Path
        ``dest/Controller.fmu``.

    Raises
    ------
    FileNotFoundError
        The source is not there (an installed wheel ships no ``examples/``).
    RuntimeError
        pythonfmu failed; the message holds its output.
    """
    if not CONTROLLER_SOURCE.is_file():
        raise FileNotFoundError(
            f"{CONTROLLER_SOURCE}: the controller source is not there; build_controller_fmu() "
            "needs a source checkout of attitude-fmu."
        )
    dest = Path(dest).resolve()
    dest.mkdir(parents=True, exist_ok=True)
    from .fmu_tools import pythonfmu_build

    return pythonfmu_build(CONTROLLER_SOURCE, dest, "--no-external-tool", cwd=CONTROLLER_SOURCE.parent)


def build_ssp(dest, plant_fmu=None, controller_fmu=None, ssd=None) -> Path:
    """Write ``ClosedLoop.ssp``: the system structure and the two FMUs, zipped (SSP 1.0).

    The archive holds ``SystemStructure.ssd`` at its root and the FMUs as
    ``resources/Attitude.fmu``, ``resources/Controller.fmu`` (the sources the
    SSD names). libcosim (``CosimExecution.from_ssp_file``) and Ecos
    (``EcosSimulationStructure`` from the ``.ssp``) run it unchanged.

    Parameters
    ----------
    dest : str or path-like
        The ``.ssp`` file to write, or a directory (then ``dest/ClosedLoop.ssp``).
    plant_fmu, controller_fmu : str or path-like, optional
        ``Attitude.fmu`` and ``Controller.fmu``; by default ``dist/Attitude.fmu``
        (built if missing) and a ``Controller.fmu`` built into ``dist/``.
    ssd : str or path-like, optional
        The system structure; default ``examples/closed_loop/SystemStructure.ssd``.

    Returns
    -------
    Path
        The ``.ssp`` written.
    """
    ssd = Path(SSD_SOURCE if ssd is None else ssd)
    dest = Path(dest)
    if dest.suffix != ".ssp":
        dest = dest / "ClosedLoop.ssp"
    dest.parent.mkdir(parents=True, exist_ok=True)
    if plant_fmu is None:
        plant_fmu = _ROOT / "dist" / "Attitude.fmu"
        if not plant_fmu.is_file():
            from .fmu_tools import build_fmu

            plant_fmu = build_fmu(plant_fmu.parent)
    if controller_fmu is None:
        controller_fmu = build_controller_fmu(_ROOT / "dist")
    for name, path in (("plant_fmu", plant_fmu), ("controller_fmu", controller_fmu), ("ssd", ssd)):
        if not Path(path).is_file():
            raise FileNotFoundError(f"`{name}`: {path} is not a file.")
    tmp = dest.with_suffix(".ssp.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(ssd, "SystemStructure.ssd")
        z.write(plant_fmu, "resources/Attitude.fmu")
        z.write(controller_fmu, "resources/Controller.fmu")
    shutil.move(tmp, dest)
    return dest


def ssd_parameters(ssd=None) -> dict:
    """The parameter values an SSD binds, by prefixed name (``"plant.J[1,1]"``: 1.2).

    Reads the inline ``ssd:ParameterValues`` of each component (Real values as
    floats, String values as str): the values the SSP gives libcosim and Ecos,
    for :meth:`ClosedLoop.run` to run the same system.

    Parameters
    ----------
    ssd : str or path-like, optional
        Default ``examples/closed_loop/SystemStructure.ssd``.

    Returns
    -------
    dict
    """
    ssd = Path(SSD_SOURCE if ssd is None else ssd)
    root = ET.parse(ssd).getroot()
    out = {}
    for comp in root.iterfind("ssd:System/ssd:Elements/ssd:Component", _SSD_NS):
        element = comp.get("name")
        for par in comp.iterfind(".//ssv:Parameter", _SSD_NS):
            for kind, conv in (("Real", float), ("String", str), ("Integer", int)):
                node = par.find(f"ssv:{kind}", _SSD_NS)
                if node is not None:
                    out[f"{element}.{par.get('name')}"] = conv(node.get("value"))
    return out


class _Slave:
    """One FMU2Slave, extracted and instantiated once, with its value references."""

    def __init__(self, path, instance_name, log):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such FMU.")
        md = read_model_description(str(path))
        self.path = path
        self.unzipdir = extract(str(path))
        self.vars = {v.name: v for v in md.modelVariables}
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=self.unzipdir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        self.fmu.instantiate(callbacks=log, loggingOn=True)
        self.terminated = False

    def vr(self, name, what):
        try:
            return self.vars[name].valueReference
        except KeyError:
            raise ValueError(f"{what}: {self.path.name} has no variable {name!r}.") from None

    def set(self, name, value, what):
        v = self.vars.get(name)
        vr = self.vr(name, what)
        if v.type == "String":
            if not isinstance(value, str):
                raise TypeError(f"{what}: {name} is a String, got {value!r}.")
            self.fmu.setString([vr], [value])
        elif v.type == "Real":
            if isinstance(value, (str, bool)):
                raise TypeError(f"{what}: {name} is a Real, got {value!r}.")
            self.fmu.setReal([vr], [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            self.fmu.setInteger([vr], [int(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean([vr], [bool(value)])
        else:
            raise TypeError(f"{what}: {name} has type {v.type}, which cannot be set.")

    def close(self):
        if not self.terminated:
            try:
                self.fmu.terminate()
            except Exception:  # a failed run: free it anyway
                pass
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipdir, ignore_errors=True)


class ClosedLoop:
    """The plant and controller FMUs under a fixed-step fmpy master.

    Both FMUs are extracted and instantiated once; each :meth:`run` resets
    them (``fmi2Reset``) and runs from scratch, so a sweep pays the
    extraction and the Python start-up of the pythonfmu FMUs once.

    Parameters
    ----------
    plant_fmu : str or path-like
        ``Attitude.fmu`` (run with ``method = propagate`` unless the run's
        parameters say otherwise).
    controller_fmu : str or path-like
        ``Controller.fmu`` (see :func:`build_controller_fmu`).

    Examples
    --------
    >>> loop = ClosedLoop("dist/Attitude.fmu", "dist/Controller.fmu")  # doctest: +SKIP
    >>> res = loop.run({"plant.J[1,1]": 1.2, "controller.Kp": 2.0}, stop=10.0)  # doctest: +SKIP
    >>> res["time"], res["plant.q[4]"], res["controller.torque[1]"]  # doctest: +SKIP
    >>> loop.close()  # doctest: +SKIP
    """

    def __init__(self, plant_fmu, controller_fmu):
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.messages: list[str] = []
        labels = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

        def logger(component, instance, status, category, message):
            label = labels[status] if 0 <= status < len(labels) else str(status)
            self.messages.append(
                f"[{label}] {instance.decode(errors='replace')}: {message.decode(errors='replace')}"
            )

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(cb)
        except Exception:  # no proxy: messages keep their printf placeholders
            pass
        self._callbacks = cb  # kept alive: the FMUs hold pointers into it
        self._slaves = {}
        self._slaves["plant"] = _Slave(plant_fmu, "plant", cb)
        try:
            self._slaves["controller"] = _Slave(controller_fmu, "controller", cb)
        except BaseException:
            self._slaves["plant"].close()
            raise
        self._runs = 0
        self._closed = False

    # ------------------------------------------------------------------
    def _split(self, name, what):
        element, sep, var = name.partition(".")
        if not sep or element not in _ELEMENTS:
            raise ValueError(f"{what}: {name!r} must start with 'plant.' or 'controller.'.")
        return self._slaves[element], var

    def run(self, parameters: dict, start=0.0, stop=30.0, step=0.01, outputs=DEFAULT_OUTPUTS) -> dict:
        """Run the closed loop from ``start`` to ``stop`` with fixed steps of ``step``.

        Parameters
        ----------
        parameters : dict of str to float or str
            Start values by prefixed variable name: ``"plant.J[1,1]"``,
            ``"plant.q0[4]"``, ``"plant.w0[2]"``, ``"controller.Kp"``,
            ``"controller.Kd"``, ``"controller.q_target[1]"``, ... Values not
            given keep the FMUs' start values, except ``plant.method``, which
            is ``"propagate"`` unless given.
        start, stop : float
            Start and stop time (s); ``stop - start`` must be a whole number
            of steps (to a relative 1e-9).
        step : float
            Communication step (s), the same for both FMUs.
        outputs : sequence of str
            Prefixed variable names to record (any Real, Integer or Boolean
            variable of either FMU).

        Returns
        -------
        dict of str to ndarray, shape (N + 1,)
            ``"time"`` (``start + k * step``) and each output at those times:
            row 0 after initialization, row k after the k-th step. A
            controller's torque in row k is the torque the plant sees over
            step k (from ``t_k`` to ``t_k+1``).

        Raises
        ------
        ValueError, TypeError
            A bad argument, a name without ``plant.``/``controller.``, an
            unknown variable, a value of the wrong type.
        RuntimeError
            An FMU refused a call; the message gives the time and the FMUs' log.
        """
        if self._closed:
            raise RuntimeError("this ClosedLoop is closed.")
        if not isinstance(parameters, dict):
            raise TypeError(f"`parameters` must be a dict, got {type(parameters).__name__}.")
        start, stop, step = (float(x) for x in (start, stop, step))
        for name, val in (("start", start), ("stop", stop), ("step", step)):
            if not math.isfinite(val):
                raise ValueError(f"`{name}` must be finite, got {val!r}.")
        if not step > 0.0:
            raise ValueError(f"`step` must be positive, got {step!r}.")
        n_float = (stop - start) / step
        n = int(round(n_float))
        if n < 1 or abs(n_float - n) > 1e-9 * max(1.0, n):
            raise ValueError(
                f"`stop` - `start` = {stop - start!r} s must be a positive whole "
                f"number of `step` = {step!r} s."
            )
        if isinstance(outputs, str):
            outputs = (outputs,)
        out_refs = []
        for name in outputs:
            slave, var = self._split(name, "`outputs`")
            v = slave.vars.get(var)
            if v is None:
                raise ValueError(f"`outputs`: {slave.path.name} has no variable {var!r}.")
            if v.type not in ("Real", "Integer", "Boolean", "Enumeration"):
                raise ValueError(f"`outputs`: {name} is a {v.type}; only numbers are recorded.")
            out_refs.append((slave, v.type, v.valueReference))
        params = {"plant.method": "propagate"}
        params.update(parameters)
        plan = []
        for name, value in params.items():
            slave, var = self._split(str(name), "`parameters`")
            slave.vr(var, "`parameters`")
            plan.append((slave, var, value, name))
        # the connections grouped by (source, destination) FMU: one fmi2GetReal and
        # one fmi2SetReal per group and exchange
        groups = {}
        for src, dst in CONNECTIONS:
            s_slave, s_var = self._split(src, "connection")
            d_slave, d_var = self._split(dst, "connection")
            g = groups.setdefault((id(s_slave), id(d_slave)), (s_slave.fmu, [], d_slave.fmu, []))
            g[1].append(s_slave.vr(s_var, "connection"))
            g[3].append(d_slave.vr(d_var, "connection"))
        plant_fmu = self._slaves["plant"].fmu
        ctrl_in = [g for g in groups.values() if g[2] is not plant_fmu]
        plant_in = [g for g in groups.values() if g[2] is plant_fmu]
        reads = self._read_plan(out_refs)
        slaves = list(self._slaves.values())
        self.messages.clear()
        t = start
        try:
            for s in slaves:
                if self._runs:
                    s.fmu.reset()
                    s.terminated = False
                s.fmu.setupExperiment(startTime=start, stopTime=stop)
            for slave, var, value, name in plan:
                slave.set(var, value, f"`parameters`[{name!r}]")
            for s in slaves:
                s.fmu.enterInitializationMode()
            self._runs += 1
            # initial values along the connections: plant -> controller -> plant
            self._transfer(ctrl_in)
            self._transfer(plant_in)
            for s in slaves:
                s.fmu.exitInitializationMode()
            rows = np.empty((n + 1, len(out_refs)))
            rows[0] = self._read(reads, len(out_refs))
            self._jacobi(ctrl_in + plant_in)
            for k in range(n):
                t = start + k * step
                for s in slaves:
                    s.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=step)
                rows[k + 1] = self._read(reads, len(out_refs))
                self._jacobi(ctrl_in + plant_in)
            for s in slaves:
                s.fmu.terminate()
                s.terminated = True
        except Exception as exc:
            from fmpy.fmi1 import FMICallException

            if not isinstance(exc, FMICallException):
                raise
            log = "\n".join(self.messages[-20:]) or "(nothing logged)"
            raise RuntimeError(f"{exc} at t = {t!r} s; the FMUs logged:\n{log}") from None
        res = {"time": start + step * np.arange(n + 1)}
        for k, name in enumerate(outputs):
            res[name] = rows[:, k].copy()
        return res

    @staticmethod
    def _jacobi(groups):
        # every output read before any input is set (libcosim and Ecos do the same)
        values = [(d, dvs, s.getReal(svs)) for s, svs, d, dvs in groups]
        for d, dvs, x in values:
            d.setReal(dvs, x)

    @staticmethod
    def _transfer(groups):
        for s, svs, d, dvs in groups:
            d.setReal(dvs, s.getReal(svs))

    @staticmethod
    def _read_plan(out_refs):
        """(getter, value references, row positions) per FMU and type."""
        plan = {}
        for pos, (slave, kind, vr) in enumerate(out_refs):
            getter = {"Real": slave.fmu.getReal, "Boolean": slave.fmu.getBoolean}.get(
                kind, slave.fmu.getInteger
            )
            entry = plan.setdefault((id(slave), kind), (getter, [], []))
            entry[1].append(vr)
            entry[2].append(pos)
        return list(plan.values())

    @staticmethod
    def _read(plan, size):
        row = [0.0] * size
        for getter, vrs, positions in plan:
            for pos, value in zip(positions, getter(vrs)):
                row[pos] = float(value)
        return row

    def close(self):
        """Terminate and free both instances, remove their extracted files."""
        if self._closed:
            return
        self._closed = True
        for s in self._slaves.values():
            s.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
