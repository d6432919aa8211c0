"""Results, plots, progress and checkpoints for experiments."""

from perceptjax.io.checkpoint import (
    CheckpointManager,
    ResultStore,
    restore_latest,
    save_checkpoint,
    settings_hash,
)
from perceptjax.io.cli import check_overrides, experiment_main
from perceptjax.io.config import ConfigError, key_neutral, parse_config, to_dict
from perceptjax.io.experiment import Experiment, unit_key
from perceptjax.io.plots import bar_comparison, save_figure, scatter_xy, time_series_band
from perceptjax.io.progress import Progress
from perceptjax.io.results import format_table, to_jsonable, write_json, write_outputs
from perceptjax.io.runtime import (
    configure_jax,
    sequential_cpu_scheduler,
    single_worker_cpu_backend,
)

__all__ = [
    "ConfigError",
    "Experiment",
    "check_overrides",
    "experiment_main",
    "key_neutral",
    "parse_config",
    "to_dict",
    "unit_key",
    "CheckpointManager",
    "Progress",
    "ResultStore",
    "bar_comparison",
    "configure_jax",
    "format_table",
    "restore_latest",
    "save_checkpoint",
    "sequential_cpu_scheduler",
    "settings_hash",
    "single_worker_cpu_backend",
    "save_figure",
    "scatter_xy",
    "time_series_band",
    "to_jsonable",
    "write_json",
    "write_outputs",
]
