"""The learner interface shared by every learning algorithm (GPS, GAIL, skill embeddings).

A learner is a triple of pure functions, in the shape of optax's
``GradientTransformation(init, update)`` and of the filters' ``Filter(init, update)``:

- ``init(key) -> State``: the initial learner state (a pytree);
- ``update(state, batch, key) -> (State, Metrics)``: one learning iteration from a batch of
  experience; ``Metrics`` is a flat dict of arrays;
- ``collect(state, key) -> batch`` (on-policy learners that own their environment, or
  ``None``): gathers the next batch with the current state. Experience may also come from
  elsewhere (a real robot, a replay file) and be passed to ``update`` directly.

:func:`iteration` composes ``collect`` and ``update`` into the ``(state, key) -> (state,
metrics)`` step that :meth:`perceptjax.io.experiment.Experiment.train`, ``jax.lax.scan``
and ``jax.jit`` take.
"""

from collections.abc import Callable
from typing import Any, NamedTuple

__all__ = ["Learner", "iteration"]


class Learner(NamedTuple):
    """A learner: ``init(key) -> state``, ``update(state, batch, key) -> (state, metrics)``
    and optionally ``collect(state, key) -> batch``."""

    init: Callable[..., Any]
    update: Callable[..., tuple[Any, dict]]
    collect: Callable[..., Any] | None = None


def iteration(learner: Learner) -> Callable:
    """``step(state, key) -> (state, metrics)``: ``collect`` then ``update``.

    Both receive the same ``key``; a learner derives disjoint subkeys from it for sampling
    and for its update, so one key per iteration determines the whole iteration.
    """
    if learner.collect is None:
        raise ValueError("`learner.collect` is None: pass batches to `learner.update` directly")

    def step(state, key):
        return learner.update(state, learner.collect(state, key), key)

    return step
