"""The closed-loop model: ``Controller.fmu`` and ``Attitude.fmu`` in ``propagate``.

``[model] kind = "closed-loop"``, ``plant = "path/Attitude.fmu"``,
``controller = "path/Controller.fmu"`` (built by
:func:`attitude_fmu.cosim.build_controller_fmu`), run by
:class:`attitude_fmu.cosim.ClosedLoop` (a fixed-step fmpy master; both FMUs
are instantiated once per worker and reset between runs). Variables are the
two FMUs' parameters with the prefixes ``plant.`` and ``controller.``
(``plant.J[1,1]``, ``plant.q0[4]``, ``controller.Kp``,
``controller.q_target[1]``); the connected inputs (``plant.torque``,
``controller.q``, ``controller.w``) are not settable. Outputs: every output
of both FMUs, prefixed (``plant.q[1]`` .. , ``controller.torque[1]``,
``controller.error``); with ``[outputs] target``, ``plant.pointing`` is the
plant's angle from it.
"""

from __future__ import annotations

from pathlib import Path

from .models import _FMI_TYPES
from .spec import Catalog

__all__ = ["closed_loop_catalog", "ClosedLoopModel"]


def _path(model, key, base_dir, error):
    if not isinstance(model.get(key), str):
        raise error(("model",), f"a closed-loop model needs `{key}` (the path of its FMU)")
    p = Path(model[key])
    if not p.is_absolute():
        p = Path(base_dir) / p
    if not p.is_file():
        hint = (
            (
                ' (build it with `python -c "from attitude_fmu.cosim import '
                "build_controller_fmu; build_controller_fmu('dist')\"`)"
            )
            if key == "controller"
            else (" (build it with `attitude-fmu build`)")
        )
        raise error(("model", key), f"{p}: no such FMU{hint}")
    return str(p.resolve())


def closed_loop_catalog(model, base_dir, error) -> Catalog:
    """Variables and outputs of the closed loop (resolves the model's paths in place)."""
    try:
        from ..cosim import CONNECTIONS
    except ImportError as exc:
        raise error(("model", "kind"), f"the closed-loop model needs attitude_fmu.cosim ({exc})") from None
    from fmpy import read_model_description

    connected = {dst for _, dst in CONNECTIONS}
    variables, outputs = {}, []
    for element in ("plant", "controller"):
        model[element] = path = _path(model, element, base_dir, error)
        try:
            md = read_model_description(path, validate=False)
        except Exception as exc:
            raise error(("model", element), f"cannot read the FMU: {exc}") from None
        for v in md.modelVariables:
            name = f"{element}.{v.name}"
            if (
                v.causality in ("parameter", "input")
                and name not in connected
                and v.variability != "constant"
            ):
                variables[name] = _FMI_TYPES.get(v.type, "real")
            elif v.causality == "output" and v.type in ("Real", "Integer", "Boolean"):
                outputs.append(name)
    return Catalog(variables=variables, outputs=tuple(outputs))


class ClosedLoopModel:
    """:class:`attitude_fmu.cosim.ClosedLoop` as a sweep model."""

    def __init__(self, plant, controller):
        import atexit

        from ..cosim import ClosedLoop
        from .models import _exit_quietly, _in_dask_worker, _sys_path_kept

        with _sys_path_kept():
            self.loop = ClosedLoop(plant, controller)
        from fmpy import read_model_description

        self.outputs = []
        for element, path in (("plant", plant), ("controller", controller)):
            md = read_model_description(path, validate=False)
            self.outputs += [
                f"{element}.{v.name}"
                for v in md.modelVariables
                if v.causality == "output" and v.type in ("Real", "Integer", "Boolean")
            ]
        if _in_dask_worker():
            atexit.register(_exit_quietly)

    def run(self, values: dict, start: float, stop: float, step: float) -> dict:
        from .models import Discarded

        try:
            return self.loop.run(dict(values), start=start, stop=stop, step=step, outputs=self.outputs)
        except RuntimeError as exc:
            if "(discard)" in str(exc):
                raise Discarded(str(exc)) from None
            raise
