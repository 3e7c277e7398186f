import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """Seeded generator: every stochastic test is reproducible."""
    return np.random.default_rng(12345)
