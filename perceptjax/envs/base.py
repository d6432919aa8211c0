"""Conventions shared by the control environments, and the registry.

A control environment is a brax :class:`~brax.envs.base.Env` (``reset``, ``step``,
``observation_size``, ``action_size``), so brax.training's PPO and SAC run on it unchanged,
with three additions used by the TVLG learners of :mod:`perceptjax.control`:

- ``reset_to(condition) -> State``: the deterministic initial state of one of the task's
  ``num_conditions`` fixed conditions (``condition`` may be traced);
- ``tvlg_state(state) -> x`` [``state_size``]: the full Markov state plus the task points the
  cost uses (spec §6), so costs are functions of ``x`` and ``u`` alone;
- ``cost``: a :class:`~perceptjax.control.cost.RobustCost` over ``(x, u, t)`` and ``horizon`` T.

The reward brax sees is ``−cost(x, u, t)``, with t kept in ``state.info["t"]``.
Actions are normalised to [-1, 1]; environments clip them. :class:`ControlEnv` states the
whole contract as a ``typing.Protocol``; :class:`ControlTask` implements its shared parts.
"""

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import jax
import jax.numpy as jnp

_REGISTRY: dict[str, Callable] = {}


def register(name: str, factory: Callable) -> None:
    """Registers an environment factory under ``name``."""
    _REGISTRY[name] = factory


def make(name: str, **kwargs):
    """Builds a registered environment; raises ``ValueError`` for an unknown name."""
    if name not in _REGISTRY:
        raise ValueError(f"`name` must be one of {sorted(_REGISTRY)}; got {name!r}.")
    return _REGISTRY[name](**kwargs)


def registered() -> list[str]:
    return sorted(_REGISTRY)


@runtime_checkable
class ControlEnv(Protocol):
    """The contract of a control environment (what :func:`perceptjax.control.rollout.rollout`
    and :func:`perceptjax.control.gps.gps` use), on top of brax's ``Env``.

    Attributes:
      horizon: episode length T; state_size: n of the TVLG state; action_size: m;
      observation_size: size of ``state.obs``; num_conditions: fixed initial conditions;
      goal_radius: success threshold of the task metric; cost: the task cost over
      ``(x, u, t)`` (``value`` / ``expand``, :mod:`perceptjax.control.cost`);
      hard_conditions: indices of the conditions the task calls hard (may be empty);
      secondary_name: name of the optional second episode metric (or None);
      contact_slice: TVLG-state slice of the manipulated object (or None).
    """

    horizon: int
    state_size: int
    num_conditions: int
    goal_radius: float
    cost: Any
    hard_conditions: tuple
    secondary_name: str | None
    contact_slice: tuple | None

    @property
    def observation_size(self) -> int: ...

    @property
    def action_size(self) -> int: ...

    def reset(self, rng: jax.Array) -> Any:
        """A random initial state (brax ``State``)."""

    def step(self, state: Any, action: jax.Array) -> Any:
        """One control step; ``action`` [m] in [-1, 1]."""

    def reset_to(self, condition) -> Any:
        """The deterministic initial state of condition ``condition`` (may be traced)."""

    def tvlg_state(self, state: Any) -> jax.Array:
        """The TVLG state x [n] of a brax state."""

    def policy_observation(self, x: jax.Array) -> jax.Array:
        """The network input of TVLG state ``x`` [n]."""

    def episode_distance(self, xs: jax.Array) -> jax.Array:
        """The task metric of episodes ``xs`` [..., T, n] -> [...]."""

    def first_contact_step(self, xs: jax.Array) -> jax.Array:
        """First step the manipulated object moved, ``xs`` [..., T, n] -> [...] (NaN: never)."""

    def secondary_metric(self, xs: jax.Array) -> jax.Array:
        """Optional second metric of episodes ``xs`` [..., T, n] -> [...] (NaN: none)."""


class ControlTask:
    """Mixin implementing the shared parts of the conventions above.

    Subclasses set ``goal_radius`` and ``distance_slices = ((a, b), (c, d))``, the two
    TVLG-state slices whose Euclidean distance is the task metric, and may override
    ``policy_observation`` (default: the TVLG state itself).
    """

    goal_radius: float = 0.05
    hard_conditions: tuple = ()  # conditions the task calls hard (E1's failure check)
    distance_slices: tuple = ((0, 2), (2, 4))
    secondary_name: str | None = None  # name of an optional second episode metric
    metric_label: str = "final distance [m]"  # the task metric's axis label in plots
    # TVLG-state coordinates of the manipulated object and how far (m or rad) they must
    # move from their initial values to count as first contact (None: no such object).
    contact_slice: tuple | None = None
    contact_tol: float = 0.0

    def last_step_metric(self, t, value):
        """``value`` on an episode's last step (``t + 1 == horizon``) and 0 before it, so
        that brax's per-episode sums of a metric (its evaluator's ``episode_*``) report the
        value at the end of the episode, e.g. the final distance d(T)."""
        return jnp.where(t + 1 == self.horizon, value, jnp.zeros_like(value))

    @classmethod
    def first_contact_step(cls, xs):
        """First time index at which the manipulated object has moved more than
        ``contact_tol`` from its initial state, for episodes ``xs`` [..., T, n] -> [...]
        (float; NaN where it never moves or the task names no object). A state-based
        proxy for the first robot–object contact: the object only moves when touched."""
        if cls.contact_slice is None:
            return jnp.full(xs.shape[:-2], jnp.nan, xs.dtype)
        a, b = cls.contact_slice
        obj = xs[..., a:b]
        moved = jnp.linalg.norm(obj - obj[..., :1, :], axis=-1) > cls.contact_tol  # [..., T]
        first = jnp.argmax(moved, axis=-1).astype(xs.dtype)
        return jnp.where(jnp.any(moved, axis=-1), first, jnp.nan)

    @classmethod
    def secondary_metric(cls, xs):
        """Optional second metric of episodes ``xs`` [..., T, n] (NaN when the task has none)."""
        return jnp.full(xs.shape[:-2], jnp.nan, xs.dtype)

    @classmethod
    def distance(cls, x):
        """Task metric ``‖x[a:b] − x[c:d]‖`` of TVLG states ``x`` [..., n]."""
        (a, b), (c, d) = cls.distance_slices
        return jnp.linalg.norm(x[..., a:b] - x[..., c:d], axis=-1)

    @classmethod
    def episode_distance(cls, xs):
        """The task metric of whole episodes ``xs`` [..., T, n] (default: at the last step)."""
        return cls.distance(xs[..., -1, :])

    @staticmethod
    def policy_observation(x):
        """Network input as a function of the TVLG state (default: ``x`` itself)."""
        return x

    def _step_reward(self, state, action, x=None):
        """``(t, x, clipped action, −cost(x, u, t))`` at the start of a step; ``x`` is the
        TVLG state when the caller has it already (an observation equal to it), else it is
        computed from ``state``."""
        t = state.info["t"]
        x = self.tvlg_state(state) if x is None else x
        reward = -self.cost.value(x, action, t)
        return t, x, jnp.clip(action, -1.0, 1.0), reward
