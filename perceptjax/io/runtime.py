"""Process-wide JAX settings shared by the experiment entry points."""

import logging
import os

import jax


def configure_jax(compilation_cache: bool = True) -> None:
    """float64, quiet absl/jax loggers and (optionally) the persistent XLA compilation cache
    in ``~/.cache/perceptjax/jax`` for compiles over one second."""
    jax.config.update("jax_enable_x64", True)
    for name in ("absl", "jax"):
        logging.getLogger(name).setLevel(logging.WARNING)
    if compilation_cache:
        jax.config.update(
            "jax_compilation_cache_dir", os.path.expanduser("~/.cache/perceptjax/jax")
        )
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
