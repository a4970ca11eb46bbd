"""attitude_fmu: attitude quaternion interpolation and rigid-body attitude integration.

Conventions: quaternions ``[x, y, z, w]`` scalar last, Hamilton product,
reference-to-body attitude (``v_ref = R(q) v_body``), body rates in body axes
(rad/s), ``q' = 1/2 q (x) [w, 0]``. See :mod:`attitude_fmu.quaternion`.
"""

__version__ = "0.1.0"

from . import quaternion  # noqa: F401

__all__ = ["quaternion"]

try:  # filled in as the modules land
    from .interpolation import Interpolator, interpolate  # noqa: F401
    __all__ += ["Interpolator", "interpolate"]
except ImportError:  # pragma: no cover
    pass
try:
    from .dynamics import propagate  # noqa: F401
    __all__ += ["propagate"]
except ImportError:  # pragma: no cover
    pass
