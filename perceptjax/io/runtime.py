"""Process-wide JAX settings shared by the experiment entry points."""

import logging
import os

import jax

#: environment variable naming the persistent compilation cache's folder
CACHE_ENV = "PERCEPTJAX_COMPILATION_CACHE"


def configure_jax(compilation_cache: bool = True) -> None:
    """float64, quiet absl/jax loggers and (optionally) the persistent XLA compilation cache
    for compiles over one second, in ``$PERCEPTJAX_COMPILATION_CACHE`` or else
    ``~/.cache/perceptjax/jax``."""
    jax.config.update("jax_enable_x64", True)
    for name in ("absl", "jax"):
        logging.getLogger(name).setLevel(logging.WARNING)
    if compilation_cache:
        folder = os.environ.get(CACHE_ENV) or os.path.expanduser("~/.cache/perceptjax/jax")
        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
