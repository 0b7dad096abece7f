import numpy as np
import pytest


def random_spd(
    rng: np.random.Generator, n: int, scale: float = 1.0, cond: float = 100.0
) -> np.ndarray:
    """A random symmetric positive-definite matrix with condition number about ``cond``."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = scale * np.exp(rng.uniform(0.0, np.log(cond), n))
    return (Q * eig) @ Q.T


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
