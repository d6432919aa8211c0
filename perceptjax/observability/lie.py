"""Lie derivatives, the nonlinear observability matrix and the rank test.

    L⁰ₕ(x, u) = h(x, u),      Lⁱ⁺¹ₕ(x, u) = ∂Lⁱₕ/∂x · f(x, u)

with ``u`` frozen at the expansion point (spec §2.2): differentiation runs through ``x``
only. Each recursion step is one forward-mode ``jax.jvp``, so the i-th derivative is an
exact nested directional derivative, never a finite difference.

    O(x, u) = [∇L⁰ₕ; ∇L¹ₕ; …; ∇Lⁿₕ]                 ((n+1)·p × N)
    K_t(t+Δt) = Σᵢ Δtⁱ/i! ∇Lⁱₕ(x(t), u(t))            (Eq. 2.1 / 2.4)
"""

from collections.abc import Callable
from math import factorial

import jax
import jax.numpy as jnp

from perceptjax.core.checks import check_index_set, check_nonnegative_int, check_rank

Model = Callable[[jax.Array, jax.Array], jax.Array]
Retract = Callable[[jax.Array, jax.Array], jax.Array]


def lie_derivatives(f: Model, h: Model, order: int) -> list[Model]:
    """Returns ``[L⁰ₕ, …, L^orderₕ]`` as functions ``(x, u) -> [p]``.

    Arguments:
      f: continuous-time dynamics ``(x [n], u [m]) -> ẋ [n]``.
      h: measurement function ``(x [n], u [m]) -> z [p]``.
      order: highest Lie derivative, an integer >= 0.
    """
    order = check_nonnegative_int("order", order)
    derivs = [h]
    for _ in range(order):
        prev = derivs[-1]

        def nxt(x, u, prev=prev):
            return jax.jvp(lambda x_: prev(x_, u), (x,), (f(x, u),))[1]

        derivs.append(nxt)
    return derivs


def _error_jacobian(
    fn: Model, x: jax.Array, u: jax.Array, retract: Retract | None, n_err, indices=None
):
    """∂fn(x ⊞ δx, u)/∂δx at δx = 0, restricted to the columns ``indices`` if given
    (only those forward-mode tangents are computed)."""
    plus = (lambda x_, dx: x_ + dx) if retract is None else retract
    if indices is None:
        dx0 = jnp.zeros((n_err,), dtype=x.dtype)
        return jax.jacfwd(lambda dx: fn(plus(x, dx), u))(dx0)
    idx = jnp.asarray(indices)
    sub0 = jnp.zeros((len(indices),), dtype=x.dtype)
    embed = lambda d: jnp.zeros((n_err,), dtype=x.dtype).at[idx].set(d)
    return jax.jacfwd(lambda d: fn(plus(x, embed(d)), u))(sub0)


def _check_xu(x, u):
    check_rank("x", x, 1)
    check_rank("u", u, 1)


def _stacked_lie(f, h, order):
    derivs = lie_derivatives(f, h, order)
    return lambda x, u: jnp.stack([d(x, u) for d in derivs])  # [order+1, p]


def observability_matrix(
    f: Model,
    h: Model,
    x: jax.Array,
    u: jax.Array,
    order: int,
    retract: Retract | None = None,
    error_dim: int | None = None,
) -> jax.Array:
    """Nonlinear observability matrix ``O(x, u)`` of shape ``((order+1)·p, N)``.

    Arguments:
      f, h: the model (see module docstring).
      x: [n] state at the expansion point.
      u: [m] input, frozen at the expansion point.
      order: highest Lie derivative (>= 0).
      retract: optional ``(x, δx) -> x ⊞ δx``; Jacobians are then w.r.t. ``δx``.
      error_dim: ``N``, the error-state dimension (required with ``retract``).

    Returns:
      [(order+1)·p, N] stacked gradients ``∇Lⁱₕ``.
    """
    _check_xu(x, u)
    n_err = _resolve_error_dim(x, retract, error_dim)
    jac = _error_jacobian(_stacked_lie(f, h, order), x, u, retract, n_err)  # [o+1, p, N]
    return jac.reshape(-1, jac.shape[-1])


def _resolve_error_dim(x, retract, error_dim):
    if retract is None:
        if error_dim is not None and error_dim != x.shape[0]:
            raise ValueError(
                f"`error_dim` must equal the state dimension {x.shape[0]} without `retract`; "
                f"got {error_dim}."
            )
        return x.shape[0]
    if error_dim is None or int(error_dim) <= 0:
        raise ValueError(f"`error_dim` must be a positive integer with `retract`; got {error_dim}.")
    return int(error_dim)


def observability_rank(
    f: Model,
    h: Model,
    x: jax.Array,
    u: jax.Array,
    order: int,
    retract: Retract | None = None,
    error_dim: int | None = None,
    rtol: float | None = None,
) -> jax.Array:
    """Numerical rank of ``O(x, u)`` (Hermann-Krener rank test: rank N ⇒ weakly locally
    observable). Singular values below ``rtol · σ_max`` count as zero (default
    ``max(shape) · eps``).
    """
    o = observability_matrix(f, h, x, u, order, retract, error_dim)
    s = jnp.linalg.svd(o, compute_uv=False)
    if rtol is None:
        rtol = max(o.shape) * jnp.finfo(o.dtype).eps
    return jnp.sum(s > rtol * s[0])


def taylor_sensitivity(
    f: Model,
    h: Model,
    x: jax.Array,
    u: jax.Array,
    horizon: float,
    order: int,
    retract: Retract | None = None,
    error_dim: int | None = None,
    indices=None,
) -> jax.Array:
    """``K_t(t+Δt) = Σᵢ Δtⁱ/i! ∇Lⁱₕ(x, u)`` (Eq. 2.1 with offset Δt), shape [p, N]
    (or [p, |S|] with ``indices`` S: only those error-state columns are computed).

    Approximates ``∂h(x(t+Δt))/∂x(t)``; the error is O(Δt^(order+1)).
    """
    _check_xu(x, u)
    order = check_nonnegative_int("order", order)
    n_err = _resolve_error_dim(x, retract, error_dim)
    if indices is not None:
        indices = tuple(int(i) for i in check_index_set("indices", indices, n_err))
    coeffs = jnp.asarray([horizon**i / factorial(i) for i in range(order + 1)], dtype=x.dtype)

    def taylor_h(x_, u_):
        return jnp.tensordot(coeffs, _stacked_lie(f, h, order)(x_, u_), axes=1)

    return _error_jacobian(taylor_h, x, u, retract, n_err, indices)
