"""Observability Gramians along a trajectory and scalar observability measures.

    local      W_o(0,T) = ∫₀ᵀ Φ(t,0)ᵀ H(t)ᵀ H(t) Φ(t,0) dt                     (Eq. 2.2)
    empirical  W_o ≈ 1/(4ε²) ∫₀ᵀ ΔZ(t)ᵀ ΔZ(t) dt,  ΔZ = [z⁺¹−z⁻¹, …, z⁺ᴺ−z⁻ᴺ]   (Eq. 2.3)
    Taylor     W_o(0,T;Δt) ≈ ∫₀ᵀ K_t(t+Δt)ᵀ K_t(t+Δt) dt                       (Eq. 2.4)

Trajectories are sampled on a uniform grid of step ``dt``: ``us`` is [T, m] (zero-order
hold between samples for simulation), ``xs`` is [T, n]. Integrals use the trapezoid rule
weighted by ``dt`` (spec §2.6, [C] 0.05 s grid), so Gramians carry time-integral units.

Time-varying inputs: the local and empirical Gramians integrate the dynamics with the
actual input sequence; the Taylor Gramian freezes ``u(t)`` at every expansion point, as
the Lie-derivative recursion prescribes (spec §2.2, §6 item 6).
"""

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import (
    as_array,
    call_named,
    check_count,
    check_nonnegative_int,
    check_positive,
    check_rank,
)
from perceptjax.core.linalg import symmetrize
from perceptjax.observability.lie import (
    Model,
    Retract,
    _check_callable,
    _dynamics,
    _index_set,
    _measurement,
    _resolve_error_dim,
    _retraction,
    _state,
    taylor_sensitivity,
)


def _inputs(name: str, us) -> jax.Array:
    """An input sequence [T, m] with T >= 1."""
    us = as_array(name, us)
    check_rank(name, us, 2)
    if us.shape[0] == 0:
        raise ValueError(f"`{name}` must hold at least one sample; got shape {us.shape}.")
    return us


def _step(name: str, value):
    """A number > 0, returned unchanged (a traced one is checked for its shape only)."""
    if isinstance(value, jax.core.Tracer):
        if value.shape != ():
            raise ValueError(f"`{name}` must be a scalar; got shape {value.shape}.")
        return value
    if isinstance(value, str) or np.ndim(value) != 0:
        raise ValueError(f"`{name}` must be a positive number; got {value!r}.")
    check_positive(name, value)
    return value


def _positive(name: str, value) -> float:
    """A (concrete) number > 0 as a float; strings are rejected, not parsed."""
    if isinstance(value, str) or np.ndim(value) != 0:
        raise ValueError(f"`{name}` must be a positive number; got {value!r}.")
    return check_positive(name, value)


def _projection(normalize):
    """``normalize`` checked to return a state of the state's shape."""
    if normalize is None:
        return None
    _check_callable("normalize", normalize)

    def checked(x):
        y = jnp.asarray(call_named("normalize", normalize, x))
        if y.shape != x.shape:
            raise ValueError(
                f"`normalize` must return a state of the state's shape {x.shape}; got shape "
                f"{y.shape}."
            )
        return y

    return checked


def _trapezoid_weights(num: int, dt: float, dtype) -> jax.Array:
    w = jnp.full((num,), dt, dtype=dtype)
    if num == 1:
        return w
    return w.at[0].multiply(0.5).at[-1].multiply(0.5)


def _rk4(f: Model, x: jax.Array, u: jax.Array, dt: float) -> jax.Array:
    k1 = f(x, u)
    k2 = f(x + 0.5 * dt * k1, u)
    k3 = f(x + 0.5 * dt * k2, u)
    k4 = f(x + dt * k3, u)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate(
    f: Model,
    x0: jax.Array,
    us: jax.Array,
    dt: float,
    substeps: int = 1,
    normalize: Callable[[jax.Array], jax.Array] | None = None,
) -> jax.Array:
    """Integrates ``ẋ = f(x, u)`` with RK4 and a zero-order hold on ``us``.

    Arguments:
      f: continuous-time dynamics ``(x [n], u [m]) -> ẋ [n]``.
      x0: [n] initial state (n >= 1); the states keep its dtype.
      us: [T, m] inputs (T >= 1); ``us[k]`` is held on ``[t_k, t_k + dt)``.
      dt: sample spacing (> 0; may be traced).
      substeps: RK4 steps per sample interval (an integer >= 1).
      normalize: optional projection applied after each step (e.g. quaternion norm).

    Returns:
      [T, n] states at the sample times, starting with ``x0``.
    """
    x0 = _state("x0", x0)
    us = _inputs("us", us)
    dt = _step("dt", dt)
    substeps = check_count("substeps", substeps)
    f = _dynamics(f)
    normalize = _projection(normalize)
    h = dt / substeps

    def substep(_, x, u):
        x = _rk4(f, x, u, h)
        x = x if normalize is None else normalize(x)
        return x.astype(x0.dtype)

    def step(x, u):
        x = jax.lax.fori_loop(0, substeps, lambda i, x_: substep(i, x_, u), x)
        return x, x

    _, xs = jax.lax.scan(step, x0, us[:-1])
    return jnp.concatenate([x0[None], xs], axis=0)


def local_observability_gramian(
    f: Model,
    h: Model,
    x0: jax.Array,
    us: jax.Array,
    dt: float,
    retract: Retract | None = None,
    error_dim: int | None = None,
    substeps: int = 1,
) -> jax.Array:
    """Local observability Gramian (Eq. 2.2) of the trajectory from ``x0`` under ``us``.

    ``H(t)Φ(t,0) = ∂h(x(t))/∂δx(0)`` is obtained exactly (to integrator accuracy) by
    forward-mode differentiation of the RK4 rollout with respect to the initial
    (error) state, i.e. the state-transition matrix of the linearisation along the
    trajectory, with the time-varying inputs applied.

    Arguments:
      f, h: model (``h`` returns a non-empty [p]); x0: [n] (n >= 1); us: [T, m] (T >= 1);
      dt: grid step (> 0); retract/error_dim: see module doc.
      substeps: RK4 steps per grid interval (an integer >= 1).

    Returns:
      [N, N] symmetric PSD Gramian.
    """
    x0 = _state("x0", x0)
    us = _inputs("us", us)
    dt = _positive("dt", dt)
    substeps = check_count("substeps", substeps)
    n_err = _resolve_error_dim(x0.shape[0], retract, error_dim)
    _check_callable("f", f)  # simulate checks what it returns
    h, plus = _measurement(h), _retraction(retract)

    def outputs(dx):
        x_init = plus(x0, dx)
        xs = simulate(f, x_init, us, dt, substeps)
        return jax.vmap(h)(xs, us)  # [T, p]

    k = jax.jacfwd(outputs)(jnp.zeros((n_err,), x0.dtype))  # [T, p, N]
    w = _trapezoid_weights(us.shape[0], dt, x0.dtype)
    return symmetrize(jnp.einsum("t,tpi,tpj->ij", w, k, k))


def empirical_observability_gramian(
    f: Model,
    h: Model,
    x0: jax.Array,
    us: jax.Array,
    dt: float,
    eps: float = 1e-4,
    propagate: bool = True,
    retract: Retract | None = None,
    error_dim: int | None = None,
    substeps: int = 1,
) -> jax.Array:
    """Empirical observability Gramian (Eq. 2.3) with ±ε perturbations, batched by vmap.

    Arguments:
      propagate: if True the perturbed initial states are pushed through ``f`` (this
        variant converges to Eq. 2.2 as ε→0); if False each perturbation is applied to
        the nominal state at every time and pushed through ``h`` instantaneously (the
        variant the dissertation discusses, which gives zero columns for states absent
        from ``h``).
      eps: perturbation size (> 0). Other arguments as in
        :func:`local_observability_gramian`.

    Returns:
      [N, N] symmetric PSD Gramian.
    """
    x0 = _state("x0", x0)
    us = _inputs("us", us)
    dt = _positive("dt", dt)
    eps = _positive("eps", eps)
    substeps = check_count("substeps", substeps)
    n_err = _resolve_error_dim(x0.shape[0], retract, error_dim)
    _check_callable("f", f)  # simulate checks what it returns
    h, plus = _measurement(h), _retraction(retract)
    dirs = jnp.eye(n_err, dtype=x0.dtype) * eps

    if propagate:

        def outputs(dx):
            xs = simulate(f, plus(x0, dx), us, dt, substeps)
            return jax.vmap(h)(xs, us)
    else:
        xs_nom = simulate(f, x0, us, dt, substeps)

        def outputs(dx):
            return jax.vmap(lambda x, u: h(plus(x, dx), u))(xs_nom, us)

    dz = jax.vmap(outputs)(dirs) - jax.vmap(outputs)(-dirs)  # [N, T, p]
    w = _trapezoid_weights(us.shape[0], dt, x0.dtype)
    return symmetrize(jnp.einsum("t,itp,jtp->ij", w, dz, dz) / (4.0 * eps**2))


def taylor_observability_gramian(
    f: Model,
    h: Model,
    xs: jax.Array,
    us: jax.Array,
    dt: float,
    horizon: float = 0.1,
    order: int = 3,
    retract: Retract | None = None,
    error_dim: int | None = None,
    indices=None,
) -> jax.Array:
    """Taylor-approximated local observability Gramian (Eq. 2.4), the dissertation's measure.

    ``W ≈ Σ_k w_k K_{t_k}(t_k+Δt)ᵀ K_{t_k}(t_k+Δt)`` with trapezoid weights ``w_k``.

    Arguments:
      xs: [T, n] states on the grid (e.g. from differential flatness; T, n >= 1).
      us: [T, m] inputs on the grid (frozen at each expansion point).
      dt: grid spacing (> 0).
      horizon: look-ahead Δt of the expansion (a finite real scalar).
      order: Taylor order n (an integer >= 0).
      indices: optional state subset S; then only the [|S|, |S|] block ``E_Sᵀ W E_S`` is
        formed, computing just |S| forward-mode tangents per sample (same values as
        slicing the full Gramian, at a fraction of the cost).

    Returns:
      [N, N] (or [|S|, |S|]) symmetric PSD Gramian.
    """
    xs = as_array("xs", xs)
    check_rank("xs", xs, 2)
    us = as_array("us", us)
    check_rank("us", us, 2)
    if xs.shape[0] != us.shape[0]:
        raise ValueError(
            f"`xs` and `us` must have the same number of samples; got {xs.shape[0]} and "
            f"{us.shape[0]}."
        )
    if xs.shape[0] == 0 or xs.shape[1] == 0:
        raise ValueError(f"`xs` must hold at least one non-empty state; got shape {xs.shape}.")
    dt = _positive("dt", dt)
    order = check_nonnegative_int("order", order)
    n_err = _resolve_error_dim(xs.shape[1], retract, error_dim)
    k = jax.vmap(
        lambda x, u: taylor_sensitivity(f, h, x, u, horizon, order, retract, n_err, indices)
    )(xs, us)  # [T, p, N or |S|]
    w = _trapezoid_weights(xs.shape[0], dt, xs.dtype)
    return symmetrize(jnp.einsum("t,tpi,tpj->ij", w, k, k))


@jax.custom_jvp
def min_eigenvalue(a: jax.Array) -> jax.Array:
    """Smallest eigenvalue of a symmetric [n, n] matrix with the gradient ``v vᵀ``.

    The derivative ``dλ = vᵀ dA v`` uses the eigenvector of the smallest eigenvalue; at
    (near-)repeated eigenvalues it is a valid subgradient (spec §6 item 13).
    """
    return jnp.linalg.eigvalsh(a)[0]


@min_eigenvalue.defjvp
def _min_eigenvalue_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    w, v = jnp.linalg.eigh(symmetrize(a))
    v0 = v[:, 0]
    return w[0], v0 @ symmetrize(da) @ v0


MEASURES = ("min_singular_value", "min_eigenvalue", "condition_number", "trace", "log_det")


def observability_measure(
    w: jax.Array, indices=None, kind: str = "min_singular_value"
) -> jax.Array:
    """Scalar measure of a Gramian sub-block ``W_S = E_Sᵀ W E_S``.

    Arguments:
      w: [N, N] symmetric PSD Gramian (N >= 1).
      indices: static state indices S (default: all). Out-of-range or repeated indices
        raise ``ValueError``.
      kind: ``"min_singular_value"`` (= ``"min_eigenvalue"`` for PSD, the dissertation's
        μ = σ_min(W_S)), ``"condition_number"`` (σ_max/σ_min), ``"trace"`` or
        ``"log_det"``.

    Returns:
      Scalar measure (larger is more observable except for the condition number). A
      singular ``W_S`` has condition number ``inf`` (or NaN for ``W_S = 0``) and log-det
      ``-inf``: the values are not checked (that would need a device sync under ``jit``).
    """
    w = as_array("w", w)
    check_rank("w", w, 2)
    if w.shape[0] != w.shape[1] or w.shape[0] == 0:
        raise ValueError(f"`w` must be square and non-empty; got shape {w.shape}.")
    if not isinstance(kind, str) or kind not in MEASURES:
        raise ValueError(f"`kind` must be one of {MEASURES}; got {kind!r}.")
    if indices is not None:
        idx = _index_set("indices", indices, w.shape[0])
        w = w[jnp.asarray(idx)][:, jnp.asarray(idx)]
    w = symmetrize(w)
    if kind in ("min_singular_value", "min_eigenvalue"):
        return min_eigenvalue(w)
    if kind == "condition_number":
        ev = jnp.linalg.eigvalsh(w)
        return ev[-1] / ev[0]
    if kind == "trace":
        return jnp.trace(w)
    return jnp.linalg.slogdet(w)[1]
