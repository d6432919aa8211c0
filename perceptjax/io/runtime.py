"""Process-wide JAX settings shared by the experiment entry points."""

import logging
import os
import re
import warnings

import jax

#: environment variable naming the persistent compilation cache's folder
CACHE_ENV = "PERCEPTJAX_COMPILATION_CACHE"
#: environment variable choosing how the CPU backend avoids jaxlib 0.10's LAPACK deadlock:
#: ``sequential`` (default), ``single`` or ``shared`` (see :func:`configure_jax`)
CPU_POOL_ENV = "PERCEPTJAX_XLA_CPU_POOL"
CPU_POOL_MODES = ("sequential", "single", "shared")
#: the XLA flag of the ``sequential`` mode
SEQUENTIAL_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"


def configure_jax(compilation_cache: bool = True) -> None:
    """float64, quiet absl/jax loggers, the CPU backend's guard against jaxlib 0.10's
    batched-LAPACK deadlock, and (optionally) the persistent XLA compilation cache for
    compiles over one second, in ``$PERCEPTJAX_COMPILATION_CACHE`` or else
    ``~/.cache/perceptjax/jax``.

    The guard (``$PERCEPTJAX_XLA_CPU_POOL``, before the first JAX computation):

    - ``sequential`` (default): XLA's CPU scheduler orders independent operations one after
      another (``--xla_cpu_enable_concurrency_optimized_scheduler=false``), so that two
      batched LAPACK kernels rarely run at once. It removed the hang from every case
      measured (below) at a small compile cost (a door-env compile 22.8 s against 19.4 s),
      but it is not a guarantee.
    - ``single``: :func:`single_worker_cpu_backend`, a guarantee; compilation gets one LLVM
      worker (on two cores a door-env compile took 27.5 s against 19.4 s), so use it for
      long CPU runs.
    - ``shared``: XLA's defaults.
    """
    mode = os.environ.get(CPU_POOL_ENV, "sequential")
    if mode not in CPU_POOL_MODES:
        raise ValueError(f"${CPU_POOL_ENV} must be one of {CPU_POOL_MODES}; got {mode!r}.")
    jax.config.update("jax_enable_x64", True)
    for name in ("absl", "jax"):
        logging.getLogger(name).setLevel(logging.WARNING)
    if mode == "sequential":
        sequential_cpu_scheduler()
    elif mode == "single":
        single_worker_cpu_backend()
    if compilation_cache:
        folder = os.environ.get(CACHE_ENV) or os.path.expanduser("~/.cache/perceptjax/jax")
        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def sequential_cpu_scheduler() -> bool:
    """Adds :data:`SEQUENTIAL_FLAG` to ``XLA_FLAGS`` before the backends exist; returns
    whether the flag is in effect (False with a warning where the backends already existed
    without it).

    Measured on two cores: a scan over two independent chains of batched 7 × 7 Cholesky
    factors and solves at batch 1024 hangs with XLA's defaults (3 of 3 runs) and finishes
    with the flag (4 of 4); the door's MDGPS-LQR-FLM run at 20 episodes per corner hangs
    without it and runs (25-26 s per iteration) with it.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    given = re.findall(r"--xla_cpu_enable_concurrency_optimized_scheduler(?:=(\S*))?", flags)
    if given:  # the user's own setting wins (the last one, as XLA reads them)
        return given[-1].strip("'\"").lower() in ("false", "0")
    if _backends_initialized():
        _warn_late("XLA's CPU scheduler keeps its concurrent order")
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {SEQUENTIAL_FLAG}".strip()
    return True


def _warn_late(what: str) -> None:
    warnings.warn(
        f"perceptjax.io.configure_jax: JAX's backends were created before it was called, so "
        f"{what} (batched LAPACK calls can deadlock it on jaxlib 0.10); call configure_jax "
        "before any JAX computation.",
        stacklevel=4,
    )


def _backends_initialized() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - private module moved
        return False
    return bool(getattr(xla_bridge, "backends_are_initialized", lambda: False)())


def single_worker_cpu_backend() -> bool:
    """Creates JAX's CPU backend with one intra-op worker thread, so that batched LAPACK
    calls cannot deadlock it. Returns whether it did (False: the backends already existed,
    or the platform has no ``sched_setaffinity``).

    Why: jaxlib 0.10's CPU LAPACK kernels (Cholesky, triangular solve, …) split a batch
    whose work exceeds about 2e5 flop into chunks, schedule them on XLA's intra-op worker
    pool and wait. The kernel itself usually runs on a pool worker (the continuation of an
    earlier asynchronous thunk), so when as many such kernels run at once as the pool has
    workers, every worker waits for chunks that no worker is free to run, and the process
    hangs at 0 % CPU. On two cores this happened to the door's MDGPS-LQR-FLM run (the GMM
    prior's per-cluster solves over 20 episodes × 99 steps, [4, 8, 62, 1980]). With one
    worker the kernels run their batch inline.

    How: XLA sizes the pool from the process's CPU affinity when the backend is created, so
    the affinity is narrowed to one core for that moment and then restored for every thread.
    The compiler's LLVM pool is sized the same way, so compiles get one worker (on two cores
    a door-env compile took 27.5 s against 19.4 s); a scan of batched 7 × 7 Cholesky factors
    and solves ran 3.6 s either way. Skipped where a GPU plugin is installed.
    """
    if _backends_initialized():
        if xla_cpu_pool_threads() != 1:
            _warn_late("XLA's CPU pool keeps all its workers")
        return False
    if not hasattr(os, "sched_getaffinity"):  # pragma: no cover - macOS / Windows
        return False
    if _accelerator_plugin():
        # creating the backends would also start the GPU client's threads on one core, and
        # the CPU backend is not the one that computes there
        warnings.warn(
            "single_worker_cpu_backend: a GPU plugin is installed; XLA's CPU pool is left "
            "as it is.",
            stacklevel=2,
        )
        return False
    cpus = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cpus)})
    try:
        jax.devices("cpu")
    except RuntimeError as err:  # no CPU platform (JAX_PLATFORMS without cpu)
        warnings.warn(f"single_worker_cpu_backend: no CPU backend ({err}).", stacklevel=2)
        return False
    finally:
        os.sched_setaffinity(0, cpus)
        # every thread the backend started (its one pool worker, the compiler's) inherited
        # the narrowed affinity: give them all the cores back; only the pool's size stays
        for tid in _thread_ids():
            try:
                os.sched_setaffinity(tid, cpus)
            except OSError:
                pass
    return True


def _accelerator_plugin() -> bool:
    """Whether a GPU PJRT plugin for JAX is installed (CUDA or ROCm)."""
    import importlib.util

    names = ("jax_cuda12_plugin", "jax_cuda13_plugin", "jax_rocm60_plugin", "jax_rocm7_plugin")
    if any(importlib.util.find_spec(n) is not None for n in names):
        return True
    try:
        import jax_plugins  # namespace package of PJRT plugins
    except ImportError:
        return False
    import pkgutil

    return any(
        m.name.startswith(("xla_cuda", "xla_rocm"))
        for m in pkgutil.iter_modules(jax_plugins.__path__)
    )


def _thread_ids() -> list[int]:
    """This process's thread ids (Linux ``/proc``; empty elsewhere)."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # pragma: no cover - not Linux
        return []


def xla_cpu_pool_threads() -> int | None:
    """Number of XLA intra-op CPU worker threads in this process (``tf_XLAEigen``), or
    None where ``/proc`` is not available."""
    tids = _thread_ids()
    if not tids:  # pragma: no cover - not Linux
        return None
    count = 0
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/comm") as fh:
                count += fh.read().strip() == "tf_XLAEigen"
        except OSError:
            continue
    return count
