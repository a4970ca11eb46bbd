"""Shared test helpers: tolerances with units and a reproducible RNG."""

import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def random_quaternions(rng, n):
    """n unit quaternions, uniformly distributed on the sphere, scalar last."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
