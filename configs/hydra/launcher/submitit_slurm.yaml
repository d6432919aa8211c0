# Sweeps on a SLURM cluster: `python experiments/<name>.py -m hydra/launcher=submitit_slurm
# hydra.launcher.partition=<yours> ...` (needs the sweep extra). Every field of the
# plugin's SlurmQueueConf. One job per sweep value on one GPU node task; the experiments
# checkpoint every unit and resume in the same run folder, so a job that hits its time
# limit is resubmitted (max_num_timeout) and continues where it stopped.
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 240
cpus_per_task: 16
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 64
nodes: 1
name: ${hydra.job.name}
stderr_to_stdout: false
partition: null
qos: null
comment: null
constraint: null
exclude: null
gres: null
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
signal_delay_s: 120
max_num_timeout: 3      # resubmissions after a timeout (the run resumes from checkpoints)
additional_parameters: {}
array_parallelism: 256
setup: null
