# Local parallel sweeps: `python experiments/<name>.py -m hydra/launcher=joblib ...`
# (needs the sweep extra: pip install -e ".[sweep]"). Every field of the plugin's
# JobLibLauncherConf, with the job count set for a small machine; override any of them,
# e.g. hydra.launcher.n_jobs=8. Each job is its own process, so JAX state is not shared.
_target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
n_jobs: 2               # concurrent jobs (-1: one per CPU)
backend: null
prefer: processes
require: null
verbose: 0
timeout: null
pre_dispatch: 2*n_jobs
batch_size: auto
temp_folder: null
max_nbytes: null
mmap_mode: r
