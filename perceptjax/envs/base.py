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
Actions are normalised to [-1, 1]; environments clip them.
"""

from collections.abc import Callable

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
