"""Guided policy search over a task's fixed conditions, as one learner (dissertation ch. 6,
spec §3.9–§3.10).

:func:`gps` builds a :class:`~perceptjax.core.learner.Learner` whose ``update`` is one GPS
iteration over all M conditions, vmapped and jittable:

1. ``collect``: N rollouts of every condition's TVLG policy with stored noise
   (:func:`~perceptjax.control.rollout.rollout`) → :class:`~perceptjax.control.tvlg.Samples`
   with leaves [M, N, ...]; with on-policy MDGPS (``MDGPSConfig.on_policy``) the rollouts
   are of the network ``μ_θ(o(x)) + L^π ε`` from the second iteration on (the first samples
   the initial local policies);
2. ``update``: the samples enter a ring buffer of the last B trajectories per condition; a
   GMM prior is fitted on the buffer (per condition, or pooled over conditions), the model
   (TVLG dynamics with the prior, quadratic cost) on the new samples; the local optimiser
   (:mod:`perceptjax.control.pilqr`) updates every condition — with MDGPS against the
   global policy linearised at the samples (C-step) — and the MDGPS S-step fits the network
   to the new local policies.

``collect`` and ``update`` take the same iteration key and split it the same way (rollouts,
GMM, S-step), so ``perceptjax.core.learner.iteration(learner)`` is the whole iteration;
samples from elsewhere (a robot) can be passed to ``update`` directly.

Notation: M conditions, N samples per condition, B buffer size, T horizon, n TVLG state,
m actions.
"""

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.control import dynamics as dy
from perceptjax.control import mdgps as mdgps_lib
from perceptjax.control import tvlg
from perceptjax.control.pilqr import CONDITION_AXIS, LocalOptimizer, fit_model
from perceptjax.control.rollout import rollout, rollout_policy_fn, rollout_stochastic
from perceptjax.control.tvlg import Samples, TVLGPolicy, init_policy
from perceptjax.core.checks import Count, Positive, check_at_least
from perceptjax.core.learner import Learner
from perceptjax.core.sharding import constrain_batch
from perceptjax.envs.base import ControlEnv

__all__ = ["GPSState", "PriorConfig", "evaluate_global", "global_episode_metrics", "gps"]


class PriorConfig(NamedTuple):
    """The GMM dynamics prior (spec §3.2).

    Attributes:
      buffer: trajectories per condition the prior is fitted on (at least N are kept).
      max_clusters: upper bound on the GMM's clusters (spec: 20).
      em_iters: EM iterations (spec: 100).
      pool: one prior pooled over all conditions (reacher, N = 3) instead of one each.
      strength: weight of the prior's normal-inverse-Wishart pseudo-counts.
      warm_start: start each iteration's EM from the previous iteration's GMM (public GPS
        code) instead of a fresh random assignment.
    """

    buffer: Count = 20
    max_clusters: Count = 20
    em_iters: Count = 100
    pool: bool = False
    strength: Positive = 1.0
    warm_start: bool = True

    def validate(self) -> "PriorConfig":
        check_at_least(self, ("buffer", "max_clusters", "em_iters"), 1)
        if self.strength <= 0:
            raise ValueError(f"`strength` must be > 0; got {self.strength}.")
        return self


class GPSState(NamedTuple):
    """Learner state.

    Attributes:
      local: the local optimiser's state, leaves stacked over the M conditions.
      buffer_x: [M, B, T, n], buffer_u: [M, B, T, m] the prior's ring buffer.
      count: int scalar, trajectories written per condition so far.
      global_policy: the MDGPS :class:`~perceptjax.control.mdgps.GlobalPolicy` (None
        without MDGPS).
      gmm: the last fitted prior :class:`~perceptjax.control.dynamics.GMM`, leaves
        stacked over M (one copy per condition when pooled), the next EM's warm start
        (None for a local optimiser without a model).
    """

    local: Any
    buffer_x: jax.Array
    buffer_u: jax.Array
    count: jax.Array
    global_policy: Any
    gmm: Any = None


def _checked_conditions(env: ControlEnv, conditions) -> tuple[int, ...]:
    """``conditions`` as a tuple of ints, each an index of one of ``env``'s conditions."""
    conditions = tuple(int(c) for c in conditions)
    if not conditions or not all(0 <= c < env.num_conditions for c in conditions):
        raise ValueError(
            f"`conditions` must be a non-empty list of indices in [0, {env.num_conditions}); "
            f"got {conditions}"
        )
    return conditions


def gps(
    env: ControlEnv,
    local: LocalOptimizer,
    conditions: Sequence[int],
    samples: int,
    sigma0: float = 0.5,
    prior: PriorConfig = PriorConfig(),
    mdgps: mdgps_lib.MDGPSConfig | None = None,
    init_policies: TVLGPolicy | None = None,
) -> Learner:
    """GPS with TVLG local policies on ``env``'s ``conditions``.

    Arguments:
      env: a :class:`~perceptjax.envs.base.ControlEnv`.
      local: local optimiser (:func:`perceptjax.control.pilqr.local_optimizer`).
      conditions: indices of the M training conditions.
      samples: N rollouts per condition per iteration (>= 2).
      sigma0: std of the initial policies ``N(0, σ₀² I)`` (and of the MDGPS network's
        initial Σ^π).
      prior: the GMM dynamics prior (unused by a local optimiser that needs no model).
      mdgps: train a global network policy with MDGPS (None: local policies only).
      init_policies: the M initial local policies, leaves stacked over the conditions
        (K [M, T, m, n], ...), e.g. :func:`perceptjax.control.tvlg.pd_policy` per
        condition; None: ``N(0, σ₀² I)`` everywhere.

    Returns:
      ``Learner(init, update, collect)``: ``init(key) -> GPSState`` (``key`` initialises the
      network), ``collect(state, key) -> Samples`` [M, N, ...],
      ``update(state, samples, key) -> (GPSState, metrics)`` with the local optimiser's
      metrics per condition ([M] or [M, T]) plus ``final_distance`` (mean over samples),
      ``final_distance_std``, ``success`` (fraction within ``env.goal_radius``),
      ``first_contact`` (median first-contact step), ``secondary`` and, with MDGPS,
      ``s_step_loss``. These describe the iteration's samples: the local policies', or with
      on-policy MDGPS after the first iteration the stochastic network's.
    """
    if not isinstance(env, ControlEnv):
        raise TypeError(f"`env` must follow perceptjax.envs.base.ControlEnv; got {type(env)}")
    conditions = _checked_conditions(env, conditions)
    if int(samples) < 2:
        raise ValueError(f"`samples` must be >= 2; got {samples}")
    if not sigma0 > 0:
        raise ValueError(f"`sigma0` must be > 0; got {sigma0}")
    prior = prior.validate()
    mdgps = None if mdgps is None else mdgps.validate()
    M, N = len(conditions), int(samples)
    T, n, m = env.horizon, env.state_size, env.action_size
    B = max(prior.buffer, N)
    K = dy.gmm_num_clusters(B * (T - 1) * (M if prior.pool else 1), max_clusters=prior.max_clusters)
    cond_idx = jnp.asarray(conditions)
    obs_fn = env.policy_observation
    net = None if mdgps is None else mdgps_lib.make_network(m, mdgps)
    on_policy = mdgps is not None and mdgps.on_policy

    if init_policies is not None and init_policies.K.shape != (M, T, m, n):
        raise ValueError(
            f"`init_policies` must be stacked over the {M} conditions with K of shape "
            f"{(M, T, m, n)}; got {init_policies.K.shape}."
        )
    d_tuple = 2 * n + m

    def init(key: jax.Array) -> GPSState:
        if init_policies is None:
            st = local.init(init_policy(T, n, m, sigma0))
            states = jax.tree.map(lambda a: jnp.broadcast_to(a, (M, *a.shape)), st)
        else:
            states = jax.vmap(local.init)(init_policies)
        gp = None
        if mdgps is not None:
            obs_size = int(obs_fn(jnp.zeros(n)).shape[0])
            _, gp = mdgps_lib.make_global_policy(key, obs_size, m, mdgps)
            # Fitting θ to the initial N(0, σ₀² I) local policies gives a zero mean (the
            # zero-initialised output layer) and Σ^π = σ₀² I.
            gp = gp._replace(cov=sigma0**2 * gp.cov, chol=sigma0 * gp.chol)
        gmm = None
        if local.needs_model:  # a placeholder until the first fit (identity covariances)
            eye = jnp.broadcast_to(jnp.eye(d_tuple), (M, K, d_tuple, d_tuple))
            gmm = dy.GMM(jnp.zeros((M, K)), jnp.zeros((M, K, d_tuple)), eye)
        return GPSState(
            local=states,
            buffer_x=jnp.zeros((M, B, T, n)),
            buffer_u=jnp.zeros((M, B, T, m)),
            count=jnp.zeros((), jnp.int32),
            global_policy=gp,
            gmm=gmm,
        )

    def collect(state: GPSState, key: jax.Array) -> Samples:
        k_roll = jax.random.split(key, 3)[0]
        keys = jax.random.split(k_roll, M)

        def from_local():
            smp, _ = jax.vmap(lambda p, c, k: rollout(env, p, c, k, N))(
                state.local.policy, cond_idx, keys
            )
            return smp

        if not on_policy:
            return from_local()
        gp = state.global_policy
        act = lambda x, t, e: mdgps_lib.sample_action(net, gp, obs_fn(x), e)
        dt = state.local.policy.k.dtype

        def from_network():
            smp, _ = jax.vmap(lambda c, k: rollout_stochastic(env, act, c, k, N, T, m, dt))(
                cond_idx, keys
            )
            return smp

        # The first iteration samples the initial local policies (public GPS code), so a
        # PD start means the same for on- and off-policy MDGPS.
        return jax.lax.cond(state.count == 0, from_local, from_network)

    def update(state: GPSState, samples: Samples, key: jax.Array):
        _, k_gmm, k_sgd = jax.random.split(key, 3)
        count = state.count + N
        bx, bu = state.buffer_x, state.buffer_u
        gp = state.global_policy
        models, gmms = None, state.gmm
        if local.needs_model:  # (PI² alone reads no model: no buffer, prior or fit)
            # Ring buffer of the last B trajectories per condition (mask: filled slots).
            slots = (state.count + jnp.arange(min(N, B))) % B
            bx = bx.at[:, slots].set(samples.x[:, -B:])
            bu = bu.at[:, slots].set(samples.u[:, -B:])
            mask_t = jnp.repeat((jnp.arange(B) < count).astype(bx.dtype), T - 1)

            warm = prior.warm_start & (state.count > 0)

            def gmm_for(xb, ub, k, mask, previous):
                return dy.fit_gmm(
                    k,
                    dy.tuples(xb, ub),
                    K,
                    mask=mask,
                    max_iters=prior.em_iters,
                    init=previous,
                    warm=warm,
                )

            if prior.pool:
                pooled = (bx.reshape(M * B, T, n), bu.reshape(M * B, T, m))
                previous = jax.tree.map(lambda a: a[0], state.gmm)
                gmm = gmm_for(*pooled, k_gmm, jnp.tile(mask_t, M), previous)
                gmms = jax.tree.map(lambda a: jnp.broadcast_to(a, (M, *a.shape)), gmm)
            else:
                gmms = jax.vmap(gmm_for, in_axes=(0, 0, 0, None, 0))(
                    bx, bu, jax.random.split(k_gmm, M), mask_t, state.gmm
                )
            models = jax.vmap(lambda s, g: fit_model(s, env.cost, g, prior.strength))(samples, gmms)
        if mdgps is not None and init_policies is not None:
            # First iteration: fit the network to the given initial local policies before
            # linearising it (public GPS code); the default zero-mean start needs no fit.
            def fit_start():
                fitted = mdgps_lib.s_step(
                    net,
                    gp,
                    obs_fn,
                    samples.x,
                    state.local.policy,
                    jax.random.fold_in(k_sgd, 1),
                    mdgps,
                )[0]
                return jax.tree.map(lambda a, b: a.astype(b.dtype), fitted, gp)

            gp = jax.lax.cond(state.count == 0, fit_start, lambda: gp)
        if mdgps is not None:
            refs = jax.vmap(lambda xs: mdgps_lib.linearize(net, gp, obs_fn, xs))(samples.x)
            samplers, local_samples = None, samples
            if on_policy:
                # The samples came from the network (the first iteration's: from the local
                # policies). The local step treats them as samples of the linearised network
                # with the noise that reproduces each stored action at its stored state,
                # ε̃ = L⁻¹(u − K̄x − k̄), so the model replay and PI² see the actions taken.
                first = state.count == 0
                samplers = jax.tree.map(
                    lambda a, b: jnp.where(first, a, b), state.local.policy, refs
                )
                eps = jax.vmap(tvlg.implied_noise)(samplers, samples.x, samples.u)
                local_samples = samples._replace(eps=jnp.where(first, samples.eps, eps))
            # one named condition axis: the MDGPS step rule averages over it
            new, met = jax.vmap(local.update, axis_name=CONDITION_AXIS)(
                state.local, local_samples, models, refs, samplers
            )
        else:
            new, met = jax.vmap(lambda s, smp, mdl: local.update(s, smp, mdl, None))(
                state.local, samples, models
            )
        d_final = env.episode_distance(samples.x)
        met = {
            **met,
            "final_distance": jnp.mean(d_final, axis=1),
            "final_distance_std": jnp.std(d_final, axis=1),
            "success": jnp.mean(d_final <= env.goal_radius, axis=1),
            "first_contact": jnp.nanmedian(env.first_contact_step(samples.x), axis=1),
            "secondary": jnp.mean(env.secondary_metric(samples.x), axis=1),
        }
        if mdgps is not None:
            gp, met["s_step_loss"] = mdgps_lib.s_step(
                net, gp, obs_fn, samples.x, new.policy, k_sgd, mdgps
            )
        return GPSState(new, bx, bu, count, gp, gmms), met

    return Learner(init=init, update=update, collect=collect)


def global_episode_metrics(
    env: ControlEnv,
    config: mdgps_lib.MDGPSConfig,
    policy,
    keys: jax.Array | None = None,
    conditions: Sequence[int] | jax.Array | None = None,
    mesh=None,
) -> jax.Array:
    """Final task metric of each episode of the deterministic global policy ``policy``:
    from random starts ``env.reset(k)``, one per key of ``keys`` [E, 2], or from the
    training conditions ``env.reset_to(c)``, one per entry of ``conditions`` [M] (exactly
    one of the two). Returns [E] or [M]. Under ``jit`` with a ``mesh``
    (:func:`perceptjax.core.sharding.batch_mesh`) the episodes are split over its devices.
    The two together separate what the network fails to imitate (its metric on the
    training conditions against the local policies') from what it fails to generalise
    (random starts against training conditions)."""
    if (keys is None) == (conditions is None):
        raise ValueError("global_episode_metrics: pass exactly one of `keys` and `conditions`")
    if conditions is not None:
        try:
            _checked_conditions(env, np.ravel(np.asarray(conditions)))
        except jax.errors.TracerArrayConversionError:  # traced: checked by the caller
            pass
    net = mdgps_lib.make_network(env.action_size, config)
    act = lambda o, x, t: mdgps_lib.mean_action(net, policy, env.policy_observation(x))
    if keys is None:
        starts, start = jnp.asarray(conditions, jnp.int32), env.reset_to
    else:
        starts, start = keys, env.reset

    def one(s):
        x, _, _ = rollout_policy_fn(env, act, start(s), env.horizon)
        return env.episode_distance(x)

    return jax.vmap(one)(constrain_batch(starts, mesh))


def evaluate_global(
    env: ControlEnv, config: mdgps_lib.MDGPSConfig, policy, keys: jax.Array, mesh=None
) -> tuple[jax.Array, jax.Array]:
    """Mean final task metric and success fraction (metric ≤ ``env.goal_radius``) of the
    deterministic global policy ``policy`` on random starts ``env.reset(k)``, one episode per
    key of ``keys`` [E, 2] (:func:`global_episode_metrics`)."""
    d = global_episode_metrics(env, config, policy, keys=keys, mesh=mesh)
    return jnp.mean(d), jnp.mean(d <= env.goal_radius)
