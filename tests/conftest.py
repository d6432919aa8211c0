"""Test configuration: float64 (the spec asks for it) and strict promotion rules."""

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_numpy_dtype_promotion", "standard")


@pytest.fixture(scope="session")
def rng():
    import numpy as np

    return np.random.default_rng(0)


@pytest.fixture(params=["jit", "no_jit"])
def variant(request):
    """Runs a test both under ``jax.jit`` and eagerly (like ``chex.variants``)."""
    if request.param == "jit":
        return jax.jit
    return lambda fn, **kw: fn
