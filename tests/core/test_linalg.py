"""Small-matrix linear algebra that vmaps without batched LAPACK calls (core.linalg)."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.linalg import (
    psd_solve,
    serial_eigh,
    small_spd_inverse,
    small_spd_solve,
    spd_inverse,
    symmetrize,
    vmap_safe_psd_solve,
)


def _spd(rng, batch, n, jitter=0.3):
    a = rng.normal(size=(batch, n, n))
    return a @ np.swapaxes(a, 1, 2) + jitter * np.eye(n)


def _batched_lapack_calls(hlo: str, batch: int) -> list[str]:
    """LAPACK custom calls in lowered StableHLO whose first operand has a leading batch."""
    calls = [ln for ln in hlo.splitlines() if "custom_call" in ln and "lapack" in ln]
    return [c for c in calls if re.search(rf"tensor<{batch}x\d+x\d+x", c)]


@pytest.mark.parametrize("k", [None, 3])
def test_small_spd_solve_equals_cholesky(rng, k):
    s = _spd(rng, 1, 13)[0]
    b = rng.normal(size=(13,) if k is None else (13, k))
    np.testing.assert_allclose(small_spd_solve(s, b), psd_solve(s, b), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(small_spd_inverse(s) @ s, np.eye(13), atol=1e-10)


def test_spd_inverse_values_and_derivatives_match_dense_inverse(rng):
    s = _spd(rng, 4, 6)
    f = lambda m: jnp.sum(jnp.sin(spd_inverse(m)))  # noqa: E731
    g = lambda m: jnp.sum(jnp.sin(jnp.linalg.inv(symmetrize(m))))  # noqa: E731
    np.testing.assert_allclose(spd_inverse(s[0]), np.linalg.inv(s[0]), rtol=1e-10)
    np.testing.assert_allclose(jax.grad(f)(s[0]), jax.grad(g)(s[0]), rtol=1e-9, atol=1e-12)
    # Hessians, unbatched (tangents batched against one factorisation) and vmapped
    np.testing.assert_allclose(jax.hessian(f)(s[0]), jax.hessian(g)(s[0]), atol=1e-10)
    hv = jax.jit(jax.vmap(jax.hessian(f)))(s)
    np.testing.assert_allclose(hv, jax.vmap(jax.hessian(g))(s), atol=1e-10)


def test_vmapped_forms_make_no_batched_lapack_call(rng):
    s, b = _spd(rng, 4, 6), rng.normal(size=(4, 6, 2))
    hess = jax.vmap(jax.hessian(lambda m: jnp.sum(spd_inverse(m) ** 2)))
    for fn, args in [
        (hess, (s,)),
        (jax.vmap(vmap_safe_psd_solve), (s, b)),
        (jax.vmap(serial_eigh), (s,)),
    ]:
        hlo = jax.jit(fn).lower(*args).as_text()
        assert not _batched_lapack_calls(hlo, 4), fn
    # the check itself finds the batched call the plain forms make
    plain = jax.jit(jax.vmap(psd_solve)).lower(s, b).as_text()
    assert _batched_lapack_calls(plain, 4)


def test_vmap_safe_solve_and_serial_eigh_under_every_batching(rng):
    s, b = _spd(rng, 3, 5), rng.normal(size=(3, 5, 2))
    ref = np.linalg.solve(s, b)
    np.testing.assert_allclose(jax.vmap(vmap_safe_psd_solve)(s, b), ref, rtol=1e-9)
    np.testing.assert_allclose(
        jax.vmap(vmap_safe_psd_solve, (None, 0))(s[0], b),
        np.linalg.solve(s[0][None], b),
        rtol=1e-9,
    )
    np.testing.assert_allclose(
        jax.vmap(vmap_safe_psd_solve, (0, None))(s, b[0]),
        np.linalg.solve(s, b[0][None]),
        rtol=1e-9,
    )
    w, v = jax.jit(jax.vmap(serial_eigh))(s)
    np.testing.assert_allclose(w, np.linalg.eigvalsh(s), rtol=1e-10)
    np.testing.assert_allclose(v @ (w[..., None] * np.swapaxes(v, 1, 2)), s, atol=1e-9)
