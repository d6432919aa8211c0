"""Extended Kalman filters as ``(init, update)`` pairs with a ``lax.scan`` driver.

Notation: belief ``N(x̂, P)``; discrete dynamics ``x_t = f(x_{t-1}, u_t) + w``, ``w ~ N(0, Q)``;
measurement ``z_t = h(x_t) + v``, ``v ~ N(0, R)``; boolean mask ``m_t`` [p] marks the
measurement rows that are present. Prediction::

    x̂⁻ = f(x̂, u),  P⁻ = F P Fᵀ + Q,  F = ∂f/∂x

Update (iterated Gauss-Newton form, ``num_iter`` linearisations; 1 = standard EKF)::

    H_i = ∂h/∂x(x_i),  S = H_i P⁻ H_iᵀ + R,  K = P⁻ H_iᵀ S⁻¹
    x_{i+1} = x̂⁻ + K (z − h(x_i) − H_i (x̂⁻ − x_i)),  P = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ

Masked rows get zero Jacobian and residual and a unit decoupled noise, which makes their
gain columns exactly zero: the belief is unchanged by absent measurements.

With a constant diagonal R (concrete, e.g. closed over by :func:`extended_kalman_filter`)
and more measurement rows p than states n, the gain is formed in state space,
``K = P⁻ (I + J P⁻)⁻¹ Hᵀ R⁻¹`` with ``J = Hᵀ R⁻¹ H`` (the push-through identity; the same
K), so each update factors an n × n matrix rather than the p × p ``S``; the covariance is
still the Joseph form of that K, written with n × n products. Otherwise the update is the
textbook one above.

The error-state (indirect) EKF for IMU-GPS (spec §3.5) propagates the 19-D nominal state
with strapdown RK4 and an 18-D error covariance, and injects corrections with the
quaternion retraction.
"""

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.belief import GaussianBelief
from perceptjax.core.checks import (
    as_array,
    call_named,
    check_count,
    check_covariance,
    check_finite,
    check_rank,
    check_shape,
    is_concrete,
)
from perceptjax.core.linalg import joseph_update, psd_solve, symmetrize
from perceptjax.systems import quadrotor_imu_gps as quad


class Filter(NamedTuple):
    """A filter as a pair of pure functions.

    Attributes:
      init: ``(mean, cov) -> GaussianBelief``.
      update: ``(belief, u_t, z_t, mask_t=None) -> GaussianBelief`` (predict then update).
    """

    init: Callable[..., GaussianBelief]
    update: Callable[..., GaussianBelief]


class FilterHistory(NamedTuple):
    """Filtered beliefs over time.

    Attributes:
      means: [T, n] posterior means.
      covs: [T, N, N] posterior covariances.
    """

    means: jax.Array
    covs: jax.Array


def _init(mean, cov) -> GaussianBelief:
    """The initial belief; ``cov`` must be symmetric positive semidefinite (checked when
    concrete), ``mean`` a finite vector."""
    mean = as_array("mean", mean)
    cov = as_array("cov", cov)
    check_rank("mean", mean, 1)
    check_finite("mean", mean)
    check_covariance("cov", cov)
    return GaussianBelief(mean, symmetrize(cov))


def _jacobian(name: str, fn, *args):
    return call_named(name, jax.jacfwd(fn) if callable(fn) else fn, *args)


def ekf_predict(belief: GaussianBelief, f, q: jax.Array, u: jax.Array) -> GaussianBelief:
    """EKF time update with discrete dynamics ``f(x, u) -> x_next`` and noise [n, n] ``q``."""
    x, p = belief
    q = as_array("q", q)
    check_covariance("q", q, x.shape[0])
    u = as_array("u", u)
    fx, f_jac = call_named("f", f, x, u), _jacobian("f", f, x, u)
    check_shape("f(x, u)", fx, x.shape)
    return GaussianBelief(fx, symmetrize(f_jac @ p @ f_jac.T + q))


def _masked(hx, h_jac, r, resid, mask):
    if mask is None:
        return h_jac, r, resid
    m = jnp.asarray(mask, dtype=hx.dtype)
    h_jac = h_jac * m[:, None]
    resid = resid * m
    if r.ndim == 1:  # the diagonal of a diagonal noise
        return h_jac, r * m + (1.0 - m), resid
    r = r * jnp.outer(m, m) + jnp.diag(1.0 - m)
    return h_jac, r, resid


def _concrete_diagonal(r):
    """The diagonal [p] of a concrete diagonal ``r`` (a constant noise, e.g. closed over by
    :func:`extended_kalman_filter`), else None. The update then adds it to ``S`` and forms
    ``K R Kᵀ`` as ``(K ⊙ r) Kᵀ``: the same numbers for a p-row measurement at a p-fold
    lower cost than the dense product."""
    if not is_concrete(r):
        return None
    a = np.asarray(r)
    if a.ndim != 2 or np.any(a - np.diag(np.diag(a))):
        return None
    return jnp.asarray(np.diag(a), dtype=jnp.asarray(r).dtype)


def _plus_noise(s, r):
    """``s + R`` for a dense [p, p] R or the diagonal [p] of a diagonal one."""
    if r.ndim == 1:
        return s + jnp.diag(r)
    return s + r


def ekf_update(
    belief: GaussianBelief,
    h,
    r: jax.Array,
    z: jax.Array,
    mask: jax.Array | None = None,
    num_iter: int = 1,
) -> GaussianBelief:
    """(Iterated) EKF measurement update.

    Arguments:
      belief: prior ``N(x̂⁻, P⁻)`` with mean [n], cov [n, n].
      h: measurement function ``x -> z`` [p].
      r: [p, p] measurement noise covariance (positive definite; checked when concrete;
        a concrete diagonal one takes the cheaper diagonal path, same result).
      z: [p] measurement.
      mask: optional [p] booleans; False rows are ignored.
      num_iter: number of linearisations (>= 1).
    """
    x_prior, p = belief
    if num_iter < 1:
        raise ValueError(f"`num_iter` must be >= 1; got {num_iter}.")
    r, z = as_array("r", r), as_array("z", z)
    check_covariance("r", r, np.shape(z)[0] if np.ndim(z) == 1 else None, definite=True)
    check_shape("z", z, (np.shape(r)[0],))
    r_diag = _concrete_diagonal(r)
    r_used = r if r_diag is None else r_diag.astype(p.dtype)
    n = p.shape[-1]
    # More measurement rows than states and a known diagonal R: the gain in state space,
    # K = P (I + J P)⁻¹ Hᵀ R⁻¹ with J = Hᵀ R⁻¹ H (push-through identity), so the update
    # factors an n × n matrix instead of the p × p innovation covariance.
    state_space = r_diag is not None and z.shape[0] > n

    def gain_at(x_i, first=False):
        hx, h_jac = call_named("h", h, x_i), _jacobian("h", h, x_i)
        check_shape("h(x)", hx, z.shape)
        resid = z - hx if first else z - hx - h_jac @ (x_prior - x_i)
        h_m, r_m, resid = _masked(hx, h_jac, r_used, resid, mask)
        if state_space:
            hr = h_m.T / r_m[None, :]  # Hᵀ R⁻¹ [n, p]
            j = hr @ h_m
            # P Y = P (I + J P)⁻¹ = (I + P J)⁻¹ P, one solve
            py = jnp.linalg.solve(jnp.eye(n, dtype=p.dtype) + p @ j, p)
            return x_prior + py @ (hr @ resid), py, j
        hp = h_m @ p
        k = psd_solve(_plus_noise(hp @ h_m.T, r_m), hp).T
        return x_prior + k @ resid, k, h_m, r_m

    carry = gain_at(x_prior, first=True)
    if num_iter > 1:  # no loop at all for the standard EKF
        carry = jax.lax.fori_loop(0, num_iter - 1, lambda _, c: gain_at(c[0]), carry)
    if state_space:
        # Joseph form with K H = P Y J and K R Kᵀ = P Y J Yᵀ P (P Y = P (I + J P)⁻¹)
        x_new, py, j = carry
        kh = py @ j
        a = jnp.eye(n, dtype=p.dtype) - kh
        return GaussianBelief(x_new, symmetrize(a @ p @ a.T + kh @ py.T))
    x_new, k, h_m, r_m = carry
    return GaussianBelief(x_new, joseph_update(p, k, h_m, r_m))


def availability_update(
    belief: GaussianBelief,
    h,
    r,
    z: jax.Array,
    delta: jax.Array,
    solve=psd_solve,
) -> GaussianBelief:
    """EKF update with per-row measurement availability δ ∈ [0, 1] (Eq. 3.5c).

    ``K = P⁻ Hᵀ Δ [Δ H P⁻ Hᵀ Δ + R]⁻¹ Δ`` with ``Δ = diag(δ)``: the standard update with
    measurement matrix ``Δ H``, innovation ``Δ (z − h(x̄))`` and noise ``R`` (Joseph
    form). ``δ = 1`` is the ordinary EKF, ``δ_k = 0`` ignores row k, and a fractional δ
    (the planner's sigmoid) equals the noise inflation ``Δ⁻¹ R Δ⁻¹``.

    Arguments:
      belief: prior with mean [n] and covariance [n, n].
      h: measurement function ``x -> z`` [p] (linearised at the prior mean).
      r: [p, p] noise covariance, or a callable ``x -> [p, p]`` evaluated at the prior
        mean (state-dependent noise, e.g. quartic in distance).
      z: [p] measurement; delta: [p] availabilities.
      solve: ``solve(s, b)`` for the [p, p] innovation covariance ``s`` (Cholesky by
        default; :func:`perceptjax.core.linalg.small_spd_solve` makes no LAPACK call,
        for vmapped batches on the CPU).
    """
    x, p = belief
    n = x.shape[0]
    check_shape("belief.cov", p, (n, n))
    hx, h_jac = call_named("h", h, x), _jacobian("h", h, x)
    check_rank("h(x)", hx, 1)
    m = hx.shape[0]
    r = as_array("r", r(x) if callable(r) else r)
    check_covariance("r", r, m, definite=True)
    z = as_array("z", z)
    check_shape("z", z, (m,))
    delta = as_array("delta", delta).astype(p.dtype)
    check_shape("delta", delta, (m,))
    h_d = delta[:, None] * h_jac
    s = h_d @ p @ h_d.T + r
    k = solve(s, h_d @ p).T
    return GaussianBelief(x + k @ (delta * (z - hx)), joseph_update(p, k, h_d, r))


def sequential_update(belief: GaussianBelief, updates) -> GaussianBelief:
    """Fuses independent measurements one after another.

    Arguments:
      belief: prior.
      updates: sequence of ``(h, r, z, delta)`` tuples, each passed to
        :func:`availability_update`. With mutually independent noises this equals one
        joint update with the stacked measurement and block-diagonal noise.
    """
    for h, r, z, delta in updates:
        belief = availability_update(belief, h, r, z, delta)
    return belief


def extended_kalman_filter(f, h, q: jax.Array, r: jax.Array, num_iter: int = 1) -> Filter:
    """Generic EKF ``(init, update)``: ``update`` predicts with ``u_t`` then corrects with
    ``z_t`` (rows masked by ``mask_t``).

    Arguments:
      f: discrete dynamics ``(x [n], u [m]) -> x_next [n]``.
      h: measurement ``x [n] -> z [p]``.
      q: [n, n] process noise (positive semidefinite); r: [p, p] measurement noise
        (positive definite); both checked here when concrete.
      num_iter: iterated-EKF linearisations per update.
    """
    q, r = as_array("q", q), as_array("r", r)
    check_covariance("q", q)
    check_covariance("r", r, definite=True)

    def update(belief, u_t, z_t, mask_t=None):
        u_t, z_t = as_array("u_t", u_t), as_array("z_t", z_t)
        check_shape("belief.mean", belief.mean, (q.shape[0],))
        check_shape("z_t", z_t, (r.shape[0],))
        pred = ekf_predict(belief, f, q, u_t)
        return ekf_update(pred, h, r, z_t, mask_t, num_iter)

    return Filter(_init, update)


def kalman_filter(a, b, c, q, r) -> Filter:
    """Linear-Gaussian Kalman filter ``x_t = A x + B u + w``, ``z = C x + v`` (closed form).

    Written without autodiff so it serves as an independent reference for the EKF.

    Arguments:
      a: [n, n]; b: [n, m]; c: [p, n]; q: [n, n] positive semidefinite; r: [p, p]
        positive definite (checked here when concrete).
    """
    a, b, c, q, r = (as_array(k, v) for k, v in zip("abcqr", (a, b, c, q, r), strict=True))
    check_rank("a", a, 2)
    n = a.shape[0]
    check_shape("a", a, (n, n))
    check_shape("b", b, (n, None))
    check_shape("c", c, (None, n))
    check_covariance("q", q, n)
    check_covariance("r", r, c.shape[0], definite=True)

    def update(belief, u_t, z_t, mask_t=None):
        x, p = belief
        u_t, z_t = as_array("u_t", u_t), as_array("z_t", z_t)
        check_shape("belief.mean", x, (n,))
        check_shape("u_t", u_t, (b.shape[1],))
        check_shape("z_t", z_t, (c.shape[0],))
        x = a @ x + b @ u_t
        p = a @ p @ a.T + q
        cm, rm, resid = _masked(c @ x, c, r, z_t - c @ x, mask_t)
        s = cm @ p @ cm.T + rm
        k = p @ cm.T @ jnp.linalg.inv(s)
        eye = jnp.eye(p.shape[0], dtype=p.dtype)
        return GaussianBelief(x + k @ resid, symmetrize((eye - k @ cm) @ p))

    return Filter(_init, update)


def run_filter(
    filt: Filter,
    belief0: GaussianBelief,
    us: jax.Array,
    zs: jax.Array,
    masks=None,
    checked: bool = False,
) -> FilterHistory:
    """Runs ``filt.update`` over time with ``lax.scan``.

    Arguments:
      belief0: initial belief.
      us: [T, ...] inputs; zs: [T, p] measurements; masks: optional [T, p] or [T] masks.
      checked: report the first step whose posterior mean or covariance is not finite, as
        ``ValueError``-like ``JaxRuntimeError: non-finite belief after step t`` (through
        ``jax.experimental.checkify``; costs one reduction per step). Eagerly it raises
        at once; under an outer ``jit``, wrap that function with ``checkify.checkify`` and
        call ``err.throw()`` on its error.

    Returns:
      :class:`FilterHistory` with [T, ...] posteriors after each step.
    """
    if zs.shape[0] != us.shape[0]:
        raise ValueError(
            f"`us` and `zs` must have the same length; got {us.shape[0]} and {zs.shape[0]}."
        )

    def step(belief, inp):
        u, z, m = inp
        belief = filt.update(belief, u, z, m)
        return belief, belief

    xs = (us, zs, masks)
    scan = checked_scan if checked else lambda f, c, x, _: jax.lax.scan(f, c, x)
    _, hist = scan(step, belief0, xs, "belief")
    return FilterHistory(hist.mean, hist.cov)


def checked_scan(step, carry0, xs, what: str, finite=None):
    """``lax.scan(step, carry0, xs)`` that raises (``jax.experimental.checkify``) at the
    first step whose new carry fails ``finite(carry) -> bool[]`` (default: every floating
    leaf is finite), with the message ``non-finite <what> after step t``."""
    from jax.experimental import checkify

    num = jax.tree_util.tree_leaves(xs)[0].shape[0]

    def all_finite(carry):
        leaves = [
            jnp.all(jnp.isfinite(v))
            for v in jax.tree_util.tree_leaves(carry)
            if jnp.issubdtype(jnp.asarray(v).dtype, jnp.inexact)
        ]
        return jnp.all(jnp.stack(leaves)) if leaves else jnp.asarray(True)

    test = finite or all_finite

    def body(carry, inp):
        t, x = inp
        carry, out = step(carry, x)
        checkify.check(test(carry), f"non-finite {what} after step {{t}}", t=t)
        return carry, out

    def run(carry0, xs):
        return jax.lax.scan(body, carry0, (jnp.arange(num), xs))

    err, out = checkify.checkify(run)(carry0, xs)
    checkify.check_error(err)
    return out


class ImuGpsFilterConfig(NamedTuple):
    """Settings of the IMU-GPS error-state EKF (spec §3.5, §4.1).

    Attributes:
      dt: IMU period (s).
      noise: :class:`quad.ImuGpsNoise`.
      num_iter: iterated-update linearisations (3 as in the spec).
    """

    dt: float = 0.01
    noise: quad.ImuGpsNoise = quad.ImuGpsNoise()
    num_iter: int = 3


def _continuous_noise(cfg: ImuGpsFilterConfig, dtype):
    n = cfg.noise
    # per-sample std -> density: σ_density = σ_sample · sqrt(dt)
    dens = jnp.asarray(
        [n.accel_std * cfg.dt**0.5] * 3
        + [n.gyro_std * cfg.dt**0.5] * 3
        + [n.gyro_bias_walk] * 3
        + [n.accel_bias_walk] * 3,
        dtype,
    )
    return jnp.diag(dens**2)


def imu_gps_error_state_ekf(cfg: ImuGpsFilterConfig = ImuGpsFilterConfig()) -> Filter:
    """Indirect (error-state) iterated EKF for the IMU-GPS quadrotor (spec §3.5).

    ``update(belief, u_t, z_t, mask_t)``:
      belief: mean [19] nominal state, cov [18, 18] error covariance.
      u_t: [2, 6] IMU readings at the start and end of the step (linearly interpolated
        inside the RK4 strapdown step).
      z_t: [3] GPS reading; mask_t: [] bool, True when a GPS reading is present.

    Prediction: ``x̂ ← strapdown(x̂)``, ``P ← F_d P F_dᵀ + Q_d`` with
    ``F_d = I + F Δτ + ½(F Δτ)²`` and ``Q_d = G Q_c Gᵀ Δτ``. Update: iterated
    Gauss-Newton in the error state, then ``x̂ ← x̂ ⊞ δx̂``.
    """
    num_iter = check_count("cfg.num_iter", cfg.num_iter)
    dt = cfg.dt

    def predict(belief, u_t):
        x, p = belief
        x_next = quad.strapdown_step(x, u_t[0], u_t[1], dt)
        f, g = quad.error_state_jacobians(x, 0.5 * (u_t[0] + u_t[1]))
        fd = f * dt
        phi = jnp.eye(quad.ERROR_DIM, dtype=p.dtype) + fd + 0.5 * fd @ fd
        qd = g @ _continuous_noise(cfg, p.dtype) @ g.T * dt
        return GaussianBelief(x_next, symmetrize(phi @ p @ phi.T + qd))

    def correct(belief, z, mask):
        x, p = belief
        r = jnp.eye(3, dtype=p.dtype) * cfg.noise.gps_std**2
        m = jnp.broadcast_to(jnp.asarray(True if mask is None else mask, p.dtype), (3,))

        def gain_at(dx_i):
            x_i = quad.retract(x, dx_i)
            hx = quad.gps_measurement(x_i)
            h = quad.gps_jacobian(x_i)
            resid = z - hx + h @ dx_i
            h_m, r_m, resid = _masked(hx, h, r, resid, m)
            s = h_m @ p @ h_m.T + r_m
            k = psd_solve(s, h_m @ p).T
            return k @ resid, k, h_m, r_m

        carry = gain_at(jnp.zeros((quad.ERROR_DIM,), p.dtype))
        carry = jax.lax.fori_loop(0, num_iter - 1, lambda _, c: gain_at(c[0]), carry)
        dx, k, h_m, r_m = carry
        return GaussianBelief(quad.retract(x, dx), joseph_update(p, k, h_m, r_m))

    def update(belief, u_t, z_t, mask_t=True):
        check_shape("belief.mean", belief.mean, (quad.STATE_DIM,))
        check_shape("belief.cov", belief.cov, (quad.ERROR_DIM, quad.ERROR_DIM))
        check_shape("u_t", u_t, (2, quad.INPUT_DIM))
        check_shape("z_t", z_t, (quad.MEAS_DIM,))
        return correct(predict(belief, u_t), z_t, mask_t)

    return Filter(_init, update)
