"""attitude_fmu: attitude quaternion interpolation and rigid-body attitude integration.

Conventions: quaternions ``[x, y, z, w]`` scalar last, Hamilton product,
reference-to-body attitude (``v_ref = R(q) v_body``), body rates in body axes
(rad/s), ``q' = 1/2 q (x) [w, 0]``. See :mod:`attitude_fmu.quaternion`.
"""

__version__ = "0.1.0"

from . import quaternion
from .dynamics import propagate
from .interpolation import Interpolator, interpolate

__all__ = ["quaternion", "interpolate", "Interpolator", "propagate"]
