"""Data parallelism over the visible devices with ``jax.sharding``.

The batched work of the library (Monte-Carlo filter runs, banks of particle filters,
vmapped scenarios, MJX rollouts, learner updates over a batch of experience) is data
parallel: one leading batch axis, no coupling between its entries except the averages a
learner takes. This module splits that axis over a 1-D device mesh (axis name
:data:`BATCH`) and lets XLA's sharding propagation (GSPMD) do the rest: a vmapped function
runs on each device's slice with no communication, and a loss averaged over a sharded batch
becomes per-device partial sums plus one all-reduce, so its gradients are the global
gradients. On one device every function here is the plain ``jit``/``vmap`` it wraps.

- :func:`batch_mesh` — the mesh over all (or the first ``devices``) visible devices;
- :func:`shard_batch` / :func:`replicate` — place a pytree split on its leading axis, or
  whole on every device;
- :func:`sharded_map` — ``jit(vmap(fn))`` with the batch axis split across the mesh;
- :func:`data_parallel` — a learner ``update(state, batch, key)`` with the state replicated
  and the batch split;
- :func:`constrain_batch` — inside a jitted function, ask for a batch axis to be split
  (e.g. the test starts of an evaluation), any size;
- :func:`sharded_lax_map` — ``lax.map`` (one element after another, for closed loops too
  big to vmap) with each device mapping over its share of the batch;
- :func:`initialize_distributed` — ``jax.distributed.initialize`` when the process is one
  of several (SLURM or an explicit coordinator), so the mesh spans every host's devices.
"""

import os
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from perceptjax.core.checks import leading_size

__all__ = [
    "BATCH",
    "batch_mesh",
    "constrain_batch",
    "data_parallel",
    "initialize_distributed",
    "replicate",
    "shard_batch",
    "sharded_lax_map",
    "sharded_map",
]

#: the mesh axis name of the batch
BATCH = "batch"


def batch_mesh(devices: int | Sequence | None = None) -> Mesh:
    """A 1-D mesh with axis :data:`BATCH`.

    Arguments:
      devices: None or 0 for every visible device (all hosts' after
        :func:`initialize_distributed`), an int k for the first k, or a sequence of devices.
    """
    visible = jax.devices()
    if devices is None or (isinstance(devices, int) and devices == 0):
        chosen = visible
    elif isinstance(devices, int):
        if not 1 <= devices <= len(visible):
            raise ValueError(
                f"`devices` must be between 1 and the {len(visible)} visible devices "
                f"(0: all); got {devices}."
            )
        chosen = visible[:devices]
    else:
        chosen = list(devices)
        if not chosen:
            raise ValueError("`devices` must name at least one device; got an empty list.")
    return Mesh(np.asarray(chosen), (BATCH,))


def _batch_size(tree, name: str) -> int:
    return leading_size(name, tree, "batch")


def _check_divisible(size: int, mesh: Mesh, name: str) -> None:
    if size % mesh.size:
        raise ValueError(
            f"`{name}` has a batch of {size}, which does not split over the mesh's "
            f"{mesh.size} devices; use a multiple of {mesh.size} (or fewer devices)."
        )


def shard_batch(tree, mesh: Mesh | None = None, name: str = "batch"):
    """``tree`` placed with its leading axis split over ``mesh`` (default: all devices).

    Every leaf must have the same leading size, divisible by the number of devices.
    """
    mesh = mesh or batch_mesh()
    _check_divisible(_batch_size(tree, name), mesh, name)
    return jax.device_put(tree, NamedSharding(mesh, PartitionSpec(BATCH)))


def replicate(tree, mesh: Mesh | None = None):
    """``tree`` placed whole on every device of ``mesh`` (default: all devices)."""
    mesh = mesh or batch_mesh()
    return jax.device_put(tree, NamedSharding(mesh, PartitionSpec()))


def sharded_map(
    fn: Callable, mesh: Mesh | None = None, in_axes: int | None | tuple = 0
) -> Callable:
    """``jit(vmap(fn, in_axes))`` whose batch axis is split over ``mesh``.

    Arguments mapped over (``in_axes`` entry 0) are split on their leading axis, the others
    (None) replicated; every output is split on its leading (batch) axis. The result equals
    ``jax.jit(jax.vmap(fn, in_axes))`` to float round-off, on any number of devices.

    Arguments:
      fn: the per-element function.
      mesh: default :func:`batch_mesh` over all devices.
      in_axes: 0 (every positional argument mapped), or a tuple of 0 / None per argument.
    """
    mesh = mesh or batch_mesh()
    vf = jax.vmap(fn, in_axes=in_axes)
    if mesh.size == 1:
        return jax.jit(vf)
    split = NamedSharding(mesh, PartitionSpec(BATCH))
    whole = NamedSharding(mesh, PartitionSpec())
    compiled = jax.jit(vf, out_shardings=split)

    def run(*args):
        axes = in_axes if isinstance(in_axes, tuple) else (in_axes,) * len(args)
        if len(axes) != len(args):
            raise ValueError(f"`in_axes` has {len(axes)} entries for {len(args)} arguments.")
        placed = []
        for i, (a, ax) in enumerate(zip(args, axes, strict=True)):
            if ax not in (0, None):
                raise ValueError(f"`in_axes` entries must be 0 or None; got {ax} for argument {i}.")
            if ax == 0:
                _check_divisible(_batch_size(a, f"argument {i}"), mesh, f"argument {i}")
            placed.append(jax.device_put(a, split if ax == 0 else whole))
        return compiled(*placed)

    return run


def data_parallel(update: Callable, mesh: Mesh | None = None) -> Callable:
    """A learner ``update(state, batch, key) -> (state, metrics)`` run data parallel: the
    state and key replicated, the batch split on its leading axis, the new state and the
    metrics replicated. A loss averaged over the batch is then averaged over the global
    batch (XLA adds the all-reduce), so the result equals the single-device update.
    """
    mesh = mesh or batch_mesh()
    if mesh.size == 1:
        return jax.jit(update)
    split = NamedSharding(mesh, PartitionSpec(BATCH))
    whole = NamedSharding(mesh, PartitionSpec())
    compiled = jax.jit(update, out_shardings=whole)

    def run(state, batch, key):
        _check_divisible(_batch_size(batch, "batch"), mesh, "batch")
        return compiled(
            jax.device_put(state, whole), jax.device_put(batch, split), jax.device_put(key, whole)
        )

    return run


def constrain_batch(tree, mesh: Mesh | None = None):
    """Inside ``jit``: ``tree``'s leading axis split over ``mesh`` (a sharding constraint;
    XLA pads a size that does not divide). Without a mesh, or on one device, ``tree``."""
    if mesh is None or mesh.size == 1:
        return tree
    return jax.lax.with_sharding_constraint(tree, NamedSharding(mesh, PartitionSpec(BATCH)))


def sharded_lax_map(fn: Callable, mesh: Mesh | None = None) -> Callable:
    """``jit(lambda xs: lax.map(fn, xs))`` with the batch split over ``mesh``: each device
    runs ``lax.map`` over its own slice (``shard_map``), so a closed loop too large to
    vmap still uses every device. A batch that does not divide is padded with copies of
    its last element, whose results are dropped."""
    mesh = mesh or batch_mesh()
    if mesh.size == 1:
        return jax.jit(lambda xs: jax.lax.map(fn, xs))
    spec = PartitionSpec(BATCH)
    mapped = jax.jit(
        jax.shard_map(
            lambda xs: jax.lax.map(fn, xs),
            mesh=mesh,
            in_specs=spec,
            out_specs=spec,
            check_vma=False,  # closed loops start from constants that vary after a step
        )
    )

    def run(xs):
        size = _batch_size(xs, "xs")
        pad = -size % mesh.size
        if pad:
            xs = jax.tree.map(lambda a: jnp.concatenate([a, a[-1:].repeat(pad, 0)]), xs)
        out = mapped(jax.device_put(xs, NamedSharding(mesh, spec)))
        return jax.tree.map(lambda a: a[:size], out) if pad else out

    return run


def initialize_distributed() -> bool:
    """Calls ``jax.distributed.initialize()`` when this process is one of several: under
    SLURM with more than one task, or with ``JAX_COORDINATOR_ADDRESS`` set (then
    ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` too). Returns whether it did. Call it once,
    before any other JAX call; afterwards :func:`batch_mesh` spans every host's devices."""
    if os.environ.get("JAX_COORDINATOR_ADDRESS"):
        jax.distributed.initialize(
            coordinator_address=os.environ["JAX_COORDINATOR_ADDRESS"],
            num_processes=int(os.environ["JAX_NUM_PROCESSES"]),
            process_id=int(os.environ["JAX_PROCESS_ID"]),
        )
        return True
    if int(os.environ.get("SLURM_NTASKS", "1")) > 1:
        jax.distributed.initialize()  # reads the SLURM environment
        return True
    return False
