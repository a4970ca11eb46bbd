"""Input validation shared by every public function (one place for each check).

Every check raises ``ValueError`` naming the argument and what was seen, in
the style of scipy: "Expected `w` to have shape (5, 3), got (5, 4).".
Quaternions are checked by :func:`attitude_fmu.quaternion.as_quaternion`.
"""

from __future__ import annotations

import numpy as np


def as_array(x, name: str, *, finite: bool = True) -> np.ndarray:
    """float64 array of real numbers (finite unless ``finite=False``)."""
    if np.iscomplexobj(x):
        raise ValueError(f"Expected `{name}` to be real numbers, got complex values.")
    try:
        a = np.array(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"Expected `{name}` to be an array of numbers: {exc}") from None
    if finite and not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(np.atleast_1d(a)))[0]
        raise ValueError(f"`{name}` contains NaN or inf (first at index {tuple(int(i) for i in bad)}).")
    return a


def as_times(t, name: str = "t", *, min_count: int = 1) -> np.ndarray:
    """Strictly increasing 1-D times (s)."""
    a = as_array(t, name)
    if a.ndim != 1:
        raise ValueError(f"Expected `{name}` to be 1-D, got shape {a.shape}.")
    if a.size < min_count:
        raise ValueError(f"Expected at least {min_count} values in `{name}`, got {a.size}.")
    d = np.diff(a)
    if np.any(d <= 0.0):
        k = int(np.argmax(d <= 0.0))
        kind = "duplicate" if d[k] == 0.0 else "decreasing"
        raise ValueError(
            f"`{name}` must be strictly increasing; {kind} values {a[k]!r} and "
            f"{a[k + 1]!r} at indices {k} and {k + 1}.")
    return a


def as_vectors(v, name: str, shape: tuple) -> np.ndarray:
    """Finite array of exactly ``shape`` (e.g. ``(N, 3)`` body rates)."""
    a = as_array(v, name)
    if a.shape != tuple(shape):
        raise ValueError(f"Expected `{name}` to have shape {tuple(shape)}, got {a.shape}.")
    return a


def as_query(tq, t_min: float, t_max: float, *, extrapolate: bool,
             name: str = "t_query") -> np.ndarray:
    """Finite query times, inside ``[t_min, t_max]`` unless ``extrapolate``."""
    a = as_array(tq, name)
    if not extrapolate and a.size:
        lo, hi = a.min(), a.max()
        if lo < t_min or hi > t_max:
            bad = lo if lo < t_min else hi
            raise ValueError(
                f"`{name}` has {bad!r} outside the samples' span [{t_min!r}, {t_max!r}]; "
                "pass extrapolate=True to propagate beyond it.")
    return a


def as_inertia(J, name: str = "inertia") -> np.ndarray:
    """Symmetric positive-definite 3x3 inertia tensor (kg.m2) in body axes.

    Accepts the full tensor, or 3 principal moments for a diagonal one. The
    eigenvalues must satisfy the triangle inequality of a physical body
    (each principal moment at most the sum of the other two).
    """
    a = as_array(J, name)
    if a.shape == (3,):
        a = np.diag(a)
    if a.shape != (3, 3):
        raise ValueError(f"Expected `{name}` to have shape (3, 3) or (3,), got {a.shape}.")
    scale = np.max(np.abs(a))
    if scale == 0.0 or not np.allclose(a, a.T, rtol=0.0, atol=1e-12 * scale):
        raise ValueError(f"`{name}` must be symmetric and non-zero, got {a.tolist()}.")
    a = 0.5 * (a + a.T)
    ev = np.linalg.eigvalsh(a)
    if ev[0] <= 0.0:
        raise ValueError(f"`{name}` must be positive definite; its principal moments are {ev.tolist()}.")
    if ev[2] > (ev[0] + ev[1]) * (1.0 + 1e-12):
        raise ValueError(
            f"`{name}` violates the triangle inequality of principal moments "
            f"({ev[2]:.6g} > {ev[0]:.6g} + {ev[1]:.6g}); no rigid body has it.")
    return a
