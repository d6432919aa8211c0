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
from numbers import Real

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import (
    as_array,
    call_named,
    check_index_set,
    check_nonnegative_int,
    check_rank,
)

Model = Callable[[jax.Array, jax.Array], jax.Array]
Retract = Callable[[jax.Array, jax.Array], jax.Array]


# ---------------------------------------------------------------- argument checks
# All of them read static shapes / dtypes and Python scalars only, so they run (once) while
# ``jit`` traces and cost nothing at run time. They are shared with ``gramians``.


def _state(name: str, value) -> jax.Array:
    """A non-empty state vector [n]."""
    x = as_array(name, value)
    check_rank(name, x, 1)
    if x.shape[0] == 0:
        raise ValueError(f"`{name}` must have at least one entry; got shape {x.shape}.")
    return x


def _check_xu(x, u):
    x = _state("x", x)
    u = as_array("u", u)
    check_rank("u", u, 1)
    return x, u


def _check_callable(name: str, fn) -> None:
    if not callable(fn):
        raise TypeError(f"`{name}` must be callable; got {type(fn).__name__}.")


def _real_output(name: str, out, dtype):
    out = jnp.asarray(out) if not isinstance(out, jax.Array) else out
    if not (
        jnp.issubdtype(out.dtype, jnp.floating)
        or jnp.issubdtype(out.dtype, jnp.integer)
        or jnp.issubdtype(out.dtype, jnp.bool_)
    ):
        raise ValueError(f"`{name}` must return real values; got dtype {out.dtype}.")
    return out if jnp.issubdtype(out.dtype, jnp.floating) else out.astype(dtype)


def _dynamics(f: Model) -> Model:
    """``f`` checked to return ``ẋ`` of the state's shape, in the state's dtype (so that a
    float32 state works with a float64 model)."""
    _check_callable("f", f)

    def checked(x, u):
        dx = _real_output("f", call_named("f", f, x, u), x.dtype)
        if dx.shape != x.shape:
            raise ValueError(
                f"`f` must return the state derivative, of the state's shape {x.shape}; "
                f"got shape {dx.shape}."
            )
        return dx.astype(x.dtype)

    return checked


def _measurement(h: Model) -> Model:
    """``h`` checked to return a non-empty measurement vector [p]."""
    _check_callable("h", h)

    def checked(x, u):
        z = _real_output("h", call_named("h", h, x, u), x.dtype)
        if z.ndim != 1 or z.shape[0] == 0:
            raise ValueError(
                f"`h` must return a non-empty rank-1 measurement [p]; got shape {z.shape}."
            )
        return z

    return checked


def _retraction(retract: Retract | None) -> Retract:
    """``retract`` checked to return a state of the state's shape (``x + δx`` if None)."""
    if retract is None:
        return lambda x, dx: x + dx
    _check_callable("retract", retract)

    def checked(x, dx):
        y = _real_output("retract", call_named("retract", retract, x, dx), x.dtype)
        if y.shape != x.shape:
            raise ValueError(
                f"`retract` must return a state of the state's shape {x.shape}; got shape "
                f"{y.shape}."
            )
        return y

    return checked


def _is_integral(value) -> bool:
    return (
        isinstance(value, Real)
        and not isinstance(value, bool)
        and np.ndim(value) == 0
        and float(value).is_integer()
    )


def _resolve_error_dim(n: int, retract, error_dim) -> int:
    """``N``: the state dimension ``n`` without ``retract``, else ``error_dim`` (> 0)."""
    if retract is None:
        if error_dim is not None and not (_is_integral(error_dim) and int(error_dim) == n):
            raise ValueError(
                f"`error_dim` must equal the state dimension {n} without `retract`; "
                f"got {error_dim!r}."
            )
        return n
    if not _is_integral(error_dim) or int(error_dim) <= 0:
        raise ValueError(
            f"`error_dim` must be a positive integer with `retract`; got {error_dim!r}."
        )
    return int(error_dim)


def _real_scalar(name: str, value, nonnegative: bool = False):
    """Checks a finite real scalar (a traced one only for its shape and dtype) and returns
    it unchanged."""
    if isinstance(value, jax.core.Tracer):
        real = jnp.issubdtype(value.dtype, jnp.floating) or jnp.issubdtype(value.dtype, jnp.integer)
        if value.shape != () or not real:
            raise ValueError(
                f"`{name}` must be a real scalar; got {value.dtype} of shape {value.shape}."
            )
        return value
    what = "a finite number >= 0" if nonnegative else "a finite real number"
    if isinstance(value, str | bool) or np.ndim(value) != 0:
        raise ValueError(f"`{name}` must be {what}; got {value!r}.")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError) as err:
        raise ValueError(f"`{name}` must be {what}; got {value!r}.") from err
    if not np.isfinite(v) or (nonnegative and v < 0):
        raise ValueError(f"`{name}` must be {what}; got {value!r}.")
    return value


def _index_set(name: str, indices, size: int) -> np.ndarray:
    """:func:`check_index_set`, also rejecting non-integer entries (``0.5``, ``"1"``)
    instead of truncating them."""
    try:
        arr = None if isinstance(indices, str) else np.asarray(indices)
    except (TypeError, ValueError):
        arr = None
    if arr is None or (
        arr.size and not (np.issubdtype(arr.dtype, np.integer) and arr.dtype != np.bool_)
    ):
        raise ValueError(f"`{name}` must be a sequence of integers; got {indices!r}.")
    return check_index_set(name, indices, size)


# ---------------------------------------------------------------- Lie derivatives


def _lie_recursion(f: Model, h: Model, order: int) -> list[Model]:
    derivs = [h]
    for _ in range(order):
        prev = derivs[-1]

        def nxt(x, u, prev=prev):
            return jax.jvp(lambda x_: prev(x_, u), (x,), (f(x, u),))[1]

        derivs.append(nxt)
    return derivs


def lie_derivatives(f: Model, h: Model, order: int) -> list[Model]:
    """Returns ``[L⁰ₕ, …, L^orderₕ]`` as functions ``(x, u) -> [p]``.

    Arguments:
      f: continuous-time dynamics ``(x [n], u [m]) -> ẋ [n]``.
      h: measurement function ``(x [n], u [m]) -> z [p]`` (p >= 1).
      order: highest Lie derivative, an integer >= 0.

    Raises ``ValueError`` / ``TypeError`` naming the argument for a bad ``order``, a
    non-callable model, and (when a derivative is evaluated) an ``x`` / ``u`` that is not a
    real vector, an ``f`` whose output is not of the state's shape or an ``h`` whose output
    is not a non-empty vector.
    """
    order = check_nonnegative_int("order", order)
    derivs = _lie_recursion(_dynamics(f), _measurement(h), order)

    def checked(deriv):
        return lambda x, u: deriv(*_check_xu(x, u))

    return [checked(d) for d in derivs]


def _error_jacobian(
    fn: Model, x: jax.Array, u: jax.Array, retract: Retract | None, n_err, indices=None
):
    """∂fn(x ⊞ δx, u)/∂δx at δx = 0, restricted to the columns ``indices`` if given
    (only those forward-mode tangents are computed)."""
    plus = _retraction(retract)
    if indices is None:
        dx0 = jnp.zeros((n_err,), dtype=x.dtype)
        return jax.jacfwd(lambda dx: fn(plus(x, dx), u))(dx0)
    idx = jnp.asarray(indices)
    sub0 = jnp.zeros((len(indices),), dtype=x.dtype)
    embed = lambda d: jnp.zeros((n_err,), dtype=x.dtype).at[idx].set(d)
    return jax.jacfwd(lambda d: fn(plus(x, embed(d)), u))(sub0)


def _stacked_lie(f, h, order):
    derivs = _lie_recursion(_dynamics(f), _measurement(h), order)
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
      f, h: the model (see module docstring); ``h`` returns a non-empty vector [p].
      x: [n] state at the expansion point (n >= 1; integer arrays are made float).
      u: [m] input, frozen at the expansion point (m may be 0).
      order: highest Lie derivative (an integer >= 0).
      retract: optional ``(x, δx) -> x ⊞ δx``; Jacobians are then w.r.t. ``δx``.
      error_dim: ``N``, the error-state dimension (required with ``retract``; without it,
        ``N = n`` and ``error_dim`` may only repeat ``n``).

    Returns:
      [(order+1)·p, N] stacked gradients ``∇Lⁱₕ``.

    Raises ``ValueError`` / ``TypeError`` naming the offending argument (also for a model
    whose output has the wrong shape, or that fails on ``x`` / ``u``).
    """
    x, u = _check_xu(x, u)
    order = check_nonnegative_int("order", order)
    n_err = _resolve_error_dim(x.shape[0], retract, error_dim)
    lie = _stacked_lie(f, h, order)
    jac = _error_jacobian(lie, x, u, retract, n_err)  # [o+1, p, N]
    return jac.reshape(-1, jac.shape[-1])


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
    observable). Singular values below ``rtol · σ_max`` count as zero (``rtol`` a finite
    number >= 0, default ``max(shape) · eps``). Other arguments as in
    :func:`observability_matrix`.
    """
    if rtol is not None:
        rtol = _real_scalar("rtol", rtol, nonnegative=True)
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

    Approximates ``∂h(x(t+Δt))/∂x(t)``; the error is O(Δt^(order+1)). ``horizon`` (Δt) is
    a finite real scalar (may be traced), ``indices`` distinct integers in ``[0, N)``;
    other arguments as in :func:`observability_matrix`.
    """
    x, u = _check_xu(x, u)
    order = check_nonnegative_int("order", order)
    horizon = _real_scalar("horizon", horizon)
    n_err = _resolve_error_dim(x.shape[0], retract, error_dim)
    if indices is not None:
        indices = tuple(int(i) for i in _index_set("indices", indices, n_err))
    try:
        terms = [horizon**i / factorial(i) for i in range(order + 1)]
    except OverflowError as err:
        raise ValueError(f"`horizon` {horizon!r} overflows Δtⁱ/i! up to `order` {order}.") from err
    coeffs = jnp.asarray(terms, dtype=x.dtype)
    lie = _stacked_lie(f, h, order)

    def taylor_h(x_, u_):
        return jnp.tensordot(coeffs, lie(x_, u_), axes=1)

    return _error_jacobian(taylor_h, x, u, retract, n_err, indices)
