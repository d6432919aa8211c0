"""Rollouts of TVLG policies in an environment, storing the sampling noise (spec §2, (6.7)).

The environment follows :class:`perceptjax.envs.base.ControlEnv` (brax ``Env`` plus
``reset_to``, ``tvlg_state``, ``cost``). One call rolls out N samples of one condition; vmap
over conditions at the call site.
"""

from collections.abc import Callable

import jax
import jax.numpy as jnp

from perceptjax.control.tvlg import Samples, TVLGPolicy, policy_action
from perceptjax.envs.base import ControlEnv


def rollout(env: ControlEnv, policy: TVLGPolicy, condition, key: jax.Array, num_samples: int):
    """Samples N episodes of ``policy`` from ``env.reset_to(condition)``.

    Arguments:
      env: control environment; policy: TVLG policy with T = the episode length.
      condition: index of the fixed initial condition (may be traced).
      key: PRNG key for the exploration noise ε [N, T, m].
      num_samples: N (static).

    Returns:
      ``(samples, obs)``: :class:`~perceptjax.control.tvlg.Samples` (x [N,T,n], u, eps, c
      [N,T]) and the environment observations [N, T, o] at every step (for MDGPS).
    """
    T, m, _ = policy.K.shape
    act = lambda x, t, e: policy_action(policy, t, x, e)
    return rollout_stochastic(env, act, condition, key, num_samples, T, m, policy.k.dtype)


def rollout_stochastic(
    env: ControlEnv,
    act: Callable,
    condition,
    key: jax.Array,
    num_samples: int,
    horizon: int,
    action_size: int,
    dtype=jnp.float32,
):
    """N episodes of a stochastic policy ``act(x [n], t, ε [m]) -> u [m]`` with its
    standard-normal noise ε stored, from ``env.reset_to(condition)`` (e.g. the MDGPS
    network ``μ_θ(o(x)) + L^π ε`` for on-policy sampling). Returns ``(samples, obs)`` as
    :func:`rollout`, with the TVLG states in ``dtype``."""
    eps = jax.random.normal(key, (num_samples, horizon, action_size), dtype)
    start = env.reset_to(condition)

    def one(e):
        def step(s, inp):
            t, e_t = inp
            x = env.tvlg_state(s).astype(dtype)
            u = act(x, t, e_t)
            c = env.cost.value(x, u, t)
            return env.step(s, u.astype(s.obs.dtype)), (x, u, c, s.obs)

        _, (x, u, c, obs) = jax.lax.scan(step, start, (jnp.arange(horizon), e))
        return x, u, c, obs

    x, u, c, obs = jax.vmap(one)(eps)
    return Samples(x=x, u=u, eps=eps, c=c), obs


def rollout_policy_fn(env: ControlEnv, act: Callable, condition_state, horizon: int):
    """One episode of a general (e.g. neural) policy ``act(obs, x, t) -> u`` from a start
    state; returns ``(x [T, n], u [T, m], c [T])``. Used to evaluate global policies."""

    def step(s, t):
        x = env.tvlg_state(s)
        u = act(s.obs, x, t)
        c = env.cost.value(x, u, t)
        return env.step(s, u), (x, u, c)

    _, out = jax.lax.scan(step, condition_state, jnp.arange(horizon))
    return out
