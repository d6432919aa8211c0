"""Mirror-descent guided policy search with TVLG local policies (spec §3.10; Montgomery &
Levine 2016; dissertation §6.5).

Global policy ``π_θ(u | o) = N(μ_θ(o), Σ^π)``: an MLP with a state-independent covariance;
the observation ``o = obs_fn(x)`` is a differentiable function of the TVLG state. With
``MDGPSConfig.normalize_observations`` the network sees whitened observations
``(o − shift) / scale``, with the per-dimension mean and standard deviation of the first
S-step's data, then frozen (public GPS practice): it lets the network resolve features of
scale 0.01 next to features of scale 10 (see the tests). Off by default: on the reacher
(16 training conditions) it made the network generalise worse to random starts (README ch. 6).

- C-step: the local optimiser's update (:mod:`perceptjax.control.pilqr`) with its KL reference
  p̄ replaced by the global policy linearised at the condition's samples,
  ``K̄_t = mean_i ∂μ_θ(o(x))/∂x |_{x_{i,t}}``, ``k̄_t = mean_i μ_θ(o_{i,t}) − K̄_t mean_i x_{i,t}``.
- S-step: minimise ``mean_{m,i,t} ½ dᵀ Σ^{new −1}_{m,t} d`` with
  ``d = μ_θ(o) − μ^p_{m,t}(x)``, over the iteration's samples (Adam with weight decay,
  minibatches), and set
  ``Σ^π = [mean_{m,t} Σ^{new −1}_{m,t}]⁻¹`` in closed form.
"""

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from perceptjax.control.tvlg import TVLGPolicy
from perceptjax.core.checks import Count, NonNegative, Positive, check_at_least
from perceptjax.core.linalg import symmetrize
from perceptjax.learning.networks import MLP


class MDGPSConfig(NamedTuple):
    """The global policy and its S-step (spec §3.10 choices).

    Attributes:
      hidden: widths of the network's hidden layers.
      learning_rate, batch_size, sgd_steps, weight_decay: the S-step's AdamW settings.
      normalize_observations: whiten the network's inputs (see the module docstring).
      on_policy: from the second iteration on, draw the samples from the network
        ``u = μ_θ(o(x)) + L^π ε`` instead of the local TVLG policies (on-policy MDGPS,
        Montgomery & Levine 2016; the dissertation's door); the first iteration samples the
        initial local policies (public GPS code). The C-step starts from and is bounded
        against the network linearised at the samples (as off-policy), and treats the
        samples as that linearisation's (:func:`perceptjax.control.tvlg.implied_noise`).
    """

    hidden: tuple[Count, ...] = (32, 32)
    learning_rate: Positive = 1e-3
    batch_size: Count = 64
    sgd_steps: Count = 2000
    weight_decay: NonNegative = 1e-4
    normalize_observations: bool = False
    on_policy: bool = False

    def validate(self) -> "MDGPSConfig":
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"`hidden` must be positive layer widths; got {self.hidden}.")
        check_at_least(self, ("batch_size", "sgd_steps"), 1)
        if self.learning_rate <= 0 or self.weight_decay < 0:
            raise ValueError(
                f"`learning_rate` must be > 0 and `weight_decay` >= 0; got "
                f"{self.learning_rate}, {self.weight_decay}."
            )
        return self


def make_network(action_size: int, config: MDGPSConfig = MDGPSConfig()) -> MLP:
    """The global policy's mean network μ_θ (stateless flax module; its parameters live in
    :class:`GlobalPolicy`)."""
    return MLP(hidden=tuple(config.hidden), out=int(action_size))


class GlobalPolicy(NamedTuple):
    """Attributes: params (flax), cov [m, m] Σ^π, chol [m, m]; obs_shift, obs_scale [o]
    the observation whitening; normalized (bool scalar) whether it has been fitted."""

    params: object
    cov: jax.Array
    chol: jax.Array
    obs_shift: jax.Array
    obs_scale: jax.Array
    normalized: jax.Array


def make_global_policy(key, obs_size: int, action_size: int, config: MDGPSConfig = MDGPSConfig()):
    """Returns ``(network, GlobalPolicy)`` with zero output, identity covariance and an
    identity whitening (fitted by the first :func:`s_step` when
    ``config.normalize_observations``)."""
    net = make_network(action_size, config)
    params = net.init(key, jnp.zeros((obs_size,)))
    eye = jnp.eye(action_size)
    return net, GlobalPolicy(
        params=params,
        cov=eye,
        chol=eye,
        obs_shift=jnp.zeros(obs_size),
        obs_scale=jnp.ones(obs_size),
        normalized=jnp.asarray(False),
    )


def mean_action(net, gp: GlobalPolicy, o: jax.Array) -> jax.Array:
    """``μ_θ(o)`` [..., m] for observations ``o`` [..., o] (whitened inside)."""
    shift = jnp.broadcast_to(gp.obs_shift, o.shape)
    return net.apply(gp.params, (o - shift) / jnp.broadcast_to(gp.obs_scale, o.shape))


def sample_action(net, gp: GlobalPolicy, o: jax.Array, eps: jax.Array) -> jax.Array:
    """A sample ``μ_θ(o) + L^π ε`` [m] of the global policy for one observation ``o`` [o]
    and standard-normal noise ``eps`` [m]."""
    return mean_action(net, gp, o) + gp.chol @ eps


def linearize(net, gp: GlobalPolicy, obs_fn: Callable, x: jax.Array) -> TVLGPolicy:
    """Linearised global policy ``N(K̄_t x + k̄_t, Σ^π)`` at samples ``x`` [N, T, n]."""
    mu = lambda xx: mean_action(net, gp, obs_fn(xx))
    J = jax.vmap(jax.vmap(jax.jacfwd(mu)))(x)  # [N, T, m, n]
    means = jax.vmap(jax.vmap(mu))(x)  # [N, T, m]
    K = jnp.mean(J, 0)
    k = jnp.mean(means, 0) - jnp.einsum("tmn,tn->tm", K, jnp.mean(x, 0))
    T, m = k.shape
    cov = jnp.broadcast_to(gp.cov, (T, m, m))
    return TVLGPolicy(K=K, k=k, cov=cov, chol=jnp.broadcast_to(gp.chol, (T, m, m)))


def s_step(
    net,
    gp: GlobalPolicy,
    obs_fn: Callable,
    x: jax.Array,
    local: TVLGPolicy,
    key: jax.Array,
    config: MDGPSConfig = MDGPSConfig(),
):
    """Supervised S-step on every condition's samples.

    Arguments:
      net, gp: network and current global policy.
      obs_fn: ``x [n] -> o``.
      x: [M, N, T, n] the iteration's samples per condition.
      local: the new local policies, leaves stacked over M (K [M, T, m, n], ...).
      key: minibatch PRNG key.

    Returns:
      ``(GlobalPolicy, final_loss)``.
    """
    M, N, T, n = x.shape
    m = local.k.shape[-1]
    targets = jnp.einsum("Mtmn,MNtn->MNtm", local.K, x) + local.k[:, None]
    eye = jnp.eye(m, dtype=x.dtype)
    prec = jax.vmap(jax.vmap(lambda L: jax.scipy.linalg.cho_solve((L, True), eye)))(local.chol)
    obs = jax.vmap(jax.vmap(jax.vmap(obs_fn)))(x)
    flat_obs = obs.reshape(M * N * T, -1)
    flat_tgt = targets.reshape(M * N * T, m)
    flat_prec = jnp.broadcast_to(prec[:, None], (M, N, T, m, m)).reshape(M * N * T, m, m)
    # Normalise the precision so the loss scale (and Adam's step) does not depend on Σ.
    flat_prec = flat_prec / (jnp.mean(jnp.trace(prec, axis1=-2, axis2=-1)) / m)
    P = flat_obs.shape[0]
    if config.normalize_observations:
        # fitted once, on the first S-step's data, with GPS's floor of 1e-3 on the scale
        std = jnp.maximum(jnp.std(flat_obs, axis=0), 1e-3)
        shift = jnp.where(gp.normalized, gp.obs_shift, jnp.mean(flat_obs, axis=0))
        scale = jnp.where(gp.normalized, gp.obs_scale, std)
        gp = gp._replace(obs_shift=shift, obs_scale=scale, normalized=jnp.asarray(True))
    opt = optax.adamw(config.learning_rate, weight_decay=config.weight_decay)

    def loss_fn(params, idx):
        d = mean_action(net, gp._replace(params=params), flat_obs[idx]) - flat_tgt[idx]
        return 0.5 * jnp.mean(jnp.einsum("bi,bij,bj->b", d, flat_prec[idx], d))

    def step(carry, k):
        params, opt_state = carry
        idx = jax.random.randint(k, (config.batch_size,), 0, P)
        loss, g = jax.value_and_grad(loss_fn)(params, idx)
        upd, opt_state = opt.update(g, opt_state, params)
        return (optax.apply_updates(params, upd), opt_state), loss

    (params, _), losses = jax.lax.scan(
        step, (gp.params, opt.init(gp.params)), jax.random.split(key, config.sgd_steps)
    )
    cov = symmetrize(jnp.linalg.inv(jnp.mean(prec, axis=(0, 1))))
    new = gp._replace(params=params, cov=cov, chol=jnp.linalg.cholesky(cov))
    return new, jnp.mean(losses[-100:])
