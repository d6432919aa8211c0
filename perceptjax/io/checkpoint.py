"""Orbax checkpointing: save a pytree every N iterations and resume from the latest.

Pytrees are saved with ``StandardCheckpointer`` under ``<directory>/<step>``; restoring
needs an example pytree of the same structure (``abstract``) so leaves come back with
the right shapes and dtypes.
"""

import hashlib
import json
import os

import jax
import numpy as np
import orbax.checkpoint as ocp


class CheckpointManager:
    """Thin wrapper over ``orbax.checkpoint.CheckpointManager``.

    Arguments:
      directory: checkpoint folder (created if needed).
      max_to_keep: how many recent steps to keep.
    """

    def __init__(self, directory: str, max_to_keep: int = 3):
        self.directory = os.path.abspath(os.fspath(directory))
        os.makedirs(self.directory, exist_ok=True)
        self._mgr = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True),
        )

    def save(self, step: int, state) -> None:
        """Saves ``state`` (a pytree of arrays) at ``step`` and waits for completion.
        Zero-size leaves (orbax refuses them; MJX data has some) are stored as markers of
        their shape and dtype and come back as zero-size arrays."""
        state = jax.tree_util.tree_map(_placeholder, state)
        self._mgr.save(int(step), args=ocp.args.StandardSave(state))
        self._mgr.wait_until_finished()

    def latest_step(self) -> int | None:
        return self._mgr.latest_step()

    def restore(self, step: int, abstract=None):
        """Restores ``step`` into the structure of ``abstract`` (or as saved if None)."""
        target = None if abstract is None else jax.tree_util.tree_map(_placeholder, abstract)
        out = self._mgr.restore(int(step), args=ocp.args.StandardRestore(target))
        return jax.tree_util.tree_map(_unpack, out, is_leaf=_is_marker)

    def restore_latest(self, abstract=None):
        """``(step, state)`` of the latest checkpoint, or ``(None, abstract)`` if none."""
        step = self.latest_step()
        if step is None:
            return None, abstract
        return step, self.restore(step, abstract)

    def close(self) -> None:
        self._mgr.close()


_EMPTY = ("__empty_shape__", "__empty_dtype__")


def _placeholder(x):
    """``x`` as a NumPy array; a zero-size one becomes a marker holding its shape and a
    one-element array of its dtype (orbax refuses zero-size arrays)."""
    x = np.asarray(x)
    if x.size:
        return x
    return {_EMPTY[0]: np.asarray(x.shape, np.int64), _EMPTY[1]: np.zeros((1,), x.dtype)}


def _is_marker(x) -> bool:
    return isinstance(x, dict) and set(x) == set(_EMPTY)


def _unpack(x):
    """The zero-size array of a marker; anything else unchanged."""
    if _is_marker(x):
        shape = tuple(int(n) for n in np.asarray(x[_EMPTY[0]]))
        return np.zeros(shape, np.asarray(x[_EMPTY[1]]).dtype)
    return x


def settings_hash(settings, exclude=()) -> str:
    """Short stable hash of a config's fields (a dataclass or dict) except ``exclude``: the
    part of a checkpoint key that keeps results of other settings from being restored."""
    items = settings if isinstance(settings, dict) else settings.__dict__
    keep = {k: v for k, v in items.items() if k not in exclude}
    return hashlib.sha1(json.dumps(keep, sort_keys=True, default=str).encode()).hexdigest()[:10]


class ResultStore:
    """Completed units of an experiment (a dict of pytrees by name), checkpointed with
    orbax after each one, so an interrupted run resumes without redoing them. (What is
    restored is reported by :class:`perceptjax.io.Experiment`, which knows which stored
    units the run asks for.)

    Arguments:
      directory: checkpoint folder.
      label: prefix of the progress messages.
    """

    def __init__(self, directory: str, label: str = "experiment"):
        self.mgr = CheckpointManager(directory, max_to_keep=2)
        step, state = self.mgr.restore_latest()
        self.data = dict(state) if state is not None else {}
        self.step = step or 0
        self.label = label

    def get_or_run(self, key: str, fn):
        """``data[key]``, computing ``fn()`` and checkpointing first if it is missing."""
        if key not in self.data:
            self.data[key] = fn()
            self.step += 1
            self.mgr.save(self.step, self.data)
        return self.data[key]

    def close(self) -> None:
        self.mgr.close()


def save_checkpoint(directory: str, step: int, state) -> None:
    """One-shot save of ``state`` at ``step`` under ``directory``."""
    mgr = CheckpointManager(directory)
    mgr.save(step, state)
    mgr.close()


def restore_latest(directory: str, abstract):
    """One-shot ``(step, state)`` restore of the latest checkpoint (``(None, abstract)``
    if the folder holds none)."""
    if not os.path.isdir(directory):
        return None, abstract
    mgr = CheckpointManager(directory)
    out = mgr.restore_latest(abstract)
    mgr.close()
    return out
