import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(20051)


def report(label: str, value) -> None:
    """Print a measured figure so that `pytest -s` shows what a test measured."""
    print(f"[measured] {label}: {value}")
