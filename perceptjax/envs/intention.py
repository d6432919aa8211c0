"""Latent-intention wrapper of chapter 7 (spec §2, §5 step 1, §9).

At every reset an intention ``i ~ p(i)`` is drawn and held for the episode; its code
``e(i)`` is appended to the observation the policy sees. The discriminator and the
intention predictor never see it: they take the wrapped environment's own observation
(the first ``base_size`` entries).

Codes (``code_size`` entries):

- ``"categorical"``: ``i`` uniform over ``K`` values, ``e(i)`` the one-hot vector [K];
- ``"continuous"``: ``i ~ U[-1, 1]``, ``e(i) = [i]`` [1].

``State.info["intention"]`` holds the code [code_size]; it is what the learner stores with
each transition and what the predictor is trained to recover.
"""

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State, Wrapper

from perceptjax.core.checks import is_concrete

__all__ = ["INTENTION_KINDS", "IntentionWrapper", "code_size"]

INTENTION_KINDS = ("categorical", "continuous")


def code_size(kind: str, num_intentions: int) -> int:
    """Length of the code ``e(i)``: ``K`` (one-hot) or 1 (continuous)."""
    check_intention(kind, num_intentions)
    return int(num_intentions) if kind == "categorical" else 1


def check_intention(kind, num_intentions) -> None:
    """Raises ``ValueError`` on an unknown ``kind`` or ``num_intentions`` < 2 (categorical)."""
    if kind not in INTENTION_KINDS:
        raise ValueError(f"`intention` must be one of {INTENTION_KINDS}; got {kind!r}.")
    if kind == "categorical" and (
        isinstance(num_intentions, bool)
        or not isinstance(num_intentions, int | np.integer)
        or num_intentions < 2
    ):
        raise ValueError(
            f"`num_intentions` must be an int >= 2 for a categorical intention; got "
            f"{num_intentions!r}."
        )


class IntentionWrapper(Wrapper):
    """Draws an intention at reset and appends its code to the observation.

    Args:
      env: a brax ``Env`` whose ``step`` keeps the keys of ``state.info``.
      kind: ``"categorical"`` or ``"continuous"``.
      num_intentions: K (categorical, >= 2); ignored for ``"continuous"``.
    """

    def __init__(self, env, kind: str = "categorical", num_intentions: int = 2):
        super().__init__(env)
        check_intention(kind, num_intentions)
        self.kind = kind
        self.num_intentions = int(num_intentions) if kind == "categorical" else 1
        self.code_size = code_size(kind, num_intentions)
        self.base_size = int(env.observation_size)

    @property
    def observation_size(self) -> int:
        return self.base_size + self.code_size

    def sample_code(self, rng: jax.Array) -> jax.Array:
        """A code ``e(i)`` [code_size] with ``i ~ p(i)``."""
        if self.kind == "categorical":
            i = jax.random.randint(rng, (), 0, self.num_intentions)
            return jax.nn.one_hot(i, self.num_intentions)
        return jax.random.uniform(rng, (1,), minval=-1.0, maxval=1.0)

    def encode(self, intention) -> jax.Array:
        """Code of an intention value: an index in [0, K) (categorical) or a value in
        [-1, 1] (continuous) -> [code_size]."""
        if self.kind == "categorical":
            if is_concrete(intention) and not 0 <= int(intention) < self.num_intentions:
                raise ValueError(
                    f"`intention` must be in [0, {self.num_intentions}); got {intention!r}."
                )
            return jax.nn.one_hot(jnp.asarray(intention, jnp.int32), self.num_intentions)
        if is_concrete(intention) and not -1.0 <= float(intention) <= 1.0:
            raise ValueError(f"`intention` must be in [-1, 1]; got {intention!r}.")
        return jnp.reshape(jnp.asarray(intention, jnp.float32), (1,))

    def reset(self, rng: jax.Array) -> State:
        rng_i, rng = jax.random.split(rng)
        return self.reset_code(rng, self.sample_code(rng_i))

    def reset_code(self, rng: jax.Array, code: jax.Array, reset=None) -> State:
        """Reset with the intention code ``code`` [code_size] (see :meth:`encode`);
        ``reset(rng) -> State`` resets the wrapped env (default its ``reset``), e.g. a
        reset to given targets."""
        if code.shape != (self.code_size,):
            raise ValueError(f"`code` must have shape ({self.code_size},); got {code.shape}.")
        state = (reset or self.env.reset)(rng)
        code = code.astype(state.obs.dtype)
        return state.replace(
            obs=jnp.concatenate([state.obs, code]), info={**state.info, "intention": code}
        )

    def step(self, state: State, action: jax.Array) -> State:
        code = state.info["intention"]
        inner = state.replace(obs=state.obs[..., : self.base_size])
        nxt = self.env.step(inner, action)
        return nxt.replace(
            obs=jnp.concatenate([nxt.obs, code.astype(nxt.obs.dtype)], axis=-1),
            info={**nxt.info, "intention": code},
        )
